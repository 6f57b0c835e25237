"""Servo constraints in their general form, φ_s(q, p(t)) = h(q) − p(t) (paper eqs. (7)-(8)).

The closed-form controller (:mod:`ctc_gym.controller`) assumes the servo constraints can be solved
for controlled coordinates, q_c = S_cᵀq = p(t). This module drops that assumption: the system
output ``h`` is any smooth function of the descriptor coordinates (a rotor angle described by the
rim points of an elastic shaft, the orientation of a swinging body), and the backward-Euler step
is solved for *all* coordinates at once, at a larger size (the remark after eq. (8)).

Servo output (:class:`ServoKernels`)
------------------------------------
A servo output is a bundle of numba kernels of one configuration, with the conventions of
:class:`~ctc_gym.models.base.ModelKernels` (``p`` is the model's parameter vector; each kernel
writes every entry of its outputs and allocates nothing):

==========================================  ============  =======================================
kernel                                      output shape  meaning
==========================================  ============  =======================================
``output(q, p, out)``                       (l,)          h(q)
``output_jac(q, p, out)``                   (l, n)        H_q = ∂h/∂q
``output_gamma(q, v, p, out)``              (l,)          γ_s = (d/dt H_q) q̇, so ḧ = H_q q̈ + γ_s
``output_gamma_jac(q, v, p, dq, dv)``       (l, n) x 2    ∂γ_s/∂q and ∂γ_s/∂q̇
==========================================  ============  =======================================

``period`` (l,) [unit of h]: a positive entry makes that output an angle modulo the period (the
residual h_i(q) − p_i is wrapped into [−period/2, period/2)), so that a rotor turning many times
can follow an unwrapped p(t) with an ``atan2`` output; 0 (or an empty tuple) means no wrapping.
``output_gamma`` and ``output_gamma_jac`` (second and third derivatives of h) are called only by
the velocity+acceleration variant. γ_s is the quadratic form
Σ_jk ∂²h/∂q_j∂q_k q̇_j q̇_k, so ∂(H_q(q) w)/∂q = ½ ∂γ_s/∂q̇ evaluated at q̇ = w; the Jacobians
below use that identity instead of a Hessian kernel.

Factories: :func:`coordinate_servo` gives h(q) = S_cᵀq for a tuple of coordinate indices (the
cart-pole's x2, the crane's x2, z2); :func:`angle_servo` gives the angle of a difference vector,
h(q) = atan2(q_by − q_ay, q_bx − q_ax) (an index −1 stands for 0), with period 2π — e.g. a
rotor angle atan2(y2, x2) from a rim point, the servo constraint −x2 sin p + y2 cos p = 0 divided
by the radius, or the cart-pole's rope angle atan2(x2 − x1, −z2).

The backward-Euler step (``servo_level="position"``)
----------------------------------------------------
The desired motion obeys the model with the PD terms inside it (eq. (9)):

    a(q, y, u, λ) = M⁻¹(−Φ_qᵀ(q)λ + Q(q, y) + H(q)u − K_P(q − q_m) − K_D(y − q̇_m)),

with q_m, q̇_m the measurement at t_k (the closed form's causal timing: the step at t_k is
solved with the measurement at t_k and its u is held over [t_k, t_k + h]). One control step solves
eqs. (16)-(19) written for the whole of q, with the servo constraint itself instead of q_c = p:

    q − q_prev − h y = 0                 (n)   kinematic rows, eq. (16) for all of q
    y − y_prev − h a(q, y, u, λ) = 0     (n)   dynamics, eqs. (17)-(18) for all of q
    φ(q) = 0                             (m)   eq. (19)
    h(q) − p(t_k) = 0                    (l)   servo constraint, eq. (8)

for z = [q, y, u, λ] (2n + l + m unknowns): q, y the desired state at t_k [m, m/s], u the
inputs [N], λ the multipliers; q_prev, y_prev are the desired state of the previous step.

This system is a higher-index DAE (the cart-pole's x2 has relative degree 4 near the vertical),
and the memory a reset can build from q, q̇, p, ṗ is consistent only at position and velocity
level: the first ~5 steps after :meth:`GeneralServoController.reset` carry a force transient
that grows like h⁻² (1.1, 3.6, 13 N at h = 20, 10, 5 ms on the paper's task), after which the
force is within O(h) of the closed form's. Its input is also sensitive to round-off in the
residual (at h = 5 ms on the cart-pole a residual of 7e-18 moves u by 1e-9 N), so a few steps in
a thousand end with the residual at round-off but the relative step just above ``tol_step`` =
1e-9: flagged not converged, with the best iterate returned; ``tol_step`` = 1e-8 cleared them on
both models' tasks.

Velocity and acceleration level (``servo_level="velocity+acceleration"``)
-------------------------------------------------------------------------
The closed form takes the controlled coordinates' velocity and acceleration from the
trajectory's exact derivatives, y_c = ṗ and ẏ_c = p̈ (eq. (18)); the position-level mode above
gets them from backward-Euler differences of h(q) = p, i.e. y_c ≈ (p_k − p_{k−1})/h =
ṗ − h p̈/2 + O(h²), and the same for ẏ_c. That changes the desired model's input by O(h), so the
two controllers differ at O(h) (both are first-order accurate). The variant imposes the servo
constraint at all three levels, as the closed form does, and relaxes the backward-Euler rows
along the output directions G = H_q(q_prev)ᵀ (n, l) with 2l extra unknowns μ1, μ2 (the
stabilisation of Gear, Gupta and Leimkuhler, applied to the servo constraints):

    q − q_prev − h y − G μ1 = 0          (n)
    y − y_prev − h a − G μ2 = 0          (n)
    φ(q) = 0                             (m)
    h(q) − p = 0                         (l)
    H_q(q) y − ṗ = 0                     (l)
    H_q(q) a + γ_s(q, y) − p̈ = 0         (l)

for z = [q, y, u, λ, μ1, μ2] (2n + 3l + m unknowns; for coordinate outputs μ1 [m] and μ2 [m/s]
are O(h²) on smooth motion). For h(q) = S_cᵀq, G = S_c: the S_uᵀ rows are eqs. (16)-(17), the
S_cᵀ rows only define μ, and the servo rows are q_c = p, y_c = ṗ and eq. (18) — the closed-form
system exactly, so the two controllers agree to Newton tolerance. There is no start-up transient.

Implementation
--------------
* The kinematic rows are linear and eliminated, q = q_prev + h y (+ G μ1): Newton runs on
  w = [y, u, λ] (n + l + m) or w = [y, u, λ, μ1, μ2] (n + 3l + m) with the analytic Jacobian;
  :meth:`GeneralServoController.full_residual` / ``full_jacobian`` give the system as printed.
  The reduced residual rows are ordered [dynamics (n), φ (m), servo (l), velocity (l),
  acceleration (l)].
* Newton is the one solver of :mod:`ctc_gym.newton`, with this module's rows: warm start from
  the quadratic extrapolation of the last three solutions or from the last one (whichever was
  the better guess at the last step); stop when max|F| <= ``tol_residual`` and
  max|Δw_i|/(1 + |w_i|) <= ``tol_step``; LU with partial pivoting of the row- and
  column-equilibrated Jacobian (``ctc_gym.newton._equilibrate``), SVD least
  squares only if LU fails (flagged; ``condition`` is that of the unscaled Jacobian); if not
  converged, the iterate with the smallest residual is kept and ``converged`` is False — the
  output is never NaN. The statistics vector has the layout of :mod:`ctc_gym.controller`
  (``STAT_*``).
* Reset: the measured state is made consistent with φ(q) = 0 and h(q) = p(t_0) by Gauss–Newton
  in the mass-weighted metric M⁻¹ (least change of kinetic-energy norm), and q̇ with
  Φ_q q̇ = 0, H_q q̇ = ṗ(t_0); a state that meets them to ``tol_residual`` is taken as it is.
  For h = S_cᵀq and a mass matrix without coupling between q_c and q_u this is the closed
  form's projection (the velocity part always; the position part whenever the measured q_c is
  already p(t_0) or φ is already met).

Integration: :func:`servo_controller_kernels` (``ModelKernels``, ``ServoKernels``, n, m, l)
returns the compiled kernels (``step``, ``reset``, residuals and Jacobians) for
a vector environment; :class:`GeneralServoController` has the public API of
:class:`~ctc_gym.controller.ComputedTorqueController`.
"""

