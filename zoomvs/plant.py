"""Plants: what the controller moves (:class:`Plant`). A plant exposes the camera pose X_WC, the camera
Jacobian J_cam (v_c = J_cam q̇, 6×nv, camera frame) and integrates a command (q̇, f_next) over one
period; its lens stops at the ends of its range."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Protocol, TypeGuard

import numpy as np

from .errors import ConfigError
from .geometry import integrate_body_twist

if TYPE_CHECKING:
    import pinocchio as pin

#: commanded camera-twist components (v_x, v_y, v_z, ω_x, ω_y, ω_z) of each free-camera mode
FREE_CAMERA_DOFS = {4: (0, 1, 2, 5), 6: (0, 1, 2, 3, 4, 5)}


class Plant(Protocol):
    """What :func:`~zoomvs.simulation.simulate` moves (an arm also has its joint positions q)."""

    X_WC: np.ndarray  #: camera pose in the world (4×4)
    f: float  #: focal length (m)

    @property
    def nv(self) -> int: ...

    def camera_jacobian(self) -> np.ndarray: ...

    def step(self, qdot: np.ndarray, f_next: float, dt: float) -> None:
        """Apply q̇ for dt and drive the lens to f_next, clipped to its range."""


class JointPlant(Plant, Protocol):
    """A plant moved through joints (an arm: :class:`~zoomvs.arm.ArmPlant`): its joint positions q, on
    the Pinocchio model that integrates and differentiates them."""

    q: np.ndarray
    model: pin.Model


def has_joints(plant: Plant) -> TypeGuard[JointPlant]:
    """Whether ``plant`` is moved through joints (it has joint positions q)."""
    return getattr(plant, "q", None) is not None


def lens_stop(f: float, f_range: tuple[float, float]) -> float:
    """f clipped to the lens range [f_min, f_max]."""
    return min(max(f, f_range[0]), f_range[1])


class FreeCameraPlant:
    """A free-flying camera. ``dofs = 4`` commands (v_x, v_y, v_z, ω_z) as in the paper's experiments,
    ``dofs = 6`` the full twist. The pose is integrated with the exact SE(3) exponential."""

    def __init__(self, X_WC: np.ndarray, f: float, dofs: int = 4,
                 f_range: tuple[float, float] = (0.0, math.inf)) -> None:
        if dofs not in FREE_CAMERA_DOFS:
            raise ConfigError(f"free camera: dofs must be 4 or 6 (got {dofs})")
        self.X_WC = np.array(X_WC, dtype=float)
        self.f = float(f)
        self.dofs, self.f_range = dofs, f_range
        self.J_cam = np.eye(6)[:, list(FREE_CAMERA_DOFS[dofs])]

    @property
    def nv(self) -> int:
        return self.J_cam.shape[1]

    def camera_jacobian(self) -> np.ndarray:
        return self.J_cam

    def set_state(self, X_WC: np.ndarray, f: float) -> None:
        self.X_WC = np.array(X_WC, dtype=float)
        self.f = float(f)

    def step(self, qdot: np.ndarray, f_next: float, dt: float) -> None:
        self.X_WC = integrate_body_twist(self.X_WC, self.J_cam.dot(qdot), dt)
        self.f = lens_stop(f_next, self.f_range)
