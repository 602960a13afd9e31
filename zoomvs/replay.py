"""A run log as one standalone HTML file: meshcat's viewer, the recorded scene and animation controls,
and a camera-image panel, all embedded, so the file opens from disk with no server and no network.

``write_replay(log, html)`` reads the run and the controllers it was compared with (the logs
``compare-<controller>/log.npz`` that ``zoomvs run`` saves beside it), subsamples each to ~25 frames per
second of simulated time, and embeds:

- meshcat commands (msgpack, zlib, base64) that build the scene and then, last, its animation. The run
  is drawn solid, each baseline as a translucent ghost (its robot cloned from the run's meshes by the page).
  Every track sits on a group node, never on the ``<object>`` that meshcat replaces when an object is set:

  ``/zoomvs/<run>/robot/<geometry>``     link geometry placement (arm logs; visual meshes only)
  ``/zoomvs/<run>/camera``               camera pose X_WC: body, lens and ``frustum``
  ``/zoomvs/<run>/camera/frustum``       scaled by f_goal/f across the optical axis: the opening follows f(t)
  ``/zoomvs/<run>/points/<i>/inside``    visible while point i is in that run's image; ``outside``
  ``/zoomvs/<run>/trail``                static: that run's camera path
  ``/zoomvs/goal``, ``/zoomvs/floor``    static: the goal camera's field of view; a 10 cm grid on the floor

  ``<run>`` is the run's controller name. meshcat's own grid and axes are hidden.
- per run, the per-frame pixels (0.1 px), focal lengths and times for its camera panel, which redraws the
  image border, the δ_min margin, the desired points, each point's trajectory so far and the current
  points at the viewer's animation time, under the run's outcome and duration (from the log's summary).

``#t=12.5`` (or ``?t=12.5``) in the URL opens the page paused at t = 12.5 s.
"""

from __future__ import annotations

import base64
import dataclasses
import json
import math
import re
import struct
import zlib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
import umsgpack
from meshcat.animation import Animation, AnimationFrameVisualizer
from meshcat.commands import SetAnimation, SetObject, SetProperty, SetTransform
from meshcat.path import Path as ScenePath

from .camera import ZoomCamera
from .errors import ConfigError, ZoomvsError
from .files import atomic_write, check_writable
from .geometry import points_in_frame
from .report import COLORS
from .runlog import load_run

DEFAULT_FPS = 25.0
#: the highest frame rate: above what screens draw and what most runs log (100 Hz); frames only repeat
#: log rows beyond the log's own rate
MAX_FPS = 200.0
#: the most frames in one replay: 60,000 frames of a Panda took 43 s, 1.1 GB and an 18 MB page
MAX_FRAMES = 50_000
VIEWER_JS = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
DARK, FLOOR = 0x303030, 0x8A8F99
FLOOR_STEP = 0.1  #: m, the floor grid's squares
#: the page's colours: the figures' (zoomvs/report.py COLORS); a run is drawn in its controller's colour
PAGE_COLOURS = {role: COLORS[role] for role in ("desired", "outside", "limit", "start")}


def _rgb(colour: str) -> int:
    return int(colour[1:], 16)


class ReplayError(ZoomvsError):
    """The replay page cannot be written."""


@dataclass(frozen=True)
class ReplayFile:
    """What :func:`write_replay` wrote."""

    path: Path
    size: int  #: bytes
    frames: int  #: of the run (each baseline has its own)
    fps: float
    runs: tuple[str, ...]  #: the controllers shown: the run's, then the baselines'