from __future__ import annotations

import math
import sys
import types
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
from numba import njit

from . import _linalg, newton
from ._abi import as_array
from ._jit import source_tag, specialize
from ._linalg import copy_into, lu_factor, lu_solve, take
from .controller import (
    NUM_STATS,
    STAT_COND,
    STAT_CONVERGED,
    STAT_ITERATIONS,
    STAT_RESIDUAL,
    STAT_SVD,
    ComputedTorqueController,
)
from .models.base import ModelKernels, NatCoordModel

__all__ = [
    "LEVELS",
    "NUM_STATS",
    "STAT_COND",
    "STAT_CONVERGED",
    "STAT_ITERATIONS",
    "STAT_RESIDUAL",
    "STAT_SVD",
    "GeneralServoController",
    "ServoControllerKernels",
    "ServoKernels",
    "angle_servo",
    "coordinate_servo",
    "history_size",
    "num_unknowns",
    "servo_controller_kernels",
    "workspace_shapes",
]

#: ``servo_level`` names and the integer the kernels take.
LEVELS = {"position": 0, "velocity+acceleration": 1}


class ServoKernels(NamedTuple):
    """The compiled functions of a servo output h(q) (see the module docstring)."""

    output: Callable
    output_jac: Callable
    output_gamma: Callable
    output_gamma_jac: Callable
    #: Per output: the period of an angular output (residual wrapped), 0 for none; () = all 0.
    period: tuple[float, ...] = ()


# ---------------------------------------------------------------------------- servo factories
# Templates compiled per index set by the factories: the indices are module-level names bound in
# a private globals dict, so each compiled copy has its own qualified name and numba's on-disk
# cache stays valid across processes (as in ctc_gym._jit).
_SIDX = np.zeros(0, dtype=np.int64)
_AX = _AY = _BX = _BY = -1


def _coord_output(q, p, out):
    for i in range(_SIDX.shape[0]):
        out[i] = q[_SIDX[i]]


def _coord_output_jac(q, p, out):
    for i in range(out.shape[0]):
        for j in range(out.shape[1]):
            out[i, j] = 0.0
        out[i, _SIDX[i]] = 1.0


def _coord_output_gamma(q, v, p, out):
    for i in range(out.shape[0]):
        out[i] = 0.0


def _coord_output_gamma_jac(q, v, p, dq, dv):
    for i in range(dq.shape[0]):
        for j in range(dq.shape[1]):
            dq[i, j] = 0.0
            dv[i, j] = 0.0


def _pick(x, i):
    return x[i] if i >= 0 else 0.0


def _angle_parts(q, v):
    dx = _pick(q, _BX) - _pick(q, _AX)
    dy = _pick(q, _BY) - _pick(q, _AY)
    ex = _pick(v, _BX) - _pick(v, _AX)
    ey = _pick(v, _BY) - _pick(v, _AY)
    return dx, dy, ex, ey


def _scatter(row, a_dx, a_dy):
    """row += a_dx ∂dx/∂q + a_dy ∂dy/∂q (dx = q_bx − q_ax, dy = q_by − q_ay)."""
    if _BX >= 0:
        row[_BX] += a_dx
    if _AX >= 0:
        row[_AX] -= a_dx
    if _BY >= 0:
        row[_BY] += a_dy
    if _AY >= 0:
        row[_AY] -= a_dy


def _angle_output(q, p, out):
    dx, dy, ex, ey = _angle_parts(q, q)
    out[0] = math.atan2(dy, dx)


def _angle_output_jac(q, p, out):
    dx, dy, ex, ey = _angle_parts(q, q)
    r2 = dx * dx + dy * dy
    for j in range(out.shape[1]):
        out[0, j] = 0.0
    _scatter(out[0], -dy / r2, dx / r2)


