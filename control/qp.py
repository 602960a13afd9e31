"""The QP zoom-visibility controller: each step solves, over x = [q̇, ζ = ḟ/f, σ],

    min  Σ tasks (feature tracking, zoom reference, damping) + ρ σ + ½ ρ₂ σ²
    s.t. visibility rows (control barrier on the δ_min margin, relaxed by σ ≥ 0),
         joint position/velocity bounds, lens-range and zoom-rate bounds,

either as one weighted sum (``priority = "weighted"``) or with strict priorities (``"strict"``, the
default): hard rows first, then the feature task, then the zoom reference and the damping in the freedom
the feature task leaves. The strict form is two QPs:

    stage 1:  x₁* = argmin ½‖A x + λ s̃‖² + ρ σ + ½ ρ₂ σ² + R(x)   over the hard rows,
    stage 2:  x* = x₁* + N z,  z = argmin (zoom reference + damping)(x₁* + N z)   over the hard rows,

with A = [Ĵ J_cam | f s_f] and N an orthonormal basis of the null space of A (and of the coordinates
whose bounds are equal). Why stage 2 loses nothing of stage 1: without R the stage-1 objective
φ(A x, σ) = ½‖A x + λ s̃‖² + ρ σ + ½ ρ₂ σ² is strictly convex in (A x, σ), so two minimizers x, x' over the
(convex) feasible set have A x = A x' and σ = σ' (otherwise their midpoint would be feasible and strictly
better); the minimizers are exactly {x feasible : A x = A x₁*, σ = σ₁*} = {x₁* + N z feasible} with σ kept
at σ₁*. Stage 2 is always feasible (z = 0 is x₁*), and A (x₁* + N z) = A x₁*: the feature task's value
and the slack are those of stage 1 whatever stage 2 chooses. R is the damping task (μ‖q̇‖² + μ_f ζ² +
μ_N‖N_J q̇‖², the weighted form's): it only makes stage 1 strictly convex in x so that the solvers get a
definite Hessian. Its μ_N part acts on joint motions that leave A x alone, and its μ, μ_f parts change
A x₁* by O(μ/s²) for a singular value s of A — the same slowing of weak directions as the weighted form.
The damping is also stage 2's last term, at weights ≪ the zoom reference's.

Where stage 2 decouples — the invariant spaces (s_f = 0, so e_ζ ∈ null(A)) with Ĵ of full column rank, so
that null(A) = span{(n, 0), e_ζ} with n spanning null(J_cam) (one direction on a 7-joint arm, none on a
6-joint one), and hard rows that move with q̇ only through J_cam — each of its variables is a clamp, in
one compiled kernel (:func:`_decoupled_stage`, its certificates there, its plain form beside it);
anywhere else stage 2 is the QP in z above (:meth:`QPController.second_stage`, against which the tests
also hold the kernel's answer).

Building the problem and solving it are separate (:meth:`QPController.build`, :func:`solver.solve`), so
a problem can be inspected, tested and benchmarked on its own; :meth:`QPController.decode` turns a
solution into the command.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from ..jit import njit
from scipy.linalg import lapack

from ..errors import ConfigError
from .base import Command, StepInput
from .constraints import JointLimits, LensLimits, VisibilityBarrier
from .layout import Layout
from .linalg import MARGIN, RANK_TOLERANCE, ROUNDING, householder, last_column, product, ratio_bound, svd_ratio_bound
from .solver import QPError, QPProblem, solve
from .tasks import FeatureTask


@lru_cache(maxsize=8)
def _box_template(nx: int, sigma: int | None) -> np.ndarray:
    """(lb, ub) rows over x (nx coordinates) before the constraint families narrow them: free, but the slack
    x_σ ∈ [0, 0] if there is one (its barrier opens it to σ ≥ 0); read-only. Keyed on integers, which
    hash without a Python call."""
    box = np.array(((-np.inf,) * nx, (np.inf,) * nx))
    if sigma is not None:
        box[:, sigma] = 0.0
    box.flags.writeable = False
    return box


_FREE = 1e30  #: the right-hand side of a row that does not bind (an infinite bound)
_TOLERANCE = 1e-7  #: a closed-form answer's largest violation of the rows, as :func:`.solver.solve` checks them


@njit(cache=True)
def _decoupled_stage(J: np.ndarray, Js: np.ndarray, s_f: np.ndarray, f: float, H2: np.ndarray, c2: np.ndarray,
                     x1: np.ndarray, lb: np.ndarray, ub: np.ndarray, G: np.ndarray, h: np.ndarray,
                     tolerance: float, x: np.ndarray) -> bool:
    """Stage 2 in closed form where its variables decouple: True and the answer x (x₁* on entry) on the box,
    or False where the structure does not hold (x is then no answer: :meth:`QPController.second_stage`
    follows). The structure, certified at ``MARGIN`` from the rank cut:

    - Ĵ (m × 6, m ≥ 6) and J_camᵀ (nv × 6, nv ∈ {6, 7}) have full column rank, and the product of the lower
      bounds of (σ_6/σ_1)(Ĵ) and (σ_6/σ_1)(J_cam) (:func:`ratio_bound`) is ≥ 100 × the cut; as
      σ_6(Ĵ J_cam) ≥ σ_6(Ĵ) σ_6(J_cam) and σ_1(Ĵ J_cam) ≤ σ_1(Ĵ) σ_1(J_cam), Ĵ J_cam has rank 6 by the cut
      and null(Ĵ J_cam) = null(J_cam);
    - the ζ column f s_f of A is rounding (s_f = 0 in the invariant spaces): ‖f s_f‖ ≤ 1e-12 ‖Ĵ J_cam‖_F/√6
      ≤ 1/100 of the cut, taken as zero; then null(A) = span{(n, 0), e_ζ}, n = Q e_7 of J_camᵀ = Q R
      (:func:`last_column`; no n for nv = 6);
    - no coordinate is fixed (lb = ub), H₂ has no (q̇, ζ) term, so P = Nᵀ H₂ N is diagonal, and the rows G
      do not move with n: |G_{i,q̇} n| ≤ 1e-12 ‖G_{i,q̇}‖₁ (rounding, taken as zero).

    Over z = (α, β), x = x₁* + (α n, β, 0): the joint bounds hold α, the lens bounds and the rows G hold β,
    and each is the clamp of its own optimum −q/P (q = Nᵀ(H₂ x₁* + c₂)) onto its interval, as in
    :func:`.solver._scalar`, with x₁*'s slack in every row clipped at 0 (z = 0 feasible) as in
    :meth:`QPController.second_stage`. The answer is checked like a solver's: the stage-1 problem's
    violation ≤ ``tolerance``."""
    nv = J.shape[1]
    nz = nv + 1
    m, nx = G.shape
    if J.shape[0] != 6 or (nv != 6 and nv != 7) or Js.shape[0] < 6 or not H2[nv, nv] > 0:
        return False
    for i in range(nz):
        if lb[i] == ub[i] or (i < nv and H2[i, nv] != 0.0):
            return False
    zoom2 = 0.0  # ‖f s_f‖²
    for i in range(len(s_f)):
        zoom2 += f * f * s_f[i] * s_f[i]
    if zoom2 != 0.0:  # against ‖Ĵ J_cam‖_F² (s_f = 0, the invariant spaces: nothing to compare)
        A = np.empty((Js.shape[0], nv))
        product(Js, J, A)
        B2 = 0.0
        for i in range(Js.shape[0]):
            for j in range(nv):
                B2 += A[i, j] * A[i, j]
        if not 6.0 * zoom2 <= ROUNDING ** 2 * B2:
            return False
    Jt = np.empty((nv, 6))  # J_camᵀ, C-ordered as every caller of householder passes its matrix
    for i in range(nv):
        for j in range(6):
            Jt[i, j] = J[j, i]
    Vc, Rc = householder(Jt)
    if not ratio_bound(Rc) * ratio_bound(householder(Js)[1]) >= MARGIN * RANK_TOLERANCE:
        return False
    g = np.empty(nz)  # the gradient at x₁* over (q̇, ζ)
    for i in range(nz):
        t = c2[i]
        for j in range(nx):
            t += H2[i, j] * x1[j]
        g[i] = t
    lo, hi = min(lb[nv] - x1[nv], 0.0), max(ub[nv] - x1[nv], 0.0)  # β's interval
    for i in range(m):
        gz = G[i, nv]
        if gz != 0.0:
            r = h[i]
            for j in range(nx):
                r -= G[i, j] * x1[j]
            r = max(r, 0.0)
            if gz > 0:
                hi = min(hi, r / gz)
            else:
                lo = max(lo, r / gz)
    x[nv] += min(max(-g[nv] / H2[nv, nv], lo), hi)
    if nv == 7:
        n = last_column(Vc, Rc)
        for i in range(m):
            t, scale = 0.0, 0.0
            for j in range(nv):
                t += G[i, j] * n[j]
                scale += abs(G[i, j])
            if not abs(t) <= ROUNDING * scale:
                return False
        P, q = 0.0, 0.0
        lo, hi = -np.inf, np.inf  # α's interval
        for i in range(nv):
            t = 0.0
            for j in range(nv):
                t += H2[i, j] * n[j]
            P += n[i] * t
            q += n[i] * g[i]
            if n[i] != 0.0:
                down, up = min(lb[i] - x1[i], 0.0) / n[i], max(ub[i] - x1[i], 0.0) / n[i]
                lo, hi = max(lo, min(down, up)), min(hi, max(down, up))
        if not P > 0:
            return False
        alpha = min(max(-q / P, lo), hi)
        for i in range(nv):
            x[i] += alpha * n[i]
    worst = 0.0
    for i in range(nz):
        x[i] = min(max(x[i], lb[i]), ub[i])
    for i in range(nz, nx):
        worst = max(worst, lb[i] - x[i], x[i] - ub[i])
    for i in range(m):
        t = -h[i]
        for j in range(nx):
            t += G[i, j] * x[j]
        worst = max(worst, t)
    return worst <= tolerance


def _decoupled_stage_reference(J: np.ndarray, Js: np.ndarray, s_f: np.ndarray, f: float, H2: np.ndarray,
                               c2: np.ndarray, x1: np.ndarray, lb: np.ndarray, ub: np.ndarray, G: np.ndarray,
                               h: np.ndarray, tolerance: float, x: np.ndarray) -> bool:
    """The plain form of :func:`_decoupled_stage`: its certificates from singular values, n = null(J_cam) the
    SVD's last right singular vector (its sign does not matter: α n is the same), each clamp in numpy."""
    nv = J.shape[1]
    nz = nv + 1
    if J.shape[0] != 6 or nv not in (6, 7) or len(Js) < 6 or not H2[nv, nv] > 0:
        return False
    if np.any(lb[:nz] == ub[:nz]) or np.any(H2[:nv, nv] != 0.0):
        return False
    zoom2 = f * f * s_f.dot(s_f)
    if zoom2 != 0.0 and not 6.0 * zoom2 <= ROUNDING ** 2 * np.sum(Js.dot(J) ** 2):
        return False
    if not svd_ratio_bound(J.T) * svd_ratio_bound(Js) >= MARGIN * RANK_TOLERANCE:
        return False
    g = H2[:nz].dot(x1) + c2[:nz]  # the gradient at x₁* over (q̇, ζ)
    slack = np.maximum(h - G.dot(x1), 0.0)  # z = 0 feasible
    gz = G[:, nv]
    up, down = gz > 0, gz < 0
    hi = np.min(slack[up] / gz[up], initial=max(ub[nv] - x1[nv], 0.0))  # β's interval
    lo = np.max(slack[down] / gz[down], initial=min(lb[nv] - x1[nv], 0.0))
    x[nv] += min(max(-g[nv] / H2[nv, nv], lo), hi)
    if nv == 7:
        n = np.linalg.svd(J)[2][-1]
        if not np.all(np.abs(G[:, :nv].dot(n)) <= ROUNDING * np.abs(G[:, :nv]).sum(axis=1)):
            return False
        P, q = n.dot(H2[:nv, :nv].dot(n)), n.dot(g[:nv])
        if not P > 0:
            return False
        moving = n != 0.0
        ends = np.array((np.minimum(lb[:nv] - x1[:nv], 0.0), np.maximum(ub[:nv] - x1[:nv], 0.0)))[:, moving] / n[moving]
        alpha = min(max(-q / P, np.max(ends.min(axis=0), initial=-np.inf)), np.min(ends.max(axis=0), initial=np.inf))
        x[:nv] += alpha * n
    x[:nz] = np.clip(x[:nz], lb[:nz], ub[:nz])
    worst = max(0.0, np.max(lb[nz:] - x[nz:], initial=0.0), np.max(x[nz:] - ub[nz:], initial=0.0),
                np.max(G.dot(x) - h, initial=0.0))
    return bool(worst <= tolerance)


