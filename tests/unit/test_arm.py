"""The Pinocchio arm plant and the robot descriptions."""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.arm import ArmPlant
from zoomvs.cli import main
from zoomvs.errors import ConfigError
from zoomvs.robot import CAMERA_FRAME, available_robots, load_robot, solve_ik

ROBOTS = ["panda", "ur5"]


def _random_configurations(robot, count, seed=0):
    rng = np.random.default_rng(seed)
    lo, hi = np.maximum(robot.q_min, -np.pi), np.minimum(robot.q_max, np.pi)
    return [rng.uniform(lo, hi) for _ in range(count)]


def test_shipped_robots():
    assert set(ROBOTS) <= set(available_robots())
    panda = load_robot("panda")
    assert panda.model.nq == 7  # fingers locked
    assert CAMERA_FRAME in [f.name for f in panda.model.frames]
    assert panda.camera.f_range == (0.005, 0.05) and panda.f_rate_max == pytest.approx(0.01)
    assert load_robot("ur5").model.nq == 6


@pytest.mark.parametrize("name", ROBOTS)
def test_limits_come_from_the_urdf(name):
    import example_robot_data

    robot = load_robot(name)
    full = example_robot_data.load(name).model
    n = robot.model.nq
    assert np.array_equal(robot.q_min, full.lowerPositionLimit[:n])
    assert np.array_equal(robot.q_max, full.upperPositionLimit[:n])
    assert np.array_equal(robot.v_max, full.velocityLimit[:n])


@pytest.mark.parametrize("name", ROBOTS)
def test_camera_jacobian_matches_finite_differences(name):
    """X(q + h e_j) ≈ X(q) exp(h J_cam[:, j]): J_cam is the camera-frame (LOCAL) Jacobian."""
    robot = load_robot(name)
    h = 1e-6
    for q in _random_configurations(robot, 5):
        plant = ArmPlant(robot, q, 0.015)
        J = plant.camera_jacobian()
        X = pin.SE3(plant.X_WC)
        for j in range(robot.model.nv):
            dq = np.zeros(robot.model.nv)
            dq[j] = h
            X_plus, X_minus = pin.SE3(robot.camera_pose(q + dq)), pin.SE3(robot.camera_pose(q - dq))
            numeric = (pin.log6(X.actInv(X_plus)).vector - pin.log6(X.actInv(X_minus)).vector) / (2 * h)
            assert np.allclose(J[:, j], numeric, atol=1e-7), f"joint {j}"


@pytest.mark.parametrize("name", ROBOTS)
def test_integration_is_exact_for_revolute_joints(name):
    robot = load_robot(name)
    q = robot.home.copy()
    plant = ArmPlant(robot, q, 0.015)
    qdot = np.linspace(-0.3, 0.3, robot.model.nv)
    for _ in range(10):
        plant.step(qdot, 0.016, 0.01)
    assert np.allclose(plant.q, q + 0.1 * qdot)
    assert np.allclose(plant.X_WC, robot.camera_pose(q + 0.1 * qdot))
    assert plant.f == 0.016


def test_hand_eye_transform_places_the_camera_on_its_parent_frame():
    robot = load_robot("panda")
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.home)
    X_WP = data.oMf[robot.model.getFrameId("panda_hand")].homogeneous
    X_PC = np.linalg.solve(X_WP, robot.camera_pose(robot.home))
    assert np.allclose(X_PC[:3, :3], np.eye(3)) and np.allclose(X_PC[:3, 3], [0, 0, 0.1])


def test_inverse_kinematics_reaches_a_nearby_camera_pose():
    robot = load_robot("panda")
    q_goal = robot.home
    target = robot.camera_pose(q_goal) @ pin.exp6(np.array([0.05, -0.03, 0.02, 0.0, 0.1, 0.3])).homogeneous
    q, residual = solve_ik(robot, target, q_goal)
    assert residual < 1e-9 and np.allclose(robot.camera_pose(q), target, atol=1e-8)


def _robot_file(tmp_path, **changes):
    text = open(load_robot("panda").path).read()
    for old, new in changes.items():
        assert old in text or old == "append", old
        text = text + new if old == "append" else text.replace(old, new)
    path = tmp_path / "robot.toml"
    path.write_text(text)
    return path


def _experiment_with_robot(tmp_path, robot: str):
    path = tmp_path / "exp.toml"
    path.write_text(f'extends = "panda-qp"\n[plant]\ntype = "arm"\nrobot = "{robot}"\n')
    return str(path)


def _fails(capsys, argv, message):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("zoomvs: error: ") and message in err, err


def test_unknown_robot_lists_the_known_ones(tmp_path, capsys):
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, "kuka")], "unknown robot 'kuka'; known: panda, ur5")


def test_urdf_that_does_not_exist_or_does_not_parse(tmp_path, capsys):
    path = _robot_file(tmp_path, **{'source = "example-robot-data"': 'source = "urdf"\nurdf = "missing.urdf"'})
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, str(path))], f"the URDF file {tmp_path / 'missing.urdf'} does not exist")
    (tmp_path / "broken.urdf").write_text("<robot name='x'><link name='a'></robot")
    path = _robot_file(tmp_path, **{'source = "example-robot-data"': 'source = "urdf"\nurdf = "broken.urdf"'})
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, str(path))], "broken.urdf does not parse as a URDF")


def test_camera_parent_frame_not_in_the_model(tmp_path, capsys):
    path = _robot_file(tmp_path, **{'parent_frame = "panda_hand"': 'parent_frame = "panda_hnd"'})
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, str(path))],
           "camera.parent_frame: no frame 'panda_hnd' in the model; frames: universe, panda_link0")


def test_home_outside_the_joint_limits(tmp_path, capsys):
    path = _robot_file(tmp_path, **{"home = [0.0, -0.785398": "home = [3.5, -0.785398"})
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, str(path))],
           "model.home is outside the joint limits: panda_joint1 = 3.5 not in [-2.897, 2.897]")


def test_empty_lens_range(tmp_path, capsys):
    path = _robot_file(tmp_path, **{"f_range_mm = [5.0, 50.0]": "f_range_mm = [20.0, 20.0]"})
    _fails(capsys, ["run", _experiment_with_robot(tmp_path, str(path))], "the lens range f_range_mm must satisfy 0 < min < max (got [20, 20] mm)")


def test_solver_that_is_not_installed(tmp_path, capsys):
    path = tmp_path / "exp.toml"
    path.write_text('extends = "panda-qp"\n[controller]\nlaw = "qp"\nsolver = "gurobi"\n')
    _fails(capsys, ["run", str(path)], "QP solver 'gurobi' is not installed; installed: ")


def test_unknown_locked_joint(tmp_path):
    path = _robot_file(tmp_path, **{'"panda_finger_joint2"]': '"panda_finger_joint3"]'})
    with pytest.raises(ConfigError, match="no joint 'panda_finger_joint3' in the model; joints: panda_joint1"):
        load_robot(str(path))