def _angle_output_gamma(q, v, p, out):
    # θ̇ = c/r², c = dx ėy − dy ėx; θ̈ = H_q q̈ − 2 c s / r⁴ with s = dx ėx + dy ėy.
    dx, dy, ex, ey = _angle_parts(q, v)
    r2 = dx * dx + dy * dy
    c = dx * ey - dy * ex
    s = dx * ex + dy * ey
    out[0] = -2.0 * c * s / (r2 * r2)


def _angle_output_gamma_jac(q, v, p, dq, dv):
    dx, dy, ex, ey = _angle_parts(q, v)
    r2 = dx * dx + dy * dy
    c = dx * ey - dy * ex
    s = dx * ex + dy * ey
    r4 = r2 * r2
    for j in range(dq.shape[1]):
        dq[0, j] = 0.0
        dv[0, j] = 0.0
    k = 8.0 * c * s / (r4 * r2)
    _scatter(dq[0], -2.0 * (ey * s + c * ex) / r4 + k * dx, -2.0 * (c * ey - ex * s) / r4 + k * dy)
    _scatter(dv[0], -2.0 * (c * dx - dy * s) / r4, -2.0 * (dx * s + c * dy) / r4)


_SERVO_CACHE: dict[tuple, ServoKernels] = {}


def _compile_templates(names: tuple[str, ...], helpers: tuple[str, ...], consts: dict, suffix: str):
    module = sys.modules[__name__]
    env = dict(vars(module))
    env.update(consts)
    for name in helpers:  # small helpers, inlined into the kernels
        template = getattr(module, name)
        fn = types.FunctionType(template.__code__, env, name)
        fn.__qualname__ = f"{name}__{suffix}"
        fn.__module__ = __name__
        env[name] = njit(cache=True, inline="always")(fn)
    out = []
    for name in names:
        template = getattr(module, name)
        fn = types.FunctionType(template.__code__, env, name)
        fn.__qualname__ = f"{name}__{suffix}"
        fn.__module__ = __name__
        out.append(njit(cache=True)(fn))
    return out


def coordinate_servo(controlled: tuple[int, ...]) -> ServoKernels:
    """The coordinate output h(q) = S_cᵀq = q[controlled] (l = len(controlled)), H_q = S_cᵀ,
    γ_s = 0. Compiled once per index tuple."""
    idx = tuple(int(i) for i in controlled)
    if not idx or min(idx) < 0 or len(set(idx)) != len(idx):
        raise ValueError(f"controlled must be distinct non-negative coordinate indices; got {controlled}")
    key = ("coord", idx)
    if key not in _SERVO_CACHE:
        fns = _compile_templates(
            ("_coord_output", "_coord_output_jac", "_coord_output_gamma", "_coord_output_gamma_jac"),
            (),
            {"_SIDX": np.array(idx, dtype=np.int64)},
            "c" + "_".join(map(str, idx)),
        )
        _SERVO_CACHE[key] = ServoKernels(*fns, period=(0.0,) * len(idx))
    return _SERVO_CACHE[key]


def angle_servo(ax: int, ay: int, bx: int, by: int) -> ServoKernels:
    """The angle output h(q) = atan2(q[by] − q[ay], q[bx] − q[ax]) [rad] (l = 1, period 2π) of the
    vector from point a to point b; an index −1 stands for the coordinate 0 (the origin).

    E.g. a rotor angle from a rim point (x2, y2) about the origin: ``angle_servo(-1, -1, i_x2,
    i_y2)``; the cart-pole's rope angle ψ = atan2(x2 − x1, −z2): ``angle_servo(2, 0, -1, 1)``.
    """
    idx = tuple(int(i) for i in (ax, ay, bx, by))
    if min(idx) < -1 or idx[0] == idx[2] or idx[1] == idx[3]:
        raise ValueError(f"angle_servo: the two points need distinct indices in each component; got {idx}")
    key = ("angle", idx)
    if key not in _SERVO_CACHE:
        fns = _compile_templates(
            ("_angle_output", "_angle_output_jac", "_angle_output_gamma", "_angle_output_gamma_jac"),
            ("_pick", "_angle_parts", "_scatter"),
            dict(zip(("_AX", "_AY", "_BX", "_BY"), idx)),
            "a" + "_".join(str(i).replace("-", "m") for i in idx),
        )
        _SERVO_CACHE[key] = ServoKernels(*fns, period=(2.0 * math.pi,))
    return _SERVO_CACHE[key]


# ---------------------------------------------------------------------------- controller kernels
class ServoControllerKernels(NamedTuple):
    reduced_residual: Callable
    reduced_jacobian: Callable
    full_residual: Callable
    full_jacobian: Callable
    step: Callable
    reset: Callable


# Model and servo functions and sizes, bound per model by :func:`servo_controller_kernels`.
phi_f = phi_q_f = gamma_f = contraction_f = gen_force_f = gen_force_jac_f = input_matrix_f = None
out_f = out_jac_f = out_gamma_f = out_gamma_jac_f = None
N = M = NL = 0  # coordinates, constraints, inputs (= servo outputs)
PERIOD = np.zeros(0)  # per output: period of an angular output, 0 for none

_KERNEL_NAMES = (
    "_wrap",
    "_views",
    "_accel",
    "_rows",
    "_partials",
    "_output_directions",
    "_reduced_q",
    "_metric_system",
    "reduced_residual",
    "reduced_jacobian",
    "full_residual",
    "full_jacobian",
    "_max_abs",
    "prepare",
    "finish",
    "reset",
)
#: Small helpers inlined into their callers (the large row and partial-derivative kernels are
#: not: their call overhead is small next to their arithmetic, and inlining them several times
#: would multiply the compile time).
_INLINED = ("_wrap", "_views", "_accel", "_output_directions", "_reduced_q", "_max_abs", "prepare", "finish")
_CACHE: dict[tuple, ServoControllerKernels] = {}

