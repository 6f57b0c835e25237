"""A planar ACROBOTER (paper Fig. 1(d)): climber, main cable, cable connector, two secondary
cables and a swinging unit with a ducted fan, in natural coordinates (five inputs).

The vertical x–z plane, z up, gravity −g e_z. A climber unit A of mass m_A runs on a horizontal
ceiling rail at z = 0, pushed by the force F_A. A main cable of length ℓ0, wound by a winch of
reflected inertia m_w0, hangs from A to the cable connector C (a point mass m_C). Two secondary
cables of lengths ℓ1, ℓ2, wound by winches of reflected inertias m_w1, m_w2 (mounted on C), run
from C to the points P1, P2 of the swinging unit: a rigid body of mass m and inertia J about its
centre G. The body is described by G and one body point B at the distance d from G (its axis
e_b = (B − G)/d, "right" when the body is level); its normal is e_n = R90 e_b (up when level),
R90 = [[0, −1], [1, 0]]. The cables attach at

    P1 = G − a e_b + b e_n,   P2 = G + a e_b + b e_n,       (a: half-spacing, b: height above G)

which is linear in (G, B): P_i = G + α_i (B − G) + β R90 (B − G), α1 = −a/d, α2 = a/d, β = b/d,
so P_i = K_G,i G + K_B,i B with K_G = (1 − α) I − β R90 and K_B = α I + β R90 (constant).

Coordinates ``q = [xA, xC, zC, ℓ0, xG, zG, xB, zB, ℓ1, ℓ2]`` (m, n = 10). Four geometric
constraints (m = 4), with w_i = P_i − C:

    φ0 = ½[(xC − xA)² + zC² − ℓ0²]        main cable        Φ_q: [xA − xC, xC − xA, zC, −ℓ0]
    φi = ½[|w_i|² − ℓi²],  i = 1, 2       secondary cables  Φ_q: [−w_i (C), w_iᵀK_G (G),
                                                                  w_iᵀK_B (B), −ℓi (ℓi)]
    φ3 = ½[|B − G|² − d²]                 body              Φ_q: [G − B (G), B − G (B)]

    Φ̇_q q̇ = [(ẋC − ẋA)² + żC² − ℓ̇0²,  |ẇ1|² − ℓ̇1²,  |ẇ2|² − ℓ̇2²,  |Ḃ − Ġ|²]

Ten coordinates, four constraints: six degrees of freedom (climber 1, connector 2, body 3; the
cable lengths follow from the geometry).

Mass matrix (constant). On φ3 = 0 the body's rotation energy is ½ J θ̇² = ½ b_J |Ḃ − Ġ|² with
b_J = J/d² (as in the planar quadrotor), so

    M = diag(m_A, m_C, m_C, m_w0, [[(m + b_J) I₂, −b_J I₂], [−b_J I₂, b_J I₂]], m_w1, m_w2)

Applied forces. Gravity on C and G: Q = [0, 0, −m_C g, 0, 0, −m g, 0, 0, 0, 0] (no velocity
dependence, ∂Q/∂q = ∂Q/∂q̇ = 0; the winch drums turn about horizontal axes and do no work against
gravity, as in the hoisting crane). Inputs u = [F_A, W0, W1, W2, T] (N): the climber's force along
+x; the three winch forces along +ℓ_i (a positive W pays the cable out; holding the load needs
W_i < 0, W_i = −tension at rest); the fan thrust T along +e_b, its line of action through G
(a reversible ducted fan: T of either sign). From the virtual work
δW = F_A δxA + Σ W_i δℓ_i + T e_b·δG:

    H(q) = [e_0 | e_3 | e_8 | e_9 | (B − G)/d on the xG, zG rows]        (10 x 5)

(e_k the k-th unit vector). H depends on q through the fan's column, so the contraction term is
∂(Φ_qᵀλ − H u)/∂q = Σ λ_i Φ_qq,i + (T/d) [[I, −I], [0, 0]] on the (G, B) rows and columns.
The multipliers of the cables are tensions per unit length: the tension of cable i is
t_i = λ_i ℓ_i (λ_i > 0 for a taut cable); λ3 is the body constraint's internal force (through
the attachments it also carries the secondary cables' pull on the B coordinate).

Servo constraints (five, one per input), all on coordinates, so q_c = S_cᵀ q in closed form:

    h(q) = [xA, ℓ0, xG, zG, zB]  (indices 0, 3, 4, 5, 7),    q_u = [xC, zC, xB, ℓ1, ℓ2]

The task names four quantities — the swinging unit's position (xG, zG) and orientation and the
climber's position xA — for five inputs; the fifth output is the main cable length ℓ0, the
quantity the main winch sets directly. The orientation is given by the body point's height: on
the constraint zB − zG = d sin θ with θ = atan2(zB − zG, xB − xG) the body's tilt (positive when
B is above G), so zB fixes θ uniquely within |θ| < 90° (xB > xG), the range the reference
accepts (``MAX_TILT``). The alternatives were weighed: xC as the fifth output makes the inverse
dynamics singular in the hanging pose (with A above C the main cable's tension has no horizontal
part, so the connector's horizontal balance cannot involve it: the 10 x 10 matrix the reference
solves has condition 2e16 there, 15 with ℓ0), and the flat output (xC, zC, xG, zG, θ) — from which
everything follows algebraically, as for the hoisting crane — does not contain the climber's
position.

Internal dynamics. With the five outputs fixed, one degree of freedom is left: the swing of the
connector on its circle about A, ψ = atan2(xC − xA, −zC) (C = A + ℓ0 (sin ψ, −cos ψ)). The body's
three equations fix t1, t2 and T from the pose (the two secondary cables meet at C, so only the
fan has a moment about C: it holds the body's weight when C is not above G), and the connector's
tangential equation is the internal dynamics. Linearised about the hanging equilibrium (A, C, G
on one vertical, h = zC − zG):

    m_C ℓ0 ψ̈ = −g [m ℓ0 / h + m + m_C] ψ,

an undamped oscillation, eigenvalues ±iω with ω² = g (m ℓ0/h + m + m_C)/(m_C ℓ0): for the
defaults (h = 0.55 m) ω = 10.97 rad/s (``internal_frequency``). Bounded, not decaying: a
(marginally stable) centre, so the inverse dynamics exists with bounded inputs, and no ε-method
is needed. The reference (:func:`internal_reference`) integrates this internal ODE numerically.
"""

