"""Shared by the evaluation and training scripts: scenarios, policies, rollouts."""

from __future__ import annotations

import glob
import os
import pickle
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml

import ctc_gym  # registers the environments
from ctc_gym import configs as bundled
from ctc_gym.models import DEFAULT_SYSTEM, get_system
from ctc_gym.plugins import add_import_option  # noqa: F401  (the scripts' --import)
from ctc_gym.scoring import EpisodeRecorder

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = Path(ctc_gym.__file__).resolve().parent / "configs" / "scenarios"  # bundled with ctc_gym
MODEL_DIR = ROOT / "baselines" / "models"
#: The plain and the residual -v1 ids of the default system (``ctc_gym.models.DEFAULT_SYSTEM``):
#: the ids of a policy that acts on every system (:func:`scenario_env_id` picks the scenario's).
PLAIN_ID = f"ctc_gym:{get_system(DEFAULT_SYSTEM).env_name(False)}-v1"
RESIDUAL_ID = f"ctc_gym:{get_system(DEFAULT_SYSTEM).env_name(True)}-v1"
#: Evaluation seeds start here; training and model selection use seeds below it.
HELD_OUT_SEED = 100_000


class UsageError(Exception):
    """A bad command-line argument: reported as one line, exit code 2."""


def scenario_names() -> list[str]:
    return bundled.scenario_names()


def scenario_system(kwargs: dict[str, Any]) -> str:
    """The registry name of a scenario's system: its ``system`` argument, default
    ``ctc_gym.models.DEFAULT_SYSTEM``."""
    return kwargs.get("system", DEFAULT_SYSTEM)


def scenario_env_id(policy_env_id: str, kwargs: dict[str, Any]) -> str:
    """The id a policy acts on in a scenario: the scenario's system (:func:`scenario_system`)
    in the policy's kind of env (plain or residual), -v1."""
    from ctc_gym.models.base import system_of

    _, residual = system_of(policy_env_id)
    try:
        system = get_system(scenario_system(kwargs))
    except ValueError as exc:
        raise UsageError(f"scenario: {exc}") from None
    return f"ctc_gym:{system.env_name(residual)}-v1"


def acts_on(policy: Any, kwargs: dict[str, Any]) -> bool:
    """Whether ``policy`` applies to the scenario's system (``policy.systems``: None = every)."""
    systems = getattr(policy, "systems", None)
    return systems is None or scenario_system(kwargs) in systems


def is_scenario_path(spec: str) -> bool:
    """Whether a scenario argument is a YAML file of your own (``*.yaml``/``*.yml``) rather than
    the name of a bundled scenario."""
    return spec.endswith((".yaml", ".yml"))


def scenario_label(spec: str) -> str:
    """How results name a scenario: a bundled one by its name, a file by its stem."""
    return Path(spec).stem if is_scenario_path(spec) else spec


def import_systems(modules: list[str]) -> None:
    """Import ``modules`` (``--import``, :func:`ctc_gym.plugins.add_import_option`); a bad one is a
    :class:`UsageError`."""
    from ctc_gym.plugins import import_modules

    try:
        import_modules(modules)
    except ValueError as exc:
        raise UsageError(" ".join(str(exc).split())) from None


def load_scenario(name: str) -> dict[str, Any]:
    """The gymnasium.make kwargs of a scenario: a bundled one by name
    (ctc_gym/configs/scenarios/<name>.yaml), or a YAML file of your own (:func:`is_scenario_path`:
    a mapping of environment arguments, e.g. ``system:`` a system registered by ``--import``)."""
    if is_scenario_path(name):
        from ctc_gym._bundled import parse_scenario

        try:
            text = Path(name).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(
                f"scenario {name}: cannot read ({getattr(exc, 'strerror', None) or exc})"
            ) from None
        try:
            return parse_scenario(text, f"scenario {name}")
        except ValueError as exc:
            raise UsageError(" ".join(str(exc).split())) from None
    if name not in scenario_names():
        raise UsageError(f"unknown scenario {name!r}; known: {', '.join(scenario_names())}")
    try:
        return bundled.scenario(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


class ZeroPolicy:
    """No force at all (on the plain env)."""

    env_id = PLAIN_ID
    systems = None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (1,)), state


class ReferenceControllerPolicy:
    """The paper's controller: the zero residual on the residual env (identical to
    :class:`~ctc_gym.policies.ComputedTorquePolicy` on the plain env, tested)."""

    env_id = RESIDUAL_ID
    systems = None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (1,)), state


class EstimatedControllerPolicy:
    """The paper's controller on a Kalman estimate of the state (``ctc+kf``: ``kalman``;
    ``ctc+kfd``: ``kalman+disturbance``, the estimated input offset cancelled): the zero residual
    on the residual env made with ``estimator=`` (:mod:`ctc_gym.estimation`), whose internal
    controller then acts on the estimate."""

    env_id = RESIDUAL_ID
    systems = None

    def __init__(self, estimator: str) -> None:
        self.env_kwargs = {"estimator": estimator}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (1,)), state


