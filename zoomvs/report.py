"""Reports of runs: PNG figures of the kinds the paper shows and a Markdown page per run, plus the
comparison table of several runs beside the paper's Tables 1 and 2."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from .files import atomic_write, write_text  # noqa: E402
from .geometry import pose_error  # noqa: E402
from .runlog import Run  # noqa: E402
from .simulation import OUTCOMES  # noqa: E402


def save_figure(fig: plt.Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG to ``path`` atomically (110 dpi, tight bounding box), close it and return
    ``path``."""
    with atomic_write(path) as handle:
        fig.savefig(handle, format="png", dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


_save = save_figure  # the sweep module's import until it switches to save_figure


def _margins(zoom) -> list[tuple[float, str, str]]:
    """(δ, line style, label) of the zoom policy's margins."""
    return [(zoom.margins.delta_min, "--", "δ_min"), (zoom.margins.delta_max, ":", "δ_max")]


def _finish(ax: plt.Axes, ylabel: str, xlabel: str | None = None) -> None:
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.legend()
    ax.grid(alpha=0.3)


def plot_image(run: Run, path: Path) -> Path:
    """Image-point trajectories with the border and the δ_min / δ_max margins."""
    cam, log = run.scenario.camera, run.log
    W, H = cam.width, cam.height
    fig, ax = plt.subplots(figsize=(6, 6))
    ax.add_patch(Rectangle((0, 0), W, H, fill=False, lw=1.5, color="k", label="image border"))
    for d, style, label in _margins(run.scenario.zoom):
        ax.add_patch(Rectangle((d, d), W - 2 * d, H - 2 * d, fill=False, ls=style, color="gray", label=f"{label} = {d:g} px"))
    ax.plot(log.p[:, :, 0], log.p[:, :, 1], color="tab:blue", lw=0.8)
    ax.plot(log.p[0, :, 0], log.p[0, :, 1], "^", color="tab:green", label="start")
    ax.plot(run.p_star[:, 0], run.p_star[:, 1], "*", color="tab:red", ms=10, label=f"desired (f* = {run.scenario.f_goal * 1e3:g} mm)")
    ax.plot(log.p[-1, :, 0], log.p[-1, :, 1], "o", mfc="none", color="tab:red", ms=9, label=f"final (f = {log.f[-1] * 1e3:.1f} mm)")
    lo = min(0.0, log.p[..., 0].min(), log.p[..., 1].min()) - 20
    hi = max(W, H, log.p[..., 0].max(), log.p[..., 1].max()) + 20
    ax.set_xlim(lo, hi)
    ax.set_ylim(hi, lo)  # v grows downwards
    ax.set_aspect("equal")
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title(f"{run.scenario.name}: image-point trajectories ({run.scenario.controller.name})")
    ax.legend(loc="lower left", fontsize=7)
    return save_figure(fig, path)


def plot_pose_error(run: Run, path: Path) -> Path:
    errors = [pose_error(X, run.scenario.X_goal) for X in run.log.X_WC]
    t = run.log.t
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True)
    tr = np.array([e["translation"] for e in errors]) * 1e3
    for i, axis in enumerate("xyz"):
        a.plot(t, tr[:, i], label=axis)
    _finish(a, "translation error (mm)")
    b.plot(t, [e["yaw"] for e in errors], label="about z (yaw)")
    b.plot(t, [e["tilt"] for e in errors], label="tilt of the optical axis")
    _finish(b, "rotation error (rad)", "t (s)")
    a.set_title(f"{run.scenario.name}: camera pose error (goal frame)")
    return save_figure(fig, path)


def plot_feature_error(run: Run, path: Path) -> Path:
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(run.log.t, run.log.error_norm)
    ax.axhline(run.scenario.tolerances.features, color="gray", ls="--", label="tolerance")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("‖s − s*‖")
    ax.set_title(f"{run.scenario.name}: error in the {run.scenario.space.name} space")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return save_figure(fig, path)


def plot_zoom(run: Run, path: Path) -> Path:
    log = run.log
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    a.plot(log.t, log.f * 1e3, label="f")
    a.axhline(run.scenario.f_goal * 1e3, color="tab:red", ls=":", label="f* (desired image)")
    _finish(a, "focal length (mm)")
    b.plot(log.t, log.delta, label="δ")
    for d, style, label in _margins(run.scenario.zoom):
        b.axhline(d, color="gray", ls=style, label=label)
    b.axhline(0, color="k", lw=0.8)
    _finish(b, "δ (px)", "t (s)")
    a.set_title(f"{run.scenario.name}: zoom and visibility margin")
    return save_figure(fig, path)


