"""Native vector environment: N plants (and controllers) stepped in one compiled, threaded call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .core import (
    TERMINATION_REASONS,
    SimBatch,
    info_columns,
    layout,
    observation_slices,
    observation_space,
    parse_options,
    reset_trajectory,
)


class CartPoleNatCoordVectorEnv(VectorEnv):
    """``num_envs`` copies of :class:`~ctc_gym.envs.CartPoleNatCoordEnv` (``residual=False``) or
    of the residual env (``residual=True``), as one :class:`gymnasium.vector.VectorEnv`; with
    ``system="crane_hoist"`` the same for the crane environments.

    Same arguments as the single env, plus ``num_envs`` and ``max_episode_steps`` (default:
    duration / h). Autoreset mode NEXT_STEP (as Gymnasium's own vector envs): the step after an
    episode ends resets that sub-env and returns its first observation with reward 0.
    ``reset(seed=s)`` seeds sub-env i with s + i, as ``SyncVectorEnv`` does; each sub-env then
    produces exactly the observations, rewards and flags of a single env seeded with s + i.
    ``info`` holds, for every key of the single env's info, an array over the sub-envs and the
    usual ``_key`` mask.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        num_envs: int = 1,
        residual: bool = False,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1; got {num_envs!r}")
        self.options = parse_options(
            bool(residual), self.metadata["render_modes"], render_mode=render_mode, **kwargs
        )
        opts = self.options
        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / opts.h)))
        steps = opts.steps if max_episode_steps is None else int(max_episode_steps)
        if steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1; got {max_episode_steps!r}")
        self._limit = min(steps, opts.steps)
        self._sim = SimBatch(opts, self.num_envs)
        l = opts.nominal.l  # noqa: E741
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(l,), dtype=np.float64)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = observation_space(opts)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.obs_slices = observation_slices(opts)
        self._rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._all = np.ones(self.num_envs, dtype=bool)
        self._all_true = np.ones(self.num_envs, dtype=bool)
        self._all_true.setflags(write=False)
        self._clipped = np.zeros(self.num_envs, dtype=bool)
        self._err_cols, self._ref_cols = info_columns(opts.nominal)
        self._force_ref_cols = layout(opts.nominal)["force_ref"]
        self._renderer = None

    def reset(self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            seeds = (
                list(seed) if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries; got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        elif self._rngs is None:
            self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        traj = reset_trajectory(options, self.options)
        for i in range(self.num_envs):
            self._sim.reset_env(i, self._rngs[i], traj)
        self._autoreset[:] = False
        self._clipped[:] = False
        return self._sim.obs.copy(), self._infos(self._all, reset=True)

    def step(self, actions):
        sim = self._sim
        a = np.asarray(actions, dtype=np.float64)
        if a.size != self.num_envs * sim.l:
            raise ValueError(f"actions must have shape ({self.num_envs}, {sim.l}); got {a.shape}")
        a = a.reshape(self.num_envs, sim.l)
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions must be finite; sub-env(s) {bad} got non-finite values")
        self._clipped = ((a > 1.0) | (a < -1.0)).any(axis=1)
        np.clip(a, -1.0, 1.0, out=sim.act)
        active = ~self._autoreset
        sim.step_all(active)
        for i in np.flatnonzero(self._autoreset):
            sim.reset_env(int(i), self._rngs[i], None)
        rew = sim.rew
        rewards = np.where(active, rew[:, 0] + rew[:, 1] + rew[:, 2], 0.0)  # as the single env sums
        terminated = (sim.term != 0) & active
        truncated = (sim.kstep >= self._limit) & ~terminated & active
        infos = self._infos(active)
        self._autoreset = terminated | truncated
        return sim.obs.copy(), rewards, terminated, truncated, infos

    def reset_done(self, mask: np.ndarray) -> np.ndarray:
        """Reset now the sub-envs in ``mask`` that ended at the last step (instead of at the next
        step), drawing from their own generators; returns the whole observation batch. Used by
        :class:`ctc_gym.sb3.NativeVecEnv`, whose SB3 semantics reset in the same step."""
        for i in np.flatnonzero(np.asarray(mask, dtype=bool)):
            self._sim.reset_env(int(i), self._rngs[i], None)
            self._autoreset[i] = False
        return self._sim.obs.copy()

    def _infos(self, active: np.ndarray, reset: bool = False) -> dict[str, Any]:
        sim = self._sim
        opts = self.options
        B = self.num_envs
        rows = sim._tab[sim.pidx, np.minimum(sim.kstep, opts.steps)]
        one = sim.l == 1
        info: dict[str, Any] = {
            "t": sim.kstep * opts.h,
            "q": sim.q.copy(),
            "qdot": sim.v.copy(),
            "force_applied": sim.applied[:, 0].copy() if one else sim.applied.copy(),
            "saturated": sim.sat.copy(),
            "constraint_residual": sim.cres.copy(),
            "reward_tracking": sim.rew[:, 0].copy(),
            "reward_swing": sim.rew[:, 1].copy(),
            "reward_effort": sim.rew[:, 2].copy(),
        }
        for key, c, col in self._err_cols:
            info[key] = sim.q[:, c] - rows[:, col]
        for key, col in self._ref_cols:
            info[key] = rows[:, col].copy()
        fref = rows[:, self._force_ref_cols]
        info["force_ref"] = fref[:, 0].copy() if one else fref.copy()
        if opts.residual:
            info["force_reference"] = sim.uctc[:, 0].copy() if one else sim.uctc.copy()
            info["newton_iterations"] = sim.stats[:, 0].astype(np.int64)
            info["newton_residual"] = sim.stats[:, 1].copy()
            info["newton_converged"] = sim.stats[:, 3] > 0
        if not reset:
            info["action_clipped"] = self._clipped.copy()
            ended = (sim.term != 0) & active
            if ended.any():
                reasons = np.full(B, None, dtype=object)
                for i in np.flatnonzero(ended):
                    reasons[i] = TERMINATION_REASONS[int(sim.term[i])]
                info["termination_reason"] = reasons
                info["_termination_reason"] = ended
        for key in list(info):
            if not key.startswith("_") and f"_{key}" not in info:
                info[f"_{key}"] = self._all_true  # shared, read-only: every sub-env has the key
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer("rgb_array", self.metadata["render_fps"])
        sim = self._sim
        cols = layout(self.options.nominal)["pos"]
        frames = []
        for i in range(self.num_envs):
            row = sim._tab[sim.pidx[i], min(int(sim.kstep[i]), self.options.steps)]
            points = self.options.plant_model.render_points(sim.q[i], row[cols])
            frames.append(
                self._renderer.draw(
                    points, force=float(sim.applied[i, 0]), t=float(sim.kstep[i]) * self.options.h
                )
            )
        return np.stack(frames)

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_vector(num_envs: int = 1, **kwargs: Any) -> CartPoleNatCoordVectorEnv:
    """``vector_entry_point`` of CartPoleNatCoord-v0."""
    return CartPoleNatCoordVectorEnv(num_envs=num_envs, residual=False, **kwargs)


def make_residual_vector(num_envs: int = 1, **kwargs: Any) -> CartPoleNatCoordVectorEnv:
    """``vector_entry_point`` of CartPoleNatCoordResidual-v0."""
    return CartPoleNatCoordVectorEnv(num_envs=num_envs, residual=True, **kwargs)


def make_crane_vector(num_envs: int = 1, **kwargs: Any) -> CartPoleNatCoordVectorEnv:
    """``vector_entry_point`` of CraneHoistNatCoord-v0."""
    return CartPoleNatCoordVectorEnv(num_envs=num_envs, residual=False, system="crane_hoist", **kwargs)


def make_crane_residual_vector(num_envs: int = 1, **kwargs: Any) -> CartPoleNatCoordVectorEnv:
    """``vector_entry_point`` of CraneHoistNatCoordResidual-v0."""
    return CartPoleNatCoordVectorEnv(num_envs=num_envs, residual=True, system="crane_hoist", **kwargs)
