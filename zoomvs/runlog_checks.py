"""The checks of an untrusted run log file, and what a file must hold to pass them: its format tag and
version, the shape of every array (:data:`SHAPES`, which :class:`~zoomvs.runlog.RunLog` allocates), the
meta settings, the sizes a header may declare. :func:`read_checked` reads a file through them for
:func:`~zoomvs.runlog.load_run`; every refusal is a :class:`~zoomvs.errors.RunLogError` that names the
file and the problem, before anything large is allocated.
"""

from __future__ import annotations

import dataclasses
import json
import lzma
import math
import reprlib
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np
import numpy.lib.format as npy

from .camera import ZoomCamera
from .errors import RunLogError

FORMAT = "zoomvs-run-log"  #: the format tag of a run log's meta
VERSION = 2  #: the version this zoomvs writes and reads (2: joint velocities v)
#: the shape of every array of a run log: k steps, n target points, m features, nq and nv joint coordinates
SHAPES: dict[str, tuple[int | str, ...]] = {
    "t": ("k",), "X_WC": ("k", 4, 4), "f": ("k",), "f_rate": ("k",), "p": ("k", "n", 2), "s_tilde": ("k", "m"),
    "eps_hat": ("k", "n"), "eps_true": ("k", "n"), "twist": ("k", 6), "delta": ("k",), "gradient": ("k",),
    "q": ("k", "nq"), "qdot": ("k", "nv"), "v": ("k", "nv"), "slack": ("k",), "solve_time": ("k",),
    "active_rows": ("k",), "limits_active": ("k",), "zoom_limited": ("k",), "solver_failures": ("k",),
    "p_star": ("n", 2)}
#: arrays that must hold finite numbers within ±MAX_MAGNITUDE only (a replay draws them)
FINITE = ("t", "X_WC", "f", "q", "p_star")
#: the largest magnitude of a drawn number (metres, pixels, seconds, px/m, radians): none comes near, and
#: a product of two stays far within the single precision of a replay page
MAX_MAGNITUDE = 1e9
#: the scenario settings a run log's meta must have (see :func:`~zoomvs.runlog.scenario_meta`)
META_KEYS = ("summary", "camera", "plant", "zoom", "X_goal", "f_goal", "points_W", "dt")
#: the most array data a run log may declare: the simulator's 2,000,000-step limit logs about 2 GB for an
#: arm (~1 kB per step), and a header must not make load_run allocate more than that
MAX_BYTES = 4 << 30
#: the longest meta text: a run's is a few kB
MAX_META_CHARS = 1 << 20
#: the relative round-off allowed between a logged time step and dt (t is k·dt)
TIME_RTOL = 1e-6
_REPR = reprlib.Repr()  # short reprs of untrusted JSON values in messages
_REPR.maxlevel, _REPR.maxlist, _REPR.maxdict, _REPR.maxstring, _REPR.maxother = 2, 4, 4, 40, 40
#: what reading a damaged archive can raise (zipfile and its decompressors, numpy's .npy reader)
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, lzma.LZMAError, EOFError, ValueError, OSError, NotImplementedError,
                RuntimeError)


