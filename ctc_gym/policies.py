"""The paper's controller as a policy with Stable-Baselines3's ``predict`` signature."""

from __future__ import annotations

from typing import Any

import numpy as np

from .controller import NUM_STATS, controller_kernels
from .controller import workspace_shapes as ctrl_ws_shapes


class ComputedTorquePolicy:
    """Backward-Euler computed-torque control (eqs. (16)-(21)) acting from observations alone.

    Built from the environment it acts on (a single env, a wrapped one, or the native vector
    env): it reads the nominal model, the gains, h and ``force_scale`` there. On
    ``CartPoleNatCoord-v0`` it returns the normalised force u / force_scale; on the residual env
    the controller already runs inside, so the reference policy is the zero residual.

    ``predict(observation, state=None, episode_start=None, deterministic=True)`` accepts one
    observation (obs_dim,) or a batch (B, obs_dim) and returns ``(action, state)``. The
    controller's memory (its previous desired state and Newton warm start) travels in ``state``,
    an array (B, S); rows with ``episode_start`` (or every row when ``state`` is None) restart
    from the measurement in the observation, exactly as the residual env's internal controller
    does, so the actions equal that controller's force to rounding.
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
        self._k = controller_kernels(model.kernels, model.controlled, model.n)
        n, m, l = model.n, model.m, model.l  # noqa: E741
        self.n, self.l = n, l
        self.nw, self.nu = n + m, n - l
        self.state_size = self.nw + 2 * self.nu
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
            qu_prev = row[self.nw : self.nw + self.nu]
            yu_prev = row[self.nw + self.nu :]
            if starts[b]:
                self._k.reset(w, qu_prev, yu_prev, q, v, opts.h)
            self._k.step(
                w,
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


class LQRTrackingPolicy:
    """A classical alternative: discrete LQR on the cart-pole linearised about the hanging
    equilibrium, tracking the exact inverse-dynamics trajectory of the *nominal* model (the
    feed-forward), on ``CartPoleNatCoord-v0``.

    In minimal coordinates s = [x1, ψ, ẋ1, ψ̇] the linearised eqs. (26)-(27) are
    m1 ẍ1 = F + m2 g ψ and L ψ̈ = −ẍ1 − g ψ. With the zero-order hold at h they give (A_d, B_d);
    the gain K minimises Σ q_x2 (x2 − x2ᵃⁿ)² + q_rate |ṡ − ṡᵃⁿ|² + r (F − F1ᵃⁿ)² with
    x2 ≈ x1 + L ψ. The action is F = F1ᵃⁿ(t) − K (s − sᵃⁿ(t)), normalised by ``force_scale``.

    Why it is a fair comparison: it uses exactly the information the computed-torque controller
    has — the nominal model, the desired path and the measured state — the path through the
    same analytical inverse dynamics everything is scored against (which, being computed for the
    whole episode at reset, even previews the path). It does not know the true plant parameters.
    Call :meth:`reset` with the episode's trajectory (``info["trajectory"]`` of ``env.reset``).
    """

    def __init__(self, env: Any, q_x2: float = 1e4, q_rate: float = 1.0, r: float = 1.0) -> None:
        from scipy.linalg import solve_discrete_are
        from scipy.signal import cont2discrete

        base = getattr(env, "unwrapped", env)
        opts = base.options
        if opts.residual or opts.nominal.name != "cartpole":
            raise ValueError("LQRTrackingPolicy acts on CartPoleNatCoord-v0 (the plain cart-pole)")
        self.options = opts
        self.slices = base.obs_slices
        m = opts.nominal
        m1, m2, L, g = m.m1, m.m2, m.L, m.g
        A = np.array(
            [[0, 0, 1, 0], [0, 0, 0, 1], [0, m2 * g / m1, 0, 0], [0, -(m1 + m2) * g / (m1 * L), 0, 0]],
            dtype=float,
        )
        B = np.array([[0], [0], [1 / m1], [-1 / (m1 * L)]])
        Ad, Bd, *_ = cont2discrete((A, B, np.eye(4), np.zeros((4, 1))), opts.h, method="zoh")
        c = np.array([[1.0, L, 0, 0]])
        Q = q_x2 * c.T @ c + q_rate * np.diag([0, 0, 1, 1]) + 1e-6 * np.eye(4)
        R = np.array([[r]])
        P = solve_discrete_are(Ad, Bd, Q, R)
        self.K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)  # (1, 4)
        self._table = None

    def reset(self, trajectory: dict | Any) -> None:
        """Precompute the feed-forward s_an(t_k), F1an(t_k) of the episode's trajectory."""
        from .trajectory import ArctanTrajectory

        traj = (
            trajectory if isinstance(trajectory, ArctanTrajectory) else ArctanTrajectory.from_dict(trajectory)
        )
        t = traj.time_grid(self.options.h)
        ref = self.options.nominal.analytical_reference(traj, t)
        self._table = np.column_stack([ref.x1, ref.psi, ref.qdot[:, 0], ref.psidot, ref.force])

    def on_reset(self, info: dict) -> None:
        self.reset(info["trajectory"])

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        if self._table is None:
            raise RuntimeError("call reset(trajectory) (or on_reset(info)) before predict")
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        sl = self.slices
        L = self.options.nominal.L
        out = np.zeros((obs.shape[0], 1))
        for b in range(obs.shape[0]):
            x1, x2, z2 = obs[b, sl["q"]]
            v1, v2, w2 = obs[b, sl["qdot"]]
            psi = np.arctan2(x2 - x1, -z2)
            dpsi = ((v2 - v1) * np.cos(psi) + w2 * np.sin(psi)) / L
            k = int(round(float(obs[b, sl["phase"]][0]) * self.options.steps))
            row = self._table[min(k, self._table.shape[0] - 1)]
            err = np.array([x1, psi, v1, dpsi]) - row[:4]
            force = row[4] - float((self.K @ err)[0])
            out[b, 0] = force / self.options.force_scale
        return (out[0] if np.asarray(observation).ndim == 1 else out), state
