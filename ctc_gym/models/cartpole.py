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

from .._validation import in_range
from .base import (
    COULOMB_RANGE,
    GRAVITY_RANGE,
    LENGTH_RANGE,
    MASS_RANGE,
    SMOOTHING_RANGE,
    VISCOUS_RANGE,
    ModelKernels,
    NatCoordModel,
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

    def analytical_reference(self, trajectory, t: np.ndarray, **kwargs):
        """The exact minimal-coordinate inverse dynamics at times t (see ``ctc_gym.reference``;
        ``kwargs`` go to :func:`~ctc_gym.reference.solve_reference`)."""
        from ..reference import solve_reference

        return solve_reference(self, trajectory, t, **kwargs)

    def render_points(self, q: np.ndarray, desired: np.ndarray) -> dict:
        """Cart, payload and desired payload positions (x, z) [m] for drawing; ``desired`` (l,)."""
        return {
            "cart": (float(q[0]), 0.0),
            "payload": (float(q[1]), float(q[2])),
            "desired": (float(desired[0]), -self.L),
            "label": "",
        }

    def paper_epsilon_reference(self, trajectory, t: np.ndarray) -> dict[str, np.ndarray]:
        """The paper's ε-regularised reference (for figures); cached per (model, trajectory, t)."""
        from ..reference import epsilon_reference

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
