"""The QP zoom-visibility controller: each step solves, over x = [q̇, ζ = ḟ/f, σ],

    min  Σ tasks (feature tracking, zoom reference, damping) + ρ σ + ½ ρ₂ σ²
    s.t. visibility rows (control barrier on the δ_min margin, relaxed by σ ≥ 0),
         joint position/velocity bounds, lens-range and zoom-rate bounds.

Building the problem and solving it are separate (:meth:`QPController.build`, :func:`solver.solve`), so
a problem can be inspected, tested and benchmarked on its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from .base import Command, StepInput
from .constraints import JointLimits, LensLimits, VisibilityBarrier
from .layout import Layout
from .solver import QPProblem, solve


@lru_cache(maxsize=8)
def _box_template(nv: int, slack: bool) -> np.ndarray:
    """(lb, ub) rows over x = [q̇, ζ, σ] before the step's bounds (ζ's are set every step): q̇ free,
    0 ≤ σ (σ = 0 without the visibility rows); read-only."""
    box = np.array(((-np.inf,) * nv + (np.nan, 0.0), (np.inf,) * nv + (np.nan, np.inf if slack else 0.0)))
    box.flags.writeable = False
    return box


@dataclass
class QPController:
    tasks: list  #: objects with contribute(H, c, inp, layout)
    lens: LensLimits
    visibility: VisibilityBarrier | None = None
    joint_limits: JointLimits | None = None
    solvers: tuple[str, ...] = ("daqp", "proxqp")
    name: str = "qp"
    _layout: Layout | None = field(default=None, repr=False)

    def layout(self, nv: int) -> Layout:
        if self._layout is None or self._layout.nv != nv:
            self._layout = Layout(nv)
        return self._layout

    def build(self, inp: StepInput) -> QPProblem:
        lay = self.layout(inp.J_cam.shape[1])
        H = np.zeros((lay.nx, lay.nx))
        c = np.zeros(lay.nx)
        for task in self.tasks:
            task.contribute(H, c, inp, lay)
        box = _box_template(lay.nv, self.visibility is not None).copy()  # rows lb, ub
        if self.joint_limits is not None and inp.q is not None:
            box[:, lay.qdot] = self.joint_limits.bounds(inp.q, inp.dt)
        box[0, lay.zeta], box[1, lay.zeta] = self.lens.bounds(inp.f, inp.dt)
        if self.visibility is not None:
            G, h = self.visibility.rows(inp, lay)
            self.visibility.contribute(H, c, lay)
        else:
            G = h = None
            H[lay.sigma, lay.sigma] += 1.0
        return QPProblem(H, c, G, h, box[0], box[1])

    def command(self, inp: StepInput) -> Command:
        problem = self.build(inp)
        x, solver, failures, elapsed = solve(problem, self.solvers)
        lay = self._layout
        active_rows = 0
        if problem.G is not None:
            active_rows = int(np.count_nonzero(problem.h - problem.G.dot(x) < 1e-7 * (1.0 + np.abs(problem.h))))
        xs = x.tolist()
        at_bound = [abs(xi - lo) <= 1e-9 * (1.0 + abs(lo)) or abs(xi - hi) <= 1e-9 * (1.0 + abs(hi))
                    for xi, lo, hi in zip(xs, problem.lb.tolist(), problem.ub.tolist())]
        joints_at_bound = sum(at_bound[lay.qdot]) if self.joint_limits is not None else 0
        return Command(qdot=x[lay.qdot].copy(), f_rate=xs[lay.zeta] * inp.f, slack=xs[lay.sigma],
                       solve_time=elapsed, active_rows=active_rows, limits_active=joints_at_bound,
                       zoom_limited=at_bound[lay.zeta], solver_failures=failures, solver=solver)
