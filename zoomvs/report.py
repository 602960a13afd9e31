"""Reports of runs: PNG figures of the kinds the paper shows and a Markdown page per run, plus the
comparison table of several runs beside the paper's Tables 1 and 2."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import BoundaryNorm  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from .control import QPController  # noqa: E402
from .files import atomic_write, write_text  # noqa: E402
from .geometry import points_in_frame, pose_error  # noqa: E402
from .metrics import depth_scale, relative_depth_error, relative_depths, settle_tolerance, time_to_converge  # noqa: E402
from .runlog import Run  # noqa: E402
from .scenario import OUTCOMES  # noqa: E402


def save_figure(fig: plt.Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically (110 dpi, tight bounding box), close it and return
    ``path``."""
    with atomic_write(path) as handle:
        fig.savefig(handle, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


#: One colour per role in every figure, for the replay page to use too: the desired image, the start, a
#: point outside the image, the limits (lens, margins, tolerances), and each controller: a run's
#: trajectories, its current image points and its main curves are in its controller's colour.
COLORS: dict[str, str] = {
    "desired": "#2ca02c",  # green
    "start": "#7f7f7f",  # grey
    "outside": "#d62728",  # red
    "limit": "#404040",  # dark grey
    "qp": "#1f77b4",  # blue
    "pseudo-inverse": "#ff7f0e",  # orange
}
#: the x, y, z components of a pose error (none of the colours above)
AXIS_COLORS = ("#9467bd", "#8c564b", "#17becf")
#: the joints, cycled with a solid then a dashed line (none of the colours above)
JOINT_COLORS = ("#9467bd", "#8c564b", "#e377c2", "#bcbd22", "#17becf")
#: |ḟ| below this (m/s; 1 nm of focal length per second) is round-off and drawn as 0
ZOOM_RATE_RESOLUTION = 1e-9
#: the floors of the pose error's log axes: smaller errors are drawn on them
TRANSLATION_FLOOR_MM = 1e-6
ROTATION_FLOOR_RAD = 1e-9
#: a slack σ up to this is no slack (the summary's threshold)
SLACK_RESOLUTION = 1e-9


def _duration(mask: np.ndarray, t: np.ndarray) -> str:
    """How long ``mask`` holds over the logged times: "throughout", or "for X s of T s"."""
    if mask.all():
        return "throughout"
    return f"for {np.diff(t)[mask[:-1]].sum():.2f} s of {t[-1]:.2f} s"


def _power(x: float) -> str:
    """1e-06 as "1e-6"."""
    mantissa, exponent = f"{x:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def current_color(run: Run) -> str:
    """The colour of the run's controller, for its trajectories and current points."""
    return COLORS[run.scenario.controller.name]


def _margins(zoom) -> list[tuple[float, str, str]]:
    """(δ, line style, label) of the zoom policy's margins."""
    return [(zoom.margins.delta_min, "--", "δ_min"), (zoom.margins.delta_max, ":", "δ_max")]


def _finish(ax: plt.Axes, ylabel: str, xlabel: str | None = None, **legend) -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.legend(**legend)
    ax.grid(alpha=0.3)


def _title(run: Run, what: str) -> str:
    return f"{run.scenario.name}: {what} ({run.scenario.controller.name})"


def _draw_image_frame(ax: plt.Axes, run: Run) -> None:
    """The image border and the δ_min / δ_max margins."""
    W, H = run.scenario.camera.width, run.scenario.camera.height
    ax.add_patch(Rectangle((0, 0), W, H, fill=False, lw=1.5, color="k", label="image border"))
    for d, style, label in _margins(run.scenario.zoom):
        ax.add_patch(Rectangle((d, d), W - 2 * d, H - 2 * d, fill=False, ls=style, color=COLORS["limit"], lw=0.8,
                               label=f"{label} = {d:g} px margin"))


def _goal_at(run: Run, f: float) -> np.ndarray | None:
    """The image of the target from the goal pose at focal length f (what the servo converges to when the
    zoom ends elsewhere than f*), or None where f is within 0.5 % of f* (then it is the desired image)."""
    sc = run.scenario
    if abs(f / sc.f_goal - 1.0) < 0.005:
        return None
    return sc.camera.project(points_in_frame(sc.X_goal, sc.points_W), f)


def _current_points(ax: plt.Axes, run: Run, k: int, ms: float, **kw) -> None:
    """The image points at step k: the controller's colour inside the image, red outside."""
    p = run.log.p[k]
    inside = run.scenario.camera.inside(p)
    ax.plot(p[inside, 0], p[inside, 1], "o", color=current_color(run), ms=ms, **kw)
    ax.plot(p[~inside, 0], p[~inside, 1], "o", color=COLORS["outside"], ms=ms, **kw)


def plot_image(run: Run, path: Path) -> Path:
    """Image-point trajectories with the border and the δ_min / δ_max margins."""
    cam, log = run.scenario.camera, run.log
    W, H = cam.width, cam.height
    fig, ax = plt.subplots(figsize=(6.5, 6.5))
    _draw_image_frame(ax, run)
    ax.plot(log.p[:, :, 0], log.p[:, :, 1], color=current_color(run), lw=0.8)
    ax.plot([], [], color=current_color(run), lw=0.8, label="trajectory")
    ax.plot(log.p[0, :, 0], log.p[0, :, 1], "^", color=COLORS["start"], label="start")
    ax.plot(run.p_star[:, 0], run.p_star[:, 1], "*", color=COLORS["desired"], ms=11, label=f"desired (f* = {run.scenario.f_goal * 1e3:g} mm)")
    goal = _goal_at(run, log.f[-1])
    if goal is not None:
        ax.plot(goal[:, 0], goal[:, 1], "*", mfc="none", color=COLORS["desired"], ms=14,
                label="goal pose seen at the final f")
    _current_points(ax, run, -1, 9, mfc="none")
    ax.plot([], [], "o", mfc="none", color=current_color(run), ms=9, label=f"final (f = {log.f[-1] * 1e3:.1f} mm)")
    if (~cam.inside(log.p[-1])).any():
        ax.plot([], [], "o", mfc="none", color=COLORS["outside"], ms=9, label="final, outside the image")
    lo = min(0.0, log.p[..., 0].min(), log.p[..., 1].min()) - 20
    hi = max(W, H, log.p[..., 0].max(), log.p[..., 1].max()) + 20
    ax.set_xlim(lo, hi)
    ax.set_ylim(hi, lo)  # v grows downwards
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(_title(run, "image-point trajectories"))
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.09), ncol=3, fontsize=7)
    return save_figure(fig, path)


