"""The run figures (zoomvs.report): written for every run, and honest where a plain plot would mislead.
Each test reads the matplotlib objects that save_figure receives, not the pixels."""

from dataclasses import replace

import numpy as np
import pytest
from matplotlib.colors import to_hex

from zoomvs import report
from zoomvs.config import CONTROLLER_NAMES

from support import run_experiment

MAIN = "panda-qp-lens-limit"


@pytest.fixture
def drawn(monkeypatch):
    """The figures save_figure wrote, by file stem (each still written to its path)."""
    figures = {}

    def capture(fig, path):
        figures[path.stem] = fig
        return save(fig, path)

    save = report.save_figure
    monkeypatch.setattr(report, "save_figure", capture)
    return figures


def _with_log(run, **fields):
    """The run with some of its log's arrays replaced."""
    return replace(run, log=replace(run.log, **fields))


def _data_lines(ax):
    """The plotted curves of an axes (not the legend's empty proxies, nor the ax{h,v}line references)."""
    return [line for line in ax.get_lines() if len(line.get_xdata()) > 2]


def _labelled(ax, axis):
    """The axes' x or y axis has a label, its own or that of an axes sharing it (a stack's bottom panel)."""
    shared = ax.get_shared_x_axes() if axis == "x" else ax.get_shared_y_axes()
    return any(getattr(other, f"get_{axis}label")() for other in shared.get_siblings(ax) if other.get_visible())


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_every_figure_of_the_main_job_is_written_with_labelled_axes(drawn, tmp_path, controller):
    run, _ = run_experiment(MAIN, controller)
    written = report.write_figures(run, tmp_path)
    expected = {"image", "camera_frames", "pose_error", "feature_error", "zoom", "zoom_rate", "depth", "joints"}
    assert set(written) == expected | ({"qp"} if controller == "qp" else set())
    for name, path in written.items():
        assert path == tmp_path / f"{name}.png" and path.stat().st_size > 10_000, name
        axes = [ax for ax in drawn[name].axes if ax.get_visible()]
        assert axes, name
        for ax in axes:
            assert _labelled(ax, "y"), (name, ax.get_title())
            if ax.get_label() != "<colorbar>":
                assert _labelled(ax, "x"), (name, ax.get_title())
        assert drawn[name].axes[0].get_title() or drawn[name].get_suptitle(), name


def test_the_colours_are_one_mapping_with_a_colour_per_controller():
    roles = ["desired", "start", "outside", "limit", *CONTROLLER_NAMES]
    assert set(report.COLORS) == set(roles)
    assert len({to_hex(report.COLORS[r]) for r in roles}) == len(roles)  # no two roles share a colour
    for others in (report.AXIS_COLORS, report.JOINT_COLORS):
        assert not {to_hex(c) for c in others} & {to_hex(c) for c in report.COLORS.values()}


@pytest.mark.parametrize("controller", CONTROLLER_NAMES)
def test_trajectories_are_in_the_controllers_colour_and_the_desired_points_green(drawn, tmp_path, controller):
    run, _ = run_experiment(MAIN, controller)
    report.plot_image(run, tmp_path / "image.png")
    lines = drawn["image"].axes[0].get_lines()
    trajectories = [line for line in lines if len(line.get_xdata()) == len(run.log.t)]
    assert len(trajectories) == len(run.scenario.points_W)
    assert {to_hex(line.get_color()) for line in trajectories} == {report.COLORS[controller]}
    desired = [line for line in lines if line.get_marker() == "*"]
    assert len(desired) == 1 and to_hex(desired[0].get_color()) == report.COLORS["desired"]  # f ends at f*


