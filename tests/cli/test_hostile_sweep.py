"""Hostile inputs of the sweep command, each tried as a user would through ``zoomvs sweep``: one line naming
the problem, exit status 2, no traceback, no file written or changed; and a store is resumed only by the
definition that wrote it (the sweep file, its base experiment's extends chain, the robot file, zoomvs's version)."""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest

from zoomvs.cli import main
from zoomvs.robot import robot_path
from zoomvs.sweep.definition import _version

from hostile import refused

pytestmark = pytest.mark.slow  # each input runs the zoomvs command in a subprocess

LATIN1 = "# caf\xe9\n".encode("latin-1")  #: a byte sequence that is not UTF-8

SWEEP = """base = "paper-sim2"
[factors]
depth = ["fixed"]
[starts]
count = 1
seed = 0
rotvec_min = [0.0, 0.0, -0.5]
rotvec_max = [0.0, 0.0, 0.5]
position_min = [0.3, 0.0, -0.2]
position_max = [0.9, 0.5, 0.1]
f_mm = [12.0, 16.0]
[run]
t_max = 0.2
"""
NAMED = """base = "paper-sim2"
[factors]
depth = ["fixed"]
[run]
t_max = 0.2
[[start]]
name = "yaw"
rotvec = [0.0, 0.0, 0.5]
goal_position_in_camera = [0.3, 0.0, -0.2]
f_mm = 12.0
"""  #: a sweep of one named start
PARENT = 'extends = "paper-sim2"\n[zoom]\nrho_out = 0.5\n'  #: p.toml
BASE = 'extends = "p.toml"\n[controller]\ngain = 0.3\n'  #: b.toml, a base experiment on p.toml


def _sweep(old: str, new: str) -> str:
    """The sweep file with ``old`` replaced by ``new``."""
    assert old in SWEEP
    return SWEEP.replace(old, new)


def _named(old: str, new: str) -> str:
    """The named-start sweep file with ``old`` replaced by ``new``."""
    assert old in NAMED
    return NAMED.replace(old, new)


NO_DISTRIBUTED = pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="needs dask.distributed")

