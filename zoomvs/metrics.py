"""Run summary (SPEC §7): convergence, final pose error, zoom, visibility and depth figures."""

from __future__ import annotations

import numpy as np

from .geometry import pose_error
from .simulation import Run, steady_error


#: rad (or m): a joint this far past a limit is outside it; a QP that stops a joint on its bound leaves
#: round-off of about 1e-17 there
JOINT_LIMIT_TOLERANCE = 1e-9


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
    (or inside the δ_min margin) × dt."""
    sc, log = run.scenario, run.log
    k_last = len(log.t) - 1
    cam = sc.camera
    p = log.p
    outside = ~cam.inside(p)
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
        "steady": dict(zip(("translation_mm", "rotation_rad"), np.multiply(
            steady_error(log, sc.X_goal, sc.tolerances.steady_window, sc.dt), (1e3, 1.0)).tolist())),
        "steady_window_s": sc.tolerances.steady_window,
        "events": list(run.events),
        "at_report_time": _pose_figures(run, k_report) if k_report <= k_last else None,
        "report_time_s": sc.report_time,
        "min_delta_px": float(log.delta.min()),
        "time_outside_image_s": float(outside.any(axis=1).sum() * sc.dt),
        "time_lost_s": _time_lost(outside.any(axis=1), sc.dt),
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
    }