@dataclass(frozen=True)
class Recording:
    """The run subsampled to ``fps`` frames per second of simulated time, and what the scene needs."""

    t: np.ndarray
    X_WC: np.ndarray  #: (frames, 4, 4)
    f: np.ndarray
    p: np.ndarray  #: (frames, n, 2)
    p_star: np.ndarray
    camera: ZoomCamera
    meta: dict[str, Any]
    fps: float
    links: list[pin.GeometryObject]  #: the robot's visual geometry (none for a free camera)
    link_poses: np.ndarray  #: (frames, len(links), 4, 4) their world placements
    controller: str  #: the controller's name: the run's colour in the page as in the figures
    key: str  #: its scene node under /zoomvs: the controller's name (made unique)
    ghost: bool = False  #: a baseline, drawn translucent beside the run

    @property
    def depth(self) -> float:
        """Median depth of the target in the goal camera frame (m): the scale of the drawn camera."""
        return float(np.median(points_in_frame(np.asarray(self.meta["X_goal"]), np.asarray(self.meta["points_W"]))[:, 2]))

    @property
    def colour(self) -> str:
        return COLORS.get(self.controller, COLORS["start"])


def write_replay(log_path: str | Path, html_path: str | Path, fps: float = DEFAULT_FPS,
                 heading: str | None = None) -> ReplayFile:
    """Read a run log and the baselines' logs beside it (:func:`baseline_logs`) and write their standalone
    replay page atomically (no partial file on error); ``heading`` replaces the page's own (the
    experiment and its controllers), e.g. to name a sweep's variant and start."""
    html_path = check_page_path(html_path)
    logs = [Path(log_path), *baseline_logs(log_path)]
    for k, log in enumerate(logs):
        if html_path.exists() and log.exists() and html_path.samefile(log):
            what = "the run log" if k == 0 else f"the baseline's log {log}"
            raise ReplayError(f"--html {html_path}: that is {what} itself, which the page would replace")
    recordings = record_runs(logs, fps)
    html = replay_html(recordings, heading)
    try:
        with atomic_write(html_path, "w") as handle:
            handle.write(html)
    except OSError as exc:
        raise ReplayError(f"replay: cannot write {html_path}: {exc.strerror or exc}") from None
    return ReplayFile(html_path, html_path.stat().st_size, len(recordings[0].t), fps, tuple(r.key for r in recordings))


def baseline_logs(log_path: str | Path) -> list[Path]:
    """The logs of the controllers the run was compared with: ``compare-<controller>/log.npz`` beside it."""
    return sorted(Path(log_path).parent.glob("compare-*/log.npz"))


def record_runs(logs: list[Path], fps: float) -> list[Recording]:
    """The run (first log) and its baselines (ghosts), each keyed by its controller's name."""
    recordings, keys = [], set()
    for k, log in enumerate(logs):
        recording = record(log, fps)
        key = recording.key
        while key in keys:
            key += "-2"
        keys.add(key)
        recordings.append(dataclasses.replace(recording, key=key, ghost=k > 0))
    return recordings


def check_page_path(path: str | Path, option: str = "--html") -> Path:
    """``path`` if a replay page can be written there (nothing is created), else :class:`ReplayError`
    naming ``option``, the path and why."""
    try:
        check_writable(path)
    except OSError as exc:
        raise ReplayError(f"{option} {path}: cannot write the replay page there ({exc.filename}: {exc.strerror})") from None
    return Path(path)


def check_fps(fps: float) -> float:
    """``fps`` if it is a frame rate in (0, MAX_FPS], else :class:`ConfigError`."""
    if not 0 < fps <= MAX_FPS:  # also refuses NaN
        raise ConfigError(f"replay: --fps must be a number of frames per second of simulated time in "
                          f"(0, {MAX_FPS:g}] (got {fps:g})")
    return fps


def record(log_path: str | Path, fps: float) -> Recording:
    """Load and check a run log, and subsample it to ``fps`` frames per second of simulated time."""
    check_fps(fps)
    log, p_star, meta = load_run(log_path)
    index = frame_indices(log.t, fps)
    camera = ZoomCamera(**{**meta["camera"], "f_range": tuple(meta["camera"]["f_range"])})
    links, link_poses = [], np.zeros((len(index), 0, 4, 4))
    if meta["plant"].get("type") == "arm":
        model, visual = robot_visuals(meta["plant"], log.q.shape[1])
        links, link_poses = list(visual.geometryObjects), link_placements(model, visual, log.q[index])
    return Recording(t=log.t[index], X_WC=log.X_WC[index], f=log.f[index], p=log.p[index],
                     p_star=np.asarray(p_star, dtype=float), camera=camera, meta=meta, fps=fps, links=links,
                     link_poses=link_poses, controller=str(meta["summary"].get("controller", "run")),
                     key=str(meta["summary"].get("controller", "run")))


