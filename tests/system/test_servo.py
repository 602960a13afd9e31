"""The Servo as a user drives it: a hand-written loop (no simulate) with measured pixels, the encoder's
reading and, for an arm, its joint positions."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.errors import TargetLost
from zoomvs.geometry import integrate_body_twist, points_in_frame, pose_error
from zoomvs.sensing import Frame
from zoomvs.servo import Servo
from zoomvs.simulation import simulate


def _pixels(sc, X_WC, f):
    """What a camera measures: n×2 pixels, a NaN row for each point outside the image."""
    p = sc.camera.project(points_in_frame(X_WC, sc.points_W), f)[:, :2]
    p[~sc.camera.inside(p)] = np.nan
    return p


def _converged(sc, X_WC) -> bool:
    e = pose_error(X_WC, sc.X_goal)
    return np.abs(e["translation"]).max() < 1e-4 and e["angle"] < 1e-4


def test_a_hand_written_free_camera_loop_converges_as_simulate_does():
    sc = load_experiment("paper-sim2").scenario
    J_cam = sc.make_plant().camera_jacobian()  # the paper's 4 DOF: (v_x, v_y, v_z, ω_z)
    servo = Servo.from_scenario(sc)  # the plant's J_cam by default
    assert servo.nv == 4
    X, f = sc.X_start.copy(), sc.f_start
    for k in range(int(40 / sc.dt)):
        cmd = servo.step(Frame(_pixels(sc, X, f), f), f)
        X = integrate_body_twist(X, J_cam @ cmd.qdot, sc.dt)
        f = min(max(f + cmd.f_rate * sc.dt, sc.camera.f_range[0]), sc.camera.f_range[1])
        if _converged(sc, X):
            break
    assert _converged(sc, X)
    run = simulate(sc)  # the simulator drives the same servo: the same path, step for step
    assert run.outcome == "converged"
    assert k < len(run.log.t)
    np.testing.assert_allclose(X, run.log.X_WC[k + 1] if k + 1 < len(run.log.t) else run.log.X_WC[-1], atol=1e-9)


def test_a_hand_written_arm_loop_converges_from_joint_positions_alone():
    """The servo computes J_cam(q) itself and reads what the arm did from the joint positions it is given."""
    sc = load_experiment("panda-qp").scenario
    servo = Servo.from_scenario(sc)
    model = sc.robot.model
    q, f = sc.make_plant().q.copy(), sc.f_start
    for _ in range(int(40 / sc.dt)):
        X = sc.robot.camera_pose(q)
        cmd = servo.step(Frame(_pixels(sc, X, f), f), f, q=q)
        assert cmd.qdot.shape == (model.nv,)
        q = pin.integrate(model, q, cmd.qdot * sc.dt)
        f += cmd.f_rate * sc.dt
        if _converged(sc, X):
            break
    assert _converged(sc, sc.robot.camera_pose(q))
    assert sc.camera.f_range[0] <= f <= sc.camera.f_range[1]


def test_between_frames_the_servo_holds_the_last_one():
    """No new image (frame None): the servo still commands, from the newest frame it has."""
    sc = load_experiment("paper-sim2").scenario
    servo = Servo.from_scenario(sc, sc.make_plant().camera_jacobian())
    first = servo.step(Frame(_pixels(sc, sc.X_start, sc.f_start), sc.f_start), sc.f_start)
    held = servo.step(None, sc.f_start)
    assert np.all(np.isfinite(held.qdot)) and np.linalg.norm(held.qdot) > 0
    assert servo.k == 2 and not first.waiting


def test_without_a_first_frame_or_at_the_lens_widest_with_too_few_points_the_target_is_lost():
    sc = load_experiment("paper-sim2").scenario
    servo = Servo.from_scenario(sc, sc.make_plant().camera_jacobian())
    f_min = sc.camera.f_range[0]
    p = np.full((len(sc.points_W), 2), np.nan)
    p[:2] = 100.0, 200.0  # two points seen: too few for the space
    with pytest.raises(TargetLost, match=r"only 2 points are visible.*the lens is at its widest \(5 mm\)"):
        servo.step(Frame(p, f_min), f_min)


def test_with_too_few_points_in_view_the_servo_waits_for_the_zoom_out():
    sc = load_experiment("paper-sim2").scenario
    servo = Servo.from_scenario(sc, sc.make_plant().camera_jacobian())
    p = np.full((len(sc.points_W), 2), np.nan)
    p[:2] = 100.0, 200.0
    cmd = servo.step(Frame(p, 0.02), 0.02)
    assert cmd.waiting and not cmd.qdot.any() and cmd.f_rate < 0
    assert "the servo waits while the zoom zooms out" in servo.events[-1]
    resumed = servo.step(Frame(_pixels(sc, sc.X_start, sc.f_start), sc.f_start), sc.f_start)
    assert not resumed.waiting and not servo.waiting


def test_an_arm_servo_needs_the_joint_positions():
    sc = load_experiment("panda-qp").scenario
    servo = Servo.from_scenario(sc)
    with pytest.raises(ValueError, match="an arm's servo needs its joint positions q"):
        servo.step(Frame(_pixels(sc, sc.X_start, sc.f_start), sc.f_start), sc.f_start)


def test_a_frame_of_the_wrong_shape_is_refused_with_its_shape():
    sc = load_experiment("paper-sim2").scenario
    servo = Servo.from_scenario(sc)
    with pytest.raises(ValueError, match=r"frame: pixels of shape \(11, 2\); expected \(12, 2\), a row per target point"):
        servo.step(Frame(_pixels(sc, sc.X_start, sc.f_start)[:11], sc.f_start), sc.f_start)
