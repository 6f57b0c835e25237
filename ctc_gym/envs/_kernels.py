"""Compiled per-step work of the environments: one call per step, for one or for many envs.

Templates specialised per model by :func:`env_kernels` (see ``ctc_gym._jit``): they call the
plant and controller kernels and never re-type an equation. Every per-environment array has a
leading batch axis B; the single environment is the batch B = 1 run through :func:`step_one`,
the vector environment runs :func:`step_batch` over its envs, so both compute exactly the same
floating-point operations.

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

# Bound per model by env_kernels().
plant_step_f = ctrl_step_f = ctrl_reset_f = residuals_f = derived_f = None

TERM_NONE, TERM_NONFINITE, TERM_CONSTRAINT, TERM_TRACKING, TERM_BOUNDS = 0, 1, 2, 3, 4

#: Bound of the observation entries: an episode whose observation would leave ±OBS_BOUND ends
#: (TERM_BOUNDS), and the entries beyond it are clipped to it, so that every observation lies in
#: the observation space.
OBS_BOUND = 1e6

#: Reward scales: a tracking error of TRACK_SCALE metres, a swing deviation of SWING_SCALE radians
#: and an applied force of ``force_scale`` newtons each cost one unit times their weight.
TRACK_SCALE = 0.01  # [m]
SWING_SCALE = 0.05  # [rad]


class EnvKernels(NamedTuple):
    observe_one: Callable
    step_one: Callable
    step_range: Callable
    step_batch: Callable


_CACHE: dict[tuple, EnvKernels] = {}


def env_kernels(model_kernels, plant_k, ctrl_k, cidx: tuple[int, ...], n: int, d: int) -> EnvKernels:
    """The environment kernels for one model with n coordinates, controlled coordinates ``cidx``
    and d derived quantities (compiled once per model kind; the sizes are compile-time
    constants)."""
    key = (id(model_kernels), id(plant_k), id(ctrl_k), n, d)
    if key not in _CACHE:
        bindings = {
            "plant_step_f": plant_k.step,
            "residuals_f": plant_k.residuals,
            "ctrl_step_f": ctrl_k.step,
            "ctrl_reset_f": ctrl_k.reset,
            "derived_f": model_kernels.derived,
            "CIDX": np.array(cidx, dtype=np.int64),
            "N": n,
            "NL": len(cidx),
            "ND": d,
        }
        module = sys.modules[__name__]
        tag = source_tag(
            module, _linalg, model_kernels.derived, plant_k.step, ctrl_k.step, repr((tuple(cidx), n, d))
        )
        fns = specialize(
            module,
            ("observe_one", "step_one", "step_range", "step_batch"),
            bindings,
            tag,
            parallel=("step_batch",),
        )
        _CACHE[key] = EnvKernels(**fns)
    return _CACHE[key]


CIDX = np.zeros(0, dtype=np.int64)
N = NL = ND = 0  # coordinates, controlled coordinates (= inputs), derived quantities


def observe_one(
    b,
    sc,
    residual,
    q,
    v,
    mq,
    mv_,
    noise,
    use_noise,
    tab,
    pidx,
    kstep,
    nsteps,
    preview,
    w,
    w_prev,
    qu_prev,
    yu_prev,
    qdes,
    ydes,
    stats,
    cws,
    cwm,
    ciws,
    pn,
    minvn,
    kp,
    kd,
    h,
    tol_r,
    tol_s,
    maxit,
    uctc,
    derived_tmp,
    obs,
):
    """Measure env b at its current instant, run the controller there (residual env), write obs.

    ``sc`` selects the scratch slot of the plant/controller workspaces (``pws``, ``cws``, ...):
    pure temporaries, one slot per chunk of envs stepped together rather than one per env, so
    that a batch's working set stays in cache. Returns False (and leaves ``obs[b]`` untouched) if
    the state is not finite.
    """
    n = N
    nl = NL
    k = kstep[b]
    row = tab[pidx[b], k]
    for i in range(n):
        if not (np.isfinite(q[b, i]) and np.isfinite(v[b, i])):
            return False
    for i in range(n):
        mq[b, i] = q[b, i]
        mv_[b, i] = v[b, i]
        if use_noise:
            mq[b, i] += noise[b, k, i]
            mv_[b, i] += noise[b, k, n + i]
    yc = row[: 3 * nl].reshape((3, nl))
    if residual:
        ctrl_step_f(
            w[b],
            w_prev[b],
            qu_prev[b],
            yu_prev[b],
            yc,
            mq[b],
            mv_[b],
            pn,
            minvn,
            kp,
            kd,
            h,
            tol_r,
            tol_s,
            maxit,
            False,
            qdes[b],
            ydes[b],
            stats[b],
            cws[sc],
            cwm[sc],
            ciws[sc],
        )
        for j in range(nl):
            uctc[b, j] = w[b, n - nl + j]
    o = 0
    ob = obs[b]
    for i in range(n):
        ob[o] = mq[b, i]
        o += 1
    for i in range(n):
        ob[o] = mv_[b, i]
        o += 1
    for j in range(3 * nl):
        ob[o] = row[j]
        o += 1
    for j in range(nl):
        ob[o] = mq[b, CIDX[j]] - row[j]
        o += 1
    for j in range(nl):
        ob[o] = mv_[b, CIDX[j]] - row[nl + j]
        o += 1
    derived_f(mq[b], pn, derived_tmp[b])
    for j in range(ND):
        ob[o] = derived_tmp[b, j]
        o += 1
    ob[o] = k / nsteps
    o += 1
    for s in range(preview.shape[0]):
        prow = tab[pidx[b], k + preview[s]]
        for j in range(nl):
            ob[o] = prow[j] - row[j]
            o += 1
    if residual:
        for j in range(nl):
            ob[o] = uctc[b, j]
            o += 1
        for i in range(n):
            ob[o] = qdes[b, i]
            o += 1
        for i in range(n):
            ob[o] = ydes[b, i]
            o += 1
    return True


def step_one(
    b,
    sc,
    act,
    residual,
    rscale,
    fscale,
    umax,
    q,
    v,
    pp,
    minvp,
    alpha,
    beta,
    h,
    nsub,
    pws,
    pwm,
    piws,
    cmdbuf,
    applied,
    sat,
    dbuf,
    dpos,
    mq,
    mv_,
    noise,
    use_noise,
    tab,
    pidx,
    kstep,
    nsteps,
    preview,
    w,
    w_prev,
    qu_prev,
    yu_prev,
    qdes,
    ydes,
    stats,
    cws,
    cwm,
    ciws,
    pn,
    minvn,
    kp,
    kd,
    tol_r,
    tol_s,
    maxit,
    uctc,
    derived_tmp,
    obs,
    weights,
    rew,
    cres,
    term,
    max_err,
    max_res,
    ndelay,
    nref,
):
    """Apply the (validated, clipped) action of env b over [t_k, t_k + h] and observe at t_k+1.

    Writes applied force, saturation flag, reward terms (tracking, swing, effort), constraint
    residual and termination code for env b.
    """
    n = N
    nl = NL
    nd = ND
    cmd = cmdbuf[b]  # commanded force; after the delay line, the one held now
    for j in range(nl):
        if residual:
            cmd[j] = uctc[b, j] + rscale * act[b, j]
        else:
            cmd[j] = fscale * act[b, j]
    nd_b = ndelay[b]
    if nd_b > 0:  # ring buffer of the last ndelay commands; the oldest is applied now
        p0 = dpos[b]
        for j in range(nl):
            tmp = dbuf[b, p0, j]
            dbuf[b, p0, j] = cmd[j]
            cmd[j] = tmp
        dpos[b] = (p0 + 1) % nd_b
    sat[b] = plant_step_f(
        q[b],
        v[b],
        cmd,
        umax[b],
        applied[b],
        pp[b],
        minvp[b],
        alpha,
        beta,
        h,
        nsub,
        pws[sc],
        pwm[sc],
        piws[sc],
    )
    kstep[b] += 1
    pos_res, vel_res = residuals_f(q[b], v[b], pp[b], pws[sc], pwm[sc], piws[sc])
    cres[b] = pos_res
    finite = observe_one(
        b,
        sc,
        residual,
        q,
        v,
        mq,
        mv_,
        noise,
        use_noise,
        tab,
        pidx,
        kstep,
        nsteps,
        preview,
        w,
        w_prev,
        qu_prev,
        yu_prev,
        qdes,
        ydes,
        stats,
        cws,
        cwm,
        ciws,
        pn,
        minvn,
        kp,
        kd,
        h,
        tol_r,
        tol_s,
        maxit,
        uctc,
        derived_tmp,
        obs,
    )
    k = kstep[b]
    row = tab[pidx[b], min(k, nref)]
    track = 0.0
    for j in range(nl):
        e = (q[b, CIDX[j]] - row[j]) / TRACK_SCALE
        track += e * e
    derived_f(q[b], pp[b], derived_tmp[b])
    swing = 0.0
    for j in range(nd):
        e = (derived_tmp[b, j] - row[3 * nl + n + j]) / SWING_SCALE
        swing += e * e
    effort = 0.0
    for j in range(nl):
        e = applied[b, j] / fscale
        effort += e * e
    rew[b, 0] = -weights[0] * track
    rew[b, 1] = -weights[1] * swing
    rew[b, 2] = -weights[2] * effort
    code = TERM_NONE
    worst = 0.0
    for j in range(nl):
        worst = max(worst, abs(q[b, CIDX[j]] - row[j]))
    if not finite or not np.isfinite(pos_res) or not np.isfinite(track + swing):
        code = TERM_NONFINITE
        rew[b, 0] = 0.0
        rew[b, 1] = 0.0
        rew[b, 2] = 0.0
    elif pos_res > max_res:
        code = TERM_CONSTRAINT
    elif worst > max_err:
        code = TERM_TRACKING
    ob = obs[b]
    for i in range(ob.shape[0]):
        if ob[i] > OBS_BOUND:
            ob[i] = OBS_BOUND
            code = TERM_BOUNDS if code == TERM_NONE else code
        elif ob[i] < -OBS_BOUND:
            ob[i] = -OBS_BOUND
            code = TERM_BOUNDS if code == TERM_NONE else code
    term[b] = code


def step_range(
    lo,
    hi,
    sc,
    active,
    act,
    residual,
    rscale,
    fscale,
    umax,
    q,
    v,
    pp,
    minvp,
    alpha,
    beta,
    h,
    nsub,
    pws,
    pwm,
    piws,
    cmdbuf,
    applied,
    sat,
    dbuf,
    dpos,
    mq,
    mv_,
    noise,
    use_noise,
    tab,
    pidx,
    kstep,
    nsteps,
    preview,
    w,
    w_prev,
    qu_prev,
    yu_prev,
    qdes,
    ydes,
    stats,
    cws,
    cwm,
    ciws,
    pn,
    minvn,
    kp,
    kd,
    tol_r,
    tol_s,
    maxit,
    uctc,
    derived_tmp,
    obs,
    weights,
    rew,
    cres,
    term,
    max_err,
    max_res,
    ndelay,
    nref,
):
    """:func:`step_one` for the active envs b in [lo, hi), serially, with scratch slot ``sc``."""
    for b in range(lo, hi):
        if active[b]:
            step_one(
                b,
                sc,
                act,
                residual,
                rscale,
                fscale,
                umax,
                q,
                v,
                pp,
                minvp,
                alpha,
                beta,
                h,
                nsub,
                pws,
                pwm,
                piws,
                cmdbuf,
                applied,
                sat,
                dbuf,
                dpos,
                mq,
                mv_,
                noise,
                use_noise,
                tab,
                pidx,
                kstep,
                nsteps,
                preview,
                w,
                w_prev,
                qu_prev,
                yu_prev,
                qdes,
                ydes,
                stats,
                cws,
                cwm,
                ciws,
                pn,
                minvn,
                kp,
                kd,
                tol_r,
                tol_s,
                maxit,
                uctc,
                derived_tmp,
                obs,
                weights,
                rew,
                cres,
                term,
                max_err,
                max_res,
                ndelay,
                nref,
            )


def step_batch(
    nchunks,
    active,
    act,
    residual,
    rscale,
    fscale,
    umax,
    q,
    v,
    pp,
    minvp,
    alpha,
    beta,
    h,
    nsub,
    pws,
    pwm,
    piws,
    cmdbuf,
    applied,
    sat,
    dbuf,
    dpos,
    mq,
    mv_,
    noise,
    use_noise,
    tab,
    pidx,
    kstep,
    nsteps,
    preview,
    w,
    w_prev,
    qu_prev,
    yu_prev,
    qdes,
    ydes,
    stats,
    cws,
    cwm,
    ciws,
    pn,
    minvn,
    kp,
    kd,
    tol_r,
    tol_s,
    maxit,
    uctc,
    derived_tmp,
    obs,
    weights,
    rew,
    cres,
    term,
    max_err,
    max_res,
    ndelay,
    nref,
):
    """:func:`step_range` over ``nchunks`` contiguous chunks of the batch, in parallel; chunk c
    uses scratch slot c (the workspaces need at least ``nchunks`` slots).

    Chunks rather than single envs: handing the arrays to a callee from this (reference-counted)
    parallel loop costs atomic reference-count updates that the threads contend for, so it is
    done once per chunk, not once per env.
    """
    B = active.shape[0]
    size = (B + nchunks - 1) // nchunks
    for c in prange(nchunks):
        lo = c * size
        hi = min(B, lo + size)
        step_range(
            lo,
            hi,
            c,
            active,
            act,
            residual,
            rscale,
            fscale,
            umax,
            q,
            v,
            pp,
            minvp,
            alpha,
            beta,
            h,
            nsub,
            pws,
            pwm,
            piws,
            cmdbuf,
            applied,
            sat,
            dbuf,
            dpos,
            mq,
            mv_,
            noise,
            use_noise,
            tab,
            pidx,
            kstep,
            nsteps,
            preview,
            w,
            w_prev,
            qu_prev,
            yu_prev,
            qdes,
            ydes,
            stats,
            cws,
            cwm,
            ciws,
            pn,
            minvn,
            kp,
            kd,
            tol_r,
            tol_s,
            maxit,
            uctc,
            derived_tmp,
            obs,
            weights,
            rew,
            cres,
            term,
            max_err,
            max_res,
            ndelay,
            nref,
        )
