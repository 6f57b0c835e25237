"""The state of a batch of B simulations as a few arrays, and the named blocks the kernels see.

Why a few arrays: a call from Python into a compiled kernel unboxes every array argument (a
type fingerprint and a struct per array), which at ~60 arguments cost more than the step itself;
a NamedTuple argument costs more still (measured: one NamedTuple of 6 arrays unboxes slower than
6 positional arrays). So Python hands the kernels eight arrays — the *world*:

    F     (KF,) float64   every float field, one contiguous span each (below)
    I     (KI,) int64     the header (offsets of the fields), then every int field
    sat   (B,)  bool      saturation flag of the last step
    mats  (3 + B, n, n)   K_P, K_D, the nominal M⁻¹, then each env's plant M⁻¹
    wm    (S, 2, 12, d, d) matrix scratch of the plant (index 1 = 0) and controller (1) per slot
    tab   (pool, rows, W) episode tables (grows; passed as it is at each call)
    noise (B, R, 2n)      pre-drawn sensor noise (R = 1 when noise is impossible)
    active (B,) bool      which envs to step (the vector env's autoreset mask)

and the kernels carve the named blocks (:class:`Plant`, :class:`Controller`, :class:`Actuation`,
:class:`Task`, :class:`Output`, :class:`Scratch`, :class:`Settings`) out of them with
:func:`blocks` — slices only, no copy and no reshape (a reshape costs a helper call in numba).
Every per-env field is stored env-major and C-contiguous, ``(B, k)`` flattened, so the NumPy views
``SimBatch`` exposes (``sim.q``: ``(B, n)``) are C-contiguous arrays like before, and env b's part
of a field is ``field[b * k:(b + 1) * k]``.

The float settings occupy the field ``settings`` (indices ``S_*``), the int settings the field
``isettings`` (indices ``SI_*``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

#: Float fields of F, in order, with their width per env ("shared" fields are stored once).
FLOAT_FIELDS = (
    "settings",  # shared: the S_* scalars
    "weights",  # shared (3 + l + d,): reward weights, then the outputs' and derived scales
    "pn",  # shared (P,): nominal model parameters
    "q",  # (B, n) [m]
    "v",  # (B, n) [m/s]
    "pp",  # (B, P): simulated plant parameters
    "w",  # (B, n + m): controller unknowns [y_u, u, λ]
    "hist",  # (B, 2(n + m) + 1): the two solutions before w and the guess flag
    "qu_prev",  # (B, n - l)
    "yu_prev",  # (B, n - l)
    "qdes",  # (B, n)
    "ydes",  # (B, n)
    "stats",  # (B, 5): Newton statistics (controller.STAT_*)
    "uctc",  # (B, l) [N]: reference controller force
    "act",  # (B, l): normalised action
    "cmd",  # (B, l) [N]: commanded force
    "applied",  # (B, l) [N]: applied force
    "ulo",  # (B, l) [N]: lower force bound (−inf: unbounded)
    "uhi",  # (B, l) [N]: upper force bound (+inf: unbounded)
    "dbuf",  # (B, D, l) [N]: delay line
    "mq",  # (B, n): measured q
    "mv",  # (B, n): measured q̇
    "obs",  # (B, O)
    "rew",  # (B, 3): reward terms
    "cres",  # (B,) [m]: position constraint residual
    "derived",  # (B, d): derived quantities scratch
    "pws",  # (S, ·): plant float scratch per slot
    "cws",  # (S, ·): controller float scratch per slot
)
#: Int fields of I after the header, in order.
INT_FIELDS = (
    "isettings",  # shared: the SI_* scalars
    "preview",  # shared (npreview,): preview offsets [steps]
    "pidx",  # (B,): table slot
    "kstep",  # (B,): step counter
    "dpos",  # (B,): delay line position
    "ndelay",  # (B,): delay [steps]
    "term",  # (B,): termination code
    "piws",  # (S, ·): plant int scratch per slot
    "ciws",  # (S, ·): controller int scratch per slot
)
(
    F_SETTINGS,
    F_WEIGHTS,
    F_PN,
    F_Q,
    F_V,
    F_PP,
    F_W,
    F_HIST,
    F_QU_PREV,
    F_YU_PREV,
    F_QDES,
    F_YDES,
    F_STATS,
    F_UCTC,
    F_ACT,
    F_CMD,
    F_APPLIED,
    F_ULO,
    F_UHI,
    F_DBUF,
    F_MQ,
    F_MV,
    F_OBS,
    F_REW,
    F_CRES,
    F_DERIVED,
    F_PWS,
    F_CWS,
) = range(len(FLOAT_FIELDS))
(I_ISETTINGS, I_PREVIEW, I_PIDX, I_KSTEP, I_DPOS, I_NDELAY, I_TERM, I_PIWS, I_CIWS) = range(len(INT_FIELDS))

#: Float settings (field ``settings``).
S_H, S_ALPHA, S_BETA, S_RSCALE, S_FSCALE, S_TOL_R, S_TOL_S, S_MAX_ERR, S_MAX_RES = range(9)
NUM_S = 9
#: Int settings (field ``isettings``).
SI_NSUB, SI_MAXIT, SI_NSTEPS, SI_NREF, SI_RESIDUAL, SI_NOISE = range(6)
NUM_SI = 6

#: Header of I: B, S, then (offset, width) of every float field, then of every int field.
H_B, H_S = 0, 1
H_FIELDS = 2
HEADER = H_FIELDS + 2 * (len(FLOAT_FIELDS) + len(INT_FIELDS))
H_INT = H_FIELDS + 2 * len(FLOAT_FIELDS)

#: Scratch slots are padded by this many entries, so that threads stepping different chunks
#: never write to one cache line.
PAD = 16


class Settings(NamedTuple):
    """Scalars and shared arrays of a batch (the same for every env)."""

    h: float  # control period [s]
    alpha: float  # Baumgarte α [1/s]
    beta: float  # Baumgarte β [1/s]
    rscale: float  # residual action scale [N]
    fscale: float  # force scale [N]
    tol_r: float  # Newton residual tolerance
    tol_s: float  # Newton relative step tolerance
    max_err: float  # tracking error ending an episode [m]
    max_res: float  # constraint residual ending an episode [m]
    weights: np.ndarray  # (3 + l + d,) reward weights, the outputs' scales, the derived scales
    kp: np.ndarray  # (n, n) [N/m]
    kd: np.ndarray  # (n, n) [N s/m]
    pn: np.ndarray  # (P,) nominal parameters
    minvn: np.ndarray  # (n, n) nominal M⁻¹
    nsub: int  # RK4 steps per period
    maxit: int  # Newton iterations per step
    nsteps: int  # steps per episode
    nref: int  # last table row
    residual: bool  # residual env: the controller runs at every observation
    use_noise: bool  # sensor noise table in use
    preview: np.ndarray  # (npreview,) int preview offsets [steps]


class Plant(NamedTuple):
    """The simulated plants: q, v (B·n,) flat, parameters (B·P,) flat, M⁻¹ (B, n, n)."""

    q: np.ndarray
    v: np.ndarray
    p: np.ndarray
    np_: int  # P
    minv: np.ndarray


class Controller(NamedTuple):
    """The reference controllers' memory, each (B·k,) flat."""

    w: np.ndarray  # k = n + m
    hist: np.ndarray  # k = 2(n + m) + 1
    qu_prev: np.ndarray  # k = n − l
    yu_prev: np.ndarray  # k = n − l
    qdes: np.ndarray  # k = n
    ydes: np.ndarray  # k = n
    stats: np.ndarray  # k = 5
    uctc: np.ndarray  # k = l [N]


