"""Zoom policies: how f evolves from the visibility margin δ (docs/method.md §7, the paper's §3.2 corrected).

Every policy carries the :class:`Margins` (δ_min, δ_max): they are the one definition of the margins,
read by the rule, the QP's visibility barrier, the metrics, the report and the run log.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from .errors import ConfigError

#: the margin δ while a target point is out of view: not measured, so its border distance is negative
#: and of unknown size
UNSEEN = -math.inf


@dataclass(frozen=True)
class Margins:
    """The visibility margins on δ = min_i min(u_i, v_i, W − u_i, H − v_i), in px: points should stay
    δ_min from the border (the barrier's bound); beyond δ_max the image has room to zoom in."""

    delta_min: float = 40.0
    delta_max: float = 100.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.delta_min) and math.isfinite(self.delta_max)):
            raise ConfigError(f"zoom: delta_min and delta_max must be finite (got {self.delta_min}, {self.delta_max})")
        if not self.delta_min < self.delta_max:
            raise ConfigError(f"zoom: delta_min ({self.delta_min:g} px) must be smaller than delta_max ({self.delta_max:g} px)")


@dataclass(frozen=True)
class ZoomRule:
    """The paper's region rule on δ:
    δ < δ_min: zoom out, f ← f e^(−ρ_out dt); δ > δ_max: zoom in, f ← f e^(+ρ_in dt); else hold;
    then f is clipped to the lens range. A point out of view has a negative margin of unknown size
    (δ = −∞, see :data:`UNSEEN`): the rule zooms out at ρ_unseen, whose default is beyond any lens's
    rate limit at a working focal length (5 s⁻¹ at 15 mm is 75 mm/s), so the zoom-out runs at the rate
    limit until every point is back in view."""

    margins: Margins = field(default_factory=Margins)
    rho_out: float = 0.5  #: 1/s
    rho_in: float = 0.1  #: 1/s
    rho_unseen: float = 5.0  #: 1/s, while a point is out of view
    rho_home: float = 1.0  #: 1/s, the return to f_home while the features need it
    name: str = "rule"

    def __post_init__(self) -> None:
        if min(self.rho_out, self.rho_in, self.rho_unseen, self.rho_home) < 0:
            raise ConfigError(f"zoom: rho_out, rho_in, rho_unseen and rho_home must be non-negative (got {self.rho_out}, "
                              f"{self.rho_in}, {self.rho_unseen}, {self.rho_home})")

    def log_rate(self, delta: float, f: float | None = None, f_home: float | None = None) -> float:
        """d ln f / dt for the margin δ. With ``f_home`` (a focal length the features need: the desired
        image's, see StepInput.f_home) the zoom returns to it at ρ_home ln(f_home / f) instead of zooming in
        or holding; a point at or past the margin still zooms it out."""
        if delta == UNSEEN:
            return -self.rho_unseen
        if delta < self.margins.delta_min:
            return -self.rho_out
        if f_home is not None:
            assert f is not None, "the return to f_home needs the focal length f"
            return self.rho_home * math.log(f_home / f)
        if delta > self.margins.delta_max:
            return self.rho_in
        return 0.0

    def next_focal_length(self, f: float, delta: float, dt: float, f_range: tuple[float, float],
                          f_home: float | None = None) -> float:
        return min(max(f * math.exp(self.log_rate(delta, f, f_home) * dt), f_range[0]), f_range[1])


@dataclass(frozen=True)
class FixedZoom:
    """f never changes; the margins still define visibility (the barrier, the metrics)."""

    margins: Margins = field(default_factory=Margins)
    name: str = "fixed"

    def next_focal_length(self, f: float, delta: float, dt: float, f_range: tuple[float, float],
                          f_home: float | None = None) -> float:
        return f


ZOOM_NAMES = ("rule", "fixed")


def make_zoom(name: str, margins: Margins | None = None, **options) -> ZoomRule | FixedZoom:
    """Build a zoom policy by name (one of :data:`ZOOM_NAMES`) with its visibility margins."""
    margins = margins or Margins()
    if name == "rule":
        return ZoomRule(margins, **options)
    if name == "fixed":
        if options:
            raise ConfigError(f"zoom policy 'fixed' takes no options (got {sorted(options)})")
        return FixedZoom(margins)
    raise ConfigError(f"unknown zoom policy {name!r}; allowed: {', '.join(ZOOM_NAMES)}")