def read_checked(path: Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays by name, meta) of a run log file, checked before any array is loaded: the meta settings,
    and every array's type, shape (consistent with the others) and size read from the archive's headers;
    then the drawn numbers (finite, within ±MAX_MAGNITUDE) and the time stamps (t = t₀ + k·dt). Raises
    :class:`~zoomvs.errors.RunLogError` naming the file and the problem."""
    _check_file(path)
    try:
        archive = zipfile.ZipFile(path)
    except OSError as exc:
        raise RunLogError(f"{path}: cannot read it ({exc.strerror})") from None
    except _READ_ERRORS:
        raise RunLogError(f"{path}: not a readable zoomvs run log (not an npz archive)") from None
    with archive:
        try:
            meta = _read_meta(path, archive)
            headers = {name: _header(path, archive, name) for name in SHAPES}
            _check_arrays(path, headers, meta)
            arrays = {name: _read(archive, name) for name in SHAPES}
        except _READ_ERRORS as exc:
            raise RunLogError(f"{path}: not a readable zoomvs run log (damaged: {_reason(exc)})") from None
    _check_values(path, arrays, meta)
    return arrays, meta


def _check_file(path: Path) -> None:
    if path.is_dir():
        raise RunLogError(f"{path}: is a folder, not a run log file")
    if not path.exists():
        raise RunLogError(f"{path}: no such file")
    if not path.is_file():
        raise RunLogError(f"{path}: not a regular file (a device, a pipe or a socket), not a run log")
    if path.stat().st_size == 0:
        raise RunLogError(f"{path}: the file is empty, not a run log")


def _header(path: Path, archive: zipfile.ZipFile, name: str) -> tuple[tuple[int, ...], np.dtype]:
    """(shape, dtype) of the array ``name`` from its .npy header, after checking that the member holds
    exactly the data the header declares (so that reading it allocates no more than is stored)."""
    member = f"{name}.npy"
    try:
        info = archive.getinfo(member)
    except KeyError:
        raise RunLogError(f"{path}: not a zoomvs run log (no {name!r} array)") from None
    with archive.open(info) as handle:
        try:
            readers = {(1, 0): npy.read_array_header_1_0, (2, 0): npy.read_array_header_2_0}
            shape, _, dtype = readers[npy.read_magic(handle)](handle)
        except (KeyError, ValueError, SyntaxError, RecursionError, tokenize.TokenError):  # not quoting numpy: its
            # messages suggest allow_pickle
            raise RunLogError(f"{path}: {member} is not a readable .npy array (damaged header)") from None
        data_size = info.file_size - handle.tell()
    if dtype.hasobject:
        raise RunLogError(f"{path}: {member} holds pickled Python objects; a run log holds numbers only")
    declared = math.prod(shape) * dtype.itemsize
    if declared != data_size:
        raise RunLogError(f"{path}: {member} declares shape {shape} of {dtype} ({_bytes(declared)}) "
                          f"but holds {_bytes(data_size)}")
    return shape, dtype


def _read(archive: zipfile.ZipFile, name: str) -> np.ndarray:
    with archive.open(f"{name}.npy") as handle:
        return npy.read_array(handle, allow_pickle=False)


def _read_meta(path: Path, archive: zipfile.ZipFile) -> dict[str, Any]:
    """The meta settings: one JSON object, of this format and version, with sane scenario values."""
    shape, dtype = _header(path, archive, "meta")
    if shape != () or dtype.kind != "U":
        raise RunLogError(f"{path}: meta must be one JSON text (it is an array of shape {shape}, {dtype})")
    if dtype.itemsize // 4 > MAX_META_CHARS:
        raise RunLogError(f"{path}: meta has {dtype.itemsize // 4:,} characters, more than the {MAX_META_CHARS:,} "
                          "a run log's settings may take")
    try:
        meta = json.loads(str(_read(archive, "meta")))
    except RecursionError:
        raise RunLogError(f"{path}: meta is not a run log's settings (JSON nested too deeply)") from None
    except ValueError as exc:
        raise RunLogError(f"{path}: meta is not valid JSON ({exc})") from None
    _check_meta(path, meta)
    return meta


def _check_meta(path: Path, meta: Any) -> None:
    if not isinstance(meta, dict):
        raise RunLogError(f"{path}: not a zoomvs run log (meta is a JSON {_json_type(meta)}, not an object)")
    if meta.get("format") != FORMAT:
        raise RunLogError(f"{path}: not a zoomvs run log (format {_short(meta.get('format'))})")
    if meta.get("version") != VERSION:
        raise RunLogError(f"{path}: run log version {_short(meta.get('version'))} is not supported "
                          f"(this zoomvs reads version {VERSION})")
    missing = [key for key in META_KEYS if key not in meta]
    if missing:
        raise RunLogError(f"{path}: run log meta lacks {', '.join(missing)}")
    for key in ("summary", "camera", "plant", "zoom"):
        if not isinstance(meta[key], dict):
            raise RunLogError(f"{path}: meta {key} must be a JSON object (got {_short(meta[key])})")
    _check_camera(path, meta["camera"])
    plant = meta["plant"]
    if plant.get("type") not in ("free-camera", "arm"):
        raise RunLogError(f"{path}: meta plant.type must be 'free-camera' or 'arm' (got {_short(plant.get('type'))})")
    if plant["type"] == "arm" and not isinstance(plant.get("robot"), str):
        raise RunLogError(f"{path}: meta plant.robot must name the robot of an arm (got {_short(plant.get('robot'))})")
    if not isinstance(plant.get("robot_file", ""), str):
        raise RunLogError(f"{path}: meta plant.robot_file must be a path (got {_short(plant['robot_file'])})")
    for key in ("delta_min", "delta_max"):
        if meta["zoom"].get(key) is not None:
            _numbers(path, f"zoom.{key}", meta["zoom"][key], ())
    _numbers(path, "X_goal", meta["X_goal"], (4, 4))
    _numbers(path, "points_W", meta["points_W"], ("n", 3))
    for key in ("f_goal", "dt"):
        if not _numbers(path, key, meta[key], ()) > 0:
            raise RunLogError(f"{path}: meta {key} must be positive (got {meta[key]!r})")


def _check_camera(path: Path, camera: dict[str, Any]) -> None:
    """The camera settings are ZoomCamera's fields, numbers that make a valid camera."""
    fields = [field.name for field in dataclasses.fields(ZoomCamera)]
    if sorted(camera) != sorted(fields):
        raise RunLogError(f"{path}: meta camera must have the keys {', '.join(fields)} (got {', '.join(camera) or 'none'})")
    values = {key: _numbers(path, f"camera.{key}", camera[key], (2,) if key == "f_range" else ()) for key in fields}
    try:
        ZoomCamera(**{key: tuple(value) if value.ndim else float(value) for key, value in values.items()})
    except ValueError as exc:
        raise RunLogError(f"{path}: meta {exc}") from None


