"""An arm plant on Pinocchio: the camera is the ``zoomvs_camera`` frame of a :class:`~zoomvs.robot.Robot`.

The command is q̇ (nv); v_c = J_cam(q) q̇ with J_cam the 6×nv frame Jacobian expressed in the camera
frame (Pinocchio LOCAL: linear then angular, like zoomvs twists). Integration q ← q ⊕ q̇ dt is exact for
revolute and prismatic joints at constant q̇.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from .plant import lens_stop
from .robot import Robot


class ArmPlant:
    """A velocity-controlled arm carrying the camera; the lens stops at the ends of ``f_range``."""

    def __init__(self, robot: Robot, q: np.ndarray, f: float, f_range: tuple[float, float] = (0.0, math.inf)) -> None:
        self.robot = robot
        self.model, self.data = robot.model, robot.model.createData()
        self.q = np.array(q, dtype=float)
        self.f = float(f)
        self.f_range = f_range
        self._update()

    @property
    def nv(self) -> int:
        return self.model.nv

    def _update(self) -> None:
        pin.computeJointJacobians(self.model, self.data, self.q)  # also runs forward kinematics
        self.X_WC = pin.updateFramePlacement(self.model, self.data, self.robot.camera_frame).homogeneous

    def camera_jacobian(self) -> np.ndarray:
        """J_cam (6×nv) at the current q, in the camera frame."""
        return pin.getFrameJacobian(self.model, self.data, self.robot.camera_frame, pin.LOCAL)

    def set_state(self, q: np.ndarray, f: float) -> None:
        """Place the arm at q with focal length f (replays and benchmarks)."""
        self.q = np.array(q, dtype=float)
        self.f = float(f)
        self._update()

    def step(self, qdot: np.ndarray, f_next: float, dt: float) -> None:
        self.q = pin.integrate(self.model, self.q, qdot * dt)
        self.f = lens_stop(f_next, self.f_range)
        self._update()