def frame_indices(t: np.ndarray, fps: float) -> np.ndarray:
    """Log rows nearest to the times t₀, t₀ + 1/fps, …, always with the first and the last row; at most
    MAX_FRAMES of them, else :class:`ReplayError` (before any allocation)."""
    duration = float(t[-1] - t[0])
    if duration * fps >= MAX_FRAMES:
        raise ReplayError(f"replay: {duration:g} s at {fps:g} fps is {math.floor(duration * fps) + 1:,} frames, "
                          f"more than {MAX_FRAMES:,}; lower --fps to {0.99 * MAX_FRAMES / duration:.3g} or less")
    wanted = np.arange(t[0], t[-1], 1.0 / fps)
    index = np.clip(np.searchsorted(t, wanted), 0, len(t) - 1)
    closer_before = (index > 0) & (np.abs(t[np.maximum(index - 1, 0)] - wanted) <= np.abs(t[index] - wanted))
    index = np.where(closer_before, index - 1, index)
    return np.unique(np.append(index, len(t) - 1))


# --- the page -------------------------------------------------------------------------------------------

def replay_html(recordings: list[Recording], heading: str | None = None) -> str:
    """The whole page: the template with the viewer bundle and the compressed scene and panel data, headed
    ``heading`` (by default the experiment and its controllers)."""
    template = resources.files("zoomvs").joinpath("replay_page.html").read_text(encoding="utf-8")
    if heading is None:
        summary = recordings[0].meta.get("summary", {})
        heading = " · ".join(([str(summary["name"])] if "name" in summary else [])
                             + [" vs ".join(r.key for r in recordings)])
    fields = {
        "TITLE": _html_text(f"zoomvs replay: {heading}"),
        "HEADING": _html_text(heading),
        "VIEWER_JS": VIEWER_JS.read_text(encoding="utf-8").replace("</script", "<\\/script"),
        "SCENE": _compressed(b"".join(_framed(cmd) for cmd in scene_commands(recordings))),
        "ANIMATION": _compressed(_framed(animation_command(recordings))),
        "PANEL": _compressed(json.dumps([panel_data(r) for r in recordings], separators=(",", ":")).encode()),
        "RUNS": json.dumps(runs_data(recordings)).replace("</", "<\\/"),
    }
    return re.sub(r"@@([A-Z_]+)@@", lambda match: fields[match[1]], template)


