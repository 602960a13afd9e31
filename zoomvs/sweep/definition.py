"""A sweep definition (TOML): its base experiment(s), factors (each a list of values; the variants are their
cartesian product), starts and the experiment keys it sets for every run, read and validated with every base
experiment it names; and each variant's experiment overrides.

The starts are identical across variants (the comparison is paired): a seeded distribution (``[starts]``) or
a list of named starts (``[[start]]``).
"""

from __future__ import annotations

import functools
import hashlib
import importlib.metadata
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import catalog
from ..errors import ConfigError, ZoomvsError
from ..schema import REQUIRED, check_settings, integer, number, string, string_list, validate, validate_table, vector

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

#: a named start ([[start]]): its pose relative to the desired camera, with goal_position_in_camera in units
#: of the base's scene (multiplied by its [scene] scale: the same relative motion on every base), f, and the
#: bases it runs on (by default every one: a start out of one arm's reach runs on the others)
NAMED_START = {"name": (string, REQUIRED), "rotvec": (vector(3), np.zeros(3)),
               "goal_position_in_camera": (vector(3), np.zeros(3)), "f_mm": (number(positive=True), REQUIRED),
               "bases": (string_list, None)}


@functools.cache
def sections() -> tuple[str, ...]:
    """The experiment sections a sweep may set for every run (its [run] keys: time step, time limit,
    tolerances; [plant] dofs, [controller] gain, ...): all but the scene, the goal, the start and the paper's
    figures. (A function: the experiment schema is read when a sweep loads, not when this package imports.)"""
    from ..config import SCHEMA as EXPERIMENT_SCHEMA

    return tuple(s for s in EXPERIMENT_SCHEMA if s not in ("", "scene", "goal", "start", "paper"))


@functools.cache
def schema() -> dict[str, dict[str, Any]]:
    """The sweep file's schema (section -> key -> (check, default)); [[start]] entries: :data:`NAMED_START`."""
    from ..config import SCHEMA as EXPERIMENT_SCHEMA

    return {
        "": {"description": (string, ""), "base": (string, None)},
        "factors": {name: (lambda value, where: value, None) for name in ["base", *FACTORS, *NUMERIC_FACTORS]},
        "starts": {"count": (integer(), REQUIRED), "seed": (integer(non_negative=True), 0),
                   "rotvec_min": (vector(3), REQUIRED), "rotvec_max": (vector(3), REQUIRED),
                   "position_min": (vector(3), REQUIRED), "position_max": (vector(3), REQUIRED),
                   "f_mm": (vector(2, positive=True), REQUIRED)},
        #: any key of these experiment sections, applied to every run (checked when the base experiment loads)
        **{section: {key: (check, None) for key, (check, _) in EXPERIMENT_SCHEMA[section].items()}
           for section in sections()},
    }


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
    count: int | None = None  #: the number of drawn starts asked for (--starts), None for the file's own
    #: the keys set for every run from outside the file (--set: section -> key -> value), in sections and run
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)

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
        return [dict(zip(names, values, strict=True)) for values in itertools.product(*(self.factors[n] for n in names))]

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
    return ",".join(f"{k}={spelled(v)}" for k, v in variant.items())


def spelled(value: Any) -> str:
    """A factor value as a TOML file spells it (true, not True)."""
    return json.dumps(value) if isinstance(value, bool) else str(value)


