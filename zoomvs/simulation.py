"""The servo loop: it owns time and logging. One step (SPEC §4–6, DESIGN "data flow"):

    plant (X_WC, f) ─project─▶ p ─sensor─▶ p̃ ─space─▶ s, Ĵ(ε̂), W ─estimator─▶ ε̂ ─controller─▶ (q̇, ḟ) ─▶ plant

Success is judged on the true camera pose (a simulation knows it), never on ‖s̃‖ alone.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from .camera import ZoomCamera
from .control import QPError, StepInput
from .depth import DepthEstimator
from .errors import ConfigError, GeometryError, TargetLost
from .geometry import points_in_frame, pose_error
from .perception import Observation, Perception
from .sensing import Sensing
from .spaces import FeatureSpace, linearize
from .zoom import UNSEEN, FixedZoom, ZoomRule

LOG_CHUNK = 4096  #: steps of run log allocated at first; the log doubles when full
MAX_STEPS = 2_000_000  #: control steps a run may take (t_max / dt): its log then needs about 2 GB

#: run outcomes; only "converged" is a success
OUTCOMES = {
    "converged": "‖s̃‖ and the servo's estimate of the remaining motion, Ĵ⁺s̃, reached their tolerances and the "
                 "true camera pose error is within tolerance",
    "pose-mismatch": "the stop test passed but the camera pose is outside tolerance along a direction the feature "
                     "Jacobian cannot see (its numerical null space): the features cannot see the remaining error",
    "target-lost": "too few target points were in view for the feature space, and the zoom could not widen the view",
    "not-settled": "under pixel noise, the steady-state pose error at the time limit is above tolerance",
    "stall": "‖s̃‖ stopped decreasing before the stop test passed, and either the estimated remaining motion "
             "Ĵ⁺s̃ did too or what is left of s̃ lies outside Ĵ's range (a false equilibrium of the servo)",
    "timeout": "the time limit was reached before the stop test passed",
    "behind-camera": "a target point went behind the camera",
    "solver-failure": "no QP solver returned a valid command",
}


#: Ĵ's singular values below this fraction of its largest (in tolerance units) span its numerical null space
NULL_SPACE_RCOND = 1e-8


@dataclass(frozen=True)
class Tolerances:
    """When a noise-free run stops and how it is judged (the stop test, in :func:`simulate`):

    stop when ‖s̃‖ < ``features`` **and** the servo's own estimate of the motion still to go, Δx̂ = Ĵ⁺ s̃
    (a camera twist from Ĵ = Ĵ(ε̂), the controller's Jacobian, so the same test for every plant), is below
    ``stop_fraction`` of the pose tolerance: ‖Δt̂‖ < stop_fraction · translation and ‖Δθ̂‖ < stop_fraction ·
    rotation. A feature tolerance alone is not a pose tolerance: along a weakly conditioned direction
    (translation along the optical axis in front of a nearly planar target, singular value ≈ 0.005 of Ĵ
    against ≈ 1 for the others) ‖s̃‖ = 1e-6 can still leave 0.13 mm. The fraction 0.1 leaves a factor 10
    for Ĵ's own errors (Δx̂ is first order and built on the estimated depths and K̂; at the stop of the
    shipped runs the true error is 0.8–1.9 × Δx̂) and costs about ln(10)/λ ≈ 8 s of servo where it binds;
    where it does not (Δx̂ is already that small when ‖s̃‖ < 1e-6), the run stops where it used to.

    When the stop test passes, the true pose is judged: within ``translation`` / ``rotation`` →
    converged; else ``pose-mismatch`` only if what keeps it out of tolerance lies in Ĵ's numerical null
    space (singular values below :data:`NULL_SPACE_RCOND` of the largest): the features cannot see it.
    Otherwise the run was stopped too early by a wrong Ĵ and keeps servoing.

    The stall test fires when the best ‖s̃‖ has not improved by 1 % in ``stall_window`` s and either the
    best estimated remaining motion has not either, or most of s̃ (‖P s̃‖ < ½‖s̃‖, P the projector on Ĵ's
    range) is a residual no camera motion reduces: a false equilibrium, Ĵᵀs̃ ≈ 0, into which Δx̂ itself
    decays. So a pose still converging along a weak direction (‖s̃‖ hardly changes, Δx̂, which weighs
    that direction by 1/σ, does, and s̃ lies in Ĵ's range) is not a stall. Until ‖s̃‖ < ``features``,
    Δx̂ is evaluated 50 times per stall window, then at every step."""

    features: float = 1e-6  #: ‖s − s*‖ below which the run may stop
    translation: float = 1e-4  #: m, largest axis of the pose error for success
    rotation: float = 1e-4  #: rad, total rotation error for success
    stall_window: float = 5.0  #: s without a 1 % improvement of the best ‖s̃‖ and of the best ‖Δx̂‖ → stall
    steady_window: float = 5.0  #: s at the end of a run over which the steady-state pose error is an RMS
    stop_fraction: float = 0.1  #: the estimated remaining motion Δx̂ must be below this fraction of the pose tolerance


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
    def of(cls, J: np.ndarray, s_tilde: np.ndarray, tol: Tolerances) -> "RemainingMotion":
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
        return float(max(math.sqrt(self.dx[:3] @ self.dx[:3]), math.sqrt(self.dx[3:] @ self.dx[3:])))

    @property
    def null_space(self) -> np.ndarray:
        """(k, 6): an orthonormal basis (rows) of Ĵ_T's numerical null space, in tolerance units."""
        S = self.singular_values
        return self.Vt[~(S > NULL_SPACE_RCOND * S[0])] if S[0] > 0 else self.Vt


@dataclass
class Scenario:
    """Everything one run needs. ``make_estimator`` and ``make_plant`` build fresh objects per run; the
    plant has X_WC, f, camera_jacobian() and step(q̇, f_next, dt) (and q for an arm)."""

    name: str
    points_W: np.ndarray
    camera: ZoomCamera
    space: FeatureSpace
    controller: object  #: has command(StepInput) -> Command and a name
    make_estimator: object  #: () -> DepthEstimator
    make_plant: object  #: () -> plant
    zoom: ZoomRule | FixedZoom  #: the zoom policy and its visibility margins (zoom.margins: δ_min, δ_max), the one definition of them
    X_start: np.ndarray
    f_start: float
    X_goal: np.ndarray
    f_goal: float
    dt: float = 0.01
    t_max: float = 60.0
    tolerances: Tolerances = field(default_factory=Tolerances)
    report_time: float = 22.0  #: s, the paper's stated run time: the state there is reported too
    description: str = ""
    settings: dict | None = None  #: the validated experiment configuration, if built from a file
    robot: object = None  #: the arm's Robot, None for a free camera
    estimator: str = ""  #: name of the depth estimator make_estimator builds
    sensing: Sensing = field(default_factory=Sensing)  #: what the controller measures of the image and the lens
    camera_model: ZoomCamera | None = None  #: the controller's K̂(f) if it differs from the camera (calibration error)
    f_rate_max: float = math.inf  #: the lens's zoom-rate limit |ḟ| ≤ ḟ_max (m/s)

    @property
    def steps(self) -> int:
        """Control steps up to the time limit (the first at t = 0); at most :data:`MAX_STEPS`."""
        steps = self.t_max / self.dt + 1
        if not steps <= MAX_STEPS:
            raise ConfigError(f"run.t_max / run.dt = {self.t_max:g} s / {self.dt:g} s asks for {steps:.3g} control steps; "
                              f"a run may take at most {MAX_STEPS:,} (shorten t_max or lengthen dt)")
        return int(round(steps - 1)) + 1

    def desired_image(self) -> np.ndarray:
        return self.camera.project(points_in_frame(self.X_goal, self.points_W), self.f_goal)

    @property
    def f_goal_reading(self) -> float:
        """f̂* = c_f f*: the zoom encoder's reading of the desired image's focal length."""
        return self.sensing.f_scale * self.f_goal

    def desired_intrinsics(self) -> np.ndarray:
        """K̂(f̂*): the controller's camera model at the encoder's reading of the desired image's f."""
        return (self.camera_model or self.camera).intrinsics(self.f_goal_reading)


@dataclass
class RunLog:
    """Per-step record of one run (arrays of equal length k)."""

    t: np.ndarray
    X_WC: np.ndarray  #: (k, 4, 4)
    f: np.ndarray
    f_rate: np.ndarray
    p: np.ndarray  #: (k, n, 2) pixels
    s_tilde: np.ndarray  #: (k, m)
    eps_hat: np.ndarray  #: (k, n)
    eps_true: np.ndarray  #: (k, n)
    twist: np.ndarray  #: (k, 6) camera twist (v, ω) over each step: J_cam v̄ for an arm (encoders), else commanded
    delta: np.ndarray  #: (k,) δ in px
    gradient: np.ndarray  #: (k,) ‖Ĵᵀ s̃‖
    q: np.ndarray  #: (k, nq) joint positions (nq = 0 for a free camera)
    qdot: np.ndarray  #: (k, nv) commanded velocities
    v: np.ndarray  #: (k, nv) mean joint velocities over each step, read from the joint positions (= qdot for a velocity plant)
    slack: np.ndarray  #: (k,) visibility slack σ of the QP (0 for other controllers)
    solve_time: np.ndarray  #: (k,) QP solve time (s)
    active_rows: np.ndarray  #: (k,) active visibility rows
    limits_active: np.ndarray  #: (k,) active joint bounds
    zoom_limited: np.ndarray  #: (k,) 1 where the zoom rate sits on a lens or zoom-rate bound
    solver_failures: np.ndarray  #: (k,) solvers that failed before one answered

    @classmethod
    def allocate(cls, steps: int, n: int, m: int, nq: int, nv: int) -> "RunLog":
        z = np.zeros
        return cls(z(steps), z((steps, 4, 4)), z(steps), z(steps), z((steps, n, 2)), z((steps, m)),
                   z((steps, n)), z((steps, n)), z((steps, 6)), z(steps), z(steps), z((steps, nq)),
                   z((steps, nv)), z((steps, nv)), z(steps), z(steps), z(steps), z(steps), z(steps), z(steps))

    @property
    def capacity(self) -> int:
        return len(self.t)

    def grown(self, capacity: int) -> "RunLog":
        """A copy with room for ``capacity`` steps (the rows so far kept): a run's log grows in chunks, so
        its memory follows the steps it ran, not its time limit."""
        return RunLog(**{name: np.concatenate([value, np.zeros((capacity - len(value), *value.shape[1:]))])
                         for name, value in vars(self).items()})

    def trimmed(self, k: int) -> "RunLog":
        return RunLog(**{name: value[:k] for name, value in vars(self).items()})

    @property
    def error_norm(self) -> np.ndarray:
        """‖s̃‖ per step; NaN pads the rows of fewer features, and a row without features (the target
        lost) is NaN."""
        norm = np.sqrt(np.nansum(self.s_tilde ** 2, axis=1))
        return np.where(np.isnan(self.s_tilde).all(axis=1), np.nan, norm) if self.s_tilde.shape[1] else norm


@dataclass
class Run:
    scenario: Scenario
    log: RunLog
    p_star: np.ndarray
    outcome: str
    message: str
    wall_time: float
    events: list[str] = field(default_factory=list)  #: changes of the points in view (and of the references)

    @property
    def success(self) -> bool:
        return self.outcome == "converged"


def observe(sc: Scenario, plant, s_star: np.ndarray) -> Observation:
    """The exact observation (no sensing effects) at the plant's camera pose and focal length, with the
    desired features s*; raises GeometryError if a point is behind the camera."""
    P_C = points_in_frame(plant.X_WC, sc.points_W)
    K = sc.camera.intrinsics(plant.f)
    p = sc.camera.project(P_C, plant.f, K)
    return Observation(P_C, p, linearize(sc.space, p, K, plant.f), 1.0 / P_C[:, 2], p, plant.f, sc.space, s_star)


def step_input(sc: Scenario, plant, obs: Observation, s_tilde: np.ndarray, eps_hat: np.ndarray,
               t: float = math.inf) -> StepInput:
    """The controller's input for an observation and a depth estimate (of every point), ``t`` s after the
    servo started. δ is the points' margin, or UNSEEN while a point is out of view (the zoom policy then
    zooms out)."""
    J_p = obs.lin.pixel_jacobian(eps_hat if obs.points is None else eps_hat[obs.points])
    delta = sc.camera.border_distance(obs.p) if obs.points is None else UNSEEN
    J_s, s_f = obs.lin.ds_dp @ J_p, obs.lin.s_f
    f_home = sc.f_goal_reading if obs.space.needs_desired_zoom(s_tilde) else None
    weights = obs.space.task_weights(s_tilde)
    if weights is not None:  # the task's metric G: the controllers track G ṡ = −λ G s̃
        s_tilde, J_s, s_f = weights * s_tilde, weights[:, None] * J_s, weights * s_f
    return StepInput(s_tilde, J_s, s_f, J_p, obs.p, obs.lin.d, plant.camera_jacobian(),
                     getattr(plant, "q", None), obs.f, delta, sc.dt, t, f_home)


def simulate(sc: Scenario, on_step=None) -> Run:
    """Run one scenario to convergence, stall, failure or its time limit. ``on_step(k, plant, p)`` is
    called after every control step (a live view paces and draws from it). With too few points in view
    to servo, the camera is held still while the zoom zooms out (at ρ_unseen within the rate limit);
    at the lens's widest that is the outcome target-lost."""
    space, tol = sc.space, sc.tolerances
    p_star = sc.desired_image()
    space.validate(p_star, "desired")
    s_star = space.features(p_star, sc.desired_intrinsics())
    plant = sc.make_plant()
    estimator: DepthEstimator = sc.make_estimator()
    noisy = sc.sensing.noisy
    q = getattr(plant, "q", None)
    dt, n = sc.dt, len(sc.points_W)
    steps = sc.steps
    log = RunLog.allocate(min(steps, LOG_CHUNK), n, len(s_star), 0 if q is None else len(q), plant.nv)
    best = np.empty(log.capacity)  # best ‖s̃‖ so far, for the stall test
    best_motion = np.empty(log.capacity)  # best size of the estimated remaining motion Ĵ⁺s̃ so far, likewise
    window = max(1, int(round(tol.stall_window / dt)))
    stride = max(1, window // 50)  # Ĵ⁺s̃ is sampled 50 times per stall window until ‖s̃‖ < tol.features, then every step
    outcome, message = "timeout", f"time limit {sc.t_max:g} s reached"
    reducible = 1.0  # of the latest Ĵ⁺s̃ evaluation, for the stall test
    unseen_before = False  # a point was out of view at the step before
    waiting = False  # too few points in view at the step before: the servo waited for the zoom
    k_servo = 0  # the step at which the servo started or resumed (its gain starts smoothly from there)
    perception = Perception(sc, estimator, s_star)
    space_in_view, k_view = space, 0
    f_min, f_max = sc.camera.f_range
    f_scale = sc.sensing.f_scale
    start = time.perf_counter()
    k = 0
    for k in range(steps):
        if k == log.capacity:
            log = log.grown(min(steps, 2 * k))
            best = np.concatenate([best, np.empty(log.capacity - k)])
            best_motion = np.concatenate([best_motion, np.empty(log.capacity - k)])
        f = plant.f
        try:
            obs = perception.view(k, plant, log.twist, log.f_rate)
        except TargetLost as exc:
            _log_unseen_state(log, k, sc, plant, estimator.eps)
            f_wider = _zoom_out(sc, plant.f)
            if f_wider is None:
                outcome, message = "target-lost", str(exc)
                if isinstance(sc.zoom, ZoomRule) and sc.zoom.rho_unseen > 0:
                    message += f"; the lens is at its widest ({f_min * 1e3:g} mm)"
                break
            if not waiting:  # the servo cannot run on too few points: it waits for the zoom-out
                perception.events.append(f"{exc}: the servo waits while the zoom zooms out at "
                                         f"{(plant.f - f_wider) / dt * 1e3:.3g} mm/s")
            waiting, unseen_before, space_in_view = True, True, None  # the stall test starts afresh after the wait
            perception.lost(k)
            log.f_rate[k] = (f_wider - plant.f) / dt
            plant.step(np.zeros(plant.nv), f_wider, dt)
            if q is not None:
                log.v[k] = pin.difference(plant.model, log.q[k], plant.q) / dt
                log.twist[k] = plant.camera_jacobian() @ log.v[k]
            continue
        except GeometryError as exc:
            outcome, message = "behind-camera", f"t = {k * dt:.2f} s: {exc}"
            break
        if waiting:
            waiting, k_servo = False, k
        lin, eps_true, eps_hat = obs.lin, obs.eps_true, estimator.eps
        s_tilde = obs.space.error(lin.s, obs.s_star)
        inp = step_input(sc, plant, obs, s_tilde, eps_hat, (k - k_servo) * dt)
        try:
            cmd = sc.controller.command(inp)
        except QPError as exc:
            outcome, message = "solver-failure", f"t = {k * dt:.2f} s: {exc}"
            break
        twist = inp.J_cam @ cmd.qdot
        J, s_task, delta, q = inp.J_s, inp.s_tilde, inp.delta, inp.q  # the task: G s̃ and G Ĵ
        if delta == UNSEEN and not unseen_before:
            perception.events.append(_zoom_out_event(k * dt, n - len(obs.points), cmd.f_rate, f, sc))
        unseen_before = delta == UNSEEN

        err = math.sqrt(s_tilde @ s_tilde)
        gradient = J.T @ s_task
        log.t[k], log.X_WC[k], log.f[k], log.f_rate[k] = k * dt, plant.X_WC, f, cmd.f_rate
        log.p[k], log.eps_hat[k], log.eps_true[k] = obs.p_true[:, :2], eps_hat, eps_true
        log.s_tilde[k, :len(s_tilde)], log.s_tilde[k, len(s_tilde):] = s_tilde, np.nan  # fewer features with points out of view
        log.twist[k], log.gradient[k] = twist, math.sqrt(gradient @ gradient)
        log.delta[k] = delta if obs.p_true is obs.p else sc.camera.border_distance(obs.p_true)
        if q is not None:
            log.q[k] = q
        log.qdot[k], log.v[k], log.slack[k], log.solve_time[k] = cmd.qdot, cmd.qdot, cmd.slack, cmd.solve_time
        log.active_rows[k], log.limits_active[k], log.solver_failures[k] = cmd.active_rows, cmd.limits_active, cmd.solver_failures
        log.zoom_limited[k] = cmd.zoom_limited
        if obs.space is not space_in_view:  # other features: the stall test starts afresh
            space_in_view, k_view = obs.space, k
        best[k] = err if k == k_view else min(err, best[k - 1])
        if not noisy:  # under noise ‖s̃‖ has a floor: the run goes to its time limit, then its steady state is judged
            if err < tol.features or (k - k_view) % stride == 0:  # the stop test (see Tolerances)
                motion = RemainingMotion.of(J, s_task, tol)
                best_motion[k] = motion.size if k == k_view else min(motion.size, best_motion[k - 1])
                reducible = motion.reducible
                if err < tol.features and motion.size < tol.stop_fraction:
                    verdict = _judge_pose(plant.X_WC, sc.X_goal, tol, k * dt, motion)
                    if verdict is not None:  # None: Ĵ underestimated a seen error, the servo goes on
                        outcome, message = verdict
                        break
            else:
                best_motion[k] = best_motion[k - 1]
            if (k - k_view >= window and best[k] > 0.99 * best[k - window]
                    and (reducible < 0.5 or best_motion[k] > 0.99 * best_motion[k - window])):
                outcome = "stall"
                why = (f"and only {reducible:.0%} of it (‖P s̃‖, P the projector on Ĵ's range) is a part some camera "
                       f"motion reduces"
                       if reducible < 0.5 else f"nor has the estimated remaining motion ({best_motion[k]:.3g} × the "
                       f"pose tolerance)")
                message = (f"t = {k * dt:.2f} s: ‖s̃‖ = {err:.3g} has not improved by 1 % in {tol.stall_window:g} s, "
                           f"{why} (‖Ĵᵀs̃‖ = {log.gradient[k]:.3g})")
                break
        if on_step is not None:
            on_step(k, plant, obs.p_true)
        perception.advance(k, obs, inp.J_p, twist, cmd.f_rate / obs.f)
        # the lens is driven to the encoder reading f̂ + ḟ dt, which is the true f = (f̂ + ḟ dt) / c_f
        f_next = (obs.f + cmd.f_rate * dt) / f_scale
        plant.step(cmd.qdot, min(max(f_next, f_min), f_max), dt)
        if q is not None:  # what the arm did (a torque plant lags its command): the depth estimator reads this twist
            log.v[k] = pin.difference(plant.model, q, plant.q) / dt
            log.twist[k] = inp.J_cam @ log.v[k]
    wall = time.perf_counter() - start
    last = k if outcome in ("behind-camera", "solver-failure") else k + 1  # step k was not logged
    log = log.trimmed(last)
    if noisy and outcome == "timeout":
        outcome, message = _judge_steady(log, sc)
    return Run(sc, log, p_star[:, :2], outcome, message, wall, perception.events)


def _at_widest(sc: Scenario, f: float) -> bool:
    """Whether the lens is at its widest (f at f_min, to rounding): no zoom-out is left."""
    return f <= sc.camera.f_range[0] * (1 + 1e-9)


def _zoom_out(sc: Scenario, f: float) -> float | None:
    """The next focal length of a zoom-out at the zoom rule's ρ_unseen within the lens's rate limit, or
    None if the policy does not zoom out for points out of view or the lens is at its widest."""
    if not isinstance(sc.zoom, ZoomRule) or sc.zoom.rho_unseen == 0 or _at_widest(sc, f):
        return None
    return max(f * math.exp(-sc.zoom.rho_unseen * sc.dt), f - sc.f_rate_max * sc.dt, sc.camera.f_range[0])


def _zoom_out_event(t: float, unseen: int, f_rate: float, f: float, sc: Scenario) -> str:
    """The run event at the step a point leaves the view: what the zoom does about it."""
    what = f"t = {t:.2f} s: {unseen} point{'s' if unseen > 1 else ''} out of view"
    them = "them" if unseen > 1 else "it"
    if f_rate < 0:
        return f"{what}: zooming out at {-f_rate * 1e3:.3g} mm/s until every point is back"
    if _at_widest(sc, f):
        return (f"{what}: the lens is at its widest ({sc.camera.f_range[0] * 1e3:g} mm), only the camera's motion "
                f"can bring {them} back")
    return f"{what}: the zoom policy holds f ({sc.zoom.name})"


def _log_unseen_state(log: RunLog, k: int, sc: Scenario, plant, eps_hat: np.ndarray) -> None:
    """Log step k, at which too few points are in view to servo: the true state (pose, f, pixels, δ,
    depths, joints), no features (s̃ is NaN) and no camera motion."""
    P_C = points_in_frame(plant.X_WC, sc.points_W)
    p = sc.camera.project(P_C, plant.f)
    log.t[k], log.X_WC[k], log.f[k], log.p[k] = k * sc.dt, plant.X_WC, plant.f, p[:, :2]
    log.eps_hat[k], log.eps_true[k], log.s_tilde[k] = eps_hat, 1.0 / P_C[:, 2], np.nan
    log.delta[k] = sc.camera.border_distance(p)
    if log.q.shape[1]:
        log.q[k] = plant.q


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
