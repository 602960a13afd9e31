"""The moment-angle-affine space (issue 12): the moment space with its angle and the image's affine frame
read through K̂(f̂). Its Jacobian and zoom derivative agree with finite differences; it does not change
with the zoom; a wrong scale of K̂ leaves its goal where it is and a wrong principal point moves it
unless f = f* (which is why the zoom returns to f* near the goal); under 0.5 px noise it is as precise
as pixel IBVS at a common zoom, and it converges under every K̂ error of realistic-calibration."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from zoomvs.config import load_experiment
from zoomvs.errors import ConfigError
from zoomvs.geometry import points_in_frame
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate
from zoomvs.spaces import linearize
from zoomvs.sweep import load_sweep, run_task

AFFINE = {"space": "moment", "moment_angle": True, "affine": True}


@pytest.fixture(scope="module")
def scenario():
    return load_experiment("paper-sim2", overrides={"features": AFFINE}).scenario


def _image(sc, X, f, camera=None):
    return (camera or sc.camera).project(points_in_frame(X, sc.points_W), f)


def test_the_jacobian_and_the_zoom_derivative_agree_with_finite_differences(scenario):
    sc, space = scenario, scenario.space
    assert space.name == "moment-angle-affine" and space.uses_intrinsics and not space.invariant
    X, f = sc.X_start, sc.f_start
    K = sc.camera.intrinsics(f)
    P = points_in_frame(X, sc.points_W)
    lin = linearize(space, sc.camera.project(P, f), K, f)
    J = lin.jacobian(1.0 / P[:, 2])
    h = 1e-6
    numeric = np.empty_like(J)
    for i in range(6):
        step = np.zeros(6)
        step[i] = h
        ahead, behind = (X @ pin.exp6(pin.Motion(s[:3], s[3:])).homogeneous for s in (step, -step))
        numeric[:, i] = space.error(space.features(_image(sc, ahead, f), K),
                                    space.features(_image(sc, behind, f), K)) / (2 * h)
    assert np.abs(J - numeric).max() <= 1e-6 * np.abs(J).max()
    # ∂s/∂f along the zoom (K̂(f) right): the zoom's image motion and K̂(f)'s change cancel
    ahead, behind = f * (1 + 1e-6), f * (1 - 1e-6)
    numeric_f = (space.features(sc.camera.project(P, ahead), sc.camera.intrinsics(ahead))
                 - space.features(sc.camera.project(P, behind), sc.camera.intrinsics(behind))) / (ahead - behind)
    assert np.abs(lin.s_f).max() <= 1e-9 and np.abs(numeric_f).max() <= 1e-5 * np.abs(J).max()


def test_the_features_do_not_change_with_the_zoom_and_a_wrong_scale_of_k_keeps_the_goal(scenario):
    sc, space = scenario, scenario.space
    p_12, p_20 = _image(sc, sc.X_goal, 0.012), _image(sc, sc.X_goal, 0.020)
    s_12 = space.features(p_12, sc.camera.intrinsics(0.012))
    assert np.allclose(space.features(p_20, sc.camera.intrinsics(0.020)), s_12, rtol=0, atol=1e-10)
    for wrong in (dict(ku=0.9 * sc.camera.ku, kv=0.9 * sc.camera.kv), dict(ku=1.1 * sc.camera.ku)):
        model = replace(sc.camera, **wrong)
        s_star = space.features(p_12, model.intrinsics(0.012))
        assert np.abs(space.error(space.features(p_20, model.intrinsics(0.020)), s_star)).max() <= 1e-10


def test_a_wrong_principal_point_moves_the_goal_unless_f_is_the_desired_images(scenario):
    sc, space = scenario, scenario.space
    model = replace(sc.camera, u0=sc.camera.u0 + 20.0)
    p_12, p_15 = _image(sc, sc.X_goal, 0.012), _image(sc, sc.X_goal, 0.015)
    s_star = space.features(p_12, model.intrinsics(0.012))
    assert np.abs(space.error(space.features(p_12, model.intrinsics(0.012)), s_star)).max() == 0.0
    biased = space.error(space.features(p_15, model.intrinsics(0.015)), s_star)
    rows = space._affine_rows(len(biased))
    assert np.abs(biased[rows]).max() > 1e-3  # the centroid, shifted by (ĉ − c)(1/(k f) − 1/(k f*))
    assert np.abs(np.delete(biased, np.arange(len(biased))[rows])).max() <= 1e-10  # the invariants are not


def test_the_affine_rows_weigh_only_once_the_turn_is_nearly_done(scenario):
    space = scenario.space
    m = len(space.features(scenario.desired_image(), scenario.desired_intrinsics()))
    rows = space._affine_rows(m)
    for phi, weight, home in ((0.0, 1.0, True), (0.02, 0.97, True), (0.05, np.exp(-1.0), False), (0.3, 0.0, False)):
        s_tilde = np.zeros(m)
        s_tilde[-1] = space.angle_weight * phi
        weights = space.task_weights(s_tilde)
        assert weights[rows] == pytest.approx(weight, abs=0.01) and np.all(np.delete(weights, np.arange(m)[rows]) == 1.0)
        assert space.needs_desired_zoom(s_tilde) is home


def test_a_half_turn_still_converges():
    """With the affine rows at full weight from the start the half turn stalled (they move the centroid
    by translating while φ still asks for the turn); gated by φ it converges."""
    run = simulate(load_experiment("paper-sim2-half-turn-moment-angle", overrides={"features": {"affine": True}}).scenario)
    assert run.outcome == "converged", run.message


def _noisy_steady(features: dict, seed: int, **sections) -> float:
    overrides = {"features": features, "sensing": {"pixel_noise_px": 0.5, "seed": seed}, "depth": {"estimator": "true"},
                 **sections}
    return summarize(simulate(load_experiment("paper-sim2", overrides=overrides).scenario))["steady"]["translation_mm"]


@pytest.mark.parametrize("seed", [1, 2])
def test_under_noise_it_is_as_precise_as_pixel_ibvs_at_a_common_zoom(seed):
    """paper-sim2, 0.5 px, true depths. Pixel IBVS needs the desired image's zoom: both at a fixed 12 mm.
    Measured (seeds 1, 2, 3): 0.20, 0.33, 0.22 mm against pixel IBVS's 0.16, 0.32, 0.30 mm; the moment
    space with its angle alone 24–48 mm."""
    fixed = {"zoom": {"policy": "fixed"}, "start": {"f_mm": 12.0}}
    pixel = _noisy_steady({"space": "pixel"}, seed, **fixed)
    affine = _noisy_steady(AFFINE, seed, **fixed)
    assert affine <= 2.0 * pixel
    assert _noisy_steady(AFFINE, seed) <= 2.0 * pixel  # with the zoom rule from 15 mm: the zoom returns to 12 mm


@pytest.mark.parametrize("home, converges", [(1.0, True), (0.0, False)])
def test_with_a_wrong_principal_point_it_converges_because_the_zoom_returns_to_f_star(home, converges):
    """realistic-calibration's worst corner (ku × 0.9, u0 + 20 px) on its first start, noise-free."""
    sweep = load_sweep("realistic-calibration")
    variant = {"pixel_noise": 0.0, "ku_scale": 0.9, "u0_offset": 20.0, "space": "moment-angle-affine"}
    sections = {**sweep.sections, "zoom": {"rho_home": home}}
    row = run_task(sweep.bases[0], variant, sweep.start_of(variant, 0), 0, sweep.run, sections)
    assert row["success"] is converges, row["message"]
    if converges:
        assert row["final_f_mm"] == pytest.approx(15.0, abs=0.01)  # the desired image's f


