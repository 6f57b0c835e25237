"""The backward-Euler computed-torque controller of the paper (eqs. (9) and (16)-(21)).

The desired motion obeys the model with the PD terms inside it (eq. (9), docs/paper_notes.md note 9):

    M ÿᵈ + Φ_qᵀ(qᵈ) λ = Q(qᵈ, yᵈ) + H(qᵈ) u − K_P (qᵈ − q) − K_D (yᵈ − q̇),   φ(qᵈ) = 0,

with the controlled part prescribed, q_cᵈ = p(t). One control step solves the backward-Euler
discretisation (eqs. (16)-(19)) for z = [q_uᵈ, y_uᵈ, u, λ] (2n − l + m unknowns) by Newton–Raphson
with the analytic Jacobian of eq. (21), warm-started from the quadratic extrapolation of the last
three steps' solutions — or from the last solution, whichever was the better guess at the last
step (the same root either way; on smooth motion the extrapolation saves about a quarter of the
iterations, under sensor noise the last solution is the better guess).

Implementation notes
--------------------
* The first block row of eq. (20), q_u − q_u,prev − h y_u = 0, is linear; it is eliminated
  (q_u = q_u,prev + h y_u), which leaves n + m unknowns w = [y_u, u, λ]. Newton on the reduced
  system takes exactly the same iterates as on the full one. :func:`full_residual` and
  :func:`full_jacobian` give eqs. (20)-(21) as printed, for tests and diagnostics.
* The iteration is the one solver of :mod:`ctc_gym.newton` (shared with the general servo form
  of :mod:`ctc_gym.servo`); this module provides its rows (:func:`reduced_residual`,
  :func:`reduced_jacobian`, :func:`prepare`, :func:`finish`).
* Each iteration factorises the reduced Jacobian by LU with partial pivoting; only if that fails
  (a zero pivot) is an SVD least-squares solve used, and the step is flagged ``svd_used``
  (docs/paper_notes.md note 5: truncating small singular values is unsafe here).
* Newton stops when both the residual max|F| <= ``tol_residual`` and the relative step
  max|Δw_i|/(1 + |w_i|) <= ``tol_step`` (note 3). If it has not converged after
  ``max_iterations``, the iterate with the smallest residual is kept (the previous step's solution
  if no iterate is finite) and ``converged`` is False: the output is never NaN.
* Timing is causal (note 6): at t_k the measured q(t_k), q̇(t_k) enter the PD terms
  of the step that solves for the desired state at t_k, and the resulting u_k is held over
  [t_k, t_k + h].
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import _linalg, newton
from ._abi import as_array
from ._jit import source_tag, specialize
from ._linalg import (
    lu_factor,
    lu_solve,
    mm,
    mmt,
    mtv,
    mv,
    take,
    take2,
)
from ._validation import gain_matrix, positive, positive_int
from .models.base import ModelKernels, NatCoordModel

# Layout of the per-step statistics vector: the solver's (ctc_gym.newton), re-exported here.
from .newton import NUM_STATS, STAT_COND, STAT_CONVERGED, STAT_ITERATIONS, STAT_RESIDUAL, STAT_SVD  # noqa: E402, I001


class ControllerKernels(NamedTuple):
    desired_acceleration: Callable
    reduced_residual: Callable
    reduced_jacobian: Callable
    full_residual: Callable
    full_jacobian: Callable
    step: Callable
    reset: Callable


# Model functions and index sets, bound per model by :func:`controller_kernels` (``ctc_gym._jit``).
phi_f = phi_q_f = contraction_f = gen_force_f = gen_force_jac_f = input_matrix_f = None
CIDX = UIDX = np.zeros(0, dtype=np.int64)  # indices of q_c and q_u in q
NC = NU = 0  # their counts (l and n - l)
N = M = 0  # coordinates and constraints

_KERNEL_NAMES = (
    "_reduced_views",
    "reduced_residual",
    "reduced_jacobian",
    "assemble",
    "desired_acceleration",
    "jacobian_blocks",
    "_full_parts",
    "full_residual",
    "full_jacobian",
    "prepare",
    "finish",
    "_projector",
    "_max_abs",
    "reset",
)
_CACHE: dict[tuple, ControllerKernels] = {}
#: Helpers inlined into their callers: a call passes every array as an exploded struct, which
#: for these many-argument helpers cost more than their arithmetic.
_INLINED = (
    "assemble",
    "desired_acceleration",
    "jacobian_blocks",
    "_reduced_views",
    "reduced_residual",
    "reduced_jacobian",
    "prepare",
    "finish",
)
#: Matrix slots of the solver's J and the SVD's V in ``wm`` (after the rows' own 0-8).
J_SLOT, V_SLOT = 9, 10


def controller_kernels(k: ModelKernels, controlled: tuple[int, ...], n: int, m: int) -> ControllerKernels:
    """The controller kernels compiled for model functions ``k`` with n coordinates and m
    constraints (once per model kind). The sizes are compile-time constants of the kernels; the
    step is the one solver of :mod:`ctc_gym.newton` with this module as its row provider."""
    key = (k, tuple(controlled), n, m)  # the objects, not id()s: a freed id can be reused
    if key not in _CACHE:
        cidx = np.array(controlled, dtype=np.int64)
        uidx = np.array([i for i in range(n) if i not in controlled], dtype=np.int64)
        bindings = {
            "phi_f": k.phi,
            "phi_q_f": k.phi_q,
            "contraction_f": k.contraction,
            "gen_force_f": k.gen_force,
            "gen_force_jac_f": k.gen_force_jac,
            "input_matrix_f": k.input_matrix,
            "CIDX": cidx,
            "UIDX": uidx,
            "NC": len(cidx),
            "NU": len(uidx),
            "N": n,
            "M": m,
        }
        module = sys.modules[__name__]
        tag = source_tag(
            module,
            _linalg,
            *[bindings[x] for x in list(bindings)[:6]],
            repr((tuple(controlled), n, m)),
        )
        fns = specialize(module, _KERNEL_NAMES, bindings, tag, inline=_INLINED)
        form = {
            "prepare_f": fns["prepare"],
            "residual_f": fns["reduced_residual"],
            "jacobian_f": fns["reduced_jacobian"],
            "finish_f": fns["finish"],
            "NW0": n + m,
            "NW1": 0,
            "N": n,
            "NL": len(cidx),
            "EQUILIBRATE": False,
            "J_SLOT": J_SLOT,
            "V_SLOT": V_SLOT,
        }
        fns["step"] = newton.compile_solver(form, "closed" + tag)
        _CACHE[key] = ControllerKernels(**{f: fns[f] for f in ControllerKernels._fields})
    return _CACHE[key]


def history_size(n: int, m: int) -> int:
    """Length of the warm-start memory ``w_prev`` of :func:`step`: the two solutions before the
    last (n + m each) and the choice of guess."""
    return 2 * (n + m) + 1


def workspace_shapes(n: int, m: int, l: int) -> tuple[tuple[int], tuple[int, int, int]]:  # noqa: E741
    """Shapes of the vector and matrix workspaces the step needs for a model (n, m, l): the
    solver's vectors, then the rows' scratch; the rows' matrix slots, then J and V."""
    nw = n + m
    return (newton.solver_vectors(nw) + 7 * n + m,), (V_SLOT + 1, nw, nw)