#: The estimated-controller specs of :func:`make_policy` and their estimators.
ESTIMATED = {"ctc+kf": "kalman", "ctc+kfd": "kalman+disturbance"}
#: The baselines of :func:`make_policy` by name (every other spec is an agent folder or file, or
#: an MPC variant ``mpc:key=value,...``, see :func:`mpc_options`).
BASELINES = ("zero", "ctc", "ctc+kf", "ctc+kfd", "lqr", "mpc")
#: The settings an MPC variant may change, with their bounds (``baselines.mpc.MPCPolicy``).
MPC_OPTIONS = {"block": (int, 1, 50), "horizon": (float, 0.1, 10.0)}


def is_mpc(spec: str) -> bool:
    """Whether a policy spec (or an evaluation row's policy label) is MPC or one of its variants."""
    return spec == "mpc" or spec.startswith("mpc:")


def is_baseline(spec: str) -> bool:
    """Whether a policy spec (or an evaluation row's policy label) names a baseline, an MPC
    variant included, rather than an agent."""
    return spec in BASELINES or is_mpc(spec)


def mpc_options(spec: str) -> dict[str, Any]:
    """The MPC settings of a variant spec: ``mpc:block=1`` → ``{"block": 1}`` (``block``: steps
    each input is held, 1–50; ``horizon``: the preview [s], 0.1–10). A bad spec is a
    :class:`UsageError` naming the setting and its range."""
    out: dict[str, Any] = {}
    for item in spec.split(":", 1)[1].split(","):
        key, eq, value = item.partition("=")
        if key not in MPC_OPTIONS or not eq:
            raise UsageError(f"policy {spec!r}: MPC settings are key=value with keys {sorted(MPC_OPTIONS)}")
        kind, lo, hi = MPC_OPTIONS[key]
        try:
            v = kind(value)
        except ValueError:
            v = None
        if v is None or not lo <= v <= hi:
            raise UsageError(
                f"policy {spec!r}: {key} must be a{'n int' if kind is int else ' number'} in [{lo}, {hi}]"
            )
        out[key] = v
    return out


class AgentPolicy:
    """A trained residual agent: an SB3 model file plus its observation-normalisation stats.

    An agent folder is code: loading it unpickles ``vecnormalize.pkl`` and the objects in the
    model zip, which can run anything. Load only folders from sources you trust. A damaged folder
    (an unreadable zip, pickle or YAML, an unknown ``algo.txt``, a model/stats pair that does not
    match its ``best.yml``) is a :class:`UsageError` naming the file."""

    env_id = RESIDUAL_ID

    def __init__(self, path: str | os.PathLike) -> None:
        path = Path(path)
        if path.is_dir():
            path = path / "best_model.zip"
        if not path.is_file():
            raise UsageError(f"policy file not found: {path}")
        from stable_baselines3 import PPO, SAC, TD3

        algo = _read_algo(path)
        stats = path.with_name(
            path.stem.replace("best_model", "vecnormalize").replace("model", "vecnormalize") + ".pkl"
        )
        if path.stem == "best_model":
            _check_pair(path, stats)
        try:
            self.model = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo].load(str(path), device="cpu")
        except Exception as exc:  # noqa: BLE001 - zipfile, pickle, torch, SB3: one line naming the file
            raise UsageError(f"{path}: not a loadable {algo} model ({_one_line(exc)})") from None
        self.obs_rms = None
        if stats.is_file():
            try:
                with open(stats, "rb") as fh:
                    vn = pickle.load(fh)
                self.obs_rms, self.clip_obs, self.epsilon = vn.obs_rms, float(vn.clip_obs), float(vn.epsilon)
                self._normalize = vn._normalize_obs  # VecNormalize's, or a subclass's (symlog)
                shape = np.shape(self.obs_rms.mean)
            except Exception as exc:  # noqa: BLE001 - any unpickling failure
                raise UsageError(f"{stats}: not VecNormalize statistics ({_one_line(exc)})") from None
            if shape != self.model.observation_space.shape:
                raise UsageError(
                    f"{stats}: statistics of shape {shape}, the model observes "
                    f"{self.model.observation_space.shape}"
                )
        self.name = path.parent.name if path.stem == "best_model" else path.stem
        extra = path.with_name("env_kwargs.yml")
        self.env_kwargs = {}
        if extra.is_file():
            try:
                with open(extra, encoding="utf-8") as fh:
                    self.env_kwargs = yaml.safe_load(fh) or {}
            except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
                raise UsageError(f"{extra}: not YAML ({_one_line(exc)})") from None
            if not isinstance(self.env_kwargs, dict):
                raise UsageError(f"{extra}: must be a mapping of environment arguments")
        self.systems = (scenario_system(self.env_kwargs),)
        if self.env_kwargs:
            try:
                gym.make(scenario_env_id(RESIDUAL_ID, self.env_kwargs), **self.env_kwargs).close()
            except (TypeError, ValueError) as exc:
                raise UsageError(f"{extra}: {' '.join(str(exc).split())}") from None

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs, dtype=np.float64)
        if self.obs_rms is not None:
            obs = self._normalize(obs, self.obs_rms)
        action, _ = self.model.predict(obs.astype(np.float32), deterministic=True)
        return action, state


