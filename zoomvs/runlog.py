"""Run logs: one ``.npz`` file per run (no pickle), written atomically.

Arrays are the :class:`~zoomvs.simulation.RunLog` fields plus ``p_star`` (desired pixels); ``meta`` is a
JSON string with the format tag, version, summary and scenario settings.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ZoomvsError
from .files import atomic_write
from .simulation import Run, RunLog, Scenario

FORMAT = "zoomvs-run-log"
VERSION = 2  # 2: joint velocities v


class RunLogError(ZoomvsError):
    """A file is not a readable zoomvs run log."""


def scenario_meta(sc: Scenario) -> dict[str, Any]:
    """What a viewer needs of a scenario besides the per-step arrays (JSON-ready)."""
    plant = {"type": "free-camera"} if sc.robot is None else {"type": "arm", "robot": sc.robot.name, "robot_file": str(sc.robot.path)}
    return {"camera": asdict(sc.camera), "plant": plant,
            "zoom": {"delta_min": sc.zoom.margins.delta_min, "delta_max": sc.zoom.margins.delta_max},
            "X_goal": sc.X_goal.tolist(), "f_goal": sc.f_goal, "points_W": sc.points_W.tolist(), "dt": sc.dt}


def save_run(path: str | Path, run: Run, summary: dict[str, Any]) -> Path:
    path = Path(path)
    meta = {"format": FORMAT, "version": VERSION, "summary": summary, **scenario_meta(run.scenario)}
    arrays = {name: value for name, value in vars(run.log).items()}
    with atomic_write(path) as handle:
        np.savez_compressed(handle, meta=np.array(json.dumps(meta, default=_jsonable)), p_star=run.p_star, **arrays)
    return path


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        return value.item()
    if isinstance(value, tuple):
        return list(value)
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def load_run(path: str | Path) -> tuple[RunLog, np.ndarray, dict[str, Any]]:
    """(log, p_star, meta); raises :class:`RunLogError` naming the file and the problem."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            if "meta" not in data.files:
                raise RunLogError(f"{path}: not a zoomvs run log (no 'meta' entry)")
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != FORMAT:
                raise RunLogError(f"{path}: not a zoomvs run log (format {meta.get('format')!r})")
            if meta.get("version") != VERSION:
                raise RunLogError(f"{path}: run log version {meta.get('version')} is not supported (this zoomvs reads version {VERSION})")
            fields = RunLog.__dataclass_fields__
            missing = [name for name in fields if name not in data.files]
            if missing:
                raise RunLogError(f"{path}: run log lacks the arrays {', '.join(missing)}")
            log = RunLog(**{name: data[name] for name in fields})
            return log, data["p_star"], meta
    except FileNotFoundError:
        raise RunLogError(f"{path}: no such file") from None
    except (zipfile.BadZipFile, EOFError, ValueError, OSError, json.JSONDecodeError) as exc:
        raise RunLogError(f"{path}: not a readable zoomvs run log ({exc})") from None
