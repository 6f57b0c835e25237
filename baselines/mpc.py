"""A control engineer's baseline for saturation: linear MPC with the path previewed.

Model-specific by nature (it linearises the cart-pole), so it lives with the baselines, like
:mod:`baselines.lqr`.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .linear import linear_model, minimal_state, reference_table


class MPCPolicy:
    """Linear model-predictive control of the cart-pole about the *nominal* model's analytical
    reference, on ``CartPoleNatCoord-v1``.

    Model: the cart-pole linearised about the hanging rope in s = [x1, ψ, ẋ1, ψ̇] (the LQR
    baseline's model), zero-order hold at h, in deviations δs = s − sᵃⁿ(t), δF = F − F1ᵃⁿ(t) from
    the nominal model's exact inverse dynamics (which previews the path, as the observation's
    preview does). At every control step it solves, by OSQP (warm-started; the Hessian is fixed,
    only the linear term and the bounds change), the QP

        min Σ_{j=1..H} q_x2 (C δs_j)² + q_rate |δṡ_j|² + r Σ_j δF_j²
        s.t. δs_{j+1} = A δs_j + B δF_j,  −F_max ≤ F1ᵃⁿ(t_{k+j}) + δF_j ≤ F_max,

    with C δs = δx1 + L δψ the linearised payload position, over a horizon of ``horizon`` seconds
    with the input held over blocks of ``block`` steps (fewer unknowns, the same preview), and
    applies the first force. The force limit is a hard input constraint.

    It uses what the residual agent and the computed-torque controller have: the measured state in
    the observation, the nominal model, the force limit and the episode's path (from
    ``info["trajectory"]`` at reset, as :class:`~baselines.lqr.LQRTrackingPolicy`). It does not
    know the true plant. ``solve_times`` collects the wall time of each QP solve [s].
    """

    #: The systems it acts on (it linearises the cart-pole).
    systems = ("cartpole",)

    def __init__(
        self,
        env: Any,
        horizon: float = 3.0,  # [s]
        block: int = 5,
        q_x2: float = 1e4,
        q_rate: float = 1.0,
        r: float = 1e-2,
    ) -> None:
        import scipy.sparse as sp

        base = getattr(env, "unwrapped", env)
        opts = base.options
        if opts.residual or opts.nominal.name != "cartpole":
            raise ValueError("MPCPolicy acts on CartPoleNatCoord-v1 (the plain cart-pole)")
        if not (isinstance(block, int) and block >= 1):
            raise ValueError(f"block must be an integer >= 1; got {block!r}")
        self.options = opts
        self.slices = base.obs_slices
        m = opts.nominal
        self.L = m.L
        A, B, C = linear_model(m.m1, m.m2, m.L, m.g, 0.0, opts.h)
        H = max(block, int(round(horizon / opts.h)) // block * block)
        self.H, self.block = H, block
        nb = H // block
        # δs_j = A^j δs0 + Σ_{i<j} A^{j−1−i} B δF_i (j = 1..H): Phi (4H, 4), Gam (4H, H)
        powers = [np.eye(4)]
        for _ in range(H):
            powers.append(A @ powers[-1])
        Phi = np.vstack(powers[1:])
        Gam = np.zeros((4 * H, H))
        for j in range(1, H + 1):
            for i in range(j):
                Gam[4 * (j - 1) : 4 * j, i] = powers[j - 1 - i] @ B
        E = np.kron(np.eye(nb), np.ones((block, 1)))  # (H, nb): the input held over each block
        G = Gam @ E
        Qs = q_x2 * np.outer(C, C) + q_rate * np.diag([0.0, 0.0, 1.0, 1.0])
        Qbar = np.kron(np.eye(H), Qs)
        P = 2.0 * (G.T @ Qbar @ G + r * E.T @ E)
        self._lin = 2.0 * G.T @ Qbar @ Phi  # q = _lin @ δs0
        self._E = E
        self._qp = (sp.csc_matrix(np.triu(P)), sp.csc_matrix(E), H, nb)
        self._solver = None
        self._fmax = float(opts.force_limit[0])
        self._table: np.ndarray | None = None
        self.solve_times: list[float] = []

    def _new_solver(self):
        import osqp

        P, E, H, nb = self._qp
        solver = osqp.OSQP()
        solver.setup(
            P,
            np.zeros(nb),
            E,
            np.full(H, -np.inf),
            np.full(H, np.inf),
            verbose=False,
            warm_starting=True,
            eps_abs=1e-7,
            eps_rel=1e-7,
            max_iter=4000,
            polishing=False,
        )
        return solver

    def reset(self, trajectory: dict | Any) -> None:
        """Precompute sᵃⁿ(t_k), F1ᵃⁿ(t_k) of the episode's path, padded by the horizon."""
        self._solver = self._new_solver()  # a fresh solver per episode: episodes are independent
        tab = reference_table(self.options, trajectory)
        self._table = np.vstack([tab, np.repeat(tab[-1:], self.H + 1, axis=0)])

    def on_reset(self, info: dict) -> None:
        self.reset(info["trajectory"])
        if "plant" in info:  # a randomised plant: the actuator's limit is known to its controller
            limit = info["plant"]["force_limit"]
            self._fmax = np.inf if limit is None else float(limit)

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        if self._table is None:
            raise RuntimeError("call reset(trajectory) (or on_reset(info)) before predict")
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        sl = self.slices
        out = np.zeros((obs.shape[0], 1))
        for b in range(obs.shape[0]):
            s_meas, k = minimal_state(obs[b], sl, self.L, self.options.steps)
            ds0 = s_meas - self._table[k, :4]
            f_ref = self._table[k : k + self.H, 4]
            t0 = time.perf_counter()
            self._solver.update(q=self._lin @ ds0, l=-self._fmax - f_ref, u=self._fmax - f_ref)
            res = self._solver.solve(raise_error=False)
            self.solve_times.append(time.perf_counter() - t0)
            dF = float(res.x[0]) if res.x is not None and np.isfinite(res.x[0]) else 0.0
            force = float(np.clip(f_ref[0] + dF, -self._fmax, self._fmax))
            out[b, 0] = force / self.options.force_scale
        return (out[0] if np.asarray(observation).ndim == 1 else out), state
