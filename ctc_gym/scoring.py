"""Episode metrics against the analytical trajectory (of the simulated plant).

Per episode, over the control instants t_1 .. t_N after each step (SI inputs, reported units in
the names):

=============================  ======================================================
metric                         definition
=============================  ======================================================
``rms_x2_error_mm``            RMS of x2 − x2ᵈ, millimetres — **the primary score**
``rms_output_error_mm``        RMS of the norm of the output errors (= the primary score for one
                               output; the primary score of a system without an x2 output), in
                               thousandths of the outputs' unit: mm, or mrad for an angle
``max_output_error_mm``        max of that norm
``max_x2_error_mm``            max |x2 − x2ᵈ|
``rms_x1_error_mm``            RMS of x1 − x1ᵃⁿ (cart against the analytical cart path)
``max_x1_error_mm``            max |x1 − x1ᵃⁿ|
``rms_psi_error_mrad``         RMS of ψ − ψᵃⁿ, milliradians
``max_psi_error_mrad``         max |ψ − ψᵃⁿ|
``rms_force_error_N``          RMS of F_applied − F1ᵃⁿ
``max_force_error_N``          max |F_applied − F1ᵃⁿ|
``max_force_N``                max |F_applied| (a spike shows here even when the RMS errors look fine)
``effort_N2s``                 ∫ F_applied² dt (rectangle rule over the held forces)
``saturated_fraction``         fraction of steps in which the force was clipped
``max_constraint_residual_m``  max rope-length residual of the plant
``steps``                      number of steps scored (an episode may end early)
=============================  ======================================================

With several inputs, force errors, peaks and effort use the Euclidean norm over the inputs.
Lower is better for all but ``steps``. :func:`summarize` gives mean, std and the worst (largest)
value over episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The name of the primary score (lower is better).
PRIMARY = "rms_x2_error_mm"
#: The primary score of a system whose outputs do not include x2.
PRIMARY_ANY = "rms_output_error_mm"


def primary(metrics: dict[str, Any]) -> Any:
    """The primary score in ``metrics`` (a metrics dict or a :func:`summarize` dict): the x2
    error where the system has that output, else the norm of the output errors."""
    return metrics[PRIMARY] if PRIMARY in metrics else metrics[PRIMARY_ANY]


METRICS = (
    "rms_x2_error_mm",
    "max_x2_error_mm",
    "rms_x1_error_mm",
    "max_x1_error_mm",
    "rms_psi_error_mrad",
    "max_psi_error_mrad",
    "rms_force_error_N",
    "max_force_error_N",
    "max_force_N",
    "effort_N2s",
    "saturated_fraction",
    "max_constraint_residual_m",
    "steps",
)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


def general_metrics(
    h: float,
    errors: dict[str, np.ndarray],
    angles: dict[str, np.ndarray],
    force: np.ndarray,
    force_ref: np.ndarray,
    saturated: np.ndarray,
    constraint_residual: np.ndarray,
) -> dict[str, float]:
    """Metrics of one episode for any model: ``errors`` name -> (T,) position errors [m],
    ``angles`` name -> (T,) angle errors [rad] (wrapped here), ``force``/``force_ref`` (T,) or
    (T, l) [N] (errors and effort use the Euclidean norm over inputs), ``h`` [s]."""
    if not h > 0:
        raise ValueError(f"h must be > 0; got {h}")
    f = np.asarray(force, dtype=np.float64)
    fr = np.asarray(force_ref, dtype=np.float64)
    f = f.reshape(f.shape[0], -1) if f.ndim else f.reshape(1, 1)
    fr = fr.reshape(f.shape)
    arrays = {**errors, **angles, "saturated": saturated, "constraint_residual": constraint_residual}
    sizes = {np.asarray(a).size for a in arrays.values()} | {f.shape[0]}
    if len(sizes) != 1:
        raise ValueError(f"all episode arrays must have the same length; got sizes {sorted(sizes)}")
    out: dict[str, float] = {}
    for name, err in errors.items():
        err = np.asarray(err, dtype=np.float64).reshape(-1)
        out[f"rms_{name}_error_mm"] = 1e3 * _rms(err)
        out[f"max_{name}_error_mm"] = 1e3 * _max(err)
    for name, err in angles.items():
        d = np.angle(np.exp(1j * np.asarray(err, dtype=np.float64).reshape(-1)))  # (−π, π]
        out[f"rms_{name}_error_mrad"] = 1e3 * _rms(d)
        out[f"max_{name}_error_mrad"] = 1e3 * _max(d)
    df = np.linalg.norm(f - fr, axis=1)
    out["rms_force_error_N"] = _rms(df)
    out["max_force_error_N"] = _max(df)
    out["max_force_N"] = _max(np.linalg.norm(f, axis=1))
    out["effort_N2s"] = float(np.sum(f * f) * h)
    sat = np.asarray(saturated, dtype=bool).reshape(-1)
    out["saturated_fraction"] = float(np.mean(sat)) if sat.size else 0.0
    out["max_constraint_residual_m"] = _max(np.asarray(constraint_residual, dtype=np.float64))
    out["steps"] = float(f.shape[0])
    return out


def episode_metrics(
    h: float,
    x2_error: np.ndarray,
    x1: np.ndarray,
    x1_ref: np.ndarray,
    psi: np.ndarray,
    psi_ref: np.ndarray,
    force: np.ndarray,
    force_ref: np.ndarray,
    saturated: np.ndarray,
    constraint_residual: np.ndarray,
) -> dict[str, float]:
    """The cart-pole's metrics (see the module docstring); every array (T,), SI units, ``h`` [s].

    ``force`` is the applied force held over the step that ended at each instant and
    ``force_ref`` the analytical force at the start of that step.
    """
    arrays = [np.asarray(a, dtype=np.float64).reshape(-1) for a in (x1, x1_ref, psi, psi_ref)]
    sizes = {a.size for a in arrays} | {np.asarray(x2_error).size, np.asarray(force).size}
    if len(sizes) != 1:
        raise ValueError(f"all episode arrays must have the same length; got sizes {sorted(sizes)}")
    x1, x1_ref, psi, psi_ref = arrays
    return general_metrics(
        h,
        {"x2": x2_error, "x1": x1 - np.asarray(x1_ref, dtype=np.float64)},
        {"psi": psi - np.asarray(psi_ref, dtype=np.float64)},
        force,
        force_ref,
        saturated,
        constraint_residual,
    )


def summarize(per_episode: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "std", "max"}} over episodes (population std; 0 for one episode)."""
    if not per_episode:
        raise ValueError("no episodes to summarize")
    out: dict[str, dict[str, float]] = {}
    for key in per_episode[0]:
        vals = np.array([ep[key] for ep in per_episode], dtype=np.float64)
        out[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals)), "max": float(np.max(vals))}
    return out


