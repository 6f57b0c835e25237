"""Stable-Baselines3 adapter for the native vector environment.

SB3 has its own ``VecEnv`` API (4-tuple ``step``, the episode reset in the same step, the final
observation in ``infos[i]["terminal_observation"]``) and no adapter for
``gymnasium.vector.VectorEnv``. :class:`NativeVecEnv` provides it for
:class:`~ctc_gym.envs.vector.NatCoordVectorEnv`, so that SB3 trains on N environments
stepped in one compiled call; it gives the same transitions as SB3's ``DummyVecEnv`` over N
single environments seeded alike, each wrapped in SB3's ``Monitor`` (tested).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from .envs.vector import NatCoordVectorEnv
from .models.base import REGISTRY

#: Wrappers of a ``gymnasium.make`` + ``Monitor`` env whose behaviour the adapter has built in: the
#: reset-before-step order and Monitor's episode statistics. (No ``TimeLimit``: the environments
#: end their episodes themselves, and ``gymnasium.make`` adds none for them.)
_BUILT_IN_WRAPPERS: tuple[type, ...] = (Monitor, OrderEnforcing)


def _split_info(info: dict[str, Any], num: int) -> list[dict[str, Any]]:
    """A vector env's info (arrays over the sub-envs, ``_key`` masks) as one dict per sub-env."""
    out: list[dict[str, Any]] = [{} for _ in range(num)]
    for key, val in info.items():
        if key.startswith("_"):
            continue
        mask = info.get(f"_{key}")
        parts = _split_info(val, num) if isinstance(val, dict) else None  # nested, as Gymnasium's
        for i in range(num):
            if mask is None or mask[i]:
                out[i][key] = parts[i] if parts is not None else val[i]
    return out


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`NatCoordVectorEnv` (``num_envs``, ``residual``,
    ``render_mode`` and the environment kwargs as there).

    It behaves as SB3's ``DummyVecEnv`` over ``Monitor(gymnasium.make(id, **kwargs))`` of the
    matching single env:

    - ``seed(s)`` then ``reset()`` seeds sub-env i with s + i; ``set_options(opts)`` (one dict for
      all, or a list of one dict per sub-env, e.g. ``{"trajectory": {...}}``) applies to the next
      ``reset()`` only; ``reset_infos`` holds each sub-env's reset info.
    - Episode statistics are built in: at the end of an episode ``infos[i]["episode"]`` is
      ``{"r": return, "l": length [steps], "t": seconds since construction}``, as ``Monitor``
      writes it, so ``evaluate_policy`` and SB3's ``ep_rew_mean`` log work on the bare adapter;
      ``env_is_wrapped(Monitor)`` (and ``OrderEnforcing``) is therefore True.
      Wrap it in ``VecMonitor`` only for what ``Monitor`` adds beyond that: a ``monitor.csv``
      log (``filename=``) or extra ``info_keywords``; VecMonitor's entry replaces the built-in one
      with the same return and length.
    - ``get_attr("spec")`` is the single env's ``EnvSpec`` with these kwargs (``gymnasium.make``
      of it builds one sub-env); other attributes are read from the vector env.
    - With ``render_mode="rgb_array"``, ``get_images()`` gives one (400, 600, 3) uint8 frame per
      sub-env and ``render()`` their tiling, so ``VecVideoRecorder`` records it.
    """

    def __init__(
        self, num_envs: int, residual: bool = True, render_mode: str | None = None, **kwargs: Any
    ) -> None:
        kwargs.setdefault("action_dtype", "float32")  # as the -v1 ids
        self.venv = NatCoordVectorEnv(num_envs=num_envs, residual=residual, render_mode=render_mode, **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.metadata = dict(self.venv.metadata, render_modes=self.metadata["render_modes"])
        if render_mode is not None:  # gymnasium.make passes it with the kwargs
            kwargs = dict(kwargs, render_mode=render_mode)
        self._spec = self._make_spec(residual, kwargs)
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        self._t_start = time.time()
        self._ep_return = np.zeros(self.num_envs)
        self._ep_length = np.zeros(self.num_envs, dtype=np.int64)

    @staticmethod
    def _make_spec(residual: bool, kwargs: dict[str, Any]) -> gym.envs.registration.EnvSpec | None:
        """The registered spec of the matching single env, with ``kwargs`` as ``gymnasium.make``
        would merge them (``max_episode_steps`` goes to the spec's own field)."""
        sys_ = REGISTRY.get(kwargs.get("system", "cartpole"))
        stem = sys_.env_name(bool(residual)) if sys_ is not None else None
        version = "v1" if kwargs.get("action_dtype", "float64") in ("float32", np.float32) else "v0"
        env_id = f"{stem}-{version}"
        if stem is None or env_id not in gym.registry:
            return None
        spec = gym.spec(env_id)
        kw = dict(kwargs)
        steps = kw.pop("max_episode_steps", None)
        return dataclasses.replace(
            spec,
            kwargs={**spec.kwargs, **kw},
            max_episode_steps=spec.max_episode_steps if steps is None else int(steps),
        )

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        options = None
        if any(self._options):
            options = [opt or None for opt in self._options]
        obs, info = self.venv.reset(seed=self._seed, options=options)
        self._seed = None
        self._reset_options()
        self.reset_infos = self._with_trajectory(_split_info(info, self.num_envs), range(self.num_envs))
        self._ep_return[:] = 0.0
        self._ep_length[:] = 0
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self):
        obs, rewards, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        infos = _split_info(info, self.num_envs)
        self._ep_return += rewards
        self._ep_length += 1
        if dones.any():
            elapsed = round(time.time() - self._t_start, 6)
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                infos[i]["episode"] = {
                    "r": round(float(self._ep_return[i]), 6),
                    "l": int(self._ep_length[i]),
                    "t": elapsed,
                }
            self._ep_return[dones] = 0.0
            self._ep_length[dones] = 0
            obs = self.venv.reset_done(dones)
            done = np.flatnonzero(dones)
            fresh = self._with_trajectory(_split_info(self.venv._infos(None), self.num_envs), done)
            for i in done:
                self.reset_infos[i] = fresh[i]
        return obs, rewards.astype(np.float32), dones, infos

    def _with_trajectory(self, infos: list[dict[str, Any]], indices) -> list[dict[str, Any]]:
        """Add to the reset infos of sub-envs ``indices`` their episode's trajectory (as the
        single env's reset info has it)."""
        for i in indices:
            infos[i]["trajectory"] = self.venv._sim.entries[i]["trajectory"].to_dict()
        return infos

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def get_images(self) -> Sequence[np.ndarray | None]:
        """One (H, W, 3) uint8 frame per sub-env (``render_mode="rgb_array"``), else Nones."""
        frames = self.venv.render()
        if frames is None:
            return [None for _ in range(self.num_envs)]
        return list(frames)

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        value = self._spec if attr_name == "spec" else getattr(self.venv, attr_name)
        return [value for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [
            getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices=None) -> list[bool]:
        """True where ``wrapper_class`` is (a base of) a wrapper whose behaviour is built in:
        ``Monitor``, ``OrderEnforcing`` (see the class docstring)."""
        wrapped = any(issubclass(cls, wrapper_class) for cls in _BUILT_IN_WRAPPERS)
        return [wrapped for _ in self._get_indices(indices)]

    def _get_indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)


