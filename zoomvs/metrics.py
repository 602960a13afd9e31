"""Run summary (docs/method.md §11): convergence, final pose error, retreat and time to converge, zoom, visibility and
depth figures."""

from __future__ import annotations

import numpy as np

from .geometry import points_in_frame, pose_error
from .runlog import Run
from .simulation import steady_error

#: rad (or m): a joint this far past a limit is outside it; a QP that stops a joint on its bound leaves
#: round-off of about 1e-17 there
JOINT_LIMIT_TOLERANCE = 1e-9

#: the pose error within which a run counts as converged for its *time to converge*: 1 mm of translation
#: per 2 m of mean goal depth of the target points (the paper's scene is 2 m away) and 1 mrad
SETTLE_TRANSLATION_PER_DEPTH = 1e-3 / 2.0  #: m of translation tolerance per m of mean goal depth
SETTLE_ROTATION = 1e-3  #: rad

#: a difference of relative depths below this is the round-off of the division by the mean
RELATIVE_DEPTH_RESOLUTION = 1e-12


def _goal_errors(X_WC: np.ndarray, X_goal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per logged step, the camera centre in the goal camera frame (k, 3; m) and the total rotation angle
    from the goal (k; rad): :func:`~zoomvs.geometry.pose_error` for every step at once."""
    X = np.linalg.solve(X_goal, X_WC) if len(X_WC) else np.zeros((0, 4, 4))
    R = X[:, :3, :3]
    axis = np.stack([R[:, 2, 1] - R[:, 1, 2], R[:, 0, 2] - R[:, 2, 0], R[:, 1, 0] - R[:, 0, 1]], axis=-1)
    # θ = atan2(sin θ, cos θ): accurate at small angles, where arccos of the trace is not
    angle = np.arctan2(0.5 * np.linalg.norm(axis, axis=-1), 0.5 * (np.trace(R, axis1=1, axis2=2) - 1.0))
    return X[:, :3, 3], angle


def retreat(run: Run) -> float:
    """Camera retreat (mm): how far the camera centre moved backwards along the goal camera's optical axis
    beyond both the start and the goal.

    With b(t) = −z(t), z(t) the camera centre's z coordinate in the goal camera frame (b > 0: behind the
    goal, farther from the target), retreat = max(0, max_t b(t) − max(b(0), 0)): the goal is b = 0. A
    camera that only approaches (from in front of or behind the goal) has none; one that backs 5 cm
    behind the farther of start and goal and comes back has 50 mm; one that ends behind the goal without
    converging keeps the retreat it made. The axis is the goal's, fixed for the run: b is then a
    coordinate of the camera position alone, independent of the path and the camera's orientation, and it
    is the depth axis of the target at the goal; along the current (turning) optical axis a sideways
    motion of a tilted camera would count as retreat. For a start rotated about the optical axis
    (IBVS's classical retreat), the two axes coincide.
    """
    position, _ = _goal_errors(run.log.X_WC, run.scenario.X_goal)
    if not len(position):
        return 0.0
    b = -position[:, 2]
    return float(max(0.0, b.max() - max(b[0], 0.0)) * 1e3)


def settle_tolerance(run: Run) -> tuple[float, float]:
    """(m, rad): the pose error within which :func:`time_to_converge` counts the camera as at its goal:
    :data:`SETTLE_TRANSLATION_PER_DEPTH` × the mean depth of the target points in the goal camera frame,
    and :data:`SETTLE_ROTATION`."""
    depth = float(points_in_frame(run.scenario.X_goal, run.scenario.points_W)[:, 2].mean())
    return SETTLE_TRANSLATION_PER_DEPTH * depth, SETTLE_ROTATION


def time_to_converge(run: Run) -> float | None:
    """Time to converge (s): the first logged time from which the true camera pose error stays within
    :func:`settle_tolerance` (the distance of the camera centre from the goal's, and the total rotation
    angle) up to the end of the run; None if the last logged pose is outside it (the run never settled).
    The same definition holds under pixel noise, where the pose jitters and may never settle."""
    position, angle = _goal_errors(run.log.X_WC, run.scenario.X_goal)
    tol_t, tol_r = settle_tolerance(run)
    inside = (np.linalg.norm(position, axis=1) <= tol_t) & (angle <= tol_r)
    if not len(inside) or not inside[-1]:
        return None
    outside = np.flatnonzero(~inside)
    return float(run.log.t[outside[-1] + 1 if len(outside) else 0])


def relative_depths(eps: np.ndarray) -> np.ndarray:
    """The depths Z = 1/ε of each step divided by their mean, (k, n) from the inverse depths (k, n): the
    target's shape, without the common scale that a K-invariant space cannot observe."""
    Z = 1.0 / eps
    return Z / Z.mean(axis=-1, keepdims=True)


def depth_scale(eps_hat: np.ndarray, eps_true: np.ndarray) -> np.ndarray:
    """c = mean Ẑ / mean Z per step, (k,): the common scale of the estimated depths."""
    return (1.0 / eps_hat).mean(axis=-1) / (1.0 / eps_true).mean(axis=-1)


def relative_depth_error(eps_hat: np.ndarray, eps_true: np.ndarray) -> float:
    """max_i |Ẑ_i / mean Ẑ − Z_i / mean Z| of one step, in %; 0 below :data:`RELATIVE_DEPTH_RESOLUTION`."""
    error = float(np.abs(relative_depths(eps_hat) - relative_depths(eps_true)).max())
    return 0.0 if error < RELATIVE_DEPTH_RESOLUTION else error * 100.0


def _pose_figures(run: Run, k: int) -> dict[str, float]:
    e = pose_error(run.log.X_WC[k], run.scenario.X_goal)
    x, y, z = np.abs(e["translation"]) * 1e3
    return {"t": float(run.log.t[k]), "err_x_mm": float(x), "err_y_mm": float(y), "err_z_mm": float(z),
            "yaw_rad": abs(e["yaw"]), "tilt_rad": e["tilt"], "rotation_rad": e["angle"],
            "f_mm": float(run.log.f[k] * 1e3), "error_norm": float(run.log.error_norm[k])}


def _time_lost(outside: np.ndarray, dt: float) -> float:
    """Time with a point outside the image after every point had been inside: points *lost*, as
    opposed to points that started outside and were brought in."""
    if outside.all():
        return 0.0
    first_all_inside = int(np.argmin(outside))
    return float(outside[first_all_inside:].sum() * dt)


def summarize(run: Run) -> dict:
    """Figures of one run. ``final`` is the last step, ``at_report_time`` the state at the paper's run
    time (None if the run ended earlier). Time outside counts steps with any point outside the image
    (or inside the δ_min margin) × dt. ``retreat_mm`` and ``time_to_converge_s`` (None: never settled)
    are defined by :func:`retreat` and :func:`time_to_converge`, within ``settle_translation_mm`` and
    ``settle_rotation_rad``. The depth estimate: the largest |Ẑ − Z|, the largest error of the relative
    depths (:func:`relative_depths`, in %) and the common scale mean Ẑ / mean Z (``depth_scale_observable`` is
    False in a K-invariant space, which cannot observe it)."""
    sc, log = run.scenario, run.log
    k_last = len(log.t) - 1
    cam = sc.camera
    p = log.p
    outside = ~cam.inside(p)
    any_outside = np.asarray(outside.any(axis=1))  # (k,): a point is outside the image at step k
    delta_min = sc.zoom.margins.delta_min
    k_report = int(round(sc.report_time / sc.dt))
    depth_err = np.abs(1.0 / log.eps_hat[-1] - 1.0 / log.eps_true[-1]) * 1e3
    robot = sc.robot
    joints = None
    if robot is not None:
        margin = np.minimum(log.q - robot.q_min, robot.q_max - log.q)  # (k, nq), < 0: outside the limits
        joints = {"min_margin_rad": float(margin.min()), "closest_joint": robot.model.names[int(np.argmin(margin.min(axis=0))) + 1],
                  "steps_outside_limits": int((margin < -JOINT_LIMIT_TOLERANCE).any(axis=1).sum()),
                  "max_speed_ratio": float(np.max(np.abs(log.qdot) / robot.v_max)),
                  "velocity_tracking_rms": float(np.sqrt(np.mean((log.v - log.qdot) ** 2)))}  # rad/s, all joints
    slack_steps = log.slack > 1e-9
    settle_t, settle_r = settle_tolerance(run)
    return {
        "name": sc.name,
        "controller": sc.controller.name,
        "space": sc.space.name,
        "estimator": run.scenario.estimator,
        "zoom": sc.zoom.name,
        "dt": sc.dt,
        "outcome": run.outcome,
        "success": run.success,
        "message": run.message,
        "steps": k_last + 1,
        "time_s": float(log.t[-1]),
        "wall_time_s": run.wall_time,
        "final": _pose_figures(run, k_last),
        "steady": dict(zip(("translation_mm", "rotation_rad"), np.multiply(  # what a noisy run is judged on
            steady_error(log, sc.X_goal, sc.tolerances.steady_window, sc.dt), (1e3, 1.0)).tolist(), strict=True))
        if sc.sensing.noisy else None,
        "steady_window_s": sc.tolerances.steady_window,
        "retreat_mm": retreat(run),
        "time_to_converge_s": time_to_converge(run),
        "settle_translation_mm": settle_t * 1e3,
        "settle_rotation_rad": settle_r,
        "events": list(run.events),
        "at_report_time": _pose_figures(run, k_report) if k_report <= k_last else None,
        "report_time_s": sc.report_time,
        "min_delta_px": float(log.delta.min()),
        "time_outside_image_s": float(any_outside.sum() * sc.dt),
        "time_lost_s": _time_lost(any_outside, sc.dt),
        "points_outside_at_start": int(outside[0].sum()),
        "time_outside_margin_s": float((log.delta < delta_min).sum() * sc.dt),
        "first_step_inside_margin": int(np.argmax(log.delta >= delta_min)) if (log.delta >= delta_min).any() else None,
        "joints": joints,
        "slack_max": float(log.slack.max()),
        "slack_time_s": float(slack_steps.sum() * sc.dt),
        "solver_failures": int(log.solver_failures.sum()),
        "qp_solve_time_median_us": float(np.median(log.solve_time) * 1e6) if log.solve_time.any() else None,
        "final_depth_error_max_mm": float(depth_err.max()),
        "initial_depth_error_max_mm": float(np.abs(1.0 / log.eps_hat[0] - 1.0 / log.eps_true[0]).max() * 1e3),
        "final_relative_depth_error_max_pct": relative_depth_error(log.eps_hat[-1], log.eps_true[-1]),
        "initial_relative_depth_error_max_pct": relative_depth_error(log.eps_hat[0], log.eps_true[0]),
        "final_depth_scale": float(depth_scale(log.eps_hat[-1], log.eps_true[-1])),
        "depth_scale_observable": not sc.space.invariant,
    }
