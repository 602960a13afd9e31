"""Shared fixtures: the paper's target, cameras, and cached runs of the shipped experiments."""

from __future__ import annotations

import functools

import numpy as np
import pytest

from zoomvs.camera import ZoomCamera
from zoomvs.config import load_experiment
from zoomvs.geometry import pose, rot_z
from zoomvs.metrics import summarize
from zoomvs.simulation import simulate

PAPER_POINTS = np.array([
    (0.5, -0.5, 2.01), (0.9, 0.2, 2.04), (-0.2, -0.2, 2.0), (0.9, -0.5, 2.01), (0.9, -0.9, 2.01), (0.5, -0.9, 2.01),
    (0.7, -0.7, 2.01), (0.5, -0.2, 2.04), (0.7, 0.0, 2.04), (0.2, 0.2, 2.0), (0.2, -0.2, 2.0), (-0.2, 0.2, 2.0)])


def start_pose(d=(0.7, 0.3, -0.1), yaw=0.3) -> np.ndarray:
    R = rot_z(yaw)
    return pose(R, -R @ np.array(d))


@pytest.fixture
def paper_points() -> np.ndarray:
    return PAPER_POINTS.copy()


@pytest.fixture
def skewed_camera() -> ZoomCamera:
    """Aspect ratio ≠ 1, skew θ ≠ 90° and an off-centre principal point: nothing special about K."""
    return ZoomCamera(ku=21000.0, kv=18500.0, u0=240.0, v0=270.0, theta=np.deg2rad(84.0))


@functools.lru_cache(maxsize=None)
def run_experiment(name: str, controller: str | None = None, **overrides):
    """simulate() of a shipped experiment (cached per session), with its controller replaced and
    Scenario fields overridden."""
    sc = load_experiment(name, controller=controller).scenario
    for key, value in overrides.items():
        setattr(sc, key, value)
    run = simulate(sc)
    return run, summarize(run)
