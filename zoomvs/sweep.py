"""Monte-Carlo ablation sweeps: every (variant, start) of a sweep definition, on any
``concurrent.futures.Executor`` (inline, local processes, or a Dask cluster's executor).

A sweep file (TOML) names a base experiment (or several, as the factor ``base``), factors (each a list
of values; the variants are their cartesian product) and its starts, identical across variants (the
comparison is paired): a seeded distribution (``[starts]``) or a list of named starts (``[[start]]``).
Each finished run is appended as one JSON line to the sweep's results store (``results.jsonl``, written
with a single O_APPEND write and fsync), so an interrupted sweep restarted with the same definition skips
what is done and loses nothing.

Success is defined once, by :data:`SUCCESS`, here and in the report.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import itertools
import json
import math
import os
import sys
import time
from concurrent.futures import FIRST_COMPLETED, Executor, Future, as_completed, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from . import catalog
from .config import SCHEMA as EXPERIMENT_SCHEMA
from .errors import ConfigError, ZoomvsError
from .schema import REQUIRED, integer, number, string, string_list, validate, validate_table, vector

#: factor name -> value -> experiment overrides (section -> key -> value)
FACTORS: dict[str, dict[Any, dict[str, dict[str, Any]]]] = {
    "controller": {"pseudo-inverse": {"controller": {"law": "pseudo-inverse"}}, "qp": {"controller": {"law": "qp"}}},
    "zoom": {"fixed": {"zoom": {"policy": "fixed"}},
             "rule": {"zoom": {"policy": "rule"}, "controller": {"zoom_reference": "rule"}},
             "qp-resolution": {"zoom": {"policy": "rule"}, "controller": {"zoom_reference": "resolution"}}},
    "visibility": {True: {"controller": {"visibility": True}}, False: {"controller": {"visibility": False}}},
    "joint_limits": {True: {"controller": {"joint_limits": True}}, False: {"controller": {"joint_limits": False}}},
    "depth": {**{name: {"depth": {"estimator": name}} for name in ("fixed", "adaptive", "true")},
              # the γ1/γ2 law under noise too (adaptive is the depth filter there)
              "adaptive-law": {"depth": {"estimator": "adaptive", "noise_px": 0.0}}},
    "space": {**{name: {"features": {"space": name}} for name in ("three-point", "three-point-angle", "moment", "pixel")},
              "moment-angle": {"features": {"space": "moment", "moment_angle": True}},
              "moment-angle-affine": {"features": {"space": "moment", "moment_angle": True, "affine": True}}},
}
#: factors that take numbers: name -> (section, key) of the experiment key they set (and whose check they pass)
NUMERIC_FACTORS = {"pixel_noise": ("sensing", "pixel_noise_px"), "quantization": ("sensing", "quantization_px"),
                   "ku_scale": ("calibration", "ku_scale"), "kv_scale": ("calibration", "kv_scale"),
                   "u0_offset": ("calibration", "u0_offset_px"), "v0_offset": ("calibration", "v0_offset_px"),
                   "skew": ("calibration", "skew_deg"), "f_scale": ("calibration", "f_scale")}

#: the experiment sections a sweep may set for every run (its [run] keys: time step, time limit, tolerances;
#: [plant] dofs, [controller] gain, ...): all but the scene, the goal, the start and the paper's figures
SECTIONS = tuple(s for s in EXPERIMENT_SCHEMA if s not in ("", "scene", "goal", "start", "paper"))
#: a named start ([[start]]): its pose relative to the desired camera, with goal_position_in_camera in units
#: of the base's scene (multiplied by its [scene] scale: the same relative motion on every base), f, and the
#: bases it runs on (by default every one: a start out of one arm's reach runs on the others)
NAMED_START = {"name": (string, REQUIRED), "rotvec": (vector(3), np.zeros(3)),
               "goal_position_in_camera": (vector(3), np.zeros(3)), "f_mm": (number(positive=True), REQUIRED),
               "bases": (string_list, None)}

SCHEMA = {
    "": {"description": (string, ""), "base": (string, None)},  # and [[start]] entries: NAMED_START
    "factors": {name: (lambda value, where: value, None) for name in ["base", *FACTORS, *NUMERIC_FACTORS]},
    "starts": {"count": (integer(), REQUIRED), "seed": (integer(non_negative=True), 0), "rotvec_min": (vector(3), REQUIRED),
               "rotvec_max": (vector(3), REQUIRED), "position_min": (vector(3), REQUIRED),
               "position_max": (vector(3), REQUIRED), "f_mm": (vector(2, positive=True), REQUIRED)},
    #: any key of these experiment sections, applied to every run (checked when the base experiment loads)
    **{section: {key: (check, None) for key, (check, _) in EXPERIMENT_SCHEMA[section].items()} for section in SECTIONS},
}

SUCCESS = ("a run succeeds when it converged (the true camera pose within tolerance) within its time limit (under "
           "pixel noise: its steady-state pose error, an RMS over the run's last seconds, within tolerance), "
           "lost no point from the image (once all points were inside, none left it) and kept every joint within "
           "its limits")

COLUMNS = ("variant", "start", "start_name", "seed", "success", "outcome", "message", "err_translation_mm", "err_rotation_rad",
           "steady_translation_mm", "steady_rotation_rad",
           "time_s", "min_delta_px", "time_outside_image_s", "time_lost_s", "time_outside_margin_s", "joint_limit_steps",
           "final_f_mm", "slack_time_s", "solver_failures", "wall_s", "same_run_as", "retreat_mm", "time_to_converge_s",
           "peak_speed_ratio")
#: the columns of a store whose header does not record them (written before retreat, time to converge and start names)
UNRECORDED_COLUMNS = [c for c in COLUMNS if c not in ("retreat_mm", "time_to_converge_s", "start_name")]
MAX_STARTS = 100_000  #: starts per variant at most (a larger count would only exhaust the memory while drawing them)


@dataclass(frozen=True)
class Sweep:
    name: str
    path: Path
    bases: tuple[str, ...]  #: the base experiment, or the values of the factor base
    factors: dict[str, list]
    starts: list[dict[str, Any]]  #: per start id: its start overrides ("start") and, if named, its "name"
    run: dict[str, Any]  #: [run] keys overriding the base experiment's
    digest: str  #: hash of the definition, its files and the zoomvs version: a results store belongs to one
    version: str  #: of zoomvs
    files: tuple[tuple[str, str], ...]  #: (name, content hash) of the sweep file and each file of its base experiments
    sections: dict[str, dict[str, Any]]  #: the other experiment sections' keys (plant, controller, ...) for every run
    scales: dict[str, float]  #: base -> its [scene] scale (the unit of a named start's position)

    @property
    def base(self) -> str:
        """The base experiment(s), as a listing names them."""
        return ", ".join(self.bases)

    @property
    def named(self) -> bool:
        """Whether the starts are named ([[start]]) rather than drawn ([starts])."""
        return "name" in self.starts[0]

    def base_of(self, variant: dict[str, Any]) -> str:
        return variant.get("base", self.bases[0])

    def start_of(self, variant: dict[str, Any], start_id: int) -> dict[str, Any]:
        """A start's overrides on a variant's base: a named start's position in the units of its scene."""
        start = self.starts[start_id]
        return _on_scene(start, self.scales[self.base_of(variant)]) if self.named else start

    @property
    def variants(self) -> list[dict[str, Any]]:
        names = list(self.factors)
        return [dict(zip(names, values)) for values in itertools.product(*(self.factors[n] for n in names))]

    def runs_on(self, variant: dict[str, Any], start_id: int) -> bool:
        """Whether a start runs on a variant's base (a named start may name the bases it runs on)."""
        return self.base_of(variant) in self.starts[start_id].get("bases", self.bases)

    def tasks(self) -> list[tuple[str, dict[str, Any], int]]:
        return [(variant_name(v), v, s) for v in self.variants for s in range(len(self.starts)) if self.runs_on(v, s)]


