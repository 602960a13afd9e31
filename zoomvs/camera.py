"""Pinhole zoom camera: intrinsics K(f), projection, pixel Jacobians (docs/method.md §1–§2).

Conventions: camera frame x right, y down, z along the optical axis; normalized point m = P_C / Z,
inverse depth ε = 1/Z, pixel point p = K m. Twists v_c = (v, ω) are expressed in the camera frame.

The compiled kernels that build on :func:`pixel_jacobians` (the linearization's first-order model and
the feature Jacobian Ĵ = D J_p) live here with it. Each kernel ``k`` has its plain numpy form
``k_reference`` beside it (tests/test_kernels.py holds them equal).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError, GeometryError
from .jit import njit


@dataclass(frozen=True)
class ZoomCamera:
    """Intrinsics of eq. (3) with a variable focal length f (m).

    K(f) = [[f ku, −f ku cot θ, u0], [0, f kv / sin θ, v0], [0, 0, 1]]; the image is ``width`` ×
    ``height`` pixels and the lens reaches f ∈ ``f_range``.
    """

    ku: float = 20000.0
    kv: float = 20000.0
    u0: float = 256.0
    v0: float = 256.0
    theta: float = np.pi / 2
    width: float = 512.0
    height: float = 512.0
    f_range: tuple[float, float] = (0.005, 0.05)

    def __post_init__(self) -> None:
        if not (self.ku > 0 and self.kv > 0):
            raise ConfigError(f"camera: ku and kv must be positive (got ku={self.ku}, kv={self.kv})")
        if not 0 < self.theta < np.pi:
            raise ConfigError(f"camera: the axis angle theta_deg must be in (0, 180)° (got {np.rad2deg(self.theta):g}°)")
        if not (self.width > 0 and self.height > 0):
            raise ConfigError(f"camera: the image_size must be positive (got {self.width:g}×{self.height:g})")
        lo, hi = self.f_range
        if not 0 < lo < hi:
            raise ConfigError(f"camera: the lens range f_range_mm must satisfy 0 < min < max (got [{lo * 1e3:g}, {hi * 1e3:g}] mm)")

    def check_focal_length(self, f: float, what: str = "f") -> float:
        """Return ``f`` if it lies in the lens range, else raise :class:`ConfigError`."""
        lo, hi = self.f_range
        if not lo <= f <= hi:
            raise ConfigError(f"{what} = {f * 1e3:g} mm is outside the lens range [{lo * 1e3:g}, {hi * 1e3:g}] mm")
        return f

    def intrinsics(self, f: float) -> np.ndarray:
        """K(f), 3×3 upper triangular (eq. 3)."""
        return _intrinsics(f, self.ku, self.kv, self.u0, self.v0, self.theta)

    def intrinsics_rate(self) -> np.ndarray:
        """∂K/∂f (independent of f)."""
        return np.array(((self.ku, -self.ku / math.tan(self.theta), 0.0), (0.0, self.kv / math.sin(self.theta), 0.0),
                         (0.0, 0.0, 0.0)))

    def project(self, points_C: np.ndarray, f: float, K: np.ndarray | None = None) -> np.ndarray:
        """Homogeneous pixel points p = K P_C / Z (n×3), K = K(f) unless given; raises if a point is not
        in front of the camera."""
        p, nearest = _project(points_C, self.intrinsics(f) if K is None else K)
        if nearest <= 1e-9:
            Z = points_C[:, 2]
            behind = np.flatnonzero(Z <= 1e-9)
            which = ", ".join(f"{i + 1} (Z = {Z[i]:.3g} m)" for i in behind)
            raise GeometryError(f"point{'s' if len(behind) > 1 else ''} {which} {'are' if len(behind) > 1 else 'is'} behind the camera")
        return p

    def inside(self, p: np.ndarray) -> np.ndarray:
        """Boolean mask of the points with 0 ≤ u ≤ W and 0 ≤ v ≤ H (p: (..., 2) or (..., 3) pixels)."""
        u, v = p[..., 0], p[..., 1]
        return (u >= 0) & (u <= self.width) & (v >= 0) & (v <= self.height)

    def border_distance(self, p: np.ndarray) -> float:
        """δ = min over all points of min(u, v, W − u, H − v) (px); negative when a point is outside."""
        return _border_distance(p, self.width, self.height)


@njit(cache=True)
def _intrinsics(f: float, ku: float, kv: float, u0: float, v0: float, theta: float) -> np.ndarray:
    """K(f) of eq. (3)."""
    K = np.zeros((3, 3))
    K[0, 0], K[0, 1], K[0, 2] = f * ku, -f * ku / math.tan(theta), u0
    K[1, 1], K[1, 2], K[2, 2] = f * kv / math.sin(theta), v0, 1.0
    return K


def _intrinsics_reference(f: float, ku: float, kv: float, u0: float, v0: float, theta: float) -> np.ndarray:
    """The plain form of :func:`_intrinsics`."""
    return np.array(((f * ku, -f * ku / math.tan(theta), u0), (0.0, f * kv / math.sin(theta), v0), (0.0, 0.0, 1.0)))


@njit(cache=True, error_model="numpy")
def _project(points_C: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, float]:
    """(p, Z_min): p_i = K m_i with m_i = P_i / Z_i (n×3), and the nearest depth (the caller refuses
    Z ≤ 0; numpy's error model: a division by Z = 0 gives inf, not an exception)."""
    p = np.empty((points_C.shape[0], 3))
    nearest = math.inf
    for i in range(points_C.shape[0]):
        Z = points_C[i, 2]
        nearest = min(nearest, Z)
        x, y = points_C[i, 0] / Z, points_C[i, 1] / Z
        for r in range(3):
            p[i, r] = K[r, 0] * x + K[r, 1] * y + K[r, 2]
    return p, nearest


def _project_reference(points_C: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, float]:
    """The plain form of :func:`_project`: p = (P_C / Z) Kᵀ."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return (points_C / points_C[:, 2:]).dot(K.T), float(points_C[:, 2].min())


@njit(cache=True)
def _border_distance(p: np.ndarray, width: float, height: float) -> float:
    """min over the points of min(u, v, W − u, H − v)."""
    delta = math.inf
    for i in range(p.shape[0]):
        delta = min(delta, p[i, 0], p[i, 1], width - p[i, 0], height - p[i, 1])
    return delta


def _border_distance_reference(p: np.ndarray, width: float, height: float) -> float:
    """The plain form of :func:`_border_distance`."""
    return float(min(p[:, 0].min(), p[:, 1].min(), width - p[:, 0].max(), height - p[:, 1].max()))


@njit(cache=True)
def interaction_matrix(x: float, y: float, eps: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """L(m, ε) of the normalized point m = (x, y, 1) at inverse depth ε, its two rows (the third is zero):

    L = [[−ε, 0, ε x, x y, −(1+x²), y], [0, −ε, ε y, 1+y², −x y, −x]].
    """
    return ((-eps, 0.0, eps * x, x * y, -(1.0 + x * x), y),
            (0.0, -eps, eps * y, 1.0 + y * y, -x * y, -x))


def interaction_matrix_reference(x: float, y: float, eps: float) -> np.ndarray:
    """The plain form of :func:`interaction_matrix`: L's two rows as a 2 × 6 array, its translational part
    ε [[−1, 0, x], [0, −1, y]] and its rotational part."""
    translation = eps * np.array(((-1.0, 0.0, x), (0.0, -1.0, y)))
    rotation = np.array(((x * y, -(1.0 + x * x), y), (1.0 + y * y, -x * y, -x)))
    return np.hstack((translation, rotation))


@njit(cache=True)
def pixel_jacobians(p: np.ndarray, K: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """J_i = K L(m_i, ε_i) of the pixel points p (n×3) with m_i = K⁻¹ p_i, stacked 2n×6 (rows 2i, 2i + 1:
    point i): ṗ_i = J_i v_c. L's third row is zero, so J_i = A L(m_i, ε_i) with A = K[:2, :2]."""
    n = p.shape[0]
    J = np.empty((2 * n, 6))
    for i in range(n):
        y = (p[i, 1] - K[1, 2]) / K[1, 1]  # m_i = K⁻¹ p_i, K upper triangular
        x = (p[i, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        L = interaction_matrix(x, y, eps[i])
        for r in range(2):
            for c in range(6):
                J[2 * i + r, c] = K[r, 0] * L[0][c] + K[r, 1] * L[1][c]
    return J


def pixel_jacobians_reference(p: np.ndarray, K: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """The plain form of :func:`pixel_jacobians`, as docs/method.md (M7) writes it: J_i = (K L(m_i, ε_i))[:2] with L
    homogeneous (3 × 6, its third row zero) and m_i = K⁻¹ p_i by LAPACK."""
    m = np.linalg.solve(K, p.T).T
    L = [np.vstack((interaction_matrix_reference(x, y, e), np.zeros(6))) for (x, y, _), e in zip(m, eps, strict=True)]
    return np.vstack([K.dot(L_i)[:2] for L_i in L])


@njit(cache=True)
def feature_jacobian(J_1: np.ndarray, eps: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(J_p, D J_p): the stacked pixel Jacobians at ε and the feature Jacobian Ĵ(ε) = D J_p (m×6) of features
    with pixel sensitivity D = ∂s/∂p (m×2n), from J_1 = J_p(1) (:func:`first_order_model`): L is linear in ε
    (:func:`interaction_matrix`), so point i's rows of J_p(ε) are ε_i J_1's in the columns of v and J_1's in
    those of ω. The product by loops, a row of Ĵ in six accumulators: as fast as BLAS at these sizes, which
    numba's ``@`` binds at a second of a first run's compile."""
    J_p = np.empty(J_1.shape)
    for k in range(J_1.shape[0]):
        e = eps[k // 2]
        for c in range(3):
            J_p[k, c], J_p[k, 3 + c] = e * J_1[k, c], J_1[k, 3 + c]
    J_s = np.empty((D.shape[0], 6))
    for a in range(D.shape[0]):
        t0 = t1 = t2 = t3 = t4 = t5 = 0.0
        for k in range(D.shape[1]):
            d = D[a, k]
            t0, t1, t2 = t0 + d * J_p[k, 0], t1 + d * J_p[k, 1], t2 + d * J_p[k, 2]
            t3, t4, t5 = t3 + d * J_p[k, 3], t4 + d * J_p[k, 4], t5 + d * J_p[k, 5]
        J_s[a, 0], J_s[a, 1], J_s[a, 2], J_s[a, 3], J_s[a, 4], J_s[a, 5] = t0, t1, t2, t3, t4, t5
    return J_p, J_s


def feature_jacobian_reference(J_1: np.ndarray, eps: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`feature_jacobian`: J_p = J_1 diag(ε ⊗ 1₂ on v, 1 on ω), Ĵ = D J_p."""
    J_p = J_1.copy()
    J_p[:, :3] *= np.repeat(eps, 2)[:, None]
    return J_p, D.dot(J_p)


@njit(cache=True)
def first_order_model(p: np.ndarray, K: np.ndarray, D: np.ndarray,
                      f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(J_1, d, s_f, J_R) of features with pixel sensitivity D (m×2n) at the pixels p seen with K = K(f)
    (:mod:`zoomvs.spaces.base`): J_1 the pixel Jacobians at unit inverse depth, d = p − c (c = (u0, v0)),
    s_f = D d / f and J_R = D J_1[:, 3:] (the products by loops, as in :func:`feature_jacobian`)."""
    n, m = p.shape[0], D.shape[0]
    J_1 = pixel_jacobians(p, K, np.ones(n))
    d = np.empty(2 * n)
    for i in range(n):
        d[2 * i], d[2 * i + 1] = p[i, 0] - K[0, 2], p[i, 1] - K[1, 2]
    s_f, J_R = np.empty(m), np.empty((m, 3))
    for a in range(m):
        t, r0, r1, r2 = 0.0, 0.0, 0.0, 0.0
        for k in range(2 * n):
            w = D[a, k]
            t, r0, r1, r2 = t + w * d[k], r0 + w * J_1[k, 3], r1 + w * J_1[k, 4], r2 + w * J_1[k, 5]
        s_f[a], J_R[a, 0], J_R[a, 1], J_R[a, 2] = t / f, r0, r1, r2
    return J_1, d, s_f, J_R


def first_order_model_reference(p: np.ndarray, K: np.ndarray, D: np.ndarray,
                                f: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plain form of :func:`first_order_model`."""
    J_1 = pixel_jacobians_reference(p, K, np.ones(len(p)))
    d = (p[:, :2] - K[:2, 2]).ravel()
    return J_1, d, D.dot(d) / f, D.dot(J_1[:, 3:])
