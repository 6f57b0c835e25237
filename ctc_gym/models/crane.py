"""A second system through the same formalism: the hoisting gantry crane (two inputs).

Coordinates ``q = [x1, x2, z2, ℓ]`` (m): cart position, payload x and z (z up), rope length, wound
by a winch of reflected inertia m_w = J/r². One geometric constraint, the rope:

    φ(q) = ½[(x2 − x1)² + z2² − ℓ²] = 0,   Φ_q = [x1 − x2, x2 − x1, z2, −ℓ]
    M = diag(m1, m2, m2, m_w),   Q = [−c ẋ1 − F_c tanh(ẋ1/v_c), 0, −m2 g, 0],
    H = [[1, 0], [0, 0], [0, 0], [0, 1]],  u = [F1 (cart), F2 (winch, along ℓ)]

The winch's own gravity is not modelled (a drum turning about a horizontal axis does no work
against gravity), so Q has no ℓ entry. Two inputs, three degrees of freedom: under-actuated by
one. Servo constraints x2 = x2ᵈ(t), z2 = z2ᵈ(t): q_c = [x2, z2], q_u = [x1, ℓ].

The system is differentially flat with the payload position as flat output: the rope points
along the payload's acceleration minus gravity, so x1, ℓ, λ and both forces follow algebraically
from x2ᵈ, z2ᵈ and their derivatives up to 4th order (:func:`flat_reference`).
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from numba import njit

from .._jets import jdiv, jmul, jsqrt
from .._validation import in_range
from .base import (
    COULOMB_RANGE,
    GRAVITY_RANGE,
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

_M1, _M2, _MW, _G, _VISC, _COUL, _VEPS = range(7)


@njit(cache=True)
def _phi(q, p, out):
    dx = q[1] - q[0]
    out[0] = 0.5 * (dx * dx + q[2] * q[2] - q[3] * q[3])


@njit(cache=True)
def _phi_q(q, p, out):
    out[0, 0] = q[0] - q[1]
    out[0, 1] = q[1] - q[0]
    out[0, 2] = q[2]
    out[0, 3] = -q[3]


@njit(cache=True)
def _gamma(q, v, p, out):
    dv = v[1] - v[0]
    out[0] = dv * dv + v[2] * v[2] - v[3] * v[3]


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    # ∂(Φ_qᵀλ)/∂q = λ Φ_qq, Φ_qq = [[1, −1, 0, 0], [−1, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, −1]]
    a = lam[0]
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0
    out[0, 0] = a
    out[0, 1] = -a
    out[1, 0] = -a
    out[1, 1] = a
    out[2, 2] = a
    out[3, 3] = -a


@njit(cache=True)
def _gen_force(q, v, p, out):
    out[0] = -p[_VISC] * v[0]
    if p[_COUL] != 0.0:  # tanh costs as much as the rest of the model; skipped without friction
        out[0] -= p[_COUL] * math.tanh(v[0] / p[_VEPS])
    out[1] = 0.0
    out[2] = -p[_M2] * p[_G]
    out[3] = 0.0


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    for i in range(4):
        for j in range(4):
            dq[i, j] = 0.0
            dv[i, j] = 0.0
    dv[0, 0] = -p[_VISC]
    if p[_COUL] != 0.0:
        th = math.tanh(v[0] / p[_VEPS])
        dv[0, 0] -= p[_COUL] * (1.0 - th * th) / p[_VEPS]


@njit(cache=True)
def _input_matrix(q, p, out):
    for i in range(4):
        for j in range(2):
            out[i, j] = 0.0
    out[0, 0] = 1.0
    out[3, 1] = 1.0


@njit(cache=True)
def _derived(q, p, out):
    out[0] = math.atan2(q[1] - q[0], -q[2])  # rope angle θ from the vertical


CRANE_KERNELS = ModelKernels(
    phi=_phi,
    phi_q=_phi_q,
    gamma=_gamma,
    contraction=_contraction,
    gen_force=_gen_force,
    gen_force_jac=_gen_force_jac,
    input_matrix=_input_matrix,
    derived=_derived,
)


class CraneHoistModel(NatCoordModel):
    """Gantry crane with a hoisting winch (see the module docstring).

    Args:
        m1: cart mass [kg], > 0.   m2: payload mass [kg], > 0.
        m_w: reflected winch inertia J/r² [kg], > 0.   g: gravity [m/s²], > 0.
        viscous, coulomb, coulomb_smoothing: cart friction as in the cart-pole (zero by default).
    """

    name: ClassVar[str] = "crane_hoist"
    coordinate_names: ClassVar[tuple[str, ...]] = ("x1", "x2", "z2", "l")
    coordinate_units: ClassVar[tuple[str, ...]] = ("m", "m", "m", "m")
    input_names: ClassVar[tuple[str, ...]] = ("F1", "F2")
    input_units: ClassVar[tuple[str, ...]] = ("N", "N")
    num_constraints: ClassVar[int] = 1
    controlled: ClassVar[tuple[int, ...]] = (1, 2)
    param_names: ClassVar[tuple[str, ...]] = (
        "m1",
        "m2",
        "m_w",
        "g",
        "viscous",
        "coulomb",
        "coulomb_smoothing",
    )
    derived_names: ClassVar[tuple[str, ...]] = ("theta",)
    derived_units: ClassVar[tuple[str, ...]] = ("rad",)
    kernels: ClassVar[ModelKernels] = CRANE_KERNELS
    # The paper's gains per coordinate; the winch coordinate ℓ (actuated, like x1) gets the cart's.
    default_gains: ClassVar[tuple] = ((8.0, 0.8, 0.8, 8.0), (20.0, 4.0, 4.0, 20.0))
    default_force_scale: ClassVar[float] = 20.0  # F2 holds the payload's weight (≈ 9.8 N)

    def __init__(
        self,
        m1: float = 1.0,  # [kg]
        m2: float = 1.0,  # [kg]
        m_w: float = 0.1,  # [kg]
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
            in_range(f"{prefix}.m_w", m_w, *MASS_RANGE),
            in_range(f"{prefix}.g", g, *GRAVITY_RANGE),
            in_range(f"{prefix}.viscous", viscous, *VISCOUS_RANGE),
            in_range(f"{prefix}.coulomb", coulomb, *COULOMB_RANGE),
            in_range(f"{prefix}.coulomb_smoothing", coulomb_smoothing, *SMOOTHING_RANGE),
        ]
        self.params = np.array(values, dtype=np.float64)
        self.params.setflags(write=False)
        self.mass_matrix = np.diag([values[_M1], values[_M2], values[_M2], values[_MW]])
        self.mass_matrix.setflags(write=False)

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        q = np.asarray(q, dtype=np.float64)
        return {"theta": np.arctan2(q[..., 1] - q[..., 0], -q[..., 2])}

    @staticmethod
    def trajectory_from_dict(data: dict):
        """A :class:`~ctc_gym.trajectory.PathTrajectory` of x2 and z2; {} gives DEFAULT_PATH."""
        from ..trajectory import PathTrajectory

        return PathTrajectory.from_dict(data or DEFAULT_PATH, ("x2", "z2"))

    def analytical_reference(self, trajectory, t: np.ndarray, **kwargs):
        """The flatness-based exact inverse dynamics at times ``t`` (see :func:`flat_reference`)."""
        return flat_reference(self, trajectory, t, **kwargs)


#: The default task: lift the payload 0.5 m, traverse 1.5 m, lower it again (15 s).
DEFAULT_PATH = {
    "duration": 15.0,
    "x2": {"x0": 0.0, "moves": [{"distance": 1.5, "steepness": 1.0, "center": 7.0}]},
    "z2": {
        "x0": -1.5,
        "moves": [
            {"distance": 0.5, "steepness": 1.5, "center": 3.0},
            {"distance": -0.5, "steepness": 1.5, "center": 11.0},
        ],
    },
}

#: Rope lengths the reference accepts [m] (the crane's working range).
ROPE_RANGE = (0.5, 2.0)


#: Largest accepted residual of the reference's equations of motion, relative to 1 + max |u| [N].
RESIDUAL_RTOL = 1e-8


def _flat_jets(tay: np.ndarray, g: float, m2: float, K: int, out: np.ndarray) -> None:
    """x1, ℓ, λ and their first two time derivatives (``out`` (N, 3, 3)) at each instant, from the
    Taylor coefficients ``tay`` (K + 3, 2, N) of (x2ᵈ, z2ᵈ), by jet arithmetic."""
    for i in range(tay.shape[2]):
        x2 = tay[:, 0, i].copy()
        z2 = tay[:, 1, i].copy()
        x2dd = np.array([(k + 2) * (k + 1) * x2[k + 2] for k in range(K + 1)])
        z2dd = np.array([(k + 2) * (k + 1) * z2[k + 2] for k in range(K + 1)])
        den = z2dd.copy()
        den[0] += g
        ratio = jdiv(x2dd, den, K)
        x1 = x2[: K + 1] - jmul(z2[: K + 1], ratio, K)
        dx = x1 - x2[: K + 1]
        ell = jsqrt(jmul(dx, dx, K) + jmul(z2[: K + 1], z2[: K + 1], K), K)
        lam = -m2 * jdiv(den, z2[: K + 1], K)
        for r, jet in enumerate((x1, ell, lam)):
            out[i, r] = (jet[0], jet[1], 2.0 * jet[2])


def flat_reference(model: CraneHoistModel, trajectory, t: np.ndarray, midpoints: bool = True):
    """Exact inverse dynamics from the flat output (x2ᵈ, z2ᵈ), pointwise in time by Taylor-mode
    differentiation: x1 = x2 − z2 ẍ2/(z̈2 + g), ℓ = √((x1 − x2)² + z2²), λ = −m2 (z̈2 + g)/z2,
    F1 = m1 ẍ1 + (x1 − x2) λ − Q1(ẋ1), F2 = m_w ℓ̈ − ℓ λ.

    Raises ``ValueError`` if the path needs the payload to fall faster than g (z̈2 + g ≤ 0), to
    be above the cart (z2 ≥ 0) or a rope outside ``ROPE_RANGE``, or if the result is not finite or
    misses its equations of motion by more than ``RESIDUAL_RTOL`` (a path too steep).
    ``midpoints`` is accepted for interface compatibility (the solution is algebraic: there is no
    iteration to check).
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    K = 4
    with np.errstate(all="ignore"):  # a path too steep overflows: refused below
        xd = trajectory(t, 2)  # (3, 2, N)
        tay = trajectory.taylor(t, K + 2)  # (K + 3, 2, N)
    if not (np.all(np.isfinite(xd)) and np.all(np.isfinite(tay))):
        raise ValueError("trajectory: the path is too steep (its derivatives are not finite)")
    z_top = float(np.max(xd[0, 1])) if t.size else -1.0
    if not z_top < 0:  # checked first: the formulas divide by z2
        raise ValueError(f"trajectory: z2 must stay below the cart (z2 < 0); max z2 = {z_top:.3g} m")
    N = t.size
    g = model.param("g")
    m1, m2, mw = (model.param(k) for k in ("m1", "m2", "m_w"))
    out = np.empty((N, 3, 3))  # [x1, l, lam] x [value, d/dt, d2/dt2]
    with np.errstate(all="ignore"):  # a path too steep gives inf/NaN here: refused below
        _flat_jets(tay, g, m2, K, out)
    zdd_min = float(np.min(2.0 * tay[2, 1] + g)) if N else np.inf  # z2'' + g (Taylor c2 = z2''/2)
    if not zdd_min > 0:
        raise ValueError(
            "trajectory: the payload would have to fall faster than gravity "
            f"(min z2'' + g = {zdd_min:.3g} m/s^2); slow the lowering move down"
        )
    if not np.all(np.isfinite(out)):
        raise ValueError("trajectory: the path is too steep for the crane (its reference is not finite)")
    lo, hi = ROPE_RANGE
    ell = out[:, 1, 0]
    if ell.min() < lo or ell.max() > hi:
        raise ValueError(
            f"trajectory: rope length {ell.min():.3g}..{ell.max():.3g} m leaves the "
            f"crane's range [{lo}, {hi}] m"
        )
    x1, v1, a1 = out[:, 0, 0], out[:, 0, 1], out[:, 0, 2]
    ell, vl, al = out[:, 1, 0], out[:, 1, 1], out[:, 1, 2]
    lam = out[:, 2, 0]
    q = np.stack([x1, xd[0, 0], xd[0, 1], ell], axis=1)
    qd = np.stack([v1, xd[1, 0], xd[1, 1], vl], axis=1)
    qdd = np.stack([a1, xd[2, 0], xd[2, 1], al], axis=1)
    friction = np.array([model.gen_force(q[k], qd[k])[0] for k in range(N)])
    F1 = m1 * a1 + (x1 - xd[0, 0]) * lam - friction
    F2 = mw * al - ell * lam
    # Residual of the equations of motion (5): M q̈ + Φ_qᵀλ − Q − H u, and of φ(q) = 0.
    phiq = model.phi_q(q)[:, 0, :]
    Q = np.array([model.gen_force(q[k], qd[k]) for k in range(N)])
    u = np.stack([F1, F2], axis=1)
    res = qdd @ model.mass_matrix + phiq * lam[:, None] - Q - u @ model.input_matrix(q[0]).T
    residual = float(max(np.max(np.abs(res)), np.max(np.abs(model.phi(q))))) if N else 0.0
    scale = 1.0 + float(np.max(np.abs(u))) if N else 1.0
    if not residual <= RESIDUAL_RTOL * scale:  # also catches NaN
        raise ValueError(
            f"trajectory: the crane's reference does not satisfy its equations of motion "
            f"(residual {residual:.3g}); the path is too steep"
        )
    # rope angle θ = atan2(a, b), a = x2 − x1, b = −z2, and its exact derivatives
    a, ad, add = xd[0, 0] - x1, xd[1, 0] - v1, xd[2, 0] - a1
    b, bd, bdd = -xd[0, 1], -xd[1, 1], -xd[2, 1]
    r2 = a * a + b * b
    num = ad * b - a * bd
    theta = np.arctan2(a, b)
    theta_d = num / r2
    theta_dd = ((add * b - a * bdd) * r2 - num * 2.0 * (a * ad + b * bd)) / (r2 * r2)
    return ReferenceTrajectory(
        t=t,
        q=q,
        qdot=qd,
        qddot=qdd,
        force=u,
        lam=lam,
        residual=residual,
        iterations=0,
        coordinate_names=model.coordinate_names,
        derived={"theta": Derived(theta, theta_d, theta_dd)},
    )


