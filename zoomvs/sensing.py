"""The camera as the controller sees it: measured pixels p̃ = p + n with n ~ N(0, σ² I₂) per point,
drawn from a seeded generator (one per run), so a noisy run is reproducible. The desired image p* is
taken noise-free (an average of many frames)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigError


@dataclass(frozen=True)
class Sensing:
    pixel_noise: float = 0.0  #: σ (px), standard deviation of each pixel coordinate's noise
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.pixel_noise >= 0:
            raise ConfigError(f"sensing: pixel_noise_px must be ≥ 0 (got {self.pixel_noise})")

    @property
    def noisy(self) -> bool:
        return self.pixel_noise > 0

    def sensor(self) -> "Sensor":
        """A fresh sensor for one run (its own generator, from ``seed``)."""
        return Sensor(self.pixel_noise, np.random.default_rng(self.seed))


class Sensor:
    def __init__(self, sigma: float, rng: np.random.Generator) -> None:
        self.sigma, self.rng = sigma, rng

    def measure(self, p: np.ndarray) -> np.ndarray:
        """p̃ from the true homogeneous pixels p (n×3)."""
        if self.sigma == 0:
            return p
        measured = p.copy()
        measured[:, :2] += self.rng.normal(0.0, self.sigma, (len(p), 2))
        return measured
