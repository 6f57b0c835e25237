"""Multi-seed sweeps of residual agents on Ray Tune.

    python -m baselines.sweep --config configs/sweeps/<name>.yaml --out DIR
                              [--address ADDRESS] [--resume] [--max-concurrent N] [--summarize]

The YAML names the grid (algorithms × scenarios × seeds × hyper-parameter values or search
spaces), the timesteps per trial, the held-out evaluation and the resources per trial; see
configs/sweeps/shipped.yaml for every field. Each trial is exactly a ``baselines.train_residual``
run (the same ``_Trainer``, with the sweep's ``--hp``/``--env-kwargs``) followed by a held-out
``baselines.evaluate`` of its best model; it reports the validation score to Tune as it trains.

Without ``--address`` a local Ray is started on this machine's cores; with it, the sweep joins
that cluster and ships the project to the workers in Ray's runtime environment (``working_dir``).
Trials checkpoint into Tune (the SB3 model, the normalisation statistics, the step count and the
run's records) every ``checkpoint_freq`` steps; a trial that fails is retried from its last
checkpoint (``max_failures``); an interrupted sweep (Ctrl-C, a lost driver) continues with
``--resume`` and keeps every finished trial.

Writes DIR/tune/ (Tune's experiment), DIR/trials/<trial>/ (each finished trial's best model and
records, shippable with ``python -m baselines.ship``), DIR/trials.json, DIR/reference.json (the
paper's controller on the same held-out episodes), DIR/summary.json, DIR/summary.md and the
performance-profile PNGs, all atomically; ``--summarize`` rewrites these from the finished
trials without running anything. Needs the ``sweep`` extra: ``pip install -e ".[sweep]"``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import yaml

from ctc_gym._io import atomic_write_text
from ctc_gym.scoring import PRIMARY

from .common import HELD_OUT_SEED, ROOT, UsageError, load_scenario
from .ship import FILES as SHIP_FILES
from .train_residual import _RUN_KEYS, _SB3_KEYS, ALGOS, VALIDATION_SEED, latest_checkpoint, read_best

_TOP_KEYS = {
    "name",
    "description",
    "algos",
    "scenarios",
    "seeds",
    "timesteps",
    "hyperparams",
    "env_kwargs",
    "num_samples",
    "evaluation",
    "resources",
    "max_concurrent_trials",
    "max_failures",
    "checkpoints_to_keep",
    "bootstrap",
    "inject_failure",
}
_SPACES = ("grid", "choice", "uniform", "loguniform", "randint")
#: Environment arguments a sweep may vary: they change the agent's task but not the reference
#: controller's episode, so the ctc score of the bare scenario stays the right yardstick.
_AGENT_ENV_KWARGS = {"residual_scale", "reward_weights", "preview_steps", "preview_dt"}
#: Ray's runtime environment ships the project without what trials do not need.
_EXCLUDES = [".git/", "runs/", "results/", "docs/", "baselines/models/", "**/__pycache__/", "*.png"]


# --------------------------------------------------------------------------------------------
# the sweep's YAML


def _err(field: str, msg: str) -> UsageError:
    return UsageError(f"sweep config: {field}: {msg}")


def load_sweep(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a sweep YAML; returns it with defaults filled in."""
    path = Path(path)
    if not path.is_file():
        raise UsageError(f"sweep config not found: {path}")
    with open(path, encoding="utf-8") as fh:
        try:
            raw = yaml.safe_load(fh) or {}
        except yaml.YAMLError as exc:
            raise UsageError(f"sweep config {path}: not YAML: {exc}") from None
    if not isinstance(raw, dict):
        raise UsageError(f"sweep config {path}: must be a mapping")
    unknown = sorted(set(raw) - _TOP_KEYS)
    if unknown:
        raise _err(", ".join(unknown), f"unknown key(s); allowed: {', '.join(sorted(_TOP_KEYS))}")
    spec: dict[str, Any] = {
        "name": str(raw.get("name", path.stem)),
        "description": raw.get("description", ""),
    }

    algos = raw.get("algos", ["ppo"])
    if not isinstance(algos, list) or not algos or any(a not in ALGOS for a in algos):
        raise _err("algos", f"a non-empty list of {', '.join(ALGOS)}; got {algos!r}")
    spec["algos"] = list(dict.fromkeys(algos))

    scen = raw.get("scenarios")
    if not isinstance(scen, list) or not scen:
        raise _err("scenarios", "a non-empty list of scenario names (ctc_gym/configs/scenarios/)")
    for s in scen:
        try:
            load_scenario(str(s))
        except UsageError as exc:
            raise _err("scenarios", str(exc)) from None
    spec["scenarios"] = [str(s) for s in dict.fromkeys(scen)]

    seeds = raw.get("seeds", [0])
    if isinstance(seeds, int) and not isinstance(seeds, bool):
        seeds = list(range(seeds))
    top = VALIDATION_SEED // 1000 - 1
    if (
        not isinstance(seeds, list)
        or not seeds
        or any(not isinstance(k, int) or isinstance(k, bool) or not 0 <= k <= top for k in seeds)
    ):
        raise _err("seeds", f"a count or a list of training seeds in [0, {top}]; got {seeds!r}")
    if len(set(seeds)) != len(seeds):
        raise _err("seeds", f"repeated seeds in {seeds!r}")
    spec["seeds"] = list(seeds)

    steps = raw.get("timesteps", 300_000)
    if not isinstance(steps, dict):
        steps = {"default": steps}
    for key, val in steps.items():
        if key != "default" and key not in spec["scenarios"]:
            raise _err(f"timesteps.{key}", f"not a scenario of this sweep ({', '.join(spec['scenarios'])})")
        if not isinstance(val, int) or isinstance(val, bool) or val <= 0:
            raise _err(f"timesteps.{key}", f"a positive integer; got {val!r}")
    missing = [s for s in spec["scenarios"] if s not in steps and "default" not in steps]
    if missing:
        raise _err("timesteps", f"no value for {', '.join(missing)} and no 'default'")
    spec["timesteps"] = {s: int(steps.get(s, steps.get("default"))) for s in spec["scenarios"]}

    hp = raw.get("hyperparams") or {}
    if not isinstance(hp, dict):
        raise _err("hyperparams", "a mapping of hyper-parameter names to values or search spaces")
    allowed = set.intersection(*(_SB3_KEYS[a] | _RUN_KEYS for a in spec["algos"])) - {"env_kwargs"}
    for key, val in hp.items():
        if key not in allowed:
            raise _err(
                f"hyperparams.{key}",
                f"unknown for {', '.join(spec['algos'])}; allowed: {', '.join(sorted(allowed))}",
            )
        _check_space(f"hyperparams.{key}", val)
    spec["hyperparams"] = hp
    env_kwargs = raw.get("env_kwargs") or {}
    if not isinstance(env_kwargs, dict):
        raise _err("env_kwargs", "a mapping of environment arguments to values or search spaces")
    for key, val in env_kwargs.items():
        if key not in _AGENT_ENV_KWARGS:  # the controller's reference runs on the bare scenario
            raise _err(
                f"env_kwargs.{key}",
                "only arguments that leave the controller's episode unchanged may be swept: "
                + ", ".join(sorted(_AGENT_ENV_KWARGS))
                + " (make a scenario for anything else)",
            )
        _check_space(f"env_kwargs.{key}", val)
    spec["env_kwargs"] = env_kwargs

    spec["num_samples"] = _int(raw, "num_samples", 1, 1)
    drawn = [v for v in list(hp.values()) + list(env_kwargs.values()) if _space(v)[0] not in (None, "grid")]
    if spec["num_samples"] > 1 and not drawn:
        raise _err(
            "num_samples", "> 1 repeats identical trials unless a value is drawn (choice, uniform, ...)"
        )
    ev = raw.get("evaluation") or {}
    if not isinstance(ev, dict) or set(ev) - {"seed", "episodes"}:
        raise _err("evaluation", f"a mapping with 'seed' and 'episodes'; got {ev!r}")
    spec["evaluation"] = {"seed": _int(ev, "seed", HELD_OUT_SEED, HELD_OUT_SEED, "evaluation.seed")}
    spec["evaluation"]["episodes"] = _int(ev, "episodes", 3, 1, "evaluation.episodes")
    res = raw.get("resources") or {"cpu": 1}
    if not isinstance(res, dict) or set(res) - {"cpu", "gpu"}:
        raise _err("resources", f"a mapping with 'cpu' (and 'gpu'); got {res!r}")
    for key, val in res.items():
        if not isinstance(val, (int, float)) or isinstance(val, bool) or val < 0:
            raise _err(f"resources.{key}", f"a number >= 0; got {val!r}")
    spec["resources"] = {"cpu": float(res.get("cpu", 1)), "gpu": float(res.get("gpu", 0))}
    spec["max_concurrent_trials"] = _int(raw, "max_concurrent_trials", 0, 0)  # 0: as many as fit
    spec["max_failures"] = _int(raw, "max_failures", 2, 0)
    spec["checkpoints_to_keep"] = _int(raw, "checkpoints_to_keep", 2, 1)
    boot = raw.get("bootstrap") or {}
    if not isinstance(boot, dict) or set(boot) - {"reps", "seed"}:
        raise _err("bootstrap", f"a mapping with 'reps' and 'seed'; got {boot!r}")
    spec["bootstrap"] = {"reps": _int(boot, "reps", 20_000, 100, "bootstrap.reps")}
    spec["bootstrap"]["seed"] = _int(boot, "seed", 0, 0, "bootstrap.seed")
    inject = raw.get("inject_failure", False)
    if not isinstance(inject, bool):
        raise _err("inject_failure", f"true or false (tests only); got {inject!r}")
    spec["inject_failure"] = inject
    return spec