#: id -> (files to write: name -> TOML text, extra arguments, the message expected); the command is
#: ``zoomvs sweep s.toml --out out ARGS`` in the folder of the files
CASES = {
    # the base experiment
    "base nosuch": ({"s.toml": _sweep('"paper-sim2"', '"nosuch"')}, [],
                    "s.toml: base = 'nosuch': unknown experiment 'nosuch'; known: panda-camera, panda-occlusion,"),
    "base file missing": ({"s.toml": _sweep('"paper-sim2"', '"b.toml"')}, [],
                          "s.toml: base = 'b.toml': experiment file b.toml does not exist"),
    "base not a string": ({"s.toml": _sweep('"paper-sim2"', "3")}, [], "s.toml: base must be a string (got 3)"),
    "base with a bad key": ({"s.toml": _sweep('"paper-sim2"', '"b.toml"'),
                             "b.toml": 'extends = "paper-sim2"\n[controller]\ngian = 0.3\n'}, [],
                            "s.toml: base = 'b.toml': b.toml: unknown key 'controller.gian'; allowed in [controller]: law, gain,"),
    "base not UTF-8": ({"s.toml": _sweep('"paper-sim2"', '"b.toml"'), "b.toml": LATIN1 + b'extends = "paper-sim2"\n'}, [],
                       "s.toml: base = 'b.toml': b.toml: not UTF-8 text (byte 0xe9 at offset 5); TOML files are UTF-8"),
    "base parent not UTF-8": ({"s.toml": _sweep('"paper-sim2"', '"b.toml"'), "b.toml": BASE,
                               "p.toml": LATIN1 + PARENT.encode()}, [],
                              "s.toml: base = 'b.toml': p.toml: not UTF-8 text (byte 0xe9 at offset 5)"),
    "base extends itself": ({"s.toml": _sweep('"paper-sim2"', '"b.toml"'), "b.toml": 'extends = "b.toml"\n'}, [],
                            "s.toml: base = 'b.toml': b.toml: 'extends' makes a cycle (b.toml -> b.toml)"),
    "a variant that does not build": ({"s.toml": _sweep('depth = ["fixed"]', 'depth = ["fixed"]\nskew = [0.0, 90.0]')}, [],
                                      "s.toml: variant depth=fixed,skew=90.0: "),
    # the sweep file
    "sweep not UTF-8": ({"s.toml": LATIN1 + SWEEP.encode()}, [], "s.toml: not UTF-8 text (byte 0xe9 at offset 5); TOML files are UTF-8"),
    "sweep not TOML": ({"s.toml": SWEEP + "[starts\n"}, [], "s.toml: not valid TOML"),
    "sweep is a directory": ({"s.toml/x": ""}, [], "sweep file s.toml is a directory, not a TOML file"),
    # factors
    "factor value a list": ({"s.toml": _sweep('depth = ["fixed"]', "visibility = [[true]]")}, [],
                            "s.toml: factors.visibility: value [True] does not exist; allowed: true, false"),
    "factor value a table": ({"s.toml": _sweep('depth = ["fixed"]', "visibility = [{a = 1}]")}, [],
                             "s.toml: factors.visibility: value {'a': 1} does not exist; allowed: true, false"),
    "factor a table": ({"s.toml": _sweep('depth = ["fixed"]', "visibility = {a = 1}")}, [],
                       "s.toml: factors.visibility must be a non-empty list of values"),
    "boolean factor given 1": ({"s.toml": _sweep('depth = ["fixed"]', "joint_limits = [1]")}, [],
                               "s.toml: factors.joint_limits: value 1 does not exist; allowed: true, false"),
    "mixed types": ({"s.toml": _sweep('depth = ["fixed"]', 'depth = ["fixed", 1]')}, [],
                    "s.toml: factors.depth: value 1 does not exist; allowed: fixed, adaptive, true"),
    "numeric factor given a string": ({"s.toml": _sweep('depth = ["fixed"]', 'pixel_noise = [0.0, "0.5"]')}, [],
                                      "s.toml: factors.pixel_noise: value must be a number (got '0.5')"),
    "numeric factor nan": ({"s.toml": _sweep('depth = ["fixed"]', "skew = [nan]")}, [],
                           "s.toml: factors.skew: value must be a finite number (got nan)"),
    "numeric factor inf": ({"s.toml": _sweep('depth = ["fixed"]', "quantization = [inf]")}, [],
                           "s.toml: factors.quantization: value must be a finite number (got inf)"),
    "a value twice": ({"s.toml": _sweep('depth = ["fixed"]', 'depth = ["fixed", "fixed"]')}, [],
                      "s.toml: factors.depth: value fixed is given twice"),
    "unknown factor": ({"s.toml": _sweep('depth = ["fixed"]', 'colour = ["red"]')}, [],
                       "s.toml: unknown key 'factors.colour'; allowed in [factors]: base, controller, zoom,"),
    # starts
    "seed -1": ({"s.toml": _sweep("seed = 0", "seed = -1")}, [], "s.toml: starts.seed must be a non-negative integer (got -1)"),
    "count 0": ({"s.toml": _sweep("count = 1", "count = 0")}, [], "s.toml: starts.count must be from 1 to 100000 (got 0)"),
    "count 1e12": ({"s.toml": _sweep("count = 1", "count = 1000000000000")}, [],
                   "s.toml: starts.count must be from 1 to 100000 (got 1000000000000)"),
    "--starts 0": ({"s.toml": SWEEP}, ["--starts", "0"], "argument --starts: must be at least 1 (got 0)"),
    "--starts -3": ({"s.toml": SWEEP}, ["--starts", "-3"], "argument --starts: must be at least 1 (got -3)"),
    "--starts 1e6": ({"s.toml": SWEEP}, ["--starts", "1000000"], "--starts must be from 1 to 100000 (got 1000000)"),
    "rotvec nan": ({"s.toml": _sweep("rotvec_min = [0.0,", "rotvec_min = [nan,")}, [],
                   "s.toml: starts.rotvec_min must be finite numbers (got [nan, 0.0, -0.5])"),
    "position inf": ({"s.toml": _sweep("position_max = [0.9,", "position_max = [inf,")}, [],
                     "s.toml: starts.position_max must be finite numbers (got [inf, 0.5, 0.1])"),
    "position range overflows": ({"s.toml": _sweep("position_min = [0.3,", "position_min = [-1.7e308,")
                                  .replace("position_max = [0.9,", "position_max = [1.7e308,")}, [],
                                 "s.toml: the start distribution cannot be sampled: starts.position_max - starts.position_min overflows"),
    "f_mm outside the lens": ({"s.toml": _sweep("f_mm = [12.0, 16.0]", "f_mm = [40.0, 60.0]")}, [],
                              "s.toml: starts.f_mm = [40.0, 60.0] mm is outside the lens range of the base experiment paper-sim2 ([5, 50] mm)"),
    "run key nan": ({"s.toml": _sweep("t_max = 0.2", "t_max = nan")}, [], "s.toml: run.t_max must be a finite number (got nan)"),
    # named starts ([[start]])
    "named and drawn starts": ({"s.toml": NAMED + SWEEP[SWEEP.index("[starts]"):SWEEP.index("[run]")]}, [],
                               "s.toml: give the starts either as [starts] (a seeded distribution) or as [[start]] "
                               "entries (named starts), not both"),
    "no starts": ({"s.toml": NAMED[:NAMED.index("[[start]]")]}, [],
                  "s.toml: give the starts either as [starts] (a seeded distribution) or as [[start]] entries "
                  "(named starts), found neither"),
    "start a number": ({"s.toml": "start = 3\n" + NAMED[:NAMED.index("[[start]]")]}, [],
                       "s.toml: start must be a list of [[start]] tables (name, rotvec, goal_position_in_camera, f_mm, bases)"),
    "start a table": ({"s.toml": NAMED.replace("[[start]]", "[start]")}, [], "s.toml: start must be a list of [[start]] tables"),
    "named start unknown key": ({"s.toml": _named('name = "yaw"', 'name = "yaw"\ncolour = "red"')}, [],
                                "s.toml: unknown key 'start[1].colour'; allowed in [[start]]: name, rotvec, "
                                "goal_position_in_camera, f_mm, bases"),
    "named start rotvec a string": ({"s.toml": _named("rotvec = [0.0, 0.0, 0.5]", 'rotvec = "yaw"')}, [],
                                    "s.toml: start[1].rotvec must be 3 numbers (got 'yaw')"),
    "named start position nan": ({"s.toml": _named("[0.3, 0.0, -0.2]", "[nan, 0.0, -0.2]")}, [],
                                 "s.toml: start[1].goal_position_in_camera must be finite numbers (got [nan, 0.0, -0.2])"),
    "named start f_mm missing": ({"s.toml": _named("f_mm = 12.0\n", "")}, [], "s.toml: missing key 'start[1].f_mm'"),
    "named start f_mm negative": ({"s.toml": _named("f_mm = 12.0", "f_mm = -12.0")}, [],
                                  "s.toml: start[1].f_mm must be positive (got -12.0)"),
    "named start without a name": ({"s.toml": _named('name = "yaw"\n', "")}, [], "s.toml: missing key 'start[1].name'"),
    "named start name a number": ({"s.toml": _named('name = "yaw"', "name = 1")}, [], "s.toml: start[1].name must be a string (got 1)"),
    "named start name empty": ({"s.toml": _named('name = "yaw"', 'name = " "')}, [], "s.toml: start[1].name must not be empty"),
    "named start twice": ({"s.toml": NAMED + NAMED[NAMED.index("[[start]]"):]}, [], "s.toml: start[2].name = 'yaw' is given twice"),
    "named start f_mm outside the lens": ({"s.toml": _named("f_mm = 12.0", "f_mm = 60.0")}, [],
                                          "s.toml: start[1] ('yaw') on base paper-sim2: "),
    "named start f_mm outside the lens, the base's words": ({"s.toml": _named("f_mm = 12.0", "f_mm = 60.0")}, [],
                                                            "paper-sim2.toml: start.f_mm = 60 mm is outside the lens range [5, 50] mm"),
    "named start out of reach": ({"s.toml": _named('"paper-sim2"', '"panda-qp"').replace("[0.3, 0.0, -0.2]", "[0.0, 0.0, 2.0]")}, [],
                                 "panda-qp.toml: [start]: the start camera pose is not reachable by panda within its joint limits"),
    "named start out of reach, the way out": ({"s.toml": _named('"paper-sim2"', '"panda-qp"').replace("[0.3, 0.0, -0.2]", "[0.0, 0.0, 2.0]")}, [],
                                              "give start[1] bases without 'panda-qp'"),
    "named start on another base": ({"s.toml": _named("f_mm = 12.0", 'f_mm = 12.0\nbases = ["panda-qp"]')}, [],
                                    "s.toml: start[1].bases: 'panda-qp' is not a base of this sweep (paper-sim2)"),
    "named start on no base": ({"s.toml": _named("f_mm = 12.0", "f_mm = 12.0\nbases = []")}, [],
                               "s.toml: start[1].bases must name at least one base (leave it out for every base)"),
    "--starts with named starts": ({"s.toml": NAMED}, ["--starts", "2"],
                                   "--starts draws starts from a [starts] distribution; s.toml lists named starts ([[start]])"),
    # the base as a factor, and the sweep's experiment sections
    "base and factor base": ({"s.toml": _named('depth = ["fixed"]', 'base = ["paper-sim2"]')}, [],
                             "s.toml: give the base experiment either as base = NAME or as the factor factors.base = "
                             "[NAME, ...], not both"),
    "no base": ({"s.toml": _named('base = "paper-sim2"\n', "")}, [],
                "s.toml: give the base experiment either as base = NAME or as the factor factors.base = [NAME, ...], found neither"),
    "factor base a number": ({"s.toml": _named('base = "paper-sim2"\n', "").replace('depth = ["fixed"]', "base = [3]")}, [],
                             "s.toml: factors.base: value must be a string (got 3)"),
    "factor base nosuch": ({"s.toml": _named('base = "paper-sim2"\n', "").replace('depth = ["fixed"]', 'base = ["paper-sim2", "nosuch"]')},
                           [], "s.toml: base = 'nosuch': unknown experiment 'nosuch'"),
    "factor base twice": ({"s.toml": _named('base = "paper-sim2"\n', "").replace('depth = ["fixed"]', 'base = ["paper-sim2", "paper-sim2"]')},
                          [], "s.toml: factors.base: value paper-sim2 is given twice"),
    "plant dofs 5": ({"s.toml": NAMED + "[plant]\ndofs = 5\n"}, [], "s.toml: plant.dofs must be one of 4, 6 (got 5)"),
    "controller gain nan": ({"s.toml": NAMED + "[controller]\ngain = nan\n"}, [], "s.toml: controller.gain"),
    "sweep section unknown key": ({"s.toml": NAMED + "[controller]\ngian = 0.3\n"}, [],
                                  "s.toml: unknown key 'controller.gian'; allowed in [controller]: law, gain,"),
    "sweep section scene": ({"s.toml": NAMED + "[scene]\nscale = 2.0\n"}, [], "s.toml: unknown section [scene]; allowed: factors,"),
    # options
    "--workers -1": ({"s.toml": SWEEP}, ["--workers", "-1"], "--workers must be 0 (all cores) or a number of processes (got -1)"),
    "--workers abc": ({"s.toml": SWEEP}, ["--workers", "abc"], "argument --workers: invalid int value: 'abc'"),
    "--scheduler garbage": ({"s.toml": SWEEP}, ["--scheduler", "garbage://x"],
                            "--scheduler garbage://x: not a usable Dask scheduler address (unknown address scheme 'garbage'"),
    "--out under a file": ({"s.toml": SWEEP, "afile": ""}, ["--out", "afile/sub"],
                           "cannot create the output folder afile/sub/s: Not a directory; choose another --out"),
    "--out in /proc": ({"s.toml": SWEEP}, ["--out", "/proc/1/x"], "cannot create the output folder /proc/1/x/s: "),
    # the results store
    "store of garbage": ({"s.toml": SWEEP, "out/s/results.jsonl": "hello\n"}, [],
                         "out/s/results.jsonl is not a zoomvs sweep results store; remove it or choose another --out"),
    "store header a list": ({"s.toml": SWEEP, "out/s/results.jsonl": "[1, 2]\n"}, [],
                            "out/s/results.jsonl is not a zoomvs sweep results store"),
    "store not UTF-8": ({"s.toml": SWEEP, "out/s/results.jsonl": LATIN1}, [],
                        "out/s/results.jsonl is not a zoomvs sweep results store"),
    "store a directory": ({"s.toml": SWEEP, "out/s/results.jsonl/x": ""}, [],
                          "out/s/results.jsonl cannot be read (Is a directory); remove it or choose another --out"),
    "store of an older zoomvs": ({"s.toml": SWEEP, "out/s/results.jsonl": '{"digest": "0123456789abcdef", "sweep": "s"}\n'}, [],
                                 "out/s/results.jsonl was written by an older zoomvs, which did not record the files of its "
                                 "definition; refusing to mix results: delete out/s/results.jsonl (or use --out DIR) to start fresh"),
}
MARKS = {"--scheduler garbage": NO_DISTRIBUTED}


