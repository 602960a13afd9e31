"""A sweep's results: the store (``results.jsonl``) that a sweep appends each finished run to and resumes
from, and the tables of a finished sweep (``runs.csv``, ``runs.parquet``) with their reader
:func:`load_results`.

Each row is appended as one JSON line with a single O_APPEND write and fsync, so an interrupted sweep
restarted with the same definition skips what is done and loses nothing.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import ConfigError, ZoomvsError
from ..files import atomic_write, write_text
from .definition import Sweep

if TYPE_CHECKING:
    import pandas

STORE = "results.jsonl"  #: the store's file name in a sweep's folder
TABLES = ("runs.csv", "runs.parquet")  #: the tables of a finished sweep, in its folder

#: a run's row: column -> type (str, int, bool or float; None where the run raised before it had the value)
COLUMN_TYPES: dict[str, type] = {
    "variant": str, "start": int, "start_name": str, "seed": int, "success": bool, "outcome": str, "message": str,
    "err_translation_mm": float, "err_rotation_rad": float, "steady_translation_mm": float, "steady_rotation_rad": float,
    "time_s": float, "min_delta_px": float, "time_outside_image_s": float, "time_lost_s": float,
    "time_outside_margin_s": float, "joint_limit_steps": int, "final_f_mm": float, "slack_time_s": float,
    "solver_failures": int, "wall_s": float, "same_run_as": str, "retreat_mm": float, "time_to_converge_s": float,
    "peak_speed_ratio": float}
COLUMNS = tuple(COLUMN_TYPES)
#: the columns of a store whose header does not record them (written before retreat, time to converge and start names)
UNRECORDED_COLUMNS = [c for c in COLUMNS if c not in ("retreat_mm", "time_to_converge_s", "start_name")]


def header_of(sweep: Sweep) -> dict[str, Any]:
    """A store's header: the sweep, its fingerprint (the definition's digest, the zoomvs version, the content
    hash of each file of the definition, the row columns) and how to load it again (its file, --starts, --set)."""
    return {"sweep": sweep.name, "digest": sweep.digest, "version": sweep.version,
            "files": [list(f) for f in sweep.files], "columns": list(COLUMNS), "path": str(sweep.path.resolve()),
            "count": sweep.count, "set": _plain(sweep.overrides)}


def _plain(value: Any) -> Any:
    """A value as JSON gives it back (lists, not tuples): comparable with a header's."""
    return json.loads(json.dumps(value))


class ResultStore:
    """``results.jsonl``: a header line (:func:`header_of`), then one row a line."""

    def __init__(self, path: Path, sweep: Sweep) -> None:
        self.path = path
        self.rows: dict[tuple[str, int], dict[str, Any]] = {}
        data = self._read()
        if not data:  # a new store (or one whose creation was cut before its header)
            self._create(sweep)
            return
        lines = data.split(b"\n")
        self._check(lines[0], sweep)
        self.rows = _rows(lines[1:])
        if not data.endswith(b"\n"):  # a row cut by a crash: the next row goes on a line of its own
            self._write(b"\n")

    def _read(self) -> bytes:
        try:
            return self.path.read_bytes() if self.path.exists() else b""
        except OSError as exc:
            raise ConfigError(f"{self.path} cannot be read ({exc.strerror}); remove it or choose another --out") from None

    def _create(self, sweep: Sweep) -> None:
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ConfigError(f"cannot create the output folder {self.path.parent}: {exc.strerror}; "
                              f"choose another --out") from None
        try:
            self._append(header_of(sweep))
        except OSError as exc:
            raise ConfigError(f"cannot write {self.path}: {exc.strerror}; choose another --out") from None

    def _check(self, line: bytes, sweep: Sweep) -> None:
        """Refuse a store written by another definition, naming what differs."""
        differs = difference(parse_header(self.path, line), sweep)
        if differs:
            raise ConfigError(f"{self.path} {differs}; refusing to mix results: delete {self.path} (or use "
                              f"--out DIR) to start fresh")

    def _append(self, record: dict[str, Any]) -> None:
        self._write((json.dumps(record, sort_keys=True) + "\n").encode())

    def _write(self, data: bytes) -> None:
        """One O_APPEND write, then fsync: a row is whole or cut at the end, never interleaved."""
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            os.write(fd, data)
            os.fsync(fd)
        finally:
            os.close(fd)

    def add(self, row: dict[str, Any]) -> None:
        self._append(row)
        self.rows[(row["variant"], row["start"])] = row


def parse_header(path: Path, line: bytes) -> dict[str, Any]:
    """A store's header from its first line, or a ConfigError if ``path`` is no store."""
    try:
        header = json.loads(line)
    except ValueError:
        header = None
    if not (isinstance(header, dict) and "digest" in header):
        raise ConfigError(f"{path} is not a zoomvs sweep results store; remove it or choose another --out")
    return header


