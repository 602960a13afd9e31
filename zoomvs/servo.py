"""The servo a user drives: perception, depth estimator and controller composed, one call per control
period (docs/method.md §12.5):

    frame (p̃, f̂) ─perception─▶ s, Ĵ(ε̂) ─estimator─▶ ε̂ ─controller─▶ (q̇, ḟ)

A :class:`Servo` knows nothing of a simulation. It keeps its own history of what the camera did (the
twists and zoom rates its depth estimator reads: for an arm, measured from the joint positions it is
given, so a lagging arm is read as it moved), waits for a zoom-out while too few points are in view, and
restarts its gain's smooth start when it resumes. :func:`~zoomvs.simulation.simulate` drives one with a
plant; on a real arm the loop is

    servo = Servo.from_scenario(load_experiment("panda-qp").scenario)
    while True:
        frame = Frame(pixels, f_reading) if a new image arrived else None   # pixels n×2, NaN rows: not seen
        cmd = servo.step(frame, f_reading, q=q_measured)
        send_joint_velocities(cmd.qdot); send_zoom_rate(cmd.f_rate)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from .camera import ZoomCamera
from .control import Command, Controller, StepInput
from .depth import DepthEstimator
from .errors import TargetLost
from .jit import njit
from .perception import Observation, Perception, homogeneous
from .sensing import Frame
from .spaces import FeatureSpace
from .zoom import UNSEEN, FixedZoom, ZoomRule

if TYPE_CHECKING:
    from .robot import Robot
    from .scenario import Scenario


@dataclass(slots=True)
class ServoState:
    """What the servo saw and asked for at its latest step (logs and stop tests read it)."""

    k: int  #: the step
    s_tilde: np.ndarray  #: s − s* of the points in view
    input: StepInput  #: what the controller read (its task: G s̃ and G Ĵ)
    observation: Observation
    eps_hat: np.ndarray  #: ε̂ of every point, as the controller used it
    command: Command
    twist: np.ndarray  #: the commanded camera twist J_cam q̇ (camera frame)


def step_input(obs: Observation, s_tilde: np.ndarray, eps_hat: np.ndarray, J_cam: np.ndarray, q: np.ndarray | None,
               model: ZoomCamera, dt: float, f_star: float, t: float = math.inf) -> StepInput:
    """The controller's input for an observation and a depth estimate (of every point), ``t`` s after the
    servo started; ``f_star`` = f̂*, the encoder's reading of the desired image's f. δ is the points'
    margin, or UNSEEN while a point is out of view (the zoom policy then zooms out)."""
    J_p, J_s = obs.lin.jacobians(eps_hat if obs.points is None else eps_hat[obs.points])
    delta = model.border_distance(obs.p) if obs.points is None else UNSEEN
    s_f = obs.lin.s_f
    f_home = f_star if obs.space.needs_desired_zoom(s_tilde) else None
    weights = obs.space.task_weights(s_tilde)
    if weights is not None:  # the task's metric G: the controllers track G ṡ = −λ G s̃
        s_tilde, J_s, s_f = weights * s_tilde, weights[:, None] * J_s, weights * s_f
    return StepInput(s_tilde=s_tilde, J_s=J_s, s_f=s_f, J_p=J_p, p=obs.p, dp_dlnf=obs.lin.d, J_cam=J_cam, q=q,
                     f=obs.f, delta=delta, dt=dt, t=t, f_home=f_home)


@njit(cache=True)
def _arm_twist(J: np.ndarray, q_before: np.ndarray, q: np.ndarray, dt: float, twist: np.ndarray) -> None:
    """twist = J (q − q_before)/dt in place (J r × nv, q and q_before nv): the twist of an arm whose joints'
    configurations are vector spaces, so that pin.difference is q − q_before, over a step dt."""
    for r in range(J.shape[0]):
        t = 0.0
        for j in range(J.shape[1]):
            t += J[r, j] * ((q[j] - q_before[j]) / dt)
        twist[r] = t


def _arm_twist_reference(J: np.ndarray, q_before: np.ndarray, q: np.ndarray, dt: float, twist: np.ndarray) -> None:
    """The plain form of :func:`_arm_twist`."""
    twist[:] = J.dot((q - q_before) / dt)


class Servo:
    """Perception, depth estimator and controller composed. ``camera_jacobian`` gives J_cam (v_c = J_cam q̇,
    camera frame): a fixed 6×nv matrix for a free camera, or a :class:`~zoomvs.robot.Robot` whose
    camera frame's Jacobian is computed at each q. ``zoom`` is the policy whose zoom-out (at its ρ_unseen
    within ``f_rate_max``) the servo waits for while too few points are in view; ``between_frames`` is
    "hold" or "predict"."""

    def __init__(self, space: FeatureSpace, p_star: np.ndarray, f_star: float, model: ZoomCamera,
                 controller: Controller, estimator: DepthEstimator, dt: float, camera_jacobian: np.ndarray | Robot,
                 zoom: ZoomRule | FixedZoom | None = None, between_frames: str = "hold",
                 f_rate_max: float = math.inf) -> None:
        self.model, self.controller, self.estimator, self.dt = model, controller, estimator, dt
        self.f_star, self.f_rate_max = f_star, f_rate_max  #: f̂*: the encoder's reading of the desired image's f
        self.zoom = zoom or FixedZoom()
        p_star = homogeneous(p_star)
        self.perception = Perception(space, p_star, model.intrinsics(f_star), model, estimator, dt,
                                     between_frames == "predict")
        self._robot: Robot | None
        self._J_cam: np.ndarray | None
        if isinstance(camera_jacobian, np.ndarray):
            self._robot, self._J_cam, nv = None, camera_jacobian, camera_jacobian.shape[1]
        else:
            self._robot, self._J_cam, nv = camera_jacobian, None, camera_jacobian.model.nv
            self._data = camera_jacobian.model.createData()
            #: every joint's configuration space is a vector space (revolute, prismatic, …: no joint has
            #: nq > nv, as a free-flyer, spherical or unbounded joint has), so pin.difference is q₁ − q₀
            self._vector_space = camera_jacobian.model.nq == camera_jacobian.model.nv
            self._nq = camera_jacobian.model.nq
        self.k = 0  #: control steps taken
        self.state: ServoState | None = None  #: of the latest step that servoed (not a wait)
        self.waiting = False  #: too few points in view at the latest step: the camera was held for a zoom-out
        self._twists, self._f_rates = np.zeros((64, 6)), np.zeros(64)  # what the camera did at each step
        self._k_servo = 0  # the step at which the servo started or resumed (its gain starts smoothly there)
        self._unseen = False  # a point was out of view at the step before
        self._previous: tuple[np.ndarray, np.ndarray] | None = None  # (q, J_cam) of the step before (an arm)
        self.nv = nv

    @classmethod
    def from_scenario(cls, sc: Scenario, J_cam: np.ndarray | None = None) -> Servo:
        """The servo of a scenario (a fresh depth estimator); for a free camera ``J_cam`` is its Jacobian
        (by default its plant's: the twist components its ``dofs`` command)."""
        jacobian: np.ndarray | Robot
        if sc.robot is not None:
            jacobian = sc.robot
        else:
            jacobian = sc.make_plant().camera_jacobian() if J_cam is None else J_cam
        return cls(sc.space, sc.desired_image(), sc.f_goal_reading, sc.camera_model or sc.camera, sc.controller,
                   sc.make_estimator(), sc.dt, jacobian, sc.zoom, sc.sensing.between_frames, sc.f_rate_max)

    @property
    def events(self) -> list[str]:
        """What changed, with its time: the points in view, the references, zoom-outs and waits."""
        return self.perception.events

    @property
    def s_star(self) -> np.ndarray:
        return self.perception.s_star

    def camera_jacobian(self, q: np.ndarray | None) -> np.ndarray:
        """J_cam at q (6×nv, camera frame; Pinocchio LOCAL for an arm)."""
        if self._robot is None:
            assert self._J_cam is not None  # a free camera's, fixed at construction
            return self._J_cam
        if q is None:
            raise ValueError("servo.step: an arm's servo needs its joint positions q")
        # the camera frame's Jacobian alone (the joints that carry it), in one call: computeJointJacobians and
        # getFrameJacobian's answer to rounding (the tests hold them to 1e-12), ≈ 2 µs less a step
        return pin.computeFrameJacobian(self._robot.model, self._data, q, self._robot.camera_frame, pin.LOCAL)

    def step(self, frame: Frame | None, f_measured: float, q: np.ndarray | None = None,
             J_cam: np.ndarray | None = None) -> Command:
        """One control period: the frame delivered now (None: no new image), the zoom encoder's reading
        f̂ and, for an arm, the joint positions q (``J_cam`` if the caller has computed it at q). Returns
        (q̇, ḟ) — for a free camera q̇ is the commanded twist components — with the step's diagnostics;
        ``waiting`` while too few points are in view (the camera is held, the zoom zooms out). Raises
        :class:`~zoomvs.errors.TargetLost` when too few points are in view at the lens's widest (or
        without a zoom-out policy), and the controller's QPError if no solver answered."""
        k, dt = self.k, self.dt
        if self._robot is not None and q is not None:
            q = np.array(q, dtype=float)  # a copy: the caller may change its q in place
            if q.shape != (self._nq,):  # before Pinocchio reads it
                raise ValueError(f"servo.step: q of shape {q.shape}; the arm has {self._nq} joint positions")
        J_cam = self.camera_jacobian(q) if J_cam is None else J_cam
        self._read_motion(k, q, J_cam)
        try:
            obs = self.perception.view(k, frame, f_measured, self._twists, self._f_rates)
        except TargetLost as exc:
            return self._wait(k, f_measured, exc)
        if self.waiting:
            self.waiting, self._k_servo = False, k
        eps_hat, s_tilde = self.estimator.eps, obs.s_tilde
        inp = step_input(obs, s_tilde, eps_hat, J_cam, q, self.model, dt, self.f_star, (k - self._k_servo) * dt)
        cmd = self.controller.command(inp)
        twist = J_cam.dot(cmd.qdot)
        unseen = inp.delta == UNSEEN
        if unseen and not self._unseen:
            assert obs.points is not None  # a point is out of view: the points in view are a subset
            self.events.append(self._zoom_out_event(k * dt, len(self.perception.p_star) - len(obs.points),
                                                    cmd.f_rate, obs.f))
        self._unseen = unseen
        if self.perception.motion is not None:  # the image is predicted between frames
            self.perception.advance(k, obs, inp.J_p, twist, cmd.f_rate / obs.f)
        self._record(k, twist, cmd.f_rate)
        self.state = ServoState(k, s_tilde, inp, obs, eps_hat, cmd, twist)
        self.k = k + 1
        return cmd

    def _read_motion(self, k: int, q: np.ndarray | None, J_cam: np.ndarray) -> None:
        """An arm: the twist of step k − 1 as the arm moved it, J_cam(q_{k−1}) Δq / dt (a lagging arm
        differs from its command); Δq = q − q_{k−1} where every joint's configuration is a vector space
        (:func:`_arm_twist`), else pin.difference."""
        if self._robot is None or q is None:
            return
        if self._previous is not None:
            q_before, J_before = self._previous
            if self._vector_space:
                _arm_twist(J_before, q_before, q, self.dt, self._twists[k - 1])
            else:
                self._twists[k - 1] = J_before.dot(pin.difference(self._robot.model, q_before, q) / self.dt)
        self._previous = (q, J_cam)

    def _record(self, k: int, twist: np.ndarray, f_rate: float) -> None:
        if k == len(self._f_rates):
            self._twists = np.concatenate([self._twists, np.zeros_like(self._twists)])
            self._f_rates = np.concatenate([self._f_rates, np.zeros_like(self._f_rates)])
        self._twists[k], self._f_rates[k] = twist, f_rate

    def _wait(self, k: int, f: float, lost: TargetLost) -> Command:
        """Too few points in view: hold the camera and zoom out at ρ_unseen within the rate limit, or
        raise ``lost`` (with the lens's state) if no zoom-out is left."""
        f_min = self.model.f_range[0]
        zoom = self.zoom
        if not isinstance(zoom, ZoomRule) or zoom.rho_unseen == 0 or self._at_widest(f):
            if isinstance(zoom, ZoomRule) and zoom.rho_unseen > 0:
                raise TargetLost(f"{lost}; the lens is at its widest ({f_min * 1e3:g} mm)") from None
            raise lost
        f_wider = max(f * math.exp(-zoom.rho_unseen * self.dt), f - self.f_rate_max * self.dt, f_min)
        f_rate = (f_wider - f) / self.dt
        if not self.waiting:  # the servo cannot run on too few points: it waits for the zoom-out
            self.events.append(f"{lost}: the servo waits while the zoom zooms out at {-f_rate * 1e3:.3g} mm/s")
        self.waiting, self._unseen = True, True
        self.perception.lost(k)
        self._record(k, np.zeros(6), f_rate)
        self.k = k + 1
        return Command(qdot=np.zeros(self.nv), f_rate=f_rate, waiting=True)

    def _at_widest(self, f: float) -> bool:
        """Whether the lens is at its widest (f̂ at f_min, to rounding): no zoom-out is left."""
        return f <= self.model.f_range[0] * (1 + 1e-9)

    def _zoom_out_event(self, t: float, unseen: int, f_rate: float, f: float) -> str:
        """The event at the step a point leaves the view: what the zoom does about it."""
        what = f"t = {t:.2f} s: {unseen} point{'s' if unseen > 1 else ''} out of view"
        them = "them" if unseen > 1 else "it"
        if f_rate < 0:
            return f"{what}: zooming out at {-f_rate * 1e3:.3g} mm/s until every point is back"
        if self._at_widest(f):
            return (f"{what}: the lens is at its widest ({self.model.f_range[0] * 1e3:g} mm), only the camera's "
                    f"motion can bring {them} back")
        return f"{what}: the zoom policy holds f ({self.zoom.name})"
