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


def test_pink_reaches_the_hand_pose_of_the_recorded_run():
    pytest.importorskip("pink")
    replay = bench.ControlStep("panda-qp-lens-limit")
    pink = bench.PinkStep(replay)
    assert pink.model is not replay.plant.model and pink.model.nq == replay.plant.model.nq == 7
    start = np.linalg.norm(pink.task.compute_error(pink.configuration))
    for _ in range(len(replay)):
        pink.step()
    assert start > 0.1 and np.linalg.norm(pink.task.compute_error(pink.configuration)) < 1e-6
    pink.reset()
    assert np.array_equal(pink.configuration.q, replay.log.q[0])


def test_corke_ibvs_converges_on_the_paper_scene():
    pytest.importorskip("machinevisiontoolbox")
    replay = bench.ControlStep("paper-sim2")
    corke = bench.CorkeStep(replay)
    for _ in range(len(replay)):
        corke.step()
    history = corke.ibvs.history
    assert history[0].p.shape == (2, 12) and history[-1].enorm < 1e-2 * history[0].enorm
    corke.reset()
    assert corke.ibvs.history == [] and np.allclose(corke.ibvs.camera.pose.A, replay.sc.X_start)


@pytest.mark.parametrize("target, anchor, module", [("panda", "pink", "pink"), ("paper", "corke", "machinevisiontoolbox")])
def test_the_interleaved_rounds_give_every_step_a_sample(capsys, target, anchor, module):
    pytest.importorskip(module)
    result = bench.bench_against(target, anchor, steps=6, rounds=3)  # blocks of 2 steps
    assert result["zoomvs"].shape == result[anchor].shape == (6,) and result["per_round"].shape == (3,)
    assert np.all(result["zoomvs"] > 0) and np.all(result[anchor] > 0) and result["ratio"] > 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 4 and out[0].startswith(f"{bench.ANCHORS[anchor][1]} against {anchor}: 3 rounds of 2")
    assert out[3].startswith(f"  zoomvs ÷ {anchor}: ")


def test_control_step_without_split_builds_once():
    """The step timed against an anchor is the whole step with one build (the split builds stage 1 twice)."""
    replay = bench.ControlStep("panda-qp-lens-limit")
    builds = []
    build = replay.sc.controller.build
    object.__setattr__(replay.sc.controller, "build", lambda inp: builds.append(1) or build(inp))
    try:
        replay.step(0, split=True)
        with_split = len(builds)
        builds.clear()
        replay.step(1)
    finally:
        object.__delattr__(replay.sc.controller, "build")
    assert with_split == len(builds) + 1