from __future__ import annotations

import math
from collections import OrderedDict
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
_MA, _MC, _MW0, _M, _J, _D, _A, _B, _MW1, _MW2, _G = range(11)

#: Accepted moments of inertia of the swinging unit about G [kg m^2].
INERTIA_RANGE = (1e-5, 1e2)
#: Accepted distances d from G to the body point B [m].
ARM_RANGE = (1e-2, 2.0)
#: Accepted half-spacings a of the cable attachments along the body axis [m].
SPACING_RANGE = (1e-2, 2.0)
#: Accepted heights b of the cable attachments above G, along the body normal [m].
HEIGHT_RANGE = (-1.0, 1.0)
#: Thrust range of the default reversible ducted fan [N]: |T| <= 5 N.
FAN_THRUST_MAX = 5.0
#: Largest body tilt the reference accepts [rad] (zB encodes θ only within ±90°).
MAX_TILT = math.radians(75.0)
#: Smallest cable tension the reference accepts [N]: a cable cannot push.
MIN_TENSION = 0.0


@njit(cache=True)
def _attach(q, p, i):
    """Point P_i (i = 1 left, 2 right) of the body, (x, z) [m]; the same linear map of (Ġ, Ḃ)
    gives Ṗ_i, of (G̈, B̈) P̈_i."""
    alpha = (-1.0 if i == 1 else 1.0) * p[_A] / p[_D]
    beta = p[_B] / p[_D]
    rx = q[6] - q[4]
    rz = q[7] - q[5]
    return q[4] + alpha * rx - beta * rz, q[5] + alpha * rz + beta * rx


@njit(cache=True)
def _dcoef(r, c, alpha, beta):
    """Entry (r, c) of D_i = [−I, K_G, K_B] (2 x 6), with w_i = D_i (C, G, B)."""
    blk = c // 2
    j = c % 2
    if blk == 0:
        return -1.0 if r == j else 0.0
    if blk == 1:  # K_G = [[1 − α, β], [−β, 1 − α]]
        if r == j:
            return 1.0 - alpha
        return beta if r == 0 else -beta
    if r == j:  # K_B = [[α, −β], [β, α]]
        return alpha
    return -beta if r == 0 else beta


@njit(cache=True)
def _phi(q, p, out):
    dx = q[1] - q[0]
    out[0] = 0.5 * (dx * dx + q[2] * q[2] - q[3] * q[3])
    for i in (1, 2):
        px, pz = _attach(q, p, i)
        wx = px - q[1]
        wz = pz - q[2]
        out[i] = 0.5 * (wx * wx + wz * wz - q[7 + i] * q[7 + i])
    rx = q[6] - q[4]
    rz = q[7] - q[5]
    out[3] = 0.5 * (rx * rx + rz * rz - p[_D] * p[_D])


@njit(cache=True)
def _phi_q(q, p, out):
    for i in range(4):
        for j in range(10):
            out[i, j] = 0.0
    out[0, 0] = q[0] - q[1]
    out[0, 1] = q[1] - q[0]
    out[0, 2] = q[2]
    out[0, 3] = -q[3]
    beta = p[_B] / p[_D]
    for i in (1, 2):
        alpha = (-1.0 if i == 1 else 1.0) * p[_A] / p[_D]
        px, pz = _attach(q, p, i)
        wx = px - q[1]
        wz = pz - q[2]
        out[i, 1] = -wx
        out[i, 2] = -wz
        # wᵀ K_G, K_G = [[1 − α, β], [−β, 1 − α]];  wᵀ K_B, K_B = [[α, −β], [β, α]]
        out[i, 4] = wx * (1.0 - alpha) - wz * beta
        out[i, 5] = wx * beta + wz * (1.0 - alpha)
        out[i, 6] = wx * alpha + wz * beta
        out[i, 7] = -wx * beta + wz * alpha
        out[i, 7 + i] = -q[7 + i]
    rx = q[6] - q[4]
    rz = q[7] - q[5]
    out[3, 4] = -rx
    out[3, 5] = -rz
    out[3, 6] = rx
    out[3, 7] = rz


@njit(cache=True)
def _gamma(q, v, p, out):
    dv = v[1] - v[0]
    out[0] = dv * dv + v[2] * v[2] - v[3] * v[3]
    for i in (1, 2):
        px, pz = _attach(v, p, i)  # P_i is linear in (G, B): Ṗ_i is the same map of (Ġ, Ḃ)
        wx = px - v[1]
        wz = pz - v[2]
        out[i] = wx * wx + wz * wz - v[7 + i] * v[7 + i]
    wx = v[6] - v[4]
    wz = v[7] - v[5]
    out[3] = wx * wx + wz * wz


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    # Σ λ_i Φ_qq,i − ∂(H u)/∂q, with φ_i = ½|D_i x|² − ½ℓ_i² on x = (C, G, B), D_i = [−I, K_G, K_B]
    for i in range(10):
        for j in range(10):
            out[i, j] = 0.0
    a = lam[0]
    out[0, 0] = a
    out[0, 1] = -a
    out[1, 0] = -a
    out[1, 1] = a
    out[2, 2] = a
    out[3, 3] = -a
    beta = p[_B] / p[_D]
    for i in (1, 2):
        alpha = (-1.0 if i == 1 else 1.0) * p[_A] / p[_D]
        li = lam[i]
        for r in range(6):
            qr = r + 1 if r < 2 else r + 2  # (C, G, B) -> indices 1, 2, 4, 5, 6, 7 of q
            for c in range(6):
                qc = c + 1 if c < 2 else c + 2
                dd = _dcoef(0, r, alpha, beta) * _dcoef(0, c, alpha, beta)
                dd += _dcoef(1, r, alpha, beta) * _dcoef(1, c, alpha, beta)
                out[qr, qc] += li * dd
        out[7 + i, 7 + i] -= li
    b3 = lam[3]
    for k in range(2):
        out[4 + k, 4 + k] += b3
        out[4 + k, 6 + k] -= b3
        out[6 + k, 4 + k] -= b3
        out[6 + k, 6 + k] += b3
    # H u on the G rows is T (B − G)/d: ∂/∂G = −T/d I, ∂/∂B = T/d I (subtracted)
    c = u[4] / p[_D]
    for k in range(2):
        out[4 + k, 4 + k] += c
        out[4 + k, 6 + k] -= c


