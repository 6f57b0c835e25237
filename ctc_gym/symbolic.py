"""Systems declared by their energies: SymPy derives the kernels, numba compiles them.

A natural-coordinate model (:mod:`ctc_gym.models.base`) is fixed by a handful of expressions:
the kinetic energy T = ½ q̇ᵀ M q̇ (M constant), the potential energy V(q), a Rayleigh dissipation
D(q, q̇), the geometric constraints φ(q) and the input forces H(q) u. Everything the plant, the
controller and the environments call is a consequence of those, and this module derives it:

==========================  ===============================================================
generated                   from the declaration
==========================  ===============================================================
``phi``                     φ(q), as declared
``phi_q``                   Φ_q = ∂φ/∂q
``gamma``                   Φ̇_q q̇ = Σ_jk ∂²φ/∂q_j∂q_k q̇_j q̇_k
``contraction``             ∂(Φ_qᵀλ − H(q)u)/∂q at fixed λ, u
``gen_force``               Q = −∂V/∂q − ∂D/∂q̇ + the declared applied forces
``gen_force_jac``           ∂Q/∂q, ∂Q/∂q̇
``input_matrix``            H(q), declared, or H_ij = ∂²P/∂q̇_i∂u_j from the input power P
``derived``                 the named derived quantities (a numba kernel and a numpy function)
``mass_matrix``             M = ∂²T/∂q̇∂q̇ (or as declared), a numpy function of ``p``
servo output (optional)     h(q), ∂h/∂q, γ_s = q̇ᵀ ∂²h/∂q² q̇ and its two Jacobians
parameter checks            every parameter in its declared closed range, named in the error
==========================  ===============================================================

The kernels have the calling conventions of the table in :mod:`ctc_gym.models.base` (and, for
the servo output, of :class:`ctc_gym.servo.ServoKernels`): 1-D float64 arguments, the parameter
vector ``p`` in the declaration's parameter order, every entry of every output written (zeros
included), nothing allocated.

Declaring a system
------------------
::

    import sympy as sp
    from ctc_gym import symbolic

    d = symbolic.Declaration("cartpole_sym")
    x1, x2, z2 = d.coordinates(x1="m", x2="m", z2="m")
    v1, v2, w2 = d.velocities
    m1 = d.parameter("m1", 1.0, (1e-3, 1e4), "kg")
    m2 = d.parameter("m2", 1.0, (1e-3, 1e4), "kg")
    L = d.parameter("L", 1.0, (1e-2, 1e2), "m")
    g = d.parameter("g", 9.81, (0.1, 100.0), "m/s^2")
    (F1,) = d.inputs(F1="N")
    d.kinetic_energy((m1 * v1**2 + m2 * (v2**2 + w2**2)) / 2)
    d.potential_energy(m2 * g * z2)
    d.constraints(((x2 - x1) ** 2 + z2**2 - L**2) / 2)
    d.input_power(F1 * v1)  # the virtual work F1 δx1, with δq -> q̇
    d.controlled(x2)
    d.derived("psi", sp.atan2(x2 - x1, -z2), "rad")
    Model = d.model_class(default_gains=((8.0, 0.8, 0.8), (20.0, 4.0, 4.0)))

``Model`` is a :class:`~ctc_gym.models.base.NatCoordModel` subclass (``Model(m2=1.3)``,
``Model().mass_matrix``, ``Model.kernels``); :meth:`Declaration.system` wraps it into a
:class:`~ctc_gym.models.base.System` with the parameters' units and the servo output filled in.
A model's analytical reference is not derived: give it by subclassing (``bases=``).

Every declaration method checks its input at once and raises a one-line ``ValueError`` that
names the field (``"cartpole_sym.parameter 'm1': default must be in [0.001, 10000]; got 0.0"``).

Caching
-------
The generated source is a real Python file, ``<cache>/<name>_<key>.py``, where ``key`` hashes a
deterministic text of the declaration: the expressions in ``sympy.srepr`` form with the
coordinates, velocities, parameters and inputs renamed ``q_i``, ``v_i``, ``p_i``, ``u_i``; the
names; the SymPy version; the source of the functions that write the file. The file is written
once, atomically (a temporary file, then a hard link or rename onto the final name: a second
process sees either no file or the whole file), and imported with :mod:`importlib`. Its kernels
are ``@njit(cache=True)``, so numba's on-disk cache (keyed by the file's path and modification
time) holds across processes, and a second process reads the file instead of deriving anything.
A file whose first line does not carry its key is regenerated. The cache folder is
``cache_dir=``, else ``$CTC_GYM_SYMBOLIC_CACHE``, else ``$XDG_CACHE_HOME/ctc-gym/symbolic``
(``~/.cache/...``).

The plant and controller kernels specialised for a generated model are tagged by a hash of the
generated file (:func:`ctc_gym._jit.source_tag`), so they too are compiled once and reloaded from
numba's cache by later processes.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import inspect
import keyword
import math
import os
import sys
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import sympy as sp
from sympy.printing.numpy import NumPyPrinter
from sympy.printing.pycode import PythonCodePrinter

from ._validation import in_range, short_repr
from .models.base import ModelKernels, NatCoordModel, Quantity, System

__all__ = [
    "Coordinate",
    "Declaration",
    "DerivedQuantity",
    "GeneratedModel",
    "Input",
    "Parameter",
    "ServoOutput",
    "cache_folder",
]

#: Environment variable naming the folder of the generated files (see "Caching").
CACHE_ENV = "CTC_GYM_SYMBOLIC_CACHE"
_HEADER = "# ctc-gym generated kernels, key "


class Coordinate(NamedTuple):
    """A descriptor coordinate: ``name`` (a Python identifier) and ``unit`` (e.g. ``"m"``)."""

    name: str
    unit: str


class Parameter(NamedTuple):
    """A physical parameter: ``name``, ``default``, the closed range [``low``, ``high``] a model
    accepts, and its ``unit``."""

    name: str
    default: float
    low: float
    high: float
    unit: str


class Input(NamedTuple):
    """An input u_j: ``name`` and ``unit`` (e.g. ``"N"``)."""

    name: str
    unit: str


class ServoOutput(NamedTuple):
    """A servo output h_i(q): ``name``, ``unit``, the expression, and ``period`` (> 0: an angle
    modulo that period, see :class:`ctc_gym.servo.ServoKernels`; 0: none)."""

    name: str
    unit: str
    expr: sp.Expr
    period: float


class DerivedQuantity(NamedTuple):
    """A named quantity of q for tables and figures: ``name``, ``unit``, the expression."""

    name: str
    unit: str
    expr: sp.Expr


def cache_folder(cache_dir: str | os.PathLike | None = None) -> Path:
    """The folder of the generated files: ``cache_dir``, else ``$CTC_GYM_SYMBOLIC_CACHE``, else
    ``$XDG_CACHE_HOME/ctc-gym/symbolic`` (``~/.cache/ctc-gym/symbolic`` without it)."""
    if cache_dir is not None:
        return Path(cache_dir)
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "ctc-gym" / "symbolic"


def _identifier(field: str, name: Any) -> str:
    if not isinstance(name, str) or not name.isidentifier() or keyword.iskeyword(name):
        raise ValueError(f"{field}: a name must be a Python identifier; got {short_repr(name)}")
    return name


def _unit(field: str, unit: Any) -> str:
    if not isinstance(unit, str):
        raise ValueError(f"{field}: the unit must be a string (e.g. 'm'); got {short_repr(unit)}")
    return unit


def _expr(field: str, value: Any) -> sp.Expr:
    try:
        expr = sp.sympify(value, strict=True)
    except (sp.SympifyError, TypeError) as exc:
        raise ValueError(f"{field}: not a SymPy expression: {short_repr(value)}") from exc
    if not isinstance(expr, sp.Expr) or isinstance(expr, sp.MatrixBase):
        raise ValueError(f"{field}: must be a scalar SymPy expression; got {type(expr).__name__}")
    return expr


class _Printer(PythonCodePrinter):
    """Python code for numba: ``math`` functions, floats printed to round-trip (``repr``)."""

    def _print_Float(self, expr: sp.Float) -> str:
        return repr(float(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr))


class _NumpyPrinter(NumPyPrinter):
    def _print_Float(self, expr: sp.Float) -> str:
        return repr(float(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        return repr(float(expr))


def _printer(numpy: bool) -> PythonCodePrinter:
    settings = {"fully_qualified_modules": True, "strict": True}
    return _NumpyPrinter(settings) if numpy else _Printer(settings)


@dataclass(frozen=True)
class GeneratedModel:
    """What :meth:`Declaration.build` returns.

    ``kernels``: the model's :class:`~ctc_gym.models.base.ModelKernels`; ``servo``: a
    :class:`ctc_gym.servo.ServoKernels` of the servo outputs, or None (coordinate outputs);
    ``mass_matrix(p) -> (n, n)`` and ``derived(q, p) -> tuple`` of (...) arrays (q (..., n)):
    numpy functions; ``path``: the generated file; ``key``: the declaration's hash; ``module``:
    the imported generated module.
    """

    kernels: ModelKernels
    servo: Any
    mass_matrix: Callable[[np.ndarray], np.ndarray]
    derived: Callable[[np.ndarray, np.ndarray], tuple]
    path: Path
    key: str
    module: Any


#: Generated modules by key (one import per process).
_MODULES: dict[str, Any] = {}


class Declaration:
    """A system declared by its coordinates, parameters, energies, constraints and inputs.

    Call the methods in any order; each checks its arguments at once. Symbols come from the
    declaration (:meth:`coordinates`, :attr:`velocities`, :meth:`parameter`, :meth:`inputs`)
    and are real SymPy symbols: write the expressions with ``sympy`` functions (``sp.sin``,
    ``sp.atan2``, ``sp.tanh``, ``sp.sqrt`` ...). See the module docstring for an example.

    Args:
        name: the model's short name (``NatCoordModel.name``; also the generated file's stem),
            a Python identifier.
    """

    def __init__(self, name: str) -> None:
        self.name = _identifier("Declaration name", name)
        self._coords: list[Coordinate] = []
        self._q: list[sp.Symbol] = []
        self._v: list[sp.Symbol] = []
        self._params: list[Parameter] = []
        self._p: list[sp.Symbol] = []
        self._inputs: list[Input] = []
        self._u: list[sp.Symbol] = []
        self._kinetic: sp.Expr | None = None
        self._mass: sp.Matrix | None = None
        self._potential: sp.Expr = sp.Integer(0)
        self._dissipation: sp.Expr = sp.Integer(0)
        self._applied: dict[int, sp.Expr] = {}
        self._phi: list[sp.Expr] = []
        self._H: sp.Matrix | None = None
        self._power: sp.Expr | None = None
        self._controlled: tuple[int, ...] | None = None
        self._servo: list[ServoOutput] = []
        self._derived: list[DerivedQuantity] = []
        self._potential_set = self._dissipation_set = False

    # ------------------------------------------------------------------ symbols
    def _names(self) -> set[str]:
        names = {c.name for c in self._coords} | {p.name for p in self._params}
        names |= {i.name for i in self._inputs} | {str(v) for v in self._v}
        return names | {"prefix", "self"}

    def coordinates(self, **units: str) -> tuple[sp.Symbol, ...]:
        """Declare the descriptor coordinates q, in order, as ``name="unit"`` keywords; returns
        their symbols. Call once. Their rates are :attr:`velocities` (named ``<name>_dot``)."""
        if self._coords:
            raise ValueError(f"{self.name}.coordinates: already declared {self.coordinate_names}")
        if not units:
            raise ValueError(f"{self.name}.coordinates: declare at least one coordinate")
        for name, unit in units.items():
            _identifier(f"{self.name}.coordinates", name)
            _unit(f"{self.name}.coordinates {name}", unit)
            rate = f"{name}_dot"
            if name in self._names() or rate in self._names() or rate in units:
                raise ValueError(f"{self.name}.coordinates: the name {name!r} is taken")
        for name, unit in units.items():
            self._coords.append(Coordinate(name, unit))
            self._q.append(sp.Symbol(name, real=True))
            self._v.append(sp.Symbol(f"{name}_dot", real=True))
        return tuple(self._q)

    @property
    def velocities(self) -> tuple[sp.Symbol, ...]:
        """The symbols of q̇, in the coordinates' order (after :meth:`coordinates`)."""
        self._need_coordinates("velocities")
        return tuple(self._v)

    def dot(self, coordinate: sp.Symbol) -> sp.Symbol:
        """The rate symbol of one coordinate symbol."""
        return self._v[self._index("dot", coordinate)]

    def parameter(self, name: str, default: float, range: tuple[float, float], unit: str) -> sp.Symbol:
        """Declare a physical parameter (the kernels' ``p`` holds them in declaration order):
        its ``default``, the closed ``range`` (low, high) a model accepts, and its ``unit``.
        Returns its symbol."""
        field = f"{self.name}.parameter {short_repr(name)}"
        _identifier(field, name)
        if name in self._names():
            raise ValueError(f"{field}: the name is taken")
        _unit(field, unit)
        try:
            low, high = (float(x) for x in range)
        except (TypeError, ValueError):
            raise ValueError(f"{field}: range must be (low, high); got {short_repr(range)}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise ValueError(f"{field}: range must be finite with low <= high; got ({low:g}, {high:g})")
        try:
            value = in_range(f"{field}: default", default, low, high)
        except ValueError as exc:
            raise ValueError(str(exc)) from None
        self._params.append(Parameter(name, value, low, high, unit))
        self._p.append(sp.Symbol(name, real=True))
        return self._p[-1]

    def inputs(self, **units: str) -> tuple[sp.Symbol, ...]:
        """Declare the inputs u, in order, as ``name="unit"`` keywords; returns their symbols
        (for :meth:`input_power`). Call once."""
        if self._inputs:
            raise ValueError(f"{self.name}.inputs: already declared {tuple(i.name for i in self._inputs)}")
        if not units:
            raise ValueError(f"{self.name}.inputs: declare at least one input")
        for name, unit in units.items():
            _identifier(f"{self.name}.inputs", name)
            _unit(f"{self.name}.inputs {name}", unit)
            if name in self._names():
                raise ValueError(f"{self.name}.inputs: the name {name!r} is taken")
        for name, unit in units.items():
            self._inputs.append(Input(name, unit))
            self._u.append(sp.Symbol(name, real=True))
        return tuple(self._u)

    # ------------------------------------------------------------------ checks
    def _need_coordinates(self, field: str) -> None:
        if not self._coords:
            raise ValueError(f"{self.name}.{field}: declare the coordinates first")

    def _index(self, field: str, coordinate: Any) -> int:
        self._need_coordinates(field)
        if isinstance(coordinate, str):
            names = self.coordinate_names
            if coordinate in names:
                return names.index(coordinate)
        elif isinstance(coordinate, sp.Symbol) and coordinate in self._q:
            return self._q.index(coordinate)
        raise ValueError(
            f"{self.name}.{field}: {short_repr(coordinate)} is not a coordinate; "
            f"the coordinates are {list(self.coordinate_names)}"
        )

    def _check_symbols(self, field: str, expr: sp.Basic, allowed: str) -> None:
        """``allowed``: letters of the symbol kinds the expression may hold (q, v, p, u)."""
        kinds = {"q": self._q, "v": self._v, "p": self._p, "u": self._u}
        words = {"q": "coordinates", "v": "velocities", "p": "parameters", "u": "inputs"}
        ok = set().union(*(kinds[k] for k in allowed))
        bad = expr.free_symbols - ok
        if bad:
            names = sorted(str(s) for s in bad)
            mine = set().union(*kinds.values())
            twins = sorted(str(s) for s in bad - mine if str(s) in self._names())
            if twins:  # a Symbol made elsewhere: same name, other assumptions
                raise ValueError(
                    f"{self.name}.{field}: {twins} are not the declaration's symbols (use the ones "
                    "coordinates(), velocities, parameter() and inputs() return)"
                )
            what = ", ".join(words[k] for k in allowed)
            raise ValueError(f"{self.name}.{field}: may depend only on the {what}; it holds {names}")

    # ------------------------------------------------------------------ the mechanics
    def kinetic_energy(self, T: Any) -> None:
        """Declare T(q̇) [J], which must be ½ q̇ᵀ M q̇ with a constant M (natural coordinates make
        the mass matrix constant): a function of the velocities and parameters, quadratic in q̇.
        Or declare :meth:`mass_matrix` instead."""
        field = "kinetic_energy"
        self._need_coordinates(field)
        if self._kinetic is not None or self._mass is not None:
            raise ValueError(f"{self.name}.{field}: the kinetic energy or mass matrix is already declared")
        T = _expr(f"{self.name}.{field}", T)
        if T.free_symbols & set(self._q):
            names = sorted(str(s) for s in T.free_symbols & set(self._q))
            raise ValueError(
                f"{self.name}.{field}: must not depend on the coordinates (a constant mass matrix); "
                f"it depends on {names}"
            )
        self._check_symbols(field, T, "vp")
        v = sp.Matrix(self._v)
        M = sp.hessian(T, self._v)
        if M.free_symbols - set(self._p) or sp.expand(T - (v.T * M * v)[0, 0] / 2) != 0:
            raise ValueError(f"{self.name}.{field}: must be a quadratic form ½ q̇ᵀ M q̇ of the velocities")
        self._kinetic = T
        self._mass = M

    def mass_matrix(self, M: Any) -> None:
        """Declare the constant mass matrix M (n, n) [kg] directly (symmetric, entries in the
        parameters), instead of :meth:`kinetic_energy`."""
        field = "mass_matrix"
        self._need_coordinates(field)
        if self._mass is not None:
            raise ValueError(f"{self.name}.{field}: the kinetic energy or mass matrix is already declared")
        try:
            M = sp.Matrix(M)
        except (TypeError, ValueError, sp.SympifyError):
            raise ValueError(f"{self.name}.{field}: must be an n x n matrix; got {short_repr(M)}") from None
        n = self.n
        if M.shape != (n, n):
            raise ValueError(f"{self.name}.{field}: must have shape ({n}, {n}); got {M.shape}")
        self._check_symbols(field, M, "p")
        if sp.simplify(M - M.T) != sp.zeros(n, n):
            raise ValueError(f"{self.name}.{field}: must be symmetric")
        self._mass = M

    def potential_energy(self, V: Any) -> None:
        """Declare V(q) [J] (gravity, springs): Q gets −∂V/∂q."""
        field = "potential_energy"
        self._need_coordinates(field)
        if self._potential_set:
            raise ValueError(f"{self.name}.{field}: already declared")
        V = _expr(f"{self.name}.{field}", V)
        self._check_symbols(field, V, "qp")
        self._potential, self._potential_set = V, True

    def dissipation(self, D: Any) -> None:
        """Declare a Rayleigh dissipation function D(q, q̇) [W] (e.g. ½ c q̇_i²): Q gets −∂D/∂q̇."""
        field = "dissipation"
        self._need_coordinates(field)
        if self._dissipation_set:
            raise ValueError(f"{self.name}.{field}: already declared")
        D = _expr(f"{self.name}.{field}", D)
        self._check_symbols(field, D, "qvp")
        self._dissipation, self._dissipation_set = D, True

    def applied_forces(self, forces: Mapping[Any, Any]) -> None:
        """Declare generalized forces that have no potential or dissipation function (e.g. a
        smoothed Coulomb friction −F_c tanh(ẋ/v_c)), ``{coordinate: expression}`` in the
        coordinates' force units (N for a coordinate in m). They add to Q."""
        field = "applied_forces"
        self._need_coordinates(field)
        if not isinstance(forces, Mapping):
            raise ValueError(f"{self.name}.{field}: must be a mapping coordinate -> force")
        for coord, value in forces.items():
            i = self._index(field, coord)
            expr = _expr(f"{self.name}.{field}[{self.coordinate_names[i]}]", value)
            self._check_symbols(f"{field}[{self.coordinate_names[i]}]", expr, "qvp")
            self._applied[i] = self._applied.get(i, sp.Integer(0)) + expr

    def constraints(self, *phi: Any) -> None:
        """Declare the geometric constraints φ(q) = 0 (m of them; none for m = 0), functions of
        the coordinates and parameters. Call once."""
        field = "constraints"
        self._need_coordinates(field)
        if self._phi:
            raise ValueError(f"{self.name}.{field}: already declared")
        exprs = [_expr(f"{self.name}.{field}[{i}]", e) for i, e in enumerate(phi)]
        for i, e in enumerate(exprs):
            self._check_symbols(f"{field}[{i}]", e, "qp")
            if e == 0:
                raise ValueError(f"{self.name}.{field}[{i}]: is identically zero")
        self._phi = exprs

    def input_matrix(self, H: Any) -> None:
        """Declare H(q) (n, l): the generalized force of the inputs is H(q) u. Or declare
        :meth:`input_power` instead."""
        field = "input_matrix"
        self._need_inputs(field)
        if self._H is not None:
            raise ValueError(f"{self.name}.{field}: the input forces are already declared")
        try:
            H = sp.Matrix(H)
        except (TypeError, ValueError, sp.SympifyError):
            raise ValueError(f"{self.name}.{field}: must be an n x l matrix; got {short_repr(H)}") from None
        if H.shape != (self.n, self.l):
            raise ValueError(f"{self.name}.{field}: must have shape ({self.n}, {self.l}); got {H.shape}")
        self._check_symbols(field, H, "qp")
        self._H = H

    def input_power(self, P: Any) -> None:
        """Declare the inputs' virtual work with δq replaced by q̇: the power P = q̇ᵀ H(q) u,
        bilinear in the velocities and the inputs (e.g. ``F1 * x1_dot``); H follows as
        H_ij = ∂²P/∂q̇_i∂u_j."""
        field = "input_power"
        self._need_inputs(field)
        if self._H is not None:
            raise ValueError(f"{self.name}.{field}: the input forces are already declared")
        P = _expr(f"{self.name}.{field}", P)
        self._check_symbols(field, P, "qvpu")
        H = sp.Matrix(self.n, self.l, lambda i, j: sp.diff(P, self._v[i], self._u[j]))
        v, u = sp.Matrix(self._v), sp.Matrix(self._u)
        if H.free_symbols & (set(self._v) | set(self._u)) or sp.expand(P - (v.T * H * u)[0, 0]) != 0:
            raise ValueError(f"{self.name}.{field}: must be bilinear in the velocities and the inputs")
        self._power = P
        self._H = H

    def _need_inputs(self, field: str) -> None:
        self._need_coordinates(field)
        if not self._inputs:
            raise ValueError(f"{self.name}.{field}: declare the inputs first")

    # ------------------------------------------------------------------ outputs
    def controlled(self, *coordinates: Any) -> None:
        """Declare the servo outputs as coordinates, h(q) = S_cᵀ q: one per input, in the servo
        constraints' order (symbols or names)."""
        field = "controlled"
        self._need_inputs(field)
        if self._controlled is not None or self._servo:
            raise ValueError(f"{self.name}.{field}: the outputs are already declared")
        idx = tuple(self._index(field, c) for c in coordinates)
        if len(idx) != self.l or len(set(idx)) != len(idx):
            raise ValueError(
                f"{self.name}.{field}: needs {self.l} distinct coordinates (one per input); got "
                f"{[self.coordinate_names[i] for i in idx]}"
            )
        self._controlled = idx

    def servo_output(self, name: str, expr: Any, unit: str, period: float = 0.0) -> None:
        """Declare one general servo output h_i(q) (call once per input, in order), for outputs
        that are not coordinates: the model then has no ``controlled`` coordinates and its
        ``servo_kernels`` are generated. ``period`` > 0 makes it an angle modulo the period."""
        field = f"servo_output {short_repr(name)}"
        self._need_inputs(field)
        _identifier(f"{self.name}.{field}", name)
        if self._controlled is not None:
            raise ValueError(f"{self.name}.{field}: the outputs are already declared as coordinates")
        if name in {s.name for s in self._servo}:
            raise ValueError(f"{self.name}.{field}: declared twice")
        if len(self._servo) == self.l:
            raise ValueError(f"{self.name}.{field}: there is one servo output per input ({self.l})")
        e = _expr(f"{self.name}.{field}", expr)
        self._check_symbols(field, e, "qp")
        try:
            per = float(period)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}.{field}: period must be >= 0; got {short_repr(period)}") from None
        if not (math.isfinite(per) and per >= 0.0):
            raise ValueError(f"{self.name}.{field}: period must be finite and >= 0; got {per:g}")
        self._servo.append(ServoOutput(name, _unit(f"{self.name}.{field}", unit), e, per))

    def derived(self, name: str, expr: Any, unit: str) -> None:
        """Declare a named quantity of q (and the parameters) for tables and figures."""
        field = f"derived {short_repr(name)}"
        self._need_coordinates(field)
        _identifier(f"{self.name}.{field}", name)
        if name in {d.name for d in self._derived}:
            raise ValueError(f"{self.name}.{field}: declared twice")
        e = _expr(f"{self.name}.{field}", expr)
        self._check_symbols(field, e, "qp")
        self._derived.append(DerivedQuantity(name, _unit(f"{self.name}.{field}", unit), e))

    # ------------------------------------------------------------------ read back
    @property
    def n(self) -> int:
        """Number of coordinates."""
        return len(self._coords)

    @property
    def m(self) -> int:
        """Number of geometric constraints."""
        return len(self._phi)

    @property
    def l(self) -> int:  # noqa: E743 - the paper's symbol
        """Number of inputs."""
        return len(self._inputs)

    @property
    def coordinate_names(self) -> tuple[str, ...]:
        return tuple(c.name for c in self._coords)

    @property
    def parameters(self) -> tuple[Parameter, ...]:
        """The declared parameters, in the order of the parameter vector ``p``."""
        return tuple(self._params)

    def _complete(self) -> None:
        """Refuse an incomplete declaration, naming what is missing."""
        self._need_coordinates("build")
        if self._mass is None:
            raise ValueError(f"{self.name}: declare the kinetic_energy or the mass_matrix")
        if not self._inputs or self._H is None:
            raise ValueError(f"{self.name}: declare the inputs and their input_matrix or input_power")
        if self._controlled is None and len(self._servo) != self.l:
            raise ValueError(
                f"{self.name}: declare the outputs, controlled(...) or one servo_output per input "
                f"({self.l}); got {len(self._servo)}"
            )

    # ------------------------------------------------------------------ derivation
    def _canonical(self) -> dict[sp.Symbol, sp.Symbol]:
        """The map from the declared symbols to the generated code's names (q_i, v_i, p_i, u_i)."""
        to_c: dict[sp.Symbol, sp.Symbol] = {}
        for kind, syms in (("q", self._q), ("v", self._v), ("p", self._p), ("u", self._u)):
            for i, s in enumerate(syms):
                to_c[s] = sp.Symbol(f"{kind}_{i}", real=True)
        return to_c

    def _derive(self) -> dict[str, Any]:
        """Every generated quantity, as canonical SymPy matrices."""
        to_c = self._canonical()
        n, m, l = self.n, self.m, self.l  # noqa: E741
        q = sp.Matrix([to_c[s] for s in self._q])
        v = sp.Matrix([to_c[s] for s in self._v])
        u = sp.Matrix([to_c[s] for s in self._u])
        lam = sp.Matrix([sp.Symbol(f"lam_{i}", real=True) for i in range(m)])

        def c(e: Any) -> Any:
            return sp.sympify(e).xreplace(to_c)

        phi = sp.Matrix([c(e) for e in self._phi]) if m else sp.zeros(0, 1)
        phi_q = phi.jacobian(q) if m else sp.zeros(0, n)
        gamma = sp.Matrix([(v.T * sp.hessian(phi[i], list(q)) * v)[0, 0] for i in range(m)]) if m else phi
        H = c(self._H)
        w = (phi_q.T * lam if m else sp.zeros(n, 1)) - H * u
        contraction = w.jacobian(q)
        V, D = c(self._potential), c(self._dissipation)
        Q = sp.Matrix(
            [-sp.diff(V, q[i]) - sp.diff(D, v[i]) + c(self._applied.get(i, sp.Integer(0))) for i in range(n)]
        )
        derived = sp.Matrix([c(d.expr) for d in self._derived]) if self._derived else sp.zeros(0, 1)
        out = {
            "phi": phi,
            "phi_q": phi_q,
            "gamma": gamma,
            "contraction": contraction,
            "Q": Q,
            "Q_q": Q.jacobian(q),
            "Q_v": Q.jacobian(v),
            "H": H,
            "derived": derived,
            "M": c(self._mass),
        }
        if self._servo:
            h = sp.Matrix([c(s.expr) for s in self._servo])
            hq = h.jacobian(q)
            gs = sp.Matrix([(v.T * sp.hessian(h[i], list(q)) * v)[0, 0] for i in range(l)])
            out.update(h=h, h_q=hq, h_gamma=gs, h_gamma_q=gs.jacobian(q), h_gamma_v=gs.jacobian(v))
        return out

    def key(self) -> str:
        """The hash (hex) of the declaration's deterministic text (see "Caching")."""
        self._complete()
        to_c = self._canonical()

        def s(e: Any) -> str:
            return sp.srepr(sp.sympify(e).xreplace(to_c))

        lines = [
            f"generator {_source_digest()}",
            f"sympy {sp.__version__}",
            f"name {self.name}",
            f"coordinates {self.coordinate_names}",
            f"parameters {tuple(p.name for p in self._params)}",
            f"inputs {tuple(i.name for i in self._inputs)}",
            f"mass {s(self._mass)}",
            f"potential {s(self._potential)}",
            f"dissipation {s(self._dissipation)}",
            f"applied {[(i, s(self._applied[i])) for i in sorted(self._applied)]}",
            f"constraints {[s(e) for e in self._phi]}",
            f"input_matrix {s(self._H)}",
            f"servo {[(o.name, s(o.expr), repr(o.period)) for o in self._servo]}",
            f"derived {[(d.name, s(d.expr)) for d in self._derived]}",
        ]
        return hashlib.sha256("\n".join(lines).encode()).hexdigest()[:20]

    def source(self) -> str:
        """The generated Python source (what the cache file holds)."""
        key = self.key()
        d = self._derive()
        n, m = self.n, self.m
        nd = len(self._derived)
        names = ", ".join(f"q[{i}] = {c}" for i, c in enumerate(self.coordinate_names))
        pnames = ", ".join(f"p[{i}] = {p.name}" for i, p in enumerate(self._params))
        unames = ", ".join(f"u[{i}] = {x.name}" for i, x in enumerate(self._inputs))
        parts = [
            f"{_HEADER}{key}",
            f'"""Kernels of the declared system {self.name!r}, generated by ctc_gym.symbolic (do not edit).',
            "",
            f"n = {n} coordinates: {names}",
            f"v = the rates of q; lam = the multipliers ({m}); {unames}",
            f"parameters: {pnames or '(none)'}",
            '"""',
            "",
            "import math",
            "",
            "import numpy",
            "from numba import njit",
        ]
        kernels = [
            ("phi", "q, p, out", [("out", d["phi"])]),
            ("phi_q", "q, p, out", [("out", d["phi_q"])]),
            ("gamma", "q, v, p, out", [("out", d["gamma"])]),
            ("contraction", "q, lam, u, p, out", [("out", d["contraction"])]),
            ("gen_force", "q, v, p, out", [("out", d["Q"])]),
            ("gen_force_jac", "q, v, p, dq, dv", [("dq", d["Q_q"]), ("dv", d["Q_v"])]),
            ("input_matrix", "q, p, out", [("out", d["H"])]),
            ("derived", "q, p, out", [("out", d["derived"])]),
        ]
        if self._servo:
            kernels += [
                ("servo_output", "q, p, out", [("out", d["h"])]),
                ("servo_output_jac", "q, p, out", [("out", d["h_q"])]),
                ("servo_output_gamma", "q, v, p, out", [("out", d["h_gamma"])]),
                (
                    "servo_output_gamma_jac",
                    "q, v, p, dq, dv",
                    [("dq", d["h_gamma_q"]), ("dv", d["h_gamma_v"])],
                ),
            ]
        for fname, args, outs in kernels:
            parts += ["", "", "@njit(cache=True)", f"def {fname}({args}):"]
            parts += _body(outs, numpy=False, vector_rows=fname in _VECTOR_KERNELS)
        # numpy functions, for analysis and the model class
        parts += ["", "", "def mass_matrix_np(p):", f'    """M ({n}, {n}) from the parameter vector p."""']
        parts += [f"    out = numpy.empty(({n}, {n}))"]
        parts += _body([("out", d["M"])], numpy=False, vector_rows=False)
        parts += ["    return out"]
        parts += [
            "",
            "",
            "def derived_np(q, p):",
            f'    """The {nd} derived quantities of q (..., {n}), a tuple."""',
        ]
        parts += ["    q = numpy.asarray(q, dtype=numpy.float64)", "    shape = q.shape[:-1]"]
        parts += _numpy_derived(d["derived"])
        return "\n".join(parts) + "\n"

    def build(self, cache_dir: str | os.PathLike | None = None) -> GeneratedModel:
        """Generate (or reuse) the kernel file, import it and bundle its functions.

        A file already in the cache for the same key is imported as it is (never rewritten);
        in one process, a key is imported once.
        """
        key = self.key()
        path = cache_folder(cache_dir) / f"{self.name}_{key}.py"
        module = _MODULES.get(key)
        if module is None or Path(module.__file__) != path:
            if not _is_complete(path, key):
                _write_once(path, self.source(), key)
            module = _import(path, f"_ctc_gym_symbolic_{self.name}_{key}")
            _MODULES[key] = module
        kernels = ModelKernels(
            phi=module.phi,
            phi_q=module.phi_q,
            gamma=module.gamma,
            contraction=module.contraction,
            gen_force=module.gen_force,
            gen_force_jac=module.gen_force_jac,
            input_matrix=module.input_matrix,
            derived=module.derived,
        )
        servo = None
        if self._servo:
            from .servo import ServoKernels

            servo = ServoKernels(
                module.servo_output,
                module.servo_output_jac,
                module.servo_output_gamma,
                module.servo_output_gamma_jac,
                period=tuple(s.period for s in self._servo),
            )
        return GeneratedModel(kernels, servo, module.mass_matrix_np, module.derived_np, path, key, module)

    # ------------------------------------------------------------------ the model class
    def model_class(
        self,
        *,
        default_gains: tuple[Sequence[float], Sequence[float]] | None = None,
        default_force_scale: float | None = None,
        default_residual_fraction: float | None = None,
        bases: tuple[type, ...] = (NatCoordModel,),
        class_name: str | None = None,
        cache_dir: str | os.PathLike | None = None,
        doc: str | None = None,
    ) -> type[NatCoordModel]:
        """A :class:`~ctc_gym.models.base.NatCoordModel` subclass of the declaration.

        Its constructor takes the parameters as keywords (or positionally, in order) with
        their defaults, and ``prefix`` (the name of the block in error messages); a value
        outside its range raises ``ValueError: <prefix>.<name> must be in [low, high]; got x``.

        Args:
            default_gains: (K_P, K_D) diagonals, n entries each; None: the base's (required if
                the base has none).
            default_force_scale, default_residual_fraction: see ``NatCoordModel``; None: the
                base's (``NatCoordModel``: 10 and 0.1).
            bases: the base classes (a ``NatCoordModel`` subclass first, e.g. one that provides
                ``analytical_reference`` and ``trajectory_from_dict``).
            class_name: the class's name (default: the declaration's name in CamelCase +
                ``Model``); bind the class to that name at module level to make it picklable.
            cache_dir: see :func:`cache_folder`.
            doc: the class docstring (default: one generated from the declaration).
        """
        self._complete()
        n = self.n
        if (
            not bases
            or not all(isinstance(b, type) for b in bases)
            or not issubclass(bases[0], NatCoordModel)
        ):
            raise ValueError(f"{self.name}.model_class: bases must start with a NatCoordModel subclass")
        if default_gains is None:
            default_gains = getattr(bases[0], "default_gains", None)
            if default_gains is None:
                raise ValueError(f"{self.name}.model_class: give default_gains (K_P, K_D), {n} entries each")
        if default_force_scale is None:
            default_force_scale = bases[0].default_force_scale
        if default_residual_fraction is None:
            default_residual_fraction = bases[0].default_residual_fraction
        try:
            kp, kd = default_gains
        except (TypeError, ValueError):
            raise ValueError(
                f"{self.name}.model_class: default_gains must be (K_P, K_D); got {short_repr(default_gains)}"
            ) from None
        gains = []
        for label, g in (("K_P", kp), ("K_D", kd)):
            try:
                vals = tuple(float(x) for x in g)
            except (TypeError, ValueError):
                vals = ()
            if len(vals) != n or not all(math.isfinite(x) and x >= 0 for x in vals):
                raise ValueError(
                    f"{self.name}.model_class: default_gains {label} must be {n} finite entries >= 0; "
                    f"got {short_repr(g)}"
                )
            gains.append(vals)
        for label, x in (
            ("default_force_scale", default_force_scale),
            ("default_residual_fraction", default_residual_fraction),
        ):
            if isinstance(x, bool) or not isinstance(x, (int, float)) or not (math.isfinite(x) and x > 0):
                raise ValueError(
                    f"{self.name}.model_class: {label} must be a finite number > 0; got {short_repr(x)}"
                )
        self._check_bases(bases)
        gen = self.build(cache_dir)
        params = self.parameters
        mass_fn, derived_fn = gen.mass_matrix, gen.derived
        derived_names = tuple(x.name for x in self._derived)
        decl_name = self.name

        def __init__(self, *args: Any, prefix: str = "model", **kwargs: Any) -> None:  # noqa: N807
            try:
                bound = signature.bind(self, *args, prefix=prefix, **kwargs)
            except TypeError as exc:
                raise TypeError(
                    f"{type(self).__name__}: {exc}; parameters: {[p.name for p in params]}"
                ) from None
            bound.apply_defaults()
            values = [in_range(f"{prefix}.{p.name}", bound.arguments[p.name], p.low, p.high) for p in params]
            self.params = np.array(values, dtype=np.float64)
            self.params.setflags(write=False)
            M = np.asarray(mass_fn(self.params), dtype=np.float64)
            try:
                np.linalg.cholesky(M)
            except np.linalg.LinAlgError:
                shown = ", ".join(f"{p.name}={v:g}" for p, v in zip(params, values))
                raise ValueError(f"{prefix}: the mass matrix is not positive definite at {shown}") from None
            self.mass_matrix = M
            self.mass_matrix.setflags(write=False)

        signature = inspect.Signature(
            [inspect.Parameter("self", inspect.Parameter.POSITIONAL_OR_KEYWORD)]
            + [
                inspect.Parameter(p.name, inspect.Parameter.POSITIONAL_OR_KEYWORD, default=p.default)
                for p in params
            ]
            + [inspect.Parameter("prefix", inspect.Parameter.KEYWORD_ONLY, default="model")]
        )
        __init__.__signature__ = signature  # type: ignore[attr-defined]

        def derived(self, q: np.ndarray) -> dict[str, np.ndarray]:
            """The declared derived quantities of q (..., n), keyed by ``derived_names``."""
            return dict(zip(derived_names, derived_fn(q, self.params)))

        def replace(self, **changes: float) -> NatCoordModel:
            """A copy with some parameters changed, e.g. ``model.replace(m2=1.3)``."""
            values = self.as_dict()
            unknown = set(changes) - set(values)
            if unknown:
                raise ValueError(
                    f"unknown {decl_name} parameter(s) {sorted(unknown)}; allowed: {list(values)}"
                )
            values.update(changes)
            return type(self)(**values)

        class_name = class_name or "".join(w.capitalize() for w in self.name.split("_")) + "Model"
        _identifier(f"{self.name}.model_class class_name", class_name)
        caller = sys._getframe(1).f_globals.get("__name__", __name__)
        summary = doc or (
            f"The declared system {self.name!r}: q = {list(self.coordinate_names)}, "
            f"u = {[i.name for i in self._inputs]}, {self.m} constraint(s).\n\n"
            "Args:\n"
            + "".join(
                f"    {p.name}: [{p.unit}], in [{p.low:g}, {p.high:g}] (default {p.default:g}).\n"
                for p in params
            )
            + "    prefix: the name of the parameter block in error messages.\n"
        )
        namespace = {
            "__doc__": summary,
            "__module__": caller,
            "__qualname__": class_name,
            "__init__": __init__,
            "derived": derived,
            "replace": replace,
            "name": self.name,
            "coordinate_names": self.coordinate_names,
            "coordinate_units": tuple(c.unit for c in self._coords),
            "input_names": tuple(i.name for i in self._inputs),
            "input_units": tuple(i.unit for i in self._inputs),
            "num_constraints": self.m,
            "controlled": self._controlled or (),
            "param_names": tuple(p.name for p in params),
            "param_units": tuple(p.unit for p in params),
            "param_ranges": tuple((p.low, p.high) for p in params),
            "kernels": gen.kernels,
            "servo_kernels": gen.servo,
            "derived_names": derived_names,
            "derived_units": tuple(x.unit for x in self._derived),
            "default_gains": tuple(gains),
            "default_force_scale": float(default_force_scale),
            "default_residual_fraction": float(default_residual_fraction),
            "declaration": self,
            "generated": gen,
        }
        return type(class_name, bases, namespace)

    def _check_bases(self, bases: tuple[type, ...]) -> None:
        """A base class that names its coordinates, inputs or parameters (a hand-written model
        whose reference is reused) reads them by position: the declaration must match it."""
        mine = {
            "coordinate_names": self.coordinate_names,
            "input_names": tuple(i.name for i in self._inputs),
            "param_names": tuple(p.name for p in self._params),
            "num_constraints": self.m,
        }
        for base_cls in bases:
            for attr, value in mine.items():
                theirs = getattr(base_cls, attr, None)
                if theirs is None:  # NatCoordModel only annotates them
                    continue
                if (theirs if attr == "num_constraints" else tuple(theirs)) != value:
                    raise ValueError(
                        f"{self.name}.model_class: bases {base_cls.__name__}.{attr} is {theirs!r}; "
                        f"the declaration has {value!r}"
                    )

    def system(self, model: type[NatCoordModel], **task: Any) -> System:
        """A :class:`~ctc_gym.models.base.System` of ``model`` (from :meth:`model_class`) with
        ``param_units`` and, for general servo outputs, ``servo`` filled in from the
        declaration; ``task`` holds the other ``System`` fields (name, stem, title, outputs ...).
        ``outputs`` may also be given as {output name: reward scale}."""
        if getattr(model, "declaration", None) is not self:
            raise ValueError(
                f"{self.name}.system: model must be a class made by this declaration's model_class"
            )
        outputs = task.get("outputs")
        if isinstance(outputs, Mapping):
            units = {c.name: c.unit for c in self._coords} | {s.name: s.unit for s in self._servo}
            bad = set(outputs) - set(units)
            if bad:
                raise ValueError(
                    f"{self.name}.system: outputs {sorted(bad)} are not outputs of the declaration"
                )
            task["outputs"] = tuple(Quantity(k, units[k], float(s)) for k, s in outputs.items())
        task.setdefault("param_units", model.param_units)
        if model.servo_kernels is not None:
            task.setdefault("servo", model.servo_kernels)
        return System(model=model, **task)


