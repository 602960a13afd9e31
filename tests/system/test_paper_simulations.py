"""The paper's simulations 1–3 (docs/method.md §13), judged on the true camera pose."""

import numpy as np
import pytest

from zoomvs.report import summary_lines

from support import run_experiment

OBSERVABLE = ["paper-sim1", "paper-sim2", "paper-sim3",
              "paper-sim1-moment", "paper-sim2-moment", "paper-sim3-moment"]


@pytest.mark.parametrize("name", OBSERVABLE)
def test_observable_variants_converge_to_the_goal_pose(name):
    run, summary = run_experiment(name)
    assert run.outcome == "converged", run.message
    final = summary["final"]
    assert max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]) < 0.01
    assert final["rotation_rad"] < 1e-5
    assert summary["time_outside_image_s"] == 0.0


@pytest.mark.parametrize("name", ["paper-sim1-literal", "paper-sim2-literal", "paper-sim3-literal"])
def test_literal_three_point_space_converges_in_translation_and_keeps_its_yaw(name):
    run, summary = run_experiment(name)
    assert run.outcome == "pose-mismatch" and not run.success, run.message
    final = summary["final"]
    assert final["error_norm"] < 1e-6  # the features did converge ...
    assert abs(final["yaw_rad"] - 0.3) < 1e-6  # ... to the start yaw: ω_z is never commanded
    assert max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]) < 0.1


def test_zoom_ends_wider_than_the_start_for_resolution():
    """The zoom rule zooms in once every point is well inside (the paper ends at f ≈ 17 mm)."""
    _, summary = run_experiment("paper-sim2")
    assert summary["final"]["f_mm"] > 15.0
    assert summary["min_delta_px"] < 40.0  # the start is inside the δ_min margin: the rule zoomed out first


@pytest.mark.parametrize("name", ["paper-sim2-f20", "paper-sim2-f20-moment"])
def test_stress_start_zooms_the_points_back_into_the_image(name):
    run, summary = run_experiment(name)
    assert summary["points_outside_at_start"] > 0
    assert 0.0 < summary["time_outside_image_s"] < 5.0
    first_inside = int(np.argmax(run.log.delta >= 0))
    assert run.log.f[first_inside] < run.log.f[0]  # it zoomed out to get them back
    assert np.all(run.log.delta[first_inside:] >= 0)  # and never lost one again
    assert run.outcome == "converged", run.message
    text = "\n".join(summary_lines(summary, None))
    assert f"points outside the image for {summary['time_outside_image_s']:.2f} s" in text
    assert f"({summary['points_outside_at_start']} outside at the start)" in text


def test_pixel_ibvs_baseline_fails_when_the_desired_image_is_at_another_zoom():
    run, summary = run_experiment("paper-sim2-pixel")
    assert not run.success


def test_adaptive_depth_finishes_where_fixed_depth_cannot():
    """1 % per-point errors in the initial depths: the three-point-angle Jacobian's translational columns
    depend on depth *differences* (the target's relief is ~2 % of its distance), so fixed estimates
    leave a mm-level error after 80 s while the adaptive law converges (the paper's Sim 1 vs Sim 2)."""
    fixed_run, fixed = run_experiment("paper-sim1-depth-noise")
    adaptive_run, adaptive = run_experiment("paper-sim2-depth-noise")
    assert not fixed_run.success
    assert max(fixed["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm")) > 0.1
    assert adaptive_run.outcome == "converged", adaptive_run.message
    assert max(adaptive["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm")) < 0.01
