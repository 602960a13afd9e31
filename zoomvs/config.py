"""Experiment files (TOML): loading, ``extends`` inheritance, validation and the build of a Scenario.

Every key is declared in :data:`SCHEMA`; an unknown section or key, a wrong type or a bad value is a
:class:`~zoomvs.errors.ConfigError` that names the key and the file. Experiments shipped with zoomvs
live in the top-level ``experiments/`` folder (installed as package data ``zoomvs.experiments``) and are
found by name; any other file is found by path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from . import catalog
from .arm import ArmPlant
from .camera import ZoomCamera
from .control import (
    AdaptiveGain,
    DampingTask,
    FeatureTask,
    FixedGain,
    JointLimits,
    LensLimits,
    PseudoInverseController,
    QPController,
    VisibilityBarrier,
    ZoomTask,
    check_solvers,
)
from .control.gain import gain_setting
from .depth import ESTIMATOR_NAMES, make_estimator
from .errors import ConfigError, DepthInitializationError, GeometryError
from .geometry import points_in_frame, pose, rotation_from_rotvec
from .plant import FreeCameraPlant
from .robot import Robot, load_robot, solve_ik
from .scenario import Scenario, Tolerances
from .schema import REQUIRED, boolean, choice, integer, number, string, string_list, validate, vector
from .sensing import BETWEEN_FRAMES, Sensing, latency_in_frames
from .spaces import SPACE_NAMES, ThreePointSpace, affine_weight, make_space
from .zoom import ZOOM_NAMES, Margins, ZoomRule, make_zoom

CONTROLLER_NAMES = ("pseudo-inverse", "qp")
MAX_SUBSTEPS = 10_000  #: torque-plant sub-steps per control step at most
MAX_GAIN = 1e12  #: the adaptive depth law's γ1, γ2 at most: beyond, I + γ2 dt WᵀW loses its precision (1e308 overflows)
MAX_NOISE_PX = 1e6  #: [depth] noise_px at most: no camera's pixels are that noisy, and the filter squares it


# ---------------------------------------------------------------- experiment-specific value checks
def _points(value: Any, where: str) -> np.ndarray:
    if not (isinstance(value, list) and len(value) >= 3 and all(isinstance(row, list) for row in value)):
        raise ConfigError(f"{where} must be a list of at least 3 points [x, y, z] (m)")
    return np.array([vector(3)(row, f"{where}[{i}]") for i, row in enumerate(value)])


def _initial_depths(value: Any, where: str) -> str | np.ndarray:
    if value == "start":
        return value
    if isinstance(value, list):
        return vector(None, positive=True)(value, where)
    raise ConfigError(f"{where} must be \"start\" (the true depths at the start pose) or a list of depths (m)")


def _references(value: Any, where: str) -> tuple[int, int, int]:
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(i, int) and i >= 1 for i in value)):
        raise ConfigError(f"{where} must be three 1-based point numbers (got {value!r})")
    return tuple(i - 1 for i in value)


# ---------------------------------------------------------------- the schema: section -> key -> (check, default)
SCHEMA: dict[str, dict[str, tuple[Callable[[Any, str], Any], Any]]] = {
    "": {"description": (string, ""), "extends": (string, None), "group": (string, ""),
         "compare": (string_list, [])},
    "scene": {"points": (_points, REQUIRED), "scale": (number(positive=True), 1.0)},
    "camera": {
        "ku": (number(positive=True), 20000.0), "kv": (number(positive=True), 20000.0),
        "u0": (number(), 256.0), "v0": (number(), 256.0), "theta_deg": (number(positive=True), 90.0),
        "image_size": (vector(2, positive=True), np.array([512.0, 512.0])),
        "f_range_mm": (vector(2, positive=True), np.array([5.0, 50.0])),
        "f_rate_max_mm_s": (number(positive=True), 10.0),
    },
    "goal": {"rotvec": (vector(3), np.zeros(3)), "translation": (vector(3), None),
             "goal_position_in_camera": (vector(3), None), "q": (vector(None), None),
             "f_mm": (number(positive=True), REQUIRED)},
    "start": {"rotvec": (vector(3), np.zeros(3)), "translation": (vector(3), None),
              "goal_position_in_camera": (vector(3), None), "q": (vector(None), None),
              "f_mm": (number(positive=True), REQUIRED)},
    "features": {"space": (choice(SPACE_NAMES), "three-point-angle"), "references": (_references, (0, 1, 2)),
                 "max_condition": (number(positive=True), 100.0), "angle_weight": (number(positive=True), None),
                 # the moment space's orientation angle (resolves the half turn about the optical axis); the
                 # angle's weight is angle_weight, by default 1 with three-point-angle and 0.1 with moment_angle
                 "moment_angle": (boolean, False),
                 # the moment space's affine frame read through K̂(f̂) (centroid and spread in normalized
                 # coordinates, spaces/moment.py): the affine motions the invariants cannot see
                 "affine": (boolean, False), "affine_gate": (number(positive=True), 0.05),
                 "affine_scale": (number(positive=True), 0.1)},
    "depth": {"estimator": (choice(ESTIMATOR_NAMES), "adaptive"), "initial": (_initial_depths, "start"),
              "initial_scale": (number(positive=True), 1.0), "initial_error": (number(non_negative=True), 0.0),
              "seed": (integer(non_negative=True), 0),
              # dimensionless: γ1 = gamma1 / z̄₀², γ2 = gamma2 / z̄₀² with z̄₀ the mean initial depth estimate
              "gamma1": (number(non_negative=True, maximum=MAX_GAIN), 5.0),
              "gamma2": (number(non_negative=True, maximum=MAX_GAIN), 5e4),
              "depth_range": (vector(2, positive=True), None),  # m; by default [z̄₀/20, 5 z̄₀]
              # the pixel noise σ the adaptive estimator assumes (px per coordinate; by default [sensing]
              # pixel_noise_px): with σ > 0 it is a Kalman filter on ε (depth.DepthFilter), with 0 the γ1/γ2 law
              "noise_px": (number(non_negative=True, maximum=MAX_NOISE_PX), None)},
    "zoom": {"policy": (choice(ZOOM_NAMES), "rule"), "delta_min": (number(), 40.0),
             "delta_max": (number(), 100.0), "rho_out": (number(non_negative=True), 0.5),
             "rho_in": (number(non_negative=True), 0.1), "rho_unseen": (number(non_negative=True), 5.0),
             # the return to the desired image's f while the features need it (moment-angle-affine, near the goal)
             "rho_home": (number(non_negative=True), 1.0)},
    "controller": {"law": (choice(CONTROLLER_NAMES), "pseudo-inverse"),
                   # gain: a fixed λ (the paper's 0.3), or "adaptive": λ(‖s̃‖, t) of gain_zero/infinity/slope/rise
                   "gain": (gain_setting, "adaptive"), "gain_zero": (number(positive=True), 4.0),
                   "gain_infinity": (number(positive=True), 0.5), "gain_slope": (number(positive=True), 20.0),
                   "gain_rise": (number(non_negative=True), 0.1),
                   "priority": (choice(("strict", "weighted")), "strict"), "zoom_band": (number(non_negative=True), 20.0),
                   "feature_weight": (number(positive=True), 1.0),
                   "zoom_reference": (choice(("rule", "resolution")), "rule"),
                   "zoom_weight": (number(non_negative=True), 1e-4), "damping": (number(positive=True), 1e-6),
                   "damping_zoom": (number(positive=True), 1e-6), "damping_null": (number(non_negative=True), 1e-2),
                   "visibility": (boolean, True),
                   "visibility_alpha": (number(positive=True), 5.0),
                   "visibility_buffer": (number(non_negative=True), 1.0), "slack_penalty": (number(positive=True), 1e2),
                   "joint_limits": (boolean, True), "joint_limit_gain": (number(positive=True), 0.5),
                   "solver": (string, "daqp"), "fallback_solver": (string, "piqp")},
    "plant": {"type": (choice(("free-camera", "arm")), "free-camera"), "dofs": (integer((4, 6)), 4),
              "robot": (string, None), "actuation": (choice(("velocity", "torque")), "velocity"),
              # the torque plant's (zoomvs.torque): sub-step (s), tracking law, K (1/s), zoom lag τ_z (s)
              "substep_s": (number(positive=True), 2.5e-4),
              "tracking": (choice(("computed-torque", "pd-gravity")), "computed-torque"),
              "velocity_gain": (number(positive=True), 100.0), "zoom_lag_s": (number(non_negative=True), 0.0)},
    "sensing": {"pixel_noise_px": (number(non_negative=True), 0.0), "quantization_px": (number(non_negative=True), 0.0),
                "camera_rate_hz": (number(positive=True), None), "latency_s": (number(non_negative=True), 0.0),
                "between_frames": (choice(BETWEEN_FRAMES), "hold"), "f_noise_mm": (number(non_negative=True), 0.0),
                "seed": (integer(non_negative=True), 0)},
    # the controller's camera model K̂ differs from the true camera by these (the true camera is [camera])
    "calibration": {"ku_scale": (number(positive=True), 1.0), "kv_scale": (number(positive=True), 1.0),
                    "u0_offset_px": (number(), 0.0), "v0_offset_px": (number(), 0.0), "skew_deg": (number(), 0.0),
                    "f_scale": (number(positive=True), 1.0)},
    "run": {"dt": (number(positive=True), 0.01), "t_max": (number(positive=True), 60.0),
            "report_time": (number(non_negative=True), 22.0), "tol_features": (number(positive=True), 1e-6),
            "tol_translation": (number(positive=True), 1e-4), "tol_rotation": (number(positive=True), 1e-4),
            "stall_window": (number(positive=True), 5.0), "steady_window": (number(positive=True), 5.0),
            # the stop test: the estimated remaining motion Ĵ⁺s̃ below this fraction of the pose tolerance
            "stop_fraction": (number(positive=True, maximum=1.0), 0.1)},
    "paper": {"label": (string, ""), "error_mm": (vector(3), None), "final_f_mm": (number(), None),
              "matlab_time_s": (number(), None)},
}


# ---------------------------------------------------------------- finding and reading files
def experiments_dir() -> Path:
    """The folder of the shipped experiment files."""
    return catalog.folder(catalog.EXPERIMENTS)


def available_experiments() -> list[str]:
    return catalog.names(catalog.EXPERIMENTS)


def experiment_path(name_or_path: str) -> Path:
    """A shipped experiment by name, or any TOML file by path."""
    return catalog.locate(name_or_path, catalog.EXPERIMENTS, "experiment")


def definition_files(name_or_path: str) -> list[Path]:
    """The files that define an experiment, in order: its own file, each file of its ``extends`` chain
    (child first) and, for an arm, its robot description file; a ConfigError names a file of the chain
    that cannot be found, read or parsed (a sweep's fingerprint hashes these files)."""
    from .robot import robot_path

    path = experiment_path(name_or_path)
    files = [p for p, _ in catalog.experiment_chain(path)]
    plant = catalog.read_experiment(path).get("plant")
    if isinstance(plant, dict) and plant.get("type") == "arm" and isinstance(plant.get("robot"), str):
        files.append(robot_path(plant["robot"]))
    return files


# ---------------------------------------------------------------- building the scenario
@dataclass
class Experiment:
    name: str
    path: Path
    scenario: Scenario
    group: str
    paper: dict[str, Any] | None  #: the paper's reported figures, if this is one of its simulations
    compare: list[str]  #: other controllers to run side by side
    robot: Robot | None = None


def _pose(section: dict[str, Any], where: str) -> np.ndarray:
    R = rotation_from_rotvec(section["rotvec"])
    t, d = section["translation"], section["goal_position_in_camera"]
    if (t is None) == (d is None):
        raise ConfigError(f"{where}: give exactly one of 'translation' (of X_WC, m) or 'goal_position_in_camera' (m)")
    return pose(R, t if t is not None else -R @ d)


def _camera(cfg: dict, raw: dict, robot: Robot | None, path: Path) -> tuple[ZoomCamera, float]:
    """The zoom camera and its zoom-rate limit (m/s): the experiment's [camera], or for an arm the
    robot's camera with the keys the experiment's [camera] gives overriding it."""
    cam = cfg["camera"]
    given = raw.get("camera", {})
    values: dict[str, Any]  # ZoomCamera's keyword arguments
    if robot is not None:
        base = robot.camera
        values = {"ku": base.ku, "kv": base.kv, "u0": base.u0, "v0": base.v0, "theta": base.theta,
                  "width": base.width, "height": base.height, "f_range": base.f_range}
        rate = cam["f_rate_max_mm_s"] * 1e-3 if "f_rate_max_mm_s" in given else robot.f_rate_max
    else:
        values, rate = {}, cam["f_rate_max_mm_s"] * 1e-3
    overrides = {"ku": cam["ku"], "kv": cam["kv"], "u0": cam["u0"], "v0": cam["v0"],
                 "theta": np.deg2rad(cam["theta_deg"]), "width": cam["image_size"][0],
                 "height": cam["image_size"][1], "f_range": tuple(cam["f_range_mm"] * 1e-3)}
    keys = {"ku": "ku", "kv": "kv", "u0": "u0", "v0": "v0", "theta": "theta_deg", "width": "image_size",
            "height": "image_size", "f_range": "f_range_mm"}
    for name, value in overrides.items():
        if robot is None or keys[name] in given:
            values[name] = value
    try:
        return ZoomCamera(**values), rate
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _plant(cfg: dict, camera: ZoomCamera, f_rate_max: float, robot: Robot | None, f_start: float, path: Path):
    """(points_W, X_start, X_goal, make_plant). Free camera: [scene] points are world coordinates. Arm:
    they are given in the desired camera frame C*, which is the camera frame at [goal] q; actuation =
    "velocity" is :class:`ArmPlant`, "torque" a :class:`~zoomvs.torque.TorqueArmPlant` whose zoom motor
    has the camera's rate limit ``f_rate_max`` (m/s)."""
    points = cfg["scene"]["points"] * cfg["scene"]["scale"]
    plant = cfg["plant"]
    torque = plant["actuation"] == "torque"
    if torque:
        if robot is None:
            raise ConfigError(f"{path}: plant.actuation = \"torque\" needs an arm (plant.type = \"arm\")")
        tau_max = robot.torque_limits(f"{path}: plant.actuation = \"torque\"")
        substeps = cfg["run"]["dt"] / plant["substep_s"]
        if not 1 <= substeps <= MAX_SUBSTEPS:
            raise ConfigError(f"{path}: plant.substep_s = {plant['substep_s']:g} s must lie in [run.dt / {MAX_SUBSTEPS:,}, "
                              f"run.dt] = [{cfg['run']['dt'] / MAX_SUBSTEPS:g}, {cfg['run']['dt']:g}] s")
    if robot is None:
        for section in ("goal", "start"):
            if cfg[section]["q"] is not None:
                raise ConfigError(f"{path}: {section}.q is for arm plants; a free camera takes a pose")
        X_start, X_goal = _pose(cfg["start"], f"{path}: [start]"), _pose(cfg["goal"], f"{path}: [goal]")
        dofs = plant["dofs"]
        return points, X_start, X_goal, lambda: FreeCameraPlant(X_start, f_start, dofs, camera.f_range)
    if cfg["goal"]["q"] is None:
        raise ConfigError(f"{path}: goal.q (the joint configuration where the desired image is taken) is required for an arm")
    q_goal = robot.check_configuration(cfg["goal"]["q"], f"{path}: goal.q")
    X_goal = robot.camera_pose(q_goal)
    points_W = points @ X_goal[:3, :3].T + X_goal[:3, 3]
    if cfg["start"]["q"] is not None:
        q_start = robot.check_configuration(cfg["start"]["q"], f"{path}: start.q")
    else:
        X_target = X_goal @ _pose(cfg["start"], f"{path}: [start]")
        q_start, residual = solve_ik(robot, X_target, q_goal)
        if residual > 1e-6:
            raise ConfigError(f"{path}: [start]: the start camera pose is not reachable by {robot.name} within its "
                              f"joint limits (inverse-kinematics residual {residual:.3g}); give start.q instead")
    X_start = robot.camera_pose(q_start)
    if not torque:
        return points_W, X_start, X_goal, lambda: ArmPlant(robot, q_start, f_start, camera.f_range)
    from .torque import TorqueArmPlant, ZoomMotor

    def make_plant() -> TorqueArmPlant:
        zoom = ZoomMotor(f_start, camera.f_range, f_rate_max, plant["zoom_lag_s"])
        return TorqueArmPlant(robot, q_start, zoom, tau_max, plant["tracking"], plant["velocity_gain"], plant["substep_s"])
    return points_W, X_start, X_goal, make_plant


def _controller(cfg: dict, law: str, camera: ZoomCamera, f_rate_max: float, zoom, robot: Robot | None, path: Path):
    ctl = cfg["controller"]
    gain = _gain(ctl, path)
    if law == "pseudo-inverse":
        return PseudoInverseController(gain, zoom, camera.f_range, f_rate_max)
    solvers = tuple(s for s in (ctl["solver"], ctl["fallback_solver"]) if s)
    for key in ("solver", "fallback_solver"):
        check_solvers((ctl[key],) if ctl[key] else (), f"{path}: controller.{key}")
    tasks = [FeatureTask(gain, ctl["feature_weight"]), DampingTask(ctl["damping"], ctl["damping_zoom"], ctl["damping_null"])]
    if isinstance(zoom, ZoomRule):
        # strict priorities: the zoom reference has stage 2 to itself but for the damping (weights ≪ 1);
        # zoom_weight is the weighted form's trade-off against the feature task (0 switches it off in both)
        weight = ctl["zoom_weight"] if ctl["priority"] == "weighted" else float(ctl["zoom_weight"] > 0)
        tasks.append(ZoomTask(zoom, ctl["zoom_reference"], weight, ctl["zoom_band"]))
    rate = f_rate_max if isinstance(zoom, ZoomRule) else 0.0  # a fixed zoom policy pins ζ = 0
    visibility = None
    if ctl["visibility"]:
        visibility = VisibilityBarrier(zoom.margins.delta_min, camera.width, camera.height,
                                       ctl["visibility_alpha"], ctl["slack_penalty"], buffer=ctl["visibility_buffer"])
    limits = None
    if ctl["joint_limits"] and robot is not None:
        limits = JointLimits(robot.q_min, robot.q_max, robot.v_max, ctl["joint_limit_gain"])
    return QPController(tasks=tasks, lens=LensLimits(*camera.f_range, rate), visibility=visibility,
                        joint_limits=limits, solvers=solvers, priority=ctl["priority"])


def _gain(ctl: dict, path: Path) -> FixedGain | AdaptiveGain:
    """[controller] gain = λ is a fixed gain (the paper's); "adaptive" (the default) is λ(‖s̃‖, t) (control.gain)."""
    if ctl["gain"] != "adaptive":
        return FixedGain(ctl["gain"])
    if ctl["gain_zero"] < ctl["gain_infinity"]:
        raise ConfigError(f"{path}: controller.gain_zero ({ctl['gain_zero']:g}) must be at least "
                          f"controller.gain_infinity ({ctl['gain_infinity']:g})")
    return AdaptiveGain(ctl["gain_zero"], ctl["gain_infinity"], ctl["gain_slope"], ctl["gain_rise"])


def load_experiment(name_or_path: str, controller: str | None = None,
                    overrides: dict[str, dict[str, Any]] | None = None) -> Experiment:
    """Read, validate and build an experiment; every bad input raises a :class:`ZoomvsError`.
    ``controller`` replaces the file's controller law (to run a comparison); ``overrides`` (section ->
    key -> value, as in the file; None removes a key) replace keys before validation (sweeps use it)."""
    path = experiment_path(name_or_path)
    raw = catalog.read_experiment(path)
    for section, values in (overrides or {}).items():  # a None value removes the key
        raw[section] = {k: v for k, v in {**raw.get(section, {}), **values}.items() if v is not None}
    cfg = validate(raw, path, SCHEMA)
    run, plant_cfg = cfg["run"], cfg["plant"]
    robot = None
    if plant_cfg["type"] == "arm":
        if not plant_cfg["robot"]:
            raise ConfigError(f"{path}: plant.robot is required for an arm plant")
        robot = load_robot(plant_cfg["robot"])
    camera, f_rate_max = _camera(cfg, raw, robot, path)
    f_start = camera.check_focal_length(cfg["start"]["f_mm"] * 1e-3, f"{path}: start.f_mm")
    f_goal = camera.check_focal_length(cfg["goal"]["f_mm"] * 1e-3, f"{path}: goal.f_mm")
    points, X_start, X_goal, make_plant = _plant(cfg, camera, f_rate_max, robot, f_start, path)

    camera_model = _camera_model(cfg["calibration"], camera, path)  #: K̂(f), None if it is the camera's
    feat = cfg["features"]
    options = {"max_condition": feat["max_condition"], "angle_weight": feat["angle_weight"] or 1.0} \
        if feat["space"].startswith("three-point") else {}
    if feat["moment_angle"] and feat["space"] != "moment":
        raise ConfigError(f"{path}: features.moment_angle = true applies to the moment space only "
                          f"(features.space = {feat['space']!r})")
    try:
        space = make_space(feat["space"], feat["references"], **options)
    except GeometryError as exc:
        raise ConfigError(f"{path}: features.references: {exc}") from None
    for label, X, f in (("start", X_start, f_start), ("desired", X_goal, f_goal)):
        try:
            p = camera.project(points_in_frame(X, points), f)
        except GeometryError as exc:
            raise GeometryError(f"{path}: {label} pose: {exc}") from None
        try:
            space.validate(p, label)
        except GeometryError as exc:
            raise GeometryError(f"{path}: {exc}") from None
    if feat["affine"] and not feat["moment_angle"]:
        raise ConfigError(f"{path}: features.affine = true needs the moment space with its angle "
                          f"(features.space = \"moment\", moment_angle = true), whose angle gates it")
    if feat["moment_angle"]:  # the angle is measured against the desired image (p is the desired image's here)
        options = {} if feat["angle_weight"] is None else {"angle_weight": feat["angle_weight"]}
        if feat["affine"]:
            options["affine_weight"] = feat["affine_scale"] * affine_weight(
                p, (camera_model or camera).intrinsics(cfg["calibration"]["f_scale"] * f_goal))
            options["affine_gate"] = feat["affine_gate"]
        space = make_space("moment", with_angle=True, reference=p, **options)

    depth = cfg["depth"]
    eps0 = _initial_inverse_depths(depth, points, X_start, path)
    if isinstance(space, ThreePointSpace) and depth["estimator"] != "true" and np.ptp(eps0) <= 1e-9 * eps0.max():
        raise DepthInitializationError(
            f"{path}: depth.initial: all initial depth estimates are equal ({1 / eps0[0]:.4g} m); with the "
            f"three-point space this makes the translational columns of Ĵ vanish and the servo never moves. "
            f"Give per-point estimates (e.g. initial = \"start\" or a list)")
    est_options = ({"gamma1": depth["gamma1"], "gamma2": depth["gamma2"],
                    "depth_range": None if depth["depth_range"] is None else tuple(depth["depth_range"]),
                    "noise_px": cfg["sensing"]["pixel_noise_px"] if depth["noise_px"] is None else depth["noise_px"]}
                   if depth["estimator"] == "adaptive" else {})
    try:  # validate the options now, not mid-run
        make_estimator(depth["estimator"], eps0, **est_options)
    except ConfigError as exc:
        raise ConfigError(f"{path}: [depth]: {exc}") from None

    zoom_cfg = cfg["zoom"]
    zoom_options = {k: zoom_cfg[k] for k in ("rho_out", "rho_in", "rho_unseen", "rho_home")} if zoom_cfg["policy"] == "rule" else {}
    try:
        zoom = make_zoom(zoom_cfg["policy"], Margins(zoom_cfg["delta_min"], zoom_cfg["delta_max"]), **zoom_options)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    law = controller or cfg["controller"]["law"]
    if law not in CONTROLLER_NAMES:
        raise ConfigError(f"unknown controller {law!r}; allowed: {', '.join(CONTROLLER_NAMES)}")
    for other in cfg[""]["compare"]:
        if other not in CONTROLLER_NAMES:
            raise ConfigError(f"{path}: compare: unknown controller {other!r}; allowed: {', '.join(CONTROLLER_NAMES)}")

    scenario = Scenario(
        name=path.stem, points_W=points, camera=camera, space=space,
        controller=_controller(cfg, law, camera, f_rate_max, zoom, robot, path),
        make_estimator=lambda: make_estimator(depth["estimator"], eps0, **est_options), make_plant=make_plant,
        zoom=zoom, X_start=X_start, f_start=f_start, X_goal=X_goal, f_goal=f_goal,
        dt=run["dt"], t_max=run["t_max"], report_time=run["report_time"],
        tolerances=Tolerances(features=run["tol_features"], translation=run["tol_translation"],
                              rotation=run["tol_rotation"], stall_window=run["stall_window"],
                              steady_window=run["steady_window"], stop_fraction=run["stop_fraction"]),
        description=cfg[""]["description"], settings=cfg, robot=robot, estimator=depth["estimator"],
        sensing=_sensing(cfg, run["dt"], path), camera_model=camera_model,
        f_rate_max=f_rate_max)
    try:
        _ = scenario.steps  # raises ConfigError when t_max / dt asks for too many control steps
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    paper = cfg["paper"] if cfg["paper"]["label"] else None
    return Experiment(path.stem, path, scenario, cfg[""]["group"], paper, cfg[""]["compare"], robot)


def _sensing(cfg: dict[str, Any], dt: float, path: Path) -> Sensing:
    sen, cal = cfg["sensing"], cfg["calibration"]
    rate = sen["camera_rate_hz"]
    sensing = Sensing(pixel_noise=sen["pixel_noise_px"], quantization=sen["quantization_px"], camera_rate=rate,
                      latency_frames=latency_in_frames(sen["latency_s"], rate or 1.0 / dt, str(path)),
                      between_frames=sen["between_frames"], f_scale=cal["f_scale"], f_noise=sen["f_noise_mm"] * 1e-3,
                      seed=sen["seed"])
    sensing.check_rate(dt, str(path))
    return sensing


def _camera_model(cal: dict[str, Any], camera: ZoomCamera, path: Path) -> ZoomCamera | None:
    """The controller's K̂: the camera with the [calibration] errors, or None if there are none."""
    if (cal["ku_scale"], cal["kv_scale"], cal["u0_offset_px"], cal["v0_offset_px"], cal["skew_deg"]) == (1.0, 1.0, 0.0, 0.0, 0.0):
        return None
    try:
        return replace(camera, ku=camera.ku * cal["ku_scale"], kv=camera.kv * cal["kv_scale"],
                       u0=camera.u0 + cal["u0_offset_px"], v0=camera.v0 + cal["v0_offset_px"],
                       theta=camera.theta + np.deg2rad(cal["skew_deg"]))
    except ConfigError as exc:
        raise ConfigError(f"{path}: [calibration]: {exc}") from None


def _initial_inverse_depths(depth: dict[str, Any], points: np.ndarray, X_start: np.ndarray, path: Path) -> np.ndarray:
    """ε̂(0) = 1/Ẑ(0): the true start depths ("start") or the given list, times ``initial_scale`` (a common
    scale error) and times (1 + e·u_i), u_i ~ U(−1, 1) seeded, e = ``initial_error`` (per-point error)."""
    if isinstance(depth["initial"], str):
        Z = points_in_frame(X_start, points)[:, 2]
    else:
        Z = depth["initial"]
        if len(Z) != len(points):
            raise ConfigError(f"{path}: depth.initial has {len(Z)} depths but the scene has {len(points)} points")
    rng = np.random.default_rng(depth["seed"])
    Z = Z * depth["initial_scale"] * (1.0 + depth["initial_error"] * rng.uniform(-1.0, 1.0, len(Z)))
    if np.any(Z <= 0):
        raise ConfigError(f"{path}: depth.initial_error makes a depth estimate non-positive")
    return 1.0 / Z