@njit(cache=True)
def _active(x: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray, nv: int) -> tuple[int, int, bool]:
    """(rows of G x ≤ h active at x: h − G x < 1e-7 (1 + |h|); joints x_i, i < nv, on a bound:
    |x_i − lb_i| or |x_i − ub_i| ≤ 1e-9 (1 + |bound|); whether ζ = x_nv is on one)."""
    active = 0
    for r in range(G.shape[0]):
        slack = h[r]
        for i in range(len(x)):
            slack -= G[r, i] * x[i]
        if slack < 1e-7 * (1.0 + abs(h[r])):
            active += 1
    joints, zoom = 0, False
    for i in range(nv + 1):
        on = abs(x[i] - lb[i]) <= 1e-9 * (1.0 + abs(lb[i])) or abs(x[i] - ub[i]) <= 1e-9 * (1.0 + abs(ub[i]))
        if i < nv:
            joints += on
        else:
            zoom = on
    return active, joints, zoom


def _active_reference(x: np.ndarray, G: np.ndarray, h: np.ndarray, lb: np.ndarray, ub: np.ndarray,
                      nv: int) -> tuple[int, int, bool]:
    """The plain form of :func:`_active`."""
    rows = int(np.count_nonzero(h - G.dot(x) < 1e-7 * (1.0 + np.abs(h))))
    on = (np.abs(x - lb) <= 1e-9 * (1.0 + np.abs(lb))) | (np.abs(x - ub) <= 1e-9 * (1.0 + np.abs(ub)))
    return rows, int(on[:nv].sum()), bool(on[nv])


