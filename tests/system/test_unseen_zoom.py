"""Points out of view drive the zoom: a point that is not measured has a negative margin of unknown size
(δ = UNSEEN), so the zoom policy zooms out — at the lens's rate limit by default — until every point is
back, and the run events say what the zoom does about it."""

import math

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.control import StepInput
from zoomvs.control.pseudo_inverse import PseudoInverseController
from zoomvs.control.tasks import ZoomTask
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate
from zoomvs.zoom import UNSEEN, Margins, ZoomRule


def _input(delta, f=15e-3, dt=0.01):
    return StepInput(s_tilde=np.zeros(7), J_s=np.zeros((7, 6)), s_f=np.zeros(7), J_p=np.zeros((24, 6)),
                     p=np.zeros((12, 3)), dp_dlnf=np.zeros(24), J_cam=np.eye(6), q=None, f=f, delta=delta, dt=dt)


def test_the_rule_zooms_out_at_rho_unseen_while_a_point_is_out_of_view():
    rule = ZoomRule(Margins(40.0, 100.0), rho_out=0.5, rho_in=0.1, rho_unseen=5.0)
    assert rule.log_rate(UNSEEN) == -5.0
    assert rule.log_rate(39.0) == -0.5 and rule.log_rate(70.0) == 0.0 and rule.log_rate(101.0) == 0.1
    # the resolution-seeking reference of the QP follows the rule's zoom-out too
    assert ZoomTask(rule, "resolution").reference_rate(UNSEEN) == -5.0


def test_the_pseudo_inverse_law_holds_the_zoom_to_the_lens_rate_limit():
    rule = ZoomRule(Margins(), rho_unseen=5.0)
    law = PseudoInverseController(0.3, rule, (5e-3, 50e-3), f_rate_max=10e-3)
    assert law.command(_input(UNSEEN)).f_rate == pytest.approx(-10e-3)  # 5 s⁻¹ × 15 mm = 75 mm/s, held to 10
    assert law.command(_input(20.0)).f_rate == pytest.approx(15e-3 * (math.exp(-0.5 * 0.01) - 1) / 0.01)  # δ < δ_min


@pytest.mark.parametrize("law", ["pseudo-inverse", "qp"])
def test_a_start_with_points_out_of_view_zooms_out_at_the_rate_limit(law):
    """paper-sim2-zoom-out: four of the 12 points start up to 104 px outside the 15 mm image (all are
    inside at 10.5 mm). Both laws zoom out at 10 mm/s until they are back (0.33 s), and converge."""
    run = simulate(load_experiment("paper-sim2-zoom-out", controller=law).scenario)
    s = summarize(run)
    assert run.outcome == "converged", run.message
    assert s["points_outside_at_start"] == 4 and s["min_delta_px"] < -100.0
    assert 0.0 < s["time_outside_image_s"] <= 0.4  # (15 − 10.5) mm at 10 mm/s is 0.45 s; the servo helps
    assert "t = 0.00 s: 4 points out of view: zooming out at 10 mm/s until every point is back" in run.events
    outside = ~run.scenario.camera.inside(run.log.p).all(axis=1)
    rate = np.diff(run.log.f) / run.scenario.dt
    assert np.allclose(rate[outside[:-1]], -10e-3, rtol=1e-6)  # at the rate limit while a point is out


def test_without_the_unseen_zoom_out_the_points_stay_out_longer(tmp_path):
    path = tmp_path / "hold.toml"
    path.write_text('extends = "paper-sim2-zoom-out"\n[zoom]\nrho_unseen = 0.0\n')
    run = simulate(load_experiment(str(path)).scenario)
    assert run.outcome == "converged"
    assert summarize(run)["time_outside_image_s"] > 0.6  # 0.85 s: only the camera's motion brings them back
    assert "t = 0.00 s: 4 points out of view: the zoom policy holds f (rule)" in run.events