class EpisodeRecorder:
    """Collects, step by step from the env's ``info`` dicts, what the metrics need, for any
    model: the controlled coordinates' errors (``<c>_error``), the uncontrolled coordinates
    against their references (``<u>_ref``), the derived quantities (from ``info["q"]``) against
    theirs (``<d>_ref``), the forces, saturation and constraint residual. The first controlled
    coordinate's error is also kept as ``x2_error`` in :meth:`series` for plots.
    """

    def __init__(self, h: float, model: Any, outputs: list[str] | None = None) -> None:
        self.h = h
        self.model = model
        names = model.coordinate_names
        # the outputs' names (``<name>_error`` in info): the controlled coordinates by default
        self._ctrl = list(outputs) if outputs is not None else [names[c] for c in model.controlled]
        self._unc = [(names[j], j) for j in model.uncontrolled]
        self._angles = list(model.derived_names)
        self.rows: list[dict[str, Any]] = []
        self._first_force_ref: Any = None

    def start(self, info: dict[str, Any]) -> None:
        """Call with the reset info (it holds the reference force at t = 0)."""
        self._first_force_ref = np.asarray(info["force_ref"], dtype=np.float64)
        self.rows.clear()

    def add(self, info: dict[str, Any]) -> None:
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
        for c in self._ctrl:
            row[f"err_{c}"] = info[f"{c}_error"]
        for name, j in self._unc:
            row[f"err_{name}"] = float(q[j]) - info[f"{name}_ref"]
        for d in self._angles:
            row[f"ang_{d}"] = float(derived[d]) - info[f"{d}_ref"]
        self.rows.append(row)

    def series(self) -> dict[str, np.ndarray]:
        """Time series (T,) of t, the errors, force [N] (first input), force_ref, ... for plots."""
        out = {k: np.array([r[k] for r in self.rows]) for k in self.rows[0]} if self.rows else {}
        if out:
            out["x2_error"] = out[f"err_{self._ctrl[0]}"]
            for key in ("force", "force_ref", "force_reference"):
                out[key] = out[key].reshape(len(self.rows), -1)[:, 0]
        return out

    def metrics(self) -> dict[str, float]:
        T = len(self.rows)
        force = np.array([r["force"] for r in self.rows]).reshape(T, -1)
        fref = np.array([r["force_ref"] for r in self.rows]).reshape(T, -1)
        # The force applied over [t − h, t] is compared with the reference force at t − h.
        fref_prev = np.vstack([self._first_force_ref.reshape(1, -1), fref[:-1]]) if T else fref
        out_err = {c: np.array([r[f"err_{c}"] for r in self.rows]) for c in self._ctrl}
        coords = set(self.model.coordinate_names)
        errors = {c: e for c, e in out_err.items() if c in coords}  # positions [m]
        errors.update({u: np.array([r[f"err_{u}"] for r in self.rows]) for u, _ in self._unc})
        angles = {d: np.array([r[f"ang_{d}"] for r in self.rows]) for d in self._angles}
        angles.update({c: e for c, e in out_err.items() if c not in coords})  # angular outputs [rad]
        outputs = np.linalg.norm(np.stack(list(out_err.values()), axis=1), axis=1) if T else np.zeros(0)
        out = general_metrics(
            self.h,
            errors,
            angles,
            force,
            fref_prev,
            np.array([r["saturated"] for r in self.rows]),
            np.array([r["constraint_residual"] for r in self.rows]),
        )
        out[PRIMARY_ANY] = 1e3 * _rms(outputs)
        out["max_output_error_mm"] = 1e3 * _max(outputs)
        return out