def test_where_the_zoom_ends_off_f_star_the_goal_is_drawn_at_the_final_f(drawn, tmp_path):
    run, _ = run_experiment("paper-sim2")  # desired image at 12 mm, final f 17.4 mm
    report.plot_image(run, tmp_path / "image.png")
    stars = {line.get_label(): line for line in drawn["image"].axes[0].get_lines() if line.get_marker() == "*"}
    goal = stars["goal pose seen at the final f"]
    final = run.log.p[-1]
    assert np.abs(np.c_[goal.get_xdata(), goal.get_ydata()] - final).max() < 0.5  # converged: the points are on it
    assert np.abs(run.p_star - final).max() > 20.0  # not on the desired image itself


def test_the_camera_frames_have_axes_a_legend_and_distinct_colours(drawn, tmp_path):
    run, _ = run_experiment(MAIN, "pseudo-inverse")  # it loses a point: some frames show one outside
    report.plot_camera_frames(run, tmp_path / "camera_frames.png")
    fig = drawn["camera_frames"]
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert len(panels) == 6 and all(ax.axison for ax in panels)
    assert {ax.get_xlabel() for ax in panels} == {"u (px)", ""} and {ax.get_ylabel() for ax in panels} == {"v (px)", ""}
    (legend,) = fig.legends
    colors = {text.get_text(): to_hex(handle.get_color()) for text, handle in zip(legend.get_texts(), legend.legend_handles)}
    assert colors["desired (f* = 20 mm)"] == report.COLORS["desired"]
    assert colors["current, in the image"] == report.COLORS["pseudo-inverse"]
    assert colors["current, outside the image"] == report.COLORS["outside"]
    outside = [line for ax in panels for line in ax.get_lines()
               if line.get_marker() == "o" and to_hex(line.get_color()) == report.COLORS["outside"] and len(line.get_xdata())]
    assert outside  # the point it loses is drawn red


def test_the_pose_error_is_on_log_axes_with_the_convergence_tolerance(drawn, tmp_path):
    run, summary = run_experiment(MAIN, "qp")
    report.plot_pose_error(run, tmp_path / "pose_error.png")
    translation, rotation = drawn["pose_error"].axes
    assert translation.get_yscale() == rotation.get_yscale() == "log"
    assert translation.get_ylim()[0] == report.TRANSLATION_FLOOR_MM and rotation.get_ylim()[0] == report.ROTATION_FLOOR_RAD
    for ax in (translation, rotation):  # nothing below the stated floor (zeros would vanish from a log axis)
        assert all(np.min(line.get_ydata()) >= ax.get_ylim()[0] for line in _data_lines(ax))
    tolerance = [line for line in translation.get_lines() if "converged:" in line.get_label()]
    assert tolerance and tolerance[0].get_ydata()[0] == pytest.approx(summary["settle_translation_mm"])
    converged = [line for line in translation.get_lines()
                 if len(line.get_xdata()) == 2 and set(line.get_xdata()) == {summary["time_to_converge_s"]}]
    assert converged  # the time to converge, drawn


@pytest.mark.parametrize("name", [MAIN, "paper-sim2"])
def test_the_zoom_figure_draws_and_names_the_lens_limits(drawn, tmp_path, name):
    run, _ = run_experiment(name)
    report.plot_zoom(run, tmp_path / "zoom.png")
    focal = drawn["zoom"].axes[0]
    lines = {line.get_label().split(" = ")[0]: line for line in focal.get_lines()}
    f_min, f_max = (f * 1e3 for f in run.scenario.camera.f_range)
    assert set(lines["f_min"].get_ydata()) == {f_min} and set(lines["f_max"].get_ydata()) == {f_max}
    low, high = focal.get_ylim()
    assert low < f_min < f_max < high
    at_limit = "lens at f_min throughout" in focal.get_title()
    assert at_limit == (name == MAIN)  # the main job's lens is at its widest all along; paper-sim2's never


