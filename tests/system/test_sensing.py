"""Sensing and calibration: seeded pixel noise and quantization, frames at the camera rate delivered after
their latency, a prediction that bridges the latency, the zoom encoder, a wrong K̂; noisy runs are
reproducible, logged with the true image and judged on their steady state; bad input exits 2."""

import numpy as np
import pytest

from zoomvs.cli import main
from zoomvs.config import load_experiment
from zoomvs.errors import GeometryError
from zoomvs.geometry import integrate_body_twist
from zoomvs.plant import FreeCameraPlant
from zoomvs.sensing import Sensing
from zoomvs.simulation import simulate, true_image


def _run(name, **overrides):
    return simulate(load_experiment(name, overrides=overrides).scenario)


def test_measured_pixels_have_the_configured_noise_and_are_reproducible():
    p = np.column_stack([np.full((20000, 2), 100.0), np.ones(20000)])
    draws = Sensing(pixel_noise=0.5, seed=7).sensor(0.01).measure(p)
    noise = draws[:, :2] - p[:, :2]
    assert noise.std() == pytest.approx(0.5, rel=0.02) and abs(noise.mean()) < 0.01
    assert np.array_equal(draws[:, 2], p[:, 2])
    assert np.array_equal(Sensing(pixel_noise=0.5, seed=7).sensor(0.01).measure(p), draws)
    assert not np.array_equal(Sensing(pixel_noise=0.5, seed=8).sensor(0.01).measure(p), draws)
    assert Sensing().sensor(0.01).measure(p) is p


def test_a_point_behind_the_camera_is_the_cameras_error():
    sc = load_experiment("paper-sim2").scenario
    plant = FreeCameraPlant(integrate_body_twist(sc.X_start, np.array([0.0, 0.0, 0.0, np.pi, 0.0, 0.0]), 1.0), 0.01)
    with pytest.raises(GeometryError, match="behind the camera"):
        true_image(sc, plant)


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


def test_quantized_pixels_lie_on_the_grid_and_the_encoder_reads_with_its_scale():
    p = np.column_stack([np.linspace(0.0, 511.0, 40), np.linspace(3.3, 400.0, 40), np.ones(40)])
    measured = Sensing(quantization=0.5).sensor(0.01).measure(p)
    assert np.array_equal(measured[:, :2] / 0.5, np.round(measured[:, :2] / 0.5))
    assert np.abs(measured[:, :2] - p[:, :2]).max() <= 0.25
    assert Sensing(f_scale=1.1).sensor(0.01).read_focal_length(0.02) == pytest.approx(0.022)


def test_frames_come_at_the_camera_rate_and_arrive_after_their_latency():
    sensor = Sensing(camera_rate=30.0, latency_frames=1).sensor(0.001)
    p, eps = np.ones((3, 3)), np.ones(3)
    taken = [k for k in range(1000) if sensor.frame_due(k)]
    assert len(taken) == 30 and taken[:3] == [0, 34, 67]  # the first step at or after t = j / 30 s
    delivered = [(k, frame.k) for k in range(1000) if (frame := sensor.deliver(k, p, eps, 0.01)) is not None]
    assert delivered[:3] == [(0, 0), (67, 34), (100, 67)]  # the first frame starts the servo; then one frame late


def test_the_prediction_bridges_the_latency_that_holding_the_frame_does_not():
    common = {"run": {"t_max": 12.0}, "depth": {"estimator": "true"}}  # isolate the image, not the depth estimate
    base = _run("panda-qp", **common)
    slow = {"camera_rate_hz": 10.0, "latency_s": 0.2}
    held = _run("panda-qp", **common, sensing={**slow, "between_frames": "hold"})
    predicted = _run("panda-qp", **common, sensing={**slow, "between_frames": "predict"})
    gap = lambda run: np.abs(run.log.X_WC[:, :3, 3] - base.log.X_WC[:, :3, 3]).max()  # noqa: E731
    assert gap(predicted) < 0.1 * gap(held)  # measured: 0.22 mm against 3.6 mm from the 100 Hz camera's path


def test_with_a_wrong_intrinsics_model_pixel_ibvs_reaches_the_goal_only_at_the_desired_zoom():
    """K̂ wrong (ku × 1.1, u0 + 20 px): the invariant servo reaches the goal at whatever f the zoom rule
    chose (17.4 mm); pixel IBVS can reach it only by zooming back to the desired image's f* = 15 mm (where a
    K̂ error no longer moves the goal image) — and with the rule driving the lens it does not reach it.
    Whether the QP's pixel servo gets the lens all the way back is marginal: measured, it converged at
    70.0 s with f = f*, and after a round-off-level change of the pixel Jacobian (1e-13) stalled at 43 s,
    0.046 px off, with f = 15.43 mm; so only "never converged away from f*" is asserted of it."""
    calibration = {"ku_scale": 1.1, "u0_offset_px": 20.0}
    invariant = _run("panda-qp", calibration=calibration)
    assert invariant.outcome == "converged" and abs(invariant.log.f[-1] - 17.4e-3) < 0.1e-3
    pixel = _run("panda-qp", calibration=calibration, features={"space": "pixel"})
    assert pixel.outcome != "converged" or abs(pixel.log.f[-1] - 15e-3) < 1e-6
    assert abs(pixel.log.f[-1] - 15e-3) < 0.5e-3  # it zooms back towards f* (from 12 mm), not away
    ruled = _run("panda-qp", calibration=calibration, features={"space": "pixel"}, controller={"law": "pseudo-inverse"})
    assert ruled.outcome != "converged"


@pytest.mark.parametrize("sensing, message", [
    ("pixel_noise_px = -0.1", "sensing.pixel_noise_px must be non-negative (got -0.1)"),
    ("camera_rate_hz = 200.0", "sensing.camera_rate_hz = 200 must be in (0, 100] Hz: the camera cannot be faster than the control rate 1/dt"),
    ("camera_rate_hz = 30.0\nlatency_s = 0.05", "sensing.latency_s = 0.05 s is not a whole number of frames at 30 Hz (1.5 frames); give a multiple of 0.0333333 s"),
    ('between_frames = "guess"', "sensing.between_frames = 'guess' is not allowed; allowed: hold, predict"),
])
def test_bad_sensing_is_refused(tmp_path, capsys, sensing, message):
    path = tmp_path / "sensing.toml"
    path.write_text(f'extends = "paper-sim2"\n[sensing]\n{sensing}\n')
    assert main(["run", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: {message}" in err and len(err.strip().splitlines()) == 1, err
