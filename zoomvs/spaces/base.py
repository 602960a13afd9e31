"""The contract of a feature space and the linearization every controller and estimator reads.

A space maps the pixel points p (n×3, homogeneous) to a feature vector s and gives its sensitivity
D = ∂s/∂p as an m×2n matrix (column 2j + c is ∂s/∂p_j[c], c ∈ {u, v}). Everything else follows once,
here, for every space: with ṗ_i = J_i v_c + (∂p_i/∂f) ḟ,

    ṡ = D ṗ = W(v) ε + J_R ω + s_f ḟ,

where, with c = (u0, v0), A = K[:2, :2] and d_i = p_i − c: K L_t(m_i) = [−A | d_i] (at unit inverse
depth) and ∂p_i/∂f = d_i / f. So W(v)[:, i] = D_i [−A | d_i] v, J_R = D · K L_R(m) and s_f = D d / f
(zero in the invariant spaces; a space that also reads K̂(f) adds its ∂s/∂f at fixed p), and
Ĵ(ε̂) = [D diag(ε̂ ⊗ 1₂) T | J_R] with T the stacked [−A | d_i].
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from functools import lru_cache

import numpy as np



class FeatureSpace(ABC):
    """Features s(p) built from one image, with their pixel sensitivity ∂s/∂p."""

    #: short name used in experiment files and reports
    name: str = ""
    #: True if s does not depend on the intrinsics K (SPEC §3)
    invariant: bool = True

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


def angle_last_error(s: np.ndarray, s_star: np.ndarray, weight: float) -> np.ndarray:
    """s − s* whose last entry is an angle times ``weight``, wrapped to w·(−π, π]."""
    e = s - s_star
    e[-1] = weight * (np.pi - (np.pi - float(e[-1]) / weight) % (2 * np.pi))
    return e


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


def _rotation_rows() -> np.ndarray:
    """M (6×9) with L_R(m) = [[xy, −1 − x², y], [1 + y², −xy, −x]] = M (g ⊗ g), g = (1, x, y), rows ordered
    (u, v) × (ω_x, ω_y, ω_z). Every entry combines at most two products with coefficients ±1, so the matrix
    product rounds exactly as the elementwise formulas do."""
    M = np.zeros((2, 3, 3, 3))
    one, x, y = range(3)
    M[0, 0, x, y] = M[0, 2, one, y] = M[1, 0, one, one] = M[1, 0, y, y] = 1.0
    M[0, 1, one, one] = M[0, 1, x, x] = M[1, 1, x, y] = M[1, 2, one, x] = -1.0
    return M.reshape(6, 9)


_ROTATION_ROWS = _rotation_rows()


@lru_cache(maxsize=8)
def _unit_rows(a00: float, a01: float, a11: float, u0: float, v0: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """For A = [[a00, a01], [0, a11]] and c = (u0, v0): [T | KL_R] (n, 2, 6) with only T's constant −A set,
    and c; read-only (they change only with f)."""
    rows = np.zeros((n, 2, 6))
    rows[:, 0, :2] = -a00, -a01
    rows[:, 1, 1] = -a11
    center = np.array((u0, v0))
    rows.flags.writeable = center.flags.writeable = False
    return rows, center


def linearize(space: FeatureSpace, p: np.ndarray, K: np.ndarray, f: float) -> Linearization:
    """Evaluate s and its model at pixel points p seen with intrinsics K = K(f) (zoom encoder). A space
    that reads K̂(f) adds its own ∂s/∂f at fixed p to s_f."""
    s, D = space.sensitivity(p, K)
    n = len(p)
    (a00, a01, u0), (_, a11, v0) = K[:2].tolist()
    rows, center = _unit_rows(a00, a01, a11, u0, v0, n)
    J_1 = rows.copy()
    d = np.subtract(p[:, :2], center, out=J_1[:, :, 2])
    g = np.empty((3, n))  # (1, x_i, y_i) with m_i = A⁻¹ d_i
    g[0] = 1.0
    y = np.divide(d[:, 1], a11, out=g[2])
    np.subtract(d[:, 0], a01 * y, out=g[1])
    g[1] /= a00
    L_R = _ROTATION_ROWS.dot((g[:, None, :] * g[None, :, :]).reshape(9, n)).reshape(2, 3 * n)  # (u, v), (ω, i)
    J_1[:, :, 3:] = K[:2, :2].dot(L_R).reshape(2, 3, n).transpose(2, 0, 1)  # K L_R(m_i) = A L_R(m_i)
    J_1 = J_1.reshape(2 * n, 6)
    d = J_1[:, 2]
    s_f = D.dot(d) / f
    explicit = space.zoom_derivative(s, f)
    if explicit is not None:
        s_f += explicit
    return Linearization(s=s, ds_dp=D, J_1=J_1, d=d, J_R=D.dot(J_1[:, 3:]), s_f=s_f)
