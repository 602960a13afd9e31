"""Ablation sweeps: deterministic on any executor, resumable after a killed driver, clear errors."""

import json
import math
import signal
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import pytest

from support import markdown_table

from zoomvs.cli import main
from zoomvs.errors import ConfigError, ZoomvsError
from zoomvs.sweep import InlineExecutor, load_results, load_sweep, run_sweep, wilson, write_failure_replays

SMALL = """base = "panda-qp-lens-limit"
[factors]
controller = ["pseudo-inverse", "qp"]
[starts]
count = COUNT
seed = 2
rotvec_min = [-0.05, -0.05, -1.0]
rotvec_max = [0.05, 0.05, 1.0]
position_min = [-0.02, -0.02, -0.03]
position_max = [0.02, 0.02, 0.01]
f_mm = [20.0, 22.0]
[run]
t_max = T_MAX
"""


def _sweep_file(tmp_path, count=2, t_max=1.0, name="small.toml"):
    path = tmp_path / name
    path.write_text(SMALL.replace("COUNT", str(count)).replace("T_MAX", str(t_max)))
    return path


def _table(rows):
    return [{k: v for k, v in row.items() if k != "wall_s"} for row in rows]


def test_identical_results_inline_on_processes_and_on_dask(tmp_path):
    distributed = pytest.importorskip("distributed")
    sweep = load_sweep(_sweep_file(tmp_path))
    inline = run_sweep(sweep, InlineExecutor(), tmp_path / "inline", progress=False)
    with ProcessPoolExecutor(2) as pool:
        processes = run_sweep(sweep, pool, tmp_path / "processes", progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address=None,
                                  processes=True) as cluster, distributed.Client(cluster) as client:
        dask = run_sweep(sweep, client.get_executor(), tmp_path / "dask", progress=False)
    assert len(inline) == 4
    assert _table(inline) == _table(processes) == _table(dask)


def test_a_killed_sweep_resumes_without_loss_or_duplicates(tmp_path):
    path = _sweep_file(tmp_path, count=6, t_max=2.0)
    out = tmp_path / "out"
    driver = subprocess.Popen([sys.executable, "-m", "zoomvs", "sweep", str(path), "--workers", "1", "--quiet",
                               "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    store = out / "small" / "results.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and (not store.exists() or len(store.read_text().splitlines()) < 4):
        time.sleep(0.05)
    driver.send_signal(signal.SIGKILL)
    driver.wait()
    done_before = len(store.read_text().splitlines()) - 1
    assert 3 <= done_before < 12, "the driver was not killed part-way"
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(out)]) == 0
    rows = [json.loads(line) for line in store.read_text().splitlines()[1:] if line.strip()]
    keys = [(r["variant"], r["start"]) for r in rows]
    assert len(keys) == len(set(keys)) == 12
    fresh = run_sweep(load_sweep(path), InlineExecutor(), tmp_path / "fresh", progress=False)
    resumed = sorted(rows, key=lambda r: (r["variant"], r["start"]))
    assert _table(resumed) == _table(fresh)


def test_bad_sweeps_are_refused_with_one_message(tmp_path, capsys):
    def fails(text, message):
        path = tmp_path / "bad.toml"
        path.write_text(text)
        assert main(["sweep", str(path), "--out", str(tmp_path / "o")]) == 2
        err = capsys.readouterr().err
        assert err.startswith("zoomvs: error: ") and message in err, err

    good = SMALL.replace("COUNT", "2").replace("T_MAX", "1.0")
    fails(good.replace('controller = ["pseudo-inverse", "qp"]', 'controller = ["pid"]'),
          "factors.controller: value 'pid' does not exist; allowed: pseudo-inverse, qp")
    fails(good.replace('controller = ["pseudo-inverse", "qp"]', "controller = []"), "factors.controller must be a non-empty list")
    fails(good.replace("f_mm = [20.0, 22.0]", "f_mm = [22.0, 20.0]"), "the start distribution cannot be sampled: starts.f_mm min > max")
    fails(good.replace("rotvec_min = [-0.05, -0.05, -1.0]", "rotvec_min = [-0.05, -0.05, 2.0]"),
          "the start distribution cannot be sampled: starts.rotvec_min > starts.rotvec_max")


