"""The QP zoom-visibility controller: constraints, solver agreement, slack, and the least-squares limit."""

import dataclasses

import numpy as np
import pytest

from zoomvs.arm import ArmPlant
from zoomvs.config import load_experiment
from zoomvs.control import DampingTask, FeatureTask, LensLimits, QPController, least_squares, solve
from zoomvs.simulation import observe, step_input


def _inputs(name="panda-qp-margin", count=1, seed=0, spread=0.15, f_range=(0.012, 0.02), overrides=None):
    """(controller, [StepInput]) at random configurations around the experiment's start (``overrides``: as
    for :func:`load_experiment`)."""
    experiment = load_experiment(name, controller="qp", overrides=overrides)
    sc, robot = experiment.scenario, experiment.robot
    s_star = sc.space.features(sc.desired_image())
    eps = sc.make_estimator().eps
    rng = np.random.default_rng(seed)
    q0 = sc.make_plant().q
    inputs = []
    for i in range(count):
        q = np.clip(q0 + (rng.uniform(-spread, spread, len(q0)) if i else 0.0), robot.q_min, robot.q_max)
        plant = ArmPlant(robot, q, rng.uniform(*f_range) if i else sc.f_start)
        obs = observe(sc, plant, s_star)
        inputs.append(step_input(sc, plant, obs, sc.space.error(obs.lin.s, s_star), eps))
    return sc.controller, inputs


def test_daqp_solution_satisfies_the_constraints_to_1e_8():
    controller, inputs = _inputs(count=30)
    for inp in inputs:
        problem = controller.build(inp)
        x, solver, failures, _ = solve(problem, ("daqp",))
        assert solver == "daqp" and failures == 0
        assert np.max(problem.G @ x - problem.h) <= 1e-8
        assert np.all(x >= problem.lb - 1e-8) and np.all(x <= problem.ub + 1e-8)


def test_the_fallback_solver_answers_where_daqp_does_with_its_optimum():
    """What zoomvs relies on from its fallback (piqp, interior point): a point that passes the answer check
    (:func:`solve` verifies it) and is optimal to 1e-7 of the objective (relative), on random Panda states
    where daqp answers too. The optimizer itself is not compared: weakly observed directions make the
    objective flat there, and where a solver stops in a flat valley is its own business."""
    controller, inputs = _inputs(count=15, seed=1)
    assert controller.solvers == ("daqp", "piqp")
    for inp in inputs:
        problem = controller.build(inp)
        objective = lambda x: 0.5 * x @ problem.P @ x + problem.q @ x  # noqa: E731
        x_daqp = solve(problem, ("daqp",))[0]
        x_fallback = solve(problem, ("piqp",))[0]
        assert abs(objective(x_fallback) - objective(x_daqp)) <= 1e-7 * (1.0 + abs(objective(x_daqp)))


def test_start_inside_the_margin_uses_no_slack_and_a_violating_one_is_recovered_by_slack():
    controller, (inp,) = _inputs("panda-qp")
    assert inp.delta > 40.0
    assert controller.command(inp).slack == 0.0
    # the margin violated, the zoom frozen and the joints nearly locked: the barrier rows cannot hold,
    # the slack takes the difference (no exception)
    controller, (inp,) = _inputs("panda-qp-margin")
    assert inp.delta < 40.0
    stuck = dataclasses.replace(controller, lens=LensLimits(0.005, 0.05, 0.0),
                                joint_limits=dataclasses.replace(controller.joint_limits, v_max=np.full(7, 1e-6)))
    cmd = stuck.command(inp)
    alpha, worst = controller.visibility.alpha, 40.0 + controller.visibility.buffer - inp.delta
    assert cmd.slack == pytest.approx(alpha * worst, rel=0.05) and np.all(np.abs(cmd.qdot) <= 1e-6 + 1e-12)


