"""Three-point projective invariant space (the paper, eqs. 4–11; SPEC §3.1).

Q = [p_r1 p_r2 p_r3] from three reference points, q_i = Q⁻¹ p_i = M⁻¹ m_i. Q's third row is (1, 1, 1),
so Σ_j q_ji = 1 and the references map to e1, e2, e3; s stacks the three entries of q_i of every other
point. dq_i = Q⁻¹ (dp_i − Σ_j q_ji dp_rj).

q is unchanged by any affine image map, a rotation about the optical axis included: the ω_z column of
its Jacobian is identically zero (the "literal" variant). ``with_angle`` appends the image angle
θ12 = atan2(v2 − v1, u2 − u1) of the segment p_r1 → p_r2, which observes that rotation and is invariant
to zoom (not to aspect-ratio or skew changes); its error is wrapped to (−π, π].
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from ..errors import GeometryError
from .base import FeatureSpace, angle_last_error

_EYE3 = np.eye(3)


def normalized_condition(points: np.ndarray) -> float:
    """Condition number of [p1 p2 p3] after Hartley normalization (centroid at 0, mean distance √2):
    1 for an equilateral triangle, ∞ for collinear points; scale-, translation- and rotation-free."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    scale = np.sqrt(2.0) / max(np.linalg.norm(xy, axis=1).mean(), 1e-300)
    Q = np.vstack((xy.T * scale, np.ones(3)))
    sv = np.linalg.svd(Q, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def _inverse(Q: np.ndarray) -> np.ndarray:
    """Q⁻¹ through LAPACK directly (numpy's wrapper costs more than the 3×3 solve)."""
    _, _, Q_inv, info = lapack.dgesv(Q, _EYE3)
    if info != 0:
        raise GeometryError("three-point space: the reference points are collinear (Q is singular)")
    return Q_inv


def _index(indices: np.ndarray) -> slice | np.ndarray:
    """A slice for consecutive ascending indices (indexing with it gives a view), else the indices."""
    start = int(indices[0])
    return slice(start, start + len(indices)) if np.array_equal(indices, np.arange(start, start + len(indices))) else indices


class ThreePointSpace(FeatureSpace):
    """Parameters: ``references`` (three 0-based point indices), ``with_angle``, ``max_condition`` (of
    the normalized reference triangle, see :func:`normalized_condition`), ``angle_weight``."""

    def __init__(self, references: tuple[int, int, int] = (0, 1, 2), with_angle: bool = False,
                 max_condition: float = 100.0, angle_weight: float = 1.0) -> None:
        if len(set(references)) != 3:
            raise GeometryError(f"three-point space: the references must be three distinct points (got "
                                f"{', '.join(str(i + 1) for i in references)})")
        self.references = tuple(int(r) for r in references)
        self.with_angle = with_angle
        self.max_condition = max_condition
        self.angle_weight = angle_weight
        self.name = "three-point-angle" if with_angle else "three-point"
        self._layout_cache: tuple[int, np.ndarray, np.ndarray, np.ndarray] | None = None

    def validate(self, p: np.ndarray, image: str) -> None:
        if max(self.references) >= len(p):
            raise GeometryError(f"three-point space: reference index {max(self.references) + 1} but the target has {len(p)} points")
        cond = normalized_condition(p[list(self.references)])
        if not cond <= self.max_condition:
            a, b, c = (r + 1 for r in self.references)
            raise GeometryError(
                f"reference points {a}, {b}, {c} are collinear or nearly so in the {image} image "
                f"(condition number {cond:.3g} > {self.max_condition:g}); choose other reference points")

    def _layout(self, n: int) -> tuple:
        """For n points: (reference index, other index, C₁, R, E). The indices are slices when the points
        are consecutive (views, not copies). C₁ (n_o×2n) holds the δ_ij entries of C with every column
        doubled (for u and v); q_jᵀ R adds the reference columns; Q⁻¹[:, :2] E repeats Q⁻¹[:, :2] per point."""
        if self._layout_cache is None or self._layout_cache[0] != n:
            refs = np.array(self.references)
            others = np.setdiff1d(np.arange(n), refs)
            C1 = np.zeros((len(others), n, 2))
            C1[np.arange(len(others)), others] = 1.0
            R = np.zeros((3, n, 2))
            R[np.arange(3), refs] = 1.0
            E = np.tile(np.eye(2), n)
            self._layout_cache = (n, _index(refs), _index(others), C1.reshape(len(others), 2 * n), R.reshape(3, 2 * n), E)
        return self._layout_cache[1:]

    def _angle(self, p: np.ndarray) -> tuple[float, float, float]:
        """(θ12, Δu, Δv) of the segment p_r1 → p_r2."""
        (u1, v1, _), (u2, v2, _) = p[self.references[0]].tolist(), p[self.references[1]].tolist()
        du, dv = u2 - u1, v2 - v1
        return math.atan2(dv, du), du, dv

    def _coordinates(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
        """(s with its angle entry still to fill, Q⁻¹, the q_k of the other points as rows of s, layout)."""
        layout = self._layout(len(p))
        refs, others, C1 = layout[:3]
        Qinv = _inverse(p[refs].T)
        s = np.empty(3 * len(C1) + self.with_angle)
        q = p[others].dot(Qinv.T, out=s[:3 * len(C1)].reshape(len(C1), 3))  # row k: q of point others[k]
        return s, Qinv, q, layout

    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        s = self._coordinates(p)[0]
        if self.with_angle:
            s[-1] = self.angle_weight * self._angle(p)[0]
        return s

    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        n = len(p)
        s, Qinv, q, (_, _, C1, R, E) = self._coordinates(p)
        n_o = len(C1)
        # dq_k = Q⁻¹[:, :2] Σ_j C_kj dp_j with C_kj = δ_kj − q_jk (j a reference): D = C ⊗ Q⁻¹[:, :2]
        D = np.empty((len(s), 2 * n))
        np.multiply((C1 - q.dot(R))[:, None, :], Qinv[:, :2].dot(E), out=D[:3 * n_o].reshape(n_o, 3, 2 * n))
        if not self.with_angle:
            return s, D
        theta, du, dv = self._angle(p)
        s[-1] = self.angle_weight * theta
        w = self.angle_weight / (du * du + dv * dv)
        D[-1] = 0.0
        r0, r1 = 2 * self.references[0], 2 * self.references[1]
        D[-1, r1], D[-1, r1 + 1], D[-1, r0], D[-1, r0 + 1] = -w * dv, w * du, w * dv, -w * du
        return s, D

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        return angle_last_error(s, s_star, self.angle_weight) if self.with_angle else s - s_star
