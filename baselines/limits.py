"""The physical limit of a scenario with bounded inputs: the floor no causal policy can beat.

    python -m baselines.limits [--scenarios a,b] [--out DIR]

For each scenario (default: every bundled one that declares a ``force_limit``, of any system,
and draws no plant per episode: a ``randomize_plant`` one has no single limit), a clairvoyant
optimisation: the best open-loop input sequence for the whole episode within the bounds, knowing
the *true* plant (the scenario's simulated model, viscous friction included) and the whole path. The plant is
linearised at every control instant of its own analytical reference (the reference the env
scores against; :func:`~baselines.linear.linearize_along`) and discretised with a zero-order
hold at h; the optimum minimises Σ_{j=1..N} |y_j − y_jᵈ|² over the system's declared outputs y
(unweighted: the metric ``rms_output_error_<unit>``, the norm of the output errors, which is the
headline score x2 − x2ᵈ on the cart-pole) from the plant's initial state, subject to
lo ≤ u_j ≤ hi (the declared limits within the action range ±force_scale); the QP is sparse and
solved by OSQP with solution polishing (:func:`optimal_inputs`). Every score here is that
metric, in the unit the outputs' errors are reported in (mm for outputs in m, mrad in rad): the
keys ``rms`` / ``max`` of every row, its ``unit`` beside them.

The optimum is then replayed in the nonlinear environment, which scores it like any policy, in
two ways: open loop, and stabilised, u_j = u*_j − K_j (x_j − x*_j) clipped to the bounds, with
K_j the finite-horizon LQR gains along the same linearisation and x_j the true state (it is
clairvoyant too); then, without Coulomb friction, up to ``REFINE`` steps of sequential
linearisation start from the better one (linearise along the path the plant took, solve the QP
for the best change of its inputs, replay that stabilised; kept while it improves). Every
replay is an input sequence within the bounds, so each score that completes the episode is an
*upper bound* of the true limit. The linear optimum is the limit of the linearised problem:
where a replay reaches it within ``TIGHT`` (10 %) the linearisation holds along the optimum and
the limit is bracketed between the linear optimum (the lower of the friction's bracket) and
the best replay; where not (a replay far from it, or diverging), only the best replay's upper
bound is sound, and the table says so. Neither is a proof of a lower bound.

Coulomb friction F_c is not linear (its tanh is linearised to a wall of damping at rest): it is
left out of the linear model and bracketed, as on the cart-pole, by solving with the bounds
shrunk by the friction force mapped to the inputs (F_max − F_c: friction opposes the motion
throughout) and widened by it (F_max + F_c: friction helps throughout). The replays run the
first and add the friction's compensation along the path, which stays within the true bounds.
A scenario's actuator delay is a shift of a clairvoyant open-loop input and is ignored; sensor
noise does not reach an open-loop input (the stabilised replay reads the true state).

Writes DIR/limits.json and DIR/limits.md (default results/limits) and prints the table. With
``--against RESULTS_JSON`` (an evaluation's results.json; repeatable) it also writes
DIR/comparison.md: every policy of those evaluations beside the limit, in the limit's metric (MPC
and its variants, e.g. ``mpc:block=1``, in one column with their solve times), and the best
causal policy over the limit; ``--rows LIMITS_JSON`` reads the limits from a file instead of computing them.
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
from ctc_gym.scoring import EpisodeRecorder, display_unit, error_name

from .common import (
    PLAIN_ID,
    UsageError,
    add_import_option,
    import_systems,
    is_baseline,
    is_mpc,
    load_scenario,
    scenario_env_id,
    scenario_names,
)
from .linear import (
    Partition,
    ReferenceLinearization,
    inverse_dynamics_inputs,
    linearize_along,
    model_functions,
    output_function,
)
from .mpc import input_bounds, stage_weights, tracking_gains

#: A replay within this fraction of the linear optimum: the linearisation holds along it.
TIGHT = 0.10
#: The stabilised replay's input weight per (input / force_scale)², the generic LQR's: gentle
#: gains, since the optimum rides its bounds and a clipped correction only acts one way.
STABILISER_R = 100.0
#: The most sequential-linearisation iterations from the best replay.
REFINE = 3


def saturated_scenarios() -> list[str]:
    """The bundled scenarios that declare a ``force_limit`` (of any system) and draw no plant per
    episode (a ``randomize_plant`` scenario has no single limit)."""
    out = []
    for n in scenario_names():
        kw = load_scenario(n)
        if kw.get("force_limit") is not None and kw.get("randomize_plant") is None:
            out.append(n)
    return out


def optimal_inputs(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    x0: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    target: np.ndarray | None = None,
    offset: np.ndarray | None = None,
    eps: float = 1e-6,
    max_iter: int = 200_000,
) -> tuple[np.ndarray, np.ndarray]:
    """The input sequence u_0 .. u_{N−1} with lower_j ≤ u_j ≤ upper_j minimising
    Σ_{j=1..N} |C_j x_j − target_j|² for x_{j+1} = A_j x_j + B_j u_j + c_j from x0, and its states.

    A (N, nx, nx), B (N, nx, nu), C (N, ny, nx) (C[j − 1] weighs x_j), x0 (nx,), lower, upper
    (N, nu) (±inf allowed), target (N, ny) and ``offset`` c (N, nx) (default 0). Returns (u (N,
    nu), x (N, nx), the states x_1 .. x_N). A sparse QP in z = [x_1 .. x_N, u_0 .. u_{N−1}],
    solved by OSQP to ``eps`` with solution polishing; ``RuntimeError`` if it returns no
    solution."""
    import osqp
    import scipy.sparse as sp

    A, B, C = (np.asarray(a, dtype=np.float64) for a in (A, B, C))
    N, nx, nu = B.shape
    ny = C.shape[1]
    target = np.zeros((N, ny)) if target is None else np.asarray(target, dtype=np.float64).reshape(N, ny)
    # cost ½ zᵀ P z + qᵀ z: P = 2 blockdiag(C_jᵀ C_j), q = −2 C_jᵀ target_j on the states
    P = sp.block_diag([sp.block_diag([2.0 * c.T @ c for c in C]), sp.csc_matrix((N * nu, N * nu))])
    P = sp.csc_matrix(P)
    q = np.concatenate([(-2.0 * np.einsum("jai,ja->ji", C, target)).ravel(), np.zeros(N * nu)])
    # dynamics: x_{j+1} − A_j x_j − B_j u_j = c_j (j = 0: x_1 − B_0 u_0 = A_0 x0 + c_0)
    j, a, b = np.meshgrid(np.arange(1, N), np.arange(nx), np.arange(nx), indexing="ij")
    shift = sp.csc_matrix(
        (A[1:].ravel(), ((j * nx + a).ravel(), ((j - 1) * nx + b).ravel())), shape=(N * nx, N * nx)
    )
    dyn = sp.hstack([sp.eye(N * nx) - shift, -sp.block_diag(list(B))])
    rhs = np.zeros(N * nx) if offset is None else np.asarray(offset, dtype=np.float64).reshape(N * nx).copy()
    rhs[:nx] += A[0] @ np.asarray(x0, dtype=np.float64)
    box = sp.hstack([sp.csc_matrix((N * nu, N * nx)), sp.eye(N * nu)])
    Acon = sp.vstack([dyn, box], format="csc")
    lo = np.concatenate([rhs, np.asarray(lower, dtype=np.float64).reshape(-1)])
    hi = np.concatenate([rhs, np.asarray(upper, dtype=np.float64).reshape(-1)])
    prob = osqp.OSQP()
    prob.setup(P, q, Acon, lo, hi, verbose=False, eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=True)
    res = prob.solve(raise_error=False)
    if res.x is None or not np.all(np.isfinite(res.x)):
        raise RuntimeError(f"OSQP did not solve the open-loop problem ({res.info.status})")
    x = res.x[: N * nx].reshape(N, nx)
    u = np.clip(res.x[N * nx :].reshape(N, nu), lower, upper)
    return u, x


def hold_defects(
    model: Any, opts: Any, lin: ReferenceLinearization, q: np.ndarray, qdot: np.ndarray
) -> np.ndarray:
    """c_j (N − 1, 2k): where one period of the simulated plant (the env's integrator) takes the
    reference state at t_j under the held input uᵃⁿ_j, as a deviation from the reference at
    t_{j+1}: the reference's input varies over the period, the env's is held, and on an
    unstable plant that O(h²) defect per step adds up over an open-loop episode. q, q̇ (N, n)."""
    from ctc_gym.plant import Plant

    sim = Plant(model, h=opts.h, alpha=opts.alpha, beta=opts.beta, substeps=opts.substeps)
    out = np.zeros((q.shape[0] - 1, lin.x_ref.shape[1]))
    for j in range(out.shape[0]):
        sim.reset(q[j], qdot[j], project=False)
        sim.step(lin.u_ref[j])
        out[j] = lin.deviation(j + 1, sim.q, sim.qdot)
    return out


def _coulomb_free(plant: Any, system: Any) -> tuple[Any, float]:
    """The plant without its Coulomb friction, and that friction's force [N] (0: none)."""
    name = system.friction.get("coulomb")
    fc = plant.param(name) if name else 0.0
    if not fc > 0:
        return plant, 0.0
    return type(plant)(**{**plant.as_dict(), name: 0.0}), fc


def _friction_inputs(plant: Any, free: Any, q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The inputs u_c (l,) that cancel the plant's Coulomb friction at (q, q̇) (n,): H u_c ≈
    −(Q_plant − Q_free) by least squares; ``ValueError`` if the friction does not act where an
    input does (then it cannot be bracketed through the bounds)."""
    dq = model_functions(plant).gen_force(q, v) - model_functions(free).gen_force(q, v)
    H = model_functions(plant).input_matrix(q)
    uc, *_ = np.linalg.lstsq(H, -dq, rcond=None)
    if np.linalg.norm(H @ uc + dq) > 1e-9 * max(1.0, float(np.linalg.norm(dq))):
        raise ValueError(f"{plant.name}: the Coulomb friction is not collocated with an input")
    return uc


def output_unit(system: Any) -> tuple[str, str, float]:
    """The unit the outputs of ``system`` share, the unit it is reported in and the factor to it
    (``"m"`` → ``("m", "mm", 1000)``): the limit minimises the norm of the output errors, which
    has a unit only where they share one."""
    units = {q.unit for q in system.outputs}
    if len(units) != 1:
        raise UsageError(
            f"system {system.name!r} has outputs in {sorted(units)}: "
            "the norm of its output errors has no unit"
        )
    (unit,) = units
    return (unit, *display_unit(unit))


def _replay(
    env: gym.Env,
    lin: ReferenceLinearization,
    du: np.ndarray,
    dx: np.ndarray,
    bounds: tuple[np.ndarray, np.ndarray],
    gains: np.ndarray | None,
    friction: tuple[Any, Any] | None,
) -> dict[str, Any]:
    """Apply u_j = uᵃⁿ_j + δu*_j (− K_j (δx_j − δx*_j) with ``gains``) (+ the Coulomb friction's
    compensation at the true rates, or at the optimum's, with ``friction``), clipped to the
    bounds, in ``env`` from its reset (seed 0); δx* (N + 1, 2k) from δx_0. Returns the scores."""
    opts = env.unwrapped.options
    names = [q.name for q in opts.system.outputs]
    unit = output_unit(opts.system)[0]
    obs, info = env.reset(seed=0)
    rec = EpisodeRecorder(opts.h, opts.plant_model, opts.system)
    rec.start(info)
    lo, hi = bounds
    terminated = False
    path = {"q": [info["q"]], "qdot": [info["qdot"]], "u": [], "error": [[info[f"{n}_error"] for n in names]]}
    for j in range(du.shape[0]):
        u = lin.u_ref[j] + du[j]
        x = lin.deviation(j, np.asarray(info["q"]), np.asarray(info["qdot"]))
        if gains is not None:
            u = u - gains[j] @ (x - dx[j])
        if friction is not None:
            part = Partition(lin.model, *lin.partitions[j], np.asarray(info["q"], dtype=np.float64))
            xs = lin.x_ref[j] + (x if gains is not None else dx[j])
            qs, vs = part.natural(xs)
            u = u + _friction_inputs(friction[0], friction[1], qs, vs)
        _, _, terminated, truncated, info = env.step(np.clip(u, lo, hi) / opts.force_scale)
        rec.add(info)
        for key, value in (("q", info["q"]), ("qdot", info["qdot"]), ("u", info["force_applied"])):
            path[key].append(value)
        path["error"].append([info[f"{n}_error"] for n in names])
        if terminated or truncated:
            break
    m = rec.metrics()
    return {  # the norm of the output errors: what the QP minimises (= x2's error on the cart-pole)
        "rms": float(m[error_name("rms", "output", unit)]),
        "max": float(m[error_name("max", "output", unit)]),
        "steps": int(m["steps"]),
        "completed": bool(not terminated and int(m["steps"]) == du.shape[0]),
        "path": {
            "q": np.asarray(path["q"], dtype=np.float64),
            "qdot": np.asarray(path["qdot"], dtype=np.float64),
            "u": np.asarray(path["u"], dtype=np.float64).reshape(-1, opts.nominal.l),
            "error": np.asarray(path["error"], dtype=np.float64).reshape(-1, len(names)),
        },
    }


def _refine(
    env: gym.Env, model: Any, start: dict[str, Any], bounds: tuple[np.ndarray, np.ndarray], iterations: int
) -> tuple[dict[str, Any] | None, list[dict[str, float]]]:
    """Sequential linearisation from a completed replay: linearise ``model`` along the path the
    plant took, solve the QP for the best change of its inputs within the bounds (the target: the
    path's own output errors, cancelled), replay that stabilised about the new prediction, and
    keep it if it scores better; at most ``iterations`` times, stopping at the first step that
    gains less than 1 %. Returns the best replay (None if none improved) and one record per iteration: the
    prediction of the QP and what the replay scored (in the unit of :func:`output_unit`)."""
    opts = env.unwrapped.options
    system = opts.system
    factor = output_unit(system)[2]
    lo, hi = bounds
    scales = np.array([q.scale for q in system.outputs])
    best, history = None, []
    current = start
    for _ in range(iterations):
        p = current["path"]
        N = p["u"].shape[0]
        u = np.vstack([p["u"], p["u"][-1:]])
        lin = linearize_along(model, p["q"], p["qdot"], u, opts.h, output=output_function(system, model))
        defect = hold_defects(model, opts, lin, p["q"], p["qdot"])
        err = p["error"]
        du, dx = optimal_inputs(
            lin.A[:N],
            lin.B[:N],
            lin.C[1:],
            np.zeros(lin.x_ref.shape[1]),
            lo - p["u"],
            hi - p["u"],
            target=-err[1:],
            offset=defect,
        )
        predicted = err[1:] + np.einsum("jai,ji->ja", lin.C[1:], dx)
        pred = factor * float(np.sqrt(np.mean(np.sum(predicted**2, axis=1))))
        Q = stage_weights(lin, 1.0 / scales**2, 1.0)
        K = tracking_gains(lin.A, lin.B, Q, STABILISER_R * np.eye(model.l) / opts.force_scale**2)
        dx_full = np.vstack([np.zeros(lin.x_ref.shape[1]), dx])
        trial = _replay(env, lin, du, dx_full, bounds, K, None)
        history.append({"predicted": pred, "replayed": trial["rms"], "completed": trial["completed"]})
        if not trial["completed"] or trial["rms"] >= current["rms"]:
            break
        gain = 1.0 - trial["rms"] / current["rms"]
        best = current = trial
        if gain < 0.01:
            break
    return best, history


def scenario_limit(name: str, refine: int = REFINE) -> dict[str, Any]:
    """The limit of one scenario (see the module docstring); errors in thousandths of the
    outputs' unit (mm, or mrad for an angle), inputs in their units. ``refine``: the most
    sequential-linearisation iterations from the best replay (:func:`_refine`; 0: none)."""
    kwargs = load_scenario(name)
    env = gym.make(scenario_env_id(PLAIN_ID, kwargs), **kwargs)
    opts = env.unwrapped.options
    system = opts.system
    lo, hi = input_bounds(opts)
    _, shown, factor = output_unit(system)
    if not (np.any(np.isfinite(opts.force_lower)) or np.any(np.isfinite(opts.force_upper))):
        raise UsageError(f"scenario {name!r} declares no input limit: its open-loop floor is zero")
    plant = opts.plant_model
    free, fc = _coulomb_free(plant, system)
    _, info = env.reset(seed=0)
    traj = system.model.trajectory_from_dict(info["trajectory"])
    t = traj.time_grid(opts.h)
    N = t.size - 1
    ref = free.analytical_reference(traj, t)
    # the inputs that make the path a solution of the plant (its analytical force may leave out
    # the plant's viscous friction)
    u_ref, force_residual = inverse_dynamics_inputs(free, ref.q, ref.qdot, ref.qddot)
    output = output_function(system, free)
    lin = linearize_along(free, ref.q, ref.qdot, u_ref, opts.h, output=output, qddot=ref.qddot)
    dx0 = lin.deviation(0, np.asarray(info["q"]), np.asarray(info["qdot"]))
    defect = hold_defects(free, opts, lin, ref.q, ref.qdot)
    out: dict[str, Any] = {
        "scenario": name,
        "system": system.name,
        "unit": shown,
        "lower": lo.tolist(),
        "upper": hi.tolist(),
        "coulomb": fc,
        "reference_residual": lin.reference_residual,
        "inverse_dynamics_residual": force_residual,
        "initial_deviation": float(np.abs(dx0).max()),
    }
    width = np.zeros(plant.l)
    friction = None
    if fc > 0:
        v_sat = np.full(plant.n, 1e3 * plant.param(system.friction["smoothing"]))  # tanh saturated
        width = np.abs(_friction_inputs(plant, free, ref.q[0], v_sat))
        friction = (plant, free)
    linear: dict[str, Any] = {}
    for label, sign in (("low", 1.0), ("high", -1.0)):
        if label == "high" and fc == 0.0:  # no friction to bracket: the same problem
            linear["high"] = linear["low"]
            continue
        lower = np.minimum(lo + sign * width, hi) - u_ref[:N]
        upper = np.maximum(hi - sign * width, lo) - u_ref[:N]
        du, dx = optimal_inputs(lin.A[:N], lin.B[:N], lin.C[1 : N + 1], dx0, lower, upper, offset=defect)
        err = np.linalg.norm(np.einsum("jai,ji->ja", lin.C[1 : N + 1], dx), axis=1)
        linear[label] = {
            "lower": (lo + sign * width).tolist(),
            "upper": (hi - sign * width).tolist(),
            "rms": factor * float(np.sqrt(np.mean(err**2))),
            "max": factor * float(np.max(err)),
            "du": du,
            "dx": np.vstack([dx0, dx]),
        }
    best = linear["low"]
    scales = np.array([q.scale for q in system.outputs])
    Q = stage_weights(lin, 1.0 / scales**2, 1.0)
    K = tracking_gains(lin.A, lin.B, Q, STABILISER_R * np.eye(plant.l) / opts.force_scale**2)
    replay = {
        "open_loop": _replay(env, lin, best["du"], best["dx"], (lo, hi), None, friction),
        "stabilised": _replay(env, lin, best["du"], best["dx"], (lo, hi), K, friction),
    }
    done = [r for r in replay.values() if r["completed"]]
    out["refinement"] = []
    if refine and done and friction is None:  # with Coulomb friction the bracket stands as it is
        start = min(done, key=lambda r: r["rms"])
        refined, out["refinement"] = _refine(env, free, start, (lo, hi), refine)
        if refined is not None:
            replay["refined"] = refined
    out["linear"] = {k: {kk: vv for kk, vv in d.items() if kk not in ("du", "dx")} for k, d in linear.items()}
    out["replay"] = {k: {kk: vv for kk, vv in r.items() if kk != "path"} for k, r in replay.items()}
    out.update(_bracket(out))
    return out


def _bracket(row: dict[str, Any]) -> dict[str, Any]:
    """The limit's bracket and a note. Where the best completed replay is within ``TIGHT`` of
    the linear optimum (friction opposing) the linearisation holds along the optimum: the limit
    lies between the linear optimum with the friction helping and that replay. Otherwise only
    the best replay is sound, as an upper bound."""
    low, high = row["linear"]["low"]["rms"], row["linear"]["high"]["rms"]
    done = [r["rms"] for r in row["replay"].values() if r["completed"]]
    if not done:
        return {
            "limit_lower": None,
            "limit_upper": None,
            "note": "no replay completes the episode: the linear optimum alone, not a bound",
        }
    upper = min(done)
    if abs(upper - low) <= TIGHT * low:
        note = f"linearisation holds: a replay is within {TIGHT:.0%} of the linear optimum"
        return {"limit_lower": min(high, upper), "limit_upper": upper, "note": note}
    if upper < low:
        note = (
            f"linearisation poor: the plant does better ({upper / low:.2g}x) than its linearisation "
            "along the reference predicts; the linear optimum is no bound, the limit only bounded above"
        )
    else:
        note = (
            f"linearisation poor: the best replay is {upper / low:.2g}x the linear optimum; the limit "
            "is only bounded above"
        )
    steps = row.get("refinement", [])
    if steps:
        last = steps[-1]
        note += (
            f"; sequential linearisation: {len(steps)} step(s), the last QP predicted "
            f"{last['predicted']:.3g}, its replay scored {last['replayed']:.3g}"
        )
    return {"limit_lower": None, "limit_upper": upper, "note": note}


def limits_table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of :func:`scenario_limit` rows."""

    def pair(d: dict[str, Any]) -> str:
        return f"{d['rms']:.3g} / {d['max']:.3g}"

    def replay(d: dict[str, Any]) -> str:
        return pair(d) if d["completed"] else f"diverges (ended at step {d['steps']})"

    def bounds(r: dict[str, Any]) -> str:
        return ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(r["lower"], r["upper"]))

    lines = [
        "Physical limit: the best open-loop input within the bounds, knowing the true plant and the "
        "whole path (RMS / max of the norm of the output errors, in the unit column)",
        "",
        "| scenario | system | unit | input bounds | linear optimum (F_c against / helping) | "
        "replayed open loop | replayed stabilised | refined | limit | note |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lo, hi = r["linear"]["low"], r["linear"]["high"]
        lin = pair(lo) if r["coulomb"] == 0 else f"{pair(lo)} / {pair(hi)}"
        if r["limit_upper"] is None:
            limit = "—"
        elif r["limit_lower"] is None:
            limit = f"≤ {r['limit_upper']:.3g}"
        else:
            limit = f"{r['limit_lower']:.3g} – {r['limit_upper']:.3g}"
        lines.append(
            f"| {r['scenario']} | {r['system']} | {r['unit']} | {bounds(r)} | {lin} | "
            f"{replay(r['replay']['open_loop'])} | "
            f"{replay(r['replay']['stabilised'])} | "
            f"{replay(r['replay']['refined']) if 'refined' in r['replay'] else '—'} | {limit} | {r['note']} |"
        )
    return "\n".join(lines) + "\n"


def comparison_table(rows: list[dict[str, Any]], evaluated: list[dict[str, Any]]) -> str:
    """The markdown table of every limit (:func:`scenario_limit` rows) beside the policies of an
    evaluation (the rows of ``baselines.evaluate``'s results.json) on the same scenario, each in
    the limit's metric (the norm of the output errors, mean over the episodes), and the best
    causal policy over the limit (a range where the limit is bracketed)."""
    by = {(r["scenario"], r["policy"]): r for r in evaluated}

    def score(scen: str, policy: str, unit: str) -> float | None:  # unit: as reported ("mm")
        r = by.get((scen, policy))
        m = r and r["metrics"].get(f"rms_output_error_{unit}")
        return None if not m else float(m["mean"])

    def fmt(x: float | None) -> str:
        return "—" if x is None else f"{x:.3g}"

    lines = [
        "Policies against the physical limit (RMS of the norm of the output errors, mean over the "
        "evaluation's episodes; MPC's median solve time per step)",
        "",
        "| scenario | unit | ctc | lqr | best shipped agent | mpc | physical limit | best causal ÷ limit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        scen, unit = r["scenario"], r["unit"]
        base = {p: score(scen, p, unit) for p in ("ctc", "ctc+kf", "ctc+kfd", "lqr")}
        agents = [
            (v, p)
            for (s, p), _ in by.items()
            if s == scen and not is_baseline(p) and (v := score(s, p, unit))
        ]
        best_agent = min(agents) if agents else None
        # MPC and its variants (mpc:block=1, ...): each with its median solve time per step
        mpcs = [(v, p) for (s, p), _ in by.items() if s == scen and is_mpc(p) and (v := score(s, p, unit))]
        best_mpc = min(mpcs) if mpcs else None
        causal = [
            v
            for v in (*base.values(), best_agent and best_agent[0], best_mpc and best_mpc[0])
            if v is not None
        ]
        mpc = "—"
        for v, p in sorted(mpcs, key=lambda vp: vp[1]):  # "mpc" first, then its variants
            t = by[(scen, p)].get("solve_time_us")
            what = ", ".join(x for x in (p.partition(":")[2], t and f"{t['median'] / 1e3:.3g} ms") if x)
            cell = f"{fmt(v)} ({what})" if what else fmt(v)
            mpc = cell if mpc == "—" else f"{mpc} / {cell}"
        lo, hi = r["limit_lower"], r["limit_upper"]
        if hi is None:
            limit, ratio = "—", "—"
        elif lo is None or fmt(lo) == fmt(hi):
            limit = fmt(hi) if lo is not None else f"≤ {fmt(hi)}"
            ratio = f"{min(causal) / hi:.2f}" if causal else "—"
        else:
            limit = f"{fmt(lo)}–{fmt(hi)}"
            a, b = (f"{min(causal) / x:.2f}" for x in (hi, lo)) if causal else ("—", "—")
            ratio = a if a == b else f"{a}–{b}"
        agent = f"{fmt(best_agent[0])} (`{best_agent[1]}`)" if best_agent else "—"
        cells = (f"`{scen}`", unit, fmt(base["ctc"]), fmt(base["lqr"]), agent, mpc, limit, ratio)
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.limits",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--scenarios",
        default=None,
        help="comma-separated scenarios with an input limit (default: every bundled one)",
    )
    parser.add_argument("--out", default="results/limits", help="output folder")
    parser.add_argument(
        "--against",
        default=None,
        action="append",
        metavar="RESULTS_JSON",
        help="an evaluation's results.json: also write DIR/comparison.md, the policies beside the "
        "limits (repeatable: the rows of every file, a later file's row replacing an earlier one's)",
    )
    parser.add_argument(
        "--rows",
        default=None,
        metavar="LIMITS_JSON",
        help="read the limits from this limits.json instead of computing them (with --against)",
    )
    add_import_option(parser)
    args = parser.parse_args(argv)
    out = Path(args.out)
    try:
        import_systems(args.imports)
    except UsageError as exc:
        print(f"limits: error: {exc}", file=sys.stderr)
        return 2
    if args.rows is not None:
        if args.against is None:
            print("limits: error: --rows needs --against", file=sys.stderr)
            return 2
        try:
            rows = json.loads(Path(args.rows).read_text())
        except (OSError, ValueError) as exc:
            print(f"limits: error: --rows: {exc}", file=sys.stderr)
            return 2
        return _write_comparison(rows, args.against, out)
    try:
        if args.scenarios is None:
            names = saturated_scenarios()
        else:
            names = [s.strip() for s in args.scenarios.split(",") if s.strip()]
        if not names:
            raise UsageError("--scenarios: name at least one scenario")
        rows = []
        for n in names:
            rows.append(scenario_limit(n))
            print(f"limits: {n} done", file=sys.stderr, flush=True)
    except UsageError as exc:
        print(f"limits: error: {exc}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "limits.json", json.dumps(rows, indent=2) + "\n")
    table = limits_table(rows)
    atomic_write_text(out / "limits.md", table)
    print(table)
    print(f"wrote {out}/limits.json and limits.md")
    return 0 if args.against is None else _write_comparison(rows, args.against, out)


def _write_comparison(rows: list[dict[str, Any]], against: list[str], out: Path) -> int:
    evaluated: list[dict[str, Any]] = []
    for path in against:
        try:
            more = json.loads(Path(path).read_text())
        except (OSError, ValueError) as exc:
            print(f"limits: error: --against {path}: {exc}", file=sys.stderr)
            return 2
        if not (
            isinstance(more, list)
            and all(isinstance(r, dict) and {"scenario", "policy"} <= set(r) for r in more)
        ):
            print(
                f"limits: error: --against {path}: not an evaluation's results.json (a list of rows)",
                file=sys.stderr,
            )
            return 2
        evaluated += more  # comparison_table keys by (scenario, policy): a later row replaces
    table = comparison_table(rows, evaluated)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "comparison.md", table)
    print(table)
    print(f"wrote {out}/comparison.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
