"""The contract of a feature space and the linearization every controller and estimator reads.

A space maps the pixel points p (n×3, homogeneous) to a feature vector s and gives its sensitivity
D = ∂s/∂p as an m×2n matrix (column 2j + c is ∂s/∂p_j[c], c ∈ {u, v}). Everything else follows once,
here, for every space: with ṗ_i = J_i v_c + (∂p_i/∂f) ḟ,

    ṡ = D ṗ = W(v) ε + J_R ω + s_f ḟ,

where, with c = (u0, v0), A = K[:2, :2] and d_i = p_i − c: K L_t(m_i) = [−A | d_i] (at unit inverse
depth) and ∂p_i/∂f = d_i / f. So W(v)[:, i] = D_i [−A | d_i] v, J_R = D · K L_R(m) and s_f = D d / f
(zero in the invariant spaces), and Ĵ(ε̂) = [D diag(ε̂ ⊗ 1₂) T | J_R] with T the stacked [−A | d_i].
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
        """(s, D) with D = ∂s/∂p of shape (m, 2n), column 2j + c for coordinate c of point j."""

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        """s̃ = s − s* (spaces with angles wrap them)."""
        return s - s_star

    def validate(self, p: np.ndarray, image: str) -> None:
        """Raise :class:`~zoomvs.errors.GeometryError` if ``p`` is degenerate for this space."""


@dataclass(slots=True)
class Linearization:
    """s and its first-order model at one image: ṡ = W(v) ε + J_R ω + s_f ḟ."""

    s: np.ndarray  #: features (m,)
    ds_dp: np.ndarray  #: D = ∂s/∂p (m, 2n)
    J_1: np.ndarray  #: (2n, 6): the pixel Jacobian at unit inverse depths, [T | KL_R]
    d: np.ndarray  #: (2n,) p − c = ∂p/∂ln f
    J_R: np.ndarray  #: rotational part D · KL_R (m, 3)
    s_f: np.ndarray  #: ∂s/∂f = D d / f (m,)

    @property
    def T(self) -> np.ndarray:
        """(2n, 3): rows 2i, 2i+1 are K L_t(m_i) at unit inverse depth, [−A | d_i]."""
        return self.J_1[:, :3]

    @property
    def KL_R(self) -> np.ndarray:
        """(2n, 3): rows 2i, 2i+1 are K L_R(m_i)."""
        return self.J_1[:, 3:]

    def pixel_jacobian(self, eps: np.ndarray) -> np.ndarray:
        """Stacked pixel Jacobians J_i = K L(m_i, ε_i) (2n×6): ṗ = J_p v_c (+ zoom)."""
        J_p = self.J_1.copy()
        J_p.reshape(len(eps), 2, 6)[:, :, :3] *= eps[:, None, None]
        return J_p

    def jacobian(self, eps: np.ndarray) -> np.ndarray:
        """Ĵ(ε) = D J_p(ε) (m×6), twist order (v, ω)."""
        return self.ds_dp.dot(self.pixel_jacobian(eps))

    def regressor(self, v: np.ndarray) -> np.ndarray:
        """W(v) (m×n), column i = D_i K L_t(m_i) v: the translational feature velocity is W(v) ε."""
        x = self.ds_dp * self.T.dot(v)
        return x[:, 0::2] + x[:, 1::2]


def linearize(space: FeatureSpace, p: np.ndarray, K: np.ndarray, f: float) -> Linearization:
    """Evaluate s and its model at pixel points p seen with intrinsics K = K(f) (zoom encoder)."""
    s, D = space.sensitivity(p)
    n = len(p)
    A = K[:2, :2]
    d = p[:, :2] - K[:2, 2]
    y = d[:, 1] / A[1, 1]
    x = (d[:, 0] - A[0, 1] * y) / A[0, 0]
    xy = x * y
    L_R = np.array((xy, -1.0 - x * x, y, 1.0 + y * y, -xy, -x)).reshape(2, 3 * n)  # rows of L_R(m_i): (u, v), (column, i)
    J_1 = np.empty((n, 2, 6))
    J_1[:, :, :2] = -A
    J_1[:, :, 2] = d
    J_1[:, :, 3:] = A.dot(L_R).reshape(2, 3, n).transpose(2, 0, 1)  # K L_R(m_i) = A L_R(m_i)
    J_1 = J_1.reshape(2 * n, 6)
    d = d.reshape(-1)
    return Linearization(s=s, ds_dp=D, J_1=J_1, d=d, J_R=D.dot(J_1[:, 3:]), s_f=D.dot(d) / f)
