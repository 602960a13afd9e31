"""Points outside the image are not measured: the features are the visible subset's, and the three-point
space replaces a lost reference by a visible, well-conditioned triple without stopping the servo."""

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.errors import GeometryError
from zoomvs.simulation import simulate
from zoomvs.spaces import make_space, normalized_condition
from zoomvs.spaces.subset import restrict


def _image(seed=0, n=8):
    rng = np.random.default_rng(seed)
    return np.column_stack([rng.uniform(50, 450, (n, 2)), np.ones(n)])


def test_references_are_kept_while_visible_and_replaced_by_the_best_conditioned_visible_triple():
    p_star, p = _image(0), _image(1)
    space = make_space("three-point-angle", (0, 1, 2))
    kept = restrict(space, np.array([0, 1, 2, 4, 6]), p_star, p)
    assert kept.references == (0, 1, 2) and kept.with_angle
    visible = np.array([1, 2, 3, 5, 6, 7])
    new = restrict(space, visible, p_star, p)
    chosen = [int(visible[r]) for r in new.references]
    worst = lambda t: max(normalized_condition(p_star[list(t)]), normalized_condition(p[list(t)]))  # noqa: E731
    from itertools import combinations
    assert worst(chosen) == pytest.approx(min(worst(t) for t in combinations(visible.tolist(), 3)))
    assert restrict(space, visible, p_star, p, current=(3, 5, 7)).references == (2, 3, 5)  # the triple in use stays
    with pytest.raises(GeometryError, match="only 3 points are visible"):
        restrict(space, np.array([1, 2, 3]), p_star, p)


def test_a_reference_point_leaving_the_image_does_not_stop_the_servo():
    run = simulate(load_experiment("panda-occlusion").scenario)
    assert run.outcome == "converged"
    assert run.events[0].endswith("all points in view; references 5, 2, 3")
    lost = [e for e in run.events if "points 1, 2, 3, 4, 6," in e]
    assert lost and "references 5" not in lost[0]  # point 5 left: another triple took over
    assert any(
        e.endswith("s: 1 point out of view: the lens is at its widest (20 mm), only the camera's motion can bring it back")
        for e in run.events)
    assert run.events[-1].endswith("all points in view; references 5, 2, 3")
    outside = ~run.scenario.camera.inside(run.log.p)
    assert outside[:, 4].sum() * run.scenario.dt > 2.0 and not outside[:, [0, 1, 2, 3, 5, 6, 7, 8, 9, 10, 11]].any()
    assert np.isnan(run.log.s_tilde[outside[:, 4]]).any(axis=1).all()  # fewer features while point 5 is out