# Matrix slots of the workspace ``wm`` (each (d, d), d = n + 3l + m).
(
    _S_JAC,  # Φ_q (m, n)
    _S_HM,  # H (n, l)
    _S_HQ,  # H_q (l, n)
    _S_DQ,  # ∂Q/∂q (n, n)
    _S_DV,  # ∂Q/∂q̇ (n, n)
    _S_A,  # contraction (n, n)
    _S_MA,  # M⁻¹A (n, n)
    _S_MB,  # M⁻¹B (n, n)
    _S_MH,  # M⁻¹H (n, l)
    _S_MJT,  # M⁻¹Φ_qᵀ (n, m)
    _S_GQ,  # ∂γ_s/∂q at (q, y) (l, n)
    _S_GV,  # ∂γ_s/∂q̇ at (q, y) (l, n)
    _S_GQA,  # ∂γ_s/∂q at (q, a), unused (l, n)
    _S_GVA,  # ∂γ_s/∂q̇ at (q, a) (l, n)
    _S_RQ,  # explicit ∂R/∂q (nw, n)
    _S_RW,  # explicit ∂R/∂w at fixed q (nw, nw)
    _S_G,  # output directions G = H_q(q_prev)ᵀ (n, l)
    _S_J,  # Newton Jacobian (nw, nw)
    _S_V,  # SVD scratch (nw, nw)
    _NUM_SLOTS,
) = range(20)


def num_unknowns(n: int, m: int, l: int, level: int) -> int:  # noqa: E741
    """Size of the reduced Newton unknown w: n + l + m (position level) or n + 3l + m."""
    return n + l + m + 2 * l * level


def history_size(n: int, m: int, l: int, level: int) -> int:  # noqa: E741
    """Length of the warm-start memory ``w_prev`` of :func:`step`: two solutions and a flag."""
    return 2 * num_unknowns(n, m, l, level) + 1


def workspace_shapes(n: int, m: int, l: int) -> tuple[tuple[int], tuple[int, int, int]]:  # noqa: E741
    """Shapes of the vector and matrix workspaces the kernels need (either level)."""
    nw = n + 3 * l + m
    d = max(nw, n)
    return (10 * nw + 6 * n + 3 * l + 2 * m,), (_NUM_SLOTS, d, d)


def servo_controller_kernels(
    k: ModelKernels,
    s: ServoKernels,
    n: int,
    m: int,
    l: int,  # noqa: E741
) -> ServoControllerKernels:
    """The general servo-constraint controller kernels compiled for model functions ``k`` and
    servo output ``s`` with n coordinates, m constraints and l inputs/outputs (once per kind).

    Kernel signatures (all arrays float64 and C-contiguous; ``level`` 0 or 1, see ``LEVELS``):

    * ``step(w, w_prev, q_prev, y_prev, level, pd, qm, vm, p, minv, kp, kd, h, tol_res,
      tol_step, max_iter, want_cond, qdes, ydes, stats, ws, wm, iws)``: one control step in place
      (the solver of :mod:`ctc_gym.newton` with this module's rows).
      ``pd`` (3, l): p, ṗ, p̈ at t_k; ``qm``, ``vm`` (n,): the measurement; ``w``
      (:func:`num_unknowns`), ``w_prev`` (:func:`history_size`), ``q_prev``, ``y_prev`` (n,):
      the memory; ``qdes``, ``ydes`` (n,), ``stats`` (NUM_STATS,): outputs; ``ws``, ``wm``:
      :func:`workspace_shapes`; ``iws``: int64 (n + 3l + m,). ``stats[STAT_CONVERGED] = −1``
      if the inputs were not finite (nothing changed).
    * ``reset(w, w_prev, q_prev, y_prev, level, qm, vm, pd, p, minv, h, tol, max_iter, ws, wm,
      iws) -> int``: the memory from a measurement (projection iterations, −1 on failure).
    * ``reduced_residual(w, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws,
      wm)`` / ``reduced_jacobian(..., J, ws, wm)``: the Newton system in w; ``g`` (n, l) the
      output directions H_q(q_prev)ᵀ (read at level 1 only).
    * ``full_residual(z, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, F, ws, wm)``
      / ``full_jacobian(..., J, ws, wm)``: the system as printed in z = [q, w].
    """
    period = tuple(float(x) for x in s.period) if s.period else (0.0,) * l
    if len(period) != l or any(not (x >= 0.0 and np.isfinite(x)) for x in period):
        raise ValueError(f"servo period must hold {l} finite non-negative entries; got {s.period}")
    fns_in = (k.phi, k.phi_q, k.gamma, k.contraction, k.gen_force, k.gen_force_jac, k.input_matrix)
    sfns = (s.output, s.output_jac, s.output_gamma, s.output_gamma_jac)
    key = fns_in + sfns + (n, m, l, period)  # the objects, not id()s: a freed id can be reused
    if key not in _CACHE:
        bindings = {
            "phi_f": k.phi,
            "phi_q_f": k.phi_q,
            "gamma_f": k.gamma,
            "contraction_f": k.contraction,
            "gen_force_f": k.gen_force,
            "gen_force_jac_f": k.gen_force_jac,
            "input_matrix_f": k.input_matrix,
            "out_f": s.output,
            "out_jac_f": s.output_jac,
            "out_gamma_f": s.output_gamma,
            "out_gamma_jac_f": s.output_gamma_jac,
            "N": n,
            "M": m,
            "NL": l,
            "PERIOD": np.array(period, dtype=np.float64),
        }
        module = sys.modules[__name__]
        names = repr(tuple(getattr(f, "py_func", f).__qualname__ for f in fns_in + sfns))
        tag = source_tag(module, _linalg, *fns_in, *sfns, names, repr((n, m, l, period)))
        fns = specialize(module, _KERNEL_NAMES, bindings, tag, inline=_INLINED)
        form = {
            "prepare_f": fns["prepare"],
            "residual_f": fns["reduced_residual"],
            "jacobian_f": fns["reduced_jacobian"],
            "finish_f": fns["finish"],
            "NW0": n + l + m,
            "NW1": 2 * l,
            "N": n,
            "NL": l,
            "EQUILIBRATE": True,
            "J_SLOT": _S_J,
            "V_SLOT": _S_V,
        }
        fns["step"] = newton.compile_solver(form, "general" + tag)
        _CACHE[key] = ServoControllerKernels(**{f: fns[f] for f in ServoControllerKernels._fields})
    return _CACHE[key]


