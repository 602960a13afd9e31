"""Moment (Cholesky) invariant space (Malis 2004, the paper's ref. [12]; docs/method.md §4.4–§4.6).

S = (1/n) Σ_i p_i p_iᵀ = K S_m Kᵀ. With the "reversed" Cholesky factor S = T Tᵀ, T upper triangular
with positive diagonal, T = K T_m, so q_i = T⁻¹ p_i = T_m⁻¹ m_i is free of K (skew and aspect included).
T's last row is (0, 0, 1): s stacks the first two entries of every q_i. Uses all points and observes
rotation about the optical axis.

Differential: dS = (1/n) Σ_j (dp_j p_jᵀ + p_j dp_jᵀ), Y = T⁻¹ dS T⁻ᵀ, X = T⁻¹ dT = upper triangle of Y
with its diagonal halved, dq_i = −X q_i + T⁻¹ dp_i.

The half turn. (1/n) Σ q_i q_iᵀ = T⁻¹ S T⁻ᵀ = I: the normalized points are centred and white, so
‖s‖² = 2n at every pose and s lies on a sphere. A half turn of the camera about its optical axis maps
(x, y) → (−x, −y), T_m → diag(−1, −1, 1) T_m diag(−1, −1, 1) and q_i → −q_i: s = −s*, the antipode of
the goal, where Ĵᵀ s̃ = 2 Ĵᵀ s = 0 (s is normal to the sphere). The pure moment space stalls there.

``with_angle`` (the "moment-angle" space) measures the orientation of the normalized points against
those of the desired image, r_i = q*_i (the ``reference``, a constant of the space like the three-point
space's reference indices): with z_i = q_ix + i q_iy, ρ_i = r_ix + i r_iy, C = A + iB = Σ_i ρ̄_i z_i,
φ = arg C is the angle of the rotation that best aligns r with q (Procrustes). s stacks q̂_i = R(−φ) q_i,
the normalized points turned back by φ, and φ. A turn about the optical axis rotates the normalized
points (m → R_zᵀ m, and q → U q with U a rotation since T_m → R_zᵀ T_m Uᵀ): φ → φ + angle(U) and q̂ does
not change — the ω_z column of q̂'s Jacobian is identically zero, the turn is all in φ (as the three-point
space's q and θ12). A half turn gives q̂ = q*, φ = ±π, and the wrapped error has a non-zero gradient;
q̂ · q* = |C| ≥ 0, so q̂ never reaches the antipode. q̂ and φ are built from q and q* only, so they are as
K-invariant as q: zoom, aspect ratio, skew, principal point (the desired image may be at another zoom).
Differentials: dφ = (A dB − B dA) / |C|² with ∂A/∂q_i = (r_ix, r_iy), ∂B/∂q_i = (−r_iy, r_ix) (when q is
a rotation of r, ∂φ/∂q = J₂ q / (2n), J₂ the quarter turn: φ reads only the rotational part of dq), and
dq̂_i = R(−φ) dq_i − J₂ q̂_i dφ. Measured on the paper's target: q + φ without the turning back (and
an angle of the image's own shape, arg Σ |z_i|² z_i, 8× more sensitive to the perspective deformation of
v_z than to ω_z) lets pseudo-inverse steps translate far to change φ and lose the target from half turns
away from the goal position; q̂ + φ converges from them.

The affine frame (``affine_weight``, with the angle: the "moment-angle-affine" space). q is blind to every affine map
of the image, and in front of a nearly planar target lateral and optical-axis translations are nearly
affine: they are seen only through the target's relief, so pixel noise becomes a pose error 200× that of
pixel IBVS. T itself is that affine frame (T = K T_m: T_m's top rows are the points' centroid and the
Cholesky factor of their covariance, in normalized coordinates). Read through the controller's K̂(f̂)
(the zoom encoder), T_m = K̂(f̂)⁻¹ T does not change with the zoom; s appends w (a, b, c, d, e) of

    T_m = [[a, b, c], [0, d, e], [0, 0, 1]],   w = √n / √(a* d*),

before φ (the desired image's a*, d* under K̂(f̂*)). With that w the metric of s is, to first order, that
of the pixels divided by the spread √(a* d*) K̂: Σ_i ‖δp_i‖² = n ‖δT‖²_F + Σ_i ‖T δq_i‖² (the q_i are
centred and white). Differentials: dT_m = T_m X (X as above; only T_m's 2 × 2 linear part enters, X's last
row is zero), and at fixed p, ∂T_m/∂f = −T_m[:2]/f (K's linear part is ∝ f), so that the zoom's own image
motion (∂p/∂f = d/f) and K̂(f)'s change cancel: s_f = 0 when K̂ is right. A wrong scale of K̂ (ku, kv, f̂)
scales T_m and T_m* alike, so the goal stays s̃ = 0; a wrong principal point shifts c, e by
(ĉ − c)/(k̂ f) — the same shift at f and f* only when f = f*.
"""

