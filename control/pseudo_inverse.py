"""The paper's control law (eq. 14), generalized to any actuation: v_c = J_cam q̇ and

    q̇ = −(Ĵ J_cam)⁺ (λ s̃ + s_f ḟ),

the least-squares command that makes ṡ = −λ s̃. The zoom feed-forward s_f ḟ is zero in the invariant
spaces (s does not depend on f) and cancels the zoom's own image motion in pixel IBVS."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import lapack

from ..errors import ConfigError


@dataclass(frozen=True)
class PseudoInverseLaw:
    gain: float = 0.3  #: λ (1/s)
    name: str = "pseudo-inverse"

    def __post_init__(self) -> None:
        if not self.gain > 0:
            raise ConfigError(f"controller: gain must be positive (got {self.gain})")

    def command(self, s_tilde: np.ndarray, J_s: np.ndarray, J_cam: np.ndarray, s_f: np.ndarray,
                f_rate: float) -> np.ndarray:
        """q̇ for error s̃, feature Jacobian Ĵ (m×6), camera Jacobian J_cam (6×nv) and zoom rate ḟ."""
        A = J_s @ J_cam
        # minimum-norm least squares by SVD (LAPACK gelss, called directly: numpy's lstsq wrapper costs
        # more than the solve); singular values below 1e-10 σ_max are dropped, so an unobservable
        # direction (the literal three-point space's ω_z) is never commanded
        x = lapack.dgelss(A, self.gain * s_tilde + s_f * f_rate, cond=1e-10)[1]
        return -x[:A.shape[1]]
