"""Strict priorities in the QP (the feature task before the zoom reference) and the adaptive servo gain."""

import dataclasses

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.control import AdaptiveGain, FixedGain, solve
from zoomvs.errors import ConfigError
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate
from zoomvs.sweep import load_sweep, overrides_of

from test_qp import _inputs


def _ablation_run(start_id: int, zoom: str, **controller):
    """One run of ablation-visibility (QP, visibility rows) on a start, with [controller] keys replaced."""
    sweep = load_sweep("ablation-visibility", count=start_id + 1)
    overrides = overrides_of({"controller": "qp", "zoom": zoom, "visibility": True}, sweep.run)
    overrides["start"] = dict(sweep.starts[start_id]["start"])
    overrides["controller"].update(controller)
    return simulate(load_experiment(sweep.base, overrides=overrides).scenario)


@pytest.mark.parametrize("zoom_reference", ["rule", "resolution"])
def test_stage_two_keeps_the_feature_task_value_and_the_slack_of_stage_one(zoom_reference):
    controller, inputs = _inputs(count=20, seed=3)
    controller = dataclasses.replace(controller, tasks=[dataclasses.replace(t, reference=zoom_reference)
                                                        if hasattr(t, "reference") else t for t in controller.tasks])
    assert controller.priority == "strict"
    moved = 0
    for inp in inputs:
        problem = controller.build(inp)
        x1 = solve(problem, ("daqp",))[0]
        _, x, _, failures, _ = controller.solve(inp)
        assert failures == 0
        A = np.column_stack((inp.J_s @ inp.J_cam, inp.s_f * inp.f))
        assert np.max(np.abs(A @ (x - x1)[:-1])) <= 1e-9 * (1.0 + np.max(np.abs(A @ x1[:-1])))
        assert x[-1] == x1[-1]  # the slack is stage 1's
        assert problem.violation(x) <= 1e-8  # and stage 2 met every hard row
        moved += np.max(np.abs(x - x1)) > 1e-6  # stage 2 did something (the zoom, the null motion)
    assert moved >= 3


def test_the_stages_terms_follow_the_controllers_priority():
    """The terms :meth:`QPController.build` adds, computed once per controller: strict, the damping in both
    stages, the feature task and the slack cost in stage 1, the zoom reference in stage 2; weighted (also
    through dataclasses.replace, as the bench builds it), every term in one sum — the Hessian of their
    contributions, which stage 1 plus stage 2's own terms add up to."""
    controller, (inp,) = _inputs()
    both, first, second = controller._terms
    names = lambda terms: [type(t).__name__ for t in terms]  # noqa: E731
    assert (names(both), names(first), names(second)) == (["DampingTask"], ["FeatureTask", "VisibilityBarrier"],
                                                          ["ZoomTask"])
    weighted = dataclasses.replace(controller, priority="weighted")
    assert weighted._terms == ((), tuple(controller.objectives), ())
    lay = controller.layout(inp.J_cam.shape[1])
    H, c = np.zeros((lay.nx, lay.nx)), np.zeros(lay.nx)
    for term in controller.objectives:
        term.contribute(H, c, inp, lay)
    problem = weighted.build(inp)
    assert np.array_equal(problem.P, H) and np.array_equal(problem.q, c) and weighted._stage_two is None
    strict = controller.build(inp)
    H2, c2 = controller._stage_two
    for term in second:
        term.contribute(strict.P, strict.q, inp, lay)
    for term in first:
        term.contribute(H2, c2, inp, lay)
    for total in (strict.P, H2):  # the same sum in another order
        assert np.allclose(total, H, rtol=0, atol=1e-15 * np.abs(H).max())


def test_stage_two_takes_the_zoom_reference_where_the_task_leaves_it_free():
    """Invariant features do not see the zoom (s_f = 0): with the rows slack, ζ is the reference."""
    controller, inputs = _inputs(count=10, seed=4)
    zoom_task = next(t for t in controller.tasks if hasattr(t, "reference"))
    hit = 0
    for inp in inputs:
        problem = controller.build(inp)
        _, x, _, _, _ = controller.solve(inp)
        if problem.G is not None and np.min(problem.h - problem.G @ x) < 1e-6:
            continue  # a visibility row binds: ζ is not free
        lo, hi = problem.lb[7], problem.ub[7]
        ref = min(max(zoom_task.reference_rate(inp.delta), lo), hi)
        assert x[7] == pytest.approx(ref, abs=1e-3 * (1.0 + abs(ref)))
        hit += 1
    assert hit >= 3


def test_strict_priorities_converge_where_the_weighted_resolution_zoom_stalls():
    """Resolution-seeking zoom without a band: the weighted sum lets zooming in win near the goal (stall
    far from it); the strict form only zooms in the freedom the feature task leaves, and converges."""
    weighted = _ablation_run(1, "qp-resolution", priority="weighted", zoom_band=0.0)
    strict = _ablation_run(1, "qp-resolution", priority="strict", zoom_band=0.0)
    assert weighted.outcome == "stall"
    assert strict.outcome == "converged", strict.message
    rule = _ablation_run(1, "rule")
    assert strict.log.f[-1] > rule.log.f[-1] + 1e-3  # and it ends zoomed in further than the paper's rule