def assemble(qc, qu, out):
    """out = S_c q_c + S_u q_u (n,)."""
    for i in range(NC):
        out[CIDX[i]] = qc[i]
    for i in range(NU):
        out[UIDX[i]] = qu[i]


def desired_acceleration(qd, yd, u, lam, qm, vm, p, minv, kp, kd, jac, hm, f, tn, acc):
    """acc = ÿᵈ = M⁻¹(−Φ_qᵀλ + Q + H u − K_P(qᵈ − q) − K_D(yᵈ − q̇)) (eqs. (13)-(14)); also fills
    jac = Φ_q(qᵈ) and hm = H(qᵈ). ``f``, ``tn``: (n,) scratch."""
    n = N
    phi_q_f(qd, p, jac)
    input_matrix_f(qd, p, hm)
    gen_force_f(qd, yd, p, f)
    mtv(jac, lam, tn, M, n)
    for i in range(n):
        s = f[i] - tn[i]
        for j in range(NC):
            s += hm[i, j] * u[j]
        for j in range(n):
            s -= kp[i, j] * (qd[j] - qm[j]) + kd[i, j] * (yd[j] - vm[j])
        f[i] = s
    mv(minv, f, acc, n, n)


def jacobian_blocks(qd, yd, u, lam, p, minv, kp, kd, jac, hm, dq, dv, a, ma, mb, mh, mjt):
    """ma = M⁻¹A S_u, mb = M⁻¹B S_u, mh = M⁻¹H, mjt = M⁻¹Φ_qᵀ, where
    A = ∂(Φ_qᵀλ − Hu)/∂q + K_P − ∂Q/∂q and B = K_D − ∂Q/∂q̇, so that ∂ÿᵈ/∂q_u = −M⁻¹A S_u and
    ∂ÿᵈ/∂y_u = −M⁻¹B S_u (the blocks of eq. (21)). ``dq``, ``dv``, ``a``: (n, n) scratch."""
    n = N
    gen_force_jac_f(qd, yd, p, dq, dv)
    contraction_f(qd, lam, u, p, a)
    for i in range(n):
        for j in range(NU):
            sa = 0.0
            sb = 0.0
            c = UIDX[j]
            for t in range(n):
                sa += minv[i, t] * (a[t, c] + kp[t, c] - dq[t, c])
                sb += minv[i, t] * (kd[t, c] - dv[t, c])
            ma[i, j] = sa
            mb[i, j] = sb
    mm(minv, hm, mh, n, n, NC)
    mmt(minv, jac, mjt, n, n, M)


