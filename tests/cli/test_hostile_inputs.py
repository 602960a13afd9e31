"""Hostile inputs, each tried as a user would through the ``zoomvs`` command: one line naming the
problem, exit status 2 (130 for Ctrl-C), no traceback, no file left behind or changed."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.metrics import summarize
from zoomvs.robot import robot_path
from zoomvs.simulation import simulate

from hostile import refused, snapshot, zoomvs

pytestmark = pytest.mark.slow  # each input runs the zoomvs command in a subprocess

LATIN1 = "# caf\xe9\n".encode("latin-1")  #: a byte sequence that is not UTF-8

#: id -> (files to write: name -> TOML text, the command's arguments, the message expected)
EXPERIMENTS = {
    "gain inf": ({"e.toml": 'extends = "paper-sim2"\n[controller]\ngain = inf\n'}, ["run", "e.toml"],
                 "e.toml: controller.gain must be a finite number (got inf)"),
    "u0 nan": ({"e.toml": 'extends = "paper-sim2"\n[camera]\nu0 = nan\n'}, ["run", "e.toml"],
               "e.toml: camera.u0 must be a finite number (got nan)"),
    "rotvec nan": ({"e.toml": 'extends = "paper-sim2"\n[start]\nrotvec = [0.0, nan, 0.3]\n'}, ["run", "e.toml"],
                   "e.toml: start.rotvec must be finite numbers (got [0.0, nan, 0.3])"),
    "point inf": ({"e.toml": 'extends = "paper-sim2"\n[scene]\npoints = [[0, 0, 2], [1, 0, 2], [0, 1, inf], [1, 1, 2]]\n'},
                  ["run", "e.toml"], "e.toml: scene.points[2] must be finite numbers (got [0, 1, inf])"),
    "gamma1 inf": ({"e.toml": 'extends = "paper-sim2"\n[depth]\ngamma1 = inf\n'}, ["run", "e.toml"],
                   "e.toml: depth.gamma1 must be a finite number (got inf)"),
    "gamma2 1e308": ({"e.toml": 'extends = "paper-sim2"\n[depth]\ngamma2 = 1e308\n'}, ["run", "e.toml"],
                     "e.toml: depth.gamma2 must be at most 1e+12 (got 1e+308)"),
    "rho_unseen -1": ({"e.toml": 'extends = "paper-sim2-zoom-out"\n[zoom]\nrho_unseen = -1.0\n'}, ["run", "e.toml"],
                      "e.toml: zoom.rho_unseen must be non-negative (got -1.0)"),
    "t_max inf": ({"e.toml": 'extends = "paper-sim2"\n[run]\nt_max = inf\n'}, ["run", "e.toml"],
                  "e.toml: run.t_max must be a finite number (got inf)"),
    "t_max 1e9": ({"e.toml": 'extends = "paper-sim2"\n[run]\nt_max = 1e9\n'}, ["run", "e.toml"],
                  "e.toml: run.t_max / run.dt = 1e+09 s / 0.01 s asks for 1e+11 control steps; a run may take at most 2,000,000"),
    "dt 1e-300": ({"e.toml": 'extends = "paper-sim2"\n[run]\ndt = 1e-300\n'}, ["run", "e.toml"],
                  "e.toml: run.t_max / run.dt = 80 s / 1e-300 s asks for 8e+301 control steps"),
    "report_time nan": ({"e.toml": 'extends = "paper-sim2"\n[run]\nreport_time = nan\n'}, ["run", "e.toml"],
                        "e.toml: run.report_time must be a finite number (got nan)"),
    "seed -1": ({"e.toml": 'extends = "paper-sim2"\n[sensing]\nseed = -1\n'}, ["run", "e.toml"],
                "e.toml: sensing.seed must be a non-negative integer (got -1)"),
    "latency 1000.5 frames": ({"e.toml": 'extends = "paper-sim2"\n[sensing]\ncamera_rate_hz = 100.0\nlatency_s = 10.005\n'},
                              ["run", "e.toml"], "sensing.latency_s = 10.005 s is not a whole number of frames at 100 Hz (1000.5 frames)"),
    "fallback solver": ({"e.toml": 'extends = "panda-qp"\n[controller]\nfallback_solver = "nosuch"\n'}, ["run", "e.toml"],
                        "e.toml: controller.fallback_solver: QP solver 'nosuch' is not installed"),
    "lens range in mm": ({"e.toml": 'extends = "paper-sim2"\n[camera]\nf_range_mm = [50.0, 5.0]\n'}, ["run", "e.toml"],
                         "e.toml: camera: the lens range f_range_mm must satisfy 0 < min < max (got [50, 5] mm)"),
    "experiment is a directory": ({"d.toml/x.toml": ""}, ["run", "d.toml"], "experiment file d.toml is a directory, not a TOML file"),
    "experiment not UTF-8": ({"e.toml": LATIN1 + b'extends = "paper-sim2"\n'}, ["run", "e.toml"],
                             "e.toml: not UTF-8 text (byte 0xe9 at offset 5); TOML files are UTF-8"),
    "parent not UTF-8": ({"p.toml": LATIN1 + b'extends = "paper-sim2"\n', "e.toml": 'extends = "p.toml"\n'}, ["run", "e.toml"],
                         "p.toml: not UTF-8 text (byte 0xe9 at offset 5)"),
    "out under a file": ({"afile": ""}, ["run", "paper-sim2", "--out", "afile/sub"],
                         "cannot create the output folder afile/sub/paper-sim2: Not a directory"),
    "out in /proc": ({}, ["run", "paper-sim2", "--out", "/proc/1/x"], "cannot create the output folder /proc/1/x/paper-sim2"),
    "references repeat a point": ({"e.toml": 'extends = "paper-sim2"\n[features]\nreferences = [1, 1, 2]\n'}, ["run", "e.toml"],
                                  "e.toml: features.references: three-point space: the references must be three distinct points (got 1, 1, 2)"),
    "depth range reversed": ({"e.toml": 'extends = "paper-sim2"\n[depth]\ndepth_range = [10.0, 1.0]\n'}, ["run", "e.toml"],
                             "e.toml: [depth]: adaptive depth: depth_range must satisfy 0 < min < max (got [10, 1] m)"),
    "torque sub-step 1e-300": ({"e.toml": 'extends = "panda-realistic"\n[plant]\nsubstep_s = 1e-300\n'}, ["run", "e.toml"],
                               "e.toml: plant.substep_s = 1e-300 s must lie in [run.dt / 10,000, run.dt] = [1e-07, 0.001] s"),
    "bench steps 0": ({}, ["bench", "paper", "--steps", "0"],
                      "argument --steps: must be at least 1 (got 0) (see zoomvs bench --help)"),
    "unknown command": ({}, ["nosuch"], "argument COMMAND: invalid choice: 'nosuch' (choose from 'run', 'list', 'bench', 'sweep', 'replay')"),
}


def _robot_with(tmp_path: Path, old: str, new: str | bytes) -> None:
    """r.toml: the shipped Panda description with ``old`` replaced; e.toml: panda-qp on it."""
    text = robot_path("panda").read_text()
    assert old in text
    data = text.replace(old, new) if isinstance(new, str) else text.encode().replace(old.encode(), new)
    (tmp_path / "r.toml").write_bytes(data if isinstance(data, bytes) else data.encode())
    (tmp_path / "e.toml").write_text('extends = "panda-qp"\n[plant]\nrobot = "r.toml"\n')


def _write(tmp_path: Path, files: dict[str, str | bytes]) -> None:
    for name, text in files.items():
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(text if isinstance(text, bytes) else text.encode())


@pytest.mark.parametrize("files, args, message", EXPERIMENTS.values(), ids=EXPERIMENTS.keys())
def test_a_bad_experiment_is_refused(tmp_path, files, args, message):
    _write(tmp_path, files)
    refused(args, tmp_path, message)


@pytest.mark.parametrize("old, new, message", [
    ("home = [0.0,", "home = [nan,", "r.toml: model.home must be finite numbers"),
    ("# Franka", b"# Fr\xe4nka", "r.toml: not UTF-8 text (byte 0xe4"),
], ids=["home nan", "robot not UTF-8"])
def test_a_bad_robot_file_is_refused(tmp_path, old, new, message):
    _robot_with(tmp_path, old, new)
    refused(["run", "e.toml"], tmp_path, message)


def _far_start(tmp_path, space, position, extra=""):
    path = tmp_path / "e.toml"
    path.write_text(f'extends = "paper-sim1"\n[start]\ngoal_position_in_camera = [{position}, 0.0, -0.1]\n'
                    f'[features]\nspace = "{space}"\n{extra}')
    return simulate(load_experiment(str(path)).scenario)


@pytest.mark.parametrize("space, needs", [("three-point-angle", 4), ("moment", 3)])
def test_too_few_points_in_view_at_the_start_wait_for_the_zoom_out(tmp_path, space, needs):
    """Two of the 12 points in view at 15 mm: the servo cannot run on them, so it holds the camera while the
    zoom zooms out at its rate limit (10 mm/s), then servos on the points it sees, and converges."""
    run = _far_start(tmp_path, space, 1.5)
    s = summarize(run)
    assert run.events[0] == (f"t = 0.00 s: {space} space: only 2 points are visible (it needs {needs}): the servo "
                             f"waits while the zoom zooms out at 10 mm/s")
    assert run.outcome == "converged", run.message
    assert s["points_outside_at_start"] == 10 and s["time_outside_image_s"] < 0.5
    waited = np.isnan(run.log.error_norm)
    assert waited[0] and np.all(run.log.twist[waited] == 0.0)  # the camera stays still while it waits
    assert np.allclose(np.diff(run.log.f)[waited[:-1]], -10e-3 * run.scenario.dt)


@pytest.mark.parametrize("space, visible", [("three-point-angle", 1), ("pixel", 1)])
def test_too_few_points_in_view_at_the_widest_lens_is_the_target_lost_outcome(tmp_path, space, visible):
    run = _far_start(tmp_path, space, 5.0)
    assert run.outcome == "target-lost"
    assert run.message.startswith(f"t = 1.00 s: {space} space: only {visible} point is visible")
    assert run.message.endswith("; the lens is at its widest (5 mm)")
    assert summarize(run)["points_outside_at_start"] == 12 and np.isnan(run.log.error_norm).all()


def test_with_a_fixed_zoom_too_few_points_in_view_is_the_target_lost_outcome_at_once(tmp_path):
    run = _far_start(tmp_path, "moment", 1.5, '[zoom]\npolicy = "fixed"\n')
    assert run.outcome == "target-lost" and run.message == "t = 0.00 s: moment space: only 2 points are visible (it needs 3)"
    assert len(run.log.t) == 1 and run.events == []


def test_every_point_out_of_view_writes_its_report(tmp_path):
    (tmp_path / "e.toml").write_text('extends = "paper-sim1"\n[start]\ngoal_position_in_camera = [5.0, 0.0, -0.1]\n')
    result = zoomvs(["run", "e.toml", "--quiet"], tmp_path)
    assert result.returncode == 0 and result.stderr == "", result.stderr
    assert (tmp_path / "runs" / "e" / "report.md").is_file() and (tmp_path / "runs" / "e" / "figures" / "image.png").is_file()


def test_a_fixed_zoom_keeps_the_configured_margin(tmp_path):
    path = tmp_path / "e.toml"
    path.write_text('extends = "panda-qp-margin"\n[zoom]\npolicy = "fixed"\ndelta_min = 60.0\ndelta_max = 120.0\n')
    scenario = load_experiment(str(path)).scenario
    assert scenario.controller.visibility.delta_min == 60.0
    assert scenario.zoom.margins.delta_min == 60.0 and scenario.zoom.margins.delta_max == 120.0


def test_ctrl_c_exits_130_without_a_traceback(tmp_path):
    (tmp_path / "e.toml").write_text('extends = "paper-sim2"\n[sensing]\npixel_noise_px = 0.5\n[run]\nt_max = 2000.0\n')
    # the same run for 0.2 s first: its kernels are compiled and cached (a cold cache takes ~10 s to
    # compile, and the SIGINT below must come while the run is under way)
    (tmp_path / "warm.toml").write_text('extends = "paper-sim2"\n[sensing]\npixel_noise_px = 0.5\n[run]\nt_max = 0.2\n')
    subprocess.run([sys.executable, "-m", "zoomvs", "run", "warm.toml", "--quiet", "--no-figures", "--out", "warm"], cwd=tmp_path,
                   capture_output=True, check=True)
    before = snapshot(tmp_path)  # a noisy run goes to its time limit: it is still running when Ctrl-C comes
    # SIGINT restored to its default in the child: a shell's background job inherits it ignored, and Python
    # then installs no KeyboardInterrupt handler
    process = subprocess.Popen([sys.executable, "-m", "zoomvs", "run", "e.toml", "--quiet"], cwd=tmp_path,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    time.sleep(3.0)  # imports done, the simulation under way
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130 and err.strip() == "zoomvs: interrupted", err
    assert snapshot(tmp_path) == before


def _raise_inside_a_kernel(signal_exception: BaseException):
    """A command that fails as a signal's exception does when it lands inside a compiled kernel's call
    (numba's _numba_unpickle): a SystemError caused by it."""
    def command(args):
        try:
            try:
                raise signal_exception
            except BaseException as exc:
                raise SystemError("<function _numba_unpickle> returned a result with an exception set") from exc
        except SystemError as exc:  # a kernel's call inside another's
            raise SystemError("<function _numba_unpickle> returned a result with an exception set") from exc
    return command


@pytest.mark.parametrize("exception, status", [(KeyboardInterrupt(), 130), (SystemExit(143), 143)])
def test_a_signal_inside_a_compiled_kernel_exits_as_the_signal(monkeypatch, capsys, exception, status):
    import zoomvs.cli as cli

    monkeypatch.setattr(cli, "cmd_list", _raise_inside_a_kernel(exception))
    if status == 130:
        assert cli.main(["list"]) == 130 and capsys.readouterr().err.strip() == "zoomvs: interrupted"
    else:
        with pytest.raises(SystemExit) as exit_:
            cli.main(["list"])
        assert exit_.value.code == 143


def test_another_system_error_is_not_taken_for_a_signal(monkeypatch):
    import zoomvs.cli as cli

    monkeypatch.setattr(cli, "cmd_list", _raise_inside_a_kernel(ValueError("a bug")))
    with pytest.raises(SystemError):
        cli.main(["list"])


def test_the_run_log_grows_in_chunks(monkeypatch):
    """Memory follows the steps run, not the time limit; the rows are those of a log allocated at once."""
    import tracemalloc

    import zoomvs.simulation as simulation

    scenario = load_experiment("paper-sim2").scenario
    scenario.t_max = 10_000.0  # 1,000,001 steps: about 1 GB if the log were allocated for all of them
    tracemalloc.start()
    run = simulate(scenario)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert run.outcome == "converged" and peak < 100e6, peak
    scenario.t_max = 5.0
    whole = simulate(scenario).log
    monkeypatch.setattr(simulation, "LOG_CHUNK", 7)
    grown = simulate(scenario).log
    assert all(np.array_equal(getattr(whole, name), getattr(grown, name)) for name in vars(whole))
