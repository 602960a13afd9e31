"""The paper's control law (eq. 14) for any actuation v_c = J_cam q̇, with the paper's zoom rule:

    q̇ = −(Ĵ J_cam)⁺ (λ s̃ + s_f ḟ),   λ fixed (the paper's) or adaptive λ(‖s̃‖, t) (:mod:`.gain`).

It is the least-squares command that makes ṡ = −λ s̃. For a full-rank Ĵ (m×6, rank 6) and a full-row-
rank J_cam it equals J_cam⁺ v_c with the camera twist v_c = −Ĵ⁺(λ s̃ + s_f ḟ); for a free camera with
J_cam a column selection it is the paper's restricted (4-DOF) law. The zoom feed-forward s_f ḟ is zero in
the invariant spaces and cancels the zoom's own image motion in pixel IBVS. The zoom policy's rate is
held to the lens's rate limit ḟ_max.

Where Ĵ J_cam has full column rank by the SVD's rank cut, with a margin, the law is solved by Householder
QR in one compiled kernel (:func:`_full_rank_law`, its plain form beside it); elsewhere (the literal
three-point space's unobservable ω_z, fewer features than joints) by the SVD (:func:`least_squares`)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ..jit import njit
from scipy.linalg import lapack

from .base import Command, StepInput
from .gain import as_gain
from .linalg import MARGIN, RANK_TOLERANCE, householder, product, ratio_bound, reflect, svd_ratio_bound


def least_squares(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimum-norm x minimizing ‖A x − b‖ by SVD (LAPACK gelss, called directly: numpy's lstsq wrapper
    costs more than the solve). Singular values below 1e-10 σ_max are dropped, so an unobservable
    direction (the literal three-point space's ω_z) is never commanded. Fewer equations than unknowns
    (few features in view) pad b to the unknowns' length, as gelss wants."""
    m, n = A.shape
    if m < n:
        b = np.concatenate([b, np.zeros(n - m)])
    return lapack.dgelss(A, b, cond=RANK_TOLERANCE)[1][:n]


@njit(cache=True)
def _full_rank_law(J_s: np.ndarray, J_cam: np.ndarray, s: np.ndarray, s_f: np.ndarray, gain: float,
                   f_rate: float) -> tuple[np.ndarray, bool]:
    """(q̇, True), q̇ = −A⁺ b with A = Ĵ J_cam (m × n) and b = λ s̃ + s_f ḟ, where A has full column rank
    by :func:`least_squares`'s cut certified at ``MARGIN`` from it (σ_n/σ_1 ≥ 1/(‖R‖_F ‖R⁻¹‖_F),
    :func:`.linalg.ratio_bound`): then no singular value is dropped and A⁺ b = R⁻¹ (Qᵀ b)_{1..n}, A = Q R
    (:func:`.linalg.householder`, Qᵀ = H_{n−1} ⋯ H_0); (·, False) where m < n or the bound does not certify."""
    m, n = J_s.shape[0], J_cam.shape[1]
    A = np.empty((m, n))
    product(J_s, J_cam, A)
    y = np.empty(m)
    for i in range(m):
        y[i] = gain * s[i] + s_f[i] * f_rate
    qdot = np.zeros(n)
    if m < n:
        return qdot, False
    V, R = householder(A)
    if not ratio_bound(R) >= MARGIN * RANK_TOLERANCE:
        return qdot, False
    for j in range(n):  # y = Qᵀ b = H_{n−1} ⋯ H_0 b
        reflect(V, j, y)
    for i in range(n - 1, -1, -1):  # R x = y_{1..n}, q̇ = −x
        t = y[i]
        for k in range(i + 1, n):
            t += R[i, k] * qdot[k]
        qdot[i] = -t / R[i, i]
    return qdot, True


def _full_rank_law_reference(J_s: np.ndarray, J_cam: np.ndarray, s: np.ndarray, s_f: np.ndarray, gain: float,
                             f_rate: float) -> tuple[np.ndarray, bool]:
    """The plain form of :func:`_full_rank_law`: the certificate from A's singular values
    (:func:`.linalg.svd_ratio_bound`), the solve by :func:`least_squares` (the SVD)."""
    A = J_s.dot(J_cam)
    m, n = A.shape
    if m < n:
        return np.zeros(n), False
    if not svd_ratio_bound(A) >= MARGIN * RANK_TOLERANCE:
        return np.zeros(n), False
    return -least_squares(A, gain * s + s_f * f_rate), True


@dataclass(frozen=True)
class PseudoInverseController:
    gain: object  #: λ (1/s), or a schedule λ(‖s̃‖, t) (:mod:`.gain`)
    zoom: object  #: zoom policy with next_focal_length(f, δ, dt, f_range, f_home)
    f_range: tuple[float, float]  #: lens range (m)
    f_rate_max: float = math.inf  #: the lens's zoom-rate limit |ḟ| ≤ ḟ_max (m/s)
    name: str = "pseudo-inverse"

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", as_gain(self.gain))

    def command(self, inp: StepInput) -> Command:
        f_next = self.zoom.next_focal_length(inp.f, inp.delta, inp.dt, self.f_range, inp.f_home)
        f_rate = min(max((f_next - inp.f) / inp.dt, -self.f_rate_max), self.f_rate_max)
        s = inp.s_tilde
        gain = self.gain(math.sqrt(s.dot(s)), inp.t)
        qdot, solved = _full_rank_law(inp.J_s, inp.J_cam, s, inp.s_f, gain, f_rate)
        if not solved:
            qdot = -least_squares(inp.J_s.dot(inp.J_cam), gain * s + inp.s_f * f_rate)
        return Command(qdot, f_rate)
