"""Hostile run logs and replay options, each tried as a user would through the ``zoomvs`` command: one
line naming the file and the problem, exit status 2, no traceback, no file left behind or changed.

The logs are crafted from one real one (paper simulation 2 cut to 1 s: 101 steps, 12 points)."""

from __future__ import annotations

import json
import os
import sys
import zipfile
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np
import numpy.lib.format as npy
import pytest

from zoomvs import runlog_checks
from zoomvs.config import load_experiment
from zoomvs.metrics import summarize
from zoomvs.errors import RunLogError
from zoomvs.runlog import load_run, save_run
from zoomvs.runlog import RunLog
from zoomvs.simulation import simulate

from hostile import refused

pytestmark = pytest.mark.slow  # each input runs the zoomvs command in a subprocess

LOG, PAGE = "log.npz", "page.html"
REPLAY = ["replay", LOG, "--html", PAGE]
Arrays = dict[str, np.ndarray]


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A real run log: paper simulation 2 for 1 s."""
    experiment = load_experiment("paper-sim2")
    experiment.scenario.t_max = 1.0
    run = simulate(experiment.scenario)
    return save_run(tmp_path_factory.mktemp("good") / LOG, run, summarize(run))


# --- crafting ------------------------------------------------------------------------------------------

def _arrays(good: Path) -> Arrays:
    with np.load(good) as data:
        return {name: data[name] for name in data.files}


def _meta(good: Path) -> dict[str, Any]:
    return json.loads(str(_arrays(good)["meta"]))


def _save(folder: Path, arrays: Arrays) -> None:
    np.savez_compressed(folder / LOG, **arrays)


def changed(**arrays: Any) -> Callable[[Path, Path], None]:
    """The good log with some arrays replaced (a function of the good array where given one)."""
    def craft(folder: Path, good: Path) -> None:
        original = _arrays(good)
        _save(folder, {**original, **{name: value(original[name]) if callable(value) else value
                                      for name, value in arrays.items()}})
    return craft


def with_meta(edit: Callable[[dict[str, Any]], Any]) -> Callable[[Path, Path], None]:
    """The good log with its meta settings edited (``edit`` changes the dict, or returns a new value)."""
    def craft(folder: Path, good: Path) -> None:
        meta = _meta(good)
        meta = edit(meta) or meta
        _save(folder, {**_arrays(good), "meta": np.array(json.dumps(meta))})
    return craft


def with_meta_text(text: str) -> Callable[[Path, Path], None]:
    return lambda folder, good: _save(folder, {**_arrays(good), "meta": np.array(text)})


def huge_header(folder: Path, good: Path) -> None:
    """t.npy's header declares 10¹² float64 (7.3 TiB) in front of the 101 stored ones."""
    arrays = _arrays(good)
    with zipfile.ZipFile(folder / LOG, "w", zipfile.ZIP_DEFLATED) as archive:
        for name, array in arrays.items():
            with archive.open(f"{name}.npy", "w") as handle:
                if name == "t":
                    npy.write_array_header_1_0(handle, {"shape": (10**12,), "fortran_order": False, "descr": "<f8"})
                    handle.write(array.tobytes())
                else:
                    npy.write_array(handle, array)


def pickled_t(folder: Path, good: Path) -> None:
    np.savez(folder / LOG, **{**_arrays(good), "t": np.array([0.0, "x"], dtype=object)})