DASHED = (0, (4, 2))  #: the components of an error, drawn over its total (thick, solid)


def _log_error(ax: plt.Axes, t: np.ndarray, values: np.ndarray, floor: float, **kw) -> None:
    """|values| on a log axis, those below ``floor`` drawn on it."""
    ax.plot(t, np.maximum(np.abs(values), floor), **kw)


def plot_pose_error(run: Run, path: Path) -> Path:
    """The camera pose error on log axes, with the tolerance of the time to converge."""
    errors = [pose_error(X, run.scenario.X_goal) for X in run.log.X_WC]
    t = run.log.t
    tol_t, tol_r = settle_tolerance(run)
    settled = time_to_converge(run)
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained")
    tr = np.array([e["translation"] for e in errors]) * 1e3
    _log_error(a, t, np.linalg.norm(tr, axis=1), TRANSLATION_FLOOR_MM, color=current_color(run), lw=2.5, label="distance")
    for i, axis in enumerate("xyz"):
        _log_error(a, t, tr[:, i], TRANSLATION_FLOOR_MM, color=AXIS_COLORS[i], lw=1, ls=DASHED, label=f"|{axis}|")
    a.axhline(tol_t * 1e3, color=COLORS["limit"], ls="--", lw=1, label=f"converged: {tol_t * 1e3:.3g} mm")
    _log_error(b, t, [e["angle"] for e in errors], ROTATION_FLOOR_RAD, color=current_color(run), lw=2.5, label="total angle")
    _log_error(b, t, [e["yaw"] for e in errors], ROTATION_FLOOR_RAD, color=AXIS_COLORS[2], lw=1, ls=DASHED, label="about z (|yaw|)")
    _log_error(b, t, [e["tilt"] for e in errors], ROTATION_FLOOR_RAD, color=AXIS_COLORS[0], lw=1, ls=DASHED, label="tilt of the optical axis")
    b.axhline(tol_r, color=COLORS["limit"], ls="--", lw=1, label=f"converged: {tol_r * 1e3:g} mrad")
    for ax, floor, unit in ((a, TRANSLATION_FLOOR_MM, "mm"), (b, ROTATION_FLOOR_RAD, "rad")):
        ax.set_yscale("log")
        ax.set_ylim(bottom=floor)
        ax.text(0.01, 0.02, f"smaller than {_power(floor)} {unit}: drawn on the axis", transform=ax.transAxes, fontsize=7, color=COLORS["limit"])
        if settled is not None:
            ax.axvline(settled, color=COLORS["limit"], ls=":", lw=1)
    if settled is not None:
        a.plot([], [], color=COLORS["limit"], ls=":", lw=1, label=f"converged from {settled:.2f} s\n(pose within both)")
    _finish(a, "translation error (mm)", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    _finish(b, "rotation error (rad)", "t (s)", fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1))
    a.set_title(_title(run, "camera pose error in the goal frame"))
    return save_figure(fig, path)


