"""B simulation states (plant, controller, delay line, noise, table pointers) stepped by one
compiled call: the engine behind the single environment (B = 1) and the vector environment."""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from ..control import ControllerBinding
from ..controller import NUM_STATS, STAT_CONVERGED, STAT_ITERATIONS, STAT_RESIDUAL
from ..models.base import NatCoordModel
from ..plant import plant_kernels
from ..plant import workspace_shapes as plant_ws_shapes
from ..trajectory import ArctanTrajectory
from . import _kernels as K  # noqa: N812 - short name for the kernel module
from . import state
from .layout import measured_size, table_columns
from .options import MAX_NOISE_BYTES, EnvOptions, draw_plant
from .tables import episode_table, sample_trajectory

# ---------------------------------------------------------------------------------- batch
#: SimBatch attributes that are NumPy views into the world arrays (rebuilt after unpickling).
_VIEWS = (
    "q",
    "v",
    "pp",
    "minvp",
    "w",
    "w_prev",
    "qu_prev",
    "yu_prev",
    "qdes",
    "ydes",
    "stats",
    "uctc",
    "act",
    "cmd",
    "applied",
    "ulo",
    "uhi",
    "dbuf",
    "mq",
    "mv",
    "obs",
    "rew",
    "cres",
    "derived_tmp",
    "pidx",
    "kstep",
    "dpos",
    "ndelay",
    "term",
    "pn",
    "minvn",
    "settings",
    "isettings",
)


