"""QP constraint families: visibility rows (control-barrier form, with the slack σ) and the bounds of the
joints and of the lens. Each can be left out of a controller (the ablations do)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from .base import StepInput
from .layout import Layout


@dataclass(frozen=True)
class VisibilityBarrier:
    """Keep every point δ_min inside every image side: for h ∈ {u − δ, v − δ, W − δ − u, H − δ − v}
    (δ = δ_min + buffer),
    ḣ ≥ −α h − σ with ḣ = ∂h/∂q q̇ + ∂h/∂ln f ζ (∂p/∂q = J_p(ε̂) J_cam). Rows: −ḣ(x) − σ ≤ α h.
    The slack costs ρ σ + ½ ρ₂ σ² (an exact ℓ1 penalty: σ = 0 whenever the rows can be met)."""

    delta_min: float
    width: float
    height: float
    alpha: float = 5.0  #: 1/s
    penalty: float = 1e2
    penalty_quadratic: float = 1.0
    buffer: float = 1.0  #: px kept beyond δ_min, so that the discrete-time barrier settles inside the margin

    def __post_init__(self) -> None:
        if not self.alpha > 0:
            raise ConfigError(f"qp: visibility_alpha must be positive (got {self.alpha})")

    def margins(self, p: np.ndarray) -> np.ndarray:
        """h of every (point, side), ordered (u − δ, v − δ, W − δ − u, H − δ − v) per point (4n,)."""
        d = self.delta_min + self.buffer
        uv = p[:, :2]
        h = np.empty((len(p), 4))
        h[:, :2] = uv - d
        h[:, 2:] = (np.array((self.width, self.height)) - d) - uv
        return h.ravel()

    def rows(self, inp: StepInput, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        n = len(inp.p)
        rates = np.empty((n, 2, lay.nx))  # ṗ = (u̇_i, v̇_i) as functions of x
        rates[:, :, lay.qdot] = (inp.J_p @ inp.J_cam).reshape(n, 2, lay.nv)
        rates[:, :, lay.zeta] = inp.dp_dlnf.reshape(n, 2)
        rates[:, :, lay.sigma] = 0.0
        G = np.empty((n, 4, lay.nx))
        np.negative(rates, out=G[:, :2])  # u − δ, v − δ:         −ṗ − σ ≤ α h
        G[:, 2:] = rates  #                   W − δ − u, H − δ − v: +ṗ − σ ≤ α h
        G[:, :, lay.sigma] = -1.0
        return G.reshape(4 * n, lay.nx), self.alpha * self.margins(inp.p)

    def contribute(self, H: np.ndarray, c: np.ndarray, lay: Layout) -> None:
        H[lay.sigma, lay.sigma] += self.penalty_quadratic
        c[lay.sigma] += self.penalty


@dataclass(frozen=True)
class JointLimits:
    """Joint position limits as velocity bounds over the step, merged with the velocity limits:
    max(−v_max, β (q_min − q)/dt) ≤ q̇ ≤ min(v_max, β (q_max − q)/dt)."""

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    gain: float = 0.5  #: β ∈ (0, 1]: the fraction of the remaining range one step may use

    def bounds(self, q: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        k = self.gain / dt
        lb = np.maximum(-self.v_max, k * (self.q_min - q))
        ub = np.minimum(self.v_max, k * (self.q_max - q))
        return np.minimum(lb, 0.0, out=lb), np.maximum(ub, 0.0, out=ub)  # past a limit: only come back


@dataclass(frozen=True)
class LensLimits:
    """The lens range and the zoom-rate limit as bounds on ζ = ḟ/f:
    ln(f_min/f)/dt ≤ ζ ≤ ln(f_max/f)/dt and |ζ| ≤ ḟ_max / f."""

    f_min: float
    f_max: float
    f_rate_max: float  #: m/s

    def bounds(self, f: float, dt: float) -> tuple[float, float]:
        rate = self.f_rate_max / f
        lo = max(-rate, math.log(self.f_min / f) / dt)
        hi = min(rate, math.log(self.f_max / f) / dt)
        return min(lo, 0.0), max(hi, 0.0)
