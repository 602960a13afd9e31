"""``zoomvs bench paper|panda``: per-step timing of the control step on the states of a recorded run,
and (paper) the wall time of whole runs. Figures are medians and p90 over many repetitions, printed;
never a test.

The states (camera pose or joint positions, focal length) of one simulation are replayed in a loop,
so every part is timed on realistic inputs: kinematics (arm), features and Jacobians, depth update,
controller (for the QP: assembly and solve separately), and the whole step. A QP controller's step
(assembly and every stage) is also timed on the same states in each form — strict and weighted
priorities, each with the fast paths and through qpsolvers only (``plain``: stage 2 through the SVD's
null space, the reference of the fast paths) — in turn at every step, so that their ratios are measured in
one process, with the share of steps whose stage 2 decoupled (closed form, :func:`.control.qp._decoupled_stage`).
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np
import qpsolvers

from .config import load_experiment
from .control import QPError, solve
from .depth import DepthObservation
from .simulation import observe, simulate, step_input


def _stats(samples_s: np.ndarray) -> str:
    us = np.asarray(samples_s) * 1e6
    return f"median {np.median(us):8.1f} µs   p90 {np.percentile(us, 90):8.1f} µs"


def _qp_forms(controller) -> dict:
    """The QP step (assembly, then every stage) of ``controller`` in each form, by label."""
    forms = {}
    for priority in ("strict", "weighted"):
        form = dataclasses.replace(controller, priority=priority)
        forms[priority] = form.solve
        forms[f"{priority}, plain"] = lambda inp, form=form: form.solve(inp, plain=True)
    return forms


def time_control_step(experiment: str, steps: int = 5000) -> tuple[dict[str, np.ndarray], list, dict[str, np.ndarray], tuple[int, int]]:
    """Replay the recorded states of one run ``steps`` times in total and time each part of the step.
    Returns the samples per part, the QP problems met (for the per-solver comparison), for a QP
    controller the samples of its step in each form (:func:`_qp_forms`; empty otherwise) and, under strict
    priorities, (steps whose stage 2 decoupled, steps sampled) over the same sampled steps as the problems."""
    sc = load_experiment(experiment).scenario
    run = simulate(sc)
    log, space = run.log, sc.space
    s_star = space.features(sc.desired_image(), sc.desired_intrinsics())
    plant, estimator = sc.make_plant(), sc.make_estimator()
    is_qp = sc.controller.name == "qp"
    names = ["kinematics", "features+jacobians", "depth update"] + (["qp assembly", "qp solve"] if is_qp else ["control law"])
    parts = {name: np.empty(steps) for name in names + ["whole step"]}
    forms = _qp_forms(sc.controller) if is_qp else {}
    labels = list(forms)
    form_samples = {label: np.empty(steps) for label in labels}
    problems, prev, clock = [], None, time.perf_counter
    decoupled = sampled = 0
    arm = log.q.shape[1] > 0
    for i in range(steps):
        k = i % len(log.t)
        if k == 0:
            prev = None
        t0 = clock()
        plant.set_state(log.q[k] if arm else log.X_WC[k], float(log.f[k]))
        t1 = clock()
        obs = observe(sc, plant, s_star)
        s_tilde = space.error(obs.lin.s, s_star)
        t2 = clock()
        depth_obs = DepthObservation(s_tilde, obs.eps_true) if prev is None else DepthObservation(
            s_tilde, obs.eps_true, space.error(obs.lin.s, prev[0]) / sc.dt, prev[1], prev[2], sc.dt)
        eps = estimator.update(depth_obs)
        t3 = clock()
        inp = step_input(sc, plant, obs, s_tilde, eps)
        if is_qp:
            problem = sc.controller.build(inp)
            t4 = clock()
            problem, x = sc.controller.solve(inp)[:2]  # builds stage 1 again, then solves both stages
            t5 = clock()
            cmd = sc.controller.decode(x, inp, problem)
            qdot, f_rate = cmd.qdot, cmd.f_rate
            if i % 10 == 0:
                problems.append(problem)
                if sc.controller.priority == "strict":
                    x1 = solve(problem, sc.controller.solvers)[0]
                    decoupled += sc.controller.decoupled_stage(problem, x1, inp) is not None
                    sampled += 1
            for j in range(len(labels)):  # each form in turn, starting with another one at every step
                label = labels[(i + j) % len(labels)]
                start = clock()
                forms[label](inp)
                form_samples[label][i] = clock() - start
        else:
            t4 = t3
            cmd = sc.controller.command(inp)
            qdot, f_rate = cmd.qdot, cmd.f_rate
            t5 = clock()
        twist = inp.J_cam @ qdot
        prev = (obs.lin.s, obs.lin.regressor(twist[:3]), obs.lin.J_R @ twist[3:] + obs.lin.s_f * f_rate)
        parts["kinematics"][i] = t1 - t0
        parts["features+jacobians"][i] = t2 - t1 + (t4 - t3 if not is_qp else 0.0)
        parts["depth update"][i] = t3 - t2
        if is_qp:
            parts["qp assembly"][i] = t4 - t3  # stage 1's build
            parts["qp solve"][i] = t5 - t4  # the controller's whole solve: stage 1's build, stage 1, stage 2
        else:
            parts["control law"][i] = t5 - t3
        parts["whole step"][i] = (t5 - t0) - (t4 - t3 if is_qp else 0.0)  # with one build, as in a run
    return parts, problems, form_samples, (decoupled, sampled)


def _print_parts(experiment: str, parts: dict[str, np.ndarray]) -> None:
    print(f"{experiment}: one control step over {len(parts['whole step'])} steps (states replayed from a recorded run)")
    for name, samples in parts.items():
        print(f"  {name:20s} {_stats(samples)}")


def _print_forms(experiment: str, forms: dict[str, np.ndarray], decoupled: tuple[int, int]) -> None:
    print(f"{experiment}: the QP step (assembly and every stage) on the same states in each form "
          f"(plain: every solve through qpsolvers, stage 2 through the SVD's null space); stage 2 decoupled "
          f"(closed form) on {decoupled[0]} of {decoupled[1]} sampled steps")
    for label, samples in forms.items():
        print(f"  {label:20s} {_stats(samples)}")
    median = {label: np.median(samples) for label, samples in forms.items()}
    print(f"  strict ÷ weighted: {median['strict'] / median['weighted']:.2f} (medians); strict ÷ weighted, plain: "
          f"{median['strict'] / median['weighted, plain']:.2f}; strict, plain ÷ strict: "
          f"{median['strict, plain'] / median['strict']:.2f}")


def bench_solvers(problems: list, label: str) -> None:
    """Solve the same QP problems with every installed solver (and daqp through qpsolvers, plain): time,
    failures and worst violation."""
    print(f"{label}: each installed QP solver on the same {len(problems)} problems")
    runs = [(name, False) for name in sorted(qpsolvers.available_solvers)]
    if "daqp" in qpsolvers.available_solvers:
        runs.insert(1 + runs.index(("daqp", False)), ("daqp", True))
    for name, plain in runs:
        times, failures, worst = [], 0, 0.0
        for problem in problems:
            start = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    x = solve(problem, (name,), tolerance=np.inf, plain=plain)[0]
            except QPError:
                failures += 1
                continue
            times.append(time.perf_counter() - start)
            worst = max(worst, problem.violation(x))
        timing = _stats(np.array(times)) if times else "no solution"
        print(f"  {name + (', plain' if plain else ''):12s} {timing}   failures {failures}   worst constraint violation {worst:.1e}")


def bench_paper(steps: int = 5000, repeats: int = 7) -> None:
    for experiment in ("paper-sim2", "paper-sim2-moment"):
        _print_parts(experiment, time_control_step(experiment, steps)[0])
    sc = load_experiment("paper-sim2").scenario
    walls, n_steps = [], 0
    for _ in range(repeats):
        run = simulate(sc)
        walls.append(run.wall_time)
        n_steps = len(run.log.t)
    walls = np.array(walls)
    print(f"paper-sim2: whole simulation ({n_steps} steps, plant and logging included) over {repeats} runs: "
          f"median {np.median(walls):.3f} s   p90 {np.percentile(walls, 90):.3f} s   "
          f"({np.median(walls) / n_steps * 1e6:.0f} µs per step; the paper reports 21.82 s in MATLAB)")


def bench_panda(steps: int = 5000, repeats: int = 0) -> None:
    for experiment in ("panda-qp-lens-limit", "ur5-qp-outside"):
        parts, problems, forms, decoupled = time_control_step(experiment, steps)
        _print_parts(experiment, parts)
        _print_forms(experiment, forms, decoupled)
        bench_solvers(problems, experiment)


def bench_sweep(name: str = "ablation-visibility", starts: int = 4, workers: int = 0) -> None:
    """Runs per second of a fixed sweep (its first ``starts`` starts) inline (1 process) and on ``workers``
    local processes (default: all cores), the parallel efficiency (runs/s on k ÷ (k × runs/s on 1)),
    measured in one call, and the time the whole sweep would take at the measured rate."""
    import os
    import tempfile
    from concurrent.futures import ProcessPoolExecutor

    from .sweep import InlineExecutor, load_sweep, run_sweep, same_runs

    k = workers or os.cpu_count() or 1
    full = load_sweep(name)
    sweep = load_sweep(name, count=starts)
    distinct = sum(1 for variant, first in same_runs(sweep).items() if variant == first)
    runs = distinct * starts  # variants that give the same runs run once
    rates = {}
    for label, make in (("1 process", InlineExecutor), (f"{k} processes", lambda: ProcessPoolExecutor(k))):
        with tempfile.TemporaryDirectory() as out, make() as executor:
            start = time.perf_counter()
            run_sweep(sweep, executor, Path(out), progress=False)
            rates[label] = runs / (time.perf_counter() - start)
        print(f"{name} ({runs} runs): {label}: {rates[label]:.2f} runs/s")
    efficiency = rates[f"{k} processes"] / (k * rates["1 process"])
    print(f"parallel efficiency on {k} processes: {efficiency:.2f}")
    total = distinct * len(full.starts)
    print(f"projected: the whole {name} ({len(full.starts)} starts, {total} runs) in "
          f"{total / rates[f'{k} processes'] / 60:.1f} min on {k} processes")
