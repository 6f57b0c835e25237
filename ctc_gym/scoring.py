"""Episode metrics against the analytical trajectory (of the simulated plant).

Per episode, over the control instants t_1 .. t_N after each step (SI inputs, reported units in
the names):

=============================  ======================================================
metric                         definition
=============================  ======================================================
``rms_x2_error_mm``            RMS of x2 − x2ᵈ, millimetres — **the primary score**
``max_x2_error_mm``            max |x2 − x2ᵈ|
``rms_x1_error_mm``            RMS of x1 − x1ᵃⁿ (cart against the analytical cart path)
``max_x1_error_mm``            max |x1 − x1ᵃⁿ|
``rms_psi_error_mrad``         RMS of ψ − ψᵃⁿ, milliradians
``max_psi_error_mrad``         max |ψ − ψᵃⁿ|
``rms_force_error_N``          RMS of F_applied − F1ᵃⁿ
``max_force_error_N``          max |F_applied − F1ᵃⁿ|
``effort_N2s``                 ∫ F_applied² dt (rectangle rule over the held forces)
``saturated_fraction``         fraction of steps in which the force was clipped
``max_constraint_residual_m``  max rope-length residual of the plant
``steps``                      number of steps scored (an episode may end early)
=============================  ======================================================

Lower is better for all but ``steps``. :func:`summarize` gives mean and std over episodes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The name of the primary score (lower is better).
PRIMARY = "rms_x2_error_mm"

METRICS = (
    "rms_x2_error_mm",
    "max_x2_error_mm",
    "rms_x1_error_mm",
    "max_x1_error_mm",
    "rms_psi_error_mrad",
    "max_psi_error_mrad",
    "rms_force_error_N",
    "max_force_error_N",
    "effort_N2s",
    "saturated_fraction",
    "max_constraint_residual_m",
    "steps",
)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else float("nan")


def _max(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else float("nan")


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
    """Metrics of one episode; every array is (T,) over the scored instants, SI units, ``h`` [s].

    ``force`` is the applied force held over the step that ended at each instant and
    ``force_ref`` the analytical force at the start of that step.
    """
    arrays = [
        np.asarray(a, dtype=np.float64).reshape(-1)
        for a in (x2_error, x1, x1_ref, psi, psi_ref, force, force_ref, constraint_residual)
    ]
    x2e, x1, x1r, psi, psir, f, fr, cres = arrays
    sizes = {a.size for a in arrays} | {np.asarray(saturated).size}
    if len(sizes) != 1:
        raise ValueError(f"all episode arrays must have the same length; got sizes {sorted(sizes)}")
    if not h > 0:
        raise ValueError(f"h must be > 0; got {h}")
    dpsi = np.angle(np.exp(1j * (psi - psir)))  # wrapped to (−π, π]
    return {
        "rms_x2_error_mm": 1e3 * _rms(x2e),
        "max_x2_error_mm": 1e3 * _max(x2e),
        "rms_x1_error_mm": 1e3 * _rms(x1 - x1r),
        "max_x1_error_mm": 1e3 * _max(x1 - x1r),
        "rms_psi_error_mrad": 1e3 * _rms(dpsi),
        "max_psi_error_mrad": 1e3 * _max(dpsi),
        "rms_force_error_N": _rms(f - fr),
        "max_force_error_N": _max(f - fr),
        "effort_N2s": float(np.sum(f * f) * h),
        "saturated_fraction": float(np.mean(np.asarray(saturated, dtype=bool))) if f.size else 0.0,
        "max_constraint_residual_m": _max(cres),
        "steps": float(f.size),
    }


def summarize(per_episode: list[dict[str, float]]) -> dict[str, dict[str, float]]:
    """{metric: {"mean", "std"}} over episodes (population std; 0 for one episode)."""
    if not per_episode:
        raise ValueError("no episodes to summarize")
    out: dict[str, dict[str, float]] = {}
    for key in per_episode[0]:
        vals = np.array([ep[key] for ep in per_episode], dtype=np.float64)
        out[key] = {"mean": float(np.mean(vals)), "std": float(np.std(vals))}
    return out


class EpisodeRecorder:
    """Collects what :func:`episode_metrics` needs from the env's ``info`` dicts, step by step.

    ``psi`` comes from the plant state ``info["q"]`` through the model's derived quantities.
    Also keeps time series for plots: t, x2_error, force, force_ref, force_reference.
    """

    def __init__(self, h: float, model: Any) -> None:
        self.h = h
        self.model = model
        self.rows: list[tuple] = []

    def add(self, info: dict[str, Any]) -> None:
        q = info["q"]
        psi = float(self.model.derived(q)["psi"])
        self.rows.append(
            (
                info["t"],
                info["x2_error"],
                float(q[0]),
                info["x1_ref"],
                psi,
                info["psi_ref"],
                info["force_applied"],
                info["force_ref"],
                bool(info["saturated"]),
                info["constraint_residual"],
                info.get("force_reference", np.nan),
            )
        )

    def series(self) -> dict[str, np.ndarray]:
        names = (
            "t",
            "x2_error",
            "x1",
            "x1_ref",
            "psi",
            "psi_ref",
            "force",
            "force_ref",
            "saturated",
            "constraint_residual",
            "force_reference",
        )
        data = np.array(self.rows, dtype=np.float64).reshape(-1, len(names))
        return {k: data[:, i] for i, k in enumerate(names)}

    def metrics(self) -> dict[str, float]:
        s = self.series()
        # The force applied over [t - h, t] is compared with the reference force at t - h.
        fref_prev = np.concatenate([[np.nan], s["force_ref"][:-1]])
        if fref_prev.size:
            fref_prev[0] = self._first_force_ref
        return episode_metrics(
            self.h,
            s["x2_error"],
            s["x1"],
            s["x1_ref"],
            s["psi"],
            s["psi_ref"],
            s["force"],
            fref_prev,
            s["saturated"],
            s["constraint_residual"],
        )

    def start(self, info: dict[str, Any]) -> None:
        """Call with the reset info (the reference force at t = 0)."""
        self._first_force_ref = float(info["force_ref"])
        self.rows.clear()
