"""The contract of a feature space and the linearization every controller and estimator reads.

A space maps the pixel points p (n×3, homogeneous) to a feature vector s and gives its sensitivity
D = ∂s/∂p as an m×2n matrix (column 2j + c is ∂s/∂p_j[c], c ∈ {u, v}). Everything else follows once,
here, for every space: with ṗ_i = J_i v_c + (∂p_i/∂f) ḟ and J_i = K L(m_i, ε_i) (docs/method.md §2.2,
:func:`~zoomvs.camera.pixel_jacobians`),

    ṡ = D ṗ = W(v) ε + J_R ω + s_f ḟ,

where, with c = (u0, v0), A = K[:2, :2] and d_i = p_i − c: K L_t(m_i) = [−A | d_i] (at unit inverse
depth) and ∂p_i/∂f = d_i / f. So W(v)[:, i] = D_i [−A | d_i] v, J_R = D · K L_R(m) and s_f = D d / f
(zero in the invariant spaces; a space that also reads K̂(f) adds its ∂s/∂f at fixed p), and
Ĵ(ε̂) = [D diag(ε̂ ⊗ 1₂) T | J_R] with T the stacked [−A | d_i].
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from ..jit import njit

from ..camera import feature_jacobian, first_order_model


class FeatureSpace(ABC):
    """Features s(p) built from one image, with their pixel sensitivity ∂s/∂p."""

    #: short name used in experiment files and reports
    name: str = ""
    #: True if s does not depend on the intrinsics K (docs/method.md §3)
    invariant: bool = True
    #: the fewest visible points the space can servo on (each space sets it)
    min_points: int

    @abstractmethod
    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        """s(p), shape (m,); ``K`` = K̂(f̂), read only by spaces that :attr:`uses_intrinsics`."""

    @abstractmethod
    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(s, D) with D = ∂s/∂p (at fixed K) of shape (m, 2n), column 2j + c for coordinate c of point j."""

    @property
    def uses_intrinsics(self) -> bool:
        """True if s reads K̂(f̂) besides the pixels (then its desired features need K̂(f̂*))."""
        return False

    def zoom_derivative(self, s: np.ndarray, f: float) -> np.ndarray | None:
        """∂s/∂f at fixed pixels, through K̂(f) (None: s reads the pixels only)."""
        return None

    def needs_desired_zoom(self, s_tilde: np.ndarray) -> bool:
        """True if, at the error s̃, the servo reads features that a wrong K̂ biases unless f = f* (the
        zoom policy then returns the lens to the desired image's f̂*)."""
        return False

    def task_weights(self, s_tilde: np.ndarray) -> np.ndarray | None:
        """Row weights G of the servo task at the error s̃ (the controllers track G ṡ = −λ G s̃ with G Ĵ;
        None: G = I). A metric of the task, not a feature: s, Ĵ and the depth law do not change."""
        return None

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        """s̃ = s − s* (spaces with angles wrap them)."""
        return s - s_star

    def validate(self, p: np.ndarray, image: str) -> None:
        """Raise :class:`~zoomvs.errors.GeometryError` if ``p`` is degenerate for this space."""


@njit(cache=True)
def angle_last_error(s: np.ndarray, s_star: np.ndarray, weight: float) -> np.ndarray:
    """s − s* whose last entry is an angle times ``weight``, wrapped to w·(−π, π]."""
    m = len(s)
    e = np.empty(m)
    for i in range(m):
        e[i] = s[i] - s_star[i]
    e[m - 1] = weight * (math.pi - (math.pi - e[m - 1] / weight) % (2 * math.pi))
    return e


def angle_last_error_reference(s: np.ndarray, s_star: np.ndarray, weight: float) -> np.ndarray:
    """The plain form of :func:`angle_last_error`."""
    e = s - s_star
    e[-1] = weight * (np.pi - (np.pi - e[-1] / weight) % (2 * np.pi))
    return e


@dataclass(slots=True)
class Linearization:
    """s and its first-order model at one image: ṡ = W(v) ε + J_R ω + s_f ḟ."""

    s: np.ndarray  #: features (m,)
    ds_dp: np.ndarray  #: D = ∂s/∂p (m, 2n)
    J_1: np.ndarray  #: (2n, 6): the pixel Jacobians at unit inverse depths, rows 2i, 2i + 1 = K L(m_i, 1)
    d: np.ndarray  #: (2n,) p − c = ∂p/∂ln f
    J_R: np.ndarray  #: rotational part D · K L_R (m, 3)
    s_f: np.ndarray  #: ∂s/∂f = D d / f (m,)
    p: np.ndarray  #: the pixel points (n, 3)
    K: np.ndarray  #: the intrinsics K(f) they are read with

    def jacobian(self, eps: np.ndarray) -> np.ndarray:
        """Ĵ(ε) = D J_p(ε) (m×6), twist order (v, ω)."""
        return feature_jacobian(self.J_1, eps, self.ds_dp)[1]

    def jacobians(self, eps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(J_p(ε), Ĵ(ε) = D J_p(ε)): the pixel Jacobians and the feature Jacobian (m×6)."""
        return feature_jacobian(self.J_1, eps, self.ds_dp)

    def regressor(self, v: np.ndarray) -> np.ndarray:
        """W(v) (m×n), column i = D_i K L_t(m_i) v: the translational feature velocity is W(v) ε."""
        return depth_regressor(self.ds_dp, self.J_1, v)


@njit(cache=True)
def depth_regressor(D: np.ndarray, J_1: np.ndarray, v: np.ndarray) -> np.ndarray:
    """W(v) (m×n) from D (m×2n) and the unit-depth pixel Jacobians J_1 (2n×6): column i is D_i T_i v,
    D_i = D[:, 2i:2i + 2] and T_i = J_1[2i:2i + 2, :3] = K L_t(m_i, 1)."""
    W = np.empty((D.shape[0], J_1.shape[0] // 2))
    for i in range(W.shape[1]):
        t_u = J_1[2 * i, 0] * v[0] + J_1[2 * i, 1] * v[1] + J_1[2 * i, 2] * v[2]
        t_v = J_1[2 * i + 1, 0] * v[0] + J_1[2 * i + 1, 1] * v[1] + J_1[2 * i + 1, 2] * v[2]
        for a in range(D.shape[0]):
            W[a, i] = D[a, 2 * i] * t_u + D[a, 2 * i + 1] * t_v
    return W


def depth_regressor_reference(D: np.ndarray, J_1: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The plain form of :func:`depth_regressor`: D ∘ (T v) summed over each point's two columns."""
    x = D * J_1[:, :3].dot(v)
    return x[:, 0::2] + x[:, 1::2]


def linearize(space: FeatureSpace, p: np.ndarray, K: np.ndarray, f: float) -> Linearization:
    """Evaluate s and its model at pixel points p seen with intrinsics K = K(f) (zoom encoder). A space
    that reads K̂(f) adds its own ∂s/∂f at fixed p to s_f."""
    s, D = space.sensitivity(p, K)
    J_1, d, s_f, J_R = first_order_model(p, K, D, f)
    explicit = space.zoom_derivative(s, f)
    if explicit is not None:
        s_f += explicit
    return Linearization(s=s, ds_dp=D, J_1=J_1, d=d, J_R=J_R, s_f=s_f, p=p, K=K)