def truncated(folder: Path, good: Path) -> None:
    data = good.read_bytes()
    (folder / LOG).write_bytes(data[: len(data) // 2])


def long_run(folder: Path, good: Path) -> None:
    """A consistent log of 3,000 s (dt scaled by 3,000): 75,001 frames at 25 fps."""
    arrays = _arrays(good)
    meta = json.loads(str(arrays["meta"]))
    meta["dt"] *= 3000
    _save(folder, {**arrays, "t": arrays["t"] * 3000, "meta": np.array(json.dumps(meta))})


def _shorter(array: np.ndarray) -> np.ndarray:
    return array[:50]


def _t_nan(t: np.ndarray) -> np.ndarray:
    return np.where(np.arange(len(t)) == 50, np.nan, t)


def _t_back(t: np.ndarray) -> np.ndarray:
    return np.where(np.arange(len(t)) == 51, t[50] - 0.5, t)


def _X_inf(X: np.ndarray) -> np.ndarray:
    X = X.copy()
    X[10, 0, 3] = np.inf
    return X


def _no_meta(folder: Path, good: Path) -> None:
    _save(folder, {name: value for name, value in _arrays(good).items() if name != "meta"})


def _bytes(data: bytes) -> Callable[[Path, Path], None]:
    return lambda folder, good: (folder / LOG).write_bytes(data)


def _nothing(folder: Path, good: Path) -> None:
    pass


def _folder(folder: Path, good: Path) -> None:
    (folder / LOG).mkdir()
    (folder / LOG / "x").write_text("a file in it")


def _drop(key: str) -> Callable[[dict[str, Any]], None]:
    return lambda meta: meta.pop(key) and None


def _set(key: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(meta: dict[str, Any]) -> None:
        *parents, last = key.split(".")
        target = meta
        for part in parents:
            target = target[part]
        target[last] = value
    return edit


#: id -> (how to make log.npz in the folder from the good log, the message expected)
LOGS = {
    "no such file": (_nothing, "log.npz: no such file"),
    "a folder": (_folder, "log.npz: is a folder, not a run log file"),
    "empty file": (_bytes(b""), "log.npz: the file is empty, not a run log"),
    "random bytes": (_bytes(np.random.default_rng(0).bytes(4096)), "log.npz: not a readable zoomvs run log (not an npz archive)"),
    "truncated": (truncated, "log.npz: not a readable zoomvs run log (not an npz archive)"),
    "a zip without meta": (_no_meta, "log.npz: not a zoomvs run log (no 'meta' array)"),
    "meta a JSON list": (with_meta_text("[1, 2, 3]"), "log.npz: not a zoomvs run log (meta is a JSON array, not an object)"),
    "meta nested 100,000 deep": (with_meta_text("[" * 100_000 + "]" * 100_000), "log.npz: meta is not a run log's settings (JSON nested too deeply)"),
    "meta not JSON": (with_meta_text("{format: zoomvs"), "log.npz: meta is not valid JSON (Expecting property name"),
    "meta numbers": (changed(meta=np.zeros(3)), "log.npz: meta must be one JSON text (it is an array of shape (3,), float64)"),
    "meta of 2 million characters": (with_meta_text(" " * 2_000_000 + "{}"),
                                     "log.npz: meta has 2,000,002 characters, more than the 1,048,576 a run log's settings may take"),
    "another format": (with_meta(_set("format", "other")), "log.npz: not a zoomvs run log (format 'other')"),
    "future version": (with_meta(_set("version", 99)), "log.npz: run log version 99 is not supported (this zoomvs reads version 2)"),
    "meta without points": (with_meta(_drop("points_W")), "log.npz: run log meta lacks points_W"),
    "camera ku a string": (with_meta(_set("camera.ku", "fast")), "log.npz: meta camera.ku must be a finite number within ±1e+09 (got 'fast')"),
    "camera ku negative": (with_meta(_set("camera.ku", -1.0)), "log.npz: meta camera: ku and kv must be positive (got ku=-1.0"),
    "camera key unknown": (with_meta(_set("camera.zoom", 2.0)), "log.npz: meta camera must have the keys ku, kv, u0, v0, theta"),
    "plant a list": (with_meta(_set("plant", [1])), "log.npz: meta plant must be a JSON object (got [1])"),
    "plant type unknown": (with_meta(_set("plant.type", "boat")), "log.npz: meta plant.type must be 'free-camera' or 'arm' (got 'boat')"),
    "goal not 4x4": (with_meta(_set("X_goal", [[1, 0], [0, 1]])), "log.npz: meta X_goal must be finite numbers of shape (4, 4)"),
    "points nested deep": (with_meta(_set("points_W", [[[[[[1.0]]]]]])), "log.npz: meta points_W must be finite numbers of shape (n, 3) within ±1e+09 (got [[[...]]])"),
    "dt zero": (with_meta(_set("dt", 0)), "log.npz: meta dt must be positive (got 0)"),
    "dt nan": (with_meta(_set("dt", float("nan"))), "log.npz: meta dt must be a finite number within ±1e+09 (got nan)"),
    "t strings": (changed(t=lambda t: t.astype(str)), "log.npz: a run log holds numbers only (t holds <U"),
    "t pickled objects": (pickled_t, "log.npz: t.npy holds pickled Python objects; a run log holds numbers only"),
    "t nan": (changed(t=_t_nan), "log.npz: t at step 50 is not a finite number within ±1e+09"),
    "t goes back": (changed(t=_t_back), "log.npz: t does not increase at step 51 (0.5 s, then 0 s)"),
    "t times 1e9": (changed(t=lambda t: t * 1e9), "log.npz: t advances by 1e+07 s at step 1, not by the log's dt = 0.01 s"),
    "X_WC inf": (changed(X_WC=_X_inf), "log.npz: X_WC at step 10 is not a finite number within ±1e+09"),
    "f shorter": (changed(f=_shorter), "log.npz: inconsistent run log (f has shape (50,), expected (101,))"),
    "p of 3 columns": (changed(p=lambda p: np.zeros((101, 12, 3))), "log.npz: inconsistent run log (p has shape (101, 12, 3), expected (101, 12, 2))"),
    "p_star of 11 points": (changed(p_star=lambda p: p[:11]), "log.npz: inconsistent run log (p_star has shape (11, 2), expected (12, 2))"),
    "no steps": (changed(**{name: (lambda a: a[:0]) for name in runlog_checks.SHAPES if name != "p_star"}), "log.npz: the run log has no steps"),
    "header of 7 TiB": (huge_header, "log.npz: t.npy declares shape (1000000000000,) of float64 (7.45e+03 GiB) but holds 808 bytes"),
    "3,000 s at 25 fps": (long_run, "replay: 3000 s at 25 fps is 75,001 frames, more than 50,000; lower --fps to 16.5 or less"),
}


# --- options ---------------------------------------------------------------------------------------------

def _good_log(folder: Path, good: Path) -> None:
    (folder / LOG).write_bytes(good.read_bytes())


def _a_file(folder: Path, good: Path) -> None:
    _good_log(folder, good)
    (folder / "afile").write_text("")


def _a_folder(folder: Path, good: Path) -> None:
    _good_log(folder, good)
    (folder / "sub").mkdir()
    (folder / "sub" / "x").write_text("")


FPS = "replay: --fps must be a number of frames per second of simulated time in (0, 200]"
RUN = ["run", "paper-sim2", "--no-figures", "--quiet"]
#: id -> (files to make, the command's arguments, the message expected)
OPTIONS = {
    "fps 1e9": (_good_log, [*REPLAY, "--fps", "1e9"], f"{FPS} (got 1e+09)"),
    "fps nan": (_good_log, [*REPLAY, "--fps", "nan"], f"{FPS} (got nan)"),
    "fps inf": (_good_log, [*REPLAY, "--fps", "inf"], f"{FPS} (got inf)"),
    "fps 0": (_good_log, [*REPLAY, "--fps", "0"], f"{FPS} (got 0)"),
    "fps -5": (_good_log, [*REPLAY, "--fps=-5"], f"{FPS} (got -5)"),
    "a device as the log": (_nothing, ["replay", "/dev/zero", "--html", PAGE],
                            "/dev/zero: not a regular file (a device, a pipe or a socket), not a run log"),
    "live fps 1e9": (_good_log, ["replay", LOG, "--fps", "1e9"], f"{FPS} (got 1e+09)"),
    "live bad log": (changed(t=_t_nan), ["replay", LOG], "log.npz: t at step 50 is not a finite number within ±1e+09"),
    "html under a file": (_a_file, ["replay", LOG, "--html", "afile/page.html"],
                          "--html afile/page.html: cannot write the replay page there (afile: not a folder)"),
    "html a folder": (_a_folder, ["replay", LOG, "--html", "sub"], "--html sub: cannot write the replay page there (sub: it is a folder)"),
    "html in /proc": (_good_log, ["replay", LOG, "--html", "/proc/1/x.html"],
                      "--html /proc/1/x.html: cannot write the replay page there (/proc/1: "),
    "html is the log": (_good_log, ["replay", LOG, "--html", LOG], "--html log.npz: that is the run log itself, which the page would replace"),
    "run replay under a file": (_a_file, [*RUN, "--replay", "afile/sub.html"],
                                "--replay afile/sub.html: cannot write the replay page there (afile: not a folder)"),
    "run replay in /proc": (_nothing, [*RUN, "--replay", "/proc/1/x.html"], "--replay /proc/1/x.html: cannot write the replay page there (/proc/1: "),
    "run replay a folder": (_a_folder, [*RUN, "--replay", "sub"], "--replay sub: cannot write the replay page there (sub: it is a folder)"),
    "run speed nan": (_nothing, [*RUN, "--view", "--speed", "nan"], "--speed must be a finite number ≥ 0 (× real time; 0: as fast as possible), got nan"),
    "run speed inf": (_nothing, [*RUN, "--view", "--speed", "inf"], "--speed must be a finite number ≥ 0 (× real time; 0: as fast as possible), got inf"),
    "run speed -1": (_nothing, [*RUN, "--speed=-1"], "--speed must be a finite number ≥ 0 (× real time; 0: as fast as possible), got -1"),
}

CASES = {**{name: (craft, REPLAY, message) for name, (craft, message) in LOGS.items()}, **OPTIONS}


@pytest.fixture(scope="module")
def refusals(good, tmp_path_factory) -> Iterator[dict[str, Future]]:
    """Every case started at once on all cores, each in a folder of its own: id -> the future of
    :func:`hostile.refused` (its error line, or the assertion that failed)."""
    def attempt(craft: Callable[[Path, Path], None], args: list[str], message: str) -> str:
        folder = tmp_path_factory.mktemp("case")
        craft(folder, good)
        err = refused(args, folder, message)
        assert not (folder / "runs").exists(), "the run's output folder was made"
        return err

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as executor:
        yield {name: executor.submit(attempt, *case) for name, case in CASES.items()}


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the /proc cases need Linux")
@pytest.mark.parametrize("name", CASES)
def test_hostile_input_is_refused(refusals, name):
    assert "allow_pickle" not in refusals[name].result()


# --- in-process -------------------------------------------------------------------------------------------

def test_the_shapes_cover_every_run_log_array():
    assert set(runlog_checks.SHAPES) == set(RunLog.__dataclass_fields__) | {"p_star"}


def test_a_log_larger_than_the_limit_is_refused_before_loading(good, monkeypatch):
    monkeypatch.setattr(runlog_checks, "MAX_BYTES", 10_000)
    with pytest.raises(RunLogError, match=r"its arrays take [\d,]+ bytes, more than the 10,000 bytes a run log may hold"):
        load_run(good)


def test_the_help_states_the_replay_bounds(capsys):
    from zoomvs.cli import build_parser
    from zoomvs.replay import MAX_FPS, MAX_FRAMES

    with pytest.raises(SystemExit):
        build_parser().parse_args(["replay", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"in (0, {MAX_FPS:g}]" in text and f"at most {MAX_FRAMES:,} frames" in text
