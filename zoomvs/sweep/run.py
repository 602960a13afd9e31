"""Running a sweep: every (variant, start) not yet in its store, on any ``concurrent.futures.Executor``
(inline, local processes, or a Dask cluster's executor), each row stored as soon as its run finishes.

Success is defined once, by :data:`SUCCESS`, here and in the summary.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable
from concurrent.futures import FIRST_COMPLETED, Executor, Future, as_completed, wait
from pathlib import Path
from typing import Any

from ..errors import ConfigError, ZoomvsError
from .definition import Sweep, overrides_of, same_runs, variant_name
from .store import COLUMNS, STORE, ResultStore

SUCCESS = ("a run succeeds when it converged (the true camera pose within tolerance) within its time limit (under "
           "pixel noise: its steady-state pose error, an RMS over the run's last seconds, within tolerance), "
           "lost no point from the image (once all points were inside, none left it) and kept every joint within "
           "its limits")


def run_sweep(sweep: Sweep, executor: Executor, out_dir: Path, progress: bool = True,
              in_flight: int = 4 * (os.cpu_count() or 1)) -> list[dict[str, Any]]:
    """Run every (variant, start) not yet in the store, at most ``in_flight`` submitted at a time, storing
    each row as soon as its run finishes (a progress bar on stderr unless ``progress`` is false); return all
    rows, sorted."""
    from tqdm import tqdm

    alias = same_runs(sweep)  # before the store: a variant that does not build leaves no file behind
    store = ResultStore(out_dir / STORE, sweep)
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
    pending: set[Future] = set()
    # on a terminal the bar redraws in place; in a log file a line at each tenth of the runs
    lines = {} if sys.stderr.isatty() else {"mininterval": 0, "miniters": max(1, len(todo) // 10),
                                           "bar_format": "{l_bar}{bar}{r_bar}\n"}
    with tqdm(total=len(todo), unit="run", desc=sweep.name, file=sys.stderr, disable=not (progress and todo),
              **lines) as bar:

        def collect(futures: Iterable[Future]) -> None:
            for future in futures:
                record(future.result())
                bar.update()

        for variant, s in todo:
            pending.add(executor.submit(run_task, *task_of(sweep, variant, s)))
            if len(pending) >= in_flight:
                done, pending = wait(pending, return_when=FIRST_COMPLETED)
                collect(done)
            else:
                done = {f for f in pending if f.done()}
                pending -= done
                collect(done)
        collect(as_completed(pending))
    return sorted(store.rows.values(), key=lambda r: (r["variant"], r["start"]))


def task_of(sweep: Sweep, variant: dict[str, Any], start_id: int) -> tuple:
    """The arguments of :func:`run_task` for one (variant, start) of a sweep."""
    return sweep.base_of(variant), variant, sweep.start_of(variant, start_id), start_id, sweep.run, sweep.sections


def run_task(base: str, variant: dict[str, Any], start: dict[str, Any], start_id: int, run: dict[str, Any],
             sections: dict[str, dict[str, Any]] | None = None, log: Path | None = None) -> dict[str, Any]:
    """One run of a sweep (its run log saved to ``log`` if given); any error becomes a failed row with its
    message (the sweep goes on)."""
    from ..config import load_experiment
    from ..metrics import summarize
    from ..runlog import save_run
    from ..simulation import simulate

    overrides = overrides_of(variant, run, sections)
    overrides["start"] = dict(start["start"])  # q: None drops a configured start.q
    overrides.setdefault("sensing", {})["seed"] = start_id  # the same noise draws in every variant: paired
    row: dict[str, Any] = {"variant": variant_name(variant), "start": start_id, "start_name": start.get("name", ""),
                           "seed": start_id}
    t0 = time.perf_counter()
    try:
        experiment = load_experiment(base, overrides=overrides)
        result = simulate(experiment.scenario)
        summary = summarize(result)
    except ZoomvsError as exc:
        return {**row, **{c: None for c in COLUMNS[4:]}, "success": False, "outcome": "error", "message": str(exc),
                "wall_s": time.perf_counter() - t0}
    wall = time.perf_counter() - t0
    if log is not None:
        save_run(log, result, summary)
    final, joints, steady = summary["final"], summary["joints"], summary["steady"]  # steady: None without noise
    joint_steps = joints["steps_outside_limits"] if joints else 0
    success = summary["outcome"] == "converged" and summary["time_lost_s"] == 0.0 and joint_steps == 0  # SUCCESS
    return {**row, "success": success, "outcome": summary["outcome"], "message": summary["message"],
            "err_translation_mm": max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]),
            "err_rotation_rad": final["rotation_rad"], "steady_translation_mm": steady and steady["translation_mm"],
            "steady_rotation_rad": steady and steady["rotation_rad"], "time_s": summary["time_s"],
            "min_delta_px": summary["min_delta_px"], "time_outside_image_s": summary["time_outside_image_s"],
            "time_lost_s": summary["time_lost_s"],
            "time_outside_margin_s": summary["time_outside_margin_s"], "joint_limit_steps": joint_steps,
            "final_f_mm": final["f_mm"], "slack_time_s": summary["slack_time_s"],
            "solver_failures": summary["solver_failures"], "retreat_mm": summary["retreat_mm"],
            "time_to_converge_s": summary["time_to_converge_s"],
            "peak_speed_ratio": joints["max_speed_ratio"] if joints else None, "wall_s": wall}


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
