"""The observation and info layouts, each declared once.

:func:`observation_fields` lists the observation's blocks in order (name, size, per-entry
labels and units, bounds); the slices, the labels, the Box bounds and the manual's table are all
read from it, and the compiled kernel writes the blocks in this order (a test checks each block
against the state it describes). :func:`info_fields` does the same for the per-step ``info``:
the float values come out of one compiled call for all sub-envs (:func:`info_block`, in
this order), and the single and the vector environment both read them from there.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, NamedTuple

import numpy as np
from numba import njit

from . import _kernels as K  # noqa: N812 - short name for the kernel module

if TYPE_CHECKING:
    from ..models.base import NatCoordModel
    from .batch import SimBatch
    from .core import EnvOptions

#: Bound of the unbounded observation entries (an episode that would leave it ends, clipped).
OBS_BOUND = K.OBS_BOUND


class Field(NamedTuple):
    """One block of the observation or of the info: ``name`` (the slice's or the info key's),
    ``labels`` and ``units`` per entry, ``meaning`` for the manual, ``low``/``high`` bounds per
    entry (observation only)."""

    name: str
    labels: tuple[str, ...]
    units: tuple[str, ...]
    meaning: str
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()

    @property
    def size(self) -> int:
        return len(self.labels)


def _field(name: str, labels: list[str], units: list[str], meaning: str, bounds=None) -> Field:
    lo, hi = bounds if bounds is not None else (-OBS_BOUND, OBS_BOUND)
    return Field(name, tuple(labels), tuple(units), meaning, (lo,) * len(labels), (hi,) * len(labels))


def observation_fields(opts: EnvOptions) -> list[Field]:
    """The observation's blocks, in order (what the kernel writes)."""
    sys_, m = opts.system, opts.nominal
    names, units = m.coordinate_names, m.coordinate_units
    outs = sys_.outputs
    o_l, o_u = [q.label for q in outs], [q.unit for q in outs]
    fields = [
        _field("q", list(names), list(units), "measured coordinates q"),
        _field("qdot", [f"d{c}/dt" for c in names], [f"{u}/s" for u in units], "measured rates q̇"),
        _field(
            "desired",
            [f"{c}ᵈ" for c in o_l] + [f"d{c}ᵈ/dt" for c in o_l] + [f"d²{c}ᵈ/dt²" for c in o_l],
            o_u + [f"{u}/s" for u in o_u] + [f"{u}/s^2" for u in o_u],
            "desired outputs p(t), their first and second derivatives, at this instant",
        ),
        _field("error", [f"{c} − {c}ᵈ" for c in o_l], o_u, "tracking errors (measured)"),
        _field("error_rate", [f"d({c} − {c}ᵈ)/dt" for c in o_l], [f"{u}/s" for u in o_u], "their rates"),
    ]
    for q in sys_.derived:
        fields.append(_field(f"derived:{q.name}", [q.label], [q.unit], f"{q.meaning} (measured)", q.bounds))
    fields.append(_field("phase", ["t/T"], ["1"], "task phase, in [0, 1]", (0.0, 1.0)))
    prev = []
    for off in opts.preview_offsets:
        prev += [f"{c}ᵈ(t + {off * opts.h:.2f} s) − {c}ᵈ(t)" for c in o_l]
    fields.append(
        _field(
            "preview",
            prev,
            o_u * len(opts.preview_offsets),
            f"path preview: desired outputs {opts.preview_offsets.size} × {opts.preview_dt:g} s ahead, "
            "minus now, interleaved",
        )
    )
    if opts.residual:
        fields += [
            _field(
                "force_reference",
                list(m.input_names),
                list(m.input_units),
                "inputs of the reference controller at this instant (before the residual)",
            ),
            _field("q_des", [f"{c}ᵈ" for c in names], list(units), "the controller's desired coordinates"),
            _field(
                "qdot_des", [f"d{c}ᵈ/dt" for c in names], [f"{u}/s" for u in units], "their desired rates"
            ),
        ]
    measured = list(fields)
    for tau in opts.observation_filters:
        fields.append(
            Field(
                f"filtered:{tau:g}",
                tuple(f"⟨{lab}⟩ {tau:g} s" for f in measured for lab in f.labels),
                tuple(u for f in measured for u in f.units),
                f"every entry above, low-pass filtered with time constant {tau:g} s "
                "(an exponential moving average over the episode, started at its first observation)",
                tuple(x for f in measured for x in f.low),
                tuple(x for f in measured for x in f.high),
            )
        )
    if opts.estimator is not None:
        fields += [
            _field("estimate_q", [f"{c}̂" for c in names], list(units), "estimated coordinates q̂ (estimator)"),
            _field(
                "estimate_qdot",
                [f"d{c}̂/dt" for c in names],
                [f"{u}/s" for u in units],
                "estimated rates q̂̇ (estimator)",
            ),
        ]
        if opts.estimator.disturbance:
            fields.append(
                _field(
                    "estimate_disturbance",
                    [f"d̂ {u}" for u in m.input_names],
                    list(m.input_units),
                    "estimated input offsets (estimator's disturbance state)",
                )
            )
    return fields


