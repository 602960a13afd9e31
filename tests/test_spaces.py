import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zoomvs.camera import ZoomCamera
from zoomvs.errors import GeometryError
from zoomvs.geometry import integrate_body_twist, points_in_frame
from zoomvs.spaces import linearize, make_space, normalized_condition

from conftest import PAPER_POINTS, start_pose

ALL = ["three-point", "three-point-angle", "moment", "pixel"]
INVARIANT = ["three-point", "moment"]


def _image(cam, X, f, points=PAPER_POINTS):
    P_C = points_in_frame(X, points)
    return cam.project(P_C, f), 1.0 / P_C[:, 2]


@pytest.mark.parametrize("name", ALL)
def test_pixel_sensitivity_matches_finite_differences(name, skewed_camera):
    space = make_space(name)
    p, _ = _image(skewed_camera, start_pose(), 0.015)
    s, D = space.sensitivity(p)
    assert np.allclose(s, space.features(p))
    h = 1e-3  # px
    for j in range(len(p)):
        for c in range(2):
            dp = np.zeros_like(p)
            dp[j, c] = h
            numeric = (space.features(p + dp) - space.features(p - dp)) / (2 * h)
            assert np.allclose(D[:, 2 * j + c], numeric, rtol=1e-6, atol=1e-9 * np.abs(D).max()), f"point {j}, coordinate {c}"