def _int(d: dict, key: str, default: int, lo: int, field: str | None = None) -> int:
    val = d.get(key, default)
    if not isinstance(val, int) or isinstance(val, bool) or val < lo:
        raise _err(field or key, f"an integer >= {lo}; got {val!r}")
    return val


def _space(val: Any) -> tuple[str | None, Any]:
    """(kind, argument) of a search space such as ``{loguniform: [1e-4, 1e-3]}``; (None, val)
    for a plain value."""
    if isinstance(val, dict) and len(val) == 1 and next(iter(val)) in _SPACES:
        return next(iter(val.items()))
    return None, val


def _check_space(field: str, val: Any) -> None:
    kind, arg = _space(val)
    if kind is not None:
        if kind in ("grid", "choice"):
            if not isinstance(arg, list) or not arg:
                raise _err(field, f"{kind}: a non-empty list; got {arg!r}")
        elif not (isinstance(arg, list) and len(arg) == 2 and all(isinstance(x, (int, float)) for x in arg)):
            raise _err(field, f"{kind}: [low, high]; got {arg!r}")
        elif not arg[0] < arg[1] or (kind == "loguniform" and arg[0] <= 0):
            raise _err(
                field, f"{kind}: need 0 < low < high for loguniform, low < high otherwise; got {arg!r}"
            )