class LogTrackingReward(VecEnvWrapper):
    """Train on r = −Σᵢ log(1 + (eᵢ/s)²) + reward_effort instead of the environment's reward, with
    eᵢ the true output errors of each step's ``info`` (``<output>_error`` [m]) and s =
    ``scale`` [m].

    Why: with plants, force limits and delays drawn per episode (``randomize_plant``), the
    quadratic tracking reward of a saturated episode (errors of centimetres) is 10⁴ times that of
    an unsaturated one (tenths of a millimetre): an agent then learns the saturated episodes only
    and is free to do harm in the others. The logarithm weighs a relative improvement alike at
    every scale. Wrap the training env only; validation and evaluation keep the env's reward.
    """

    def __init__(self, venv: VecEnv, scale: float = 5e-4) -> None:
        if not (isinstance(scale, (int, float)) and 1e-6 <= scale <= 1.0):
            raise ValueError(f"scale must be in [1e-06, 1] m; got {scale!r}")
        super().__init__(venv)
        self.scale = float(scale)
        self._keys: list[str] | None = None

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rew, done, infos = self.venv.step_wait()
        if self._keys is None:
            self._keys = [k for k in infos[0] if k.endswith("_error")]
        rew = np.array(rew, dtype=np.float32)
        for i, info in enumerate(infos):
            errs = np.array([info[k] for k in self._keys], dtype=np.float64) / self.scale
            rew[i] = -float(np.sum(np.log1p(errs * errs))) + float(info["reward_effort"])
        return obs, rew, done, infos
