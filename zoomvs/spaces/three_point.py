"""Three-point projective invariant space (the paper, eqs. 4–11; docs/method.md §4.2–§4.3).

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
from ..jit import njit

from ..errors import GeometryError
from .base import FeatureSpace, angle_last_error


def normalized_condition(points: np.ndarray) -> float:
    """Condition number of [p1 p2 p3] after Hartley normalization (centroid at 0, mean distance √2):
    1 for an equilateral triangle, ∞ for collinear points; scale-, translation- and rotation-free."""
    xy = points[:, :2] - points[:, :2].mean(axis=0)
    scale = np.sqrt(2.0) / max(np.linalg.norm(xy, axis=1).mean(), 1e-300)
    Q = np.vstack((xy.T * scale, np.ones(3)))
    sv = np.linalg.svd(Q, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


@njit(cache=True)
def _area(p: np.ndarray, i: int, j: int, k: int) -> float:
    """Δ(p_i, p_j, p_k) = (p_j − p_i) × (p_k − p_i), twice the signed area of the triangle."""
    return (p[j, 0] - p[i, 0]) * (p[k, 1] - p[i, 1]) - (p[k, 0] - p[i, 0]) * (p[j, 1] - p[i, 1])


def _area_reference(p: np.ndarray, i: int, j: int, k: int) -> float:
    """The plain form of :func:`_area`: the cross product of the two edges from p_i."""
    (a_u, a_v), (b_u, b_v) = (p[j, :2] - p[i, :2]).tolist(), (p[k, :2] - p[i, :2]).tolist()
    return a_u * b_v - b_u * a_v


@njit(cache=True)
def _sensitivity(p: np.ndarray, references: tuple[int, int, int], angle_weight: float,
                 with_angle: bool) -> tuple[np.ndarray, np.ndarray]:
    """(s, D) with s = (q_k) over the points k that are not references (in order), then w θ12 if
    ``with_angle``; q_k = Q⁻¹ p_k and D = ∂s/∂p from dq_k = Q⁻¹ (dp_k − Σ_j q_kj dp_rj) (dp's third entry
    is 0, so only Q⁻¹[:, :2] enters) and dθ12 = (Δu dΔv − Δv dΔu) / (Δu² + Δv²), Δ = p_r2 − p_r1.

    Q⁻¹ = adj(Q) / det Q in closed form: Q's third row is (1, 1, 1), so with (a, b, c) the references in
    cyclic order, Q⁻¹'s row a is (v_b − v_c, u_c − u_b, u_b v_c − u_c v_b) / det Q and q_k are the
    barycentric coordinates of p_k in the reference triangle, q_ka = Δ(p_k, p_b, p_c) / Δ(p_a, p_b, p_c)
    with Δ(x, y, z) = (y − x) × (z − x) (evaluated as such: differences of pixels, not of their products)."""
    n = p.shape[0]
    m = 3 * (n - 3)
    r = references
    det = _area(p, r[0], r[1], r[2])
    if det == 0.0:
        raise GeometryError("three-point space: the reference points are collinear (Q is singular)")
    Q_inv = np.empty((3, 2))  # its first two columns: dp's third entry is 0
    for a in range(3):
        b, c = r[(a + 1) % 3], r[(a + 2) % 3]
        Q_inv[a, 0], Q_inv[a, 1] = (p[b, 1] - p[c, 1]) / det, (p[c, 0] - p[b, 0]) / det
    s = np.empty(m + 1 if with_angle else m)
    D = np.zeros((len(s), 2 * n))
    row = 0
    for k in range(n):
        if k == r[0] or k == r[1] or k == r[2]:
            continue
        for a in range(3):
            s[row + a] = _area(p, k, r[(a + 1) % 3], r[(a + 2) % 3]) / det
        for a in range(3):
            for c in range(2):
                D[row + a, 2 * k + c] = Q_inv[a, c]
                for j in range(3):
                    D[row + a, 2 * r[j] + c] = -s[row + j] * Q_inv[a, c]
        row += 3
    if with_angle:
        r1, r2 = r[0], r[1]
        du, dv = p[r2, 0] - p[r1, 0], p[r2, 1] - p[r1, 1]
        s[m] = angle_weight * math.atan2(dv, du)
        w = angle_weight / (du * du + dv * dv)
        D[m, 2 * r1], D[m, 2 * r1 + 1], D[m, 2 * r2], D[m, 2 * r2 + 1] = w * dv, -w * du, -w * dv, w * du
    return s, D


def _sensitivity_reference(p: np.ndarray, references: tuple[int, int, int], angle_weight: float,
                           with_angle: bool) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`_sensitivity`, as the paper writes it (eqs. 4–11): Q⁻¹ by LAPACK, q_k = Q⁻¹ p_k
    and D = C ⊗ Q⁻¹[:, :2] with C_kj = δ_kj − q_k[j'] (reference j = r_j'); θ12 = atan2(Δv, Δu) and
    dθ12 = (Δu dΔv − Δv dΔu) / |Δ|²."""
    n, refs = len(p), list(references)
    others = [k for k in range(n) if k not in references]
    Q_inv = np.linalg.inv(p[refs].T)
    q = p[others].dot(Q_inv.T)
    C = np.eye(n)[others]
    C[:, refs] -= q
    s, D = q.ravel(), np.kron(C, Q_inv[:, :2])
    if not with_angle:
        return s, D
    (du, dv), (r1, r2) = (p[refs[1], :2] - p[refs[0], :2]).tolist(), refs[:2]
    row = np.zeros(2 * n)
    row[[2 * r1, 2 * r1 + 1, 2 * r2, 2 * r2 + 1]] = angle_weight * np.array((dv, -du, -dv, du)) / (du * du + dv * dv)
    return np.append(s, angle_weight * math.atan2(dv, du)), np.vstack((D, row))


class ThreePointSpace(FeatureSpace):
    """Parameters: ``references`` (three 0-based point indices), ``with_angle``, ``max_condition`` (of
    the normalized reference triangle, see :func:`normalized_condition`), ``angle_weight``."""

    min_points = 4  #: its three references and a point besides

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

    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        return self.sensitivity(p)[0]

    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        return _sensitivity(p, self.references, self.angle_weight, self.with_angle)

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        return angle_last_error(s, s_star, self.angle_weight) if self.with_angle else s - s_star
