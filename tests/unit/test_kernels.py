"""Every compiled kernel against its plain numpy form, which stands beside it in the source as
``<kernel>_reference``: the same outputs (returned, and written into its arguments) on random inputs
drawn with a fixed seed per kernel. To 1e-12 of each output's largest entry unless a case says why the
maths allows no better (a solve's forward error grows with its condition number, a closed form's with
its cancellation), or bit for bit where the two forms do the same operations. A kernel added without a
reference or without a case here fails :func:`test_every_kernel_has_a_reference_and_a_case`."""

from __future__ import annotations

import copy
import importlib
import pkgutil
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from numba.core.registry import CPUDispatcher

import zoomvs
import zoomvs.control
from support import decoupled_problem
from zoomvs.camera import ZoomCamera, pixel_jacobians
from zoomvs.control.linalg import householder
from zoomvs.spaces import normalized_condition
from zoomvs.spaces.moment import reversed_cholesky_reference

DRAWS = 200  #: random inputs per kernel


@dataclass(frozen=True)
class Case:
    """How to draw a kernel's arguments and how close its outputs must be to its reference's."""

    draw: Callable[[np.random.Generator], tuple]
    tolerance: float | Callable[[tuple], float] = 1e-12  #: relative to each output's largest entry, or to ``scale``
    #: the scale of an output (args, the reference's output), where its largest entry is not it
    scale: Callable[[tuple, np.ndarray], float] | None = None
    exact: bool = False  #: the same operations in both forms: bit for bit (zeros' signs and NaNs included)


def _kernels() -> dict[str, tuple[CPUDispatcher, object]]:
    """Every numba dispatcher defined in the package's modules, by "module.name", with the module."""
    found = {}
    for package in (zoomvs, zoomvs.control):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if info.name.endswith("__main__"):
                continue
            module = importlib.import_module(info.name)
            for name, value in vars(module).items():
                if isinstance(value, CPUDispatcher) and value.py_func.__module__ == module.__name__:
                    found[f"{module.__name__}.{name}"] = (value, module)
    return found


# ---------------------------------------------------------------------------------------------- draws


def _camera(rng: np.random.Generator) -> tuple[ZoomCamera, float]:
    """A random camera (aspect, skew, principal point) and focal length."""
    cam = ZoomCamera(ku=rng.uniform(1e4, 3e4), kv=rng.uniform(1e4, 3e4), u0=rng.uniform(100, 400),
                     v0=rng.uniform(100, 400), theta=rng.uniform(1.2, 1.9))
    return cam, float(rng.uniform(0.005, 0.05))


def _image(rng: np.random.Generator, n: int | None = None) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """(K, p, f, P_C): n random points in front of a random camera and their pixels."""
    n = int(rng.integers(1, 16)) if n is None else n
    cam, f = _camera(rng)
    P_C = np.column_stack((rng.uniform(-0.5, 0.5, (n, 2)), rng.uniform(0.3, 3.0, n)))
    return cam.intrinsics(f), cam.project(P_C, f), f, P_C