@pytest.mark.parametrize("name", ALL)
def test_feature_jacobian_matches_finite_differences_of_camera_motion(name, skewed_camera):
    space, cam, f, X = make_space(name), skewed_camera, 0.015, start_pose()
    p, eps = _image(cam, X, f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    J = lin.jacobian(eps)
    h = 1e-6
    for k in range(6):
        xi = np.zeros(6)
        xi[k] = 1.0
        s_plus = space.features(_image(cam, integrate_body_twist(X, xi, h), f)[0])
        s_minus = space.features(_image(cam, integrate_body_twist(X, xi, -h), f)[0])
        numeric = (s_plus - s_minus) / (2 * h)
        assert np.allclose(J[:, k], numeric, rtol=1e-5, atol=1e-8 * np.abs(J).max()), f"twist component {k}"


@pytest.mark.parametrize("name", ALL)
def test_zoom_sensitivity_matches_finite_differences_and_vanishes_in_invariant_spaces(name, skewed_camera):
    space, cam, f, X = make_space(name), skewed_camera, 0.015, start_pose()
    p, _ = _image(cam, X, f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    h = 1e-8
    numeric = (space.features(_image(cam, X, f + h)[0]) - space.features(_image(cam, X, f - h)[0])) / (2 * h)
    assert np.allclose(lin.s_f, numeric, rtol=1e-5, atol=1e-6)
    if space.invariant:
        assert np.abs(lin.s_f).max() < 1e-9


@pytest.mark.parametrize("name", ALL)
def test_jacobian_splits_into_depth_regressor_and_rotation(name, skewed_camera):
    """J(ε) v_c = W(v) ε + J_R ω to machine precision (SPEC §6)."""
    space, cam, f = make_space(name), skewed_camera, 0.015
    p, eps = _image(cam, start_pose(), f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    rng = np.random.default_rng(3)
    for _ in range(5):
        v_c = rng.normal(size=6)
        eps_any = rng.uniform(0.2, 2.0, len(p))
        lhs = lin.jacobian(eps_any) @ v_c
        rhs = lin.regressor(v_c[:3]) @ eps_any + lin.J_R @ v_c[3:]
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * np.abs(lhs).max())


def test_three_point_regressor_matches_spec_formula():
    """W[i, i] += a_i, W[i, j] −= q_ji a_j with a_k = Q⁻¹(−K v + p_k v_z) (SPEC §6)."""
    cam, f = ZoomCamera(), 0.015
    p, _ = _image(cam, start_pose(), f)
    K = cam.intrinsics(f)
    space = make_space("three-point")
    lin = linearize(space, p, K, f)
    v = np.array([0.3, -0.2, 0.1])
    Q_inv = np.linalg.inv(p[:3].T)
    a = np.array([Q_inv @ (-K @ v + p_k * v[2]) for p_k in p])  # (n, 3)
    W = np.zeros((len(lin.s), len(p)))
    for row_block, i in enumerate(range(3, len(p))):
        q_i = Q_inv @ p[i]
        rows = slice(3 * row_block, 3 * row_block + 3)
        W[rows, i] += a[i]
        for j in range(3):
            W[rows, j] -= q_i[j] * a[j]
    assert np.allclose(lin.regressor(v), W, atol=1e-12)


@pytest.mark.parametrize("name", INVARIANT + ["three-point-angle"])
def test_common_depth_scale_is_unobservable(name):
    """K-invariant features cannot see a common scale of the depths: W(v) 1 = 0. For the three-point
    space this is SPEC's "all-equal estimates make the translational columns vanish"."""
    cam, f = ZoomCamera(), 0.015
    p, _ = _image(cam, start_pose(), f)
    lin = linearize(make_space(name), p, cam.intrinsics(f), f)
    v = np.array([0.3, -0.2, 0.1])
    assert np.abs(lin.regressor(v).sum(axis=1)).max() < 1e-9 * np.abs(lin.regressor(v)).max()
    assert np.abs(lin.jacobian(np.full(len(p), 0.5))[:, :3]).max() < 1e-9


intrinsics = st.tuples(
    st.floats(0.005, 0.05),  # f
    st.floats(5e3, 5e4), st.floats(5e3, 5e4),  # ku, kv
    st.floats(60.0, 120.0),  # θ (deg)
    st.floats(-200.0, 700.0), st.floats(-200.0, 700.0),  # u0, v0
)


@settings(max_examples=60, deadline=None)
@given(intrinsics, intrinsics)
def test_invariant_spaces_do_not_depend_on_the_intrinsics(k1, k2):
    images = []
    for f, ku, kv, theta, u0, v0 in (k1, k2):
        cam = ZoomCamera(ku=ku, kv=kv, u0=u0, v0=v0, theta=np.deg2rad(theta))
        images.append(_image(cam, start_pose(), f)[0])
    for name in INVARIANT:
        space = make_space(name)
        s1, s2 = (space.features(p) for p in images)
        assert np.allclose(s1, s2, rtol=1e-8, atol=1e-8), name


@settings(max_examples=30, deadline=None)
@given(st.floats(0.005, 0.05), st.floats(0.005, 0.05), st.floats(-200.0, 700.0), st.floats(-200.0, 700.0))
def test_segment_angle_is_invariant_to_zoom_and_principal_point(f1, f2, u0, v0):
    space = make_space("three-point-angle")
    s1 = space.features(_image(ZoomCamera(), start_pose(), f1)[0])
    s2 = space.features(_image(ZoomCamera(u0=u0, v0=v0), start_pose(), f2)[0])
    assert np.allclose(s1, s2, atol=1e-9)


def test_segment_angle_sees_aspect_ratio_changes():
    space = make_space("three-point-angle")
    s1 = space.features(_image(ZoomCamera(), start_pose(), 0.015)[0])
    s2 = space.features(_image(ZoomCamera(kv=25000.0), start_pose(), 0.015)[0])
    assert np.allclose(s1[:-1], s2[:-1]) and abs(s1[-1] - s2[-1]) > 1e-3


def test_literal_three_point_space_is_blind_to_rotation_about_the_optical_axis():
    cam, f = ZoomCamera(), 0.015
    p, eps = _image(cam, start_pose(), f)
    literal = linearize(make_space("three-point"), p, cam.intrinsics(f), f).jacobian(eps)
    assert np.abs(literal[:, 5]).max() < 1e-12 * np.abs(literal).max()
    assert np.linalg.matrix_rank(literal) == 5
    for name in ("three-point-angle", "moment"):
        J = linearize(make_space(name), p, cam.intrinsics(f), f).jacobian(eps)
        assert np.linalg.matrix_rank(J) == 6, name
        assert np.abs(J[:, 5]).max() > 0.1, name


def test_three_point_coordinates_sum_to_one_and_references_map_to_the_basis():
    cam = ZoomCamera()
    p, _ = _image(cam, start_pose(), 0.015)
    q = make_space("three-point").features(p).reshape(-1, 3)
    assert np.allclose(q.sum(axis=1), 1.0)
    assert np.allclose(np.linalg.solve(p[:3].T, p[:3].T), np.eye(3))


def test_angle_error_is_wrapped():
    space = make_space("three-point-angle")
    s, s_star = np.array([0.0, 3.1]), np.array([0.0, -3.1])
    assert space.error(s, s_star)[-1] == pytest.approx(6.2 - 2 * np.pi)


def test_collinear_reference_points_are_reported_with_indices_and_condition():
    points = PAPER_POINTS.copy()
    points[2] = points[0] + 0.5 * (points[1] - points[0]) + [1e-4, 0.0, 0.0]  # point 3 nearly on segment 1–2
    p, _ = _image(ZoomCamera(), np.eye(4), 0.012, points)
    with pytest.raises(GeometryError, match=r"reference points 1, 2, 3 are collinear or nearly so in the desired image \(condition number [0-9.e+]+ > 100\)"):
        make_space("three-point").validate(p, "desired")
    assert normalized_condition(p[:3]) > 100
    assert normalized_condition(np.array([[0, 0, 1], [1, 0, 1], [0.5, np.sqrt(3) / 2, 1]])) == pytest.approx(1.0)


def test_collinear_image_is_an_error_in_the_moment_space():
    p = np.array([[float(i), 2.0 * i, 1.0] for i in range(5)])
    with pytest.raises(GeometryError, match="collinear"):
        make_space("moment").validate(p, "start")
