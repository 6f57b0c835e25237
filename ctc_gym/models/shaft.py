"""A motor and a rotor joined by an elastic shaft (the paper's Fig. 1(b)), in natural coordinates.

Description
-----------
Two disks turn about one fixed axis: the motor disk (inertia J1) driven by the input torque τ,
and the rotor disk (inertia J2), joined by a massless torsional spring of stiffness k and an
optional torsional damper c. The system has two degrees of freedom and one input: it is
under-actuated by one, and the output (the rotor angle) is not a coordinate.

Sign conventions: angles θ1 (motor) and θ2 (rotor) are counter-clockwise from the x axis [rad];
the twist is Δθ = θ2 − θ1 (negative when the rotor lags behind the motor, as it does while the
motor accelerates it); torques are positive counter-clockwise [N·m].

Coordinates
-----------
Each disk is described by one point on its rim at radius ``r`` [m]: q = [x1, y1, x2, y2] [m],
x_i = r cos θ_i, y_i = r sin θ_i. The radius is a parameter (default 1 m) rather than a fixed
constant: the physics in angles is the same for every r, and keeping it lets a test check that
every r² in the kernels is where it belongs; the rim points then carry the masses m_i = J_i/r².

Constraints (m = 2): the rim points stay on their circles,

    φ(q) = ½ [x1² + y1² − r²,  x2² + y2² − r²] = 0,    Φ_q = [[x1, y1, 0, 0], [0, 0, x2, y2]],
    Φ̇_q q̇ = [ẋ1² + ẏ1²,  ẋ2² + ẏ2²].

Mass matrix (constant): M = diag(J1, J1, J2, J2) / r², from T = ½ Σ J_i ω_i² = ½ Σ (J_i/r²)
(ẋ_i² + ẏ_i²) on the circles, with the angular rates ω_i = (x_i ẏ_i − y_i ẋ_i) / r².

Applied forces. With cos Δθ = (x1 x2 + y1 y2)/r² and sin Δθ = (x1 y2 − y1 x2)/r², the spring
potential is V = k (1 − cos Δθ) (a linear spring for small twist, k Δθ²/2) and the damper's
Rayleigh function D = ½ c (ω2 − ω1)²:

    Q = −∂V/∂q − ∂D/∂q̇ = (k/r²) [x2, y2, x1, y1] + s [−y1, x1, y2, −x2],
    s = c (ω2 − ω1) / r²,

i.e. the torque k sin Δθ + c Δθ̇ on the motor and its opposite on the rotor (virtual work:
δx1 = −y1 δθ1, δy1 = x1 δθ1). Q depends on q (∂Q/∂q ≠ 0) and, with c ≠ 0, on q̇.

Input: the motor torque τ as the generalised force H(q) τ on the motor's rim point,

    H(q) = [−y1, x1, 0, 0]ᵀ / r²      (δW = Hᵀδq τ = τ δθ1 on the circle),

so H depends on q and the ``contraction`` kernel holds −∂(H u)/∂q.

Equations of motion (base module, eq. (5)-(6)): M q̈ + Φ_qᵀ λ = Q + H τ, φ(q) = 0. In minimal
coordinates, with β = θ1 − θ2 = −Δθ:

    J1 θ̈1 = τ − k sin β − c β̇,        J2 θ̈2 = k sin β + c β̇.

The multipliers are the rim reactions: λ_i = (J_i ω_i² + k cos Δθ) / r² [N/m].

Output and servo constraint
---------------------------
The output is the rotor angle θ2 = θ2ᵈ(t). It is not a coordinate, so the model has no
``controlled`` coordinate (``controlled = ()``): the servo constraint is the general one

    φ_s(q, t) = −x2 sin θ2ᵈ + y2 cos θ2ᵈ = r sin(θ2 − θ2ᵈ) = 0     [m]

on the branch x2 cos θ2ᵈ + y2 sin θ2ᵈ = r cos(θ2 − θ2ᵈ) > 0. Its kernels (``SHAFT_SERVO``, also
``ElasticShaftModel.servo_kernels``) take ``ref`` = (3,) [θ2ᵈ, θ̇2ᵈ, θ̈2ᵈ] in rad, rad/s, rad/s²:

=============================================  ==========  ==========================================
kernel (writes into the last argument(s))      output      meaning
=============================================  ==========  ==========================================
``phi(q, ref, p, out)``                        (1,)        φ_s [m]
``jac(q, ref, p, out)``                        (1, 4)      Φ_s,q = ∂φ_s/∂q = [0, 0, −sin θ2ᵈ, cos θ2ᵈ]
``dt(q, ref, p, out)``                         (1,)        ∂φ_s/∂t: φ̇_s = Φ_s,q q̇ + ∂φ_s/∂t [m/s]
``dt_jac(q, ref, p, out)``                     (1, 4)      ∂(∂φ_s/∂t)/∂q
``ddt(q, v, ref, p, out)``                     (1,)        φ̈_s − Φ_s,q q̈ (everything but q̈) [m/s²]
``ddt_jac(q, v, ref, p, dq, dv)``              (1, 4) x 2  ∂/∂q and ∂/∂q̇ of ``ddt``
``branch(q, ref, p) -> float``                 scalar      x2 cos θ2ᵈ + y2 sin θ2ᵈ [m], > 0 on branch
=============================================  ==========  ==========================================

with ∂φ_s/∂t = −θ̇2ᵈ (x2 cos θ2ᵈ + y2 sin θ2ᵈ) and
φ̈_s − Φ_s,q q̈ = −2 θ̇2ᵈ (ẋ2 cos θ2ᵈ + ẏ2 sin θ2ᵈ) − θ̈2ᵈ (x2 cos θ2ᵈ + y2 sin θ2ᵈ) − (θ̇2ᵈ)² φ_s.
Φ_s,q does not depend on q (φ_s is linear in q): its contraction with a multiplier is zero.

Relative degree and flatness
----------------------------
With c = 0, θ2 is a flat output of relative degree 4: β = asin(J2 θ̈2 / k), θ1 = θ2 + β, and
τ = J1 θ̈1 + J2 θ̈2; for small twist τ ≈ (J1 + J2) θ̈2 + J1 J2 θ2⁽⁴⁾ / k. With c ≠ 0, θ2 has
relative degree 3 and a stable zero dynamics (k sin β + c β̇ = J2 θ̈2, a first-order ODE in β):
there is no algebraic reference, and :func:`flat_reference` refuses c ≠ 0 (the plant and the
kernels model the damper; only the exact reference does not).

Default task
------------
``DEFAULT_TRAJECTORY``: the rotor turns a quarter turn (π/2 rad) with one arctan move of steepness
2 1/s centred at 6 s, over a 12 s episode at h = 0.01 s (the move's time scale 1/k = 0.5 s is 50
control periods; peak rate 1 rad/s, peak θ̈2ᵈ 1.30 rad/s², peak twist 0.019 rad). Its reference
torque peaks at ``DEFAULT_PEAK_TORQUE`` ≈ 0.0488 N·m (at t ≈ 5.68 s); the saturated case limits it
to ``DEFAULT_TORQUE_LIMIT`` = 0.025 N·m, about half of that.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numba import njit

from .._jets import jderiv2, jdiv, jmul, jsqrt
from .._validation import in_range
from ..trajectory import ArctanTrajectory
from .base import (
    LENGTH_RANGE,
    Derived,
    ModelKernels,
    NatCoordModel,
    Quantity,
    ReferenceTrajectory,
    RenderScene,
    System,
    register,
)

# Ranges of the shaft's parameters (closed intervals, SI units); the radius uses LENGTH_RANGE [m].
INERTIA_RANGE = (1e-6, 1e3)  # [kg m^2]
STIFFNESS_RANGE = (1e-3, 1e6)  # [N m/rad]
TORSIONAL_DAMPING_RANGE = (0.0, 1e3)  # [N m s/rad]

# Parameter vector layout, shared by the kernels below.
_J1, _J2, _K, _C, _R = range(5)


# ------------------------------------------------------------------ model kernels
@njit(cache=True)
def _phi(q, p, out):
    r2 = p[_R] * p[_R]
    out[0] = 0.5 * (q[0] * q[0] + q[1] * q[1] - r2)
    out[1] = 0.5 * (q[2] * q[2] + q[3] * q[3] - r2)


@njit(cache=True)
def _phi_q(q, p, out):
    out[0, 0] = q[0]
    out[0, 1] = q[1]
    out[0, 2] = 0.0
    out[0, 3] = 0.0
    out[1, 0] = 0.0
    out[1, 1] = 0.0
    out[1, 2] = q[2]
    out[1, 3] = q[3]


@njit(cache=True)
def _gamma(q, v, p, out):
    out[0] = v[0] * v[0] + v[1] * v[1]
    out[1] = v[2] * v[2] + v[3] * v[3]


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    # ∂(Φ_qᵀλ)/∂q = diag(λ1, λ1, λ2, λ2); −H u = (u/r²) [y1, −x1, 0, 0] adds the skew block.
    for i in range(4):
        for j in range(4):
            out[i, j] = 0.0
    out[0, 0] = lam[0]
    out[1, 1] = lam[0]
    out[2, 2] = lam[1]
    out[3, 3] = lam[1]
    b = u[0] / (p[_R] * p[_R])
    out[0, 1] = b
    out[1, 0] = -b


@njit(cache=True)
def _gen_force(q, v, p, out):
    inv_r2 = 1.0 / (p[_R] * p[_R])
    ks = p[_K] * inv_r2
    out[0] = ks * q[2]  # spring: −∂V/∂q = (k/r²) [x2, y2, x1, y1]
    out[1] = ks * q[3]
    out[2] = ks * q[0]
    out[3] = ks * q[1]
    if p[_C] != 0.0:  # damper: s [−y1, x1, y2, −x2], s = c (ω2 − ω1) / r²
        s = p[_C] * inv_r2 * inv_r2 * ((q[2] * v[3] - q[3] * v[2]) - (q[0] * v[1] - q[1] * v[0]))
        out[0] -= s * q[1]
        out[1] += s * q[0]
        out[2] += s * q[3]
        out[3] -= s * q[2]


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    for i in range(4):
        for j in range(4):
            dq[i, j] = 0.0
            dv[i, j] = 0.0
    inv_r2 = 1.0 / (p[_R] * p[_R])
    ks = p[_K] * inv_r2
    dq[0, 2] = ks
    dq[1, 3] = ks
    dq[2, 0] = ks
    dq[3, 1] = ks
    if p[_C] != 0.0:
        cc = p[_C] * inv_r2 * inv_r2
        s = cc * ((q[2] * v[3] - q[3] * v[2]) - (q[0] * v[1] - q[1] * v[0]))
        g = (-q[1], q[0], q[3], -q[2])  # the damper's direction; ∂s/∂q̇ = −cc g
        gv = (-v[1], v[0], v[3], -v[2])  # ∂s/∂q = cc gv
        for i in range(4):
            for j in range(4):
                dq[i, j] += cc * g[i] * gv[j]
                dv[i, j] = -cc * g[i] * g[j]
        dq[0, 1] -= s  # s ∂g/∂q
        dq[1, 0] += s
        dq[2, 3] += s
        dq[3, 2] -= s


@njit(cache=True)
def _input_matrix(q, p, out):
    inv_r2 = 1.0 / (p[_R] * p[_R])
    out[0, 0] = -q[1] * inv_r2
    out[1, 0] = q[0] * inv_r2
    out[2, 0] = 0.0
    out[3, 0] = 0.0


@njit(cache=True)
def _derived(q, p, out):
    out[0] = math.atan2(q[1], q[0])  # θ1 in (−π, π]
    out[1] = math.atan2(q[3], q[2])  # θ2 in (−π, π]
    out[2] = math.atan2(q[0] * q[3] - q[1] * q[2], q[0] * q[2] + q[1] * q[3])  # Δθ = θ2 − θ1


SHAFT_KERNELS = ModelKernels(
    phi=_phi,
    phi_q=_phi_q,
    gamma=_gamma,
    contraction=_contraction,
    gen_force=_gen_force,
    gen_force_jac=_gen_force_jac,
    input_matrix=_input_matrix,
    derived=_derived,
)


# ------------------------------------------------------------------ servo-constraint kernels
@njit(cache=True)
def servo_phi(q, ref, p, out):
    """φ_s = −x2 sin θ2ᵈ + y2 cos θ2ᵈ [m] into ``out`` (1,); q (4,) [m], ref (3,) [rad, rad/s,
    rad/s²], p the parameter vector (unused: kept for the kernels' common signature)."""
    out[0] = -q[2] * math.sin(ref[0]) + q[3] * math.cos(ref[0])


@njit(cache=True)
def servo_jac(q, ref, p, out):
    """Φ_s,q = ∂φ_s/∂q (1, 4) [-] into ``out``."""
    out[0, 0] = 0.0
    out[0, 1] = 0.0
    out[0, 2] = -math.sin(ref[0])
    out[0, 3] = math.cos(ref[0])


@njit(cache=True)
def servo_dt(q, ref, p, out):
    """∂φ_s/∂t = −θ̇2ᵈ (x2 cos θ2ᵈ + y2 sin θ2ᵈ) [m/s] into ``out`` (1,): φ̇_s = Φ_s,q q̇ + out."""
    out[0] = -ref[1] * (q[2] * math.cos(ref[0]) + q[3] * math.sin(ref[0]))


@njit(cache=True)
def servo_dt_jac(q, ref, p, out):
    """∂(∂φ_s/∂t)/∂q (1, 4) [1/s] into ``out``."""
    out[0, 0] = 0.0
    out[0, 1] = 0.0
    out[0, 2] = -ref[1] * math.cos(ref[0])
    out[0, 3] = -ref[1] * math.sin(ref[0])


@njit(cache=True)
def servo_ddt(q, v, ref, p, out):
    """φ̈_s − Φ_s,q q̈ [m/s²] into ``out`` (1,): the acceleration-level servo constraint is
    Φ_s,q q̈ + out = 0 (or = −2α φ̇_s − β² φ_s when stabilised); v = q̇ (4,) [m/s]."""
    s = math.sin(ref[0])
    c = math.cos(ref[0])
    w = ref[1]
    out[0] = (
        -2.0 * w * (v[2] * c + v[3] * s) - ref[2] * (q[2] * c + q[3] * s) - w * w * (-q[2] * s + q[3] * c)
    )


@njit(cache=True)
def servo_ddt_jac(q, v, ref, p, dq, dv):
    """∂/∂q (1, 4) [1/s²] and ∂/∂q̇ (1, 4) [1/s] of :func:`servo_ddt`, into ``dq`` and ``dv``."""
    s = math.sin(ref[0])
    c = math.cos(ref[0])
    w = ref[1]
    dq[0, 0] = 0.0
    dq[0, 1] = 0.0
    dq[0, 2] = -ref[2] * c + w * w * s
    dq[0, 3] = -ref[2] * s - w * w * c
    dv[0, 0] = 0.0
    dv[0, 1] = 0.0
    dv[0, 2] = -2.0 * w * c
    dv[0, 3] = -2.0 * w * s


@njit(cache=True)
def servo_branch(q, ref, p):
    """x2 cos θ2ᵈ + y2 sin θ2ᵈ = r cos(θ2 − θ2ᵈ) [m]: > 0 on the servo constraint's branch."""
    return q[2] * math.cos(ref[0]) + q[3] * math.sin(ref[0])


class ServoKernels(NamedTuple):
    """The compiled functions of a general (non-coordinate) servo constraint (module docstring)."""

    phi: Any
    jac: Any
    dt: Any
    dt_jac: Any
    ddt: Any
    ddt_jac: Any
    branch: Any


SHAFT_SERVO = ServoKernels(
    phi=servo_phi,
    jac=servo_jac,
    dt=servo_dt,
    dt_jac=servo_dt_jac,
    ddt=servo_ddt,
    ddt_jac=servo_ddt_jac,
    branch=servo_branch,
)


# ------------------------------------------------------------------ the default task
#: Default parameters: motor and rotor inertia [kg m^2], stiffness [N m/rad], damping [N m s/rad],
#: rim radius [m].
DEFAULT_PARAMS = {"J1": 0.01, "J2": 0.03, "k": 2.0, "c": 0.0, "r": 1.0}

#: The default task: a quarter turn of the rotor (θ2ᵈ in rad), one arctan move of steepness 2 1/s
#: centred at 6 s, over 12 s (h = 0.01 s). Peak θ̇2ᵈ = D k/π = 1 rad/s, peak θ̈2ᵈ = 1.30 rad/s²; at
#: 12 s the rotor is within 0.083 rad (5 %) of the quarter turn (the arctan family's slow tail).
DEFAULT_TRAJECTORY = {
    "x0": 0.0,
    "duration": 12.0,
    "moves": [{"distance": math.pi / 2, "steepness": 2.0, "center": 6.0}],
}

#: Default control period [s].
DEFAULT_H = 0.01

#: Peak |τ| of the default task's exact reference [N m] (computed: flat_reference on a 1 ms grid).
DEFAULT_PEAK_TORQUE = 0.0488

#: Torque limit of the saturated case [N m]: about half of DEFAULT_PEAK_TORQUE.
DEFAULT_TORQUE_LIMIT = 0.025


class ElasticShaftModel(NatCoordModel):
    """Motor (J1, torque τ) and rotor (J2) joined by a torsional spring k and damper c (module
    docstring).

    Args:
        J1: motor inertia [kg m²], in ``INERTIA_RANGE``.
        J2: rotor inertia [kg m²], in ``INERTIA_RANGE``.
        k: torsional stiffness [N m/rad], in ``STIFFNESS_RANGE``.
        c: torsional damping on the twist rate [N m s/rad], in ``TORSIONAL_DAMPING_RANGE``
            (0: no damper; the exact reference needs c = 0).
        r: radius of the rim points [m], in ``LENGTH_RANGE`` (a modelling constant: the motion in
            angles does not depend on it).
        prefix: the name the fields carry in error messages (``"model"`` -> ``model.J1``).
    """

    name: ClassVar[str] = "elastic_shaft"
    coordinate_names: ClassVar[tuple[str, ...]] = ("x1", "y1", "x2", "y2")
    coordinate_units: ClassVar[tuple[str, ...]] = ("m", "m", "m", "m")
    input_names: ClassVar[tuple[str, ...]] = ("tau",)
    input_units: ClassVar[tuple[str, ...]] = ("N m",)
    num_constraints: ClassVar[int] = 2
    #: The output θ2 is no coordinate: no coordinate servo (see ``servo_kernels``).
    controlled: ClassVar[tuple[int, ...]] = ()
    param_names: ClassVar[tuple[str, ...]] = ("J1", "J2", "k", "c", "r")
    derived_names: ClassVar[tuple[str, ...]] = ("theta1", "theta2", "twist")
    derived_units: ClassVar[tuple[str, ...]] = ("rad", "rad", "rad")
    kernels: ClassVar[ModelKernels] = SHAFT_KERNELS
    #: The general servo constraint θ2 = θ2ᵈ(t) (module docstring).
    servo_kernels: ClassVar[ServoKernels] = SHAFT_SERVO
    # K_P [N/m], K_D [N s/m] per coordinate: the paper's cart-pole gains per unit mass (actuated
    # cart: 8 1/s², 20 1/s; output payload: 0.8 1/s², 4 1/s) times the rim-point masses J_i/r² of
    # the default shaft (0.01 kg for the actuated motor, 0.03 kg for the output rotor, r = 1 m).
    # They give the PD corrections the paper's time scales, slow beside the shaft's torsional mode
    # (16.3 rad/s); for another r or J_i, scale them with J_i/r².
    default_gains: ClassVar[tuple] = ((0.08, 0.08, 0.024, 0.024), (0.2, 0.2, 0.12, 0.12))
    # N m per unit action: the default task's peak torque is 0.0488 N m, so ±1 spans about twice it.
    default_force_scale: ClassVar[float] = 0.1

    def __init__(
        self,
        J1: float = 0.01,  # [kg m^2]
        J2: float = 0.03,  # [kg m^2]
        k: float = 2.0,  # [N m/rad]
        c: float = 0.0,  # [N m s/rad]
        r: float = 1.0,  # [m]
        *,
        prefix: str = "model",
    ) -> None:
        values = [
            in_range(f"{prefix}.J1", J1, *INERTIA_RANGE),
            in_range(f"{prefix}.J2", J2, *INERTIA_RANGE),
            in_range(f"{prefix}.k", k, *STIFFNESS_RANGE),
            in_range(f"{prefix}.c", c, *TORSIONAL_DAMPING_RANGE),
            in_range(f"{prefix}.r", r, *LENGTH_RANGE),
        ]
        self.params = np.array(values, dtype=np.float64)
        self.params.setflags(write=False)
        r2 = values[_R] ** 2
        self.mass_matrix = np.diag([values[_J1] / r2, values[_J1] / r2, values[_J2] / r2, values[_J2] / r2])
        self.mass_matrix.setflags(write=False)

    @property
    def mode_frequency(self) -> float:
        """Natural frequency of the free shaft's torsional mode, √(k (1/J1 + 1/J2)) [rad/s]."""
        J1, J2, k = (self.param(name) for name in ("J1", "J2", "k"))
        return math.sqrt(k * (1.0 / J1 + 1.0 / J2))

    def replace(self, **changes: float) -> ElasticShaftModel:
        """A copy with some parameters changed, e.g. ``model.replace(c=0.01)``."""
        values = self.as_dict()
        unknown = set(changes) - set(values)
        if unknown:
            raise ValueError(f"unknown elastic-shaft parameter(s) {sorted(unknown)}; allowed: {list(values)}")
        values.update(changes)
        return ElasticShaftModel(**values)

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """{"theta1", "theta2", "twist"} [rad] for q (..., 4): the angles in (−π, π] and the twist
        Δθ = θ2 − θ1 wrapped to (−π, π]."""
        q = np.asarray(q, dtype=np.float64)
        x1, y1, x2, y2 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
        return {
            "theta1": np.arctan2(y1, x1),
            "theta2": np.arctan2(y2, x2),
            "twist": np.arctan2(x1 * y2 - y1 * x2, x1 * x2 + y1 * y2),
        }

    def output(self, q: np.ndarray) -> np.ndarray:
        """The servo output θ2 [rad] in (−π, π]: (..., 4) -> (..., 1)."""
        q = np.asarray(q, dtype=np.float64)
        return np.arctan2(q[..., 3], q[..., 2])[..., None]

    def state_from_minimal(
        self, theta1: np.ndarray, theta2: np.ndarray, omega1: np.ndarray, omega2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Natural coordinates (q, q̇), each (..., 4) [m, m/s], from the angles [rad] and rates
        [rad/s] of the motor (1) and the rotor (2)."""
        r = self.param("r")
        c1, s1 = np.cos(theta1), np.sin(theta1)
        c2, s2 = np.cos(theta2), np.sin(theta2)
        q = np.stack([r * c1, r * s1, r * c2, r * s2], axis=-1)
        qd = np.stack([-r * s1 * omega1, r * c1 * omega1, -r * s2 * omega2, r * c2 * omega2], axis=-1)
        return q, qd

    @staticmethod
    def trajectory_from_dict(data: dict[str, Any]) -> ArctanTrajectory:
        """The desired rotor angle θ2ᵈ(t) [rad] as an arctan trajectory; {} gives
        ``DEFAULT_TRAJECTORY``."""
        return ArctanTrajectory.from_dict(data or DEFAULT_TRAJECTORY)

    def analytical_reference(
        self, trajectory: ArctanTrajectory, t: np.ndarray, **kwargs: Any
    ) -> ReferenceTrajectory:
        """The flatness-based exact inverse dynamics at times ``t`` (see :func:`flat_reference`)."""
        return flat_reference(self, trajectory, t, **kwargs)


# ------------------------------------------------------------------ the exact reference
#: Largest accepted residual of the reference's equations of motion [N], relative to
#: 1 + max |H τ| [N] (see :func:`flat_reference`).
RESIDUAL_RTOL = 1e-8


@njit(cache=True)
def _jasin(a, order):
    """asin(a) to ``order``, from asin(a)' = a' / √(1 − a²); |a[0]| < 1."""
    d = -jmul(a, a, order)
    d[0] += 1.0
    sq = jsqrt(d, order)
    da = np.zeros(order + 1)
    for k in range(order):
        da[k] = (k + 1) * a[k + 1]
    e = jdiv(da, sq, order)
    out = np.zeros(order + 1)
    out[0] = math.asin(a[0])
    for k in range(1, order + 1):
        out[k] = e[k - 1] / k
    return out


@njit(cache=True)
def _lead_jets(tay, ratio, out):
    """β = θ1 − θ2 = asin(ratio · θ̈2ᵈ) and its first two time derivatives, ``out`` (N, 3), from
    the Taylor coefficients ``tay`` (5, N) of θ2ᵈ, by jet arithmetic (ratio = J2/k [s²])."""
    for i in range(tay.shape[1]):
        a = ratio * jderiv2(tay[:, i].copy(), 2)
        b = _jasin(a, 2)
        out[i, 0] = b[0]
        out[i, 1] = b[1]
        out[i, 2] = 2.0 * b[2]


def flat_reference(
    model: ElasticShaftModel, trajectory: ArctanTrajectory, t: np.ndarray, midpoints: bool = True
) -> ReferenceTrajectory:
    """Exact inverse dynamics from the flat output θ2ᵈ(t) [rad], pointwise in time (c = 0).

    From the rotor's equation J2 θ̈2 = k sin(θ1 − θ2): θ1 = θ2ᵈ + asin(J2 θ̈2ᵈ / k); then
    τ = J1 θ̈1 + k sin(θ1 − θ2ᵈ). θ1's derivatives up to the second (which need θ2ᵈ to the 4th)
    come from Taylor-mode differentiation (``ctc_gym._jets``). The rim points follow from the
    angles; the multipliers λ (N, 2) [N/m] solve the equations of motion in natural coordinates
    in the least-squares sense (exactly, for the radial components), and ``residual`` [N] is the
    largest of |M q̈ + Φ_qᵀλ − Q − H τ|, |φ(q)| and |Φ_q q̇| over the samples. (It checks the
    algebra — the rotor's equation with the asin law, the circles, the rim points' kinematics — not
    that θ̇1, θ̈1 are θ1's derivatives: the jets make them so, and the tests check it.)

    ``t``: (N,) sample times [s]. ``midpoints``: also check, between the samples, that the twist
    stays within ±90° (|J2 θ̈2ᵈ / k| < 1).

    Returns a :class:`ReferenceTrajectory` with ``q``, ``qdot``, ``qddot`` (N, 4), ``force`` (N,)
    = τ [N m], ``lam`` (N, 2) and ``derived`` θ1, θ2 (unwrapped, continuous in t) and the twist
    Δθ = θ2 − θ1 [rad] with their rates and accelerations; ``extras["max_twist_ratio"]`` holds
    max |J2 θ̈2ᵈ / k| = max |sin Δθ|.

    Raises ``ValueError`` if the model has damping (c ≠ 0: θ2 is then no flat output), if the
    move needs a twist of 90° or more (|J2 θ̈2ᵈ / k| ≥ 1: the spring cannot pass the torque), or if
    the result is not finite or misses its equations by more than ``RESIDUAL_RTOL``.
    """
    if not isinstance(model, ElasticShaftModel):
        raise ValueError(f"model must be an ElasticShaftModel; got {type(model).__name__}")
    if not isinstance(trajectory, ArctanTrajectory):
        raise ValueError(f"trajectory must be an ArctanTrajectory of θ2ᵈ; got {type(trajectory).__name__}")
    c = model.param("c")
    if c != 0.0:
        raise ValueError(
            f"model.c = {c:g} N m s/rad: the damped shaft has no exact reference from θ2 (with c ≠ 0 "
            "θ2 has relative degree 3 and the twist follows the first-order ODE k sin β + c β̇ = "
            "J2 θ̈2, not an algebraic law); use c = 0 for the reference"
        )
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError("t must be a non-empty array of finite times")
    J1, J2, k, r = (model.param(name) for name in ("J1", "J2", "k", "r"))
    ratio = J2 / k
    mid = 0.5 * (t[1:] + t[:-1]) if (t.size > 1 and midpoints) else t[:0]
    t_all = np.concatenate([t, mid])
    with np.errstate(all="ignore"):  # a move too steep overflows: refused below
        tay = np.ascontiguousarray(trajectory.taylor(t_all, 4))  # (5, N + N_mid)
    if not np.all(np.isfinite(tay)):
        raise ValueError("trajectory: the move is too steep (its derivatives are not finite)")
    sin_max = float(np.max(np.abs(ratio * 2.0 * tay[2])))  # |J2 θ̈2ᵈ / k| = |sin Δθ|
    if not sin_max < 1.0:
        raise ValueError(
            f"trajectory: the move needs a twist of 90 degrees or more (max |J2 θ̈2ᵈ / k| = "
            f"{sin_max:.3g} >= 1 with J2 = {J2:g} kg m^2, k = {k:g} N m/rad): the shaft cannot pass "
            "the torque; slow the move down or stiffen the shaft"
        )
    N = t.size
    beta = np.empty((N, 3))  # β = θ1 − θ2 = −Δθ, β̇, β̈
    with np.errstate(all="ignore"):
        _lead_jets(tay[:, :N], ratio, beta)
    pd = trajectory(t, 2)  # θ2ᵈ, θ̇2ᵈ, θ̈2ᵈ (3, N)
    th1, w1, a1 = pd[0] + beta[:, 0], pd[1] + beta[:, 1], pd[2] + beta[:, 2]
    th2, w2, a2 = pd[0], pd[1], pd[2]
    tau = J1 * a1 + k * np.sin(beta[:, 0])  # motor: J1 θ̈1 = τ + k sin(θ2 − θ1) = τ − k sin β
    if not (np.all(np.isfinite(beta)) and np.all(np.isfinite(tau))):
        raise ValueError("trajectory: the move is too steep for the shaft (its reference is not finite)")
    q, qd = model.state_from_minimal(th1, th2, w1, w2)
    qdd = np.empty_like(q)
    for j, (th, w, a) in enumerate(((th1, w1, a1), (th2, w2, a2))):
        cs, sn = np.cos(th), np.sin(th)
        qdd[:, 2 * j] = -r * (cs * w * w + sn * a)
        qdd[:, 2 * j + 1] = r * (cs * a - sn * w * w)
    # λ from the equations of motion: Φ_qᵀλ = Q + H τ − M q̈ (least squares; exact radially).
    phiq = model.phi_q(q)  # (N, 2, 4)
    Q = model.gen_force(q, qd)  # (N, 4)
    Hu = model.input_matrix(q)[:, :, 0] * tau[:, None]  # (N, 4)
    rhs = Q + Hu - qdd @ model.mass_matrix
    # The two rows of Φ_q have disjoint supports: the least-squares λ is one projection per row.
    lam = np.einsum("nij,nj->ni", phiq, rhs) / np.einsum("nij,nij->ni", phiq, phiq)
    res = qdd @ model.mass_matrix + np.einsum("nij,ni->nj", phiq, lam) - Q - Hu
    vel = np.einsum("nij,nj->ni", phiq, qd)
    residual = float(max(np.max(np.abs(res)), np.max(np.abs(model.phi(q))), np.max(np.abs(vel))))
    scale = 1.0 + float(np.max(np.abs(Hu)))
    if not residual <= RESIDUAL_RTOL * scale:  # also catches NaN
        raise ValueError(
            f"trajectory: the shaft's reference does not satisfy its equations of motion "
            f"(residual {residual:.3g} N); the move is too steep"
        )
    return ReferenceTrajectory(
        t=t,
        q=q,
        qdot=qd,
        qddot=qdd,
        force=tau,
        lam=lam,
        residual=residual,
        iterations=0,
        coordinate_names=model.coordinate_names,
        derived={
            "theta1": Derived(th1, w1, a1),
            "theta2": Derived(th2, w2, a2),
            "twist": Derived(-beta[:, 0], -beta[:, 1], -beta[:, 2]),
        },
        extras={"max_twist_ratio": sin_max},
    )


# ------------------------------------------------------------------ the task, for the registry
def _scene(q: np.ndarray, desired: np.ndarray, applied: np.ndarray) -> RenderScene:
    """The two disks side by side (motor left, rotor right), each with its rim point, and the
    rotor's desired rim point."""
    x1, y1, x2, y2 = (float(v) for v in q)
    r = math.hypot(x1, y1) or 1.0
    s = 0.3 / r  # drawn radius 0.3 m
    c1, c2 = (-0.5, 0.0), (0.5, 0.0)
    p1, p2 = (c1[0] + s * x1, s * y1), (c2[0] + s * x2, s * y2)
    d = float(desired[0])
    return RenderScene(
        bodies=((c1[0], 0.0, 0.04, 0.04), (c2[0], 0.0, 0.04, 0.04)),
        masses=(p1, p2),
        links=((c1, p1), (c2, p2), (c1, c2)),
        targets=((c2[0] + 0.3 * math.cos(d), 0.3 * math.sin(d)),),
        arrows=((c1[0], -0.4, 10.0 * float(applied[0])),),
        label=f"twist {math.degrees(math.atan2(x1 * y2 - y1 * x2, x1 * x2 + y1 * y2)):+.2f} deg",
    )


def _servo():
    from ..servo import angle_servo

    return angle_servo(-1, -1, 2, 3)  # θ2 = atan2(y2, x2)


SYSTEM = register(
    System(
        name="elastic_shaft",
        stem="ElasticShaft",
        model=ElasticShaftModel,
        title="A motor and a rotor joined by an elastic shaft (one torque, the rotor angle tracked)",
        description=(
            "A motor disk (J1 = 0.01 kg·m², torque τ) drives a rotor disk (J2 = 0.03 kg·m²) through a "
            "torsional spring (k = 2 N·m/rad) and an optional damper. Each disk is one rim point in "
            "natural coordinates, q = [x1, y1, x2, y2], with two constraints (the rims); the spring "
            "energy k(1 − cos Δθ) follows from the rim points. The output, the rotor angle θ2, is not a "
            "coordinate: the servo constraint is h(q) = atan2(y2, x2) = θ2ᵈ(t), of relative degree 4 "
            "(τ ≈ (J1 + J2) θ̈2 + J1 J2 θ2⁽⁴⁾/k), solved by the general-servo controller."
        ),
        outputs=(Quantity("theta2", "rad", 0.01, "θ2", "rotor angle", (-math.pi, math.pi)),),
        derived=(
            Quantity("theta1", "rad", 0.05, "θ1", "motor angle", (-math.pi, math.pi)),
            Quantity("theta2", "rad", 0.05, "θ2", "rotor angle", (-math.pi, math.pi)),
            Quantity("twist", "rad", 0.05, "Δθ", "shaft twist θ2 − θ1", (-math.pi, math.pi)),
        ),
        figure="Fig. 1(b)",
        cases=("shaft", "shaft_saturated"),
        history=(
            "The old names of ctc-gym 0.2.0 and before (no aliases kept): the reward term was "
            '`reward_swing`, the tracking termination `"payload_off_path"`.',
        ),
        scene=_scene,
        param_units=("kg m^2", "kg m^2", "N m/rad", "N m s/rad", "m"),
        servo=_servo(),
    )
)