def _write(folder: Path, files: dict[str, str | bytes]) -> None:
    for name, text in files.items():
        path = folder / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(text if isinstance(text, bytes) else text.encode())


@pytest.mark.parametrize("files, args, message", [pytest.param(*case, id=name, marks=MARKS.get(name, ()))
                                                  for name, case in CASES.items()])
def test_a_bad_sweep_is_refused(tmp_path, files, args, message):
    _write(tmp_path, files)
    refused(["sweep", "s.toml", "--out", "out", "--workers", "1", *args], tmp_path, message)


# ---------------------------------------------------------------- resuming a store: only its own definition
@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A folder with a finished one-run sweep: s.toml on b.toml, which extends p.toml, which extends the
    shipped paper-sim2; its store in out/s/."""
    folder = tmp_path_factory.mktemp("finished")
    _write(folder, {"s.toml": _sweep('"paper-sim2"', '"b.toml"'), "b.toml": BASE, "p.toml": PARENT})
    _run(folder)
    return folder


def _run(folder: Path) -> None:
    """``zoomvs sweep s.toml`` in ``folder``, in this process."""
    with pytest.MonkeyPatch.context() as patch:
        patch.chdir(folder)
        assert main(["sweep", "s.toml", "--out", "out", "--workers", "1", "--quiet"]) == 0


def _replace(path: Path, old: str, new: str) -> None:
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))


def test_a_store_is_resumed_when_nothing_changed(finished, tmp_path):
    folder = shutil.copytree(finished, tmp_path / "f")
    store = folder / "out" / "s" / "results.jsonl"
    before = store.read_bytes()
    header = json.loads(before.splitlines()[0])
    assert header["version"] == _version()
    assert [name for name, _ in header["files"]] == ["s.toml", "b.toml", "p.toml", "experiments/paper-sim2.toml",
                                                     "experiments/paper-sim1.toml"]
    _run(folder)
    assert store.read_bytes() == before  # nothing recomputed, nothing added


@pytest.mark.parametrize("edit, old, new, message", [
    ("b.toml", "gain = 0.3", "gain = 3.0", "out/s/results.jsonl was written with another version of b.toml; refusing to mix results"),
    ("p.toml", "rho_out = 0.5", "rho_out = 0.6", "out/s/results.jsonl was written with another version of p.toml; refusing"),
    ("s.toml", "seed = 0", "seed = 1", "out/s/results.jsonl was written with another version of s.toml; refusing"),
    ("out/s/results.jsonl", f'"version": "{_version()}"', '"version": "0.0.1"',
     f"out/s/results.jsonl was written by zoomvs 0.0.1 (this is zoomvs {_version()}); refusing to mix results"),
], ids=["base experiment", "its parent", "sweep file", "zoomvs version"])
def test_a_store_of_another_definition_is_refused_naming_what_changed(finished, tmp_path, edit, old, new, message):
    folder = shutil.copytree(finished, tmp_path / "f")
    _replace(folder / edit, old, new)
    store = folder / "out" / "s" / "results.jsonl"
    before = store.read_bytes()
    refused(["sweep", "s.toml", "--out", "out", "--workers", "1"], folder, message)
    assert store.read_bytes() == before


def test_a_store_of_another_robot_description_is_refused(tmp_path):
    shutil.copy(robot_path("panda"), tmp_path / "r.toml")
    _write(tmp_path, {"b.toml": 'extends = "panda-qp-lens-limit"\n[plant]\nrobot = "r.toml"\n',
                      "s.toml": _sweep('"paper-sim2"', '"b.toml"').replace("f_mm = [12.0, 16.0]", "f_mm = [20.0, 22.0]")
                      .replace('depth = ["fixed"]', 'controller = ["qp"]').replace("t_max = 0.2", "t_max = 0.04")})
    _run(tmp_path)
    store = tmp_path / "out" / "s" / "results.jsonl"
    header = json.loads(store.read_text().splitlines()[0])
    assert [name for name, _ in header["files"]][-1] == "r.toml"
    before = store.read_bytes()
    _replace(tmp_path / "r.toml", "f_rate_max_mm_s = 10.0", "f_rate_max_mm_s = 20.0")
    refused(["sweep", "s.toml", "--out", "out", "--workers", "1"], tmp_path,
            "out/s/results.jsonl was written with another version of r.toml; refusing to mix results")
    assert store.read_bytes() == before


def test_replays_of_a_store_that_cannot_be_run_again_are_refused(finished, tmp_path):
    from zoomvs.errors import ZoomvsError
    from zoomvs.sweep import write_failure_replays

    folder = shutil.copytree(finished, tmp_path / "f")
    store = folder / "out" / "s" / "results.jsonl"
    lines = store.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["path"] == str(finished / "s.toml")  # the copy's header names the original's file
    store.write_text("\n".join([json.dumps({**header, "path": str(folder / "s.toml")}), *lines[1:]]) + "\n")
    (folder / "s.toml").unlink()
    with pytest.raises(ZoomvsError, match=f"the sweep file that wrote it, {folder / 's.toml'}, is gone; its runs cannot be done again"):
        write_failure_replays(folder / "out" / "s", 1)
    del header["path"]  # as an older zoomvs wrote it
    store.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    with pytest.raises(ZoomvsError, match="results.jsonl does not record its sweep file \\(written by an older zoomvs\\)"):
        write_failure_replays(folder / "out" / "s", 1)
    assert not (folder / "out" / "s" / "replays").exists()
