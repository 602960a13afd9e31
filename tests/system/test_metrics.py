"""Retreat and time to converge (zoomvs.metrics) on synthetic run logs of known poses, and on real runs."""

import functools

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.geometry import pose_error
from zoomvs.metrics import (SETTLE_ROTATION, depth_scale, relative_depth_error, relative_depths, retreat, settle_tolerance,
                            time_to_converge)
from zoomvs.report import comparison_table, side_by_side, summary_lines
from zoomvs.runlog import Run, RunLog

from support import markdown_table, run_experiment, table_row

DT = 0.01


@functools.lru_cache(maxsize=None)
def _scenario(name):
    return load_experiment(name).scenario


def _run(name, relative_poses):
    """A run of experiment ``name``'s scene and goal whose camera takes the given poses relative to the goal
    camera frame C* (X_{C*C}), one per step of DT."""
    sc = _scenario(name)
    log = RunLog.allocate(len(relative_poses), len(sc.points_W), 6, 0, 6)
    log.t[:] = np.arange(len(relative_poses)) * DT
    log.X_WC[:] = [sc.X_goal @ X for X in relative_poses]
    return Run(scenario=sc, log=log, p_star=np.zeros((len(sc.points_W), 2)), outcome="converged", message="",
               wall_time=0.0)


def _at(position=(0.0, 0.0, 0.0), rotvec=(0.0, 0.0, 0.0)):
    X = np.eye(4)
    X[:3, :3] = pin.exp3(np.asarray(rotvec, float))
    X[:3, 3] = position
    return X


def _along_axis(b):
    """Camera poses b (m) behind the goal on its optical axis (z = −b), oriented as the goal."""
    return [_at((0.0, 0.0, -x)) for x in b]


def test_a_pure_rotation_about_the_optical_axis_without_motion_has_no_retreat():
    run = _run("paper-sim2", [_at(rotvec=(0.0, 0.0, a)) for a in np.linspace(1.5, 0.0, 101)])
    assert retreat(run) == 0.0


@pytest.mark.parametrize("name", ["paper-sim2", "panda-qp"])  # the goal axis is world z, then world −z
def test_backing_5_cm_and_returning_is_a_50_mm_retreat(name):
    b = np.r_[np.linspace(0.0, 0.05, 51), np.linspace(0.05, 0.0, 51)[1:]]
    assert retreat(_run(name, _along_axis(b))) == pytest.approx(50.0, abs=1e-9)
    forward = retreat(_run(name, _along_axis(-b)))  # 5 cm towards the target and back: no retreat
    assert forward == 0.0


def test_retreat_is_counted_beyond_the_farther_of_start_and_goal():
    approach = np.linspace(0.1, 0.0, 101)  # starts 10 cm behind the goal and only approaches
    assert retreat(_run("paper-sim2", _along_axis(approach))) == 0.0
    back_first = np.r_[np.linspace(0.1, 0.13, 31), np.linspace(0.13, 0.0, 131)[1:]]  # 3 cm more first
    assert retreat(_run("paper-sim2", _along_axis(back_first))) == pytest.approx(30.0, abs=1e-9)
    overshoot = np.r_[np.linspace(-0.05, 0.02, 71), np.linspace(0.02, 0.0, 21)[1:]]  # 5 cm too close, 2 cm past the goal
    assert retreat(_run("paper-sim2", _along_axis(overshoot))) == pytest.approx(20.0, abs=1e-9)
    diverged = np.linspace(0.0, 0.4, 41)  # backs away 40 cm and ends there, unconverged: still a retreat
    assert retreat(_run("paper-sim2", _along_axis(diverged))) == pytest.approx(400.0, abs=1e-9)


def test_retreat_is_along_the_goal_axis_not_the_current_one():
    # tilted 0.5 rad about the goal's y axis, the camera slides 5 cm along the goal's x and back: along its
    # own (tilted) optical axis it backs 5 cm · sin 0.5, along the goal's not at all. Backing 5 cm along the
    # goal axis while tilted is a 50 mm retreat.
    side = [_at((x, 0.0, 0.0), (0.0, 0.5, 0.0)) for x in np.r_[np.linspace(0, 0.05, 6), np.linspace(0.05, 0, 6)[1:]]]
    assert retreat(_run("panda-qp", side)) == 0.0
    back = [_at((0.0, 0.0, -x), (0.0, 0.5, 0.0)) for x in np.r_[np.linspace(0, 0.05, 6), np.linspace(0.05, 0, 6)[1:]]]
    assert retreat(_run("panda-qp", back)) == pytest.approx(50.0, abs=1e-9)


def test_the_settle_tolerance_scales_with_the_goal_depth_of_the_scene():
    paper, panda = settle_tolerance(_run("paper-sim2", [_at()])), settle_tolerance(_run("panda-qp", [_at()]))
    # mean goal depths: 2.0141666 m (the paper's target) and 0.4028333 m (the same target scaled by 0.2)
    assert paper == pytest.approx((2.0141666666666667e-3 / 2, 1e-3), rel=1e-12)
    assert panda == pytest.approx((0.4028333333333333e-3 / 2, 1e-3), rel=1e-12)