def plot_depth(run: Run, path: Path) -> Path:
    log = run.log
    fig, ax = plt.subplots(figsize=(7, 4))
    colors = plt.cm.tab20(np.linspace(0, 1, log.eps_hat.shape[1]))
    for i, c in enumerate(colors):
        ax.plot(log.t, 1.0 / log.eps_true[:, i], color=c, lw=0.8)
        ax.plot(log.t, 1.0 / log.eps_hat[:, i], color=c, ls="--", lw=1.0)
    ax.plot([], [], "k-", lw=0.8, label="true Z")
    ax.plot([], [], "k--", label="estimated Ẑ")
    ax.set_title(f"{run.scenario.name}: estimated vs true depth ({run.scenario.estimator})")
    _finish(ax, "depth (m)", "t (s)")
    return save_figure(fig, path)


def plot_camera_frames(run: Run, path: Path, count: int = 6) -> Path:
    """The camera image at ``count`` times of the run, spaced geometrically (the start moves fastest):
    border, δ_min margin, desired points, each point's trajectory so far and the current points (green
    inside the image, red outside)."""
    cam, log = run.scenario.camera, run.log
    last = len(log.t) - 1
    frames = np.unique(np.r_[0, np.geomspace(min(50, last) or 1, max(last, 1), count - 1)].round().astype(int)) if last else np.zeros(1, int)
    fig, axes = plt.subplots(1, len(frames), figsize=(2.6 * len(frames), 2.9))
    margin = run.scenario.zoom.margins.delta_min
    for ax, k in zip(np.atleast_1d(axes), frames):
        ax.add_patch(Rectangle((0, 0), cam.width, cam.height, fill=False, color="k", lw=1.2))
        ax.add_patch(Rectangle((margin, margin), cam.width - 2 * margin, cam.height - 2 * margin, fill=False, ls="--", color="gray"))
        ax.plot(log.p[:k + 1, :, 0], log.p[:k + 1, :, 1], color="tab:blue", lw=0.6)
        ax.plot(run.p_star[:, 0], run.p_star[:, 1], "*", color="tab:red", ms=6)
        inside = cam.inside(log.p[k])
        ax.plot(log.p[k, inside, 0], log.p[k, inside, 1], "o", color="tab:green", ms=4)
        ax.plot(log.p[k, ~inside, 0], log.p[k, ~inside, 1], "o", color="tab:red", ms=4)
        ax.set_xlim(-60, cam.width + 60)
        ax.set_ylim(cam.height + 60, -60)
        ax.set_aspect("equal")
        ax.axis("off")
        ax.set_title(f"t = {log.t[k]:.1f} s, f = {log.f[k] * 1e3:.1f} mm", fontsize=8)
    fig.suptitle(f"{run.scenario.name}: the camera image ({run.scenario.controller.name})", fontsize=9)
    return save_figure(fig, path)


def plot_zoom_rate(run: Run, path: Path) -> Path:
    log = run.log
    fig, ax = plt.subplots(figsize=(7, 3.2))
    ax.plot(log.t, log.f_rate * 1e3, label="ḟ")
    ax.axhline(0, color="k", lw=0.8)
    ax.set_title(f"{run.scenario.name}: zoom rate")
    _finish(ax, "ḟ (mm/s)", "t (s)")
    return save_figure(fig, path)


