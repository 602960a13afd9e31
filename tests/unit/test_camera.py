import numpy as np
import pytest

from zoomvs.camera import ZoomCamera, feature_jacobian, first_order_model, pixel_jacobians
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


def test_pixel_jacobians_equal_k_times_l_as_the_method_writes_it(skewed_camera):
    """The kernel against docs/method.md (M7) in plain numpy: J_i = K L(m_i, ε_i), L homogeneous 3×6, m_i = K⁻¹ p_i."""
    rng = np.random.default_rng(3)
    for cam, f in ((skewed_camera, 0.014), (ZoomCamera(), 0.02)):
        K = cam.intrinsics(f)
        P_C = np.column_stack((rng.uniform(-0.5, 0.5, (9, 2)), rng.uniform(0.5, 3.0, 9)))
        p, eps = cam.project(P_C, f), 1.0 / P_C[:, 2]
        J = pixel_jacobians(p, K, eps)
        for i, ((x, y, _), e) in enumerate(zip(np.linalg.solve(K, p.T).T, eps)):
            L = np.array([[-e, 0, e * x, x * y, -(1 + x * x), y], [0, -e, e * y, 1 + y * y, -x * y, -x], [0] * 6])
            assert np.allclose(J[2 * i:2 * i + 2], (K @ L)[:2], rtol=1e-12, atol=1e-12 * np.abs(K).max())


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


def _random_image(rng, n):
    """A random camera, focal length and n points in front of it: (camera, K, f, P_C, p)."""
    cam = ZoomCamera(ku=rng.uniform(1e4, 3e4), kv=rng.uniform(1e4, 3e4), u0=rng.uniform(100, 400),
                     v0=rng.uniform(100, 400), theta=rng.uniform(1.2, 1.9))
    f = rng.uniform(0.005, 0.05)
    P_C = np.column_stack((rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(0.3, 3.0, n)))
    return cam, cam.intrinsics(f), f, P_C, cam.project(P_C, f)


def test_compiled_intrinsics_projection_and_border_distance_equal_their_plain_forms():
    """K(f) of eq. 3, p = K P_C / Z and δ against numpy and Python's min/max (to 1e-12, or exactly)."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        cam, K, f, P_C, p = _random_image(rng, int(rng.integers(1, 16)))
        fku = f * cam.ku
        assert np.array_equal(K, np.array(((fku, -fku / np.tan(cam.theta), cam.u0),
                                           (0.0, f * cam.kv / np.sin(cam.theta), cam.v0), (0.0, 0.0, 1.0))))
        plain = (P_C / P_C[:, 2:]).dot(K.T)
        np.testing.assert_allclose(p, plain, rtol=0, atol=1e-12 * np.abs(plain).max())
        u, v = p[:, 0].tolist(), p[:, 1].tolist()
        assert cam.border_distance(p) == min(min(u), min(v), cam.width - max(u), cam.height - max(v))


def test_the_compiled_linearization_model_and_feature_jacobian_equal_their_numpy_forms():
    """(J_1, d, s_f, J_R) = (J_p(1), p − c, D d / f, D J_1[:, 3:]) and (J_p(ε), D J_p(ε)) on random D, to 1e-12."""
    rng = np.random.default_rng(12)
    for _ in range(200):
        n = int(rng.integers(1, 16))
        _, K, f, _, p = _random_image(rng, n)
        D = rng.normal(size=(int(rng.integers(1, 40)), 2 * n)) * (rng.random((1, 2 * n)) < 0.7)
        eps = rng.uniform(0.2, 3.0, n)
        J_1, d, s_f, J_R = first_order_model(p, K, D, f)
        d_plain = (p[:, :2] - K[:2, 2]).ravel()
        np.testing.assert_array_equal(J_1, pixel_jacobians(p, K, np.ones(n)))
        np.testing.assert_allclose(d, d_plain, rtol=0, atol=1e-12 * np.abs(d_plain).max())
        for got, plain in ((s_f, D.dot(d_plain) / f), (J_R, D.dot(J_1[:, 3:]))):
            np.testing.assert_allclose(got, plain, rtol=0, atol=1e-12 * np.abs(plain).max())
        J_p, J_s = feature_jacobian(p, K, eps, D)
        np.testing.assert_array_equal(J_p, pixel_jacobians(p, K, eps))
        np.testing.assert_allclose(J_s, D @ J_p, rtol=0, atol=1e-12 * np.abs(D @ J_p).max())


def test_the_compiled_depth_regressor_equals_its_numpy_form():
    """W(v)[:, i] = D_i K L_t(m_i) v against (D * T v) summed over each point's two columns, to 1e-12."""
    from zoomvs.spaces.base import depth_regressor

    rng = np.random.default_rng(13)
    for _ in range(200):
        n = int(rng.integers(1, 16))
        _, K, f, _, p = _random_image(rng, n)
        D = rng.normal(size=(int(rng.integers(1, 40)), 2 * n))
        J_1 = pixel_jacobians(p, K, np.ones(n))
        v = rng.normal(size=3)
        x = D * J_1[:, :3].dot(v)
        plain = x[:, 0::2] + x[:, 1::2]
        np.testing.assert_allclose(depth_regressor(D, J_1, v), plain, rtol=0, atol=1e-12 * np.abs(plain).max())