def _errors(name, translation_mm, rotation_mrad=None):
    """A run whose camera is translation_mm[k] mm from the goal along (1, 1, 1)/√3 at step k, and turned
    rotation_mrad[k] mrad about (0, 1, 0) (its centre unmoved)."""
    rotation_mrad = np.zeros(len(translation_mm)) if rotation_mrad is None else rotation_mrad
    direction = np.ones(3) / np.sqrt(3)
    assert len(translation_mm) == len(rotation_mrad)
    return _run(name, [_at(d * 1e-3 * direction, (0.0, r * 1e-3, 0.0)) for d, r in zip(translation_mm, rotation_mrad)])


def test_time_to_converge_is_the_first_time_from_which_the_pose_stays_within_tolerance():
    # within 1.0071 mm (paper scene) from step 30, out again at step 60, back in from step 61 on
    d = np.r_[np.full(30, 2.0), np.full(30, 0.5), 1.5, np.full(39, 1.005)]
    assert time_to_converge(_errors("paper-sim2", d)) == pytest.approx(0.61, abs=1e-12)
    # 1.005 mm is outside the Panda scene's 0.2014 mm: that run never settled
    assert time_to_converge(_errors("panda-qp", d)) is None
    d_panda = np.r_[np.full(10, 0.5), np.full(10, 0.2)]
    assert time_to_converge(_errors("panda-qp", d_panda)) == pytest.approx(0.10, abs=1e-12)
    assert time_to_converge(_errors("paper-sim2", np.full(5, 0.3))) == 0.0  # within from the start
    assert time_to_converge(_errors("paper-sim2", np.r_[np.zeros(50), 1.2])) is None  # out at the end


def test_time_to_converge_needs_the_rotation_within_1_mrad_too():
    d = np.zeros(40)
    r = np.r_[np.full(20, 5.0), np.full(10, 0.999), np.full(10, 0.5)]
    assert time_to_converge(_errors("paper-sim2", d, r)) == pytest.approx(0.20, abs=1e-12)
    assert time_to_converge(_errors("paper-sim2", np.r_[d, 0.0], np.r_[r, 1.001])) is None
    assert SETTLE_ROTATION == 1e-3


def test_paper_sim2_retreats_little_and_settles_before_it_stops():
    run, summary = run_experiment("paper-sim2")
    assert run.success
    assert summary["retreat_mm"] == retreat(run) and summary["retreat_mm"] < 1.0
    t = summary["time_to_converge_s"]
    assert t is not None and 5.0 < t < summary["time_s"]
    k = int(round(t / run.scenario.dt))
    tol_t, tol_r = settle_tolerance(run)
    for j, inside in ((k - 1, False), (k, True), (len(run.log.t) - 1, True)):  # the pose error crosses in at step k
        e = pose_error(run.log.X_WC[j], run.scenario.X_goal)
        assert (np.linalg.norm(e["translation"]) <= tol_t and e["angle"] <= tol_r) == inside, j
    assert summary["settle_translation_mm"] == pytest.approx(1.00708, abs=1e-5) and summary["settle_rotation_rad"] == 1e-3
    text = "\n".join(summary_lines(summary, None))
    assert f"time to converge {t:.2f} s (pose within 1.01 mm / 1 mrad from then on)" in text
    assert list(table_row(side_by_side([summary]), "time to converge (s)").values()) == [f"{t:.2f}"]
    row = markdown_table(comparison_table([(summary, None)]))[0]
    assert (row["retreat (mm)"], row["time to converge (s)"]) == (f"{summary['retreat_mm']:.3g}", f"{t:.2f}")


def test_a_run_that_never_settles_shows_a_dash():
    run = _errors("panda-qp", np.full(10, 1.0))
    summary = summarize_like(run)
    assert summary["time_to_converge_s"] is None
    assert list(table_row(side_by_side([summary]), "time to converge (s)").values()) == ["–"]


def summarize_like(run):
    """summarize() of a real run with the retreat and time to converge of ``run`` (a synthetic log has no
    image, depths or commands to summarize)."""
    _, summary = run_experiment("paper-sim2")
    tol_t, tol_r = settle_tolerance(run)
    return {**summary, "retreat_mm": retreat(run), "time_to_converge_s": time_to_converge(run),
            "settle_translation_mm": tol_t * 1e3, "settle_rotation_rad": tol_r}


def test_summarize_keeps_its_keys():
    _, summary = run_experiment("paper-sim2")
    assert {"final", "steady", "time_s", "outcome", "min_delta_px", "time_lost_s", "retreat_mm", "time_to_converge_s",
            "settle_translation_mm", "settle_rotation_rad"} <= summary.keys()


