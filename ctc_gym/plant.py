"""The simulated system: the Baumgarte-stabilised DAE of eq. (25), with force saturation.

    [ M    Φ_qᵀ ] [ q̈ ]   [ Q(q, q̇) + H(q) u                      ]
    [ Φ_q  0    ] [ λ  ] = [ −Φ̇_q q̇ − 2α Φ_q q̇ − β² φ(q)           ]          eq. (25)

(``Q`` in eq. (25) is the applied generalised force including the input: docs/paper_notes.md note 8.)
The m x m Schur complement Φ_q M⁻¹ Φ_qᵀ is solved for λ, then q̈ = M⁻¹(Q + H u − Φ_qᵀ λ). Over one
control period h the input is held constant (zero-order hold) and the state is advanced by
``substeps`` classical RK4 steps; two already agree with a hundred to ~1e-10 m over the paper's
15 s run. The kernels work for any :class:`~ctc_gym.models.NatCoordModel`.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from . import _linalg
from ._abi import as_array
from ._jit import source_tag, specialize
from ._linalg import mm, mmt, mv, solve_inplace, take, take2
from ._validation import non_negative, positive, positive_int, short_repr
from .models.base import ModelKernels, NatCoordModel


class PlantKernels(NamedTuple):
    accel: Callable
    step: Callable
    project: Callable
    residuals: Callable


# Model functions, bound per model by :func:`plant_kernels` (see ``ctc_gym._jit``).
phi_f = phi_q_f = gamma_f = gen_force_f = input_matrix_f = None

_KERNEL_NAMES = ("accel_into", "accel", "step", "project", "residuals")

_CACHE: dict[tuple, PlantKernels] = {}
N = M = L = 0  # sizes, bound per model by plant_kernels()


def plant_kernels(k: ModelKernels, n: int, m: int, l: int) -> PlantKernels:  # noqa: E741
    """The plant kernels compiled for the model functions ``k`` of a model with n coordinates, m
    constraints and l inputs (once per model kind). The sizes are compile-time constants of the
    kernels: their small loops unroll."""
    key = (k, n, m, l)  # the objects, not id()s: a freed id can be reused
    if key not in _CACHE:
        model_fns = {
            "phi_f": k.phi,
            "phi_q_f": k.phi_q,
            "gamma_f": k.gamma,
            "gen_force_f": k.gen_force,
            "input_matrix_f": k.input_matrix,
        }
        tag = source_tag(sys.modules[__name__], _linalg, *model_fns.values(), repr((n, m, l)))
        bindings = {"N": n, "M": m, "L": l, **model_fns}
        fns = specialize(
            sys.modules[__name__],
            _KERNEL_NAMES,
            bindings,
            tag,
            inline=("accel_into",),
        )
        _CACHE[key] = PlantKernels(**{f: fns[f] for f in PlantKernels._fields})
    return _CACHE[key]


def workspace_shapes(n: int, m: int, l: int) -> tuple[tuple[int], tuple[int, int, int]]:  # noqa: E741
    """Shapes of the vector and matrix workspaces :func:`step` needs for a model (n, m, l)."""
    d = max(n, m, l)
    return (12 * n + 4 * m,), (4, d, d)


def accel(q, v, u, p, minv, alpha, beta, ws, wm, iws, qdd, lam):
    """q̈ (n,) and λ (m,) of eq. (25) at (q, q̇) under input u, written into ``qdd`` and ``lam``.

    ``ws``: float scratch (>= 2n + 3m,), ``wm``: matrix scratch (4, d, d), ``iws``: int (m,).
    """
    n = N
    m = M
    l = L  # noqa: E741
    force, o = take(ws, 0, n)
    minv_f, o = take(ws, o, n)
    rhs, o = take(ws, o, m)
    t1, o = take(ws, o, m)
    t2, o = take(ws, o, m)
    hm, s = take2(wm, 0, n, l)
    jac, s = take2(wm, s, m, n)
    minv_jt, s = take2(wm, s, n, m)
    schur, s = take2(wm, s, m, m)
    accel_into(
        q, v, u, p, minv, alpha, beta, force, minv_f, rhs, t1, t2, hm, jac, minv_jt, schur, iws, qdd, lam
    )


def accel_into(
    q, v, u, p, minv, alpha, beta, force, minv_f, rhs, t1, t2, hm, jac, minv_jt, schur, iws, qdd, lam
):
    """:func:`accel` with its scratch arrays given one by one, so that a caller evaluating it
    many times creates the views once (each view costs numba two reference-count calls)."""
    n = N
    m = M
    l = L  # noqa: E741
    gen_force_f(q, v, p, force)
    input_matrix_f(q, p, hm)
    for i in range(n):  # force += H u
        for j in range(l):
            force[i] += hm[i, j] * u[j]
    phi_q_f(q, p, jac)
    gamma_f(q, v, p, rhs)
    phi_f(q, p, t1)
    mv(jac, v, t2, m, n)
    for i in range(m):  # rhs of the constraint row of eq. (25)
        rhs[i] = -rhs[i] - 2.0 * alpha * t2[i] - beta * beta * t1[i]
    mmt(minv, jac, minv_jt, n, n, m)
    mv(minv, force, minv_f, n, n)
    mm(jac, minv_jt, schur, m, n, m)
    mv(jac, minv_f, lam, m, n)
    for i in range(m):
        lam[i] -= rhs[i]
    if not solve_inplace(schur, lam, iws, m):
        lam[:] = np.nan
    mv(minv_jt, lam, qdd, n, m)
    for i in range(n):
        qdd[i] = minv_f[i] - qdd[i]


def step(q, v, u, ulo, uhi, applied, p, minv, alpha, beta, dt, nsub, ws, wm, iws):
    """Clip u to [ulo, uhi] (each (l,) [N], ±inf where unbounded) into ``applied``, then advance
    (q, v) in place by ``nsub`` RK4 steps of ``dt / nsub`` with ``applied`` held constant
    (zero-order hold). Returns whether u was clipped.

    ``ws``, ``wm``: float scratch of the shapes :func:`workspace_shapes` gives; ``iws``: int (m,).
    """
    n = N
    m = M
    l = L  # noqa: E741
    # ws[0:3n]: stage positions 2..4, ws[3n:6n]: stage velocities 2..4, ws[6n:10n]: the four
    # stage accelerations (1-D slices: free in numba, where a reshape costs a helper call).
    o = 10 * n
    lam, o = take(ws, o, m)
    force, o = take(ws, o, n)
    minv_f, o = take(ws, o, n)
    rhs, o = take(ws, o, m)
    t1, o = take(ws, o, m)
    t2, o = take(ws, o, m)
    hm, s = take2(wm, 0, n, l)
    jac, s = take2(wm, s, m, n)
    minv_jt, s = take2(wm, s, n, m)
    schur, s = take2(wm, s, m, m)
    saturated = False
    for j in range(l):
        a = min(max(u[j], ulo[j]), uhi[j])
        saturated = saturated or a != u[j]
        applied[j] = a
    hs = dt / nsub
    for _ in range(nsub):
        # Classical RK4 as a loop over its stages: one inlined copy of accel_into instead of four
        # (a quarter of the code to compile), the same operations in the same order.
        qk = q
        vk = v
        for k in range(4):
            if k > 0:
                qk = ws[(k - 1) * n : k * n]
                vk = ws[(k + 2) * n : (k + 3) * n]
            ak = ws[(6 + k) * n : (7 + k) * n]
            accel_into(
                qk,
                vk,
                applied,
                p,
                minv,
                alpha,
                beta,
                force,
                minv_f,
                rhs,
                t1,
                t2,
                hm,
                jac,
                minv_jt,
                schur,
                iws,
                ak,
                lam,
            )
            if k < 3:
                # the next stage at t + c h: c = 1/2, 1/2, 1 (c h = 0.5 * hs as before, 1.0 * hs = hs)
                c = 0.5 if k < 2 else 1.0
                qn = ws[k * n : (k + 1) * n]
                vn = ws[(k + 3) * n : (k + 4) * n]
                for i in range(n):
                    qn[i] = q[i] + c * hs * vk[i]
                    vn[i] = v[i] + c * hs * ak[i]
        for i in range(n):
            q[i] += hs / 6.0 * (v[i] + 2.0 * ws[3 * n + i] + 2.0 * ws[4 * n + i] + ws[5 * n + i])
            v[i] += hs / 6.0 * (ws[6 * n + i] + 2.0 * ws[7 * n + i] + 2.0 * ws[8 * n + i] + ws[9 * n + i])
    return saturated


def project(q, v, p, minv, tol, max_iter, ws, wm, iws):
    """Project (q, v) in place onto φ(q) = 0, Φ_q q̇ = 0 along the M-metric (smallest
    kinetic-energy change). Returns the number of position iterations, or −1 on failure."""
    n = N
    m = M
    ph, o = take(ws, 0, m)
    dq, o = take(ws, o, n)
    jac, s = take2(wm, 0, m, n)
    minv_jt, s = take2(wm, s, n, m)
    schur, s = take2(wm, s, m, m)
    it = 0
    while True:
        phi_f(q, p, ph)
        worst = 0.0
        for i in range(m):
            worst = max(worst, abs(ph[i]))
        if worst <= tol:
            break
        if it >= max_iter or not np.isfinite(worst):
            return -1
        phi_q_f(q, p, jac)
        mmt(minv, jac, minv_jt)
        mm(jac, minv_jt, schur)
        if not solve_inplace(schur, ph, iws):
            return -1
        mv(minv_jt, ph, dq)
        for i in range(n):
            q[i] -= dq[i]
        it += 1
    phi_q_f(q, p, jac)
    mmt(minv, jac, minv_jt)
    mm(jac, minv_jt, schur)
    mv(jac, v, ph)
    if not solve_inplace(schur, ph, iws):
        return -1
    mv(minv_jt, ph, dq)
    for i in range(n):
        v[i] -= dq[i]
    return it


def residuals(q, v, p, ws, wm, iws):
    """Constraint residuals as distances: (max_i |φ_i| / |∇φ_i| [m], max_i |Φ_q,i q̇| / |∇φ_i|
    [m/s]) — to first order, how far q is from the constraint manifold and how fast it moves
    off it, whatever the scaling of φ."""
    n = N
    m = M
    ph, o = take(ws, 0, m)
    jac, s = take2(wm, 0, m, n)
    phi_f(q, p, ph)
    phi_q_f(q, p, jac)
    pos = 0.0
    vel = 0.0
    for i in range(m):
        g = 0.0
        jv = 0.0
        for j in range(n):
            g += jac[i, j] * jac[i, j]
            jv += jac[i, j] * v[j]
        g = np.sqrt(g)
        pos = max(pos, abs(ph[i]) / g)
        vel = max(vel, abs(jv) / g)
    return pos, vel


def check_force_limit(
    force_limit: float | list | np.ndarray | None,
    l: int,  # noqa: E741
    name: str = "force_limit",
    maximum: float = np.inf,
    minimum: float = 0.0,
) -> np.ndarray:
    """Force limits as an (l,) array, +inf where unbounded; ``None`` means unbounded. A number
    (or 0-d array) applies to every input; a list gives one limit per input (None: unbounded).
    Each limit must be > 0, at least ``minimum`` and at most ``maximum`` [N]."""

    def one(label: str, v: Any) -> float:
        f = positive(label, v)
        if f > maximum or f < minimum:
            shown = f"[{minimum:g}, " if minimum > 0 else "(0, "
            raise ValueError(f"{label} must be in {shown}{maximum:g}] N or null; got {f:g}")
        return f

    if force_limit is None:
        return np.full(l, np.inf)
    if isinstance(force_limit, np.ndarray) and force_limit.ndim == 0:
        force_limit = force_limit.item()
    if np.isscalar(force_limit) and not isinstance(force_limit, (str, bytes)):
        return np.full(l, one(name, force_limit))
    if not isinstance(force_limit, (list, tuple, np.ndarray)) or len(force_limit) != l:
        raise ValueError(
            f"{name} must be null, a number or a list of {l} numbers; got {short_repr(force_limit)}"
        )
    return np.array([np.inf if v is None else one(f"{name}[{i}]", v) for i, v in enumerate(force_limit)])


def _bound(value: float | list | np.ndarray | None, l: int, name: str, default: float) -> np.ndarray:  # noqa: E741
    """A one-sided force bound as an (l,) array: ``default`` (±inf) where None, else finite."""
    if value is None:
        return np.full(l, default)
    arr = np.array(value, dtype=object).reshape(-1)
    if arr.size == 1 and l != 1:
        arr = np.repeat(arr, l)
    if arr.size != l:
        raise ValueError(f"{name} must be null, a number or a list of {l} numbers; got {short_repr(value)}")
    out = np.full(l, default)
    for i, x in enumerate(arr):
        if x is not None:
            f = float(x)
            if not np.isfinite(f):
                raise ValueError(f"{name}[{i}] must be finite or null; got {x!r}")
            out[i] = f
    return out


class Plant:
    """Fixed-step simulation of a natural-coordinate model under a zero-order-hold input.

    Args:
        model: the simulated system (its parameters are the *true* ones; they may differ from the
            controller's nominal model).
        h: control period [s], > 0: :meth:`step` advances the state by ``h``.
        alpha, beta: Baumgarte parameters [1/s], >= 0 (paper: 5 and 5).
        force_limit: saturation |u_i| <= F_max,i [N]; ``None`` for unbounded (paper Fig. 3).
        substeps: RK4 steps per control period, >= 1.
        force_lower, force_upper: optional asymmetric bounds u_i >= lower_i, u_i <= upper_i [N]
            (a number for every input or one per input; ``None``: no bound of that side). They
            act together with ``force_limit``: the input is clipped to
            [max(−F_max, lower), min(F_max, upper)] (:attr:`force_bounds`).

    The state is ``q`` (n,) [m] and ``qdot`` (n,) [m/s], read through the properties (copies).
    """

    def __init__(
        self,
        model: NatCoordModel,
        h: float = 0.01,  # [s]
        alpha: float = 5.0,  # [1/s]
        beta: float = 5.0,  # [1/s]
        force_limit: float | list | None = None,  # [N]
        substeps: int = 2,
        force_lower: float | list | np.ndarray | None = None,  # [N]
        force_upper: float | list | np.ndarray | None = None,  # [N]
    ) -> None:
        self.model = model
        self.h = positive("controller.h", h)
        self.alpha = non_negative("plant.alpha", alpha)
        self.beta = non_negative("plant.beta", beta)
        self.force_limit = check_force_limit(force_limit, model.l, "plant.force_limit")
        self.substeps = positive_int("plant.substeps", substeps)
        lower = _bound(force_lower, model.l, "plant.force_lower", -np.inf)
        upper = _bound(force_upper, model.l, "plant.force_upper", np.inf)
        # −F_max exactly when no lower bound is given: clipping to [−F_max, F_max] as before.
        self._ulo = np.maximum(-self.force_limit, lower)
        self._uhi = np.minimum(self.force_limit, upper)
        if not np.all(self._ulo <= self._uhi):
            raise ValueError(
                f"plant force bounds are empty: lower {self._ulo.tolist()} > upper {self._uhi.tolist()} N"
            )
        self._k = plant_kernels(model.kernels, model.n, model.m, model.l)
        self._p = np.ascontiguousarray(model.params, dtype=np.float64)
        self._minv = np.ascontiguousarray(model.mass_inv)
        self._q = np.zeros(model.n)
        self._v = np.zeros(model.n)
        self._u = np.zeros(model.l)
        self._applied = np.zeros(model.l)
        ws_shape, wm_shape = workspace_shapes(model.n, model.m, model.l)
        self._ws = np.zeros(ws_shape)
        self._wm = np.zeros(wm_shape)
        self._iws = np.zeros(model.m, dtype=np.int64)

    @property
    def q(self) -> np.ndarray:
        """Descriptor coordinates (n,) [m]."""
        return self._q.copy()

    @property
    def qdot(self) -> np.ndarray:
        """Descriptor velocities (n,) [m/s]."""
        return self._v.copy()

    def reset(self, q: np.ndarray, qdot: np.ndarray, project: bool = True) -> int:
        """Set the state; with ``project`` (default) first project it onto the constraints.

        Returns the number of projection iterations. Raises ``ValueError`` if the state is not
        finite or cannot be projected.
        """
        n = self.model.n
        q = np.array(q, dtype=np.float64).reshape(-1)
        v = np.array(qdot, dtype=np.float64).reshape(-1)
        if q.shape != (n,) or v.shape != (n,):
            raise ValueError(f"q and qdot must each have shape ({n},); got {q.shape}, {v.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise ValueError("initial state q, qdot must be finite")
        iters = 0
        if project:
            iters = self._k.project(q, v, self._p, self._minv, 1e-14, 50, self._ws, self._wm, self._iws)
            if iters < 0:
                raise ValueError("initial state could not be projected onto the constraints")
        self._q[:] = q
        self._v[:] = v
        return iters

    @property
    def force_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) (l,) each [N]: the interval the input is clipped to (±inf: unbounded)."""
        return self._ulo.copy(), self._uhi.copy()

    def saturate(self, u: np.ndarray) -> tuple[np.ndarray, bool]:
        """Clip the commanded input to the force bounds: (applied (l,), whether it was clipped)."""
        applied = np.clip(u, self._ulo, self._uhi)
        return applied, bool(np.any(applied != u))

    def step(self, u: np.ndarray | float) -> tuple[np.ndarray, bool]:
        """Hold ``u`` (l,) [N] (after saturation) over one period h and advance the state.

        Returns ``(u_applied, saturated)``.
        """
        self._u[:] = as_array("Plant.step", "u", np.atleast_1d(u), self.model.l)
        if not np.isfinite(self._u).all():
            raise ValueError(f"u must be finite; got {self._u.tolist()}")
        saturated = self._k.step(
            self._q,
            self._v,
            self._u,
            self._ulo,
            self._uhi,
            self._applied,
            self._p,
            self._minv,
            self.alpha,
            self.beta,
            self.h,
            self.substeps,
            self._ws,
            self._wm,
            self._iws,
        )
        return self._applied.copy(), bool(saturated)

    def acceleration(self, q: np.ndarray, qdot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """q̈ (n,) [m/s²] and λ (m,) of eq. (25) at a given state and input (no saturation)."""
        qdd = np.empty(self.model.n)
        lam = np.empty(self.model.m)
        n, where = self.model.n, "Plant.acceleration"
        self._k.accel(
            as_array(where, "q", q, n),
            as_array(where, "qdot", qdot, n),
            as_array(where, "u", np.atleast_1d(u), self.model.l),
            self._p,
            self._minv,
            self.alpha,
            self.beta,
            np.empty_like(self._ws),
            np.empty_like(self._wm),
            np.empty_like(self._iws),
            qdd,
            lam,
        )
        return qdd, lam

    def constraint_residuals(self) -> tuple[float, float]:
        """(position [m], velocity [m/s]) constraint residuals at the current state: the first-order
        distance of q from φ(q) = 0 and the speed of q̇ off it (|φ_i| / |∇φ_i|, |Φ_q,i q̇| / |∇φ_i|)."""
        a, b = self._k.residuals(self._q, self._v, self._p, self._ws, self._wm, self._iws)
        return float(a), float(b)