from __future__ import annotations

import math

import numpy as np
from ..jit import njit

from ..errors import ConfigError, GeometryError
from .base import FeatureSpace, angle_last_error

#: φ's weight in s. It does not change the pseudo-inverse step of a 4-DOF camera (φ is the only row that sees
#: ω_z) but it weighs φ's prediction error in the adaptive depth law and φ in ‖s̃‖: on 30 random starts of
#: Sim 2 with yaw in (−π, π), adaptive depths, 0.1 converges in 30/30 (median 39.3 s), 0.3 in 24/30, 1 in
#: 18/30 and 3 in 15/30 (stalls in false equilibria of the depth estimate).
DEFAULT_ANGLE_WEIGHT = 0.1

#: φ₀ (rad) of the affine rows' task weight exp(−(φ̃/φ₀)⁴) (see MomentSpace.task_weights)
DEFAULT_AFFINE_GATE = 0.05

#: the entries (a, b, c, d, e) of T_m's top rows [[a, b, c], [0, d, e]]
_AFFINE_ENTRIES = (np.array((0, 0, 0, 1, 1)), np.array((0, 1, 2, 1, 2)))


@njit(cache=True)
def reversed_cholesky(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, T⁻¹) with S = T Tᵀ, T upper triangular with positive diagonal and S[2, 2] = 1, so that
    T = [[a, b, c], [0, d, e], [0, 0, 1]] (closed form: this runs every control step)."""
    c, e = S[0, 2], S[1, 2]
    dd = S[1, 1] - e * e
    if dd <= 0:
        raise GeometryError("moment space: the image points are collinear (their moment matrix is singular)")
    d = dd ** 0.5
    b = (S[0, 1] - c * e) / d
    aa = S[0, 0] - b * b - c * c
    if aa <= 1e-12 * S[0, 0]:
        raise GeometryError("moment space: the image points are collinear (their moment matrix is singular)")
    a = aa ** 0.5
    T = np.array(((a, b, c), (0.0, d, e), (0.0, 0.0, 1.0)))
    T_inv = np.array(((1.0 / a, -b / (a * d), (b * e - c * d) / (a * d)), (0.0, 1.0 / d, -e / d), (0.0, 0.0, 1.0)))
    return T, T_inv


def reversed_cholesky_reference(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`reversed_cholesky`: with P the exchange matrix, P S P = (P T P)(P T P)ᵀ and P T P
    is lower triangular, LAPACK's Cholesky factor of P S P; T⁻¹ by LAPACK."""
    T = np.linalg.cholesky(S[::-1, ::-1])[::-1, ::-1]
    return T, np.linalg.inv(T)