def _html_text(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _framed(command: dict[str, Any]) -> bytes:
    """One meshcat command as msgpack (single-precision floats) behind its 4-byte little-endian length."""
    packed = umsgpack.packb(command, force_float_precision="single")
    return struct.pack("<I", len(packed)) + packed


def _compressed(data: bytes) -> str:
    """zlib then base64: the page inflates it with the browser's DecompressionStream("deflate")."""
    return base64.b64encode(zlib.compress(data, 6)).decode("ascii")


def panel_data(recording: Recording) -> dict[str, Any]:
    """What a camera panel draws: per-frame times, f (mm) and pixels (×10, integers)."""
    camera, zoom = recording.camera, recording.meta["zoom"]
    with np.errstate(over="ignore"):  # a pixel beyond ±1.8e307 is not drawn either way
        pixels = np.round(recording.p * 10.0)
    return {"t": np.round(recording.t, 4).tolist(), "f_mm": np.round(recording.f * 1e3, 3).tolist(),
            "n": int(recording.p.shape[1]),
            "p10": [None if not np.isfinite(v) else int(v) for v in pixels.reshape(-1)],
            "p_star": np.round(recording.p_star, 1).tolist(), "width": camera.width, "height": camera.height,
            "delta_min": zoom.get("delta_min"), "delta_max": zoom.get("delta_max")}


def runs_data(recordings: list[Recording]) -> dict[str, Any]:
    """What the page needs besides the scene: each run's label, outcome, duration and colour, which ghost
    robots it clones from the run's meshes, the legend's colours and the browser camera."""
    run = recordings[0]
    runs = []
    for r in recordings:
        summary = r.meta.get("summary", {})
        runs.append({"key": r.key, "ghost": r.ghost, "colour": r.colour,
                     "outcome": summary.get("outcome"), "message": summary.get("message"),
                     "time_s": _finite(summary.get("time_s", r.t[-1])),
                     "min_delta_px": _finite(summary.get("min_delta_px")),
                     "time_outside_image_s": _finite(summary.get("time_outside_image_s")),
                     "links": [g.name for g in r.links], "clone": _clones_meshes(r, run)})
    return {"runs": runs, "colours": PAGE_COLOURS, "f_goal_mm": 1e3 * float(run.meta["f_goal"]),
            "floor": floor_height(recordings), "view": view(recordings)}


def _finite(value: Any) -> float | None:
    """A summary number for JSON (which has no NaN or infinity), or None."""
    return float(value) if isinstance(value, (int, float)) and math.isfinite(value) else None


def _clones_meshes(recording: Recording, run: Recording) -> bool:
    """Whether a baseline's robot is the run's: then the page draws it with the run's meshes (sent once)."""
    return recording.ghost and bool(recording.links) and recording.meta["plant"] == run.meta["plant"]


def _spots(recordings: list[Recording]) -> np.ndarray:
    """Points the browser camera must see: camera paths, targets, goal, frusta, robot links."""
    run = recordings[0]
    X_goal = np.asarray(run.meta["X_goal"])
    spots = [np.asarray(run.meta["points_W"]), X_goal[None, :3, 3],
             (X_goal[:3, :3] @ frustum_corners(run.camera, run.meta["f_goal"], run.depth).T).T + X_goal[:3, 3]]
    for r in recordings:
        X = r.X_WC[0]
        spots += [r.X_WC[:, :3, 3], (X[:3, :3] @ frustum_corners(r.camera, r.f[0], run.depth).T).T + X[:3, 3],
                  r.link_poses[:, :, :3, 3].reshape(-1, 3)]
    return np.vstack(spots)


def view(recordings: list[Recording]) -> dict[str, list[float]]:
    """The browser camera: it looks at the centre of the scene's bounding box from the front left, above,
    panned so that the scene sits right of the camera panels (bottom left).
    Coordinates are three.js world ones (y up): meshcat's (x, y, z) is three's (x, z, −y)."""
    spots = _spots(recordings)
    low, high = spots.min(axis=0), spots.max(axis=0)
    centre, size = (low + high) / 2, max(float(np.linalg.norm(high - low)), 0.3)
    back = np.array([0.55, -0.75, 0.45]) / np.linalg.norm([0.55, -0.75, 0.45])
    right = np.cross(-back, [0.0, 0.0, 1.0])
    target = centre - 0.25 * size * right / np.linalg.norm(right)
    return {"target": _three(target), "position": _three(target + 0.85 * size * back)}


def _three(v: np.ndarray) -> list[float]:
    return [float(v[0]), float(v[2]), float(-v[1])]


def floor_height(recordings: list[Recording]) -> float | None:
    """The floor under a robot: the lowest robot link origin or target point (m); none for a free camera."""
    if not any(r.links for r in recordings):
        return None
    lows = [float(np.asarray(recordings[0].meta["points_W"])[:, 2].min())]
    lows += [float(r.link_poses[:, :, 2, 3].min()) for r in recordings if r.links]
    return min(lows)


# --- the meshcat scene ----------------------------------------------------------------------------------

def _path(*parts: str | int) -> ScenePath:
    return ScenePath(("zoomvs",) + tuple(str(p).replace("/", "_") for p in parts))


def scene_commands(recordings: list[Recording]) -> list[dict[str, Any]]:
    """Lowered meshcat commands that build the scene at the first frame (the animation comes after)."""
    run = recordings[0]
    commands: list[Any] = [SetProperty("visible", False, ScenePath((name,))) for name in ("Grid", "Axes")]
    commands += [SetProperty(name, value, ScenePath(("Background",)))
                 for name, value in (("top_color", [0.97, 0.97, 0.98]), ("bottom_color", [0.78, 0.80, 0.84]))]
    floor = floor_height(recordings)
    if floor is not None:
        commands.append(SetObject(floor_grid(_spots(recordings), floor), path=_path("floor")))
    commands.append(SetObject(frustum_lines(run.camera, float(run.meta["f_goal"]), run.depth, _rgb(COLORS["desired"])),
                              path=_path("goal", "frustum")))
    commands.append(SetTransform(np.asarray(run.meta["X_goal"]), _path("goal")))
    for recording in recordings:
        commands += run_commands(recording, run.depth, meshes=not _clones_meshes(recording, run))
    return [command.lower() for command in commands]


def run_commands(recording: Recording, depth: float, meshes: bool = True) -> list[Any]:
    """One run's robot (its link meshes unless ``meshes`` is false: the page clones them), camera, target
    points and camera path, under /zoomvs/<key>, at its first frame."""
    commands: list[Any] = []
    for geometry, X_WG in zip(recording.links, recording.link_poses[0], strict=True):
        commands += _link_commands(recording.key, geometry, X_WG, meshes)
    commands += _camera_commands(recording, depth)
    commands += _point_commands(recording, depth)
    trail = mg.PointsGeometry(recording.X_WC[:, :3, 3].T.astype(np.float32))
    colour = _rgb(recording.colour)
    commands.append(SetObject(mg.Line(trail, mg.LineBasicMaterial(color=colour)), path=_path(recording.key, "trail")))
    return commands


def _link_commands(key: str, geometry: pin.GeometryObject, X_WG: np.ndarray, mesh: bool) -> list[Any]:
    """One link geometry: its mesh under a statically scaled child, its placement on the parent node."""
    node = _path(key, "robot", geometry.name)
    scale = np.diag(np.append(geometry.meshScale, 1.0))
    commands: list[Any] = [SetObject(mesh_object(geometry), path=_path(key, "robot", geometry.name, "mesh"))] if mesh else []
    return commands + [SetTransform(scale, _path(key, "robot", geometry.name, "mesh")), SetTransform(X_WG, node)]


def _camera_commands(recording: Recording, d: float) -> list[Any]:
    """Camera body, lens and frustum (the run's colour) at the first frame."""
    key, f_goal = recording.key, float(recording.meta["f_goal"])
    body = np.eye(4)
    body[2, 3] = -0.06 * d
    lens = np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0.02 * d], [0, 0, 0, 1]])  # cylinder y → optical axis z
    colour = _rgb(recording.colour)
    shell = (mg.MeshPhongMaterial(color=colour, transparent=True, opacity=0.5) if recording.ghost
             else mg.MeshPhongMaterial(color=DARK))
    return [
        SetObject(mg.Box([0.1 * d, 0.08 * d, 0.12 * d]), shell, path=_path(key, "camera", "body")),
        SetTransform(body, _path(key, "camera", "body")),
        SetObject(mg.Cylinder(0.04 * d, 0.03 * d), shell if recording.ghost else mg.MeshPhongMaterial(color=0x101010),
                  path=_path(key, "camera", "lens")),
        SetTransform(lens, _path(key, "camera", "lens")),
        SetObject(frustum_lines(recording.camera, f_goal, d, colour), path=_path(key, "camera", "frustum", "lines")),
        SetTransform(np.diag([*frustum_scale(f_goal, recording.f[0]), 1.0]), _path(key, "camera", "frustum")),
        SetTransform(recording.X_WC[0], _path(key, "camera")),
    ]


