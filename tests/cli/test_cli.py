"""Experiment files and the command line: bad input gets one clear message and exit status 2."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from zoomvs.cli import main
from zoomvs.config import available_experiments, load_experiment
from zoomvs.errors import RunLogError
from zoomvs.runlog import load_run

BASE = 'extends = "paper-sim2"\n'


def _write(tmp_path: Path, text: str, name: str = "exp.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _fails_with(capsys, argv: list[str], message: str) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("zoomvs: error: ") and len(err.splitlines()) == 1, err
    assert message in err, err


def test_every_shipped_experiment_loads():
    names = available_experiments()
    assert {"paper-sim1", "paper-sim2", "paper-sim3", "paper-sim2-f20"} <= set(names)
    for name in names:
        assert load_experiment(name).scenario.points_W.shape == (12, 3)


def test_unknown_key_names_the_key_and_the_file(tmp_path, capsys):
    path = _write(tmp_path, BASE + "[depth]\ngama1 = 2.0\n")
    _fails_with(capsys, ["run", str(path)], f"{path}: unknown key 'depth.gama1'; allowed in [depth]: estimator")


def test_unknown_section_and_bad_value(tmp_path, capsys):
    _fails_with(capsys, ["run", str(_write(tmp_path, BASE + "[zooom]\npolicy = 'rule'\n"))], "unknown section [zooom]")
    _fails_with(capsys, ["run", str(_write(tmp_path, BASE + "[features]\nspace = 'affine'\n"))],
                "features.space = 'affine' is not allowed; allowed: three-point, three-point-angle, moment, pixel")
    _fails_with(capsys, ["run", str(_write(tmp_path, BASE + "[run]\ndt = 'fast'\n"))], "run.dt must be a number (got 'fast')")
    _fails_with(capsys, ["run", str(_write(tmp_path, "[scene]\npoints = [[0, 0, 1]]\n"))], "scene.points must be a list of at least 3 points")


def test_missing_experiment_lists_the_experiments_groups_and_sweeps(capsys):
    _fails_with(capsys, ["run", "paper-sim9"], "unknown experiment 'paper-sim9'; experiments: panda-camera, panda-occlusion, "
                                               "panda-qp, panda-qp-joint-limit")
    _fails_with(capsys, ["run", "paper-sim9"], "ur5-qp-outside; groups: paper; sweeps (zoomvs sweep NAME): ablation-depth, "
                                               "ablation-invariant, ablation-visibility, hard-starts")
    _fails_with(capsys, ["run", "missing/file.toml"], "experiment file missing/file.toml does not exist")
    _fails_with(capsys, ["sweep", "ablation-dept"], "unknown sweep 'ablation-dept'; sweeps: ablation-depth, ablation-invariant")


def test_a_sweep_given_to_run_names_the_command_that_runs_it(capsys):
    _fails_with(capsys, ["run", "hard-starts"], "'hard-starts' is a sweep, not an experiment: run it with zoomvs sweep hard-starts")
    _fails_with(capsys, ["sweep", "paper-sim2"], "'paper-sim2' is an experiment, not a sweep: run it with zoomvs run paper-sim2")
    _fails_with(capsys, ["sweep", "paper"], "'paper' is a group of experiments, not a sweep: run it with zoomvs run paper")


def test_list_names_every_experiment_group_and_sweep_as_they_load(capsys):
    from zoomvs.catalog import EXPERIMENTS, names
    from zoomvs.sweep import load_sweep

    assert main(["list"]) == 0
    lines = {line.split(" ", 1)[0]: line.split(" ", 1)[1].strip() for line in capsys.readouterr().out.splitlines()}
    experiments, sweeps = names(EXPERIMENTS), names(EXPERIMENTS, "sweeps")
    assert list(lines) == ["paper", *experiments, *sweeps]
    assert lines["paper"].startswith("(group) the paper's simulations 1–3")
    for name in experiments:
        assert lines[name] == load_experiment(name).scenario.description != "", name
    for name in sweeps:
        sweep = load_sweep(name)
        assert lines[name] == f"(sweep) {len(sweep.variants)} variants × {len(sweep.starts)} starts on {sweep.base}"


def test_list_builds_no_model():
    """zoomvs list reads the TOML files only: numpy (and the models, the meshes) are never imported."""
    code = "import sys; from zoomvs.cli import main; main(['list']); print(sorted({'numpy', 'zoomvs.config'} & set(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.stdout.splitlines()[-1] == "[]", result.stderr


def test_every_argument_has_help():
    from zoomvs.cli import build_parser

    commands = next(a for a in build_parser()._actions if a.dest == "command").choices
    for name, parser in commands.items():
        for action in parser._actions:
            assert action.help, f"zoomvs {name} {action.dest} has no help text"


def test_collinear_reference_points(tmp_path, capsys):
    points = "[[0.0, 0.0, 2.0], [0.4, 0.0, 2.0], [0.2, 0.0001, 2.0], [0.1, 0.3, 2.05], [-0.2, 0.2, 2.0], [0.3, -0.3, 2.02]]"
    text = BASE + f"[scene]\npoints = {points}\n[depth]\ninitial_scale = 1.0\n"
    _fails_with(capsys, ["run", str(_write(tmp_path, text))],
                "reference points 1, 2, 3 are collinear or nearly so in the start image (condition number")


def test_point_behind_the_camera(tmp_path, capsys):
    text = BASE + "[start]\nrotvec = [0.0, 0.0, 0.3]\ngoal_position_in_camera = [0.7, 0.3, -2.5]\nf_mm = 15.0\n"
    _fails_with(capsys, ["run", str(_write(tmp_path, text))], "start pose: points 1 (Z = -0.49 m), 2 (Z = -0.46 m), 3 (Z = -0.5 m)")


def test_all_equal_initial_depths_with_the_three_point_space(tmp_path, capsys):
    text = BASE + "[depth]\ninitial_scale = 1.0\ninitial = [" + ", ".join(["2.0"] * 12) + "]\n"
    _fails_with(capsys, ["run", str(_write(tmp_path, text))], "all initial depth estimates are equal (2 m)")
    # the moment space has no such degeneracy in its rotational part and is accepted
    load_experiment(str(_write(tmp_path, text + "[features]\nspace = 'moment'\n", "moment.toml")))


def test_focal_length_outside_the_lens_range(tmp_path, capsys):
    text = BASE + "[goal]\nf_mm = 80.0\n"
    _fails_with(capsys, ["run", str(_write(tmp_path, text))], "goal.f_mm = 80 mm is outside the lens range [5, 50] mm")


def test_delta_min_not_below_delta_max(tmp_path, capsys):
    text = BASE + "[zoom]\ndelta_min = 120.0\n"
    _fails_with(capsys, ["run", str(_write(tmp_path, text))], "delta_min (120 px) must be smaller than delta_max (100 px)")


def test_invalid_toml_and_cyclic_extends(tmp_path, capsys):
    _fails_with(capsys, ["run", str(_write(tmp_path, "[run\n"))], "not valid TOML")
    _write(tmp_path, 'extends = "b.toml"\n', "a.toml")
    _write(tmp_path, 'extends = "a.toml"\n', "b.toml")
    _fails_with(capsys, ["run", str(tmp_path / "a.toml")], "'extends' makes a cycle")


@pytest.mark.slow
def test_run_writes_log_report_and_figures(tmp_path, capsys):
    text = BASE + "[run]\nt_max = 3.0\n"
    path = _write(tmp_path, text, "short.toml")
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "outcome         timeout (FAILURE): time limit 3 s reached" in printed
    out = tmp_path / "out" / "short"
    figures = sorted(p.name for p in (out / "figures").glob("*.png"))
    assert figures == ["camera_frames.png", "depth.png", "feature_error.png", "image.png", "pose_error.png", "zoom.png",
                       "zoom_rate.png"]
    assert "![image](figures/image.png)" in (out / "report.md").read_text()
    log, p_star, meta = load_run(out / "log.npz")
    assert len(log.t) == 301 and p_star.shape == (12, 2)
    assert meta["summary"]["outcome"] == "timeout"
    assert not list(out.glob(".*.tmp")), "temporary files left behind"


def test_run_log_errors(tmp_path):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip file")
    with pytest.raises(RunLogError, match="not a readable zoomvs run log"):
        load_run(bad)
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(RunLogError, match="not a zoomvs run log"):
        load_run(other)


def test_console_script_exit_status():
    result = subprocess.run([sys.executable, "-m", "zoomvs", "run", "nope"], capture_output=True, text=True)
    assert result.returncode == 2
    assert result.stderr.startswith("zoomvs: error: unknown experiment 'nope'")
    assert "Traceback" not in result.stderr


def test_controllers_live_in_the_zoomvs_namespace_only(tmp_path):
    """control/ is installed as zoomvs.control: no top-level `control` that would shadow python-control
    (checked from another folder, so that the checkout itself is not on sys.path)."""
    code = ("import importlib.util, pathlib, zoomvs.control as c; s = importlib.util.find_spec('control'); "
            "print(pathlib.Path(c.__file__).parent.name, s is None or pathlib.Path(s.origin).parent != pathlib.Path(c.__file__).parent)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert result.stdout.split() == ["control", "True"], result.stderr