def plot_feature_error(run: Run, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(run.log.t, run.log.error_norm, color=current_color(run), label="‖s − s*‖")
    ax.axhline(run.scenario.tolerances.features, color=COLORS["limit"], ls="--", label="tolerance")
    ax.set_title(_title(run, f"error in the {run.scenario.space.name} space"))
    _finish(ax, "‖s − s*‖", "t (s)")
    return save_figure(fig, path)


def plot_zoom(run: Run, path: Path) -> Path:
    """The focal length within the lens range [f_min, f_max], and the visibility margin δ."""
    log = run.log
    f_min, f_max = (x * 1e3 for x in run.scenario.camera.f_range)
    f = log.f * 1e3
    fig, (a, b) = plt.subplots(2, 1, figsize=(7.5, 5.5), sharex=True)
    a.plot(log.t, f, color=current_color(run), lw=3.5, alpha=0.6, label="f")
    a.axhline(run.scenario.f_goal * 1e3, color=COLORS["desired"], ls=":", label=f"f* = {run.scenario.f_goal * 1e3:g} mm (desired image)")
    a.axhline(f_min, color=COLORS["limit"], ls="--", lw=1, label=f"f_min = {f_min:g} mm (lens at its widest)")
    a.axhline(f_max, color=COLORS["limit"], ls="-.", lw=1, label=f"f_max = {f_max:g} mm (lens at its longest)")
    span = f_max - f_min
    a.set_ylim(f_min - 0.06 * span, f_max + 0.06 * span)
    at_min, at_max = f <= f_min * (1 + 1e-9), f >= f_max * (1 - 1e-9)
    at_limit = [f"at f_min {_duration(at_min, log.t)}" if at_min.any() else "",
                f"at f_max {_duration(at_max, log.t)}" if at_max.any() else ""]
    _finish(a, "focal length (mm)", fontsize=7, loc="center right")
    b.plot(log.t, log.delta, color=current_color(run), label="δ (smallest distance of a point to the border)")
    for d, style, label in _margins(run.scenario.zoom):
        b.axhline(d, color=COLORS["limit"], ls=style, lw=1, label=f"{label} = {d:g} px")
    b.axhline(0, color=COLORS["outside"], lw=1, label="image border: below, a point is outside")
    _finish(b, "δ (px)", "t (s)", fontsize=7)
    limits = ", ".join(x for x in at_limit if x)
    a.set_title(_title(run, "zoom and visibility margin") + f"\nlens {limits or 'never at a limit'}")
    return save_figure(fig, path)


def plot_depth(run: Run, path: Path) -> Path:
    """Estimated vs true depths, absolute and relative to their mean (their shape): a K-invariant space
    cannot observe the depths' common scale, so Ẑ may settle at c·Z."""
    log = run.log
    n = log.eps_hat.shape[1]
    cmap = plt.get_cmap("viridis", n)
    fig, (a, b) = plt.subplots(2, 1, figsize=(8, 6.5), sharex=True)
    for ax, true, est in ((a, 1.0 / log.eps_true, 1.0 / log.eps_hat),
                          (b, relative_depths(log.eps_true), relative_depths(log.eps_hat))):
        for i in range(n):
            ax.plot(log.t, true[:, i], color=cmap(i), lw=0.9)
            ax.plot(log.t, est[:, i], color=cmap(i), ls="--", lw=1.1)
        ax.plot([], [], "k-", lw=0.9, label="true")
        ax.plot([], [], "k--", lw=1.1, label="estimated")
    scale = depth_scale(log.eps_hat, log.eps_true)
    shape = relative_depth_error(log.eps_hat[-1], log.eps_true[-1])
    _finish(a, "depth Z, Ẑ (m)", fontsize=8)
    _finish(b, "Z / mean Z,  Ẑ / mean Ẑ", "t (s)", fontsize=8)
    b.set_title("relative depths (each divided by the mean of its set): the target's shape", fontsize=9)
    sm = matplotlib.cm.ScalarMappable(cmap=cmap, norm=BoundaryNorm(np.arange(0.5, n + 1), n))
    bar = fig.colorbar(sm, ax=[a, b], ticks=np.arange(1, n + 1), pad=0.02)
    bar.set_label("point")
    if run.scenario.space.invariant:
        note = (f"The {run.scenario.space.name} features cannot observe a common scale of the depths: Ẑ may settle at c·Z.\n"
                f"Here c = mean Ẑ / mean Z = {scale[-1]:.3f} at the end ({scale[0]:.3f} at the start); "
                f"the relative depths (below) agree within {shape:.2g} % at the end.")
    else:
        note = (f"mean Ẑ / mean Z = {scale[-1]:.3f} at the end ({scale[0]:.3f} at the start); "
                f"the relative depths (below) agree within {shape:.2g} % at the end")
    a.set_title(_title(run, f"estimated vs true depth, {run.scenario.estimator} estimator") + "\n" + note, fontsize=9)
    return save_figure(fig, path)


def plot_camera_frames(run: Run, path: Path, count: int = 6) -> Path:
    """The camera image at ``count`` times of the run, spaced geometrically (the start moves fastest):
    border, margins, desired points, each point's trajectory so far and the current points (the
    controller's colour inside the image, red outside)."""
    cam, log = run.scenario.camera, run.log
    last = len(log.t) - 1
    frames = np.unique(np.r_[0, np.geomspace(min(50, last) or 1, max(last, 1), count - 1)].round().astype(int)) if last else np.zeros(1, int)
    cols = min(3, len(frames))
    rows = -(-len(frames) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 3.5 * rows + 0.8), sharex=True, sharey=True, squeeze=False,
                             layout="constrained")
    color = current_color(run)
    for ax, k in zip(axes.flat, frames):
        _draw_image_frame(ax, run)
        ax.plot(log.p[:k + 1, :, 0], log.p[:k + 1, :, 1], color=color, lw=0.6, alpha=0.7)
        ax.plot(run.p_star[:, 0], run.p_star[:, 1], "*", color=COLORS["desired"], ms=11)
        goal = _goal_at(run, log.f[k])
        if goal is not None:
            ax.plot(goal[:, 0], goal[:, 1], "*", mfc="none", color=COLORS["desired"], ms=13)
        _current_points(ax, run, k, 4.5)
        ax.set_xlim(-60, cam.width + 60)
        ax.set_ylim(cam.height + 60, -60)
        ax.set_aspect("equal")
        ax.set_title(f"t = {log.t[k]:.2f} s, f = {log.f[k] * 1e3:.1f} mm", fontsize=9)
    for ax in axes.flat[len(frames):]:
        ax.set_visible(False)
    for ax in axes[-1]:
        ax.set_xlabel("u (px)")
    for ax in axes[:, 0]:
        ax.set_ylabel("v (px)")
    handles = [Line2D([], [], color="k", lw=1.5, label="image border"),
               Line2D([], [], color=COLORS["limit"], ls="--", lw=0.8, label="δ_min margin"),
               Line2D([], [], color=COLORS["limit"], ls=":", lw=0.8, label="δ_max margin"),
               Line2D([], [], ls="", marker="*", color=COLORS["desired"], ms=11, label=f"desired (f* = {run.scenario.f_goal * 1e3:g} mm)"),
               Line2D([], [], color=color, lw=0.6, label="trajectory so far"),
               Line2D([], [], ls="", marker="o", color=color, ms=5, label="current, in the image"),
               Line2D([], [], ls="", marker="o", color=COLORS["outside"], ms=5, label="current, outside the image")]
    if any(_goal_at(run, log.f[k]) is not None for k in frames):
        handles.append(Line2D([], [], ls="", marker="*", mfc="none", color=COLORS["desired"], ms=13, label="goal pose seen at the panel's f"))
    fig.legend(handles=handles, loc="outside lower center", ncol=4, fontsize=8, frameon=False)
    fig.suptitle(_title(run, "the camera image"), fontsize=10)
    return save_figure(fig, path)


