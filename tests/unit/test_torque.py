"""The torque-level arm plant (velocity tracking on Pinocchio's dynamics, sub-step stability), the zoom
motor, and their configuration."""

import math

import numpy as np
import pytest

from zoomvs.cli import main
from zoomvs.config import load_experiment
from zoomvs.errors import ConfigError
from zoomvs.geometry import pose_error
from zoomvs.robot import load_robot
from zoomvs.simulation import simulate
from zoomvs.torque import TRACKING, TorqueArmPlant, ZoomMotor

DT = 1e-3  #: control step of the plant tests (s)


@pytest.fixture(scope="module")
def panda():
    return load_robot("panda")


def _plant(robot, tracking="computed-torque", gain=100.0, substep=2.5e-4, tau_max=None, lag=0.0):
    zoom = ZoomMotor(0.015, robot.camera.f_range, robot.f_rate_max, lag)
    tau_max = robot.torque_limits("test") if tau_max is None else tau_max
    return TorqueArmPlant(robot, robot.home, zoom, tau_max, tracking, gain, substep)


@pytest.mark.parametrize("name, limits", [("panda", [87.0] * 4 + [12.0] * 3), ("ur5", [150.0] * 3 + [28.0] * 3)])
def test_shipped_robots_have_the_urdf_torque_limits(name, limits):
    assert np.array_equal(load_robot(name).torque_limits("test"), limits)


def test_unsaturated_computed_torque_is_an_exact_first_order_lag(panda):
    """M K e + n through ABA gives v̇ = K e: after n sub-steps, v − q̇* = (1 − hK)ⁿ (v₀ − q̇*)."""
    plant = _plant(panda)
    qdot = np.linspace(-0.3, 0.3, 7)
    plant.step(qdot, 0.015, 0.01)  # 40 sub-steps of 0.25 ms
    assert np.all(np.abs(plant.tau) < plant.tau_max)
    np.testing.assert_allclose(plant.v - qdot, (1 - 2.5e-4 * 100.0) ** 40 * -qdot, rtol=0, atol=1e-12)


@pytest.mark.parametrize("tracking, rms_max", [("computed-torque", 0.015), ("pd-gravity", 0.03)])
def test_tracks_a_smooth_joint_velocity_profile(panda, tracking, rms_max):
    """q̇*_j = 0.5 sin(ω_j t) rad/s (0.3–0.9 Hz) for 2 s: RMS of v − q̇* (the command held over each step)
    0.0131 rad/s with computed torque (the K = 100 s⁻¹ lag, about A ω / K), 0.0263 with PD + gravity."""
    plant = _plant(panda, tracking)
    omega = 2 * np.pi * np.array([0.5, 0.4, 0.6, 0.3, 0.7, 0.8, 0.9])
    errors, torque = [], []
    for k in range(2000):
        qdot = 0.5 * np.sin(omega * k * DT)
        plant.step(qdot, 0.015, DT)
        errors.append(plant.v - qdot)
        torque.append(np.abs(plant.tau) / plant.tau_max)
    rms = math.sqrt(np.mean(np.square(errors)))
    assert rms < rms_max, rms
    assert np.max(torque) <= 1.0


