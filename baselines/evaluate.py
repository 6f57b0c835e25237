"""Evaluate policies on scenarios against the analytical trajectory.

    python -m baselines.evaluate [--scenarios a,b,FILE.yaml] [--policies zero,ctc,PATH] [--episodes N]
                                 [--seed S] [--out DIR] [--jobs J] [--import MODULE ...]

With no arguments: every scenario in ctc_gym/configs/scenarios/, the baselines ``zero`` (no
force), ``ctc`` (the paper's controller), ``ctc+kf`` and ``ctc+kfd`` (the same controller on a
``kalman`` / ``kalman+disturbance`` estimate of the state, see ctc_gym/estimation.py), ``lqr``
(LQR tracking of the analytical trajectory, see baselines/lqr.py), ``mpc`` (linear
time-varying MPC on every system, with the path previewed and the input limits as hard
constraints, see baselines/mpc.py; its solve time per step is reported) and every shipped agent
in baselines/models/, on held-out seeds
(S = 100000 upwards: never used in training or model selection). Writes DIR/results.json,
DIR/results.md (scenario × policy tables of each scenario's headline score, in the unit of its
system's score (``ctc_gym.scoring.score_name``: the cart-pole's RMS x2 error in mm, for example),
and of the peak force and its largest deviation from the analytical force),
on a deterministic scenario (no drawn trajectory, plant or noise: every seed gives the same
episode) one episode counted for each seed (``--every-episode`` runs them all),
DIR/<scenario>.png (the first output's error and the first input of each policy, first episode,
with the analytical input) and DIR/summary.png. Each row of results.json names its headline
metric under ``score`` and its system under ``system``.

An agent folder is code: loading it unpickles its vecnormalize.pkl and the objects in its model
zip, which can run anything; evaluate only agents from sources you trust. A damaged agent folder
is a one-line error naming the file (exit code 2).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from ctc_gym._io import atomic_path, atomic_write_text
from ctc_gym.models import get_system
from ctc_gym.scoring import display_unit, metric_unit, primary, score_label, score_name, summarize

from .common import (
    HELD_OUT_SEED,
    UsageError,
    acts_on,
    add_import_option,
    import_systems,
    is_baseline,
    load_scenario,
    make_policy,
    rollout,
    scenario_env_id,
    scenario_label,
    scenario_names,
    scenario_system,
    shipped_agents,
)

#: The most episodes per cell ``--episodes`` accepts.
MAX_EPISODES = 1000
#: The most worker processes ``--jobs`` accepts.
MAX_JOBS = 64


def deterministic(kwargs: dict[str, Any]) -> bool:
    """Whether a scenario's episodes are the same whatever the seed: it draws no trajectory, no
    plant and no sensor noise (the only uses of an episode's random generator)."""
    noise = kwargs.get("sensor_noise") or {}
    return (
        not kwargs.get("randomize_trajectory")
        and kwargs.get("randomize_plant") is None
        and not any(float(v) > 0 for v in noise.values())
    )


def evaluate(
    scenarios: list[str],
    policies: list[str],
    episodes: int,
    seed: int,
    out: Path,
    progress: bool = True,
    every_episode: bool = False,
    jobs: int = 1,
    imports: tuple[str, ...] = (),
) -> list[dict[str, Any]]:
    """Run every scenario × policy for ``episodes`` seeds (seed, seed + 1, ...); write files.

    On a :func:`deterministic` scenario every seed gives the same episode (the policies act
    deterministically), so it runs once and counts for each seed (the row's
    ``computed_episodes``: 1); ``every_episode`` runs them all. ``jobs`` > 1 runs the scenarios
    in that many worker processes (each builds its own policies; ``imports``: the modules they
    import first, see ``--import``); the rows are the same as with one, in the same order, but
    for MPC's solve times, which are measured."""
    from tqdm.auto import tqdm

    kwargs = {name: load_scenario(name) for name in scenarios}
    systems = {name: scenario_system(kw) for name, kw in kwargs.items()}
    built = [(spec, make_policy(spec)) for spec in policies]  # a bad spec fails here, before the bar
    bar = tqdm(
        total=len(scenarios) * len(policies) * episodes, desc="evaluate", unit="ep", disable=not progress
    )
    by_scenario: dict[str, tuple[list[dict[str, Any]], dict[str, dict[str, np.ndarray]]]] = {}
    if jobs <= 1:
        for scen in scenarios:
            by_scenario[scen] = _scenario_rows(
                scen, kwargs[scen], built, episodes, seed, every_episode, bar.update
            )
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        # spawn: a fresh interpreter per worker (forking a process that runs torch or numba
        # threads can deadlock the child)
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(
            jobs, mp_context=ctx, initializer=import_systems, initargs=(list(imports),)
        ) as pool:
            futures = {
                pool.submit(
                    _scenario_worker, scen, kwargs[scen], policies, episodes, seed, every_episode
                ): scen
                for scen in scenarios
            }
            for fut in as_completed(futures):
                by_scenario[futures[fut]] = fut.result()
                bar.update(len(policies) * episodes)
    bar.close()
    rows = [r for scen in scenarios for r in by_scenario[scen][0]]
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "results.json", json.dumps(rows, indent=2) + "\n")
    atomic_write_text(out / "results.md", results_table(rows))
    for scen in scenarios:
        label = scenario_label(scen)
        _plot_scenario(label, by_scenario[scen][1], out / f"{label}.png", systems[scen])
    _plot_summary(rows, out / "summary.png")
    return rows


