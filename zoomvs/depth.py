"""Inverse-depth estimators ε̂ (docs/method.md §6).

Each camera frame the loop hands the estimator a :class:`DepthObservation`; the estimator returns ε̂_k,
which the controller uses in Ĵ(ε̂). ``fixed`` keeps its initial estimates, ``true`` reads the
simulation's truth (ablations only) and ``adaptive`` estimates them from the image's motion. Noise-free
([depth] noise_px = 0) it runs the composite Lyapunov law (with gains scaled to the scene,
:class:`AdaptiveDepth`)

    ε̂̇ = γ1 Wᵀ s̃ − γ2 Wᵀ (W ε̂ + J_R ω − ṡ_meas),

with the γ2 (prediction-error) term integrated implicitly:
(I + dt γ2 W̄ᵀ W̄) ε̂_k = ε̂_{k−1} + dt [γ1 W̄ᵀ s̃ + γ2 W̄ᵀ (ṡ_meas − J_R ω)], then ε̂ is projected onto the
configured depth range. Under pixel noise σ > 0 that law drifts off (its frame-to-frame fit is biased by
the noise that drives the camera near the goal): ``adaptive`` is then a Kalman filter on ε over windows
of frames that are informative above the noise (:class:`DepthFilter`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.linalg import cho_factor, cho_solve, cholesky, solve_triangular

from .control.linalg import cholesky_solve
from .errors import ConfigError
from .jit import njit


@dataclass(slots=True)
class DepthObservation:
    """What the loop knows at step k about the motion over [k−1, k]."""

    s_tilde: np.ndarray  #: s_k − s* (m,)
    eps_true: np.ndarray | None  #: true inverse depths at step k (n,), read only by :class:`TrueDepth` (a simulation's)
    s_rate: np.ndarray | None = None  #: measured (s_k − s_{k−1}) / dt, None at k = 0
    regressor: np.ndarray | None = None  #: W̄ = W(v_{k−1}) at step k−1 (m×n)
    known_rate: np.ndarray | None = None  #: depth-free part J_R ω + s_f ḟ over [k−1, k] (m,)
    dt: float = 0.0
    ds_dp: np.ndarray | None = None  #: D = ∂s/∂p at frame k (m×2n of the points in view), read by :class:`DepthFilter`


class DepthEstimator(ABC):
    """Holds ε̂ and updates it once per control step."""

    name: str = ""

    def __init__(self, initial: np.ndarray) -> None:
        self.eps = np.array(initial, dtype=float)

    @abstractmethod
    def update(self, obs: DepthObservation) -> np.ndarray:
        """Return ε̂_k."""


class FixedDepth(DepthEstimator):
    """ε̂ stays at its initial estimates (the paper's simulation 1)."""

    name = "fixed"

    def update(self, obs: DepthObservation) -> np.ndarray:
        return self.eps


class TrueDepth(DepthEstimator):
    """ε̂ = ε, read from the simulation (an ablation reference, not a realizable estimator)."""

    name = "true"

    def update(self, obs: DepthObservation) -> np.ndarray:
        if obs.eps_true is None:
            raise ValueError("true depth: the frame carries no true inverse depths (only a simulation's frames do)")
        self.eps = obs.eps_true.copy()
        return self.eps


def _scale_and_bounds(eps: np.ndarray, depth_range: tuple[float, float] | None) -> tuple[float, tuple[float, float]]:
    """z̄₀, the mean of the initial depth estimates (m), and the bounds on ε of the depth range (by default
    [z̄₀/20, 5 z̄₀])."""
    scale = float(np.mean(1.0 / eps))
    z_min, z_max = (scale / 20.0, 5.0 * scale) if depth_range is None else depth_range
    if not 0 < z_min < z_max:
        raise ConfigError(f"adaptive depth: depth_range must satisfy 0 < min < max (got [{z_min:g}, {z_max:g}] m)")
    return scale, (1.0 / z_max, 1.0 / z_min)


class AdaptiveDepth(DepthEstimator):
    """Composite adaptive law with dimensionless gains γ̄1 (tracking), γ̄2 (prediction error) and a depth
    range [z_min, z_max] (m) onto which the estimates are projected.

    The gains scale with the scene: for the same relative motion in a scene c times larger, v and the
    regressor W = ∂ṡ/∂ε grow by c and ε shrinks by 1/c, so the law gives the same run (scaled) only if
    γ1 and γ2 shrink by 1/c². zoomvs therefore takes γ1 = γ̄1 / z̄₀², γ2 = γ̄2 / z̄₀², with z̄₀ the mean of
    the initial depth estimates (what the controller believes of the scene's size at the start). The
    defaults γ̄1 = 5, γ̄2 = 5e4 are γ1 ≈ 1 m⁻², γ2 ≈ 1e4 s m⁻² in the paper's scene (z̄₀ = 2.3 m): the
    prediction-error term (implicit, so stable at any gain) is what makes the depths right, and at 1e3
    s m⁻² it left false equilibria (a servo stopped by a wrong ε̂) in 1–2 % of the ablation starts. Under
    pixel noise it drifts off whatever the gains: there ``adaptive`` is a :class:`DepthFilter`. The default
    range is [z̄₀/20, 5 z̄₀]."""

    name = "adaptive"

    def __init__(self, initial: np.ndarray, gamma1: float = 5.0, gamma2: float = 5e4,
                 depth_range: tuple[float, float] | None = None) -> None:
        if gamma1 < 0 or gamma2 < 0:
            raise ConfigError(f"adaptive depth: gains must be non-negative (got gamma1={gamma1}, gamma2={gamma2})")
        super().__init__(initial)
        self.scale, self.eps_bounds = _scale_and_bounds(self.eps, depth_range)  #: z̄₀ (m), bounds on ε
        self.gamma1, self.gamma2 = gamma1 / self.scale ** 2, gamma2 / self.scale ** 2
        self.eps = np.clip(self.eps, *self.eps_bounds)

    def update(self, obs: DepthObservation) -> np.ndarray:
        if obs.regressor is None:
            return self.eps
        assert obs.s_rate is not None and obs.known_rate is not None  # the loop gives them with the regressor
        lo, hi = self.eps_bounds
        self.eps = implicit_step(obs.regressor, obs.s_tilde, obs.s_rate - obs.known_rate, self.eps, obs.dt,
                                 self.gamma1, self.gamma2, lo, hi)
        return self.eps


@njit(cache=True)
def implicit_step(W: np.ndarray, s_tilde: np.ndarray, prediction: np.ndarray, eps: np.ndarray, dt: float,
                  gamma1: float, gamma2: float, lo: float, hi: float) -> np.ndarray:
    """One step of the law with its γ2 term implicit, projected on [lo, hi]: solve

        (I + dt γ2 W̄ᵀW̄) ε_k = ε_{k−1} + dt W̄ᵀ (γ1 s̃ + γ2 (ṡ_meas − J_R ω))

    (``prediction`` = ṡ_meas − J_R ω − s_f ḟ) by Cholesky (:func:`~zoomvs.control.linalg.cholesky_solve`:
    the matrix is symmetric positive definite)."""
    m, n = W.shape
    A = np.zeros((n, n))
    b = np.empty((n, 1))
    for i in range(n):
        b[i, 0] = eps[i]
    for k in range(m):  # A = I + dt γ2 Σ_k w_k w_kᵀ (lower triangle), b = ε + dt Σ_k w_k r_k, w_k row k of W̄
        r = gamma1 * s_tilde[k] + gamma2 * prediction[k]
        for i in range(n):
            b[i, 0] += dt * W[k, i] * r
            for j in range(i + 1):
                A[i, j] += dt * gamma2 * W[k, i] * W[k, j]
    for i in range(n):
        A[i, i] += 1.0
    cholesky_solve(A, b)
    x = np.empty(n)
    for i in range(n):  # onto [lo, hi] (a NaN stays NaN)
        x[i] = lo if b[i, 0] < lo else (hi if b[i, 0] > hi else b[i, 0])
    return x


def implicit_step_reference(W: np.ndarray, s_tilde: np.ndarray, prediction: np.ndarray, eps: np.ndarray, dt: float,
                            gamma1: float, gamma2: float, lo: float, hi: float) -> np.ndarray:
    """The plain form of :func:`implicit_step`: the same system by LAPACK's Cholesky solve, then np.clip."""
    A = np.eye(len(eps)) + dt * gamma2 * W.T.dot(W)
    b = eps + dt * W.T.dot(gamma1 * s_tilde + gamma2 * prediction)
    return np.clip(cho_solve(cho_factor(A, lower=True), b), lo, hi)


class DepthFilter(DepthEstimator):
    """The ``adaptive`` estimator under pixel noise σ (px per coordinate): a Kalman filter on ε whose
    measurements are windows of frames, each closed once it is informative above the noise.

    Over a window of frames k₀ < … < k₁ of one visible subset the feature change is

        Δs = s_k₁ − s_k₀ = Φ ε + u + e,   Φ = Σ W̄ dt,   u = Σ (J_R ω + s_f ḟ) dt   (sums over the frames),

    e = D_k₁ n_k₁ − D_k₀ n_k₀ (D = ∂s/∂p, n ~ N(0, σ² I) the pixel noise), taken as e ~ N(0, ρ² I) with
    ρ² = σ² (‖D_k₀‖²_F + ‖D_k₁‖²_F) / m, the mean variance of its m coordinates. Each frame adds to Φ and u
    and lets the depths drift, P ← P + q² diag(ε̂²) dt; once the predicted change exceeds the noise,
    ‖Φ ε̂‖ ≥ c √m ρ, the filter updates and starts the next window at k₁:

        S = Φ P Φᵀ + ρ² I,   ε̂ ← ε̂ + P Φᵀ S⁻¹ (Δs − u − Φ ε̂),   P ← P − P Φᵀ S⁻¹ Φ P,

    then ε̂ is projected onto the depth range. P(0) = p₀² diag(ε̂(0)²): p₀ (``prior``, 0.1) is the relative
    error expected of the initial estimates, q (``drift``, 0.01 s^−½) how fast the depths may change
    relative to themselves, c the ``gate``. c = 16 was chosen by measurement: at c = 4–8 early windows put
    0.6–2 % errors into the relative depths of the paper's nearly planar target (its relief is 2 % of its
    distance), which moment-angle-affine turned into up to 83 mm of steady-state error at 0.5 px; at 16
    the filter holds there, and on the relief target with 10 % initial errors it still brings the worst
    of 3 seeds from 0.68 to 0.59 mm in pixels and from 1.03 to 0.62 mm in the moment space (fixed depths
    against the filter; true depths 0.58 and 0.64 mm).

    Why windows: near the goal the camera's motion is driven by the noise, v_{k−1} ≈ −λ Ĵ⁺ D n_{k−1}, so
    the one-frame regressor W̄(v_{k−1}) is correlated with the −D n_{k−1} in s_k − s_{k−1}, of which
    only a fraction λ dt is the motion W̄ models: a per-frame fit is biased (errors in variables) and
    drives ε̂ to its range bounds. Over a window only its first frame's twist is correlated with e, and
    the noise-driven jitter near the goal never closes one: there ε̂ is held. The Lyapunov law's tracking
    term γ1 Wᵀ s̃ is left out (under noise s̃ is mostly noise, and the term drives ε̂ off); the filter's
    gain, set by σ, replaces γ2."""

    name = "adaptive"

    def __init__(self, initial: np.ndarray, noise_px: float, depth_range: tuple[float, float] | None = None,
                 gate: float = 16.0, prior: float = 0.1, drift: float = 0.01) -> None:
        if not (np.isfinite(noise_px) and noise_px > 0):
            raise ConfigError(f"adaptive depth: noise_px must be a positive number of pixels (got {noise_px})")
        super().__init__(initial)
        self.scale, self.eps_bounds = _scale_and_bounds(self.eps, depth_range)  #: z̄₀ (m), bounds on ε
        self.eps = np.clip(self.eps, *self.eps_bounds)
        self.sigma, self.gate, self.drift = noise_px, gate, drift
        self.P = np.diag((prior * self.eps) ** 2)  #: covariance of ε̂ (n×n)
        self._open(None)

    def _open(self, ds_dp: np.ndarray | None) -> None:
        """Start a window at a frame with D = ``ds_dp`` (None: before the first frame)."""
        self.noise0 = None if ds_dp is None else self.sigma ** 2 * np.sum(ds_dp ** 2)  #: σ² ‖D_k₀‖²_F
        self.Phi: np.ndarray | None = None  #: Φ = Σ W̄ dt (m×n)
        self.change: np.ndarray | None = None  #: Δs − u (m,)

    def update(self, obs: DepthObservation) -> np.ndarray:
        if obs.regressor is None or self.noise0 is None:  # a new subset of points: its first frame opens a window
            self._open(obs.ds_dp)
            return self.eps
        assert obs.s_rate is not None and obs.known_rate is not None  # the loop gives them with the regressor
        assert obs.ds_dp is not None  # and D with every frame
        W, dt = obs.regressor, obs.dt
        self.P += np.diag((self.drift * self.eps) ** 2 * dt)  # P ← P + q² diag(ε̂²) dt
        change = (obs.s_rate - obs.known_rate) * dt
        self.Phi, self.change = (W * dt, change) if self.Phi is None else (self.Phi + W * dt, self.change + change)
        noise = self.noise0 + self.sigma ** 2 * np.sum(obs.ds_dp ** 2)  # E‖e‖² = m ρ²
        predicted = self.Phi.dot(self.eps)
        if predicted.dot(predicted) < self.gate ** 2 * noise:
            return self.eps
        Phi, m = self.Phi, len(predicted)
        PhiP = Phi.dot(self.P)
        S = PhiP.dot(Phi.T)
        S += np.eye(m) * (noise / m)  # S = Φ P Φᵀ + ρ² I
        L = cholesky(S, lower=True)  # S = L Lᵀ, symmetric positive definite
        B = solve_triangular(L, PhiP, lower=True)  # L⁻¹ Φ P: P Φᵀ S⁻¹ Φ P = Bᵀ B
        eps = self.eps + B.T.dot(solve_triangular(L, self.change - predicted, lower=True))
        self.P -= B.T.dot(B)
        lo, hi = self.eps_bounds
        self.eps = np.minimum(np.maximum(eps, lo, out=eps), hi, out=eps)
        self._open(obs.ds_dp)
        return self.eps


ESTIMATOR_NAMES = ("fixed", "true", "adaptive")


def make_estimator(name: str, initial: np.ndarray, **options) -> DepthEstimator:
    """Build an estimator by name: one of :data:`ESTIMATOR_NAMES`. ``adaptive`` takes the options of
    :class:`AdaptiveDepth` and ``noise_px``, the pixel noise σ it assumes (px, 0 by default): with σ > 0 it
    is a :class:`DepthFilter` (on the same depth range; the gains are the noise-free law's)."""
    classes = {"fixed": FixedDepth, "true": TrueDepth, "adaptive": AdaptiveDepth}
    if name not in classes:
        raise ConfigError(f"unknown depth estimator {name!r}; allowed: {', '.join(ESTIMATOR_NAMES)}")
    if name != "adaptive":
        if options:
            raise ConfigError(f"depth estimator {name!r} takes no options (got {sorted(options)})")
        return classes[name](initial)
    noise_px = options.pop("noise_px", 0.0)
    if noise_px > 0:
        return DepthFilter(initial, noise_px, options.get("depth_range"))
    if not noise_px == 0:
        raise ConfigError(f"adaptive depth: noise_px must be a non-negative number of pixels (got {noise_px})")
    return AdaptiveDepth(initial, **options)