def _wrap(x, i):
    """The servo residual x of output i, wrapped into [−P/2, P/2) for an angular output."""
    per = PERIOD[i]
    if per > 0.0:
        return x - per * math.floor(x / per + 0.5)
    return x


def _views(ws):
    acc, o = take(ws, 0, N)
    f, o = take(ws, o, N)
    tn, o = take(ws, o, N)
    ph, o = take(ws, o, M)
    ho, o = take(ws, o, NL)
    hg, o = take(ws, o, NL)
    q, o = take(ws, o, N)
    return acc, f, tn, ph, ho, hg, q, o


def _accel(q, y, u, lam, qm, vm, p, minv, kp, kd, jac, hm, f, tn, acc):
    """acc = a(q, y, u, λ) = M⁻¹(−Φ_qᵀλ + Q + Hu − K_P(q − q_m) − K_D(y − q̇_m)) (eq. (9));
    also jac = Φ_q(q), hm = H(q). ``f``, ``tn``: (n,) scratch."""
    phi_q_f(q, p, jac)
    input_matrix_f(q, p, hm)
    gen_force_f(q, y, p, f)
    for j in range(N):
        s = 0.0
        for i in range(M):
            s += jac[i, j] * lam[i]
        tn[j] = s
    for i in range(N):
        s = f[i] - tn[i]
        for j in range(NL):
            s += hm[i, j] * u[j]
        for j in range(N):
            s -= kp[i, j] * (q[j] - qm[j]) + kd[i, j] * (y[j] - vm[j])
        f[i] = s
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += minv[i, j] * f[j]
        acc[i] = s


def _rows(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm):
    """The non-kinematic rows R (nw,) at an explicit q and w = [y, u, λ(, μ1, μ2)]: dynamics (n),
    φ (m), servo (l) and, at level 1, velocity (l) and acceleration (l) rows."""
    y = w[:N]
    u = w[N : N + NL]
    lam = w[N + NL : N + NL + M]
    o1 = N + NL + M
    acc, f, tn, ph, ho, hg, _q, o = _views(ws)
    jac = wm[_S_JAC, :M, :N]
    hm = wm[_S_HM, :N, :NL]
    hq = wm[_S_HQ, :NL, :N]
    _accel(q, y, u, lam, qm, vm, p, minv, kp, kd, jac, hm, f, tn, acc)
    for i in range(N):
        R[i] = y[i] - y_prev[i] - h * acc[i]
    if level == 1:
        for i in range(N):
            s = 0.0
            for j in range(NL):
                s += g[i, j] * w[o1 + NL + j]
            R[i] -= s
    phi_f(q, p, ph)
    for i in range(M):
        R[N + i] = ph[i]
    out_f(q, p, ho)
    for i in range(NL):
        R[N + M + i] = _wrap(ho[i] - pd[0, i], i)
    if level == 1:
        out_jac_f(q, p, hq)
        out_gamma_f(q, y, p, hg)
        for i in range(NL):
            sv = 0.0
            sa = 0.0
            for j in range(N):
                sv += hq[i, j] * y[j]
                sa += hq[i, j] * acc[j]
            R[N + M + NL + i] = sv - pd[1, i]
            R[N + M + 2 * NL + i] = sa + hg[i] - pd[2, i]


def _partials(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm):
    """Explicit partial derivatives of :func:`_rows`: Rq = ∂R/∂q (nw, n) at fixed w and
    Rw = ∂R/∂w (nw, nw) at fixed q, into matrix slots ``_S_RQ`` and ``_S_RW``. Also writes R."""
    nw = N + NL + M + 2 * NL * level
    _rows(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm)
    y = w[:N]
    u = w[N : N + NL]
    lam = w[N + NL : N + NL + M]
    acc = ws[:N]
    jac = wm[_S_JAC, :M, :N]
    hm = wm[_S_HM, :N, :NL]
    hq = wm[_S_HQ, :NL, :N]
    dq = wm[_S_DQ, :N, :N]
    dv = wm[_S_DV, :N, :N]
    a = wm[_S_A, :N, :N]
    ma = wm[_S_MA, :N, :N]
    mb = wm[_S_MB, :N, :N]
    mh = wm[_S_MH, :N, :NL]
    mjt = wm[_S_MJT, :N, :M]
    rq = wm[_S_RQ, :nw, :N]
    rw = wm[_S_RW, :nw, :nw]
    gen_force_jac_f(q, y, p, dq, dv)
    contraction_f(q, lam, u, p, a)
    # ∂a/∂q = −M⁻¹A, A = ∂(Φ_qᵀλ − Hu)/∂q + K_P − ∂Q/∂q; ∂a/∂y = −M⁻¹B, B = K_D − ∂Q/∂q̇.
    for i in range(N):
        for j in range(N):
            sa = 0.0
            sb = 0.0
            for t in range(N):
                sa += minv[i, t] * (a[t, j] + kp[t, j] - dq[t, j])
                sb += minv[i, t] * (kd[t, j] - dv[t, j])
            ma[i, j] = sa
            mb[i, j] = sb
        for j in range(NL):
            s = 0.0
            for t in range(N):
                s += minv[i, t] * hm[t, j]
            mh[i, j] = s
        for j in range(M):
            s = 0.0
            for t in range(N):
                s += minv[i, t] * jac[j, t]
            mjt[i, j] = s
    for i in range(nw):
        for j in range(N):
            rq[i, j] = 0.0
        for j in range(nw):
            rw[i, j] = 0.0
    cu, cl, c2 = N, N + NL, N + 2 * NL + M
    for i in range(N):  # dynamics rows y − y_prev − h a (− G μ2)
        for j in range(N):
            rq[i, j] = h * ma[i, j]
            rw[i, j] = (1.0 if i == j else 0.0) + h * mb[i, j]
        for j in range(NL):
            rw[i, cu + j] = -h * mh[i, j]
        for j in range(M):
            rw[i, cl + j] = h * mjt[i, j]
        if level == 1:
            for j in range(NL):
                rw[i, c2 + j] = -g[i, j]
    for i in range(M):  # φ(q)
        for j in range(N):
            rq[N + i, j] = jac[i, j]
    if level == 0:
        out_jac_f(q, p, hq)
    for i in range(NL):  # h(q) − p
        for j in range(N):
            rq[N + M + i, j] = hq[i, j]
    if level == 1:
        gq = wm[_S_GQ, :NL, :N]
        gv = wm[_S_GV, :NL, :N]
        gqa = wm[_S_GQA, :NL, :N]
        gva = wm[_S_GVA, :NL, :N]
        out_gamma_jac_f(q, y, p, gq, gv)
        out_gamma_jac_f(q, acc, p, gqa, gva)
        r1, r2 = N + M + NL, N + M + 2 * NL
        for i in range(NL):
            for j in range(N):
                # H_q(q) y − ṗ: ∂/∂q = ½ ∂γ_s/∂q̇ (q, y), ∂/∂y = H_q
                rq[r1 + i, j] = 0.5 * gv[i, j]
                rw[r1 + i, j] = hq[i, j]
                # H_q(q) a + γ_s(q, y) − p̈
                s_q = 0.5 * gva[i, j] + gq[i, j]
                s_y = gv[i, j]
                for t in range(N):
                    s_q -= hq[i, t] * ma[t, j]
                    s_y -= hq[i, t] * mb[t, j]
                rq[r2 + i, j] = s_q
                rw[r2 + i, j] = s_y
            for j in range(NL):
                s = 0.0
                for t in range(N):
                    s += hq[i, t] * mh[t, j]
                rw[r2 + i, cu + j] = s
            for j in range(M):
                s = 0.0
                for t in range(N):
                    s += hq[i, t] * mjt[t, j]
                rw[r2 + i, cl + j] = -s