#: A worker's policies, built once per process (``jobs`` > 1).
_WORKER_POLICIES: dict[str, Any] = {}


def _scenario_worker(scen, kwargs, policies, episodes, seed, every_episode):
    for spec in policies:
        if spec not in _WORKER_POLICIES:  # (setdefault would build it again for every scenario)
            _WORKER_POLICIES[spec] = make_policy(spec)
    built = [(spec, _WORKER_POLICIES[spec]) for spec in policies]
    return _scenario_rows(scen, kwargs, built, episodes, seed, every_episode, lambda n: None)


def _scenario_rows(
    scen: str,
    kwargs: dict[str, Any],
    built: list[tuple[str, Any]],
    episodes: int,
    seed: int,
    every_episode: bool,
    tick: Any,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, np.ndarray]]]:
    """The rows of one scenario (one per policy that acts on it) and the first episode's time
    series of each, for the plots; ``tick(n)``: n episodes done."""
    system = scenario_system(kwargs)
    rows: list[dict[str, Any]] = []
    series: dict[str, dict[str, np.ndarray]] = {}
    envs: dict[str, gym.Env] = {}
    for spec, policy in built:
        if not acts_on(policy, kwargs):  # e.g. the cart-pole's LQR on another system
            tick(episodes)
            continue
        extra = getattr(policy, "env_kwargs", {})  # an agent's own settings (residual_scale)
        env_id = scenario_env_id(policy.env_id, kwargs)
        key = f"{env_id}|{sorted(extra.items())}"
        if key not in envs:
            envs[key] = gym.make(env_id, **{**kwargs, **extra})
        env = envs[key]
        actor = policy.bind(env) if hasattr(policy, "bind") else policy
        eps = []
        runs = 1 if (deterministic(kwargs) and not every_episode) else episodes
        for ep in range(runs):
            rec = rollout(env, actor, seed + ep)
            eps.append(rec.metrics())
            if ep == 0:
                series[_label(spec)] = rec.series()
            tick(1)
        eps += [eps[0]] * (episodes - runs)  # the same episode for every other seed
        tick(episodes - runs)
        row = {
            "scenario": scenario_label(scen),
            "policy": _label(spec),
            "episodes": episodes,
            "computed_episodes": runs,
            "seed": seed,
            "metrics": summarize(eps),
            "system": system,
            "score": score_name(system),
            "episode_scores": [primary(e, system) for e in eps],
        }
        times = getattr(actor, "solve_times", None)
        if times:  # an optimising baseline: its cost per control step
            row["solve_time_us"] = {
                "median": 1e6 * float(np.median(times)),
                "max": 1e6 * float(np.max(times)),
            }
        rows.append(row)
    for env in envs.values():
        env.close()
    return rows, series