def test_a_store_of_another_definition_is_not_mixed(tmp_path, capsys):
    path = _sweep_file(tmp_path, count=1)
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 0
    store = tmp_path / "o" / "small" / "results.jsonl"
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--starts", "2", "--out", str(tmp_path / "o")]) == 2
    assert (f"{store} was written by a different definition of sweep 'small' (another number of starts, --starts); "
            f"refusing to mix results") in capsys.readouterr().err
    path.write_text(path.read_text().replace("seed = 2", "seed = 3"))
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert f"{store} was written with another version of {path}; refusing to mix results" in capsys.readouterr().err
    assert {"runs.csv", "summary.md", "sweep.png", "results.jsonl"} <= {p.name for p in (tmp_path / "o" / "small").iterdir()}


def test_a_row_cut_by_a_crash_is_run_again_on_a_line_of_its_own(tmp_path):
    sweep = load_sweep(_sweep_file(tmp_path, count=2))
    rows = run_sweep(sweep, InlineExecutor(), tmp_path / "o", progress=False)
    store = tmp_path / "o" / "results.jsonl"
    data = store.read_bytes()
    store.write_bytes(data[:-20])  # the last row cut part-way, without its newline
    assert _table(run_sweep(sweep, InlineExecutor(), tmp_path / "o", progress=False)) == _table(rows)
    cut, lines = data.split(b"\n")[-2], store.read_bytes().split(b"\n")
    again = json.loads(lines[-2])
    assert lines[-3] == cut[:-19] and (again["variant"], again["start"]) == (json.loads(cut)["variant"], json.loads(cut)["start"])


def test_an_unreachable_scheduler_fails_fast(tmp_path, capsys):
    pytest.importorskip("distributed")
    start = time.time()
    assert main(["sweep", str(_sweep_file(tmp_path)), "--scheduler", "tcp://127.0.0.1:9", "--out", str(tmp_path / "o")]) == 2
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in capsys.readouterr().err
    assert time.time() - start < 30


def test_wilson_interval_is_scipys():
    from scipy.stats import binomtest

    lo, hi = wilson(50, 100)
    assert lo == pytest.approx(0.404, abs=1e-3) and hi == pytest.approx(0.596, abs=1e-3)
    for k, n in [(0, 8), (2, 9), (8, 8), (137, 200)]:
        interval = binomtest(k, n).proportion_ci(method="wilson")
        assert wilson(k, n) == (interval.low, interval.high)
    assert all(math.isnan(x) for x in wilson(0, 0))
    with pytest.raises(ConfigError):
        load_sweep("no-such-sweep")


@pytest.mark.parametrize("name", ["ablation-visibility", "ablation-depth", "ablation-invariant"])
def test_shipped_sweeps_load_with_200_paired_starts(name):
    sweep = load_sweep(name)
    assert len(sweep.starts) >= 200 and len(sweep.variants) >= 3
    assert load_sweep(name).starts == sweep.starts  # seeded: the same starts every time


def test_points_that_start_outside_are_not_lost_points():
    import numpy as np

    from zoomvs.metrics import _time_lost

    assert _time_lost(np.array([True, True, False, False]), 0.01) == 0.0  # brought into the image
    assert _time_lost(np.array([True, False, True, True, False]), 0.01) == pytest.approx(0.02)  # then lost
    assert _time_lost(np.array([True, True]), 0.01) == 0.0


class _CountingExecutor(InlineExecutor):
    def __init__(self):
        self.runs = 0

    def submit(self, fn, /, *args, **kwargs):
        self.runs += 1
        return super().submit(fn, *args, **kwargs)


def test_variants_that_build_the_same_controller_run_once_and_are_restored_on_resume(tmp_path):
    path = tmp_path / "same.toml"
    path.write_text(SMALL.replace('controller = ["pseudo-inverse", "qp"]', 'controller = ["pseudo-inverse"]\nvisibility = [true, false]')
                    .replace("COUNT", "2").replace("T_MAX", "1.0"))
    executor = _CountingExecutor()
    rows = run_sweep(load_sweep(path), executor, tmp_path / "o", progress=False)
    assert executor.runs == 2  # the pseudo-inverse law does not read `visibility`
    by_variant = {name: [r for r in rows if r["variant"] == name] for name in {r["variant"] for r in rows}}
    copy, first = by_variant["controller=pseudo-inverse,visibility=false"], by_variant["controller=pseudo-inverse,visibility=true"]
    assert [r["same_run_as"] for r in copy] == ["controller=pseudo-inverse,visibility=true"] * 2
    assert [{**r, "variant": "", "same_run_as": ""} for r in copy] == [{**r, "variant": "", "same_run_as": ""} for r in first]
    store = tmp_path / "o" / "results.jsonl"
    lines = store.read_text().splitlines()
    store.write_text("\n".join(line for line in lines if "visibility=false" not in line) + "\n")  # killed before the copies
    again = _CountingExecutor()
    assert run_sweep(load_sweep(path), again, tmp_path / "o", progress=False) == rows
    assert again.runs == 0