def _reduced_views(w, qm, yc, ws, wm):
    n = N
    nl = NC
    mm_ = M
    qu, o = take(ws, 0, NU)
    qd, o = take(ws, o, n)
    yd, o = take(ws, o, n)
    acc, o = take(ws, o, n)
    f, o = take(ws, o, n)
    tn, o = take(ws, o, n)
    ph, o = take(ws, o, mm_)
    jac, s = take2(wm, 0, mm_, n)
    hm, s = take2(wm, s, n, nl)
    return qu, qd, yd, acc, f, tn, ph, jac, hm


def reduced_residual(w, level, qu_prev, yu_prev, g, yc, qm, vm, p, minv, kp, kd, h, R, ws, wm):
    """Residual R of eqs. (20) with q_u = q_u,prev + h y_u eliminated, for w = [y_u, u, λ]
    (the row provider of :mod:`ctc_gym.newton`; ``level`` and ``g`` are the general form's and
    unused here). Leaves qᵈ, yᵈ, Φ_q(qᵈ) and H(qᵈ) in the scratch for :func:`reduced_jacobian`."""
    nl = NC
    mm_ = M
    yu = w[:NU]
    u = w[NU : NU + nl]
    lam = w[NU + nl :]
    qu, qd, yd, acc, f, tn, ph, jac, hm = _reduced_views(w, qm, yc, ws, wm)
    for i in range(NU):
        qu[i] = qu_prev[i] + h * yu[i]
    assemble(yc[0], qu, qd)
    assemble(yc[1], yu, yd)
    desired_acceleration(qd, yd, u, lam, qm, vm, p, minv, kp, kd, jac, hm, f, tn, acc)
    phi_f(qd, p, ph)
    for i in range(NU):
        R[i] = yu[i] - yu_prev[i] - h * acc[UIDX[i]]
    for i in range(nl):
        R[NU + i] = yc[2, i] - acc[CIDX[i]]
    for i in range(mm_):
        R[NU + nl + i] = ph[i]


def reduced_jacobian(w, level, qu_prev, yu_prev, g, yc, qm, vm, p, minv, kp, kd, h, J, ws, wm):
    """Jacobian J of the reduced system (eq. (21) with the first block row eliminated) at the
    w of the last :func:`reduced_residual` call."""
    n = N
    nl = NC
    mm_ = M
    u = w[NU : NU + nl]
    lam = w[NU + nl :]
    qu, qd, yd, acc, f, tn, ph, jac, hm = _reduced_views(w, qm, yc, ws, wm)
    dq, s = take2(wm, 2, n, n)
    dv, s = take2(wm, s, n, n)
    a, s = take2(wm, s, n, n)
    ma, s = take2(wm, s, n, NU)
    mb, s = take2(wm, s, n, NU)
    mh, s = take2(wm, s, n, nl)
    mjt, s = take2(wm, s, n, mm_)
    jacobian_blocks(qd, yd, u, lam, p, minv, kp, kd, jac, hm, dq, dv, a, ma, mb, mh, mjt)
    r3, r4 = NU, NU + nl
    for i in range(NU):
        ui = UIDX[i]
        for j in range(NU):
            J[i, j] = (1.0 if i == j else 0.0) + h * (h * ma[ui, j] + mb[ui, j])
        for j in range(nl):
            J[i, NU + j] = -h * mh[ui, j]
        for j in range(mm_):
            J[i, r4 + j] = h * mjt[ui, j]
    for i in range(nl):
        ci = CIDX[i]
        for j in range(NU):
            J[r3 + i, j] = h * ma[ci, j] + mb[ci, j]
        for j in range(nl):
            J[r3 + i, NU + j] = -mh[ci, j]
        for j in range(mm_):
            J[r3 + i, r4 + j] = mjt[ci, j]
    for i in range(mm_):
        for j in range(NU):
            J[r4 + i, j] = h * jac[i, UIDX[j]]
        for j in range(nl + mm_):
            J[r4 + i, NU + j] = 0.0