# ---------------------------------------------------------------------------------- code writing
#: Kernels whose single output is a vector (rows indexed out[i]); the others are matrices.
_VECTOR_KERNELS = frozenset({"phi", "gamma", "gen_force", "derived", "servo_output", "servo_output_gamma"})


def _body(outs: list[tuple[str, sp.Matrix]], numpy: bool, vector_rows: bool) -> list[str]:
    """The statements that write every entry of the outputs: unpacked symbols, CSE temporaries,
    then one assignment per entry (zeros included)."""
    printer = _printer(numpy)
    entries: list[tuple[str, sp.Expr]] = []
    for name, mat in outs:
        rows, cols = mat.shape
        for i in range(rows):
            for j in range(cols):
                target = f"{name}[{i}]" if vector_rows else f"{name}[{i}, {j}]"
                entries.append((target, sp.sympify(mat[i, j])))
    if not entries:
        return ["    pass"]
    nonzero = [e for _, e in entries if not (e.is_Number)]
    temps, reduced = sp.cse(nonzero, symbols=sp.numbered_symbols("t_"), order="canonical")
    free: set[sp.Symbol] = set()
    for _, e in temps:
        free |= e.free_symbols
    for e in reduced:
        free |= e.free_symbols
    free -= {t for t, _ in temps}
    lines = []
    for s in sorted(free, key=_symbol_order):
        kind, idx = str(s).rsplit("_", 1)
        lines.append(f"    {s} = {kind}[{idx}]")
    for t, e in temps:
        lines.append(f"    {t} = {_code(printer, e)}")
    it = iter(reduced)
    for target, e in entries:
        code = repr(float(e)) if e.is_Number else _code(printer, next(it))
        lines.append(f"    {target} = {code}")
    return lines


