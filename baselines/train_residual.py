"""Train a residual agent (Stable-Baselines3) on top of the paper's controller.

    python -m baselines.train_residual --algo {ppo,sac,td3} --scenario NAME [--timesteps N]
                                       --seed S --out DIR [--resume] [--hp YAML] [--env-kwargs YAML]

Hyper-parameters: configs/train/<algo>.yaml, an RL Baselines3 Zoo hyper-parameter file (the
block of ``ZOO_ENV_ID``, the residual id of ``ctc_gym.models.DEFAULT_SYSTEM`` (for example
``CartPoleNatCoordResidual-v1``), then ``ctc_gym``: this script's validation and checkpoint
cadence, then ``ctc_gym.scenarios.<scenario>``, then ``--hp``; ``--env-kwargs`` last).
``--timesteps`` defaults to the file's ``n_timesteps``. Every value is checked before anything is
written: a bad one is a one-line error naming it, exit code 2.

The run folder DIR holds config.yml (the resolved hyper-parameters), args.yml, command.txt,
env_kwargs.yml, algo.txt, progress.csv (SB3's log; a resumed run appends to it), eval.csv and
learning_curve.png (the headline score of the scenario's system, ``ctc_gym.scoring.score_name``,
on validation seeds during training), checkpoints/ and, best
by validation score, best_model.zip with its vecnormalize.pkl and best.yml (the SHA-256 of the
pair, written before the pair: ``baselines.evaluate`` refuses a pair that does not match it).
``--resume`` continues from the newest loadable checkpoint to the same total number of timesteps
(it refuses a run folder of another algorithm, scenario or seed). Ctrl-C (SIGINT) saves a
checkpoint and exits with code 130; ``--resume`` continues from it. Seeds: training sub-env i of
seed S uses 1000·S + i; validation episodes use 90000 + j; the held-out test seeds of
``baselines.evaluate`` (100000 +) are never touched.

The same files train in RL Baselines3 Zoo (its own loop, its own evaluation by reward), for
example on the default system:

    python -m rl_zoo3.train --algo ppo --env CartPoleNatCoordResidual-v1 --gym-packages ctc_gym \\
        --conf-file configs/train/ppo.yaml -f logs
    python -m rl_zoo3.enjoy --algo ppo --env CartPoleNatCoordResidual-v1 --gym-packages ctc_gym \\
        -f logs --no-render -n 1500

``rl_zoo3.record_video`` has no ``--gym-packages`` (and needs ``moviepy``); run it as a module
after importing the package:

    python -c "import runpy, ctc_gym; runpy.run_module('rl_zoo3.record_video', run_name='__main__')" \\
        --algo ppo --env CartPoleNatCoordResidual-v1 -f logs -n 1500 -o videos
"""

from __future__ import annotations

import argparse
import copy
import csv
import glob
import os
import re
import shlex
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

from ctc_gym._io import atomic_path, atomic_write_text
from ctc_gym.models import DEFAULT_SCENARIO
from ctc_gym.scoring import score_name

from .common import (
    PAIR_FILE,
    RESIDUAL_ID,
    ROOT,
    ReferenceControllerPolicy,
    UsageError,
    _one_line,
    _sha256,
    add_import_option,
    import_systems,
    load_scenario,
    rollout,
    scenario_env_id,
    scenario_names,
    scenario_system,
)

ALGOS = ("ppo", "sac", "td3")
VALIDATION_SEED = 90_000
#: The key of the training block in configs/train/*.yaml (the zoo refuses prefixed ids).
ZOO_ENV_ID = RESIDUAL_ID.split(":", 1)[1]
#: The block of configs/train/*.yaml that the zoo does not read: this script's own settings.
EXTRAS_KEY = "ctc_gym"
TRAIN_CONFIG_DIR = ROOT / "configs" / "train"
#: Keys of configs/train/*.yaml read by this script itself (the others go to the SB3 class).
_RUN_KEYS = {
    "n_envs",
    "policy",
    "normalize",
    "eval_freq",
    "eval_episodes",
    "checkpoint_freq",
    "env_kwargs",
    "training_env_kwargs",
    "validation",
    "reward",
    "reward_scale",
    "residual_penalty",
    "init_from",
    "validation_scenarios",
}
#: The zoo's action noise (off-policy algorithms): turned into SB3's ``action_noise`` object.
_NOISE_KEYS = {"noise_type", "noise_std"}
_SB3_KEYS = {
    "ppo": {
        "n_steps",
        "batch_size",
        "n_epochs",
        "learning_rate",
        "gamma",
        "gae_lambda",
        "clip_range",
        "ent_coef",
        "max_grad_norm",
        "policy_kwargs",
        "vf_coef",
    },
    "sac": {
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "train_freq",
        "gradient_steps",
        "policy_kwargs",
        "ent_coef",
    }
    | _NOISE_KEYS,
    "td3": {
        "learning_rate",
        "buffer_size",
        "learning_starts",
        "batch_size",
        "tau",
        "gamma",
        "train_freq",
        "gradient_steps",
        "policy_kwargs",
    }
    | _NOISE_KEYS,
}
#: The extras of the ``ctc_gym`` block (``scenarios`` aside).
_EXTRA_KEYS = {
    "eval_freq",
    "eval_episodes",
    "checkpoint_freq",
    "validation",
    "reward",
    "reward_scale",
    "residual_penalty",
    "training_env_kwargs",
    "init_from",
    "validation_scenarios",
}
#: Training rewards: the environment's, the log tracking reward (:class:`LogTrackingReward`), or its
#: difference to the controller alone on the same episode (:class:`ControllerRelativeReward`).
_REWARDS = ("env", "log_tracking", "relative_log")
#: Validation scores: the primary metric itself; its ratio to the controller's on the same
#: episode (mean over the episodes; 1 = as good as the controller), for randomised scenarios where
#: episodes differ by orders of magnitude in difficulty; or ``no_harm``, that ratio on several
#: scenarios (``validation_scenarios``) where a policy worse than the controller on the mean of
#: any one scenario scores 1 + its worst scenario mean, above every policy that harms none.
_VALIDATIONS = ("absolute", "relative", "no_harm")
#: Episodes per validation scenario, and how many validation scenarios a run may name.
_MAX_VALIDATION_EPISODES = 64
_MAX_VALIDATION_SCENARIOS = 16
_NORMALIZE_FLAGS = ("norm_obs", "norm_reward", "symlog", "freeze_obs")
_NORMALIZE_KEYS = {*_NORMALIZE_FLAGS, "clip_obs", "clip_reward", "epsilon"}
_POLICIES = ("MlpPolicy",)
_NOISE_TYPES = ("normal", "ornstein-uhlenbeck")


