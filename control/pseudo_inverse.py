"""The paper's control law (eq. 14) for any actuation v_c = J_cam q̇, with the paper's zoom rule:

    q̇ = −(Ĵ J_cam)⁺ (λ s̃ + s_f ḟ),   λ fixed (the paper's) or adaptive λ(‖s̃‖, t) (:mod:`.gain`).

It is the least-squares command that makes ṡ = −λ s̃. For a full-rank Ĵ (m×6, rank 6) and a full-row-
rank J_cam it equals J_cam⁺ v_c with the camera twist v_c = −Ĵ⁺(λ s̃ + s_f ḟ); for a free camera with
J_cam a column selection it is the paper's restricted (4-DOF) law. The zoom feed-forward s_f ḟ is zero in
the invariant spaces and cancels the zoom's own image motion in pixel IBVS. The zoom policy's rate is
held to the lens's rate limit ḟ_max."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .base import Command, StepInput
from .gain import as_gain


def least_squares(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Minimum-norm x minimizing ‖A x − b‖ by SVD (LAPACK gelss, called directly: numpy's lstsq wrapper
    costs more than the solve). Singular values below 1e-10 σ_max are dropped, so an unobservable
    direction (the literal three-point space's ω_z) is never commanded. Fewer equations than unknowns
    (few features in view) pad b to the unknowns' length, as gelss wants."""
    m, n = A.shape
    if m < n:
        b = np.concatenate([b, np.zeros(n - m)])
    return lapack.dgelss(A, b, cond=1e-10)[1][:n]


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
        qdot = -least_squares(inp.J_s.dot(inp.J_cam), self.gain(math.sqrt(s.dot(s)), inp.t) * s + inp.s_f * f_rate)
        return Command(qdot, f_rate)
