"""Small dense linear algebra, compiled with numba.

The systems solved in the hot paths are tiny (4x4 to 7x7 in the controller, m x m with m = 1 or 2
in the plant), where LAPACK's call overhead dominates. These kernels do Gaussian elimination with
partial pivoting in place, report failure instead of dividing by zero, and fall back to an SVD
pseudo-inverse only when asked to.
"""

from __future__ import annotations

import numpy as np
from numba import njit

#: A pivot smaller than this times the largest entry of the matrix counts as a failed LU.
PIVOT_RTOL = 1e-14


@njit(cache=True)
def lu_factor(a: np.ndarray, piv: np.ndarray, n: int = -1) -> bool:
    """LU-factorise the square matrix ``a`` in place with partial pivoting.

    On return ``a`` holds L (unit lower, below the diagonal) and U; ``piv[k]`` is the row swapped
    with row k at step k. Returns False when a pivot is (relatively) zero or not finite. ``n``:
    the size of ``a`` when the caller knows it at compile time (the loops then unroll); −1 (the
    default) reads it from ``a``.
    """
    if n < 0:
        n = a.shape[0]
    scale = 0.0
    for i in range(n):
        for j in range(n):
            v = abs(a[i, j])
            if v > scale:
                scale = v
    if not np.isfinite(scale) or scale == 0.0:
        return False
    for k in range(n):
        p = k
        best = abs(a[k, k])
        for i in range(k + 1, n):
            v = abs(a[i, k])
            if v > best:
                best = v
                p = i
        piv[k] = p
        if not best > PIVOT_RTOL * scale:  # also catches NaN
            return False
        if p != k:
            for j in range(n):
                tmp = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = tmp
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            f = a[i, k] * inv
            a[i, k] = f
            if f != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= f * a[k, j]
    return True


