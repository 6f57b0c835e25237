"""Stable-Baselines3 adapter for the native vector environment.

SB3 has its own ``VecEnv`` API (4-tuple ``step``, the episode reset in the same step, the final
observation in ``infos[i]["terminal_observation"]``) and no adapter for
``gymnasium.vector.VectorEnv``. :class:`NativeVecEnv` provides it for
:class:`~ctc_gym.envs.vector.CartPoleNatCoordVectorEnv`, so that SB3 trains on N environments
stepped in one compiled call; it gives the same transitions as SB3's ``DummyVecEnv`` over N single
environments seeded alike (tested).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from .envs.vector import CartPoleNatCoordVectorEnv


class NativeVecEnv(VecEnv):
    """SB3 ``VecEnv`` over a :class:`CartPoleNatCoordVectorEnv` (``num_envs``, ``residual`` and
    the environment kwargs as there). ``seed(s)`` then ``reset()`` seeds sub-env i with s + i,
    as SB3's ``DummyVecEnv`` does."""

    def __init__(self, num_envs: int, residual: bool = True, **kwargs: Any) -> None:
        self.venv = CartPoleNatCoordVectorEnv(num_envs=num_envs, residual=residual, **kwargs)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self._seed: int | None = None
        self._actions: np.ndarray | None = None
        self.render_mode = None

    # ------------------------------------------------------------------ VecEnv API
    def reset(self) -> np.ndarray:
        obs, _ = self.venv.reset(seed=self._seed)
        self._seed = None
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64)

    def step_wait(self):
        obs, rewards, term, trunc, info = self.venv.step(self._actions)
        dones = term | trunc
        infos: list[dict[str, Any]] = [{} for _ in range(self.num_envs)]
        for key, val in info.items():
            if key.startswith("_"):
                continue
            mask = info.get(f"_{key}")
            for i in range(self.num_envs):
                if mask is None or mask[i]:
                    infos[i][key] = val[i]
        if dones.any():
            for i in np.flatnonzero(dones):
                infos[i]["terminal_observation"] = obs[i].copy()
                infos[i]["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
            obs = self.venv.reset_done(dones)
        return obs, rewards.astype(np.float32), dones, infos

    def seed(self, seed: int | None = None):
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def close(self) -> None:
        self.venv.close()

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.venv, attr_name) for _ in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        return [
            getattr(self.venv, method_name)(*method_args, **method_kwargs) for _ in self._get_indices(indices)
        ]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def _get_indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)