# ------------------------------------------------------------------ the task, for the registry
def _scene(q: np.ndarray, desired: np.ndarray, applied: np.ndarray) -> RenderScene:
    """Cart on its rail, rope, payload, the desired payload position and the cart force."""
    x1, x2, z2, ell = (float(v) for v in q)
    return RenderScene(
        bodies=((x1, 0.0, 0.33, 0.14),),
        masses=((x2, z2),),
        links=(((x1, 0.0), (x2, z2)),),
        targets=((float(desired[0]), float(desired[1])),),
        arrows=((x1, 0.14, float(applied[0])),),
        rail=0.0,
        center=0.5 * (x1 + float(desired[0])),
        label=f"rope {ell:.3f} m   F2 = {float(applied[1]):+.2f} N",
    )


SYSTEM = register(
    System(
        name="crane_hoist",
        stem="CraneHoist",
        model=CraneHoistModel,
        title="A gantry crane that also winds its rope (two inputs)",
        description=(
            "A gantry crane that also winds its rope: cart x1 pushed by F1, payload (x2, z2) on a "
            "rope of length ℓ wound by a winch (reflected inertia m_w) with force F2 along the "
            "rope. Natural coordinates q = [x1, x2, z2, ℓ], one constraint, two inputs, three "
            "degrees of freedom. The task: the payload follows a planar path (x2ᵈ(t), z2ᵈ(t)), by "
            "default lift 0.5 m, traverse 1.5 m, lower; the exact reference is flatness-based. "
            "Paths the reference refuses (the payload falling faster than g, a rope outside "
            "0.5–2 m) raise at construction."
        ),
        outputs=(
            Quantity("x2", "m", 0.01, "x2", "payload x"),
            Quantity("z2", "m", 0.01, "z2", "payload z"),
        ),
        derived=(Quantity("theta", "rad", 0.05, "θ", "rope angle from the vertical", (-math.pi, math.pi)),),
        friction={"viscous": "viscous", "coulomb": "coulomb", "smoothing": "coulomb_smoothing"},
        figure="Fig. 1(c), with a hoist",
        cases=("crane_hoist",),
        versions=("v0", "v1"),
        history=(
            "The old names of ctc-gym 0.2.0 and before (no aliases kept): the reward term was "
            '`reward_swing`, the tracking termination `"payload_off_path"`.',
        ),
        scene=_scene,
        param_units=("kg", "kg", "kg", "m/s^2", "N s/m", "N", "m/s"),
    )
)
