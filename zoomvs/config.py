"""Experiment files (TOML): loading, ``extends`` inheritance, validation and the build of a Scenario.

Every key is declared in :data:`SCHEMA`; an unknown section or key, a wrong type or a bad value is a
:class:`~zoomvs.errors.ConfigError` that names the key and the file. Experiments shipped with zoomvs
live in the top-level ``experiments/`` folder (installed as package data ``zoomvs.experiments``) and are
found by name; any other file is found by path.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from .camera import ZoomCamera
from .control import PseudoInverseLaw
from .depth import ESTIMATOR_NAMES, make_estimator
from .errors import ConfigError, DepthInitializationError, GeometryError
from .geometry import points_in_frame, pose, rotation_from_rotvec
from .simulation import Scenario, Tolerances
from .spaces import SPACE_NAMES, make_space
from .zoom import ZOOM_NAMES, make_zoom


# ---------------------------------------------------------------- value checks: (value, where) -> value
def _number(positive: bool = False, non_negative: bool = False) -> Callable[[Any, str], float]:
    def check(value: Any, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where} must be a number (got {value!r})")
        if positive and not value > 0:
            raise ConfigError(f"{where} must be positive (got {value!r})")
        if non_negative and value < 0:
            raise ConfigError(f"{where} must be non-negative (got {value!r})")
        return float(value)
    return check


def _integer(allowed: tuple[int, ...] | None = None) -> Callable[[Any, str], int]:
    def check(value: Any, where: str) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where} must be an integer (got {value!r})")
        if allowed is not None and value not in allowed:
            raise ConfigError(f"{where} must be one of {', '.join(map(str, allowed))} (got {value!r})")
        return value
    return check


def _choice(allowed: tuple[str, ...]) -> Callable[[Any, str], str]:
    def check(value: Any, where: str) -> str:
        if value not in allowed:
            raise ConfigError(f"{where} = {value!r} is not allowed; allowed: {', '.join(allowed)}")
        return value
    return check


def _string(value: Any, where: str) -> str:
    if not isinstance(value, str):
        raise ConfigError(f"{where} must be a string (got {value!r})")
    return value


def _vector(length: int | None, positive: bool = False) -> Callable[[Any, str], np.ndarray]:
    def check(value: Any, where: str) -> np.ndarray:
        ok = isinstance(value, list) and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in value)
        if not ok or (length is not None and len(value) != length):
            size = f"{length} numbers" if length else "a list of numbers"
            raise ConfigError(f"{where} must be {size} (got {value!r})")
        array = np.array(value, dtype=float)
        if positive and np.any(array <= 0):
            raise ConfigError(f"{where} must be positive (got {value!r})")
        return array
    return check


def _points(value: Any, where: str) -> np.ndarray:
    ok = isinstance(value, list) and len(value) >= 3 and all(
        isinstance(row, list) and len(row) == 3 and all(isinstance(x, (int, float)) for x in row) for row in value)
    if not ok:
        raise ConfigError(f"{where} must be a list of at least 3 points [x, y, z] (m)")
    return np.array(value, dtype=float)


def _initial_depths(value: Any, where: str) -> str | np.ndarray:
    if value == "start":
        return value
    if isinstance(value, list):
        return _vector(None, positive=True)(value, where)
    raise ConfigError(f"{where} must be \"start\" (the true depths at the start pose) or a list of depths (m)")


def _references(value: Any, where: str) -> tuple[int, int, int]:
    if not (isinstance(value, list) and len(value) == 3 and all(isinstance(i, int) and i >= 1 for i in value)):
        raise ConfigError(f"{where} must be three 1-based point numbers (got {value!r})")
    return tuple(i - 1 for i in value)


# ---------------------------------------------------------------- the schema: section -> key -> (check, default)
_REQUIRED = object()
SCHEMA: dict[str, dict[str, tuple[Callable[[Any, str], Any], Any]]] = {
    "": {"description": (_string, ""), "extends": (_string, None), "group": (_string, "")},
    "scene": {"points": (_points, _REQUIRED)},
    "camera": {
        "ku": (_number(positive=True), 20000.0), "kv": (_number(positive=True), 20000.0),
        "u0": (_number(), 256.0), "v0": (_number(), 256.0), "theta_deg": (_number(positive=True), 90.0),
        "image_size": (_vector(2, positive=True), np.array([512.0, 512.0])),
        "f_range_mm": (_vector(2, positive=True), np.array([5.0, 50.0])),
    },
    "goal": {"rotvec": (_vector(3), np.zeros(3)), "translation": (_vector(3), None),
             "goal_position_in_camera": (_vector(3), None), "f_mm": (_number(positive=True), _REQUIRED)},
    "start": {"rotvec": (_vector(3), np.zeros(3)), "translation": (_vector(3), None),
              "goal_position_in_camera": (_vector(3), None), "f_mm": (_number(positive=True), _REQUIRED)},
    "features": {"space": (_choice(SPACE_NAMES), "three-point-angle"), "references": (_references, (0, 1, 2)),
                 "max_condition": (_number(positive=True), 100.0), "angle_weight": (_number(positive=True), 1.0)},
    "depth": {"estimator": (_choice(ESTIMATOR_NAMES), "adaptive"), "initial": (_initial_depths, "start"),
              "initial_scale": (_number(positive=True), 1.0), "initial_error": (_number(non_negative=True), 0.0),
              "seed": (_integer(), 0),
              "gamma1": (_number(non_negative=True), 1.0), "gamma2": (_number(non_negative=True), 1e3),
              "depth_range": (_vector(2, positive=True), np.array([0.1, 10.0]))},
    "zoom": {"policy": (_choice(ZOOM_NAMES), "rule"), "delta_min": (_number(), 40.0),
             "delta_max": (_number(), 100.0), "rho_out": (_number(non_negative=True), 0.5),
             "rho_in": (_number(non_negative=True), 0.1)},
    "controller": {"law": (_choice(("pseudo-inverse",)), "pseudo-inverse"), "gain": (_number(positive=True), 0.3)},
    "plant": {"type": (_choice(("free-camera",)), "free-camera"), "dofs": (_integer((4, 6)), 4)},
    "run": {"dt": (_number(positive=True), 0.01), "t_max": (_number(positive=True), 60.0),
            "report_time": (_number(non_negative=True), 22.0), "tol_features": (_number(positive=True), 1e-6),
            "tol_translation": (_number(positive=True), 1e-4), "tol_rotation": (_number(positive=True), 1e-4),
            "stall_window": (_number(positive=True), 5.0)},
    "paper": {"label": (_string, ""), "error_mm": (_vector(3), None), "final_f_mm": (_number(), None),
              "matlab_time_s": (_number(), None)},
}


# ---------------------------------------------------------------- finding and reading files
def experiments_dir() -> Path:
    """The folder of the shipped experiment files."""
    return Path(str(resources.files("zoomvs.experiments")))


def available_experiments() -> list[str]:
    return sorted(p.stem for p in experiments_dir().glob("*.toml"))


def experiment_path(name_or_path: str) -> Path:
    """A shipped experiment by name, or any TOML file by path."""
    path = Path(name_or_path)
    if path.suffix == ".toml" or path.exists():
        if not path.is_file():
            raise ConfigError(f"experiment file {name_or_path} does not exist")
        return path
    shipped = experiments_dir() / f"{name_or_path}.toml"
    if not shipped.is_file():
        raise ConfigError(f"unknown experiment {name_or_path!r}; available: {', '.join(available_experiments())}")
    return shipped


def _read(path: Path, chain: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Raw TOML of ``path`` with its ``extends`` chain merged (the child's keys win)."""
    if path.resolve() in chain:
        raise ConfigError(f"{path}: 'extends' makes a cycle ({' -> '.join(p.name for p in chain + (path,))})")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot be read: {exc.strerror}") from None
    parent_name = data.pop("extends", None)
    if parent_name is None:
        return data
    if not isinstance(parent_name, str):
        raise ConfigError(f"{path}: 'extends' must be an experiment name or a file path")
    candidate = path.parent / parent_name
    parent_path = candidate if candidate.suffix == ".toml" and candidate.is_file() else experiment_path(parent_name)
    merged = _read(parent_path, chain + (path.resolve(),))
    merged.pop("description", None)
    for key, value in data.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged


def _validate(data: dict[str, Any], path: Path) -> dict[str, dict[str, Any]]:
    """Check every key against :data:`SCHEMA`; return section -> key -> value with defaults filled in."""
    sections = [k for k, v in data.items() if isinstance(v, dict)]
    top = {k: v for k, v in data.items() if not isinstance(v, dict)}
    out: dict[str, dict[str, Any]] = {}
    for section in [""] + sections:
        if section not in SCHEMA:
            raise ConfigError(f"{path}: unknown section [{section}]; allowed: {', '.join(s for s in SCHEMA if s)}")
        given = top if section == "" else data[section]
        schema = SCHEMA[section]
        for key in given:
            if key not in schema:
                name = f"{section}.{key}" if section else key
                raise ConfigError(f"{path}: unknown key '{name}'; allowed in [{section or 'top level'}]: {', '.join(schema)}")
        values = {}
        for key, (check, default) in schema.items():
            name = f"{section}.{key}" if section else key
            if key in given:
                values[key] = check(given[key], f"{path}: {name}")
            elif default is _REQUIRED:
                raise ConfigError(f"{path}: missing key '{name}'")
            else:
                values[key] = default
        out[section] = values
    for section, schema in SCHEMA.items():
        if section not in out:
            if any(default is _REQUIRED for _, default in schema.values()):
                raise ConfigError(f"{path}: missing section [{section}]")
            out[section] = {key: default for key, (_, default) in schema.items()}
    return out