class Actuation(NamedTuple):
    """Actions, forces and the delay line; forces (B·l,) flat [N]."""

    act: np.ndarray
    cmd: np.ndarray
    applied: np.ndarray
    sat: np.ndarray  # (B,) bool
    ulo: np.ndarray
    uhi: np.ndarray
    dbuf: np.ndarray  # (B·D·l,)
    dmax: int  # D
    dpos: np.ndarray  # (B,) int
    ndelay: np.ndarray  # (B,) int


class Task(NamedTuple):
    """Where each env is in its episode, and what it measures."""

    tab: np.ndarray  # (pool, rows, W)
    pidx: np.ndarray  # (B,) int
    kstep: np.ndarray  # (B,) int
    noise: np.ndarray  # (B, R, 2n)
    mq: np.ndarray  # (B·n,)
    mv: np.ndarray  # (B·n,)


class Output(NamedTuple):
    """What a step reports."""

    obs: np.ndarray  # (B·O,)
    no: int  # O
    rew: np.ndarray  # (B·3,)
    cres: np.ndarray  # (B,)
    term: np.ndarray  # (B,) int
    derived: np.ndarray  # (B·d,)


class Scratch(NamedTuple):
    """Pure temporaries, one slot per chunk of envs stepped together (not per env)."""

    pws: np.ndarray  # (S·kp,)
    kp: int
    piws: np.ndarray  # (S·kpi,) int
    kpi: int
    cws: np.ndarray  # (S·kc,)
    kc: int
    ciws: np.ndarray  # (S·kci,) int
    kci: int
    wm: np.ndarray  # (S, 2, 12, d, d)