def _symbol_order(s: sp.Symbol) -> tuple[str, int]:
    kind, idx = str(s).rsplit("_", 1)
    return kind, int(idx)


def _code(printer: PythonCodePrinter, expr: sp.Expr) -> str:
    try:
        return printer.doprint(expr)
    except Exception as exc:  # sympy raises several types for an unprintable function
        raise ValueError(f"cannot generate code for {short_repr(expr)}: {exc}".splitlines()[0]) from None


def _numpy_derived(derived: sp.Matrix) -> list[str]:
    if derived.shape[0] == 0:
        return ["    return ()"]
    printer = _printer(True)
    exprs = list(derived)
    free: set[sp.Symbol] = set().union(*(e.free_symbols for e in exprs))
    lines = []
    for s in sorted(free, key=_symbol_order):
        kind, idx = str(s).rsplit("_", 1)
        lines.append(f"    {s} = q[..., {idx}]" if kind == "q" else f"    {s} = p[{idx}]")
    values = []
    for e in exprs:
        values.append(
            f"numpy.broadcast_to(numpy.asarray({_code(printer, e)}, dtype=numpy.float64), shape).copy()"
        )
    lines.append("    return (" + ", ".join(values) + ",)")
    return lines


# ---------------------------------------------------------------------------------- the cache file
_SOURCE_DIGEST: list[str] = []