def _on_scene(start: dict[str, Any], scale: float) -> dict[str, Any]:
    """A named start with its position (in scene units) in metres of a scene of that scale."""
    position = [x * scale for x in start["start"]["goal_position_in_camera"]]
    return {**start, "start": {**start["start"], "goal_position_in_camera": position}}


def variant_name(variant: dict[str, Any]) -> str:
    return ",".join(f"{k}={_spelled(v)}" for k, v in variant.items())


def _spelled(value: Any) -> str:
    """A factor value as a TOML file spells it (true, not True)."""
    return json.dumps(value) if isinstance(value, bool) else str(value)


def load_sweep(path: str | Path, count: int | None = None) -> Sweep:
    """Read and validate a sweep file and its base experiments; ``count`` overrides the number of drawn starts.
    Every bad input is a ConfigError naming the file and the key."""
    path = catalog.locate(str(path), "zoomvs.experiments", "sweep", sub="sweeps")
    data = catalog.read_toml(path)
    named = "start" in data
    if named == ("starts" in data):
        raise ConfigError(f"{path}: give the starts either as [starts] (a seeded distribution) or as [[start]] "
                          f"entries (named starts), " + ("not both" if named else "found neither"))
    if named and count is not None:
        raise ConfigError(f"--starts draws starts from a [starts] distribution; {path} lists named starts ([[start]])")
    starts = _named_starts(data.pop("start"), path) if named else []
    cfg = validate(data, path, {s: v for s, v in SCHEMA.items() if not (named and s == "starts")})
    factors = _factors(data.get("factors", {}), path)
    if ("base" in factors) == (cfg[""]["base"] is not None):
        raise ConfigError(f"{path}: give the base experiment either as base = NAME or as the factor "
                          f"factors.base = [NAME, ...], " + ("not both" if "base" in factors else "found neither"))
    bases = tuple(factors.get("base", [cfg[""]["base"]]))
    run = dict(data.get("run", {}))
    sections = {s: dict(data[s]) for s in SECTIONS if s != "run" and s in data}
    for i, start in enumerate(starts, 1):
        for base in start.get("bases", []):
            if base not in bases:
                raise ConfigError(f"{path}: start[{i}].bases: {base!r} is not a base of this sweep ({', '.join(bases)})")
    if not named:
        starts = _starts(cfg["starts"], count, path)
    paths, scales = [path], {}
    for base in bases:
        taken = [(i, s) for i, s in enumerate(starts, 1) if base in s.get("bases", [base])] if named else cfg["starts"]["f_mm"]
        files, scales[base] = _base_files(base, {"run": run, **sections}, taken, path)
        paths += [f for f in files if f not in paths]
    files = tuple((_label(f), hashlib.sha256(f.read_bytes()).hexdigest()[:16]) for f in paths)
    version = _version()
    definition = {"base": cfg[""]["base"], "factors": factors, "starts": starts, "run": run, "version": version,
                  "files": [digest for _, digest in files]}
    if sections:
        definition["sections"] = sections
    digest = hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:16]
    return Sweep(path.stem, path, bases, factors, starts, run, digest, version, files, sections, scales)