def test_the_zoom_rates_round_off_is_drawn_as_zero(drawn, tmp_path):
    run, _ = run_experiment(MAIN, "qp")
    noise = np.random.default_rng(1).normal(0.0, 1e-16, len(run.log.t))  # 1e-13 mm/s: round-off
    noise[300] = 5e-13
    report.plot_zoom_rate(_with_log(run, f_rate=noise), tmp_path / "zoom_rate.png")
    ax = drawn["zoom_rate"].axes[0]
    (rate,) = _data_lines(ax)
    assert not np.any(rate.get_ydata())
    assert "0 throughout" in ax.get_title()
    low, high = ax.get_ylim()  # the axis spans the lens's rate limit, not the round-off
    assert low <= -run.scenario.f_rate_max * 1e3 and high >= run.scenario.f_rate_max * 1e3


def test_a_real_zoom_rate_is_drawn_as_it_is(drawn, tmp_path):
    run, _ = run_experiment("paper-sim2")
    report.plot_zoom_rate(run, tmp_path / "zoom_rate.png")
    ax = drawn["zoom_rate"].axes[0]
    (rate,) = _data_lines(ax)
    real = np.abs(run.log.f_rate) >= report.ZOOM_RATE_RESOLUTION
    assert real.any() and np.array_equal(rate.get_ydata()[real], run.log.f_rate[real] * 1e3)
    assert "throughout" not in ax.get_title()


def test_the_depth_figure_says_the_common_scale_is_unobservable_and_shows_the_shape(drawn, tmp_path):
    run, summary = run_experiment(MAIN, "qp")
    report.plot_depth(run, tmp_path / "depth.png")
    absolute, relative, bar = drawn["depth"].axes
    n = len(run.scenario.points_W)
    assert "cannot observe a common scale" in absolute.get_title()
    assert f"c = mean Ẑ / mean Z = {summary['final_depth_scale']:.3f} at the end" in absolute.get_title()
    assert bar.get_ylabel() == "point" and list(bar.get_yticks()) == list(range(1, n + 1))
    for ax in (absolute, relative):  # a true and an estimated curve per point, in the point's colour
        curves = _data_lines(ax)
        assert len(curves) == 2 * n and len({to_hex(c.get_color()) for c in curves}) == n
    true = np.array([line.get_ydata() for line in _data_lines(relative)[::2]])
    assert np.allclose(true.mean(axis=0), 1.0)  # each step's relative depths average to 1


def test_the_depth_note_is_left_out_where_the_scale_is_observable(drawn, tmp_path, monkeypatch):
    run, _ = run_experiment(MAIN, "qp")
    monkeypatch.setattr(run.scenario.space, "invariant", False)  # as the pixel space
    report.plot_depth(run, tmp_path / "depth.png")
    title = drawn["depth"].axes[0].get_title()
    assert "cannot observe" not in title and "mean Ẑ / mean Z = " in title


def test_the_qp_figure_drops_panels_that_are_zero_throughout(drawn, tmp_path):
    run, summary = run_experiment(MAIN, "qp")
    assert summary["slack_max"] == 0.0 and not run.log.limits_active.any()
    report.plot_qp(run, tmp_path / "qp.png")
    axes = drawn["qp"].axes
    assert [ax.get_ylabel() for ax in axes] == ["active\nvisibility rows", "zoom rate on a\nlens/rate bound"]
    assert "0 throughout: slack σ, joint bounds active" in axes[0].get_title()
    for ax in axes:
        assert len(_data_lines(ax)) == 1  # one quantity per panel: none hides another
        assert all(float(tick).is_integer() for tick in ax.get_yticks())
    assert [t.get_text() for t in axes[1].get_yticklabels()] == ["no", "yes"]


def test_the_qp_figure_shows_a_slack_that_was_used(drawn, tmp_path):
    run, _ = run_experiment(MAIN, "qp")
    slack = np.zeros(len(run.log.t))
    slack[10:20] = 3.0
    report.plot_qp(_with_log(run, slack=slack), tmp_path / "qp.png")
    axes = drawn["qp"].axes
    assert axes[0].get_ylabel() == "slack σ\n(px/s)" and "slack" not in axes[0].get_title()
    (line,) = _data_lines(axes[0])
    assert line.get_ydata().max() == 3.0 and "non-zero for 0.10 s" in line.get_label()