def test_pixel_noise_factor_is_paired_and_refuses_negative_values(tmp_path, capsys):
    good = SMALL.replace('controller = ["pseudo-inverse", "qp"]', 'controller = ["pseudo-inverse"]\npixel_noise = [0.0, 0.5]')
    path = tmp_path / "noise.toml"
    path.write_text(good.replace("COUNT", "2").replace("T_MAX", "1.0"))
    rows = run_sweep(load_sweep(path), InlineExecutor(), tmp_path / "o", progress=False)
    noisy = [r for r in rows if r["variant"].endswith("pixel_noise=0.5")]
    assert [r["outcome"] for r in noisy] == ["not-settled"] * 2 and all("steady-state pose error" in r["message"] for r in noisy)
    assert noisy[0]["steady_translation_mm"] != noisy[1]["steady_translation_mm"]  # each start has its own draws
    path.write_text(good.replace("[0.0, 0.5]", "[-0.5]").replace("COUNT", "2").replace("T_MAX", "1.0"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "bad")]) == 2
    assert "factors.pixel_noise: value must be non-negative (got -0.5)" in capsys.readouterr().err


def test_on_ablation_visibility_the_qp_with_visibility_beats_the_pseudo_inverse_law_and_loses_no_point(tmp_path):
    from dataclasses import replace

    sweep = load_sweep("ablation-visibility", count=12)  # the first 12 of its seeded starts
    sweep = replace(sweep, factors={"controller": ["pseudo-inverse", "qp"], "zoom": ["rule"], "visibility": [True]})
    with ProcessPoolExecutor(2) as pool:
        rows = run_sweep(sweep, pool, tmp_path, progress=False)
    qp = [r for r in rows if r["variant"].startswith("controller=qp")]
    law = [r for r in rows if r["variant"].startswith("controller=pseudo-inverse")]
    assert len(qp) == len(law) == 12
    assert sum(r["success"] for r in qp) > sum(r["success"] for r in law)
    assert all(r["time_lost_s"] == 0.0 for r in qp) and any(r["time_lost_s"] > 0.0 for r in law)


def test_sweep_rows_and_table_carry_retreat_and_time_to_converge(tmp_path):
    from zoomvs.sweep import COLUMNS, plot_sweep, summary_table

    assert {"retreat_mm", "time_to_converge_s", "time_s", "err_translation_mm"} <= set(COLUMNS)
    base = {"success": True, "outcome": "converged", "err_translation_mm": 0.001, "steady_translation_mm": 0.001,
            "time_lost_s": 0.0, "joint_limit_steps": 0, "min_delta_px": 50.0, "same_run_as": ""}
    rows = [{**base, "variant": "a", "start": i, "time_s": 40.0 + i, "retreat_mm": float(back), "time_to_converge_s": settle}
            for i, (back, settle) in enumerate([(0, 10.0), (2, 20.0), (4, None), (6, 30.0), (8, 40.0)])]
    rows[2].update(success=False, outcome="stall")
    rows.append({**base, "variant": "b", "start": 0, "time_s": 41.0})  # a row without the new columns (a hand-made one)
    table = summary_table(rows)
    columns = ("convergence time median / p95 (s)", "settled", "time to converge median / p95 (s)",
               "retreat median / p95 (mm)", "final f median (mm)", "peak q̇/q̇_max")
    a, b = ([row[c] for c in columns] for row in markdown_table(table))
    # convergence time over the 4 converged runs; time to converge over the 4 that settled; retreat over all 5
    assert a == ["42 / 43.9", "4", "25 / 38.5", "4 / 7.6", "–", "–"]
    assert b == ["41 / 41", "0", "– / –", "– / –", "–", "–"]
    assert plot_sweep(rows, tmp_path / "sweep.png").stat().st_size > 0


def test_a_store_whose_rows_lack_the_new_columns_is_not_mixed(tmp_path, capsys):
    path = _sweep_file(tmp_path, count=1)
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 0
    store = tmp_path / "o" / "small" / "results.jsonl"
    lines = store.read_text().splitlines()
    header = json.loads(lines[0])
    assert header["columns"][-3:] == ["retreat_mm", "time_to_converge_s", "peak_speed_ratio"]
    rows = [json.loads(line) for line in lines[1:]]
    assert all(isinstance(r["retreat_mm"], float) and r["time_to_converge_s"] is None for r in rows)  # 1 s: not settled
    columns = header.pop("columns")  # as written before the columns existed
    store.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert (f"{store} was written before its rows had the columns start_name, retreat_mm, time_to_converge_s; refusing "
            f"to mix results") in capsys.readouterr().err
    header["columns"] = [c for c in columns if c != "start_name"]  # as written before start names
    store.write_text("\n".join([json.dumps(header), *lines[1:]]) + "\n")
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 2
    assert f"{store} was written before its rows had the columns start_name; refusing" in capsys.readouterr().err


