"""Solving the QP through qpsolvers with a checked answer and a fallback solver.

Problem: minimise ½ xᵀ P x + qᵀ x subject to G x ≤ h and lb ≤ x ≤ ub. The returned point is verified
(largest constraint violation, relative to 1 + |h|) and a failing or inaccurate solve falls back to the
next solver of the list; if none answers, :class:`QPError` carries every solver's status.
"""

from __future__ import annotations

import operator
import time

import numpy as np
import qpsolvers

from ..errors import ConfigError, ZoomvsError

#: solver options that make the answer accurate enough to pass the residual check (1e-7) of :func:`solve`;
#: daqp's default primal tolerance, 1e-6, let a joint held on its bound cross it by up to 1e-6, and every
#: such step fell back to proxqp
SOLVER_OPTIONS = {"daqp": {"primal_tol": 1e-9},
                  "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "polish": True, "max_iter": 100000},
                  "proxqp": {"eps_abs": 1e-9}}


class QPError(ZoomvsError):
    """No solver returned a point that satisfies the constraints."""


class QPProblem(qpsolvers.Problem):
    """A qpsolvers problem without equality rows, handed to the solvers as it is: its arrays are built
    as qpsolvers expects them (matrices 2-D, vectors flat, float64), so qpsolvers' shape checks are not
    repeated every control step."""

    def __init__(self, P: np.ndarray, q: np.ndarray, G: np.ndarray | None, h: np.ndarray | None,
                 lb: np.ndarray, ub: np.ndarray) -> None:
        self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub = P, q, G, h, None, None, lb, ub

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of G x ≤ h and lb ≤ x ≤ ub, in the rows' own units (0 if none)."""
        xs = x.tolist()
        worst = 0.0
        if self.lb is not None:
            worst = max(worst, max(map(operator.sub, self.lb.tolist(), xs)), max(map(operator.sub, xs, self.ub.tolist())))
        if self.G is not None:
            worst = max(worst, max(map(operator.sub, self.G.dot(x).tolist(), self.h.tolist())))
        return float(worst)


def check_solvers(names: tuple[str, ...], where: str) -> tuple[str, ...]:
    """Raise ConfigError unless every name is an installed qpsolvers backend."""
    missing = [n for n in names if n not in qpsolvers.available_solvers]
    if missing:
        raise ConfigError(f"{where}: QP solver {', '.join(map(repr, missing))} is not installed; installed: "
                          f"{', '.join(sorted(qpsolvers.available_solvers))}")
    return names


def solve(problem: QPProblem, solvers: tuple[str, ...], tolerance: float = 1e-7) -> tuple[np.ndarray, str, int, float]:
    """(x, solver used, number of solvers that failed first, solve time in s)."""
    statuses = []
    for failures, name in enumerate(solvers):
        start = time.perf_counter()
        try:
            solution = qpsolvers.solve_problem(problem, solver=name, **SOLVER_OPTIONS.get(name, {}))
        except Exception as exc:  # a backend may raise on a numerically hard instance
            statuses.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        elapsed = time.perf_counter() - start
        if not solution.found or solution.x is None:
            statuses.append(f"{name}: no solution found")
            continue
        violation = problem.violation(solution.x)
        if violation > tolerance:
            statuses.append(f"{name}: constraint violation {violation:.2g} > {tolerance:g}")
            continue
        return solution.x, name, failures, elapsed
    raise QPError("QP not solved: " + "; ".join(statuses))
