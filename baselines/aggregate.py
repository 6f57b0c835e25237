"""Multi-seed statistics of a sweep, the way RL results should be reported (Agarwal et al.,
2021, "Deep RL at the edge of the statistical precipice"), computed with ``rliable``.

Per scenario × algorithm × hyper-parameter variant: the interquartile mean (IQM, the 25 %
trimmed mean) of the headline score (``ctc_gym.scoring.score_name`` of the scenario's system)
across training seeds with a 95 % stratified-bootstrap
confidence interval, plus performance profiles (the fraction of runs whose score is at most τ:
our scores are errors, lower is better). Across scenarios: the same statistics on the score
normalised by the paper's controller on the same held-out episodes (agent / ctc, < 1 = better
than the controller), stratified by scenario.

Needs the ``sweep`` extra (``pip install -e ".[sweep]"``); nothing in ``ctc_gym`` imports this.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ctc_gym._io import atomic_path
from ctc_gym.models import DEFAULT_SYSTEM
from ctc_gym.scoring import metric_unit, score_name

#: Bootstrap replications of the IQM's confidence interval and of the performance profiles.
IQM_REPS = 20_000
PROFILE_REPS = 2_000


def iqm_with_ci(
    scores: dict[str, np.ndarray], reps: int = IQM_REPS, seed: int = 0, confidence: float = 0.95
) -> dict[str, tuple[float, float, float]]:
    """IQM and its stratified-bootstrap CI for each key.

    Args:
        scores: key → array (num_runs, num_tasks) of scores (runs are resampled within each task).
        reps: bootstrap replications.
        seed: seed of the bootstrap's random state (the result is reproducible).
        confidence: coverage of the interval.

    Returns:
        key → (iqm, ci_low, ci_high).
    """
    from rliable import library as rly
    from rliable import metrics

    _check_scores(scores)
    # rliable's StratifiedBootstrap draws its indices from numpy's *global* generator whatever
    # random_state says, so the seed is set there (and the caller's global state restored).
    with _global_seed(seed), warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)  # arch deprecates RandomState
        point, ci = rly.get_interval_estimates(
            {k: np.asarray(v, dtype=np.float64) for k, v in scores.items()},
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            confidence_interval_size=confidence,
            random_state=np.random.RandomState(seed),
        )
    return {k: (float(point[k][0]), float(ci[k][0, 0]), float(ci[k][1, 0])) for k in scores}


def at_most_profile(scores: np.ndarray, taus: np.ndarray) -> np.ndarray:
    """Fraction of all runs × tasks with score ≤ τ, for each τ (lower-is-better profile)."""
    scores = np.asarray(scores, dtype=np.float64).reshape(-1)
    return np.array([np.mean(scores <= t) for t in taus])


def profiles(
    scores: dict[str, np.ndarray], taus: np.ndarray, reps: int = PROFILE_REPS, seed: int = 0
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable performance profiles (score ≤ τ) with stratified-bootstrap 95 % bands."""
    from rliable import library as rly

    _check_scores(scores)
    with _global_seed(seed):  # the bootstrap draws from numpy's global generator (see above)
        return rly.create_performance_profile(
            {k: np.asarray(v, dtype=np.float64) for k, v in scores.items()},
            taus,
            custom_profile_func=at_most_profile,
            reps=reps,
        )


@contextlib.contextmanager
def _global_seed(seed: int):
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def _check_scores(scores: dict[str, np.ndarray]) -> None:
    if not scores:
        raise ValueError("scores: nothing to aggregate")
    for key, val in scores.items():
        arr = np.asarray(val)
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"scores[{key!r}]: need a (num_runs, num_tasks) array; got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"scores[{key!r}]: all scores must be finite")


def trial_score(trial: dict[str, Any]) -> str:
    """The name of a trial's headline metric: its ``score`` (the held-out evaluation's), or, in a
    record written before trials named it, the default system's headline."""
    return trial.get("score") or score_name(DEFAULT_SYSTEM)


def group_label(row: dict[str, Any]) -> str:
    return row["algo"] + (f" [{row['variant']}]" if row.get("variant") else "")


