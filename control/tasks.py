"""QP objective terms (:class:`.contract.Objective`). Each adds its ½ xᵀ H x + cᵀ x to the problem in place
(one concept per class, in the manner of pink's tasks) and names its stages under strict priorities;
weights are relative within a stage."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack
from ..jit import njit

from ..errors import ConfigError
from .base import StepInput
from .gain import as_gain
from .layout import Layout
from .linalg import cholesky_solve, product

_SINGULARITY_DAMPING = 1e-9  #: ε added to the diagonal of J_cam J_camᵀ


@dataclass(frozen=True)
class FeatureTask:
    """½ w ‖A x + λ(‖s̃‖, t) s̃‖², A = [Ĵ J_cam | f s_f] over (q̇, ζ): track ṡ = −λ s̃ in the feature (invariant)
    space. ``gain`` is λ (a number: fixed) or a schedule λ(‖s̃‖, t) (:mod:`.gain`). Under strict priorities only
    the hard rows come before it."""

    gain: object = 0.3  #: λ (1/s) or a callable λ(‖s̃‖, t)
    weight: float = 1.0
    stages: tuple[int, ...] = (1,)  #: strict priorities: the task of stage 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "gain", as_gain(self.gain))

    def matrix(self, inp: StepInput, lay: Layout) -> np.ndarray:
        """A = [Ĵ J_cam | f s_f] (m × (nv + 1)): the task's Jacobian over (q̇, ζ); column-major (the
        transpose of Aᵀ's array), as LAPACK reads it."""
        At = np.empty((lay.nv + 1, len(inp.s_tilde)))
        inp.J_cam.T.dot(inp.J_s.T, out=At[:lay.nv])
        np.multiply(inp.s_f, inp.f, out=At[lay.nv])
        return At.T

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        s = inp.s_tilde
        _normal_equations(H, c, inp.J_s, inp.J_cam, inp.s_f, inp.f, s, self.gain(math.sqrt(s.dot(s)), inp.t), self.weight)


@njit(cache=True)
def _normal_equations(H: np.ndarray, c: np.ndarray, J_s: np.ndarray, J_cam: np.ndarray, s_f: np.ndarray, f: float,
                      s: np.ndarray, gain: float, weight: float) -> None:
    """H[:nz, :nz] += w AᵀA and c[:nz] += w Aᵀ (λ s̃) in place, A = [Ĵ J_cam | f s_f] (m × nz, nz = nv + 1):
    ½ w ‖A x + λ s̃‖² less its constant."""
    m, nv = J_s.shape[0], J_cam.shape[1]
    nz = nv + 1
    A = np.empty((m, nz))
    product(J_s, J_cam, A)
    for i in range(m):
        A[i, nv] = s_f[i] * f
    for j in range(nz):
        for k in range(j, nz):
            t = 0.0
            for i in range(m):
                t += A[i, j] * A[i, k]
            H[j, k] += weight * t
            if k > j:
                H[k, j] += weight * t
        t = 0.0
        for i in range(m):
            t += A[i, j] * (gain * s[i])
        c[j] += weight * t


def _normal_equations_reference(H: np.ndarray, c: np.ndarray, J_s: np.ndarray, J_cam: np.ndarray, s_f: np.ndarray,
                                f: float, s: np.ndarray, gain: float, weight: float) -> None:
    """The plain form of :func:`_normal_equations`: A by columns, then H += w AᵀA and c += w Aᵀ (λ s̃)."""
    A = np.column_stack((J_s.dot(J_cam), f * s_f))
    nz = A.shape[1]
    H[:nz, :nz] += weight * A.T.dot(A)
    c[:nz] += weight * A.T.dot(gain * s)