ALGOS = ("ppo", "sac", "td3")
#: Written by ``baselines.train_residual`` beside best_model.zip: the SHA-256 of the model and
#: of its vecnormalize.pkl, recorded before the pair is renamed into place.
PAIR_FILE = "best.yml"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}" if text else type(exc).__name__


def _sha256(path: Path) -> str:
    import hashlib

    with open(path, "rb") as fh:
        return hashlib.file_digest(fh, "sha256").hexdigest()


def _check_pair(model: Path, stats: Path) -> None:
    """Refuse a best_model.zip / vecnormalize.pkl pair that is not the one its best.yml records,
    and a model without the statistics its config.yml says it was trained with."""
    record = model.with_name(PAIR_FILE)
    if record.is_file():
        try:
            want = yaml.safe_load(record.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise UsageError(f"{record}: not YAML ({_one_line(exc)})") from None
        if not isinstance(want, dict):
            raise UsageError(f"{record}: must map best_model.zip and vecnormalize.pkl to their SHA-256")
        for f in (model, stats):
            if f.name in want and (not f.is_file() or _sha256(f) != want[f.name]):
                raise UsageError(
                    f"{f}: not the file {record.name} records (a save interrupted between the "
                    "model and its statistics?); use a checkpoint pair from checkpoints/ instead"
                )
    config = model.with_name("config.yml")
    if not stats.is_file() and config.is_file():
        try:
            normalize = (yaml.safe_load(config.read_text(encoding="utf-8")) or {}).get("normalize")
        except (OSError, UnicodeDecodeError, yaml.YAMLError, AttributeError):
            normalize = None
        if normalize:
            raise UsageError(f"{stats}: missing, and {config.name} says the model was trained normalised")


def _read_algo(path: Path) -> str:
    meta = path.with_name("algo.txt")
    if meta.is_file():
        try:
            algo = meta.read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError) as exc:
            raise UsageError(f"{meta}: unreadable ({_one_line(exc)})") from None
        if algo not in ALGOS:
            raise UsageError(f"{meta}: unknown algorithm {algo[:40]!r}; allowed: {', '.join(ALGOS)}")
        return algo
    for algo in ALGOS:
        if algo in path.name.lower() or algo in path.parent.name.lower():
            return algo
    return "ppo"


def make_policy(spec: str, env: gym.Env | None = None):
    """``zero``, ``ctc``, ``ctc+kf``, ``ctc+kfd``, ``lqr``, ``mpc``, an MPC variant
    (``mpc:block=1``, :func:`mpc_options`) or a path to a model file/folder."""
    if spec == "zero":
        return ZeroPolicy()
    if spec in ESTIMATED:
        return EstimatedControllerPolicy(ESTIMATED[spec])
    if spec == "ctc":
        return ReferenceControllerPolicy()
    if spec == "lqr":  # the cart-pole's own LQR there, the generic one on every other system
        from .lqr import lqr_policy

        if env is None:
            return _PerScenario(lqr_policy)
        pol = lqr_policy(env)
        pol.env_id = PLAIN_ID
        return pol
    if is_mpc(spec):
        import functools

        from .mpc import MPCPolicy

        kwargs = mpc_options(spec) if spec != "mpc" else {}
        return _PerScenario(functools.partial(MPCPolicy, **kwargs) if kwargs else MPCPolicy)
    return AgentPolicy(spec)


class _PerScenario:
    """A baseline built for each environment it acts on (MPC needs the scenario's force limit,
    LQR the scenario's system): :meth:`bind` gives the policy for one env. ``cls``: a class or a
    factory ``cls(env)``; its ``systems`` attribute (None when absent: every system)."""

    env_id = PLAIN_ID

    def __init__(self, cls) -> None:
        self.systems = getattr(cls, "systems", None)
        self.cls = cls
        self._by_env: dict[int, Any] = {}

    def bind(self, env: gym.Env):
        key = id(env)
        if key not in self._by_env:
            self._by_env[key] = self.cls(env)
        return self._by_env[key]


def shipped_agents() -> list[str]:
    return sorted(str(Path(p).parent) for p in glob.glob(str(MODEL_DIR / "*" / "best_model.zip")))


def rollout(env: gym.Env, policy, seed: int) -> EpisodeRecorder:
    """One deterministic episode; returns the recorder (metrics and time series)."""
    opts = env.unwrapped.options
    rec = EpisodeRecorder(opts.h, opts.plant_model, opts.system)
    obs, info = env.reset(seed=seed)
    rec.start(info)
    if hasattr(policy, "on_reset"):
        policy.on_reset(info)
    state, start = None, True
    while True:
        action, state = policy.predict(obs, state, np.array([start]), deterministic=True)
        start = False
        act = np.zeros(env.action_space.shape) + np.asarray(action).reshape(-1)  # zero policies: (1,)
        obs, _, terminated, truncated, info = env.step(act)
        rec.add(info)
        if terminated or truncated:
            return rec
