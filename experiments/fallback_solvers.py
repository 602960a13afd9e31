"""Which QP solver should back daqp up: every candidate on the same 200 QPs of the tests' family.

    python experiments/fallback_solvers.py

Random joint states around the starts of panda-qp-margin (4 seeds), panda-qp-lens-limit (2) and
ur5-qp-outside (2), 25 each, as tests/unit/test_qp.py draws them; each candidate's answer through
qpsolvers, judged by zoomvs's answer check (violation ≤ 1e-7) and by its objective's gap to daqp's
optimum. Prints failures, the largest relative gap and the solve time (median / p90). docs/performance.md §4.
"""

from __future__ import annotations

import time
import warnings

import numpy as np
import qpsolvers

from zoomvs.arm import ArmPlant
from zoomvs.config import load_experiment
from zoomvs.control import QPController, QPProblem, solve
from zoomvs.plant import has_joints
from zoomvs.simulation import observe, step_input

CANDIDATES = {"piqp (default)": ("piqp", {}),
              "proxqp eps_abs 1e-9": ("proxqp", {"eps_abs": 1e-9}),
              "proxqp eps_abs 1e-8": ("proxqp", {"eps_abs": 1e-8}),
              "clarabel (default)": ("clarabel", {}),
              "osqp 1e-8, polished": ("osqp", {"eps_abs": 1e-8, "eps_rel": 1e-8, "polish": True, "max_iter": 100000})}


def problems(name: str, seed: int, count: int = 25, spread: float = 0.15) -> list[QPProblem]:
    experiment = load_experiment(name, controller="qp")
    sc, robot, controller = experiment.scenario, experiment.robot, experiment.scenario.controller
    assert robot is not None and isinstance(controller, QPController)  # an arm's QP experiment
    s_star = sc.space.features(sc.desired_image())
    eps = sc.make_estimator().eps
    rng = np.random.default_rng(seed)
    start = sc.make_plant()
    assert has_joints(start)
    q0 = start.q
    out = []
    for i in range(count):
        q = np.clip(q0 + (rng.uniform(-spread, spread, len(q0)) if i else 0.0), robot.q_min, robot.q_max)
        plant = ArmPlant(robot, q, rng.uniform(0.012, 0.02) if i else sc.f_start)
        obs = observe(sc, plant, s_star)
        out.append(controller.build(step_input(sc, plant, obs, sc.space.error(obs.lin.s, s_star), eps)))
    return out


def main() -> None:
    family = [p for name, seeds in (("panda-qp-margin", 4), ("panda-qp-lens-limit", 2), ("ur5-qp-outside", 2))
              for seed in range(seeds) for p in problems(name, seed)]
    print(f"{len(family)} problems")
    for label, (name, options) in CANDIDATES.items():
        if name not in qpsolvers.available_solvers:
            print(f"{label:22s} not installed")
            continue
        failures, gaps, times = 0, [], []
        for problem in family:
            x_daqp = solve(problem, ("daqp",))[0]
            objective = lambda x, p=problem: 0.5 * x @ p.P @ x + p.q @ x  # noqa: E731
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                start = time.perf_counter()
                try:
                    solution = qpsolvers.solve_problem(problem, solver=name, **options)  # type: ignore[arg-type]
                except Exception:  # a backend may raise on a hard instance: a failure
                    failures += 1
                    continue
                times.append(time.perf_counter() - start)
            if not solution.found or solution.x is None or not problem.violation(solution.x) <= 1e-7:
                failures += 1
                continue
            gaps.append(abs(objective(solution.x) - objective(x_daqp)) / (1 + abs(objective(x_daqp))))
        us = np.array(times) * 1e6
        print(f"{label:22s} failures {failures:3d}/{len(family)}   objective gap max {max(gaps, default=np.nan):.1e}   "
              f"median {np.median(us):8.0f} µs   p90 {np.percentile(us, 90):8.0f} µs")


if __name__ == "__main__":
    main()