def resolved_zoom_rate(f_rate: np.ndarray) -> np.ndarray:
    """ḟ (m/s) with round-off (|ḟ| < :data:`ZOOM_RATE_RESOLUTION`) set to 0."""
    return np.where(np.abs(f_rate) < ZOOM_RATE_RESOLUTION, 0.0, f_rate)


def plot_zoom_rate(run: Run, path: Path) -> Path:
    """ḟ within the lens's rate limit ±ḟ_max; round-off below :data:`ZOOM_RATE_RESOLUTION` drawn as 0."""
    log = run.log
    rate = resolved_zoom_rate(log.f_rate) * 1e3
    fig, ax = plt.subplots(figsize=(7.5, 3.4))
    ax.plot(log.t, rate, color=current_color(run), label="ḟ")
    ax.axhline(0, color="k", lw=0.6)
    limit = run.scenario.f_rate_max * 1e3
    if np.isfinite(limit):
        for sign in (1, -1):
            ax.axhline(sign * limit, color=COLORS["limit"], ls="--", lw=1, label=f"±ḟ_max = {limit:g} mm/s (rate limit)" if sign > 0 else None)
        ax.set_ylim(-1.1 * limit, 1.1 * limit)
    floor = f"|ḟ| < {_power(ZOOM_RATE_RESOLUTION * 1e3)} mm/s drawn as 0"
    what = f"zoom rate: 0 throughout ({floor})" if not rate.any() else f"zoom rate ({floor})"
    ax.set_title(_title(run, what), fontsize=10)
    _finish(ax, "ḟ (mm/s)", "t (s)", fontsize=8, loc="center right")
    return save_figure(fig, path)