def _factors(given: dict[str, Any], path: Path) -> dict[str, list]:
    """The [factors] lists, every value checked: one of a named factor's values, or a valid number."""
    for name, values in given.items():
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{path}: factors.{name} must be a non-empty list of values")
        for i, value in enumerate(values):
            if name in NUMERIC_FACTORS:
                section, key = NUMERIC_FACTORS[name]
                EXPERIMENT_SCHEMA[section][key][0](value, f"{path}: factors.{name}: value")
            elif name == "base":  # an experiment's name or file, loaded with the starts
                string(value, f"{path}: factors.base: value")
            elif not any(type(value) is type(known) and value == known for known in FACTORS[name]):
                raise ConfigError(f"{path}: factors.{name}: value {value!r} does not exist; allowed: "
                                  f"{', '.join(map(_spelled, FACTORS[name]))}")
            if value in values[:i]:
                raise ConfigError(f"{path}: factors.{name}: value {_spelled(value)} is given twice")
    if not given:
        raise ConfigError(f"{path}: [factors] is empty; give at least one factor ({', '.join(['base', *FACTORS, *NUMERIC_FACTORS])})")
    return dict(given)


def _starts(st: dict[str, Any], count: int | None, path: Path) -> list[dict[str, Any]]:
    """The seeded start draws (relative pose and initial focal length), ``count`` of them or starts.count."""
    n, key = (st["count"], f"{path}: starts.count") if count is None else (count, "--starts")
    if not 1 <= n <= MAX_STARTS:
        raise ConfigError(f"{key} must be from 1 to {MAX_STARTS} (got {n})")
    for low, high in (("rotvec_min", "rotvec_max"), ("position_min", "position_max")):
        if np.any(st[low] > st[high]):
            raise ConfigError(f"{path}: the start distribution cannot be sampled: starts.{low} > starts.{high} ({st[low].tolist()} > {st[high].tolist()})")
        if not all(math.isfinite(b - a) for a, b in zip(st[low].tolist(), st[high].tolist())):
            raise ConfigError(f"{path}: the start distribution cannot be sampled: starts.{high} - starts.{low} overflows")
    if st["f_mm"][0] > st["f_mm"][1]:
        raise ConfigError(f"{path}: the start distribution cannot be sampled: starts.f_mm min > max ({st['f_mm'].tolist()})")
    rng = np.random.default_rng(st["seed"])
    return [{"start": {"rotvec": rng.uniform(st["rotvec_min"], st["rotvec_max"]).round(9).tolist(),
                       "goal_position_in_camera": rng.uniform(st["position_min"], st["position_max"]).round(9).tolist(),
                       "f_mm": float(np.round(rng.uniform(*st["f_mm"]), 6)), "q": None}} for _ in range(n)]


