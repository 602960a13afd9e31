"""The stop test is in estimated-pose units, and pose-mismatch means the Jacobian lacks the direction.

A feature tolerance alone is not a pose tolerance: in front of the paper's nearly planar target,
translation along the optical axis has a singular value of Ĵ about 0.005 (against about 1 for the best
observed directions), so ‖s̃‖ = 1e-6 can still leave 0.13 mm along it. The run now stops when ‖s̃‖ is
below its tolerance *and* the servo's estimate of the remaining motion Δx̂ = Ĵ⁺ s̃ is below a tenth of
the pose tolerance; when the true pose is then outside tolerance, the outcome is pose-mismatch only if
what remains lies in Ĵ's numerical null space.
"""

import numpy as np
import pinocchio as pin
import pytest

from zoomvs import simulation
from zoomvs.config import load_experiment
from zoomvs.control import Command
from zoomvs.errors import ConfigError
from zoomvs.metrics import summarize
from zoomvs.geometry import points_in_frame, pose_error
from zoomvs.scenario import Tolerances
from zoomvs.simulation import RemainingMotion, _judge_pose, observe, simulate, step_input

from support import run_experiment

#: free camera, 6 DOF, the paper's target, start tilted 0.3 rad: (rotvec, goal position in the start camera).
#: With the stop test ‖s̃‖ < 1e-6 alone the first ended 0.129 mm and the second 0.111 mm from the goal along
#: the optical axis (reported pose-mismatch, "the features cannot see"), though that error is observable.
TILTED = [([0.0, 0.3, 0.0], [0.2, 0.2, 0.0]), ([0.0, 0.3, 0.3], [0.0, 0.0, -0.3])]


def _tilted(tmp_path, rotvec, position, extra=""):
    """The start, run with the paper's fixed gain and the depth gains γ1 = 1 m⁻², γ2 = 1e3 s m⁻² (zoomvs's
    former dimensional defaults: the dimensionless defaults are 10× larger in γ2 and get the depths right
    sooner, which takes the weak-direction lag these tests are about out of these starts)."""
    path = tmp_path / "tilted.toml"
    text = (f'extends = "paper-sim2"\n[plant]\ndofs = 6\n[controller]\ngain = 0.3\n'
            f'[start]\nrotvec = {rotvec}\ngoal_position_in_camera = {position}\n{extra}')
    path.write_text(text)
    estimator = load_experiment(str(path)).scenario.make_estimator()
    if estimator.name == "adaptive":  # γ = gamma / z̄₀²
        z0 = estimator.scale
        path.write_text(text + f"[depth]\ngamma1 = {z0 ** 2!r}\ngamma2 = {1e3 * z0 ** 2!r}\ndepth_range = [0.1, 10.0]\n")
    return load_experiment(str(path)).scenario


def _axis_errors(run):
    """(k, 3) absolute translation error per step (goal frame, m)."""
    return np.array([np.abs(pose_error(X, run.scenario.X_goal)["translation"]) for X in run.log.X_WC])


@pytest.mark.parametrize("rotvec, position", TILTED)
def test_a_tilted_start_converges_along_the_weak_optical_axis(tmp_path, rotvec, position):
    run = simulate(_tilted(tmp_path, rotvec, position))
    assert run.outcome == "converged", run.message
    errors = _axis_errors(run)
    assert errors[-1].max() <= run.scenario.tolerances.translation
    # the feature tolerance alone would have stopped it outside the pose tolerance, along the optical axis
    first = int(np.argmax(run.log.error_norm < 1e-6))
    assert run.log.error_norm[first] < 1e-6 and errors[first].max() > 1e-4
    assert int(np.argmax(errors[first])) == 2
    assert run.log.t[-1] - run.log.t[first] < 15.0  # about ln(10 × 1.3)/λ ≈ 8.5 s more


