"""The moment space and a half turn about the optical axis (docs/method.md §4.4–§4.5).

The normalized points of the moment space are centred and white, so s lies on a sphere (‖s‖² = 2n) and a
half turn of the camera about its optical axis gives s = −s*, the antipode of the goal: Ĵᵀs̃ = 0 there and
the plain moment space stalls. ``[features] moment_angle = true`` replaces q by q̂ = R(−φ) q, the normalized
points turned back by φ = arg Σ ρ̄_i z_i (their orientation relative to the desired image's), and appends
φ: the turn is then all in φ, whose wrapped error ±π has a non-zero gradient.
"""

import math

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.errors import ConfigError, GeometryError
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate
from zoomvs.spaces import make_space
from zoomvs.spaces.moment import normalized_points
from zoomvs.spaces.subset import restrict

#: φ has weight 0.1, so the stop at ‖s̃‖ < 1e-6 leaves up to 1e-5 rad of rotation (measured 1.0e-5; the
#: run's pose tolerance is 1e-4 rad)
ROTATION_MAX = 3e-5


def _experiment(tmp_path, yaw, moment_angle=True, dofs=4, position=(0.0, 0.0, 0.0), name="half-turn"):
    """The paper's target and zoom settings (Sim 2, moment space), the true depths, the camera started at
    ``position`` (of the goal, in the start camera frame) turned by ``yaw`` about its optical axis."""
    path = tmp_path / f"{name}.toml"
    path.write_text(f'''extends = "paper-sim2-moment"
[features]
moment_angle = {str(moment_angle).lower()}
[start]
rotvec = [0.0, 0.0, {yaw!r}]
goal_position_in_camera = {list(position)!r}
[depth]
estimator = "true"
[plant]
dofs = {dofs}
''')
    return load_experiment(str(path))


def _run(experiment):
    run = simulate(experiment.scenario)
    return run, summarize(run)


def test_plain_moment_space_stalls_at_the_half_turn(tmp_path):
    run, summary = _run(_experiment(tmp_path, math.pi, moment_angle=False))
    assert run.outcome == "stall", run.message
    assert summary["final"]["rotation_rad"] == pytest.approx(math.pi, abs=1e-6)  # it never turned
    assert summary["final"]["error_norm"] == pytest.approx(2 * math.sqrt(2 * 12), rel=1e-6)  # the antipode


@pytest.mark.parametrize("yaw", [math.pi, math.pi - 0.1, 3 * math.pi / 4, -(math.pi - 0.1)])
@pytest.mark.parametrize("dofs", [4, 6])
def test_moment_angle_converges_from_a_half_turn(tmp_path, yaw, dofs):
    run, summary = _run(_experiment(tmp_path, yaw, dofs=dofs))
    assert run.outcome == "converged", run.message
    assert run.scenario.space.name == "moment-angle"
    final = summary["final"]
    assert max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]) < 0.01
    assert final["rotation_rad"] < ROTATION_MAX
    assert summary["time_outside_image_s"] == 0.0
    assert run.log.t[-1] < 55.0


def test_moment_angle_converges_from_an_offset_half_turn_in_6_dof(tmp_path):
    """A half turn away from the goal position: the plain moment space stalls there too; q̂ does not
    see the turn, so the translation is not driven by it (q + φ without the turning back lost the
    target from this start)."""
    run, summary = _run(_experiment(tmp_path, math.pi, dofs=6, position=(0.3, -0.2, 0.2)))
    assert run.outcome == "converged", run.message
    final = summary["final"]
    assert max(final["err_x_mm"], final["err_y_mm"], final["err_z_mm"]) < 0.01 and final["rotation_rad"] < ROTATION_MAX
    plain, _ = _run(_experiment(tmp_path, math.pi, moment_angle=False, dofs=6, position=(0.3, -0.2, 0.2), name="plain"))
    assert plain.outcome == "stall", plain.message


def test_moment_angle_keeps_the_visible_subset_working(tmp_path):
    """The f0 = 20 mm stress start: four points begin outside the image. Each visible subset gets its own
    reference, the desired image's visible points, and the servo converges."""
    path = tmp_path / "f20.toml"
    path.write_text('extends = "paper-sim2-f20-moment"\n[features]\nmoment_angle = true\n')
    run, summary = _run(load_experiment(str(path)))
    assert summary["points_outside_at_start"] > 0 and 0.0 < summary["time_outside_image_s"] < 5.0
    assert run.outcome == "converged", run.message
    assert max(summary["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm")) < 0.01


def test_restrict_references_the_desired_images_visible_points():
    rng = np.random.default_rng(0)
    p_star, p = (np.column_stack([rng.uniform(50, 450, (8, 2)), np.ones(8)]) for _ in range(2))
    space = make_space("moment", with_angle=True, angle_weight=2.0, reference=p_star)
    visible = np.array([0, 2, 3, 5, 7])
    subset = restrict(space, visible, p_star, p)
    assert subset.name == "moment-angle" and subset.angle_weight == 2.0
    assert np.allclose(subset.reference, normalized_points(p_star[visible]))
    assert abs(subset.features(p_star[visible])[-1]) < 1e-12
    assert subset.min_points == 3
    with pytest.raises(GeometryError, match="only 2 points are visible"):
        restrict(space, np.array([1, 4]), p_star, p)
    assert restrict(make_space("moment"), visible, p_star, p).name == "moment"


def test_moment_angle_key_is_validated(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('extends = "paper-sim2"\n[features]\nmoment_angle = true\n')
    with pytest.raises(ConfigError, match=rf"^{path}: features.moment_angle = true applies to the moment space only "
                                          r"\(features.space = 'three-point-angle'\)$"):
        load_experiment(str(path))
    path.write_text('extends = "paper-sim2-moment"\n[features]\nmoment_angle = 1\n')
    with pytest.raises(ConfigError, match=rf"^{path}: features.moment_angle must be true or false \(got 1\)$"):
        load_experiment(str(path))
    path.write_text('extends = "paper-sim2-moment"\n[features]\nmoment_angle = true\nangle_weight = 2.0\n')
    space = load_experiment(str(path)).scenario.space
    assert space.name == "moment-angle" and space.angle_weight == 2.0
    path.write_text('extends = "paper-sim2-moment"\n[features]\nmoment_angle = true\n')
    assert load_experiment(str(path)).scenario.space.angle_weight == 0.1  # the moment angle's own default
    assert load_experiment("paper-sim2").scenario.space.angle_weight == 1.0  # θ12's is unchanged
    assert load_experiment("paper-sim2-moment").scenario.space.name == "moment"  # the plain space is unchanged


def test_shipped_half_turn_pair():
    """paper-sim2-half-turn-moment(-angle): the paper's Sim 2 settings (adaptive depth, zoom rule) at the
    goal position turned by π."""
    plain, _ = _run(load_experiment("paper-sim2-half-turn-moment"))
    assert plain.outcome == "stall", plain.message
    run, summary = _run(load_experiment("paper-sim2-half-turn-moment-angle"))
    assert run.outcome == "converged", run.message
    assert run.scenario.space.name == "moment-angle"
    assert max(summary["final"][k] for k in ("err_x_mm", "err_y_mm", "err_z_mm")) < 0.01
    assert summary["final"]["rotation_rad"] < ROTATION_MAX
