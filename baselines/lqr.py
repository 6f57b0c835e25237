"""A classical baseline for the cart-pole: LQR tracking of the analytical trajectory.

Model-specific by nature (it linearises the cart-pole), so it lives with the baselines and not in
the model-generic ``ctc_gym.policies``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .linear import linear_model, minimal_state, reference_table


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