@pytest.mark.parametrize("features, message", [
    ({"space": "moment", "affine": True}, "features.affine = true needs the moment space with its angle"),
    ({"space": "three-point-angle", "affine": True}, "features.affine = true needs the moment space with its angle"),
    ({**AFFINE, "affine_gate": -0.1}, "features.affine_gate must be positive (got -0.1)"),
    ({**AFFINE, "affine_scale": float("nan")}, "features.affine_scale must be a finite number"),
])
def test_bad_affine_keys_are_one_message_naming_key_and_file(features, message):
    with pytest.raises(ConfigError) as info:
        load_experiment("paper-sim2", overrides={"features": features})
    assert message in str(info.value) and "paper-sim2" in str(info.value) and "\n" not in str(info.value)


def test_a_negative_rho_home_is_refused():
    with pytest.raises(ConfigError, match="zoom.rho_home must be non-negative"):
        load_experiment("paper-sim2", overrides={"zoom": {"rho_home": -1.0}})


def test_paper_sim2_noise_is_within_twice_pixel_ibvs_at_a_common_zoom():
    """The shipped pair, seed 1, with the adaptive depth filter: measured 0.214 mm against 0.161 mm."""
    noisy = summarize(simulate(load_experiment("paper-sim2-noise").scenario))
    pixel = summarize(simulate(load_experiment("paper-sim2-noise-pixel").scenario))
    assert noisy["outcome"] == pixel["outcome"] == "not-settled"  # 0.5 px allows no 0.1 mm at 2 m
    assert noisy["final"]["f_mm"] == pytest.approx(12.0, abs=0.01)  # the zoom returned to the desired image's f
    assert noisy["steady"]["translation_mm"] <= 2.0 * pixel["steady"]["translation_mm"]