def plot_joints(run: Run, path: Path) -> Path:
    """Each joint's position as a fraction of its range: 0 and 1 are the URDF limits."""
    robot = run.scenario.robot
    log = run.log
    fig, ax = plt.subplots(figsize=(7, 4))
    span = robot.q_max - robot.q_min
    for j in range(log.q.shape[1]):
        ax.plot(log.t, (log.q[:, j] - robot.q_min[j]) / span[j], label=robot.model.names[j + 1])
    ax.axhline(0.0, color="k", ls="--", lw=1)
    ax.axhline(1.0, color="k", ls="--", lw=1, label="limits")
    ax.set_title(f"{run.scenario.name}: joint positions within their limits ({run.scenario.controller.name})")
    ax.set_ylabel("(q − q_min) / (q_max − q_min)")
    ax.set_xlabel("t (s)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    return save_figure(fig, path)


def plot_qp(run: Run, path: Path) -> Path:
    log = run.log
    fig, (a, b) = plt.subplots(2, 1, figsize=(7, 4.5), sharex=True)
    a.plot(log.t, log.slack, label="visibility slack σ")
    _finish(a, "σ (px/s)")
    b.step(log.t, log.active_rows, where="post", label="active visibility rows")
    b.step(log.t, log.limits_active, where="post", label="joint bounds active")
    b.step(log.t, log.zoom_limited, where="post", label="zoom on a lens/rate bound")
    _finish(b, "count", "t (s)")
    a.set_title(f"{run.scenario.name}: QP diagnostics")
    return save_figure(fig, path)


FIGURES = {"image": plot_image, "camera_frames": plot_camera_frames, "pose_error": plot_pose_error,
           "feature_error": plot_feature_error, "zoom": plot_zoom, "zoom_rate": plot_zoom_rate, "depth": plot_depth}


def figures_for(run: Run) -> dict:
    """The figures that apply to a run: joints for an arm, diagnostics for a QP controller."""
    figures = dict(FIGURES)
    if run.log.q.shape[1]:
        figures["joints"] = plot_joints
    if run.scenario.controller.name == "qp":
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
        f"steady state    RMS over the last {summary['steady_window_s']:g} s: translation (largest axis) "
        f"{summary['steady']['translation_mm']:.4g} mm, rotation {summary['steady']['rotation_rad']:.3g} rad",
        f"final zoom      f = {fin['f_mm']:.2f} mm",
        f"retreat         {summary['retreat_mm']:.3g} mm back along the goal optical axis beyond the start and the goal; "
        + (f"time to converge {_seconds(summary['time_to_converge_s'])} (pose within {_settle(summary)} from then on)"
           if summary["time_to_converge_s"] is not None else
           f"time to converge – (the pose did not stay within {_settle(summary)} to the end)"),
        f"visibility      min δ = {summary['min_delta_px']:.1f} px; points outside the image for {summary['time_outside_image_s']:.2f} s "
        f"({summary['points_outside_at_start']} outside at the start); δ < δ_min for {_fmt(summary['time_outside_margin_s'])} s",
        f"depth estimate  max |Ẑ − Z| = {summary['final_depth_error_max_mm']:.3g} mm at the end ({summary['initial_depth_error_max_mm']:.3g} mm at the start)",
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
    else:
        lines.append(f"at t = {summary['report_time_s']:g} s     (the run ended at {summary['time_s']:.2f} s, before)")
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
                     log_name: str = "log.npz", comparisons: list[tuple[dict[str, Any], str]] = ()) -> Path:
    """Figures in ``out_dir/figures`` and ``out_dir/report.md``. ``comparisons`` are (summary, folder
    relative to out_dir) of the same experiment run with other controllers, shown side by side."""
    figures = write_figures(run, out_dir / "figures")
    sc = run.scenario
    md = [f"# {sc.name}", "", sc.description, "", "## Summary", "", "```", *summary_lines(summary, paper), "```", "",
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
        at = f"{rep['err_x_mm']:.3g}, {rep['err_y_mm']:.3g}, {rep['err_z_mm']:.3g}" if rep else "(ended before)"
        ref = "–"
        if paper and paper.get("error_mm") is not None:
            e = paper["error_mm"]
            ref = f"{e[0]:g}, {e[1]:g}, {e[2]:g}; {_fmt(paper.get('final_f_mm'))}"
        lines.append(f"| {s['name']} | {s['space']} | {s['estimator']} | {s['outcome']} | {s['time_s']:.2f} | "
                     f"{fin['err_x_mm']:.2g} | {fin['err_y_mm']:.2g} | {fin['err_z_mm']:.2g} | {fin['yaw_rad']:.2g} | "
                     f"{fin['f_mm']:.2f} | {s['retreat_mm']:.3g} | {_seconds(s['time_to_converge_s'], '')} | {s['min_delta_px']:.1f} | {s['time_outside_image_s']:.2f} | {at} | "
                     f"{s['wall_time_s']:.2f} | {ref} |")
    return "\n".join(lines)