def _to_tune(val: Any) -> Any:
    from ray import tune

    kind, arg = _space(val)
    if kind is not None:
        return {
            "grid": tune.grid_search,
            "choice": tune.choice,
            "uniform": lambda a: tune.uniform(*a),
            "loguniform": lambda a: tune.loguniform(*a),
            "randint": lambda a: tune.randint(*a),
        }[kind](arg)
    return val


def param_space(spec: dict[str, Any]) -> dict[str, Any]:
    """Tune's param_space: one grid axis over the (algo, scenario, seed) cells — in the YAML's
    order, scenario by scenario, so a scenario's seeds finish together — crossed with the
    hyper-parameter and env-kwarg spaces."""
    from ray import tune

    cells = [
        {"algo": a, "scenario": s, "seed": k, "timesteps": spec["timesteps"][s]}
        for s in spec["scenarios"]
        for a in spec["algos"]
        for k in spec["seeds"]
    ]
    return {
        "cell": tune.grid_search(cells),
        "hp": {k: _to_tune(v) for k, v in spec["hyperparams"].items()},
        "env_kwargs": {k: _to_tune(v) for k, v in spec["env_kwargs"].items()},
        "evaluation": spec["evaluation"],
        "inject_failure": spec["inject_failure"],
    }


def variant_label(spec: dict[str, Any], config: dict[str, Any]) -> str:
    """The searched hyper-parameters of a trial as ``key=value`` (empty when nothing is searched)."""
    parts = []
    for group in ("hyperparams", "env_kwargs"):
        short = "hp" if group == "hyperparams" else "env_kwargs"
        for key, val in spec[group].items():
            if _space(val)[0] is not None:
                v = config[short][key]
                parts.append(f"{key}={v:.6g}" if isinstance(v, float) else f"{key}={v}")
    return ", ".join(parts)


