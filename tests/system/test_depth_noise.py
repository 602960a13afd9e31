"""The adaptive depth estimator under pixel noise (zoomvs.depth.DepthFilter): a Kalman filter on ε over
windows of frames, each closed once its predicted feature change is above the noise [depth] noise_px
assumes (by default [sensing] pixel_noise_px). Noise-free (noise_px = 0) ``adaptive`` is the γ1/γ2 law."""

from __future__ import annotations

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.depth import AdaptiveDepth, DepthFilter, DepthObservation
from zoomvs.errors import ConfigError
from zoomvs.simulation import simulate, steady_error

from hostile import refused

SPACES = ["pixel", "moment", "three-point-angle"]


def _scenario(target: str, space: str, seed: int, depth: dict, noise_px: float = 0.5):
    """The paper target (paper-sim2: 4-DOF free camera, f fixed at the desired 12 mm, 60 s) or the relief
    target (panda-camera: Panda, QP, 10 cm relief, 30 Hz camera one frame late), under pixel noise."""
    overrides = {"features": {"space": space}, "depth": depth, "sensing": {"seed": seed, "pixel_noise_px": noise_px}}
    if target == "paper":
        overrides.update(start={"f_mm": 12.0}, zoom={"policy": "fixed"}, run={"t_max": 60.0})
    return load_experiment("paper-sim2" if target == "paper" else "panda-camera", overrides=overrides).scenario


def _steady_mm(run) -> float:
    """Steady-state translation error (largest axis, RMS over the last 5 s), mm."""
    sc = run.scenario
    return steady_error(run.log, sc.X_goal, sc.tolerances.steady_window, sc.dt)[0] * 1e3


@pytest.mark.parametrize("target", ["paper", "relief"])
@pytest.mark.parametrize("space", SPACES)
def test_under_half_a_pixel_of_noise_the_adaptive_depths_keep_the_true_depths_error(target, space):
    """0.5 px: the adaptive estimator's steady-state error stays within 1.2× of the true depths' on two
    seeds (measured 0.93–1.08× on seeds 1–3; the γ1/γ2 law ended 254–585 mm off on the paper target). The paper
    target's error (0.16 mm in pixels, 37–74 mm in the invariant spaces: it is nearly planar) is above the
    tolerance: the run is not settled, with either estimator."""
    for seed in (1, 2):
        true = simulate(_scenario(target, space, seed, {"estimator": "true"}))
        adaptive = simulate(_scenario(target, space, seed, {"estimator": "adaptive"}))
        assert isinstance(adaptive.scenario.make_estimator(), DepthFilter)
        assert _steady_mm(adaptive) <= 1.2 * _steady_mm(true), (seed, _steady_mm(adaptive), _steady_mm(true))
        if target == "paper":
            assert true.outcome == adaptive.outcome == "not-settled", adaptive.message


def test_the_noise_free_law_under_noise_drives_the_estimates_to_their_range_bound():
    """What the filter replaces: noise_px = 0 keeps the γ1/γ2 law, whose frame-to-frame fit on noisy
    features ends the paper target's moment space 575 mm off (seed 1), some ε̂ at the range bound
    1/(z̄₀/20), 17 ε."""
    run = simulate(_scenario("paper", "moment", 1, {"estimator": "adaptive", "noise_px": 0.0}))
    assert isinstance(run.scenario.make_estimator(), AdaptiveDepth)
    assert run.outcome == "not-settled" and _steady_mm(run) > 300.0
    assert np.max(run.log.eps_hat[-1] / run.log.eps_true[-1]) > 10.0


def test_a_noise_level_the_estimator_cannot_handle_ends_not_settled():
    """2 px on the relief target: the filter keeps near the true depths' error (1.96 mm against 1.82 mm,
    seed 1), but that is above the 1 mm tolerance, and the run is judged on its steady state."""
    run = simulate(_scenario("relief", "moment", 1, {"estimator": "adaptive"}, noise_px=2.0))
    assert run.outcome == "not-settled", run.message
    assert "steady-state pose error" in run.message and _steady_mm(run) > 1.0


def test_noise_px_follows_the_sensing_unless_it_is_set():
    assert isinstance(load_experiment("paper-sim2").scenario.make_estimator(), AdaptiveDepth)  # noise-free
    est = load_experiment("panda-camera").scenario.make_estimator()
    assert isinstance(est, DepthFilter) and est.sigma == 0.5 and est.name == "adaptive"
    assert isinstance(load_experiment("panda-camera", overrides={"depth": {"noise_px": 0.0}}).scenario.make_estimator(),
                      AdaptiveDepth)
    est = load_experiment("paper-sim2", overrides={"depth": {"noise_px": 0.3}}).scenario.make_estimator()
    assert isinstance(est, DepthFilter) and est.sigma == 0.3


