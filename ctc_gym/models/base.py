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
    rows = int(np.prod(batch_shape, dtype=np.int64))  # not reshape(-1, ·): width may be 0 (m = 0)
    return np.ascontiguousarray(arr.reshape(rows, width)), batch_shape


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
    #: The residual envs' input per unit action, as a fraction of ``default_force_scale`` (the
    #: input one unit of plain action is): a unit residual is a tenth of that range by default.
    default_residual_fraction: ClassVar[float] = 0.1

    @classmethod
    def default_residual_scale(cls) -> float:
        """The residual envs' default ``residual_scale``: ``default_residual_fraction`` ×
        ``default_force_scale`` (in the inputs' unit, per unit action)."""
        return float(cls.default_residual_fraction * cls.default_force_scale)

    #: Names and units of quantities derived from q for tables and figures (e.g. a rope angle).
    derived_names: ClassVar[tuple[str, ...]] = ()
    derived_units: ClassVar[tuple[str, ...]] = ()

    params: np.ndarray
    mass_matrix: np.ndarray

    def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Derived quantities of q (..., n), keyed by ``derived_names``."""
        return {}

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


# ---------------------------------------------------------------------------------- registry
@dataclass(frozen=True)
class Quantity:
    """A named, scored quantity of a task: a tracked output or a derived quantity.

    ``name``: the model's name for it (a coordinate name for an output, a ``derived_names``
    entry for a derived one); ``unit``; ``scale``: the value that costs one unit of reward, in
    ``unit`` (rewards divide errors by it); ``symbol``: how the manual writes it; ``meaning``: one
    line for the manual; ``bounds``: the observation bounds of its measured value, or None
    (unbounded, ±OBS_BOUND).
    """

    name: str
    unit: str
    scale: float
    symbol: str = ""
    meaning: str = ""
    bounds: tuple[float, float] | None = None

    @property
    def label(self) -> str:
        """How tables and the manual write it."""
        return self.symbol or self.name


@dataclass(frozen=True)
class RenderScene:
    """What one frame shows, in metres in the x–z plane (z up): ``bodies`` as (x, z, width,
    height) boxes, ``masses`` as (x, z) discs, ``links`` as ((x0, z0), (x1, z1)) segments,
    ``targets`` as (x, z) rings (the desired output), ``arrows`` as (x, z, value) input arrows
    drawn horizontally at (x, z), ``rail`` the height of a track (None: none), ``center`` the x
    the view follows, and a ``label`` for the status line."""

    bodies: tuple[tuple[float, float, float, float], ...] = ()
    masses: tuple[tuple[float, float], ...] = ()
    links: tuple[tuple[tuple[float, float], tuple[float, float]], ...] = ()
    targets: tuple[tuple[float, float], ...] = ()
    arrows: tuple[tuple[float, float, float], ...] = ()
    rail: float | None = None
    center: float = 0.0
    label: str = ""


@dataclass(frozen=True)
class System:
    """Everything the environments, the renderer, scoring and the baselines need to know about
    one system: its model and its task. A model file declares one and calls :func:`register`.

    Args:
        name: the registry key and the config's ``system:`` (e.g. ``"cartpole"``).
        stem: the id stem: ``stem + "NatCoord-v1"`` and ``stem + "NatCoordResidual-v1"``.
        model: the :class:`NatCoordModel` subclass (its default gains, trajectory schema and
            analytical reference are the task's).
        title: one line for the manual.
        description: the manual's Description section (Markdown).
        outputs: the tracked outputs, one per input, in the servo constraints' order.
        derived: the model's derived quantities (``model.derived_names``), scored against the
            reference.
        friction: the ``friction`` argument's keys and the model parameters they set (``{}``:
            the system has none).
        figure: where the system comes from (e.g. "Fig. 1(c)").
        cases: the bundled reproduce configs of the system.
        versions: the registered versions (``"v0"`` float64 actions, ``"v1"`` float32).
        history: the manual's Version History lines of the system.
        scene: ``scene(q, desired, applied) -> RenderScene`` for drawing (q (n,) [m], desired (l,)
            output values, applied (l,) inputs); None: the system is not drawn.
        param_units: the unit of each model parameter (``model.param_names`` order).
        servo: the servo outputs h(q) in their general form (a
            :class:`ctc_gym.servo.ServoKernels`) when the outputs are not coordinates (then the
            model's ``controlled`` is empty); None: the outputs are the controlled coordinates.
        servo_level: how the general controller imposes them (``"position"`` or
            ``"velocity+acceleration"``, see :mod:`ctc_gym.servo`).
        environments: whether the system has Gymnasium environments (default True).
        score: the name of the system's headline metric (:mod:`ctc_gym.scoring`), e.g.
            ``"rms_x2_error_mm"``; "" (default): the RMS of the output-error vector with each
            output divided by its tracking scale, ``rms_scaled_output_error``.
        aliases: names the system's existing users may depend on, kept beside the current ones:
            current name → old name, for an ``info`` key (e.g. ``{"reward_theta": "reward_angle"}``:
            ``info`` also holds the value under the old key) or a termination reason (the old
            reason is then also reported, as ``info["legacy_termination_reason"]``). An alias is
            not a new quantity: the reward terms that sum to the reward are the current ones.
    """

    name: str
    stem: str
    model: type[NatCoordModel]
    title: str
    description: str
    outputs: tuple[Quantity, ...]
    derived: tuple[Quantity, ...] = ()
    friction: dict[str, str] = field(default_factory=dict)
    figure: str = ""
    cases: tuple[str, ...] = ()
    versions: tuple[str, ...] = ("v1",)
    history: tuple[str, ...] = ()
    scene: Callable[[np.ndarray, np.ndarray, np.ndarray], RenderScene] | None = None
    param_units: tuple[str, ...] = ()
    servo: Any = None
    servo_level: str = "velocity+acceleration"
    environments: bool = True
    score: str = ""
    aliases: dict[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        _check_declaration(self)
        m = self.model
        controlled = tuple(m.coordinate_names[c] for c in m.controlled)
        if self.servo is None and tuple(q.name for q in self.outputs) != controlled:
            raise ValueError(f"{self.name}: outputs must be the controlled coordinates {controlled}")
        if self.servo is not None and (controlled or len(self.outputs) != len(m.input_names)):
            raise ValueError(
                f"{self.name}: a general servo needs no controlled coordinates and one output per input"
            )
        if tuple(q.name for q in self.derived) != tuple(m.derived_names):
            raise ValueError(f"{self.name}: derived must declare {tuple(m.derived_names)}")
        if self.param_units and len(self.param_units) != len(m.param_names):
            raise ValueError(f"{self.name}: param_units must have one unit per parameter {m.param_names}")
        unknown = set(self.friction.values()) - set(m.param_names)
        if unknown:
            raise ValueError(f"{self.name}: friction sets unknown parameter(s) {sorted(unknown)}")
        if not all(q.scale > 0 for q in self.outputs + self.derived):
            raise ValueError(f"{self.name}: every scale must be > 0")
        if not all(isinstance(k, str) and isinstance(v, str) for k, v in self.aliases.items()):
            raise ValueError(f"{self.name}: aliases must map names to names")

    @property
    def derived_term(self) -> str:
        """The ``info`` key of the reward term of the derived quantities: ``reward_`` and their
        names (e.g. ``reward_theta``; ``reward_derived`` for a system that declares none)."""
        return "reward_" + ("_".join(q.name for q in self.derived) or "derived")

    def env_name(self, residual: bool) -> str:
        """The id without version: ``CartPoleNatCoord`` or ``CartPoleNatCoordResidual``."""
        return f"{self.stem}NatCoord{'Residual' if residual else ''}"

    def ids(self) -> list[str]:
        """Every registered Gymnasium id of the system (plain and residual, each version; none
        without ``environments``)."""
        if not self.environments:
            return []
        return [f"{self.env_name(r)}-{v}" for r in (False, True) for v in self.versions]


def _names(value: Any) -> bool:
    return isinstance(value, tuple) and all(isinstance(v, str) and v for v in value)


def _check_declaration(system: System) -> None:
    """Refuse a malformed declaration when the :class:`System` is built (before anything is
    compiled or registered): a one-line ``ValueError`` naming the system and the field."""
    import re

    from ..servo import LEVELS

    who = system.name if isinstance(system.name, str) and system.name else "system"
    if not isinstance(system.name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", system.name):
        raise ValueError(f"{who}: name must be lower-case letters, digits and _; got {system.name!r}")
    if not isinstance(system.stem, str) or not re.fullmatch(r"[A-Z][A-Za-z0-9]*", system.stem):
        raise ValueError(f"{who}: stem must be a capitalised identifier (the ids' stem); got {system.stem!r}")
    m = system.model
    if not (isinstance(m, type) and issubclass(m, NatCoordModel)):
        raise ValueError(f"{who}: model must be a NatCoordModel subclass; got {type(m).__name__}")
    mn = f"{who}: model {m.__name__}"
    for field_name in ("coordinate_names", "coordinate_units", "input_names", "input_units", "param_names"):
        if not _names(getattr(m, field_name, None)):
            raise ValueError(f"{mn}.{field_name} must be a tuple of non-empty strings")
    n, nu = len(m.coordinate_names), len(m.input_names)
    if len(set(m.coordinate_names)) != n or n == 0:
        raise ValueError(f"{mn}.coordinate_names must be distinct, at least one")
    if len(m.coordinate_units) != n:
        raise ValueError(
            f"{mn}.coordinate_units must have one unit per coordinate ({n}); got {len(m.coordinate_units)}"
        )
    if len(m.input_units) != nu or nu == 0 or nu > n:
        raise ValueError(
            f"{mn}.input_names/input_units: 1 to {n} inputs, one unit each; got {nu} and {len(m.input_units)}"
        )
    k = getattr(m, "num_constraints", None)
    if not isinstance(k, int) or isinstance(k, bool) or not 0 <= k < n:
        raise ValueError(f"{mn}.num_constraints must be an int in [0, {n - 1}]; got {k!r}")
    c = getattr(m, "controlled", None)
    if not (isinstance(c, tuple) and all(isinstance(i, int) and not isinstance(i, bool) for i in c)):
        raise ValueError(f"{mn}.controlled must be a tuple of coordinate indices; got {c!r}")
    if c and (len(set(c)) != len(c) or not all(0 <= i < n for i in c) or len(c) != nu):
        raise ValueError(
            f"{mn}.controlled must be {nu} distinct indices in [0, {n - 1}] (one per input); got {c!r}"
        )
    if not c and system.servo is None:
        raise ValueError(f"{mn}.controlled is empty: the outputs are then a general servo (System.servo)")
    kernels = getattr(m, "kernels", None)
    if not isinstance(kernels, ModelKernels) or not all(callable(f) for f in kernels):
        raise ValueError(
            f"{mn}.kernels must be a ModelKernels of compiled functions; got {type(kernels).__name__}"
        )
    gains = getattr(m, "default_gains", None)
    ok = isinstance(gains, tuple) and len(gains) == 2
    ok = ok and all(isinstance(g, tuple) and len(g) == n for g in gains)
    if not ok or not all(isinstance(v, (int, float)) and np.isfinite(v) and v >= 0 for g in gains for v in g):
        raise ValueError(f"{mn}.default_gains must be (K_P, K_D): two tuples of {n} finite gains >= 0")
    scale = m.default_force_scale
    if not (isinstance(scale, (int, float)) and np.isfinite(scale) and scale > 0):
        raise ValueError(f"{mn}.default_force_scale must be a finite number > 0; got {scale!r}")
    if not _names(m.derived_names) or len(m.derived_units) != len(m.derived_names):
        raise ValueError(f"{mn}.derived_names/derived_units must be tuples of names, one unit each")
    if system.servo_level not in LEVELS:
        raise ValueError(f"{who}: servo_level must be one of {list(LEVELS)}; got {system.servo_level!r}")
    if not system.versions or not set(system.versions) <= {"v0", "v1"}:
        raise ValueError(f"{who}: versions must be some of ('v0', 'v1'); got {system.versions!r}")
    if not (isinstance(system.outputs, tuple) and len(system.outputs) == nu):
        raise ValueError(f"{who}: outputs must be a tuple of one Quantity per input ({nu})")


#: The systems, by name, in the order they were registered.
REGISTRY: dict[str, System] = {}


def register(system: System) -> System:
    """Add ``system`` to the registry (its Gymnasium ids are registered by ``ctc_gym``; a system
    registered after ``import ctc_gym`` goes through :func:`ctc_gym.register_system`)."""
    if system.name in REGISTRY and REGISTRY[system.name] != system:
        raise ValueError(f"a system named {system.name!r} is already registered")
    if any(s.stem == system.stem and s.name != system.name for s in REGISTRY.values()):
        raise ValueError(f"the id stem {system.stem!r} is already registered")
    REGISTRY[system.name] = system
    return system


def get_system(name: Any) -> System:
    """The registered system called ``name``; ``ValueError`` naming the known ones otherwise."""
    from .. import models  # noqa: F401  (imports every model file, which registers its system)

    if not isinstance(name, str) or name not in REGISTRY:
        shown = repr(name) if isinstance(name, str) and len(name) < 60 else type(name).__name__
        raise ValueError(f"system must be one of {sorted(REGISTRY)}; got {shown}")
    return REGISTRY[name]


def system_of(env_id: str) -> tuple[System, bool]:
    """The system and the residual flag of a Gymnasium id (with or without ``ctc_gym:`` and
    the version)."""
    from .. import models  # noqa: F401

    base = env_id.split(":", 1)[-1].rsplit("-v", 1)[0]
    for sys_ in REGISTRY.values():
        for residual in (False, True):
            if sys_.env_name(residual) == base:
                return sys_, residual
    raise ValueError(f"{env_id!r} is not an id of a registered system; known: {sorted(REGISTRY)}")
