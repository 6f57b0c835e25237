"""Compiled per-step work of the environments: one call per step, for one or for many envs.

Templates specialised per model by :func:`env_kernels` (see ``ctc_gym._jit``): they call the
plant and controller kernels and never re-type an equation. Every kernel takes the batch's
*world* — the eight arrays of :mod:`ctc_gym.envs.state` — and carves its named blocks out of it
(:func:`~ctc_gym.envs.state.blocks`); the single environment is the batch B = 1 stepped by
:func:`step_range` over [0, 1), the vector environment by :func:`step_range` or, in parallel
chunks, :func:`step_chunks`, so both compute exactly the same floating-point operations.

Table rows (``tab[pool, k]``, k = 0 .. N + preview) hold, for control instant t_k: desired
positions (l), velocities (l), accelerations (l) of the controlled coordinates, the analytical
reference q (n), its derived quantities (d) and force (l).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import prange

from .. import _linalg
from .._jit import source_tag, specialize
from . import state
from .state import blocks, row

# Bound per model by env_kernels().
plant_step_f = ctrl_step_f = residuals_f = derived_f = None
# The servo outputs in their general form (GENERAL): h(q), its Jacobian, the period of angular
# outputs; LEVEL the general controller's level. Closed form: the outputs are q[CIDX].
out_f = out_jac_f = None
GENERAL = False
LEVEL = 0
PERIOD = np.zeros(0)

TERM_NONE, TERM_NONFINITE, TERM_CONSTRAINT, TERM_TRACKING, TERM_BOUNDS = 0, 1, 2, 3, 4

#: Bound of the observation entries: an episode whose observation would leave ±OBS_BOUND ends
#: (TERM_BOUNDS), and the entries beyond it are clipped to it, so that every observation lies in
#: the observation space.
OBS_BOUND = 1e6

# Reward scales: each output's and each derived quantity's declared ``Quantity.scale`` (the
# system's declaration; ``Settings.weights[3:]``) and ``force_scale`` for the inputs: an error of
# one scale costs one unit times the term's weight.


class EnvKernels(NamedTuple):
    step_range: Callable
    step_chunks: Callable


_CACHE: dict[tuple, EnvKernels] = {}


def env_kernels(model_kernels, plant_k, ctrl, d: int) -> EnvKernels:
    """The environment kernels for one model, its plant kernels ``plant_k``, its controller
    ``ctrl`` (a :class:`ctc_gym.control.ControllerBinding`: the form, the sizes, the solver) and d
    derived quantities (specialised once per model kind; the sizes are compile-time constants).
    Each kernel compiles (or loads from numba's cache) at its first call: a single env never
    compiles the parallel :func:`step_chunks`."""
    n, m, nl = ctrl.n, ctrl.m, ctrl.l
    cidx = tuple(ctrl.model.controlled)
    servo = ctrl.servo
    key = (model_kernels, plant_k, ctrl.kernels, n, m, d, servo, ctrl.level)  # objects, not id()s
    if key not in _CACHE:
        extra = {}
        if ctrl.general:
            period = tuple(float(x) for x in servo.period) if servo.period else (0.0,) * nl
            extra = {
                "HOFF": ctrl.ws_shape[0],
                "out_f": servo.output,
                "out_jac_f": servo.output_jac,
                "GENERAL": True,
                "PERIOD": np.array(period, dtype=np.float64),
            }
        bindings = {
            "plant_step_f": plant_k.step,
            "residuals_f": plant_k.residuals,
            "ctrl_step_f": ctrl.kernels.step,
            "derived_f": model_kernels.derived,
            "CIDX": np.array(cidx, dtype=np.int64),
            "N": n,
            "NL": nl,
            "NW": ctrl.nw,
            "NQP": ctrl.nmem,
            "UOFF": ctrl.u_offset,
            "ND": d,
            "LEVEL": ctrl.level,
            **extra,
        }
        module = sys.modules[__name__]
        fns_out = () if servo is None else (servo.output, servo.output_jac)
        tag = source_tag(
            module,
            state,
            _linalg,
            model_kernels.derived,
            plant_k.step,
            *fns_out,
            ctrl.tag,
            repr((cidx, n, m, d, nl, ctrl.level, ctrl.general)),
        )
        fns = specialize(
            module,
            ("_wrap", "observe_one", "step_one", "step_range", "step_chunks"),
            bindings,
            tag,
            parallel=("step_chunks",),
        )
        _CACHE[key] = EnvKernels(**{f: fns[f] for f in EnvKernels._fields})
    return _CACHE[key]


CIDX = np.zeros(0, dtype=np.int64)
N = NL = NW = ND = 0  # coordinates, controlled coordinates (= inputs), controller unknowns, derived
NQP = UOFF = 0  # width of the controller's q/y memory; where u sits in its unknowns w
HOFF = 0  # general servo: where h(q) and ∂h/∂q sit in a controller scratch slot (after its own)


def _wrap(x, j):
    """Output j's error x, wrapped into [−P/2, P/2) for an angular output of period P."""
    if GENERAL:
        per = PERIOD[j]
        if per > 0.0:
            return x - per * np.floor(x / per + 0.5)
    return x


def observe_one(b, sc, st, pl, ct, tk, ou, sw):
    """Measure env b at its current instant, run the controller there (residual env), write obs.

    ``sc`` selects the scratch slot: pure temporaries, one slot per chunk of envs stepped together
    rather than one per env, so that a batch's working set stays in cache. Returns False (and
    leaves env b's observation untouched) if the state is not finite.
    """
    n = N
    nl = NL
    k = tk.kstep[b]
    tab_b = tk.tab[tk.pidx[b]]
    rw = tab_b[k]
    q = row(pl.q, b, n)
    v = row(pl.v, b, n)
    for i in range(n):
        if not (np.isfinite(q[i]) and np.isfinite(v[i])):
            return False
    mq = row(tk.mq, b, n)
    mv_ = row(tk.mv, b, n)
    for i in range(n):
        mq[i] = q[i]
        mv_[i] = v[i]
        if st.use_noise:
            mq[i] += tk.noise[b, k, i]
            mv_[i] += tk.noise[b, k, n + i]
    yc = rw[: 3 * nl].reshape((3, nl))
    uctc = row(ct.uctc, b, nl)
    qdes = row(ct.qdes, b, n)
    ydes = row(ct.ydes, b, n)
    if st.residual:
        w = row(ct.w, b, NW)
        ctrl_step_f(  # the one solver (ctc_gym.newton); LEVEL is 0 in the closed form
            w,
            row(ct.hist, b, 2 * NW + 1),
            row(ct.qu_prev, b, NQP),
            row(ct.yu_prev, b, NQP),
            LEVEL,
            yc,
            mq,
            mv_,
            st.pn,
            st.minvn,
            st.kp,
            st.kd,
            st.h,
            st.tol_r,
            st.tol_s,
            st.maxit,
            False,
            qdes,
            ydes,
            row(ct.stats, b, 5),
            row(sw.cws, sc, sw.kc),
            sw.wm[sc, 1],
            row(sw.ciws, sc, sw.kci),
        )
        for j in range(nl):
            uctc[j] = w[UOFF + j]
    o = 0
    ob = row(ou.obs, b, ou.no)
    for i in range(n):
        ob[o] = mq[i]
        o += 1
    for i in range(n):
        ob[o] = mv_[i]
        o += 1
    for j in range(3 * nl):
        ob[o] = rw[j]
        o += 1
    if GENERAL:
        cws = row(sw.cws, sc, sw.kc)
        hq = cws[HOFF : HOFF + nl]
        hj = cws[HOFF + nl : HOFF + nl + nl * n].reshape((nl, n))
        out_f(mq, st.pn, hq)
        out_jac_f(mq, st.pn, hj)
        for j in range(nl):
            ob[o] = _wrap(hq[j] - rw[j], j)
            o += 1
        for j in range(nl):
            rate = 0.0
            for i in range(n):
                rate += hj[j, i] * mv_[i]
            ob[o] = rate - rw[nl + j]
            o += 1
    else:
        for j in range(nl):
            ob[o] = mq[CIDX[j]] - rw[j]
            o += 1
        for j in range(nl):
            ob[o] = mv_[CIDX[j]] - rw[nl + j]
            o += 1
    der = row(ou.derived, b, ND)
    derived_f(mq, st.pn, der)
    for j in range(ND):
        ob[o] = der[j]
        o += 1
    ob[o] = k / st.nsteps
    o += 1
    for s in range(st.preview.shape[0]):
        prow = tab_b[k + st.preview[s]]
        for j in range(nl):
            ob[o] = prow[j] - rw[j]
            o += 1
    if st.residual:
        for j in range(nl):
            ob[o] = uctc[j]
            o += 1
        for i in range(n):
            ob[o] = qdes[i]
            o += 1
        for i in range(n):
            ob[o] = ydes[i]
            o += 1
    return True


def step_one(b, sc, st, pl, ct, ac, tk, ou, sw):
    """Apply the (validated, clipped) action of env b over [t_k, t_k + h] and observe at t_k+1.

    Writes applied force, saturation flag, reward terms (tracking, swing, effort), constraint
    residual and termination code for env b. The force is clipped to env b's bounds
    [ulo_b, uhi_b].
    """
    n = N
    nl = NL
    nd = ND
    cmd = row(ac.cmd, b, nl)  # commanded force; after the delay line, the one held now
    act = row(ac.act, b, nl)
    uctc = row(ct.uctc, b, nl)
    for j in range(nl):
        if st.residual:
            cmd[j] = uctc[j] + st.rscale * act[j]
        else:
            cmd[j] = st.fscale * act[j]
    nd_b = ac.ndelay[b]
    if nd_b > 0:  # ring buffer of the last ndelay commands; the oldest is applied now
        p0 = ac.dpos[b]
        dbuf = row(ac.dbuf, b, ac.dmax)
        for j in range(nl):
            tmp = dbuf[p0 * nl + j]
            dbuf[p0 * nl + j] = cmd[j]
            cmd[j] = tmp
        ac.dpos[b] = (p0 + 1) % nd_b
    q = row(pl.q, b, n)
    v = row(pl.v, b, n)
    p = row(pl.p, b, pl.np_)
    applied = row(ac.applied, b, nl)
    pws = row(sw.pws, sc, sw.kp)
    pwm = sw.wm[sc, 0]
    piws = row(sw.piws, sc, sw.kpi)
    ac.sat[b] = plant_step_f(
        q,
        v,
        cmd,
        row(ac.ulo, b, nl),
        row(ac.uhi, b, nl),
        applied,
        p,
        pl.minv[b],
        st.alpha,
        st.beta,
        st.h,
        st.nsub,
        pws,
        pwm,
        piws,
    )
    tk.kstep[b] += 1
    pos_res, vel_res = residuals_f(q, v, p, pws, pwm, piws)
    ou.cres[b] = pos_res
    finite = observe_one(b, sc, st, pl, ct, tk, ou, sw)
    k = tk.kstep[b]
    rw = tk.tab[tk.pidx[b], min(k, st.nref)]
    track = 0.0
    worst = 0.0
    if GENERAL:
        hq = row(sw.cws, sc, sw.kc)[HOFF : HOFF + nl]
        out_f(q, st.pn, hq)
        for j in range(nl):
            err = _wrap(hq[j] - rw[j], j)
            e = err / st.weights[3 + j]
            track += e * e
            worst = max(worst, abs(err))
    else:
        for j in range(nl):
            e = (q[CIDX[j]] - rw[j]) / st.weights[3 + j]
            track += e * e
        for j in range(nl):
            worst = max(worst, abs(q[CIDX[j]] - rw[j]))
    der = row(ou.derived, b, nd)
    derived_f(q, p, der)
    swing = 0.0
    for j in range(nd):
        e = (der[j] - rw[3 * nl + n + j]) / st.weights[3 + nl + j]
        swing += e * e
    effort = 0.0
    for j in range(nl):
        e = applied[j] / st.fscale
        effort += e * e
    rew = row(ou.rew, b, 3)
    rew[0] = -st.weights[0] * track
    rew[1] = -st.weights[1] * swing
    rew[2] = -st.weights[2] * effort
    code = TERM_NONE
    if not finite or not np.isfinite(pos_res) or not np.isfinite(track + swing):
        code = TERM_NONFINITE
        rew[0] = 0.0
        rew[1] = 0.0
        rew[2] = 0.0
    elif pos_res > st.max_res:
        code = TERM_CONSTRAINT
    elif worst > st.max_err:
        code = TERM_TRACKING
    ob = row(ou.obs, b, ou.no)
    for i in range(ob.shape[0]):
        if ob[i] > OBS_BOUND:
            ob[i] = OBS_BOUND
            code = TERM_BOUNDS if code == TERM_NONE else code
        elif ob[i] < -OBS_BOUND:
            ob[i] = -OBS_BOUND
            code = TERM_BOUNDS if code == TERM_NONE else code
    ou.term[b] = code


def step_range(lo, hi, sc, active, F, I, sat, mats, wm, tab, noise):  # noqa: E741
    """:func:`step_one` for the active envs b in [lo, hi), serially, with scratch slot ``sc``;
    returns True. With ``sc`` < 0 it only observes env ``lo`` (:func:`observe_one` with scratch
    slot 0, at reset) and returns False if that state is not finite. The world arrays as in
    :mod:`ctc_gym.envs.state`. One kernel does both because carving the world's blocks costs
    seconds of compile time in every kernel that does it."""
    st, pl, ct, ac, tk, ou, sw = blocks(F, I, sat, mats, wm, tab, noise)
    if sc < 0:
        return observe_one(lo, 0, st, pl, ct, tk, ou, sw)
    for b in range(lo, hi):
        if active[b]:
            step_one(b, sc, st, pl, ct, ac, tk, ou, sw)
    return True


def step_chunks(nchunks, active, F, I, sat, mats, wm, tab, noise):  # noqa: E741
    """:func:`step_range` over ``nchunks`` contiguous chunks of the batch, in parallel; chunk c
    uses scratch slot c (the world needs at least ``nchunks`` slots).

    Chunks rather than single envs: handing arrays to a callee from this (reference-counted)
    parallel loop costs atomic reference-count updates that the threads contend for, so it is
    done once per chunk, not once per env — and with the world's eight arrays, not sixty.
    """
    B = active.shape[0]
    size = (B + nchunks - 1) // nchunks
    for c in prange(nchunks):
        # prange's index is unsigned, and numba promotes unsigned-with-signed integer arithmetic
        # to float64: as the scratch slot it made every index computation of the step a float
        # conversion (twice the per-env cost). Signed from here on.
        sc = np.int64(c)
        lo = sc * size
        hi = min(B, lo + size)
        step_range(lo, hi, sc, active, F, I, sat, mats, wm, tab, noise)
