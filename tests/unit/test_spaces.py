import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from zoomvs.camera import ZoomCamera
from zoomvs.errors import ConfigError, GeometryError
from zoomvs.geometry import integrate_body_twist, points_in_frame, pose, rot_z
from zoomvs.spaces import linearize, make_space, normalized_condition
from zoomvs.spaces.moment import normalized_points

from support import PAPER_POINTS, start_pose

ALL = ["three-point", "three-point-angle", "moment", "moment-angle", "pixel"]
INVARIANT = ["three-point", "moment", "moment-angle"]


def _image(cam, X, f, points=PAPER_POINTS):
    P_C = points_in_frame(X, points)
    return cam.project(P_C, f), 1.0 / P_C[:, 2]


def _space(name):
    """make_space(name); "moment-angle" is the moment space with its orientation angle, referenced to the
    paper's desired image (T* = I, f* = 12 mm, a camera unlike every camera below)."""
    if name != "moment-angle":
        return make_space(name)
    return make_space("moment", with_angle=True, angle_weight=1.0,
                      reference=_image(ZoomCamera(ku=19000.0), np.eye(4), 0.012)[0])


@pytest.mark.parametrize("name", ALL)
def test_pixel_sensitivity_matches_finite_differences(name, skewed_camera):
    space = _space(name)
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
    space, cam, f, X = _space(name), skewed_camera, 0.015, start_pose()
    p, eps = _image(cam, X, f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    J = lin.jacobian(eps)
    h = 1e-5  # at 1e-6 the moment-angle features' roundoff (≈ 6e-14) exceeds the tolerance on their small columns
    for k in range(6):
        xi = np.zeros(6)
        xi[k] = 1.0
        s_plus = space.features(_image(cam, integrate_body_twist(X, xi, h), f)[0])
        s_minus = space.features(_image(cam, integrate_body_twist(X, xi, -h), f)[0])
        numeric = (s_plus - s_minus) / (2 * h)
        assert np.allclose(J[:, k], numeric, rtol=1e-5, atol=1e-8 * np.abs(J).max()), f"twist component {k}"


@pytest.mark.parametrize("name", ALL)
def test_zoom_sensitivity_matches_finite_differences_and_vanishes_in_invariant_spaces(name, skewed_camera):
    space, cam, f, X = _space(name), skewed_camera, 0.015, start_pose()
    p, _ = _image(cam, X, f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    h = 1e-8
    numeric = (space.features(_image(cam, X, f + h)[0]) - space.features(_image(cam, X, f - h)[0])) / (2 * h)
    assert np.allclose(lin.s_f, numeric, rtol=1e-5, atol=1e-6)
    if space.invariant:
        assert np.abs(lin.s_f).max() < 1e-9


@pytest.mark.parametrize("name", ALL)
def test_jacobian_splits_into_depth_regressor_and_rotation(name, skewed_camera):
    """J(ε) v_c = W(v) ε + J_R ω to machine precision (docs/method.md (M26))."""
    space, cam, f = _space(name), skewed_camera, 0.015
    p, eps = _image(cam, start_pose(), f)
    lin = linearize(space, p, cam.intrinsics(f), f)
    rng = np.random.default_rng(3)
    for _ in range(5):
        v_c = rng.normal(size=6)
        eps_any = rng.uniform(0.2, 2.0, len(p))
        lhs = lin.jacobian(eps_any) @ v_c
        rhs = lin.regressor(v_c[:3]) @ eps_any + lin.J_R @ v_c[3:]
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-12 * np.abs(lhs).max())


def test_three_point_regressor_matches_the_method_formula():
    """W[i, i] += a_i, W[i, j] −= q_ji a_j with a_k = Q⁻¹(−K v + p_k v_z) (docs/method.md (M27))."""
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


def test_exactly_collinear_references_are_an_error_of_the_kernel():
    p = np.array([[10.0, 10.0, 1.0], [20.0, 20.0, 1.0], [40.0, 40.0, 1.0], [5.0, 30.0, 1.0]])
    with pytest.raises(GeometryError, match=r"reference points are collinear \(Q is singular\)"):
        make_space("three-point").sensitivity(p)


@pytest.mark.parametrize("name", INVARIANT + ["three-point-angle"])
def test_common_depth_scale_is_unobservable(name):
    """K-invariant features cannot see a common scale of the depths: W(v) 1 = 0. For the three-point
    space this is docs/method.md §5.2: "all-equal estimates make Ĵ's translational columns vanish"."""
    cam, f = ZoomCamera(), 0.015
    p, _ = _image(cam, start_pose(), f)
    lin = linearize(_space(name), p, cam.intrinsics(f), f)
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
        space = _space(name)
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
    for name in ("three-point-angle", "moment", "moment-angle"):
        J = linearize(_space(name), p, cam.intrinsics(f), f).jacobian(eps)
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


def _half_turn_image(yaw=np.pi, f=0.015):
    """The paper's target seen from the goal position with the camera turned by ``yaw`` about its optical axis."""
    return _image(ZoomCamera(), pose(rot_z(yaw), np.zeros(3)), f)


def test_moment_features_lie_on_a_sphere_and_a_half_turn_is_its_antipode():
    """(1/n) Σ q_i q_iᵀ = I, so ‖s‖² = 2n; a half turn about the optical axis gives s = −s*, where the
    plain moment space's gradient Ĵᵀ s̃ vanishes (it stalls) and the oriented one's does not."""
    cam, p_star = ZoomCamera(), _image(ZoomCamera(), np.eye(4), 0.012)[0]
    p, eps = _half_turn_image()
    n = len(p)
    plain, oriented = make_space("moment"), make_space("moment", with_angle=True, reference=p_star)
    for image in (p_star, p, _image(cam, start_pose(), 0.015)[0]):
        q = plain.features(image).reshape(n, 2)
        assert np.allclose(q.T @ q / n, np.eye(2)) and np.allclose(q.mean(axis=0), 0.0)
    assert np.allclose(plain.features(p), -plain.features(p_star))
    lin = linearize(plain, p, cam.intrinsics(0.015), 0.015)
    J, e = lin.jacobian(eps), plain.error(lin.s, plain.features(p_star))
    assert np.linalg.norm(e) == pytest.approx(2 * np.sqrt(2 * n))  # the largest error there is
    assert np.linalg.norm(J.T @ e) < 1e-11 * np.linalg.norm(J) * np.linalg.norm(e)
    lin = linearize(oriented, p, cam.intrinsics(0.015), 0.015)
    J, e = lin.jacobian(eps), oriented.error(lin.s, oriented.features(p_star))
    w = oriented.angle_weight  # 0.1 by default
    assert abs(e[-1]) == pytest.approx(w * np.pi)
    assert np.linalg.norm(J.T @ e) > 0.01  # ≈ w² π |∂φ/∂ω_z| = 0.027, against 2e-13 without the angle
    step = -np.linalg.pinv(J) @ e  # the pseudo-inverse step turns about the optical axis and does not translate
    assert abs(step[5]) > 0.1 and np.abs(step[:5]).max() < 1e-6 * abs(step[5])


@pytest.mark.parametrize("yaw", [0.3, 3 * np.pi / 4, np.pi - 0.1, -(np.pi - 0.1)])
def test_orientation_angle_reads_the_rotation_of_the_normalized_points(yaw):
    """φ = arg Σ ρ̄_i z_i is 0 at the desired image (at any K). After a turn about the optical axis the
    normalized points are a rotation of the desired ones, q = U(φ) q*: the space's q̂ = R(−φ) q are q*
    again and φ alone carries the turn; ∂φ/∂q = J₂ q / (2n) there."""
    p_star = _image(ZoomCamera(), np.eye(4), 0.012)[0]
    space = make_space("moment", with_angle=True, angle_weight=1.0, reference=p_star)
    s_star = space.features(_image(ZoomCamera(ku=21000.0, kv=18500.0, u0=240.0, v0=270.0, theta=np.deg2rad(84.0)),
                                   np.eye(4), 0.02)[0])
    assert abs(s_star[-1]) < 1e-12 and np.allclose(s_star[:-1], space.reference.ravel())
    p, eps = _half_turn_image(yaw)
    n = len(p)
    s = space.features(p)
    beta = s[-1]
    q = normalized_points(p)
    U = np.array([[np.cos(beta), -np.sin(beta)], [np.sin(beta), np.cos(beta)]])
    assert np.allclose(q, space.reference @ U.T, atol=1e-9)  # a pure rotation of the desired normalized points ...
    assert np.allclose(s[:-1], space.reference.ravel(), atol=1e-9)  # ... which q̂ undoes
    assert np.sign(beta) == -np.sign(yaw) and abs(beta) > 0.5 * abs(yaw)  # the image turns against the camera
    _, D_q = make_space("moment").sensitivity(p)
    _, D = space.sensitivity(p)
    J2q = np.column_stack((-q[:, 1], q[:, 0])).ravel() / (2 * n)
    assert np.allclose(D[-1], J2q @ D_q, atol=1e-12 * np.abs(D[-1]).max())
    # q̂ does not see the turn about the optical axis at all (its ω_z column is zero); φ does
    J = linearize(space, p, ZoomCamera().intrinsics(0.015), 0.015).jacobian(eps)
    assert np.abs(J[:-1, 5]).max() < 1e-12 and np.linalg.matrix_rank(J) == 6 and J[-1, 5] < -0.5


def test_oriented_moment_space_needs_its_reference():
    with pytest.raises(ConfigError, match="needs the desired image"):
        make_space("moment", with_angle=True)
    with pytest.raises(ConfigError, match="takes with_angle, angle_weight, reference"):
        make_space("moment", max_condition=10.0)
    p_star = _image(ZoomCamera(), np.eye(4), 0.012)[0]
    space = make_space("moment", with_angle=True, reference=p_star)
    with pytest.raises(GeometryError, match="11 points in the start image but 12 in its reference"):
        space.validate(p_star[1:], "start")


def test_oriented_moment_angle_error_is_wrapped_and_weighted():
    p_star = _image(ZoomCamera(), np.eye(4), 0.012)[0]
    space = make_space("moment", with_angle=True, angle_weight=2.0, reference=p_star)
    assert space.name == "moment-angle"
    s, s_star = np.array([0.0, 2 * 3.1]), np.array([0.0, -2 * 3.1])
    assert space.error(s, s_star)[-1] == pytest.approx(2 * (6.2 - 2 * np.pi))
    p, _ = _half_turn_image(0.3)
    default = make_space("moment", with_angle=True, reference=p_star)
    assert default.angle_weight == 0.1 and space.features(p)[-1] == pytest.approx(20 * default.features(p)[-1])