def _named_starts(given: Any, path: Path) -> list[dict[str, Any]]:
    """The [[start]] entries, each key checked (:data:`NAMED_START`), the names non-empty and distinct."""
    if not (isinstance(given, list) and given and all(isinstance(entry, dict) for entry in given)):
        raise ConfigError(f"{path}: start must be a list of [[start]] tables ({', '.join(NAMED_START)})")
    if len(given) > MAX_STARTS:
        raise ConfigError(f"{path}: {len(given)} [[start]] entries; at most {MAX_STARTS}")
    starts: list[dict[str, Any]] = []
    for i, entry in enumerate(given, 1):
        where = f"start[{i}]"
        values = validate_table(entry, NAMED_START, path, where, "[[start]]")
        name = values["name"]
        if not name.strip():
            raise ConfigError(f"{path}: {where}.name must not be empty")
        if name in [s["name"] for s in starts]:
            raise ConfigError(f"{path}: {where}.name = {name!r} is given twice")
        if values["bases"] is not None and not values["bases"]:
            raise ConfigError(f"{path}: {where}.bases must name at least one base (leave it out for every base)")
        starts.append({"name": name, "start": {"rotvec": values["rotvec"].tolist(),
                                               "goal_position_in_camera": values["goal_position_in_camera"].tolist(),
                                               "f_mm": values["f_mm"], "q": None},
                       **({"bases": values["bases"]} if values["bases"] is not None else {})})
    return starts


def _base_files(base: str, overrides: dict[str, dict[str, Any]], starts: np.ndarray | list[tuple[int, dict[str, Any]]],
                path: Path) -> tuple[list[Path], float]:
    """The files that define a base experiment and its [scene] scale, once it is known to load under the
    sweep's sections and to take its starts: each named start that runs on it, (number, start) (a reachable
    pose, a focal length of the lens), or a distribution's focal lengths ``starts`` = [min, max] mm within
    its lens range."""
    from .config import definition_files, load_experiment

    try:
        files = definition_files(base)
        scenario = load_experiment(base, overrides=overrides).scenario
    except ZoomvsError as exc:
        raise ConfigError(f"{path}: base = {base!r}: {exc}") from None
    scale = scenario.settings["scene"]["scale"]
    if isinstance(starts, list):
        for i, start in starts:
            try:
                load_experiment(base, overrides={**overrides, "start": _on_scene(start, scale)["start"]})
            except ZoomvsError as exc:
                # a named start has no start.q: the way out is to leave this base out of its bases
                message = str(exc).replace("; give start.q instead", f"; give start[{i}] bases without {base!r}")
                raise ConfigError(f"{path}: start[{i}] ({start['name']!r}) on base {base}: {message}") from None
        return files, scale
    lo, hi = scenario.camera.f_range
    if not (lo <= starts[0] * 1e-3 and starts[1] * 1e-3 <= hi):
        raise ConfigError(f"{path}: starts.f_mm = {starts.tolist()} mm is outside the lens range of the base experiment "
                          f"{base} ([{lo * 1e3:g}, {hi * 1e3:g}] mm)")
    return files, scale


def _label(path: Path) -> str:
    """A file as a store's header and its messages name it: a shipped one relative to its folder's parent
    (experiments/paper-sim2.toml, robots/panda.toml: the same on every machine), any other as given."""
    for package in ("zoomvs.experiments", "zoomvs.robots"):
        folder = catalog.folder(package).resolve()
        if path.resolve().is_relative_to(folder):
            return str(Path(folder.name) / path.resolve().relative_to(folder))
    return str(path)


def _version() -> str:
    """The installed zoomvs version (a store written by another version is not resumed)."""
    try:
        return importlib.metadata.version("zoomvs")
    except importlib.metadata.PackageNotFoundError:  # run from a source tree that is not installed
        return "unknown"


def overrides_of(variant: dict[str, Any], run: dict[str, Any],
                 sections: dict[str, dict[str, Any]] | None = None) -> dict[str, dict[str, Any]]:
    """The experiment overrides (section -> key -> value) of one variant under a sweep's [run] keys and its
    other sections (a factor's keys win over theirs)."""
    overrides: dict[str, dict[str, Any]] = {"run": dict(run), **{s: dict(v) for s, v in (sections or {}).items()}}
    for name, value in variant.items():
        if name == "base":  # chooses the experiment, overrides nothing in it
            continue
        if name in NUMERIC_FACTORS:
            section, key = NUMERIC_FACTORS[name]
            overrides.setdefault(section, {})[key] = value
            continue
        for section, values in FACTORS[name][value].items():
            overrides.setdefault(section, {}).update(values)
    return overrides


