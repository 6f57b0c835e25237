"""The paper's controller as a policy with Stable-Baselines3's ``predict`` signature."""

from __future__ import annotations

from typing import Any

import numpy as np

from .control import NUM_STATS, ControllerBinding


class ComputedTorquePolicy:
    """Backward-Euler computed-torque control (eqs. (16)-(21)) acting from observations alone.

    Built from the environment it acts on (a single env, a wrapped one, or the native vector
    env) of any registered system: it reads the nominal model, the gains, h and
    ``force_scale`` there, and runs that env's own controller — the same servo form (closed, or
    general for outputs that are not coordinates, as the elastic shaft's rotor angle), kernels
    and sizes, from :class:`ctc_gym.control.ControllerBinding`. On a plain id (e.g.
    ``CartPoleNatCoord-v1``) it returns the normalised inputs u / force_scale; on the residual
    env the controller already runs inside, so the reference policy is the zero residual.

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` accepts one
    observation (obs_dim,) or a batch (B, obs_dim) and returns ``(action, state)``; the action is
    float64 also on the float32 action spaces of the -v1 ids (the environments take any real
    array, and a float32 force would differ from the controller's by ~1e-6 N). The
    controller's memory (its previous desired state, its last three Newton solutions) travels
    in ``state``, an array (B, S) with S = ``policy.state_size``; rows with ``episode_start``
    (or every row when ``state`` is None) restart from the measurement in the observation,
    made consistent with the nominal model's constraints (see
    :meth:`ComputedTorqueController.reset`), exactly as the residual env's internal controller
    does, so the actions equal that controller's inputs to rounding.

    On an env made with ``estimator=`` the controller acts on the estimate (the observation's
    ``estimate_q``, ``estimate_qdot`` blocks) instead of the measurement, and with the
    disturbance state it subtracts the estimated input offsets (``estimate_disturbance``) from
    its inputs (see :mod:`ctc_gym.estimation`).
    """

    def __init__(self, env: Any) -> None:
        base = getattr(env, "unwrapped", env)
        opts = getattr(base, "options", None)
        if opts is None or not hasattr(base, "obs_slices"):
            raise ValueError(f"ComputedTorquePolicy needs a ctc-gym environment (got {type(base).__name__})")
        self.options = opts
        self.slices = base.obs_slices
        # With the env's estimator the controller acts on the estimate (and cancels the offset).
        est = "estimate_q" in self.slices
        self._q_at = self.slices["estimate_q" if est else "q"]
        self._v_at = self.slices["estimate_qdot" if est else "qdot"]
        self._d_at = self.slices.get("estimate_disturbance")
        model = opts.nominal
        self.model = model
        #: The controller's kernels, memory and workspace sizes: the residual env's own (one place).
        self.binding = ControllerBinding.for_system(model, opts.system)
        self.n, self.l = model.n, model.l
        self.state_size = self.binding.state_size  # [w, w_prev, q_prev, y_prev]
        self._work = self.binding.workspace()
        self._qdes, self._ydes, self._stats = np.zeros(model.n), np.zeros(model.n), np.zeros(NUM_STATS)
        self._p = np.ascontiguousarray(model.params, dtype=np.float64)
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
            q = np.ascontiguousarray(obs[b, self._q_at])
            v = np.ascontiguousarray(obs[b, self._v_at])
            yc = np.ascontiguousarray(obs[b, sl["desired"]].reshape(3, self.l))
            mem = self.binding.unpack(state[b])
            # with a new episode, the memory starts from the measurement (made consistent)
            args = (mem, yc, q, v, self._p, self._minv, opts, self._qdes, self._ydes, self._stats, self._work)
            if not self.binding.control(*args, start=bool(starts[b])):
                raise ValueError(f"observation {b} cannot start the controller: {obs[b]!r}")
            u = self.binding.inputs(mem.w)
            if self._d_at is not None:  # cancel the estimated input offset
                u = u - obs[b, self._d_at]
            actions[b] = u / opts.force_scale
        if single:
            return actions[0], state
        return actions, state