@njit(cache=True, inline="always")
def _f(F, I, k):  # noqa: E741 - I: the int arena
    o = I[H_FIELDS + 2 * k]
    return F[o : o + I[H_FIELDS + 2 * k + 1] * _rows(I, k, True)]


@njit(cache=True, inline="always")
def _i(I, k):  # noqa: E741
    o = I[H_INT + 2 * k]
    return I[o : o + I[H_INT + 2 * k + 1] * _rows(I, k, False)]


@njit(cache=True, inline="always")
def _rows(I, k, flt):  # noqa: E741
    """Rows of a field: 1 if shared, S for scratch, else B."""
    if flt:
        if k <= F_PN:
            return 1
        if k >= F_PWS:
            return I[H_S]
        return I[H_B]
    if k <= I_PREVIEW:
        return 1
    if k >= I_PIWS:
        return I[H_S]
    return I[H_B]


@njit(cache=True, inline="always")
def width(I, k, flt):  # noqa: E741
    """Per-row width of float field k (``flt``) or int field k."""
    return I[(H_FIELDS if flt else H_INT) + 2 * k + 1]


@njit(cache=True, inline="always")
def blocks(F, I, sat, mats, wm, tab, noise):  # noqa: E741
    """The named blocks over the world arrays (views, no copies):
    (Settings, Plant, Controller, Actuation, Task, Output, Scratch)."""
    s = _f(F, I, F_SETTINGS)
    si = _i(I, I_ISETTINGS)
    st = Settings(
        s[S_H],
        s[S_ALPHA],
        s[S_BETA],
        s[S_RSCALE],
        s[S_FSCALE],
        s[S_TOL_R],
        s[S_TOL_S],
        s[S_MAX_ERR],
        s[S_MAX_RES],
        _f(F, I, F_WEIGHTS),
        mats[0],
        mats[1],
        _f(F, I, F_PN),
        mats[2],
        si[SI_NSUB],
        si[SI_MAXIT],
        si[SI_NSTEPS],
        si[SI_NREF],
        si[SI_RESIDUAL] != 0,
        si[SI_NOISE] != 0,
        _i(I, I_PREVIEW),
    )
    pl = Plant(_f(F, I, F_Q), _f(F, I, F_V), _f(F, I, F_PP), width(I, F_PP, True), mats[3:])
    ct = Controller(
        _f(F, I, F_W),
        _f(F, I, F_HIST),
        _f(F, I, F_QU_PREV),
        _f(F, I, F_YU_PREV),
        _f(F, I, F_QDES),
        _f(F, I, F_YDES),
        _f(F, I, F_STATS),
        _f(F, I, F_UCTC),
    )
    ac = Actuation(
        _f(F, I, F_ACT),
        _f(F, I, F_CMD),
        _f(F, I, F_APPLIED),
        sat,
        _f(F, I, F_ULO),
        _f(F, I, F_UHI),
        _f(F, I, F_DBUF),
        width(I, F_DBUF, True),
        _i(I, I_DPOS),
        _i(I, I_NDELAY),
    )
    tk = Task(tab, _i(I, I_PIDX), _i(I, I_KSTEP), noise, _f(F, I, F_MQ), _f(F, I, F_MV))
    ou = Output(
        _f(F, I, F_OBS),
        width(I, F_OBS, True),
        _f(F, I, F_REW),
        _f(F, I, F_CRES),
        _i(I, I_TERM),
        _f(F, I, F_DERIVED),
    )
    sw = Scratch(
        _f(F, I, F_PWS),
        width(I, F_PWS, True),
        _i(I, I_PIWS),
        width(I, I_PIWS, False),
        _f(F, I, F_CWS),
        width(I, F_CWS, True),
        _i(I, I_CIWS),
        width(I, I_CIWS, False),
        wm,
    )
    return st, pl, ct, ac, tk, ou, sw