@njit(cache=True)
def normalized_point_sensitivity(q: np.ndarray, T_inv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """∂q_i/∂p_j of the normalized points q_i = T⁻¹ p_i (n×3), as the module docstring writes it: for the
    direction dp_j = e_c (c ∈ {u, v}), with t_c = T⁻¹ e_c,

        Y = (t_c q_jᵀ + q_j t_cᵀ) / n,   X = upper triangle of Y with its diagonal halved,
        dq_i = −X q_i + δ_ij t_c.

    Returns D (2n×2n; row 2i + a, column 2j + c) and X (n, 2, 2, 3) indexed [j, c, a, b], its rows u, v
    (its third row is zero: t_c's third entry is)."""
    n = q.shape[0]
    D = np.empty((2 * n, 2 * n))
    X = np.zeros((n, 2, 2, 3))
    for j in range(n):
        for c in range(2):
            for a in range(2):
                X[j, c, a, a] = T_inv[a, c] * q[j, a] / n  # Y[a, a] / 2
                for b in range(a + 1, 3):
                    X[j, c, a, b] = (T_inv[a, c] * q[j, b] + q[j, a] * T_inv[b, c]) / n
            for i in range(n):
                for a in range(2):
                    dq = -(X[j, c, a, 0] * q[i, 0] + X[j, c, a, 1] * q[i, 1] + X[j, c, a, 2] * q[i, 2])
                    D[2 * i + a, 2 * j + c] = dq + T_inv[a, c] if i == j else dq
    return D, X


def normalized_point_sensitivity_reference(q: np.ndarray, T_inv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`normalized_point_sensitivity`, by broadcasting: X as a (j, c, a, b) tensor, then
    dq_i = −X q_i over every direction at once, and t_c added where i = j."""
    n, t = len(q), T_inv[:, :2]
    X = t[:2].T[None, :, :, None] * q[:, None, None, :] + q[:, None, :2, None] * t.T[None, :, None, :]
    X *= (np.triu(np.ones((3, 3))) - 0.5 * np.eye(3))[:2] / n
    D = -X.reshape(4 * n, 3).dot(q.T).reshape(n, 2, 2, n)
    D[np.arange(n), :, :, np.arange(n)] += t[:2].T
    return D.transpose(3, 2, 0, 1).reshape(2 * n, 2 * n), X


@njit(cache=True)
def affine_frame_sensitivity(T_m: np.ndarray, X: np.ndarray) -> np.ndarray:
    """∂(a, b, c, d, e)/∂p_j of the affine frame T_m = [[a, b, c], [0, d, e], [0, 0, 1]]: dT_m = T_m X, so
    the entry (r, b) over the direction dp_j = e_c is Σ_a T_m[r, a] X[j, c, a, b] (a ∈ {u, v}: X's third
    row is zero). Returns (5, 2n), column 2j + c."""
    n = X.shape[0]
    D = np.empty((5, 2 * n))
    for k, (r, b) in enumerate(((0, 0), (0, 1), (0, 2), (1, 1), (1, 2))):
        for j in range(n):
            for c in range(2):
                D[k, 2 * j + c] = T_m[r, 0] * X[j, c, 0, b] + T_m[r, 1] * X[j, c, 1, b]
    return D


def affine_frame_sensitivity_reference(T_m: np.ndarray, X: np.ndarray) -> np.ndarray:
    """The plain form of :func:`affine_frame_sensitivity`: dT_m = T_m X as one contraction."""
    return np.einsum("ra,jcab->rbjc", T_m[:, :2], X)[_AFFINE_ENTRIES].reshape(5, 2 * len(X))


@njit(cache=True)
def normalized_sensitivity(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(T, q, D, X) of the pixel points p (n×3): S = (1/n) Σ_i p_i p_iᵀ = T Tᵀ (:func:`reversed_cholesky`),
    the two informative entries of q_i = T⁻¹ p_i (n×2) and D, X of :func:`normalized_point_sensitivity`."""
    n = p.shape[0]
    S = np.zeros((3, 3))
    for i in range(n):
        for a in range(3):
            for b in range(3):
                S[a, b] += p[i, a] * p[i, b]
    T, T_inv = reversed_cholesky(S / n)
    q = np.empty((n, 3))
    for i in range(n):
        for a in range(3):
            q[i, a] = T_inv[a, 0] * p[i, 0] + T_inv[a, 1] * p[i, 1] + T_inv[a, 2] * p[i, 2]
    D, X = normalized_point_sensitivity(q, T_inv)
    return T, np.ascontiguousarray(q[:, :2]), D, X


def normalized_sensitivity_reference(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The plain form of :func:`normalized_sensitivity`."""
    T, T_inv = reversed_cholesky_reference(p.T.dot(p) / len(p))
    q = p.dot(T_inv.T)
    return (T, q[:, :2]) + normalized_point_sensitivity_reference(q, T_inv)


@njit(cache=True)
def _point_sensitivity(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(s, D) of the moment space without its angle: s = (q_i) and D = ∂s/∂p (:func:`normalized_sensitivity`)."""
    _, q, D, _ = normalized_sensitivity(p)
    return q.ravel(), D


def _point_sensitivity_reference(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`_point_sensitivity`."""
    _, q, D, _ = normalized_sensitivity_reference(p)
    return q.ravel(), D


@njit(cache=True)
def oriented_sensitivity(q: np.ndarray, D: np.ndarray, r: np.ndarray, weight: float,
                         extra: int) -> tuple[np.ndarray, np.ndarray]:
    """(s, D_s) of the oriented features from q (n×2), its sensitivity D (2n×2n) and the reference r (n×2),
    as the module docstring writes them: C = A + iB = Σ_i ρ̄_i z_i, φ = arg C,
    ∂φ/∂q_i = (A (−r_iy, r_ix) − B (r_ix, r_iy)) / |C|², q̂_i = R(−φ) q_i and
    dq̂_i = R(−φ) dq_i − J₂ q̂_i dφ (J₂ q̂ = (−q̂_y, q̂_x)). s = (q̂_i, then ``extra`` rows left zero, then w φ)."""
    n = q.shape[0]
    A, B = 0.0, 0.0
    for i in range(n):
        A += r[i, 0] * q[i, 0] + r[i, 1] * q[i, 1]
        B += r[i, 0] * q[i, 1] - r[i, 1] * q[i, 0]
    phi = math.atan2(B, A)
    c, s_ = math.cos(phi), math.sin(phi)
    scale = 1.0 / (A * A + B * B)
    m = 2 * n + extra + 1
    s = np.zeros(m)
    D_s = np.zeros((m, 2 * n))
    for i in range(n):  # the last row: w dφ
        d_x, d_y = (-A * r[i, 1] - B * r[i, 0]) * scale, (A * r[i, 0] - B * r[i, 1]) * scale
        for j in range(2 * n):
            D_s[m - 1, j] += d_x * D[2 * i, j] + d_y * D[2 * i + 1, j]
    for i in range(n):
        x, y = c * q[i, 0] + s_ * q[i, 1], -s_ * q[i, 0] + c * q[i, 1]  # q̂_i = R(−φ) q_i
        s[2 * i], s[2 * i + 1] = x, y
        for j in range(2 * n):
            D_s[2 * i, j] = c * D[2 * i, j] + s_ * D[2 * i + 1, j] + y * D_s[m - 1, j]
            D_s[2 * i + 1, j] = -s_ * D[2 * i, j] + c * D[2 * i + 1, j] - x * D_s[m - 1, j]
    s[m - 1] = weight * phi
    for j in range(2 * n):
        D_s[m - 1, j] *= weight
    return s, D_s


def oriented_sensitivity_reference(q: np.ndarray, D: np.ndarray, r: np.ndarray, weight: float,
                                   extra: int) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`oriented_sensitivity`, in complex numbers: C = Σ ρ̄_i z_i, φ = arg C and
    dφ = Im(dC / C), so ∂φ/∂q_i = (Im w_i, Re w_i) with w_i = ρ̄_i / C; q̂ = R(−φ) q, dq̂ = R(−φ) dq − J₂ q̂ dφ."""
    n = len(q)
    z, rho = q[:, 0] + 1j * q[:, 1], r[:, 0] + 1j * r[:, 1]
    C = np.sum(np.conj(rho) * z)
    phi = np.angle(C)
    w = np.conj(rho) / C
    D_phi = np.column_stack((w.imag, w.real)).ravel().dot(D)
    rotate_back = np.array(((np.cos(phi), np.sin(phi)), (-np.sin(phi), np.cos(phi))))
    q_hat = q.dot(rotate_back.T)
    D_hat = np.matmul(rotate_back, D.reshape(n, 2, 2 * n)).reshape(2 * n, 2 * n)
    D_hat -= np.column_stack((-q_hat[:, 1], q_hat[:, 0])).reshape(2 * n, 1) * D_phi
    s = np.concatenate((q_hat.ravel(), np.zeros(extra), (weight * phi,)))
    return s, np.vstack((D_hat, np.zeros((extra, 2 * n)), weight * D_phi))


def normalized_points(p: np.ndarray) -> np.ndarray:
    """The two informative entries of q_i = T⁻¹ p_i (n×2), as s reads them (:func:`normalized_sensitivity`)."""
    return normalized_sensitivity(p)[1]


def affine_frame(T: np.ndarray, K: np.ndarray) -> np.ndarray:
    """T_m[:2] = K⁻¹ T's top rows (2×3): with K's top rows [[k_u, k_s, u0], [0, k_v, v0]] and T's last row
    (0, 0, 1), T_m[1] = (T[1] − v0 e₃) / k_v and T_m[0] = (T[0] − u0 e₃ − k_s T_m[1]) / k_u."""
    (k_u, k_s, u0), (_, k_v, v0) = K[:2].tolist()
    (a, b, c), (_, d, e) = T[:2].tolist()
    d_m, e_m = d / k_v, (e - v0) / k_v
    return np.array(((a / k_u, (b - k_s * d_m) / k_u, (c - u0 - k_s * e_m) / k_u), (0.0, d_m, e_m)))


def affine_weight(p_star: np.ndarray, K_star: np.ndarray) -> float:
    """w = √n / √(a* d*) of the desired image p* seen through K̂(f̂*) (see the module docstring), T_m as s
    reads it (:func:`normalized_sensitivity`, :func:`affine_frame`)."""
    T_m = affine_frame(normalized_sensitivity(p_star)[0], K_star)
    return math.sqrt(len(p_star) / (T_m[0, 0] * T_m[1, 1]))


class MomentSpace(FeatureSpace):
    """Parameters: ``with_angle`` (append φ, the orientation of the normalized points relative to the
    ``reference`` image's: the desired image p*, required with the angle), ``angle_weight`` (φ's weight),
    ``affine_weight`` (append w (a, b, c, d, e) of the affine frame T_m = K̂(f̂)⁻¹ T; :func:`affine_weight`)."""

    name = "moment"
    min_points = 3

    def __init__(self, with_angle: bool = False, angle_weight: float = DEFAULT_ANGLE_WEIGHT,
                 reference: np.ndarray | None = None, affine_weight: float | None = None,
                 affine_gate: float = DEFAULT_AFFINE_GATE) -> None:
        self.with_angle = with_angle
        self.angle_weight = angle_weight
        self.reference = None
        self.affine_weight = affine_weight  #: w of the affine frame's entries (None: no affine frame)
        self.affine_gate = affine_gate  #: φ₀ (rad) of the affine rows' task weight g(φ̃)
        if affine_weight is not None and not (math.isfinite(affine_weight) and affine_weight > 0):
            raise ConfigError(f"moment space: the affine weight must be a positive finite number (got {affine_weight})")
        if not (math.isfinite(affine_gate) and affine_gate > 0):
            raise ConfigError(f"moment space: affine_gate must be a positive finite number (got {affine_gate})")
        if with_angle:
            if reference is None:
                raise ConfigError("moment space: the orientation angle needs the desired image as its reference")
            self.validate(reference, "desired")
            self.reference = normalized_points(reference)
            self.name = "moment-angle"
        if affine_weight is not None:
            if not with_angle:
                raise ConfigError("moment space: the affine frame needs the orientation angle (with_angle), which gates it")
            self.name += "-affine"
            self.invariant = False  # the affine frame reads K̂(f̂)

    def validate(self, p: np.ndarray, image: str) -> None:
        if len(p) < 3:
            raise GeometryError(f"moment space: needs at least 3 points in the {image} image (got {len(p)})")
        if self.reference is not None and len(p) != len(self.reference):
            raise GeometryError(f"{self.name} space: {len(p)} points in the {image} image but {len(self.reference)} "
                                f"in its reference (the desired image)")
        normalized_sensitivity(p)  # raises if the points are collinear

    @property
    def uses_intrinsics(self) -> bool:
        return self.affine_weight is not None

    def _affine(self, T: np.ndarray, K: np.ndarray | None) -> np.ndarray:
        """T_m[:2] = K̂⁻¹ T's top rows (:func:`affine_frame`)."""
        if K is None:
            raise ConfigError(f"{self.name} space: the affine frame needs the intrinsics K̂(f̂)")
        return affine_frame(T, K)

    def features(self, p: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        """s(p): :meth:`sensitivity`'s (the desired features s* and the servo's s are computed alike)."""
        return self.sensitivity(p, K)[0]

    def zoom_derivative(self, s: np.ndarray, f: float) -> np.ndarray | None:
        """∂s/∂f at fixed pixels (the affine frame's −w T_m/f; None: s reads the pixels only)."""
        if self.affine_weight is None:
            return None
        rate = np.zeros(len(s))
        rows = self._affine_rows(len(s))
        rate[rows] = -s[rows] / f
        return rate

    def _gate(self, s_tilde: np.ndarray) -> float:
        """g = exp(−(φ̃/φ₀)⁴), φ̃ the orientation error."""
        return math.exp(-(s_tilde[-1] / (self.angle_weight * self.affine_gate)) ** 4)

    def task_weights(self, s_tilde: np.ndarray) -> np.ndarray | None:
        """1 on the invariant rows, :meth:`_gate` g on the affine rows: the servo reads the affine frame once
        the turn about the optical axis is nearly done (at any weight ≥ 0.1 w the affine rows made a half
        turn stall: they move the centroid by translating while φ still asks for the turn)."""
        if self.affine_weight is None:
            return None
        weights = np.ones(len(s_tilde))
        weights[self._affine_rows(len(s_tilde))] = self._gate(s_tilde)
        return weights

    def needs_desired_zoom(self, s_tilde: np.ndarray) -> bool:
        """While the affine rows weigh more than half (g > ½): their centroid is biased by a principal-point
        error of K̂ unless f = f*."""
        return self.affine_weight is not None and self._gate(s_tilde) > 0.5

    def _affine_rows(self, m: int) -> slice:
        """The affine frame's five rows of s (m features), just before φ."""
        return slice(m - 6, m - 1)

    def sensitivity(self, p: np.ndarray, K: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        if not self.with_angle:
            return _point_sensitivity(p)
        T, q, D, X = normalized_sensitivity(p)
        affine = self.affine_weight is not None
        s, D_s = oriented_sensitivity(q, D, self.reference, self.angle_weight, 5 if affine else 0)
        if affine:  # the affine frame's rows w (a, b, c, d, e), before φ
            T_m, rows = self._affine(T, K), self._affine_rows(len(s))
            s[rows] = self.affine_weight * T_m[_AFFINE_ENTRIES]
            D_s[rows] = self.affine_weight * affine_frame_sensitivity(T_m, X)
        return s, D_s

    def error(self, s: np.ndarray, s_star: np.ndarray) -> np.ndarray:
        return angle_last_error(s, s_star, self.angle_weight) if self.with_angle else s - s_star

