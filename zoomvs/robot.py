"""Robot + eye-in-hand camera descriptions (``robots/*.toml``) and their Pinocchio models.

A description names the URDF source (an example-robot-data model or a URDF path), the joints to lock,
the home configuration, optional torque limits (overriding the URDF's effort limits) and the camera: its
parent frame, the hand-eye transform X_PC (camera C in the parent frame P; camera axes x right, y down,
z optical axis), intrinsics, lens range and zoom-rate limit. Loading adds an operational frame
``zoomvs_camera`` to the (reduced) model. Adding a robot is adding one file.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from . import catalog
from .camera import ZoomCamera
from .errors import ConfigError
from .schema import REQUIRED, Check, choice, number, string, string_list, validate, vector

CAMERA_FRAME = "zoomvs_camera"

SCHEMA: dict[str, dict[str, tuple[Check, Any]]] = {
    "": {"description": (string, "")},
    "model": {"source": (choice(("example-robot-data", "urdf")), REQUIRED), "name": (string, None),
              "urdf": (string, None), "package_dirs": (string_list, []), "locked_joints": (string_list, []),
              "home": (vector(None), REQUIRED), "torque_limits": (vector(None, positive=True), None)},
    "camera": {"parent_frame": (string, REQUIRED), "hand_eye_translation": (vector(3), np.zeros(3)),
               "hand_eye_rotvec": (vector(3), np.zeros(3)), "ku": (number(positive=True), 20000.0),
               "kv": (number(positive=True), 20000.0), "u0": (number(), 256.0), "v0": (number(), 256.0),
               "theta_deg": (number(positive=True), 90.0), "image_size": (vector(2, positive=True), np.array([512.0, 512.0])),
               "f_range_mm": (vector(2, positive=True), np.array([5.0, 50.0])),
               "f_rate_max_mm_s": (number(positive=True), 10.0)},
}


@dataclass
class Robot:
    """A reduced Pinocchio model with a camera frame, its limits and its zoom camera."""

    name: str
    description: str
    path: Path
    spec: dict  #: the validated [model] section of the description
    model: pin.Model
    camera_frame: int  #: frame id of ``zoomvs_camera``
    camera: ZoomCamera
    f_rate_max: float  #: m/s
    home: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    tau_max: np.ndarray  #: N·m: [model] torque_limits, else the URDF's effort limits (0 where it gives none)

    def camera_pose(self, q: np.ndarray) -> np.ndarray:
        """X_WC at configuration q."""
        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, q)
        return data.oMf[self.camera_frame].homogeneous.copy()

    def visual_models(self) -> tuple[pin.Model, pin.GeometryModel]:
        """A reduced model (without the camera frame) and its matching visual geometry, for drawing."""
        full, q_ref, visual = _full_model(self.spec, self.path, visual=True)
        locked = [full.getJointId(name) for name in self.spec["locked_joints"]]
        return pin.buildReducedModel(full, visual, locked, q_ref) if locked else (full, visual)

    def check_configuration(self, q: np.ndarray, what: str) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (self.model.nq,):
            raise ConfigError(f"{what}: {self.name} has {self.model.nq} joints, got {len(q)} values")
        bad = np.flatnonzero((q < self.q_min) | (q > self.q_max))
        if len(bad):
            names = [self.model.names[int(i) + 1] for i in bad]
            detail = ", ".join(f"{n} = {q[i]:.4g} not in [{self.q_min[i]:.4g}, {self.q_max[i]:.4g}]"
                               for n, i in zip(names, bad, strict=True))
            raise ConfigError(f"{what} is outside the joint limits: {detail}")
        return q

    def torque_limits(self, what: str) -> np.ndarray:
        """τ_max (N·m, one per joint); a ConfigError naming the joints without one (only a torque plant
        needs them)."""
        missing = [self.model.names[int(i) + 1] for i in np.flatnonzero(self.tau_max <= 0)]
        if missing:
            joints = ", ".join(list(self.model.names)[1:])
            raise ConfigError(f"{what}: the URDF of robot {self.name!r} gives no torque limit for {', '.join(missing)}; "
                              f"set [model] torque_limits = [...] (N·m, one per joint: {joints}) in {self.path}")
        return self.tau_max


def available_robots() -> list[str]:
    return catalog.names("zoomvs.robots")


def robot_path(name_or_path: str) -> Path:
    """A shipped robot by name, or any robot TOML file by path."""
    return catalog.locate(name_or_path, "zoomvs.robots", "robot")


@functools.lru_cache(maxsize=8)
def _example_robot(name: str) -> tuple[pin.Model, np.ndarray, pin.GeometryModel]:
    """example-robot-data's model, reference configuration and visual geometry, loaded once per process
    (the loader parses every mesh: about 0.65 s for the Panda); callers get copies."""
    import example_robot_data

    wrapper = example_robot_data.load(name)
    return wrapper.model, np.asarray(wrapper.q0, dtype=float), wrapper.visual_model


def _full_model(spec: dict, path: Path, visual: bool = False) -> tuple[pin.Model, np.ndarray, pin.GeometryModel | None]:
    """The URDF model before reduction, the reference configuration to lock joints at, and (if asked)
    the visual geometry model (collision meshes are never loaded)."""
    if spec["source"] == "example-robot-data":
        if not spec["name"]:
            raise ConfigError(f"{path}: model.name is required with source = \"example-robot-data\"")
        try:
            model, q0, geometry = _example_robot(spec["name"])
        except Exception as exc:  # the loader raises plain ValueError/KeyError/RuntimeError
            raise ConfigError(f"{path}: example-robot-data cannot load {spec['name']!r}: {exc}") from None
        return pin.Model(model), q0.copy(), geometry.copy() if visual else None
    if not spec["urdf"]:
        raise ConfigError(f"{path}: model.urdf is required with source = \"urdf\"")
    urdf = Path(spec["urdf"])
    urdf = urdf if urdf.is_absolute() else path.parent / urdf
    if not urdf.is_file():
        raise ConfigError(f"{path}: model.urdf: the URDF file {urdf} does not exist")
    try:
        if visual:
            package_dirs = [str(path.parent / d) for d in spec["package_dirs"]]
            model, geometry = pin.buildModelsFromUrdf(str(urdf), package_dirs, geometry_types=pin.GeometryType.VISUAL)
        else:
            model, geometry = pin.buildModelFromUrdf(str(urdf)), None
    except Exception as exc:  # Pinocchio raises ValueError or RuntimeError with the parser's text
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ConfigError(f"{path}: model.urdf: {urdf} does not parse as a URDF or its meshes do not load ({message})") from None
    return model, pin.neutral(model), geometry


def load_robot(name_or_path: str) -> Robot:
    """Read, validate and build a robot description; every bad input raises a ConfigError."""
    path = robot_path(name_or_path)
    cfg = validate(catalog.read_toml(path), path, SCHEMA)
    full, q_ref, _ = _full_model(cfg["model"], path)

    joint_names = list(full.names)[1:]
    locked = cfg["model"]["locked_joints"]
    unknown = [j for j in locked if j not in joint_names]
    if unknown:
        raise ConfigError(f"{path}: model.locked_joints: no joint {', '.join(map(repr, unknown))} in the model; "
                          f"joints: {', '.join(joint_names)}")
    model = pin.buildReducedModel(full, [full.getJointId(j) for j in locked], q_ref) if locked else full

    cam_cfg = cfg["camera"]
    parent = cam_cfg["parent_frame"]
    if not model.existFrame(parent):
        frames = ", ".join(f.name for f in model.frames)
        raise ConfigError(f"{path}: camera.parent_frame: no frame {parent!r} in the model; frames: {frames}")
    parent_id = model.getFrameId(parent)
    X_PC = pin.SE3(pin.exp3(cam_cfg["hand_eye_rotvec"]), cam_cfg["hand_eye_translation"])
    parent_frame = model.frames[parent_id]
    camera_frame = model.addFrame(pin.Frame(CAMERA_FRAME, parent_frame.parentJoint, parent_id,
                                            parent_frame.placement * X_PC, pin.FrameType.OP_FRAME))
    try:
        camera = ZoomCamera(ku=cam_cfg["ku"], kv=cam_cfg["kv"], u0=cam_cfg["u0"], v0=cam_cfg["v0"],
                            theta=np.deg2rad(cam_cfg["theta_deg"]), width=cam_cfg["image_size"][0],
                            height=cam_cfg["image_size"][1], f_range=tuple(cam_cfg["f_range_mm"] * 1e-3))
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None

    tau_max = cfg["model"]["torque_limits"]
    if tau_max is not None and len(tau_max) != model.nv:
        raise ConfigError(f"{path}: model.torque_limits has {len(tau_max)} values but the model has {model.nv} "
                          f"joints ({', '.join(list(model.names)[1:])})")
    robot = Robot(name=path.stem, description=cfg[""]["description"], path=path, spec=cfg["model"], model=model,
                  camera_frame=camera_frame, camera=camera, f_rate_max=cam_cfg["f_rate_max_mm_s"] * 1e-3,
                  home=np.zeros(model.nq), q_min=model.lowerPositionLimit.copy(),
                  q_max=model.upperPositionLimit.copy(), v_max=model.velocityLimit.copy(),
                  tau_max=model.effortLimit.copy() if tau_max is None else tau_max)
    if model.nq != model.nv:
        raise ConfigError(f"{path}: only arms of revolute/prismatic joints are supported (nq = {model.nq} ≠ nv = {model.nv})")
    if not np.all(robot.v_max > 0):
        names = [model.names[int(i) + 1] for i in np.flatnonzero(robot.v_max <= 0)]
        raise ConfigError(f"{path}: the URDF gives no velocity limit for {', '.join(names)}")
    robot.home = robot.check_configuration(cfg["model"]["home"], f"{path}: model.home")
    return robot


def solve_ik(robot: Robot, X_WC_target: np.ndarray, q_seed: np.ndarray, iterations: int = 500,
             tolerance: float = 1e-10) -> tuple[np.ndarray, float]:
    """Camera-frame inverse kinematics by damped Gauss–Newton on log(X⁻¹ X*), within the joint limits.
    Returns (q, final error norm)."""
    model, data, fid = robot.model, robot.model.createData(), robot.camera_frame
    target = pin.SE3(X_WC_target)
    q = np.array(q_seed, dtype=float)
    err = np.inf
    for _ in range(iterations):
        pin.framesForwardKinematics(model, data, q)
        e = pin.log6(data.oMf[fid].actInv(target)).vector
        err = float(np.linalg.norm(e))
        if err < tolerance:
            break
        J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL)
        dq = J.T @ np.linalg.solve(J @ J.T + 1e-8 * np.eye(6), e)
        q = np.clip(pin.integrate(model, q, dq), robot.q_min, robot.q_max)
    return q, err
