"""The pseudo-inverse law's least-squares solve: the minimum-norm solution for any shape of Ĵ J_cam,
including fewer features than joints (few points in view), and where its compiled full-rank form declines."""

import numpy as np
import pytest

from zoomvs.config import load_experiment
from zoomvs.control.pseudo_inverse import _full_rank_law, least_squares
from zoomvs.simulation import simulate


@pytest.mark.parametrize("m, n", [(4, 6), (6, 6), (24, 6), (3, 7), (12, 7)])
def test_least_squares_is_the_minimum_norm_solution(m, n):
    rng = np.random.default_rng(m * 10 + n)
    A, b = rng.normal(size=(m, n)), rng.normal(size=m)
    assert np.allclose(least_squares(A, b), np.linalg.lstsq(A, b, rcond=None)[0], atol=1e-12)


def test_the_full_rank_kernel_leaves_a_rank_deficient_or_short_law_to_the_svd():
    rng = np.random.default_rng(40)
    J_s, s = rng.normal(size=(12, 6)), rng.normal(size=12)
    assert _full_rank_law(J_s, np.eye(6), s, np.zeros(12), 0.3, 0.0)[1]
    J_s[:, 5] = 0.0  # ω_z unobservable: rank 5
    assert not _full_rank_law(J_s, np.eye(6), s, np.zeros(12), 0.3, 0.0)[1]
    assert not _full_rank_law(J_s[:4], np.eye(6), s[:4], np.zeros(4), 0.3, 0.0)[1]  # fewer features than DOFs
    assert not _full_rank_law(rng.normal(size=(12, 6)), rng.normal(size=(6, 7)), s, np.zeros(12), 0.3, 0.0)[1]  # 7 joints


def test_a_run_with_fewer_features_than_dofs_in_view(tmp_path):
    """Part of the target leaves the image: 4 features at some step for a 6-DOF camera (gelss once raised)."""
    path = tmp_path / "e.toml"
    path.write_text('extends = "paper-sim2"\n[plant]\ndofs = 6\n[start]\nrotvec = [0.0, -0.3, 0.0]\n'
                    'goal_position_in_camera = [0.7, 0.3, -0.1]\n')
    run = simulate(load_experiment(str(path)).scenario)
    assert (~np.isnan(run.log.s_tilde)).sum(axis=1).min() < 6  # fewer features than the camera has DOFs
    assert run.outcome == "converged", run.message