def observation_slices(opts: EnvOptions) -> dict[str, slice]:
    """Named slices of the observation; the derived quantities together under ``derived``."""
    out: dict[str, slice] = {}
    o = 0
    for f in observation_fields(opts):
        out[f.name] = slice(o, o + f.size)
        o += f.size
    derived = [s for k, s in out.items() if k.startswith("derived:")]
    start = derived[0].start if derived else out["phase"].start
    out["derived"] = slice(start, start + len(derived))
    return out


def observation_size(opts: EnvOptions) -> int:
    """Length of the observation vector."""
    return sum(f.size for f in observation_fields(opts))


def estimate_size(opts: EnvOptions) -> int:
    """Length of the estimator's blocks at the end of the observation (0 without one)."""
    est = opts.estimator
    return 0 if est is None else 2 * opts.nominal.n + (opts.nominal.l if est.disturbance else 0)


def measured_size(opts: EnvOptions) -> int:
    """Length of the part of the observation the kernels write (all but the filtered copies and
    the estimate)."""
    return (observation_size(opts) - estimate_size(opts)) // (1 + len(opts.observation_filters))


class ObservationFilters:
    """The ``observation_filters`` blocks of B envs: y ← y + a (x − y) per time constant τ, with
    a = 1 − exp(−h/τ), x the measured observation (the kernels' part) and y = x at an episode's
    first observation. ``full(obs)`` (B, W) → (B, W·(1 + k)): the observations with their filters."""

    def __init__(self, opts: EnvOptions, num: int) -> None:
        taus = np.array(opts.observation_filters, dtype=np.float64)
        self.gain = (1.0 - np.exp(-opts.h / taus))[None, :, None]
        self.y = np.zeros((num, taus.size, measured_size(opts)))

    def start(self, obs: np.ndarray, rows) -> None:
        """Episodes start at ``rows`` (an index array or mask) with observations ``obs[rows]``."""
        self.y[rows] = obs[rows][:, None, :]

    def update(self, obs: np.ndarray, rows) -> None:
        self.y[rows] += self.gain * (obs[rows][:, None, :] - self.y[rows])

    def full(self, obs: np.ndarray) -> np.ndarray:
        return np.concatenate([obs, self.y.reshape(obs.shape[0], -1)], axis=1)


def observation_labels(opts: EnvOptions) -> list[tuple[str, str]]:
    """(label, unit) of each observation entry, in order."""
    return [(lab, unit) for f in observation_fields(opts) for lab, unit in zip(f.labels, f.units)]


def observation_space(opts: EnvOptions):
    """The observation Box (float64), its bounds from the layout."""
    from gymnasium import spaces

    fields = observation_fields(opts)
    low = np.array([x for f in fields for x in f.low])
    high = np.array([x for f in fields for x in f.high])
    return spaces.Box(low, high, dtype=np.float64)


# ---------------------------------------------------------------------------------- episode tables
def table_columns(model: NatCoordModel) -> dict[str, slice]:
    """Column slices of an episode-table row: desired outputs, their two derivatives, the
    reference q, its derived quantities and its inputs."""
    n, l, d = model.n, model.l, len(model.derived_names)  # noqa: E741
    o = 0
    out = {}
    sizes = (("pos", l), ("vel", l), ("acc", l), ("q_ref", n), ("derived_ref", d), ("force_ref", l))
    for name, size in sizes:
        out[name] = slice(o, o + size)
        o += size
    out["width"] = slice(0, o)
    return out


