"""Solving the QP with a checked answer and a fallback solver.

Problem: minimise ½ xᵀ P x + qᵀ x subject to G x ≤ h and lb ≤ x ≤ ub. The returned point is verified
(largest constraint violation, in the rows' own units) and a failing or inaccurate solve falls back to the
next solver of the list; if none answers, :class:`QPError` carries every solver's status.

Fast paths, each checked like a solver's answer: daqp is called through its C function (:func:`_daqp`,
:mod:`.daqp_direct`; daqp's Python interface, :func:`_daqp_wrapper`, where that is not available), since
qpsolvers' conversions and checks around it cost more than daqp itself on these problems (≈ 8 µs per
call) and daqp's own wrapper ≈ 2 µs more than its ≈ 5–7 µs C call; a problem in
one variable (stage 2's general path, :meth:`.qp.QPController.second_stage`, when the feature task leaves one
direction free) is a clamp (:func:`_scalar`). Every other solver goes through
qpsolvers, and so does every problem with ``plain=True`` (the reference form of the fast paths). The
answer check (:func:`_violation`) and daqp's bound vectors (:func:`_daqp_bounds`) are compiled loops.
"""

from __future__ import annotations

import time
from typing import cast

import daqp
import numpy as np
import qpsolvers

from ..errors import ConfigError, ZoomvsError
from ..jit import njit
from . import daqp_direct

#: solver options that make the answer accurate enough to pass the residual check (1e-7) of :func:`solve`;
#: daqp's default primal tolerance, 1e-6, let a joint held on its bound cross it by up to 1e-6, and every
#: such step fell back. The fallback, piqp (interior point), needs none: on 200 Panda and UR5 QPs of the tests'
#: family it failed none, within 6e-9 (relative) of daqp's optimum, 0.11 ms median; proxqp at eps_abs = 1e-9
#: ran out of iterations on 9 of them on an AMD EPYC (1e-8: none, 1.3 ms median, 7 ms p90); osqp failed 34
SOLVER_OPTIONS = {"daqp": {"primal_tol": 1e-9},
                  "osqp": {"eps_abs": 1e-8, "eps_rel": 1e-8, "polish": True, "max_iter": 100000},
                  "proxqp": {"eps_abs": 1e-8}}
_DAQP_FREE = 1e30  #: daqp's infinity: a bound at or beyond it does not bind
_NONE = np.empty(0)  #: the rows or bounds of a problem without them; read-only
_NONE.flags.writeable = False


class QPError(ZoomvsError):
    """No solver returned a point that satisfies the constraints."""


class QPProblem(qpsolvers.Problem):
    """A qpsolvers problem without equality rows, handed to the solvers as it is: its arrays are built
    as qpsolvers expects them (matrices 2-D, vectors flat, float64), so qpsolvers' shape checks are not
    repeated every control step."""

    def __init__(self, P: np.ndarray, q: np.ndarray, G: np.ndarray | None, h: np.ndarray | None,
                 lb: np.ndarray | None, ub: np.ndarray | None) -> None:
        self.P, self.q, self.G, self.h, self.A, self.b, self.lb, self.ub = P, q, G, h, None, None, lb, ub

    def violation(self, x: np.ndarray) -> float:
        """Largest violation of G x ≤ h and lb ≤ x ≤ ub, in the rows' own units (0 if none, NaN if x has
        a NaN): :func:`_violation`."""
        G, h = (self.G, self.h) if self.G is not None else (np.empty((0, len(x))), _NONE)
        lb, ub = (self.lb, self.ub) if self.lb is not None else (_NONE, _NONE)
        return _violation(x, G, h, lb, ub)


