"""Feature spaces: the K-invariant spaces of docs/method.md §4 and the pixel IBVS baseline."""

from __future__ import annotations

from ..errors import ConfigError
from .base import FeatureSpace, Linearization, linearize
from .moment import MomentSpace, affine_weight
from .pixel import PixelSpace
from .three_point import ThreePointSpace, normalized_condition

SPACE_NAMES = ("three-point", "three-point-angle", "moment", "pixel")


def make_space(name: str, references: tuple[int, int, int] = (0, 1, 2), **options) -> FeatureSpace:
    """Build a space by name: one of :data:`SPACE_NAMES`. The three-point spaces take ``max_condition``
    and ``angle_weight``; the moment space takes ``with_angle`` (the orientation angle relative to the
    desired image, which resolves the half turn about the optical axis), ``angle_weight`` and
    ``reference`` (the desired image's pixel points, required with the angle)."""
    if name in ("three-point", "three-point-angle"):
        return ThreePointSpace(references, with_angle=name == "three-point-angle", **options)
    if name == "moment":
        unknown = sorted(set(options) - {"with_angle", "angle_weight", "reference", "affine_weight", "affine_gate"})
        if unknown:
            raise ConfigError(f"feature space 'moment' takes with_angle, angle_weight, reference, affine_weight, "
                              f"affine_gate (got {unknown})")
        return MomentSpace(**options)
    if options:
        raise ConfigError(f"feature space {name!r} takes no options (got {sorted(options)})")
    if name == "pixel":
        return PixelSpace()
    raise ConfigError(f"unknown feature space {name!r}; allowed: {', '.join(SPACE_NAMES)}")


__all__ = ["FeatureSpace", "Linearization", "linearize", "make_space", "SPACE_NAMES", "MomentSpace", "affine_weight",
           "PixelSpace", "ThreePointSpace", "normalized_condition"]