def test_on_the_lens_limit_the_qp_buys_visibility_with_retreat():
    """panda-qp-lens-limit starts 5 cm too close with the lens at its widest: the QP backs the camera away
    to keep every point in the margin, the pseudo-inverse law does not (and loses a point)."""
    (qp, s_qp), (law, s_law) = run_experiment("panda-qp-lens-limit"), run_experiment("panda-qp-lens-limit", "pseudo-inverse")
    for run, summary in ((qp, s_qp), (law, s_law)):  # the retreat from pose_error, step by step
        b = np.array([-pose_error(X, run.scenario.X_goal)["translation"][2] for X in run.log.X_WC])
        assert b[0] == pytest.approx(-0.05, abs=1e-9)  # in front of the goal: approaching it is no retreat
        assert summary["retreat_mm"] == pytest.approx(max(0.0, b.max()) * 1e3, rel=1e-9, abs=1e-12)
    assert 50.0 < s_qp["retreat_mm"] < 150.0 and s_qp["time_outside_image_s"] == 0.0
    assert s_law["retreat_mm"] < 1.0 and s_law["time_outside_image_s"] > 0.0
    assert s_qp["time_to_converge_s"] < s_qp["time_s"] and s_law["time_to_converge_s"] < s_law["time_s"]


def test_the_summary_line_of_a_run_that_never_settled():
    summary = summarize_like(_errors("panda-qp", np.full(10, 1.0)))
    assert "time to converge – (the pose did not stay within 0.201 mm / 1 mrad to the end)" in "\n".join(summary_lines(summary, None))


def test_a_common_depth_scale_leaves_the_relative_depths_unchanged():
    Z = np.array([[2.0, 2.04, 1.96, 2.0], [0.4, 0.41, 0.39, 0.4]])  # two steps of four points
    assert np.allclose(relative_depths(1.0 / Z)[0], [1.0, 1.02, 0.98, 1.0])
    assert depth_scale(1.0 / (1.05 * Z), 1.0 / Z) == pytest.approx([1.05, 1.05], rel=1e-15)
    assert relative_depth_error(1.0 / (1.05 * Z[0]), 1.0 / Z[0]) == 0.0  # 1e-16 of round-off is no error
    wrong = Z[0] * [1.0, 1.0, 1.0, 1.04]  # the last point 4 % too far: 1 % on the mean
    assert relative_depth_error(1.0 / wrong, 1.0 / Z[0]) == pytest.approx(100 * (1.04 / 1.01 - 1.0))


def test_the_summary_gives_the_depth_scale_and_says_it_is_unobservable_in_an_invariant_space():
    run, summary = run_experiment("paper-sim2")
    scale = (1.0 / run.log.eps_hat[-1]).mean() / (1.0 / run.log.eps_true[-1]).mean()
    assert summary["final_depth_scale"] == pytest.approx(scale, rel=1e-12) and abs(scale - 1.0) > 0.05
    assert summary["initial_relative_depth_error_max_pct"] == 0.0  # the start's estimates: a common scale of the truth
    assert 0.0 < summary["final_relative_depth_error_max_pct"] < 1.0
    assert summary["depth_scale_observable"] is False
    line = next(line for line in summary_lines(summary, None) if line.startswith("depth estimate"))
    assert line.endswith(f"common scale mean Ẑ / mean Z = {scale:.3f} (unobservable in this space)")
    observable = {**summary, "depth_scale_observable": True}
    assert "unobservable" not in "\n".join(summary_lines(observable, None))


def test_a_noise_free_run_prints_no_steady_state_and_no_report_time_it_never_reached():
    """panda-qp-lens-limit converges at about 6 s: no steady-state RMS (that is what a noisy run is judged on)
    and no line for t = 22 s (the paper's run time), which the run did not reach."""
    _, summary = run_experiment("panda-qp-lens-limit")
    assert summary["steady"] is None and summary["at_report_time"] is None and summary["time_s"] < 22.0
    text = "\n".join(summary_lines(summary, None))
    assert "steady state" not in text and "at t = 22" not in text
    assert markdown_table(comparison_table([(summary, None)]))[0]["at 22 s: |x|, |y|, |z| mm"] == "–"


def test_a_noisy_run_prints_the_steady_state_it_is_judged_on():
    sc = load_experiment("paper-sim2-noise", overrides={"run": {"t_max": 6.0}}).scenario
    from zoomvs.metrics import summarize
    from zoomvs.simulation import simulate, steady_error
    run = simulate(sc)
    summary = summarize(run)
    translation = steady_error(run.log, sc.X_goal, sc.tolerances.steady_window, sc.dt)[0] * 1e3
    assert summary["steady"]["translation_mm"] == pytest.approx(translation, rel=1e-12)
    line = next(line for line in summary_lines(summary, None) if line.startswith("steady state"))
    assert f"RMS over the last {sc.tolerances.steady_window:g} s: translation (largest axis) {translation:.4g} mm" in line