def plot_joints(run: Run, path: Path) -> Path:
    """Each joint's position as a fraction of its range: 0 and 1 are the URDF limits."""
    robot = run.scenario.robot
    log = run.log
    fig, ax = plt.subplots(figsize=(7.5, 4))
    span = robot.q_max - robot.q_min
    for j in range(log.q.shape[1]):
        ax.plot(log.t, (log.q[:, j] - robot.q_min[j]) / span[j], color=JOINT_COLORS[j % len(JOINT_COLORS)],
                ls="-" if j < len(JOINT_COLORS) else "--", label=robot.model.names[j + 1])
    ax.axhline(0.0, color=COLORS["limit"], ls="--", lw=1)
    ax.axhline(1.0, color=COLORS["limit"], ls="--", lw=1, label="limits")
    ax.set_title(_title(run, "joint positions within their limits"))
    _finish(ax, "(q − q_min) / (q_max − q_min)", "t (s)", fontsize=7, ncol=2)
    return save_figure(fig, path)


def plot_qp(run: Run, path: Path) -> Path:
    """The QP's slack and active constraints, one panel per quantity that is ever non-zero (the
    visibility rows always); the title names those zero throughout."""
    log = run.log
    series = [("slack σ", "slack σ\n(px/s)", np.where(log.slack > SLACK_RESOLUTION, log.slack, 0.0), "value"),
              ("active visibility rows", "active\nvisibility rows", log.active_rows, "count"),
              ("joint bounds active", "joint bounds\nactive", log.limits_active, "count"),
              ("zoom rate on a bound", "zoom rate on a\nlens/rate bound", log.zoom_limited.astype(float), "flag")]
    shown = [s for s in series if s[2].any() or s[0] == "active visibility rows"]
    zero = [name for name, _, values, _ in series if not values.any()]
    fig, axes = plt.subplots(len(shown), 1, figsize=(7.5, 1.2 + 1.5 * len(shown)), sharex=True, squeeze=False)
    for ax, (_, label, values, kind) in zip(axes[:, 0], shown):
        used = f"{'yes' if kind == 'flag' else 'non-zero'} {_duration(values > 0, log.t)}"
        if kind == "value":
            ax.plot(log.t, values, color=current_color(run), label=used)
        else:
            ax.step(log.t, values, where="post", color=current_color(run), label=used)
            top = max(int(values.max()), 1)
            ax.yaxis.set_major_locator(MaxNLocator(integer=True, nbins=min(top, 4) + 1))
            ax.set_ylim(-0.15 * top, 1.15 * top)
            if kind == "flag":
                ax.set_yticks([0, 1], ["no", "yes"])
        _finish(ax, label, fontsize=7, loc="upper right")
        ax.yaxis.label.set_size(8)
    axes[-1, 0].set_xlabel("t (s)")
    axes[0, 0].set_title(_title(run, "QP diagnostics") + (f"\n0 throughout: {', '.join(zero)}" if zero else ""), fontsize=10)
    return save_figure(fig, path)