# ---------------------------------------------------------------------------------- info
def info_fields(opts: EnvOptions) -> list[Field]:
    """The float values of the per-step info, in the order :func:`info_block` writes them.
    A block of size 1 is a float in the single env's info, a longer one an array."""
    m, sys_ = opts.nominal, opts.system
    names, units = m.coordinate_names, m.coordinate_units
    inputs, in_units = list(m.input_names), list(m.input_units)
    fields = [
        _field("t", ["t"], ["s"], "time of this instant"),
        _field("q", list(names), list(units), "true coordinates (not measured)"),
        _field("qdot", list(names), [f"{u}/s" for u in units], "true rates"),
        _field("force_applied", inputs, in_units, "inputs applied over the last period (after saturation)"),
        _field("constraint_residual", ["|φ(q)|"], ["m"], "largest geometric-constraint residual"),
        _field("reward_tracking", ["tracking"], ["1"], "reward term"),
        _field("reward_swing", ["swing"], ["1"], "reward term"),
        _field("reward_effort", ["effort"], ["1"], "reward term"),
    ]
    for q in sys_.outputs:
        fields.append(_field(f"{q.name}_error", [f"{q.label} − {q.label}ᵈ"], [q.unit], "true tracking error"))
    for j in m.uncontrolled:
        fields.append(_field(f"{names[j]}_ref", [names[j]], [units[j]], "analytical reference"))
    for q in sys_.derived:
        fields.append(_field(f"{q.name}_ref", [q.label], [q.unit], "analytical reference"))
    fields.append(_field("force_ref", inputs, in_units, "analytical reference inputs of the simulated plant"))
    if opts.residual:
        fields.append(_field("force_reference", inputs, in_units, "inputs of the reference controller"))
        fields.append(_field("newton_residual", ["max|F|"], ["1"], "the controller's Newton residual"))
    return fields


#: The info values that are not floats: (key, type, meaning), in every step's info unless noted.
INFO_FLAGS = (
    ("saturated", "bool", "an input was clipped to the force limit"),
    ("action_clipped", "bool", "the action was clipped to [−1, 1] (not at reset)"),
    ("newton_iterations", "int", "the controller's Newton iterations (residual env)"),
    ("newton_converged", "bool", "whether its Newton converged (residual env)"),
    ("termination_reason", "str", "why the episode terminated (only then)"),
    ("trajectory", "dict", "the episode's path in the config schema (reset only)"),
    ("plant", "dict", "what `randomize_plant` drew (reset only, when set)"),
)


def info_index(opts: EnvOptions) -> tuple[int, list[tuple[str, int | slice]]]:
    """Width of the float info block and, per key, the column (size 1) or slice it reads."""
    keys: list[tuple[str, int | slice]] = []
    o = 0
    for f in info_fields(opts):
        keys.append((f.name, o if f.size == 1 else slice(o, o + f.size)))
        o += f.size
    return o, keys


def info_columns(model: NatCoordModel, system=None) -> tuple[list, list]:
    """Where the info's errors and references live in an episode-table row: ``(errors, refs)``
    with errors = [(key, coordinate index, desired column)] and refs = [(key, column)], in
    :func:`info_fields` order. For a ``system`` whose outputs are not coordinates (a general
    servo) the errors' coordinate index is a placeholder: :class:`OutputErrors` writes them."""
    lay = table_columns(model)
    names = model.coordinate_names
    if system is not None and system.servo is not None:
        errors = [(f"{q.name}_error", 0, lay["pos"].start + j) for j, q in enumerate(system.outputs)]
    else:
        errors = [(f"{names[c]}_error", c, lay["pos"].start + j) for j, c in enumerate(model.controlled)]
    refs = [(f"{names[j]}_ref", lay["q_ref"].start + j) for j in model.uncontrolled]
    refs += [(f"{d}_ref", lay["derived_ref"].start + j) for j, d in enumerate(model.derived_names)]
    return errors, refs


def info_block_args(out: np.ndarray, sim: SimBatch, columns: tuple[np.ndarray, ...]) -> tuple:
    """The arguments of :func:`info_block` writing the float info of batch ``sim`` into ``out``
    (B, K); ``columns`` is :func:`info_block_columns` of its options. The tuple holds the batch's
    arrays themselves, so it stays valid until a reset reallocates the tables."""
    opts = sim.opts
    return (
        out,
        opts.h,
        sim.kstep,
        opts.steps,
        sim.q,
        sim.v,
        sim.applied,
        sim.cres,
        sim.rew,
        sim._tab,
        sim.pidx,
        *columns,
        sim.uctc if opts.residual else sim.uctc[:0],
        sim.stats,
    )


