"""QP objective terms. Each adds its ½ xᵀ H x + cᵀ x to the problem in place (one concept per class, in
the manner of pink's tasks); weights are relative."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import ConfigError
from .base import StepInput
from .layout import Layout


@dataclass(frozen=True)
class FeatureTask:
    """½ w ‖Ĵ J_cam q̇ + f s_f ζ + λ s̃‖²: track ṡ = −λ s̃ in the feature (invariant) space."""

    gain: float = 0.3  #: λ (1/s)
    weight: float = 1.0

    def __post_init__(self) -> None:
        if not self.gain > 0:
            raise ConfigError(f"qp: gain must be positive (got {self.gain})")

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        A = np.empty((len(inp.s_tilde), lay.nv + 1))
        A[:, :lay.nv] = inp.J_s @ inp.J_cam
        A[:, lay.nv] = inp.f * inp.s_f
        AtA, Atb = A.T @ A, A.T @ inp.s_tilde  # b = −λ s̃
        if self.weight != 1.0:
            AtA *= self.weight
            Atb *= self.weight
        H[:lay.nv + 1, :lay.nv + 1] += AtA
        c[:lay.nv + 1] += self.gain * Atb


@dataclass(frozen=True)
class ZoomTask:
    """½ w (ζ − ζ_ref)². ``reference = "rule"``: ζ_ref is the paper's region rule on δ (−ρ_out, 0 or ρ_in);
    ``"resolution"``: ζ_ref = ρ_in always, so the camera zooms in as far as the visibility rows allow."""

    rule: object  #: a ZoomRule (log_rate(δ), rho_in)
    reference: str = "rule"
    weight: float = 1.0

    def __post_init__(self) -> None:
        if self.reference not in ("rule", "resolution"):
            raise ConfigError(f"qp: zoom_reference = {self.reference!r} is not allowed; allowed: rule, resolution")

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        zeta_ref = self.rule.log_rate(inp.delta) if self.reference == "rule" else self.rule.rho_in
        H[lay.zeta, lay.zeta] += self.weight
        c[lay.zeta] -= self.weight * zeta_ref


@dataclass(frozen=True)
class DampingTask:
    """½ μ ‖q̇‖² + ½ μ_f ζ² + ½ μ_N ‖N q̇‖², N = I − J_cam⁺ J_cam the projector onto the joint motions that
    do not move the camera. μ and μ_f keep the Hessian positive definite; they are kept small because
    they also slow the weakly observed directions of the servo (translation along the optical axis in
    front of a nearly planar target). μ_N tames the redundancy without touching the camera motion."""

    mu: float = 1e-6
    mu_zoom: float = 1e-6
    mu_null: float = 1e-2

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        diagonal = H.reshape(-1)[::lay.nx + 1]  # a view on H's diagonal
        diagonal[:lay.nv] += self.mu
        diagonal[lay.zeta] += self.mu_zoom
        J = inp.J_cam
        if self.mu_null > 0 and lay.nv > J.shape[0]:
            diagonal[:lay.nv] += self.mu_null
            # μ_N N = μ_N (I − Jᵀ (J Jᵀ)⁻¹ J); a tiny damping keeps the solve defined at singularities
            JJt = J @ J.T
            JJt.reshape(-1)[::len(JJt) + 1] += 1e-9
            _, JJ_inv_J, _ = lapack.dposv(JJt, J)
            H[lay.qdot, lay.qdot] -= self.mu_null * (J.T @ JJ_inv_J)