def _label(spec: str) -> str:
    return spec if is_baseline(spec) else Path(spec).name.replace(".zip", "")


def _score_labels(rows: list[dict[str, Any]]) -> dict[str, str]:
    """Scenario → how its headline score is written (metric and unit), from the rows' systems."""
    out = {}
    for r in rows:
        label = score_label(r["system"]) if score_name(r["system"]) == r["score"] else r["score"]
        out.setdefault(r["scenario"], f"{label} (`{r['score']}`)")
    return out


def results_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table scenario × policy of each scenario's headline score (mean ± std over
    episodes), the score's metric and unit in its own column."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cell = {(r["scenario"], r["policy"]): r["metrics"][r["score"]] for r in rows}
    labels = _score_labels(rows)
    lines = [
        f"Headline score of each scenario's system (mean ± std over {rows[0]['episodes']} held-out "
        f"episodes from seed {rows[0]['seed']}; lower is better); `[1]`: the output errors over "
        "their tracking scales",
        "",
        "| scenario | score [unit] | " + " | ".join(policies) + " |",
        "|---" * (len(policies) + 2) + "|",
    ]
    for s in scenarios:
        vals = [labels[s]]
        best = min(cell[(s, p)]["mean"] for p in policies if (s, p) in cell)
        for p in policies:
            m = cell.get((s, p))
            if m is None:
                vals.append("—")
                continue
            spread = m["std"] > 1e-6 * abs(m["mean"])
            txt = f"{m['mean']:.3g} ± {m['std']:.2g}" if spread else f"{m['mean']:.3g}"
            vals.append(f"**{txt}**" if m["mean"] == best else txt)
        lines.append(f"| {s} | " + " | ".join(vals) + " |")
    solve = [(r["scenario"], r["solve_time_us"]) for r in rows if "solve_time_us" in r]
    text = "\n".join(lines) + "\n\n" + force_table(rows)
    relative = relative_table(rows)
    if relative:
        text += "\n" + relative
    against = mpc_table(rows)
    if against:
        text += "\n" + against
    if solve:
        text += (
            "\nMPC solve time per control step [µs] (median / max): "
            + ", ".join(f"{s} {t['median']:.0f} / {t['max']:.0f}" for s, t in solve)
            + "\n"
        )
    return text


