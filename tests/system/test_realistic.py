"""Realistic experiments: the Panda with the realistic camera and the torque-level arm converges and
keeps every point it sees inside the margin; under pixel noise, zooming in buys precision."""

import numpy as np

from zoomvs.config import load_experiment
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate
from zoomvs.sweep import FACTORS


def test_panda_realistic_converges_and_keeps_every_visible_point_inside_the_margin():
    run = simulate(load_experiment("panda-realistic").scenario)
    summary = summarize(run)
    assert run.outcome == "converged", run.message  # steady-state RMS within 1 mm and 5 mrad under 0.5 px noise
    assert summary["steady"]["translation_mm"] < 1.0 and summary["steady"]["rotation_rad"] < 5e-3
    assert summary["time_outside_margin_s"] == 0.0 and summary["min_delta_px"] >= run.scenario.zoom.margins.delta_min
    assert run.events == ["t = 0.00 s: all points in view; references 1, 2, 3"]  # no point ever left the view
    assert summary["joints"]["steps_outside_limits"] == 0 and summary["solver_failures"] == 0
    assert summary["joints"]["velocity_tracking_rms"] < 0.01  # rad/s: the torque plant follows the QP's q̇


def test_under_pixel_noise_the_zoom_that_ends_at_a_larger_f_gives_the_smaller_pose_error():
    def steady(zoom):
        overrides = {section: dict(values) for section, values in FACTORS["zoom"][zoom].items()}
        summary = summarize(simulate(load_experiment("panda-camera", overrides=overrides).scenario))
        return summary["final"]["f_mm"], summary["steady"]["translation_mm"], summary["steady"]["rotation_rad"]

    (f_wide, t_wide, r_wide), (f_rule, t_rule, r_rule), (f_in, t_in, r_in) = map(steady, ("fixed", "rule", "qp-resolution"))
    assert f_wide < f_rule < f_in
    assert t_in < t_rule < t_wide and r_in < r_rule < r_wide
