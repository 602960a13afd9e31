import numpy as np
import pytest

from zoomvs.depth import AdaptiveDepth, DepthFilter, DepthObservation, TrueDepth, make_estimator
from zoomvs.errors import ConfigError

from support import run_experiment


def test_prediction_error_term_identifies_the_depths_with_rich_motion():
    """γ1 = 0: the implicit prediction-error step drives ε̂ to ε whenever W̄ᵀW̄ is full rank."""
    rng = np.random.default_rng(0)
    eps = rng.uniform(0.3, 0.7, 12)
    est = AdaptiveDepth(np.full(12, 0.5), gamma1=0.0, gamma2=1e3, depth_range=(0.1, 10.0))
    for _ in range(30):
        W = rng.normal(size=(24, 12))
        known = rng.normal(size=24)
        est.update(DepthObservation(np.zeros(24), eps, W @ eps + known, W, known, dt=0.01))
    assert np.allclose(est.eps, eps, atol=1e-9)


def test_tracking_term_follows_the_lyapunov_gradient():
    """γ2 = 0: one step moves ε̂ by dt γ1 W̄ᵀ s̃ (then the projection), γ1 = γ̄1 / z̄₀² (here z̄₀ = 2 m)."""
    rng = np.random.default_rng(1)
    W, s_tilde, eps0 = rng.normal(size=(24, 12)), rng.normal(size=24) * 1e-3, np.full(12, 0.5)
    est = AdaptiveDepth(eps0, gamma1=2.0, gamma2=0.0)
    assert est.scale == 2.0 and est.gamma1 == 0.5 and est.eps_bounds == (1 / 10.0, 1 / 0.1)  # range [z̄₀/20, 5 z̄₀]
    est.update(DepthObservation(s_tilde, eps0, np.zeros(24), W, np.zeros(24), dt=0.01))
    assert np.allclose(est.eps, eps0 + 0.01 * 0.5 * W.T @ s_tilde)


@pytest.mark.slow
@pytest.mark.parametrize("space", ["three-point-angle", "moment"])
def test_the_same_relative_start_gives_the_same_run_at_any_scene_scale(tmp_path, space):
    """The depth gains are dimensionless: the paper's simulation 2 with its scene and start scaled by 0.2
    (the Panda experiments' scale) runs the same in time — the same end time and time to converge, errors
    scaled by 0.2 — where dimensional gains (γ acting 25× weaker) changed the run."""
    runs = {}
    for scale in (1.0, 0.2):
        path = tmp_path / f"s{scale}.toml"
        path.write_text(f'extends = "paper-sim2"\n[scene]\nscale = {scale}\n[features]\nspace = "{space}"\n'
                        f'[start]\ngoal_position_in_camera = [{0.7 * scale}, {0.3 * scale}, {-0.1 * scale}]\n')
        runs[scale] = run_experiment(str(path))
    (big, s1), (small, s2) = runs[1.0], runs[0.2]
    assert big.outcome == small.outcome == "converged"
    assert s2["time_s"] == pytest.approx(s1["time_s"], abs=0.02)
    assert s2["time_to_converge_s"] == pytest.approx(s1["time_to_converge_s"], rel=0.01)
    assert np.allclose(small.log.eps_hat[::100] * 0.2, big.log.eps_hat[::100], rtol=1e-4)


def test_estimates_are_projected_onto_the_depth_range():
    est = AdaptiveDepth(np.array([20.0, 0.5, 0.01]), depth_range=(0.5, 4.0))
    assert np.allclose(est.eps, [2.0, 0.5, 0.25])  # ε ∈ [1/4, 1/0.5]
    W = np.eye(3)
    est.update(DepthObservation(np.zeros(3), est.eps, np.array([100.0, -100.0, 0.0]), W, np.zeros(3), dt=1.0))
    assert np.all(est.eps >= 0.25) and np.all(est.eps <= 2.0)


def test_bad_estimator_options_are_errors():
    with pytest.raises(ConfigError, match="unknown depth estimator 'kalman'; allowed: fixed, true, adaptive"):
        make_estimator("kalman", np.ones(3))
    with pytest.raises(ConfigError, match="depth_range"):
        AdaptiveDepth(np.ones(3), depth_range=(2.0, 1.0))


def test_the_pixel_noise_assumed_chooses_the_adaptive_law():
    """noise_px = 0 (the default) is the γ1/γ2 law; σ > 0 the filter of tests/test_depth_noise.py, on the
    same depth range, with the same checks."""
    assert type(make_estimator("adaptive", np.ones(3))) is AdaptiveDepth
    assert type(make_estimator("adaptive", np.ones(3), gamma1=1.0, noise_px=0.0)) is AdaptiveDepth
    est = make_estimator("adaptive", np.array([2.0, 0.5, 0.25]), gamma1=1.0, noise_px=0.5, depth_range=(0.5, 2.0))
    assert type(est) is DepthFilter and est.sigma == 0.5 and np.allclose(est.eps, [2.0, 0.5, 0.5])
    with pytest.raises(ConfigError, match=r"noise_px must be a non-negative number of pixels \(got -1.0\)"):
        make_estimator("adaptive", np.ones(3), noise_px=-1.0)
    with pytest.raises(ConfigError, match=r"noise_px must be a positive number of pixels \(got inf\)"):
        DepthFilter(np.ones(3), float("inf"))
    with pytest.raises(ConfigError, match="depth_range"):
        make_estimator("adaptive", np.ones(3), noise_px=0.5, depth_range=(2.0, 1.0))


@pytest.mark.slow
@pytest.mark.parametrize("name", ["paper-sim2", "paper-sim2-moment", "paper-sim2-literal"])
def test_lyapunov_function_never_increases_with_true_depths(name):
    """ε̂ = ε (ε̃ = 0): V = ½‖s̃‖², and V̇ = −λ s̃ᵀ Ĵ Ĵ⁺ s̃ ≤ 0 along the whole discrete run."""
    run, _ = run_experiment(name, make_estimator=lambda: TrueDepth(np.ones(12)))
    V = 0.5 * np.sum(run.log.s_tilde ** 2, axis=1)
    assert len(V) > 1000
    increase = np.diff(V)
    assert np.all(increase <= 1e-12 * V[:-1]), f"V increased by {increase.max():.3g} at step {int(np.argmax(increase))}"


@pytest.mark.slow
@pytest.mark.parametrize("dt", [0.005, 0.01, 0.02])
@pytest.mark.parametrize("name", ["paper-sim2", "paper-sim3", "paper-sim2-moment"])
def test_adaptive_depth_converges_over_a_range_of_control_periods(name, dt):
    run, summary = run_experiment(name, dt=dt)
    assert run.outcome == "converged", run.message
    assert max(summary["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm")) < 0.01