def _point_commands(recording: Recording, depth: float) -> list[Any]:
    """Two spheres per target point, in the run's colour (in its image) and the outside colour, on nodes
    whose visibility the animation switches; a baseline's points start hidden (the page shows one run's)."""
    radius, key = 0.015 * depth, recording.key
    inside = recording.camera.inside(recording.p[0])
    commands: list[Any] = [SetProperty("visible", not recording.ghost, _path(key, "points"))]
    for i, P in enumerate(np.asarray(recording.meta["points_W"])):
        commands.append(SetTransform(_translation(P), _path(key, "points", i)))
        for state, colour, shown in (("inside", recording.colour, inside[i]), ("outside", COLORS["outside"], not inside[i])):
            sphere = SetObject(mg.Sphere(radius), mg.MeshLambertMaterial(color=_rgb(colour)), path=_path(key, "points", i, state, "sphere"))
            commands += [sphere, SetProperty("visible", bool(shown), _path(key, "points", i, state))]
    return commands


def _translation(P: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, 3] = P
    return X


def floor_grid(spots: np.ndarray, height: float) -> mg.LineSegments:
    """Lines every FLOOR_STEP at ``height`` under the xy extent of ``spots``, with a FLOOR_STEP border."""
    low = np.floor(spots[:, :2].min(axis=0) / FLOOR_STEP - 1) * FLOOR_STEP
    high = np.ceil(spots[:, :2].max(axis=0) / FLOOR_STEP + 1) * FLOOR_STEP
    segments = []
    for x in np.arange(low[0], high[0] + FLOOR_STEP / 2, FLOOR_STEP):
        segments += [(x, low[1]), (x, high[1])]
    for y in np.arange(low[1], high[1] + FLOOR_STEP / 2, FLOOR_STEP):
        segments += [(low[0], y), (high[0], y)]
    vertices = np.column_stack([np.array(segments), np.full(len(segments), height)]).astype(np.float32).T
    return mg.LineSegments(mg.PointsGeometry(vertices), mg.LineBasicMaterial(color=FLOOR))


