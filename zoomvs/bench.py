"""``zoomvs bench paper``: per-step timing of the control step on the states of a real simulation-2 run,
and the wall time of whole runs. Figures are medians and p90 over many repetitions (never a test)."""

from __future__ import annotations

import time

import numpy as np

from .config import load_experiment
from .control import StepInput
from .depth import DepthObservation
from .simulation import simulate
from .spaces import linearize


def _stats(samples_s: np.ndarray) -> str:
    us = np.asarray(samples_s) * 1e6
    return f"median {np.median(us):8.1f} µs   p90 {np.percentile(us, 90):8.1f} µs"


def time_control_step(experiment: str = "paper-sim2", steps: int = 5000) -> dict[str, np.ndarray]:
    """Replay the recorded states of one run and time each part of the control step on them:
    features + Jacobian, depth update, zoom rule, control law, and the whole step."""
    sc = load_experiment(experiment).scenario
    run = simulate(sc)
    log, cam, space = run.log, sc.camera, sc.space
    s_star = space.features(sc.desired_image())
    estimator = sc.make_estimator()
    J_cam = sc.make_plant().camera_jacobian()
    parts = {name: np.empty(steps) for name in ("features+jacobian", "depth update", "margin δ", "control law", "whole step")}
    n_log = len(log.t)
    prev = None
    clock = time.perf_counter
    for i in range(steps):
        k = i % n_log
        if k == 0:
            prev = None
        p = np.c_[log.p[k], np.ones(len(log.p[k]))]
        f = float(log.f[k])
        t0 = clock()
        lin = linearize(space, p, cam.intrinsics(f), f)
        s_tilde = space.error(lin.s, s_star)
        t1 = clock()
        if prev is None:
            obs = DepthObservation(s_tilde, log.eps_true[k])
        else:
            obs = DepthObservation(s_tilde, log.eps_true[k], space.error(lin.s, prev[0]) / sc.dt, prev[1], prev[2], sc.dt)
        eps = estimator.update(obs)
        J = lin.jacobian(eps)
        t2 = clock()
        delta = cam.border_distance(p)
        t3 = clock()
        cmd = sc.controller.command(StepInput(s_tilde, J, lin.s_f, lin.pixel_jacobian(eps), p, lin.d, J_cam, None, f, delta, sc.dt))
        twist = J_cam @ cmd.qdot
        prev = (lin.s, lin.regressor(twist[:3]), lin.J_R @ twist[3:] + lin.s_f * cmd.f_rate)
        t4 = clock()
        parts["features+jacobian"][i] = t1 - t0
        parts["depth update"][i] = t2 - t1
        parts["margin δ"][i] = t3 - t2
        parts["control law"][i] = t4 - t3
        parts["whole step"][i] = t4 - t0
    return parts


def bench_paper(steps: int = 5000, repeats: int = 7) -> None:
    for experiment in ("paper-sim2", "paper-sim2-moment"):
        parts = time_control_step(experiment, steps)
        print(f"{experiment}: one control step over {steps} steps (states replayed from a recorded run)")
        for name, samples in parts.items():
            print(f"  {name:20s} {_stats(samples)}")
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
