"""QP constraint families (:class:`.contract.Constraint`): visibility rows (control-barrier form, with the
slack σ it owns and its cost, an :class:`.contract.Objective` of stage 1) and the bounds of the joints and
of the lens. Each can be left out of a controller (the ablations do)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from ..jit import njit

from ..errors import ConfigError
from .base import StepInput
from .layout import Layout


@njit(cache=True)
def _visibility_rows(G: np.ndarray, h: np.ndarray, J_p: np.ndarray, J_cam: np.ndarray, dp_dlnf: np.ndarray,
                     p: np.ndarray, delta: float, width: float, height: float, alpha: float) -> None:
    """G (4n × (nv + 2)) and h (4n) of the rows −ḣ − σ ≤ α h over x = [q̇, ζ, σ], in place, rows ordered
    (point i, near/far side, c ∈ {u, v}): near h = p_ic − δ (ḣ = ṗ_ic), far h = size_c − δ − p_ic
    (ḣ = −ṗ_ic), size = (W, H), with ṗ_ic = (J_p J_cam)_(2i+c) q̇ + (∂p_ic/∂ln f) ζ."""
    n, nv = p.shape[0], J_cam.shape[1]
    size = (width, height)
    for i in range(n):
        for c in range(2):
            near, far = 4 * i + c, 4 * i + 2 + c
            for j in range(nv):
                p_dot = 0.0
                for k in range(6):
                    p_dot += J_p[2 * i + c, k] * J_cam[k, j]
                G[near, j], G[far, j] = -p_dot, p_dot
            G[near, nv], G[far, nv] = -dp_dlnf[2 * i + c], dp_dlnf[2 * i + c]
            G[near, nv + 1] = G[far, nv + 1] = -1.0
            h[near] = alpha * (p[i, c] - delta)
            h[far] = alpha * (size[c] - delta - p[i, c])


def _visibility_rows_reference(G: np.ndarray, h: np.ndarray, J_p: np.ndarray, J_cam: np.ndarray, dp_dlnf: np.ndarray,
                               p: np.ndarray, delta: float, width: float, height: float, alpha: float) -> None:
    """The plain form of :func:`_visibility_rows`: ṗ over x = [q̇, ζ, σ] for every point at once, −ṗ on the near
    sides (h = p − δ) and +ṗ on the far ones (h = (W, H) − δ − p), σ's column −1."""
    n, nv = len(p), J_cam.shape[1]
    p_dot = np.zeros((n, 2, nv + 2))
    p_dot[..., :nv] = J_p.dot(J_cam).reshape(n, 2, nv)
    p_dot[..., nv] = dp_dlnf.reshape(n, 2)
    rows = np.stack((-p_dot, p_dot), axis=1)  # (point, near/far side, coordinate, x)
    rows[..., nv + 1] = -1.0
    G[:] = rows.reshape(4 * n, nv + 2)
    h[:] = alpha * np.stack((p[:, :2] - delta, np.array((width, height)) - delta - p[:, :2]), axis=1).ravel()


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

    stages = (1,)  #: the slack cost: hard rows come before every task

    def rows(self, inp: StepInput, lay: Layout) -> tuple[np.ndarray, np.ndarray]:
        """(G, h), G x ≤ h: four rows per point (:func:`_visibility_rows`)."""
        rows = 4 * len(inp.p)
        G, h = np.empty((rows, lay.nx)), np.empty(rows)
        _visibility_rows(G, h, inp.J_p, inp.J_cam, inp.dp_dlnf, inp.p, self.delta_min + self.buffer, self.width,
                         self.height, self.alpha)
        return G, h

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
        """(lb, ub) as the rows of one 2×nv array (:func:`_joint_bounds`)."""
        box = np.empty((2, len(q)))
        _joint_bounds(box, q, self._limits, self._floor, self._ceiling, self.gain / dt)
        return box

    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> None:
        if inp.q is not None:  # a free camera has no joints
            _joint_bounds(box, inp.q, self._limits, self._floor, self._ceiling, self.gain / inp.dt)


@njit(cache=True)
def _joint_bounds(box: np.ndarray, q: np.ndarray, limits: np.ndarray, floor: np.ndarray, ceiling: np.ndarray,
                  rate: float) -> None:
    """box[:, :nv] = min(max(rate (limits − q), floor), ceiling) in place, rows (lb, ub), rate = β/dt: past
    a limit the joint may only come back."""
    for side in range(2):
        for j in range(len(q)):
            box[side, j] = min(max(rate * (limits[side, j] - q[j]), floor[side, j]), ceiling[side, j])


def _joint_bounds_reference(box: np.ndarray, q: np.ndarray, limits: np.ndarray, floor: np.ndarray,
                            ceiling: np.ndarray, rate: float) -> None:
    """The plain form of :func:`_joint_bounds`."""
    box[:, :len(q)] = np.minimum(np.maximum(rate * (limits - q), floor), ceiling)


@dataclass(frozen=True)
class LensLimits:
    """The lens range and the zoom-rate limit as bounds on ζ = ḟ/f:
    ln(f_min/f)/dt ≤ ζ ≤ ln(f_max/f)/dt and |ζ| ≤ ḟ_max / f."""

    f_min: float
    f_max: float
    f_rate_max: float  #: m/s

    def bounds(self, f: float, dt: float) -> tuple[float, float]:
        """(lb, ub) of ζ (:func:`_lens_bounds`)."""
        box = np.empty((2, 1))
        _lens_bounds(box, 0, f, dt, self.f_min, self.f_max, self.f_rate_max)
        return float(box[0, 0]), float(box[1, 0])

    def constrain(self, box: np.ndarray, inp: StepInput, lay: Layout) -> None:
        _lens_bounds(box, lay.zeta, inp.f, inp.dt, self.f_min, self.f_max, self.f_rate_max)


@njit(cache=True)
def _lens_bounds(box: np.ndarray, zeta: int, f: float, dt: float, f_min: float, f_max: float,
                 f_rate_max: float) -> None:
    """box[:, ζ] = (min(max(−ḟ_max/f, ln(f_min/f)/dt), 0), max(min(ḟ_max/f, ln(f_max/f)/dt), 0)) in place
    (z = 0 stays feasible when f is outside the range)."""
    rate = f_rate_max / f
    lo = max(-rate, math.log(f_min / f) / dt)
    hi = min(rate, math.log(f_max / f) / dt)
    box[0, zeta], box[1, zeta] = min(lo, 0.0), max(hi, 0.0)


def _lens_bounds_reference(box: np.ndarray, zeta: int, f: float, dt: float, f_min: float, f_max: float,
                           f_rate_max: float) -> None:
    """The plain form of :func:`_lens_bounds`, in Python."""
    rate = f_rate_max / f
    lo = max(-rate, math.log(f_min / f) / dt)
    hi = min(rate, math.log(f_max / f) / dt)
    box[:, zeta] = min(lo, 0.0), max(hi, 0.0)
