"""The paper's case study: a cart with a hanging pendulum in natural coordinates (eqs. (22)-(24)).

Coordinates ``q = [x1, x2, z2]`` (m): cart position, payload horizontal and vertical position
(z up, the payload hangs at z2 ≈ −L). One constraint, the rope length:

    φ(q) = ½[(x2 − x1)² + z2² − L²] = 0                                   eq. (23)
    M = diag(m1, m2, m2),  Q = [−c ẋ1 − F_c tanh(ẋ1/v_c), 0, −m2 g],  H = [1, 0, 0]ᵀ   eq. (22)

The friction terms (viscous ``c``, Coulomb ``F_c`` smoothed over ``v_c``) are zero in the paper
and exist so that a simulated plant can differ from the controller's nominal model. Servo
constraint x2 = x2ᵈ(t) (eq. (24)): q_c = [x2], q_u = [x1, z2].
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from numba import njit

from .._jets import jatan, jderiv2, jdiv, jsincos
from .._validation import in_range, positive
from ..trajectory import ArctanTrajectory
from .base import (
    COULOMB_RANGE,
    GRAVITY_RANGE,
    LENGTH_RANGE,
    MASS_RANGE,
    SMOOTHING_RANGE,
    VISCOUS_RANGE,
    Derived,
    ModelKernels,
    NatCoordModel,
    Quantity,
    ReferenceTrajectory,
    RenderScene,
    System,
    register,
)

# Parameter vector layout, shared by the kernels below.
_M1, _M2, _L, _G, _VISC, _COUL, _VEPS = range(7)


@njit(cache=True)
def _phi(q, p, out):
    dx = q[1] - q[0]
    out[0] = 0.5 * (dx * dx + q[2] * q[2] - p[_L] * p[_L])


@njit(cache=True)
def _phi_q(q, p, out):
    out[0, 0] = q[0] - q[1]
    out[0, 1] = q[1] - q[0]
    out[0, 2] = q[2]


@njit(cache=True)
def _gamma(q, v, p, out):
    dv = v[1] - v[0]
    out[0] = dv * dv + v[2] * v[2]


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    # ∂(Φ_qᵀλ)/∂q = λ Φ_qq with Φ_qq = [[1, −1, 0], [−1, 1, 0], [0, 0, 1]]; H is constant.
    a = lam[0]
    out[0, 0] = a
    out[0, 1] = -a
    out[0, 2] = 0.0
    out[1, 0] = -a
    out[1, 1] = a
    out[1, 2] = 0.0
    out[2, 0] = 0.0
    out[2, 1] = 0.0
    out[2, 2] = a


@njit(cache=True)
def _gen_force(q, v, p, out):
    out[0] = -p[_VISC] * v[0]
    if p[_COUL] != 0.0:  # tanh costs as much as the rest of the model; skipped in the paper's case
        out[0] -= p[_COUL] * math.tanh(v[0] / p[_VEPS])
    out[1] = 0.0
    out[2] = -p[_M2] * p[_G]


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    for i in range(3):  # loops, not slice assignments: those cost a call each in numba
        for j in range(3):
            dq[i, j] = 0.0
            dv[i, j] = 0.0
    dv[0, 0] = -p[_VISC]
    if p[_COUL] != 0.0:
        th = math.tanh(v[0] / p[_VEPS])
        dv[0, 0] -= p[_COUL] * (1.0 - th * th) / p[_VEPS]


@njit(cache=True)
def _input_matrix(q, p, out):
    out[0, 0] = 1.0
    out[1, 0] = 0.0
    out[2, 0] = 0.0


@njit(cache=True)
def _derived(q, p, out):
    out[0] = math.atan2(q[1] - q[0], -q[2])  # ψ


_EPS_CACHE: dict[tuple, dict[str, np.ndarray]] = {}

CARTPOLE_KERNELS = ModelKernels(
    phi=_phi,
    phi_q=_phi_q,
    gamma=_gamma,
    contraction=_contraction,
    gen_force=_gen_force,
    gen_force_jac=_gen_force_jac,
    input_matrix=_input_matrix,
    derived=_derived,
)


class CartPoleModel(NatCoordModel):
    """Cart (m1) pushed by F1, payload (m2) hanging on a rigid rope of length L (paper Fig. 2).

    Args:
        m1: cart mass [kg], > 0.
        m2: payload mass [kg], > 0.
        L: rope length [m], > 0.
        g: gravitational acceleration [m/s^2], > 0.
        viscous: viscous cart friction coefficient [N·s/m], >= 0 (0 in the paper).
        coulomb: Coulomb cart friction force [N], >= 0 (0 in the paper).
        coulomb_smoothing: velocity scale v_c of the tanh-smoothed Coulomb law [m/s], > 0.
    """

    name: ClassVar[str] = "cartpole"
    coordinate_names: ClassVar[tuple[str, ...]] = ("x1", "x2", "z2")
    coordinate_units: ClassVar[tuple[str, ...]] = ("m", "m", "m")
    input_names: ClassVar[tuple[str, ...]] = ("F1",)
    input_units: ClassVar[tuple[str, ...]] = ("N",)
    num_constraints: ClassVar[int] = 1
    controlled: ClassVar[tuple[int, ...]] = (1,)
    param_names: ClassVar[tuple[str, ...]] = (
        "m1",
        "m2",
        "L",
        "g",
        "viscous",
        "coulomb",
        "coulomb_smoothing",
    )
    kernels: ClassVar[ModelKernels] = CARTPOLE_KERNELS
    default_gains: ClassVar[tuple] = ((8.0, 0.8, 0.8), (20.0, 4.0, 4.0))  # the paper's

    def __init__(
        self,
        m1: float = 1.0,  # [kg]
        m2: float = 1.0,  # [kg]
        L: float = 1.0,  # [m]
        g: float = 9.81,  # [m/s^2]
        viscous: float = 0.0,  # [N s/m]
        coulomb: float = 0.0,  # [N]
        coulomb_smoothing: float = 1e-3,  # [m/s]
        *,
        prefix: str = "model",
    ) -> None:
        values = [
            in_range(f"{prefix}.m1", m1, *MASS_RANGE),
            in_range(f"{prefix}.m2", m2, *MASS_RANGE),
            in_range(f"{prefix}.L", L, *LENGTH_RANGE),
            in_range(f"{prefix}.g", g, *GRAVITY_RANGE),
            in_range(f"{prefix}.viscous", viscous, *VISCOUS_RANGE),
            in_range(f"{prefix}.coulomb", coulomb, *COULOMB_RANGE),
            in_range(f"{prefix}.coulomb_smoothing", coulomb_smoothing, *SMOOTHING_RANGE),
        ]
        self.params = np.array(values, dtype=np.float64)
        self.params.setflags(write=False)
        self.mass_matrix = np.diag([values[_M1], values[_M2], values[_M2]])
        self.mass_matrix.setflags(write=False)

    @property
    def m1(self) -> float:
        return float(self.params[_M1])

    @property
    def m2(self) -> float:
        return float(self.params[_M2])

    @property
    def L(self) -> float:  # noqa: N802 - the paper's symbol
        return float(self.params[_L])

    @property
    def g(self) -> float:
        return float(self.params[_G])

    def replace(self, **changes: float) -> CartPoleModel:
        """A copy with some parameters changed, e.g. ``model.replace(m2=1.3)``."""
        values = self.as_dict()
        unknown = set(changes) - set(values)
        if unknown:
            raise ValueError(f"unknown cart-pole parameter(s) {sorted(unknown)}; allowed: {list(values)}")
        values.update(changes)
        return CartPoleModel(**values)

    #: Named quantities derived from q, for tables and figures (see :meth:`derived`).
    derived_names: ClassVar[tuple[str, ...]] = ("psi",)
    derived_units: ClassVar[tuple[str, ...]] = ("rad",)

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """{"psi": rope angle [rad]} for q of shape (..., 3)."""
        return {"psi": self.psi(q)}

    def analytical_reference(self, trajectory, t: np.ndarray, **kwargs) -> ReferenceTrajectory:
        """The exact minimal-coordinate inverse dynamics at times t (see "The analytical
        reference" below; ``kwargs`` go to :func:`solve_reference`)."""
        return solve_reference(self, trajectory, t, **kwargs)

    def paper_epsilon_reference(self, trajectory, t: np.ndarray) -> dict[str, np.ndarray]:
        """The paper's ε-regularised reference (for figures); cached per (model, trajectory, t)."""
        key = (tuple(self.params), trajectory, float(t[0]), float(t[-1]), t.size)
        if key not in _EPS_CACHE:
            _EPS_CACHE[key] = epsilon_reference(self, trajectory, t)
        return _EPS_CACHE[key]

    @staticmethod
    def psi(q: np.ndarray) -> np.ndarray:
        """Rope angle ψ [rad] from the vertical (positive when the payload is ahead of the cart):
        x2 = x1 + L sin ψ, z2 = −L cos ψ. ``q``: (..., 3) -> (...)."""
        q = np.asarray(q, dtype=np.float64)
        return np.arctan2(q[..., 1] - q[..., 0], -q[..., 2])

    def state_from_minimal(
        self, x1: np.ndarray, psi: np.ndarray, x1dot: np.ndarray, psidot: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Natural coordinates (q, q̇), each (..., 3), from minimal ones (x1, ψ) and rates."""
        L = self.L
        s, c = np.sin(psi), np.cos(psi)
        q = np.stack([x1, x1 + L * s, -L * c], axis=-1)
        qd = np.stack([x1dot, x1dot + L * c * psidot, L * s * psidot], axis=-1)
        return q, qd


# ------------------------------------------------------------------ the analytical reference
# Analytical (minimal-coordinate) inverse dynamics of the cart-pole: eqs. (26)-(28).
#
# With minimal coordinates x1, ψ (x2 = x1 + L sin ψ, z2 = −L cos ψ):
#
#     (m1 + m2) ẍ1 + L m2 cos ψ ψ̈ − L m2 sin ψ ψ̇² = F1         eq. (26)
#     cos ψ ẍ1 + L ψ̈ + g sin ψ = 0                              eq. (27)
#     x1 + L sin ψ − x2ᵈ = 0                                     eq. (28)
#
# Eliminating x1 with (28), eq. (27) becomes sin ψ (g + z̈2) + cos ψ ẍ2ᵈ = 0, i.e. the rope points
# along the payload's acceleration minus gravity:
#
#     tan ψ = −ẍ2ᵈ / (g + z̈2),    z2 = −L cos ψ.                                         (*)
#
# As an ODE in ψ this is singular where ψ = 0 (the coefficient of ψ̈ is L sin²ψ) and has a fast
# pendulum mode of frequency ≈ √(g/L)/|ψ| (docs/paper_notes.md note 7). Two solutions are provided:
#
# * :func:`solve_reference` — the **exact, oscillation-free** solution used for scoring. It iterates
#   (*) as a fixed point, ψ₀ = −atan(ẍ2ᵈ/g), ψ_{j+1} = −atan(ẍ2ᵈ/(g + z̈2[ψ_j])), pointwise in time
#   with Taylor-mode differentiation (``ctc_gym._jets``): each iterate is a smooth function of t
#   whose derivatives are exact, so nothing resonates with the fast mode and nothing divides by
#   zero at ψ = 0. The series is asymptotic: its terms shrink like (L ψ² k²/g)^j for a move of
#   steepness k, then grow again; the iterate with the smallest residual of eq. (27) is kept, and
#   if that residual exceeds ``residual_tol`` the trajectory is refused with a ``ValueError`` (too
#   fast a move has no unique oscillation-free solution: docs/paper_notes.md, "The analytical reference").
# * :func:`epsilon_reference` — the paper's own method: integrate eq. (27) for x1 with the
#   coefficient c1 = cos ψ − 1/cos ψ of ẍ1 replaced by sign(c1)·max(|c1|, ε) (note 1),
#   from rest, and low-pass the resulting F1 with a zero-phase filter ("F1an.s"). For figures.

#: Default acceptance bound on the residual of eq. (27) [m/s²] (refuse the trajectory above it).
RESIDUAL_TOL = 1e-6
#: Taylor order of x2ᵈ used by the fixed-point iteration; allows (ORDER − 6) / 2 iterations.
JET_ORDER = 26


@njit(cache=True)
def _fixed_point(x2c, L, g, n_iter):
    """ψ iterates at each instant from x2ᵈ Taylor coefficients x2c (N, K0 + 1).

    Returns psi (n_iter + 1, N, 5) — orders 0..4 of each iterate, NaN where not available — and
    the residual of eq. (27) of each iterate, (n_iter + 1, N).
    """
    npts, k1 = x2c.shape
    k0 = k1 - 1
    psis = np.full((n_iter + 1, npts, 5), np.nan)
    res = np.full((n_iter + 1, npts), np.nan)
    for i in range(npts):
        a = jderiv2(x2c[i], k0 - 2)  # ẍ2ᵈ
        order = k0 - 2
        ratio = -a / g
        psi = jatan(ratio, order)
        for j in range(n_iter + 1):
            for r in range(min(5, order + 1)):
                psis[j, i, r] = psi[r]
            s, c = jsincos(psi[:3], 2)
            x1dd = a[0] - L * 2.0 * s[2]
            res[j, i] = c[0] * x1dd + L * 2.0 * psi[2] + g * s[0]
            if j == n_iter:
                break
            s, c = jsincos(psi, order)
            zdd = jderiv2(-L * c, order - 2)
            zdd[0] += g
            ratio = -jdiv(a[: order - 1], zdd, order - 2)
            order -= 2
            psi = jatan(ratio, order)
    return psis, res


def _check_inputs(model: CartPoleModel, trajectory: ArctanTrajectory) -> None:
    if not isinstance(model, CartPoleModel):
        raise ValueError(f"model must be a CartPoleModel; got {type(model).__name__}")
    if not isinstance(trajectory, ArctanTrajectory):
        raise ValueError(f"trajectory must be an ArctanTrajectory; got {type(trajectory).__name__}")


def solve_reference(
    model: CartPoleModel,
    trajectory: ArctanTrajectory,
    t: np.ndarray,
    residual_tol: float = RESIDUAL_TOL,
    midpoints: bool = True,
) -> ReferenceTrajectory:
    """The exact, oscillation-free inverse dynamics at times ``t`` (N,) [s].

    Raises ``ValueError`` if no iterate reaches ``residual_tol`` [m/s²] on eq. (27) (checked on the
    samples and, with ``midpoints``, on the midpoints between them — off the grid), naming the
    trajectory and the residual reached.
    """
    _check_inputs(model, trajectory)
    residual_tol = positive("residual_tol", residual_tol)
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError("t must be a non-empty array of finite times")
    L, g = model.L, model.g
    mid = 0.5 * (t[1:] + t[:-1]) if (t.size > 1 and midpoints) else t[:0]
    t_all = np.concatenate([t, mid])
    x2c = np.ascontiguousarray(trajectory.taylor(t_all, JET_ORDER).T)
    n_iter = (JET_ORDER - 6) // 2
    psis, res = _fixed_point(x2c, L, g, n_iter)
    worst = np.max(np.abs(res), axis=1)
    worst = np.where(np.isfinite(worst), worst, np.inf)
    j = int(np.argmin(worst))
    if not worst[j] <= residual_tol:
        moves = ", ".join(
            f"(distance={m.distance:g} m, steepness={m.steepness:g} 1/s, center={m.center:g} s)"
            for m in trajectory.moves
        )
        raise ValueError(
            f"trajectory: no oscillation-free analytical reference for moves [{moves}] with "
            f"L={L:g} m: the best residual of eq. (27) is {worst[j]:.3g} m/s^2 > residual_tol "
            f"{residual_tol:g}. The move is too fast for this rope; use a smaller steepness or "
            f"distance."
        )
    n = t.size
    ps = psis[j, :n]
    psi, dpsi, ddpsi = ps[:, 0], ps[:, 1], 2.0 * ps[:, 2]
    xd = trajectory(t, 2)
    s, c = np.sin(psi), np.cos(psi)
    x1 = xd[0] - L * s
    x1d = xd[1] - L * c * dpsi
    x1dd = xd[2] - L * (c * ddpsi - s * dpsi**2)
    z2 = -L * c
    z2d = L * s * dpsi
    z2dd = L * (c * dpsi**2 + s * ddpsi)
    m1, m2 = model.m1, model.m2
    force = (m1 + m2) * x1dd + L * m2 * c * ddpsi - L * m2 * s * dpsi**2  # eq. (26)
    lam = m2 * (z2dd + g) / (L * c)  # payload's vertical equation: m2 z̈2 + z2 λ = −m2 g
    return ReferenceTrajectory(
        t=t,
        q=np.stack([x1, xd[0], z2], axis=1),
        qdot=np.stack([x1d, xd[1], z2d], axis=1),
        qddot=np.stack([x1dd, xd[2], z2dd], axis=1),
        force=force,
        lam=lam,
        residual=float(worst[j]),
        iterations=j,
        coordinate_names=model.coordinate_names,
        derived={"psi": Derived(psi, dpsi, ddpsi)},
    )


def epsilon_reference(
    model: CartPoleModel,
    trajectory: ArctanTrajectory,
    t: np.ndarray,
    eps: float = 1e-3,
    cutoff_hz: float = 3.0,
) -> dict[str, np.ndarray]:
    """The paper's ε-regularised semi-analytical solution, sampled at the uniform times ``t``.

    Integrates eq. (27) for x1 with ψ = asin((x2ᵈ − x1)/L) and c̃1 = sign(c1)·max(|c1|, ε),
    starting from rest (x1 = x2ᵈ(0), ẋ1 = 0), takes F1 from eq. (26), and filters it with a 4th
    order Butterworth low-pass of ``cutoff_hz`` applied forwards and backwards (zero phase).

    Returns a dict with ``t``, ``x1``, ``psi``, ``force`` ("F1an", raw) and ``force_filtered``
    ("F1an.s").
    """
    from scipy.integrate import solve_ivp
    from scipy.signal import butter, filtfilt

    _check_inputs(model, trajectory)
    eps = positive("eps", eps)
    cutoff_hz = positive("cutoff_hz", cutoff_hz)
    t = np.asarray(t, dtype=np.float64)
    L, g, m1, m2 = model.L, model.g, model.m1, model.m2

    def psi_of(x1, xd):
        return np.arcsin(np.clip((xd[0] - x1) / L, -1.0, 1.0))

    def x1_accel(tt, x1, v1):
        xd = trajectory(tt, 2)
        psi = psi_of(x1, xd)
        cp, sp = math.cos(psi), math.sin(psi)
        dpsi = (xd[1] - v1) / (L * cp)
        c1 = cp - 1.0 / cp
        c1t = math.copysign(max(abs(c1), eps), c1) if c1 != 0.0 else -eps
        return -(xd[2] / cp + L * sp / cp * dpsi**2 + g * sp) / c1t

    def rhs(tt, y):
        return [y[1], x1_accel(tt, y[0], y[1])]

    x0 = float(trajectory(t[0], 0)[0])
    sol = solve_ivp(rhs, (t[0], t[-1]), [x0, 0.0], t_eval=t, method="DOP853", rtol=1e-9, atol=1e-12)
    x1, v1 = sol.y
    xd = trajectory(t, 2)
    psi = psi_of(x1, xd)
    cp, sp = np.cos(psi), np.sin(psi)
    dpsi = (xd[1] - v1) / (L * cp)
    a1 = np.array([x1_accel(tt, a, b) for tt, a, b in zip(t, x1, v1)])
    # ψ̈ from differentiating sin ψ = (x2ᵈ − x1)/L twice.
    ddpsi = ((xd[2] - a1) / L + sp * dpsi**2) / cp
    force = (m1 + m2) * a1 + L * m2 * cp * ddpsi - L * m2 * sp * dpsi**2
    fs = 1.0 / float(t[1] - t[0])
    b, a = butter(4, cutoff_hz / (0.5 * fs))
    return {"t": t, "x1": x1, "psi": psi, "force": force, "force_filtered": filtfilt(b, a, force)}


# ------------------------------------------------------------------ the task, for the registry
def _scene(q: np.ndarray, desired: np.ndarray, applied: np.ndarray) -> RenderScene:
    """Cart on its rail, rope, payload, the desired payload position and the cart force."""
    x1, x2, z2 = (float(v) for v in q)
    xd = float(desired[0])
    L = math.hypot(x2 - x1, z2)
    return RenderScene(
        bodies=((x1, 0.0, 0.33, 0.14),),
        masses=((x2, z2),),
        links=(((x1, 0.0), (x2, z2)),),
        targets=((xd, -L),),
        arrows=((x1, 0.14, float(applied[0])),),
        rail=0.0,
        center=0.5 * (x1 + xd),
        label=f"x2 - x2d = {1e3 * (x2 - xd):+.1f} mm",
    )


SYSTEM = register(
    System(
        name="cartpole",
        stem="CartPole",
        model=CartPoleModel,
        title="The paper's cart with a hanging payload (a crane's smallest model)",
        description=(
            "The cart-pole of Zelei et al., *Computed torque control of under-actuated dynamical "
            "systems modeled by natural coordinates*: a cart (mass m1, position x1) on a horizontal "
            "track, with a payload (mass m2) **hanging** below it on a rigid rope of length L. The "
            "state is kept in natural coordinates q = [x1, x2, z2] (cart position, payload x and z; "
            "z up, the payload hangs at z2 ≈ −L). One input, the cart force F1; two degrees of "
            "freedom. The task: move the **payload** along a prescribed path x2ᵈ(t) (an arctan "
            "move, by default 1 m centred at t = 6 s) while only the cart is pushed."
        ),
        outputs=(Quantity("x2", "m", 0.01, "x2", "payload position"),),
        derived=(Quantity("psi", "rad", 0.05, "ψ", "rope angle from the vertical", (-math.pi, math.pi)),),
        friction={"viscous": "viscous", "coulomb": "coulomb", "smoothing": "coulomb_smoothing"},
        figure="Fig. 1(c) and Section 4 (the case study)",
        cases=("paper", "paper_saturated"),
        versions=("v0", "v1"),
        scene=_scene,
        param_units=("kg", "kg", "m", "m/s^2", "N s/m", "N", "m/s"),
        # the paper's score: the payload's error in mm (its results and the shipped agents use it)
        score="rms_x2_error_mm",
        # the names of ctc-gym 0.2.0 and before, kept for the v0/v1 ids' users
        aliases={"reward_psi": "reward_swing", "output_off_path": "payload_off_path"},
    )
)