@njit(cache=True)
def lu_solve(lu: np.ndarray, piv: np.ndarray, b: np.ndarray, n: int = -1) -> None:
    """Solve ``A x = b`` in place (``b`` becomes ``x``) from the factors of :func:`lu_factor`
    (``n`` as there)."""
    if n < 0:
        n = lu.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= lu[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= lu[i, j] * b[j]
        b[i] = s / lu[i, i]


@njit(cache=True)
def norm1(a: np.ndarray) -> float:
    """Matrix 1-norm (largest column sum of absolute values)."""
    n, m = a.shape
    best = 0.0
    for j in range(m):
        s = 0.0
        for i in range(n):
            s += abs(a[i, j])
        if s > best:
            best = s
    return best


@njit(cache=True)
def cond1_from_lu(a_norm1: float, lu: np.ndarray, piv: np.ndarray, e: np.ndarray) -> float:
    """1-norm condition number ``||A||_1 ||A^-1||_1``, with ``A^-1`` formed from its LU factors.

    Exact rather than estimated: for the n <= 8 systems here the n extra triangular solves cost
    less than one Newton residual evaluation. ``e``: (n,) scratch.
    """
    n = lu.shape[0]
    inv_norm = 0.0
    for j in range(n):
        for i in range(n):
            e[i] = 0.0
        e[j] = 1.0
        lu_solve(lu, piv, e)
        s = 0.0
        for i in range(n):
            s += abs(e[i])
        if s > inv_norm:
            inv_norm = s
    return a_norm1 * inv_norm


@njit(cache=True)
def solve_inplace(a: np.ndarray, b: np.ndarray, piv: np.ndarray, n: int = -1) -> bool:
    """Solve ``a x = b`` in place: ``b`` becomes ``x``, ``a`` its LU factors. False if singular.
    ``n``: the size, as in :func:`lu_factor`."""
    if n < 0:
        n = a.shape[0]
    if n == 0:  # an empty system (a model without constraints): nothing to solve
        return True
    if n == 1:
        if not abs(a[0, 0]) > 0.0:
            return False
        b[0] = b[0] / a[0, 0]
        return True
    if not lu_factor(a, piv, n):
        return False
    lu_solve(a, piv, b, n)
    return True


@njit(cache=True)
def svd_solve(a: np.ndarray, b: np.ndarray, v: np.ndarray, x: np.ndarray) -> None:
    """Minimum-norm least-squares solution ``x`` of ``a x = b`` by a one-sided Jacobi SVD.

    ``a`` (n, n) is overwritten (its columns become U Σ), ``v`` (n, n) is scratch (it becomes V).
    Only singular values below n·eps·σ_max (numerically zero) are dropped: docs/paper_notes.md note 5,
    truncating more is unsafe because the small singular values of the controller's Jacobian
    are physical. Allocates nothing.
    """
    n = a.shape[0]
    for i in range(n):
        for j in range(n):
            v[i, j] = 1.0 if i == j else 0.0
    eps = 2.220446049250313e-16
    for _sweep in range(60):
        rotated = False
        for p in range(n - 1):
            for q in range(p + 1, n):
                alpha = 0.0
                beta = 0.0
                gamma = 0.0
                for k in range(n):
                    alpha += a[k, p] * a[k, p]
                    beta += a[k, q] * a[k, q]
                    gamma += a[k, p] * a[k, q]
                if abs(gamma) <= eps * np.sqrt(alpha * beta) or gamma == 0.0:
                    continue
                rotated = True
                zeta = (beta - alpha) / (2.0 * gamma)
                t = (1.0 if zeta >= 0.0 else -1.0) / (abs(zeta) + np.sqrt(1.0 + zeta * zeta))
                c = 1.0 / np.sqrt(1.0 + t * t)
                s = c * t
                for k in range(n):
                    ap = a[k, p]
                    aq = a[k, q]
                    a[k, p] = c * ap - s * aq
                    a[k, q] = s * ap + c * aq
                    vp = v[k, p]
                    vq = v[k, q]
                    v[k, p] = c * vp - s * vq
                    v[k, q] = s * vp + c * vq
        if not rotated:
            break
    smax = 0.0
    for j in range(n):
        sj = 0.0
        for k in range(n):
            sj += a[k, j] * a[k, j]
        smax = max(smax, np.sqrt(sj))
    tol = n * eps * smax
    for i in range(n):
        x[i] = 0.0
    for j in range(n):
        s2 = 0.0
        ub = 0.0
        for k in range(n):
            s2 += a[k, j] * a[k, j]
            ub += a[k, j] * b[k]
        if np.sqrt(s2) > tol:
            coef = ub / s2  # (u_j · b) / σ_j with u_j = a_j / σ_j
            for i in range(n):
                x[i] += coef * v[i, j]


# Small products written as loops into preallocated outputs: numba maps ``@`` onto BLAS, whose
# call overhead (~0.3-1 µs) and result allocation dwarf the arithmetic at these sizes.
@njit(cache=True)
def mv(a: np.ndarray, x: np.ndarray, out: np.ndarray, r: int = -1, c: int = -1) -> None:
    """out = a @ x for a (r, c) matrix and a (c,) vector (r, c: the sizes when the caller knows
    them at compile time, so that the loops unroll; −1 reads them from ``a``)."""
    if r < 0:
        r, c = a.shape
    for i in range(r):
        s = 0.0
        for j in range(c):
            s += a[i, j] * x[j]
        out[i] = s


@njit(cache=True)
def mtv(a: np.ndarray, x: np.ndarray, out: np.ndarray, r: int = -1, c: int = -1) -> None:
    """out = a.T @ x for a (r, c) matrix and a (r,) vector (sizes as in :func:`mv`)."""
    if r < 0:
        r, c = a.shape
    for j in range(c):
        out[j] = 0.0
    for i in range(r):
        xi = x[i]
        for j in range(c):
            out[j] += a[i, j] * xi


@njit(cache=True)
def mm(a: np.ndarray, b: np.ndarray, out: np.ndarray, r: int = -1, k: int = -1, c: int = -1) -> None:
    """out = a @ b for (r, k) and (k, c) matrices (sizes as in :func:`mv`)."""
    if r < 0:
        r, k = a.shape
        c = b.shape[1]
    for i in range(r):
        for j in range(c):
            s = 0.0
            for t in range(k):
                s += a[i, t] * b[t, j]
            out[i, j] = s


@njit(cache=True)
def mmt(a: np.ndarray, b: np.ndarray, out: np.ndarray, r: int = -1, k: int = -1, c: int = -1) -> None:
    """out = a @ b.T for (r, k) and (c, k) matrices (sizes as in :func:`mv`)."""
    if r < 0:
        r, k = a.shape
        c = b.shape[0]
    for i in range(r):
        for j in range(c):
            s = 0.0
            for t in range(k):
                s += a[i, t] * b[j, t]
            out[i, j] = s


@njit(cache=True)
def copy_into(src: np.ndarray, dst: np.ndarray, n: int = -1) -> None:
    """dst[:] = src for 1-D arrays, as a loop (a slice copy needs the allocator in numba); ``n``
    as in :func:`mv`."""
    if n < 0:
        n = src.shape[0]
    for i in range(n):
        dst[i] = src[i]


@njit(cache=True, inline="always")
def take(ws: np.ndarray, ofs: int, size: int):
    """A (size,) view of the workspace at ``ofs``, and the next offset (no allocation)."""
    return ws[ofs : ofs + size], ofs + size


@njit(cache=True, inline="always")
def take2(wm: np.ndarray, slot: int, rows: int, cols: int):
    """A (rows, cols) view of matrix slot ``slot`` of the 3-D workspace ``wm``, and the next slot.

    (A reshape of a 1-D slice would be contiguous but costs ~40 ns in numba; a 2-D slice of a
    3-D array is free.)"""
    return wm[slot, :rows, :cols], slot + 1