FIGURES = {"image": plot_image, "camera_frames": plot_camera_frames, "pose_error": plot_pose_error,
           "feature_error": plot_feature_error, "zoom": plot_zoom, "zoom_rate": plot_zoom_rate, "depth": plot_depth}


def figures_for(run: Run) -> dict:
    """The figures that apply to a run: joints for an arm, diagnostics for a QP controller."""
    figures = dict(FIGURES)
    if run.log.q.shape[1]:
        figures["joints"] = plot_joints
    if isinstance(run.scenario.controller, QPController):
        figures["qp"] = plot_qp
    return figures


def _fmt(x: Any, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}g}"
    return str(x)


def _seconds(x: float | None, unit: str = " s") -> str:
    """A time in s, or "–" (a run that never settled has no time to converge)."""
    return "–" if x is None else f"{x:.2f}{unit}"


def _settle(summary: dict[str, Any]) -> str:
    return f"{summary['settle_translation_mm']:.3g} mm / {summary['settle_rotation_rad'] * 1e3:g} mrad"


def summary_lines(summary: dict[str, Any], paper: dict[str, Any] | None) -> list[str]:
    """The run summary as text lines (printed by the CLI, embedded in the report)."""
    fin, rep = summary["final"], summary["at_report_time"]
    lines = [
        f"experiment      {summary['name']}  ({summary['controller']} controller, {summary['space']} space, {summary['estimator']} depth, zoom {summary['zoom']}, dt {summary['dt']:g} s)",
        f"outcome         {summary['outcome']}{' (success)' if summary['success'] else ' (FAILURE)'}: {summary['message']}",
        f"steps / time    {summary['steps']} steps, {summary['time_s']:.2f} s simulated, {summary['wall_time_s']:.3f} s wall",
        f"final error     |x| {fin['err_x_mm']:.4g} mm  |y| {fin['err_y_mm']:.4g} mm  |z| {fin['err_z_mm']:.4g} mm  "
        f"yaw {fin['yaw_rad']:.3g} rad  tilt {fin['tilt_rad']:.3g} rad",
        *([] if summary["steady"] is None else [  # a noisy run: the figures it is judged on
            f"steady state    RMS over the last {summary['steady_window_s']:g} s: translation (largest axis) "
            f"{summary['steady']['translation_mm']:.4g} mm, rotation {summary['steady']['rotation_rad']:.3g} rad"]),
        f"final zoom      f = {fin['f_mm']:.2f} mm",
        f"retreat         {summary['retreat_mm']:.3g} mm back along the goal optical axis beyond the start and the goal; "
        + (f"time to converge {_seconds(summary['time_to_converge_s'])} (pose within {_settle(summary)} from then on)"
           if summary["time_to_converge_s"] is not None else
           f"time to converge – (the pose did not stay within {_settle(summary)} to the end)"),
        f"visibility      min δ = {summary['min_delta_px']:.1f} px; points outside the image for {summary['time_outside_image_s']:.2f} s "
        f"({summary['points_outside_at_start']} outside at the start); δ < δ_min for {_fmt(summary['time_outside_margin_s'])} s",
        f"depth estimate  max |Ẑ − Z| = {summary['final_depth_error_max_mm']:.3g} mm at the end ({summary['initial_depth_error_max_mm']:.3g} mm at the start); "
        f"relative depths Ẑ/mean Ẑ within {summary['final_relative_depth_error_max_pct']:.2g} % of Z/mean Z ({summary['initial_relative_depth_error_max_pct']:.2g} % at the start); "
        f"common scale mean Ẑ / mean Z = {summary['final_depth_scale']:.3f}" + ("" if summary["depth_scale_observable"] else " (unobservable in this space)"),
    ]
    if summary["joints"] is not None:
        j = summary["joints"]
        lines.append(f"joint limits    smallest margin {j['min_margin_rad']:.4g} rad ({j['closest_joint']}); "
                     f"{j['steps_outside_limits']} steps outside the limits; peak |q̇|/q̇_max = {j['max_speed_ratio']:.2f}; "
                     f"velocity tracking RMS {j['velocity_tracking_rms']:.3g} rad/s")
    events = summary["events"]
    if len(events) > 1 or (events and "all points in view" not in events[0]):  # not all in view at some time
        lines.append("in view         " + "; ".join(events[:6]) + (f"; … ({len(events)} changes)" if len(events) > 6 else ""))
    if summary["controller"] == "qp":
        lines.append(f"QP              slack used for {summary['slack_time_s']:.2f} s (max σ = {summary['slack_max']:.3g}); "
                     f"{summary['solver_failures']} solver failures; solve time median {summary['qp_solve_time_median_us']:.0f} µs")
    if rep is not None:
        lines.append(f"at t = {summary['report_time_s']:g} s     |x| {rep['err_x_mm']:.4g} mm  |y| {rep['err_y_mm']:.4g} mm  "
                     f"|z| {rep['err_z_mm']:.4g} mm  yaw {rep['yaw_rad']:.3g} rad  f = {rep['f_mm']:.2f} mm  ‖s̃‖ = {rep['error_norm']:.3g}")
    if paper is not None:
        err = paper.get("error_mm")
        parts = [f"paper {paper['label']}:"]
        if err is not None:
            parts.append(f"|x| {err[0]:g} mm  |y| {err[1]:g} mm  |z| {err[2]:g} mm")
        if paper.get("final_f_mm") is not None:
            parts.append(f"final f {paper['final_f_mm']:g} mm")
        if paper.get("matlab_time_s") is not None:
            parts.append(f"MATLAB run time {paper['matlab_time_s']:g} s")
        lines.append("paper (reported) " + "  ".join(parts[1:]) + f"  [{paper['label']}]")
    return lines