def test_the_space_factor_selects_the_moment_space_with_its_angle():
    from zoomvs.config import load_experiment
    from zoomvs.sweep import overrides_of

    overrides = overrides_of({"space": "moment-angle"}, {})
    assert overrides["features"] == {"space": "moment", "moment_angle": True}
    assert load_experiment("paper-sim2", overrides=overrides).scenario.space.name == "moment-angle"


def test_runs_parquet_holds_the_rows_of_runs_csv_and_load_results_reads_it(tmp_path):
    import pandas as pd

    from zoomvs.sweep.store import COLUMN_TYPES

    path = _sweep_file(tmp_path, count=2)
    assert main(["sweep", str(path), "--workers", "1", "--quiet", "--out", str(tmp_path / "o")]) == 0
    folder = tmp_path / "o" / "small"
    assert {"runs.csv", "runs.parquet", "summary.md", "sweep.png", "results.jsonl"} == {p.name for p in folder.iterdir()}
    results = load_results(folder)
    assert list(results.columns) == list(COLUMN_TYPES) and len(results) == 4
    assert results["start"].dtype == "int64" and results["success"].dtype == bool
    missing = {column: [""] for column, kind in COLUMN_TYPES.items() if kind is not str}  # an empty text stays ""
    csv = pd.read_csv(folder / "runs.csv", keep_default_na=False, na_values=missing)
    pd.testing.assert_frame_equal(results, csv, check_dtype=False)
    store = sorted((json.loads(line) for line in (folder / "results.jsonl").read_text().splitlines()[1:]),
                   key=lambda r: (r["variant"], r["start"]))
    pd.testing.assert_frame_equal(results, pd.DataFrame(store, columns=list(COLUMN_TYPES)).astype(results.dtypes))


def test_load_results_names_the_folder_without_results(tmp_path):
    with pytest.raises(ZoomvsError, match=f"^{tmp_path / 'none'} holds no sweep results \\(runs.parquet\\)$"):
        load_results(tmp_path / "none")
    sweep = load_sweep(_sweep_file(tmp_path, count=1, t_max=0.1))
    run_sweep(sweep, InlineExecutor(), tmp_path / "runs" / "small", progress=False)  # stored, not written out
    with pytest.raises(ZoomvsError, match="small: the sweep has not finished \\(results.jsonl but no runs.parquet\\)"):
        load_results(tmp_path / "runs" / "small")
    (tmp_path / "runs" / "small" / "runs.parquet").write_text("not parquet")
    with pytest.raises(ZoomvsError, match="runs.parquet cannot be read as sweep results"):
        load_results(tmp_path / "runs" / "small")
    (tmp_path / "runs" / "small" / "runs.parquet").unlink()
    (tmp_path / "runs" / "other").mkdir()
    (tmp_path / "runs" / "other" / "runs.parquet").write_bytes(b"")
    with pytest.raises(ZoomvsError, match="runs holds no sweep results \\(runs.parquet\\); the sweeps in it: other$"):
        load_results(tmp_path / "runs")


def test_overrides_reach_every_run_under_the_factors(tmp_path, capsys):
    from zoomvs.sweep import overrides_of

    path = _sweep_file(tmp_path, count=1, t_max=2.0)
    sweep = load_sweep(path, overrides={"run": {"t_max": 0.3}, "controller": {"law": "qp", "gain": 0.7}})
    assert sweep.run["t_max"] == 0.3 and sweep.sections == {"controller": {"law": "qp", "gain": 0.7}}
    assert sweep.digest != load_sweep(path).digest
    for variant in sweep.variants:  # the factor controller wins over --set controller.law
        assert overrides_of(variant, sweep.run, sweep.sections)["controller"] == {"law": variant["controller"], "gain": 0.7}
    rows = run_sweep(sweep, InlineExecutor(), tmp_path / "o", progress=False)
    assert [r["time_s"] for r in rows] == pytest.approx([0.3, 0.3])  # both laws stopped at the --set time limit
    law, qp = ({k: v for k, v in r.items() if k not in ("variant", "wall_s")} for r in rows)
    assert rows[0]["variant"] == "controller=pseudo-inverse" and law != qp  # two laws ran, not the --set one twice
    with pytest.raises(ConfigError, match="results.jsonl was written with --set controller.gain=0.7 --set controller.law=\"qp\" "
                                          "--set run.t_max=0.3 \\(this sweep: no --set\\); refusing to mix results"):
        run_sweep(load_sweep(path), InlineExecutor(), tmp_path / "o", progress=False)
    for overrides, message in [({"scene": {"scale": 2.0}}, "--set scene.scale: a sweep cannot set [scene] for every run; "
                                                           "allowed sections: camera, features,"),
                               ({"run": {"tmax": 1.0}}, "--set run.tmax: unknown key; allowed in [run]: "),
                               ({"run": {"t_max": -1.0}}, "--set run.t_max must be positive (got -1.0)")]:
        with pytest.raises(ConfigError) as refused:
            load_sweep(path, overrides=overrides)
        assert str(refused.value).startswith(message), refused.value