# --------------------------------------------------------------------------------------------
# one trial (runs in a Ray worker)

#: What a checkpoint carries besides the SB3 checkpoint: everything ``baselines.ship`` copies,
#: plus the trial's final metrics and SB3's log.
_RUN_FILES = SHIP_FILES + ("final.json", "progress.csv")


def _pack(run_dir: Path, dest: Path, steps: int | None) -> None:
    """Copy the run's records (and the checkpoint of ``steps``) into a checkpoint folder."""
    for name in _RUN_FILES:
        if (run_dir / name).is_file():
            shutil.copy2(run_dir / name, dest / name)
    for name in ("evaluate/results.json", "evaluate/results.md"):
        if (run_dir / name).is_file():
            (dest / "evaluate").mkdir(exist_ok=True)
            shutil.copy2(run_dir / name, dest / name)
    if steps is not None:
        (dest / "checkpoints").mkdir()
        for name in (f"model_{steps}.zip", f"vecnormalize_{steps}.pkl", f"replay_buffer_{steps}.pkl"):
            if (run_dir / "checkpoints" / name).is_file():
                shutil.copy2(run_dir / "checkpoints" / name, dest / "checkpoints" / name)


def _latest_steps(run_dir: Path) -> int:
    latest = latest_checkpoint(run_dir / "checkpoints")
    return latest[0] if latest else 0


class InjectedFailureError(RuntimeError):
    """Raised once per trial after its first checkpoint when ``inject_failure: true`` (tests)."""