def write_figures(run: Run, fig_dir: Path) -> dict[str, Path]:
    return {name: plot(run, fig_dir / f"{name}.png") for name, plot in figures_for(run).items()}


def write_run_report(run: Run, summary: dict[str, Any], paper: dict[str, Any] | None, out_dir: Path,
                     log_name: str = "log.npz", comparisons: list[tuple[dict[str, Any], str]] = (),
                     set_keys: str = "") -> Path:
    """Figures in ``out_dir/figures`` and ``out_dir/report.md``. ``comparisons`` are (summary, folder
    relative to out_dir) of the same experiment run with other controllers, shown side by side;
    ``set_keys`` the keys set from the command line (``--set …``), if any."""
    figures = write_figures(run, out_dir / "figures")
    sc = run.scenario
    md = [f"# {sc.name}", "", sc.description, "",
          *([f"Keys set on the command line, over the experiment file's: `{set_keys}`", ""] if set_keys else []),
          "## Summary", "", "```", *summary_lines(summary, paper), "```", "",
          f"Outcome `{summary['outcome']}`: {OUTCOMES[summary['outcome']]}.", "",
          "Success is judged on the true camera pose: ‖s − s*‖ below its tolerance **and** the pose error within "
          f"{sc.tolerances.translation * 1e3:g} mm / {sc.tolerances.rotation:g} rad.", "",
          "Retreat: how far the camera centre went back along the goal camera's optical axis beyond both the "
          "start and the goal (the figure of Gans, Hutchinson and Corke's visual-servo performance tests). Time to "
          "converge: the first time from which the true pose error stays within "
          f"{summary['settle_translation_mm']:.3g} mm (1 mm per 2 m of mean goal depth of the target points) and "
          f"{summary['settle_rotation_rad'] * 1e3:g} mrad; – if the run never settled.", "",
          "As in the paper's simulation, every point is projected even when it lies outside the image; the "
          "report counts the time any point spent outside.", "",
          f"Run log: `{log_name}` (numpy .npz, no pickle).", ""]
    if comparisons:
        md += ["## Controllers side by side", "", side_by_side([summary] + [s for s, _ in comparisons]), ""]
        for s, folder in comparisons:
            md += [f"{s['controller']}: log `{folder}/log.npz`", "",
                   f"![image, {s['controller']}]({folder}/figures/image.png)", ""]
    for name, path in figures.items():
        md += [f"![{name}](figures/{path.name})", ""]
    report = out_dir / "report.md"
    write_text(report, "\n".join(md))
    return report


