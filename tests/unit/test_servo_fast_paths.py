"""The servo's shortcuts against the plain forms they replace: the arm's motion read as q₁ − q₀ where
every joint's configuration space is a vector space (pin.difference there, on every Pinocchio joint type
and the shipped robots), and the frame's homogeneous rows against np.hstack."""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.perception import homogeneous
from zoomvs.robot import available_robots, load_robot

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