def _reduced_q(w, level, q_prev, g, h, q):
    """q = q_prev + h y (+ G μ1): the eliminated kinematic rows."""
    o1 = N + NL + M
    for i in range(N):
        s = q_prev[i] + h * w[i]
        if level == 1:
            for j in range(NL):
                s += g[i, j] * w[o1 + j]
        q[i] = s


def reduced_residual(w, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm):
    """Newton residual R (nw,) in w = [y, u, λ(, μ1, μ2)] with the kinematic rows eliminated."""
    q = ws[3 * N + M + 2 * NL : 4 * N + M + 2 * NL]
    _reduced_q(w, level, q_prev, g, h, q)
    _rows(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm)


def reduced_jacobian(w, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, J, ws, wm):
    """Newton Jacobian J = ∂R/∂w (nw, nw) of :func:`reduced_residual` (analytic)."""
    nw = N + NL + M + 2 * NL * level
    q = ws[3 * N + M + 2 * NL : 4 * N + M + 2 * NL]
    R = ws[4 * N + M + 2 * NL : 4 * N + M + 2 * NL + nw]
    _reduced_q(w, level, q_prev, g, h, q)
    _partials(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm)
    rq = wm[_S_RQ, :nw, :N]
    rw = wm[_S_RW, :nw, :nw]
    o1 = N + NL + M
    for i in range(nw):
        for j in range(nw):
            J[i, j] = rw[i, j]
        for j in range(N):
            J[i, j] += h * rq[i, j]
        if level == 1:
            for j in range(NL):
                s = 0.0
                for t in range(N):
                    s += rq[i, t] * g[t, j]
                J[i, o1 + j] += s


def full_residual(z, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, F, ws, wm):
    """The system as printed, F (n + nw,) in z = [q, y, u, λ(, μ1, μ2)]: kinematic rows first."""
    nw = N + NL + M + 2 * NL * level
    q = z[:N]
    w = z[N:]
    o1 = N + NL + M
    for i in range(N):
        s = q[i] - q_prev[i] - h * w[i]
        if level == 1:
            for j in range(NL):
                s -= g[i, j] * w[o1 + j]
        F[i] = s
    _rows(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, F[N : N + nw], ws, wm)


def full_jacobian(z, level, q_prev, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, J, ws, wm):
    """J = ∂F/∂z (n + nw, n + nw) of :func:`full_residual`."""
    nw = N + NL + M + 2 * NL * level
    q = z[:N]
    w = z[N:]
    R = ws[4 * N + M + 2 * NL : 4 * N + M + 2 * NL + nw]
    _partials(q, w, level, y_prev, g, pd, qm, vm, p, minv, kp, kd, h, R, ws, wm)
    rq = wm[_S_RQ, :nw, :N]
    rw = wm[_S_RW, :nw, :nw]
    nz = N + nw
    for i in range(nz):
        for j in range(nz):
            J[i, j] = 0.0
    o1 = N + NL + M
    for i in range(N):
        J[i, i] = 1.0
        J[i, N + i] = -h
        if level == 1:
            for j in range(NL):
                J[i, N + o1 + j] = -g[i, j]
    for i in range(nw):
        for j in range(N):
            J[N + i, j] = rq[i, j]
        for j in range(nw):
            J[N + i, N + j] = rw[i, j]


def _output_directions(q_prev, p, wm):
    """G = H_q(q_prev)ᵀ (n, l) into slot ``_S_G``: the directions the backward-Euler rows are
    relaxed along at level 1."""
    hq = wm[_S_HQ, :NL, :N]
    g = wm[_S_G, :N, :NL]
    out_jac_f(q_prev, p, hq)
    for i in range(N):
        for j in range(NL):
            g[i, j] = hq[j, i]
    return g


def _max_abs(x, size):
    r = 0.0
    for i in range(size):
        v = abs(x[i])
        if not v <= r:  # NaN-safe max
            r = v
    return r


def prepare(q_prev, p, wm):
    """What the rows need from the memory: the output directions G = H_q(q_prev)ᵀ (n, l)."""
    return _output_directions(q_prev, p, wm)


def finish(w, level, q_prev, y_prev, g, pd, h, qdes, ydes):
    """The memory (q_prev, y_prev) ← the desired state at the solution w, also into (qdes, ydes)."""
    _reduced_q(w, level, q_prev, g, h, qdes)
    for i in range(N):
        q_prev[i] = qdes[i]
        y_prev[i] = w[i]
        ydes[i] = w[i]


