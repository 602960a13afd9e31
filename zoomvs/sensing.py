"""The camera and the zoom encoder as the controller sees them.

Frames are taken at the camera rate (a frame is due at control step k when ⌊k dt r⌋ changes; every step
if no rate is set) and delivered ``latency_frames`` frames after they were taken. A frame's pixels are
p̃ = q⌊(p + n)/q⌉ with n ~ N(0, σ² I₂) per point and q the quantization step (none if 0); the desired
image p* is taken noise-free (an average of many frames). The encoder reads f̂ = c_f f + n_f. Every
draw comes from one seeded generator per run, so a noisy run is reproducible.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

BETWEEN_FRAMES = ("hold", "predict")


@dataclass(frozen=True)
class Sensing:
    pixel_noise: float = 0.0  #: σ (px), standard deviation of each pixel coordinate's noise
    quantization: float = 0.0  #: px, the grid measured pixels are rounded to (0: none)
    camera_rate: float | None = None  #: frames per second (None: one frame every control step)
    latency_frames: int = 0  #: a frame is delivered this many frames after it was taken
    between_frames: str = "hold"  #: "hold" the last frame, or "predict" the image from the commanded motion
    f_scale: float = 1.0  #: c_f, the zoom encoder's scale error (reads c_f f)
    f_noise: float = 0.0  #: σ_f (m) of the zoom encoder's reading
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("pixel_noise", "quantization", "f_noise"):
            if not getattr(self, name) >= 0:
                raise ConfigError(f"sensing: {name} must be ≥ 0 (got {getattr(self, name)})")
        if self.between_frames not in BETWEEN_FRAMES:
            raise ConfigError(f"sensing: between_frames = {self.between_frames!r} is not allowed; allowed: {', '.join(BETWEEN_FRAMES)}")

    @property
    def noisy(self) -> bool:
        """True if the measured image or focal length is noisy or quantized (‖s̃‖ then has a floor)."""
        return self.pixel_noise > 0 or self.quantization > 0 or self.f_noise > 0

    def check_rate(self, dt: float, where: str) -> None:
        """Raise ConfigError unless the camera rate is positive and at most the control rate 1/dt."""
        if self.camera_rate is not None and not 0 < self.camera_rate <= 1.0 / dt * (1 + 1e-9):
            raise ConfigError(f"{where}: sensing.camera_rate_hz = {self.camera_rate:g} must be in (0, {1.0 / dt:g}] "
                              f"Hz: the camera cannot be faster than the control rate 1/dt")

    def sensor(self, dt: float) -> Sensor:
        """A fresh sensor for one run (its own generator, from ``seed``)."""
        return Sensor(self, dt, np.random.default_rng(self.seed))


def latency_in_frames(latency_s: float, camera_rate: float, where: str) -> int:
    """A latency (s) as a whole number of frames at ``camera_rate``; ConfigError if it is not one."""
    frames = latency_s * camera_rate
    if latency_s < 0 or abs(frames - round(frames)) > 1e-3:  # a thousandth of a frame: 0.0333333 s at 30 Hz is one
        raise ConfigError(f"{where}: sensing.latency_s = {latency_s:g} s is not a whole number of frames at "
                          f"{camera_rate:g} Hz ({frames:.6g} frames); give a multiple of {1.0 / camera_rate:.6g} s")
    return int(round(frames))


@dataclass(slots=True)
class Frame:
    """One image as the servo receives it: the measured pixels, the zoom encoder's reading when it was
    taken, and the control step it was taken at."""

    p: np.ndarray  #: measured pixels p̃ (n×2 or n×3), a row of NaN for each point not seen
    f: float  #: the encoder's reading f̂ when it was taken
    k: int | None = None  #: the servo's control step it was taken at (None: the step it is given at)
    eps_true: np.ndarray | None = None  #: true inverse depths when it was taken (a simulation's, read only by the true-depth ablation)


class Sensor:
    def __init__(self, sensing: Sensing, dt: float, rng: np.random.Generator) -> None:
        self.sensing, self.rng = sensing, rng
        self.frames_per_step = 1.0 if sensing.camera_rate is None else sensing.camera_rate * dt
        self.in_flight: deque[Frame] = deque()

    def frame_due(self, k: int) -> bool:
        r = self.frames_per_step
        return k == 0 or r == 1.0 or math.floor(k * r + 1e-9) > math.floor((k - 1) * r + 1e-9)

    def read_focal_length(self, f: float) -> float:
        """f̂ = c_f f + n_f."""
        s = self.sensing
        return s.f_scale * f + (self.rng.normal(0.0, s.f_noise) if s.f_noise > 0 else 0.0)

    def measure(self, p: np.ndarray) -> np.ndarray:
        """p̃ from the true homogeneous pixels p (n×3)."""
        s = self.sensing
        if s.pixel_noise == 0 and s.quantization == 0:
            return p
        measured = p.copy()
        if s.pixel_noise > 0:
            measured[:, :2] += self.rng.normal(0.0, s.pixel_noise, (len(p), 2))
        if s.quantization > 0:
            measured[:, :2] = np.round(measured[:, :2] / s.quantization) * s.quantization
        return measured

    def deliver(self, k: int, p: np.ndarray, eps_true: np.ndarray, f_read: float,
                seen: np.ndarray | None = None) -> Frame | None:
        """At control step k, take a frame if one is due and return the frame delivered now (taken
        ``latency_frames`` frames earlier), if any. ``seen`` masks the points inside the image (None: all
        are); the others are not measured (NaN rows). The first frame is delivered at once: the servo
        starts on it, with the arm at rest since it was taken."""
        if not self.frame_due(k):
            return None
        measured = self.measure(p)
        if seen is not None and not seen.all():
            measured = measured.copy() if measured is p else measured
            measured[~seen] = np.nan
        frame = Frame(measured, f_read, k, eps_true)
        if k == 0 or self.sensing.latency_frames == 0:
            return frame
        self.in_flight.append(frame)
        return self.in_flight.popleft() if len(self.in_flight) > self.sensing.latency_frames else None
