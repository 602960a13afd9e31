"""Fixtures shared by the tests, and the ``slow`` marker: every test under tests/system/ (whole
simulations) is slow, and so is any test marked ``@pytest.mark.slow`` elsewhere (a subprocess, a
browser, a sweep); ``pytest -m "not slow"`` is the quick run.

Where a new test goes: tests/unit/ for one module's behaviour on small inputs (a Jacobian, a kernel,
a QP, a config error), tests/system/ for whole runs and what they show, tests/cli/ for the ``zoomvs``
command and its files. Shared helpers are in tests/support.py, the hostile-input harness in
tests/hostile.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from support import PAPER_POINTS

from zoomvs.camera import ZoomCamera

SYSTEM = Path(__file__).parent / "system"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if SYSTEM in Path(item.fspath).parents:
            item.add_marker(pytest.mark.slow)


@pytest.fixture
def paper_points() -> np.ndarray:
    return PAPER_POINTS.copy()


@pytest.fixture
def skewed_camera() -> ZoomCamera:
    """Aspect ratio ≠ 1, skew θ ≠ 90° and an off-centre principal point: nothing special about K."""
    return ZoomCamera(ku=21000.0, kv=18500.0, u0=240.0, v0=270.0, theta=np.deg2rad(84.0))