def deep_merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    """``base`` with ``extra`` merged in, mapping into mapping at every depth; a None value in
    ``extra`` removes the key (``{randomize_plant: {sensor_noise: null}}``: no drawn noise)."""
    out = copy.deepcopy(base)
    for key, val in extra.items():
        if val is None:
            out.pop(key, None)
        elif isinstance(val, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], val)
        else:
            out[key] = copy.deepcopy(val)
    return out


def _merge(base: dict[str, Any], extra: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for key, val in extra.items():
        out[key] = {**out[key], **val} if isinstance(val, dict) and isinstance(out.get(key), dict) else val
    return out


def train_config_path(algo: str) -> Path:
    """configs/train/<algo>.yaml."""
    return TRAIN_CONFIG_DIR / f"{algo}.yaml"


def _read_train_config(algo: str) -> dict[str, Any]:
    path = train_config_path(algo)
    try:
        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
    except OSError as exc:
        raise UsageError(f"{path}: cannot read ({exc.strerror})") from None
    except yaml.YAMLError as exc:
        raise UsageError(f"{path}: not YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(data, dict) or not isinstance(data.get(ZOO_ENV_ID), dict):
        raise UsageError(f"{path}: needs a mapping {ZOO_ENV_ID}: {{...}} (an RL Zoo hyper-parameter file)")
    extras = data.get(EXTRAS_KEY) or {}
    if not isinstance(extras, dict) or not isinstance(extras.get("scenarios") or {}, dict):
        raise UsageError(f"{path}: {EXTRAS_KEY} must be a mapping, its 'scenarios' a mapping of blocks")
    return data


def load_hyperparams(algo: str, scenario: str) -> dict[str, Any]:
    """The resolved hyper-parameters of ``algo`` on ``scenario`` from configs/train/<algo>.yaml: the
    block of the environment id (what the zoo reads), then the ``ctc_gym`` extras, then the block
    of ``ctc_gym.scenarios.<scenario>`` (mappings such as ``env_kwargs`` are merged key by key).
    Values are not checked here; see :func:`check_hyperparams`."""
    if algo not in ALGOS:
        raise UsageError(f"--algo must be one of {', '.join(ALGOS)}; got {algo!r}")
    data = _read_train_config(algo)
    extras = dict(data.get(EXTRAS_KEY) or {})
    scenarios = extras.pop("scenarios", None) or {}
    block = scenarios.get(scenario) or {}
    if not isinstance(block, dict):
        raise UsageError(f"{train_config_path(algo)}: {EXTRAS_KEY}.scenarios.{scenario} must be a mapping")
    hp = copy.deepcopy(data[ZOO_ENV_ID])
    for extra in (extras, block):
        hp = _merge(hp, extra)
    return hp


def allowed_keys(algo: str) -> set[str]:
    """The hyper-parameter names ``algo`` takes (``n_timesteps`` aside)."""
    return _SB3_KEYS[algo] | _RUN_KEYS


def _is_int(v: Any) -> bool:
    return isinstance(v, (int, np.integer)) and not isinstance(v, bool)


def _is_real(v: Any) -> bool:
    return (_is_int(v) or isinstance(v, (float, np.floating))) and bool(np.isfinite(v))


def _int(lo: int, hi: int | None = None) -> Callable[[Any], str | None]:
    rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"

    def check(v: Any) -> str | None:
        ok = _is_int(v) and v >= lo and (hi is None or v <= hi)
        return None if ok else f"an integer {rng}"

    return check


def _real(lo: float, hi: float | None = None, lo_open: bool = False) -> Callable[[Any], str | None]:
    rng = f"{'>' if lo_open else '>='} {lo}" + ("" if hi is None else f" and <= {hi}")

    def check(v: Any) -> str | None:
        ok = _is_real(v) and (v > lo if lo_open else v >= lo) and (hi is None or v <= hi)
        return None if ok else f"a finite number {rng}"

    return check


def _gradient_steps(v: Any) -> str | None:
    return None if _is_int(v) and (v >= 1 or v == -1) else "an integer >= 1, or -1 (as many as env steps)"


def _ent_coef(v: Any) -> str | None:
    if _is_real(v) and v >= 0:
        return None
    if isinstance(v, str) and (v == "auto" or re.fullmatch(r"auto_\d+(\.\d*)?([eE][-+]?\d+)?", v)):
        return None
    return "a finite number >= 0, or 'auto' / 'auto_<initial value>' (SAC)"


def _normalize(v: Any) -> str | None:
    if isinstance(v, bool):
        return None
    if isinstance(v, dict) and set(v) <= _NORMALIZE_KEYS:
        flags = all(isinstance(v.get(k, True), bool) for k in _NORMALIZE_FLAGS)
        reals = all(_is_real(v[k]) and v[k] > 0 for k in ("clip_obs", "clip_reward", "epsilon") if k in v)
        if flags and reals:
            return None
    keys = ", ".join(sorted(_NORMALIZE_KEYS))
    return f"true, false or a mapping of {keys} (flags true/false, the rest > 0)"


def _mapping(v: Any) -> str | None:
    return None if isinstance(v, dict) else "a mapping"


def _validation_scenarios(v: Any) -> str | None:
    want = (
        f"a mapping of 1 to {_MAX_VALIDATION_SCENARIOS} scenario names to episode counts in "
        f"[1, {_MAX_VALIDATION_EPISODES}]"
    )
    if not isinstance(v, dict) or not 1 <= len(v) <= _MAX_VALIDATION_SCENARIOS:
        return want
    known = scenario_names()
    for name, n in v.items():
        if name not in known:
            return f"{want}; {name!r} is not a scenario (known: {', '.join(known)})"
        if not (_is_int(n) and 1 <= n <= _MAX_VALIDATION_EPISODES):
            return f"{want}; {name}: {n!r}"
    return None


_CHECKS: dict[str, Callable[[Any], str | None]] = {
    "n_timesteps": _int(1),
    "n_envs": _int(1, 1024),
    "policy": lambda v: None if v in _POLICIES else f"one of {', '.join(_POLICIES)}",
    "normalize": _normalize,
    "eval_freq": _int(1),
    "eval_episodes": _int(1, 1000),
    "checkpoint_freq": _int(1),
    "validation": lambda v: None if v in _VALIDATIONS else f"one of {', '.join(_VALIDATIONS)}",
    "reward": lambda v: None if v in _REWARDS else f"one of {', '.join(_REWARDS)}",
    "reward_scale": _real(1e-6, 1.0),
    "residual_penalty": _real(0.0, 1e3),
    "env_kwargs": _mapping,
    "training_env_kwargs": _mapping,
    "init_from": lambda v: None if isinstance(v, str) and v else "the path of an agent folder",
    "validation_scenarios": _validation_scenarios,
    "policy_kwargs": _mapping,
    "n_steps": _int(1),
    "batch_size": _int(1),
    "n_epochs": _int(1),
    "learning_rate": _real(0.0, lo_open=True),
    "gamma": _real(0.0, 1.0, lo_open=True),
    "gae_lambda": _real(0.0, 1.0),
    "clip_range": _real(0.0, lo_open=True),
    "ent_coef": _ent_coef,
    "max_grad_norm": _real(0.0, lo_open=True),
    "vf_coef": _real(0.0),
    "buffer_size": _int(1),
    "learning_starts": _int(0),
    "tau": _real(0.0, 1.0, lo_open=True),
    "train_freq": _int(1),
    "gradient_steps": _gradient_steps,
    "noise_type": lambda v: None if v in _NOISE_TYPES else f"one of {', '.join(_NOISE_TYPES)}",
    "noise_std": _real(0.0),
}


def check_hyperparams(algo: str, hp: dict[str, Any], source: str) -> None:
    """Raise :class:`UsageError` naming the first unknown key or bad value of ``hp`` (``source``
    says where the values come from, for the message)."""
    unknown = sorted(set(hp) - allowed_keys(algo) - {"n_timesteps"})
    if unknown:
        raise UsageError(
            f"{source}: unknown key(s) {', '.join(unknown)} for {algo}; allowed: "
            + ", ".join(sorted(allowed_keys(algo)))
        )
    for key in sorted(hp):
        problem = _CHECKS[key](hp[key]) if key in _CHECKS else None
        if problem:
            raise UsageError(f"{source}: {key} must be {problem}; got {hp[key]!r}")
    if set(hp) & _NOISE_KEYS and not _NOISE_KEYS <= set(hp):
        only = ", ".join(sorted(set(hp) & _NOISE_KEYS))
        raise UsageError(f"{source}: noise_type and noise_std go together; got only {only}")
    if hp.get("validation") == "no_harm" and not hp.get("validation_scenarios"):
        raise UsageError(f"{source}: validation no_harm needs validation_scenarios (scenario: episodes)")
    if algo == "ppo" and "n_steps" in hp and hp["n_steps"] * hp.get("n_envs", 1) < 2:
        got = f"{hp['n_steps']} * {hp.get('n_envs', 1)}"
        raise UsageError(f"{source}: n_steps * n_envs must be >= 2 for ppo; got {got}")


def _save_atomic(obj, path: Path, method: str = "save") -> None:
    with atomic_path(path) as tmp:
        getattr(obj, method)(tmp)


def save_best(model, vecnorm, out: Path, steps: int) -> None:
    """Write best_model.zip and vecnormalize.pkl as one unit: both go to temporary files, then
    best.yml records their SHA-256, then both are renamed into place. A death at any point leaves
    either the old pair with its old best.yml or a best.yml that the files on disk do not match
    (``baselines.evaluate`` refuses it), never a silent mismatch."""
    with atomic_path(out / "best_model.zip") as tz, atomic_path(out / "vecnormalize.pkl") as tp:
        model.save(tz)
        vecnorm.save(tp)
        record = {"timesteps": int(steps), "best_model.zip": _sha256(tz), "vecnormalize.pkl": _sha256(tp)}
        atomic_write_text(out / PAIR_FILE, yaml.safe_dump(record, sort_keys=False))


#: The temporary files of :func:`ctc_gym._io.atomic_path` (``.<name>.<8 random chars><suffix>``).
_TEMP_FILE = re.compile(r"^\..+\.[A-Za-z0-9_]{8}(\.[A-Za-z0-9]+)?$")


def remove_stale_temp_files(folder: Path) -> list[Path]:
    """Delete what an interrupted atomic write left in ``folder`` (not recursive); returns them."""
    gone = []
    if folder.is_dir():
        for p in folder.iterdir():
            if p.is_file() and _TEMP_FILE.match(p.name):
                p.unlink()
                gone.append(p)
    return gone


Reporter = Callable[[dict[str, Any]], None]


class _Trainer:
    """One training run. ``reporter`` (used by ``baselines.sweep``) is called after every
    validation and every checkpoint with ``timesteps``, ``validation_score`` (the latest, or
    None), ``best_validation_score`` and ``checkpoint`` (the step count of a checkpoint saved
    just now in ``out/checkpoints``, or None). Every argument and hyper-parameter is checked
    here, before anything is written (:class:`UsageError`)."""

    def __init__(self, args: argparse.Namespace, reporter: Reporter | None = None) -> None:
        self.args = args
        self.out = Path(args.out)
        self.reporter = reporter
        self._ctc_scores: dict[str, list[float]] = {}  # the controller's validation episodes
        self.last_parts: dict[str, float] = {}
        if args.algo not in ALGOS:
            raise UsageError(f"--algo must be one of {', '.join(ALGOS)}; got {args.algo!r}")
        known = scenario_names()
        if args.scenario not in known:  # also keeps the name inside configs/scenarios/
            raise UsageError(f"unknown scenario {args.scenario!r}; known: {', '.join(known)}")
        self.hp = load_hyperparams(args.algo, args.scenario)
        check_hyperparams(args.algo, self.hp, str(train_config_path(args.algo)))
        if getattr(args, "hp", None):
            check_hyperparams(args.algo, args.hp, "--hp")
            self.hp = _merge(self.hp, args.hp)
        if args.env_kwargs:  # command-line overrides, recorded in config.yml and env_kwargs.yml
            self.hp = _merge(self.hp, {"env_kwargs": args.env_kwargs})
        check_hyperparams(args.algo, self.hp, "hyper-parameters")
        if args.timesteps is None:
            args.timesteps = int(self.hp.get("n_timesteps", 300_000))
        if not _is_int(args.timesteps) or args.timesteps <= 0:
            raise UsageError(f"--timesteps must be > 0; got {args.timesteps}")
        self.hp["n_timesteps"] = int(args.timesteps)
        self.resumed_from = 0
        self.timesteps = 0
        self.env_kwargs = {**load_scenario(args.scenario), **(self.hp.get("env_kwargs") or {})}
        # The training episodes: the scenario's, or a variant of it (validation keeps the scenario).
        self.train_env_kwargs = deep_merge(self.env_kwargs, self.hp.get("training_env_kwargs") or {})
        for kwargs, what in ((self.env_kwargs, "env_kwargs"), (self.train_env_kwargs, "training_env_kwargs")):
            try:  # the environment checks its own arguments: one line, before anything is written
                gym.make(scenario_env_id(RESIDUAL_ID, kwargs), **kwargs).close()
            except (TypeError, ValueError) as exc:
                where = f"scenario {args.scenario} + config + --env-kwargs"
                raise UsageError(f"{what} ({where}): {' '.join(str(exc).split())}") from None
        self.validation_sets = self._validation_sets()  # scenario -> (kwargs, episodes), read once
        own_id = scenario_env_id(RESIDUAL_ID, self.env_kwargs)
        named = self.validation_sets if self.hp.get("validation_scenarios") else {}  # the rest: checked above
        for name, (kwargs, _) in named.items():
            if scenario_env_id(RESIDUAL_ID, kwargs) != own_id:
                raise UsageError(
                    f"validation_scenarios: {name} is on {scenario_env_id(RESIDUAL_ID, kwargs)}, "
                    f"the training scenario on {own_id}"
                )
            try:
                gym.make(own_id, **kwargs).close()
            except (TypeError, ValueError) as exc:
                problem = " ".join(str(exc).split())
                raise UsageError(f"validation_scenarios: {name} + env_kwargs: {problem}") from None
        if args.resume:
            self._check_same_run()

    def _check_same_run(self) -> None:
        """``--resume`` continues the run in ``out``: refuse another algorithm, scenario or seed."""
        algo_file = self.out / "algo.txt"
        if algo_file.is_file():
            algo = algo_file.read_text(encoding="utf-8").strip()
            if algo != self.args.algo:
                raise UsageError(
                    f"--resume: {self.out} is a {algo} run (algo.txt); got --algo {self.args.algo}"
                )
        args_file = self.out / "args.yml"
        if args_file.is_file():
            try:
                old = yaml.safe_load(args_file.read_text(encoding="utf-8")) or {}
            except yaml.YAMLError:
                old = {}
            for key in ("scenario", "seed"):
                if isinstance(old, dict) and key in old and old[key] != getattr(self.args, key):
                    raise UsageError(
                        f"--resume: {self.out} is a run with {key} {old[key]!r} (args.yml); "
                        f"got --{key} {getattr(self.args, key)!r}"
                    )

    def make_vec_env(self, seed: int):
        """The native vector env (all sub-envs in one compiled call) behind SB3's VecEnv API. It
        reports episode returns of the environment's own reward as ``Monitor`` does (no
        ``VecMonitor`` needed), beneath any training reward wrapped around it."""
        from ctc_gym.sb3 import NativeVecEnv

        venv = NativeVecEnv(int(self.hp.get("n_envs", 1)), residual=True, **self.train_env_kwargs)
        venv.seed(1000 * seed)
        reward = self.hp.get("reward", "env")
        scale = float(self.hp.get("reward_scale", 5e-4))
        penalty = self.hp.get("residual_penalty")
        if reward == "log_tracking":
            from ctc_gym.sb3 import LogTrackingReward

            venv = LogTrackingReward(venv, scale, None if penalty is None else float(penalty))
        elif reward == "relative_log":
            from ctc_gym.sb3 import ControllerRelativeReward

            venv = ControllerRelativeReward(venv, scale, float(penalty or 0.0))
        return venv

    def action_noise(self, n_actions: int = 1):
        """The zoo's ``noise_type``/``noise_std`` as an SB3 action-noise object (or None)."""
        from stable_baselines3.common.noise import NormalActionNoise, OrnsteinUhlenbeckActionNoise

        kind = self.hp.get("noise_type")
        if kind is None:
            return None
        cls = NormalActionNoise if kind == "normal" else OrnsteinUhlenbeckActionNoise
        return cls(np.zeros(n_actions), float(self.hp["noise_std"]) * np.ones(n_actions))

    def build(self, venv):
        from stable_baselines3 import PPO, SAC, TD3

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[self.args.algo]
        kwargs = {k: v for k, v in self.hp.items() if k in _SB3_KEYS[self.args.algo] - _NOISE_KEYS}
        noise = self.action_noise()
        if noise is not None:
            kwargs["action_noise"] = noise
        return cls(
            self.hp.get("policy", "MlpPolicy"), venv, seed=self.args.seed, device="cpu", verbose=0, **kwargs
        )

    @property
    def score_metric(self) -> str:
        """The headline metric of the training scenario's system (validation uses it on every
        validation scenario: they are on that system)."""
        return score_name(scenario_system(self.env_kwargs))

    @property
    def score_name(self) -> str:
        """What the validation score is: the headline metric or its ratio to the controller's."""
        metric = self.score_metric
        return metric if self.hp.get("validation", "absolute") == "absolute" else f"{metric} / ctc's"

    def _validation_sets(self) -> dict[str, tuple[dict[str, Any], int]]:
        """The validation episodes: scenario name -> (its gymnasium.make kwargs with this run's
        ``env_kwargs``, episode count). The training scenario alone unless ``validation_scenarios``
        names others (each on the training scenario's system)."""
        named = self.hp.get("validation_scenarios")
        if not named:
            return {self.args.scenario: (self.env_kwargs, int(self.hp.get("eval_episodes", 2)))}
        own = self.hp.get("env_kwargs") or {}
        return {name: ({**load_scenario(name), **own}, int(n)) for name, n in named.items()}

    def validate(self, model, vecnorm) -> float:
        """The validation score of the current deterministic policy (see ``_VALIDATIONS``); the
        per-scenario means of the latest call are in ``self.last_parts``."""

        class _P:
            def predict(self, obs, state=None, episode_start=None, deterministic=True):
                o = vecnorm.normalize_obs(np.asarray(obs, dtype=np.float64)[None])[0]
                a, _ = model.predict(o.astype(np.float32), deterministic=True)
                return a, state

        kind = self.hp.get("validation", "absolute")
        metric = self.score_metric
        parts: dict[str, float] = {}
        for name, (kwargs, n) in self.validation_sets.items():
            env = gym.make(scenario_env_id(RESIDUAL_ID, kwargs), **kwargs)
            seeds = [VALIDATION_SEED + j for j in range(n)]
            scores = [rollout(env, _P(), s).metrics()[metric] for s in seeds]
            if kind != "absolute":
                if name not in self._ctc_scores:  # the controller on the same episodes, once
                    self._ctc_scores[name] = self._controller_scores(kwargs, seeds)
                scores = [e / max(c, 1e-12) for e, c in zip(scores, self._ctc_scores[name])]
            env.close()
            parts[name] = float(np.mean(scores))
        self.last_parts = parts
        mean = float(np.mean(list(parts.values())))
        worst = max(parts.values())
        return 1.0 + worst if kind == "no_harm" and worst > 1.0 else mean

    def _controller_scores(self, kwargs: dict[str, Any], seeds: list[int]) -> list[float]:
        """The headline metric of the paper's controller alone (``ctc``: the zero residual, on the
        measured state: an agent's ``estimator`` is part of the agent, not of the yardstick) on the
        validation episodes ``seeds`` of the scenario ``kwargs``."""
        plain = {k: v for k, v in kwargs.items() if k != "estimator"}
        env = gym.make(scenario_env_id(RESIDUAL_ID, plain), **plain)
        try:
            return [rollout(env, ReferenceControllerPolicy(), s).metrics()[self.score_metric] for s in seeds]
        finally:
            env.close()

    def _load_checkpoint(self, ckpt_dir: Path, venv):
        """The newest checkpoint that loads, as (model, vecnorm, steps); None if there is none.
        Unreadable ones are reported and skipped."""
        from stable_baselines3 import PPO, SAC, TD3
        from stable_baselines3.common.vec_env import VecNormalize

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[self.args.algo]
        found = checkpoints(ckpt_dir)
        if not found:
            print(f"train_residual: no checkpoint in {ckpt_dir}; starting from scratch", file=sys.stderr)
            return None
        for steps, model_path, norm_path in reversed(found):
            try:
                vecnorm = VecNormalize.load(str(norm_path), venv)
                model = cls.load(str(model_path), env=vecnorm, device="cpu")
                buf = ckpt_dir / f"replay_buffer_{steps}.pkl"
                if buf.is_file() and hasattr(model, "load_replay_buffer"):
                    model.load_replay_buffer(str(buf))
            except Exception as exc:  # noqa: BLE001 - any damage to a checkpoint: try the one before
                print(
                    f"train_residual: checkpoint {model_path.name} does not load ({_one_line(exc)}); "
                    "trying the one before",
                    file=sys.stderr,
                )
                continue
            if steps != found[-1][0]:
                print(f"train_residual: falling back to {model_path.name}, the newest loadable checkpoint")
            return model, vecnorm, steps
        raise UsageError(f"--resume: no checkpoint in {ckpt_dir} loads (see above)")

    def _init_from(self, folder: Path, venv, norm_kwargs: dict[str, Any]):
        """The model and normalisation of an agent folder (``init_from``), to train on from there
        with this run's hyper-parameters (learning rate, clip range, ...)."""
        from stable_baselines3 import PPO, SAC, TD3
        from stable_baselines3.common.running_mean_std import RunningMeanStd
        from stable_baselines3.common.vec_env import VecNormalize

        cls = {"ppo": PPO, "sac": SAC, "td3": TD3}[self.args.algo]
        if not folder.is_absolute() and not folder.exists():  # relative: to here, else the repository
            folder = ROOT / folder
        model_path, stats = folder / "best_model.zip", folder / "vecnormalize.pkl"
        for path in (model_path, stats):
            if not path.is_file():
                raise UsageError(f"init_from: {path} not found")
        try:
            vecnorm = VecNormalize.load(str(stats), venv)
            keep = {k: self.hp[k] for k in _SB3_KEYS[self.args.algo] & set(self.hp) if k != "policy_kwargs"}
            model = cls.load(str(model_path), env=vecnorm, device="cpu", **keep)
        except Exception as exc:  # noqa: BLE001 - zip, pickle, torch, a space mismatch: one line
            raise UsageError(f"init_from: {folder} does not load for this task ({_one_line(exc)})") from None
        vecnorm.training = True
        vecnorm.norm_reward = bool(norm_kwargs.get("norm_reward", vecnorm.norm_reward))
        # The return statistics belong to the reward the agent was trained on, which this run may
        # change (log tracking instead of the env's): loaded, a million steps of another scale
        # would clip every new reward for most of the run. They start afresh; the observation
        # statistics stay (and stay fixed with freeze_obs).
        vecnorm.ret_rms = RunningMeanStd(shape=())
        vecnorm.returns = np.zeros(vecnorm.num_envs)
        model.set_random_seed(self.args.seed)
        model.num_timesteps = 0  # this run's steps count from here
        return model, vecnorm

    def run(self) -> int:
        import numba
        import torch
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.logger import Logger
        from stable_baselines3.common.vec_env import VecNormalize

        torch.set_num_threads(1)  # steady when other runs share the cores
        numba.set_num_threads(1)  # the env batch is small: one thread (see SimBatch.step_all)
        args, out, hp = self.args, self.out, self.hp
        ckpt_dir = out / "checkpoints"
        for folder in (out, ckpt_dir):
            for p in remove_stale_temp_files(folder):
                print(f"train_residual: removed {p}, left by an interrupted write", file=sys.stderr)
        venv = self.make_vec_env(args.seed)
        norm = hp.get("normalize") or {}
        loaded = self._load_checkpoint(ckpt_dir, venv) if args.resume else None
        if loaded is not None:
            model, vecnorm, _ = loaded
            print(f"resuming from model_{loaded[2]}.zip at {model.num_timesteps} timesteps")
            self.resumed_from = int(model.num_timesteps)
        else:
            on = bool(norm)
            norm_kwargs = dict(norm) if isinstance(norm, dict) else {"norm_obs": on, "norm_reward": on}
            freeze = norm_kwargs.pop("freeze_obs", False)
            if hp.get("init_from"):
                model, vecnorm = self._init_from(Path(hp["init_from"]), venv, norm_kwargs)
            elif norm_kwargs.pop("symlog", False):
                from ctc_gym.sb3 import SymlogVecNormalize

                vecnorm = SymlogVecNormalize(venv, gamma=float(hp.get("gamma", 0.99)), **norm_kwargs)
            else:
                vecnorm = VecNormalize(venv, gamma=float(hp.get("gamma", 0.99)), **norm_kwargs)
            if not hp.get("init_from"):
                model = self.build(vecnorm)
            if freeze:
                from ctc_gym.sb3 import FrozenStats

                vecnorm.obs_rms = FrozenStats.of(vecnorm.obs_rms)
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        atomic_write_text(out / "config.yml", yaml.safe_dump(hp, sort_keys=True))
        atomic_write_text(out / "args.yml", yaml.safe_dump(vars(args), sort_keys=True))
        atomic_write_text(out / "command.txt", command_line(args) + "\n")
        # the agent's own arguments, and the system it acts on (an agent applies to that one only)
        own = dict(hp.get("env_kwargs") or {})
        if "system" in self.env_kwargs:
            own["system"] = self.env_kwargs["system"]
        atomic_write_text(out / "env_kwargs.yml", yaml.safe_dump(own, sort_keys=True))
        atomic_write_text(out / "algo.txt", args.algo + "\n")
        csv_log = _resumable_csv(out / "progress.csv", keep_until=self.resumed_from if loaded else None)
        model.set_logger(Logger(str(out), [csv_log]))
        trainer = self
        eval_freq = int(hp.get("eval_freq", 25000))
        ckpt_freq = int(hp.get("checkpoint_freq", 50000))
        eval_csv = out / "eval.csv"

        class _Callback(BaseCallback):
            def __init__(self) -> None:
                super().__init__()
                self.best = read_best(eval_csv)
                self.next_eval = (model.num_timesteps // eval_freq + 1) * eval_freq
                self.next_ckpt = (model.num_timesteps // ckpt_freq + 1) * ckpt_freq

            def _on_step(self) -> bool:
                if interrupt.requested:  # Ctrl-C: stop at this step boundary (see _Interrupt)
                    return False
                n = self.model.num_timesteps
                score = saved = None
                if n >= self.next_eval:
                    self.next_eval += eval_freq
                    score = trainer.validate(self.model, vecnorm)
                    parts = trainer.last_parts if len(trainer.last_parts) > 1 else None
                    append_eval(eval_csv, n, score, parts)
                    if score < self.best:
                        self.best = score
                        save_best(self.model, vecnorm, out, n)
                    plot_learning_curve(eval_csv, out / "learning_curve.png", args, trainer.score_name)
                if n >= self.next_ckpt:
                    self.next_ckpt += ckpt_freq
                    save_checkpoint(self.model, vecnorm, ckpt_dir, n)
                    saved = n
                if trainer.reporter is not None and (score is not None or saved is not None):
                    trainer.reporter(
                        {
                            "timesteps": n,
                            "validation_score": score,
                            "best_validation_score": self.best,
                            "checkpoint": saved,
                        }
                    )
                return True

        remaining = int(args.timesteps) - int(model.num_timesteps)
        t0 = time.perf_counter()
        interrupt = _Interrupt()
        try:
            with interrupt:
                if remaining > 0:
                    model.learn(
                        total_timesteps=remaining,
                        callback=_Callback(),
                        reset_num_timesteps=loaded is None,
                        progress_bar=not args.no_progress,
                    )
            if interrupt.requested:
                raise KeyboardInterrupt
        except KeyboardInterrupt:
            n = int(model.num_timesteps)
            save_checkpoint(model, vecnorm, ckpt_dir, n)
            csv_log.close()
            print(
                f"train_residual: interrupted at {n} timesteps; saved {ckpt_dir / f'model_{n}.zip'}; "
                "continue with the same command and --resume",
                file=sys.stderr,
            )
            return 130
        save_checkpoint(model, vecnorm, ckpt_dir, model.num_timesteps)
        csv_log.close()
        if not (out / "best_model.zip").is_file():  # no validation yet: the final model
            save_best(model, vecnorm, out, model.num_timesteps)
        wall = time.perf_counter() - t0
        self.timesteps = int(model.num_timesteps)
        print(
            f"trained {args.algo} on {args.scenario}: {model.num_timesteps} timesteps "
            f"({max(remaining, 0)} this run, {max(remaining, 0) / max(wall, 1e-9):.0f} steps/s "
            f"wall clock); best validation {self.score_name} = {read_best(eval_csv):.4g}"
        )
        return 0


class _Interrupt:
    """Ctrl-C (SIGINT) during training as a request, not an exception: the first one sets
    ``requested`` and the training loop stops at its next step (the callback returns False), so
    that no ``KeyboardInterrupt`` is raised inside torch, numba or a write in progress, where it
    can leave a lock held or a file half-written; a second one raises ``KeyboardInterrupt`` at
    once. Only in the main thread (a signal handler can be set there only: elsewhere, e.g. in a
    sweep's worker, SIGINT keeps its usual behaviour)."""

    def __init__(self) -> None:
        self.requested = False
        self._old: Any = None

    def _handler(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> _Interrupt:
        import signal
        import threading

        if threading.current_thread() is threading.main_thread():
            self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc: Any) -> None:
        import signal

        if self._old is not None:
            signal.signal(signal.SIGINT, self._old)
            self._old = None


def _resumable_csv(path: Path, keep_until: int | None):
    """SB3's CSV log (progress.csv) that keeps what a resumed run logged before: the rows up to
    ``keep_until`` timesteps stay (those after the checkpoint are trained again) and the new rows
    are appended. ``keep_until`` None starts a new file."""
    from stable_baselines3.common.logger import CSVOutputFormat

    header: list[str] = []
    rows: list[dict[str, str]] = []
    if keep_until is not None and path.is_file():
        with open(path, encoding="utf-8", newline="") as fh:
            reader = csv.DictReader(fh)
            header = list(reader.fieldnames or [])
            for r in reader:
                try:
                    steps = float(r.get("time/total_timesteps") or "nan")
                except ValueError:
                    continue
                if steps <= keep_until:
                    rows.append(r)
    text = "".join([",".join(header) + "\n"] if header else [])
    text += "".join(",".join(_csv_field(r.get(k)) for k in header) + "\n" for r in rows)
    atomic_write_text(path, text)
    fmt = CSVOutputFormat(os.devnull)
    fmt.file.close()
    fmt.file = open(path, "r+", encoding="utf-8")  # noqa: SIM115 - closed with the logger
    fmt.file.seek(0, os.SEEK_END)
    fmt.keys = header
    return fmt


def _csv_field(v: str | None) -> str:
    if v is None:
        return ""
    return f'"{v.replace(chr(34), chr(34) * 2)}"' if ("," in v or '"' in v) else v


def command_line(args: argparse.Namespace) -> str:
    """The command that makes (or continues) this run, from its arguments (also for sweep trials,
    which call :class:`_Trainer` directly)."""
    parts = ["python -m baselines.train_residual", f"--algo {args.algo}", f"--scenario {args.scenario}"]
    parts += [f"--timesteps {args.timesteps}", f"--seed {args.seed}", f"--out {shlex.quote(str(args.out))}"]
    parts += [f"--import {m}" for m in getattr(args, "imports", None) or ()]
    for flag, val in (("--hp", getattr(args, "hp", None)), ("--env-kwargs", args.env_kwargs)):
        if val:
            parts.append(f"{flag} {shlex.quote(yaml.safe_dump(val, default_flow_style=True).strip())}")
    return " ".join(parts) + (" --resume" if args.resume else "")


def save_checkpoint(model, vecnorm, ckpt_dir: Path, steps: int) -> None:
    _save_atomic(vecnorm, ckpt_dir / f"vecnormalize_{steps}.pkl")
    if hasattr(model, "save_replay_buffer") and getattr(model, "replay_buffer", None) is not None:
        _save_atomic(model, ckpt_dir / f"replay_buffer_{steps}.pkl", "save_replay_buffer")
    _save_atomic(model, ckpt_dir / f"model_{steps}.zip")  # last: its presence marks completion


def checkpoints(ckpt_dir: Path) -> list[tuple[int, Path, Path]]:
    """The complete checkpoints in ``ckpt_dir``, oldest first: (steps, model zip, vecnormalize pkl)."""
    found = []
    for p in glob.glob(str(ckpt_dir / "model_*.zip")):
        m = re.search(r"model_(\d+)\.zip$", p)
        norm = ckpt_dir / f"vecnormalize_{m.group(1)}.pkl" if m else None
        if m and norm.is_file():
            found.append((int(m.group(1)), Path(p), norm))
    return sorted(found)


def latest_checkpoint(ckpt_dir: Path) -> tuple[int, Path, Path] | None:
    found = checkpoints(ckpt_dir)
    return found[-1] if found else None


def read_best(eval_csv: Path) -> float:
    if not eval_csv.is_file():
        return float("inf")
    with open(eval_csv, encoding="utf-8") as fh:
        scores = [float(r["score"]) for r in csv.DictReader(fh)]
    return min(scores) if scores else float("inf")


def append_eval(eval_csv: Path, steps: int, score: float, parts: dict[str, float] | None = None) -> None:
    """Add a validation row to eval.csv (rows from a later step, left by a run resumed from an
    earlier checkpoint, are dropped); ``parts`` adds one column per validation scenario."""
    rows: list[dict[str, Any]] = []
    columns = ["timesteps", "score"]
    if eval_csv.is_file():
        with open(eval_csv, encoding="utf-8") as fh:
            reader = csv.DictReader(fh)
            columns = list(reader.fieldnames or columns)
            rows = [r for r in reader if int(r["timesteps"]) < steps]
    rows.append({"timesteps": steps, "score": score, **(parts or {})})
    columns += [k for k in (parts or {}) if k not in columns]

    def cell(r: dict[str, Any], k: str) -> str:
        v = r.get(k)
        return "" if v in (None, "") else str(int(v)) if k == "timesteps" else f"{float(v):.6g}"

    text = ",".join(columns) + "\n" + "".join(",".join(cell(r, k) for k in columns) + "\n" for r in rows)
    atomic_write_text(eval_csv, text)


def plot_learning_curve(eval_csv: Path, path: Path, args: argparse.Namespace, score: str = "score") -> None:
    """learning_curve.png: the validation ``score`` (its name on the axis) over timesteps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(eval_csv, encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return
    x = [int(r["timesteps"]) for r in rows]
    y = [float(r["score"]) for r in rows]
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(x, y, "o-")
    ax.set_xlabel("timesteps")
    ax.set_ylabel(f"validation {score}")
    ax.set_yscale("log")
    ax.set_title(f"{args.algo} on {args.scenario}, seed {args.seed}")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def _yaml_mapping(text: str) -> dict[str, Any]:
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise argparse.ArgumentTypeError(f"not YAML: {' '.join(str(exc).split())}") from None
    if not isinstance(data, dict):
        raise argparse.ArgumentTypeError(f"must be a YAML mapping; got {text!r}")
    return data


class _Parser(argparse.ArgumentParser):
    """argparse with the script's one-line errors (exit code 2)."""

    def error(self, message: str):
        print(f"train_residual: error: {message}", file=sys.stderr)
        sys.exit(2)


def build_parser() -> argparse.ArgumentParser:
    """The command line of this script (one-line errors, exit code 2)."""
    parser = _Parser(
        prog="python -m baselines.train_residual",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--algo", choices=ALGOS, default="ppo")
    parser.add_argument(
        "--scenario", default=DEFAULT_SCENARIO, help=f"a bundled scenario (default {DEFAULT_SCENARIO})"
    )
    parser.add_argument(
        "--timesteps", type=int, default=None, help="total timesteps (default: n_timesteps of the config)"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="run folder (default runs/<algo>_<scenario>_s<seed>)")
    parser.add_argument("--resume", action="store_true", help="continue from the latest checkpoint")
    parser.add_argument(
        "--env-kwargs",
        type=_yaml_mapping,
        default=None,
        metavar="YAML",
        help='extra environment arguments, e.g. "{residual_scale: 3.0}"',
    )
    parser.add_argument(
        "--hp",
        type=_yaml_mapping,
        default=None,
        metavar="YAML",
        help='hyper-parameter overrides, e.g. "{learning_rate: 1.0e-4, n_envs: 4}"',
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_import_option(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        import_systems(args.imports)
        if args.timesteps is not None and args.timesteps <= 0:
            raise UsageError(f"--timesteps must be > 0; got {args.timesteps}")
        if args.seed < 0 or 1000 * args.seed + 1000 > VALIDATION_SEED:
            raise UsageError(f"--seed must be in [0, {VALIDATION_SEED // 1000 - 1}]; got {args.seed}")
        if args.out is None:
            args.out = os.path.join("runs", f"{args.algo}_{args.scenario}_s{args.seed}")
        return _Trainer(args).run()
    except UsageError as exc:
        print(f"train_residual: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
