"""Optional cross-check of the Pinocchio arm kinematics against Drake (``pip install zoomvs[drake]``).

Skipped where pydrake is not installed, except where ZOOMVS_REQUIRE_DRAKE is set (CI sets it and installs
the extra, so the cross-check runs there). Drake parses the same example-robot-data URDF (geometry
stripped: kinematics need none) with its root link welded to the world, like Pinocchio's fixed base.

Conventions: X_AB is frame B's pose in frame A (4×4); W world, P the camera's parent frame (``tool0``
for the UR5, ``panda_hand`` for the Panda), C the ``zoomvs_camera`` frame. zoomvs' camera Jacobian is
Pinocchio LOCAL: the camera origin's twist expressed in C, rows (linear, angular). Drake's
CalcJacobianSpatialVelocity gives rows (angular, linear) expressed in W, so it is rotated by R_WCᵀ and
its rows are swapped. Joints are matched by name, never by index; the Panda's fingers, locked in
zoomvs, are set in Drake to the loader's reference configuration q0 and their columns dropped.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

if os.environ.get("ZOOMVS_REQUIRE_DRAKE"):
    import pydrake  # noqa: F401  (an ImportError fails the run)
else:
    pydrake = pytest.importorskip("pydrake")

from pydrake.multibody.parsing import Parser  # noqa: E402
from pydrake.multibody.plant import MultibodyPlant  # noqa: E402
from pydrake.multibody.tree import JacobianWrtVariable  # noqa: E402

import example_robot_data  # noqa: E402
import example_robot_data.robots_loader as rl  # noqa: E402

from zoomvs.arm import ArmPlant  # noqa: E402
from zoomvs.robot import load_robot  # noqa: E402

LOADERS = {"ur5": rl.UR5Loader, "panda": rl.PandaLoader}
PARENT = {"ur5": "tool0", "panda": "panda_hand"}


def drake_plant(name, tmp_path):
    """A finalized Drake plant of the robot's URDF without <visual>/<collision>, root link welded to W."""
    root = ET.parse(LOADERS[name]().df_path).getroot()
    for link in root.iter("link"):
        for tag in ("visual", "collision"):
            for element in link.findall(tag):
                link.remove(element)
    children = {joint.find("child").get("link") for joint in root.iter("joint") if joint.find("child") is not None}
    (base,) = [link.get("name") for link in root.iter("link") if link.get("name") not in children]
    urdf = tmp_path / f"{name}.urdf"
    urdf.write_text(ET.tostring(root, encoding="unicode"))
    plant = MultibodyPlant(time_step=0.0)
    Parser(plant).AddModels(str(urdf))
    if base != "world":  # the UR5 URDF has its own <link name="world">, which Drake takes as W
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(base))
    plant.Finalize()
    return plant


def drake_context(plant, robot, q, q_ref):
    """Context at zoomvs' q, the locked joints of the full URDF model at their reference values."""
    context = plant.CreateDefaultContext()
    positions = plant.GetPositions(context)
    for joint_name, value in q_ref.items():
        positions[plant.GetJointByName(joint_name).position_start()] = value
    for joint_name, value in zip(list(robot.model.names)[1:], q):
        positions[plant.GetJointByName(joint_name).position_start()] = value
    plant.SetPositions(context, positions)
    return context


def pinocchio_parent_pose(robot, q, parent):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.model.getFrameId(parent)].homogeneous


@pytest.fixture(params=["ur5", "panda"])
def setup(request, tmp_path):
    name = request.param
    robot = load_robot(name)
    plant = drake_plant(name, tmp_path)
    full = example_robot_data.load(name)
    q_ref = {full.model.names[i]: full.q0[full.model.joints[i].idx_q] for i in range(1, full.model.njoints)
             if full.model.names[i] not in robot.model.names}
    X_PC = np.linalg.inv(pinocchio_parent_pose(robot, robot.home, PARENT[name])) @ robot.camera_pose(robot.home)
    rng = np.random.default_rng(20240611)
    qs = [rng.uniform(robot.q_min, robot.q_max) for _ in range(10)]
    return name, robot, plant, q_ref, X_PC, qs


def test_camera_pose_matches_drake(setup):
    name, robot, plant, q_ref, X_PC, qs = setup
    P = plant.GetFrameByName(PARENT[name])
    for q in qs:
        context = drake_context(plant, robot, q, q_ref)
        X_WP = plant.CalcRelativeTransform(context, plant.world_frame(), P).GetAsMatrix4()
        np.testing.assert_allclose(X_WP @ X_PC, robot.camera_pose(q), rtol=0, atol=1e-9)


def test_camera_jacobian_matches_drake(setup):
    name, robot, plant, q_ref, X_PC, qs = setup
    P = plant.GetFrameByName(PARENT[name])
    columns = [plant.GetJointByName(robot.model.names[i]).velocity_start() for i in range(1, robot.model.njoints)]
    order = [robot.model.joints[i].idx_v for i in range(1, robot.model.njoints)]
    for q in qs:
        context = drake_context(plant, robot, q, q_ref)
        J_W = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, P, X_PC[:3, 3],
                                                plant.world_frame(), plant.world_frame())
        R_WC = robot.camera_pose(q)[:3, :3]
        J_C = np.zeros((6, robot.model.nv))
        J_C[:, order] = np.vstack([R_WC.T @ J_W[3:], R_WC.T @ J_W[:3]])[:, columns]
        np.testing.assert_allclose(J_C, ArmPlant(robot, q, 0.015).camera_jacobian(), rtol=0, atol=1e-9)
