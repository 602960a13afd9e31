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


@functools.cache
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
            rows.append(dict(zip(header, cells, strict=True)))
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


def decoupled_problem(rng: np.random.Generator, nv: int) -> dict:
    """The arguments of the decoupled stage 2 (``control.qp._decoupled_stage``, but for its tolerance and
    output) around a feasible x₁ = [q̇, ζ, σ]: J_cam, Ĵ of full rank, s_f = 0, H₂ = a positive definite q̇
    block ⊕ the zoom weight ⊕ 0 (σ), visibility-like rows G = [R J_cam | g_ζ | −1] (moving with q̇ through
    J_cam only), some bounds and rows active at x₁."""
    nx, m = nv + 2, int(rng.integers(0, 30))
    J, Js = rng.normal(size=(6, nv)), rng.normal(size=(int(rng.integers(6, 30)), 6)) * 10.0 ** rng.uniform(-1, 2)
    L = rng.normal(size=(nv, nv))
    H2 = np.zeros((nx, nx))
    H2[:nv, :nv] = 1e-2 * L @ L.T + 1e-6 * np.eye(nv)
    H2[nv, nv] = 1.0 + 1e-6
    c2 = np.r_[1e-3 * rng.normal(size=nv), rng.normal(), 0.0]
    x1 = np.r_[rng.normal(size=nv + 1), rng.exponential() if rng.random() < 0.5 else 0.0]
    lb = np.r_[x1[:nv + 1] - np.where(rng.random(nv + 1) < 0.3, 0.0, rng.exponential(size=nv + 1)), 0.0]
    ub = np.r_[x1[:nv + 1] + np.where(rng.random(nv + 1) < 0.3, 0.0, rng.exponential(size=nv + 1)), np.inf]
    ub[rng.random(nv + 2) < 0.1] = np.inf
    ub[:nv + 1] = np.where(ub[:nv + 1] == lb[:nv + 1], ub[:nv + 1] + 1.0, ub[:nv + 1])  # no fixed coordinate
    G = np.empty((m, nx))
    G[:, :nv] = rng.normal(size=(m, 6)) @ J
    G[:, nv], G[:, nv + 1] = rng.normal(size=m), -1.0
    h = G @ x1 + np.where(rng.random(m) < 0.3, 0.0, rng.exponential(size=m))
    return dict(J=J, Js=Js, s_f=np.zeros(len(Js)), f=float(rng.uniform(0.005, 0.05)), H2=H2, c2=c2, x1=x1,
                lb=lb, ub=ub, G=G, h=h)