@njit(cache=True)
def _gen_force(q, v, p, out):
    for i in range(10):
        out[i] = 0.0
    out[2] = -p[_MC] * p[_G]
    out[5] = -p[_M] * p[_G]


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    for i in range(10):
        for j in range(10):
            dq[i, j] = 0.0
            dv[i, j] = 0.0


@njit(cache=True)
def _input_matrix(q, p, out):
    for i in range(10):
        for j in range(5):
            out[i, j] = 0.0
    out[0, 0] = 1.0
    out[3, 1] = 1.0
    out[8, 2] = 1.0
    out[9, 3] = 1.0
    out[4, 4] = (q[6] - q[4]) / p[_D]
    out[5, 4] = (q[7] - q[5]) / p[_D]


@njit(cache=True)
def _derived(q, p, out):
    out[0] = math.atan2(q[7] - q[5], q[6] - q[4])  # body tilt θ
    out[1] = math.atan2(q[1] - q[0], -q[2])  # main cable swing ψ from the vertical


ACROBOTER_KERNELS = ModelKernels(
    phi=_phi,
    phi_q=_phi_q,
    gamma=_gamma,
    contraction=_contraction,
    gen_force=_gen_force,
    gen_force_jac=_gen_force_jac,
    input_matrix=_input_matrix,
    derived=_derived,
)


