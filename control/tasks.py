"""QP objective terms. Each adds its ½ xᵀ H x + cᵀ x to the problem in place (one concept per class, in
the manner of pink's tasks); weights are relative."""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import lapack

from ..errors import ConfigError
from .base import StepInput
from .layout import Layout

_SINGULARITY_DAMPING = 1e-9 * np.eye(6)  #: added to J_cam J_camᵀ (6×6)


@dataclass(frozen=True)
class FeatureTask:
    """½ w ‖Ĵ J_cam q̇ + f s_f ζ + λ s̃‖²: track ṡ = −λ s̃ in the feature (invariant) space."""

    gain: float = 0.3  #: λ (1/s)
    weight: float = 1.0

    def __post_init__(self) -> None:
        if not self.gain > 0:
            raise ConfigError(f"qp: gain must be positive (got {self.gain})")

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        nz = lay.nv + 1
        At = np.empty((nz + 1, len(inp.s_tilde)))  # rows: A = [Ĵ J_cam | f s_f] transposed, then λ s̃
        inp.J_cam.T.dot(inp.J_s.T, out=At[:lay.nv])
        np.multiply(inp.s_f, inp.f, out=At[lay.nv])
        np.multiply(inp.s_tilde, self.gain, out=At[nz])
        M = At[:nz].dot(At.T)  # [AᵀA | Aᵀλs̃], b = −λ s̃
        if self.weight != 1.0:
            M *= self.weight
        H[:nz, :nz] += M[:, :nz]
        c[:nz] += M[:, nz]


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
        J = inp.J_cam
        null = self.mu_null > 0 and lay.nv > J.shape[0]
        H += _diagonal(lay.nv, (self.mu + self.mu_null) if null else self.mu, self.mu_zoom)
        if null:
            # μ_N N = μ_N (I − Jᵀ (J Jᵀ)⁻¹ J); a tiny damping keeps the solve defined at singularities
            JJt = J.dot(J.T)
            JJt += _SINGULARITY_DAMPING
            JJ_inv_J = lapack.dposv(JJt, J, overwrite_a=True)[1]
            H[lay.qdot, lay.qdot] -= (self.mu_null * J.T).dot(JJ_inv_J)


@lru_cache(maxsize=16)
def _diagonal(nv: int, mu: float, mu_zoom: float) -> np.ndarray:
    """diag(μ 1_nv, μ_f, 0) over x = [q̇, ζ, σ], built once per size and weights; read-only."""
    D = np.diag(np.r_[np.full(nv, mu), mu_zoom, 0.0])
    D.flags.writeable = False
    return D
