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
import math
import time
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import OrderEnforcing
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecNormalize
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvWrapper

from .envs.vector import NatCoordVectorEnv
from .models import DEFAULT_SYSTEM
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
        self._env_kwargs = dict(kwargs)  # what a copy of this env is built with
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
        sys_ = REGISTRY.get(kwargs.get("system", DEFAULT_SYSTEM))
        stem = sys_.env_name(bool(residual)) if sys_ is not None else None
        version = "v1" if kwargs.get("action_dtype", "float64") in ("float32", np.float32) else "v0"
        env_id = f"{stem}-{version}"
        if stem is None or env_id not in gym.registry:
            return None
        spec = gym.spec(env_id)
        kw = dict(kwargs)
        kw.pop("action_dtype", None)  # the spec's version fixes it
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

    ``residual_penalty`` w replaces the environment's effort term (which weighs the whole applied
    force, the controller's included: under sensor noise that is tens of newtons the agent cannot
    change) by −w Σ aᵢ², on the agent's own action a ∈ [−1, 1]: a pull towards the controller alone.
    """

    def __init__(self, venv: VecEnv, scale: float = 5e-4, residual_penalty: float | None = None) -> None:
        if not (isinstance(scale, (int, float)) and 1e-6 <= scale <= 1.0):
            raise ValueError(f"scale must be in [1e-06, 1] m; got {scale!r}")
        if residual_penalty is not None and not (
            isinstance(residual_penalty, (int, float)) and 0.0 <= residual_penalty <= 1e3
        ):
            raise ValueError(f"residual_penalty must be in [0, 1000] or None; got {residual_penalty!r}")
        super().__init__(venv)
        self.scale = float(scale)
        self.residual_penalty = None if residual_penalty is None else float(residual_penalty)
        self._keys: list[str] | None = None
        self._actions = np.zeros((venv.num_envs, 1))

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        self.venv.step_async(actions)

    def reset(self) -> np.ndarray:
        return self.venv.reset()

    def step_wait(self):
        obs, rew, done, infos = self.venv.step_wait()
        if self._keys is None:
            self._keys = [k for k in infos[0] if k.endswith("_error")]
        rew = np.array(rew, dtype=np.float32)
        for i, info in enumerate(infos):
            errs = np.array([info[k] for k in self._keys], dtype=np.float64) / self.scale
            if self.residual_penalty is None:
                effort = float(info["reward_effort"])
            else:
                effort = -self.residual_penalty * float(np.sum(self._actions[i] ** 2))
            rew[i] = -float(np.sum(np.log1p(errs * errs))) + effort
        return obs, rew, done, infos


def _native(venv: VecEnv) -> NativeVecEnv:
    inner = venv
    while not isinstance(inner, NativeVecEnv):
        if not hasattr(inner, "venv"):
            raise TypeError(f"expected a NativeVecEnv (possibly wrapped); got {type(venv).__name__}")
        inner = inner.venv
    return inner


def _generator(state: dict[str, Any]) -> np.random.Generator:
    bit = getattr(np.random, state["bit_generator"])()
    bit.state = state
    return np.random.Generator(bit)


class ControllerRelativeReward(VecEnvWrapper):
    """Train on how much better than the controller alone the agent does, step by step:

        r = Σᵢ log(1 + (eᵢᶜ/s)²) − Σᵢ log(1 + (eᵢ/s)²) − w Σⱼ aⱼ²,

    with eᵢ the agent's true output errors (``<output>_error`` of each step's ``info`` [m]), eᵢᶜ
    those of a shadow copy of the same episode driven by the controller alone (zero action), s =
    ``scale`` [m] and w = ``residual_penalty`` on the agent's action a ∈ [−1, 1].

    The shadow runs the same plant, force limit, delay, path and sensor-noise sequence as the
    agent's episode (each of its episodes is drawn from a copy of the agent sub-env's generator,
    taken before the agent's episode was drawn); a zero policy therefore earns exactly 0 at every
    step (tested). If the controller alone terminates first, its errors stay at their last values
    for the rest of the agent's episode.

    Why: with plants, force limits, delays and sensor noise drawn per episode the return's
    variance is that of the episodes, most of which the agent's bounded residual can barely
    change (a noisy, saturated controller); the difference to the controller on the *same*
    episode removes it, and its sum is the log-ratio of the two errors, the quantity the relative
    validation score measures. It doubles the simulation (the shadow steps with the agent), a few
    per cent of PPO's time per step. Wrap the training env only (a seeded :class:`NativeVecEnv`,
    possibly inside ``VecMonitor``); validation and evaluation keep the env's reward.
    """

    def __init__(self, venv: VecEnv, scale: float = 5e-4, residual_penalty: float = 0.0) -> None:
        if not (isinstance(scale, (int, float)) and 1e-6 <= scale <= 1.0):
            raise ValueError(f"scale must be in [1e-06, 1] m; got {scale!r}")
        if not (isinstance(residual_penalty, (int, float)) and 0.0 <= residual_penalty <= 1e3):
            raise ValueError(f"residual_penalty must be in [0, 1000]; got {residual_penalty!r}")
        super().__init__(venv)
        native = _native(venv)
        if not native.venv.options.residual:
            raise ValueError("ControllerRelativeReward needs a residual env (residual=True)")
        self._native = native
        kwargs = dict(native._env_kwargs, residual=True)
        self._shadow = NatCoordVectorEnv(num_envs=venv.num_envs, **kwargs)
        self.scale = float(scale)
        self.residual_penalty = float(residual_penalty)
        names = [q.name for q in native.venv.options.system.outputs]
        self._keys = [f"{n}_error" for n in names]
        self._ctc_err = np.zeros((venv.num_envs, len(names)))
        self._frozen = np.zeros(venv.num_envs, dtype=bool)
        self._states: list[dict[str, Any]] = []
        self._actions = np.zeros((venv.num_envs, 1))

    def _shadow_errors(self) -> np.ndarray:
        return self._shadow.output_errors()

    def reset(self) -> np.ndarray:
        agent = self._native.venv
        seed = self._native._seed
        if seed is None and agent._rngs is None:
            raise ValueError("ControllerRelativeReward needs a seeded env: call seed(s) before reset()")
        before = None if seed is not None else [r.bit_generator.state for r in agent._rngs]
        obs = self.venv.reset()
        if seed is not None:
            self._shadow.reset(seed=seed)
        else:
            self._shadow._rngs = [_generator(s) for s in before]
            self._shadow.reset()
        self._states = [r.bit_generator.state for r in agent._rngs]
        self._frozen[:] = False
        self._ctc_err = self._shadow_errors()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1)
        self.venv.step_async(actions)

    def step_wait(self):
        obs, rew, done, infos = self.venv.step_wait()
        sim = self._shadow._sim
        sim.act[:] = 0.0
        sim.step_all(~self._frozen)
        live = ~self._frozen
        self._ctc_err[live] = self._shadow_errors()[live]
        self._frozen |= sim.term != 0
        s2 = self.scale * self.scale
        rew = np.empty(self.num_envs, dtype=np.float32)
        for i, info in enumerate(infos):
            mine = sum(math.log1p(info[k] * info[k] / s2) for k in self._keys)
            ctc = float(np.sum(np.log1p(self._ctc_err[i] ** 2 / s2)))
            rew[i] = ctc - mine - self.residual_penalty * float(np.sum(self._actions[i] ** 2))
        agent = self._native.venv
        for i in np.flatnonzero(done):  # the agent's next episode was drawn: the shadow's too
            sim.reset_env(int(i), _generator(self._states[i]), None)
            self._states[i] = agent._rngs[i].bit_generator.state
            self._frozen[i] = False
        if done.any():
            self._ctc_err[done] = self._shadow_errors()[done]
        return obs, rew, done, infos


#: Typical magnitudes of an observation entry by its unit, for :class:`SymlogVecNormalize`: a
#: millimetre, a milliradian, a tenth of a newton (a hundredth of a newton-metre); each "/s"
#: multiplies by ten (a millimetre error changing at a centimetre per second).
UNIT_SCALES = {"m": 1e-3, "rad": 1e-3, "N": 0.1, "N·m": 0.01, "1": 1.0}


def unit_scale(unit: str) -> float:
    """The :data:`UNIT_SCALES` magnitude of ``unit`` (``"m/s^2"`` → 0.1); 1 for other units."""
    base, _, rest = unit.partition("/")
    if base not in UNIT_SCALES:
        return 1.0
    power = {"": 0, "s": 1, "s^2": 2}.get(rest)
    return UNIT_SCALES[base] * 10.0**power if power is not None else 1.0


def observation_scales(venv: VecEnv) -> np.ndarray:
    """Per-entry scales [their units] of a :class:`NativeVecEnv`'s observation, from its layout."""
    from .envs.layout import observation_labels

    return np.array([unit_scale(u) for _, u in observation_labels(_native(venv).venv.options)])


