"""One Gymnasium environment for every registered system: :class:`NatCoordEnv`.

Each registered system gets two classes made from it, ``<Stem>NatCoordEnv`` (the plain env:
the action is the input) and ``<Stem>NatCoordResidualEnv`` (the computed-torque controller runs
inside, the action is a residual on top of it), each with its own manual as docstring, generated
from the system's declaration (:mod:`ctc_gym.envs.manual`). They hold no code of their own.
"""

from __future__ import annotations

import math
import operator
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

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


class NatCoordEnv(gym.Env):
    """A natural-coordinate system of the registry as a Gymnasium environment.

    ``NatCoordEnv(system=name, residual=False, **kwargs)`` (``system`` defaults to
    :data:`ctc_gym.models.DEFAULT_SYSTEM`); the registered classes (for example
    :class:`ctc_gym.envs.CraneHoistNatCoordResidualEnv`) fix ``system`` and ``residual`` and carry
    the system's manual. ``help()`` on one of those gives the full manual.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    _system: str | None = None
    _residual = False

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        take_id_arguments(type(self).__name__, self._system, self._residual, kwargs)
        residual = self._residual if self._system is not None else bool(kwargs.pop("residual", False))
        self.options = parse_options(
            residual, self.metadata["render_modes"], render_mode=render_mode, **kwargs
        )
        opts = self.options
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / opts.h)))
        self._sim = SimBatch(opts, 1)
        self._filters = ObservationFilters(opts, 1) if opts.observation_filters else None
        self._estimators = BatchEstimators(opts, 1) if opts.estimator is not None else None
        l = opts.nominal.l  # noqa: E741
        self.action_space = spaces.Box(-1.0, 1.0, shape=(l,), dtype=opts.action_dtype)
        self.observation_space = observation_space(opts)
        self.obs_slices = observation_slices(opts)
        self._renderer = None
        self._pos_cols = table_columns(opts.nominal)["pos"]
        width, self._info_keys = info_keys(opts)
        self._info_args_now: tuple | None = None
        self._steps = opts.steps
        self._output_errors = output_errors(opts, self._info_keys)
        self._info_row = np.empty((1, width))
        scalars = [(k, at) for k, at in self._info_keys if isinstance(at, int)]
        self._info_names = [k for k, _ in scalars]
        self._info_pick = operator.itemgetter(*[at for _, at in scalars])
        self._info_views = self._views()
        self._info_columns = info_block_columns(opts)

    def _views(self) -> list[tuple[str, np.ndarray]]:
        """The array-valued info entries as views of the info row (copied into each info)."""
        return [(k, self._info_row[0, at]) for k, at in self._info_keys if not isinstance(at, int)]

    def __getstate__(self) -> dict[str, Any]:
        # Views and cached kernel arguments do not survive a copy (a pickled view is a new array).
        state = dict(self.__dict__, _info_args_now=None)
        del state["_info_views"]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._info_views = self._views()

    @property
    def system(self) -> System:
        """The system's declaration (its model, outputs, derived quantities, ...)."""
        return self.options.system

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        traj = reset_trajectory(options, self.options)
        self._sim.reset_env(0, self.np_random, traj)
        if self._estimators is not None:
            self._estimators.start(self._sim, slice(0, 1))
        if self.render_mode == "human":
            self.render()
        return self._observation(start=True), self._info(reset=True)

    def _observation(self, start: bool = False) -> np.ndarray:
        obs = self._sim.obs
        est = self._estimators
        if self._filters is None:
            return obs[0].copy() if est is None else est.full(obs)[0]
        if start:
            self._filters.start(obs, slice(0, 1))
        else:
            self._filters.update(obs, slice(0, 1))
        full = self._filters.full(obs)
        return full[0] if est is None else est.full(full)[0]

    def step(self, action):
        sim = self._sim
        l = sim.l  # noqa: E741
        if type(action) is np.ndarray and action.shape == (l,) and action.dtype.kind == "f":
            vals = action.tolist()  # the common case, without a copy
        elif l == 1 and isinstance(action, (float, int, np.floating, np.integer)):
            vals = [float(action)]
        else:
            arr = real_array("action", action)
            if arr.size != l:
                raise ValueError(f"action must have shape ({l},); got shape {arr.shape}")
            vals = arr.reshape(-1).tolist()
        clipped = False
        act = sim.act[0]
        for j, a in enumerate(vals):
            if not -1.0 <= a <= 1.0:  # also NaN
                if not math.isfinite(a):
                    raise ValueError(f"action must be finite; got {vals}")
                clipped = True
                a = 1.0 if a > 1.0 else -1.0
            act[j] = a
        est = self._estimators
        if est is not None:
            est.before_step(sim)
        sim.step_one(0)
        if est is not None:
            est.step(sim, slice(0, 1))
        r = sim.rew[0]
        reward = float(r[0] + r[1] + r[2])
        code = int(sim.term[0])
        terminated = code != 0
        truncated = (not terminated) and int(sim.kstep[0]) >= self._steps
        info = self._info()
        info["action_clipped"] = clipped
        if terminated:
            info.update(termination_info(self.options.system, code))
        if self.render_mode == "human":
            self.render()
        return self._observation(), reward, terminated, truncated, info

    def _info(self, reset: bool = False) -> dict[str, Any]:
        """The info of the current instant (:func:`~ctc_gym.envs.core.info_keys`)."""
        sim, opts = self._sim, self.options
        blk = self._info_row
        if reset or self._info_args_now is None:
            self._info_args_now = info_block_args(self._info_row, sim, self._info_columns)
        info_block(*self._info_args_now)
        if self._output_errors is not None:  # outputs that are not coordinates
            self._output_errors(blk, sim.q, sim._tab, sim.pidx, sim.kstep)
        info: dict[str, Any] = dict(zip(self._info_names, self._info_pick(blk[0].tolist())))
        for key, view in self._info_views:
            info[key] = view.copy()
        info["saturated"] = bool(sim.sat[0])
        if opts.residual:
            info["newton_iterations"], _, info["newton_converged"] = sim.newton_stats(0)
        if reset:
            info["trajectory"] = sim.entries[0]["trajectory"].to_dict()
            if opts.randomize_plant is not None:
                info["plant"] = sim.plant_info(0)
        return info

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"], self.system)
        sim = self._sim
        row = sim.reference_row(0)
        return self._renderer.draw(
            sim.q[0], row[self._pos_cols], sim.applied[0], t=float(sim.kstep[0]) * self.options.h
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class LazyManual:
    """A class's ``__doc__`` written on first read (``help()``, ``cls.__doc__``): the manual
    needs the system's default options, which cost a reference solve, so importing the package
    does not pay for the manuals of every system."""

    def __init__(self, system: System, residual: bool, kind: str = "env") -> None:
        self.system, self.residual, self.kind = system, residual, kind
        self._text: str | None = None

    def __get__(self, obj: Any, cls: Any = None) -> str:
        if self._text is None:
            from .manual import manual, vector_manual

            make = manual if self.kind == "env" else vector_manual
            self._text = make(self.system, self.residual)
        return self._text


def env_class(system: System, residual: bool) -> type[NatCoordEnv]:
    """The registered environment class of ``system`` (made once, kept in this module so that
    its instances pickle by name)."""
    name = f"{system.env_name(residual)}Env"
    cls = globals().get(name)
    if cls is None or cls._system != system.name:
        body = {
            "__doc__": LazyManual(system, residual),
            "_system": system.name,
            "_residual": residual,
            "__module__": __name__,
        }
        cls = type(name, (NatCoordEnv,), body)
        globals()[name] = cls
    return cls
