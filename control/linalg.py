"""Small dense linear algebra for the compiled fast paths: the matrix product, a Cholesky solve (the QP's
null-space damping and the adaptive depth law's implicit step), Householder QR, the null direction it gives,
and a certified lower bound on a matrix's singular-value ratio, with the rank cut they are held to
(the SVD's, as :func:`.pseudo_inverse.least_squares` and :meth:`.qp.QPController.second_stage` apply it)."""

from __future__ import annotations

import functools
import math

import numpy as np
from scipy.linalg import solve_triangular
from ..jit import njit

#: singular values of A below this fraction of the largest are null-space directions (as in least_squares)
RANK_TOLERANCE = 1e-10
#: the fast paths (:func:`.qp._decoupled_stage`, :func:`.pseudo_inverse._full_rank_law`) certify their rank
#: decisions at this factor from the cut: singular value ratios ≥ 100 × the cut, entries taken as zero ≤ 1/100 of it
MARGIN = 100.0
ROUNDING = RANK_TOLERANCE / MARGIN  #: entries below this fraction of their scale are the rounding of a zero


@njit(cache=True)
def product(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """out[:, :q] = A B in place (A m × r, B r × q; columns of ``out`` beyond q are left as they are)."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            t = 0.0
            for k in range(A.shape[1]):
                t += A[i, k] * B[k, j]
            out[i, j] = t


def product_reference(A: np.ndarray, B: np.ndarray, out: np.ndarray) -> None:
    """The plain form of :func:`product`."""
    out[:, :B.shape[1]] = A.dot(B)


@njit(cache=True)
def cholesky_solve(A: np.ndarray, B: np.ndarray) -> None:
    """B ← A⁻¹ B in place for A (n × n) symmetric positive definite and B (n × k): A = L Lᵀ column by column
    (Cholesky–Crout, reading A's lower triangle and overwriting it with L), then L Y = B and Lᵀ X = Y for
    each column of B."""
    n = A.shape[0]
    for j in range(n):
        for i in range(j, n):
            a = A[i, j]
            for k in range(j):
                a -= A[i, k] * A[j, k]
            A[i, j] = math.sqrt(a) if i == j else a / A[j, j]
    for col in range(B.shape[1]):
        for i in range(n):  # L y = b
            t = B[i, col]
            for k in range(i):
                t -= A[i, k] * B[k, col]
            B[i, col] = t / A[i, i]
        for i in range(n - 1, -1, -1):  # Lᵀ x = y
            t = B[i, col]
            for k in range(i + 1, n):
                t -= A[k, i] * B[k, col]
            B[i, col] = t / A[i, i]


def cholesky_solve_reference(A: np.ndarray, B: np.ndarray) -> None:
    """The plain form of :func:`cholesky_solve`, by LAPACK (its factor from A's lower triangle)."""
    L = np.linalg.cholesky(A)
    lower = np.tril_indices(len(A))
    A[lower] = L[lower]
    B[:] = solve_triangular(L, solve_triangular(L, B, lower=True), lower=True, trans="T")


@njit(cache=True)
def householder(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """M (rows × r, rows ≥ r) = Q R by Householder reflections, Q = H_0 ⋯ H_{r−1}, H_j = I − 2 v_j v_jᵀ/‖v_j‖²:
    (V, R) with v_j the column j of V (zero above row j) and R upper triangular (R_jj = 0 and H_j = I
    where the column is zero from the diagonal down)."""
    rows, r = M.shape
    V = M.copy()
    R = np.zeros((r, r))
    for j in range(r):
        for i in range(j):
            R[i, j] = V[i, j]
            V[i, j] = 0.0
        norm2 = 0.0
        for i in range(j, rows):
            norm2 += V[i, j] * V[i, j]
        if norm2 == 0.0:
            continue
        R[j, j] = -np.sqrt(norm2) if V[j, j] >= 0 else np.sqrt(norm2)
        V[j, j] -= R[j, j]  # v_j = column − R_jj e_j
        v2 = 0.0
        for i in range(j, rows):
            v2 += V[i, j] * V[i, j]
        for k in range(j + 1, r):
            t = 0.0
            for i in range(j, rows):
                t += V[i, j] * V[i, k]
            t *= 2.0 / v2
            for i in range(j, rows):
                V[i, k] -= t * V[i, j]
    return V, R


def householder_reference(M: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The plain form of :func:`householder`: the same reflections, a column at a time in numpy."""
    rows, r = M.shape
    V, R = M.astype(float), np.zeros((r, r))
    for j in range(r):
        R[:j, j], V[:j, j] = V[:j, j], 0.0
        v = V[j:, j]  # a view: v_j is written in place
        norm = np.sqrt(v.dot(v))
        if norm == 0.0:
            continue
        R[j, j] = -norm if v[0] >= 0 else norm
        v[0] -= R[j, j]
        V[j:, j + 1:] -= np.outer(v, (2.0 / v.dot(v)) * v.dot(V[j:, j + 1:]))
    return V, R


@njit(cache=True)
def reflect(V: np.ndarray, j: int, y: np.ndarray) -> None:
    """y ← H_j y in place, H_j = I − 2 v_j v_jᵀ/‖v_j‖² with v_j the column j of :func:`householder`'s V
    (H_j = I where v_j is zero)."""
    t, v2 = 0.0, 0.0
    for i in range(j, V.shape[0]):
        t += V[i, j] * y[i]
        v2 += V[i, j] * V[i, j]
    if v2 == 0.0:
        return
    t *= 2.0 / v2
    for i in range(j, V.shape[0]):
        y[i] -= t * V[i, j]


def _reflection(V: np.ndarray, j: int) -> np.ndarray:
    """H_j = I − 2 v_j v_jᵀ/‖v_j‖² of :func:`householder`'s V as a matrix (I where v_j is zero)."""
    v = np.where(np.arange(len(V)) >= j, V[:, j], 0.0)
    v2 = v.dot(v)
    return np.eye(len(v)) - (2.0 / v2) * np.outer(v, v) if v2 != 0.0 else np.eye(len(v))


def reflect_reference(V: np.ndarray, j: int, y: np.ndarray) -> None:
    """The plain form of :func:`reflect`: H_j as a matrix."""
    y[:] = _reflection(V, j).dot(y)


@njit(cache=True)
def last_column(V: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Q e_rows of :func:`householder`'s Q = H_0 ⋯ H_{r−1} (rows × rows): a unit vector, orthogonal to M's
    columns if rows > r."""
    rows, r = V.shape
    y = np.zeros(rows)
    y[rows - 1] = 1.0
    for j in range(r - 1, -1, -1):
        reflect(V, j, y)
    return y


def last_column_reference(V: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The plain form of :func:`last_column`: Q = H_0 ⋯ H_{r−1} as a product of matrices, its last column."""
    return functools.reduce(np.dot, [_reflection(V, j) for j in range(V.shape[1])], np.eye(len(V)))[:, -1]


@njit(cache=True)
def ratio_bound(R: np.ndarray) -> float:
    """A lower bound on σ_r/σ_1 of M = Q R (R r × r upper triangular), within a factor r of it:
    1/(‖R‖_F ‖R⁻¹‖_F), as σ_1 ≤ ‖R‖_F ≤ √r σ_1 and 1/σ_r = ‖R⁻¹‖₂ ≤ ‖R⁻¹‖_F ≤ √r/σ_r (R⁻¹ by back
    substitution); 0 if M is rank-deficient (a zero R_jj), or NaN where R⁻¹ overflows."""
    r = R.shape[0]
    for j in range(r):
        if R[j, j] == 0.0:
            return 0.0
    X = np.zeros((r, r))  # R⁻¹
    for j in range(r):
        X[j, j] = 1.0 / R[j, j]
        for i in range(j - 1, -1, -1):
            t = 0.0
            for k in range(i + 1, j + 1):
                t += R[i, k] * X[k, j]
            X[i, j] = -t / R[i, i]
    norm2, inverse2 = 0.0, 0.0
    for i in range(r):
        for j in range(i, r):
            norm2 += R[i, j] * R[i, j]
            inverse2 += X[i, j] * X[i, j]
    return 1.0 / np.sqrt(norm2 * inverse2)


def svd_ratio_bound(M: np.ndarray) -> float:
    """:func:`ratio_bound` of M's R from M's singular values, as ‖R‖_F = ‖M‖_F and ‖R⁻¹‖_F = ‖M⁺‖_F:
    1/(‖M‖_F ‖M⁺‖_F), 0 if M is rank-deficient (M rows × r, rows ≥ r; the plain forms' certificate)."""
    sv = np.linalg.svd(M, compute_uv=False)
    return float(1.0 / math.sqrt(np.sum(sv ** 2) * np.sum(sv ** -2.0))) if sv[-1] > 0 else 0.0


def ratio_bound_reference(R: np.ndarray) -> float:
    """The plain form of :func:`ratio_bound`, R⁻¹ by LAPACK."""
    if not np.all(np.diag(R)):
        return 0.0
    return float(1.0 / (np.linalg.norm(R) * np.linalg.norm(solve_triangular(R, np.eye(len(R))))))