def _numbers(path: Path, key: str, value: Any, shape: tuple[int | str, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape`` ("n": any length from 1) of finite numbers within
    ±MAX_MAGNITUDE."""
    try:
        array = np.array(value)
    except (ValueError, TypeError):  # ragged lists
        array = np.array(None)
    fits = array.ndim == len(shape) and all(dim == want or (want == "n" and dim > 0) for dim, want in zip(array.shape, shape))
    if not (array.dtype.kind in "iuf" and fits and (np.abs(array) <= MAX_MAGNITUDE).all()):
        what = "a finite number" if shape == () else f"finite numbers of shape {_shape(shape)}"
        raise RunLogError(f"{path}: meta {key} must be {what} within ±{MAX_MAGNITUDE:g} (got {_short(value)})")
    return array.astype(float)


def _check_arrays(path: Path, headers: dict[str, tuple[tuple[int, ...], np.dtype]], meta: dict[str, Any]) -> None:
    """Numbers (FINITE ones not boolean) of the shapes SHAPES gives, with one k, n, m, nq and nv, and at
    most MAX_BYTES in all."""
    wrong_type = [f"{name} holds {dtype}" for name, (_, dtype) in headers.items()
                  if dtype.kind not in ("iuf" if name in FINITE else "biuf")]
    if wrong_type:
        raise RunLogError(f"{path}: a run log holds numbers only ({'; '.join(wrong_type)})")
    total = sum(math.prod(shape) * dtype.itemsize for shape, dtype in headers.values())
    if total > MAX_BYTES:
        raise RunLogError(f"{path}: its arrays take {_bytes(total)}, more than the {_bytes(MAX_BYTES)} a run log may hold")
    sizes: dict[str, int] = {"n": len(meta["points_W"])}
    wrong_shape = []
    for name, pattern in SHAPES.items():
        got = headers[name][0]
        if len(got) == len(pattern):
            for symbol, dim in zip(pattern, got):
                if isinstance(symbol, str):
                    sizes.setdefault(symbol, dim)
        want = tuple(sizes.get(dim, dim) if isinstance(dim, str) else dim for dim in pattern)
        if got != want:
            wrong_shape.append(f"{name} has shape {_shape(got)}, expected {_shape(want)}")
    if wrong_shape:
        raise RunLogError(f"{path}: inconsistent run log ({'; '.join(wrong_shape)})")
    if sizes["k"] == 0:
        raise RunLogError(f"{path}: the run log has no steps")
    if meta["plant"]["type"] == "arm" and sizes["nq"] == 0:
        raise RunLogError(f"{path}: an arm run log without joint positions (q has shape {_shape(headers['q'][0])})")


def _check_values(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Finite poses, focal lengths, joints and desired pixels; positive f; t = t₀ + k·dt."""
    for name in FINITE:
        array = arrays[name]
        bad = np.flatnonzero(~(np.abs(array) <= MAX_MAGNITUDE).all(axis=tuple(range(1, array.ndim))))  # NaN too
        if bad.size:
            where = f"{'row' if name == 'p_star' else 'step'} {bad[0]}"
            raise RunLogError(f"{path}: {name} at {where} is not a finite number within ±{MAX_MAGNITUDE:g}")
    bad = np.flatnonzero(arrays["f"] <= 0)
    if bad.size:
        raise RunLogError(f"{path}: f must be positive (f = {arrays['f'][bad[0]]:g} m at step {bad[0]})")
    t, dt = arrays["t"], float(meta["dt"])
    steps = np.diff(t)
    wrong = np.flatnonzero(np.abs(steps - dt) > TIME_RTOL * dt)
    if wrong.size:
        k = int(wrong[0]) + 1
        if steps[k - 1] <= 0:
            raise RunLogError(f"{path}: t does not increase at step {k} ({t[k - 1]:g} s, then {t[k]:g} s)")
        raise RunLogError(f"{path}: t advances by {steps[k - 1]:g} s at step {k}, not by the log's dt = {dt:g} s")


def _reason(exc: Exception) -> str:
    """What went wrong reading a damaged archive, in words."""
    if isinstance(exc, OSError) and exc.strerror:
        return exc.strerror
    return " ".join(str(exc).split()) or "its data ends too early"  # one line


def _shape(shape: tuple[int | str, ...]) -> str:
    return f"({', '.join(map(str, shape))}{',' if len(shape) == 1 else ''})"


def _bytes(count: int) -> str:
    return f"{count / 2**30:.3g} GiB" if count >= 2**30 else f"{count:,} bytes"


def _short(value: Any) -> str:
    """A short repr of a JSON value, however deep or long."""
    return _REPR.repr(value)


def _json_type(value: Any) -> str:
    names = {list: "array", str: "string", bool: "boolean", int: "number", float: "number", type(None): "null"}
    return names.get(type(value), type(value).__name__)