@dataclass(frozen=True)
class ZoomTask:
    """½ w (ζ − ζ_ref)². ``reference = "rule"``: ζ_ref is the paper's region rule on δ (−ρ_out, 0 or ρ_in);
    ``"resolution"``: zoom in (ζ_ref = ρ_in) while δ > δ_min + band, else the rule's rate (hold, or zoom out
    below δ_min): the camera zooms in as far as the image allows but never consumes the last ``band``
    pixels above δ_min, which the servo keeps to turn and translate without pressing on the visibility
    rows (a zoom that had eaten the whole margin left the feature task boxed in by the barrier).
    Under strict priorities it uses only the freedom the feature task leaves."""

    rule: object  #: a ZoomRule (log_rate(δ, f, f_home), rho_in, margins.delta_min)
    reference: str = "rule"
    weight: float = 1.0
    band: float = 20.0  #: px above δ_min that a resolution-seeking zoom-in may not consume
    stages: tuple[int, ...] = (2,)  #: strict priorities: in the freedom stage 1 leaves

    def __post_init__(self) -> None:
        if self.reference not in ("rule", "resolution"):
            raise ConfigError(f"qp: zoom_reference = {self.reference!r} is not allowed; allowed: rule, resolution")
        if not (math.isfinite(self.band) and self.band >= 0):
            raise ConfigError(f"qp: zoom_band must be a non-negative finite number (got {self.band})")

    def reference_rate(self, delta: float, f: float | None = None, f_home: float | None = None) -> float:
        """ζ_ref (1/s) for the margin δ (and the rule's return to ``f_home`` where the features need it)."""
        if self.reference == "resolution" and f_home is None and delta > self.rule.margins.delta_min + self.band:
            return self.rule.rho_in
        return self.rule.log_rate(delta, f, f_home)

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        H[lay.zeta, lay.zeta] += self.weight
        c[lay.zeta] -= self.weight * self.reference_rate(inp.delta, inp.f, inp.f_home)


@dataclass(frozen=True)
class DampingTask:
    """½ μ ‖q̇‖² + ½ μ_f ζ² + ½ μ_N ‖N q̇‖², N = I − J_cam⁺ J_cam the projector onto the joint motions that
    do not move the camera. μ and μ_f keep the Hessian positive definite; they are kept small because
    they also slow the weakly observed directions of the servo (translation along the optical axis in
    front of a nearly planar target). μ_N tames the redundancy without touching the camera motion."""

    mu: float = 1e-6
    mu_zoom: float = 1e-6
    mu_null: float = 1e-2
    #: strict priorities: stage 1's regularization (a definite Hessian; μ_N only acts on joint motions
    #: that leave A x alone) and stage 2's last term, at weights ≪ the zoom reference's
    stages: tuple[int, ...] = (1, 2)

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        _damping(H, inp.J_cam, self.mu, self.mu_zoom, self.mu_null)


@njit(cache=True)
def _damping(H: np.ndarray, J: np.ndarray, mu: float, mu_zoom: float, mu_null: float) -> None:
    """H += diag(μ 1_nv, μ_f, 0 …) + μ_N N over x = [q̇, ζ, (σ)] in place (J = J_cam, r × nv): μ_N N as μ_N I
    less μ_N Jᵀ (J Jᵀ + ε I)⁻¹ J where the joints have a null space (nv > r), none else; ε =
    ``_SINGULARITY_DAMPING`` keeps the solve defined at singularities. (J Jᵀ + ε I) X = J by Cholesky
    (:func:`.linalg.cholesky_solve`)."""
    r, nv = J.shape
    null = mu_null > 0 and nv > r
    for i in range(nv):
        H[i, i] += mu + mu_null if null else mu
    H[nv, nv] += mu_zoom
    if not null:
        return
    A = np.empty((r, r))  # J Jᵀ + ε I, its lower triangle
    for i in range(r):
        for j in range(i + 1):
            t = _SINGULARITY_DAMPING if i == j else 0.0
            for k in range(nv):
                t += J[i, k] * J[j, k]
            A[i, j] = t
    X = J.copy()
    cholesky_solve(A, X)
    for i in range(nv):  # H[:nv, :nv] −= μ_N Jᵀ X
        for j in range(i, nv):
            t = 0.0
            for k in range(r):
                t += J[k, i] * X[k, j]
            H[i, j] -= mu_null * t
            if j > i:
                H[j, i] -= mu_null * t


def _damping_reference(H: np.ndarray, J: np.ndarray, mu: float, mu_zoom: float, mu_null: float) -> None:
    """The plain form of :func:`_damping`: μ_N N = μ_N (I − Jᵀ (J Jᵀ + ε I)⁻¹ J) through LAPACK's dposv."""
    r, nv = J.shape
    null = mu_null > 0 and nv > r
    H[np.arange(nv), np.arange(nv)] += mu + mu_null if null else mu
    H[nv, nv] += mu_zoom
    if null:
        H[:nv, :nv] -= (mu_null * J.T).dot(lapack.dposv(J.dot(J.T) + _SINGULARITY_DAMPING * np.eye(r), J)[1])
