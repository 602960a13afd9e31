"""The simulation: a :class:`~zoomvs.servo.Servo` driven with a plant, a camera and a sensor; it owns
time, logging and the judgement of the run. One step (docs/method.md §12.5; the judgement §11):

    plant (X_WC, f) ─project─▶ p ─sensor─▶ p̃ ─servo─▶ (q̇, ḟ) ─▶ plant

Success is judged on the true camera pose (a simulation knows it), never on ‖s̃‖ alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .control import QPError, StepInput
from .errors import GeometryError, TargetLost
from .geometry import points_in_frame, pose_error
from .jit import njit
from .perception import Observation
from .plant import Plant, has_joints
from .runlog import Run, RunLog
from .scenario import Scenario, Tolerances
from .servo import Servo, ServoState
from .servo import step_input as servo_input
from .spaces import FeatureSpace, linearize

LOG_CHUNK = 4096  #: steps of run log allocated at first; the log doubles when full

#: Ĵ's singular values below this fraction of its largest (in tolerance units) span its numerical null space
NULL_SPACE_RCOND = 1e-8


@lru_cache(maxsize=8)
def _tolerance_scale(translation: float, rotation: float) -> np.ndarray:
    scale = np.repeat((translation, rotation), 3)
    scale.flags.writeable = False
    return scale


@dataclass(frozen=True)
class RemainingMotion:
    """The servo's estimate of the camera motion still to go, Δx̂ = Ĵ⁺ s̃, in tolerance units: Ĵ's
    columns are scaled by the translation and rotation tolerances (Ĵ_T = Ĵ diag(t_tol·1₃, r_tol·1₃)), so
    that its conditioning and null space do not depend on units, and the pseudo-inverse drops singular
    values below :data:`NULL_SPACE_RCOND` of the largest. ``size`` is max(‖Δt̂‖/t_tol, ‖Δθ̂‖/r_tol)."""

    dx: np.ndarray  #: (6,) Δx̂ = −Ĵ_T⁺ s̃ (the twist that takes s to s*), tolerance units
    singular_values: np.ndarray  #: (6,) of Ĵ_T, decreasing
    Vt: np.ndarray  #: (6, 6) right singular vectors of Ĵ_T (rows)
    reducible: float = 1.0  #: ‖P s̃‖ / ‖s̃‖, P the projector on Ĵ's range: the part of s̃ some camera motion reduces

    @classmethod
    def of(cls, J: np.ndarray, s_tilde: np.ndarray, tol: Tolerances) -> RemainingMotion:
        """Δx̂ of the feature Jacobian J at the error s̃: J_T = U S Vt (LAPACK's divide-and-conquer SVD, its
        QR-iteration driver if that does not converge), k singular values above :data:`NULL_SPACE_RCOND` of
        the largest, c = U_kᵀ s̃, Δx̂ = −V_k S_k⁻¹ c and reducible = ‖c‖ / ‖s̃‖. Raises np.linalg.LinAlgError if
        neither SVD converges (J not finite). Called from Python, not compiled: the stop test evaluates it at
        every tenth step or so, and a kernel, ≈ 10 µs faster a call (≈ 1 µs a step), took 4 s to compile
        (numba's np.linalg.svd) on a run's first call."""
        J_T = J * _tolerance_scale(tol.translation, tol.rotation)
        U, S, Vt, info = lapack.dgesdd(J_T, full_matrices=len(J_T) < 6)
        if info != 0:  # the divide-and-conquer SVD did not converge (never seen): the QR-iteration driver
            U, S, Vt, info = lapack.dgesvd(J_T, full_matrices=len(J_T) < 6)
            if info != 0:
                raise np.linalg.LinAlgError(f"SVD of the feature Jacobian did not converge (LAPACK info {info})")
        if len(S) < 6:  # fewer features than DOF: the missing singular values are zero
            S = np.concatenate([S, np.zeros(6 - len(S))])
        k = int(np.count_nonzero(S > NULL_SPACE_RCOND * S[0])) if S[0] > 0 else 0
        c = s_tilde.dot(U[:, :k])
        norm = math.sqrt(s_tilde.dot(s_tilde))
        return cls(-(c / S[:k]).dot(Vt[:k]), S, Vt, math.sqrt(c.dot(c)) / norm if norm > 0 else 1.0)

    @property
    def size(self) -> float:
        v, w = self.dx[:3], self.dx[3:]
        return max(math.sqrt(v.dot(v)), math.sqrt(w.dot(w)))

    @property
    def null_space(self) -> np.ndarray:
        """(k, 6): an orthonormal basis (rows) of Ĵ_T's numerical null space, in tolerance units."""
        S = self.singular_values
        return self.Vt[~(S > NULL_SPACE_RCOND * S[0])] if S[0] > 0 else self.Vt




def observe(sc: Scenario, plant: Plant, s_star: np.ndarray) -> Observation:
    """The exact observation (no sensing effects, every point in view) at the plant's camera pose and
    focal length, with the desired features s*; raises GeometryError if a point is behind the camera."""
    K = sc.camera.intrinsics(plant.f)
    p = sc.camera.project(points_in_frame(plant.X_WC, sc.points_W), plant.f, K)
    lin = linearize(sc.space, p, K, plant.f)
    return Observation(p=p, lin=lin, f=plant.f, space=sc.space, s_star=s_star, s_tilde=sc.space.error(lin.s, s_star))


def step_input(sc: Scenario, plant: Plant, obs: Observation, s_tilde: np.ndarray, eps_hat: np.ndarray,
               t: float = math.inf) -> StepInput:
    """The scenario's controller input at a plant's state (:func:`zoomvs.servo.step_input`)."""
    return servo_input(obs, s_tilde, eps_hat, plant.camera_jacobian(), getattr(plant, "q", None),
                       sc.camera_model or sc.camera, sc.dt, sc.f_goal_reading, t)


def true_image(sc: Scenario, plant: Plant) -> tuple[np.ndarray, np.ndarray, float]:
    """The target as the true camera sees it from the plant: (p, ε, δ), the homogeneous pixels
    p = K(f) P_C / Z (n×3), the inverse depths ε = 1/Z and the border distance δ (negative when a point
    is outside the image); raises the camera's GeometryError if a point is behind the camera."""
    P_C = points_in_frame(plant.X_WC, sc.points_W)
    p = sc.camera.project(P_C, plant.f)
    return p, 1.0 / P_C[:, 2], sc.camera.border_distance(p)


def simulate(sc: Scenario, on_step: Callable[[int, Plant, np.ndarray], None] | None = None) -> Run:
    """Run one scenario to convergence, stall, failure or its time limit: a :class:`~zoomvs.servo.Servo`
    driven with the scenario's plant, camera and sensor. Each step: project the target with the true
    camera, log the true state, let the sensor deliver its frame, step the servo, judge (the stop and
    stall tests of :class:`StopTest`), move the plant. ``on_step(k, plant, p)`` is called after every
    control step that servoed (a live view paces and draws from it). With too few points in view to
    servo, the servo holds the camera while the zoom zooms out; at the lens's widest that is the outcome
    target-lost."""
    dt, n = sc.dt, len(sc.points_W)
    sc.space.validate(sc.desired_image(), "desired")
    plant = sc.make_plant()
    servo = Servo.from_scenario(sc, plant.camera_jacobian() if sc.robot is None else None)
    sensor = sc.sensing.sensor(dt)
    arm = plant if has_joints(plant) else None  # its joint positions and velocities are logged
    steps = sc.steps
    log = RunLog.allocate(min(steps, LOG_CHUNK), n, len(servo.s_star), len(arm.q) if arm is not None else 0, plant.nv)
    # under noise ‖s̃‖ has a floor: the run goes to its time limit, then its steady state is judged
    judge = None if sc.sensing.noisy else StopTest(sc, steps)
    outcome, message = "timeout", f"time limit {sc.t_max:g} s reached"
    start = time.perf_counter()
    k = 0
    for k in range(steps):
        if k == log.capacity:
            log = log.grown(min(steps, 2 * k))
        q = arm.q if arm is not None else None
        try:
            p_true, eps_true, delta = true_image(sc, plant)
        except GeometryError as exc:
            outcome, message = "behind-camera", f"t = {k * dt:.2f} s: {exc}"
            break
        log.record(k, t=k * dt, X_WC=plant.X_WC, f=plant.f, p=p_true[:, :2], eps_true=eps_true, delta=delta)
        if arm is not None:
            log.q[k] = q
        f_read = sensor.read_focal_length(plant.f)
        frame = sensor.deliver(k, p_true, eps_true, f_read, None if delta >= 0 else sc.camera.inside(p_true))
        J_cam = plant.camera_jacobian()
        try:
            cmd = servo.step(frame, f_read, q, J_cam)
        except TargetLost as exc:
            log.record(k, eps_hat=servo.estimator.eps, s_tilde=())
            outcome, message = "target-lost", str(exc)
            break
        except QPError as exc:
            outcome, message = "solver-failure", f"t = {k * dt:.2f} s: {exc}"
            break
        except GeometryError as exc:
            outcome, message = "behind-camera", f"t = {k * dt:.2f} s: {exc}"
            break
        if cmd.waiting:  # the true state, no features (s̃ is NaN) and no camera motion
            log.record(k, f_rate=cmd.f_rate, eps_hat=servo.estimator.eps, s_tilde=())
            if judge is not None:
                judge.restart()
        else:
            state = servo.state
            assert state is not None, "a step that servoed (not a wait) leaves its state"
            inp = state.input
            descent = inp.J_s.T.dot(inp.s_tilde)  # Ĵᵀ s̃ of the task
            gradient = math.sqrt(descent.dot(descent))
            log.record(k, f_rate=cmd.f_rate, s_tilde=state.s_tilde, eps_hat=state.eps_hat, twist=state.twist,
                       gradient=gradient, qdot=cmd.qdot, v=cmd.qdot, slack=cmd.slack, solve_time=cmd.solve_time,
                       active_rows=cmd.active_rows, limits_active=cmd.limits_active,
                       solver_failures=cmd.solver_failures, zoom_limited=cmd.zoom_limited)
            verdict = None if judge is None else judge.verdict(k, state, plant.X_WC, gradient)
            if verdict is not None:
                outcome, message = verdict
                break
            if on_step is not None:
                on_step(k, plant, p_true)
        # the lens is driven to the encoder reading f̂ + ḟ dt, which is the true f = (f̂ + ḟ dt) / c_f
        plant.step(cmd.qdot, (f_read + cmd.f_rate * dt) / sc.sensing.f_scale, dt)
        if arm is not None:  # what the arm did (a torque plant lags its command)
            log.v[k] = pin.difference(arm.model, q, arm.q) / dt
            log.twist[k] = J_cam.dot(log.v[k])
    wall = time.perf_counter() - start
    last = k if outcome in ("behind-camera", "solver-failure") else k + 1  # step k was not logged
    log = log.trimmed(last)
    if sc.sensing.noisy and outcome == "timeout":
        outcome, message = _judge_steady(log, sc)
    return Run(scenario=sc, log=log, p_star=sc.desired_image()[:, :2], outcome=outcome, message=message,
               wall_time=wall, events=servo.events)


class StopTest:
    """The stop and stall tests of a noise-free run (see :class:`Tolerances`), fed the servo's state at
    each step that servoed. Both start afresh when the features change (another visible subset) and
    after a wait for the zoom-out."""

    def __init__(self, sc: Scenario, steps: int) -> None:
        self.tol, self.dt, self.X_goal = sc.tolerances, sc.dt, sc.X_goal
        self.best = [0.0] * steps  # best ‖s̃‖ so far
        self.best_motion = [0.0] * steps  # best size of the estimated remaining motion Ĵ⁺s̃ so far
        self.window = max(1, int(round(self.tol.stall_window / sc.dt)))
        # Ĵ⁺s̃ is sampled 50 times per stall window until ‖s̃‖ < tol.features, then every step
        self.stride = max(1, self.window // 50)
        self.reducible = 1.0  # of the latest Ĵ⁺s̃ evaluation
        self.space: FeatureSpace | None = sc.space  # the features judged (None after a wait)
        self.k_view = 0  # the step they began

    def restart(self) -> None:
        """The servo waited: the tests start afresh at its next step."""
        self.space = None

    def verdict(self, k: int, state: ServoState, X_WC: np.ndarray, gradient: float) -> tuple[str, str] | None:
        """(outcome, message) if the run ends at step k (converged, pose-mismatch or stall), else None."""
        tol, best, best_motion = self.tol, self.best, self.best_motion
        J, s_task = state.input.J_s, state.input.s_tilde  # the task: G Ĵ and G s̃
        err = math.sqrt(state.s_tilde.dot(state.s_tilde))
        if state.observation.space is not self.space:  # other features: the tests start afresh
            self.space, self.k_view = state.observation.space, k
        k_view = self.k_view
        best[k] = err if k == k_view else min(err, best[k - 1])
        if err < tol.features or (k - k_view) % self.stride == 0:
            motion = RemainingMotion.of(J, s_task, tol)
            size = motion.size
            best_motion[k] = size if k == k_view else min(size, best_motion[k - 1])
            self.reducible = motion.reducible
            if err < tol.features and size < tol.stop_fraction:
                verdict = _judge_pose(X_WC, self.X_goal, tol, k * self.dt, motion)
                if verdict is not None:  # None: Ĵ underestimated a seen error, the servo goes on
                    return verdict
        else:
            best_motion[k] = best_motion[k - 1]
        w = self.window
        if (k - k_view >= w and best[k] > 0.99 * best[k - w]
                and (self.reducible < 0.5 or best_motion[k] > 0.99 * best_motion[k - w])):
            return "stall", _stall_message(k * self.dt, err, tol, self.reducible, best_motion[k], gradient)
        return None


def _stall_message(t: float, err: float, tol: Tolerances, reducible: float, motion: float, gradient: float) -> str:
    why = (f"and only {reducible:.0%} of it (‖P s̃‖, P the projector on Ĵ's range) is a part some camera motion reduces"
           if reducible < 0.5 else f"nor has the estimated remaining motion ({motion:.3g} × the pose tolerance)")
    return (f"t = {t:.2f} s: ‖s̃‖ = {err:.3g} has not improved by 1 % in {tol.stall_window:g} s, {why} "
            f"(‖Ĵᵀs̃‖ = {gradient:.3g})")


def steady_error(log: RunLog, X_goal: np.ndarray, window: float, dt: float) -> tuple[float, float]:
    """RMS over the last ``window`` s of the largest-axis translation error (m) and of the rotation
    error (rad) of the true camera pose."""
    k = max(1, int(round(window / dt)))
    errors = [pose_error(X, X_goal) for X in log.X_WC[-k:]]
    translation = np.array([np.abs(e["translation"]).max() for e in errors])
    rotation = np.array([e["angle"] for e in errors])
    return float(np.sqrt(np.mean(translation ** 2))), float(np.sqrt(np.mean(rotation ** 2)))


def _judge_steady(log: RunLog, sc: Scenario) -> tuple[str, str]:
    """A noisy run reached its time limit: converged if its steady-state pose error is within tolerance."""
    tol = sc.tolerances
    translation, rotation = steady_error(log, sc.X_goal, tol.steady_window, sc.dt)
    figures = (f"steady-state pose error (RMS over the last {tol.steady_window:g} s): translation "
               f"{translation * 1e3:.3g} mm, rotation {rotation:.3g} rad")
    if translation <= tol.translation and rotation <= tol.rotation:
        return "converged", f"with noisy sensing, {figures}"
    return "not-settled", f"with noisy sensing, {figures}: above the tolerance"


def _judge_pose(X_WC: np.ndarray, X_goal: np.ndarray, tol: Tolerances, t: float,
                motion: RemainingMotion | None = None) -> tuple[str, str] | None:
    """The stop test passed at time t: converged if the true pose is within tolerance; else pose-mismatch
    if the error that keeps it out of tolerance lies in the numerical null space of the servo's Ĵ (the
    features cannot see it), else None (Ĵ underestimated a seen error: the servo goes on). Without
    ``motion`` any error outside tolerance is a pose-mismatch."""
    e = pose_error(X_WC, X_goal)
    dt_max, angle = float(np.abs(e["translation"]).max()), e["angle"]
    if dt_max <= tol.translation and angle <= tol.rotation:
        return "converged", f"converged at t = {t:.2f} s"
    text = (f"features converged at t = {t:.2f} s but the camera pose did not: translation "
            f"error {dt_max * 1e3:.3g} mm, rotation error {angle:.3g} rad (yaw {e['yaw']:.3g} rad)")
    if motion is None:
        return "pose-mismatch", text
    unseen, seen = unseen_error(X_WC, X_goal, tol, motion)
    if np.linalg.norm(seen[:3]) > 1.0 or np.linalg.norm(seen[3:]) > 1.0:
        return None
    return "pose-mismatch", f"{text}; the features cannot see {describe_direction(unseen, tol)}"


def unseen_error(X_WC: np.ndarray, X_goal: np.ndarray, tol: Tolerances,
                 motion: RemainingMotion) -> tuple[np.ndarray, np.ndarray]:
    """The pose error as a camera-frame twist (the goal's position in the camera frame, and the rotation
    vector of the goal's orientation) in tolerance units, split into its part in Ĵ's numerical null space
    and the rest: (unseen, seen)."""
    X = np.linalg.solve(X_WC, X_goal)
    e = np.concatenate([X[:3, 3] / tol.translation, pin.log3(X[:3, :3]) / tol.rotation])
    N = motion.null_space
    unseen = N.T @ (N @ e)
    return unseen, e - unseen


_AXES = ("the camera's x axis", "the camera's y axis", "the optical axis")


def describe_direction(twist: np.ndarray, tol: Tolerances) -> str:
    """Name the dominant part of a camera-frame twist in tolerance units: "rotation about the optical
    axis (0.3 rad)", "translation along the camera's x axis (1.2 mm)", or an axis in camera coordinates."""
    v, w = twist[:3] * tol.translation, twist[3:] * tol.rotation
    rotation = np.linalg.norm(twist[3:]) >= np.linalg.norm(twist[:3])
    a = w if rotation else v
    size = float(np.linalg.norm(a))
    if size == 0.0:
        return "no error"
    u = a / size
    i = int(np.argmax(np.abs(u)))
    axis = _AXES[i] if abs(u[i]) > 0.99 else f"the axis ({u[0]:.2f}, {u[1]:.2f}, {u[2]:.2f}) of the camera frame"
    return f"rotation about {axis} ({size:.3g} rad)" if rotation else f"translation along {axis} ({size * 1e3:.3g} mm)"