def test_the_progress_bar_is_on_stderr_unless_quiet(tmp_path, capsys):
    sweep = load_sweep(_sweep_file(tmp_path, count=1, t_max=0.1))
    run_sweep(sweep, InlineExecutor(), tmp_path / "a", progress=True)
    out, err = capsys.readouterr()
    assert out == "" and "small: 100%" in err and "2/2" in err
    run_sweep(sweep, InlineExecutor(), tmp_path / "b", progress=False)
    assert capsys.readouterr() == ("", "")
    assert main(["sweep", str(sweep.path), "--workers", "1", "--quiet", "--out", str(tmp_path / "c")]) == 0
    assert capsys.readouterr().err == ""


def test_failed_runs_get_replay_pages_of_the_same_runs(tmp_path):
    from zoomvs.runlog import load_run

    path = tmp_path / "tiny.toml"  # on the free camera, 0.2 s: every run fails (the time limit)
    path.write_text(SMALL.replace("panda-qp-lens-limit", "paper-sim2").replace("f_mm = [20.0, 22.0]", "f_mm = [12.0, 16.0]")
                    .replace("position_min = [-0.02, -0.02, -0.03]", "position_min = [0.3, 0.0, -0.2]")
                    .replace("position_max = [0.02, 0.02, 0.01]", "position_max = [0.4, 0.1, 0.0]")
                    .replace("COUNT", "2").replace("T_MAX", "0.2"))
    sweep = load_sweep(path, overrides={"controller": {"gain": 0.5}})
    out = tmp_path / "o"
    rows = run_sweep(sweep, InlineExecutor(), out, progress=False)
    assert len(rows) == 4 and not any(r["success"] for r in rows)
    pages = write_failure_replays(out, 3)
    names = ["controller=pseudo-inverse,start=0", "controller=pseudo-inverse,start=1", "controller=qp,start=0"]
    assert pages == [out / "replays" / f"{name}.html" for name in names]
    for page, row in zip(pages, rows):
        text = page.read_text()
        assert text.startswith("<!DOCTYPE html>") and page.stat().st_size > 10_000
        assert f"<title>zoomvs replay: sweep o · {row['variant']} · start {row['start']} · timeout</title>" in text
        _, _, meta = load_run(page.with_suffix(".npz"))  # the log of the run done again: the stored row's run
        assert meta["summary"]["outcome"] == row["outcome"] and meta["summary"]["time_s"] == row["time_s"]
        assert meta["summary"]["final"]["rotation_rad"] == row["err_rotation_rad"]
    assert len(write_failure_replays(out, 10)) == 4
    path.write_text(path.read_text().replace("seed = 2", "seed = 3"))
    with pytest.raises(ZoomvsError, match=f"results.jsonl was written with another version of {path}: its runs cannot"):
        write_failure_replays(out, 1)
    with pytest.raises(ZoomvsError, match="holds no sweep results \\(results.jsonl\\)"):
        write_failure_replays(tmp_path, 1)


def test_the_progress_bar_writes_a_line_per_tenth_when_stderr_is_not_a_terminal(tmp_path, capsys):
    sweep = load_sweep(_sweep_file(tmp_path, count=10, t_max=0.05))
    rows = run_sweep(sweep, InlineExecutor(), tmp_path / "o", progress=True)
    err = capsys.readouterr().err
    assert len(rows) == 20
    lines = [line for line in err.splitlines() if line.strip()]
    assert 10 <= len(lines) <= 13 and err.count("\r") <= 13, err
    assert "20/20" in lines[-1]
