"""The shipped hard-starts sweep, pinned on a few of its starts: pure rotations about the optical axis converge
without retreat in the three-point space with its angle and in the moment space with its angle, the literal
three-point space reports the yaw it cannot see (never success), the zoom-out start is out of view only
briefly; and the named-start format runs end to end (rows and table per start)."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from support import markdown_table

from zoomvs.config import load_experiment
from zoomvs.geometry import points_in_frame
from zoomvs.sweep import InlineExecutor, Sweep, load_sweep, run_sweep, run_task, write_outputs


@pytest.fixture(scope="module")
def sweep() -> Sweep:
    return load_sweep("hard-starts")


def _run(sweep: Sweep, base: str, controller: str, space: str, name: str) -> dict:
    """One run of the shipped sweep: the start ``name`` on one variant."""
    variant = {"base": base, "controller": controller, "space": space}
    s = [start["name"] for start in sweep.starts].index(name)
    return run_task(base, variant, sweep.start_of(variant, s), s, sweep.run, sweep.sections)


def test_the_shipped_sweep_crosses_both_bases_laws_and_spaces(sweep):
    assert sweep.bases == ("paper-sim2", "panda-qp") and sweep.scales == {"paper-sim2": 1.0, "panda-qp": 0.2}
    assert sweep.factors["space"] == ["three-point-angle", "moment-angle", "three-point"]
    assert sweep.sections == {"plant": {"dofs": 6}, "controller": {"gain": "adaptive"}}
    names = [s["name"] for s in sweep.starts]
    assert {"yaw π/2", "yaw π", "depth ×2", "depth ×½", "6-DOF tilt", "zoom-out"} <= set(names)
    assert len(sweep.tasks()) == 12 * len(names) - 6  # depth ×2 is out of the Panda's reach: free camera only
    panda = {"base": "panda-qp", "controller": "qp", "space": "moment-angle"}
    zoom_out = names.index("zoom-out")
    assert sweep.start_of(panda, zoom_out)["start"]["goal_position_in_camera"] == pytest.approx([-0.0106, 0.0622, -0.0214])
    assert load_experiment("paper-sim2", overrides=sweep.sections).scenario.make_plant().dofs == 6


@pytest.mark.parametrize("base, controller, name", [("paper-sim2", "pseudo-inverse", "yaw π/2"),
                                                    ("paper-sim2", "pseudo-inverse", "yaw π"),
                                                    ("paper-sim2", "qp", "yaw π/2"),
                                                    ("paper-sim2", "qp", "yaw π"),
                                                    ("panda-qp", "pseudo-inverse", "yaw π")])
@pytest.mark.parametrize("space", ["three-point-angle", "moment-angle"])
def test_a_pure_rotation_about_the_optical_axis_converges_without_retreat(sweep, base, controller, space, name):
    row = _run(sweep, base, controller, space, name)
    assert row["success"] and row["outcome"] == "converged", row["message"]
    assert row["retreat_mm"] < 1.0  # measured ≤ 0.22 mm (the QP's at π), ≤ 1e-9 mm (the pseudo-inverse law's)
    assert row["time_to_converge_s"] < 15.0  # measured 1.7–6.1 s


def test_a_gain_that_steps_at_the_start_makes_the_qp_retreat_on_the_half_turn(sweep):
    """Why the adaptive gain starts smoothly (control.gain): stepped to 3.9 rad/s in the first period, the
    half turn drives a corner point at the δ margin faster than the visibility barrier allows, and the
    QP's least-squares answer mixes a step backwards into the slow-down (measured 9.4 mm; 0.22 mm with
    the smooth start)."""
    variant = {"base": "paper-sim2", "controller": "qp", "space": "moment-angle"}
    task = sweep.start_of(variant, [s["name"] for s in sweep.starts].index("yaw π"))
    sections = {**sweep.sections, "controller": {**sweep.sections["controller"], "gain_rise": 0.0}}
    row = run_task("paper-sim2", variant, task, 0, sweep.run, sections)
    assert row["success"], row["message"]
    assert row["retreat_mm"] > 5.0


@pytest.mark.parametrize("name, yaw", [("yaw π/2", np.pi / 2), ("yaw −2 + translation", 2.0)])
def test_the_literal_three_point_space_reports_the_yaw_it_cannot_see(sweep, name, yaw):
    row = _run(sweep, "paper-sim2", "pseudo-inverse", "three-point", name)
    assert not row["success"] and row["outcome"] == "pose-mismatch", row["message"]
    assert row["err_rotation_rad"] == pytest.approx(yaw, abs=0.05)  # the yaw is untouched


def test_the_zoom_out_start_needs_a_zoom_out_and_is_out_of_view_briefly(sweep):
    variant = {"base": "paper-sim2", "controller": "pseudo-inverse", "space": "three-point-angle"}
    start = sweep.start_of(variant, [s["name"] for s in sweep.starts].index("zoom-out"))["start"]
    scenario = load_experiment("paper-sim2", overrides={**sweep.sections, "start": start}).scenario
    camera, P = scenario.camera, points_in_frame(scenario.X_start, scenario.points_W)
    for f_mm, outside in ((15.0, 4), (10.5, 0)):
        p = camera.project(P, f_mm * 1e-3)
        beyond = np.maximum.reduce([-p[:, 0], -p[:, 1], p[:, 0] - camera.width, p[:, 1] - camera.height])
        assert np.sum(beyond > 0) == outside
        assert beyond.max() < 110.0  # 104 px at 15 mm
    row = _run(sweep, "paper-sim2", "pseudo-inverse", "three-point-angle", "zoom-out")
    assert row["success"], row["message"]
    assert 0.0 < row["time_outside_image_s"] <= 0.8  # measured 0.33 s


NAMED = """base = "paper-sim2"
[factors]
space = ["three-point-angle", "three-point"]
[plant]
dofs = 6
[controller]
gain = "adaptive"
[run]
t_max = 1.0
[[start]]
name = "yaw 1"
rotvec = [0.0, 0.0, 1.0]
f_mm = 15.0
[[start]]
name = "closer"
goal_position_in_camera = [0.1, 0.0, -0.3]
f_mm = 12.0
"""


def test_a_named_start_sweep_runs_and_reports_per_start(tmp_path):
    path = tmp_path / "named.toml"
    path.write_text(NAMED)
    sweep = load_sweep(path)
    assert sweep.named and [s["name"] for s in sweep.starts] == ["yaw 1", "closer"]
    rows = run_sweep(sweep, InlineExecutor(), tmp_path / "o", progress=False)
    assert sorted((r["variant"], r["start_name"]) for r in rows) == [
        ("space=three-point", "closer"), ("space=three-point", "yaw 1"),
        ("space=three-point-angle", "closer"), ("space=three-point-angle", "yaw 1")]
    yaw = {r["variant"]: r for r in rows if r["start_name"] == "yaw 1"}
    assert yaw["space=three-point"]["outcome"] == "pose-mismatch" and not yaw["space=three-point"]["success"]
    write_outputs(sweep, rows, tmp_path / "o")
    summary = (tmp_path / "o" / "summary.md").read_text()
    assert "2 named starts per variant (yaw 1, closer)" in summary
    per_start = markdown_table(summary, column="start")
    assert {"start", "space", "success", "outcome", "time to converge (s)", "retreat (mm)"} <= per_start[0].keys()
    literal = next(r for r in per_start if (r["start"], r["space"]) == ("yaw 1", "three-point"))
    assert (literal["success"], literal["outcome"]) == ("no", "pose-mismatch")
    with open(tmp_path / "o" / "runs.csv") as f:
        assert {r["start_name"] for r in csv.DictReader(f)} == {"yaw 1", "closer"}