def _full_parts(z, yc, qm, vm, p, minv, kp, kd, ws, wm):
    """Shared part of eqs. (20)-(21) at the full z = [q_u, y_u, u, λ]: fills qd, yd, acc (in
    ``ws``) and jac, hm (matrix slots 0, 1)."""
    n = N
    nl = NC
    mm_ = M
    qd, o = take(ws, 0, n)
    yd, o = take(ws, o, n)
    acc, o = take(ws, o, n)
    f, o = take(ws, o, n)
    tn, o = take(ws, o, n)
    jac, s = take2(wm, 0, mm_, n)
    hm, s = take2(wm, s, n, nl)
    assemble(yc[0], z[:NU], qd)
    assemble(yc[1], z[NU : 2 * NU], yd)
    u = z[2 * NU : 2 * NU + nl]
    lam = z[2 * NU + nl :]
    desired_acceleration(qd, yd, u, lam, qm, vm, p, minv, kp, kd, jac, hm, f, tn, acc)


def full_residual(z, qu_prev, yu_prev, yc, qm, vm, p, minv, kp, kd, h, ws, wm, out):
    """F(z) of eq. (20) for z = [q_u, y_u, u, λ] into ``out``; ``yc`` (3, l): q_cᵈ, y_cᵈ, ẏ_cᵈ."""
    n = N
    nl = NC
    mm_ = M
    _full_parts(z, yc, qm, vm, p, minv, kp, kd, ws, wm)
    qd = ws[0:n]
    acc = ws[2 * n : 3 * n]
    ph = ws[5 * n : 5 * n + mm_]
    for i in range(NU):
        out[i] = z[i] - qu_prev[i] - h * z[NU + i]
        out[NU + i] = z[NU + i] - yu_prev[i] - h * acc[UIDX[i]]
    for i in range(nl):
        out[2 * NU + i] = yc[2, i] - acc[CIDX[i]]
    phi_f(qd, p, ph)
    for i in range(mm_):
        out[2 * NU + nl + i] = ph[i]


def full_jacobian(z, qu_prev, yu_prev, yc, qm, vm, p, minv, kp, kd, h, ws, wm, J):
    """J = ∂F/∂z of eq. (21), (2n − l + m) square, into ``J``."""
    n = N
    nl = NC
    mm_ = M
    _full_parts(z, yc, qm, vm, p, minv, kp, kd, ws, wm)
    qd = ws[0:n]
    yd = ws[n : 2 * n]
    u = z[2 * NU : 2 * NU + nl]
    lam = z[2 * NU + nl :]
    jac = wm[0, :mm_, :n]
    hm = wm[1, :n, :nl]
    dq, s = take2(wm, 2, n, n)
    dv, s = take2(wm, s, n, n)
    a, s = take2(wm, s, n, n)
    ma, s = take2(wm, s, n, NU)
    mb, s = take2(wm, s, n, NU)
    mh, s = take2(wm, s, n, nl)
    mjt, s = take2(wm, s, n, mm_)
    jacobian_blocks(qd, yd, u, lam, p, minv, kp, kd, jac, hm, dq, dv, a, ma, mb, mh, mjt)
    nz = z.shape[0]
    for i in range(nz):
        for j in range(nz):
            J[i, j] = 0.0
    r2, r3, r4 = NU, 2 * NU, 2 * NU + nl
    for i in range(NU):
        ui = UIDX[i]
        J[i, i] = 1.0
        J[i, NU + i] = -h
        for j in range(NU):
            J[r2 + i, j] = h * ma[ui, j]
            J[r2 + i, NU + j] = (1.0 if i == j else 0.0) + h * mb[ui, j]
        for j in range(nl):
            J[r2 + i, 2 * NU + j] = -h * mh[ui, j]
        for j in range(mm_):
            J[r2 + i, r4 + j] = h * mjt[ui, j]
    for i in range(nl):
        ci = CIDX[i]
        for j in range(NU):
            J[r3 + i, j] = ma[ci, j]
            J[r3 + i, NU + j] = mb[ci, j]
        for j in range(nl):
            J[r3 + i, 2 * NU + j] = -mh[ci, j]
        for j in range(mm_):
            J[r3 + i, r4 + j] = mjt[ci, j]
    for i in range(mm_):
        for j in range(NU):
            J[r4 + i, j] = jac[i, UIDX[j]]


