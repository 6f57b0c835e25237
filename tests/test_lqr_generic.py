"""The generic LQR baseline (baselines.lqr.GeneralLQRPolicy) on every registered system, and the
dispatch of ``make_policy("lqr")`` (the cart-pole keeps its own LQR)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from baselines.common import PLAIN_ID, acts_on, make_policy, rollout
from baselines.lqr import GeneralLQRPolicy, LQRTrackingPolicy
from ctc_gym.models import REGISTRY
from ctc_gym.plant import Plant

SYSTEMS = sorted(REGISTRY)

#: Largest |output error| [m] the generic LQR may leave over a default (unbounded) episode. Measured
#: (seed 0, h = 0.01 s): cart-pole 0.093 mm (x2), crane 0.023 / 0.031 mm (x2, z2), quadrotor
#: 0.073 / 0.030 mm (xG, zG); the computed-torque controller leaves 0.3-1 mm on these tasks.
MAX_OUTPUT_ERROR = 0.5e-3
#: The same for an angular output [rad] (the elastic shaft's rotor angle: measured 1.55 mrad over
#: its quarter turn, against 2.6 mrad for the computed-torque controller).
MAX_ANGLE_ERROR = 2.0e-3
#: Largest |ẋ| (SI units) at the linearisation point, the reference's start: the tasks start at
#: rest up to the tails of their arctan moves (measured 0.006-0.012).
MAX_REST_RESIDUAL = 0.05


@pytest.fixture(scope="module", params=SYSTEMS)
def system_env(request):
    sys_ = REGISTRY[request.param]
    env = gym.make(f"ctc_gym:{sys_.env_name(False)}-v1")
    yield sys_, env, GeneralLQRPolicy(env)
    env.close()


@pytest.mark.boundscheck
def test_generic_lqr_tracks_the_default_task(system_env):
    sys_, env, pol = system_env
    opts = env.unwrapped.options
    assert np.all(np.isinf(opts.force_limit)), "the default task is unbounded"
    assert pol.rest_residual < MAX_REST_RESIDUAL
    assert pol.spectral_radius < 1.0
    assert np.abs(np.linalg.eigvals(pol.closed_loop)).max() == pytest.approx(pol.spectral_radius)
    obs, info = env.reset(seed=0)
    pol.on_reset(info)
    worst = np.zeros(len(sys_.outputs))
    steps = 0
    while True:
        action, _ = pol.predict(obs)
        assert action.shape == (opts.nominal.l,)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        err = np.array([info[f"{q.name}_error"] for q in sys_.outputs])
        worst = np.maximum(worst, np.abs(err))
        if terminated or truncated:
            break
    assert not terminated and steps == opts.steps
    bound = np.array([MAX_ANGLE_ERROR if q.unit == "rad" else MAX_OUTPUT_ERROR for q in sys_.outputs])
    assert np.all(worst < bound), f"{sys_.name}: max |output error| {worst}"


def test_linearisation_matches_a_plant_step(system_env):
    """A_d δx and B_d δu against one period of the nonlinear plant (RK4, Baumgarte) from the
    linearisation point plus δ, minus the unperturbed step, both mapped to the independent
    coordinates."""
    _, env, pol = system_env
    opts = env.unwrapped.options
    lin, part = pol.linear, pol.partition
    plant = Plant(opts.nominal, h=opts.h, alpha=opts.alpha, beta=opts.beta, substeps=opts.substeps)

    def step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        q, v = part.natural(x)
        assert np.abs(opts.nominal.phi(q)).max() < 1e-12
        assert np.abs(opts.nominal.phi_q(q) @ v).max() < 1e-12
        plant.reset(q, v)
        plant.step(u)
        return part.state(plant.q, plant.qdot)

    base = step(lin.x0, lin.u0)
    rng = np.random.default_rng(1)
    for _ in range(4):
        dx = 1e-5 * rng.standard_normal(lin.x0.size)
        sim = step(lin.x0 + dx, lin.u0) - base
        pred = pol.Ad @ dx
        # measured: 2e-9 (cart-pole), 2e-6 (crane), 4e-4 (quadrotor: 1e-5 m of zB is 2.5e-4 rad)
        assert np.linalg.norm(sim - pred) <= 1e-2 * np.linalg.norm(pred)
        du = 1e-5 * opts.force_scale * rng.standard_normal(lin.u0.size)
        sim = step(lin.x0, lin.u0 + du) - base
        pred = pol.Bd @ du
        assert np.linalg.norm(sim - pred) <= 1e-3 * np.linalg.norm(pred)  # measured <= 1e-6


def test_partition_keeps_the_outputs_independent(system_env):
    """The dependent coordinates are uncontrolled ones here, so C selects the outputs (for an
    output that is not a coordinate, C is its Jacobian in the independent coordinates)."""
    sys_, env, pol = system_env
    model = env.unwrapped.options.nominal
    part = pol.partition
    assert len(part.independent) == model.n - model.m
    if sys_.servo is not None:
        assert pol.linear.C.shape[0] == model.l and np.all(np.isfinite(pol.linear.C))
        assert np.linalg.matrix_rank(pol.linear.C) == model.l
        return
    assert set(part.dependent) <= set(model.uncontrolled)
    cols = [part.independent.index(c) for c in model.controlled]
    np.testing.assert_allclose(pol.linear.C[:, cols], np.eye(model.l), atol=1e-8)


def test_make_policy_lqr_keeps_the_cartpole_lqr():
    env = gym.make(PLAIN_ID)
    direct = make_policy("lqr", env)
    dispatch = make_policy("lqr")
    assert dispatch.systems is None and acts_on(dispatch, {"system": "uav"})
    bound = dispatch.bind(env)
    assert isinstance(direct, LQRTrackingPolicy) and isinstance(bound, LQRTrackingPolicy)
    reference = LQRTrackingPolicy(env)
    obs, info = env.reset(seed=3)
    for pol in (direct, bound, reference):
        pol.on_reset(info)
    for _ in range(5):
        a = reference.predict(obs)[0]
        np.testing.assert_array_equal(direct.predict(obs)[0], a)
        np.testing.assert_array_equal(bound.predict(obs)[0], a)
        obs, *_ = env.step(a)
    uav = gym.make("ctc_gym:PlanarQuadrotorNatCoord-v1")
    assert isinstance(dispatch.bind(uav), GeneralLQRPolicy)
    assert rollout(uav, dispatch.bind(uav), seed=0).metrics()["steps"] == uav.unwrapped.options.steps
