"""The paper's controller as a policy with Stable-Baselines3's ``predict`` signature."""

from __future__ import annotations

from typing import Any

import numpy as np

from .controller import NUM_STATS, controller_kernels, history_size
from .controller import workspace_shapes as ctrl_ws_shapes


class ComputedTorquePolicy:
    """Backward-Euler computed-torque control (eqs. (16)-(21)) acting from observations alone.

    Built from the environment it acts on (a single env, a wrapped one, or the native vector
    env): it reads the nominal model, the gains, h and ``force_scale`` there. On
    ``CartPoleNatCoord-v1`` it returns the normalised force u / force_scale; on the residual env
    the controller already runs inside, so the reference policy is the zero residual.

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` accepts one
    observation (obs_dim,) or a batch (B, obs_dim) and returns ``(action, state)``; the action is
    float64 also on the float32 action spaces of the -v1 ids (the environments take any real
    array, and a float32 force would differ from the controller's by ~1e-6 N). The
    controller's memory (its previous desired state, its last three Newton solutions) travels
    in ``state``, an array (B, S); rows with ``episode_start`` (or every row when ``state`` is
    None) restart from the measurement in the observation, made consistent with the nominal
    model's constraints (see :meth:`ComputedTorqueController.reset`), exactly as the residual
    env's internal controller does, so the actions equal that controller's force to rounding.
    """

    def __init__(self, env: Any) -> None:
        base = getattr(env, "unwrapped", env)
        opts = getattr(base, "options", None)
        if opts is None or not hasattr(base, "obs_slices"):
            raise ValueError(f"ComputedTorquePolicy needs a ctc-gym environment (got {type(base).__name__})")
        self.options = opts
        self.slices = base.obs_slices
        model = opts.nominal
        self.model = model
        self._k = controller_kernels(model.kernels, model.controlled, model.n, model.m)
        n, m, l = model.n, model.m, model.l  # noqa: E741
        self.n, self.l = n, l
        self.nw, self.nu = n + m, n - l
        self.nh = history_size(n, m)
        self.state_size = self.nw + self.nh + 2 * self.nu  # [w, w_prev, q_u,prev, y_u,prev]
        ws, wm = ctrl_ws_shapes(n, m, l)
        self._ws, self._wm = np.zeros(ws), np.zeros(wm)
        self._iws = np.zeros(n + m, dtype=np.int64)
        self._qdes, self._ydes, self._stats = np.zeros(n), np.zeros(n), np.zeros(NUM_STATS)
        self._p = np.ascontiguousarray(model.params)
        self._minv = np.ascontiguousarray(model.mass_inv)
        self.obs_dim = int(
            base.single_observation_space.shape[0]
            if hasattr(base, "single_observation_space")
            else base.observation_space.shape[0]
        )

    def predict(
        self,
        observation: np.ndarray,
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = np.atleast_2d(obs)
        if obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must have {self.obs_dim} entries; got shape {obs.shape}")
        B = obs.shape[0]
        if state is None:
            state = np.zeros((B, self.state_size))
            starts = np.ones(B, dtype=bool)
        else:
            state = np.array(state, dtype=np.float64, copy=True).reshape(B, self.state_size)
            starts = (
                np.zeros(B, dtype=bool)
                if episode_start is None
                else np.asarray(episode_start, dtype=bool).reshape(B)
            )
        opts = self.options
        actions = np.zeros((B, self.l))
        sl = self.slices
        for b in range(B):
            if opts.residual:
                continue  # the controller runs inside the residual env: zero residual
            q = np.ascontiguousarray(obs[b, sl["q"]])
            v = np.ascontiguousarray(obs[b, sl["qdot"]])
            yc = np.ascontiguousarray(obs[b, sl["desired"]].reshape(3, self.l))
            row = state[b]
            w = row[: self.nw]
            o = self.nw + self.nh
            w_prev = row[self.nw : o]
            qu_prev = row[o : o + self.nu]
            yu_prev = row[o + self.nu :]
            if starts[b]:  # memory from the measurement, made consistent with the nominal model
                ok = self._k.reset(
                    w,
                    w_prev,
                    qu_prev,
                    yu_prev,
                    q,
                    v,
                    yc,
                    self._p,
                    self._minv,
                    opts.h,
                    opts.tol_residual,
                    opts.max_iterations,
                    self._ws,
                    self._wm,
                    self._iws,
                )
                if ok < 0:
                    raise ValueError(f"observation {b} cannot start the controller: {obs[b]!r}")
            self._k.step(
                w,
                w_prev,
                qu_prev,
                yu_prev,
                yc,
                q,
                v,
                self._p,
                self._minv,
                opts.Kp,
                opts.Kd,
                opts.h,
                opts.tol_residual,
                opts.tol_step,
                opts.max_iterations,
                False,
                self._qdes,
                self._ydes,
                self._stats,
                self._ws,
                self._wm,
                self._iws,
            )
            actions[b] = w[self.nu : self.nu + self.l] / opts.force_scale
        if single:
            return actions[0], state
        return actions, state
