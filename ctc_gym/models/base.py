"""The natural-coordinate model interface (paper, Section 2).

A model in natural coordinates is the DAE

    M q̈ + Φ_q(q)ᵀ λ = Q(q, q̇) + H(q) u        eq. (5)
    φ(q) = 0                                  eq. (6)
    h(q) − p(t) = 0                           eq. (7)-(8), servo constraints

with ``n`` descriptor coordinates ``q``, ``m`` geometric constraints ``φ``, ``l`` inputs ``u`` and
``l`` servo constraints. Here ``h(q) = S_cᵀ q``: the servo constraints are solved in closed form
for the controlled coordinates ``q_c = S_cᵀ q`` (the paper's assumption after eq. (8)), and the
remaining ``q_u = S_uᵀ q`` are the uncontrolled ones.

Everything that is specific to one mechanical system lives in a :class:`ModelKernels` bundle of
numba-compiled functions of a single configuration. The plant, the controller and the vector
environment are built from that bundle and never re-type an equation of motion. Each kernel takes
1-D arrays and the parameter vector ``p`` (see the model's ``param_names``):

=========================================  ===========  =========================================
kernel (writes into the last argument(s))  output shape  meaning
=========================================  ===========  =========================================
``phi(q, p, out)``                         (m,)         geometric constraints φ(q)
``phi_q(q, p, out)``                       (m, n)       constraint Jacobian Φ_q = ∂φ/∂q
``gamma(q, v, p, out)``                    (m,)         Φ̇_q q̇ (velocity-product term of eq. (25))
``contraction(q, lam, u, p, out)``         (n, n)       ∂(Φ_qᵀ λ − H(q) u)/∂q at fixed λ, u (eq. 21)
``gen_force(q, v, p, out)``                (n,)         Q(q, q̇): gravity and friction, without H u
``gen_force_jac(q, v, p, dq, dv)``         (n, n) x 2   ∂Q/∂q and ∂Q/∂q̇ (zero for the paper's Q_g)
``input_matrix(q, p, out)``                (n, l)       H(q)
``derived(q, p, out)``                     (d,)         named quantities of q (``derived_names``)
=========================================  ===========  =========================================

Kernels write every entry of their outputs (zeros included) and allocate nothing: the plant and
controller call them several times per step from preallocated workspaces, and heap allocation
would otherwise dominate the cost.

The mass matrix ``M`` is constant (natural coordinates make it so, paper after eq. (5)) and is
built once in Python by the model class.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, NamedTuple

import numpy as np

# Ranges of the physical parameters the models accept (closed intervals; SI units). Outside them a
# model is refused at construction with the range in the message: a 1e-300 m rope or a 1e30 m/s²
# gravity is no system, and its reference and kernels would fail deep inside the numerics.
MASS_RANGE = (1e-3, 1e4)  # [kg]
LENGTH_RANGE = (1e-2, 1e2)  # [m]
GRAVITY_RANGE = (0.1, 100.0)  # [m/s^2]
VISCOUS_RANGE = (0.0, 1e3)  # [N s/m]
COULOMB_RANGE = (0.0, 1e3)  # [N]
SMOOTHING_RANGE = (1e-6, 10.0)  # [m/s]


class Derived(NamedTuple):
    """A named quantity derived from q along a reference (an angle, say), sampled like it:
    ``value`` (N,), and its first and second time derivatives (N,) where the system has them."""

    value: np.ndarray
    rate: np.ndarray | None = None
    accel: np.ndarray | None = None


@dataclass(frozen=True)
class ReferenceTrajectory:
    """An analytical (exact inverse-dynamics) trajectory of any system, sampled at ``t`` (N,) [s].

    ``q``, ``qdot``, ``qddot`` (N, n): coordinates and their derivatives, in the model's order
    and units (``coordinate_names``); ``force`` (N,) for one input, else (N, l): the inputs u;
    ``lam`` (N,) for one constraint, else (N, m): the Lagrange multipliers; ``derived``: the
    model's named derived quantities (``NatCoordModel.derived_names``) with their derivatives;
    ``residual``: the largest residual of the equations the reference was checked against (the
    system's own measure, documented by its model); ``iterations``: iterations its solver used
    (0 for a closed form); ``extras``: anything else a system reports.
    """

    t: np.ndarray
    q: np.ndarray
    qdot: np.ndarray
    qddot: np.ndarray
    force: np.ndarray
    lam: np.ndarray
    residual: float
    iterations: int
    coordinate_names: tuple[str, ...]
    derived: dict[str, Derived] = field(default_factory=dict)
    extras: dict = field(default_factory=dict)

    def coordinate(self, name: str) -> np.ndarray:
        """The samples (N,) of one coordinate, by name (e.g. ``"x1"``)."""
        if name not in self.coordinate_names:
            raise ValueError(f"unknown coordinate {name!r}; the reference has {list(self.coordinate_names)}")
        return self.q[:, self.coordinate_names.index(name)]


class ModelKernels(NamedTuple):
    """The compiled functions that define one mechanical system (see the module docstring)."""

    phi: Callable
    phi_q: Callable
    gamma: Callable
    contraction: Callable
    gen_force: Callable
    gen_force_jac: Callable
    input_matrix: Callable
    derived: Callable


def _as_batch(x: np.ndarray, width: int, name: str) -> tuple[np.ndarray, tuple[int, ...]]:
    """Flatten ``x`` of shape (..., width) into (B, width) float64; return it with the batch shape."""
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != width:
        raise ValueError(f"{name} must have shape (..., {width}); got shape {arr.shape}")
    batch_shape = arr.shape[:-1]
    return np.ascontiguousarray(arr.reshape(-1, width)), batch_shape


class NatCoordModel:
    """Base class of a natural-coordinate model: parameters, dimensions and batched accessors.

    Subclasses set the class attributes below and build ``params`` (the parameter vector the
    kernels read) and ``mass_matrix`` in ``__init__``.

    The accessor methods (``phi``, ``phi_q``, ...) accept a leading batch axis: ``q`` of shape
    (..., n) gives results of shape (..., m), (..., m, n) and so on. They are for analysis and
    tests; the hot paths call the kernels directly.
    """

    #: Short name used in file names and error messages.
    name: ClassVar[str]
    #: Names of the descriptor coordinates q, in order, and their units.
    coordinate_names: ClassVar[tuple[str, ...]]
    coordinate_units: ClassVar[tuple[str, ...]]
    #: Names and units of the inputs u.
    input_names: ClassVar[tuple[str, ...]]
    input_units: ClassVar[tuple[str, ...]]
    #: Number of geometric constraints m.
    num_constraints: ClassVar[int]
    #: Indices of the controlled coordinates q_c in q (the columns of S_c); len == l.
    controlled: ClassVar[tuple[int, ...]]
    #: Names of the entries of ``params``.
    param_names: ClassVar[tuple[str, ...]]
    #: The compiled model functions.
    kernels: ClassVar[ModelKernels]

    #: Default controller gains (K_P, K_D diagonals) and N per unit action of the environments.
    default_gains: ClassVar[tuple[tuple[float, ...], tuple[float, ...]]]
    default_force_scale: ClassVar[float] = 10.0

    #: Names and units of quantities derived from q for tables and figures (e.g. a rope angle).
    derived_names: ClassVar[tuple[str, ...]] = ()
    derived_units: ClassVar[tuple[str, ...]] = ()

    params: np.ndarray
    mass_matrix: np.ndarray

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Derived quantities of q (..., n), keyed by ``derived_names``."""
        return {}

    def render_points(self, q: np.ndarray, desired: np.ndarray) -> dict[str, Any]:
        """Cart, payload and desired payload positions (x, z) [m] and a label, for drawing."""
        raise NotImplementedError(f"{type(self).__name__} cannot be drawn")

    @staticmethod
    def trajectory_from_dict(data: dict[str, Any]) -> Any:
        """The desired path from its config form (default: one arctan coordinate)."""
        from ..trajectory import ArctanTrajectory

        return ArctanTrajectory.from_dict(data or {})

    def analytical_reference(self, trajectory: Any, t: np.ndarray, **kwargs: Any) -> Any:
        """The exact inverse-dynamics trajectory (an object with arrays ``t``, ``q``, ``qdot``,
        ``force`` (N, l) or (N,), ``lam`` and a float ``residual``) at times ``t``."""
        raise NotImplementedError(f"{type(self).__name__} has no analytical reference")

    # ------------------------------------------------------------------ dimensions
    @property
    def n(self) -> int:
        """Number of descriptor coordinates."""
        return len(self.coordinate_names)

    @property
    def m(self) -> int:
        """Number of geometric constraints."""
        return self.num_constraints

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol for the number of inputs
        """Number of inputs (= number of servo constraints = number of controlled coordinates)."""
        return len(self.input_names)

    @property
    def uncontrolled(self) -> tuple[int, ...]:
        """Indices of the uncontrolled coordinates q_u in q (the columns of S_u)."""
        return tuple(i for i in range(self.n) if i not in self.controlled)

    @property
    def num_unknowns(self) -> int:
        """Size 2n − l + m of the controller's unknown vector z = [q_u, y_u, u, λ] (eq. (20))."""
        return 2 * self.n - self.l + self.m

    @property
    def S_c(self) -> np.ndarray:
        """Selector matrix S_c, shape (n, l): q_c = S_cᵀ q."""
        return np.eye(self.n)[:, list(self.controlled)]

    @property
    def S_u(self) -> np.ndarray:
        """Selector matrix S_u, shape (n, n − l): q_u = S_uᵀ q."""
        return np.eye(self.n)[:, list(self.uncontrolled)]

    @property
    def mass_inv(self) -> np.ndarray:
        """M⁻¹, shape (n, n)."""
        return np.linalg.inv(self.mass_matrix)

    def param(self, name: str) -> float:
        """One physical parameter by name (see ``param_names``)."""
        return float(self.params[self.param_names.index(name)])

    def as_dict(self) -> dict[str, float]:
        """The physical parameters as a plain dict (JSON-friendly)."""
        return {k: float(v) for k, v in zip(self.param_names, self.params)}

    # ------------------------------------------------------------------ batched accessors
    def _map(
        self,
        kernel: Callable,
        arrays: list[tuple[np.ndarray, int, str]],
        out_shape: tuple[int, ...],
    ) -> np.ndarray:
        flat = []
        batch_shape: tuple[int, ...] = ()
        for arr, width, label in arrays:
            a, bs = _as_batch(arr, width, label)
            flat.append(a)
            batch_shape = bs if len(bs) > len(batch_shape) else batch_shape
        size = max(a.shape[0] for a in flat)
        flat = [np.broadcast_to(a, (size, a.shape[1])) if a.shape[0] == 1 else a for a in flat]
        if any(a.shape[0] != size for a in flat):
            raise ValueError("batch shapes of the arguments do not match")
        stacked = np.empty((size,) + out_shape)
        for b in range(size):
            kernel(*[np.ascontiguousarray(a[b]) for a in flat], self.params, stacked[b])
        return stacked.reshape(batch_shape + out_shape)

    def phi(self, q: np.ndarray) -> np.ndarray:
        """Geometric constraints φ(q): (..., n) -> (..., m)."""
        return self._map(self.kernels.phi, [(q, self.n, "q")], (self.m,))

    def phi_q(self, q: np.ndarray) -> np.ndarray:
        """Constraint Jacobian Φ_q(q): (..., n) -> (..., m, n)."""
        return self._map(self.kernels.phi_q, [(q, self.n, "q")], (self.m, self.n))

    def gamma(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Φ̇_q q̇: (..., n), (..., n) -> (..., m)."""
        return self._map(self.kernels.gamma, [(q, self.n, "q"), (qdot, self.n, "qdot")], (self.m,))

    def contraction(self, q: np.ndarray, lam: np.ndarray, u: np.ndarray) -> np.ndarray:
        """∂(Φ_qᵀ λ − H u)/∂q: (..., n), (..., m), (..., l) -> (..., n, n)."""
        return self._map(
            self.kernels.contraction,
            [(q, self.n, "q"), (lam, self.m, "lam"), (u, self.l, "u")],
            (self.n, self.n),
        )

    def gen_force(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """Generalised applied force Q(q, q̇) without the input term: (..., n) -> (..., n)."""
        return self._map(self.kernels.gen_force, [(q, self.n, "q"), (qdot, self.n, "qdot")], (self.n,))

    def input_matrix(self, q: np.ndarray) -> np.ndarray:
        """Input matrix H(q): (..., n) -> (..., n, l)."""
        return self._map(self.kernels.input_matrix, [(q, self.n, "q")], (self.n, self.l))

    def output(self, q: np.ndarray) -> np.ndarray:
        """Servo output h(q) = S_cᵀ q: (..., n) -> (..., l)."""
        return np.asarray(q, dtype=np.float64)[..., list(self.controlled)]

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v:g}" for k, v in self.as_dict().items())
        return f"{type(self).__name__}({args})"


def input_labels(model: NatCoordModel) -> list[str]:
    """Column labels of the inputs: ``F`` for a single input, else the model's input names."""
    return ["F"] if model.l == 1 else list(model.input_names)