def same_runs(sweep: Sweep) -> dict[str, str]:
    """variant -> the first variant that builds the same controller and settings (itself if none): such
    variants give the same runs, so each is run once (the pseudo-inverse law reads neither ``visibility``
    nor ``zoom_reference``, for example). A variant that does not build is a ConfigError naming it."""
    from .config import load_experiment

    first: dict[str, str] = {}
    alias: dict[str, str] = {}
    for variant in sweep.variants:
        name = variant_name(variant)
        try:  # the base experiment's own start: the controller and the settings do not depend on it
            overrides = overrides_of(variant, sweep.run, sweep.sections)
            scenario = load_experiment(sweep.base_of(variant), overrides=overrides).scenario
        except ZoomvsError as exc:
            raise ConfigError(f"{sweep.path}: variant {name}: {exc}") from None
        settings = {k: v for k, v in scenario.settings.items() if k not in ("controller", "start")}
        alias[name] = first.setdefault(repr((scenario.controller, settings)), name)
    return alias


def run_task(base: str, variant: dict[str, Any], start: dict[str, Any], start_id: int, run: dict[str, Any],
             sections: dict[str, dict[str, Any]] | None = None) -> dict[str, Any]:
    """One run of a sweep; any error becomes a failed row with its message (the sweep goes on)."""
    from .config import load_experiment
    from .metrics import summarize
    from .simulation import simulate

    overrides = overrides_of(variant, run, sections)
    overrides["start"] = dict(start["start"])  # q: None drops a configured start.q
    overrides.setdefault("sensing", {})["seed"] = start_id  # the same noise draws in every variant: paired
    row: dict[str, Any] = {"variant": variant_name(variant), "start": start_id, "start_name": start.get("name", ""),
                           "seed": start_id}
    t0 = time.perf_counter()
    try:
        experiment = load_experiment(base, overrides=overrides)
        summary = summarize(simulate(experiment.scenario))
    except ZoomvsError as exc:
        return {**row, **{c: None for c in COLUMNS[4:]}, "success": False, "outcome": "error", "message": str(exc),
                "wall_s": time.perf_counter() - t0}
    final, joints = summary["final"], summary["joints"]
    joint_steps = joints["steps_outside_limits"] if joints else 0
    success = summary["outcome"] == "converged" and summary["time_lost_s"] == 0.0 and joint_steps == 0  # SUCCESS
    return {**row, "success": success, "outcome": summary["outcome"], "message": summary["message"],
            "err_translation_mm": max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]),
            "err_rotation_rad": final["rotation_rad"], "steady_translation_mm": summary["steady"]["translation_mm"],
            "steady_rotation_rad": summary["steady"]["rotation_rad"], "time_s": summary["time_s"],
            "min_delta_px": summary["min_delta_px"], "time_outside_image_s": summary["time_outside_image_s"],
            "time_lost_s": summary["time_lost_s"],
            "time_outside_margin_s": summary["time_outside_margin_s"], "joint_limit_steps": joint_steps,
            "final_f_mm": final["f_mm"], "slack_time_s": summary["slack_time_s"],
            "solver_failures": summary["solver_failures"], "retreat_mm": summary["retreat_mm"],
            "time_to_converge_s": summary["time_to_converge_s"],
            "peak_speed_ratio": joints["max_speed_ratio"] if joints else None, "wall_s": time.perf_counter() - t0}


class InlineExecutor(Executor):
    """Runs each task when it is submitted (serial sweeps and tests)."""

    def submit(self, fn, /, *args, **kwargs) -> Future:
        future: Future = Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # pragma: no cover - run_task returns failures as rows
            future.set_exception(exc)
        return future


def dask_executor(address: str, timeout: float = 5.0) -> Executor:
    """The concurrent.futures executor of a Dask distributed cluster; fails fast naming the address."""
    try:
        from distributed import Client
    except ImportError:
        raise ConfigError("--scheduler needs dask.distributed: pip install 'zoomvs[sweep]'") from None
    try:
        client = Client(address, timeout=f"{timeout}s")
    except (ValueError, TypeError) as exc:  # Dask's words for an address it cannot parse or a scheme it cannot use
        raise ConfigError(f"--scheduler {address}: not a usable Dask scheduler address ({' '.join(str(exc).split())}); "
                          f"give one as tcp://HOST:PORT") from None
    except (OSError, TimeoutError) as exc:
        raise ConfigError(f"cannot reach the Dask scheduler at {address} ({type(exc).__name__}: {exc})") from None
    return client.get_executor()


