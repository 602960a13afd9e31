"""daqp's C function called directly (zoomvs/control/daqp_direct.py) against ``daqp.solve``, daqp's Python
interface and the plain form of the call: the same exit flags and answers (to 1e-12) on random problems
of changing sizes and on the controller's problems, daqp's settings by name, and the wrapper where the
direct call is not available."""

import numpy as np
import pytest
from test_qp import _inputs
from test_qp_fast_path import _random_problem

import zoomvs.control.solver as solver_module
from zoomvs.control import QPProblem, daqp_direct, solve

OPTIONS = solver_module.SOLVER_OPTIONS["daqp"]


def _same(direct: tuple, wrapper: tuple) -> bool:
    (x, status), (x_ref, status_ref) = direct, wrapper
    if x is None or x_ref is None:
        return x is None and x_ref is None and status == status_ref
    return status == status_ref and bool(np.max(np.abs(x - x_ref)) <= 1e-12 * (1.0 + np.max(np.abs(x_ref))))


def test_the_direct_call_is_available_with_the_daqp_the_project_pins():
    assert daqp_direct.AVAILABLE, f"daqp {daqp_direct._version()} installed; the direct call mirrors daqp 0.11"


@pytest.mark.parametrize("bounds", [True, False])
def test_the_direct_call_is_daqp_solve_on_random_problems(bounds):
    """Sizes change from one problem to the next and come back, so workspaces are made and reused; some
    problems are infeasible (rows that do not involve x with h < 0), where both give daqp's exit flag."""
    rng = np.random.default_rng(30 + bounds)
    flags = set()
    for _ in range(400):
        problem = _random_problem(rng, int(rng.integers(1, 11)), int(rng.integers(0 if bounds else 1, 41)), bounds)
        if rng.random() < 0.1 and problem.G is not None:  # 0 x ≤ −1: infeasible
            problem.G[0], problem.h[0] = 0.0, -1.0
        direct = solver_module._daqp(problem, OPTIONS)
        assert _same(direct, solver_module._daqp_wrapper(problem, OPTIONS))
        flags.add(direct[0] is None)
    assert flags == {True, False}  # both outcomes met


def test_the_direct_call_is_daqp_solve_on_the_controllers_problems():
    for name in ("panda-qp-margin", "ur5-qp-outside"):
        controller, inputs = _inputs(name, count=20, seed=8)
        for inp in inputs:
            problem = controller.build(inp)
            assert _same(solver_module._daqp(problem, OPTIONS), solver_module._daqp_wrapper(problem, OPTIONS))


def test_the_direct_call_reads_daqps_settings_by_name():
    problem = _random_problem(np.random.default_rng(32), 5, 12, bounds=True)
    for options in ({}, {"primal_tol": 1e-9, "iter_limit": 1}, {"primal_tol": 1e-6, "eps_prox": 0.0}):
        assert _same(solver_module._daqp(problem, options), solver_module._daqp_wrapper(problem, options))
    with pytest.raises(TypeError, match="daqp: unknown setting 'primal_tolerance'"):
        solver_module._daqp(problem, {"primal_tolerance": 1e-9})


def test_without_the_direct_call_the_wrapper_answers(monkeypatch):
    problem = _random_problem(np.random.default_rng(33), 6, 20, bounds=True)
    direct = solve(problem, ("daqp",))
    calls = []
    wrapper = solver_module._daqp_wrapper
    monkeypatch.setattr(daqp_direct, "AVAILABLE", False)
    monkeypatch.setattr(solver_module, "_daqp_wrapper", lambda *args: calls.append(args) or wrapper(*args))
    x, name, failures, _ = solve(problem, ("daqp",))
    assert len(calls) == 1 and (name, failures) == ("daqp", 0) and np.array_equal(x, direct[0])


def test_the_workspaces_of_a_thread_are_kept_for_a_few_sizes():
    sizes = [(3, 3 + m, 3) for m in range(2 * daqp_direct._SIZES)]
    for size in sizes:
        assert daqp_direct.workspace(*size) is daqp_direct.workspace(*size)
    assert len(daqp_direct._local.cache) <= daqp_direct._SIZES
    problem = QPProblem(np.eye(2), np.array([1.0, -1.0]), None, None, np.zeros(2), np.ones(2))
    assert np.array_equal(solve(problem, ("daqp",))[0], [0.0, 1.0])