def difference(header: dict[str, Any], sweep: Sweep) -> str | None:
    """What differs between the definition that wrote a store (its header) and the sweep's: the zoomvs
    version, the row columns, the first file whose content changed, the --set keys, or else the starts
    (another --starts); None if nothing."""
    if "version" not in header or not isinstance(header.get("files"), list):
        return "was written by an older zoomvs, which did not record the files of its definition"
    if header["version"] != sweep.version:
        return f"was written by zoomvs {header['version']} (this is zoomvs {sweep.version})"
    if header.get("columns") != list(COLUMNS):  # rows without a column would be left out of its figures
        recorded = header.get("columns", UNRECORDED_COLUMNS)
        missing = [c for c in COLUMNS if not isinstance(recorded, list) or c not in recorded]
        return (f"was written before its rows had the columns {', '.join(missing)}" if missing
                else "was written with other row columns")
    # strict=False: a store of a definition with other files records as many as it had; the digest below tells
    for (name, digest), recorded in zip(sweep.files, header["files"], strict=False):
        if not (isinstance(recorded, list) and recorded[1:] == [digest]):
            return f"was written with another version of {name}"
    if header["digest"] == sweep.digest:
        return None
    if header.get("set", {}) != _plain(sweep.overrides):
        return f"was written with {set_options(header.get('set', {}))} (this sweep: {set_options(sweep.overrides)})"
    return f"was written by a different definition of sweep {header.get('sweep')!r} (another number of starts, --starts)"


def set_options(overrides: Any) -> str:
    """``--set`` keys as the command line gives them (``--set run.t_max=2.0 ...``), or "no --set"."""
    if not isinstance(overrides, dict) or not overrides:
        return "no --set"
    return " ".join(f"--set {section}.{key}={json.dumps(value)}" for section, values in overrides.items()
                    if isinstance(values, dict) for key, value in values.items())


def read_store(folder: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """The header and the rows (sorted by variant and start) of the store in a sweep's folder."""
    path = folder / STORE
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ZoomvsError(f"{folder} holds no sweep results ({STORE}); give the folder of one sweep, "
                          f"such as runs/sweeps/NAME") from None
    except OSError as exc:
        raise ZoomvsError(f"{path} cannot be read ({exc.strerror})") from None
    lines = data.split(b"\n")
    header, rows = parse_header(path, lines[0]), _rows(lines[1:])
    return header, [rows[key] for key in sorted(rows)]


def _rows(lines: list[bytes]) -> dict[tuple[str, int], dict[str, Any]]:
    """A store's rows by (variant, start); a line cut by a crash is skipped (that run is simply done again)."""
    rows = {}
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict) and {"variant", "start"} <= row.keys():
            rows[(row["variant"], row["start"])] = row
    return rows


def write_tables(rows: Iterable[dict[str, Any]], folder: Path) -> list[Path]:
    """``runs.csv`` and ``runs.parquet`` (the same rows, the columns :data:`COLUMNS`), each written
    atomically; their paths."""
    import csv
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    rows = [{c: row.get(c) for c in COLUMNS} for row in rows]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=COLUMNS)
    writer.writeheader()
    writer.writerows(rows)
    csv_path, parquet_path = (folder / name for name in TABLES)
    write_text(csv_path, buffer.getvalue())
    types = {str: pa.string(), int: pa.int64(), bool: pa.bool_(), float: pa.float64()}
    table = pa.Table.from_pylist(rows, schema=pa.schema([(c, types[t]) for c, t in COLUMN_TYPES.items()]))
    with atomic_write(parquet_path) as handle:
        pq.write_table(table, handle)
    return [csv_path, parquet_path]


def load_results(folder: str | Path) -> pandas.DataFrame:
    """The runs of a finished sweep (its ``runs.parquet``), one row per (variant, start), the columns
    :data:`COLUMNS`; a ZoomvsError naming the folder if it holds none."""
    import pandas as pd
    import pyarrow as pa

    folder = Path(folder)
    path = folder / TABLES[1]
    if not path.is_file():
        if (folder / STORE).is_file():
            raise ZoomvsError(f"{folder}: the sweep has not finished ({STORE} but no {path.name}); run it again to "
                              f"finish it and write its tables")
        found = sorted(p.parent.name for p in folder.glob(f"*/{path.name}")) if folder.is_dir() else []
        inside = f"; the sweeps in it: {', '.join(found)}" if found else ""
        raise ZoomvsError(f"{folder} holds no sweep results ({path.name}){inside}")
    try:
        return pd.read_parquet(path)
    except (OSError, pa.ArrowException) as exc:
        raise ZoomvsError(f"{path} cannot be read as sweep results ({exc})") from None
