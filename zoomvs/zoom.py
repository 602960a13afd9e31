"""Zoom policies: how f evolves from the visibility margin δ (SPEC §5, the paper's §3.2 corrected)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ConfigError


@dataclass(frozen=True)
class ZoomRule:
    """The paper's region rule on δ = min_i min(u_i, v_i, W − u_i, H − v_i):
    δ < δ_min: zoom out, f ← f e^(−ρ_out dt); δ > δ_max: zoom in, f ← f e^(+ρ_in dt); else hold;
    then f is clipped to the lens range."""

    delta_min: float = 40.0  #: px
    delta_max: float = 100.0  #: px
    rho_out: float = 0.5  #: 1/s
    rho_in: float = 0.1  #: 1/s
    name: str = "rule"

    def __post_init__(self) -> None:
        if not self.delta_min < self.delta_max:
            raise ConfigError(f"zoom: delta_min ({self.delta_min:g} px) must be smaller than delta_max ({self.delta_max:g} px)")
        if self.rho_out < 0 or self.rho_in < 0:
            raise ConfigError(f"zoom: rho_out and rho_in must be non-negative (got {self.rho_out}, {self.rho_in})")

    def log_rate(self, delta: float) -> float:
        """d ln f / dt for the margin δ."""
        if delta < self.delta_min:
            return -self.rho_out
        if delta > self.delta_max:
            return self.rho_in
        return 0.0

    def next_focal_length(self, f: float, delta: float, dt: float, f_range: tuple[float, float]) -> float:
        return min(max(f * math.exp(self.log_rate(delta) * dt), f_range[0]), f_range[1])


@dataclass(frozen=True)
class FixedZoom:
    """f never changes."""

    name: str = "fixed"

    def next_focal_length(self, f: float, delta: float, dt: float, f_range: tuple[float, float]) -> float:
        return f


ZOOM_NAMES = ("rule", "fixed")


def make_zoom(name: str, **options) -> ZoomRule | FixedZoom:
    """Build a zoom policy by name: one of :data:`ZOOM_NAMES`."""
    if name == "rule":
        return ZoomRule(**options)
    if name == "fixed":
        if options:
            raise ConfigError(f"zoom policy 'fixed' takes no options (got {sorted(options)})")
        return FixedZoom()
    raise ConfigError(f"unknown zoom policy {name!r}; allowed: {', '.join(ZOOM_NAMES)}")