def side_by_side(summaries: list[dict[str, Any]]) -> str:
    """One column per controller: convergence, pose error, time to converge, retreat, visibility, joint
    limits, zoom, QP use."""
    rows = [
        ("outcome", lambda s: s["outcome"]),
        ("time (s)", lambda s: f"{s['time_s']:.2f}"),
        ("final error in x, y, z (mm, absolute)", lambda s: f"{s['final']['err_x_mm']:.3g}, {s['final']['err_y_mm']:.3g}, {s['final']['err_z_mm']:.3g}"),
        ("final rotation error (rad)", lambda s: f"{s['final']['rotation_rad']:.2g}"),
        ("time to converge (s)", lambda s: _seconds(s["time_to_converge_s"], "")),
        ("retreat (mm)", lambda s: f"{s['retreat_mm']:.3g}"),
        ("min δ (px)", lambda s: f"{s['min_delta_px']:.1f}"),
        ("time with a point outside the image (s)", lambda s: f"{s['time_outside_image_s']:.2f}"),
        ("time inside the δ_min margin (s)", lambda s: _fmt(s["time_outside_margin_s"])),
        ("smallest joint-limit margin (rad)", lambda s: f"{s['joints']['min_margin_rad']:.3g} ({s['joints']['closest_joint']})" if s["joints"] else "–"),
        ("steps outside the joint limits", lambda s: str(s["joints"]["steps_outside_limits"]) if s["joints"] else "–"),
        ("peak joint speed / limit", lambda s: f"{s['joints']['max_speed_ratio']:.2f}" if s["joints"] else "–"),
        ("final f (mm)", lambda s: f"{s['final']['f_mm']:.2f}"),
        ("slack used (s)", lambda s: f"{s['slack_time_s']:.2f}"),
        ("solver failures", lambda s: str(s["solver_failures"])),
    ]
    head = "| | " + " | ".join(s["controller"] for s in summaries) + " |"
    lines = [head, "|---|" + "---|" * len(summaries)]
    lines += [f"| {label} | " + " | ".join(get(s) for s in summaries) + " |" for label, get in rows]
    return "\n".join(lines)


def comparison_table(rows: list[tuple[dict[str, Any], dict[str, Any] | None]]) -> str:
    """Markdown table of several runs, with the paper's figures where the run reproduces one."""
    head = ("| experiment | space | depth | outcome | t end (s) | \\|x\\| mm | \\|y\\| mm | \\|z\\| mm | yaw (rad) | final f (mm) "
            "| retreat (mm) | time to converge (s) | min δ (px) | outside (s) | at 22 s: \\|x\\|, \\|y\\|, \\|z\\| mm | wall (s) | paper \\|x\\|, \\|y\\|, \\|z\\| mm; f |")
    lines = [head, "|" + "---|" * (head.count("|") - head.count("\\|") - 1)]
    for s, paper in rows:
        fin, rep = s["final"], s["at_report_time"]
        at = f"{rep['err_x_mm']:.3g}, {rep['err_y_mm']:.3g}, {rep['err_z_mm']:.3g}" if rep else "–"
        ref = "–"
        if paper and paper.get("error_mm") is not None:
            e = paper["error_mm"]
            ref = f"{e[0]:g}, {e[1]:g}, {e[2]:g}; {_fmt(paper.get('final_f_mm'))}"
        lines.append(f"| {s['name']} | {s['space']} | {s['estimator']} | {s['outcome']} | {s['time_s']:.2f} | "
                     f"{fin['err_x_mm']:.2g} | {fin['err_y_mm']:.2g} | {fin['err_z_mm']:.2g} | {fin['yaw_rad']:.2g} | "
                     f"{fin['f_mm']:.2f} | {s['retreat_mm']:.3g} | {_seconds(s['time_to_converge_s'], '')} | {s['min_delta_px']:.1f} | {s['time_outside_image_s']:.2f} | {at} | "
                     f"{s['wall_time_s']:.2f} | {ref} |")
    return "\n".join(lines)
