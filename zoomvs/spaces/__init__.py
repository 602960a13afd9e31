"""Feature spaces: the K-invariant spaces of SPEC §3 and the pixel IBVS baseline."""

from __future__ import annotations

from ..errors import ConfigError
from .base import FeatureSpace, Linearization, linearize
from .moment import MomentSpace
from .pixel import PixelSpace
from .three_point import ThreePointSpace, normalized_condition

SPACE_NAMES = ("three-point", "three-point-angle", "moment", "pixel")


def make_space(name: str, references: tuple[int, int, int] = (0, 1, 2), **options) -> FeatureSpace:
    """Build a space by name: one of :data:`SPACE_NAMES`."""
    if name in ("three-point", "three-point-angle"):
        return ThreePointSpace(references, with_angle=name == "three-point-angle", **options)
    if options:
        raise ConfigError(f"feature space {name!r} takes no options (got {sorted(options)})")
    if name == "moment":
        return MomentSpace()
    if name == "pixel":
        return PixelSpace()
    raise ConfigError(f"unknown feature space {name!r}; allowed: {', '.join(SPACE_NAMES)}")


__all__ = ["FeatureSpace", "Linearization", "linearize", "make_space", "SPACE_NAMES", "MomentSpace",
           "PixelSpace", "ThreePointSpace", "normalized_condition"]