def _sensitivity_matrix(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random D = ∂s/∂p (m × 2n) with some entries zero, as the spaces' are."""
    return rng.normal(size=(int(rng.integers(1, 40)), 2 * n)) * (rng.random((1, 2 * n)) < 0.7)


def _pixels(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack((rng.uniform(0.0, 512.0, (n, 2)), np.ones(n)))


def _spread_pixels(rng: np.random.Generator) -> np.ndarray:
    """Homogeneous pixels whose covariance is not nearly singular (nearly collinear points lose digits in
    either form of the moment space)."""
    while True:
        p = _pixels(rng, int(rng.integers(3, 17)))
        if np.linalg.cond(np.cov(p[:, :2].T)) < 1e4:
            return p


def _moment_loss(p: np.ndarray) -> float:
    """The amplification of S's rounding by the closed form's a² = S₀₀ − b² − c² and d² = S₁₁ − e² (the
    centroid's square against the spread)."""
    S = p.T.dot(p) / len(p)
    T = reversed_cholesky_reference(S)[0]
    return S[0, 0] / T[0, 0] ** 2 + S[1, 1] / T[1, 1] ** 2


def _turned(rng: np.random.Generator, r: np.ndarray) -> np.ndarray:
    """r turned by a random angle and perturbed: C = Σ ρ̄_i z_i is far from 0, φ away from the branch cut."""
    while True:
        turn = rng.uniform(-np.pi + 0.01, np.pi - 0.01)
        q = r.dot(np.array(((np.cos(turn), np.sin(turn)), (-np.sin(turn), np.cos(turn))))) + 0.3 * rng.normal(size=r.shape)
        C = np.sum((r[:, 0] - 1j * r[:, 1]) * (q[:, 0] + 1j * q[:, 1]))
        if abs(np.angle(C)) < np.pi - 1e-6:
            return q


def _three_point(rng: np.random.Generator) -> tuple:
    """Pixels and a reference triple the space accepts (normalized condition ≤ 100)."""
    while True:
        n = int(rng.integers(4, 17))
        p = _pixels(rng, n)
        references = tuple(int(r) for r in rng.choice(n, 3, replace=False))
        if normalized_condition(p[list(references)]) <= 100:
            return p, references, float(rng.uniform(0.1, 3.0)), bool(rng.random() < 0.5)


def _implicit_step(rng: np.random.Generator) -> tuple:
    """The adaptive law's step with cond(I + dt γ2 W̄ᵀW̄) ≤ 1e3, as in the runs."""
    while True:
        m, n = int(rng.integers(2, 14)), int(rng.integers(3, 16))
        W = rng.normal(size=(m, n)) * 10 ** rng.uniform(-2, 0)
        dt, gamma2 = 0.01, 10 ** rng.uniform(0.0, 4.0)
        if np.linalg.cond(np.eye(n) + dt * gamma2 * W.T @ W) <= 1e3:
            return (W, rng.normal(size=m), rng.normal(size=m), rng.uniform(0.2, 3.0, n), dt,
                    float(rng.uniform(0.0, 5.0)), gamma2, 0.4, 3.0)


def _spd(rng: np.random.Generator) -> tuple:
    """A random symmetric positive definite A (its upper triangle garbage: only the lower one is read) and B."""
    n = int(rng.integers(1, 9))
    L = rng.normal(size=(n, n))
    A = L @ L.T + 10.0 ** rng.uniform(-4, 0) * np.eye(n)
    A[np.triu_indices(n, 1)] = rng.normal(size=n * (n - 1) // 2)
    return A, rng.normal(size=(n, int(rng.integers(1, 8))))


def _cond_spd(args: tuple) -> float:
    A = np.tril(args[0]) + np.tril(args[0], -1).T
    return float(np.linalg.cond(A))


def _tall(rng: np.random.Generator) -> np.ndarray:
    """A random tall matrix (rows ≥ columns), its columns of varied scale."""
    r = int(rng.integers(1, 8))
    return rng.normal(size=(int(rng.integers(r, 30)), r)) * 10.0 ** rng.uniform(-3, 3, size=r)


def _triangle(rng: np.random.Generator) -> tuple:
    """An upper triangular R, well conditioned or with a zero pivot."""
    r = int(rng.integers(1, 8))
    R = np.triu(rng.normal(size=(r, r))) + np.diag(rng.choice((-1, 1), r) * rng.uniform(1.0, 3.0, r))
    if rng.random() < 0.1:
        R[rng.integers(r), :] = 0.0
    return (R,)


def _full_rank_law(rng: np.random.Generator) -> tuple:
    """The pseudo-inverse law's inputs: J_s of varied scale and conditioning, J_cam of 3–7 joints or a column
    selection, s_f zero or not; some rank-deficient or with fewer features than joints."""
    nv, m = int(rng.integers(3, 8)), int(rng.integers(4, 30))
    J_s = rng.normal(size=(m, 6)) * 10.0 ** rng.uniform(-2, 3, size=6)
    if rng.random() < 0.1:
        J_s[:, 5] = 0.0  # ω_z unobservable
    J_cam = rng.normal(size=(6, nv)) if rng.random() < 0.5 else np.eye(6)[:, rng.choice(6, min(nv, 6), replace=False)]
    return (J_s, np.ascontiguousarray(J_cam), rng.normal(size=m), rng.normal(size=m) * (rng.random() < 0.3),
            float(rng.uniform(0.1, 4)), float(rng.normal() * 0.01))


def _cond_law(args: tuple) -> float:
    sv = np.linalg.svd(args[0] @ args[1], compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else 1.0


def _problem(rng: np.random.Generator) -> tuple:
    """(x, G, h, lb, ub): rows and bounds around a point x, some active (zero slack), some violated, bounds
    absent (empty) in a quarter."""
    n, m = int(rng.integers(1, 11)), int(rng.integers(0, 41))
    x, G = rng.normal(size=n), rng.normal(size=(m, n))
    h = G @ x + np.where(rng.random(m) < 0.4, 0.0, rng.uniform(-0.1, 1.0, m))
    lb, ub = x - rng.uniform(-0.1, 1.0, n), x + rng.uniform(-0.1, 1.0, n)
    if rng.random() < 0.25:
        lb, ub = np.empty(0), np.empty(0)
    return x, G, h, lb, ub


def _problem_scale(args: tuple, _: np.ndarray) -> float:
    """The residuals' scale: 1 + |x| + |G| |x|."""
    x, G = args[0], args[1]
    return 1.0 + np.abs(x).max() + (np.abs(G).dot(np.abs(x)).max() if len(G) else 0.0)


def _active(rng: np.random.Generator) -> tuple:
    """A point with 40 % of its rows active and 30 % of its coordinates on a bound (lower or upper)."""
    n, m = int(rng.integers(3, 12)), int(rng.integers(0, 30))
    x, G = rng.normal(size=n), rng.normal(size=(m, n))
    h = G @ x + np.where(rng.random(m) < 0.4, 0.0, rng.uniform(1e-3, 1.0, m))
    lb, ub = x - rng.uniform(0.0, 1.0, n), x + rng.uniform(0.0, 1.0, n)
    on = rng.random(n) < 0.3
    lb[on] = x[on]
    up = ~on & (rng.random(n) < 0.2)
    ub[up] = x[up]
    return x, G, h, lb, ub, int(rng.integers(1, n))


def _decoupled(rng: np.random.Generator) -> tuple:
    """Stage 2's arguments around a feasible x₁ = [q̇, ζ, σ] where it decouples (J_cam 6 × 6 or 6 × 7, Ĵ of
    full rank, s_f = 0, H₂ with no (q̇, ζ) term, visibility-like rows G = [R J_cam | g_ζ | −1]), or, in a third
    of the draws, with one of its certificates broken (pixel features, a rank-deficient Ĵ, a fixed joint, a
    row that moves with null(J_cam), a (q̇, ζ) term in H₂, 5 or 8 joints)."""
    nv = int(rng.choice((6, 7, 7, 7, 5, 8), p=(0.3, 0.2, 0.2, 0.2, 0.05, 0.05)))
    a = decoupled_problem(rng, nv)
    Js, s_f, H2, ub, lb, G, m = a["Js"], a["s_f"], a["H2"], a["ub"], a["lb"], a["G"], len(a["h"])
    broken = int(rng.integers(0, 15))
    if broken == 0:
        s_f[0] = 1e-3
    elif broken == 1:
        Js[:, 5] = Js[:, 0]
    elif broken == 2:
        ub[2] = lb[2]
    elif broken == 3 and m:
        G[0, :nv] = rng.normal(size=nv)
    elif broken == 4:
        H2[1, nv] = 1e-3
    return (*a.values(), 1e-7, a["x1"].copy())


def _decoupled_scale(args: tuple, x: np.ndarray) -> float:
    return 1.0 + np.abs(x).max()


def _damping(rng: np.random.Generator) -> tuple:
    """H and a random J_cam of 6 or 7 joints (near-singular in a fifth), damping weights of 1e-8 to 1e-2
    (μ_N = 0 in a third)."""
    nv = int(rng.integers(6, 8))
    J = rng.normal(size=(6, nv))
    if rng.random() < 0.2:
        J[5] = J[0] + 10.0 ** rng.uniform(-8, 0) * rng.normal(size=nv)
    mu, mu_zoom, mu_null = 10.0 ** rng.uniform(-8, -2, size=3) * (1.0, 1.0, rng.random() < 2 / 3)
    return rng.normal(size=(nv + 2, nv + 2)), J, float(mu), float(mu_zoom), float(mu_null)


def _cond_damping(args: tuple) -> float:
    J = args[1]
    return float(np.linalg.cond(J @ J.T + 1e-9 * np.eye(len(J))))


def _normal_equations(rng: np.random.Generator) -> tuple:
    nv, m = int(rng.integers(6, 8)), int(rng.integers(6, 30))
    J_s, J_cam = rng.normal(size=(m, 6)) * 10.0 ** rng.uniform(-1, 2), rng.normal(size=(6, nv))
    return (rng.normal(size=(nv + 2, nv + 2)), rng.normal(size=nv + 2), J_s, J_cam, rng.normal(size=m) * (rng.random() < 0.5),
            float(rng.uniform(0.005, 0.05)), rng.normal(size=m), float(rng.uniform(0.1, 4)), float(rng.uniform(0.5, 2)))


def _visibility(rng: np.random.Generator) -> tuple:
    n, nv = int(rng.integers(3, 13)), int(rng.integers(6, 8))
    p = np.column_stack((rng.uniform(-50, 560, (n, 2)), np.ones(n)))
    return (np.full((4 * n, nv + 2), np.nan), np.full(4 * n, np.nan), rng.normal(size=(2 * n, 6)) * 1e3,
            rng.normal(size=(6, nv)), rng.normal(size=2 * n) * 100, p, float(rng.uniform(0, 60)), 512.0, 480.0,
            float(rng.uniform(0.5, 10)))


def _joint_bounds(rng: np.random.Generator) -> tuple:
    n = int(rng.integers(1, 11))
    v_max = rng.uniform(0.1, 3.0, n)
    limits = np.array((-rng.uniform(0.1, 3.0, n), rng.uniform(0.1, 3.0, n)))
    floor, ceiling = np.array((-v_max, np.zeros(n))), np.array((np.zeros(n), v_max))
    return (rng.normal(size=(2, n + 2)), rng.uniform(-3.5, 3.5, n), limits, floor, ceiling,  # some q past a limit
            float(rng.uniform(0.1, 1) / rng.uniform(1e-3, 0.1)))


def _lens_bounds(rng: np.random.Generator) -> tuple:
    f_min, f_max = float(rng.uniform(0.005, 0.02)), float(rng.uniform(0.03, 0.1))
    f = float((f_min, f_max, rng.uniform(0.001, 0.2))[rng.integers(3)])  # at a limit of the range, or anywhere
    rate = np.inf if rng.random() < 0.25 else float(rng.uniform(0, 0.05))
    return rng.normal(size=(2, 9)), int(rng.integers(0, 9)), f, float(rng.uniform(1e-3, 0.1)), f_min, f_max, rate


def _daqp_bounds(rng: np.random.Generator) -> tuple:
    n, m = int(rng.integers(1, 11)), int(rng.integers(0, 41))
    lb, ub = (np.empty(0), np.empty(0)) if rng.random() < 0.3 else (rng.normal(size=n) - 1.0, rng.normal(size=n) + 1.0)
    return lb, ub, rng.normal(size=m), np.full((2, len(lb) + m), np.nan)


def _householder_of(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    M = _tall(rng)
    if rng.random() < 0.1:
        M[:, rng.integers(M.shape[1])] = 0.0  # a zero column: R_jj = 0 and no reflection
    return householder(M)


def _seen(rng: np.random.Generator) -> tuple:
    """Pixels n×2 or n×3, a fifth of their u and v not numbers, in C or Fortran order."""
    n = int(rng.integers(1, 16))
    p = np.column_stack((rng.uniform(0, 512, (n, 2)), np.ones(n)))[:, :int(rng.integers(2, 4))]
    p[:, :2][rng.random((n, 2)) < 0.2] = np.nan
    return (np.asfortranarray(p) if rng.random() < 0.3 else p,)


def _oriented(rng: np.random.Generator) -> tuple:
    n = int(rng.integers(3, 17))
    r = rng.normal(size=(n, 2))
    return _turned(rng, r), rng.normal(size=(2 * n, 2 * n)), r, float(rng.uniform(0.05, 3.0)), int(rng.choice((0, 5)))


def _point_sensitivity(rng: np.random.Generator) -> tuple:
    p = _spread_pixels(rng)
    T_inv = np.linalg.inv(reversed_cholesky_reference(p.T @ p / len(p))[0])
    return np.ascontiguousarray(p @ T_inv.T), T_inv


def _affine_sensitivity(rng: np.random.Generator) -> tuple:
    n = int(rng.integers(3, 17))
    T_m = np.array(((rng.uniform(0.5, 2.0), rng.normal(), rng.normal()), (0.0, rng.uniform(0.5, 2.0), rng.normal())))
    return T_m, rng.normal(size=(n, 2, 2, 3))


def _feature_jacobian(rng: np.random.Generator) -> tuple:
    K, p, _, _ = _image(rng)
    n = len(p)
    return pixel_jacobians(p, K, np.ones(n)), rng.uniform(0.2, 3.0, n), _sensitivity_matrix(rng, n)


def _first_order_model(rng: np.random.Generator) -> tuple:
    K, p, f, _ = _image(rng)
    return p, K, _sensitivity_matrix(rng, len(p)), f


def _pixel_jacobians(rng: np.random.Generator) -> tuple:
    K, p, _, P_C = _image(rng)
    return p, K, 1.0 / P_C[:, 2]


def _regressor(rng: np.random.Generator) -> tuple:
    K, p, _, _ = _image(rng)
    n = len(p)
    return rng.normal(size=(int(rng.integers(1, 40)), 2 * n)), pixel_jacobians(p, K, np.ones(n)), rng.normal(size=3)


def _angle_error(rng: np.random.Generator) -> tuple:
    m = int(rng.integers(1, 30))
    return rng.normal(size=m) * 3.0, rng.normal(size=m) * 3.0, float(rng.uniform(0.05, 3.0))


def _area(rng: np.random.Generator) -> tuple:
    p = _pixels(rng, 6)
    i, j, k = (int(v) for v in rng.choice(6, 3, replace=False))
    return p, i, j, k


def _product(rng: np.random.Generator) -> tuple:
    """A (m × r), B (r × q) and an ``out`` with two columns more than q (left as they are)."""
    m, r, q = (int(v) for v in rng.integers(1, 9, 3))
    return rng.normal(size=(m, r)), rng.normal(size=(r, q)), rng.normal(size=(m, q + 2))


def _reflect(rng: np.random.Generator) -> tuple:
    V, _ = _householder_of(rng)
    return V, int(rng.integers(V.shape[1])), rng.normal(size=len(V))


def _arm_twist(rng: np.random.Generator) -> tuple:
    """J_cam (6 × nv) of any scale, a step of the joints from tiny to large, and the twist's row to write."""
    nv = int(rng.integers(1, 10))
    q = rng.uniform(-3, 3, nv)
    return (rng.normal(size=(6, nv)) * 10.0 ** rng.uniform(-2, 2), q, q + rng.normal(0, 10.0 ** rng.uniform(-6, 0), nv),
            float(rng.uniform(1e-3, 0.1)), np.full(6, np.nan))


def _motion_model(rng: np.random.Generator) -> tuple:
    """A linearization's D, J_1 (a random camera's), J_R and s_f (zero in a third: the invariant spaces), a
    twist and a zoom rate."""
    K, p, _, _ = _image(rng)
    D = _sensitivity_matrix(rng, len(p))
    m = len(D)
    return (D, pixel_jacobians(p, K, np.ones(len(p))), rng.normal(size=(m, 3)), rng.normal(size=m) * (rng.random() < 0.7),
            rng.normal(size=6), float(rng.normal() * 10.0 ** rng.uniform(-4, 0)))


CASES: dict[str, Case] = {
    "zoomvs.camera._intrinsics": Case(lambda rng: (_camera(rng)[1], *rng.uniform(1e4, 3e4, 2), *rng.uniform(100, 400, 2),
                                                   float(rng.uniform(1.2, 1.9))), exact=True),
    "zoomvs.camera._project": Case(lambda rng: (lambda K, p, f, P_C: (P_C, K))(*_image(rng))),
    "zoomvs.camera._border_distance": Case(lambda rng: (_image(rng)[1], 512.0, 480.0), exact=True),
    "zoomvs.camera.interaction_matrix": Case(lambda rng: (*rng.normal(size=2), float(rng.uniform(0.2, 3.0))), exact=True),
    "zoomvs.camera.pixel_jacobians": Case(_pixel_jacobians),
    "zoomvs.camera.feature_jacobian": Case(_feature_jacobian),
    "zoomvs.camera.first_order_model": Case(_first_order_model),
    "zoomvs.perception.seen_rows": Case(_seen, exact=True),
    "zoomvs.perception._frame_rows": Case(_seen, exact=True),
    "zoomvs.perception._motion_model": Case(_motion_model),
    "zoomvs.servo._arm_twist": Case(_arm_twist),
    # a backward-stable solve of a system with cond ≤ 1e3: forward error ≤ 1e3 ε
    "zoomvs.depth.implicit_step": Case(_implicit_step),
    "zoomvs.spaces.base.angle_last_error": Case(_angle_error),
    "zoomvs.spaces.base.depth_regressor": Case(_regressor),
    "zoomvs.spaces.three_point._area": Case(_area, exact=True),
    "zoomvs.spaces.three_point._sensitivity": Case(_three_point),
    # the closed form's cancellation (:func:`_moment_loss`) amplifies S's rounding
    "zoomvs.spaces.moment.reversed_cholesky": Case(lambda rng: (lambda p: (p.T @ p / len(p),))(_spread_pixels(rng)),
                                                   tolerance=lambda args: 1e-12 * _moment_loss_of_S(args[0])),
    "zoomvs.spaces.moment.normalized_point_sensitivity": Case(_point_sensitivity),
    "zoomvs.spaces.moment.affine_frame_sensitivity": Case(_affine_sensitivity),
    "zoomvs.spaces.moment.normalized_sensitivity": Case(lambda rng: (_spread_pixels(rng),),
                                                        tolerance=lambda args: 1e-12 * _moment_loss(args[0])),
    "zoomvs.spaces.moment._point_sensitivity": Case(lambda rng: (_spread_pixels(rng),),
                                                    tolerance=lambda args: 1e-12 * _moment_loss(args[0])),
    "zoomvs.spaces.moment.oriented_sensitivity": Case(_oriented),
    "zoomvs.control.constraints._visibility_rows": Case(_visibility),
    "zoomvs.control.constraints._joint_bounds": Case(_joint_bounds, exact=True),
    "zoomvs.control.constraints._lens_bounds": Case(_lens_bounds, exact=True),
    # least squares, either solve: forward error ≈ κ ε (κ² ε ‖r‖/(‖A‖‖x‖) with a residual), at most 1e-12 κ
    "zoomvs.control.pseudo_inverse._full_rank_law": Case(_full_rank_law, tolerance=lambda args: 1e-12 * _cond_law(args),
                                                         scale=lambda args, qdot: 1.0 + np.abs(qdot).max()),
    "zoomvs.control.solver._violation": Case(_problem, scale=_problem_scale),
    "zoomvs.control.solver._daqp_bounds": Case(_daqp_bounds, exact=True),
    "zoomvs.control.qp._decoupled_stage": Case(_decoupled, scale=_decoupled_scale),
    "zoomvs.control.qp._active": Case(_active),
    "zoomvs.control.linalg.product": Case(_product),
    # Cholesky and triangular solves are backward stable: forward error ≤ κ(A) ε
    "zoomvs.control.linalg.cholesky_solve": Case(_spd, tolerance=lambda args: 1e-13 * _cond_spd(args)),
    "zoomvs.control.linalg.householder": Case(lambda rng: (_tall(rng),)),
    "zoomvs.control.linalg.reflect": Case(_reflect),
    "zoomvs.control.linalg.last_column": Case(_householder_of),
    # R⁻¹ by back substitution, either form: forward error ≤ κ(R) ε
    "zoomvs.control.linalg.ratio_bound": Case(_triangle, tolerance=lambda args: 1e-13 * max(1.0, np.linalg.cond(args[0]))
                                              if np.all(np.diag(args[0])) else 0.0),
    "zoomvs.control.tasks._normal_equations": Case(_normal_equations),
    # the solve of (J Jᵀ + ε I) X = J: forward error ≤ κ ε
    "zoomvs.control.tasks._damping": Case(_damping, tolerance=lambda args: 1e-13 * _cond_damping(args)),
}


def _moment_loss_of_S(S: np.ndarray) -> float:
    T = reversed_cholesky_reference(S)[0]
    return S[0, 0] / T[0, 0] ** 2 + S[1, 1] / T[1, 1] ** 2


# ------------------------------------------------------------------------------------------ comparison


def _outputs(result: object, args: tuple) -> list[np.ndarray]:
    """The values a call gave: what it returned (tuples flattened), then its array arguments (some kernels
    write into them)."""
    def flat(value: object) -> list[np.ndarray]:
        if isinstance(value, tuple) and value and all(isinstance(v, tuple) for v in value):  # rows of a matrix
            return [np.asarray(value, dtype=float)]
        if isinstance(value, tuple):
            return [a for v in value for a in flat(v)]
        return [] if value is None else [np.asarray(value)]
    return flat(result) + [a for a in args if isinstance(a, np.ndarray)]


def _check(name: str, case: Case, args: tuple, got: list[np.ndarray], want: list[np.ndarray]) -> None:
    assert len(got) == len(want), name
    tolerance = case.tolerance(args) if callable(case.tolerance) else case.tolerance
    for k, (a, b) in enumerate(zip(got, want, strict=True)):
        where = f"{name}: output {k}"
        assert a.shape == b.shape, f"{where}: shape {a.shape} against {b.shape}"
        if b.dtype.kind in "biu" or case.exact:
            assert a.dtype.kind == b.dtype.kind or (a.dtype.kind in "biu" and b.dtype.kind in "biu"), where
            assert np.array_equal(a, b, equal_nan=b.dtype.kind == "f"), f"{where}: {a} against {b}"
            if b.dtype.kind == "f":
                assert np.array_equal(np.signbit(a), np.signbit(b)), f"{where}: the signs of zeros"
            continue
        finite = np.isfinite(b)
        assert np.array_equal(np.isfinite(a), finite) and np.array_equal(a[~finite], b[~finite], equal_nan=True), where
        if not finite.any():
            continue
        scale = case.scale(args, b) if case.scale is not None else np.abs(b[finite]).max()
        error = np.abs(a[finite] - b[finite]).max()
        assert error <= tolerance * scale, f"{where}: off by {error:.3g}, {error / scale:.3g} of its scale"


# ------------------------------------------------------------------------------------------------ tests


def test_every_kernel_has_a_reference_and_a_case():
    """Each numba dispatcher of the package has its plain form ``<name>_reference`` beside it (a plain
    function, not compiled) and a case here; and each case is a kernel's."""
    kernels = _kernels()
    for key, (kernel, module) in kernels.items():
        reference = getattr(module, kernel.py_func.__name__ + "_reference", None)
        assert callable(reference) and not isinstance(reference, CPUDispatcher), f"{key} has no plain form beside it"
        assert key in CASES, f"{key} has no case in tests/test_kernels.py"
    assert not set(CASES) - set(kernels), f"cases of no kernel: {sorted(set(CASES) - set(kernels))}"


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_kernel_equals_its_reference_on_random_inputs(name):
    module_name, function = name.rsplit(".", 1)
    module = importlib.import_module(module_name)
    kernel, reference = getattr(module, function), getattr(module, function + "_reference")
    case = CASES[name]
    rng = np.random.default_rng(zlib.crc32(name.encode()))
    for _ in range(DRAWS):
        args = case.draw(rng)
        kernel_args, reference_args = copy.deepcopy(args), copy.deepcopy(args)
        got = _outputs(kernel(*kernel_args), kernel_args)
        want = _outputs(reference(*reference_args), reference_args)
        _check(name, case, args, got, want)
