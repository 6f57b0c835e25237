import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import ctc_gym  # noqa: F401
from ctc_gym.sb3 import NativeVecEnv

KW = {
    "trajectory": {"duration": 1.0, "moves": [{"distance": 0.2, "steepness": 1.5, "center": 0.5}]},
    "randomize_trajectory": {"distance": [0.1, 0.3], "steepness": [1.0, 1.5], "center": [0.4, 0.6]},
    "sensor_noise": {"position": 1e-3},
    "force_limit": 0.3,
}


def test_native_adapter_matches_dummy_vec_env():
    native = NativeVecEnv(3, residual=True, **KW)
    dummy = DummyVecEnv([lambda: gym.make("ctc_gym:CartPoleNatCoordResidual-v0", **KW) for _ in range(3)])
    native.seed(5)
    dummy.seed(5)
    assert np.array_equal(native.reset(), dummy.reset())
    rng = np.random.default_rng(0)
    dones = 0
    for _ in range(350):  # 100-step episodes: several same-step resets
        act = rng.uniform(-1, 1, (3, 1))
        oa, ra, da, ia = native.step(act)
        ob, rb, db, ib = dummy.step(act)
        assert np.max(np.abs(oa - ob)) <= 1e-12 and np.max(np.abs(ra - rb)) <= 1e-6
        assert np.array_equal(da, db)
        for i in np.flatnonzero(da):
            dones += 1
            assert np.array_equal(ia[i]["terminal_observation"], ib[i]["terminal_observation"])
            assert ia[i]["TimeLimit.truncated"] == ib[i]["TimeLimit.truncated"]
        assert ia[0]["x2_error"] == ib[0]["x2_error"]
    assert dones >= 9