class ResultStore:
    """``results.jsonl``: a header line (the sweep and its fingerprint: the definition's digest, the zoomvs
    version, the content hash of each file of the definition and the row columns), then one row a line."""

    def __init__(self, path: Path, sweep: Sweep) -> None:
        self.path = path
        self.rows: dict[tuple[str, int], dict[str, Any]] = {}
        data = self._read()
        if not data:  # a new store (or one whose creation was cut before its header)
            self._create(sweep)
            return
        lines = data.split(b"\n")
        self._check(lines[0], sweep)
        for line in lines[1:]:
            try:
                row = json.loads(line)
            except ValueError:
                continue  # a line cut by a crash: that run is simply done again
            if isinstance(row, dict) and {"variant", "start"} <= row.keys():
                self.rows[(row["variant"], row["start"])] = row
        if not data.endswith(b"\n"):  # a row cut by a crash: the next row goes on a line of its own
            self._write(b"\n")

    def _read(self) -> bytes:
        try:
            return self.path.read_bytes() if self.path.exists() else b""
        except OSError as exc:
            raise ConfigError(f"{self.path} cannot be read ({exc.strerror}); remove it or choose another --out") from None

    def _create(self, sweep: Sweep) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create the output folder {self.path.parent}: {exc.strerror}; "
                              f"choose another --out") from None
        try:
            self._append({"sweep": sweep.name, "digest": sweep.digest, "version": sweep.version,
                          "files": [list(f) for f in sweep.files], "columns": list(COLUMNS)})
        except OSError as exc:
            raise ConfigError(f"cannot write {self.path}: {exc.strerror}; choose another --out") from None

    def _check(self, line: bytes, sweep: Sweep) -> None:
        """Refuse a store written by another definition, naming what differs."""
        try:
            header = json.loads(line)
        except ValueError:
            header = None
        if not (isinstance(header, dict) and "digest" in header):
            raise ConfigError(f"{self.path} is not a zoomvs sweep results store; remove it or choose another --out")
        difference = _difference(header, sweep)
        if difference:
            raise ConfigError(f"{self.path} {difference}; refusing to mix results: delete {self.path} (or use "
                              f"--out DIR) to start fresh")

    def _append(self, record: dict[str, Any]) -> None:
        self._write((json.dumps(record, sort_keys=True) + "\n").encode())

    def _write(self, data: bytes) -> None:
        """One O_APPEND write, then fsync: a row is whole or cut at the end, never interleaved."""
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)

    def add(self, row: dict[str, Any]) -> None:
        self._append(row)
        self.rows[(row["variant"], row["start"])] = row


def _difference(header: dict[str, Any], sweep: Sweep) -> str | None:
    """What differs between the definition that wrote a store (its header) and the sweep's: the zoomvs
    version, the row columns, the first file whose content changed, or else the starts (another --starts);
    None if nothing."""
    if "version" not in header or not isinstance(header.get("files"), list):
        return "was written by an older zoomvs, which did not record the files of its definition"
    if header["version"] != sweep.version:
        return f"was written by zoomvs {header['version']} (this is zoomvs {sweep.version})"
    if header.get("columns") != list(COLUMNS):  # rows without a column would be left out of its figures
        recorded = header.get("columns", UNRECORDED_COLUMNS)
        missing = [c for c in COLUMNS if not isinstance(recorded, list) or c not in recorded]
        return (f"was written before its rows had the columns {', '.join(missing)}" if missing
                else "was written with other row columns")
    for (name, digest), recorded in zip(sweep.files, header["files"]):
        if not (isinstance(recorded, list) and recorded[1:] == [digest]):
            return f"was written with another version of {name}"
    if header["digest"] == sweep.digest:
        return None
    return f"was written by a different definition of sweep {header.get('sweep')!r} (another number of starts, --starts)"


def run_sweep(sweep: Sweep, executor: Executor, out_dir: Path, progress: bool = True,
              in_flight: int = 4 * (os.cpu_count() or 1)) -> list[dict[str, Any]]:
    """Run every (variant, start) not yet in the store, at most ``in_flight`` submitted at a time, storing
    each row as soon as its run finishes; return all rows, sorted."""
    alias = same_runs(sweep)  # before the store: a variant that does not build leaves no file behind
    store = ResultStore(out_dir / "results.jsonl", sweep)
    copies: dict[str, list[str]] = {}
    for name, first in alias.items():
        if name != first:
            copies.setdefault(first, []).append(name)

    def record(row: dict[str, Any]) -> None:
        """Store a run's row and, for the variants that give the same runs, its copies (once each)."""
        for name in [row["variant"], *copies.get(row["variant"], [])]:
            if (name, row["start"]) not in store.rows:
                store.add({**row, "variant": name, "same_run_as": row["variant"] if name != row["variant"] else ""})

    for name, s in list(store.rows):  # a driver killed between a row and its copies
        if alias.get(name) == name:
            record(store.rows[(name, s)])
    todo = [(v, s) for name, v, s in sweep.tasks() if alias[name] == name and (name, s) not in store.rows]
    start, finished, pending = time.perf_counter(), 0, set()

    def collect(futures: Iterable[Future]) -> None:
        nonlocal finished
        for future in futures:
            record(future.result())
            finished += 1
            if progress:
                _progress(finished, len(todo), time.perf_counter() - start)

    for variant, s in todo:
        pending.add(executor.submit(run_task, sweep.base_of(variant), variant, sweep.start_of(variant, s), s, sweep.run,
                                    sweep.sections))
        if len(pending) >= in_flight:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            collect(done)
        else:
            done = {f for f in pending if f.done()}
            pending -= done
            collect(done)
    collect(as_completed(pending))
    if progress and todo:
        print(file=sys.stderr)
    return sorted(store.rows.values(), key=lambda r: (r["variant"], r["start"]))


