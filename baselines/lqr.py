"""A classical baseline: LQR tracking of the nominal model's analytical trajectory.

:class:`LQRTrackingPolicy` is the cart-pole's (its closed-form linearisation about the hanging
rope); :class:`GeneralLQRPolicy` linearises any registered system's DAE numerically;
:func:`lqr_policy` picks the first on the cart-pole and the second elsewhere.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .linear import LinearModel, linear_model, linearize, minimal_state, output_function, reference_table


class LQRTrackingPolicy:
    """A classical alternative: discrete LQR on the cart-pole linearised about the hanging
    equilibrium, tracking the exact inverse-dynamics trajectory of the *nominal* model (the
    feed-forward), on ``CartPoleNatCoord-v1``.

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

    #: The systems it acts on (it linearises the cart-pole).
    systems = ("cartpole",)

    def __init__(self, env: Any, q_x2: float = 1e4, q_rate: float = 1.0, r: float = 1.0) -> None:
        from scipy.linalg import solve_discrete_are

        base = getattr(env, "unwrapped", env)
        opts = base.options
        if opts.residual or opts.nominal.name != "cartpole":
            raise ValueError("LQRTrackingPolicy acts on CartPoleNatCoord-v1 (the plain cart-pole)")
        self.options = opts
        self.slices = base.obs_slices
        m = opts.nominal
        m1, m2, L, g = m.m1, m.m2, m.L, m.g
        Ad, bd, _ = linear_model(m1, m2, L, g, 0.0, opts.h)
        Bd = bd.reshape(4, 1)
        c = np.array([[1.0, L, 0, 0]])
        Q = q_x2 * c.T @ c + q_rate * np.diag([0, 0, 1, 1]) + 1e-6 * np.eye(4)
        R = np.array([[r]])
        P = solve_discrete_are(Ad, Bd, Q, R)
        self.K = np.linalg.solve(R + Bd.T @ P @ Bd, Bd.T @ P @ Ad)  # (1, 4)
        self._table = None

    def reset(self, trajectory: dict | Any) -> None:
        """Precompute the feed-forward s_an(t_k), F1an(t_k) of the episode's trajectory."""
        self._table = reference_table(self.options, trajectory)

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
            s_meas, k = minimal_state(obs[b], sl, L, self.options.steps)
            row = self._table[min(k, self._table.shape[0] - 1)]
            err = s_meas - row[:4]
            force = row[4] - float((self.K @ err)[0])
            out[b, 0] = force / self.options.force_scale
        return (out[0] if np.asarray(observation).ndim == 1 else out), state


