"""The physical limit of a scenario: the floor no causal policy can beat.

    python -m baselines.limits [--scenarios paper_saturated,hard] [--out DIR]

For each scenario, a clairvoyant optimisation: the best open-loop, force-bounded cart force for
the whole episode, knowing the *true* plant (the scenario's simulated parameters, viscous
friction included) and the whole path, on the cart-pole linearised about the hanging rope and
discretised with a zero-order hold at h. It minimises the RMS payload error Σ (x2 − x2ᵈ)² over
the instants t_1 .. t_N, from the simulated plant's own reference state at t = 0, subject to
|F| ≤ F_max; the QP is sparse and solved by OSQP. The optimal force is then replayed open-loop
in the nonlinear environment, which scores it like any policy.

Coulomb friction F_c is not linear: it is bracketed by solving with F_max − F_c (the force left
when friction opposes the cart) and F_max + F_c (when it helps); the scenario's true limit lies
between the two linear optima. The delay of a scenario is a shift of a clairvoyant open-loop
input, so it changes nothing and is ignored; sensor noise does not reach an open-loop input.

Writes DIR/limits.json and DIR/limits.md (default results/limits) and prints the table.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ctc_gym._io import atomic_write_text

from .common import PLAIN_ID, UsageError, load_scenario
from .linear import linear_model, minimal_from_natural

#: Scenarios with a force limit, where the floor is well above zero.
DEFAULT_SCENARIOS = ("paper_saturated", "hard")


def optimal_open_loop(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, s0: np.ndarray, target: np.ndarray, f_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """The force sequence F_0 .. F_{N−1} (N = target.size) with |F_k| ≤ f_max minimising
    Σ_{k=1..N} (C s_k − target_k)², for s_{k+1} = A s_k + B F_k from s0; returns (F, C s_{1..N}).

    Sparse QP in z = [s_1 .. s_N, F_0 .. F_{N−1}] (5N unknowns), solved by OSQP to 1e-6 with
    solution polishing (1e-8 changes the paper_saturated RMS by less than 0.01 %)."""
    import osqp
    import scipy.sparse as sp

    N = target.size
    ns = 4
    # cost ½ zᵀ P z + qᵀ z with P = 2 blockdiag(CᵀC), q = −2 target_k C on the states
    cc = sp.csc_matrix(np.outer(C, C))
    P = sp.block_diag([sp.kron(sp.eye(N), 2.0 * cc), sp.csc_matrix((N, N))], format="csc")
    q = np.concatenate([(-2.0 * target[:, None] * C[None, :]).ravel(), np.zeros(N)])
    # dynamics: s_{k+1} − A s_k − B F_k = 0 (k = 0: = A s0)
    shift = sp.kron(sp.eye(N, k=-1), sp.csc_matrix(A))
    dyn = sp.hstack([sp.eye(N * ns) - shift, -sp.kron(sp.eye(N), sp.csc_matrix(B.reshape(ns, 1)))])
    rhs = np.zeros(N * ns)
    rhs[:ns] = A @ s0
    box = sp.hstack([sp.csc_matrix((N, N * ns)), sp.eye(N)])
    Acon = sp.vstack([dyn, box], format="csc")
    lo = np.concatenate([rhs, np.full(N, -f_max)])
    hi = np.concatenate([rhs, np.full(N, f_max)])
    prob = osqp.OSQP()
    prob.setup(
        P, q, Acon, lo, hi, verbose=False, eps_abs=1e-6, eps_rel=1e-6, max_iter=200_000, polishing=True
    )
    res = prob.solve(raise_error=False)
    if res.x is None or not np.all(np.isfinite(res.x)):
        raise RuntimeError(f"OSQP did not solve the open-loop problem ({res.info.status})")
    z = res.x
    states = z[: N * ns].reshape(N, ns)
    return np.clip(z[N * ns :], -f_max, f_max), states @ C


def scenario_limit(name: str) -> dict[str, Any]:
    """The limit of one scenario (see the module docstring); errors in mm, forces in N."""
    kwargs = load_scenario(name)
    env = gym.make(PLAIN_ID, **kwargs)
    opts = env.unwrapped.options
    f_max = float(opts.force_limit[0])
    if not np.isfinite(f_max):
        raise UsageError(f"scenario {name!r} has no force limit: its open-loop floor is zero")
    p = opts.plant_model.as_dict()
    coulomb = p["coulomb"]
    _, info = env.reset(seed=0)
    s0 = minimal_from_natural(np.asarray(info["q"], float), np.asarray(info["qdot"], float), p["L"])
    t = opts.trajectory.time_grid(opts.h)
    target = np.asarray(opts.trajectory(t[1:], 0), dtype=float).reshape(-1)
    A, B, C = linear_model(p["m1"], p["m2"], p["L"], p["g"], p["viscous"], opts.h)
    out: dict[str, Any] = {"scenario": name, "force_limit_N": f_max, "coulomb_N": coulomb}
    linear = {}
    for label, fm in (("low", f_max - coulomb), ("high", f_max + coulomb)):
        if label == "high" and coulomb == 0.0:  # no friction to bracket: the same problem
            linear["high"] = linear["low"]
            continue
        force, x2 = optimal_open_loop(A, B, C, s0, target, fm)
        err = x2 - target
        linear[label] = {
            "force_limit_N": fm,
            "rms_x2_error_mm": 1e3 * float(np.sqrt(np.mean(err**2))),
            "max_x2_error_mm": 1e3 * float(np.max(np.abs(err))),
            "force": force,
        }
    # Replay the optimum of the nominal force limit (the low bracket when there is Coulomb friction:
    # the force that friction cannot make infeasible) open-loop in the nonlinear environment.
    force = linear["low"]["force"]
    errors = []
    for k in range(force.size):
        _, _, terminated, truncated, info = env.step(np.array([force[k] / opts.force_scale]))
        errors.append(info["x2_error"])
        if terminated or truncated:
            break
    e = np.asarray(errors)
    out["nonlinear_replay"] = {
        "rms_x2_error_mm": 1e3 * float(np.sqrt(np.mean(e**2))),
        "max_x2_error_mm": 1e3 * float(np.max(np.abs(e))),
        "steps": int(e.size),
    }
    out["linear"] = {k: {kk: vv for kk, vv in d.items() if kk != "force"} for k, d in linear.items()}
    return out


def limits_table(rows: list[dict[str, Any]]) -> str:
    lines = [
        "Physical limit: the best open-loop force-bounded input, knowing the true plant and the whole "
        "path (RMS / max payload error x2 − x2ᵈ, mm)",
        "",
        "| scenario | F_max [N] | linear model, F_max − F_c | linear model, F_max + F_c | "
        "replayed in the nonlinear plant |",
        "|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi, nl = r["linear"]["low"], r["linear"]["high"], r["nonlinear_replay"]
        lines.append(
            f"| {r['scenario']} | {r['force_limit_N']:.4g} | {lo['rms_x2_error_mm']:.3g} / "
            f"{lo['max_x2_error_mm']:.3g} | {hi['rms_x2_error_mm']:.3g} / {hi['max_x2_error_mm']:.3g} | "
            f"{nl['rms_x2_error_mm']:.3g} / {nl['max_x2_error_mm']:.3g} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.limits",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--scenarios",
        default=",".join(DEFAULT_SCENARIOS),
        help=f"comma-separated scenarios with a force limit (default {','.join(DEFAULT_SCENARIOS)})",
    )
    parser.add_argument("--out", default="results/limits", help="output folder")
    args = parser.parse_args(argv)
    try:
        names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
        if not names:
            raise UsageError("--scenarios: name at least one scenario")
        rows = [scenario_limit(n) for n in names]
    except UsageError as exc:
        print(f"limits: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "limits.json", json.dumps(rows, indent=2) + "\n")
    table = limits_table(rows)
    atomic_write_text(out / "limits.md", table)
    print(table)
    print(f"wrote {out}/limits.json and limits.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
