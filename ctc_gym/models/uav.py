"""An unmanned air vehicle (paper Fig. 1(a)): a planar quadrotor in natural coordinates (two inputs).

A rigid body of mass m and inertia J about its centre G moves in the vertical x–z plane (z up,
gravity −g e_z). It carries two rotors on an arm through G: rotor 2 at the point B and rotor 1 at
the opposite point A = 2G − B, each at the distance d from G.

Coordinates ``q = [xG, zG, xB, zB]`` (m): the centre G and the rotor point B. One geometric
constraint, the arm length (r = B − G):

    φ(q) = ½(|B − G|² − d²) = 0,     Φ_q = [G − B, B − G] = [xG − xB, zG − zB, xB − xG, zB − zG]
    Φ̇_q q̇ = |Ḃ − Ġ|²

Pitch θ (rad) is the angle of the arm r from the +x axis towards +z: r = d (cos θ, sin θ), so
θ > 0 when B is above G (``derived``: θ = atan2(zB − zG, xB − xG)).

Mass matrix. On the constraint ṙ = θ̇ R90 r, so J θ̇² = J |Ḃ − Ġ|²/d² and, with b = J/d²,

    T = ½ m |Ġ|² + ½ J θ̇² = ½ q̇ᵀ M q̇,     M = [[(m + b) I₂, −b I₂], [−b I₂, b I₂]]   (constant)

Applied forces. Gravity acts at G: Q = [0, −m g, 0, 0] (no velocity dependence, ∂Q/∂q = ∂Q/∂q̇ = 0).
Inputs u = [T1, T2] (N): the thrusts of the rotors at A and at B, both along the arm's normal

    n(q) = R90 (B − G)/d = (−(zB − zG), xB − xG)/d = (−sin θ, cos θ),   R90 = [[0, −1], [1, 0]],

i.e. the arm turned +90°: "up" when the body is level with B to the right of G. A thrust is
positive when it pushes along n (a rotor's physical range is T ∈ [0, T_max]). From the virtual
work δW = T1 n·δA + T2 n·δB with δA = 2δG − δB:

    δW = (2 T1 n)·δG + (T2 − T1) n·δB,    H(q) = [[2n, 0], [−n, n]]  (4 x 2; rows xG, zG, xB, zB)

H depends on q (linearly), so the controller's contraction term is
∂(Φ_qᵀλ − H u)/∂q = λ [[I, −I], [−I, I]] − (1/d) [[−2T1 R90, 2T1 R90], [−(T2 − T1) R90, (T2 − T1) R90]].

Summing the G and B rows of M q̈ + Φ_qᵀλ = Q + H u gives m G̈ = (T1 + T2) n − m g e_z; the B rows
dotted with n give the moment balance J θ̈ = d (T2 − T1) (more thrust at B than at A raises
θ); the B rows dotted with r give λ = b θ̇² [N/m].

Servo constraints: G follows (xGᵈ(t), zGᵈ(t)): q_c = [xG, zG] (indices 0, 1), q_u = [xB, zB].
The pitch is the internal motion. The system is differentially flat with G as flat output: the
total thrust vector (T1 + T2) n = m (G̈ + g e_z) fixes θ and T1 + T2, the moment balance fixes
T2 − T1 from θ̈, which needs G's 4th derivatives (:func:`flat_reference`). The reference is
singular where G̈ + g e_z = 0 (zero total thrust: free fall leaves the pitch undetermined).

Thrust bounds: each rotor delivers T ∈ [0, T_max] (``THRUST_RANGE``), an asymmetric bound. The
plant's ``force_limit`` clips symmetrically to ±F_max only; use it unbounded (or symmetric, which
then does not model the rotors) until the plant accepts lower and upper bounds.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from numba import njit

from .._validation import in_range
from .base import (
    GRAVITY_RANGE,
    MASS_RANGE,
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
_MASS, _J, _D, _G = range(4)

#: Accepted moments of inertia about G [kg m^2] (a 1 g micro-drone to a 100 kg octocopter frame).
INERTIA_RANGE = (1e-8, 1e2)
#: Accepted arm lengths d (rotor to centre) [m].
ARM_RANGE = (5e-3, 5.0)
#: Thrust range of one rotor of the default (Crazyflie-class) vehicle [N]: [0, T_max].
THRUST_RANGE = (0.0, 0.2967)


@njit(cache=True)
def _phi(q, p, out):
    rx = q[2] - q[0]
    rz = q[3] - q[1]
    out[0] = 0.5 * (rx * rx + rz * rz - p[_D] * p[_D])


@njit(cache=True)
def _phi_q(q, p, out):
    rx = q[2] - q[0]
    rz = q[3] - q[1]
    out[0, 0] = -rx
    out[0, 1] = -rz
    out[0, 2] = rx
    out[0, 3] = rz


@njit(cache=True)
def _gamma(q, v, p, out):
    wx = v[2] - v[0]
    wz = v[3] - v[1]
    out[0] = wx * wx + wz * wz


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    # λ Φ_qq − ∂(H u)/∂q. H u = [2 T1 n; (T2 − T1) n] with n = R90 (B − G)/d, so
    # ∂n/∂G = −R90/d and ∂n/∂B = R90/d, R90 = [[0, −1], [1, 0]].
    a = lam[0]
    c1 = 2.0 * u[0] / p[_D]  # G rows
    c2 = (u[1] - u[0]) / p[_D]  # B rows
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0
    for k in range(2):  # λ [[I, −I], [−I, I]]
        out[k, k] = a
        out[k, k + 2] = -a
        out[k + 2, k] = -a
        out[k + 2, k + 2] = a
    # − c ∂n/∂G = + c R90,  − c ∂n/∂B = − c R90;  R90 has (0, 1) = −1 and (1, 0) = +1
    for r, c in ((0, c1), (2, c2)):
        out[r + 0, 1] += -c
        out[r + 1, 0] += c
        out[r + 0, 3] -= -c
        out[r + 1, 2] -= c


@njit(cache=True)
def _gen_force(q, v, p, out):
    out[0] = 0.0
    out[1] = -p[_MASS] * p[_G]
    out[2] = 0.0
    out[3] = 0.0


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    for i in range(4):
        for j in range(4):
            dq[i, j] = 0.0
            dv[i, j] = 0.0


@njit(cache=True)
def _input_matrix(q, p, out):
    nx = -(q[3] - q[1]) / p[_D]
    nz = (q[2] - q[0]) / p[_D]
    out[0, 0] = 2.0 * nx
    out[1, 0] = 2.0 * nz
    out[2, 0] = -nx
    out[3, 0] = -nz
    out[0, 1] = 0.0
    out[1, 1] = 0.0
    out[2, 1] = nx
    out[3, 1] = nz


@njit(cache=True)
def _derived(q, p, out):
    out[0] = math.atan2(q[3] - q[1], q[2] - q[0])  # pitch θ


UAV_KERNELS = ModelKernels(
    phi=_phi,
    phi_q=_phi_q,
    gamma=_gamma,
    contraction=_contraction,
    gen_force=_gen_force,
    gen_force_jac=_gen_force_jac,
    input_matrix=_input_matrix,
    derived=_derived,
)


class PlanarQuadrotorModel(NatCoordModel):
    """Planar quadrotor: centre G and rotor point B in the x–z plane (see the module docstring).

    Args:
        m: mass [kg], in ``MASS_RANGE``.
        J: moment of inertia about G [kg m²], in ``INERTIA_RANGE``.
        d: arm length, rotor to centre [m], in ``ARM_RANGE``.
        g: gravity [m/s²], in ``GRAVITY_RANGE``.
        prefix: name of the parameter block in error messages (``model.m`` ...).

    Defaults are a Crazyflie-class vehicle (27 g, 39.7 mm arm); each rotor gives 0 to
    ``THRUST_RANGE[1]`` = 0.2967 N, hover needs m g / 2 = 0.1324 N per rotor.
    """

    name: ClassVar[str] = "uav"
    coordinate_names: ClassVar[tuple[str, ...]] = ("xG", "zG", "xB", "zB")
    coordinate_units: ClassVar[tuple[str, ...]] = ("m", "m", "m", "m")
    input_names: ClassVar[tuple[str, ...]] = ("T1", "T2")
    input_units: ClassVar[tuple[str, ...]] = ("N", "N")
    num_constraints: ClassVar[int] = 1
    controlled: ClassVar[tuple[int, ...]] = (0, 1)
    param_names: ClassVar[tuple[str, ...]] = ("m", "J", "d", "g")
    derived_names: ClassVar[tuple[str, ...]] = ("theta",)
    derived_units: ClassVar[tuple[str, ...]] = ("rad",)
    kernels: ClassVar[ModelKernels] = UAV_KERNELS
    #: Lower and upper bound of each input [N] (rotor thrusts cannot pull).
    input_bounds: ClassVar[tuple[tuple[float, float], ...]] = (THRUST_RANGE, THRUST_RANGE)
    # Gains per coordinate [xG, zG, xB, zB]: K ≈ diag(M) · (ω², 2ω) with ω = 10 rad/s, i.e. a
    # critically damped 0.1 s error decay per unit of the coordinate's mass (M_GG = m + b =
    # 0.0359 kg, M_BB = b = 0.0089 kg for the defaults). The paper's 1 kg cart-pole uses ω ≈ 3 rad/s
    # over a 15 s move; this vehicle's moves take a few seconds and its pitch responds in tens of
    # milliseconds, so a faster loop is affordable (ωh = 0.1 at h = 0.01 s for backward Euler).
    # Measured margins (unbounded thrust): 0.3x to 1x these gains track LATERAL_MOVE at h = 0.005
    # to 0.02 s; 2x is unstable about hover at h = 0.02 s and 3x at h = 0.01 s (spectral radius of
    # the one-period closed-loop map > 1); 0.1x loses the lateral move at h >= 0.01 s.
    default_gains: ClassVar[tuple] = ((3.6, 3.6, 0.9, 0.9), (0.72, 0.72, 0.18, 0.18))
    default_force_scale: ClassVar[float] = THRUST_RANGE[1]  # one unit of action = T_max
    # Residual env: 3 % of T_max (8.9 mN) per unit action. Clipped Gaussian residuals at 10 %
    # (29.7 mN) end every episode within 28-113 steps (the light airframe turns over), at
    # 3.4 % none do (measured, 5 seeds): an untrained agent starts near the controller.
    default_residual_fraction: ClassVar[float] = 0.03

    def __init__(
        self,
        m: float = 0.027,  # [kg]
        J: float = 1.4e-5,  # [kg m^2]
        d: float = 0.0397,  # [m]
        g: float = 9.81,  # [m/s^2]
        *,
        prefix: str = "model",
    ) -> None:
        values = [
            in_range(f"{prefix}.m", m, *MASS_RANGE),
            in_range(f"{prefix}.J", J, *INERTIA_RANGE),
            in_range(f"{prefix}.d", d, *ARM_RANGE),
            in_range(f"{prefix}.g", g, *GRAVITY_RANGE),
        ]
        self.params = np.array(values, dtype=np.float64)
        self.params.setflags(write=False)
        b = self.b
        blocks = np.array([[values[_MASS] + b, -b], [-b, b]])
        self.mass_matrix = np.kron(blocks, np.eye(2)) + 0.0  # + 0.0: no −0 entries
        self.mass_matrix.setflags(write=False)

    @property
    def b(self) -> float:
        """J/d² [kg]: the inertia reduced to the rotor point B."""
        return float(self.params[_J] / self.params[_D] ** 2)

    @property
    def hover_thrust(self) -> float:
        """Thrust of each rotor in level hover, m g / 2 [N]."""
        return float(0.5 * self.params[_MASS] * self.params[_G])

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """{"theta": pitch [rad]} for q of shape (..., 4): θ = atan2(zB − zG, xB − xG)."""
        q = np.asarray(q, dtype=np.float64)
        return {"theta": np.arctan2(q[..., 3] - q[..., 1], q[..., 2] - q[..., 0])}

    def state_from_minimal(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Natural coordinates (q, q̇), each (..., 4), from the minimal state
        ``y`` (..., 6) = [xG, zG, θ, ẋG, żG, θ̇] in m, rad, m/s, rad/s."""
        y = np.asarray(y, dtype=np.float64)
        d = self.param("d")
        s, c = np.sin(y[..., 2]), np.cos(y[..., 2])
        w = y[..., 5]
        q = np.stack([y[..., 0], y[..., 1], y[..., 0] + d * c, y[..., 1] + d * s], axis=-1)
        qd = np.stack([y[..., 3], y[..., 4], y[..., 3] - d * s * w, y[..., 4] + d * c * w], axis=-1)
        return q, qd

    @staticmethod
    def trajectory_from_dict(data: dict[str, Any]) -> Any:
        """A :class:`~ctc_gym.trajectory.PathTrajectory` of xG and zG; {} gives ``LATERAL_MOVE``."""
        from ..trajectory import PathTrajectory

        return PathTrajectory.from_dict(data or LATERAL_MOVE, ("xG", "zG"))

    def analytical_reference(self, trajectory: Any, t: np.ndarray, **kwargs: Any) -> ReferenceTrajectory:
        """The flatness-based exact inverse dynamics at times ``t`` (see :func:`flat_reference`)."""
        return flat_reference(self, trajectory, t, **kwargs)