def run_trial(config: dict[str, Any]) -> None:
    """The Tune trainable: ``train_residual`` (resumed from Tune's checkpoint if there is one),
    then the held-out ``evaluate`` of its best model; every validation and checkpoint is
    reported to Tune, the last report carries the held-out metrics and the final checkpoint."""
    from ray import tune

    import ctc_gym

    from .evaluate import evaluate
    from .train_residual import _Trainer

    cell = config["cell"]
    run_dir = Path(tune.get_context().get_trial_dir()) / "run"
    ckpt = tune.get_checkpoint()
    if run_dir.exists():  # a retry: start from Tune's checkpoint, not from what the failed run left
        shutil.rmtree(run_dir)
    if ckpt is not None:
        with ckpt.as_directory() as d:
            shutil.copytree(d, run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    if (run_dir / "final.json").is_file():  # restarted after its last report: nothing left to do
        with tempfile.TemporaryDirectory() as tmp:
            _pack(run_dir, Path(tmp), None)
            tune.report(
                json.loads((run_dir / "final.json").read_text()),
                checkpoint=tune.Checkpoint.from_directory(tmp),
            )
        return
    # The attempt history travels in the checkpoints (a restored sweep may run in a new folder).
    attempts_file = run_dir / "attempts.txt"
    old = attempts_file.read_text() if attempts_file.is_file() else ""
    attempt = 1 + len(old.splitlines())
    start = f"checkpoint at {_latest_steps(run_dir)} steps" if ckpt is not None else "scratch"
    atomic_write_text(attempts_file, old + f"attempt {attempt} at {time.time():.0f} from {start}\n")

    args = argparse.Namespace(
        algo=cell["algo"],
        scenario=cell["scenario"],
        timesteps=int(cell["timesteps"]),
        seed=int(cell["seed"]),
        out=str(run_dir),
        resume=ckpt is not None,
        env_kwargs=config.get("env_kwargs") or None,
        hp=config.get("hp") or None,
        no_progress=True,
    )
    common = {"attempt": attempt}

    def report(event: dict[str, Any]) -> None:
        metrics = {**common, "timesteps": event["timesteps"]}
        if event["validation_score"] is not None:
            metrics[f"validation_{PRIMARY}"] = event["validation_score"]
        if math.isfinite(event["best_validation_score"]):
            metrics[f"best_validation_{PRIMARY}"] = event["best_validation_score"]
        if event["checkpoint"] is None:
            tune.report(metrics)
            return
        with tempfile.TemporaryDirectory() as tmp:
            _pack(run_dir, Path(tmp), event["checkpoint"])
            tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(tmp))
        for stale in (run_dir / "checkpoints").glob("*_*"):  # Tune keeps its own copies
            if not stale.stem.endswith(f"_{event['checkpoint']}"):
                stale.unlink(missing_ok=True)
        if config.get("inject_failure") and attempt == 1:
            raise InjectedFailureError(f"injected failure after checkpoint {event['checkpoint']}")

    trainer = _Trainer(args, reporter=report)
    t0 = time.perf_counter()
    trainer.run()
    train_s = time.perf_counter() - t0
    ev = config["evaluation"]
    rows = evaluate(
        [cell["scenario"]], [str(run_dir)], ev["episodes"], ev["seed"], run_dir / "evaluate", progress=False
    )
    final = {
        **common,
        "timesteps": trainer.timesteps,
        "resumed_from": trainer.resumed_from,
        "train_seconds": train_s,
        f"best_validation_{PRIMARY}": read_best(run_dir / "eval.csv"),
        "held_out": {name: m["mean"] for name, m in rows[0]["metrics"].items()},  # evaluate's names
        "score": rows[0]["score"],  # the name of the headline metric among them
        "code": str(Path(ctc_gym.__file__).resolve().parents[1]),  # where the worker got the project
    }
    atomic_write_text(run_dir / "final.json", json.dumps(final) + "\n")
    with tempfile.TemporaryDirectory() as tmp:
        _pack(run_dir, Path(tmp), None)
        tune.report(final, checkpoint=tune.Checkpoint.from_directory(tmp))
    shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)  # Tune holds what is kept


# --------------------------------------------------------------------------------------------
# the driver


def _trial_dirname(trial) -> str:
    c = trial.config["cell"]
    return f"{c['algo']}_{c['scenario']}_s{c['seed']}_{trial.trial_id}"


def _init_ray(address: str | None) -> None:
    import ray

    if address:
        ray.init(
            address=address,
            runtime_env={"working_dir": str(ROOT), "excludes": _EXCLUDES},
            log_to_driver=True,
        )
        return
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH", "")) if p)
    ray.init(
        address="local",  # a new Ray of our own, even if another one runs on this machine
        num_cpus=os.cpu_count(),
        include_dashboard=False,
        object_store_memory=200 * 1024 * 1024,
        runtime_env={"env_vars": {"PYTHONPATH": path}},
        log_to_driver=False,
    )


