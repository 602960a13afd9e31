"""Rigid-body helpers on homogeneous 4×4 poses ``X_WC`` (pose of frame C in world W), via Pinocchio."""

from __future__ import annotations

from typing import TypedDict

import numpy as np
import pinocchio as pin


def rot_z(angle: float) -> np.ndarray:
    """Rz(a) = [[cos a, −sin a, 0], [sin a, cos a, 0], [0, 0, 1]]."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def pose(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Homogeneous 4×4 pose [R | t]."""
    X = np.eye(4)
    X[:3, :3] = rotation
    X[:3, 3] = translation
    return X


def rotation_from_rotvec(rotvec: np.ndarray) -> np.ndarray:
    """Rotation matrix exp([r]×) of an axis-angle vector r (rad)."""
    return pin.exp3(np.asarray(rotvec, dtype=float))


def integrate_body_twist(X_WC: np.ndarray, twist_C: np.ndarray, dt: float) -> np.ndarray:
    """Exact SE(3) step X_WC · exp(dt ξ) of a constant body twist ξ = (v, ω) expressed in C."""
    return X_WC.dot(pin.exp6(np.asarray(twist_C, dtype=float) * dt).homogeneous)


def points_in_frame(X_WC: np.ndarray, points_W: np.ndarray) -> np.ndarray:
    """P_C = Rᵀ (P_W − t) for each row of ``points_W`` (n×3)."""
    return (points_W - X_WC[:3, 3]).dot(X_WC[:3, :3])


class PoseError(TypedDict):
    """The error of a camera pose C relative to the goal C*, in the goal frame (:func:`pose_error`)."""

    translation: np.ndarray  #: (3,) m
    yaw: float  #: rad, rotation about the goal optical axis, wrapped to (−π, π]
    tilt: float  #: rad, angle between the two optical axes
    angle: float  #: rad, total rotation


def pose_error(X_WC: np.ndarray, X_WCgoal: np.ndarray) -> PoseError:
    """Error of the camera pose C relative to the goal C*, expressed in the goal frame: ``translation``,
    ``yaw``, ``tilt`` and ``angle`` (see :class:`PoseError`)."""
    X = np.linalg.solve(X_WCgoal, X_WC)
    R = X[:3, :3]
    yaw = float(np.arctan2(R[1, 0] - R[0, 1], R[0, 0] + R[1, 1]))
    tilt = float(np.arccos(np.clip(R[2, 2], -1.0, 1.0)))
    angle = float(np.linalg.norm(pin.log3(R)))
    return {"translation": X[:3, 3].copy(), "yaw": yaw, "tilt": tilt, "angle": angle}