def relative_scores(rows: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per policy, its primary score over the controller's on the same held-out episode, as an
    array (episodes, scenarios), over the scenarios where both ran (1 = as good as the
    controller, below 1 better)."""
    ctc = {r["scenario"]: r["episode_scores"] for r in rows if r["policy"] == "ctc" and "episode_scores" in r}
    out: dict[str, np.ndarray] = {}
    for p in dict.fromkeys(r["policy"] for r in rows):
        if p in ("ctc", "zero"):
            continue
        cols = [
            np.asarray(r["episode_scores"]) / np.maximum(np.asarray(ctc[r["scenario"]]), 1e-12)
            for r in rows
            if r["policy"] == p and r["scenario"] in ctc and "episode_scores" in r
        ]
        if cols and len({c.size for c in cols}) == 1:
            out[p] = np.stack(cols, axis=1)
    return out


def relative_table(rows: list[dict[str, Any]], reps: int = 5000) -> str:
    """Markdown table: each policy's score relative to the controller's on the same episodes —
    the IQM over scenarios × episodes with its stratified-bootstrap 95 % CI (rliable, when
    installed), the mean, the worst case (max over every episode) and where it is, and the number
    of scenarios where it is worse than the controller on average."""
    rel = relative_scores(rows)
    if not rel:
        return ""
    scen = [r["scenario"] for r in rows if r["policy"] == "ctc" and "episode_scores" in r]
    try:
        from .aggregate import iqm_with_ci

        est = iqm_with_ci(rel, reps=reps, seed=0)
    except ImportError:  # rliable is in the sweep extra
        from scipy.stats import trim_mean

        est = {k: (float(trim_mean(v.reshape(-1), 0.25)), float("nan"), float("nan")) for k, v in rel.items()}
    lines = [
        "Score relative to the controller on the same held-out episodes (RMS error / ctc's; below 1 "
        "is better): IQM over scenarios × episodes [95 % CI], mean, worst episode, scenarios worse "
        "than ctc on average",
        "",
        "| policy | IQM [CI] | mean | worst (scenario) | worse than ctc |",
        "|---|---|---|---|---|",
    ]
    for p, v in rel.items():
        names = [r["scenario"] for r in rows if r["policy"] == p and r["scenario"] in scen]
        worst = np.unravel_index(int(np.argmax(v)), v.shape)
        iqm, lo, hi = est[p]
        ci = f" [{lo:.3g}, {hi:.3g}]" if np.isfinite(lo) else ""
        worse = [n for j, n in enumerate(names) if v[:, j].mean() > 1.0]
        lines.append(
            f"| {p} | {iqm:.3g}{ci} | {v.mean():.3g} | {v[worst]:.3g} ({names[worst[1]]}) | "
            f"{len(worse)} of {len(names)}{': ' + ', '.join(worse) if worse else ''} |"
        )
    return "\n".join(lines) + "\n"


def mpc_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table: for each agent (every policy that is not a baseline), the
    scenarios where MPC's mean headline score is lower than the agent's, with the agent's score
    over MPC's (how much MPC beats it by), of the scenarios where both ran."""
    score = {(r["scenario"], r["policy"]): r["metrics"][r["score"]]["mean"] for r in rows}
    agents = [p for p in dict.fromkeys(r["policy"] for r in rows) if not is_baseline(p)]
    lines = []
    for p in agents:
        both = [s for (s, q) in score if q == p and (s, "mpc") in score]
        if not both:
            continue
        beaten = [(s, score[(s, p)] / max(score[(s, "mpc")], 1e-300)) for s in both]
        beaten = [(s, f) for s, f in beaten if f > 1.0]
        where = ", ".join(f"{s} ({f:.3g}×)" for s, f in sorted(beaten, key=lambda sf: -sf[1]))
        lines.append(f"| {p} | {len(beaten)} of {len(both)}{': ' + where if where else ''} |")
    if not lines:
        return ""
    head = [
        "Where MPC beats each agent: the scenarios where MPC's mean score is lower, with the "
        "agent's score over MPC's",
        "",
        "| agent | MPC better on |",
        "|---|---|",
    ]
    return "\n".join(head + lines) + "\n"


def force_table(rows: list[dict[str, Any]]) -> str:
    """Markdown table scenario × policy of the peak applied force and its largest deviation from
    the analytical force, each the worst over episodes: a force spike shows here even where the
    RMS output error looks fine."""
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cell = {(r["scenario"], r["policy"]): r["metrics"] for r in rows}
    lines = [
        "Peak input max |F_applied| / largest deviation max |F_applied − F_ref| (worst of the "
        "episodes; F_ref is the analytical input of the simulated plant; norms over the inputs, in "
        "their units: N, or N m for a torque)",
        "",
        "| scenario | " + " | ".join(policies) + " |",
        "|---" * (len(policies) + 1) + "|",
    ]
    for s in scenarios:
        vals = []
        for p in policies:
            m = cell.get((s, p))
            if m is None:
                vals.append("—")
                continue
            vals.append(f"{m['max_force_N']['max']:.3g} / {m['max_force_error_N']['max']:.3g}")
        lines.append(f"| {s} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


def _plot_scenario(scen: str, series: dict[str, dict[str, np.ndarray]], path: Path, system: str) -> None:
    """The first output's error and the first input of each policy over the first episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sys_ = get_system(system)
    out = sys_.outputs[0]
    unit, factor = display_unit(out.unit)
    model = sys_.model
    u0 = model.input_names[0]
    fig, (ax_err, ax_in) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for i, (label, s) in enumerate(series.items()):
        ax_err.plot(s["t"], factor * s["output_error"], color=f"C{i}", lw=1.2, label=label)
        ax_in.plot(s["t"], s["force"], color=f"C{i}", lw=1.0, label=f"{label}: {u0} applied")
    first = next(iter(series.values()))
    ax_in.plot(first["t"], first["force_ref"], "k--", lw=1.4, label=f"{u0} (analytical)")
    scaled = [s for label, s in series.items() if label != "zero"]  # "zero" drifts far off
    if scaled:
        err = np.concatenate([factor * s["output_error"] for s in scaled])
        pad = 0.1 * (err.max() - err.min()) + 1e-6
        ax_err.set_ylim(err.min() - pad, err.max() + pad)
    ax_err.set_ylabel(f"{out.label} − {out.label}d [{unit}]")
    ax_in.set_ylabel(f"{u0} [{model.input_units[0]}]")
    ax_in.set_xlabel("t [s]")
    ax_err.set_title(
        f"scenario {scen}: {out.meaning or out.label} error and input (first held-out episode; "
        "the error axis is scaled to the policies other than 'zero')"
    )
    for ax in (ax_err, ax_in):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8, ncol=2)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _plot_summary(rows: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    cell = {(r["scenario"], r["policy"]): r["metrics"][r["score"]] for r in rows}
    units = {r["scenario"]: metric_unit(r["score"]) for r in rows}
    fig, ax = plt.subplots(figsize=(max(8, 1.2 * len(scenarios)), 4.5))
    width = 0.8 / len(policies)
    x = np.arange(len(scenarios))
    for j, p in enumerate(policies):
        means = [cell.get((s, p), {"mean": np.nan})["mean"] for s in scenarios]
        stds = [cell.get((s, p), {"std": 0.0})["std"] for s in scenarios]
        ax.bar(x + (j - (len(policies) - 1) / 2) * width, means, width, yerr=stds, label=p)
    ax.set_yscale("log")
    ax.set_xticks(x, [f"{s} [{units[s]}]" for s in scenarios], rotation=20)
    ax.set_ylabel("headline score, in each scenario's unit (log)")
    ax.set_title("headline score by scenario and policy (lower is better)")
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _csv(text: str) -> list[str]:
    return [s.strip() for s in text.split(",") if s.strip()]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.evaluate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--scenarios",
        type=_csv,
        help="comma-separated bundled scenarios or YAML files of your own (default: every bundled one)",
    )
    parser.add_argument(
        "--policies",
        type=_csv,
        help="comma-separated: zero, ctc, ctc+kf, ctc+kfd, lqr, mpc, or model paths (default: those "
        "six and every shipped agent)",
    )
    parser.add_argument("--episodes", type=int, default=3, help="episodes per cell (default 3)")
    parser.add_argument(
        "--seed",
        type=int,
        default=HELD_OUT_SEED,
        help=f"first episode seed (default {HELD_OUT_SEED}, held out)",
    )
    parser.add_argument("--out", default="results/evaluate", help="output folder")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument(
        "--jobs",
        type=int,
        default=1,
        help=f"worker processes, one scenario each at a time (1-{MAX_JOBS}; default 1: this process)",
    )
    add_import_option(parser)
    parser.add_argument(
        "--every-episode",
        action="store_true",
        help="run every seed even where the scenario is deterministic (default: once, counted per seed)",
    )
    args = parser.parse_args(argv)
    try:
        import_systems(args.imports)
        if not 1 <= args.jobs <= MAX_JOBS:
            raise UsageError(f"--jobs must be in [1, {MAX_JOBS}]; got {args.jobs}")
        if not 1 <= args.episodes <= MAX_EPISODES:
            raise UsageError(f"--episodes must be in [1, {MAX_EPISODES}]; got {args.episodes}")
        scenarios = args.scenarios or scenario_names()
        for s in scenarios:
            load_scenario(s)
        policies = args.policies or (["zero", "ctc", "ctc+kf", "ctc+kfd", "lqr", "mpc"] + shipped_agents())
        t0 = time.perf_counter()
        rows = evaluate(
            scenarios,
            policies,
            args.episodes,
            args.seed,
            Path(args.out),
            progress=not args.no_progress,
            every_episode=args.every_episode,
            jobs=args.jobs,
            imports=tuple(args.imports),
        )
    except UsageError as exc:
        print(f"evaluate: error: {exc}", file=sys.stderr)
        return 2
    print(results_table(rows))
    print(
        f"wrote {args.out}/results.json, results.md and {len(scenarios) + 1} PNGs "
        f"in {time.perf_counter() - t0:.1f} s"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