def run_sweep(spec: dict[str, Any], out: Path, address: str | None = None, resume: bool = False) -> int:
    """Run (or resume) the sweep; export finished trials and write the summary. Returns the
    number of trials that did not finish (0 = complete)."""
    import ray
    from ray import tune
    from ray.tune.search.basic_variant import BasicVariantGenerator

    out = out.resolve()
    exp = out / "tune"
    if resume and not tune.Tuner.can_restore(str(exp)):
        raise UsageError(f"--resume: no sweep to resume in {exp}")
    if not resume and exp.exists():
        raise UsageError(f"{exp} exists: pass --resume to continue that sweep, or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    if resume:
        _check_same_spec(spec, out, "--resume")
    atomic_write_text(out / "sweep.yml", yaml.safe_dump(spec, sort_keys=False))
    _init_ray(address)
    trainable = tune.with_resources(run_trial, spec["resources"])
    t0 = time.time()
    try:
        if resume:
            tuner = tune.Tuner.restore(str(exp), trainable, resume_errored=True)
        else:
            tuner = tune.Tuner(
                trainable,
                param_space=param_space(spec),
                tune_config=tune.TuneConfig(
                    # one draw of the random values per sample, shared by all its seeds and cells
                    search_alg=BasicVariantGenerator(constant_grid_search=True, random_state=0),
                    num_samples=spec["num_samples"],
                    max_concurrent_trials=spec["max_concurrent_trials"] or None,
                    trial_dirname_creator=_trial_dirname,
                    trial_name_creator=_trial_dirname,
                ),
                run_config=tune.RunConfig(
                    name="tune",
                    storage_path=str(out),
                    failure_config=tune.FailureConfig(max_failures=spec["max_failures"]),
                    checkpoint_config=tune.CheckpointConfig(num_to_keep=spec["checkpoints_to_keep"]),
                    verbose=1,
                ),
            )
        grid = tuner.fit()
    finally:
        wall = time.time() - t0
        ray.shutdown()
    trials, unfinished = collect(spec, grid, out)
    _append_timing(out, wall, len(trials), spec)
    write_summary(spec, trials, out)
    return unfinished


def _check_same_spec(spec: dict[str, Any], out: Path, flag: str) -> None:
    """Refuse to continue or summarise a sweep with another config than it was started with."""
    path = out / "sweep.yml"
    if not path.is_file():
        return
    before = yaml.safe_load(path.read_text()) or {}
    changed = sorted(k for k in set(spec) | set(before) if spec.get(k) != before.get(k))
    if changed:
        raise UsageError(
            f"{flag}: the config differs from the sweep in {out} (sweep.yml) in {', '.join(changed)}; "
            "use the config it was started with"
        )


def summarize_only(spec: dict[str, Any], out: Path) -> int:
    """Export and summarise the finished trials of the sweep in ``out`` without running any (also
    while the sweep itself is still running elsewhere). Returns the number of unfinished trials."""
    from ray import tune

    exp = out.resolve() / "tune"
    if not tune.Tuner.can_restore(str(exp)):
        raise UsageError(f"--summarize: no sweep in {exp}")
    _check_same_spec(spec, out.resolve(), "--summarize")
    grid = tune.Tuner.restore(str(exp), run_trial).get_results()
    trials, unfinished = collect(spec, grid, out.resolve())
    write_summary(spec, trials, out.resolve())
    return unfinished


def collect(spec: dict[str, Any], grid, out: Path) -> tuple[list[dict[str, Any]], int]:
    """Finished trials as records; their final checkpoints copied to DIR/trials/<name>/."""
    trials, unfinished = [], 0
    for res in grid:
        m = res.metrics or {}
        if not m.get("held_out") or res.checkpoint is None:
            unfinished += 1
            continue
        cell = res.config["cell"]
        name = Path(res.path).name
        dest = out / "trials" / name
        if not (dest / "best_model.zip").is_file():
            tmp = out / "trials" / f".{name}.{os.getpid()}.partial"  # --summarize may run alongside
            if tmp.exists():
                shutil.rmtree(tmp)
            with res.checkpoint.as_directory() as d:
                shutil.copytree(d, tmp)
            try:
                if dest.exists():
                    shutil.rmtree(dest)
                os.replace(tmp, dest)
            except OSError:  # another process exported the same trial just now
                shutil.rmtree(tmp, ignore_errors=True)
        attempts = dest / "attempts.txt"
        trials.append(
            {
                "name": name,
                "algo": cell["algo"],
                "scenario": cell["scenario"],
                "seed": cell["seed"],
                "timesteps": m["timesteps"],
                "variant": variant_label(spec, res.config),
                "config": {"hp": res.config.get("hp", {}), "env_kwargs": res.config.get("env_kwargs", {})},
                "attempts": len(attempts.read_text().splitlines()) if attempts.is_file() else None,
                "resumed_from": m.get("resumed_from", 0),
                "train_seconds": m.get("train_seconds"),
                "trial_seconds": m.get("time_total_s"),
                "best_validation_score": _finite_or_none(m.get(f"best_validation_{PRIMARY}")),
                "metrics": dict(m["held_out"]),
                "score": m.get("score"),
                "model": str(dest),
                "code": m.get("code"),
            }
        )
    trials.sort(key=lambda t: (t["scenario"], t["algo"], t["variant"], t["seed"]))
    return trials, unfinished


def _finite_or_none(x: Any) -> float | None:
    """JSON has no infinity: a trial that never validated has no validation score (None)."""
    return float(x) if x is not None and math.isfinite(x) else None


def reference_scores(spec: dict[str, Any], out: Path) -> dict[str, float]:
    """The paper's controller on the sweep's held-out episodes (cached in DIR/reference.json)."""
    from .evaluate import evaluate

    path = out / "reference.json"
    ev = spec["evaluation"]
    cached = json.loads(path.read_text()) if path.is_file() else {}
    if cached.get("evaluation") != ev or set(cached.get("scores", {})) != set(spec["scenarios"]):
        with tempfile.TemporaryDirectory() as tmp:
            rows = evaluate(spec["scenarios"], ["ctc"], ev["episodes"], ev["seed"], Path(tmp), progress=False)
        cached = {"evaluation": ev, "scores": {r["scenario"]: r["metrics"][r["score"]]["mean"] for r in rows}}
        atomic_write_text(path, json.dumps(cached, indent=2) + "\n")
    return cached["scores"]


def baseline_scores(spec: dict[str, Any], out: Path) -> dict[str, dict[str, Any]]:
    """The non-learning baselines beside the agents (cached in DIR/baselines.json): MPC on the
    same held-out episodes where it applies, and the physical limit (``baselines.limits``: the
    clairvoyant open-loop optimum, as a [low, high] bracket of RMS errors) for the scenarios with
    a fixed force limit and a fixed path."""
    from .common import acts_on
    from .evaluate import evaluate
    from .limits import scenario_limit
    from .mpc import MPCPolicy

    path = out / "baselines.json"
    ev = spec["evaluation"]
    cached = json.loads(path.read_text()) if path.is_file() else {}
    if cached.get("evaluation") == ev and cached.get("scenarios") == list(spec["scenarios"]):
        return cached["scores"]
    scores: dict[str, dict[str, Any]] = {"mpc": {}, "limit": {}}
    mpc_scen = [s for s in spec["scenarios"] if acts_on(MPCPolicy, load_scenario(s))]
    if mpc_scen:
        with tempfile.TemporaryDirectory() as tmp:
            rows = evaluate(mpc_scen, ["mpc"], ev["episodes"], ev["seed"], Path(tmp), progress=False)
        scores["mpc"] = {r["scenario"]: r["metrics"][r["score"]]["mean"] for r in rows}
    for scen in spec["scenarios"]:
        kw = load_scenario(scen)
        fixed = not (kw.get("randomize_trajectory") or kw.get("randomize_plant"))
        if kw.get("force_limit") is not None and fixed and acts_on(MPCPolicy, kw):
            lim = scenario_limit(scen, refine=0)["linear"]
            scores["limit"][scen] = sorted([lim["high"]["rms"], lim["low"]["rms"]])
    atomic_write_text(
        path,
        json.dumps({"evaluation": ev, "scenarios": list(spec["scenarios"]), "scores": scores}, indent=2)
        + "\n",
    )
    return scores


def write_summary(spec: dict[str, Any], trials: list[dict[str, Any]], out: Path) -> dict[str, Any] | None:
    from .aggregate import plot_profiles, summarize_trials, summary_markdown

    atomic_write_text(out / "trials.json", json.dumps(trials, indent=2) + "\n")
    if not trials:
        return None
    ref = reference_scores(spec, out)
    boot = spec["bootstrap"]
    summary = summarize_trials(trials, ref, reps=boot["reps"], seed=boot["seed"])
    summary["sweep"] = spec["name"]
    summary["baselines"] = baseline_scores(spec, out)
    summary["timing"] = (
        json.loads((out / "timing.json").read_text()) if (out / "timing.json").is_file() else []
    )
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=2) + "\n")
    atomic_write_text(out / "summary.md", summary_markdown(summary, f"Sweep `{spec['name']}`"))
    plot_profiles(summary, out, seed=boot["seed"])
    return summary


