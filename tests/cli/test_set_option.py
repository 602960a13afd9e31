"""``--set SECTION.KEY=VALUE`` on ``zoomvs run``: keys changed without writing a TOML file, checked like
the file's keys (an unknown key or a bad value: one line naming it, exit status 2, nothing written)."""

import csv
from pathlib import Path

import pytest

from zoomvs.catalog import parse_value
from zoomvs.cli import main
from zoomvs.runlog import load_run

from hostile import refused


@pytest.mark.parametrize("text, value", [("5", 5), ("0.5", 0.5), ('"moment"', "moment"), ("moment", "moment"),
                                         ("[640, 480]", [640, 480]), ("true", True), ("inf", float("inf")),
                                         ("5 x", "5 x"), ("5\nx = 1", "5\nx = 1"), ("", "")])
def test_a_value_is_read_as_toml_and_a_bare_word_as_a_string(text, value):
    assert parse_value(text) == value and type(parse_value(text)) is type(value)


@pytest.mark.slow
def test_set_changes_the_run_and_its_compared_controller(tmp_path, capsys):
    """paper-sim2-zoom-out compares with the QP: both runs end at the time limit --set gives."""
    argv = ["run", "paper-sim2-zoom-out", "--no-figures", "--out", str(tmp_path), "--set", "run.t_max=60",
            "--set", "run.t_max=0.5", "--set", "features.space=moment"]  # a later --set wins
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "time limit 0.5 s reached" in out
    assert 'keys set      --set run.t_max=0.5 --set features.space="moment" (over the experiment file\'s)' in out
    for log in (tmp_path / "paper-sim2-zoom-out" / "log.npz", tmp_path / "paper-sim2-zoom-out" / "compare-qp" / "log.npz"):
        run, _, meta = load_run(log)
        assert len(run.t) == 51 and meta["summary"]["outcome"] == "timeout", log


def test_the_report_names_the_keys_set(tmp_path):
    assert main(["run", "paper-sim2", "--quiet", "--out", str(tmp_path), "--set", "run.t_max=0.2"]) == 0
    report = (tmp_path / "paper-sim2" / "report.md").read_text()
    assert "Keys set on the command line, over the experiment file's: `--set run.t_max=0.2`" in report


def test_set_applies_to_every_run_of_a_group(tmp_path, capsys):
    assert main(["run", "paper", "--no-figures", "--quiet", "--out", str(tmp_path), "--set", "run.t_max=0.1"]) == 0
    logs = sorted((tmp_path / "paper").glob("*/log.npz"))
    assert len(logs) >= 10 and all(len(load_run(log)[0].t) == 11 for log in logs)
    assert "paper-sim2" in (tmp_path / "paper" / "comparison.md").read_text()


@pytest.mark.parametrize("setting, message", [
    ("run.nope=1", "--set run.nope: unknown key; allowed in [run]: dt, t_max, report_time,"),
    ("nope.t_max=1", "--set nope.t_max: unknown section [nope]; allowed: scene, camera, goal,"),
    ("run.t_max=fast", "--set run.t_max must be a number (got 'fast')"),
    ("run.t_max=-1", "--set run.t_max must be positive (got -1)"),
    ("run.t_max=inf", "--set run.t_max must be a finite number (got inf)"),
    ("features.space=affine", "--set features.space = 'affine' is not allowed; allowed: three-point, three-point-angle"),
    ("camera.image_size=[640]", "--set camera.image_size must be 2 numbers (got [640])"),
    ("t_max=5", "argument --set: must be SECTION.KEY=VALUE, such as run.t_max=5 (got 't_max=5')"),
    ("run.t_max", "argument --set: must be SECTION.KEY=VALUE, such as run.t_max=5 (got 'run.t_max')"),
    ("run.t.max=5", "argument --set: must be SECTION.KEY=VALUE"),
], ids=["unknown key", "unknown section", "not a number", "negative", "inf", "not allowed", "short vector",
        "no section", "no value", "dotted key"])
def test_a_bad_setting_is_refused_before_any_run(tmp_path: Path, setting, message):
    refused(["run", "paper-sim2", "--set", setting], tmp_path, message)


def test_a_setting_that_contradicts_the_file_names_the_file(tmp_path):
    """A value valid alone but not with the file's other keys is reported as the file's keys are."""
    refused(["run", "paper-sim2", "--set", "zoom.delta_min=120"], tmp_path,
            "delta_min (120 px) must be smaller than delta_max (100 px)")


def test_set_and_replay_failures_on_a_sweep(tmp_path, capsys):
    """--set reaches every run of a sweep (run.t_max = 1: each run times out, a failure), and
    --replay-failures N writes the pages of N of the failed runs and prints their paths."""
    sweep = tmp_path / "s.toml"
    sweep.write_text('base = "paper-sim2"\n[factors]\ncontroller = ["pseudo-inverse", "qp"]\n[starts]\ncount = 2\n'
                     'rotvec_min = [0.0, 0.0, -0.3]\nrotvec_max = [0.0, 0.0, 0.3]\nposition_min = [0.3, 0.0, -0.2]\n'
                     'position_max = [0.6, 0.3, 0.1]\nf_mm = [12.0, 14.0]\n')
    argv = ["sweep", str(sweep), "--workers", "1", "--quiet", "--out", str(tmp_path / "out"), "--set", "run.t_max=1",
            "--replay-failures", "3"]
    assert main(argv) == 0
    printed = capsys.readouterr().out.splitlines()
    rows = list(csv.DictReader((tmp_path / "out" / "s" / "runs.csv").open()))
    assert len(rows) == 4 and {row["outcome"] for row in rows} == {"timeout"} and {float(row["time_s"]) for row in rows} == {1.0}
    assert printed[-4] == "replay pages of 3 failed runs:"
    pages = [Path(line.strip()) for line in printed[-3:]]
    assert all(page.parent == tmp_path / "out" / "s" / "replays" and page.suffix == ".html" and page.is_file() for page in pages)
