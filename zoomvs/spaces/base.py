"""The contract of a feature space and the linearization every controller and estimator reads.

A space maps the pixel points p (n×3, homogeneous) to a feature vector s and gives its sensitivity
∂s/∂p (m×n×2). Everything else follows once, here, for every space: with ṗ_i = J_i v_c + (∂p_i/∂f) ḟ,

    ṡ = Σ_i ∂s/∂p_i ṗ_i = W(v) ε + J_R ω + s_f ḟ,

where W(v)[:, i] = ∂s/∂p_i · K L_t(m_i) v is linear in v and free of depth, J_R = Σ_i ∂s/∂p_i K L_R(m_i)
and s_f = Σ_i ∂s/∂p_i ∂p_i/∂f (zero in the invariant spaces). So Ĵ(ε̂) = [W-part(ε̂) | J_R].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np



class FeatureSpace(ABC):
    """Features s(p) built from one image, with their pixel sensitivity ∂s/∂p."""

    #: short name used in experiment files and reports
    name: str = ""
    #: True if s does not depend on the intrinsics K (SPEC §3)
    invariant: bool = True

    @abstractmethod
    def features(self, p: np.ndarray) -> np.ndarray:
        """s(p), shape (m,)."""

    @abstractmethod
    def sensitivity(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, ∂s/∂p) with ∂s/∂p of shape (m, n, 2), from one factorization."""

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        """s̃ = s − s* (spaces with angles wrap them)."""
        return s - s_star

    def validate(self, p: np.ndarray, image: str) -> None:
        """Raise :class:`~zoomvs.errors.GeometryError` if ``p`` is degenerate for this space."""


@dataclass(slots=True)
class Linearization:
    """s and its first-order model at one image: ṡ = W(v) ε + J_R ω + s_f ḟ.

    With c = (u0, v0), A = K[:2, :2] and d_i = p_i − c: K L_t(m_i) = [−A | d_i] and ∂p_i/∂f = d_i / f.
    """

    s: np.ndarray  #: features (m,)
    ds_dp: np.ndarray  #: D = ∂s/∂p (m, n, 2)
    A: np.ndarray  #: K[:2, :2]
    h: np.ndarray  #: (m, n): column i is D_i d_i
    J_R: np.ndarray  #: rotational part (m, 3)
    s_f: np.ndarray  #: ∂s/∂f (m,)

    def jacobian(self, eps: np.ndarray) -> np.ndarray:
        """Ĵ(ε) (m×6), twist order (v, ω): translational columns [−(Σ_i ε_i D_i) A | h ε]."""
        J = np.empty((len(self.s), 6))
        J[:, :2] = -(self.ds_dp.transpose(0, 2, 1) @ eps) @ self.A
        J[:, 2] = self.h @ eps
        J[:, 3:] = self.J_R
        return J

    def regressor(self, v: np.ndarray) -> np.ndarray:
        """W(v) (m×n), column i = D_i K L_t(m_i) v: the translational feature velocity is W(v) ε."""
        return self.h * v[2] - self.ds_dp @ (self.A @ v[:2])


def linearize(space: FeatureSpace, p: np.ndarray, K: np.ndarray, f: float) -> Linearization:
    """Evaluate s and its model at pixel points p seen with intrinsics K = K(f) (zoom encoder)."""
    s, D = space.sensitivity(p)
    m, n = D.shape[:2]
    A = K[:2, :2]
    d = p[:, :2] - K[:2, 2]
    h = D[:, :, 0] * d[:, 0] + D[:, :, 1] * d[:, 1]
    y = d[:, 1] / A[1, 1]
    x = (d[:, 0] - A[0, 1] * y) / A[0, 0]
    xy = x * y
    # K L_R(m_i): rows u = A00 L_R,u + A01 L_R,v and v = A11 L_R,v, stacked (n, 2, 3)
    Lu, Lv = np.array((xy, -1.0 - x * x, y)), np.array((1.0 + y * y, -xy, -x))
    KL_R = np.array((A[0, 0] * Lu + A[0, 1] * Lv, A[1, 1] * Lv)).transpose(2, 0, 1).reshape(2 * n, 3)
    return Linearization(s=s, ds_dp=D, A=A, h=h, J_R=D.reshape(m, 2 * n) @ KL_R, s_f=h.sum(axis=1) / f)
