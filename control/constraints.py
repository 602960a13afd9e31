"""QP constraint families (:class:`.contract.Constraint`): visibility rows (control-barrier form, with the
slack σ it owns and its cost, an :class:`.contract.Objective` of stage 1) and the bounds of the joints and
of the lens. Each can be left out of a controller (the ablations do)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import ConfigError
from .base import StepInput
from .layout import Layout

_SIDE_SIGNS = np.array(((1.0,), (-1.0,)))  #: h = ±(u, v) + const: + on the near sides (u − δ), − on the far ones
_ROW_SIGNS = -_SIDE_SIGNS[:, :, None]  #: the rows' −ḣ = ∓ṗ, (side, coordinate, x)


def _affine_margins(p: np.ndarray, signs: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """signs ⊙ (u, v) + offsets for every point and side, flattened (point, side, coordinate)."""
    h = p[:, None, :2] * signs
    h += offsets
    return h.reshape(-1)


@lru_cache(maxsize=8)
def _rows_template(n: int, nx: int) -> np.ndarray:
    """(n, 2, 2, nx) zeros with the σ column at −1 (every visibility row is relaxed by σ); read-only."""
    G = np.zeros((n, 2, 2, nx))
    G[..., -1] = -1.0
    G.flags.writeable = False
    return G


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
        d = self.delta_min + self.buffer
        offsets = np.array(((-d, -d), (self.width - d, self.height - d)))
        object.__setattr__(self, "_alpha_signs", self.alpha * _SIDE_SIGNS)
        object.__setattr__(self, "_alpha_offsets", self.alpha * offsets)

    stages = (1,)  #: the slack cost: hard rows come before every task

    def rows(self, inp: StepInput, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        n = len(inp.p)
        G = _rows_template(n, lay.nx).copy()  # (point, near/far side, u/v, x), σ column −1
        # −ḣ = ∓ṗ with ṗ = (u̇_i, v̇_i) as functions of x: −ṗ on the near sides, +ṗ on the far ones
        np.multiply(inp.J_p.dot(inp.J_cam).reshape(n, 1, 2, lay.nv), _ROW_SIGNS, out=G[..., lay.qdot])
        np.multiply(inp.dp_dlnf.reshape(n, 1, 2, 1), _ROW_SIGNS, out=G[..., lay.zeta:lay.zeta + 1])
        return G.reshape(4 * n, lay.nx), _affine_margins(inp.p, self._alpha_signs, self._alpha_offsets)

    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        box[1, lay.sigma] = np.inf  # 0 ≤ σ
        return self.rows(inp, lay)

    def contribute(self, H: np.ndarray, c: np.ndarray, inp: StepInput, lay: Layout) -> None:
        """The slack's cost ρ σ + ½ ρ₂ σ²."""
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

    def __post_init__(self) -> None:
        object.__setattr__(self, "_limits", np.array((self.q_min, self.q_max)))
        object.__setattr__(self, "_floor", np.array((-self.v_max, np.zeros_like(self.v_max))))
        object.__setattr__(self, "_ceiling", np.array((np.zeros_like(self.v_max), self.v_max)))

    def bounds(self, q: np.ndarray, dt: float) -> np.ndarray:
        """(lb, ub) as the rows of one 2×nv array."""
        b = (self.gain / dt) * (self._limits - q)
        np.maximum(b, self._floor, out=b)  # past a limit: only come back
        return np.minimum(b, self._ceiling, out=b)

    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> None:
        if inp.q is not None:  # a free camera has no joints
            box[:, lay.qdot] = self.bounds(inp.q, inp.dt)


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

    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> None:
        box[0, lay.zeta], box[1, lay.zeta] = self.bounds(inp.f, inp.dt)
