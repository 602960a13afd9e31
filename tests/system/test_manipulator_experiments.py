"""The shipped manipulator experiments (Panda, UR5): the QP controller converges, keeps the points inside
the δ margin once recovered and never leaves the joint limits; the pseudo-inverse law does not."""

import numpy as np
import pytest

from zoomvs.cli import main
from zoomvs.config import available_experiments, load_experiment
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate

from support import markdown_table, run_experiment

ARM_EXPERIMENTS = [n for n in available_experiments() if load_experiment(n).robot is not None]
#: the exact-sensing QP experiments (the noisy ones and the occlusion case have tests of their own)
QP_EXPERIMENTS = [n for n in ARM_EXPERIMENTS if (sc := load_experiment(n).scenario).controller.name == "qp"
                  and not sc.sensing.noisy]


def test_there_are_panda_and_ur5_experiments():
    assert {"panda-qp", "panda-qp-margin", "panda-qp-outside", "panda-qp-lens-limit", "panda-qp-joint-limit",
            "panda-qp-wrist-limit", "ur5-qp", "ur5-qp-outside", "ur5-qp-joint-limit"} <= set(ARM_EXPERIMENTS)


@pytest.mark.parametrize("name", QP_EXPERIMENTS)
def test_qp_converges_keeps_the_margin_and_the_joint_limits(name):
    run, summary = run_experiment(name)
    assert run.scenario.controller.name == "qp"
    assert run.outcome == "converged", run.message
    final = summary["final"]
    assert max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]) < 0.1 and final["rotation_rad"] < 1e-4
    delta_min = run.scenario.zoom.margins.delta_min
    recovered = int(np.argmax(run.log.delta >= delta_min))
    assert run.log.delta[recovered] >= delta_min
    assert np.all(run.log.delta[recovered:] >= delta_min), "a point re-entered the δ margin"
    robot = run.scenario.robot
    assert np.all(run.log.q >= robot.q_min) and np.all(run.log.q <= robot.q_max)
    assert np.all(np.abs(run.log.qdot) <= robot.v_max * (1 + 1e-9))
    assert summary["solver_failures"] == 0
    if run.log.delta[0] >= delta_min:
        assert summary["slack_max"] == 0.0, "a start inside the margin used the slack"


def test_pseudo_inverse_loses_points_where_the_qp_keeps_them():
    """Lens at its widest: the pseudo-inverse law's 1.5 rad turn sweeps points out of the image."""
    qp, qp_summary = run_experiment("panda-qp-lens-limit")
    pinv, pinv_summary = run_experiment("panda-qp-lens-limit", controller="pseudo-inverse")
    assert pinv_summary["points_outside_at_start"] == 0 and pinv_summary["time_outside_image_s"] > 1.0
    assert qp_summary["time_outside_image_s"] == 0.0
    assert np.allclose(qp.log.f, qp.scenario.camera.f_range[0], rtol=1e-12)  # the zoom could not help: the arm did


def test_pseudo_inverse_leaves_a_joint_limit_where_the_qp_does_not():
    """The camera turns 0.6 rad back about its optical axis, the axis of panda_joint7, which starts 0.1 rad
    from its limit: the minimum-norm command gives most of the turn to panda_joint7 (about 85 %), so the
    pseudo-inverse law ends 0.41 rad past the limit (a consequence of the scenario, the same from any start
    within round-off: tests/test_robust_outcomes.py); the QP holds it on its bound and still converges."""
    pinv, pinv_summary = run_experiment("panda-qp-wrist-limit", controller="pseudo-inverse")
    qp, qp_summary = run_experiment("panda-qp-wrist-limit")
    robot = pinv.scenario.robot
    joints = pinv_summary["joints"]
    assert joints["closest_joint"] == "panda_joint7" and joints["min_margin_rad"] < -0.3
    assert pinv.log.q[-1, 6] < robot.q_min[6] - 0.3  # it ends there: the goal pose with the wrist past its limit
    assert pinv.outcome == "converged"  # the simulated arm is not stopped by its limits
    assert qp.outcome == "converged" and qp_summary["joints"]["steps_outside_limits"] == 0
    assert (qp.log.limits_active > 0).sum() >= 1000  # on its bound for ≥ 10 s
    assert np.isclose(qp.log.q[-1, 6], robot.q_min[6], atol=1e-6)


def test_without_its_joint_bounds_the_qp_leaves_the_limit_like_the_pseudo_inverse_law():
    _, pinv_summary = run_experiment("panda-qp-wrist-limit", controller="pseudo-inverse")
    unbounded = load_experiment("panda-qp-wrist-limit", overrides={"controller": {"joint_limits": False}}).scenario
    assert unbounded.controller.joint_limits is None
    summary = summarize(simulate(unbounded))
    assert summary["joints"]["min_margin_rad"] == pytest.approx(pinv_summary["joints"]["min_margin_rad"], abs=1e-3)


@pytest.mark.parametrize("name", ["panda-qp-joint-limit", "ur5-qp-joint-limit"])
def test_joint_bounds_are_active_on_the_way_and_the_servo_still_converges(name):
    qp, qp_summary = run_experiment(name)
    _, pinv_summary = run_experiment(name, controller="pseudo-inverse")
    assert (qp.log.limits_active > 0).sum() >= 50  # the QP pressed against a joint bound for ≥ 0.5 s
    assert qp.outcome == "converged" and qp_summary["joints"]["steps_outside_limits"] == 0
    assert pinv_summary["joints"]["steps_outside_limits"] > 0


def test_report_shows_both_controllers_side_by_side(tmp_path, capsys):
    assert main(["run", "panda-qp-lens-limit", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert list(markdown_table(printed, column="pseudo-inverse")[0])[1:] == ["qp", "pseudo-inverse"]
    out = tmp_path / "panda-qp-lens-limit"
    report = (out / "report.md").read_text()
    assert list(markdown_table(report, column="pseudo-inverse")[0])[1:] == ["qp", "pseudo-inverse"]
    assert (out / "compare-pseudo-inverse" / "log.npz").is_file()
    names = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert {"joints.png", "qp.png", "zoom_rate.png", "image.png"} <= set(names)


def test_constraint_families_switch_off_by_configuration(tmp_path):
    """Ablation switches: without its visibility rows the QP loses points like the pseudo-inverse law."""
    path = tmp_path / "ablation.toml"
    path.write_text('extends = "panda-qp-lens-limit"\n[controller]\nlaw = "qp"\nvisibility = false\n'
                    'joint_limits = false\nzoom_weight = 0.0\ndamping_null = 0.0\n')
    experiment = load_experiment(str(path))
    controller = experiment.scenario.controller
    assert controller.visibility is None and controller.joint_limits is None
    assert [type(t).__name__ for t in controller.tasks] == ["FeatureTask", "DampingTask", "ZoomTask"]
    assert controller.tasks[1].mu_null == 0.0 and controller.tasks[2].weight == 0.0
    summary = summarize(simulate(experiment.scenario))
    assert summary["time_outside_image_s"] > 1.0 and summary["slack_max"] == 0.0