def _append_timing(out: Path, wall: float, finished: int, spec: dict[str, Any]) -> None:
    """Each driver session's wall time, for trials-per-hour figures (DIR/timing.json)."""
    path = out / "timing.json"
    rows = json.loads(path.read_text()) if path.is_file() else []
    rows.append(
        {
            "wall_seconds": round(wall, 1),
            "finished_trials_total": finished,
            "max_concurrent_trials": spec["max_concurrent_trials"],
            "cpus": os.cpu_count(),
        }
    )
    atomic_write_text(path, json.dumps(rows, indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m baselines.sweep",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--config", required=True, help="a sweep YAML (configs/sweeps/)")
    parser.add_argument("--out", required=True, help="the sweep's folder")
    parser.add_argument("--address", help="an existing Ray cluster (default: start a local Ray)")
    parser.add_argument("--resume", action="store_true", help="continue the sweep in --out")
    parser.add_argument(
        "--summarize",
        action="store_true",
        help="only export and summarise the finished trials in --out (runs nothing)",
    )
    parser.add_argument(
        "--max-concurrent", type=int, help="a new sweep's max_concurrent_trials (0 = as many as fit)"
    )
    args = parser.parse_args(argv)
    try:
        spec = load_sweep(args.config)
        if args.max_concurrent is not None:
            if args.resume or args.summarize:
                raise UsageError("--max-concurrent applies to a new sweep only (Tune keeps a resumed one's)")
            if args.max_concurrent < 0:
                raise UsageError(f"--max-concurrent must be >= 0; got {args.max_concurrent}")
            spec["max_concurrent_trials"] = args.max_concurrent
        try:
            import ray  # noqa: F401
            import rliable  # noqa: F401
        except ImportError as exc:
            raise UsageError(f'{exc.name} is missing: pip install -e ".[sweep]"') from None
        if args.summarize:
            unfinished = summarize_only(spec, Path(args.out))
        else:
            unfinished = run_sweep(spec, Path(args.out), args.address, args.resume)
    except UsageError as exc:
        print(f"sweep: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if (out / "summary.md").is_file():
        print((out / "summary.md").read_text())
    if unfinished:
        what = "are not finished (yet)" if args.summarize else "did not finish; continue with --resume"
        print(f"sweep: {unfinished} trial(s) {what}", file=sys.stderr)
        return 0 if args.summarize else 1
    print(f"sweep complete: {out}/summary.md, summary.json, trials.json, performance_profiles.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