def info_block_columns(opts: EnvOptions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The column tables :func:`info_block` takes for ``opts``: ``err`` (E, 2), ``refs`` (R,) and
    ``fref`` (l,) int64."""
    errors, refs = info_columns(opts.nominal, opts.system)
    fref = table_columns(opts.nominal)["force_ref"]
    return (
        np.array([(c, col) for _, c, col in errors], dtype=np.int64).reshape(-1, 2),
        np.array([col for _, col in refs], dtype=np.int64),
        np.arange(fref.start, fref.stop, dtype=np.int64),
    )


@njit(cache=True)
def info_block(out, h, kstep, nref, q, v, applied, cres, rew, tab, pidx, err, refs, fref, uctc, stats):
    """The float info (:func:`info_fields`) of every env b in row b of ``out`` (B, K). ``err``
    (E, 2): coordinate index and desired column of each tracking error; ``refs`` (R,): table
    columns of the references; ``fref`` (l,): of the reference inputs; ``uctc`` (B, l) the
    controller's inputs, or (0, l) for the plain env. Rows, not columns, per env: K rows
    8 B·B bytes apart would all fall into the same L1 cache set."""
    n = q.shape[1]
    nl = applied.shape[1]
    for b in range(q.shape[0]):
        s = pidx[b]
        k = min(kstep[b], nref)
        out[b, 0] = kstep[b] * h
        o = 1
        for i in range(n):
            out[b, o + i] = q[b, i]
            out[b, o + n + i] = v[b, i]
        o += 2 * n
        for j in range(nl):
            out[b, o + j] = applied[b, j]
        o += nl
        out[b, o] = cres[b]
        for j in range(3):
            out[b, o + 1 + j] = rew[b, j]
        o += 4
        for j in range(err.shape[0]):
            out[b, o + j] = q[b, err[j, 0]] - tab[s, k, err[j, 1]]
        o += err.shape[0]
        for j in range(refs.shape[0]):
            out[b, o + j] = tab[s, k, refs[j]]
        o += refs.shape[0]
        for j in range(nl):
            out[b, o + j] = tab[s, k, fref[j]]
        o += nl
        if uctc.shape[0] > 0:
            for j in range(nl):
                out[b, o + j] = uctc[b, j]
            out[b, o + nl] = stats[b, 1]


def output_errors(opts: EnvOptions, keys: list[tuple[str, int | slice]]) -> OutputErrors | None:
    """The writer of the output errors into the float info (``keys`` from :func:`info_index`),
    or None where the outputs are coordinates (no general servo) and the kernel writes them."""
    if opts.system.servo is None:
        return None
    return OutputErrors(opts, dict(keys)[f"{opts.system.outputs[0].name}_error"])


class OutputErrors:
    """Writes the output errors h(q) − p of a system with a general servo into columns ``col`` …
    of the float info ``blk`` (B, K), wrapped for angular outputs. Everything that does not change
    per step (the wrap periods, the table columns) is computed once, here."""

    def __init__(self, opts: EnvOptions, col: int) -> None:
        model, servo = opts.nominal, opts.system.servo
        period = np.asarray(servo.period if servo.period else (0.0,) * model.l, dtype=np.float64)
        self._wrap = np.flatnonzero(period > 0)
        self._period = period[self._wrap]
        self._output = model.output
        self._pos = table_columns(model)["pos"]
        self._cols = slice(col, col + model.l)
        self._last = opts.steps

    def __call__(self, blk: np.ndarray, q: np.ndarray, tab, pidx, kstep) -> None:
        """``q`` (B, n) the true coordinates; ``tab`` the episode tables indexed by ``pidx`` (B,)
        at the instants ``kstep`` (B,)."""
        err = np.asarray(self._output(q), dtype=np.float64).reshape(q.shape[0], -1)
        err = err - tab[pidx, np.minimum(kstep, self._last)][:, self._pos]
        if self._wrap.size:
            w, per = self._wrap, self._period
            err[:, w] -= per * np.floor(err[:, w] / per + 0.5)
        blk[:, self._cols] = err