def prepare(qu_prev, p, wm):
    """Nothing to prepare in the closed form: an empty (n, 0) view (the general form's G)."""
    return wm[0, :N, :0]


def finish(w, level, qu_prev, yu_prev, g, yc, h, qdes, ydes):
    """The memory ← the desired state at the solution w: q_u = q_u,prev + h y_u, y_u; and the full
    desired state (qdes, ydes) with the controlled part from ``yc``."""
    nl = NC
    for i in range(NU):
        qu_prev[i] = qu_prev[i] + h * w[i]
        yu_prev[i] = w[i]
    for i in range(nl):
        qdes[CIDX[i]] = yc[0, i]
        ydes[CIDX[i]] = yc[1, i]
    for i in range(NU):
        qdes[UIDX[i]] = qu_prev[i]
        ydes[UIDX[i]] = yu_prev[i]


def _projector(qd, p, minv, jac, a, wg, piv):
    """At qᵈ: jac = Φ_q(qᵈ) (m, n), wg = W⁻¹Gᵀ (n − l, m) and the LU factors of a = G W⁻¹Gᵀ (m, m),
    where G = Φ_q S_u and W⁻¹ = S_uᵀ M⁻¹ S_u (the mass-weighted metric on q_u). False if a is
    singular (the constraints cannot be met by moving q_u alone)."""
    phi_q_f(qd, p, jac)
    for i in range(NU):
        for k in range(M):
            s = 0.0
            for j in range(NU):
                s += minv[UIDX[i], UIDX[j]] * jac[k, UIDX[j]]
            wg[i, k] = s
    for k in range(M):
        for r in range(M):
            s = 0.0
            for i in range(NU):
                s += jac[k, UIDX[i]] * wg[i, r]
            a[k, r] = s
    return lu_factor(a, piv, M)


def _max_abs(x, size):
    r = 0.0
    for i in range(size):
        v = abs(x[i])
        if not v <= r:  # NaN-safe max
            r = v
    return r


