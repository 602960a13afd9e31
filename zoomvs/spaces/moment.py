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

_EXCHANGE = np.eye(3)[::-1]
_UPPER_HALF_DIAG = np.triu(np.ones((3, 3))) - 0.5 * np.eye(3)


class MomentSpace(FeatureSpace):
    name = "moment"

    def _factor(self, p: np.ndarray) -> np.ndarray:
        S = p.T @ p / len(p)
        try:
            L = np.linalg.cholesky(_EXCHANGE @ S @ _EXCHANGE)
        except np.linalg.LinAlgError:
            raise GeometryError("moment space: the image points are collinear (their moment matrix is singular)") from None
        return _EXCHANGE @ L @ _EXCHANGE  # upper triangular, S = T Tᵀ

    def validate(self, p: np.ndarray, image: str) -> None:
        if len(p) < 3:
            raise GeometryError(f"moment space: needs at least 3 points in the {image} image (got {len(p)})")
        self._factor(p)

    def features(self, p: np.ndarray) -> np.ndarray:
        T = self._factor(p)
        return np.linalg.solve(T, p.T)[:2].T.ravel()

    def sensitivity(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(p)
        Tinv = np.linalg.inv(self._factor(p))
        q = p @ Tinv.T  # n×3
        t = Tinv[:, :2]  # t_c = T⁻¹ e_c, c ∈ {u, v}
        # Y for the direction dp_j = e_c: (t_c q_jᵀ + q_j t_cᵀ) / n, shape (n, 2, 3, 3)
        Y = np.einsum("ac,jb->jcab", t, q)
        Y = (Y + Y.transpose(0, 1, 3, 2)) / n
        X = Y * _UPPER_HALF_DIAG
        D = -np.einsum("jcab,ib->iajc", X[:, :, :2, :], q)  # (n, 2, n, 2): rows (i, a), columns (j, c)
        D[np.arange(n), :, np.arange(n), :] += t[:2]
        return q[:, :2].ravel(), D.reshape(2 * n, n, 2)