def summarize_trials(
    trials: Sequence[dict[str, Any]], reference: dict[str, float], reps: int = IQM_REPS, seed: int = 0
) -> dict[str, Any]:
    """The sweep's summary from its finished trials.

    Args:
        trials: records with ``scenario``, ``algo``, ``variant`` (hyper-parameter label, "" if
            none), ``seed``, ``metrics`` (held-out metric means, the names of
            ``baselines.evaluate``), ``score`` (the name of the headline metric among them; see
            :func:`trial_score`) and ``best_validation_score``.
        reference: scenario → the paper controller's headline score on the same held-out episodes.

    Returns:
        ``{"metric", "rows": [...], "normalized": [...]}``; each row one scenario × algorithm ×
        variant with its metric and unit, seeds, scores, IQM, CI, median, mean, the controller's
        score and the seed that validation selects (``selected_seed``: lowest
        ``best_validation_score``; the held-out score never chooses). ``metric``: the rows'
        metric, or ``"per scenario"`` when the scenarios' systems score differently.
    """
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for t in trials:
        groups.setdefault((t["scenario"], t["algo"], t.get("variant", "")), []).append(t)
    rows = []
    for (scen, algo, variant), ts in groups.items():
        ts = sorted(ts, key=lambda t: t["seed"])
        names = {trial_score(t) for t in ts}
        if len(names) != 1:
            raise ValueError(f"{scen}: the trials are scored by different metrics {sorted(names)}")
        (metric,) = names
        sc = np.array([t["metrics"][metric] for t in ts])
        est = iqm_with_ci({"x": sc[:, None]}, reps=reps, seed=seed)["x"]
        # the lowest validation score; a trial that never validated (None) comes last
        pick = min(
            ts, key=lambda t: (t.get("best_validation_score") is None, t.get("best_validation_score") or 0.0)
        )
        ref = reference.get(scen)
        rows.append(
            {
                "scenario": scen,
                "algo": algo,
                "variant": variant,
                "metric": metric,
                "unit": metric_unit(metric),
                "seeds": [t["seed"] for t in ts],
                "scores": sc.tolist(),
                "iqm": est[0],
                "ci_low": est[1],
                "ci_high": est[2],
                "median": float(np.median(sc)),
                "mean": float(np.mean(sc)),
                "min": float(np.min(sc)),
                "max": float(np.max(sc)),
                "ctc": ref,
                "selected_seed": pick["seed"],
                "selected_score": pick["metrics"][metric],
                "selected_trial": pick.get("name"),
            }
        )
    rows.sort(key=lambda r: (r["scenario"], r["algo"], r["variant"]))
    metrics = {r["metric"] for r in rows}
    metric = metrics.pop() if len(metrics) == 1 else "per scenario"
    return {"metric": metric, "rows": rows, "normalized": _normalized(rows, reference, reps, seed)}


def _normalized(
    rows: list[dict[str, Any]], reference: dict[str, float], reps: int, seed: int
) -> list[dict[str, Any]]:
    """Across scenarios, per algorithm × variant: IQM of agent / ctc with runs resampled within
    scenarios. Only scenarios with the group's full seed count enter (rliable needs a matrix)."""
    out = []
    labels = dict.fromkeys((r["algo"], r["variant"]) for r in rows)
    for algo, variant in labels:
        mine = [r for r in rows if (r["algo"], r["variant"]) == (algo, variant) and r["ctc"]]
        if not mine:
            continue
        n = max(len(r["scores"]) for r in mine)
        full = [r for r in mine if len(r["scores"]) == n]
        mat = np.array([np.array(r["scores"]) / r["ctc"] for r in full]).T  # (runs, tasks)
        est = iqm_with_ci({"x": mat}, reps=reps, seed=seed)["x"]
        out.append(
            {
                "algo": algo,
                "variant": variant,
                "scenarios": [r["scenario"] for r in full],
                "runs_per_scenario": n,
                "iqm": est[0],
                "ci_low": est[1],
                "ci_high": est[2],
                "fraction_better_than_ctc": float(np.mean(mat < 1.0)),
            }
        )
    return out