#: Move 1 m sideways at 1 m altitude in 6 s (peak speed 0.95 m/s, peak acceleration 1.86 m/s²,
#: pitch within ±0.19 rad); the reference's thrusts stay within [0.1313, 0.1365] N (hover 0.1324 N),
#: well inside THRUST_RANGE.
LATERAL_MOVE = {
    "duration": 6.0,
    "xG": {"x0": 0.0, "moves": [{"distance": 1.0, "steepness": 3.0, "center": 3.0}]},
    "zG": {"x0": 1.0, "moves": [{"distance": 0.0}]},
}

#: Climb 1 m while darting 1 m sideways 0.2 s earlier, in 4 s (pitch up to 0.81 rad): the
#: reference's thrusts span [−0.0029, 0.3181] N, leaving THRUST_RANGE at both ends — T1 above T_max
#: by 21 mN (7 %) at t ≈ 1.84 s, T2 below zero by 2.9 mN at t ≈ 2.09 s — so under the rotors'
#: bounds the vehicle cannot follow it exactly. Even with unbounded thrust the computed-torque
#: loop with ``default_gains`` does not hold it: it diverges after the fast pitch reversal (up to
#: 23 rad/s) at t ≈ 2.1 s, where the total thrust drops to 0.09 N, for h = 0.01 and 0.005 s.
CLIMB_AND_MOVE = {
    "duration": 4.0,
    "xG": {"x0": 0.0, "moves": [{"distance": 1.0, "steepness": 8.0, "center": 1.8}]},
    "zG": {"x0": 1.0, "moves": [{"distance": 1.0, "steepness": 6.0, "center": 2.0}]},
}