class AcroboterModel(NatCoordModel):
    """Planar ACROBOTER: climber, main cable, connector, two secondary cables and a swinging unit
    with a ducted fan (see the module docstring).

    Args:
        m_A: climber mass [kg], in ``MASS_RANGE``.
        m_C: cable connector mass [kg], in ``MASS_RANGE``.
        m_w0: reflected inertia J/r² of the main winch [kg], in ``MASS_RANGE``.
        m: swinging unit mass [kg], in ``MASS_RANGE``.
        J: swinging unit inertia about G [kg m²], in ``INERTIA_RANGE``.
        d: distance from G to the body point B [m], in ``ARM_RANGE``.
        a: half-spacing of the secondary cables' attachments along the body axis [m], in
            ``SPACING_RANGE``.
        b: height of the attachments above G along the body normal [m], in ``HEIGHT_RANGE``.
        m_w1, m_w2: reflected inertias of the secondary winches [kg], in ``MASS_RANGE``.
        g: gravity [m/s²], in ``GRAVITY_RANGE``.
        prefix: name of the parameter block in error messages (``model.m_A`` ...).

    Defaults: a 5 kg climber, a 0.5 kg connector, a 2 kg swinging unit (J = 0.05 kg m², 0.3 m
    between the attachments, 0.15 m above G), 0.1 kg reflected inertia per winch. Hanging at rest
    (``hanging_state``: ℓ0 = 1 m, the attachments 0.4 m below C, ℓ1 = ℓ2 = 0.427 m) the main
    cable carries (m + m_C) g = 24.5 N, each secondary cable 10.48 N; the fan (|T| <=
    ``FAN_THRUST_MAX``) carries nothing.

    The attachments sit well above G on purpose: with the winch forces held constant, a cable
    pair meeting at C lets the body roll like a picture frame on a wire over a nail, about the
    centre of curvature of the ellipse |P1 − C| + |P2 − C| = const (foci P1, P2), which lies a²/c_v
    below the attachment bar (c_v the bar's depth below C). That roll is stable only
    with G below it, b > a²/c_v (here 0.15 > 0.056 m). With a = 0.2, b = 0.05 m it is not: the
    open-loop plant about the hanging pose then has the real eigenvalues ±4.01 1/s.
    """

    name: ClassVar[str] = "acroboter"
    coordinate_names: ClassVar[tuple[str, ...]] = ("xA", "xC", "zC", "l0", "xG", "zG", "xB", "zB", "l1", "l2")
    coordinate_units: ClassVar[tuple[str, ...]] = ("m",) * 10
    input_names: ClassVar[tuple[str, ...]] = ("FA", "W0", "W1", "W2", "T")
    input_units: ClassVar[tuple[str, ...]] = ("N",) * 5
    num_constraints: ClassVar[int] = 4
    controlled: ClassVar[tuple[int, ...]] = (0, 3, 4, 5, 7)
    param_names: ClassVar[tuple[str, ...]] = (
        "m_A",
        "m_C",
        "m_w0",
        "m",
        "J",
        "d",
        "a",
        "b",
        "m_w1",
        "m_w2",
        "g",
    )
    derived_names: ClassVar[tuple[str, ...]] = ("theta", "psi")
    derived_units: ClassVar[tuple[str, ...]] = ("rad", "rad")
    kernels: ClassVar[ModelKernels] = ACROBOTER_KERNELS
    # Gains per coordinate [xA, xC, zC, l0, xG, zG, xB, zB, l1, l2]: K ≈ diag(M) · (ω², 2ω) with
    # ω = 5 rad/s (a critically damped 0.4 s error decay per unit of each coordinate's mass):
    # M_xA = 5, M_C = 0.5, M_winch = 0.1, M_GG = m + J/d² = 4.222, M_BB = J/d² = 2.222 kg.
    default_gains: ClassVar[tuple] = (
        (125.0, 12.5, 12.5, 2.5, 105.56, 105.56, 55.56, 55.56, 2.5, 2.5),
        (50.0, 5.0, 5.0, 1.0, 42.22, 42.22, 22.22, 22.22, 1.0, 1.0),
    )
    default_force_scale: ClassVar[float] = 25.0  # one unit of action: about the main cable's load

    def __init__(
        self,
        m_A: float = 5.0,  # [kg]
        m_C: float = 0.5,  # [kg]
        m_w0: float = 0.1,  # [kg]
        m: float = 2.0,  # [kg]
        J: float = 0.05,  # [kg m^2]
        d: float = 0.15,  # [m]
        a: float = 0.15,  # [m]
        b: float = 0.15,  # [m]
        m_w1: float = 0.1,  # [kg]
        m_w2: float = 0.1,  # [kg]
        g: float = 9.81,  # [m/s^2]
        *,
        prefix: str = "model",
    ) -> None:
        ranges = {
            "m_A": MASS_RANGE,
            "m_C": MASS_RANGE,
            "m_w0": MASS_RANGE,
            "m": MASS_RANGE,
            "J": INERTIA_RANGE,
            "d": ARM_RANGE,
            "a": SPACING_RANGE,
            "b": HEIGHT_RANGE,
            "m_w1": MASS_RANGE,
            "m_w2": MASS_RANGE,
            "g": GRAVITY_RANGE,
        }
        given = {"m_A": m_A, "m_C": m_C, "m_w0": m_w0, "m": m, "J": J, "d": d, "a": a, "b": b}
        given.update(m_w1=m_w1, m_w2=m_w2, g=g)
        values = [in_range(f"{prefix}.{k}", given[k], *ranges[k]) for k in self.param_names]
        self.params = np.array(values, dtype=np.float64)
        self.params.setflags(write=False)
        bj = self.b_J
        body = np.kron(np.array([[values[_M] + bj, -bj], [-bj, bj]]), np.eye(2))
        M = np.zeros((10, 10))
        M[0, 0] = values[_MA]
        M[1, 1] = M[2, 2] = values[_MC]
        M[3, 3] = values[_MW0]
        M[4:8, 4:8] = body
        M[8, 8] = values[_MW1]
        M[9, 9] = values[_MW2]
        self.mass_matrix = M + 0.0  # + 0.0: no −0 entries
        self.mass_matrix.setflags(write=False)

    @property
    def b_J(self) -> float:
        """J/d² [kg]: the body's inertia reduced to the body point B."""
        return float(self.params[_J] / self.params[_D] ** 2)

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """{"theta": body tilt, "psi": main cable swing} [rad] for q of shape (..., 10):
        θ = atan2(zB − zG, xB − xG), ψ = atan2(xC − xA, −zC)."""
        q = np.asarray(q, dtype=np.float64)
        return {
            "theta": np.arctan2(q[..., 7] - q[..., 5], q[..., 6] - q[..., 4]),
            "psi": np.arctan2(q[..., 1] - q[..., 0], -q[..., 2]),
        }

    def attachment_points(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """P1 and P2, each (..., 2) [m], of q (..., 10)."""
        q = np.asarray(q, dtype=np.float64)
        a, b, d = self.param("a"), self.param("b"), self.param("d")
        G, r = q[..., 4:6], (q[..., 6:8] - q[..., 4:6]) / d
        nrm = np.stack([-r[..., 1], r[..., 0]], axis=-1)
        return G - a * r + b * nrm, G + a * r + b * nrm

    def internal_frequency(self, zC: float = -1.0, zG: float = -1.55) -> float:
        """ω [rad/s] of the internal dynamics linearised about the hanging equilibrium with the
        connector at zC and the centre at zG [m] (ℓ0 = −zC, h = zC − zG; module docstring)."""
        l0, h = -zC, zC - zG
        mC, m = self.param("m_C"), self.param("m")
        return math.sqrt(self.param("g") * (m * l0 / h + m + mC) / (mC * l0))

    def hanging_state(
        self, xA: float = 0.0, l0: float = 1.0, zG: float = -1.55, theta: float = 0.0
    ) -> np.ndarray:
        """The configuration q (10,) [m] at rest with A, C and G on one vertical, C at depth ℓ0 and
        the body tilted by θ [rad] (the secondary cable lengths follow)."""
        d = self.param("d")
        q = np.array([xA, xA, -l0, l0, xA, zG, xA + d * math.cos(theta), zG + d * math.sin(theta), 0.0, 0.0])
        P1, P2 = self.attachment_points(q)
        q[8] = float(np.hypot(*(P1 - q[1:3])))
        q[9] = float(np.hypot(*(P2 - q[1:3])))
        return q

    def state_from_minimal(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Natural coordinates (q, q̇), each (..., 10), from the minimal state ``y`` (..., 12) =
        [xA, ℓ0, ψ, xG, zG, θ] and their rates (m, rad, m/s, rad/s)."""
        y = np.asarray(y, dtype=np.float64)
        d = self.param("d")
        xA, l0, psi, xG, zG, th = (y[..., k] for k in range(6))
        vA, vl, wpsi, vxG, vzG, wth = (y[..., 6 + k] for k in range(6))
        sp, cp, st, ct = np.sin(psi), np.cos(psi), np.sin(th), np.cos(th)
        q = np.stack(
            [xA, xA + l0 * sp, -l0 * cp, l0, xG, zG, xG + d * ct, zG + d * st, 0 * xA, 0 * xA], axis=-1
        )
        qd = np.stack(
            [
                vA,
                vA + vl * sp + l0 * cp * wpsi,
                -vl * cp + l0 * sp * wpsi,
                vl,
                vxG,
                vzG,
                vxG - d * st * wth,
                vzG + d * ct * wth,
                0 * xA,
                0 * xA,
            ],
            axis=-1,
        )
        C, Cd = q[..., 1:3], qd[..., 1:3]
        for i, (P, Pd) in enumerate(zip(self.attachment_points(q), self.attachment_points(qd)), start=8):
            w, wd = P - C, Pd - Cd
            ell = np.sqrt(np.sum(w * w, axis=-1))
            q[..., i] = ell
            qd[..., i] = np.sum(w * wd, axis=-1) / ell
        return q, qd

    @staticmethod
    def trajectory_from_dict(data: dict[str, Any]) -> Any:
        """A :class:`~ctc_gym.trajectory.PathTrajectory` of (xA, l0, xG, zG, zB); {} gives
        ``TRANSFER``."""
        from ..trajectory import PathTrajectory

        return PathTrajectory.from_dict(data or TRANSFER, ("xA", "l0", "xG", "zG", "zB"))

    def analytical_reference(self, trajectory: Any, t: np.ndarray, **kwargs: Any) -> ReferenceTrajectory:
        """The exact inverse dynamics at times ``t`` by the internal ODE (see
        :func:`internal_reference`)."""
        return internal_reference(self, trajectory, t, **kwargs)


#: Transfer of the swinging unit 1 m sideways and 0.2 m up in 6 s with the climber following and
#: the main winch lifting 0.2 m (all moves k = 2 1/s, centred at 3 s; at 6 s they are 89.5 %
#: complete), while the body tilts to 0.241 rad = 13.8° (zB rises 0.04 m more than zG). The
#: climber leads the unit by 0.1 s, so the fan works. Reference inputs (test_acroboter measures
#: them): F_A in [−3.64, 4.95] N, W0 in [−24.88, −24.50] N, W1 in [−10.48, −8.89] N, W2 in
#: [−11.92, −10.48] N, T in [−2.74, 1.19] N; the connector swings within ±0.043 rad.
TRANSFER = {
    "duration": 6.0,
    "xA": {"x0": 0.0, "moves": [{"distance": 1.0, "steepness": 2.0, "center": 2.9}]},
    "l0": {"x0": 1.0, "moves": [{"distance": -0.2, "steepness": 2.0, "center": 3.0}]},
    "xG": {"x0": 0.0, "moves": [{"distance": 1.0, "steepness": 2.0, "center": 3.0}]},
    "zG": {"x0": -1.55, "moves": [{"distance": 0.2, "steepness": 2.0, "center": 3.0}]},
    "zB": {"x0": -1.55, "moves": [{"distance": 0.24, "steepness": 2.0, "center": 3.0}]},
}

#: Tasks by name, in the config form of :meth:`AcroboterModel.trajectory_from_dict`.
TASKS = {"transfer": TRANSFER}


def task(name: str) -> Any:
    """The desired outputs of a named task (``TASKS``) as a PathTrajectory."""
    if name not in TASKS:
        raise ValueError(f"unknown ACROBOTER task {name!r}; known: {sorted(TASKS)}")
    return AcroboterModel.trajectory_from_dict(TASKS[name])


# ------------------------------------------------------------------ the reference
#: RK4 step of the internal ODE [s]. Its global error is ~(ω hs)⁴: 1e-12 rad at ω = 12 rad/s;
#: halving it changes the reference by < 1e-12 (test_acroboter).
ODE_STEP = 5e-4
#: Largest accepted residual of the reference's equations, relative to 1 + max |u| [N].
RESIDUAL_RTOL = 1e-9


@njit(cache=True)
def _kinematics(y, psi, psid, psidd, p, q, qd, qdd):
    """q, q̇, q̈ (10,) from the outputs ``y`` (3, 5) = [xA, ℓ0, xG, zG, zB] and their first two
    time derivatives, and the swing angle ψ, ψ̇, ψ̈. Returns (θ, θ̇, θ̈)."""
    d = p[_D]
    s = (y[0, 4] - y[0, 3]) / d
    sd = (y[1, 4] - y[1, 3]) / d
    sdd = (y[2, 4] - y[2, 3]) / d
    c = math.sqrt(1.0 - s * s)
    th = math.asin(s)
    thd = sd / c
    thdd = (sdd + s * thd * thd) / c
    sp, cp = math.sin(psi), math.cos(psi)
    l0, l0d, l0dd = y[0, 1], y[1, 1], y[2, 1]
    q[0], qd[0], qdd[0] = y[0, 0], y[1, 0], y[2, 0]
    q[1] = y[0, 0] + l0 * sp
    q[2] = -l0 * cp
    qd[1] = y[1, 0] + l0d * sp + l0 * cp * psid
    qd[2] = -l0d * cp + l0 * sp * psid
    qdd[1] = y[2, 0] + l0dd * sp + 2.0 * l0d * cp * psid - l0 * sp * psid * psid + l0 * cp * psidd
    qdd[2] = -l0dd * cp + 2.0 * l0d * sp * psid + l0 * cp * psid * psid + l0 * sp * psidd
    q[3], qd[3], qdd[3] = l0, l0d, l0dd
    for k in range(2):
        q[4 + k], qd[4 + k], qdd[4 + k] = y[0, 2 + k], y[1, 2 + k], y[2, 2 + k]
    q[6] = y[0, 2] + d * c
    qd[6] = y[1, 2] - d * s * thd
    qdd[6] = y[2, 2] - d * (c * thd * thd + s * thdd)
    q[7], qd[7], qdd[7] = y[0, 4], y[1, 4], y[2, 4]
    for i in (1, 2):
        px, pz = _attach(q, p, i)
        vx, vz = _attach(qd, p, i)  # linear in (G, B)
        ax, az = _attach(qdd, p, i)
        wx, wz = px - q[1], pz - q[2]
        vx, vz = vx - qd[1], vz - qd[2]
        ax, az = ax - qdd[1], az - qdd[2]
        ell = math.sqrt(wx * wx + wz * wz)
        elld = (wx * vx + wz * vz) / ell
        q[7 + i] = ell
        qd[7 + i] = elld
        qdd[7 + i] = (vx * vx + vz * vz + wx * ax + wz * az - elld * elld) / ell
    return th, thd, thdd


@njit(cache=True)
def _inverse(y, psi, psid, p, mass, q, qd, qdd, lam, u):
    """The inverse dynamics at one instant: with the outputs ``y`` (3, 5) and the swing state
    (ψ, ψ̇) given, the ten equations M q̈ + Φ_qᵀλ − H u = Q are linear in (ψ̈, λ, u) (q̈ is affine
    in ψ̈); one 10 x 10 solve. Writes q, q̇, q̈ (10,), λ (4,), u (5,); returns ψ̈ (NaN if the
    system is not finite)."""
    q1 = np.empty(10)
    qd1 = np.empty(10)
    qdd1 = np.empty(10)
    _kinematics(y, psi, psid, 0.0, p, q, qd, qdd)
    _kinematics(y, psi, psid, 1.0, p, q1, qd1, qdd1)
    jac = np.empty((4, 10))
    hm = np.empty((10, 5))
    force = np.empty(10)
    _phi_q(q, p, jac)
    _input_matrix(q, p, hm)
    _gen_force(q, qd, p, force)
    A = np.empty((10, 10))
    rhs = np.empty(10)
    for i in range(10):
        s0 = 0.0
        s1 = 0.0
        for j in range(10):
            s0 += mass[i, j] * qdd[j]
            s1 += mass[i, j] * (qdd1[j] - qdd[j])
        rhs[i] = force[i] - s0
        A[i, 0] = s1
        for j in range(4):
            A[i, 1 + j] = jac[j, i]
        for j in range(5):
            A[i, 5 + j] = -hm[i, j]
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(rhs))):
        return np.nan
    x = np.linalg.solve(A, rhs)  # raises LinAlgError where the pose is singular
    psidd = x[0]
    for j in range(4):
        lam[j] = x[1 + j]
    for j in range(5):
        u[j] = x[5 + j]
    for i in range(10):
        qdd[i] += psidd * (qdd1[i] - qdd[i])
    return psidd


@njit(cache=True)
def _psi_accel(y, psi, psid, p, mass):
    q = np.empty(10)
    qd = np.empty(10)
    qdd = np.empty(10)
    lam = np.empty(4)
    u = np.empty(5)
    return _inverse(y, psi, psid, p, mass, q, qd, qdd, lam, u)


@njit(cache=True)
def _rk4(table, hs, psi0, psid0, p, mass, out):
    """Integrate ψ̈ = f(t, ψ, ψ̇) by RK4 with step ``hs`` (negative: backwards) over the outputs
    ``table`` (2K + 1, 3, 5) sampled every hs/2; writes (ψ, ψ̇) at the K + 1 nodes into ``out``."""
    out[0, 0] = psi0
    out[0, 1] = psid0
    x0 = psi0
    v0 = psid0
    for k in range(out.shape[0] - 1):
        ya = table[2 * k]
        ym = table[2 * k + 1]
        yb = table[2 * k + 2]
        a1 = _psi_accel(ya, x0, v0, p, mass)
        x2 = x0 + 0.5 * hs * v0
        v2 = v0 + 0.5 * hs * a1
        a2 = _psi_accel(ym, x2, v2, p, mass)
        x3 = x0 + 0.5 * hs * v2
        v3 = v0 + 0.5 * hs * a2
        a3 = _psi_accel(ym, x3, v3, p, mass)
        x4 = x0 + hs * v3
        v4 = v0 + hs * a3
        a4 = _psi_accel(yb, x4, v4, p, mass)
        x0 = x0 + hs / 6.0 * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
        v0 = v0 + hs / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        out[k + 1, 0] = x0
        out[k + 1, 1] = v0


@njit(cache=True)
def _partial_steps(ya, ym, yb, tau, nodes, p, mass, out):
    """One RK4 step of length tau[k] from each node state nodes[k] = (ψ, ψ̇) with the outputs at
    its start, middle and end (ya, ym, yb (N, 3, 5)); writes (ψ, ψ̇) into out (N, 2)."""
    for k in range(tau.shape[0]):
        h = tau[k]
        x0, v0 = nodes[k, 0], nodes[k, 1]
        if h == 0.0:
            out[k, 0], out[k, 1] = x0, v0
            continue
        a1 = _psi_accel(ya[k], x0, v0, p, mass)
        x2, v2 = x0 + 0.5 * h * v0, v0 + 0.5 * h * a1
        a2 = _psi_accel(ym[k], x2, v2, p, mass)
        x3, v3 = x0 + 0.5 * h * v2, v0 + 0.5 * h * a2
        a3 = _psi_accel(ym[k], x3, v3, p, mass)
        x4, v4 = x0 + h * v3, v0 + h * a3
        a4 = _psi_accel(yb[k], x4, v4, p, mass)
        out[k, 0] = x0 + h / 6.0 * (v0 + 2.0 * v2 + 2.0 * v3 + v4)
        out[k, 1] = v0 + h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)


@njit(cache=True)
def _inverse_batch(ys, states, p, mass, q, qd, qdd, lam, u, theta, psidd):
    """:func:`_inverse` at N instants: ys (N, 3, 5), states (N, 2) = (ψ, ψ̇); writes q, q̇, q̈
    (N, 10), λ (N, 4), u (N, 5), θ, θ̇, θ̈ (N, 3) and ψ̈ (N,)."""
    for k in range(ys.shape[0]):
        psidd[k] = _inverse(ys[k], states[k, 0], states[k, 1], p, mass, q[k], qd[k], qdd[k], lam[k], u[k])
        th, thd, thdd = _kinematics(ys[k], states[k, 0], states[k, 1], psidd[k], p, q[k], qd[k], qdd[k])
        theta[k, 0], theta[k, 1], theta[k, 2] = th, thd, thdd


def _outputs(trajectory: Any, t: np.ndarray) -> np.ndarray:
    """The desired outputs and their first two derivatives at ``t`` (N,): (N, 3, 5)."""
    with np.errstate(all="ignore"):
        y = np.asarray(trajectory(t, 2), dtype=np.float64)
    if y.shape != (3, 5, t.size):
        raise ValueError(
            f"trajectory must give (xA, l0, xG, zG, zB): derivatives of shape (3, 5, N); got {y.shape}"
        )
    return np.ascontiguousarray(np.moveaxis(y, 2, 0))


def _quasi_static_angle(model: AcroboterModel, y: np.ndarray) -> float:
    """The swing angle ψ at which the connector's tangential acceleration vanishes with ψ̇ = 0
    (the internal dynamics' balance point at one instant), by the secant method."""
    p, mass = model.params, np.ascontiguousarray(model.mass_matrix)
    x0, x1 = 0.0, 1e-3
    f0, f1 = _psi_accel(y, x0, 0.0, p, mass), _psi_accel(y, x1, 0.0, p, mass)
    for _ in range(50):
        if not (np.isfinite(f0) and np.isfinite(f1)) or f1 == f0:
            break
        x0, x1, f0 = x1, x1 - f1 * (x1 - x0) / (f1 - f0), f1
        f1 = _psi_accel(y, x1, 0.0, p, mass)
        if abs(x1 - x0) <= 1e-15:
            break
    if not np.isfinite(x1) or abs(x1) > 1.0:
        raise ValueError("trajectory: the initial pose has no hanging balance (swing angle not found)")
    return float(x1)


_NODES: OrderedDict[tuple, tuple[np.ndarray, np.ndarray]] = OrderedDict()
_NODE_CACHE_SIZE = 32


def _swing_nodes(model: AcroboterModel, trajectory: Any, t_lo: float, t_hi: float, step: float):
    """(ψ, ψ̇) at the nodes k·step, k = k_lo..k_hi covering [t_lo, t_hi]: the internal ODE from the
    quasi-static start at t = 0, integrated forwards and backwards. Returns (k_lo, states (K, 2)).
    Cached per (parameters, trajectory, step)."""
    k_lo = min(0, int(math.floor(t_lo / step)))
    k_hi = max(1, int(math.ceil(t_hi / step)))
    key = (model.params.tobytes(), trajectory, step)
    hit = _NODES.get(key)
    if hit is not None and hit[0] <= k_lo and hit[0] + hit[1].shape[0] - 1 >= k_hi:
        _NODES.move_to_end(key)
        return hit
    p, mass = model.params, np.ascontiguousarray(model.mass_matrix)
    eps = 1e-3
    y0 = _outputs(trajectory, np.array([-eps, 0.0, eps]))
    psi_m, psi0, psi_p = (_quasi_static_angle(model, y0[k]) for k in range(3))
    start = (psi0, (psi_p - psi_m) / (2 * eps))  # on the balance curve, with its rate
    fwd = np.empty((k_hi + 1, 2))
    _rk4(_outputs(trajectory, 0.5 * step * np.arange(2 * k_hi + 1)), step, *start, p, mass, fwd)
    bwd = np.empty((1 - k_lo, 2))
    _rk4(_outputs(trajectory, -0.5 * step * np.arange(1 - 2 * k_lo)), -step, *start, p, mass, bwd)
    states = np.vstack([bwd[:0:-1], fwd])
    if not np.all(np.isfinite(states)):
        raise ValueError("trajectory: the internal dynamics of the ACROBOTER could not be integrated")
    entry = (k_lo, states)
    _NODES[key] = entry
    while len(_NODES) > _NODE_CACHE_SIZE:
        _NODES.popitem(last=False)
    return entry


def internal_reference(
    model: AcroboterModel,
    trajectory: Any,
    t: np.ndarray,
    midpoints: bool = True,
    step: float = ODE_STEP,
) -> ReferenceTrajectory:
    """Exact inverse dynamics for the outputs (xAᵈ, ℓ0ᵈ, xGᵈ, zGᵈ, zBᵈ) at times ``t`` (N,) [s].

    With the outputs prescribed, the one remaining degree of freedom is the connector's swing ψ
    (module docstring). At any instant, given (ψ, ψ̇), the configuration and its rates follow
    algebraically (θ = asin((zB − zG)/d), C = A + ℓ0 (sin ψ, −cos ψ), ℓi = |P_i − C|), q̈ is affine
    in ψ̈, and the ten equations of motion (5) are linear in (ψ̈, λ, u): one 10 x 10 solve with
    the model's own Φ_q, H, Q and M gives ψ̈, the multipliers and the five inputs. The internal
    ODE ψ̈ = f(t, ψ, ψ̇) is integrated by RK4 with step ``step`` on the fixed nodes k·step from
    t = 0 — so the value at a time does not depend on which other times are asked for — starting
    on the balance curve (ψ at which f(0, ψ, 0) = 0, and that curve's rate), which keeps the free
    swing small; each time between nodes is reached by one RK4 step from the node before it.

    Returns a :class:`ReferenceTrajectory` with ``q``, ``qdot``, ``qddot`` (N, 10), ``force`` (N, 5)
    = [F_A, W0, W1, W2, T] [N], ``lam`` (N, 4) [N/m], ``derived`` θ and ψ (rad, with rates and
    accelerations), ``residual`` = the largest of |M q̈ + Φ_qᵀλ − Q − H u| [N], |φ| [m²],
    |Φ_q q̇| [m²/s] and |Φ_q q̈ + Φ̇_q q̇| [m²/s²] on the samples (and at their midpoints if
    ``midpoints``: the same checks between the samples), ``iterations`` = the number of ODE
    nodes integrated, and ``extras`` with the cable tensions t_i = λ_i ℓ_i (N, 3) [N] and the ODE
    step [s].

    Raises ``ValueError`` if the path tilts the body beyond ``MAX_TILT``, slackens a cable
    (tension <= ``MIN_TENSION``), makes the inverse dynamics singular, is not finite, or if the
    result misses its equations by more than ``RESIDUAL_RTOL`` (1 + max |u|).
    """
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if t.size == 0 or not np.all(np.isfinite(t)):
        raise ValueError("t must be a non-empty array of finite times")
    step = float(step)
    if not step > 0:
        raise ValueError(f"step must be > 0; got {step}")
    ys = _outputs(trajectory, t)
    if not np.all(np.isfinite(ys)):
        raise ValueError("trajectory: the path is too steep (its derivatives are not finite)")
    d = model.param("d")
    tilt = np.abs((ys[:, 0, 4] - ys[:, 0, 3]) / d)
    if not np.max(tilt) < math.sin(MAX_TILT):
        k = int(np.argmax(tilt))
        raise ValueError(
            f"trajectory: |zB - zG| / d = {tilt[k]:.3g} at t = {t[k]:.4g} s tilts the body beyond "
            f"{math.degrees(MAX_TILT):.0f} deg"
        )
    N = t.size
    q, qd, qdd = np.empty((N, 10)), np.empty((N, 10)), np.empty((N, 10))
    lam, u, theta, psidd = np.empty((N, 4)), np.empty((N, 5)), np.empty((N, 3)), np.empty(N)
    states = np.empty((N, 2))
    p, mass = model.params, np.ascontiguousarray(model.mass_matrix)
    try:
        k_lo, nodes = _swing_nodes(model, trajectory, float(t.min()), float(t.max()), step)
        # the node at or before each t (after it, for t < 0), and one RK4 step of length tau from it
        k = np.where(t >= 0, np.floor(t / step), np.ceil(t / step)).astype(np.int64)
        tau = t - k * step
        start = np.ascontiguousarray(nodes[k - k_lo])
        ya, ym = _outputs(trajectory, k * step), _outputs(trajectory, k * step + 0.5 * tau)
        _partial_steps(ya, ym, ys, tau, start, p, mass, states)
        _inverse_batch(ys, states, p, mass, q, qd, qdd, lam, u, theta, psidd)
    except np.linalg.LinAlgError:
        raise ValueError("trajectory: the ACROBOTER's inverse dynamics is singular on this path") from None
    if not all(np.all(np.isfinite(a)) for a in (q, qd, qdd, lam, u)):
        raise ValueError(
            "trajectory: the ACROBOTER's inverse dynamics is singular or not finite on this path"
        )
    tension = lam[:, :3] * q[:, [3, 8, 9]]
    if not np.min(tension) > MIN_TENSION:
        i, c = np.unravel_index(int(np.argmin(tension)), tension.shape)
        raise ValueError(
            f"trajectory: the {('main', 'left secondary', 'right secondary')[c]} cable would go slack "
            f"at t = {t[i]:.4g} s (tension {tension[i, c]:.3g} N); slow the moves down"
        )
    residual = _residual(model, q, qd, qdd, lam, u)
    if midpoints and N > 1:
        mid = 0.5 * (t[:-1] + t[1:])
        sub = internal_reference(model, trajectory, mid, midpoints=False, step=step)
        residual = max(residual, sub.residual)
    scale = 1.0 + float(np.max(np.abs(u)))
    if not residual <= RESIDUAL_RTOL * scale:  # also catches NaN
        raise ValueError(
            f"trajectory: the ACROBOTER's reference does not satisfy its equations of motion "
            f"(residual {residual:.3g}); the path is too steep"
        )
    return ReferenceTrajectory(
        t=t,
        q=q,
        qdot=qd,
        qddot=qdd,
        force=u,
        lam=lam,
        residual=residual,
        iterations=int(nodes.shape[0]),
        coordinate_names=model.coordinate_names,
        derived={
            "theta": Derived(theta[:, 0], theta[:, 1], theta[:, 2]),
            "psi": Derived(states[:, 0], states[:, 1], psidd),
        },
        extras={"tension": tension, "ode_step": step},
    )


def _residual(model: AcroboterModel, q, qd, qdd, lam, u) -> float:
    """The largest residual of the equations of motion and of the constraints at position,
    velocity and acceleration level over the samples."""
    H = model.input_matrix(q)
    J = model.phi_q(q)
    res = qdd @ model.mass_matrix + np.einsum("kij,ki->kj", J, lam) - model.gen_force(q, qd)
    res -= np.einsum("kij,kj->ki", H, u)
    acc = np.einsum("kij,kj->ki", J, qdd) + model.gamma(q, qd)
    vel = np.einsum("kij,kj->ki", J, qd)
    return float(max(np.max(np.abs(a)) for a in (res, model.phi(q), vel, acc)))


# ------------------------------------------------------------------ the task, for the registry
def _scene(q: np.ndarray, desired: np.ndarray, applied: np.ndarray) -> RenderScene:
    """Climber on the rail, the cables, connector, swinging unit (its attachment bar and axis),
    the desired centre, the climber force and the fan thrust."""
    q = np.asarray(q, dtype=np.float64)
    xA, xC, zC, _, xG, zG, xB, zB = (float(v) for v in q[:8])
    d = math.hypot(xB - xG, zB - zG) or 1.0
    ex, ez = (xB - xG) / d, (zB - zG) / d
    # the body drawn as the bar through the default attachments (a = b = 0.15 m); the scene gets
    # q only, and the secondary cables are drawn to that bar
    a, b = 0.15, 0.15
    P1 = (xG - a * ex - b * ez, zG - a * ez + b * ex)
    P2 = (xG + a * ex - b * ez, zG + a * ez + b * ex)
    return RenderScene(
        bodies=((xA, 0.0, 0.3, 0.12),),
        masses=((xC, zC), (xG, zG)),
        links=(((xA, 0.0), (xC, zC)), ((xC, zC), P1), ((xC, zC), P2), (P1, P2), ((xG, zG), (xB, zB))),
        targets=((float(desired[2]), float(desired[3])),),
        arrows=((xA, 0.12, float(applied[0])), (xG, zG, float(applied[4]))),
        rail=0.0,
        center=0.5 * (xA + float(desired[2])),
        label=(
            f"tilt {math.degrees(math.atan2(zB - zG, xB - xG)):+.1f} deg   "
            f"swing {math.degrees(math.atan2(xC - xA, -zC)):+.1f} deg   fan {float(applied[4]):+.2f} N"
        ),
    )


SYSTEM = register(
    System(
        name="acroboter",
        stem="PlanarAcroboter",
        model=AcroboterModel,
        title="A planar ACROBOTER: climber, winched cables and a swinging unit with a fan (five inputs)",
        description=(
            "The crane-like ACROBOTER in the vertical x–z plane: a climber (5 kg) on a ceiling rail "
            "pushed by F_A; a main cable of length ℓ0 (winch force W0) down to a 0.5 kg cable "
            "connector C; two secondary cables ℓ1, ℓ2 (winch forces W1, W2) from C to a 2 kg "
            "swinging unit (J = 0.05 kg·m²) carrying a reversible ducted fan whose thrust T acts "
            "along the unit's axis, so H(q) depends on q. Natural coordinates q = [xA, xC, zC, ℓ0, "
            "xG, zG, xB, zB, ℓ1, ℓ2] (G the unit's centre, B a body point 0.15 m along its axis), "
            "four constraints, six degrees of freedom, five inputs. Outputs: the climber's "
            "position xA, the main cable length ℓ0, the unit's centre (xG, zG) and its "
            "orientation through the body point's height zB. The internal motion is the "
            "connector's swing ψ, an undamped 11.0 rad/s oscillation about the hanging pose; the "
            "exact reference integrates it. The task: carry the unit 1 m sideways and 0.2 m up "
            "in 6 s while it tilts by 13.8°."
        ),
        outputs=(
            Quantity("xA", "m", 0.01, "xA", "climber position"),
            Quantity("l0", "m", 0.01, "ℓ0", "main cable length"),
            Quantity("xG", "m", 0.01, "xG", "swinging unit centre x"),
            Quantity("zG", "m", 0.01, "zG", "swinging unit centre z"),
            Quantity("zB", "m", 0.005, "zB", "body point height (the unit's orientation)"),
        ),
        derived=(
            Quantity("theta", "rad", 0.05, "θ", "tilt of the swinging unit", (-math.pi, math.pi)),
            Quantity("psi", "rad", 0.05, "ψ", "main cable swing from the vertical", (-math.pi, math.pi)),
        ),
        figure="Fig. 1(d)",
        cases=("acroboter",),
        history=(
            "The old names of ctc-gym 0.2.0 and before (no aliases kept): the reward term was "
            '`reward_swing`, the tracking termination `"payload_off_path"`.',
        ),
        scene=_scene,
        param_units=("kg", "kg", "kg", "kg", "kg m^2", "m", "m", "m", "kg", "kg", "m/s^2"),
    )
)
