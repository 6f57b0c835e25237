"""B simulation states (plant, controller, delay line, noise, table pointers) stepped by one
compiled call: the engine behind the single environment (B = 1) and the vector environment."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ..controller import STAT_CONVERGED, STAT_ITERATIONS, STAT_RESIDUAL, controller_kernels
from ..controller import history_size as ctrl_history_size
from ..controller import workspace_shapes as ctrl_ws_shapes
from ..models.base import NatCoordModel
from ..plant import plant_kernels
from ..plant import workspace_shapes as plant_ws_shapes
from ..trajectory import ArctanTrajectory
from . import _kernels as K  # noqa: N812 - short name for the kernel module
from .core import (
    MAX_NOISE_BYTES,
    EnvOptions,
    draw_plant,
    episode_table,
    layout,
    observation_size,
    sample_trajectory,
)


# ---------------------------------------------------------------------------------- batch
class SimBatch:
    """B simulation states (plant, controller, delay line, noise, table pointers) and their
    step. ``B = 1`` backs the single environment, ``B = num_envs`` the vector environment."""

    def __init__(self, opts: EnvOptions, num: int) -> None:
        self.opts = opts
        self.B = num
        nom, pm = opts.nominal, opts.plant_model
        n, m, l = nom.n, nom.m, nom.l  # noqa: E741
        self.n, self.m, self.l = n, m, l
        self.d = len(nom.derived_names)
        self._compile()
        B = num
        f = np.zeros
        self.q, self.v = f((B, n)), f((B, n))
        self.pp = np.tile(pm.params, (B, 1))
        self.minvp = np.tile(pm.mass_inv, (B, 1, 1))
        # Scratch of the plant and controller kernels: one slot per chunk of the parallel step
        # (see step_all), not one per env, so that a batch's working set stays in cache.
        S = self.scratch_slots = min(B, self.CHUNKS_PER_THREAD * numba.config.NUMBA_NUM_THREADS)
        # Each slot padded by a cache line or more, so that threads never write to one line.
        pws, pwm = plant_ws_shapes(n, m, l)
        self.pws, self.pwm = f((S, pws[0] + 16)), f((S, pwm[0] + 1) + pwm[1:])
        self.piws = f((S, m + 16), dtype=np.int64)
        cws, cwm = ctrl_ws_shapes(n, m, l)
        self.cws, self.cwm = f((S, cws[0] + 16)), f((S, cwm[0] + 1) + cwm[1:])
        self.ciws = f((S, n + m + 16), dtype=np.int64)
        self.w, self.w_prev = f((B, n + m)), f((B, ctrl_history_size(n, m)))
        self.qu_prev, self.yu_prev = f((B, n - l)), f((B, n - l))
        self.qdes, self.ydes, self.stats = f((B, n)), f((B, n)), f((B, 5))
        self.pn = np.ascontiguousarray(nom.params)
        self.minvn = np.ascontiguousarray(nom.mass_inv)
        self.cmd, self.applied, self.uctc = f((B, l)), f((B, l)), f((B, l))
        self.sat = f(B, dtype=np.bool_)
        # Per-env actuation (drawn per episode under randomize_plant): force limit, delay line.
        self.umax = np.tile(opts.force_limit, (B, 1))
        self.ndelay = np.full(B, opts.delay, dtype=np.int64)
        self.dbuf = f((B, max(opts.max_delay, 1), l))
        self.dpos = f(B, dtype=np.int64)
        self.noise_level = np.tile([opts.noise_position, opts.noise_velocity], (B, 1))
        self.plants: list[NatCoordModel] = [pm] * B  # each env's simulated plant
        self.drawn: list[dict[str, Any] | None] = [None] * B
        self.mq, self.mv = f((B, n)), f((B, n))
        self.noise_on = opts.noise_possible
        rows = opts.steps + 1 + (int(opts.preview_offsets[-1]) if opts.preview_offsets.size else 0)
        if self.noise_on and B * rows * 2 * n * 8 > MAX_NOISE_BYTES:
            raise ValueError(
                f"sensor_noise: the noise table of {B} env(s) × {rows} instants needs "
                f"{B * rows * 2 * n * 8 / 2**30:.1f} GiB, more than {MAX_NOISE_BYTES / 2**30:g} GiB; use "
                "fewer envs (num_envs) or a shorter episode"
            )
        self.noise = f((B, rows, 2 * n)) if self.noise_on else f((B, 1, 2 * n))
        self.kstep = f(B, dtype=np.int64)
        self.pidx = f(B, dtype=np.int64)
        self._tab = f((1, rows, layout(nom)["width"].stop))
        self.slot_of: dict[int, tuple[int, dict[str, Any]]] = {}
        self.entries: list[dict[str, Any]] = [{} for _ in range(B)]
        self.derived_tmp = f((B, self.d))
        self.obs_dim = observation_size(opts)
        self.obs = f((B, self.obs_dim))
        self.act = f((B, l))
        self.rew = f((B, 3))
        self.cres = f(B)
        self.term = f(B, dtype=np.int64)

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        for key in ("pk", "ck", "ek"):  # compiled kernels: rebuilt (from numba's cache) on load
            state.pop(key)
        # Pickling drops the read-only flag, and numba types a read-only array apart: restored on
        # load, so that a copy calls the kernels already compiled for the original.
        state["_readonly"] = [
            k for k, v in state.items() if isinstance(v, np.ndarray) and not v.flags.writeable
        ]
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        readonly = state.pop("_readonly", ())
        self.__dict__.update(state)
        for key in readonly:
            getattr(self, key).setflags(write=False)
        # ids change across pickling: re-key the table slots by the unpickled entries
        self.slot_of = {id(e): (s, e) for s, e in self.slot_of.values()}
        self._compile()

    def _compile(self) -> None:
        """The plant, controller and environment kernels of this batch's models (compiled once per
        model kind, then from numba's cache)."""
        nom, pm = self.opts.nominal, self.opts.plant_model
        self.pk = plant_kernels(pm.kernels, pm.n, pm.m, pm.l)
        self.ck = controller_kernels(nom.kernels, nom.controlled, nom.n, nom.m)
        self.ek = K.env_kernels(nom.kernels, self.pk, self.ck, nom.controlled, nom.n, len(nom.derived_names))

    # ------------------------------------------------------------------ tables in one array
    def _slot(self, entry: dict[str, Any]) -> int:
        # Keyed by id; the map holds the entry itself, so that its id cannot be reused by a new
        # table (after the episode-table cache evicted it) while the slot still holds its rows.
        key = id(entry)
        if key not in self.slot_of:
            in_use = {int(s) for s in self.pidx}
            free = [s for s, _ in self.slot_of.values() if s not in in_use]
            if free:  # reuse a slot no env points at any more
                slot = free[0]
                self.slot_of = {k: v for k, v in self.slot_of.items() if v[0] != slot}
            else:
                slot = len(self.slot_of)
                if slot >= self._tab.shape[0]:
                    grown = np.zeros((max(2 * self._tab.shape[0], slot + 1),) + self._tab.shape[1:])
                    grown[: self._tab.shape[0]] = self._tab
                    self._tab = grown
            self._tab[slot] = entry["table"]
            self.slot_of[key] = (slot, entry)
        return self.slot_of[key][0]

    def reset_env(self, b: int, rng: np.random.Generator, trajectory: ArctanTrajectory | None) -> None:
        """Start env b on a new episode; all randomness of the episode comes from ``rng``."""
        opts = self.opts
        traj = trajectory if trajectory is not None else sample_trajectory(opts, rng)
        if opts.randomize_plant is not None:
            drawn = draw_plant(opts, rng)
            pm = drawn["model"]
            self.plants[b], self.drawn[b] = pm, drawn
            self.pp[b], self.minvp[b] = pm.params, pm.mass_inv
            self.umax[b] = drawn["force_limit"]
            self.ndelay[b] = drawn["delay"]
            self.noise_level[b] = drawn["noise"]
        entry = episode_table(opts, traj, self.plants[b])
        self.entries[b] = entry
        self.pidx[b] = -1
        self.pidx[b] = self._slot(entry)
        self.kstep[b] = 0
        q, v = entry["q0"].copy(), entry["qdot0"].copy()
        if (
            self.pk.project(
                q, v, self.pp[b], self.minvp[b], 1e-14, 50, self.pws[0], self.pwm[0], self.piws[0]
            )
            < 0
        ):
            raise RuntimeError("initial state could not be projected onto the constraints")
        self.q[b], self.v[b] = q, v
        self.dbuf[b] = 0.0
        self.dpos[b] = 0
        if self.noise_on:
            n = self.n
            npos, nvel = self.noise_level[b]
            self.noise[b, :, :n] = rng.normal(0.0, npos, size=(self.noise.shape[1], n))
            self.noise[b, :, n:] = rng.normal(0.0, nvel, size=(self.noise.shape[1], n))
        self.rew[b] = 0.0
        self.term[b] = 0
        self.sat[b] = False
        self.applied[b] = 0.0
        self.cres[b] = self.pk.residuals(
            self.q[b], self.v[b], self.pp[b], self.pws[0], self.pwm[0], self.piws[0]
        )[0]
        mq = self.q[b] + (self.noise[b, 0, : self.n] if self.noise_on else 0.0)
        mv = self.v[b] + (self.noise[b, 0, self.n :] if self.noise_on else 0.0)
        lay = layout(opts.nominal)
        row = entry["table"][0]
        yc = np.ascontiguousarray(np.stack([row[lay["pos"]], row[lay["vel"]], row[lay["acc"]]]))
        # The controller's memory starts from the measurement made consistent with its own model
        # (a plant with another rope length is measured off the model's constraint).
        ok = self.ck.reset(
            self.w[b],
            self.w_prev[b],
            self.qu_prev[b],
            self.yu_prev[b],
            mq,
            mv,
            yc,
            self.pn,
            self.minvn,
            opts.h,
            opts.tol_residual,
            opts.max_iterations,
            self.cws[0],
            self.cwm[0],
            self.ciws[0],
        )
        if ok < 0:
            raise RuntimeError("the controller cannot start from the initial measurement")
        self.stats[b] = 0.0
        ok = self.ek.observe_one(
            b,
            0,
            opts.residual,
            self.q,
            self.v,
            self.mq,
            self.mv,
            self.noise,
            self.noise_on,
            self._tab,
            self.pidx,
            self.kstep,
            opts.steps,
            opts.preview_offsets,
            self.w,
            self.w_prev,
            self.qu_prev,
            self.yu_prev,
            self.qdes,
            self.ydes,
            self.stats,
            self.cws,
            self.cwm,
            self.ciws,
            self.pn,
            self.minvn,
            opts.Kp,
            opts.Kd,
            opts.h,
            opts.tol_residual,
            opts.tol_step,
            opts.max_iterations,
            self.uctc,
            self.derived_tmp,
            self.obs,
        )
        if not ok:
            raise RuntimeError("the initial state is not finite")

    def _args(self):
        o = self.opts
        return (
            self.act,
            o.residual,
            o.residual_scale,
            o.force_scale,
            self.umax,
            self.q,
            self.v,
            self.pp,
            self.minvp,
            o.alpha,
            o.beta,
            o.h,
            o.substeps,
            self.pws,
            self.pwm,
            self.piws,
            self.cmd,
            self.applied,
            self.sat,
            self.dbuf,
            self.dpos,
            self.mq,
            self.mv,
            self.noise,
            self.noise_on,
            self._tab,
            self.pidx,
            self.kstep,
            o.steps,
            o.preview_offsets,
            self.w,
            self.w_prev,
            self.qu_prev,
            self.yu_prev,
            self.qdes,
            self.ydes,
            self.stats,
            self.cws,
            self.cwm,
            self.ciws,
            self.pn,
            self.minvn,
            o.Kp,
            o.Kd,
            o.tol_residual,
            o.tol_step,
            o.max_iterations,
            self.uctc,
            self.derived_tmp,
            self.obs,
            o.reward_weights,
            self.rew,
            self.cres,
            self.term,
            o.max_tracking_error,
            o.max_constraint_residual,
            self.ndelay,
            o.steps,
        )

    def step_one(self, b: int) -> None:
        self.ek.step_one(b, 0, *self._args())

    #: Below this many envs the batch is stepped on one thread: starting the thread team costs
    #: more than it saves (and busy-waiting threads steal the cores of parallel training runs).
    PARALLEL_MIN = 64

    #: Chunks per thread of the parallel step (a little slack for uneven Newton iteration counts).
    CHUNKS_PER_THREAD = 4

    def step_all(self, active: np.ndarray) -> None:
        threads = numba.get_num_threads()
        if self.B < self.PARALLEL_MIN or threads == 1:
            self.ek.step_range(0, self.B, 0, active, *self._args())
        else:
            nchunks = min(self.B, self.CHUNKS_PER_THREAD * threads, self.scratch_slots)
            self.ek.step_batch(nchunks, active, *self._args())

    # ------------------------------------------------------------------ info helpers
    def newton_stats(self, b: int) -> tuple[int, float, bool]:
        s = self.stats[b]
        return int(s[STAT_ITERATIONS]), float(s[STAT_RESIDUAL]), bool(s[STAT_CONVERGED] > 0)

    def plant_info(self, b: int) -> dict[str, Any]:
        """What ``randomize_plant`` drew for env b's episode: the plant's parameters, its force
        limit (None: unbounded), delay and noise levels."""
        d = self.drawn[b]
        lim = [None if not np.isfinite(x) else float(x) for x in d["force_limit"]]
        out: dict[str, Any] = dict(d["model"].as_dict())
        out["force_limit"] = lim[0] if len(lim) == 1 else lim
        out["actuator_delay_steps"] = int(d["delay"])
        out["sensor_noise_position"], out["sensor_noise_velocity"] = (float(x) for x in d["noise"])
        return out

    def reference_row(self, b: int) -> np.ndarray:
        k = min(int(self.kstep[b]), self.opts.steps)
        return self._tab[self.pidx[b], k]
