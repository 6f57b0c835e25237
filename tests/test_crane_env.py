"""The crane environments, tested the same way as the cart-pole's."""

import os

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest

import ctc_gym  # noqa: F401
from ctc_gym.envs import CraneHoistNatCoordEnv, CraneHoistNatCoordResidualEnv
from ctc_gym.envs.vector import NatCoordVectorEnv
from ctc_gym.policies import ComputedTorquePolicy

IDS = ["ctc_gym:CraneHoistNatCoord-v1", "ctc_gym:CraneHoistNatCoordResidual-v1"]
SHORT = {
    "trajectory": {
        "duration": 2.0,
        "x2": {"x0": 0.0, "moves": [{"distance": 0.3, "center": 1.0}]},
        "z2": {"x0": -1.2, "moves": [{"distance": 0.2, "steepness": 1.0, "center": 1.0}]},
    },
    "sensor_noise": {"position": 1e-3, "velocity": 1e-2},
    "plant_params": {"m2": 1.2},
    "force_limit": [0.5, 12.0],
}


def test_default_task_tracks_like_reproduce():
    env = gym.make(IDS[1])
    obs, _ = env.reset(seed=0)
    assert obs.shape == (50,)
    worst = np.zeros(2)
    for _ in range(1500):
        obs, r, te, tr, info = env.step(np.zeros(2))
        worst = np.maximum(worst, np.abs([info["x2_error"], info["z2_error"]]))
    assert tr and not te
    assert worst[0] == pytest.approx(0.995e-3, abs=2e-5) and worst[1] == pytest.approx(0.798e-3, abs=2e-5)
    assert info["force_applied"].shape == (2,) and info["l_ref"] > 1.0


def test_same_seed_same_episode():
    runs = []
    for seed in (3, 3, 4):
        env = gym.make(IDS[1], **SHORT)
        env.reset(seed=seed)
        rng = np.random.default_rng(0)
        runs.append(np.concatenate([env.step(rng.uniform(-0.3, 0.3, 2))[0] for _ in range(150)]))
    assert np.array_equal(runs[0], runs[1]) and not np.allclose(runs[0], runs[2])


@pytest.mark.parametrize("residual", [False, True])
def test_single_and_vector_agree(residual):
    n = 2
    vec = NatCoordVectorEnv(num_envs=n, residual=residual, system="crane_hoist", **SHORT)
    cls = CraneHoistNatCoordResidualEnv if residual else CraneHoistNatCoordEnv
    singles = [cls(**SHORT) for _ in range(n)]
    vobs, _ = vec.reset(seed=21)
    assert np.array_equal(vobs, np.stack([e.reset(seed=21 + i)[0] for i, e in enumerate(singles)]))
    rng = np.random.default_rng(1)
    pending = np.zeros(n, dtype=bool)
    for _ in range(230):
        act = rng.uniform(-0.5, 0.5, size=(n, 2))
        vobs, vrew, vterm, vtrunc, _ = vec.step(act)
        for i, e in enumerate(singles):
            if pending[i]:
                o, r, te, tr = *e.reset()[:1], 0.0, False, False
            else:
                o, r, te, tr, _ = e.step(act[i])
            assert np.max(np.abs(vobs[i] - o)) <= 1e-9 and abs(vrew[i] - r) <= 1e-9
            assert vterm[i] == te and vtrunc[i] == tr
        pending = vterm | vtrunc


def test_zero_residual_equals_reference_policy():
    plain, resid = gym.make(IDS[0], **SHORT), gym.make(IDS[1], **SHORT)
    policy = ComputedTorquePolicy(plain)
    obs, _ = plain.reset(seed=9)
    resid.reset(seed=9)
    state, start, worst = None, True, 0.0
    for _ in range(200):
        a, state = policy.predict(obs, state, np.array([start]))
        start = False
        obs, _, _, _, info = plain.step(a)
        _, _, _, _, rinfo = resid.step(np.zeros(2))
        worst = max(worst, np.max(np.abs(info["force_applied"] - rinfo["force_applied"])))
    assert worst <= 1e-9


def test_rendering_shows_the_rope_length():
    env = gym.make(IDS[0], render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (400, 600, 3)
    for _ in range(300):
        env.step(np.array([0.0, -0.49]))
    assert not np.array_equal(frame, env.render())


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"randomize_trajectory": True}, "randomize_trajectory"),
        ({"model": {"m_w": 0}}, "model.m_w"),
        ({"controller": {"Kp": [1, 2, 3]}}, "controller.Kp"),
        ({"force_limit": [1.0]}, "force_limit"),
        ({"trajectory": {"x2": {"x0": 0}}}, "trajectory.z2"),
        ({"trajectory": {"x2": {"x0": 0}, "z2": {"x0": -0.3, "moves": [{"distance": 0.0}]}}}, "rope length"),
        ({"trajectory": {"x2": {"x0": 0}, "z2": {"x0": -0.2}}}, "below the cart"),
        ({"system": "cartpole"}, "system"),
    ],
)
def test_invalid_kwargs_raise(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CraneHoistNatCoordResidualEnv(**kwargs)


def test_make_vec_crane():
    v = gym.make_vec(IDS[1], num_envs=3, vectorization_mode="vector_entry_point")
    obs, _ = v.reset(seed=0)
    assert obs.shape == (3, 50)
    obs, r, te, tr, info = v.step(np.zeros((3, 2)))
    assert info["force_applied"].shape == (3, 2)


def test_scoring_is_model_generic():
    from baselines.common import ReferenceControllerPolicy, rollout

    env = gym.make(IDS[1])
    policy = ReferenceControllerPolicy()
    rec = rollout(env, policy, seed=0)
    m = rec.metrics()
    assert m["max_x2_error_mm"] == pytest.approx(0.995, abs=0.02)
    assert m["max_z2_error_mm"] == pytest.approx(0.798, abs=0.02)
    for key in ("rms_x1_error_mm", "rms_l_error_mm", "rms_theta_error_mrad", "rms_force_error_N"):
        assert np.isfinite(m[key])
    assert m["max_force_error_N"] < 0.05 and m["steps"] == 1500
    # the headline: the output-error norm over the tracking scales (both 0.01 m = 10 mm)
    assert m["rms_scaled_output_error"] == pytest.approx(m["rms_output_error_mm"] / 10.0, rel=1e-12)


def test_names_come_from_the_declaration():
    """The crane's derived quantity is θ: its reward term is reward_theta, and it keeps none of
    the cart-pole's old names."""
    env = gym.make(IDS[0], trajectory=SHORT["trajectory"])
    env.reset(seed=0)
    for _ in range(400):
        _, r, te, tr, info = env.step(np.array([1.0, 0.0]))
        terms = sorted(k for k in info if k.startswith("reward_"))
        assert terms == ["reward_effort", "reward_theta", "reward_tracking"]
        assert r == pytest.approx(sum(info[k] for k in terms), rel=1e-12, abs=1e-15)
        if te or tr:
            break
    assert te and info["termination_reason"] == "output_off_path"
    assert "legacy_termination_reason" not in info
