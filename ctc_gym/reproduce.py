"""Reproduce the paper's closed-loop runs (Fig. 3 unbounded, Fig. 4 saturated).

For each config: solve the analytical reference, start the plant on the reference's own state at
t = 0 (the exact initial state), run the computed-torque controller in the loop with causal
timing, and write ``<case>.csv`` (one row per control instant), ``<case>.png`` (the paper's
panels) and the metrics into ``reproduce.json``. Nothing here depends on which model is simulated.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from . import configs as _configs
from ._io import atomic_path, atomic_write_text, clean_stale_temp
from .config import Config
from .models.base import input_labels

#: The folder of the bundled cases (``ctc_gym/configs``) when the package is installed on disk;
#: prefer :func:`ctc_gym.configs.load` (works from any installation).
CONFIG_DIR = Path(__file__).resolve().parent / "configs"


@dataclass
class CaseResult:
    """A closed-loop run: the config, per-instant columns (name -> (N,) array) and metrics."""

    config: Config
    columns: dict[str, np.ndarray]
    metrics: dict[str, Any]


def simulate(config: Config, epsilon_reference: bool = False) -> CaseResult:
    """Run one case; with ``epsilon_reference`` also compute the paper's ε-method force."""
    t_start = time.perf_counter()
    model = config.build_model()
    traj = config.trajectory
    h = config.h
    t = traj.time_grid(h)
    desired = traj(t, 2)  # (3, N) for the single controlled coordinate ...
    desired = desired.reshape(3, 1, -1) if desired.ndim == 2 else desired
    ref = model.analytical_reference(traj, t)
    plant = config.build_plant(model)
    ctrl = config.build_controller(model)
    plant.reset(ref.q[0], ref.qdot[0])
    ctrl.reset(plant.q, plant.qdot)

    N, n, l, m = t.size, model.n, model.l, model.m
    q = np.empty((N, n))
    qd = np.empty((N, n))
    q_des = np.empty((N, n))
    lam_des = np.empty((N, m))
    u_cmd = np.empty((N, l))
    u_app = np.empty((N, l))
    sat = np.zeros(N, dtype=bool)
    iters = np.empty(N, dtype=np.int64)
    cond = np.empty(N)
    conv = np.empty(N, dtype=bool)
    svd = np.empty(N, dtype=bool)
    cres = np.empty(N)
    for k in range(N):
        q[k] = plant.q
        qd[k] = plant.qdot
        cres[k] = plant.constraint_residuals()[0]
        u = ctrl.step(q[k], qd[k], desired[:, :, k])
        u_cmd[k] = u
        q_des[k] = ctrl.q_des
        lam_des[k] = ctrl.lam
        iters[k] = ctrl.iterations
        cond[k] = ctrl.condition
        conv[k] = ctrl.converged
        svd[k] = ctrl.svd_used
        if k < N - 1:
            u_app[k], sat[k] = plant.step(u)
        else:
            u_app[k], sat[k] = plant.saturate(u)
    sim_time = time.perf_counter() - t_start

    names = model.coordinate_names
    outputs = list(_output_names(config))
    h_out = np.asarray(model.output(q)).reshape(N, l)  # the outputs h(q) along the run
    ulabels = input_labels(model)
    ref_force = np.asarray(ref.force).reshape(N, l)
    ref_lam = np.asarray(ref.lam).reshape(N, m)
    cols: dict[str, np.ndarray] = {"t": t}
    for i, name in enumerate(outputs):
        cols[f"{name}d"] = desired[0, i]
    for j, c in enumerate(names):
        cols[f"{c}an"] = ref.q[:, j]
    for key, val in model.derived(ref.q).items():
        cols[f"{key}an"] = val
    for j, lab in enumerate(ulabels):
        cols[f"{lab}an"] = ref_force[:, j]
    lam_labels = ["lambda"] if m == 1 else [f"lambda{i + 1}" for i in range(m)]
    for j, lab in enumerate(lam_labels):
        cols[f"{lab}an"] = ref_lam[:, j]
    for j in model.uncontrolled:
        cols[f"{names[j]}d"] = q_des[:, j]
    for key, val in model.derived(q_des).items():
        cols[f"{key}d"] = val
    for j, lab in enumerate(lam_labels):
        cols[f"{lab}d"] = lam_des[:, j]
    for j, lab in enumerate(ulabels):
        cols[f"{lab}_cmd"] = u_cmd[:, j]
        cols[f"{lab}_applied"] = u_app[:, j]
    for j, c in enumerate(names):
        cols[c] = q[:, j]
    for key, val in model.derived(q).items():
        cols[key] = val

    eps_method = getattr(model, "paper_epsilon_reference", None)
    if epsilon_reference and eps_method is not None:
        eps = eps_method(traj, t)
        cols["Fan_eps"] = eps["force"]
        cols["Fan_eps_filtered"] = eps["force_filtered"]

    metrics: dict[str, Any] = {}
    for i, name in enumerate(outputs):
        err = h_out[:, i] - desired[0, i]
        if name not in names:  # an output that is not a coordinate: an angle, wrapped
            err = np.angle(np.exp(1j * err))
        unit = "m" if name in names else "rad"
        metrics[f"max_abs_{name}_error_{unit}"] = float(np.max(np.abs(err)))
        metrics[f"rms_{name}_error_{unit}"] = float(np.sqrt(np.mean(err**2)))
        metrics[f"final_abs_{name}_error_{unit}"] = float(abs(err[-1]))
    for j in model.uncontrolled:
        d = q_des[:, j] - ref.q[:, j]
        metrics[f"max_abs_{names[j]}d_minus_{names[j]}an_m"] = float(np.max(np.abs(d)))
    for j, lab in enumerate(ulabels):
        metrics[f"max_abs_{lab}_minus_{lab}an_N"] = float(np.max(np.abs(u_cmd[:, j] - ref_force[:, j])))
        metrics[f"max_abs_{lab}an_N"] = float(np.max(np.abs(ref_force[:, j])))
    metrics.update(
        newton_iterations_mean=float(np.mean(iters)),
        newton_iterations_max=int(np.max(iters)),
        newton_nonconverged_steps=int(np.sum(~conv)),
        newton_svd_steps=int(np.sum(svd)),
        jacobian_condition_max=float(np.max(cond)),
        max_constraint_residual_m=float(np.max(cres)),
        saturated_fraction=float(np.mean(sat)),
        reference_residual=float(ref.residual),
        steps=int(N),
        wall_time_s=float(sim_time),
    )
    return CaseResult(config=config, columns=cols, metrics=metrics)