def frustum_corners(camera: ZoomCamera, f: float, depth: float) -> np.ndarray:
    """The image corners back-projected at ``depth`` in the camera frame (4×3)."""
    corners = np.array([[0.0, 0.0, 1.0], [camera.width, 0.0, 1.0], [camera.width, camera.height, 1.0], [0.0, camera.height, 1.0]])
    return depth * np.linalg.solve(camera.intrinsics(f), corners.T).T


def frustum_lines(camera: ZoomCamera, f: float, depth: float, color: int) -> mg.LineSegments:
    """The pyramid from the optical centre to the image corners at ``depth`` (camera frame)."""
    base = frustum_corners(camera, f, depth)
    segments = [(np.zeros(3), c) for c in base] + [(base[i], base[(i + 1) % 4]) for i in range(4)]
    vertices = np.array([v for segment in segments for v in segment], dtype=np.float32).T
    return mg.LineSegments(mg.PointsGeometry(vertices), mg.LineBasicMaterial(color=color))


def frustum_scale(f_ref: float, f: float) -> list[float]:
    """K(f)⁻¹ scales as 1/f across the optical axis: the scale of the frustum drawn at f_ref, at f."""
    return [f_ref / f, f_ref / f, 1.0]


class DaeObject(mg.Object):
    """A COLLADA mesh that keeps its own materials (meshcat's ``_meshfile_object``; the
    ``DaeMeshGeometry`` route draws it in one colour)."""

    def __init__(self, contents: str) -> None:
        mg.SceneElement.__init__(self)
        self.contents = contents

    def lower(self) -> dict[str, Any]:
        return {"metadata": {"version": 4.5, "type": "Object"}, "geometries": [], "materials": [],
                "object": {"uuid": self.uuid, "type": "_meshfile_object", "format": "dae", "data": self.contents,
                           "resources": {}, "matrix": list(np.eye(4).flatten())}}