def test_without_constraints_and_regularization_the_qp_twist_is_the_pseudo_inverse_twist():
    """min ½‖Ĵ J_cam q̇ + λ s̃‖² is the least-squares problem of the pseudo-inverse law."""
    controller, inputs = _inputs(count=5, seed=2)
    bare = QPController(tasks=[FeatureTask(0.3), DampingTask(1e-10, 1e-10)], lens=LensLimits(0.005, 0.05, 0.01))
    for inp in inputs:
        twist_qp = inp.J_cam @ bare.command(inp).qdot
        twist_pinv = inp.J_cam @ -least_squares(inp.J_s @ inp.J_cam, 0.3 * inp.s_tilde)
        assert np.allclose(twist_qp, twist_pinv, atol=1e-5 * np.abs(twist_pinv).max())
        # and, for a full-rank Ĵ, it is the camera twist −Ĵ⁺ λ s̃ mapped through J_cam⁺
        assert np.allclose(twist_pinv, -least_squares(inp.J_s, 0.3 * inp.s_tilde), rtol=1e-6, atol=1e-12)


def test_visibility_rows_are_the_image_margins():
    controller, (inp,) = _inputs()
    G, h = controller.visibility.rows(inp, controller.layout(inp.J_cam.shape[1]))
    u, v = inp.p[0, 0], inp.p[0, 1]
    alpha, d = controller.visibility.alpha, controller.visibility.delta_min + controller.visibility.buffer
    assert np.allclose(h[:4], alpha * np.array([u - d, v - d, 512 - d - u, 512 - d - v]))
    nv = inp.J_cam.shape[1]
    rates = inp.J_p @ inp.J_cam  # rows u̇_1, v̇_1, …
    assert np.allclose(G[0, :nv], -rates[0]) and G[0, nv] == -inp.dp_dlnf[0] and G[0, nv + 1] == -1.0
    assert np.allclose(G[1, :nv], -rates[1]) and np.allclose(G[2, :nv], rates[0]) and np.allclose(G[3, :nv], rates[1])
    assert np.all(G[:, nv + 1] == -1.0)


def test_damping_leaves_the_camera_motion_alone_in_the_null_space():
    """μ_N ‖N q̇‖² with N the projector onto J_cam's null space: H's null-space part, nothing else."""
    controller, (inp,) = _inputs()
    lay = controller.layout(7)
    task = DampingTask(0.0, 0.0, 1.0)
    H, c = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
    task.contribute(H, c, inp, lay)
    N = H[:7, :7]
    assert np.allclose(N @ N, N, atol=1e-7) and np.allclose(inp.J_cam @ N, 0.0, atol=1e-7)
    assert np.linalg.matrix_rank(N, tol=1e-6) == 1  # a 7-joint arm has one redundant direction


def test_joint_limits_bound_the_velocities():
    controller, (inp,) = _inputs()
    lim = controller.joint_limits
    q = lim.q_max - 1e-3
    lb, ub = lim.bounds(q, 0.01)
    assert np.allclose(ub, np.minimum(lim.v_max, 0.5 * 1e-3 / 0.01)) and np.all(lb <= 0)
    beyond = lim.q_max + 0.1  # already past the limit: it may only come back
    lb, ub = lim.bounds(beyond, 0.01)
    assert np.all(ub == 0.0) and np.all(lb < 0.0)


def test_fallback_solver_is_recorded(monkeypatch):
    import zoomvs.control.solver as solver_module

    controller, (inp,) = _inputs()
    original = solver_module.qpsolvers.solve_problem

    def failing_daqp(problem, solver, **kw):
        if solver == "daqp":
            raise RuntimeError("simulated failure")
        return original(problem, solver=solver, **kw)

    def failing_direct_daqp(problem, options):
        raise RuntimeError("simulated failure")

    monkeypatch.setattr(solver_module.qpsolvers, "solve_problem", failing_daqp)
    monkeypatch.setattr(solver_module, "_daqp", failing_direct_daqp)  # daqp's own interface, the default path
    cmd = controller.command(inp)
    assert cmd.solver == "piqp" and cmd.solver_failures == 1  # strict: daqp failed in stage 1, stage 2 decouples
    import zoomvs.control.qp as qp_module

    monkeypatch.setattr(qp_module, "_decoupled_stage", lambda *args: False)  # stage 2 through the solvers
    cmd = controller.command(inp)
    assert cmd.solver == "piqp" and cmd.solver_failures == 2  # daqp failed in both stages
    cmd = dataclasses.replace(controller, priority="weighted").command(inp)
    assert cmd.solver == "piqp" and cmd.solver_failures == 1