@dataclass
class QPController:
    tasks: list  #: objective terms with contribute(H, c, inp, layout) and the stages (1, 2) they belong to
    lens: LensLimits
    visibility: VisibilityBarrier | None = None
    joint_limits: JointLimits | None = None
    solvers: tuple[str, ...] = ("daqp", "piqp")
    priority: str = "strict"  #: "strict" (lexicographic, two stages) or "weighted" (one weighted sum)
    name: str = "qp"
    _layout: Layout | None = field(default=None, repr=False)
    _stage_two: tuple | None = field(default=None, repr=False, compare=False)  #: (H₂, c₂): stage 2's terms, this step
    #: the objective terms by where :meth:`build` adds them: (both stages, stage 1 or the weighted sum, stage 2)
    _terms: tuple = field(init=False, repr=False, compare=False)
    _families: tuple = field(init=False, repr=False, compare=False)  #: :attr:`constraints`

    def __post_init__(self) -> None:
        if self.priority not in ("strict", "weighted"):
            raise ConfigError(f"qp: priority = {self.priority!r} is not allowed; allowed: strict, weighted")
        terms = self.objectives
        if self.priority == "weighted":
            self._terms = ((), tuple(terms), ())
        else:
            self._terms = tuple(tuple(t for t in terms if (1 in t.stages, 2 in t.stages) == stages)
                                for stages in ((True, True), (True, False), (False, True)))
        self._families = tuple(self.constraints)

    def layout(self, nv: int) -> Layout:
        slack = self.visibility is not None
        if self._layout is None or self._layout.nv != nv or self._layout.slack != slack:
            self._layout = Layout(nv, slack)
        return self._layout

    @property
    def constraints(self) -> list:
        """The constraint families (:class:`.contract.Constraint`) in the problem."""
        return [c for c in (self.joint_limits, self.lens, self.visibility) if c is not None]

    @property
    def objectives(self) -> list:
        """The objective terms (:class:`.contract.Objective`): the tasks, then the barrier's slack cost."""
        return self.tasks + ([self.visibility] if self.visibility is not None else [])

    def build(self, inp: StepInput) -> QPProblem:
        """The weighted problem, or stage 1 of the strict one (and stage 2's terms, for :meth:`second_stage`
        and :meth:`decoupled_stage`): the terms of both stages first, computed once, then stage 2's own on
        a copy, then stage 1's own."""
        lay = self.layout(inp.J_cam.shape[1])
        H = np.zeros((lay.nx, lay.nx))
        c = np.zeros(lay.nx)
        both, first, second = self._terms
        for term in both:
            term.contribute(H, c, inp, lay)
        self._stage_two = None
        if self.priority == "strict":
            H2, c2 = H.copy(), c.copy()
            for term in second:
                term.contribute(H2, c2, inp, lay)
            self._stage_two = (H2, c2)
        for term in first:
            term.contribute(H, c, inp, lay)
        box = _box_template(lay.nx, lay.sigma).copy()  # rows lb, ub
        G = h = None
        for family in self._families:
            rows = family.constrain(box, inp, lay)
            if rows is not None:
                G, h = rows if G is None else (np.concatenate((G, rows[0])), np.concatenate((h, rows[1])))
        return QPProblem(H, c, G, h, box[0], box[1])

    def decoupled_stage(self, problem: QPProblem, x1: np.ndarray, inp: StepInput) -> np.ndarray | None:
        """x of the strict problem (after :meth:`build` of the same step) from stage 1's x₁* in closed form
        (:func:`_decoupled_stage`), or None where stage 2 does not decouple (then :meth:`second_stage`)."""
        lay = self._layout
        H2, c2 = self._stage_two
        G, h = (problem.G, problem.h) if problem.G is not None else (np.empty((0, lay.nx)), np.empty(0))
        x = x1.copy()
        decoupled = _decoupled_stage(inp.J_cam, inp.J_s, inp.s_f, inp.f, H2, c2, x1, problem.lb, problem.ub, G, h,
                                     _TOLERANCE, x)
        return x if decoupled else None

    def second_stage(self, problem: QPProblem, x1: np.ndarray, inp: StepInput) -> tuple[QPProblem, np.ndarray] | None:
        """Stage 2 of the strict problem (after :meth:`build` of the same step) as a QP in z, x = x₁* + N z,
        with N; None if A leaves no freedom. With H₂, c₂ stage 2's terms: P = Nᵀ H₂ N and
        q = Nᵀ (H₂ x₁* + c₂) (the gradient at x₁*; σ is kept, so only the (q̇, ζ) rows of H₂ x₁* + c₂ enter)."""
        lay = self._layout
        nz = lay.nv + 1
        lb, ub = problem.lb[:nz], problem.ub[:nz]
        feature = next(t for t in self.tasks if isinstance(t, FeatureTask))
        A = feature.matrix(inp, lay)
        fixed = (lb == ub).nonzero()[0]
        if len(fixed):
            A = np.vstack((A, np.eye(nz)[fixed]))
        if A.shape[0] < nz:
            A = np.vstack((A, np.zeros((nz - A.shape[0], nz))))
        sv, Vt = lapack.dgesdd(A, compute_uv=1, full_matrices=0)[1:3]  # Vt: nz × nz
        rank = int(np.count_nonzero(sv > RANK_TOLERANCE * sv[0])) if sv[0] > 0 else 0
        if rank >= nz:
            return None
        N = Vt[rank:].T  # nz × k, orthonormal
        H2, c2 = self._stage_two
        P = N.T.dot(H2[:nz, :nz].dot(N))
        g = H2[:nz].dot(x1)
        g += c2[:nz]
        q = N.T.dot(g)
        m = 0 if problem.G is None else len(problem.h)
        G = np.empty((2 * nz + m, N.shape[1]))
        h = np.empty(2 * nz + m)
        G[:nz] = N  # lb ≤ x₁* + N z ≤ ub as rows over z
        np.negative(N, out=G[nz:2 * nz])
        x1z = x1[:nz]
        np.subtract(ub, x1z, out=h[:nz])
        np.subtract(x1z, lb, out=h[nz:2 * nz])
        if len(fixed):  # N keeps them
            G[fixed] = G[nz + fixed] = 0.0
            h[fixed] = h[nz + fixed] = _FREE
        if m:
            problem.G[:, :nz].dot(N, out=G[2 * nz:])
            np.subtract(problem.h, problem.G.dot(x1), out=h[2 * nz:])
        np.maximum(h, 0.0, out=h)  # x₁* meets the rows to the solver's tolerance: z = 0 is feasible
        np.minimum(h, _FREE, out=h)
        return QPProblem(P, q, G, h, None, None), N

    def solve(self, inp: StepInput, plain: bool = False) -> tuple[QPProblem, np.ndarray, str, int, float]:
        """(stage-1 or weighted problem, x, solver, solvers failed, solve time); ``plain``: every stage
        through qpsolvers (:func:`.solver.solve`), the reference of the fast paths."""
        problem = self.build(inp)
        x, solver, failures, elapsed = solve(problem, self.solvers, plain=plain)
        if self.priority == "strict" and not plain:
            start = time.perf_counter()
            x2 = self.decoupled_stage(problem, x, inp)
            if x2 is not None:  # the kernel's time is stage 2's solve time
                return problem, x2, solver, failures, elapsed + time.perf_counter() - start
        if self.priority == "strict":
            stage = self.second_stage(problem, x, inp)
            if stage is not None:
                problem2, N = stage
                try:
                    z, _, failures2, elapsed2 = solve(problem2, self.solvers, plain=plain)
                except QPError:  # x₁* is a valid answer: only the secondary objectives are lost this step
                    failures2, elapsed2, z = len(self.solvers), 0.0, None
                failures += failures2
                elapsed += elapsed2
                if z is not None:
                    nz = N.shape[0]
                    x = x.copy()
                    x[:nz] += N.dot(z)
                    # onto the box: stage 2 meets its rows to the solver's tolerance (1e-9), and 1e-9 rad/s
                    # past a joint's bound at every step of a joint held on it adds up to a position 3e-11
                    # past the limit (the change of A x is of the same order)
                    np.maximum(x[:nz], problem.lb[:nz], out=x[:nz])
                    np.minimum(x[:nz], problem.ub[:nz], out=x[:nz])
        return problem, x, solver, failures, elapsed

    def decode(self, x: np.ndarray, inp: StepInput, problem: QPProblem) -> Command:
        """The command of a solution x over [q̇, ζ, σ], with the diagnostics read from its problem
        (:func:`_active`: its active rows and the coordinates at a bound)."""
        lay = self.layout(inp.J_cam.shape[1])
        G, h = (problem.G, problem.h) if problem.G is not None else (np.empty((0, lay.nx)), np.empty(0))
        active_rows, joints_at_bound, zoom_limited = _active(x, G, h, problem.lb, problem.ub, lay.nv)
        xs = x.tolist()
        return Command(qdot=x[lay.qdot].copy(), f_rate=xs[lay.zeta] * inp.f, slack=xs[lay.sigma] if lay.slack else 0.0,
                       active_rows=active_rows, limits_active=joints_at_bound if self.joint_limits is not None else 0,
                       zoom_limited=zoom_limited)

    def command(self, inp: StepInput) -> Command:
        problem, x, solver, failures, elapsed = self.solve(inp)
        cmd = self.decode(x, inp, problem)
        cmd.solve_time, cmd.solver_failures, cmd.solver = elapsed, failures, solver
        return cmd

