"""Episode metrics against the analytical trajectory (of the simulated plant), named from each
system's declaration (:class:`~ctc_gym.models.base.System`).

Per episode, over the control instants t_1 .. t_N after each step. Each error is reported in the
thousandths of its declared unit (m → mm, rad → mrad; see :func:`display_unit`), the unit the
last part of the metric's name; errors in rad are wrapped to (−π, π]:

=====================================  ===========================================================
metric                                 definition
=====================================  ===========================================================
``rms_<y>_error_<u>``, ``max_…``       each output y (``System.outputs``) against its desired path
``rms_<c>_error_<u>``, ``max_…``       each uncontrolled coordinate c against the analytical one
``rms_<d>_error_<u>``, ``max_…``       each derived quantity d (``System.derived``) against the
                                       reference's (not repeated when an output has its name)
``rms_force_error_N``                  RMS of F_applied − Fᵃⁿ
``max_force_error_N``                  max |F_applied − Fᵃⁿ|
``max_force_N``                        max |F_applied| (a spike shows here when the RMS looks fine)
``effort_N2s``                         ∫ F_applied² dt (rectangle rule over the held inputs)
``saturated_fraction``                 fraction of steps in which an input was clipped
``max_constraint_residual_m``          max geometric-constraint residual of the plant
``steps``                              number of steps scored (an episode may end early)
``rms_output_error_<u>``, ``max_…``    the Euclidean norm of the output errors, when every output
                                       has the same unit
``rms_scaled_output_error``, ``max_…`` the norm of the output errors, each divided by its tracking
                                       scale (``Quantity.scale``): dimensionless
=====================================  ===========================================================

With several inputs, force errors, peaks and effort use the Euclidean norm over the inputs (in
the inputs' units, N or N m). Lower is better for all but ``steps``. For example the cart-pole
(output x2 in m, uncontrolled x1 and z2 in m, derived ψ in rad) reports ``rms_x2_error_mm``,
``rms_x1_error_mm``, ``rms_z2_error_mm``, ``rms_psi_error_mrad``, ...

The **headline score** of a system (:func:`score_name`) is the metric its declaration names
(``System.score``), else ``rms_scaled_output_error``. :func:`summarize` gives mean, std and the
worst (largest) value over episodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from .models.base import NatCoordModel, Quantity, System, get_system

#: The headline score of a system that declares none: RMS of the scaled output-error norm.
SCALED_SCORE = "rms_scaled_output_error"

#: Reported units of the declared ones: (name in the metric, factor from the declared unit).
DISPLAY_UNITS = {"m": ("mm", 1e3), "rad": ("mrad", 1e3)}


def display_unit(unit: str) -> tuple[str, float]:
    """The unit an error declared in ``unit`` is reported in, and the factor to it: ``"m"`` →
    (``"mm"``, 1000), ``"rad"`` → (``"mrad"``, 1000); any other unit as it is (factor 1, with
    ``/`` and spaces written ``_per_`` and ``_`` so that it fits in a metric's name)."""
    if unit in DISPLAY_UNITS:
        return DISPLAY_UNITS[unit]
    return unit.replace("/", "_per_").replace(" ", "_"), 1.0


def error_name(kind: str, name: str, unit: str) -> str:
    """The metric name of quantity ``name``'s error declared in ``unit``: ``kind`` (``"rms"`` or
    ``"max"``) ``_<name>_error_<reported unit>``, e.g. ``rms_theta2_error_mrad``."""
    return f"{kind}_{name}_error_{display_unit(unit)[0]}"


def metric_unit(metric: str) -> str:
    """The unit a metric is reported in, from its name: for example ``rms_x2_error_mm`` → ``"mm"``,
    ``rms_scaled_output_error`` → ``"1"`` (dimensionless: in tracking scales)."""
    if metric in (SCALED_SCORE, "max_scaled_output_error"):
        return "1"
    if "_error_" in metric:
        return metric.rsplit("_error_", 1)[1]
    return metric.rsplit("_", 1)[1] if "_" in metric else ""


def score_name(system: System | str) -> str:
    """The name of the headline score of ``system`` (a :class:`System` or its registry name):
    its declared ``score``, else :data:`SCALED_SCORE`."""
    sys_ = get_system(system) if isinstance(system, str) else system
    return sys_.score or SCALED_SCORE


def score_label(system: System | str) -> str:
    """How tables write the headline score of ``system``, with its unit: e.g. ``RMS x2 − x2ᵈ
    [mm]`` for a declared single-output score, ``RMS ‖(y − yᵈ) / s‖ [1]`` for the scaled norm."""
    sys_ = get_system(system) if isinstance(system, str) else system
    name = score_name(sys_)
    if name == SCALED_SCORE:
        return "RMS ‖(y − yᵈ) / s‖ [1]"
    for q in sys_.outputs:
        if name == error_name("rms", q.name, q.unit):
            return f"RMS {q.label} − {q.label}ᵈ [{metric_unit(name)}]"
    return f"{name} [{metric_unit(name)}]"


def primary(metrics: dict[str, Any], system: System | str) -> Any:
    """The headline score of ``system`` in ``metrics`` (a metrics dict or a :func:`summarize`
    dict): ``metrics[score_name(system)]``."""
    return metrics[score_name(system)]


def __getattr__(name: str) -> Any:
    if name == "PRIMARY":  # computed on first use: the registry is only imported then
        from .models import DEFAULT_SYSTEM

        return score_name(DEFAULT_SYSTEM)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


# ``PRIMARY`` (module ``__getattr__``): the headline score's name of
# :data:`ctc_gym.models.DEFAULT_SYSTEM`, for code written for that system alone.
__all__ = [
    "DISPLAY_UNITS",
    "SCALED_SCORE",
    "EpisodeRecorder",
    "display_unit",
    "episode_metrics",
    "error_metrics",
    "error_name",
    "general_metrics",
    "metric_names",
    "metric_unit",
    "primary",
    "score_label",
    "score_name",
    "summarize",
]


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def _wrap(err: np.ndarray, unit: str) -> np.ndarray:
    """``err`` (T,) as float64; wrapped to (−π, π] when its unit is rad."""
    e = np.asarray(err, dtype=np.float64).reshape(-1)
    return np.angle(np.exp(1j * e)) if unit == "rad" else e


def error_metrics(name: str, error: np.ndarray, unit: str) -> dict[str, float]:
    """``rms_<name>_error_<u>`` and ``max_<name>_error_<u>`` of ``error`` (T,) given in ``unit``
    and reported in :func:`display_unit` of it (an error in rad is wrapped first)."""
    factor = display_unit(unit)[1]
    e = _wrap(error, unit)
    return {error_name("rms", name, unit): factor * _rms(e), error_name("max", name, unit): factor * _max(e)}


def _input_metrics(
    h: float, force: np.ndarray, force_ref: np.ndarray, saturated: np.ndarray, constraint_residual: np.ndarray
) -> dict[str, float]:
    """The inputs' and the constraint's metrics; ``force``/``force_ref`` (T, l), ``h`` [s]."""
    df = np.linalg.norm(force - force_ref, axis=1)
    sat = np.asarray(saturated, dtype=bool).reshape(-1)
    return {
        "rms_force_error_N": _rms(df),
        "max_force_error_N": _max(df),
        "max_force_N": _max(np.linalg.norm(force, axis=1)),
        "effort_N2s": float(np.sum(force * force) * h),
        "saturated_fraction": float(np.mean(sat)) if sat.size else 0.0,
        "max_constraint_residual_m": _max(np.asarray(constraint_residual, dtype=np.float64)),
        "steps": float(force.shape[0]),
    }


def _as_inputs(force: np.ndarray, force_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    f = np.asarray(force, dtype=np.float64)
    f = f.reshape(f.shape[0], -1) if f.ndim else f.reshape(1, 1)
    return f, np.asarray(force_ref, dtype=np.float64).reshape(f.shape)


def _check_lengths(arrays: Sequence[np.ndarray]) -> None:
    sizes = {int(np.shape(a)[0]) if np.ndim(a) else 1 for a in arrays}
    if len(sizes) != 1:
        raise ValueError(f"all episode arrays must have the same length; got sizes {sorted(sizes)}")


def general_metrics(
    h: float,
    errors: dict[str, np.ndarray],
    angles: dict[str, np.ndarray],
    force: np.ndarray,
    force_ref: np.ndarray,
    saturated: np.ndarray,
    constraint_residual: np.ndarray,
) -> dict[str, float]:
    """Metrics of one episode from named errors: ``errors`` name -> (T,) position errors [m],
    ``angles`` name -> (T,) angle errors [rad] (wrapped here), ``force``/``force_ref`` (T,) or
    (T, l) in the inputs' units, ``saturated`` (T,) bool, ``constraint_residual`` (T,) [m],
    ``h`` [s]. :func:`episode_metrics` names them from a system's declaration instead."""
    if not h > 0:
        raise ValueError(f"h must be > 0; got {h}")
    f, fr = _as_inputs(force, force_ref)
    named = [np.asarray(a).reshape(-1) for a in (*errors.values(), *angles.values())]
    flags = [np.asarray(saturated).reshape(-1), np.asarray(constraint_residual).reshape(-1)]
    _check_lengths([*named, *flags, f])
    out: dict[str, float] = {}
    for name, err in errors.items():
        out.update(error_metrics(name, err, "m"))
    for name, err in angles.items():
        out.update(error_metrics(name, err, "rad"))
    out.update(_input_metrics(h, f, fr, saturated, constraint_residual))
    return out


def _uncontrolled(model: type[NatCoordModel] | NatCoordModel) -> list[int]:
    return [i for i in range(len(model.coordinate_names)) if i not in model.controlled]


def metric_names(system: System | str) -> list[str]:
    """Every metric :func:`episode_metrics` reports for ``system``, in its order."""
    sys_ = get_system(system) if isinstance(system, str) else system
    model = sys_.model
    named: list[tuple[str, str]] = [(q.name, q.unit) for q in sys_.outputs]
    named += [(model.coordinate_names[j], model.coordinate_units[j]) for j in _uncontrolled(model)]
    seen = {n for n, _ in named}
    named += [(q.name, q.unit) for q in sys_.derived if q.name not in seen]
    out = [error_name(k, n, u) for n, u in named for k in ("rms", "max")]
    out += ["rms_force_error_N", "max_force_error_N", "max_force_N", "effort_N2s"]
    out += ["saturated_fraction", "max_constraint_residual_m", "steps"]
    units = {q.unit for q in sys_.outputs}
    if len(units) == 1:
        (unit,) = units
        out += [error_name("rms", "output", unit), error_name("max", "output", unit)]
    return out + [SCALED_SCORE, "max_scaled_output_error"]


def episode_metrics(
    system: System | str,
    h: float,
    output_errors: np.ndarray,
    coordinate_errors: np.ndarray,
    derived_errors: np.ndarray,
    force: np.ndarray,
    force_ref: np.ndarray,
    saturated: np.ndarray,
    constraint_residual: np.ndarray,
) -> dict[str, float]:
    """The metrics of one episode of ``system`` (see the module docstring), in the order of
    :func:`metric_names`.

    Args:
        system: the :class:`System` (or its registry name) whose declaration names and scales
            the errors.
        h: the control period [s].
        output_errors: (T, l) y − yᵈ of the outputs, in ``System.outputs`` order and their
            declared units.
        coordinate_errors: (T, n_u) the uncontrolled coordinates minus their analytical
            reference, in the model's ``uncontrolled`` order and ``coordinate_units``.
        derived_errors: (T, d) the derived quantities minus the reference's, in
            ``System.derived`` order and declared units.
        force: (T,) or (T, l) the inputs applied over the step that ended at each instant.
        force_ref: same shape, the analytical inputs at the start of that step.
        saturated: (T,) whether an input was clipped.
        constraint_residual: (T,) the plant's constraint residual [m].
    """
    sys_ = get_system(system) if isinstance(system, str) else system
    if not h > 0:
        raise ValueError(f"h must be > 0; got {h}")
    model = sys_.model
    unc = _uncontrolled(model)
    f, fr = _as_inputs(force, force_ref)
    T = f.shape[0]
    blocks = {
        "output_errors": (output_errors, len(sys_.outputs)),
        "coordinate_errors": (coordinate_errors, len(unc)),
        "derived_errors": (derived_errors, len(sys_.derived)),
    }
    arr: dict[str, np.ndarray] = {}
    for key, (value, width) in blocks.items():
        a = np.asarray(value, dtype=np.float64)
        a = a.reshape(a.shape[0] if a.ndim else 1, -1) if a.size else np.zeros((T, 0))
        if a.shape[1] != width:
            raise ValueError(f"{key} must have {width} column(s); got shape {np.shape(value)}")
        arr[key] = a
    flags = [np.asarray(saturated).reshape(-1), np.asarray(constraint_residual).reshape(-1)]
    _check_lengths([*arr.values(), *flags, f])
    out: dict[str, float] = {}
    outputs: list[Quantity] = list(sys_.outputs)
    for j, q in enumerate(outputs):
        out.update(error_metrics(q.name, arr["output_errors"][:, j], q.unit))
    for k, j in enumerate(unc):
        name, unit = model.coordinate_names[j], model.coordinate_units[j]
        out.update(error_metrics(name, arr["coordinate_errors"][:, k], unit))
    names = {q.name for q in outputs}
    for k, q in enumerate(sys_.derived):
        if q.name not in names:  # an output of that name is scored against its desired path
            out.update(error_metrics(q.name, arr["derived_errors"][:, k], q.unit))
    out.update(_input_metrics(h, f, fr, saturated, constraint_residual))
    wrapped = np.stack([_wrap(arr["output_errors"][:, j], q.unit) for j, q in enumerate(outputs)], axis=1)
    units = {q.unit for q in outputs}
    if len(units) == 1:
        (unit,) = units
        factor, norm = display_unit(unit)[1], np.linalg.norm(wrapped, axis=1)
        out[error_name("rms", "output", unit)] = factor * _rms(norm)
        out[error_name("max", "output", unit)] = factor * _max(norm)
    scaled = np.linalg.norm(wrapped / np.array([q.scale for q in outputs]), axis=1)
    out[SCALED_SCORE] = _rms(scaled)
    out["max_scaled_output_error"] = _max(scaled)
    return out


def summarize(per_episode: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "std", "max"}} over episodes (population std; 0 for one episode)."""
    if not per_episode:
        raise ValueError("no episodes to summarize")
    out: dict[str, dict[str, float]] = {}
    for key in per_episode[0]:
        vals = np.array([ep[key] for ep in per_episode], dtype=np.float64)
        out[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "max": float(np.max(vals))}
    return out


def _system_of_model(model: NatCoordModel) -> System:
    from .models import REGISTRY

    for sys_ in REGISTRY.values():
        if isinstance(model, sys_.model):
            return sys_
    raise ValueError(f"{type(model).__name__} is the model of no registered system; pass system=")


class EpisodeRecorder:
    """Collects, step by step from the env's ``info`` dicts, what :func:`episode_metrics` needs
    for any system: the outputs' errors (``<y>_error``), the uncontrolled coordinates against
    their references (``<c>_ref``), the derived quantities (from ``info["q"]``) against theirs
    (``<d>_ref``), the inputs, saturation and constraint residual.

    Args:
        h: the control period [s].
        model: the simulated plant (it computes the derived quantities of ``info["q"]``).
        system: the system's declaration; None: the registered system of ``model``'s class.
    """

    def __init__(self, h: float, model: NatCoordModel, system: System | None = None) -> None:
        self.h = h
        self.model = model
        self.system = _system_of_model(model) if system is None else system
        names = model.coordinate_names
        self._outputs = [q.name for q in self.system.outputs]
        self._unc = [(names[j], j) for j in model.uncontrolled]
        self._derived = [q.name for q in self.system.derived]
        self.rows: list[dict[str, Any]] = []
        self._first_force_ref: Any = None

    def start(self, info: dict[str, Any]) -> None:
        """Call with the reset info (it holds the reference force at t = 0)."""
        self._first_force_ref = np.asarray(info["force_ref"], dtype=np.float64)
        self.rows.clear()

    def add(self, info: dict[str, Any]) -> None:
        """Record the info of one step."""
        q = np.asarray(info["q"])
        derived = self.model.derived(q)
        row = {
            "t": info["t"],
            "force": np.asarray(info["force_applied"], dtype=np.float64),
            "force_ref": np.asarray(info["force_ref"], dtype=np.float64),
            "saturated": bool(info["saturated"]),
            "constraint_residual": info["constraint_residual"],
            "force_reference": np.asarray(info.get("force_reference", np.nan), dtype=np.float64),
        }
        for c in self._outputs:
            row[f"err_{c}"] = info[f"{c}_error"]
        for name, j in self._unc:
            row[f"coord_{name}"] = float(q[j]) - info[f"{name}_ref"]
        for d in self._derived:
            row[f"derived_{d}"] = float(derived[d]) - info[f"{d}_ref"]
        self.rows.append(row)

    def series(self) -> dict[str, np.ndarray]:
        """Time series (T,) for plots: ``t`` [s], ``err_<y>`` per output (declared units),
        ``output_error`` (the first output's), ``force``, ``force_ref``, ``force_reference`` (the
        first input's), and the other recorded columns."""
        out = {k: np.array([r[k] for r in self.rows]) for k in self.rows[0]} if self.rows else {}
        if out:
            out["output_error"] = out[f"err_{self._outputs[0]}"]
            for key in ("force", "force_ref", "force_reference"):
                out[key] = out[key].reshape(len(self.rows), -1)[:, 0]
        return out

    def metrics(self) -> dict[str, float]:
        """The episode's metrics (:func:`episode_metrics`)."""
        T = len(self.rows)
        force = np.array([r["force"] for r in self.rows]).reshape(T, -1)
        fref = np.array([r["force_ref"] for r in self.rows]).reshape(T, -1)
        # The force applied over [t − h, t] is compared with the reference force at t − h.
        fref_prev = np.vstack([self._first_force_ref.reshape(1, -1), fref[:-1]]) if T else fref

        def cols(keys: list[str]) -> np.ndarray:
            return np.array([[r[k] for k in keys] for r in self.rows], dtype=np.float64).reshape(T, len(keys))

        return episode_metrics(
            self.system,
            self.h,
            cols([f"err_{c}" for c in self._outputs]),
            cols([f"coord_{n}" for n, _ in self._unc]),
            cols([f"derived_{d}" for d in self._derived]),
            force,
            fref_prev,
            np.array([r["saturated"] for r in self.rows]),
            np.array([r["constraint_residual"] for r in self.rows]),
        )