def conventions(config: Config) -> dict[str, Any]:
    """What a case's CSV columns mean, for someone checking them with their own model: the
    coordinates, inputs and outputs with their units, the derived quantities, the CSV's column
    naming, and the model's own description of its signs and angle definitions (its module
    docstring)."""
    import inspect
    import sys as _sys

    from .models import REGISTRY

    system = REGISTRY[config.system]
    m = system.model
    return {
        "system": system.name,
        "coordinates": [[c, u] for c, u in zip(m.coordinate_names, m.coordinate_units)],
        "inputs": [[c, u] for c, u in zip(m.input_names, m.input_units)],
        "outputs": [[q.name, q.unit, q.meaning] for q in system.outputs],
        "derived": [[q.name, q.unit, q.meaning] for q in system.derived],
        "columns": (
            "t [s]; <c>: the simulated coordinate at t_k; <c>d: the controller's desired value; "
            "<c>an: the exact analytical reference; <u>_cmd: the input the controller commands at t_k; "
            "<u>_applied: the input applied over [t_k, t_k + h] (after saturation); lambda*: "
            "Lagrange multipliers; derived quantities likewise (sim, d, an)"
        ),
        "model": inspect.getdoc(_sys.modules[m.__module__]) or "",
    }


def _output_names(config: Config) -> tuple[str, ...]:
    """The names of the system's outputs (its controlled coordinates, or its general servo's)."""
    from .models import REGISTRY

    return tuple(q.name for q in REGISTRY[config.system].outputs)