@njit(cache=True, inline="always")
def row(a, b, k):
    """Env (or slot) b's (k,) part of a flat field."""
    return a[b * k : b * k + k]


# ---------------------------------------------------------------------------- Python side
class Layout(NamedTuple):
    """Where each field lives: {name: (offset, width, rows)} for F and I, and their sizes."""

    floats: dict[str, tuple[int, int, int]]
    ints: dict[str, tuple[int, int, int]]
    nf: int
    ni: int


def make_layout(B: int, S: int, float_widths: dict[str, int], int_widths: dict[str, int]) -> Layout:
    """Offsets of the fields given their per-row widths; the scratch fields' widths include
    :data:`PAD`. Shared fields have one row, scratch fields S, the others B."""

    def rows(name: str, shared: tuple[str, ...], scratch: tuple[str, ...]) -> int:
        return 1 if name in shared else S if name in scratch else B

    floats, o = {}, 0
    for name in FLOAT_FIELDS:
        wdt = float_widths[name]
        r = rows(name, ("settings", "weights", "pn"), ("pws", "cws"))
        floats[name] = (o, wdt, r)
        o += wdt * r
    ints, oi = {}, HEADER
    for name in INT_FIELDS:
        wdt = int_widths[name]
        r = rows(name, ("isettings", "preview"), ("piws", "ciws"))
        ints[name] = (oi, wdt, r)
        oi += wdt * r
    return Layout(floats, ints, o, oi)


def header(layout: Layout, B: int, S: int) -> np.ndarray:
    """The header of I for ``layout`` (HEADER,) int64."""
    h = np.zeros(HEADER, dtype=np.int64)
    h[H_B], h[H_S] = B, S
    for k, name in enumerate(FLOAT_FIELDS):
        h[H_FIELDS + 2 * k], h[H_FIELDS + 2 * k + 1] = layout.floats[name][:2]
    for k, name in enumerate(INT_FIELDS):
        h[H_INT + 2 * k], h[H_INT + 2 * k + 1] = layout.ints[name][:2]
    return h


def view(arena: np.ndarray, spec: tuple[int, int, int], shape: tuple[int, ...]) -> np.ndarray:
    """The C-contiguous NumPy view of one field ``spec`` = (offset, width, rows) as ``shape``."""
    o, wdt, r = spec
    return arena[o : o + wdt * r].reshape(shape)
