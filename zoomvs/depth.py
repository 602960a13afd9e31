"""Inverse-depth estimators ε̂ (SPEC §6).

Each step the loop hands the estimator a :class:`DepthObservation`; the estimator returns ε̂_k, which
the controller uses in Ĵ(ε̂). ``fixed`` keeps its initial estimates, ``true`` reads the simulation's
truth (ablations only) and ``adaptive`` runs the composite Lyapunov law (with gains scaled to the scene,
:class:`AdaptiveDepth`)

    ε̂̇ = γ1 Wᵀ s̃ − γ2 Wᵀ (W ε̂ + J_R ω − ṡ_meas),

with the γ2 (prediction-error) term integrated implicitly:
(I + dt γ2 W̄ᵀ W̄) ε̂_k = ε̂_{k−1} + dt [γ1 W̄ᵀ s̃ + γ2 W̄ᵀ (ṡ_meas − J_R ω)], then ε̂ is projected onto the
configured depth range.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from .errors import ConfigError


@dataclass(slots=True)
class DepthObservation:
    """What the loop knows at step k about the motion over [k−1, k]."""

    s_tilde: np.ndarray  #: s_k − s* (m,)
    eps_true: np.ndarray  #: true inverse depths at step k (n,), read only by :class:`TrueDepth`
    s_rate: np.ndarray | None = None  #: measured (s_k − s_{k−1}) / dt, None at k = 0
    regressor: np.ndarray | None = None  #: W̄ = W(v_{k−1}) at step k−1 (m×n)
    known_rate: np.ndarray | None = None  #: depth-free part J_R ω + s_f ḟ over [k−1, k] (m,)
    dt: float = 0.0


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
        self.eps = obs.eps_true.copy()
        return self.eps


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
    pixel noise both gains must be far lower (see experiments/panda-camera.toml). The default range is
    [z̄₀/20, 5 z̄₀]."""

    name = "adaptive"

    def __init__(self, initial: np.ndarray, gamma1: float = 5.0, gamma2: float = 5e4,
                 depth_range: tuple[float, float] | None = None) -> None:
        if gamma1 < 0 or gamma2 < 0:
            raise ConfigError(f"adaptive depth: gains must be non-negative (got gamma1={gamma1}, gamma2={gamma2})")
        super().__init__(initial)
        self.scale = float(np.mean(1.0 / self.eps))  #: z̄₀ (m)
        z_min, z_max = (self.scale / 20.0, 5.0 * self.scale) if depth_range is None else depth_range
        if not 0 < z_min < z_max:
            raise ConfigError(f"adaptive depth: depth_range must satisfy 0 < min < max (got [{z_min:g}, {z_max:g}] m)")
        self.gamma1, self.gamma2 = gamma1 / self.scale ** 2, gamma2 / self.scale ** 2
        self.eps_bounds = (1.0 / z_max, 1.0 / z_min)
        self.eps = np.clip(self.eps, *self.eps_bounds)

    def update(self, obs: DepthObservation) -> np.ndarray:
        if obs.regressor is None:
            return self.eps
        W, dt = obs.regressor, obs.dt
        r = obs.s_rate - obs.known_rate
        r *= self.gamma2
        r += self.gamma1 * obs.s_tilde  # γ1 s̃ + γ2 (ṡ_meas − J_R ω)
        rhs = W.T.dot(r)
        rhs *= dt
        rhs += self.eps
        A = W.T.dot(W)
        A *= dt * self.gamma2
        A.reshape(-1)[::len(A) + 1] += 1.0  # I + dt γ2 W̄ᵀW̄, symmetric positive definite
        _, eps, info = lapack.dposv(A, rhs, overwrite_a=True, overwrite_b=True)
        if info != 0:  # pragma: no cover - I + (PSD) is always SPD
            raise np.linalg.LinAlgError(f"adaptive depth: Cholesky solve failed (info {info})")
        lo, hi = self.eps_bounds
        self.eps = np.minimum(np.maximum(eps, lo, out=eps), hi, out=eps)
        return self.eps


ESTIMATOR_NAMES = ("fixed", "true", "adaptive")


def make_estimator(name: str, initial: np.ndarray, **options) -> DepthEstimator:
    """Build an estimator by name: one of :data:`ESTIMATOR_NAMES`."""
    classes = {"fixed": FixedDepth, "true": TrueDepth, "adaptive": AdaptiveDepth}
    if name not in classes:
        raise ConfigError(f"unknown depth estimator {name!r}; allowed: {', '.join(ESTIMATOR_NAMES)}")
    if name != "adaptive" and options:
        raise ConfigError(f"depth estimator {name!r} takes no options (got {sorted(options)})")
    return classes[name](initial, **options)
