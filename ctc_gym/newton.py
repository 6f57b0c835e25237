"""The one Newton solver of the computed-torque controller, for both servo forms.

Each control step solves the backward-Euler system of the desired motion F(w) = 0 for the
reduced unknown w (the kinematic rows eliminated). What the rows are depends on how the servo
constraints are written; the solver does not: it is specialised per form (``ctc_gym._jit``) with
the form's *row provider* bound to these module-level names:

=====================  ==================================================================
name                   what the form provides
=====================  ==================================================================
``prepare_f``          ``prepare(q_prev, p, wm) -> g``: what the rows need from the memory
                       before the iteration (the general form's output directions
                       G = H_q(q_prev)ᵀ; the closed form returns an empty view)
``residual_f``         ``residual(w, level, q_prev, y_prev, g, yc, qm, vm, p, minv, kp, kd,
                       h, R, ws, wm)``: the residual R (nw,) at w
``jacobian_f``         ``jacobian(..., J, ws, wm)`` (same arguments, J for R): ∂R/∂w (nw, nw)
``finish_f``           ``finish(w, level, q_prev, y_prev, g, yc, h, qdes, ydes)``: the
                       memory ← the desired state at the solution, also into (qdes, ydes)
``NW0``, ``NW1``       nw = NW0 + NW1 · level unknowns
``EQUILIBRATE``        scale rows and columns of J to unit max-norm before LU (the general
                       form, whose rows differ by powers of h)
``J_SLOT``, ``V_SLOT`` the matrix slots of ``wm`` for J and the SVD's V
=====================  ==================================================================

:mod:`ctc_gym.controller` (closed form, h(q) = S_cᵀq) and :mod:`ctc_gym.servo` (general form)
are the two row providers; :func:`ctc_gym.control.ControllerBinding` compiles the pair.

The iteration (identical for both): warm start from the quadratic extrapolation of the last
three solutions 3 w − 3 w₁ + w₂, or from the last solution w if that was the better guess at the
last step; Newton with the analytic Jacobian, LU with partial pivoting, an SVD least-squares step
only if LU fails (flagged ``svd_used``); stop when max|R| <= ``tol_res`` and the relative step
max|Δw_i|/(1 + |w_i|) <= ``tol_step``; if not converged after ``max_iter`` iterations the iterate
with the smallest residual is kept (the previous solution if none is finite), flagged — the
output is never NaN. Statistics: ``STAT_*`` of :mod:`ctc_gym.controller`.

Workspace: ``ws`` holds the solver's eight vectors of nw first (R, w0, best, dw, e, pred, rs,
cs), then the form's scratch (``ws[8 nw:]``); ``wm`` the form's matrix slots and J, V.
"""

from __future__ import annotations

import numpy as np

from ._linalg import cond1_from_lu, copy_into, lu_factor, lu_solve, norm1, svd_solve, take

# Layout of the per-step statistics vector.
STAT_ITERATIONS, STAT_RESIDUAL, STAT_COND, STAT_CONVERGED, STAT_SVD = range(5)
NUM_STATS = 5

#: Names compiled per form (with the form's row provider bound).
KERNEL_NAMES = ("_max_abs", "_equilibrate", "step")
#: Of those, inlined into ``step``.
INLINED = ("_max_abs", "_equilibrate")

# Bound per form by ctc_gym.control (see the module docstring).
prepare_f = residual_f = jacobian_f = finish_f = None
NW0 = NW1 = 0
N = NL = 0  # coordinates, inputs (for the finiteness check of the measurement)
EQUILIBRATE = False
J_SLOT = V_SLOT = 0


def solver_vectors(nw: int) -> int:
    """Length of the solver's own part of ``ws`` for nw unknowns (the form's scratch follows)."""
    return 8 * nw


def _max_abs(x, size):
    r = 0.0
    for i in range(size):
        v = abs(x[i])
        if not v <= r:  # NaN-safe max
            r = v
    return r