def reset(w, w_prev, qu_prev, yu_prev, level, qm, vm, yc, p, minv, h, tol, max_iter, ws, wm, iws):
    """Initialise the controller's memory from a measurement q, q̇ (``qm``, ``vm``) and the desired
    controlled coordinates at t_0 (``yc`` (3, l): q_cᵈ, y_cᵈ, ẏ_cᵈ), consistently with the
    controller's *own* model.

    The desired state at t_0 is the measured one with q_cᵈ, y_cᵈ put in, made consistent with the
    model's constraints: q_u is projected onto φ(qᵈ) = 0 (Gauss–Newton, least change in the
    mass-weighted metric W⁻¹ = S_uᵀM⁻¹S_u) and then y_u onto Φ_q(qᵈ) yᵈ = 0. A state that meets
    them to ``tol`` is taken as it is. This matters under model mismatch: a plant whose rope is
    longer than the model's is measured off the model's constraint, and a desired state started
    there must jump back onto it in one step — a kilonewton force. Then the previous desired
    state is one period back along yᵈ, u = λ = 0, and no motion of the solution yet
    (w_prev = [w, w]: the first step starts from w itself).

    Returns the number of projection iterations, or −1 if the measurement is not finite or the
    constraints cannot be met (nothing is usable then). ``ws``, ``wm``, ``iws``: the scratch of
    :func:`step`.
    """
    n = N
    qd, o = take(ws, 0, n)
    yd, o = take(ws, o, n)
    ph, o = take(ws, o, M)
    jac, s = take2(wm, 0, M, n)
    a, s = take2(wm, s, M, M)
    wg, s = take2(wm, s, NU, M)
    for i in range(NU):
        qu_prev[i] = qm[UIDX[i]]
        yu_prev[i] = vm[UIDX[i]]
    finite = True
    for i in range(n):
        finite = finite and np.isfinite(qm[i]) and np.isfinite(vm[i])
    for r in range(2):
        for i in range(NC):
            finite = finite and np.isfinite(yc[r, i])
    if not finite:
        return -1
    it = 0
    while True:  # positions: φ(S_c q_cᵈ + S_u q_u) = 0
        assemble(yc[0], qu_prev, qd)
        phi_f(qd, p, ph)
        res = _max_abs(ph, M)
        if res <= tol:
            break
        if it >= max_iter or not np.isfinite(res) or not _projector(qd, p, minv, jac, a, wg, iws):
            return -1
        lu_solve(a, iws, ph, M)
        for i in range(NU):
            for k in range(M):
                qu_prev[i] -= wg[i, k] * ph[k]
        it += 1
    assemble(yc[1], yu_prev, yd)  # velocities: Φ_q(qᵈ) yᵈ = 0, linear in y_u
    phi_q_f(qd, p, jac)
    mv(jac, yd, ph, M, n)
    if _max_abs(ph, M) > tol:
        if not _projector(qd, p, minv, jac, a, wg, iws):
            return -1
        lu_solve(a, iws, ph, M)
        for i in range(NU):
            for k in range(M):
                yu_prev[i] -= wg[i, k] * ph[k]
    w[:] = 0.0
    for i in range(NU):
        qu_prev[i] = qu_prev[i] - h * yu_prev[i]
        w[i] = yu_prev[i]
    nw = NU + NC + M
    for i in range(nw):
        w_prev[i] = w[i]
        w_prev[nw + i] = w[i]
    w_prev[2 * nw] = 1.0
    return it


class LastStepMixin:
    """What both controllers report about their last control step (this one and
    :class:`ctc_gym.servo.GeneralServoController`): they keep its desired state in ``_qdes``,
    ``_ydes`` (n,) and its Newton statistics in ``_stats`` (``STAT_*``)."""

    _qdes: np.ndarray
    _ydes: np.ndarray
    _stats: np.ndarray

    @property
    def q_des(self) -> np.ndarray:
        """Desired coordinates qᵈ (n,) [m] at the last step's instant."""
        return self._qdes.copy()

    @property
    def qdot_des(self) -> np.ndarray:
        """Desired velocities yᵈ (n,) [m/s] at the last step's instant."""
        return self._ydes.copy()

    @property
    def iterations(self) -> int:
        """Newton iterations of the last step."""
        return int(self._stats[STAT_ITERATIONS])

    @property
    def residual(self) -> float:
        """max|F| of the (reduced) Newton system at the returned solution of the last step."""
        return float(self._stats[STAT_RESIDUAL])

    @property
    def condition(self) -> float:
        """1-norm condition number of the last factorised (reduced) Jacobian; inf if SVD was used."""
        return float(self._stats[STAT_COND])

    @property
    def converged(self) -> bool:
        """Whether Newton met both tolerances in the last step."""
        return bool(self._stats[STAT_CONVERGED])

    @property
    def svd_used(self) -> bool:
        """Whether the LU factorisation failed and the SVD fallback solved a Newton step."""
        return bool(self._stats[STAT_SVD])