# ---------------------------------------------------------------------------- output files
def csv_text(columns: dict[str, np.ndarray]) -> str:
    """Columns (name -> (N,) array) as CSV text with a header row (``%.12g``)."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.12g")
    return buf.getvalue()


def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write columns (name -> (N,) array) as CSV with a header row, atomically."""
    atomic_write_text(path, csv_text(columns))


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write JSON atomically (a crash never leaves a half-written file)."""
    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def _metric_label(key: str) -> tuple[str, float, str]:
    """Column header, scale and number format of a headline metric key of :func:`simulate`."""
    m = re.fullmatch(r"max_abs_(\w+?)_error_m", key)
    if m:
        return f"max|{m[1]}-{m[1]}d| mm", 1e3, ".3f"
    m = re.fullmatch(r"rms_(\w+?)_error_m", key)
    if m:
        return f"rms {m[1]} mm", 1e3, ".3f"
    m = re.fullmatch(r"max_abs_(\w+?)_error_rad", key)
    if m:
        return f"max|{m[1]}-{m[1]}d| mrad", 1e3, ".3f"
    m = re.fullmatch(r"rms_(\w+?)_error_rad", key)
    if m:
        return f"rms {m[1]} mrad", 1e3, ".3f"
    m = re.fullmatch(r"max_abs_(\w+?)d_minus_\w+?an_m", key)
    if m:
        return f"max|{m[1]}d-{m[1]}an| mm", 1e3, ".3f"
    m = re.fullmatch(r"max_abs_(\w+?)_minus_\w+?an_N", key)
    if m:
        return f"max|{m[1]}-{m[1]}an| N", 1.0, ".4f"
    raise KeyError(key)


def _headline_keys(metrics: dict[str, Any]) -> list[str]:
    ctrl = [k for k in metrics if k.startswith("max_abs_") and k.endswith(("_error_m", "_error_rad"))]
    rms = [k for k in metrics if k.startswith("rms_") and k.endswith(("_error_m", "_error_rad"))]
    unc = [k for k in metrics if k.endswith("an_m") and "d_minus_" in k]
    frc = [k for k in metrics if k.endswith("an_N") and "_minus_" in k]
    return ctrl + rms + unc + frc


def format_table(results: list[CaseResult]) -> str:
    """A plain-text table of the headline metrics, one labelled column per quantity.

    Columns: the largest and RMS error of each controlled coordinate (mm), the largest gap between
    the controller's desired and the analytical value of each uncontrolled coordinate (mm), the
    largest gap between commanded and analytical input (N), Newton iterations mean/max, the largest
    constraint residual (m) and the wall time (s); "-" where a case has no such quantity.
    """
    keys: list[str] = []
    for r in results:
        keys += [k for k in _headline_keys(r.metrics) if k not in keys]
    labels = [_metric_label(k) for k in keys]
    header = ("case", *(lab for lab, _, _ in labels), "Newton mean/max", "constraint m", "wall s")
    rows = []
    for r in results:
        mt = r.metrics
        cells = [f"{mt[k] * scale:{fmt}}" if k in mt else "-" for k, (_, scale, fmt) in zip(keys, labels)]
        rows.append(
            (
                r.config.name,
                *cells,
                f"{mt['newton_iterations_mean']:.2f}/{mt['newton_iterations_max']}",
                f"{mt['max_constraint_residual_m']:.1e}",
                f"{mt['wall_time_s']:.2f}",
            )
        )
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda cells: "  ".join(str(c).rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths])] + [line(r) for r in rows])


def check_out(out: str | os.PathLike) -> Path:
    """Check, before any simulation, that ``out`` is (or can be made) a writable folder.

    Creates and removes a probe folder in ``out`` (or in its nearest existing ancestor, where
    ``out`` will be made), so nothing is left behind; raises ``ValueError`` with a one-line
    message for an empty path, a file, a path below a file or a folder that cannot be written.
    Returns ``out`` as a ``Path``.
    """
    text = os.fspath(out)
    if not str(text).strip():
        raise ValueError("--out must name a folder; got an empty path")
    path = Path(text)
    shown = repr(str(path)) if len(str(path)) <= 200 else repr(str(path)[:197] + "...")
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out {shown} is a file, not a folder")
    parent = path
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if parent.exists() and not parent.is_dir():
        raise ValueError(f"--out {shown} is below {str(parent)!r}, which is a file, not a folder")
    probe_in = path if path.is_dir() else parent  # the folder itself, or where it will be made
    try:
        probe = tempfile.mkdtemp(dir=probe_in, prefix=f".ctc-gym-probe.pid{os.getpid()}.")
        os.rmdir(probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ValueError(f"--out {shown} is not a writable folder ({reason})") from None
    return path


def _clean_legacy_temp(out: Path, names: list[str]) -> None:
    """Delete ``.<file>.XXXXXXXX<suffix>`` temporaries an older version left beside its outputs."""
    for name in names:
        stem, suffix = os.path.splitext(name)
        pattern = re.compile(rf"\.{re.escape(name)}\.[a-z0-9_]{{8}}{re.escape(suffix)}")
        for entry in out.glob(f".{name}.*"):
            if pattern.fullmatch(entry.name) and entry.is_file():
                with contextlib.suppress(OSError):
                    entry.unlink()


def reproduce(configs: list[Config], out: str | os.PathLike, figures: bool = True) -> list[CaseResult]:
    """Run every case, then write ``out``/reproduce.json, <case>.csv and <case>.png; return results.

    All-or-nothing: ``out`` is checked first (:func:`check_out`), every case is simulated and every
    file prepared (as a temporary file under ``out``/.ctc-gym-tmp) before the first output file is
    replaced, so a failing case leaves the previous outputs untouched. Stale temporary files of an
    interrupted earlier run are removed.
    """
    names = [c.name for c in configs]
    if len(set(names)) != len(names):
        raise ValueError(f"case names must be unique; got {names}")
    out = check_out(out)
    t0 = time.perf_counter()
    results = [simulate(cfg, epsilon_reference=figures) for cfg in configs]
    payload = {
        "cases": {
            r.config.name: {"config": r.config.to_dict(), "conventions": conventions(r.config), **r.metrics}
            for r in results
        },
        "total_wall_time_s": time.perf_counter() - t0,
    }
    files = [f"{n}.csv" for n in names] + ([f"{n}.png" for n in names] if figures else [])
    files.append("reproduce.json")
    clean_stale_temp(out)
    _clean_legacy_temp(out, files)
    with contextlib.ExitStack() as stack:  # each temporary replaces its target when all are written
        json_tmp = stack.enter_context(atomic_path(out / "reproduce.json"))  # replaced last
        for res in results:
            tmp = stack.enter_context(atomic_path(out / f"{res.config.name}.csv"))
            Path(tmp).write_text(csv_text(res.columns), encoding="utf-8", newline="")
        if figures:
            from .plotting import plot_case

            for res in results:
                plot_case(res, stack.enter_context(atomic_path(out / f"{res.config.name}.png")))
        Path(json_tmp).write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8", newline="")
    return results


def default_configs() -> list[Config]:
    """The paper's two cases, bundled with the package (``paper``, ``paper_saturated``)."""
    return [_configs.load(name) for name in _configs.PAPER_CASES]