def _equilibrate(J, rs, cs, nw):
    """Scale J in place to D_r J D_c, rows then columns to unit max-norm (rs, cs: the diagonals).

    Exact arithmetic takes the same Newton step. The general form's position-level rows and
    columns differ by powers of h; scaling takes the condition number of the factorised matrix
    from ~2e8 to ~2e4 on the cart-pole at h = 5 ms (steps flagged not converged at round-off: 16
    instead of 20 of 12004 with ``tol_step`` = 1e-9, 0 instead of 6 with 1e-8). A zero or
    non-finite row or column keeps scale 1 (LU then fails and SVD takes over)."""
    for i in range(nw):
        r = 0.0
        for j in range(nw):
            v = abs(J[i, j])
            if v > r:
                r = v
        rs[i] = 1.0 / r if r > 0.0 and np.isfinite(r) else 1.0
        for j in range(nw):
            J[i, j] *= rs[i]
    for j in range(nw):
        c = 0.0
        for i in range(nw):
            v = abs(J[i, j])
            if v > c:
                c = v
        cs[j] = 1.0 / c if c > 0.0 and np.isfinite(c) else 1.0
        for i in range(nw):
            J[i, j] *= cs[j]


def step(
    w,
    w_prev,
    q_prev,
    y_prev,
    level,
    yc,
    qm,
    vm,
    p,
    minv,
    kp,
    kd,
    h,
    tol_res,
    tol_step,
    max_iter,
    want_cond,
    qdes,
    ydes,
    stats,
    ws,
    wm,
    iws,
):
    """One control step, in place.

    ``w`` (nw,) the last solution, ``w_prev`` (2 nw + 1,) = [w₁, w₂, flag] the two before it and
    the choice of warm start, ``q_prev``, ``y_prev`` the form's memory of the desired state;
    ``level`` the general form's servo level (0 for the closed form); ``yc`` (3, l): desired
    outputs, their rates and accelerations at t_k; ``qm``, ``vm`` (n,): the measurement; ``p``,
    ``minv``, ``kp``, ``kd``: the nominal model's parameters, M⁻¹ and the gains; ``qdes``,
    ``ydes`` (n,), ``stats`` (NUM_STATS,): outputs (the condition number only if ``want_cond``:
    it costs nw triangular solves per iteration). ``stats[STAT_CONVERGED] = −1`` if the inputs
    were not finite (nothing changed then).
    """
    nw = NW0 + NW1 * level
    finite = True
    for i in range(N):
        finite = finite and np.isfinite(qm[i]) and np.isfinite(vm[i])
    for r in range(3):
        for i in range(NL):
            finite = finite and np.isfinite(yc[r, i])
    if not finite:  # refuse the measurement: nothing changes, the caller is told
        stats[STAT_CONVERGED] = -1.0
        return
    R, o = take(ws, 0, nw)
    w0, o = take(ws, o, nw)
    best, o = take(ws, o, nw)
    dw, o = take(ws, o, nw)
    e, o = take(ws, o, nw)
    pred, o = take(ws, o, nw)
    rs, o = take(ws, o, nw)
    cs, o = take(ws, o, nw)
    scratch = ws[o:]
    J = wm[J_SLOT, :nw, :nw]
    V = wm[V_SLOT, :nw, :nw]
    g = prepare_f(q_prev, p, wm)
    copy_into(w, w0, nw)  # the last solution: the fallback if no iterate is finite
    for i in range(nw):  # quadratic extrapolation of the last three solutions
        pred[i] = 3.0 * (w[i] - w_prev[i]) + w_prev[nw + i]
    if w_prev[2 * nw] > 0.5:  # it beat the last solution as a guess at the last step
        copy_into(pred, w, nw)
    copy_into(w, best, nw)
    best_res = np.inf
    it = 0
    step_size = np.inf
    converged = False
    svd_used = False
    cond = np.nan
    res = np.inf
    while True:
        # One call site each for the rows' residual and Jacobian: numba inlines a row provider
        # at every call site, and each copy costs its full compile time.
        residual_f(w, level, q_prev, y_prev, g, yc, qm, vm, p, minv, kp, kd, h, R, scratch, wm)
        res = _max_abs(R, nw)
        if res < best_res:  # False for NaN
            best_res = res
            copy_into(w, best, nw)
        if it > 0 and res <= tol_res and step_size <= tol_step:
            converged = True
            break
        if it >= max_iter or not np.isfinite(res):
            break
        jacobian_f(w, level, q_prev, y_prev, g, yc, qm, vm, p, minv, kp, kd, h, J, scratch, wm)
        for i in range(nw):  # J as computed, for the SVD if LU fails (LU overwrites J)
            for j in range(nw):
                V[i, j] = J[i, j]
        jn = norm1(J) if want_cond else 0.0
        if EQUILIBRATE:
            _equilibrate(J, rs, cs, nw)
            for i in range(nw):
                dw[i] = -R[i] * rs[i]
        else:
            for i in range(nw):
                dw[i] = -R[i]
        if lu_factor(J, iws, nw):  # nw is a compile-time constant in the closed form: loops unroll
            lu_solve(J, iws, dw, nw)
            if EQUILIBRATE:
                for i in range(nw):
                    dw[i] *= cs[i]
            if want_cond:
                if EQUILIBRATE:  # of the unscaled J: J⁻¹ = D_c (D_r J D_c)⁻¹ D_r
                    inv_norm = 0.0
                    for j in range(nw):
                        for i in range(nw):
                            e[i] = 0.0
                        e[j] = rs[j]
                        lu_solve(J, iws, e, nw)
                        sj = 0.0
                        for i in range(nw):
                            sj += abs(cs[i] * e[i])
                        if sj > inv_norm:
                            inv_norm = sj
                    cond = jn * inv_norm
                else:
                    cond = cond1_from_lu(jn, J, iws, e)
        else:
            for i in range(nw):
                e[i] = -R[i]
            svd_solve(V, e, J, dw)  # on the copy of J; J (spoilt by LU) becomes the SVD's V
            svd_used = True
            cond = np.inf
        step_size = 0.0
        for i in range(nw):
            w[i] += dw[i]
            s = abs(dw[i]) / (1.0 + abs(w[i]))
            if not s <= step_size:  # NaN-safe max
                step_size = s
        it += 1
    if not converged:
        if np.isfinite(best_res):
            copy_into(best, w, nw)
            res = best_res
        else:
            copy_into(w0, w, nw)
            res = np.inf
    # Which guess was closer to this solution decides the next step's: the extrapolation wins on
    # smooth motion, the last solution when the measurement is noisy. Then shift the history.
    d_pred = 0.0
    d_last = 0.0
    for i in range(nw):
        d_pred += abs(pred[i] - w[i])
        d_last += abs(w0[i] - w[i])
        w_prev[nw + i] = w_prev[i]
        w_prev[i] = w0[i]
    w_prev[2 * nw] = 1.0 if d_pred < d_last else 0.0
    finish_f(w, level, q_prev, y_prev, g, yc, h, qdes, ydes)
    stats[STAT_ITERATIONS] = it
    stats[STAT_RESIDUAL] = res
    stats[STAT_COND] = cond
    stats[STAT_CONVERGED] = 1.0 if converged else 0.0
    stats[STAT_SVD] = 1.0 if svd_used else 0.0


def compile_solver(form: dict, tag: str) -> object:
    """:func:`step` specialised for one form: ``form`` maps the names of the module docstring's
    table to the form's compiled functions and constants; ``tag`` identifies the form's own
    specialisation (its source tag), so that numba's cache keys each solver apart."""
    import sys

    from . import _linalg
    from ._jit import source_tag, specialize

    module = sys.modules[__name__]
    fns = specialize(module, KERNEL_NAMES, form, source_tag(module, _linalg, tag), inline=INLINED)
    return fns["step"]