def summary_markdown(summary: dict[str, Any], title: str) -> str:
    """The summary as Markdown tables (one row per scenario × algorithm × variant)."""
    lines = [
        f"# {title}",
        "",
        "Held-out headline score of each scenario's system (its metric and unit in the `score` "
        "column; lower is better): interquartile mean across training seeds with its 95 % "
        "stratified-bootstrap confidence interval (rliable). `ctc` is the paper's controller on "
        "the same held-out episodes; the selected seed is the one with the best *validation* score.",
        "",
        "| scenario | score [unit] | algorithm | seeds | IQM | 95 % CI | median | min – max | ctc "
        "| selected seed (its score) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    base = summary.get("baselines") or {}
    done: set[str] = set()
    rows = summary["rows"]
    for i, r in enumerate(rows):
        ctc = f"{r['ctc']:.3g}" if r["ctc"] else "—"
        score = f"`{r.get('metric', summary['metric'])}` [{r.get('unit', metric_unit(summary['metric']))}]"
        lines.append(
            f"| {r['scenario']} | {score} | {group_label(r)} | {len(r['seeds'])} | {r['iqm']:.3g} | "
            f"[{r['ci_low']:.3g}, {r['ci_high']:.3g}] | {r['median']:.3g} | "
            f"{r['min']:.3g} – {r['max']:.3g} | {ctc} | {r['selected_seed']} ({r['selected_score']:.3g}) |"
        )
        last = i + 1 == len(rows) or rows[i + 1]["scenario"] != r["scenario"]
        if last and r["scenario"] not in done:  # the baselines of the scenario, as rows
            done.add(r["scenario"])
            mpc = base.get("mpc", {}).get(r["scenario"])
            if mpc is not None:
                lines.append(
                    f"| {r['scenario']} | {score} | MPC (baseline) | — | {mpc:.3g} | — | — | — | {ctc} | — |"
                )
            lim = base.get("limit", {}).get(r["scenario"])
            if lim is not None:
                val = f"{lim[0]:.3g}" if abs(lim[1] - lim[0]) < 1e-9 else f"{lim[0]:.3g} – {lim[1]:.3g}"
                label = "physical limit (open-loop optimum)"
                lines.append(f"| {r['scenario']} | {score} | {label} | — | {val} | — | — | — | {ctc} | — |")
    picks = [r for r in summary["rows"] if r.get("selected_trial")]
    if picks:
        lines += ["", "Ship the selected seed of a row (its folder under DIR/trials/):", "", "```bash"]
        lines += [
            f"python -m baselines.ship DIR/trials/{r['selected_trial']} --as {r['scenario']}" for r in picks
        ]
        lines += ["```"]
    if summary["normalized"]:
        lines += [
            "",
            "Across scenarios: score / ctc score (< 1 = better than the paper's controller), IQM over "
            "all runs × scenarios, runs resampled within each scenario.",
            "",
            "| algorithm | scenarios | runs each | IQM | 95 % CI | runs better than ctc |",
            "|---|---|---|---|---|---|",
        ]
        for r in summary["normalized"]:
            lines.append(
                f"| {group_label(r)} | {', '.join(r['scenarios'])} | {r['runs_per_scenario']} | "
                f"{r['iqm']:.3g} | [{r['ci_low']:.3g}, {r['ci_high']:.3g}] | "
                f"{100 * r['fraction_better_than_ctc']:.0f} % |"
            )
    return "\n".join(lines) + "\n"


def plot_profiles(summary: dict[str, Any], out: Path, seed: int = 0) -> list[Path]:
    """performance_profiles.png (one panel per scenario, τ in the unit of its headline score, the
    controller's score as a dashed line) and, when there are scenarios to pool,
    performance_profile_normalized.png."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    rows = summary["rows"]
    scenarios = list(dict.fromkeys(r["scenario"] for r in rows))
    written = []
    ncol = min(3, len(scenarios))
    nrow = -(-len(scenarios) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(5 * ncol, 3.6 * nrow), squeeze=False)
    for ax, scen in zip(axes.flat, scenarios):
        mine = [r for r in rows if r["scenario"] == scen]
        allv = np.concatenate([r["scores"] for r in mine] + ([[mine[0]["ctc"]]] if mine[0]["ctc"] else []))
        taus = np.geomspace(0.7 * allv.min(), 1.4 * allv.max(), 60)
        prof, cis = profiles({group_label(r): np.array(r["scores"])[:, None] for r in mine}, taus, seed=seed)
        plot_utils.plot_performance_profiles(
            prof,
            taus,
            performance_profile_cis=cis,
            ax=ax,
            xlabel=rf"{mine[0].get('metric', summary['metric'])} $\tau$ [{mine[0].get('unit', '')}]",
            ylabel=r"runs with error $\leq \tau$",
        )
        if mine[0]["ctc"]:
            ax.axvline(mine[0]["ctc"], color="k", ls="--", lw=1, label="ctc")
        ax.set_xscale("log")
        ax.set_title(f"{scen} ({len(mine[0]['scores'])} seeds)", fontsize=10)
        ax.legend(fontsize=8, loc="lower right")
    for ax in list(axes.flat)[len(scenarios) :]:
        ax.set_visible(False)
    fig.tight_layout()
    path = out / "performance_profiles.png"
    _save(fig, path)
    written.append(path)
    norm = summary["normalized"]
    if norm:
        fig, ax = plt.subplots(figsize=(7, 4))
        mats = {}
        for g in norm:
            sel = [
                r
                for r in rows
                if (r["algo"], r["variant"]) == (g["algo"], g["variant"]) and r["scenario"] in g["scenarios"]
            ]
            mats[group_label(g)] = np.array([np.array(r["scores"]) / r["ctc"] for r in sel]).T
        allv = np.concatenate([m.reshape(-1) for m in mats.values()] + [np.array([1.0])])
        taus = np.geomspace(0.7 * allv.min(), 1.4 * allv.max(), 80)
        prof, cis = profiles(mats, taus, seed=seed)
        plot_utils.plot_performance_profiles(
            prof,
            taus,
            performance_profile_cis=cis,
            ax=ax,
            xlabel=r"error / ctc error $\tau$",
            ylabel=r"runs with ratio $\leq \tau$",
        )
        ax.axvline(1.0, color="k", ls="--", lw=1, label="= ctc")
        ax.set_xscale("log")
        ax.set_title("all scenarios, normalised by the paper's controller", fontsize=10)
        ax.legend(fontsize=8, loc="lower right")
        fig.tight_layout()
        path = out / "performance_profile_normalized.png"
        _save(fig, path)
        written.append(path)
    return written


def _save(fig, path: Path) -> None:
    import matplotlib.pyplot as plt

    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)