def symlog(x: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """sign(x) · log(1 + |x| / s), entry by entry: linear within the scale, logarithmic beyond."""
    return np.sign(x) * np.log1p(np.abs(x) / scales)


class _SymlogStats(RunningMeanStd):
    """Running mean and variance of symlog(x) (what :class:`SymlogVecNormalize` normalises)."""

    def __init__(self, scales: np.ndarray, epsilon: float = 1e-4) -> None:
        super().__init__(epsilon=epsilon, shape=scales.shape)
        self.scales = scales

    def update(self, arr: np.ndarray) -> None:
        super().update(symlog(np.asarray(arr, dtype=np.float64), self.scales))


class SymlogVecNormalize(VecNormalize):
    """SB3's ``VecNormalize`` of y = symlog(x, s) instead of x (``scales`` s, one per entry; by
    default :func:`observation_scales`).

    Why: under sensor noise drawn per episode the controller's force and the measured rates of a
    noisy episode are 10²–10³ times those of a clean one. Running statistics of x are then set by
    the noisy episodes and squash the clean ones to a constant; those of symlog(x) are not. The
    statistics, the scales and the transform pickle with the object (``save``/``load`` as
    ``VecNormalize``), so an agent's ``vecnormalize.pkl`` applies it wherever it is loaded.
    """

    def __init__(self, venv: VecEnv, scales: np.ndarray | None = None, **kwargs: Any) -> None:
        super().__init__(venv, **kwargs)
        scales = observation_scales(venv) if scales is None else np.asarray(scales, dtype=np.float64)
        if scales.shape != self.observation_space.shape or not np.all(scales > 0):
            raise ValueError(f"scales must be {self.observation_space.shape} positive numbers; got {scales}")
        self.scales = scales
        self.obs_rms = _SymlogStats(scales)

    def _normalize_obs(self, obs: np.ndarray, obs_rms: RunningMeanStd) -> np.ndarray:
        return super()._normalize_obs(symlog(obs, self.scales), obs_rms)

    def _unnormalize_obs(self, obs: np.ndarray, obs_rms: RunningMeanStd) -> np.ndarray:
        y = super()._unnormalize_obs(obs, obs_rms)
        return np.sign(y) * np.expm1(np.abs(y)) * self.scales


class FrozenStats(RunningMeanStd):
    """Observation statistics that training does not update (``normalize: {freeze_obs: true}``):
    an agent fine-tuned on a wider task keeps the input scaling its network was trained with.

    Why: the running statistics of a randomised task are set by its large-error episodes (a
    force limit, centimetres of error) and squash the sub-millimetre errors of a nominal episode
    to a constant, so the network can no longer resolve them; frozen statistics of an agent
    trained on the nominal plant keep them resolved."""

    @classmethod
    def of(cls, stats: RunningMeanStd) -> FrozenStats:
        out = cls(epsilon=1e-4, shape=np.shape(stats.mean))
        out.mean, out.var, out.count = np.copy(stats.mean), np.copy(stats.var), stats.count
        return out

    def update(self, arr: np.ndarray) -> None:
        return None
