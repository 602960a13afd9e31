"""``zoomvs bench TARGET --against ANCHOR``: the anchor checks (before any work) and the anchors' own steps.
Nothing here is timed; the tests that step an anchor skip without the ``bench`` extra."""

import sys

import numpy as np
import pytest

import zoomvs.bench as bench
from zoomvs.cli import main


def _fails_exactly(capsys, argv: list[str], message: str) -> None:
    assert main(argv) == 2
    assert capsys.readouterr().err == f"zoomvs: error: {message}\n"


@pytest.fixture
def no_work(monkeypatch):
    """Any simulation means a check came too late."""
    def fail(*args, **kwargs):
        raise AssertionError("the benchmark started before its checks")

    monkeypatch.setattr(bench, "simulate", fail)


@pytest.mark.parametrize("target, anchor, expected", [("paper", "pink", "panda"), ("panda", "corke", "paper"),
                                                       ("sweep", "pink", "panda"), ("sweep", "corke", "paper")])
def test_an_anchor_on_the_other_target(capsys, no_work, target, anchor, expected):
    _fails_exactly(capsys, ["bench", target, "--against", anchor],
                   f"--against {anchor} is compared on 'zoomvs bench {expected}', not on 'zoomvs bench {target}'")


@pytest.mark.parametrize("target, anchor, module, package", [("panda", "pink", "pink", "pin-pink"),
                                                              ("paper", "corke", "machinevisiontoolbox",
                                                               "machinevision-toolbox-python")])
def test_a_missing_anchor_package_names_it_and_the_extra(capsys, monkeypatch, no_work, target, anchor, module, package):
    monkeypatch.setitem(sys.modules, module, None)  # import raises ImportError
    _fails_exactly(capsys, ["bench", target, "--against", anchor],
                   f"--against {anchor} needs the package {package}: pip install 'zoomvs[bench]'")


def test_an_unknown_anchor_is_an_argument_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["bench", "panda", "--against", "drake"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("zoomvs: error: argument --against: invalid choice: 'drake'") and len(err.splitlines()) == 1


@pytest.mark.slow
def test_pink_reaches_the_hand_pose_of_the_recorded_run():
    pytest.importorskip("pink")
    replay = bench.ServoStep("panda-qp-lens-limit")
    pink = bench.PinkStep(replay)
    assert pink.model is not replay.sc.robot.model and pink.model.nq == replay.sc.robot.model.nq == 7
    start = np.linalg.norm(pink.task.compute_error(pink.configuration))
    for _ in range(len(replay)):
        pink.step()
    assert start > 0.1 and np.linalg.norm(pink.task.compute_error(pink.configuration)) < 1e-6
    pink.reset()
    assert np.array_equal(pink.configuration.q, replay.log.q[0])


@pytest.mark.slow
def test_corke_ibvs_converges_on_the_paper_scene():
    pytest.importorskip("machinevisiontoolbox")
    replay = bench.ServoStep("paper-sim2")
    corke = bench.CorkeStep(replay)
    for _ in range(len(replay)):
        corke.step()
    history = corke.ibvs.history
    assert history[0].p.shape == (2, 12) and history[-1].enorm < 1e-2 * history[0].enorm
    corke.reset()
    assert corke.ibvs.history == [] and np.allclose(corke.ibvs.camera.pose.A, replay.sc.X_start)


@pytest.mark.slow
@pytest.mark.parametrize("target, anchor, module", [("panda", "pink", "pink"), ("paper", "corke", "machinevisiontoolbox")])
def test_the_interleaved_rounds_give_every_step_a_sample(capsys, target, anchor, module):
    pytest.importorskip(module)
    result = bench.bench_against(target, anchor, steps=6, rounds=3)  # blocks of 2 steps
    assert result["zoomvs"].shape == result[anchor].shape == (6,) and result["per_round"].shape == (3,)
    assert np.all(result["zoomvs"] > 0) and np.all(result[anchor] > 0) and result["ratio"] > 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 4 and out[0].startswith(f"{bench.ANCHORS[anchor][1]} against {anchor}: 3 rounds of 2")
    assert out[3].startswith(f"  zoomvs ÷ {anchor}: ")


@pytest.mark.slow
@pytest.mark.parametrize("experiment", ["panda-qp-lens-limit", "paper-sim2"])
def test_the_timed_servo_step_gives_the_runs_commands(experiment):
    """What the benchmarks time as the whole step is the servo's call of the run itself: Servo.step on the
    run's frames (and, for the arm, its joint positions) gives the commands the run logged."""
    replay = bench.ServoStep(experiment)
    for k in range(60):
        assert replay.step(k) > 0
        assert np.allclose(replay.servo.state.command.qdot, replay.log.qdot[k], rtol=1e-9, atol=1e-12), k
        assert replay.servo.state.command.f_rate == pytest.approx(replay.log.f_rate[k], rel=1e-9, abs=1e-15)
