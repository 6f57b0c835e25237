"""Reproduce the paper's closed-loop runs (Fig. 3 unbounded, Fig. 4 saturated).

For each config: solve the analytical reference, start the plant on the reference's own state at
t = 0 (PAPER_NOTES, "Default task"), run the computed-torque controller in the loop with causal
timing, and write ``<case>.csv`` (one row per control instant), ``<case>.png`` (the paper's
panels) and the metrics into ``reproduce.json``. Nothing here depends on which model is simulated.
"""

from __future__ import annotations

import io
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ._io import atomic_write_text
from .config import Config

#: The two paper cases, in the repository's configs/ folder.
CONFIG_DIR = Path(__file__).resolve().parents[1] / "configs"
PAPER_CONFIGS = ("paper.yaml", "paper_saturated.yaml")


@dataclass
class CaseResult:
    """A closed-loop run: the config, per-instant columns (name -> (N,) array) and metrics."""

    config: Config
    columns: dict[str, np.ndarray]
    metrics: dict[str, Any]


def input_labels(model) -> list[str]:
    """Column labels of the inputs: ``F`` for a single input, else the model's input names."""
    return ["F"] if model.l == 1 else list(model.input_names)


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
    ulabels = input_labels(model)
    ref_force = np.asarray(ref.force).reshape(N, l)
    ref_lam = np.asarray(ref.lam).reshape(N, m)
    cols: dict[str, np.ndarray] = {"t": t}
    for i, c in enumerate(model.controlled):
        cols[f"{names[c]}d"] = desired[0, i]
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
    for i, c in enumerate(model.controlled):
        err = q[:, c] - desired[0, i]
        metrics[f"max_abs_{names[c]}_error_m"] = float(np.max(np.abs(err)))
        metrics[f"rms_{names[c]}_error_m"] = float(np.sqrt(np.mean(err**2)))
        metrics[f"final_abs_{names[c]}_error_m"] = float(abs(err[-1]))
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


# ---------------------------------------------------------------------------- output files
def write_csv(path: Path, columns: dict[str, np.ndarray]) -> None:
    """Write columns (name -> (N,) array) as CSV with a header row, atomically."""
    names = list(columns)
    data = np.column_stack([np.asarray(columns[k], dtype=np.float64) for k in names])
    buf = io.StringIO()
    buf.write(",".join(names) + "\n")
    np.savetxt(buf, data, delimiter=",", fmt="%.12g")
    atomic_write_text(path, buf.getvalue())


def write_json(path: Path, payload: dict[str, Any]) -> None:
    """Write JSON atomically (a crash never leaves a half-written file)."""
    atomic_write_text(path, json.dumps(payload, indent=2) + "\n")


def format_table(results: list[CaseResult]) -> str:
    """A plain-text table of the headline metrics (mm, N, iterations, seconds)."""
    rows = []
    header = (
        "case",
        "max|x2-x2d| mm",
        "rms mm",
        "max|x1d-x1an| mm",
        "max|F-Fan| N",
        "Newton mean/max",
        "constraint m",
        "wall s",
    )
    for r in results:
        mt = r.metrics
        ctrl = [k for k in mt if k.startswith("max_abs_") and k.endswith("_error_m")]
        unc = [k for k in mt if k.endswith("an_m") and "d_minus_" in k]
        frc = [k for k in mt if k.endswith("an_N") and "_minus_" in k]
        rms = [k for k in mt if k.startswith("rms_") and k.endswith("_error_m")]
        rows.append(
            (
                r.config.name,
                " ".join(f"{mt[k] * 1e3:.3f}" for k in ctrl),
                " ".join(f"{mt[k] * 1e3:.3f}" for k in rms),
                " ".join(f"{mt[k] * 1e3:.3f}" for k in unc),
                " ".join(f"{mt[k]:.4f}" for k in frc),
                f"{mt['newton_iterations_mean']:.2f}/{mt['newton_iterations_max']}",
                f"{mt['max_constraint_residual_m']:.1e}",
                f"{mt['wall_time_s']:.2f}",
            )
        )
    widths = [max(len(str(x)) for x in col) for col in zip(header, *rows)]
    line = lambda cells: "  ".join(str(c).rjust(w) for c, w in zip(cells, widths))  # noqa: E731
    return "\n".join([line(header), line(["-" * w for w in widths])] + [line(r) for r in rows])


def reproduce(configs: list[Config], out: str | os.PathLike, figures: bool = True) -> list[CaseResult]:
    """Run every case, write ``out``/reproduce.json, <case>.csv and <case>.png; return results."""
    out = Path(out)
    t0 = time.perf_counter()
    results = []
    for cfg in configs:
        res = simulate(cfg, epsilon_reference=figures)
        write_csv(out / f"{cfg.name}.csv", res.columns)
        if figures:
            from .plotting import plot_case

            plot_case(res, out / f"{cfg.name}.png")
        results.append(res)
    payload = {
        "cases": {r.config.name: {"config": r.config.to_dict(), **r.metrics} for r in results},
        "total_wall_time_s": time.perf_counter() - t0,
    }
    write_json(out / "reproduce.json", payload)
    return results


def default_configs() -> list[Config]:
    """The paper's two cases from configs/paper.yaml and configs/paper_saturated.yaml."""
    missing = [p for p in PAPER_CONFIGS if not (CONFIG_DIR / p).is_file()]
    if missing:
        raise FileNotFoundError(
            f"paper configs {missing} not found in {CONFIG_DIR}; pass --config explicitly"
        )
    return [Config.from_yaml(CONFIG_DIR / p) for p in PAPER_CONFIGS]
