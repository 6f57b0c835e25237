"""Property-based sweep over the environments' arguments: for every registered id, any drawn set
of arguments either is refused with a one-line ``ValueError`` naming an argument, or gives an env
that runs 200 steps (under arbitrary actions, out-of-range ones included) with finite rewards
and every observation inside the observation space.

The fast tier draws a few examples per id; the ``expensive`` tier many more (derandomized, so a
failure is reproducible)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ctc_gym  # noqa: F401

IDS = {
    "ctc_gym:CartPoleNatCoord-v1": ("m1", "m2", "L"),
    "ctc_gym:CartPoleNatCoordResidual-v1": ("m1", "m2", "L"),
    "ctc_gym:CraneHoistNatCoord-v1": ("m1", "m2", "m_w"),
    "ctc_gym:CraneHoistNatCoordResidual-v1": ("m1", "m2", "m_w"),
}

# Numbers from tame to absurd: each argument is drawn from values inside and outside its range.
wild = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, -1.0, 1e-300, 1e300, 1e-9, 1e9]),
    st.integers(-(10**30), 10**30),
)


def _near(value: float, rel: float = 0.3):
    return st.floats(value * (1 - rel), value * (1 + rel))


def _kwargs(params: tuple[str, ...]):
    plant = st.fixed_dictionaries(
        {}, optional={p: st.one_of(_near(1.0 if p != "m_w" else 0.1), wild) for p in params}
    )
    return st.fixed_dictionaries(
        {},
        optional={
            "force_limit": st.one_of(st.none(), st.floats(0.2, 20.0), wild),
            "force_scale": st.one_of(st.floats(0.5, 50.0), wild),
            "residual_scale": st.one_of(st.floats(0.1, 5.0), wild),
            "plant_params": plant,
            "friction": st.fixed_dictionaries(
                {}, optional={"viscous": st.one_of(st.floats(0, 1), wild), "coulomb": st.floats(0, 0.1)}
            ),
            "controller": st.fixed_dictionaries(
                {},
                optional={
                    "h": st.one_of(st.sampled_from([0.005, 0.01, 0.02]), wild),
                    "max_iterations": st.one_of(st.integers(1, 50), wild),
                },
            ),
            "plant": st.fixed_dictionaries({}, optional={"substeps": st.one_of(st.integers(1, 8), wild)}),
            "actuator_delay_steps": st.one_of(st.integers(0, 5), wild),
            "sensor_noise": st.fixed_dictionaries(
                {},
                optional={
                    "position": st.one_of(st.floats(0, 2e-3), wild),
                    "velocity": st.one_of(st.floats(0, 2e-2), wild),
                },
            ),
            "reward_weights": st.fixed_dictionaries(
                {}, optional={"effort": st.one_of(st.floats(0, 10), wild)}
            ),
            "preview_steps": st.one_of(st.integers(0, 20), wild),
            "max_tracking_error": st.one_of(st.floats(0.01, 10.0), wild),
        },
    )


def _check(env_id: str, kwargs: dict, action_seed: int) -> None:
    try:
        env = gym.make(env_id, **kwargs)
    except ValueError as exc:
        msg = str(exc)
        assert "\n" not in msg and len(msg) < 500, msg
        assert any(key in msg for key in kwargs) or "trajectory" in msg, (kwargs, msg)
        return
    space = env.observation_space
    rng = np.random.default_rng(action_seed)
    obs, _ = env.reset(seed=action_seed)
    assert space.contains(obs), obs
    for _ in range(200):
        action = rng.uniform(-3.0, 3.0, size=env.action_space.shape)  # out-of-range ones too
        obs, reward, terminated, truncated, _ = env.step(action)
        assert space.contains(obs), obs
        assert np.isfinite(reward)
        if terminated or truncated:
            obs, _ = env.reset()
            assert space.contains(obs)


def _property(examples: int):
    @settings(
        max_examples=examples,
        deadline=None,
        derandomize=True,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(data=st.data())
    def run(env_id: str, data) -> None:
        kwargs = data.draw(_kwargs(IDS[env_id]), label="kwargs")
        _check(env_id, kwargs, data.draw(st.integers(0, 2**31 - 1), label="seed"))

    return run


_fast = _property(12)
_many = _property(300)


@pytest.mark.parametrize("env_id", list(IDS))
def test_arguments_are_refused_or_run_inside_the_space(env_id):
    _fast(env_id)


@pytest.mark.expensive
@pytest.mark.parametrize("env_id", list(IDS))
def test_arguments_are_refused_or_run_inside_the_space_many(env_id):
    _many(env_id)