class SimBatch:
    """B simulation states (plant, controller, delay line, noise, table pointers) and their
    step. ``B = 1`` backs the single environment, ``B = num_envs`` the vector environment.

    The state lives in the few *world* arrays of :mod:`ctc_gym.envs.state` (a float and an int
    arena, the saturation flags, the matrices, the matrix scratch, the tables and the noise),
    which is all a kernel call passes; the attributes ``q`` (B, n), ``v``, ``applied`` (B, l),
    ``ulo``/``uhi`` (B, l), ``kstep`` (B,), ... are C-contiguous NumPy views into them. Write into
    them in place (``sim.uhi[b] = ...``); rebinding an attribute would detach it from the kernels.

    Force bounds: the kernels clip env b's force to [``ulo[b]``, ``uhi[b]``] [N] (±inf:
    unbounded). ``umax`` (B, l) is the symmetric limit of each env as the options (or
    ``randomize_plant``) give it; :meth:`reset_env` sets ``ulo = −umax``, ``uhi = umax`` only
    under ``randomize_plant`` (else they keep what the construction or a caller put there).
    """

    def __init__(self, opts: EnvOptions, num: int) -> None:
        self.opts = opts
        self.B = num
        nom, pm = opts.nominal, opts.plant_model
        n, m, l = nom.n, nom.m, nom.l  # noqa: E741
        self.n, self.m, self.l = n, m, l
        self.d = len(nom.derived_names)
        self._compile()
        #: Whether the servo constraints are in their general form, and at which level.
        self.general, self.level = self.ctrl.general, self.ctrl.level
        B = num
        # Scratch of the plant and controller kernels: one slot per chunk of the parallel step
        # (see step_all), not one per env, so that a batch's working set stays in cache.
        S = self.scratch_slots = min(B, self.CHUNKS_PER_THREAD * numba.config.NUMBA_NUM_THREADS)
        pws, pwm = plant_ws_shapes(n, m, l)
        # The controller's sizes, from the one place that knows its form (ctc_gym.control).
        ctrl = self.ctrl
        cws, cwm = ctrl.ws_shape, ctrl.wm_shape
        nw, nqp, hist, nciws = ctrl.nw, ctrl.nmem, ctrl.nhist, ctrl.niws
        self.obs_dim = measured_size(opts)
        npar = pm.params.size
        dmax = max(opts.max_delay, 1)
        fw = {
            "settings": state.NUM_S,
            "weights": 3 + l + self.d,
            "pn": nom.params.size,
            "q": n,
            "v": n,
            "pp": npar,
            "w": nw,
            "hist": hist,
            "qu_prev": nqp,
            "yu_prev": nqp,
            "qdes": n,
            "ydes": n,
            "stats": NUM_STATS,
            "uctc": l,
            "act": l,
            "cmd": l,
            "applied": l,
            "ulo": l,
            "uhi": l,
            "dbuf": dmax * l,
            "mq": n,
            "mv": n,
            "obs": self.obs_dim,
            "rew": 3,
            "cres": 1,
            "derived": self.d,
            # Each slot padded by a cache line or more, so that threads never write to one line.
            "pws": pws[0] + state.PAD,
            # (a general servo's h(q) and ∂h/∂q after the controller's own part)
            "cws": cws[0] + state.PAD + (l * (n + 1) if self.general else 0),
        }
        npre = opts.preview_offsets.size
        iw = {
            "isettings": state.NUM_SI,
            "preview": npre,
            "pidx": 1,
            "kstep": 1,
            "dpos": 1,
            "ndelay": 1,
            "term": 1,
            "piws": m + state.PAD,
            "ciws": nciws + state.PAD,
        }
        lay = self._layout = state.make_layout(B, S, fw, iw)
        self._F = np.zeros(lay.nf)
        self._I = np.zeros(lay.ni, dtype=np.int64)
        self._I[: state.HEADER] = state.header(lay, B, S)
        self.sat = np.zeros(B, dtype=np.bool_)
        self._mats = np.zeros((3 + B, n, n))
        dd = max(pwm[1], pwm[2], cwm[1], cwm[2])
        self._wm = np.zeros((S, 2, max(pwm[0], cwm[0]) + 1, dd, dd))
        self._bind_views()
        # Settings.
        st = self.settings
        st[state.S_H], st[state.S_ALPHA], st[state.S_BETA] = opts.h, opts.alpha, opts.beta
        st[state.S_RSCALE], st[state.S_FSCALE] = opts.residual_scale, opts.force_scale
        st[state.S_TOL_R], st[state.S_TOL_S] = opts.tol_residual, opts.tol_step
        st[state.S_MAX_ERR] = opts.max_tracking_error
        st[state.S_MAX_RES] = opts.max_constraint_residual
        scales = [q.scale for q in opts.system.outputs + opts.system.derived]
        self._fview("weights", (3 + l + self.d,))[:] = np.concatenate([opts.reward_weights, scales])
        self.noise_on = opts.noise_possible
        si = self.isettings
        si[state.SI_NSUB], si[state.SI_MAXIT] = opts.substeps, opts.max_iterations
        si[state.SI_NSTEPS], si[state.SI_NREF] = opts.steps, opts.steps
        si[state.SI_RESIDUAL], si[state.SI_NOISE] = int(opts.residual), int(self.noise_on)
        self._iview("preview", (npre,))[:] = opts.preview_offsets
        self._mats[0], self._mats[1] = opts.Kp, opts.Kd
        self._mats[2] = nom.mass_inv
        self.pn.setflags(write=True)
        self.pn[:] = nom.params
        self.pn.setflags(write=False)  # the nominal model's, read-only as its params
        self.pp[:] = pm.params
        self.minvp[:] = pm.mass_inv
        # Per-env actuation (drawn per episode under randomize_plant): force bounds, delay line.
        self.umax = np.tile(opts.force_limit, (B, 1))
        self.ulo[:] = opts.force_lower
        self.uhi[:] = opts.force_upper
        self.ndelay[:] = opts.delay
        self.noise_level = np.tile([opts.noise_position, opts.noise_velocity], (B, 1))
        self.plants: list[NatCoordModel] = [pm] * B  # each env's simulated plant
        self.drawn: list[dict[str, Any] | None] = [None] * B
        rows = opts.steps + 1 + (int(opts.preview_offsets[-1]) if opts.preview_offsets.size else 0)
        if self.noise_on and B * rows * 2 * n * 8 > MAX_NOISE_BYTES:
            raise ValueError(
                f"sensor_noise: the noise table of {B} env(s) × {rows} instants needs "
                f"{B * rows * 2 * n * 8 / 2**30:.1f} GiB, more than {MAX_NOISE_BYTES / 2**30:g} GiB; use "
                "fewer envs (num_envs) or a shorter episode"
            )
        self.noise = np.zeros((B, rows, 2 * n)) if self.noise_on else np.zeros((B, 1, 2 * n))
        self._tab = np.zeros((1, rows, table_columns(nom)["width"].stop))
        self.slot_of: dict[int, tuple[int, dict[str, Any]]] = {}
        self.entries: list[dict[str, Any]] = [{} for _ in range(B)]
        self._all = np.ones(B, dtype=np.bool_)

    def _fview(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        return state.view(self._F, self._layout.floats[name], shape)

    def _iview(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        return state.view(self._I, self._layout.ints[name], shape)

    def _bind_views(self) -> None:
        """The named NumPy views into the world arrays (see the class docstring)."""
        B, l, S = self.B, self.l, self.scratch_slots  # noqa: E741
        lay = self._layout

        def fv(name: str, *shape: int) -> np.ndarray:
            return self._fview(name, shape)

        def per_env(name: str) -> np.ndarray:
            return fv(name, B, lay.floats[name][1])

        for name in ("q", "v", "pp", "w", "qu_prev", "yu_prev", "qdes", "ydes", "stats", "uctc", "act"):
            setattr(self, name, per_env(name))
        for name in ("cmd", "applied", "ulo", "uhi", "mq", "mv", "obs", "rew"):
            setattr(self, name, per_env(name))
        self.w_prev = per_env("hist")
        self.derived_tmp = per_env("derived")
        self.cres = fv("cres", B)
        self.dbuf = fv("dbuf", B, lay.floats["dbuf"][1] // l, l)
        for name in ("pidx", "kstep", "dpos", "ndelay", "term"):
            setattr(self, name, self._iview(name, (B,)))
        self.settings = fv("settings", state.NUM_S)
        self.isettings = self._iview("isettings", (state.NUM_SI,))
        self.pn = fv("pn", lay.floats["pn"][1])
        self.pn.setflags(write=False)
        self.minvn = self._mats[2]
        self.minvp = self._mats[3:]
        # Scratch slot 0 for the Python-side calls at reset (project, residuals, controller reset).
        self._pws0 = fv("pws", S, lay.floats["pws"][1])[0]
        self._cws0 = fv("cws", S, lay.floats["cws"][1])[0]
        self._piws0 = self._iview("piws", (S, lay.ints["piws"][1]))[0]
        self._ciws0 = self._iview("ciws", (S, lay.ints["ciws"][1]))[0]
        self._pwm0, self._cwm0 = self._wm[0, 0], self._wm[0, 1]

    # ------------------------------------------------------------------ pickling
    def __getstate__(self) -> dict[str, Any]:
        state_ = dict(self.__dict__)
        for key in ("pk", "ctrl", "ek"):  # compiled kernels: rebuilt (from numba's cache) on load
            state_.pop(key)
        for key in _VIEWS + ("_pws0", "_cws0", "_piws0", "_ciws0", "_pwm0", "_cwm0"):
            state_.pop(key)  # views: pickled apart they would no longer share the world's memory
        return state_

    def __setstate__(self, state_: dict[str, Any]) -> None:
        self.__dict__.update(state_)
        # ids change across pickling: re-key the table slots by the unpickled entries
        self.slot_of = {id(e): (s, e) for s, e in self.slot_of.values()}
        self._bind_views()
        self._compile()

    def _compile(self) -> None:
        """The plant, controller and environment kernels of this batch's models (compiled at
        their first call, once per model kind, then from numba's cache)."""
        nom, pm = self.opts.nominal, self.opts.plant_model
        self.pk = plant_kernels(pm.kernels, pm.n, pm.m, pm.l)
        self.ctrl = ControllerBinding.for_system(nom, self.opts.system)
        self.ek = K.env_kernels(nom.kernels, self.pk, self.ctrl, len(nom.derived_names))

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
            lo_hi = drawn.get("bounds")  # the fixed (possibly asymmetric) bounds of a nominal episode
            self.ulo[b] = -self.umax[b] if lo_hi is None else lo_hi[0]
            self.uhi[b] = self.umax[b] if lo_hi is None else lo_hi[1]
            self.ndelay[b] = drawn["delay"]
            self.noise_level[b] = drawn["noise"]
        entry = episode_table(opts, traj, self.plants[b])
        self.entries[b] = entry
        self.pidx[b] = -1
        self.pidx[b] = self._slot(entry)
        self.kstep[b] = 0
        q, v = entry["q0"].copy(), entry["qdot0"].copy()
        pws, pwm, piws = self._pws0, self._pwm0, self._piws0
        if self.pk.project(q, v, self.pp[b], self.minvp[b], 1e-14, 50, pws, pwm, piws) < 0:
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
        self.cres[b] = self.pk.residuals(self.q[b], self.v[b], self.pp[b], pws, pwm, piws)[0]
        mq = self.q[b] + (self.noise[b, 0, : self.n] if self.noise_on else 0.0)
        mv = self.v[b] + (self.noise[b, 0, self.n :] if self.noise_on else 0.0)
        lay = table_columns(opts.nominal)
        row = entry["table"][0]
        yc = np.ascontiguousarray(np.stack([row[lay["pos"]], row[lay["vel"]], row[lay["acc"]]]))
        # The controller's memory starts from the measurement made consistent with its own model
        # (a plant with another rope length is measured off the model's constraint).
        mem = (self.w[b], self.w_prev[b], self.qu_prev[b], self.yu_prev[b])
        work = (self._cws0, self._cwm0, self._ciws0)
        ok = self.ctrl.reset(
            mem, mq, mv, yc, self.pn, self.minvn, opts.h, opts.tol_residual, opts.max_iterations, work
        )
        if ok < 0:
            raise RuntimeError("the controller cannot start from the initial measurement")
        self.stats[b] = 0.0
        if not self.ek.step_range(b, b + 1, -1, self._all, *self._world()):  # observe env b
            raise RuntimeError("the initial state is not finite")

    def _world(self) -> tuple[np.ndarray, ...]:
        """The arrays a kernel call passes (:mod:`ctc_gym.envs.state`)."""
        return (self._F, self._I, self.sat, self._mats, self._wm, self._tab, self.noise)

    def step_one(self, b: int) -> None:
        """Step env b (its action in ``act[b]``)."""
        self.ek.step_range(
            b, b + 1, 0, self._all, self._F, self._I, self.sat, self._mats, self._wm, self._tab, self.noise
        )

    #: Below this many envs the batch is stepped on one thread: starting the thread team costs
    #: more than it saves (and busy-waiting threads steal the cores of parallel training runs).
    PARALLEL_MIN = 64

    #: Chunks per thread of the parallel step (a little slack for uneven Newton iteration counts).
    CHUNKS_PER_THREAD = 4

    def step_all(self, active: np.ndarray) -> None:
        """Step the envs where ``active`` (B,) bool is set (their actions in ``act``)."""
        threads = numba.get_num_threads()
        if self.B < self.PARALLEL_MIN or threads == 1:
            self.ek.step_range(0, self.B, 0, active, *self._world())
        else:
            nchunks = min(self.B, self.CHUNKS_PER_THREAD * threads, self.scratch_slots)
            self.ek.step_chunks(nchunks, active, *self._world())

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
        lo_hi = d.get("bounds")
        if lo_hi is not None and not np.array_equal(-lo_hi[0], lo_hi[1]):  # asymmetric: as the kwarg
            out["force_limit"] = {"lower": lo_hi[0].tolist(), "upper": lo_hi[1].tolist()}
        out["actuator_delay_steps"] = int(d["delay"])
        out["sensor_noise_position"], out["sensor_noise_velocity"] = (float(x) for x in d["noise"])
        return out

    def reference_row(self, b: int) -> np.ndarray:
        k = min(int(self.kstep[b]), self.opts.steps)
        return self._tab[self.pidx[b], k]
