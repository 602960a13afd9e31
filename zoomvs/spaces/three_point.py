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
from numba import njit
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


@njit(cache=True)
def _coordinates(p: np.ndarray, references: tuple[int, int, int], Q_inv: np.ndarray, extra: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, D) with s = (q_k) over the points k that are not references (in order), q_k = Q⁻¹ p_k, and
    D = ∂s/∂p from dq_k = Q⁻¹ (dp_k − Σ_j q_kj dp_rj) (dp's third entry is 0, so only Q⁻¹[:, :2] enters);
    ``extra`` rows (zero) are left after them."""
    n = p.shape[0]
    m = 3 * (n - 3)
    s = np.empty(m + extra)
    D = np.zeros((m + extra, 2 * n))
    row = 0
    for k in range(n):
        if k == references[0] or k == references[1] or k == references[2]:
            continue
        for a in range(3):
            s[row + a] = Q_inv[a, 0] * p[k, 0] + Q_inv[a, 1] * p[k, 1] + Q_inv[a, 2] * p[k, 2]
        for a in range(3):
            for c in range(2):
                D[row + a, 2 * k + c] = Q_inv[a, c]
                for j in range(3):
                    D[row + a, 2 * references[j] + c] = -s[row + j] * Q_inv[a, c]
        row += 3
    return s, D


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

    def validate(self, p: np.ndarray, image: str) -> None:
        if max(self.references) >= len(p):
            raise GeometryError(f"three-point space: reference index {max(self.references) + 1} but the target has {len(p)} points")
        cond = normalized_condition(p[list(self.references)])
        if not cond <= self.max_condition:
            a, b, c = (r + 1 for r in self.references)
            raise GeometryError(
                f"reference points {a}, {b}, {c} are collinear or nearly so in the {image} image "
                f"(condition number {cond:.3g} > {self.max_condition:g}); choose other reference points")

    def _angle(self, p: np.ndarray) -> tuple[float, float, float]:
        """(θ12, Δu, Δv) of the segment p_r1 → p_r2."""
        (u1, v1, _), (u2, v2, _) = p[self.references[0]].tolist(), p[self.references[1]].tolist()
        du, dv = u2 - u1, v2 - v1
        return math.atan2(dv, du), du, dv

    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        return self.sensitivity(p)[0]

    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        s, D = _coordinates(p, self.references, _inverse(p[list(self.references)].T), int(self.with_angle))
        if not self.with_angle:
            return s, D
        # θ12 = atan2(Δv, Δu): dθ12 = (Δu dΔv − Δv dΔu) / (Δu² + Δv²), Δ = p_r2 − p_r1
        theta, du, dv = self._angle(p)
        s[-1] = self.angle_weight * theta
        w = self.angle_weight / (du * du + dv * dv)
        r1, r2 = 2 * self.references[0], 2 * self.references[1]
        D[-1, r1], D[-1, r1 + 1], D[-1, r2], D[-1, r2 + 1] = w * dv, -w * du, -w * dv, w * du
        return s, D

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        return angle_last_error(s, s_star, self.angle_weight) if self.with_angle else s - s_star