@pytest.mark.parametrize("rotvec, position", TILTED)
def test_a_stop_the_true_pose_refutes_is_not_a_mismatch(tmp_path, monkeypatch, rotvec, position):
    """stop_fraction = 1: Δx̂ below the pose tolerance itself may still leave the true pose outside it (Δx̂
    is first order, on estimated depths). Such a stop is not called pose-mismatch (the error is seen by Ĵ):
    the servo goes on, to a converged pose."""
    verdicts, judge_pose = [], simulation._judge_pose

    def judge(*args, **kwargs):
        verdicts.append(judge_pose(*args, **kwargs))
        return verdicts[-1]

    monkeypatch.setattr(simulation, "_judge_pose", judge)
    run = simulate(_tilted(tmp_path, rotvec, position, "[run]\nstop_fraction = 1.0\n"))
    assert run.outcome == "converged", run.message
    assert _axis_errors(run)[-1].max() <= 1e-4
    assert verdicts[0] is None and verdicts[-1][0] == "converged"  # it kept servoing past a premature stop


def test_stop_fraction_is_validated(tmp_path):
    with pytest.raises(ConfigError, match="stop_fraction must be at most 1"):
        _tilted(tmp_path, [0.0, 0.3, 0.0], [0.2, 0.2, 0.0], "[run]\nstop_fraction = 2.0\n")
    assert load_experiment("paper-sim2").scenario.tolerances.stop_fraction == 0.1


@pytest.mark.parametrize("name", ["paper-sim1-literal", "paper-sim2-literal", "paper-sim3-literal"])
def test_the_literal_space_still_cannot_see_its_yaw(name):
    run, summary = run_experiment(name)
    assert run.outcome == "pose-mismatch", run.message
    assert "the features cannot see rotation about the optical axis (0.3 rad)" in run.message
    assert abs(summary["final"]["yaw_rad"] - 0.3) < 1e-6


def _jacobian(blind_yaw):
    """A well-conditioned 8×6 Ĵ, its ω_z column zeroed if ``blind_yaw``."""
    J = np.random.default_rng(1).standard_normal((8, 6))
    if blind_yaw:
        J[:, 5] = 0.0
    return J


def _camera(yaw=0.0, translation=(0.0, 0.0, 0.0)):
    X = np.eye(4)
    X[:3, :3] = pin.exp3(np.array([0.0, 0.0, yaw]))
    X[:3, 3] = translation
    return X


def test_the_judge_calls_only_an_unseen_error_a_mismatch():
    tol, goal = Tolerances(), np.eye(4)
    blind, seeing = _jacobian(True), _jacobian(False)
    s_tilde = np.zeros(8)
    # within tolerance: converged, whatever Ĵ sees
    assert _judge_pose(_camera(5e-5), goal, tol, 1.0, RemainingMotion.of(blind, s_tilde, tol))[0] == "converged"
    # a yaw Ĵ is blind to: pose-mismatch, named
    outcome, message = _judge_pose(_camera(0.3), goal, tol, 1.0, RemainingMotion.of(blind, s_tilde, tol))
    assert outcome == "pose-mismatch" and "rotation about the optical axis (0.3 rad)" in message
    # the same yaw, seen by Ĵ: the stop was premature (Ĵ underestimated it), keep servoing
    assert _judge_pose(_camera(0.3), goal, tol, 1.0, RemainingMotion.of(seeing, s_tilde, tol)) is None
    # an unseen yaw with a seen translation outside tolerance: keep servoing, the translation can still go
    assert _judge_pose(_camera(0.3, (0.0, 0.0, 2e-4)), goal, tol, 1.0, RemainingMotion.of(blind, s_tilde, tol)) is None
    # without Ĵ (the old judge) any error is a mismatch
    assert _judge_pose(_camera(0.3), goal, tol, 1.0)[0] == "pose-mismatch"


def test_the_remaining_motion_is_the_twist_to_the_goal_in_tolerance_units():
    tol = Tolerances(translation=1e-4, rotation=1e-3)
    J = _jacobian(False)
    twist = np.array([1e-5, -2e-5, 3e-5, 1e-4, 0.0, -2e-4])  # camera twist (v, ω) to the goal
    motion = RemainingMotion.of(J, -J @ twist, tol)  # s* − s = Ĵ twist
    np.testing.assert_allclose(motion.dx, twist / np.repeat((1e-4, 1e-3), 3), rtol=1e-10, atol=1e-12)
    assert motion.size == pytest.approx(np.linalg.norm(twist[:3]) / 1e-4)
    assert len(motion.null_space) == 0
    blind = RemainingMotion.of(_jacobian(True), np.zeros(8), tol)
    np.testing.assert_allclose(np.abs(blind.null_space), [[0, 0, 0, 0, 0, 1]], atol=1e-12)


