"""Pixel noise: seeded, unbiased draws of the configured σ; a noisy run is reproducible, is logged with the
true image and is judged on its steady-state pose error."""

import numpy as np
import pytest

from zoomvs.cli import main
from zoomvs.config import load_experiment
from zoomvs.sensing import Sensing
from zoomvs.simulation import simulate


def test_measured_pixels_have_the_configured_noise_and_are_reproducible():
    p = np.column_stack([np.full((20000, 2), 100.0), np.ones(20000)])
    draws = Sensing(pixel_noise=0.5, seed=7).sensor().measure(p)
    noise = draws[:, :2] - p[:, :2]
    assert noise.std() == pytest.approx(0.5, rel=0.02) and abs(noise.mean()) < 0.01
    assert np.array_equal(draws[:, 2], p[:, 2])
    assert np.array_equal(Sensing(pixel_noise=0.5, seed=7).sensor().measure(p), draws)
    assert not np.array_equal(Sensing(pixel_noise=0.5, seed=8).sensor().measure(p), draws)
    assert Sensing().sensor().measure(p) is p


def test_a_noisy_run_is_reproducible_logs_the_true_image_and_is_judged_on_its_steady_state():
    def run(seed):
        overrides = {"sensing": {"pixel_noise_px": 0.5, "seed": seed}, "run": {"t_max": 3.0},
                     "depth": {"estimator": "true"}}
        return simulate(load_experiment("paper-sim2", overrides=overrides).scenario)

    a, b, c = run(1), run(1), run(2)
    assert len(a.log.t) == 301  # no stop on ‖s̃‖: a noisy run goes to its time limit
    assert np.array_equal(a.log.X_WC, b.log.X_WC) and not np.array_equal(a.log.X_WC, c.log.X_WC)
    exact = simulate(load_experiment("paper-sim2", overrides={"run": {"t_max": 3.0}, "depth": {"estimator": "true"}}).scenario)
    assert np.array_equal(a.log.p[0], exact.log.p[0])  # the log holds the true pixels
    assert a.outcome == "not-settled" and "steady-state pose error (RMS over the last 5 s)" in a.message


def test_negative_pixel_noise_is_refused(tmp_path, capsys):
    path = tmp_path / "noisy.toml"
    path.write_text('extends = "paper-sim2"\n[sensing]\npixel_noise_px = -0.1\n')
    assert main(["run", str(path)]) == 2
    assert f"{path}: sensing.pixel_noise_px must be non-negative (got -0.1)" in capsys.readouterr().err