def _source_digest() -> str:
    """A hash of the source of what writes the generated file (the derivation, the code
    writers, the printers): how the code is generated is part of every key. The declaration
    checks and the model class are left out, so editing them does not regenerate (and
    recompile) every file."""
    if not _SOURCE_DIGEST:
        writers = (
            Declaration._canonical,
            Declaration._derive,
            Declaration.source,
            _body,
            _symbol_order,
            _code,
            _numpy_derived,
            _Printer,
            _NumpyPrinter,
            _printer,
        )
        h = hashlib.sha256(_HEADER.encode())
        for obj in writers:
            h.update(inspect.getsource(obj).encode())
        _SOURCE_DIGEST.append(h.hexdigest()[:16])
    return _SOURCE_DIGEST[0]


def _is_complete(path: Path, key: str) -> bool:
    """Whether ``path`` is a generated file of ``key`` (its first line names the key)."""
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.readline().rstrip("\n") == f"{_HEADER}{key}"
    except OSError:
        return False


def _write_once(path: Path, text: str, key: str) -> None:
    """Write ``text`` to ``path`` atomically, never replacing a complete file another process
    wrote meanwhile (so a file numba has cached against keeps its modification time)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.pid{os.getpid()}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        try:
            os.link(tmp, path)  # atomic, and fails if the file exists
        except FileExistsError:
            if not _is_complete(path, key):  # a stale or foreign file under the name: replace it
                os.replace(tmp, path)
        except OSError:  # no hard links on this file system
            os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _import(path: Path, module_name: str) -> Any:
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot import the generated kernels {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        sys.modules.pop(module_name, None)
        raise
    return module