def _progress(done: int, total: int, elapsed: float) -> None:
    eta = elapsed / done * (total - done)
    bar = "#" * int(30 * done / total)
    print(f"\r[{bar:<30}] {done}/{total} runs, {elapsed:.0f} s, ETA {eta:.0f} s", end="", file=sys.stderr, flush=True)


def wilson(successes: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of a success rate."""
    if n == 0:
        return (math.nan, math.nan)
    p = successes / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def _finite(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    """The finite values of one column (a run that raised has None, one that lost its target may have NaN,
    one that never settled has no time to converge, a row stored before the column existed lacks it)."""
    values = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
    return values[np.isfinite(values)]


def summary_table(rows: Iterable[dict[str, Any]]) -> str:
    """Markdown: one line per variant. Convergence time is when the run stopped converged (‖s̃‖ at its
    tolerance); time to converge is when the true pose came to stay within 1 mm per 2 m of goal depth and
    1 mrad (:func:`zoomvs.metrics.time_to_converge`), over the runs that settled; retreat is over every run
    that ran (:func:`zoomvs.metrics.retreat`), as are the final focal length and the peak joint speed
    (largest |q̇_i| / q̇_max,i; – for a free camera)."""
    by_variant: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_variant.setdefault(row["variant"], []).append(row)
    lines = ["| variant | runs | success | 95 % CI | lost a point | left a joint limit | error median / p95 (mm) | "
             "steady-state error median (mm) | convergence time median / p95 (s) | settled | time to converge median / p95 (s) | "
             "retreat median / p95 (mm) | final f median (mm) | peak q̇/q̇_max |", "|---" * 14 + "|"]
    for name, group in by_variant.items():
        n, ok = len(group), sum(r["success"] for r in group)
        lo, hi = wilson(ok, n)
        err, steady = _finite(group, "err_translation_mm"), _finite(group, "steady_translation_mm")
        conv = np.array([r["time_s"] for r in group if r["outcome"] == "converged"])
        settle, back = _finite(group, "time_to_converge_s"), _finite(group, "retreat_mm")
        final_f, speed = _finite(group, "final_f_mm"), _finite(group, "peak_speed_ratio")
        lost = sum(1 for r in group if (r["time_lost_s"] or 0) > 0)
        joints = sum(1 for r in group if (r["joint_limit_steps"] or 0) > 0)
        q = lambda a, p: f"{np.percentile(a, p):.3g}" if len(a) else "–"  # noqa: E731
        lines.append(f"| {name} | {n} | {ok / n:.1%} | {lo:.1%}–{hi:.1%} | {lost} | {joints} | {q(err, 50)} / {q(err, 95)} | "
                     f"{q(steady, 50)} | {q(conv, 50)} / {q(conv, 95)} | {len(settle)} | {q(settle, 50)} / {q(settle, 95)} | "
                     f"{q(back, 50)} / {q(back, 95)} | {q(final_f, 50)} | {f'{speed.max():.2f}' if len(speed) else '–'} |")
    same = sorted({(r["variant"], r["same_run_as"]) for rows in by_variant.values() for r in rows if r.get("same_run_as")})
    if same:
        lines.append("\nSame runs (the controller does not read the factor that differs, so these ran once): "
                     + "; ".join(f"{a} = {b}" for a, b in same) + ".")
    return "\n".join(lines)


def start_table(sweep: Sweep, rows: Iterable[dict[str, Any]]) -> str:
    """Markdown: one line per (start, variant) of a named-start sweep, start by start, a column per factor:
    success, outcome, time to converge, retreat, time any point was outside the image, final pose error."""
    by_run = {(r["variant"], r["start"]): r for r in rows}
    names = list(sweep.factors)
    lines = [f"| start | {' | '.join(names)} | success | outcome | time to converge (s) | retreat (mm) | "
             f"outside the image (s) | final error (mm / rad) |", "|---" * (len(names) + 7) + "|"]
    g = lambda value: "–" if value is None else f"{value:.3g}"  # noqa: E731
    for s, start in enumerate(sweep.starts):
        for variant in sweep.variants:
            row = by_run.get((variant_name(variant), s))
            if row is None:
                continue
            values = " | ".join(_spelled(variant[n]) for n in names)
            lines.append(f"| {start['name']} | {values} | {'yes' if row['success'] else 'no'} | {row['outcome']} | "
                         f"{g(row.get('time_to_converge_s'))} | {g(row['retreat_mm'])} | {g(row['time_outside_image_s'])} | "
                         f"{g(row['err_translation_mm'])} / {g(row['err_rotation_rad'])} |")
    return "\n".join(lines)


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> Path:
    """Success rate (with its 95 % interval), final error CDF, retreat CDF, smallest δ and time to converge
    (of the runs that settled) per variant."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .report import _save

    variants = sorted({r["variant"] for r in rows})
    groups = {v: [r for r in rows if r["variant"] == v] for v in variants}
    fig, axes = plt.subplots(2, 3, figsize=(17, 8))
    rates = [sum(r["success"] for r in g) / len(g) for g in groups.values()]
    bounds = np.array([wilson(sum(r["success"] for r in g), len(g)) for g in groups.values()])
    axes[0, 0].barh(range(len(variants)), rates, xerr=np.abs(bounds.T - rates), color="tab:blue")
    axes[0, 0].set_yticks(range(len(variants)), variants, fontsize=7)
    axes[0, 0].set_xlabel("success rate (95 % Wilson interval)")
    colors = plt.cm.tab20(np.linspace(0.0, 1.0, len(variants)))  # one colour per variant in every panel
    for color, (v, g) in zip(colors, groups.items()):
        err = np.sort(_finite(g, "err_translation_mm"))
        if len(err):
            axes[0, 1].step(err, np.arange(1, len(err) + 1) / len(g), where="post", color=color, label=v)
        axes[1, 0].hist(_finite(g, "min_delta_px"), bins=20, histtype="step", color=color)
        back = np.sort(_finite(g, "retreat_mm"))
        if len(back):
            axes[0, 2].step(back, np.arange(1, len(back) + 1) / len(g), where="post", color=color)
    axes[0, 1].set_xscale("log")
    axes[0, 1].set_xlabel("final translation error, largest axis (mm)")
    axes[0, 1].set_ylabel("fraction of runs")
    axes[1, 0].set_xlabel("smallest δ over the run (px)")
    axes[1, 0].set_ylabel("runs")
    axes[0, 2].set_xlabel("retreat along the goal optical axis (mm)")
    axes[0, 2].set_ylabel("fraction of runs")
    times = [list(_finite(g, "time_to_converge_s")) or [np.nan] for g in groups.values()]
    axes[1, 1].boxplot(times, orientation="horizontal")
    axes[1, 1].set_yticks(range(1, len(variants) + 1), variants, fontsize=7)
    axes[1, 1].set_xlabel("time to converge of the runs that settled (s; pose within 1 mm per 2 m of depth, 1 mrad)")
    axes[1, 2].axis("off")
    axes[1, 2].legend(*axes[0, 1].get_legend_handles_labels(), loc="center", fontsize=7, frameon=False,
                      title="variant (the curves, the histogram)")
    fig.tight_layout()
    return _save(fig, path)


def write_outputs(sweep: Sweep, rows: list[dict[str, Any]], out_dir: Path) -> None:
    import csv
    import io

    from .files import write_text

    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS)
    writer.writeheader()
    for row in rows:
        writer.writerow({c: row.get(c) for c in COLUMNS})
    write_text(out_dir / "runs.csv", buffer.getvalue())
    if sweep.named:
        starts = f"{len(sweep.starts)} named starts per variant ({', '.join(s['name'] for s in sweep.starts)})"
        per_start = f"## Per start\n\n{start_table(sweep, rows)}\n\n"
    else:
        starts, per_start = f"{len(sweep.starts)} starts per variant (seeded, identical across variants)", ""
    bases = "Base experiment" + ("s" if len(sweep.bases) > 1 else "")
    write_text(out_dir / "summary.md", f"# Sweep {sweep.name}\n\n{bases} {', '.join(f'`{b}`' for b in sweep.bases)}, "
               f"{starts}. Success: {SUCCESS}.\n\n{summary_table(rows)}\n\n{per_start}![sweep](sweep.png)\n")
    plot_sweep(rows, out_dir / "sweep.png")
