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
from ctc_gym.scoring import EpisodeRecorder

ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = Path(ctc_gym.__file__).resolve().parent / "configs" / "scenarios"  # bundled with ctc_gym
MODEL_DIR = ROOT / "baselines" / "models"
PLAIN_ID = "ctc_gym:CartPoleNatCoord-v0"
RESIDUAL_ID = "ctc_gym:CartPoleNatCoordResidual-v0"
#: Evaluation seeds start here; training and model selection use seeds below it.
HELD_OUT_SEED = 100_000


class UsageError(Exception):
    """A bad command-line argument: reported as one line, exit code 2."""


def scenario_names() -> list[str]:
    return bundled.scenario_names()


def load_scenario(name: str) -> dict[str, Any]:
    """The gymnasium.make kwargs of a scenario (ctc_gym/configs/scenarios/<name>.yaml)."""
    if name not in scenario_names():
        raise UsageError(f"unknown scenario {name!r}; known: {', '.join(scenario_names())}")
    try:
        return bundled.scenario(name)
    except ValueError as exc:
        raise UsageError(str(exc)) from None


class ZeroPolicy:
    """No force at all (on the plain env)."""

    env_id = PLAIN_ID

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (1,)), state


class ReferenceControllerPolicy:
    """The paper's controller: the zero residual on the residual env (identical to
    :class:`~ctc_gym.policies.ComputedTorquePolicy` on the plain env, tested)."""

    env_id = RESIDUAL_ID

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs)
        return np.zeros(obs.shape[:-1] + (1,)), state


class AgentPolicy:
    """A trained residual agent: an SB3 model file plus its observation-normalisation stats."""

    env_id = RESIDUAL_ID

    def __init__(self, path: str | os.PathLike) -> None:
        path = Path(path)
        if path.is_dir():
            path = path / "best_model.zip"
        if not path.is_file():
            raise UsageError(f"policy file not found: {path}")
        from stable_baselines3 import PPO, SAC, TD3

        algo = _read_algo(path)
        self.model = {"ppo": PPO, "sac": SAC, "td3": TD3}[algo].load(str(path), device="cpu")
        stats = path.with_name(
            path.stem.replace("best_model", "vecnormalize").replace("model", "vecnormalize") + ".pkl"
        )
        self.obs_rms = None
        if stats.is_file():
            with open(stats, "rb") as fh:
                vn = pickle.load(fh)
            self.obs_rms, self.clip_obs, self.epsilon = vn.obs_rms, vn.clip_obs, vn.epsilon
        self.name = path.parent.name if path.stem == "best_model" else path.stem
        extra = path.with_name("env_kwargs.yml")
        self.env_kwargs = {}
        if extra.is_file():
            with open(extra, encoding="utf-8") as fh:
                self.env_kwargs = yaml.safe_load(fh) or {}

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(obs, dtype=np.float64)
        if self.obs_rms is not None:
            obs = np.clip(
                (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon),
                -self.clip_obs,
                self.clip_obs,
            )
        action, _ = self.model.predict(obs.astype(np.float32), deterministic=True)
        return action, state


def _read_algo(path: Path) -> str:
    meta = path.with_name("algo.txt")
    if meta.is_file():
        return meta.read_text().strip()
    for algo in ("ppo", "sac", "td3"):
        if algo in path.name.lower() or algo in path.parent.name.lower():
            return algo
    return "ppo"


def make_policy(spec: str, env: gym.Env | None = None):
    """``zero``, ``ctc``, ``lqr``, ``mpc`` or a path to a model file/folder."""
    if spec == "zero":
        return ZeroPolicy()
    if spec == "ctc":
        return ReferenceControllerPolicy()
    if spec == "lqr":
        from .lqr import LQRTrackingPolicy

        pol = LQRTrackingPolicy(env or gym.make(PLAIN_ID))
        pol.env_id = PLAIN_ID
        return pol
    if spec == "mpc":
        from .mpc import MPCPolicy

        return _PerScenario(MPCPolicy)
    return AgentPolicy(spec)


class _PerScenario:
    """A baseline built for each environment it acts on (MPC needs the scenario's force limit):
    :meth:`bind` gives the policy for one env."""

    env_id = PLAIN_ID

    def __init__(self, cls) -> None:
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
    rec = EpisodeRecorder(opts.h, opts.plant_model)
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