@njit(cache=True)
def _violation(x: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """max(0, lb − x, x − ub, G x − h) over the bounds and rows given (lb, ub empty: none); NaN if a
    residual is NaN."""
    worst = 0.0
    for i in range(len(lb)):
        for r in (lb[i] - x[i], x[i] - ub[i]):
            if r > worst or r != r:
                worst = r
    for i in range(len(h)):
        r = -h[i]
        for j in range(len(x)):
            r += G[i, j] * x[j]
        if r > worst or r != r:
            worst = r
    return worst


def _violation_reference(x: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> float:
    """The plain form of :func:`_violation`: the largest of 0 and every residual (np.max keeps a NaN)."""
    bounded = x[:len(lb)]
    return float(np.max(np.concatenate(((0.0,), lb - bounded, bounded - ub, G.dot(x) - h))))


def check_solvers(names: tuple[str, ...], where: str) -> tuple[str, ...]:
    """Raise ConfigError unless every name is an installed qpsolvers backend."""
    missing = [n for n in names if n not in qpsolvers.available_solvers]
    if missing:
        raise ConfigError(f"{where}: QP solver {', '.join(map(repr, missing))} is not installed; installed: "
                          f"{', '.join(sorted(qpsolvers.available_solvers))}")
    return names


def _daqp(problem: QPProblem, options: dict) -> tuple[np.ndarray | None, str]:
    """daqp on blower ≤ [I; G] x ≤ bupper, the bounds lb ≤ x ≤ ub first (daqp reads the entries of bupper
    and blower beyond G's rows as bounds on x), G x ≤ h with the lower side free (−1e30): (x, "") if the
    exit flag is positive (an optimum), else (None, the flag). daqp's C function on a workspace of the
    problem's size (:mod:`.daqp_direct`), or :func:`_daqp_wrapper` where that is not available."""
    if not daqp_direct.AVAILABLE:
        return _daqp_wrapper(problem, options)
    P, q, G = cast(np.ndarray, problem.P), problem.q, cast("np.ndarray | None", problem.G)  # QPProblem's are arrays
    lb, ub = (problem.lb, problem.ub) if problem.lb is not None else (_NONE, _NONE)
    h = _NONE if G is None or problem.h is None else problem.h
    ws = daqp_direct.workspace(len(q), len(lb) + len(h), len(lb))
    ws.H[...] = P
    ws.f[...] = q
    if G is not None:
        ws.A[...] = G
    _daqp_bounds(lb, ub, h, ws.b)
    exitflag = ws.solve(options)  # every row an inequality
    return (ws.x.copy(), "") if exitflag > 0 else (None, f"exit flag {exitflag}")


def _daqp_wrapper(problem: QPProblem, options: dict) -> tuple[np.ndarray | None, str]:
    """:func:`_daqp` through ``daqp.solve``, daqp's Python interface: the plain form of the direct call."""
    n, G = len(problem.q), problem.G
    G, h = (G, problem.h) if G is not None and problem.h is not None else (np.empty((0, n)), _NONE)
    lb, ub = (problem.lb, problem.ub) if problem.lb is not None and problem.ub is not None else (_NONE, _NONE)
    b = np.empty((2, len(lb) + len(h)))  # rows bupper, blower
    _daqp_bounds(lb, ub, h, b)
    x, _, exitflag, _ = daqp.solve(problem.P, problem.q, G, b[0], b[1], **options)  # every row an inequality
    return (x, "") if exitflag > 0 else (None, f"exit flag {exitflag}")


@njit(cache=True)
def _daqp_bounds(lb: np.ndarray, ub: np.ndarray, h: np.ndarray, b: np.ndarray) -> None:
    """daqp's (bupper, blower) as the rows of b (2 × (len(lb) + len(h))), in place, for lb ≤ x ≤ ub (empty:
    no bounds) and G x ≤ h: the bounds first, then the rows with their lower side free (−``_DAQP_FREE``)."""
    ms = len(lb)
    for i in range(ms):
        b[0, i], b[1, i] = ub[i], lb[i]
    for i in range(len(h)):
        b[0, ms + i], b[1, ms + i] = h[i], -_DAQP_FREE


def _daqp_bounds_reference(lb: np.ndarray, ub: np.ndarray, h: np.ndarray, b: np.ndarray) -> None:
    """The plain form of :func:`_daqp_bounds`."""
    b[0] = np.concatenate((ub, h))
    b[1] = np.concatenate((lb, np.full(len(h), -_DAQP_FREE)))


def _scalar(problem: QPProblem) -> np.ndarray | None:
    """A problem in one variable in closed form: x = min(max(−q/P, lo), hi), [lo, hi] the interval of
    lb ≤ x ≤ ub and of the rows g x ≤ h with g ≠ 0 (x ≤ h/g for g > 0, x ≥ h/g for g < 0); None if P ≤ 0.
    An empty interval (infeasible rows, or rows active at one point to rounding) and the rows g = 0 are
    left to the answer check."""
    P = problem.P[0, 0]
    if not P > 0:
        return None
    lo, hi = (-np.inf, np.inf) if problem.lb is None or problem.ub is None else (problem.lb[0], problem.ub[0])
    if problem.G is not None and problem.h is not None:
        g, h = np.asarray(problem.G)[:, 0], problem.h
        up, down = g > 0, g < 0
        hi = np.minimum.reduce(h[up] / g[up], initial=hi)
        lo = np.maximum.reduce(h[down] / g[down], initial=lo)
    return np.array((min(max(-problem.q[0] / P, lo), hi),))


def solve(problem: QPProblem, solvers: tuple[str, ...], tolerance: float = 1e-7,
          plain: bool = False) -> tuple[np.ndarray, str, int, float]:
    """(x, solver used, number of solvers that failed first, solve time in s). A problem in one variable is
    solved in closed form first (solver "closed form"; the solvers if that fails); ``plain``: every problem
    through qpsolvers."""
    if len(problem.q) == 1 and not plain:
        start = time.perf_counter()
        x = _scalar(problem)
        elapsed = time.perf_counter() - start
        if x is not None and problem.violation(x) <= tolerance:
            return x, "closed form", 0, elapsed
    statuses = []
    for failures, name in enumerate(solvers):
        options = SOLVER_OPTIONS.get(name, {})
        start = time.perf_counter()
        try:
            if name == "daqp" and not plain:
                x, status = _daqp(problem, options)
            else:
                solution = qpsolvers.solve_problem(problem, solver=name, **options)  # type: ignore[arg-type]  # qpsolvers types **kwargs narrowly
                x, status = (solution.x if solution.found else None), "no solution found"
        except Exception as exc:  # a backend may raise on a numerically hard instance
            statuses.append(f"{name}: {type(exc).__name__}: {exc}")
            continue
        elapsed = time.perf_counter() - start
        if x is None:
            statuses.append(f"{name}: {status}")
            continue
        violation = problem.violation(x)
        if not violation <= tolerance:  # a NaN fails too
            statuses.append(f"{name}: constraint violation {violation:.2g} > {tolerance:g}")
            continue
        return x, name, failures, elapsed
    raise QPError("QP not solved: " + "; ".join(statuses))
