"""The QP's fast paths against the plain forms they replace: daqp through its own interface and the
closed-form one-variable solve against qpsolvers (to 1e-9), the stage-2 problem against its plain formula
(to 1e-12), the decoupled stage 2's QR against LAPACK and the SVD (to 1e-12) and its answer against the
SVD's null space and qpsolvers (to 1e-9) on random and controller problems, with every certificate's
fallback, the tasks' terms on the controller's inputs, and the controller's step against its
all-qpsolvers form. Each kernel against its plain numpy form: tests/test_kernels.py."""

import dataclasses

import numpy as np
import pytest
from scipy.linalg import lapack
from test_qp import _inputs

import zoomvs.control.solver as solver_module
from support import decoupled_problem
from zoomvs.config import load_experiment
from zoomvs.control import QPError, QPProblem, solve
from zoomvs.control.linalg import MARGIN, RANK_TOLERANCE, householder, last_column, ratio_bound
from zoomvs.control.qp import _decoupled_stage
from zoomvs.control.tasks import _damping_reference, _normal_equations_reference
from zoomvs.simulation import observe, simulate, step_input


def _random_problem(rng: np.random.Generator, n: int, m: int, bounds: bool) -> QPProblem:
    """A feasible problem around a random x₀: rows G x ≤ h met at x₀ with some active (zero slack),
    bounds with some sides infinite or equal (a fixed coordinate), a definite Hessian of varied scale."""
    L = rng.normal(size=(n, n))
    P = L @ L.T * 10.0 ** rng.uniform(-2, 2) + 1e-3 * np.eye(n)
    q = rng.normal(size=n) * 10.0 ** rng.uniform(-1, 2)
    x0 = rng.normal(size=n)
    G = h = None
    if m:
        G = rng.normal(size=(m, n))
        G[rng.random(m) < 0.1] = 0.0  # rows that do not involve x
        h = G @ x0 + np.where(rng.random(m) < 0.3, 0.0, rng.exponential(size=m))
    lb = ub = None
    if bounds:
        lb = np.where(rng.random(n) < 0.2, -np.inf, x0 - rng.exponential(size=n))
        ub = np.where(rng.random(n) < 0.2, np.inf, x0 + rng.exponential(size=n))
        fixed = rng.random(n) < 0.1
        lb[fixed] = ub[fixed] = x0[fixed]
    return QPProblem(P, q, G, h, lb, ub)


def _agree(x: np.ndarray, reference: np.ndarray, tolerance: float = 1e-9) -> bool:
    return bool(np.max(np.abs(x - reference)) <= tolerance * (1.0 + np.max(np.abs(reference))))


@pytest.mark.parametrize("bounds", [True, False])
def test_daqp_own_interface_gives_the_qpsolvers_answer_on_random_problems(bounds):
    rng = np.random.default_rng(10 + bounds)
    for _ in range(300):
        problem = _random_problem(rng, int(rng.integers(2, 11)), int(rng.integers(0 if bounds else 1, 41)), bounds)
        x, name, failures, _ = solve(problem, ("daqp",))
        x_plain, name_plain, failures_plain, _ = solve(problem, ("daqp",), plain=True)
        assert (name, failures) == (name_plain, failures_plain)
        assert _agree(x, x_plain)


def test_daqp_own_interface_gives_the_qpsolvers_answer_on_the_controllers_problems():
    controller, inputs = _inputs(count=30, seed=5)
    for inp in inputs:
        problem = controller.build(inp)
        assert _agree(solve(problem, ("daqp",))[0], solve(problem, ("daqp",), plain=True)[0])


def test_closed_form_of_one_variable_is_the_solvers_answer():
    rng = np.random.default_rng(12)
    for i in range(500):
        problem = _random_problem(rng, 1, int(rng.integers(1, 30)), bounds=i % 3 == 0)
        x, name, _, _ = solve(problem, ("daqp",))
        assert name == "closed form"
        assert _agree(x, solve(problem, ("daqp",), plain=True)[0])


