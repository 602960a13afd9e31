"""The summary of a sweep: its tables (Markdown, one line per variant; one per start and variant for named
starts), its figure, and the files a finished sweep writes (:func:`write_outputs`)."""

from __future__ import annotations

import math
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from .definition import Sweep, spelled, variant_name
from .run import SUCCESS
from .store import set_options, write_tables


def wilson(successes: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (scipy's ``binomtest``); NaN for no runs."""
    if n == 0:
        return (math.nan, math.nan)
    from scipy.stats import binomtest

    interval = binomtest(successes, n).proportion_ci(confidence_level=confidence, method="wilson")
    return float(interval.low), float(interval.high)


def _finite(rows: list[dict[str, Any]], key: str) -> np.ndarray:
    """The finite values of one column (a run that raised has None, one that lost its target may have NaN,
    one that never settled has no time to converge, a row stored before the column existed lacks it)."""
    values = np.array([r[key] for r in rows if r.get(key) is not None], dtype=float)
    return values[np.isfinite(values)]


def summary_table(rows: Iterable[dict[str, Any]]) -> str:
    """Markdown: one line per variant. Convergence time is when the run stopped converged (‖s̃‖ at its
    tolerance); time to converge is when the true pose came to stay within 1 mm per 2 m of goal depth and
    1 mrad (:func:`zoomvs.metrics.time_to_converge`), over the runs that settled; retreat is over every run
    that ran (:func:`zoomvs.metrics.retreat`), as are the final focal length and the peak joint speed
    (largest |q̇_i| / q̇_max,i; – for a free camera)."""
    by_variant: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        by_variant.setdefault(row["variant"], []).append(row)
    lines = ["| variant | runs | success | 95 % CI | lost a point | left a joint limit | error median / p95 (mm) | "
             "steady-state error median (mm) | convergence time median / p95 (s) | settled | time to converge median / p95 (s) | "
             "retreat median / p95 (mm) | final f median (mm) | peak q̇/q̇_max |", "|---" * 14 + "|"]
    for name, group in by_variant.items():
        n, ok = len(group), sum(r["success"] for r in group)
        lo, hi = wilson(ok, n)
        err, steady = _finite(group, "err_translation_mm"), _finite(group, "steady_translation_mm")
        conv = np.array([r["time_s"] for r in group if r["outcome"] == "converged"])
        settle, back = _finite(group, "time_to_converge_s"), _finite(group, "retreat_mm")
        final_f, speed = _finite(group, "final_f_mm"), _finite(group, "peak_speed_ratio")
        lost = sum(1 for r in group if (r["time_lost_s"] or 0) > 0)
        joints = sum(1 for r in group if (r["joint_limit_steps"] or 0) > 0)
        q = lambda a, p: f"{np.percentile(a, p):.3g}" if len(a) else "–"  # noqa: E731
        lines.append(f"| {name} | {n} | {ok / n:.1%} | {lo:.1%}–{hi:.1%} | {lost} | {joints} | {q(err, 50)} / {q(err, 95)} | "
                     f"{q(steady, 50)} | {q(conv, 50)} / {q(conv, 95)} | {len(settle)} | {q(settle, 50)} / {q(settle, 95)} | "
                     f"{q(back, 50)} / {q(back, 95)} | {q(final_f, 50)} | {f'{speed.max():.2f}' if len(speed) else '–'} |")
    same = sorted({(r["variant"], r["same_run_as"]) for rows in by_variant.values() for r in rows if r.get("same_run_as")})
    if same:
        lines.append("\nSame runs (the controller does not read the factor that differs, so these ran once): "
                     + "; ".join(f"{a} = {b}" for a, b in same) + ".")
    return "\n".join(lines)


def start_table(sweep: Sweep, rows: Iterable[dict[str, Any]]) -> str:
    """Markdown: one line per (start, variant) of a named-start sweep, start by start, a column per factor:
    success, outcome, time to converge, retreat, time any point was outside the image, final pose error."""
    by_run = {(r["variant"], r["start"]): r for r in rows}
    names = list(sweep.factors)
    lines = [f"| start | {' | '.join(names)} | success | outcome | time to converge (s) | retreat (mm) | "
             f"outside the image (s) | final error (mm / rad) |", "|---" * (len(names) + 7) + "|"]
    g = lambda value: "–" if value is None else f"{value:.3g}"  # noqa: E731
    for s, start in enumerate(sweep.starts):
        for variant in sweep.variants:
            row = by_run.get((variant_name(variant), s))
            if row is None:
                continue
            values = " | ".join(spelled(variant[n]) for n in names)
            lines.append(f"| {start['name']} | {values} | {'yes' if row['success'] else 'no'} | {row['outcome']} | "
                         f"{g(row.get('time_to_converge_s'))} | {g(row['retreat_mm'])} | {g(row['time_outside_image_s'])} | "
                         f"{g(row['err_translation_mm'])} / {g(row['err_rotation_rad'])} |")
    return "\n".join(lines)


#: log-axis floor of the final error (mm): smaller errors are drawn on the axis
ERROR_FLOOR_MM = 1e-9


def _strip(ax, values_by_variant: list[tuple[np.ndarray, np.ndarray]], colors: dict[bool, str]) -> None:
    """One row per variant: its runs' values as dots (spread over the row, success and failure apart)."""
    for row, (values, success) in enumerate(values_by_variant):
        spread = np.linspace(-0.25, 0.25, len(values)) if len(values) > 1 else np.zeros(len(values))
        for ok in (True, False):
            ax.scatter(values[success == ok], row + spread[success == ok], s=9, color=colors[ok], alpha=0.7,
                       linewidths=0)


def plot_sweep(rows: list[dict[str, Any]], path: Path) -> Path:
    """One row per variant, shared across the panels: success rate with its 95 % Wilson interval, and
    each run as a dot (blue a success, red a failure) of its final translation error (log axis),
    retreat and smallest δ, and the time to converge of the runs that settled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from ..report import COLORS, save_figure

    variants = sorted({r["variant"] for r in rows}, reverse=True)  # the first variant on top
    groups = [[r for r in rows if r["variant"] == v] for v in variants]
    colors = {True: COLORS["qp"], False: COLORS["outside"]}

    def column(group: list[dict[str, Any]], key: str, floor: float = -np.inf) -> tuple[np.ndarray, np.ndarray]:
        kept = [r for r in group if r.get(key) is not None and np.isfinite(r[key])]
        return (np.maximum(np.array([r[key] for r in kept], dtype=float), floor),
                np.array([bool(r["success"]) for r in kept], dtype=bool))

    height = 1.2 + 0.32 * len(variants)
    fig, axes = plt.subplots(1, 5, figsize=(19, height), sharey=True, gridspec_kw={"width_ratios": [1, 1.3, 1, 1, 1]})
    rates = np.array([sum(r["success"] for r in g) / len(g) for g in groups])
    bounds = np.array([wilson(sum(r["success"] for r in g), len(g)) for g in groups])
    ax = axes[0]
    ax.barh(range(len(variants)), rates, xerr=np.abs(bounds.T - rates), color=COLORS["qp"], alpha=0.8,
            error_kw={"ecolor": "black", "capsize": 2})
    for row, g in enumerate(groups):
        ax.text(1.03, row, f"{sum(r['success'] for r in g)} of {len(g)}", va="center", fontsize=7)
    ax.set_xlim(0, 1.25)
    ax.set_xticks([0, 0.5, 1])
    ax.set_yticks(range(len(variants)), variants, fontsize=7)
    ax.set_xlabel("success rate (95 % Wilson interval)")
    panels = ((axes[1], "err_translation_mm", ERROR_FLOOR_MM,
               f"final translation error, largest axis (mm; < {ERROR_FLOOR_MM:g} on the axis)"),
              (axes[2], "retreat_mm", -np.inf, "retreat along the goal optical axis (mm)"),
              (axes[3], "min_delta_px", -np.inf, "smallest δ over the run (px; < 0: a point outside)"),
              (axes[4], "time_to_converge_s", -np.inf, "time to converge, runs that settled (s)"))
    for ax, key, floor, label in panels:
        _strip(ax, [column(g, key, floor) for g in groups], colors)
        ax.set_xlabel(label, fontsize=8)
        ax.grid(True, axis="x", alpha=0.3)
    axes[1].set_xscale("log")
    axes[3].axvline(0.0, color=COLORS["outside"], lw=0.8)
    for ax in axes:
        ax.set_ylim(-0.6, len(variants) - 0.4)
    handles = [Line2D([], [], ls="", marker="o", color=colors[ok], label=text)
               for ok, text in ((True, "a run that succeeded"), (False, "a run that failed"))]
    fig.legend(handles=handles, loc="upper right", ncol=2, fontsize=8, frameon=False)
    fig.suptitle(f"{len(rows)} runs, {len(variants)} variants: one row per variant, one dot per run", fontsize=10,
                 x=0.01, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.3 / height))
    return save_figure(fig, path)


def write_outputs(sweep: Sweep, rows: list[dict[str, Any]], out_dir: Path) -> list[Path]:
    """A finished sweep's files in ``out_dir``, each written atomically: ``runs.csv`` and ``runs.parquet`` (one
    row per run), ``summary.md`` (its tables) and ``sweep.png`` (its figure); their paths."""
    from ..files import write_text

    tables = write_tables(rows, out_dir)
    if sweep.named:
        starts = f"{len(sweep.starts)} named starts per variant ({', '.join(s['name'] for s in sweep.starts)})"
        per_start = f"## Per start\n\n{start_table(sweep, rows)}\n\n"
    else:
        starts, per_start = f"{len(sweep.starts)} starts per variant (seeded, identical across variants)", ""
    bases = "Base experiment" + ("s" if len(sweep.bases) > 1 else "")
    keys = f" Keys set for every run: `{set_options(sweep.overrides)}`." if sweep.overrides else ""
    summary = out_dir / "summary.md"
    write_text(summary, f"# Sweep {sweep.name}\n\n{bases} {', '.join(f'`{b}`' for b in sweep.bases)}, "
               f"{starts}.{keys} Success: {SUCCESS}.\n\n{summary_table(rows)}\n\n{per_start}![sweep](sweep.png)\n")
    return [*tables, summary, plot_sweep(rows, out_dir / "sweep.png")]
