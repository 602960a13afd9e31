"""Replay pages of a finished sweep's failed runs: each run done again exactly as the sweep did it (the
definition its store records), its log saved, its page written beside it in the sweep's ``replays/``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ..errors import ZoomvsError
from .definition import Sweep, load_sweep, variant_name
from .run import run_task, task_of
from .store import STORE, difference, read_store

REPLAYS = "replays"  #: the folder of the replay pages, in a sweep's folder


def run_id(row: dict[str, Any]) -> str:
    """A run's name in file names: its variant and start (``controller=qp,space=moment,start=3``)."""
    return f"{row['variant']},start={row['start']}".replace("/", "_")


def replay_heading(sweep_dir: Path, row: dict[str, Any]) -> str:
    """A failed run's page heading: the sweep, the variant, the start (with its name) and the outcome."""
    start = f"start {row['start']}" + (f" ({row['start_name']})" if row.get("start_name") else "")
    return f"sweep {Path(sweep_dir).name} · {row['variant']} · {start} · {row['outcome']}"


def write_failure_replays(sweep_dir: Path, count: int) -> list[Path]:
    """For up to ``count`` failed runs of the finished sweep in ``sweep_dir`` (in the order of its store: by
    variant, then start; one per distinct run, none that failed before running), the run done again with its
    log ``replays/<run id>.npz`` and its replay page ``replays/<run id>.html``; the pages' paths."""
    from ..replay import write_replay

    sweep_dir = Path(sweep_dir)
    header, rows = read_store(sweep_dir)
    sweep = _sweep_of(sweep_dir, header)
    variants = {variant_name(v): v for v in sweep.variants}
    failed = [r for r in rows if not r["success"] and r["outcome"] != "error" and not r.get("same_run_as")]
    pages = []
    for row in failed[:count]:
        log = sweep_dir / REPLAYS / f"{run_id(row)}.npz"
        log.parent.mkdir(exist_ok=True)
        run_task(*task_of(sweep, variants[row["variant"]], row["start"]), log=log)
        pages.append(write_replay(log, log.with_suffix(".html"), heading=replay_heading(sweep_dir, row)).path)
    return pages


def _sweep_of(sweep_dir: Path, header: dict[str, Any]) -> Sweep:
    """The sweep that wrote a store, loaded as its header records it (file, --starts, --set), and known to be
    the same definition."""
    path = header.get("path")
    if not isinstance(path, str):
        raise ZoomvsError(f"{sweep_dir / STORE} does not record its sweep file (written by an older zoomvs); run "
                          f"the sweep again into a new --out to replay its runs")
    if not Path(path).is_file():
        raise ZoomvsError(f"{sweep_dir}: the sweep file that wrote it, {path}, is gone; its runs cannot be done again")
    sweep = load_sweep(path, count=header.get("count"), overrides=header.get("set") or None)
    differs = difference(header, sweep)
    if differs:
        raise ZoomvsError(f"{sweep_dir / STORE} {differs}: its runs cannot be done again as they were")
    return sweep
