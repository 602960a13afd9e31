"""The outcomes the other tests claim follow from their scenarios, not from round-off.

Each experiment whose outcome or figures another test asserts on is run again from a start moved by
1e-12: the joint configuration (or the free camera's pose, by exp6 of a twist) 1e-12 away and f0 × (1 +
1e-12). A different BLAS kernel or compiler changes results by about as much. The outcome class must be
the same, the run must end at the same time to within 1 %, and every figure asserted elsewhere must stay
on the same side of its threshold and agree to 0.1 % (or 1e-6 absolute; the runs here agree to 1e-8). A
chaotic run fails here on any machine, not only on one whose BLAS rounds differently: the old
panda-qp-null-drift pseudo-inverse run, which went through the Panda's elbow singularity, stalled at
t = 21 s with its elbow 0.20 rad inside its limit, or 0.05 rad inside, or converged 1.45 rad past it,
depending on the direction of the 1e-12 move.
"""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate

from support import run_experiment

EPS = 1e-12


def _error_mm(run, s):
    return max(s["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm"))


def _delta_after_recovery(run, s):
    """Smallest δ − δ_min once every point was outside the δ_min margin (negative: a point re-entered)."""
    delta, delta_min = run.log.delta, run.scenario.zoom.margins.delta_min
    return float(delta[int(np.argmax(delta >= delta_min)):].min() - delta_min)


def _delta_after_inside(run, s):
    """Smallest δ once every point was in the image (negative: a point was lost again)."""
    return float(run.log.delta[int(np.argmax(run.log.delta >= 0)):].min())


#: figure name -> figure of (run, summary)
FIGURES = {
    "error_mm": _error_mm,
    "rotation_rad": lambda run, s: s["final"]["rotation_rad"],
    "yaw_off_0.3_rad": lambda run, s: abs(s["final"]["yaw_rad"] - 0.3),
    "error_norm": lambda run, s: s["final"]["error_norm"],
    "final_f_mm": lambda run, s: s["final"]["f_mm"],
    "min_delta_px": lambda run, s: s["min_delta_px"],
    "delta_after_recovery_px": _delta_after_recovery,
    "delta_after_inside_px": _delta_after_inside,
    "time_outside_image_s": lambda run, s: s["time_outside_image_s"],
    "points_outside_at_start": lambda run, s: s["points_outside_at_start"],
    "slack_max": lambda run, s: s["slack_max"],
    "solver_failures": lambda run, s: s["solver_failures"],
    "min_joint_margin_rad": lambda run, s: s["joints"]["min_margin_rad"],
    "steps_outside_limits": lambda run, s: s["joints"]["steps_outside_limits"],
    "max_speed_ratio": lambda run, s: s["joints"]["max_speed_ratio"],
    "steps_on_a_joint_bound": lambda run, s: int((run.log.limits_active > 0).sum()),
    "f_off_lens_limit_m": lambda run, s: float(np.abs(run.log.f - run.scenario.camera.f_range[0]).max()),
}

#: the claims of tests/test_manipulator_experiments.py's generic QP check, as (figure, threshold)
QP = [("error_mm", 0.1), ("rotation_rad", 1e-4), ("delta_after_recovery_px", 0.0), ("steps_outside_limits", 0),
      ("max_speed_ratio", 1.0 + 1e-9), ("solver_failures", 0)]
#: tests/test_paper_simulations.py's claims on the observable variants
OBSERVABLE = [("error_mm", 0.01), ("rotation_rad", 1e-5), ("time_outside_image_s", 0.0)]
LITERAL = [("error_norm", 1e-6), ("yaw_off_0.3_rad", 1e-6), ("error_mm", 0.1)]
F20 = [("points_outside_at_start", 0), ("time_outside_image_s", 0.0), ("time_outside_image_s", 5.0),
       ("delta_after_inside_px", 0.0)]

