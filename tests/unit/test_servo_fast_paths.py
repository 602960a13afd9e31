"""The servo's shortcuts against the plain forms they replace (its kernels against theirs are in
test_kernels.py): the arm's motion read as q₁ − q₀ where every joint's configuration space is a vector
space (pin.difference there, on every Pinocchio joint type and the shipped robots), the frame's homogeneous
rows against np.hstack, the camera's Jacobian in one Pinocchio call against the arm plant's two, and the
refusals of joint positions and frames of the wrong shape."""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.perception import homogeneous
from zoomvs.robot import available_robots, load_robot
from zoomvs.sensing import Frame
from zoomvs.servo import Servo

_AXIS = np.array([0.3, 0.5, 0.8]) / np.linalg.norm([0.3, 0.5, 0.8])
JOINTS = {"RX": pin.JointModelRX(), "PY": pin.JointModelPY(), "HZ": pin.JointModelHZ(0.2),
          "RevoluteUnaligned": pin.JointModelRevoluteUnaligned(_AXIS),
          "PrismaticUnaligned": pin.JointModelPrismaticUnaligned(_AXIS),
          "HelicalUnaligned": pin.JointModelHelicalUnaligned(_AXIS, 0.2), "Translation": pin.JointModelTranslation(),
          "SphericalZYX": pin.JointModelSphericalZYX(), "Universal": pin.JointModelUniversal(_AXIS, np.array([1.0, 0, 0])),
          "Ellipsoid": pin.JointModelEllipsoid(),
          # nq > nv: their configurations are not vector spaces
          "RUBX": pin.JointModelRUBX(), "Spherical": pin.JointModelSpherical(), "Planar": pin.JointModelPlanar(),
          "FreeFlyer": pin.JointModelFreeFlyer()}


def _differences_are_subtractions(model: pin.Model, rng: np.random.Generator) -> bool:
    model.lowerPositionLimit[:], model.upperPositionLimit[:] = -3.0, 3.0
    for _ in range(100):
        q0 = pin.randomConfiguration(model)
        q1 = pin.randomConfiguration(model) if rng.random() < 0.5 else q0 + rng.normal(0, 1e-3, model.nq)
        if q1.shape != q0.shape or not np.array_equal(pin.difference(model, q0, q1), q1 - q0):
            return False
    return True


@pytest.mark.parametrize("name", sorted(JOINTS))
def test_the_difference_of_configurations_is_their_subtraction_exactly_where_nq_equals_nv(name):
    """Servo._read_motion's premise: a joint with nq = nv has a vector-space configuration (pin.difference
    is q₁ − q₀, bit for bit), and every other joint has nq > nv, so a model with nq = nv has only the former."""
    model = pin.Model()
    model.addJoint(0, JOINTS[name], pin.SE3.Identity(), "joint")
    model.addJoint(1, pin.JointModelRZ(), pin.SE3.Identity(), "second")
    vector_space = model.nq == model.nv
    assert vector_space == (name not in ("RUBX", "Spherical", "Planar", "FreeFlyer"))
    assert _differences_are_subtractions(model, np.random.default_rng(0)) == vector_space


@pytest.mark.parametrize("name", available_robots())
def test_the_shipped_robots_configurations_are_vector_spaces(name):
    model = load_robot(name).model
    assert model.nq == model.nv and _differences_are_subtractions(pin.Model(model), np.random.default_rng(1))


def test_homogeneous_rows_are_np_hstack():
    rng = np.random.default_rng(2)
    for n in range(1, 20):
        p = rng.uniform(-100, 600, (n, 2))
        p[rng.random(n) < 0.2] = np.nan
        assert np.array_equal(homogeneous(p), np.hstack([p, np.ones((n, 1))]), equal_nan=True)
        assert np.array_equal(homogeneous(p.astype(np.float32)), np.hstack([p.astype(np.float32), np.ones((n, 1))]),
                              equal_nan=True)
        assert np.array_equal(homogeneous(p.tolist()), np.hstack([p, np.ones((n, 1))]), equal_nan=True)
    p3 = rng.normal(size=(5, 3))
    assert homogeneous(p3) is p3 and homogeneous(np.zeros(4)).shape == (4,)  # n×3 and other shapes as given


def _close(x: np.ndarray, reference: np.ndarray) -> bool:
    return bool(np.max(np.abs(x - reference), initial=0.0) <= 1e-12 * max(1.0, np.max(np.abs(reference), initial=0.0)))


@pytest.mark.parametrize("given_J_cam", [False, True])
def test_an_arm_servo_refuses_joint_positions_of_the_wrong_size(given_J_cam):
    """The servo reads q before Pinocchio does, whether it computes J_cam or is given it."""
    sc = load_experiment("panda-qp").scenario
    servo = Servo.from_scenario(sc)
    q = sc.make_plant().q
    J_cam = servo.camera_jacobian(q) if given_J_cam else None
    p = np.full((len(sc.points_W), 2), 256.0)
    with pytest.raises(ValueError, match=r"servo.step: q of shape \(6,\); the arm has 7 joint positions"):
        servo.step(Frame(p, sc.f_start), sc.f_start, q=q[:6], J_cam=J_cam)


@pytest.mark.parametrize("shape", [(12, 1), (12, 4), (11, 3), (24,), (12, 2, 1)])
def test_a_frame_of_any_other_shape_is_refused_with_its_shape(shape):
    sc = load_experiment("panda-qp").scenario
    servo = Servo.from_scenario(sc)
    with pytest.raises(ValueError, match=rf"frame: pixels of shape \({', '.join(map(str, shape))},?\); expected \(12, 2\)"):
        servo.step(Frame(np.full(shape, 256.0), sc.f_start), sc.f_start, q=sc.make_plant().q)


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_the_servos_camera_jacobian_is_the_frame_jacobian_of_every_joint_jacobian(name):
    """Servo.camera_jacobian's one call against the two the arm plant makes (computeJointJacobians, then
    getFrameJacobian in the camera frame), on random configurations."""
    sc = load_experiment("panda-qp" if name == "panda" else "ur5-qp-outside").scenario
    robot, servo = sc.robot, Servo.from_scenario(sc)
    data = robot.model.createData()
    for _ in range(200):
        q = pin.randomConfiguration(robot.model)
        pin.computeJointJacobians(robot.model, data, q)
        plain = pin.getFrameJacobian(robot.model, data, robot.camera_frame, pin.LOCAL)
        assert _close(servo.camera_jacobian(q), plain)
