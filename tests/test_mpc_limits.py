"""The MPC baseline and the physical-limit computation on the cart-pole (baselines/mpc.py,
baselines/limits.py); every system's in tests/test_mpc_generic.py."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("osqp")

from baselines.common import PLAIN_ID, load_scenario, make_policy, rollout  # noqa: E402
from baselines.limits import optimal_inputs, scenario_limit  # noqa: E402
from baselines.linear import linear_model  # noqa: E402
from baselines.mpc import MPCPolicy  # noqa: E402


def test_open_loop_optimum_matches_bounded_least_squares():
    """The sparse OSQP problem against scipy's exact bounded linear least squares on the
    condensed problem (a different method), on a 3 s piece of a saturated move of the cart-pole
    linearised about the hanging rope."""
    from scipy.optimize import lsq_linear

    A, B, C = linear_model(1.0, 1.0, 1.0, 9.81, 0.3, 0.01)
    N = 300
    t = np.arange(1, N + 1) * 0.01
    target = 0.5 * (1 + np.tanh(2.0 * (t - 1.5)))
    f_max = 0.3
    force, states = optimal_inputs(
        np.repeat(A[None], N, axis=0),
        np.repeat(B.reshape(1, 4, 1), N, axis=0),
        np.repeat(C.reshape(1, 1, 4), N, axis=0),
        np.zeros(4),
        np.full((N, 1), -f_max),
        np.full((N, 1), f_max),
        target=target[:, None],
    )
    x2 = states @ C
    G = np.zeros((N, N))  # x2_j = Σ_i C A^(j-1-i) B F_i
    powers = [np.eye(4)]
    for _ in range(N):
        powers.append(A @ powers[-1])
    for j in range(1, N + 1):
        for i in range(j):
            G[j - 1, i] = C @ powers[j - 1 - i] @ B
    exact = lsq_linear(G, target, bounds=(-f_max, f_max), method="bvls", tol=1e-14)
    rms = np.sqrt(np.mean((x2 - target) ** 2))
    rms_exact = np.sqrt(np.mean((G @ exact.x - target) ** 2))
    assert rms == pytest.approx(rms_exact, rel=1e-4)
    assert np.max(np.abs(force)) <= f_max + 1e-12
    assert np.allclose(G @ force[:, 0], x2, atol=1e-6)  # the returned trajectory is that of the force


def test_paper_saturated_limit_is_the_known_floor():
    row = scenario_limit("paper_saturated", refine=0)
    # an independent clairvoyant optimisation gave 8.38 mm RMS on this scenario
    assert row["linear"]["low"]["rms"] == pytest.approx(8.38, abs=0.01)
    assert row["replay"]["open_loop"]["rms"] == pytest.approx(8.38, abs=0.05)
    assert row["limit_lower"] == pytest.approx(8.38, abs=0.01)
    assert row["limit_upper"] == pytest.approx(8.38, abs=0.05)
    assert row["unit"] == "mm"


def _run(scenario: str, policy) -> dict:
    env = gym.make(PLAIN_ID, **load_scenario(scenario))
    actor = policy.bind(env) if hasattr(policy, "bind") else policy
    return rollout(env, actor, 100_000).metrics()


@pytest.mark.expensive
def test_mpc_tracks_the_unbounded_path_and_beats_the_controller_under_saturation():
    mpc = make_policy("mpc")
    paper = _run("paper", mpc)
    assert paper["rms_x2_error_mm"] < 0.05  # the reference feed-forward plus feedback: exact-ish
    sat = _run("paper_saturated", mpc)
    assert sat["max_force_N"] <= 0.3554 + 1e-12  # the limit is a hard constraint
    # ctc 32.9, best shipped agent 15.2, the cart-pole-only MPC this one replaced 10.59, limit 8.38
    assert sat["rms_x2_error_mm"] < 10.6
    assert sat["rms_x2_error_mm"] > 8.3  # ... and no causal policy beats the clairvoyant floor


def test_mpc_refuses_other_envs():
    with pytest.raises(ValueError, match="plain env"):
        MPCPolicy(gym.make("ctc_gym:CartPoleNatCoordResidual-v1"))