def test_an_infeasible_problem_of_one_variable_is_left_to_the_solvers():
    problem = QPProblem(np.eye(1), np.zeros(1), np.array([[1.0], [-1.0], [0.0]]), np.array([1.0, -2.0, 0.0]), None, None)
    assert problem.violation(solver_module._scalar(problem)) > 1e-7  # x ≤ 1 and x ≥ 2: the check rejects it
    with pytest.raises(QPError, match="daqp: exit flag"):
        solve(problem, ("daqp",))
    zero_row = QPProblem(np.eye(1), np.zeros(1), np.array([[0.0]]), np.array([-1.0]), None, None)  # 0 ≤ −1
    with pytest.raises(QPError):
        solve(zero_row, ("daqp",))


def test_an_answer_that_is_not_a_number_fails_the_check():
    problem = _random_problem(np.random.default_rng(13), 3, 5, bounds=True)
    assert np.isnan(problem.violation(np.array([0.0, np.nan, 0.0])))  # the solve rejects it


def test_a_daqp_answer_that_fails_the_check_falls_back(monkeypatch):
    problem = _random_problem(np.random.default_rng(14), 6, 20, bounds=True)
    daqp_solve = solver_module._daqp

    def off_by_one(problem, options):
        x, status = daqp_solve(problem, options)
        return x + 1.0, status

    monkeypatch.setattr(solver_module, "_daqp", off_by_one)
    x, name, failures, _ = solve(problem, ("daqp", "piqp"))
    assert (name, failures) == ("piqp", 1) and problem.violation(x) <= 1e-7
    with pytest.raises(QPError, match="daqp: constraint violation"):
        solve(problem, ("daqp",))


def _plain_second_stage(controller, problem: QPProblem, x1: np.ndarray, inp) -> tuple[QPProblem, np.ndarray]:
    """Stage 2 as first written: A by columns, an SVD, P = Nᵀ H₂ N, q = (H₂ N)ᵀ x₁ + Nᵀ (c₂ + H₂,σ x₁,σ)."""
    lay = controller.layout(inp.J_cam.shape[1])
    nz = lay.nv + 1
    A = np.column_stack((inp.J_s.dot(inp.J_cam), inp.s_f * inp.f))
    fixed = np.flatnonzero(problem.lb[:nz] == problem.ub[:nz])
    if len(fixed):
        A = np.vstack((A, np.eye(nz)[fixed]))
    sv, Vt = lapack.dgesdd(A, compute_uv=1, full_matrices=0)[1:3]
    N = Vt[int(np.count_nonzero(sv > 1e-10 * sv[0])):].T
    H2, c2 = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
    for task in controller.objectives:
        if 2 in task.stages:
            task.contribute(H2, c2, inp, lay)
    HN = H2[:nz, :nz].dot(N)
    q = HN.T.dot(x1[:nz]) + N.T.dot(c2[:nz] + H2[:nz, nz:].dot(x1[nz:]))
    G = np.vstack((N, -N, problem.G[:, :nz].dot(N)))
    h = np.concatenate((problem.ub[:nz] - x1[:nz], x1[:nz] - problem.lb[:nz], problem.h - problem.G.dot(x1)))
    G[fixed] = G[nz + fixed] = 0.0
    h[fixed] = h[nz + fixed] = 1e30
    return QPProblem(N.T.dot(HN), q, G, np.clip(h, 0.0, 1e30), None, None), N