def reset(w, w_prev, q_prev, y_prev, level, qm, vm, pd, p, minv, h, tol, max_iter, ws, wm, iws):
    """Initialise the memory from a measurement (``qm``, ``vm``) and p, ṗ at t_0 (``pd`` rows
    0, 1): q is projected onto φ(q) = 0, h(q) = p by Gauss–Newton in the metric M⁻¹, then q̇ onto
    Φ_q q̇ = 0, H_q q̇ = ṗ. The previous desired state is one period back along it; Newton's
    guess is u = μ = 0 and λ the free-motion multiplier; w_prev = [w, w, 1]. Returns the
    projection iterations, or −1 if the measurement is not finite or the constraints cannot be
    met."""
    nc = M + NL
    q, o = take(ws, 0, N)
    y, o = take(ws, o, N)
    c, o = take(ws, o, nc)
    ho, o = take(ws, o, NL)
    cq = wm[0, :nc, :N]
    wg = wm[1, :N, :nc]
    a = wm[2, :nc, :nc]
    jac = wm[3, :M, :N]
    hq = wm[4, :NL, :N]
    finite = True
    for i in range(N):
        finite = finite and np.isfinite(qm[i]) and np.isfinite(vm[i])
    for r in range(2):
        for i in range(NL):
            finite = finite and np.isfinite(pd[r, i])
    if not finite:
        return -1
    copy_into(qm, q, N)
    copy_into(vm, y, N)
    it = 0
    while True:
        phi_f(q, p, c)
        out_f(q, p, ho)
        for i in range(NL):
            c[M + i] = _wrap(ho[i] - pd[0, i], i)
        res = _max_abs(c, nc)
        if res <= tol:
            break
        if it >= max_iter or not np.isfinite(res):
            return -1
        if not _metric_system(q, p, minv, cq, wg, a, jac, hq, iws):
            return -1
        lu_solve(a, iws, c, nc)
        for i in range(N):
            s = 0.0
            for k in range(nc):
                s += wg[i, k] * c[k]
            q[i] -= s
        it += 1
    phi_q_f(q, p, jac)  # velocities: Φ_q y = 0, H_q y = ṗ, linear in y
    out_jac_f(q, p, hq)
    for i in range(M):
        s = 0.0
        for j in range(N):
            s += jac[i, j] * y[j]
        c[i] = s
    for i in range(NL):
        s = -pd[1, i]
        for j in range(N):
            s += hq[i, j] * y[j]
        c[M + i] = s
    if _max_abs(c, nc) > tol:
        if not _metric_system(q, p, minv, cq, wg, a, jac, hq, iws):
            return -1
        lu_solve(a, iws, c, nc)
        for i in range(N):
            s = 0.0
            for k in range(nc):
                s += wg[i, k] * c[k]
            y[i] -= s
    nw = N + NL + M + 2 * NL * level
    for i in range(nw):
        w[i] = 0.0
    for i in range(N):
        q_prev[i] = q[i] - h * y[i]
        y_prev[i] = y[i]
        w[i] = y[i]
    # Newton's first guess for λ: the multiplier of the free motion (u = 0) at the reset state,
    # (Φ_q M⁻¹Φ_qᵀ) λ = Φ_q M⁻¹Q + Φ̇_q q̇. A guess λ = 0 decouples the uncontrolled coordinates
    # from the outputs (the rope carries no force) and Newton can fail from it.
    f, o = take(ws, o, N)
    mf, o = take(ws, o, N)
    lam, o = take(ws, o, M)
    phi_q_f(q, p, jac)
    gen_force_f(q, y, p, f)
    gamma_f(q, y, p, lam)
    for i in range(N):
        s = 0.0
        for j in range(N):
            s += minv[i, j] * f[j]
        mf[i] = s
    for k in range(M):
        s = lam[k]
        for i in range(N):
            s += jac[k, i] * mf[i]
        lam[k] = s
        for r in range(M):
            s = 0.0
            for i in range(N):
                for j in range(N):
                    s += jac[k, i] * minv[i, j] * jac[r, j]
            a[k, r] = s
    if lu_factor(a[:M, :M], iws, M):
        lu_solve(a[:M, :M], iws, lam, M)
        for k in range(M):
            w[N + NL + k] = lam[k]
    for i in range(nw):
        w_prev[i] = w[i]
        w_prev[nw + i] = w[i]
    w_prev[2 * nw] = 1.0
    return it


def _metric_system(q, p, minv, cq, wg, a, jac, hq, piv):
    """At q: cq = [Φ_q; H_q] (m + l, n), wg = M⁻¹cqᵀ and the LU factors of a = cq M⁻¹ cqᵀ.
    False if a is singular (the constraints and outputs are not independent there)."""
    nc = M + NL
    phi_q_f(q, p, jac)
    out_jac_f(q, p, hq)
    for j in range(N):
        for i in range(M):
            cq[i, j] = jac[i, j]
        for i in range(NL):
            cq[M + i, j] = hq[i, j]
    for i in range(N):
        for k in range(nc):
            s = 0.0
            for j in range(N):
                s += minv[i, j] * cq[k, j]
            wg[i, k] = s
    for k in range(nc):
        for r in range(nc):
            s = 0.0
            for i in range(N):
                s += cq[k, i] * wg[i, r]
            a[k, r] = s
    return lu_factor(a, piv, nc)


