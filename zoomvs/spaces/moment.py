"""Moment (Cholesky) invariant space (Malis 2004, the paper's ref. [12]; SPEC §3.2).

S = (1/n) Σ_i p_i p_iᵀ = K S_m Kᵀ. With the "reversed" Cholesky factor S = T Tᵀ, T upper triangular
with positive diagonal, T = K T_m, so q_i = T⁻¹ p_i = T_m⁻¹ m_i is free of K (skew and aspect included).
T's last row is (0, 0, 1): s stacks the first two entries of every q_i. Uses all points and observes
rotation about the optical axis.

Differential: dS = (1/n) Σ_j (dp_j p_jᵀ + p_j dp_jᵀ), Y = T⁻¹ dS T⁻ᵀ, X = T⁻¹ dT = upper triangle of Y
with its diagonal halved, dq_i = −X q_i + T⁻¹ dp_i.
"""

from __future__ import annotations

import numpy as np

from ..errors import GeometryError
from .base import FeatureSpace

_UPPER_HALF_DIAG = np.triu(np.ones((3, 3))) - 0.5 * np.eye(3)


def reversed_cholesky(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, T⁻¹) with S = T Tᵀ, T upper triangular with positive diagonal and S[2, 2] = 1, so that
    T = [[a, b, c], [0, d, e], [0, 0, 1]] (closed form: this runs every control step)."""
    (s00, s01, s02), (_, s11, s12), _ = S.tolist()
    c, e = s02, s12
    dd = s11 - e * e
    if dd <= 0:
        raise GeometryError("moment space: the image points are collinear (their moment matrix is singular)")
    d = dd ** 0.5
    b = (s01 - c * e) / d
    aa = s00 - b * b - c * c
    if aa <= 1e-12 * s00:
        raise GeometryError("moment space: the image points are collinear (their moment matrix is singular)")
    a = aa ** 0.5
    T = np.array(((a, b, c), (0.0, d, e), (0.0, 0.0, 1.0)))
    T_inv = np.array(((1.0 / a, -b / (a * d), (b * e - c * d) / (a * d)), (0.0, 1.0 / d, -e / d), (0.0, 0.0, 1.0)))
    return T, T_inv


class MomentSpace(FeatureSpace):
    name = "moment"

    def validate(self, p: np.ndarray, image: str) -> None:
        if len(p) < 3:
            raise GeometryError(f"moment space: needs at least 3 points in the {image} image (got {len(p)})")
        reversed_cholesky(p.T @ p / len(p))

    def features(self, p: np.ndarray) -> np.ndarray:
        _, T_inv = reversed_cholesky(p.T @ p / len(p))
        return (p @ T_inv[:2].T).ravel()

    def sensitivity(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(p)
        _, T_inv = reversed_cholesky(p.T @ p / n)
        q = p @ T_inv.T  # n×3
        t = T_inv[:, :2]  # t_c = T⁻¹ e_c, c ∈ {u, v}
        # direction dp_j = e_c: Y = (t_c q_jᵀ + q_j t_cᵀ) / n, stored (j, c, a, b)
        Y = t.T[None, :, :, None] * q[:, None, None, :]
        X = (Y + Y.transpose(0, 1, 3, 2)) * (_UPPER_HALF_DIAG / n)
        # dq_i[a] = −Σ_b X[a, b] q_i[b] + δ_ij t_c[a], for a ∈ {u, v}; computed as (j, c, a, i)
        D = -(X[:, :, :2, :].reshape(4 * n, 3) @ q.T).reshape(n, 2, 2, n)
        diagonal = np.arange(n)
        D[diagonal, :, :, diagonal] += t[:2].T
        return q[:, :2].ravel(), D.transpose(3, 2, 0, 1).reshape(2 * n, 2 * n)
