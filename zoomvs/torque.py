"""A torque-level arm plant on Pinocchio's dynamics, and a zoom motor with a lag and a rate limit.

The controller's joint-velocity command q̇* (held over a control step dt) is tracked by a torque loop
run at sub-steps h = dt / ⌈dt / h_max⌉ with one of two tracking laws (gain K in 1/s):

    computed torque   τ = M(q) K (q̇* − v) + n(q, v)    (one RNEA call with the acceleration K (q̇* − v))
    PD + gravity      τ = K M̄ (q̇* − v) + g(q),   M̄ = diag M(q_home): fixed per-joint gains

τ is clipped to ±τ_max, then v̇ = ABA(q, v, τ) and semi-implicit Euler: v ← v + v̇ h, q ← q ⊕ v h.
The controller uses the plant's own model, so unsaturated computed torque gives v̇ = K (q̇* − v) exactly.
The discrete velocity error then evolves as e ← (1 − hK) e at every configuration (stable for hK < 2).
PD + gravity's modes are 1 − h λ_i(M⁻¹ K M̄): scaling by M̄ keeps joint 7's small inertia (M̄₇₇ ≈ 6.7e-3
kg m²) from setting h, but the inertial coupling of the wrist leaves max λ_i / K = 3.9 at the Panda's
home and 2.9–62 (median 12) over its joint range; at K = 100 s⁻¹, h = 0.25 ms keeps hKλ ≤ 1.6 on 2,000
sampled configurations, while h = 1 ms has hKλ > 2 (unstable) on a third of them. Joint friction and
damping are not modelled.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .arm import ArmPlant
from .plant import lens_stop
from .robot import Robot


def computed_torque(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, e: np.ndarray,
                    gain: float) -> np.ndarray:
    """τ = M(q) K e + n(q, v) = RNEA(q, v, K e), e = q̇* − v."""
    return pin.rnea(model, data, q, v, gain * e)


def pd_gravity(model: pin.Model, data: pin.Data, q: np.ndarray, v: np.ndarray, e: np.ndarray,
               gain: np.ndarray) -> np.ndarray:
    """τ = K_d e + g(q), K_d = K M̄ (a vector of per-joint gains)."""
    return gain * e + pin.computeGeneralizedGravity(model, data, q)


#: tracking law name -> τ(model, data, q, v, e = q̇* − v, gain)
TRACKING: dict[str, Callable[..., np.ndarray]] = {"computed-torque": computed_torque, "pd-gravity": pd_gravity}


class ZoomMotor:
    """Focal length f following its set-point r with a first-order lag τ_z and a rate limit:
    ḟ = clip((r − f) / τ_z, ±ḟ_max), r kept in the lens range (so f stays in it). τ_z = 0: f moves to r at
    the rate limit. Each step is integrated exactly for r constant over it."""

    def __init__(self, f: float, f_range: tuple[float, float], rate_max: float, lag: float = 0.0) -> None:
        self.f_range, self.rate_max, self.lag = f_range, rate_max, lag
        self.reset(f)

    def reset(self, f: float) -> None:
        """Place the lens at f, at rest on its set-point."""
        self.f = self.reference = float(f)

    def step(self, reference: float, dt: float) -> float:
        """Advance dt towards the set-point ``reference``; returns the new f."""
        r = self.reference = lens_stop(reference, self.f_range)
        e, knee = r - self.f, self.lag * self.rate_max  # |e| above the knee: ḟ is rate-limited
        a = abs(e)
        if a - knee >= self.rate_max * dt:  # rate-limited for the whole step
            a -= self.rate_max * dt
        else:  # rate-limited for t₁, then |e| decays as exp(−t/τ_z)
            t1 = max(a - knee, 0.0) / self.rate_max
            a = min(a, knee)
            if self.lag > 0:
                a *= math.exp(-(dt - t1) / self.lag)
        self.f = r - math.copysign(a, e)
        return self.f


class TorqueArmPlant(ArmPlant):
    """The arm driven by joint torques (module docstring), with the interface of
    :class:`~zoomvs.arm.ArmPlant`; ``v`` is the actual joint velocity and ``tau`` the last applied torque.

    The focal length is a :class:`ZoomMotor`'s. The controller commands f_next = f + ḟ dt; the motor's
    set-point takes the commanded increment, r ← f_next + (r − f) (a position servo receiving set-points
    that integrate ḟ), so the lag delays the commanded zoom trajectory by about τ_z whatever dt is.

    The default K = 100 s⁻¹ is a 10 ms velocity lag: about one control step at dt = 0.01 s, 20× faster
    than the fastest rate of the servo (the visibility barrier's α = 5 s⁻¹), with hK = 0.025 at the
    default sub-step and torques M K Δq̇* well inside the Panda's limits for the servo's commands."""

    def __init__(self, robot: Robot, q: np.ndarray, zoom: ZoomMotor, tau_max: np.ndarray,
                 tracking: str = "computed-torque", gain: float = 100.0, substep: float = 2.5e-4) -> None:
        self.robot = robot
        self.model, self.data = robot.model, robot.model.createData()
        self.zoom, self.tau_max, self.substep = zoom, np.asarray(tau_max, dtype=float), substep
        self._law = TRACKING[tracking]
        if tracking == "pd-gravity":
            self._gain = gain * np.diag(pin.crba(self.model, self.data, robot.home))
        else:
            self._gain = gain
        self.set_state(q, zoom.f)

    @property
    def f(self) -> float:
        return self.zoom.f

    def set_state(self, q: np.ndarray, f: float, v: np.ndarray | None = None) -> None:
        """Place the arm at (q, v) (v = 0 if not given) with the lens at rest at f."""
        self.q = np.array(q, dtype=float)
        self.v = np.zeros(self.nv) if v is None else np.array(v, dtype=float)
        self.tau = np.zeros(self.nv)
        self.zoom.reset(f)
        self._update()

    def step(self, qdot: np.ndarray, f_next: float, dt: float) -> None:
        """Track q̇* = ``qdot`` for dt at sub-steps h ≤ ``substep``; move the lens towards f_next."""
        model, data, law, gain = self.model, self.data, self._law, self._gain
        tau_min, tau_max = -self.tau_max, self.tau_max
        n = math.ceil(dt / self.substep - 1e-9)
        h = dt / n
        q, v = self.q, self.v
        for _ in range(n):
            tau = law(model, data, q, v, qdot - v, gain)
            tau.clip(tau_min, tau_max, out=tau)
            v = v + h * pin.aba(model, data, q, v, tau)
            q = pin.integrate(model, q, h * v)
        self.q, self.v, self.tau = q, v, tau
        self.zoom.step(f_next + (self.zoom.reference - self.zoom.f), dt)
        self._update()
