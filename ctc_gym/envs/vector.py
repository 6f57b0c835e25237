"""Native vector environment: N plants (and controllers) stepped in one compiled, threaded call."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space
from numba import njit

from .._validation import bounded_int
from ..estimation import BatchEstimators
from ..models.base import System
from .batch import SimBatch
from .core import info_keys, termination_info
from .layout import (
    ObservationFilters,
    info_block,
    info_block_args,
    info_block_columns,
    observation_slices,
    observation_space,
    output_errors,
    table_columns,
)
from .options import parse_options, real_array, take_id_arguments
from .tables import reset_trajectory


@njit(cache=True)
def _take_actions(a, out, clipped):
    """Clip the (B, l) actions to [-1, 1] into ``out`` and flag the clipped rows; if a row has a
    non-finite entry, write nothing and return the number of such rows (the step is refused)."""
    bad = 0
    for b in range(a.shape[0]):
        for j in range(a.shape[1]):
            if not np.isfinite(a[b, j]):
                bad += 1
                break
    if bad:
        return bad
    for b in range(a.shape[0]):
        c = False
        for j in range(a.shape[1]):
            x = a[b, j]
            y = min(max(x, -1.0), 1.0)
            c = c or y != x
            out[b, j] = y
        clipped[b] = c
    return 0


@njit(cache=True)
def _end_step(active, rew, term, kstep, steps, time_limit, rewards, terminated, truncated, autoreset):
    """Rewards (the single env's sum of the terms), terminated/truncated flags of the sub-envs
    stepped (``active``; the others were reset), and who resets at the next step.

    Truncation as the single env under Gymnasium's ``TimeLimit``: the env's own end of the path
    (``steps``) truncates an episode that did not terminate, and ``time_limit`` (the
    ``max_episode_steps``) truncates whatever ``terminated`` is, as ``TimeLimit`` does."""
    for b in range(active.shape[0]):
        a = active[b]
        rewards[b] = rew[b, 0] + rew[b, 1] + rew[b, 2] if a else 0.0
        terminated[b] = a and term[b] != 0
        truncated[b] = a and ((term[b] == 0 and kstep[b] >= steps) or kstep[b] >= time_limit)
        autoreset[b] = terminated[b] or truncated[b]


#: ``residual`` not given (the class's own, or False for the generic class).
_UNSET: Any = object()

#: Largest accepted ``num_envs``.
MAX_NUM_ENVS = 65_536


class NatCoordVectorEnv(VectorEnv):
    """``num_envs`` copies of a registered system's environment (``system``, default
    :data:`ctc_gym.models.DEFAULT_SYSTEM`; ``residual=False`` the plain env, ``True`` the
    residual env), as one :class:`gymnasium.vector.VectorEnv`.

    Same arguments as the single env, plus ``num_envs`` and ``max_episode_steps`` (default:
    duration / h). Autoreset mode NEXT_STEP (as Gymnasium's own vector envs): the step after an
    episode ends resets that sub-env and returns its first observation with reward 0.
    ``reset(seed=s)`` seeds sub-env i with s + i, as ``SyncVectorEnv`` does; each sub-env then
    produces exactly the observations, rewards and flags of a single env seeded with s + i.
    ``info`` holds, for every key of the single env's info, an array over the sub-envs and the
    usual ``_key`` mask.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 100, "autoreset_mode": AutoresetMode.NEXT_STEP}
    _system: str | None = None
    _fixed_residual: bool | None = None

    def __init__(
        self,
        num_envs: int = 1,
        residual: Any = _UNSET,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        num_envs = bounded_int("num_envs", num_envs, 1, MAX_NUM_ENVS)
        if self._system is not None:  # a registered class: its id fixes system, residual, dtype
            if residual is not _UNSET:
                kwargs["residual"] = residual  # refused, naming it
            take_id_arguments(type(self).__name__, self._system, bool(self._fixed_residual), kwargs)
            residual = bool(self._fixed_residual)
        elif residual is _UNSET:
            residual = False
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
        #: Gymnasium's TimeLimit of the id (no limit without max_episode_steps): see _end_step.
        self._time_limit = np.iinfo(np.int64).max if max_episode_steps is None else steps
        self._sim = SimBatch(opts, self.num_envs)
        self._filters = ObservationFilters(opts, self.num_envs) if opts.observation_filters else None
        self._estimators = BatchEstimators(opts, self.num_envs) if opts.estimator is not None else None
        l = opts.nominal.l  # noqa: E741
        self.single_action_space = spaces.Box(-1.0, 1.0, shape=(l,), dtype=opts.action_dtype)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = observation_space(opts)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.obs_slices = observation_slices(opts)
        self._rngs: list[np.random.Generator] | None = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        self._autoreset_now = np.zeros(self.num_envs, dtype=bool)
        self._all_true = np.ones(self.num_envs, dtype=bool)
        self._all_true.setflags(write=False)
        self._clipped = np.zeros(self.num_envs, dtype=bool)
        self._info_rows, self._info_keys = info_keys(opts)
        self._masks: dict[tuple[bool, bool], dict[str, np.ndarray]] = {}
        self._info_columns = info_block_columns(opts)
        self._output_errors = output_errors(opts, self._info_keys)
        self._renderer = None

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._all_true.setflags(write=False)  # pickling does not keep the flag of the shared mask

    def reset(
        self,
        *,
        seed: int | list[int] | None = None,
        options: dict[str, Any] | list[dict[str, Any] | None] | None = None,
    ):
        """Reset every sub-env. ``seed``: one int (sub-env i gets seed + i) or a list of
        ``num_envs`` seeds. ``options``: ``{"trajectory": ...}`` for every sub-env, or a list of
        ``num_envs`` such dicts (or None: a sampled trajectory), one per sub-env."""
        if seed is not None:
            seeds = (
                list(seed) if isinstance(seed, (list, tuple)) else [seed + i for i in range(self.num_envs)]
            )
            if len(seeds) != self.num_envs:
                raise ValueError(f"seed list must have {self.num_envs} entries; got {len(seeds)}")
            self._rngs = [seeding.np_random(s)[0] for s in seeds]
        elif self._rngs is None:
            self._rngs = [seeding.np_random(None)[0] for _ in range(self.num_envs)]
        if isinstance(options, (list, tuple)):  # one options dict (or None) per sub-env
            if len(options) != self.num_envs:
                raise ValueError(f"options list must have {self.num_envs} entries; got {len(options)}")
            trajs = [reset_trajectory(opt, self.options) for opt in options]
        else:
            trajs = [reset_trajectory(options, self.options)] * self.num_envs
        for i in range(self.num_envs):
            self._sim.reset_env(i, self._rngs[i], trajs[i])
        self._autoreset[:] = False
        self._clipped = np.zeros(self.num_envs, dtype=bool)
        if self._estimators is not None:
            self._estimators.start(self._sim, slice(None))
        if self._filters is not None:
            self._filters.start(self._sim.obs, slice(None))
        return self._observations(), self._infos(None)

    def _observations(self) -> np.ndarray:
        obs = self._sim.obs
        full = obs.copy() if self._filters is None else self._filters.full(obs)
        return full if self._estimators is None else self._estimators.full(full)

    def step(self, actions):
        sim = self._sim
        if self._rngs is None:
            raise ResetNeeded("call reset() before step()")
        a = real_array("actions", actions)
        if a.size != self.num_envs * sim.l:
            raise ValueError(f"actions must have shape ({self.num_envs}, {sim.l}); got {a.shape}")
        a = a.reshape(self.num_envs, sim.l)
        clipped = np.empty(self.num_envs, dtype=bool)
        if _take_actions(a, sim.act, clipped):
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions must be finite; sub-env(s) {bad} got non-finite values")
        self._clipped = clipped
        active = ~self._autoreset
        est = self._estimators
        if est is not None:
            est.before_step(sim)
        sim.step_all(active)
        if est is not None:
            est.step(sim, active)
        self._autoreset_now = self._autoreset.copy()
        for i in np.flatnonzero(self._autoreset):
            sim.reset_env(int(i), self._rngs[i], None)
        if est is not None:
            est.start(sim, self._autoreset_now)
        B = self.num_envs
        rewards = np.empty(B)
        terminated = np.empty(B, dtype=bool)
        truncated = np.empty(B, dtype=bool)
        _end_step(
            active,
            sim.rew,
            sim.term,
            sim.kstep,
            self.options.steps,
            self._time_limit,
            rewards,
            terminated,
            truncated,
            self._autoreset,
        )
        infos = self._infos(terminated)
        if self._filters is not None:  # the sub-envs stepped update, those reset now start
            self._filters.update(sim.obs, active)
            self._filters.start(sim.obs, self._autoreset_now)
        return self._observations(), rewards, terminated, truncated, infos

    def reset_done(self, mask: np.ndarray) -> np.ndarray:
        """Reset now the sub-envs in ``mask`` that ended at the last step (instead of at the next
        step), drawing from their own generators; returns the whole observation batch. Used by
        :class:`ctc_gym.sb3.NativeVecEnv`, whose SB3 semantics reset in the same step."""
        rows = np.flatnonzero(np.asarray(mask, dtype=bool))
        for i in rows:
            self._sim.reset_env(int(i), self._rngs[i], None)
            self._autoreset[i] = False
        if self._estimators is not None:
            self._estimators.start(self._sim, rows)
        if self._filters is not None:
            self._filters.start(self._sim.obs, rows)
        return self._observations()

    def _info_block(self) -> np.ndarray:
        """The float info entries of every sub-env at the current instant, (num_envs, K)."""
        sim = self._sim
        blk = np.empty((self.num_envs, self._info_rows))
        info_block(*info_block_args(blk, sim, self._info_columns))
        if self._output_errors is not None:  # outputs that are not coordinates
            self._output_errors(blk, sim.q, sim._tab, sim.pidx, sim.kstep)
        return blk

    def output_errors(self) -> np.ndarray:
        """The true output errors of every sub-env now, (num_envs, l), in the outputs' units (the
        ``<output>_error`` entries of ``info``, in the order of the system's outputs), without
        building the info."""
        at = dict(self._info_keys)
        return self._info_block()[:, [at[f"{o.name}_error"] for o in self.options.system.outputs]]

    def _infos(self, terminated: np.ndarray | None) -> dict[str, Any]:
        """The info of a step that ended the sub-envs in ``terminated``, or of a reset (None)."""
        reset = terminated is None
        sim = self._sim
        B = self.num_envs
        blk = self._info_block()
        info: dict[str, Any] = {key: blk[:, at] for key, at in self._info_keys}
        info["saturated"] = sim.sat.copy()
        if self.options.residual:
            info["newton_iterations"] = sim.stats[:, 0].astype(np.int64)
            info["newton_converged"] = sim.stats[:, 3] > 0
        if not reset:
            info["action_clipped"] = self._clipped
            if terminated.any():  # termination_reason (and an old name the system keeps)
                columns: dict[str, np.ndarray] = {}
                for i in np.flatnonzero(terminated):
                    for key, value in termination_info(self.options.system, int(sim.term[i])).items():
                        columns.setdefault(key, np.full(B, None, dtype=object))[i] = value
                for key, col in columns.items():
                    info[key] = col
                    info[f"_{key}"] = np.array([v is not None for v in col])
        fresh = self._all_true if reset else self._autoreset_now
        if self.options.randomize_plant is not None and fresh.any():
            # the draws of the sub-envs that started an episode (at reset, or autoreset now)
            rows = [sim.plant_info(int(i)) if fresh[i] else None for i in range(B)]
            keys = next(r for r in rows if r is not None)
            plant = {}
            for key in keys:
                col = [r[key] if r is not None else None for r in rows]
                plant[key] = np.array(col, dtype=object if key == "force_limit" else float)
                plant[f"_{key}"] = fresh.copy()
            info["plant"], info["_plant"] = plant, fresh.copy()
        kind = (reset, "termination_reason" in info)  # what the keys depend on
        masks = self._masks.get(kind)
        if masks is None:
            masks = {f"_{k}": self._all_true for k in info if not k.startswith("_") and f"_{k}" not in info}
            self._masks[kind] = masks
        info.update(masks)  # shared, read-only: every sub-env has these keys
        return info

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer("rgb_array", self.metadata["render_fps"], self.options.system)
        sim = self._sim
        cols = table_columns(self.options.nominal)["pos"]
        frames = []
        for i in range(self.num_envs):
            row = sim._tab[sim.pidx[i], min(int(sim.kstep[i]), self.options.steps)]
            frames.append(
                self._renderer.draw(
                    sim.q[i], row[cols], sim.applied[i], t=float(sim.kstep[i]) * self.options.h
                )
            )
        return np.stack(frames)

    def close_extras(self, **kwargs: Any) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def vector_class(system: System, residual: bool) -> type[NatCoordVectorEnv]:
    """The ``vector_entry_point`` class of ``system``'s plain or residual id (made once, kept in
    this module so that its instances pickle by name)."""
    from .env import LazyManual

    name = f"{system.env_name(residual)}VectorEnv"
    cls = globals().get(name)
    if cls is None or cls._system != system.name:
        body = {
            "__doc__": LazyManual(system, residual, kind="vector"),
            "_system": system.name,
            "_fixed_residual": residual,
            "__module__": __name__,
        }
        cls = type(name, (NatCoordVectorEnv,), body)
        globals()[name] = cls
    return cls
