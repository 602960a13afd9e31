"""Feature spaces on the visible subset of the target's points.

Points outside the image are not measured, so the controller's features are built from the visible
points only, each subset with its own desired features s*(p*[visible]). The moment and pixel spaces use
any subset as they are (with its orientation angle, the moment space takes the desired image's visible
points as the angle's reference). The three-point space keeps its reference triple while
all three references are visible; when one is lost it takes the visible triple that is best conditioned
in both the desired and the current image (smallest max(κ(p*), κ(p)) of the normalized triangle, see
:func:`~zoomvs.spaces.three_point.normalized_condition`).
"""

from __future__ import annotations

import itertools

import numpy as np

from ..errors import GeometryError
from .base import FeatureSpace
from .moment import MomentSpace
from .pixel import PixelSpace
from .three_point import ThreePointSpace, normalized_condition


def restrict(space: FeatureSpace, visible: np.ndarray, p_star: np.ndarray, p: np.ndarray,
             current: tuple[int, ...] | None = None) -> FeatureSpace:
    """The space on the points ``visible`` (ascending indices into the target), for the desired image
    p* and the current image p (both of every point; only the visible rows of p are read). A three-point
    space keeps the ``current`` references (target indices) while they are visible, else its own, else
    takes the best visible triple. Raises GeometryError if fewer than the space's ``min_points`` are
    visible or no visible triple is well conditioned."""
    if len(visible) < space.min_points:
        seen = f"{len(visible)} point is" if len(visible) == 1 else f"{len(visible)} points are"
        raise GeometryError(f"{space.name} space: only {seen} visible "
                            f"(it needs {space.min_points})")
    if isinstance(space, MomentSpace):
        if not space.with_angle:
            return MomentSpace()
        return MomentSpace(True, space.angle_weight, reference=p_star[visible], affine_weight=space.affine_weight,
                           affine_gate=space.affine_gate)
    if isinstance(space, PixelSpace):
        return PixelSpace()
    assert isinstance(space, ThreePointSpace), f"no visible-subset rule for the {space.name} space"
    position = {int(point): i for i, point in enumerate(visible)}

    def rows(triple: tuple[int, ...]) -> tuple[int, int, int]:
        """A triple of target indices as indices into the visible points."""
        a, b, c = triple
        return position[a], position[b], position[c]

    kept = next((refs for refs in (current, space.references) if refs and all(r in position for r in refs)), None)
    if kept is not None:
        references = rows(kept)
    else:
        def worst(triple: tuple[int, ...]) -> float:
            rows = list(triple)
            return max(normalized_condition(p_star[rows]), normalized_condition(p[rows]))

        best = min(itertools.combinations(visible.tolist(), 3), key=worst)
        if not worst(best) <= space.max_condition:
            raise GeometryError(f"three-point space: no visible triple of points is well conditioned "
                                f"(best condition number {worst(best):.3g} > {space.max_condition:g})")
        references = rows(best)
    return ThreePointSpace(references, with_angle=space.with_angle, max_condition=space.max_condition,
                           angle_weight=space.angle_weight)
