"""The servo's shortcuts against the plain forms they replace: the arm's motion read as q₁ − q₀ where
every joint's configuration space is a vector space (pin.difference there, on every Pinocchio joint type
and the shipped robots) and its twist in one kernel, the depth regressor and the depth-free feature rate
in one kernel, and the frame's homogeneous rows (against np.hstack) with the rows seen in one kernel."""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.perception import _frame_rows, _frame_rows_reference, _motion_model, _motion_model_reference, homogeneous
from zoomvs.robot import available_robots, load_robot
from zoomvs.sensing import Frame
from zoomvs.servo import Servo, _arm_twist, _arm_twist_reference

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


def test_the_arm_twist_kernel_is_its_plain_form():
    rng = np.random.default_rng(3)
    for _ in range(300):
        nv = int(rng.integers(1, 10))
        J, q0 = rng.normal(size=(6, nv)) * 10.0 ** rng.uniform(-2, 2), rng.uniform(-3, 3, nv)
        q1, dt = q0 + rng.normal(0, 10.0 ** rng.uniform(-6, 0), nv), float(rng.uniform(1e-3, 0.1))
        twist, plain = np.full(6, np.nan), np.full(6, np.nan)
        _arm_twist(J, q0, q1, dt, twist)
        _arm_twist_reference(J, q0, q1, dt, plain)
        assert _close(twist, plain)


def test_the_motion_model_kernel_is_its_plain_form():
    rng = np.random.default_rng(4)
    for _ in range(300):
        m, n = int(rng.integers(1, 40)), int(rng.integers(1, 15))
        D = rng.normal(size=(m, 2 * n)) * (rng.random((1, 2 * n)) < 0.7)
        J_1, J_R = rng.normal(size=(2 * n, 6)) * 1e3, rng.normal(size=(m, 3))
        s_f, v = rng.normal(size=m) * (rng.random() < 0.7), rng.normal(size=6)
        f_rate = float(rng.normal()) * 10.0 ** rng.uniform(-4, 0)
        for rate in (f_rate, np.float64(f_rate)):
            (W, known), (W_plain, known_plain) = _motion_model(D, J_1, J_R, s_f, v, rate), \
                _motion_model_reference(D, J_1, J_R, s_f, v, rate)
            assert W.shape == (m, n) and _close(W, W_plain) and _close(known, known_plain)


def test_an_arm_servo_refuses_joint_positions_of_the_wrong_size():
    """With J_cam given, Pinocchio does not read q before the servo does."""
    sc = load_experiment("panda-qp").scenario
    servo = Servo.from_scenario(sc)
    q = sc.make_plant().q
    J_cam = servo.camera_jacobian(q)
    p = np.full((len(sc.points_W), 2), 256.0)
    with pytest.raises(ValueError, match=r"servo.step: q of shape \(6,\); the arm has 7 joint positions"):
        servo.step(Frame(p, sc.f_start), sc.f_start, q=q[:6], J_cam=J_cam)


def test_the_frame_rows_kernel_is_its_plain_form():
    rng = np.random.default_rng(5)
    for i in range(300):
        n = int(rng.integers(1, 20))
        p = np.column_stack((rng.uniform(-100, 600, (n, 2)), rng.uniform(0.5, 1.5, n)))[:, :2 + i % 2]
        p[:, :2][rng.random((n, 2)) < 0.15] = np.nan  # u or v not seen
        if i % 5 == 0:
            p = np.repeat(p, 2, axis=0)[::2]  # a strided view
        rows, seen = _frame_rows(p)
        rows_plain, seen_plain = _frame_rows_reference(p)
        assert np.array_equal(rows, rows_plain, equal_nan=True) and np.array_equal(seen, seen_plain)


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