def _square_wave_run(robot, substep, tau_max=None):
    """The hard case: PD + gravity at K = 600 s⁻¹ (its fastest mode at home, λ ≈ 3.9 K, gives h λ = 0.59 at
    h = 0.25 ms and 2.3 at 1 ms), commanded velocity steps of ±(0.2 … 1) rad/s every 0.2 s for 2 s, the
    largest on joint 7 (K_d = K M̄₇₇ ≈ 4 N·m·s/rad). Returns the largest |v| and the largest error over
    the last 50 ms before each step (the settled error)."""
    plant = _plant(robot, "pd-gravity", 600.0, substep, tau_max)
    amplitude = np.array([0.2, 0.2, 0.2, 0.2, 0.5, 0.5, 1.0])
    v, errors = [], []
    with np.errstate(over="ignore", invalid="ignore"):
        for k in range(2000):
            qdot = amplitude if (k // 200) % 2 == 0 else -amplitude
            plant.step(qdot, 0.015, DT)
            v.append(np.abs(plant.v).max())
            errors.append(np.abs(plant.v - qdot).max())
    settled = np.array(errors).reshape(10, 200)[:, 150:].max()
    return max(v), settled


def test_hard_case_is_stable_at_the_default_sub_step(panda):
    v_max, settled = _square_wave_run(panda, 2.5e-4)
    assert v_max < 1.2 and settled < 1e-3, (v_max, settled)


def test_hard_case_is_unstable_at_1_ms_sub_steps(panda):
    """At h = 1 ms the fastest PD mode has h λ > 2: with the torque limits the loop chatters on them and
    never settles (settled error 0.46 rad/s); without them it diverges (|v| ≈ 1e3 rad/s)."""
    _, settled = _square_wave_run(panda, 1e-3)
    assert settled > 0.1, settled
    v_max, _ = _square_wave_run(panda, 1e-3, tau_max=np.full(7, np.inf))
    assert not v_max < 100.0, v_max


def test_zoom_motor_step_response_and_rate_limit():
    tau_z, rate = 0.1, 0.01
    small = ZoomMotor(0.015, (0.005, 0.05), rate, tau_z)  # a 0.5 mm step: below the 1 mm knee τ_z ḟ_max
    for _ in range(100):
        small.step(0.0155, DT)
    assert (small.f - 0.015) / 0.0005 == pytest.approx(1 - math.exp(-1), abs=1e-9)

    large = ZoomMotor(0.015, (0.005, 0.05), rate, tau_z)  # a step past the lens range: r is clipped to 50 mm
    f = [large.f] + [large.step(0.08, DT) for _ in range(8000)]
    assert np.max(np.diff(f)) <= rate * DT * (1 + 1e-12)
    assert np.diff(f)[0] == pytest.approx(rate * DT) and f[-1] == pytest.approx(0.05, abs=1e-12)

    one, many = ZoomMotor(0.015, (0.005, 0.05), rate, tau_z), ZoomMotor(0.015, (0.005, 0.05), rate, tau_z)
    one.step(0.03, 2.0)
    for _ in range(2000):
        many.step(0.03, DT)
    assert one.f == pytest.approx(many.f, abs=1e-12)  # exact for a constant set-point


def test_plant_zoom_without_lag_follows_the_command_and_with_lag_delays_a_ramp(panda):
    plant = _plant(panda)
    plant.step(np.zeros(7), 0.01505, 0.01)  # within the rate limit (0.1 mm per step)
    assert plant.f == 0.01505
    plant = _plant(panda, lag=0.05)
    for _ in range(1000):  # the controller's ramp ḟ = 2 mm/s: f_next = f + ḟ dt
        plant.step(np.zeros(7), plant.f + 0.002 * DT, DT)
    assert plant.zoom.reference == pytest.approx(0.017)
    x = math.exp(-DT / 0.05)  # the lag behind a staircase set-point: ḟ dt x / (1 − x) ≈ ḟ (τ_z − dt / 2)
    assert plant.zoom.reference - plant.f == pytest.approx(0.002 * DT * x / (1 - x), rel=1e-6)


@pytest.mark.slow
def test_panda_qp_converges_on_the_torque_plant():
    """Computed torque at 0.25 ms sub-steps under the QP at dt = 0.01 s: converged at 41.68 s (the
    velocity plant: 41.77 s), the camera pose error falling at every 0.5 s."""
    sc = load_experiment("panda-qp", overrides={"plant": {"actuation": "torque"}}).scenario
    run = simulate(sc)
    assert run.outcome == "converged" and run.log.t[-1] < 43.0, run.message
    error = [np.abs(pose_error(X, sc.X_goal)["translation"]).max() for X in run.log.X_WC[::50]]
    assert np.all(np.diff(error) < 0)


def _two_joint_robot(tmp_path, extra=""):
    links = "".join(f'<link name="link{i}"><inertial><mass value="1"/><origin xyz="0 0 0.1"/>'
                    f'<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>' for i in range(3))
    joints = "".join(f'<joint name="joint_{n}" type="revolute"><parent link="link{i}"/><child link="link{i + 1}"/>'
                     f'<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/><limit lower="-2" upper="2" velocity="1" effort="0"/></joint>'
                     for i, n in enumerate("ab"))
    (tmp_path / "two.urdf").write_text(f'<robot name="two">{links}{joints}</robot>')
    robot = tmp_path / "two.toml"
    robot.write_text(f'[model]\nsource = "urdf"\nurdf = "two.urdf"\nhome = [0.0, 0.0]\n{extra}'
                     '[camera]\nparent_frame = "link2"\n')
    return robot


def test_missing_torque_limits(tmp_path, capsys):
    robot = _two_joint_robot(tmp_path)
    experiment = tmp_path / "exp.toml"
    experiment.write_text(f'extends = "panda-qp"\n[plant]\nrobot = "{robot}"\nactuation = "torque"\n')
    assert main(["run", str(experiment)]) == 2
    assert capsys.readouterr().err.strip() == (
        f'zoomvs: error: {experiment}: plant.actuation = "torque": the URDF of robot \'two\' gives no torque limit '
        f"for joint_a, joint_b; set [model] torque_limits = [...] (N·m, one per joint: joint_a, joint_b) in {robot}")
    assert np.array_equal(load_robot(str(robot)).tau_max, [0.0, 0.0])  # the velocity plant needs none
    assert np.array_equal(load_robot(str(_two_joint_robot(tmp_path, "torque_limits = [5.0, 3]\n"))).torque_limits("x"), [5.0, 3.0])
    with pytest.raises(ConfigError, match=r"model.torque_limits has 1 values but the model has 2 joints \(joint_a, joint_b\)"):
        load_robot(str(_two_joint_robot(tmp_path, "torque_limits = [5.0]\n")))


ARM = 'extends = "panda-qp"\n[plant]\ntype = "arm"\nrobot = "panda"\n'


@pytest.mark.parametrize("text, message", [
    (ARM + 'actuation = "torque"\ntracking = "pid"\n', f"plant.tracking = 'pid' is not allowed; allowed: {', '.join(TRACKING)}"),
    (ARM + 'actuation = "force"\n', "plant.actuation = 'force' is not allowed; allowed: velocity, torque"),
    (ARM + 'actuation = "torque"\nsubstep_s = 0.02\n', "plant.substep_s = 0.02 s must lie in [run.dt / 10,000, run.dt] = [1e-06, 0.01] s"),
    (ARM + 'actuation = "torque"\nzoom_lag_s = -1\n', "plant.zoom_lag_s must be non-negative (got -1)"),
    ('extends = "paper-sim2"\n[plant]\nactuation = "torque"\n', 'plant.actuation = "torque" needs an arm (plant.type = "arm")'),
])
def test_bad_plant_settings(tmp_path, text, message):
    path = tmp_path / "exp.toml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_experiment(str(path))
    assert str(info.value) == f"{path}: {message}"