class ComputedTorqueController(LastStepMixin):
    """Backward-Euler computed-torque controller for an under-actuated natural-coordinate model.

    Args:
        model: the controller's *nominal* model (it may differ from the simulated plant).
        Kp: position gain [N/m]: n diagonal entries or an n x n matrix; None takes
            ``model.default_gains[0]`` (the paper's diag(8, 0.8, 0.8) for the cart-pole).
        Kd: velocity gain [N·s/m]: likewise (``model.default_gains[1]``; paper: diag(20, 4, 4)).
        h: control period [s], > 0 (paper: 0.01).
        tol_residual: Newton residual tolerance max|F|, > 0.
        tol_step: Newton relative step tolerance, > 0.
        max_iterations: Newton iterations per step before giving up (flagged), >= 1.
        servo, servo_level: the servo outputs in their general form and its level (see
            :class:`ctc_gym.servo.GeneralServoController`, which sets them); None: the closed
            form, the outputs are ``model.controlled``.

    Use: :meth:`reset` with the first measurement, then at each control instant
    :meth:`step` with the measured state and the desired outputs; it returns the input u (l,)
    [N] to hold over the next period. Both servo forms run the one solver of
    :mod:`ctc_gym.newton` through :class:`ctc_gym.control.ControllerBinding`.
    """

    def __init__(
        self,
        model: NatCoordModel,
        Kp: np.ndarray | list | tuple | None = None,  # [N/m]
        Kd: np.ndarray | list | tuple | None = None,  # [N s/m]
        h: float = 0.01,  # [s]
        tol_residual: float = 1e-9,
        tol_step: float = 1e-9,
        max_iterations: int = 20,
        *,
        servo: object = None,
        servo_level: str = "position",
    ) -> None:
        from .control import ControllerBinding  # (it builds on this module)

        self.model = model
        Kp = model.default_gains[0] if Kp is None else Kp
        Kd = model.default_gains[1] if Kd is None else Kd
        self.Kp = gain_matrix("controller.Kp", Kp, model.n, model.coordinate_names)
        self.Kd = gain_matrix("controller.Kd", Kd, model.n, model.coordinate_names)
        self.h = positive("controller.h", h)
        self.tol_residual = positive("controller.tol_residual", tol_residual)
        self.tol_step = positive("controller.tol_step", tol_step)
        self.max_iterations = positive_int("controller.max_iterations", max_iterations)
        #: The kernels, memory and workspace sizes of this controller, and checked calls.
        self._ctrl = ControllerBinding(model, servo, servo_level)
        self._k = self._ctrl.kernels
        self._nw = self._ctrl.nw
        self._p = np.ascontiguousarray(model.params, dtype=np.float64)
        self._minv = np.ascontiguousarray(model.mass_inv)
        self._mem = self._ctrl.memory()
        self._w, self._w_prev, self._q_prev, self._y_prev = self._mem
        self._qdes = np.full(model.n, np.nan)
        self._ydes = np.full(model.n, np.nan)
        self._stats = np.zeros(NUM_STATS)
        self._work = self._ctrl.workspace()
        self._ws, self._wm, self._iws = self._work
        self._is_reset = False

    # ------------------------------------------------------------------ state
    def _measured_outputs(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(3, l): the outputs and their rates at a measurement (the default ``desired``)."""
        yc = np.zeros((3, self.model.l))
        yc[0], yc[1] = q[list(self.model.controlled)], v[list(self.model.controlled)]
        return yc

    def reset(self, q: np.ndarray, qdot: np.ndarray, desired: np.ndarray | None = None) -> None:
        """Start a new run from the measured state q, q̇ (each (n,)).

        The controller's memory (its desired state) starts at the measurement made consistent
        with the controller's own model: the outputs at ``desired`` (a (3, l) array as in
        :meth:`step`; None takes the measured ones), the rest projected onto the model's
        constraints φ(qᵈ) = 0, Φ_q qᵈ' = 0. So a plant that differs from the model (a longer
        rope, say) cannot make the first step jump. The previous desired state is taken one
        period back, and the Newton guess for u is zero.

        Raises ``ValueError`` if the inputs are not finite or the constraints cannot be met.
        """
        q, v = self._measurement(q, qdot)
        yc = self._measured_outputs(q, v) if desired is None else self._desired(desired)
        it = self._ctrl.reset(
            self._mem,
            q,
            v,
            yc,
            self._p,
            self._minv,
            self.h,
            self.tol_residual,
            self.max_iterations,
            self._work,
        )
        if it < 0:
            self._is_reset = False
            raise ValueError(
                "reset: q, qdot and desired must be finite, and the outputs must admit a state on "
                "the model's constraints"
            )
        self._qdes[:] = np.nan
        self._ydes[:] = np.nan
        self._stats[:] = 0.0
        self._is_reset = True

    def _desired(self, desired: np.ndarray) -> np.ndarray:
        l = self.model.l  # noqa: E741
        yc = np.ascontiguousarray(desired, dtype=np.float64)
        if yc.shape != (3, l):
            if yc.shape == (3,) and l == 1:
                return yc.reshape(3, 1)
            raise ValueError(f"desired must have shape {(3, l)}; got {yc.shape}")
        return yc

    def step(self, q: np.ndarray, qdot: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """One control step at t_k.

        Args:
            q, qdot: measured state at t_k, each (n,) [m], [m/s].
            desired: (3, l) array of the outputs' desired value, velocity and acceleration at
                t_k (for the cart-pole: x2ᵈ, ẋ2ᵈ, ẍ2ᵈ); (3,) is accepted for l = 1.

        Returns:
            u (l,) [N]: the input to hold over [t_k, t_k + h].
        """
        if not self._is_reset:
            raise RuntimeError("call reset(q, qdot) before the first step")
        q, v = self._measurement(q, qdot)
        yc = self._desired(desired)
        self._ctrl.step(
            self._mem,
            yc,
            q,
            v,
            self._p,
            self._minv,
            self.Kp,
            self.Kd,
            self.h,
            self.tol_residual,
            self.tol_step,
            self.max_iterations,
            True,
            self._qdes,
            self._ydes,
            self._stats,
            self._work,
        )
        if self._stats[STAT_CONVERGED] < 0.0:
            raise ValueError("q, qdot and desired must be finite; the step was not taken")
        return self.u

    def _measurement(self, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.model.n
        q = np.ascontiguousarray(q, dtype=np.float64)
        v = np.ascontiguousarray(qdot, dtype=np.float64)
        if q.shape != (n,) or v.shape != (n,):
            raise ValueError(f"q and qdot must each have shape ({n},); got {q.shape}, {v.shape}")
        return q, v

    # ------------------------------------------------------------------ outputs of the last step
    @property
    def u(self) -> np.ndarray:
        """Input of the last step (l,) [N]."""
        return self._ctrl.inputs(self._w).copy()

    @property
    def memory(self) -> tuple[np.ndarray, np.ndarray]:
        """The stored previous desired state (q_prev, y_prev) (copies): its uncontrolled part
        (n − l,) each in the closed form, all of it (n,) each in the general form."""
        return self._q_prev.copy(), self._y_prev.copy()

    @property
    def lam(self) -> np.ndarray:
        """Desired Lagrange multipliers λ (m,) of the last step [N/m for the cart-pole]."""
        o = self._ctrl.u_offset + self.model.l
        return self._w[o : o + self.model.m].copy()

    # ------------------------------------------------------------------ eqs. (20)-(21) as printed
    def unknowns(self) -> np.ndarray:
        """The last solution as the paper's z = [q_uᵈ, y_uᵈ, u, λ] (2n − l + m,)."""
        return np.concatenate([self._q_prev, self._w])

    def full_residual(
        self,
        z: np.ndarray,
        qu_prev: np.ndarray,
        yu_prev: np.ndarray,
        desired: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
    ) -> np.ndarray:
        """F(z) of eq. (20) (2n − l + m,) for explicit previous desired state and measurement."""
        out = np.empty(self.model.num_unknowns)
        self._k.full_residual(*self._full_args(z, qu_prev, yu_prev, desired, q, qdot), out)
        return out

    def full_jacobian(
        self,
        z: np.ndarray,
        qu_prev: np.ndarray,
        yu_prev: np.ndarray,
        desired: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
    ) -> np.ndarray:
        """J(z) = ∂F/∂z of eq. (21), (2n − l + m, 2n − l + m)."""
        nz = self.model.num_unknowns
        out = np.empty((nz, nz))
        self._k.full_jacobian(*self._full_args(z, qu_prev, yu_prev, desired, q, qdot), out)
        return out

    def _full_args(self, z, qu_prev, yu_prev, desired, q, qdot):
        n, nu = self.model.n, self.model.n - self.model.l
        where = "ComputedTorqueController"
        return (
            as_array(where, "z", z, self.model.num_unknowns),
            as_array(where, "qu_prev", qu_prev, nu),
            as_array(where, "yu_prev", yu_prev, nu),
            self._desired(desired),
            as_array(where, "q", q, n),
            as_array(where, "qdot", qdot, n),
            self._p,
            self._minv,
            self.Kp,
            self.Kd,
            self.h,
            np.empty_like(self._ws),
            np.empty_like(self._wm),
        )