@pytest.mark.parametrize("name", ["panda-qp-margin", "ur5-qp-outside"])
def test_stage_two_is_the_plain_stage_two(name):
    """The same problem in z up to the basis of the null space (N = N_plain Q, Q orthogonal when the null
    space has more than one direction): P = Qᵀ P_plain Q, q = Qᵀ q_plain, G = G_plain Q, h = h_plain."""
    controller, inputs = _inputs(name, count=20, seed=6)
    for inp in inputs:
        problem = controller.build(inp)
        x1 = solve(problem, controller.solvers, plain=True)[0]
        fast, N = controller.second_stage(problem, x1, inp)
        plain, N_plain = _plain_second_stage(controller, problem, x1, inp)
        Q = N_plain.T @ N
        assert np.allclose(N_plain @ Q, N, rtol=0, atol=1e-12) and np.allclose(Q.T @ Q, np.eye(len(Q)), atol=1e-12)
        scale = 1.0 + np.abs(plain.P).max() + np.abs(plain.q).max()
        assert np.allclose(fast.P, Q.T @ plain.P @ Q, rtol=0, atol=1e-12 * scale)
        assert np.allclose(fast.q, Q.T @ plain.q, rtol=0, atol=1e-12 * scale)
        assert np.allclose(fast.G, plain.G @ Q, rtol=0, atol=1e-12 * (1.0 + np.abs(plain.G).max()))
        assert np.allclose(fast.h, plain.h, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("name", ["panda-qp-margin", "ur5-qp-outside"])
@pytest.mark.parametrize("priority", ["strict", "weighted"])
def test_the_step_with_the_fast_paths_is_the_plain_step(name, priority):
    controller, inputs = _inputs(name, count=20, seed=7)
    controller = dataclasses.replace(controller, priority=priority)
    for inp in inputs:
        problem, x, solver, failures, _ = controller.solve(inp)
        problem_plain, x_plain, solver_plain, failures_plain, _ = controller.solve(inp, plain=True)
        assert (solver, failures) == (solver_plain, failures_plain) == ("daqp", 0)
        assert np.array_equal(problem.P, problem_plain.P) and np.array_equal(problem.h, problem_plain.h)
        assert _agree(x, x_plain)


def test_householder_qr_is_lapacks_and_its_last_column_is_the_null_direction():
    rng = np.random.default_rng(20)
    for _ in range(200):
        M = rng.normal(size=(int(rng.integers(7, 30)), 6)) * 10.0 ** rng.uniform(-3, 3, size=6)  # columns of varied scale
        V, R = householder(M)
        R_lapack = np.linalg.qr(M, mode="r")  # the same R up to the signs of its rows
        signs = np.sign(np.diag(R)) * np.sign(np.diag(R_lapack))
        assert np.allclose(R, signs[:, None] * R_lapack, rtol=0, atol=1e-12 * np.abs(R_lapack).max())
        y = last_column(V, R)
        assert abs(y @ y - 1.0) <= 1e-12 and np.abs(M.T @ y).max() <= 1e-12 * np.linalg.norm(M)
    for _ in range(200):  # a 6 × 7 J_cam: Q e_7 of J_camᵀ spans null(J_cam), the SVD's last right singular vector
        J = rng.normal(size=(6, 7)) * 10.0 ** rng.uniform(-1, 1)
        n, n_svd = last_column(*householder(J.T)), np.linalg.svd(J)[2][-1]
        assert min(np.abs(n - n_svd).max(), np.abs(n + n_svd).max()) <= 1e-12
    M = rng.normal(size=(8, 6))
    M[:, 2] = 0.0
    V, R = householder(M)  # a zero column: R_22 = 0, and no reflection
    y = last_column(V, R)
    assert R[2, 2] == 0.0 and abs(y @ y - 1.0) <= 1e-12 and ratio_bound(R) == 0.0


def test_ratio_bound_is_within_a_factor_r_below_the_singular_value_ratio():
    rng = np.random.default_rng(21)
    for _ in range(300):
        rows = int(rng.integers(6, 30))
        U, _ = np.linalg.qr(rng.normal(size=(rows, 6)))
        W, _ = np.linalg.qr(rng.normal(size=(6, 6)))
        sv = 10.0 ** rng.uniform(-6, 2, size=6)
        M = U @ np.diag(sv) @ W
        ratio = sv.min() / sv.max()
        assert ratio / 6 * (1 - 1e-9) <= ratio_bound(householder(M)[1]) <= ratio * (1 + 1e-9)
        M[:, 3] = M[:, 0] - 2.0 * M[:, 1]  # rank 5: far below the certificate
        assert not ratio_bound(householder(M)[1]) >= MARGIN * RANK_TOLERANCE
    assert ratio_bound(np.zeros((6, 6))) == 0.0


def _decoupled(a: dict) -> tuple[np.ndarray, bool]:
    """:func:`_decoupled_stage` on the arguments ``a`` at the solver's tolerance: (x, whether it decoupled)."""
    x = a["x1"].copy()
    return x, _decoupled_stage(*a.values(), 1e-7, x)


def _plain_decoupled(a: dict) -> np.ndarray:
    """Stage 2 of the same problem the plain way: N from the SVD of A = [Ĵ J_cam | f s_f] (the 1e-10 cut),
    the QP in z through qpsolvers' daqp, x = x₁ + N z onto the box."""
    nv = a["J"].shape[1]
    nz = nv + 1
    A = np.column_stack((a["Js"] @ a["J"], a["f"] * a["s_f"]))
    sv, Vt = np.linalg.svd(A)[1:]
    N = Vt[int(np.count_nonzero(sv > 1e-10 * sv[0])):].T
    x1, G = a["x1"], a["G"]
    P = N.T @ a["H2"][:nz, :nz] @ N
    q = N.T @ (a["H2"][:nz] @ x1 + a["c2"][:nz])
    Gz = np.vstack((N, -N, G[:, :nz] @ N))
    hz = np.clip(np.r_[a["ub"][:nz] - x1[:nz], x1[:nz] - a["lb"][:nz], a["h"] - G @ x1], 0.0, 1e30)
    z = solve(QPProblem(P, q, Gz, hz, None, None), ("daqp",), plain=True)[0]
    x = x1.copy()
    x[:nz] = np.clip(x1[:nz] + N @ z, a["lb"][:nz], a["ub"][:nz])
    return x


@pytest.mark.parametrize("nv", [6, 7])
def test_the_decoupled_stage_two_is_the_plain_one_on_random_problems(nv):
    rng = np.random.default_rng(22 + nv)
    for _ in range(300):
        a = decoupled_problem(rng, nv)
        x, decoupled = _decoupled(a)
        assert decoupled and _agree(x, _plain_decoupled(a))


def test_the_decoupled_stage_two_declines_where_its_structure_does_not_hold():
    """Each certificate of :func:`_decoupled_stage` fails alone, and the stage falls to the general path."""
    rng = np.random.default_rng(23)
    changes = {
        "s_f ≠ 0 (pixel features)": lambda a: a["s_f"].__setitem__(0, 1e-3),
        "Ĵ of rank 5": lambda a: a["Js"].__setitem__((slice(None), 5), a["Js"][:, 0]),
        "a fixed joint": lambda a: a["ub"].__setitem__(2, a["lb"][2]),
        "a fixed zoom": lambda a: a["ub"].__setitem__(7, a["lb"][7]),
        "a row moving with null(J_cam)": lambda a: a["G"].__setitem__((0, slice(0, 7)), rng.normal(size=7)),
        "a (q̇, ζ) term in H₂": lambda a: a["H2"].__setitem__((1, 7), 1e-3),
    }
    for label, change in changes.items():
        a = decoupled_problem(rng, 7)
        while len(a["h"]) == 0:
            a = decoupled_problem(rng, 7)
        assert _decoupled(a)[1], label
        change(a)
        assert not _decoupled(a)[1], label
    for nv in (5, 8):  # J_cam of rank 5, or two joint directions: not decoupled
        assert not _decoupled(decoupled_problem(rng, nv))[1]


@pytest.mark.parametrize("name", ["panda-qp-margin", "panda-qp-lens-limit", "ur5-qp-outside"])
def test_the_decoupled_stage_two_is_the_plain_stage_two_on_the_controllers_problems(name):
    controller, inputs = _inputs(name, count=20, seed=8)
    for inp in inputs:
        problem, x_plain = controller.solve(inp, plain=True)[:2]
        x1 = solve(problem, controller.solvers, plain=True)[0]
        x = controller.decoupled_stage(problem, x1, inp)
        assert x is not None and _agree(x, x_plain)


@pytest.mark.parametrize("space", ["pixel", "three-point"])
def test_stage_two_takes_the_general_path_where_it_does_not_decouple(space):
    """Pixel features (s_f ≠ 0) and the literal three-point space (a rank-deficient Ĵ): the SVD's null
    space and the solvers, and the step is still the plain step — to 1e-9, or to the round-off the
    Hessian's conditioning allows (κ(P) ε: the pixel QPs have κ ≈ 1e9, and two daqp calls on them differ
    by up to 7e-9 under OpenBLAS's Haswell kernels)."""
    controller, inputs = _inputs("panda-qp-margin", count=5, seed=9, overrides={"features": {"space": space}})
    for inp in inputs:
        problem = controller.build(inp)
        assert controller.decoupled_stage(problem, solve(problem, controller.solvers)[0], inp) is None
        tolerance = max(1e-9, np.linalg.cond(problem.P) * np.finfo(float).eps)
        assert _agree(controller.solve(inp)[1], controller.solve(inp, plain=True)[1], tolerance)


@pytest.mark.parametrize("name", ["panda-qp-margin", "ur5-qp-outside"])
def test_the_tasks_terms_are_their_plain_forms_on_the_controllers_inputs(name):
    """The feature and damping tasks' contributions (their gain, weight and damping parameters passed to the
    kernels) against the plain forms on the same parameters, to 1e-12 of the terms' scale."""
    controller, inputs = _inputs(name, count=20, seed=10)
    feature, damping = controller.tasks[0], controller.tasks[1]
    lay = controller.layout(inputs[0].J_cam.shape[1])
    for inp in inputs:
        H, c = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
        feature.contribute(H, c, inp, lay)
        damping.contribute(H, c, inp, lay)
        H_plain, c_plain = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
        s = inp.s_tilde
        _normal_equations_reference(H_plain, c_plain, inp.J_s, inp.J_cam, inp.s_f, inp.f, s,
                                    feature.gain(np.sqrt(s @ s)), feature.weight)
        _damping_reference(H_plain, inp.J_cam, damping.mu, damping.mu_zoom, damping.mu_null)
        assert np.allclose(H, H_plain, rtol=0, atol=1e-12 * np.abs(H_plain).max())
        assert np.allclose(c, c_plain, rtol=0, atol=1e-12 * np.abs(c_plain).max())


@pytest.mark.slow
@pytest.mark.parametrize("name", ["panda-qp-lens-limit", "panda-qp-joint-limit", "ur5-qp-joint-limit"])
def test_the_decoupled_stage_two_is_the_plain_step_on_a_replayed_run(name):
    """The controller's inputs of a recorded run (joint positions, focal length and depth estimate of every
    25th step; the zoom on its bound, joints on theirs and visibility rows active at some of them): stage 2
    decouples at each, with the plain step's answer."""
    sc = load_experiment(name).scenario
    log = simulate(sc).log
    s_star, plant, controller = sc.space.features(sc.desired_image()), sc.make_plant(), sc.controller
    for k in range(0, len(log.t), 25):
        plant.set_state(log.q[k], float(log.f[k]))
        obs = observe(sc, plant, s_star)
        inp = step_input(sc, plant, obs, sc.space.error(obs.lin.s, s_star), log.eps_hat[k])
        problem, x_plain = controller.solve(inp, plain=True)[:2]
        x = controller.decoupled_stage(problem, solve(problem, controller.solvers)[0], inp)
        assert x is not None and _agree(x, x_plain)

