"""Moment (Cholesky) invariant space (Malis 2004, the paper's ref. [12]; SPEC §3.2).

S = (1/n) Σ_i p_i p_iᵀ = K S_m Kᵀ. With the "reversed" Cholesky factor S = T Tᵀ, T upper triangular
with positive diagonal, T = K T_m, so q_i = T⁻¹ p_i = T_m⁻¹ m_i is free of K (skew and aspect included).
T's last row is (0, 0, 1): s stacks the first two entries of every q_i. Uses all points and observes
rotation about the optical axis.

Differential: dS = (1/n) Σ_j (dp_j p_jᵀ + p_j dp_jᵀ), Y = T⁻¹ dS T⁻ᵀ, X = T⁻¹ dT = upper triangle of Y
with its diagonal halved, dq_i = −X q_i + T⁻¹ dp_i.
"""

from __future__ import annotations

from functools import lru_cache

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
        q = p.dot(T_inv.T)  # n×3
        t = T_inv[:, :2]  # t_c = T⁻¹ e_c, c ∈ {u, v}
        # direction dp_j = e_c: Y = (t_c q_jᵀ + q_j t_cᵀ) / n; −X for the rows a ∈ {u, v} only, stored (j, c, a, b)
        neg_X = t[:2].T[None, :, :, None] * q[:, None, None, :] + q[:, None, :2, None] * t.T[None, :, None, :]
        neg_X *= _neg_upper_half_diag(n)
        # dq_i[a] = −Σ_b X[a, b] q_i[b] + δ_ij t_c[a]; computed as (j, c, a, i)
        D = neg_X.reshape(4 * n, 3).dot(q.T).reshape(n, 2, 2, n)
        diagonal = np.arange(n)
        D[diagonal, :, :, diagonal] += t[:2].T
        return q[:, :2].ravel(), D.transpose(3, 2, 0, 1).reshape(2 * n, 2 * n)


@lru_cache(maxsize=8)
def _neg_upper_half_diag(n: int) -> np.ndarray:
    """−(upper triangle of Y with its diagonal halved) / n as a factor on Y's rows u, v (2×3); read-only."""
    factor = -_UPPER_HALF_DIAG[:2] / n
    factor.flags.writeable = False
    return factor