class GeneralLQRPolicy:
    """Discrete LQR tracking of the nominal analytical reference on the plain env
    ``<Stem>NatCoord-v1`` of any registered system, with no per-system code.

    Model: the nominal DAE M q̈ + Φ_qᵀλ = Q + H u, φ(q) = 0, in k = n − m independent
    coordinates q_i chosen by coordinate partitioning at the reference's initial configuration
    (:func:`~baselines.linear.choose_partition`: QR with pivoting of Φ_q, the dependent ones among
    the uncontrolled coordinates when well conditioned), state x = [q_i, q̇_i] (2k,). It is
    linearised by central finite differences of the index-1 acceleration (the KKT system,
    :func:`~baselines.linear.linearize`) about the reference's initial state and input (the
    tasks start at rest: ``rest_residual`` is |ẋ| there, in SI units), and discretised with a
    zero-order hold at h.

    Weights (per control step): Σ_j q_out ((y_j − y_jᵃⁿ)/s_j)² on the linearised servo outputs
    y = C x (s_j the system's output scale, e.g. 0.01 m: one unit of tracking reward),
    q_rate |q̇_i − q̇_iᵃⁿ|² on the rates (SI units), ``q_eps`` |x − xᵃⁿ|² to make the weight
    definite, and r |(u − uᵃⁿ)/force_scale|² on the inputs. The defaults equal the cart-pole
    LQR's weights (1e4 m⁻² on x2, 1 on the rates, 1 N⁻² at force_scale = 10 N).

    Action: u = uᵃⁿ(t_k) − K (x − xᵃⁿ(t_k)) [N], clipped to the env's force limit and divided by
    ``force_scale``; x from the measured q, q̇ of the observation (exactly what the controller
    observes), k from the task phase. Call :meth:`reset` with the episode's trajectory
    (``info["trajectory"]`` of ``env.reset``) or :meth:`on_reset` with the reset's info.

    Attributes: ``linear`` (the :class:`~baselines.linear.LinearModel`), ``Ad`` (2k, 2k), ``Bd``
    (2k, l), ``K`` (l, 2k) [N per state unit], ``closed_loop`` = A_d − B_d K and its
    ``spectral_radius``, ``rest_residual``.
    """

    #: The systems it acts on: every registered one.
    systems = None

    def __init__(
        self,
        env: Any,
        q_out: float = 1.0,
        q_rate: float = 1.0,
        r: float = 100.0,
        q_eps: float = 1e-6,
    ) -> None:
        base = getattr(env, "unwrapped", env)
        opts = getattr(base, "options", None)
        if opts is None or opts.residual:
            raise ValueError("GeneralLQRPolicy acts on the plain env <Stem>NatCoord-v1 of a system")
        self.options = opts
        self.slices = base.obs_slices
        model = opts.nominal
        self.model = model
        self._weights = (q_out, q_rate, r, q_eps)
        traj = opts.trajectory
        ref = model.analytical_reference(traj, traj.time_grid(opts.h)[:1])
        self._design(ref.q[0], ref.qdot[0], np.asarray(ref.force, dtype=np.float64).reshape(-1)[: model.l])
        self._x_ref: np.ndarray | None = None
        self._u_ref: np.ndarray | None = None

    def _design(self, q0: np.ndarray, qdot0: np.ndarray, u0: np.ndarray) -> None:
        """Linearise at (q0, q̇0) (n,) and u0 (l,) [N], discretise, solve the DARE for K."""
        from scipy.linalg import solve_discrete_are

        opts, model = self.options, self.model
        q_out, q_rate, r, q_eps = self._weights
        self.linear: LinearModel = linearize(model, q0, qdot0, u0, output=output_function(opts.system, model))
        lin = self.linear
        self.partition = lin.partition
        self.rest_residual = float(np.abs(lin.f0).max())
        k = self.partition.size
        self.Ad, self.Bd = lin.discretize(opts.h)
        scales = np.array([q.scale for q in opts.system.outputs])
        Q = lin.C.T @ np.diag(q_out / scales**2) @ lin.C
        Q[k:, k:] += q_rate * np.eye(k)
        Q += q_eps * np.eye(2 * k)
        R = (r / opts.force_scale**2) * np.eye(model.l)
        P = solve_discrete_are(self.Ad, self.Bd, Q, R)
        self.K = np.linalg.solve(R + self.Bd.T @ P @ self.Bd, self.Bd.T @ P @ self.Ad)  # (l, 2k)
        self.closed_loop = self.Ad - self.Bd @ self.K
        self.spectral_radius = float(np.abs(np.linalg.eigvals(self.closed_loop)).max())

    def reset(self, trajectory: dict | Any) -> None:
        """Precompute the episode's reference x_ref(t_k) (N + 1, 2k) and u_ref(t_k) (N + 1, l)
        [N] from the nominal model's analytical reference of ``trajectory`` (a trajectory object
        or its config mapping, ``info["trajectory"]``). An episode starting at another state or
        input than the current linearisation point is linearised anew about its own start."""
        model, h = self.model, self.options.h
        traj = trajectory if hasattr(trajectory, "time_grid") else model.trajectory_from_dict(trajectory)
        ref = model.analytical_reference(traj, traj.time_grid(h))
        u0 = np.asarray(ref.force, dtype=np.float64).reshape(ref.t.size, model.l)[0]
        x0 = self.partition.state(ref.q[0], ref.qdot[0])
        if not (np.allclose(x0, self.linear.x0, rtol=0, atol=1e-12) and np.allclose(u0, self.linear.u0)):
            self._design(ref.q[0], ref.qdot[0], u0)
        self._x_ref = self.partition.state(ref.q, ref.qdot)
        self._u_ref = np.asarray(ref.force, dtype=np.float64).reshape(ref.t.size, model.l)

    def on_reset(self, info: dict) -> None:
        self.reset(info["trajectory"])

    def force(self, observation: np.ndarray) -> np.ndarray:
        """The commanded inputs u (l,) [N] (before the force limit) for one observation
        (obs_dim,)."""
        if self._x_ref is None:
            raise RuntimeError("call reset(trajectory) (or on_reset(info)) before predict")
        sl = self.slices
        k = int(round(float(observation[sl["phase"]][0]) * self.options.steps))
        k = min(max(k, 0), self._x_ref.shape[0] - 1)
        x = self.partition.state(observation[sl["q"]], observation[sl["qdot"]])
        return self._u_ref[k] - self.K @ (x - self._x_ref[k])

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """The normalised action u / force_scale, (l,) for one observation (obs_dim,) or (B, l)
        for a batch (B, obs_dim); ``state`` is passed through."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        limit = self.options.force_limit
        out = np.empty((obs.shape[0], self.model.l))
        for b in range(obs.shape[0]):
            out[b] = np.clip(self.force(obs[b]), -limit, limit) / self.options.force_scale
        return (out[0] if np.asarray(observation).ndim == 1 else out), state


def lqr_policy(env: Any) -> LQRTrackingPolicy | GeneralLQRPolicy:
    """The LQR baseline for one plain env: the cart-pole's :class:`LQRTrackingPolicy` on the
    cart-pole, :class:`GeneralLQRPolicy` on every other system."""
    base = getattr(env, "unwrapped", env)
    if base.options.system.name == "cartpole":
        return LQRTrackingPolicy(env)
    return GeneralLQRPolicy(env)