#: Tasks by name, in the config form of :meth:`PlanarQuadrotorModel.trajectory_from_dict`.
TASKS = {"lateral_move": LATERAL_MOVE, "climb_and_move": CLIMB_AND_MOVE}


def task(name: str) -> Any:
    """The desired path of a named task (``TASKS``) as a PathTrajectory of (xG, zG)."""
    if name not in TASKS:
        raise ValueError(f"unknown UAV task {name!r}; known: {sorted(TASKS)}")
    return PlanarQuadrotorModel.trajectory_from_dict(TASKS[name])


#: Smallest accepted |G̈ + g e_z| relative to g: below it the total thrust nearly vanishes and the
#: pitch the reference prescribes is ill-determined.
MIN_THRUST_RATIO = 1e-3
#: Largest accepted residual of the reference's equations of motion, relative to 1 + max |u| [N].
RESIDUAL_RTOL = 1e-9


def flat_reference(
    model: PlanarQuadrotorModel, trajectory: Any, t: np.ndarray, midpoints: bool = True
) -> ReferenceTrajectory:
    """Exact inverse dynamics from the flat output G = (xGᵈ, zGᵈ) at times ``t`` (N,) [s].

    With F = m (G̈ + g e_z) (N, the total thrust vector) and n = (−sin θ, cos θ):

        θ = atan2(−Fx, Fz),   T1 + T2 = |F|,   T2 − T1 = J θ̈ / d,   λ = b θ̇²,
        θ̇ = (Fx Ḟz − Fz Ḟx)/|F|²,   θ̈ from its exact derivative (Ḟ, F̈ use G's 3rd and 4th
        derivatives, taken in closed form from the trajectory),

    B = G + d (cos θ, sin θ) and its derivatives. The thrust is taken positive (along n, the
    rotors' own direction); the pitch is continuous whenever |F| > 0.

    Returns a :class:`ReferenceTrajectory` with ``q``, ``qdot``, ``qddot`` (N, 4), ``force``
    (N, 2) = [T1, T2] [N], ``lam`` (N,) [N/m], ``derived["theta"]`` (pitch [rad], rate, accel),
    ``residual`` = max |M q̈ + Φ_qᵀλ − Q − H u| [N] and |φ| on the samples, and
    ``extras["total_thrust"]`` (N,) [N].

    Raises ``ValueError`` if the path needs (nearly) zero total thrust somewhere (|G̈ + g e_z| <=
    ``MIN_THRUST_RATIO`` g on a sample or on the chord of F between two samples: free fall, where
    the pitch is undetermined), if its derivatives are
    not finite, or if the result misses its equations of motion by more than ``RESIDUAL_RTOL``.
    ``midpoints`` is accepted for interface compatibility (the solution is algebraic: there is no
    iteration to check between the samples).
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError("t must be a non-empty array of finite times")
    with np.errstate(all="ignore"):
        gd = np.asarray(trajectory(t, 4), dtype=np.float64)  # (5, 2, N): G and 4 derivatives
    if gd.shape != (5, 2, t.size):
        raise ValueError(f"trajectory must give (xG, zG): derivatives of shape (5, 2, N); got {gd.shape}")
    if not np.all(np.isfinite(gd)):
        raise ValueError("trajectory: the path is too steep (its derivatives are not finite)")
    mass, J, d, g = (model.param(k) for k in model.param_names)
    b = model.b
    F, dF, ddF = mass * gd[2], mass * gd[3], mass * gd[4]  # (2, N) each
    F[1] += mass * g
    D = F[0] ** 2 + F[1] ** 2
    thrust = np.sqrt(D)
    # Smallest |F| on the samples and on the chords between them: a path whose thrust vector passes
    # through zero between two samples (F flips, the pitch jumps by π) is caught too.
    near = thrust.copy()
    if t.size > 1:
        a, e = F[:, :-1], F[:, 1:] - F[:, :-1]
        ee = np.sum(e * e, axis=0)
        s_c = np.clip(-np.sum(a * e, axis=0) / np.where(ee > 0, ee, 1.0), 0.0, 1.0)
        chord = np.hypot(a[0] + s_c * e[0], a[1] + s_c * e[1])
        near[:-1] = np.minimum(near[:-1], chord)
    k_min = int(np.argmin(near))
    if not near[k_min] > MIN_THRUST_RATIO * mass * g:
        raise ValueError(
            f"trajectory: zero total thrust near t = {t[k_min]:.4g} s (|G'' + g e_z| = "
            f"{near[k_min] / mass:.3g} m/s^2): the vehicle would be in free fall and its pitch is "
            "undetermined there; slow the descent down"
        )
    theta = np.arctan2(-F[0], F[1])
    num = F[0] * dF[1] - F[1] * dF[0]
    dnum = F[0] * ddF[1] - F[1] * ddF[0]
    dD = 2.0 * (F[0] * dF[0] + F[1] * dF[1])
    w = num / D
    dw = (dnum * D - num * dD) / (D * D)
    s, c = np.sin(theta), np.cos(theta)
    diff = J * dw / d  # T2 − T1
    T1 = 0.5 * (thrust - diff)
    T2 = 0.5 * (thrust + diff)
    lam = b * w * w
    q = np.stack([gd[0, 0], gd[0, 1], gd[0, 0] + d * c, gd[0, 1] + d * s], axis=1)
    qd = np.stack([gd[1, 0], gd[1, 1], gd[1, 0] - d * s * w, gd[1, 1] + d * c * w], axis=1)
    qdd = np.stack(
        [
            gd[2, 0],
            gd[2, 1],
            gd[2, 0] - d * (s * dw + c * w * w),
            gd[2, 1] + d * (c * dw - s * w * w),
        ],
        axis=1,
    )
    u = np.stack([T1, T2], axis=1)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qdd)) and np.all(np.isfinite(u))):
        raise ValueError("trajectory: the path is too steep for the vehicle (its reference is not finite)")
    # Residual of the equations of motion (5), M q̈ + Φ_qᵀλ − Q − H u, and of φ(q) = 0.
    H = model.input_matrix(q)  # (N, 4, 2)
    phiq = model.phi_q(q)[:, 0, :]
    Q = model.gen_force(q, qd)
    res = qdd @ model.mass_matrix + phiq * lam[:, None] - Q - np.einsum("kij,kj->ki", H, u)
    residual = float(max(np.max(np.abs(res)), np.max(np.abs(model.phi(q)))))
    scale = 1.0 + float(np.max(np.abs(u)))
    if not residual <= RESIDUAL_RTOL * scale:  # also catches NaN
        raise ValueError(
            f"trajectory: the UAV's reference does not satisfy its equations of motion "
            f"(residual {residual:.3g} N); the path is too steep"
        )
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
        derived={"theta": Derived(theta, w, dw)},
        extras={"total_thrust": thrust},
    )


# ------------------------------------------------------------------ the task, for the registry
def _scene(q: np.ndarray, desired: np.ndarray, applied: np.ndarray) -> RenderScene:
    """The arm (drawn 5x its length to be visible), its rotors, the desired centre, the thrusts."""
    xg, zg, xb, zb = (float(v) for v in q)
    k = 5.0
    bx, bz = xg + k * (xb - xg), zg + k * (zb - zg)
    ax, az = xg - k * (xb - xg), zg - k * (zb - zg)
    return RenderScene(
        bodies=((xg, zg, 0.06, 0.03),),
        masses=((ax, az), (bx, bz)),
        links=(((ax, az), (bx, bz)),),
        targets=((float(desired[0]), float(desired[1])),),
        center=0.5 * (xg + float(desired[0])),
        label=f"pitch {math.degrees(math.atan2(zb - zg, xb - xg)):+.1f} deg",
    )


SYSTEM = register(
    System(
        name="uav",
        stem="PlanarQuadrotor",
        model=PlanarQuadrotorModel,
        title="A planar quadrotor (an unmanned air vehicle in the vertical plane, two thrusts)",
        description=(
            "A Crazyflie-class quadrotor in the vertical x–z plane: a rigid body (m = 27 g, J = "
            "1.4e-5 kg·m²) with two rotors on an arm of half-length d = 39.7 mm through its centre G. "
            "Natural coordinates q = [xG, zG, xB, zB]: the centre and one rotor point, one constraint "
            "|B − G| = d; the inputs are the two thrusts [T1, T2], perpendicular to the arm, so H(q) "
            "depends on q. Three degrees of freedom, two inputs: the pitch is the internal motion. "
            "The task: the centre follows a planar path (default: 1 m sideways at 1 m altitude in "
            "6 s); the exact reference is flatness-based and singular at zero total thrust. A rotor "
            "gives 0 to 0.2967 N (hover 0.1324 N); a symmetric `force_limit` does not model that."
        ),
        outputs=(
            Quantity("xG", "m", 0.01, "xG", "centre x"),
            Quantity("zG", "m", 0.01, "zG", "centre z"),
        ),
        derived=(Quantity("theta", "rad", 0.05, "θ", "pitch of the arm", (-math.pi, math.pi)),),
        figure="Fig. 1(a)",
        history=(
            "The old names of ctc-gym 0.2.0 and before (no aliases kept): the reward term was "
            '`reward_swing`, the tracking termination `"payload_off_path"`.',
        ),
        scene=_scene,
        param_units=("kg", "kg m^2", "m", "m/s^2"),
    )
)
