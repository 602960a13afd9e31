"""Helpers shared by the tests (imported as ``support``; pytest puts tests/ on the path): the paper's
target, start poses, cached runs of the shipped experiments, and Markdown tables read into cells."""

from __future__ import annotations

import functools

import numpy as np

from zoomvs.config import load_experiment
from zoomvs.geometry import pose, rot_z
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate

PAPER_POINTS = np.array([
    (0.5, -0.5, 2.01), (0.9, 0.2, 2.04), (-0.2, -0.2, 2.0), (0.9, -0.5, 2.01), (0.9, -0.9, 2.01), (0.5, -0.9, 2.01),
    (0.7, -0.7, 2.01), (0.5, -0.2, 2.04), (0.7, 0.0, 2.04), (0.2, 0.2, 2.0), (0.2, -0.2, 2.0), (-0.2, 0.2, 2.0)])


def start_pose(d=(0.7, 0.3, -0.1), yaw=0.3) -> np.ndarray:
    R = rot_z(yaw)
    return pose(R, -R @ np.array(d))


@functools.lru_cache(maxsize=None)
def run_experiment(name: str, controller: str | None = None, **overrides):
    """simulate() of a shipped experiment (cached per session), with its controller replaced and
    Scenario fields overridden."""
    sc = load_experiment(name, controller=controller).scenario
    for key, value in overrides.items():
        setattr(sc, key, value)
    run = simulate(sc)
    return run, summarize(run)


def _cells(line: str) -> list[str]:
    """The cells of one Markdown table row; ``\\|`` is a literal bar inside a cell."""
    inner = line.strip().removeprefix("|").removesuffix("|")
    return [c.strip().replace("\\|", "|") for c in inner.replace("\\|", "\0").split("|")] if inner else []


def markdown_table(text: str, column: str | None = None) -> list[dict[str, str]]:
    """The first Markdown table in ``text`` (with ``column``: the first that has that column) as rows of
    {header: cell}, so that tests read values by column instead of matching a row's text."""
    lines = text.splitlines()
    for i, line in enumerate(lines[:-1]):
        if not (line.strip().startswith("|") and set(lines[i + 1].replace("|", "").strip()) <= set("-: ")):
            continue
        header = [c.replace("\0", "|") for c in _cells(line)]
        if column is not None and column not in header:
            continue
        rows = []
        for row in lines[i + 2:]:
            cells = [c.replace("\0", "|") for c in _cells(row)] if row.strip().startswith("|") else []
            if len(cells) != len(header):
                break  # the table ends
            rows.append(dict(zip(header, cells)))
        return rows
    raise ValueError(f"no Markdown table{'' if column is None else f' with a column {column!r}'} in the text")


def table_row(table: str, label: str) -> dict[str, str]:
    """In a table whose first column labels its rows (``| | qp | pseudo-inverse |``): {column header:
    cell} of the row labelled ``label``."""
    for row in markdown_table(table):
        first = next(iter(row))
        if row[first] == label:
            return {k: v for k, v in row.items() if k != first}
    raise KeyError(label)
