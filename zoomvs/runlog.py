"""Run logs: the per-step record of a run (:class:`RunLog`, :class:`Run`), and its file: one ``.npz``
per run (no pickle), written atomically, read back through the checks of :mod:`zoomvs.runlog_checks`.

A file's arrays are the :class:`RunLog` fields plus ``p_star`` (desired pixels); ``meta`` is a JSON
string with the format tag, version, summary and scenario settings.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .files import atomic_write
from .runlog_checks import FORMAT, SHAPES, VERSION, read_checked

if TYPE_CHECKING:
    from .scenario import Scenario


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


@dataclass
class RunLog:
    """Per-step record of one run (arrays of equal length k)."""

    t: np.ndarray
    X_WC: np.ndarray  #: (k, 4, 4)
    f: np.ndarray
    f_rate: np.ndarray
    p: np.ndarray  #: (k, n, 2) pixels
    s_tilde: np.ndarray  #: (k, m)
    eps_hat: np.ndarray  #: (k, n)
    eps_true: np.ndarray  #: (k, n)
    twist: np.ndarray  #: (k, 6) camera twist (v, ω) over each step: J_cam v̄ for an arm (encoders), else commanded
    delta: np.ndarray  #: (k,) δ in px
    gradient: np.ndarray  #: (k,) ‖Ĵᵀ s̃‖
    q: np.ndarray  #: (k, nq) joint positions (nq = 0 for a free camera)
    qdot: np.ndarray  #: (k, nv) commanded velocities
    v: np.ndarray  #: (k, nv) mean joint velocities over each step, read from the joint positions (= qdot for a velocity plant)
    slack: np.ndarray  #: (k,) visibility slack σ of the QP (0 for other controllers)
    solve_time: np.ndarray  #: (k,) QP solve time (s)
    active_rows: np.ndarray  #: (k,) active visibility rows
    limits_active: np.ndarray  #: (k,) active joint bounds
    zoom_limited: np.ndarray  #: (k,) 1 where the zoom rate sits on a lens or zoom-rate bound
    solver_failures: np.ndarray  #: (k,) solvers that failed before one answered

    @classmethod
    def allocate(cls, steps: int, n: int, m: int, nq: int, nv: int) -> RunLog:
        """Zeroed arrays for ``steps`` steps of n points, m features, nq and nv joint coordinates (the
        shapes of :data:`SHAPES`)."""
        sizes = {"k": steps, "n": n, "m": m, "nq": nq, "nv": nv}
        return cls(**{name: np.zeros(tuple(sizes.get(d, d) for d in shape))
                      for name, shape in SHAPES.items() if name != "p_star"})

    def record(self, k: int, **values) -> None:
        """Write step k's values by field name. A feature error s̃ shorter than the log's rows (fewer
        points in view) is padded with NaN."""
        s_tilde = values.pop("s_tilde", None)
        if s_tilde is not None and len(s_tilde) == self.s_tilde.shape[1]:
            self.s_tilde[k] = s_tilde
        elif s_tilde is not None:
            self.s_tilde[k, :len(s_tilde)], self.s_tilde[k, len(s_tilde):] = s_tilde, np.nan
        fields = vars(self)
        for name, value in values.items():
            fields[name][k] = value

    @property
    def capacity(self) -> int:
        return len(self.t)

    def grown(self, capacity: int) -> RunLog:
        """A copy with room for ``capacity`` steps (the rows so far kept): a run's log grows in chunks, so
        its memory follows the steps it ran, not its time limit."""
        return RunLog(**{name: np.concatenate([value, np.zeros((capacity - len(value), *value.shape[1:]))])
                         for name, value in vars(self).items()})

    def trimmed(self, k: int) -> RunLog:
        return RunLog(**{name: value[:k] for name, value in vars(self).items()})

    @property
    def error_norm(self) -> np.ndarray:
        """‖s̃‖ per step; NaN pads the rows of fewer features, and a row without features (the target
        lost) is NaN."""
        norm = np.sqrt(np.nansum(self.s_tilde ** 2, axis=1))
        return np.where(np.isnan(self.s_tilde).all(axis=1), np.nan, norm) if self.s_tilde.shape[1] else norm


@dataclass
class Run:
    scenario: Scenario
    log: RunLog
    p_star: np.ndarray
    outcome: str
    message: str
    wall_time: float
    events: list[str] = field(default_factory=list)  #: changes of the points in view (and of the references)

    @property
    def success(self) -> bool:
        return self.outcome == "converged"


def load_run(path: str | Path) -> tuple[RunLog, np.ndarray, dict[str, Any]]:
    """(log, p_star, meta) of a run log written by :func:`save_run`, checked before any array is loaded
    (:func:`~zoomvs.runlog_checks.read_checked`). Raises :class:`~zoomvs.errors.RunLogError` naming the
    file and the problem."""
    arrays, meta = read_checked(Path(path))
    p_star = arrays.pop("p_star")
    return RunLog(**arrays), p_star, meta