# ---------------------------------------------------------------- building the scenario
@dataclass
class Experiment:
    name: str
    path: Path
    scenario: Scenario
    group: str
    paper: dict[str, Any] | None  #: the paper's reported figures, if this is one of its simulations


def _pose(section: dict[str, Any], where: str) -> np.ndarray:
    R = rotation_from_rotvec(section["rotvec"])
    t, d = section["translation"], section["goal_position_in_camera"]
    if (t is None) == (d is None):
        raise ConfigError(f"{where}: give exactly one of 'translation' (of X_WC, m) or 'goal_position_in_camera' (m)")
    return pose(R, t if t is not None else -R @ d)


def load_experiment(name_or_path: str) -> Experiment:
    """Read, validate and build an experiment; every bad input raises a :class:`ZoomvsError`."""
    path = experiment_path(name_or_path)
    cfg = _validate(_read(path), path)
    cam_cfg, run = cfg["camera"], cfg["run"]
    camera = ZoomCamera(ku=cam_cfg["ku"], kv=cam_cfg["kv"], u0=cam_cfg["u0"], v0=cam_cfg["v0"],
                        theta=np.deg2rad(cam_cfg["theta_deg"]), width=cam_cfg["image_size"][0],
                        height=cam_cfg["image_size"][1], f_range=tuple(cam_cfg["f_range_mm"] * 1e-3))
    f_start = camera.check_focal_length(cfg["start"]["f_mm"] * 1e-3, f"{path}: start.f_mm")
    f_goal = camera.check_focal_length(cfg["goal"]["f_mm"] * 1e-3, f"{path}: goal.f_mm")
    X_start, X_goal = _pose(cfg["start"], f"{path}: [start]"), _pose(cfg["goal"], f"{path}: [goal]")
    points = cfg["scene"]["points"]

    feat = cfg["features"]
    options = {"max_condition": feat["max_condition"], "angle_weight": feat["angle_weight"]} \
        if feat["space"].startswith("three-point") else {}
    space = make_space(feat["space"], feat["references"], **options)
    for label, X, f in (("start", X_start, f_start), ("desired", X_goal, f_goal)):
        try:
            p = camera.project(points_in_frame(X, points), f)
        except GeometryError as exc:
            raise GeometryError(f"{path}: {label} pose: {exc}") from None
        try:
            space.validate(p, label)
        except GeometryError as exc:
            raise GeometryError(f"{path}: {exc}") from None

    depth = cfg["depth"]
    eps0 = _initial_inverse_depths(depth, points, X_start, path)
    if space.name.startswith("three-point") and depth["estimator"] != "true" and np.ptp(eps0) <= 1e-9 * eps0.max():
        raise DepthInitializationError(
            f"{path}: depth.initial: all initial depth estimates are equal ({1 / eps0[0]:.4g} m); with the "
            f"three-point space this makes the translational columns of Ĵ vanish and the servo never moves. "
            f"Give per-point estimates (e.g. initial = \"start\" or a list)")
    est_options = {"gamma1": depth["gamma1"], "gamma2": depth["gamma2"],
                   "depth_range": tuple(depth["depth_range"])} if depth["estimator"] == "adaptive" else {}
    make_estimator(depth["estimator"], eps0, **est_options)  # validate the options now, not mid-run

    zoom_cfg = cfg["zoom"]
    zoom_options = {k: zoom_cfg[k] for k in ("delta_min", "delta_max", "rho_out", "rho_in")} \
        if zoom_cfg["policy"] == "rule" else {}
    try:
        zoom = make_zoom(zoom_cfg["policy"], **zoom_options)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None

    name = path.stem
    scenario = Scenario(
        name=name, points_W=points, camera=camera, space=space,
        law=PseudoInverseLaw(cfg["controller"]["gain"]),
        make_estimator=lambda: make_estimator(depth["estimator"], eps0, **est_options),
        zoom=zoom, X_start=X_start, f_start=f_start, X_goal=X_goal, f_goal=f_goal,
        dofs=cfg["plant"]["dofs"], dt=run["dt"], t_max=run["t_max"], report_time=run["report_time"],
        tolerances=Tolerances(run["tol_features"], run["tol_translation"], run["tol_rotation"], run["stall_window"]),
        description=cfg[""]["description"], settings=cfg)
    paper = cfg["paper"] if cfg["paper"]["label"] else None
    return Experiment(name, path, scenario, cfg[""]["group"], paper)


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