def test_a_jacobian_that_is_not_finite_is_an_error_of_the_remaining_motion():
    with pytest.raises(np.linalg.LinAlgError, match=r"^SVD of the feature Jacobian did not converge \(LAPACK info"):
        RemainingMotion.of(np.full((6, 6), np.nan), np.ones(6), Tolerances())


class WeakDirectionOnly:
    """Servoes only along Ĵ's weakest direction (v = −λ w wᵀ Ĵ⁺ s̃), leaving a strong offset alone: ‖s̃‖,
    dominated by the strong offset, hardly moves while the pose converges along the weak direction."""

    name = "weak-direction-only"

    def __init__(self, gain=0.3):
        self.gain = gain

    def command(self, inp):
        _, _, Vt = np.linalg.svd(inp.J_s)
        w = Vt[-1]
        v = -self.gain * w * (w @ np.linalg.lstsq(inp.J_s, inp.s_tilde, rcond=None)[0])
        return Command(qdot=np.linalg.lstsq(inp.J_cam, v, rcond=None)[0], f_rate=0.0)


def test_the_stall_test_waits_for_a_pose_converging_along_a_weak_direction(tmp_path):
    sc = _tilted(tmp_path, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], '[depth]\nestimator = "true"\n')
    plant = sc.make_plant()
    obs = observe(sc, plant, sc.space.features(sc.desired_image()))
    eps_true = 1.0 / points_in_frame(plant.X_WC, sc.points_W)[:, 2]
    J = step_input(sc, plant, obs, np.zeros(len(obs.lin.s)), eps_true).J_s
    _, S, Vt = np.linalg.svd(J)
    assert S[-1] < 0.01 * S[0]  # the weak direction: translation along the optical axis (and x), σ ≈ 0.005
    offset = 0.01 * Vt[-1] + 0.001 * Vt[0]  # 10 mm along the weak direction, 1 mm along the strongest
    start = sc.X_goal @ pin.exp6(-offset).homogeneous  # the twist from the start to the goal is ≈ offset
    make_plant = sc.make_plant

    def make_start_plant():
        moved = make_plant()
        moved.set_state(start, sc.f_goal)
        return moved

    sc.make_plant, sc.X_start, sc.f_start = make_start_plant, start, sc.f_goal
    sc.controller = WeakDirectionOnly()
    run = simulate(sc)
    assert run.outcome == "stall", run.message  # the strong offset is never servoed
    e = run.log.error_norm
    window = int(round(sc.tolerances.stall_window / sc.dt))
    assert e[window] > 0.99 * e[0]  # ‖s̃‖ alone would have called it a stall after 5 s
    weak = [abs(Vt[-1] @ pin.log6(np.linalg.solve(X, sc.X_goal)).vector) for X in run.log.X_WC]
    assert weak[window] > 0.2 * weak[0]  # where the old test stopped, 22 % of it was left (e^(−λ 5 s))
    assert weak[-1] < 0.05 * weak[0]  # now the servo is let to finish the weak direction (to ~0.15 mm)
    assert run.log.t[-1] > 10.0


def test_a_false_equilibrium_is_still_a_stall_when_the_estimated_motion_decays_into_it(tmp_path):
    """Tilted 0.3 rad about x, from 12 mm (every point in view), the paper's fixed gain lets the adaptive
    depth law lead the servo to a false equilibrium 182 mm off the goal, ‖s̃‖ ≈ 1.3e-3, while Ĵ⁺s̃ decays
    towards 0 (Ĵᵀs̃ → 0; with true depths, or with the adaptive gain, the start converges): most of s̃
    lies outside Ĵ's range, so it is a stall as soon as ‖s̃‖ stops improving (at 28.2 s), not when Ĵ⁺s̃
    has settled too."""
    run = simulate(_tilted(tmp_path, [0.3, 0.0, 0.19], [-0.1, 0.01, -0.29], "f_mm = 12.0\n"))
    assert run.outcome == "stall", run.message
    assert summarize(run)["points_outside_at_start"] == 0
    assert run.log.t[-1] < 35.0
    assert "is a part some camera motion reduces" in run.message
    assert _axis_errors(run)[-1].max() > 0.05