#: (experiment, controller or None for the file's, [(figure, threshold)]): every run whose outcome another
#: test asserts (the QP's generic checks, the pseudo-inverse law's failures, the paper's simulations)
CASES = [
    ("panda-qp-wrist-limit", "pseudo-inverse", [("min_joint_margin_rad", -0.3), ("steps_outside_limits", 0)]),
    ("panda-qp-wrist-limit", None, QP + [("steps_on_a_joint_bound", 1000)]),
    ("panda-qp-joint-limit", "pseudo-inverse", [("steps_outside_limits", 0)]),
    ("panda-qp-joint-limit", None, QP + [("steps_on_a_joint_bound", 50)]),
    ("ur5-qp-joint-limit", "pseudo-inverse", [("steps_outside_limits", 0)]),
    ("ur5-qp-joint-limit", None, QP + [("steps_on_a_joint_bound", 50)]),
    ("panda-qp-lens-limit", "pseudo-inverse", [("points_outside_at_start", 0), ("time_outside_image_s", 1.0)]),
    ("panda-qp-lens-limit", None, QP + [("time_outside_image_s", 0.0), ("f_off_lens_limit_m", 1e-8)]),
    ("panda-qp", None, QP + [("slack_max", 0.0)]),
    ("panda-qp-margin", None, QP),
    ("panda-qp-outside", None, QP),
    ("ur5-qp", None, QP + [("slack_max", 0.0)]),
    ("ur5-qp-outside", None, QP),
    ("paper-sim1", None, OBSERVABLE),
    ("paper-sim2", None, OBSERVABLE + [("final_f_mm", 15.0), ("min_delta_px", 40.0)]),
    ("paper-sim3", None, OBSERVABLE),
    ("paper-sim1-moment", None, OBSERVABLE),
    ("paper-sim2-moment", None, OBSERVABLE),
    ("paper-sim3-moment", None, OBSERVABLE),
    ("paper-sim1-literal", None, LITERAL),
    ("paper-sim2-literal", None, LITERAL),
    ("paper-sim3-literal", None, LITERAL),
    ("paper-sim2-f20", None, F20),
    ("paper-sim2-f20-moment", None, F20),
    ("paper-sim2-pixel", None, []),
    ("paper-sim1-depth-noise", None, [("error_mm", 0.1)]),
    ("paper-sim2-depth-noise", None, [("error_mm", 0.01)]),
    ("paper-sim2-half-turn-moment", None, []),  # the stall at the antipode of the plain moment space
    ("paper-sim2-half-turn-moment-angle", None, [("error_mm", 0.01), ("rotation_rad", 3e-5)]),
]


def cached_run(name, controller):
    """The unperturbed run, shared with the other test modules (same cache key as their calls)."""
    return run_experiment(name) if controller is None else run_experiment(name, controller=controller)


def move_start(scenario, seed=0):
    """Replace the scenario's start by one EPS away in a random direction: q + EPS·u for an arm, X_WC ·
    exp6(EPS·u) for a free camera (u a unit vector), and f0 × (1 + EPS)."""
    rng = np.random.default_rng(seed)
    make_plant = scenario.make_plant
    plant = make_plant()
    if hasattr(plant, "q"):
        u = rng.standard_normal(len(plant.q))
        state = plant.q + EPS * u / np.linalg.norm(u)
    else:
        u = rng.standard_normal(6)
        state = plant.X_WC @ pin.exp6(EPS * u / np.linalg.norm(u)).homogeneous
    f_start = scenario.f_start * (1 + EPS)

    def make_moved_plant():
        moved = make_plant()
        moved.set_state(state, f_start)
        return moved

    scenario.make_plant = make_moved_plant
    scenario.X_start, scenario.f_start = make_moved_plant().X_WC, f_start
    return scenario


def test_a_moved_start_is_eps_away():
    arm, camera = load_experiment("panda-qp-wrist-limit").scenario, load_experiment("paper-sim2").scenario
    q, X, f = arm.make_plant().q, camera.X_start, camera.f_start
    assert np.linalg.norm(move_start(arm).make_plant().q - q) == pytest.approx(EPS, rel=1e-3)
    moved = move_start(camera).make_plant()
    assert np.linalg.norm(pin.log6(np.linalg.inv(X) @ moved.X_WC).vector) == pytest.approx(EPS, rel=1e-3)
    assert moved.f == pytest.approx(f * (1 + EPS), rel=1e-15) and moved.f != f


@pytest.mark.parametrize("name, controller, claims", CASES, ids=[f"{n}-{c or 'file'}" for n, c, _ in CASES])
def test_the_outcome_survives_a_start_moved_by_round_off(name, controller, claims):
    run, summary = cached_run(name, controller)
    moved = simulate(move_start(load_experiment(name, controller=controller).scenario))
    moved_summary = summarize(moved)
    assert moved.outcome == run.outcome, f"{run.outcome} unperturbed, {moved.outcome} moved: {moved.message}"
    assert moved_summary["time_s"] == pytest.approx(summary["time_s"], rel=0.01)
    for figure, threshold in claims:
        a, b = FIGURES[figure](run, summary), FIGURES[figure](moved, moved_summary)
        assert (a > threshold) == (b > threshold), f"{figure}: {a:.6g} unperturbed, {b:.6g} moved (threshold {threshold:g})"
        assert b == pytest.approx(a, rel=1e-3, abs=1e-6), f"{figure}: {a:.6g} unperturbed, {b:.6g} moved"
