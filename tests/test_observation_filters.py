"""``observation_filters``: the measured observation low-pass filtered, appended to it."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from stable_baselines3.common.vec_env import DummyVecEnv

import ctc_gym  # noqa: F401
from ctc_gym.envs.vector import NatCoordVectorEnv
from ctc_gym.sb3 import NativeVecEnv

ID = "ctc_gym:CartPoleNatCoordResidual-v1"
KW = {
    "observation_filters": [0.1, 1.0],
    "trajectory": {"duration": 0.5, "moves": [{"distance": 0.2, "steepness": 1.5, "center": 0.25}]},
    "randomize_trajectory": {"distance": [0.1, 0.3], "steepness": [1.0, 1.5], "center": [0.2, 0.3]},
    "sensor_noise": {"position": 1e-3, "velocity": 1e-2},
    "preview_steps": 2,
}


def test_filters_are_exponential_averages_of_the_measured_observation():
    env = gym.make(ID, **KW)
    first, _ = env.reset(seed=3)
    width = first.size // 3
    plain = gym.make(ID, **{k: v for k, v in KW.items() if k != "observation_filters"})
    p0, _ = plain.reset(seed=3)
    assert np.array_equal(first[:width], p0)  # the measured part is the plain observation
    assert np.array_equal(first[width : 2 * width], p0) and np.array_equal(first[2 * width :], p0)
    ys = [p0.copy(), p0.copy()]
    gains = [1 - np.exp(-0.01 / 0.1), 1 - np.exp(-0.01 / 1.0)]
    for _ in range(49):
        obs, *_ = env.step(np.array([0.2]))
        x, *_ = plain.step(np.array([0.2]))
        assert np.array_equal(obs[:width], x)
        for j in range(2):  # an independent recursion
            ys[j] = ys[j] + gains[j] * (x - ys[j])
            assert np.allclose(obs[(1 + j) * width : (2 + j) * width], ys[j], rtol=1e-12, atol=1e-15)
    assert env.observation_space.contains(obs)
    slices = env.unwrapped.obs_slices
    assert slices["filtered:0.1"] == slice(width, 2 * width)
    assert slices["filtered:1"] == slice(2 * width, 3 * width)
    assert "`observation_filters`" in type(env.unwrapped).__doc__  # the manual has it


def test_filters_check_env_and_the_vector_env_equals_the_single_env():
    check_env(gym.make(ID, **KW).unwrapped, skip_render_check=True)
    vec = NatCoordVectorEnv(num_envs=3, residual=True, **KW)
    singles = [gym.make(ID, **KW) for _ in range(3)]
    vo, _ = vec.reset(seed=0)
    assert np.array_equal(vo, np.array([s.reset(seed=i)[0] for i, s in enumerate(singles)]))
    done = np.zeros(3, dtype=bool)
    for _ in range(120):  # 50-step episodes: NEXT_STEP autoresets in between
        vo, _, term, trunc, _ = vec.step(np.full((3, 1), 0.1))
        for i, s in enumerate(singles):
            so = s.reset()[0] if done[i] else s.step(np.array([0.1]))[0]
            assert np.array_equal(vo[i], so)
        done = term | trunc


def test_filters_in_the_sb3_adapter_equal_dummy_vec_env():
    native = NativeVecEnv(2, residual=True, **KW)
    dummy = DummyVecEnv([lambda: gym.make(ID, **KW) for _ in range(2)])
    native.seed(4)
    dummy.seed(4)
    assert np.array_equal(native.reset(), dummy.reset())
    act = np.full((2, 1), -0.3, dtype=np.float32)
    for _ in range(110):  # the SB3 reset in the same step: the filters start at the new episode
        a, _, da, ia = native.step(act)
        b, _, db, ib = dummy.step(act)
        assert np.array_equal(a, b) and np.array_equal(da, db)
        for i in np.flatnonzero(da):
            assert np.array_equal(ia[i]["terminal_observation"], ib[i]["terminal_observation"])


@pytest.mark.parametrize(
    "value, match",
    [
        ([0.0], r"observation_filters\[0\]"),
        ([0.1, 1e3], r"observation_filters\[1\]"),
        ([0.1, 0.1], "distinct"),
        ([0.1, 0.2, 0.3, 0.4, 0.5], "at most 4"),
        (0.1, "list"),
    ],
)
def test_filters_refuse_bad_values(value, match):
    with pytest.raises(ValueError, match=match):
        gym.make(ID, observation_filters=value)
