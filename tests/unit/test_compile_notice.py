"""The first-run notice: one line when numba compiles, none when nothing is compiled."""

import io

import numpy as np
from numba import njit

from zoomvs.camera import ZoomCamera
from zoomvs.compile_notice import MESSAGE, announce_compilation


def test_the_notice_is_one_line_at_the_first_compilation_and_none_without_one():
    camera = ZoomCamera()
    camera.intrinsics(0.01)  # compiled (or loaded from the cache) before the notice listens
    stream = io.StringIO()
    announce_compilation(stream)
    camera.intrinsics(0.02)  # already compiled: nothing to say
    assert stream.getvalue() == ""

    @njit
    def first(x):
        return x + 1.0

    @njit
    def second(x):
        return x * 2.0

    assert first(1.0) == 2.0 and second(np.float64(2.0)) == 4.0
    assert stream.getvalue() == MESSAGE + "\n"
