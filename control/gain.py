"""The servo gain λ as a function of the task error ‖e‖ = ‖s̃‖ (feature units; invariant features are O(1)).

:class:`AdaptiveGain` is ViSP's vpAdaptiveGain schedule

    λ(‖e‖) = (λ₀ − λ∞) exp(−λ'₀ ‖e‖ / (λ₀ − λ∞)) + λ∞,

so λ(0) = λ₀ (the gain near convergence), λ(∞) = λ∞ (the gain far away) and dλ/d‖e‖(0) = −λ'₀. A large
gain far away would ask for joint rates beyond the limits and make the visibility rows bind; near the
goal the commanded rates λ‖e‖ are small whatever λ, so a large λ₀ only shortens the exponential tail
(the time from ‖e‖ = e₁ to the stop tolerance ε is ln(e₁/ε)/λ₀ instead of ln(e₁/ε)/λ∞).
It starts smoothly: λ(‖e‖, t) = λ(‖e‖) (1 − e^{−t/τ}), t the time since the servo started (or resumed
after waiting for a zoom-out), τ the rise time. A gain that steps from 0 to λ(‖e‖) asks the camera for
its full speed in the first period; a half turn then starts at 3.9 rad/s, faster than the visibility
barrier lets a corner point approach the margin, and the QP's least-squares answer mixes an 8 mm step
backwards into the slow-down (``hard-starts``). Any real camera or arm rate-limits its acceleration.
:class:`FixedGain` is the paper's constant λ, from t = 0. Both are callables ``gain(norm, t) -> λ``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from ..errors import ConfigError
from ..schema import number


@dataclass(frozen=True)
class FixedGain:
    """λ(‖e‖) = λ."""

    value: float = 0.3  #: λ (1/s)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.value) and self.value > 0):
            raise ConfigError(f"controller: gain must be a positive finite number (got {self.value})")

    def __call__(self, norm: float, t: float = math.inf) -> float:
        return self.value


@dataclass(frozen=True)
class AdaptiveGain:
    """λ(‖e‖, t) = ((λ₀ − λ∞) exp(−λ'₀ ‖e‖ / (λ₀ − λ∞)) + λ∞) (1 − e^{−t/τ}) (ViSP's vpAdaptiveGain, started
    smoothly); λ₀ = λ∞ is a constant, τ = 0 a step at t = 0."""

    at_zero: float = 4.0  #: λ₀ (1/s), the gain at ‖e‖ = 0
    at_infinity: float = 0.5  #: λ∞ (1/s), the gain for a large error
    slope_at_zero: float = 20.0  #: λ'₀ = −dλ/d‖e‖ at 0 (1/s per feature unit)
    rise_time: float = 0.1  #: τ (s), the time constant of the smooth start

    def __post_init__(self) -> None:
        for key, value in (("gain_zero", self.at_zero), ("gain_infinity", self.at_infinity),
                           ("gain_slope", self.slope_at_zero)):
            if not (math.isfinite(value) and value > 0):
                raise ConfigError(f"controller: {key} must be a positive finite number (got {value})")
        if not (math.isfinite(self.rise_time) and self.rise_time >= 0):
            raise ConfigError(f"controller: gain_rise must be a non-negative finite number (got {self.rise_time})")
        if self.at_zero < self.at_infinity:
            raise ConfigError(f"controller: gain_zero ({self.at_zero:g}) must be at least gain_infinity "
                              f"({self.at_infinity:g})")

    def __call__(self, norm: float, t: float = math.inf) -> float:
        span = self.at_zero - self.at_infinity
        gain = self.at_infinity if span == 0.0 else span * math.exp(-self.slope_at_zero * norm / span) + self.at_infinity
        return gain if self.rise_time == 0.0 else gain * -math.expm1(-t / self.rise_time)


#: λ(‖e‖, t) (1/s): FixedGain, AdaptiveGain, or any callable of the error's norm and the time
GainSchedule = Callable[[float, float], float]


def as_gain(gain: float | GainSchedule) -> GainSchedule:
    """A gain schedule: ``gain`` itself if it is one (a callable), else the fixed λ = ``gain``."""
    return gain if callable(gain) else FixedGain(float(gain))


def gain_setting(value, where: str) -> float | str:
    """The [controller] gain key: a positive finite λ (fixed) or "adaptive" (λ(‖s̃‖, t) from gain_zero,
    gain_infinity, gain_slope and gain_rise)."""
    if value == "adaptive":
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ConfigError(f'{where} must be a positive finite number (a fixed gain) or "adaptive" (got {value!r})')
    return number(positive=True)(value, where)