def mesh_object(geometry: pin.GeometryObject) -> mg.Object:
    """The meshcat object of a visual geometry's mesh file (.dae with its materials, .stl, .obj)."""
    path = Path(geometry.meshPath)
    if not path.is_file():
        raise ConfigError(f"replay: the mesh {path} of {geometry.name} does not exist")
    suffix = path.suffix.lower()
    if suffix == ".dae":
        return DaeObject(path.read_text(encoding="utf-8"))
    loaders = {".stl": mg.StlMeshGeometry.from_file, ".obj": mg.ObjMeshGeometry.from_file}
    if suffix not in loaders:
        raise ConfigError(f"replay: cannot draw {geometry.name}: mesh format {suffix or path.name!r} (use .dae, .stl or .obj)")
    r, g, b, alpha = np.clip(geometry.meshColor, 0.0, 1.0)
    color = (int(r * 255) << 16) | (int(g * 255) << 8) | int(b * 255)
    return mg.Mesh(loaders[suffix](str(path)), mg.MeshPhongMaterial(color=color, opacity=float(alpha)))


def robot_visuals(plant: dict[str, Any], nq: int) -> tuple[pin.Model, pin.GeometryModel]:
    """The reduced model of the logged robot and its matching visual geometry (no collision meshes)."""
    from .robot import load_robot

    robot_file = plant.get("robot_file")
    robot = load_robot(robot_file if robot_file and Path(robot_file).is_file() else plant["robot"])
    model, visual = robot.visual_models()
    if model.nq != nq:
        raise ConfigError(f"replay: the robot {robot.name} has {model.nq} joints but the log has {nq}")
    return model, visual


def link_placements(model: pin.Model, visual: pin.GeometryModel, qs: np.ndarray) -> np.ndarray:
    """World placements of every visual geometry at each configuration, (len(qs), ngeoms, 4, 4)."""
    data, geometry_data = model.createData(), pin.GeometryData(visual)
    out = np.empty((len(qs), visual.ngeoms, 4, 4))
    for j, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, visual, geometry_data)
        out[j] = [placement.homogeneous for placement in geometry_data.oMg]
    return out


# --- the animation --------------------------------------------------------------------------------------

def animation_command(recordings: list[Recording]) -> dict[str, Any]:
    """SetAnimation with the tracks of every run's group nodes; key times in frames of ``fps`` = simulated
    time (a shorter run holds its last frame)."""
    animation = Animation(default_framerate=recordings[0].fps)
    for recording in recordings:
        _tracks(animation, recording, recordings[0].fps)
    # play: three.js applies only actions that have been started, even to seek; the page pauses at #t=…
    return SetAnimation(animation, play=True, repetitions=1).lower()


def _tracks(animation: Animation, recording: Recording, fps: float) -> None:
    keys, key = recording.t * fps, recording.key

    def at(path: ScenePath, j: int) -> AnimationFrameVisualizer:
        return AnimationFrameVisualizer(animation, path, float(keys[j]))

    for g, geometry in enumerate(recording.links):
        for j in range(len(keys)):
            at(_path(key, "robot", geometry.name), j).set_transform(recording.link_poses[j, g])
    f_goal = float(recording.meta["f_goal"])
    for j in range(len(keys)):
        at(_path(key, "camera"), j).set_transform(recording.X_WC[j])
        at(_path(key, "camera", "frustum"), j).set_property("scale", "vector3", frustum_scale(f_goal, recording.f[j]))
    inside = recording.camera.inside(recording.p)
    last = len(keys) - 1
    for i in range(inside.shape[1]):
        changes = [0] + [j for j in range(1, len(keys)) if inside[j, i] != inside[j - 1, i]] + [last]
        for j in sorted(set(changes)):
            at(_path(key, "points", i, "inside"), j).set_property("visible", "boolean", bool(inside[j, i]))
            at(_path(key, "points", i, "outside"), j).set_property("visible", "boolean", not inside[j, i])
