import numpy as np
import pytest

from zoomvs.camera import ZoomCamera, pixel_jacobians
from zoomvs.errors import ConfigError, GeometryError
from zoomvs.geometry import integrate_body_twist, points_in_frame
from zoomvs.spaces import PixelSpace, linearize

from support import PAPER_POINTS, start_pose


def test_intrinsics_follow_eq3(skewed_camera):
    cam, f = skewed_camera, 0.013
    K = cam.intrinsics(f)
    assert K[0, 0] == pytest.approx(f * cam.ku)
    assert K[0, 1] == pytest.approx(-f * cam.ku / np.tan(cam.theta))
    assert K[1, 1] == pytest.approx(f * cam.kv / np.sin(cam.theta))
    assert np.allclose(K[:, 2], [cam.u0, cam.v0, 1.0])
    h = 1e-7
    assert np.allclose((cam.intrinsics(f + h) - cam.intrinsics(f - h)) / (2 * h), cam.intrinsics_rate(), rtol=1e-7)


def test_pixel_jacobian_matches_finite_differences(skewed_camera):
    cam, f, X = skewed_camera, 0.014, start_pose()
    P_C = points_in_frame(X, PAPER_POINTS)
    p = cam.project(P_C, f)
    K = cam.intrinsics(f)
    J = pixel_jacobians(p, K, 1.0 / P_C[:, 2]).reshape(-1, 2, 6)
    h = 1e-6
    for k in range(6):
        xi = np.zeros(6)
        xi[k] = 1.0
        p_plus = cam.project(points_in_frame(integrate_body_twist(X, xi, h), PAPER_POINTS), f)
        p_minus = cam.project(points_in_frame(integrate_body_twist(X, xi, -h), PAPER_POINTS), f)
        numeric = (p_plus - p_minus)[:, :2] / (2 * h)
        assert np.allclose(J[:, :, k], numeric, rtol=1e-6, atol=1e-5), f"twist component {k}"


def test_zoom_jacobian_matches_finite_differences(skewed_camera):
    """∂p/∂f = (∂K/∂f) m (docs/method.md (M9)), which the linearization reads as d / f, d = p − c."""
    for cam, f in ((skewed_camera, 0.02), (ZoomCamera(), 0.02)):
        P_C = points_in_frame(start_pose(), PAPER_POINTS)
        p = cam.project(P_C, f)
        K = cam.intrinsics(f)
        h = 1e-8
        numeric = (cam.project(P_C, f + h) - cam.project(P_C, f - h))[:, :2] / (2 * h)
        spec = (P_C / P_C[:, 2:]).dot(cam.intrinsics_rate().T)[:, :2]
        d = linearize(PixelSpace(), p, K, f).d.reshape(-1, 2)
        assert np.allclose(d / f, numeric, rtol=1e-6)
        assert np.allclose(d / f, spec, rtol=1e-12)


def test_static_points_move_as_minus_v_minus_omega_cross_p():
    X, xi, h = start_pose(), np.array([0.1, -0.2, 0.05, 0.3, -0.1, 0.2]), 1e-6
    P = points_in_frame(X, PAPER_POINTS)
    dP = (points_in_frame(integrate_body_twist(X, xi, h), PAPER_POINTS) - points_in_frame(integrate_body_twist(X, xi, -h), PAPER_POINTS)) / (2 * h)
    assert np.allclose(dP, -xi[:3] - np.cross(xi[3:], P), atol=1e-7)


def test_point_behind_the_camera_is_an_error():
    cam = ZoomCamera()
    with pytest.raises(GeometryError, match=r"^point 2 \(Z = -1 m\) is behind the camera$"):
        cam.project(np.array([[0.0, 0.0, 2.0], [0.1, 0.0, -1.0], [0.0, 0.1, 2.0]]), 0.012)


def test_border_distance_is_over_all_points_and_sides():
    cam = ZoomCamera()
    p = np.array([[100.0, 200.0, 1.0], [500.0, 256.0, 1.0], [256.0, 30.0, 1.0]])
    assert cam.border_distance(p) == pytest.approx(12.0)  # W − u of point 2
    p[2, 1] = -5.0
    assert cam.border_distance(p) == pytest.approx(-5.0)
    assert list(cam.inside(p)) == [True, True, False]


def test_lens_range_and_bad_intrinsics_are_errors():
    cam = ZoomCamera()
    with pytest.raises(ConfigError, match=r"f = 60 mm is outside the lens range \[5, 50\] mm"):
        cam.check_focal_length(0.06)
    with pytest.raises(ConfigError, match="f_range"):
        ZoomCamera(f_range=(0.05, 0.005))