# ---------------------------------------------------------------------------- the Python class
class GeneralServoController(ComputedTorqueController):
    """Backward-Euler computed-torque controller with general servo constraints h(q) = p(t).

    Args:
        model: the controller's *nominal* model (it may differ from the simulated plant).
        servo: the output h (:class:`ServoKernels`, l outputs); None takes the model's
            controlled coordinates, ``coordinate_servo(model.controlled)``.
        Kp: position gain [N/m]: n diagonal entries or an n x n matrix; None takes
            ``model.default_gains[0]`` (the paper's diag(8, 0.8, 0.8) for the cart-pole).
        Kd: velocity gain [N·s/m]: likewise (``model.default_gains[1]``).
        h: control period [s], > 0.
        tol_residual: Newton residual tolerance max|F|, > 0.
        tol_step: Newton relative step tolerance, > 0.
        max_iterations: Newton iterations per step before giving up (flagged), >= 1.
        servo_level: ``"position"`` (h(q) = p only; O(h) from the closed form on coordinate
            outputs) or ``"velocity+acceleration"`` (also ḣ = ṗ and ḧ = p̈; equal to the closed
            form on coordinate outputs). See the module docstring.

    It is :class:`~ctc_gym.controller.ComputedTorqueController` in the general form (the same
    solver, memory and API): :meth:`reset` with the first measurement, then :meth:`step` at each
    control instant with the measured state and ``desired`` = (3, l) [p; ṗ; p̈] at that
    instant; it returns u (l,) [N] to hold over the next period. The measured default of
    ``desired`` at :meth:`reset` is h(q), H_q q̇; the reset projects q onto φ(q) = 0,
    h(q) = p as well, and starts λ at the free motion's multiplier (the closed form starts from
    λ = 0; the solutions agree, only the first step's iteration count can differ).
    """

    def __init__(
        self,
        model: NatCoordModel,
        servo: ServoKernels | None = None,
        Kp: np.ndarray | list | tuple | None = None,  # [N/m]
        Kd: np.ndarray | list | tuple | None = None,  # [N s/m]
        h: float = 0.01,  # [s]
        tol_residual: float = 1e-9,
        tol_step: float = 1e-9,
        max_iterations: int = 20,
        servo_level: str = "position",
    ) -> None:
        if servo_level not in LEVELS:
            raise ValueError(f"controller.servo_level must be one of {list(LEVELS)}; got {servo_level!r}")
        self.servo = coordinate_servo(model.controlled) if servo is None else servo
        self.servo_level = servo_level
        self._level = LEVELS[servo_level]
        super().__init__(
            model,
            Kp,
            Kd,
            h,
            tol_residual,
            tol_step,
            max_iterations,
            servo=self.servo,
            servo_level=servo_level,
        )

    def output(self, q: np.ndarray) -> np.ndarray:
        """The servo output h(q) (l,) of one configuration q (n,)."""
        out = np.empty(self.model.l)
        self.servo.output(as_array("GeneralServoController.output", "q", q, self.model.n), self._p, out)
        return out

    def output_jacobian(self, q: np.ndarray) -> np.ndarray:
        """H_q(q) = ∂h/∂q (l, n)."""
        out = np.empty((self.model.l, self.model.n))
        self.servo.output_jac(as_array("GeneralServoController", "q", q, self.model.n), self._p, out)
        return out

    def _measured_outputs(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        pd = np.zeros((3, self.model.l))
        pd[0] = self.output(q)
        pd[1] = self.output_jacobian(q) @ v
        return pd

    @property
    def mu(self) -> np.ndarray:
        """The relaxations (μ1, μ2) (2, l) of the velocity+acceleration mode; empty (2, 0) in the
        position mode."""
        n, l, m = self.model.n, self.model.l, self.model.m  # noqa: E741
        return self._w[n + l + m :].reshape(2, -1).copy()

    @property
    def num_unknowns(self) -> int:
        """Size of the full unknown z = [q, y, u, λ(, μ1, μ2)]: 2n + l + m or 2n + 3l + m."""
        return self.model.n + self._nw

    def unknowns(self) -> np.ndarray:
        """The last solution as the full z = [q, y, u, λ(, μ1, μ2)] (:attr:`num_unknowns`,)."""
        return np.concatenate([self._qdes, self._w])

    # ------------------------------------------------------------------ the systems, for tests
    def _args(self, q_prev, y_prev, desired, q, qdot):
        n, where = self.model.n, "GeneralServoController"
        q_prev = as_array(where, "q_prev", q_prev, n)
        g = np.ascontiguousarray(self.output_jacobian(q_prev).T)
        return (
            self._level,
            q_prev,
            as_array(where, "y_prev", y_prev, n),
            g,
            self._desired(desired),
            as_array(where, "q", q, n),
            as_array(where, "qdot", qdot, n),
            self._p,
            self._minv,
            self.Kp,
            self.Kd,
            self.h,
        )

    def _scratch(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros_like(self._ws), np.zeros_like(self._wm)

    def reduced_residual(self, w, q_prev, y_prev, desired, q, qdot) -> np.ndarray:
        """The Newton residual R(w) (nw,) for w = [y, u, λ(, μ1, μ2)], previous desired state
        (q_prev, y_prev), ``desired`` (3, l) and measurement (q, qdot)."""
        out = np.empty(self._nw)
        w = as_array("GeneralServoController", "w", w, self._nw)
        self._k.reduced_residual(w, *self._args(q_prev, y_prev, desired, q, qdot), out, *self._scratch())
        return out

    def reduced_jacobian(self, w, q_prev, y_prev, desired, q, qdot) -> np.ndarray:
        """∂R/∂w (nw, nw), the matrix Newton factorises."""
        out = np.empty((self._nw, self._nw))
        w = as_array("GeneralServoController", "w", w, self._nw)
        self._k.reduced_jacobian(w, *self._args(q_prev, y_prev, desired, q, qdot), out, *self._scratch())
        return out

    def full_residual(self, z, q_prev, y_prev, desired, q, qdot) -> np.ndarray:
        """The system as printed in the module docstring, F(z) for z = [q, y, u, λ(, μ1, μ2)]."""
        out = np.empty(self.num_unknowns)
        z = as_array("GeneralServoController", "z", z, self.num_unknowns)
        self._k.full_residual(z, *self._args(q_prev, y_prev, desired, q, qdot), out, *self._scratch())
        return out

    def full_jacobian(self, z, q_prev, y_prev, desired, q, qdot) -> np.ndarray:
        """∂F/∂z of :meth:`full_residual`, square of size :attr:`num_unknowns`."""
        nz = self.num_unknowns
        out = np.empty((nz, nz))
        z = as_array("GeneralServoController", "z", z, self.num_unknowns)
        self._k.full_jacobian(z, *self._args(q_prev, y_prev, desired, q, qdot), out, *self._scratch())
        return out