def load_sweep(path: str | Path, count: int | None = None,
               overrides: dict[str, dict[str, Any]] | None = None) -> Sweep:
    """Read and validate a sweep file and its base experiments; ``count`` overrides the number of drawn
    starts; ``overrides`` (section -> key -> value, as ``--set`` gives them) set experiment keys for every
    run, over the base experiments' and the sweep file's, under the factors'. Every bad input is a
    ConfigError naming the file (or --set) and the key."""
    overrides = _checked_overrides(overrides or {})
    path = catalog.locate(str(path), catalog.EXPERIMENTS, "sweep", sub="sweeps")
    data = catalog.read_toml(path)
    named = "start" in data
    if named == ("starts" in data):
        raise ConfigError(f"{path}: give the starts either as [starts] (a seeded distribution) or as [[start]] "
                          f"entries (named starts), " + ("not both" if named else "found neither"))
    if named and count is not None:
        raise ConfigError(f"--starts draws starts from a [starts] distribution; {path} lists named starts ([[start]])")
    starts = _named_starts(data.pop("start"), path) if named else []
    cfg = validate(data, path, {s: v for s, v in schema().items() if not (named and s == "starts")})
    factors = _factors(data.get("factors", {}), path)
    if ("base" in factors) == (cfg[""]["base"] is not None):
        raise ConfigError(f"{path}: give the base experiment either as base = NAME or as the factor "
                          f"factors.base = [NAME, ...], " + ("not both" if "base" in factors else "found neither"))
    bases = tuple(factors.get("base", [cfg[""]["base"]]))
    run = {**data.get("run", {}), **overrides.get("run", {})}
    keys = {s: {**data.get(s, {}), **overrides.get(s, {})} for s in sections() if s != "run"}
    keys = {s: values for s, values in keys.items() if values}
    for i, start in enumerate(starts, 1):
        for base in start.get("bases", []):
            if base not in bases:
                raise ConfigError(f"{path}: start[{i}].bases: {base!r} is not a base of this sweep ({', '.join(bases)})")
    if not named:
        starts = _starts(cfg["starts"], count, path)
    paths, scales = [path], {}
    for base in bases:
        taken = [(i, s) for i, s in enumerate(starts, 1) if base in s.get("bases", [base])] if named else cfg["starts"]["f_mm"]
        files, scales[base] = _base_files(base, {"run": run, **keys}, taken, path)
        paths += [f for f in files if f not in paths]
    files = tuple((_label(f), hashlib.sha256(f.read_bytes()).hexdigest()[:16]) for f in paths)
    version = _version()
    definition = {"base": cfg[""]["base"], "factors": factors, "starts": starts, "run": run, "version": version,
                  "files": [digest for _, digest in files]}
    if keys:
        definition["sections"] = keys
    digest = hashlib.sha256(json.dumps(definition, sort_keys=True).encode()).hexdigest()[:16]
    return Sweep(path.stem, path, bases, factors, starts, run, digest, version, files, keys, scales, count,
                 overrides)


def _checked_overrides(overrides: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """``--set`` keys for every run of a sweep, each checked as the experiment file's
    (:func:`~zoomvs.schema.check_settings`); a section that a sweep cannot set for every run (the scene, the
    goal, the start) is refused."""
    from ..config import SCHEMA as EXPERIMENT_SCHEMA

    for section, values in overrides.items():
        if section not in sections():
            raise ConfigError(f"--set {section}.{next(iter(values), 'KEY')}: a sweep cannot set [{section}] for every run; "
                              f"allowed sections: {', '.join(sections())}")
    check_settings(overrides, EXPERIMENT_SCHEMA, "--set")
    return {section: dict(values) for section, values in overrides.items() if values}


def _factors(given: dict[str, Any], path: Path) -> dict[str, list]:
    """The [factors] lists, every value checked: one of a named factor's values, or a valid number."""
    from ..config import SCHEMA as EXPERIMENT_SCHEMA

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
                                  f"{', '.join(map(spelled, FACTORS[name]))}")
            if value in values[:i]:
                raise ConfigError(f"{path}: factors.{name}: value {spelled(value)} is given twice")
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
            raise ConfigError(f"{path}: the start distribution cannot be sampled: starts.{low} > starts.{high} "
                              f"({st[low].tolist()} > {st[high].tolist()})")
        if not all(math.isfinite(b - a) for a, b in zip(st[low].tolist(), st[high].tolist(), strict=True)):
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
    from ..config import definition_files, load_experiment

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
    for package in (catalog.EXPERIMENTS, "zoomvs.robots"):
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
    from ..config import load_experiment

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