def test_a_window_updates_once_its_predicted_change_is_above_the_noise():
    """Each frame adds W̄ dt to Φ and lets P grow by q² diag(ε̂²) dt; the frame at which ‖Φ ε̂‖ reaches
    c √(σ² (‖D_k₀‖² + ‖D_k₁‖²)) makes one Kalman update with R = ρ² I, ρ² that over m, and opens the next window."""
    rng = np.random.default_rng(3)
    n, m, dt, sigma = 4, 8, 0.01, 0.5
    eps0, eps = np.array([0.5, 0.4, 0.6, 0.45]), np.array([0.52, 0.38, 0.61, 0.44])
    D = rng.normal(size=(m, 2 * n)) * 1e-3
    est = DepthFilter(eps0, sigma, gate=2.0, prior=0.1, drift=0.01)
    est.update(DepthObservation(np.zeros(m), eps, ds_dp=D))  # the first frame opens the window
    noise = 2 * sigma ** 2 * np.sum(D ** 2)
    W = rng.normal(size=(m, n))
    W *= 0.6 * 2.0 * np.sqrt(noise) / np.linalg.norm(W @ eps0 * dt)  # one frame predicts 0.6 of the gate
    known = rng.normal(size=m) * 1e-3
    frame = DepthObservation(np.zeros(m), eps, W @ eps + known, W, known, dt, D)
    assert np.array_equal(est.update(frame), eps0)  # 0.6 c: held
    eps1 = est.update(frame).copy()  # 1.2 c: updated
    Phi = 2 * W * dt
    P = np.diag((0.1 * eps0) ** 2) + 2 * dt * np.diag((0.01 * eps0) ** 2)
    K = P @ Phi.T @ np.linalg.inv(Phi @ P @ Phi.T + noise / m * np.eye(m))
    assert np.allclose(eps1, eps0 + K @ (Phi @ eps - Phi @ eps0), rtol=1e-12, atol=0)
    assert np.allclose(est.P, P - K @ Phi @ P, rtol=1e-9, atol=1e-15)
    assert np.array_equal(est.update(frame), eps1)  # a new window: held again


def _identify(seed: int, drift: float) -> tuple[DepthFilter, np.ndarray]:
    """20 s of rich motion, s_k = s_true,k + D n_k with the pixel noise the filter assumes, from a 10 % error
    on every depth: the filter and the true ε."""
    rng = np.random.default_rng(seed)
    n, m, dt, sigma = 6, 12, 0.01, 0.5
    eps = rng.uniform(0.4, 0.6, n)
    D = rng.normal(size=(m, 2 * n)) * 2e-3
    est = DepthFilter(eps * (1 + 0.1 * rng.choice([-1.0, 1.0], n)), sigma, drift=drift)
    noise_before = D @ rng.normal(0.0, sigma, 2 * n)
    est.update(DepthObservation(np.zeros(m), eps, ds_dp=D))
    for _ in range(2000):
        W = rng.normal(size=(m, n)) * 2.0
        noise = D @ rng.normal(0.0, sigma, 2 * n)
        est.update(DepthObservation(np.zeros(m), eps, W @ eps + (noise - noise_before) / dt, W, np.zeros(m), dt, D))
        noise_before = noise
    return est, eps


@pytest.mark.parametrize("drift", [0.0, 0.01])
def test_the_filter_identifies_the_depths_from_informative_noisy_windows(drift):
    """The window estimate is unbiased and its covariance honest: over 5 seeds the errors ε̂ − ε divided
    by √P_ii have an RMS near 1 (measured 0.98 without drift, 0.77 with the default q = 0.01 s^−½ over
    20 seeds), and √P_ii ends below 2 % of ε from the prior's 10 % (0.2–0.4 % without drift)."""
    z, rel = [], []
    for seed in range(5):
        est, eps = _identify(seed, drift)
        std = np.sqrt(np.diag(est.P))
        z.append((est.eps - eps) / std)
        rel.append(std / est.eps)
    z = np.concatenate(z)
    assert 0.5 < np.sqrt(np.mean(z ** 2)) < 1.5 and np.max(np.abs(z)) < 3.5
    assert np.max(rel) < 0.02


@pytest.mark.parametrize("value, message", [
    ("-0.5", "e.toml: depth.noise_px must be non-negative (got -0.5)"),
    ("inf", "e.toml: depth.noise_px must be a finite number (got inf)"),
    ("1e7", "e.toml: depth.noise_px must be at most 1e+06 (got 10000000.0)"),
    ('"half"', "e.toml: depth.noise_px must be a number (got 'half')"),
])
def test_a_bad_noise_px_is_a_config_error_naming_key_and_file(tmp_path, value, message):
    path = tmp_path / "e.toml"
    path.write_text(f'extends = "paper-sim2"\n[depth]\nnoise_px = {value}\n')
    with pytest.raises(ConfigError) as info:
        load_experiment(str(path))
    assert message in str(info.value)


def test_a_bad_noise_px_is_refused_by_the_command(tmp_path):
    (tmp_path / "e.toml").write_text('extends = "paper-sim2"\n[depth]\nnoise_px = -1.0\n')
    refused(["run", "e.toml"], tmp_path, "e.toml: depth.noise_px must be non-negative (got -1.0)")