def test_the_resolution_zoom_leaves_the_band_above_delta_min():
    run = _ablation_run(1, "qp-resolution", zoom_band=20.0)
    assert run.outcome == "converged", run.message
    log, delta_min = run.log, run.scenario.zoom.margins.delta_min
    zoom_in = log.f_rate[:-1] > 1e-9 * log.f[:-1]
    assert zoom_in.any()
    assert np.all(log.delta[:-1][zoom_in] > delta_min + 20.0 - 1e-9)
    assert np.all(log.delta[np.argmax(log.delta >= delta_min):] >= delta_min)


def test_adaptive_gain_values_and_slope():
    g = AdaptiveGain(4.0, 0.5, 20.0)
    assert g(0.0) == pytest.approx(4.0, rel=1e-15)
    assert g(1e6) == pytest.approx(0.5, rel=1e-15)
    h = 1e-7
    assert (g(h) - g(0.0)) / h == pytest.approx(-20.0, rel=1e-5)
    norms = np.linspace(0.0, 3.0, 301)
    values = np.array([g(e) for e in norms])
    assert np.all(np.diff(values) < 0) and np.all(values > 0.5)
    assert AdaptiveGain(0.7, 0.7, 1.0)(0.3) == 0.7  # λ₀ = λ∞: a constant
    assert FixedGain(0.3)(123.0) == 0.3


def test_the_adaptive_gain_starts_smoothly_and_the_fixed_gain_does_not():
    g = AdaptiveGain(4.0, 0.5, 20.0, rise_time=0.1)
    steady = g(0.2)
    assert g(0.2, 0.0) == 0.0
    assert g(0.2, 0.1) == pytest.approx((1 - np.exp(-1)) * steady, rel=1e-14)
    assert g(0.2, 3.0) == pytest.approx(steady, rel=1e-12)
    assert np.all(np.diff([g(0.2, t) for t in np.linspace(0, 1, 101)]) > 0)
    assert AdaptiveGain(4.0, 0.5, 20.0, rise_time=0.0)(0.2, 0.0) == steady  # τ = 0: a step
    assert FixedGain(0.3)(1.0, 0.0) == 0.3  # the paper's λ from t = 0


@pytest.mark.parametrize("keys, message", [
    ({"gain_zero": 0.4, "gain_infinity": 0.5}, "controller.gain_zero (0.4) must be at least controller.gain_infinity (0.5)"),
    ({"gain_slope": float("nan")}, "controller.gain_slope must be a finite number"),
    ({"gain_infinity": 0.0}, "controller.gain_infinity must be positive"),
    ({"gain_zero": "fast"}, "controller.gain_zero must be a number"),
    ({"gain_rise": -0.1}, "controller.gain_rise must be non-negative (got -0.1)"),
    ({"priority": "lexicographic"}, "controller.priority"),
    ({"gain": "fast"}, 'controller.gain must be a positive finite number (a fixed gain) or "adaptive"'),
    ({"gain": -0.3}, "controller.gain must be positive (got -0.3)"),
    ({"gain": float("inf")}, "controller.gain must be a finite number (got inf)"),
])
def test_bad_gain_and_priority_keys_are_one_message_naming_key_and_file(keys, message):
    with pytest.raises(ConfigError) as info:
        load_experiment("panda-qp-lens-limit", overrides={"controller": keys})
    assert message in str(info.value) and "panda-qp" in str(info.value)
    assert "\n" not in str(info.value)


def test_a_number_is_a_fixed_gain_and_the_paper_experiments_keep_theirs():
    assert load_experiment("paper-sim2").scenario.controller.gain == FixedGain(0.3)
    assert isinstance(load_experiment("panda-qp-lens-limit").scenario.controller.tasks[0].gain, AdaptiveGain)
    fixed = load_experiment("panda-qp-lens-limit", overrides={"controller": {"gain": 0.3}}).scenario.controller
    assert fixed.tasks[0].gain == FixedGain(0.3)
    adaptive = load_experiment("paper-sim2", overrides={"controller": {"gain": "adaptive", "gain_zero": 3.0}})
    assert adaptive.scenario.controller.gain == AdaptiveGain(3.0, 0.5, 20.0, 0.1)


@pytest.mark.slow
@pytest.mark.parametrize("law", ["qp", "pseudo-inverse"])
def test_adaptive_gain_shortens_convergence(law):
    fixed = _ablation_run(2, "rule", law=law, gain=0.3)
    adaptive = _ablation_run(2, "rule", law=law)
    assert fixed.outcome == adaptive.outcome == "converged"
    assert adaptive.log.t[-1] < 0.5 * fixed.log.t[-1]
    v_max = adaptive.scenario.robot.v_max
    if law == "qp":
        assert np.all(np.abs(adaptive.log.qdot) <= v_max * (1 + 1e-9))
    assert np.max(np.abs(adaptive.log.qdot) / v_max) < 1.0


@pytest.mark.parametrize("zoom", ["rule", "qp-resolution"])
@pytest.mark.parametrize("start_id", [0, 47])
def test_starts_that_stalled_on_a_false_depth_equilibrium_converge_with_the_scaled_depth_gains(start_id, zoom):
    """ablation-visibility starts 0 and 47 stalled 9.3 mm and 75 mm from the goal with the dimensional depth
    gains (25× weaker at the Panda's scale), with no visibility row active: Ĵ(ε̂)ᵀs̃ = 0 for a wrong ε̂. With
    the dimensionless gains they converge, in seconds, without losing a point."""
    run = _ablation_run(start_id, zoom)
    summary = summarize(run)
    assert run.outcome == "converged", run.message
    assert summary["time_to_converge_s"] < 12.0 and summary["time_lost_s"] == 0.0
    assert summary["joints"]["steps_outside_limits"] == 0
