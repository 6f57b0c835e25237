import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import DependencyNotInstalled
from gymnasium.wrappers import RecordEpisodeStatistics, TimeLimit
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv, VecVideoRecorder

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
    dummy = DummyVecEnv([lambda: gym.make("ctc_gym:CartPoleNatCoordResidual-v1", **KW) for _ in range(3)])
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


ENV_ID = "ctc_gym:CartPoleNatCoordResidual-v1"


def _dummy(num: int, monitor: bool = True, **kw) -> DummyVecEnv:
    def make():
        env = gym.make(ENV_ID, **KW, **kw)
        return Monitor(env) if monitor else env

    return DummyVecEnv([make for _ in range(num)])


def _assert_same_info(a: dict, b: dict) -> None:
    assert set(a) == set(b)
    for key in a:
        if isinstance(a[key], dict):
            assert a[key] == b[key], key
        else:
            np.testing.assert_allclose(a[key], b[key], rtol=0, atol=1e-12, err_msg=key)


def test_render_mode_is_kept_and_frames_match_dummy_vec_env(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    native = NativeVecEnv(2, residual=True, render_mode="rgb_array", **KW)
    dummy = _dummy(2, render_mode="rgb_array")
    assert native.render_mode == dummy.render_mode == "rgb_array"
    assert native.metadata["render_fps"] == dummy.get_attr("metadata")[0]["render_fps"]
    native.seed(1)
    dummy.seed(1)
    native.reset()
    dummy.reset()
    for _ in range(3):
        native.step(np.full((2, 1), 0.5))
        dummy.step(np.full((2, 1), 0.5))
    images = native.get_images()
    assert len(images) == 2 and all(im.shape == (400, 600, 3) and im.dtype == np.uint8 for im in images)
    assert np.array_equal(native.render(), dummy.render())  # the two frames tiled alike
    native.close()
    dummy.close()


def test_vec_video_recorder_records_the_native_env(tmp_path, monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    native = NativeVecEnv(2, residual=True, render_mode="rgb_array", **KW)
    try:
        import moviepy  # noqa: F401
    except ImportError:
        # The recorder checks the render mode first, then needs moviepy to write videos.
        with pytest.raises(DependencyNotInstalled):
            VecVideoRecorder(native, str(tmp_path), record_video_trigger=lambda step: step == 0)
        native.reset()
        frame = native.render()
        assert frame.shape == (800, 600, 3) and frame.dtype == np.uint8  # 2 frames of 400 x 600
        assert frame.std() > 0
        return
    rec = VecVideoRecorder(native, str(tmp_path), record_video_trigger=lambda step: step == 0, video_length=4)
    rec.reset()
    for _ in range(6):
        rec.step(np.zeros((2, 1)))
    rec.close()
    videos = list(tmp_path.glob("*.mp4"))
    assert len(videos) == 1 and videos[0].stat().st_size > 0


def test_set_options_applies_to_the_next_reset_only():
    move = {"distance": 0.25, "steepness": 1.2, "center": 0.5}
    native = NativeVecEnv(2, residual=True, **KW)
    dummy = _dummy(2)
    for venv in (native, dummy):
        venv.seed(7)
        venv.set_options([{"trajectory": {"moves": [move]}}, {}])  # sub-env 1 keeps its sampled path
    assert np.array_equal(native.reset(), dummy.reset())
    for a, b in zip(native.reset_infos, dummy.reset_infos):
        _assert_same_info(a, b)
    assert native.reset_infos[0]["trajectory"]["moves"][0]["distance"] == 0.25
    assert native.reset_infos[1]["trajectory"]["moves"][0]["distance"] != 0.25
    for venv in (native, dummy):
        venv.seed(7)
        venv.set_options({"trajectory": {"moves": [move]}})  # one dict: every sub-env
    assert np.array_equal(native.reset(), dummy.reset())
    assert all(info["trajectory"]["moves"][0]["distance"] == 0.25 for info in native.reset_infos)
    native.seed(7)
    dummy.seed(7)
    assert np.array_equal(native.reset(), dummy.reset())  # options were used once
    assert all(info["trajectory"]["moves"][0]["distance"] != 0.25 for info in native.reset_infos)


def test_spec_matches_the_single_env_of_dummy_vec_env():
    native = NativeVecEnv(2, residual=True, **KW)
    spec, ref = native.get_attr("spec")[0], _dummy(1, monitor=False).get_attr("spec")[0]
    assert spec is not None
    assert (spec.id, spec.kwargs, spec.max_episode_steps) == (ref.id, ref.kwargs, ref.max_episode_steps)
    assert native.get_attr("spec", indices=[1]) == [spec]
    env = gym.make(spec)  # the spec rebuilds one sub-env
    env.reset(seed=3)
    native.seed(3)
    assert np.array_equal(env.reset(seed=3)[0], native.reset()[0])
    crane = NativeVecEnv(1, residual=False, system="crane_hoist")
    assert crane.get_attr("spec")[0].id == "CraneHoistNatCoord-v1"


def test_episode_statistics_match_monitor_and_evaluate_policy_does_not_warn():
    native = NativeVecEnv(3, residual=True, **KW)
    dummy = _dummy(3)
    for cls in (Monitor, TimeLimit, gym.Wrapper, RecordEpisodeStatistics):
        assert native.env_is_wrapped(cls) == dummy.env_is_wrapped(cls), cls
    native.seed(2)
    dummy.seed(2)
    native.reset()
    dummy.reset()
    rng = np.random.default_rng(1)
    episodes = 0
    for _ in range(250):
        act = rng.uniform(-1, 1, (3, 1))
        _, _, da, ia = native.step(act)
        _, _, db, ib = dummy.step(act)
        for i in np.flatnonzero(db):
            episodes += 1
            ea, eb = ia[i]["episode"], ib[i]["episode"]
            assert (ea["r"], ea["l"]) == (eb["r"], eb["l"])
            _assert_same_info(native.reset_infos[i], dummy.reset_infos[i])
        assert all("episode" not in ia[i] for i in np.flatnonzero(~da))
    assert episodes >= 6

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros((len(obs), 1)), None

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        native.seed(4)
        dummy.seed(4)
        ra = evaluate_policy(Zero(), native, n_eval_episodes=6, return_episode_rewards=True)
        rb = evaluate_policy(Zero(), dummy, n_eval_episodes=6, return_episode_rewards=True)
    assert ra == rb


def test_options_of_the_wrong_length_or_kind_name_the_field():
    native = NativeVecEnv(2, residual=True, **KW)
    native.set_options([{"trajectory": {"moves": [{"distance": 0.2}]}}])
    with pytest.raises(ValueError, match="options list must have 2 entries; got 1"):
        native.reset()
    native.set_options({"speed": 1.0})
    with pytest.raises(ValueError, match="reset options must be"):
        native.reset()


def test_sb3_collects_episode_returns_from_the_bare_adapter():
    from stable_baselines3 import PPO

    native = NativeVecEnv(2, residual=True, **KW)
    state = np.random.get_state()  # PPO(seed=...) seeds numpy's global generator: put it back
    try:
        model = PPO("MlpPolicy", native, n_steps=128, batch_size=64, n_epochs=1, seed=0, device="cpu")
        model.learn(total_timesteps=256)
    finally:
        np.random.set_state(state)
    assert len(model.ep_info_buffer) == 2  # 128 steps of 2 envs: one 100-step episode each
    assert all(info["l"] == 100 for info in model.ep_info_buffer)


def test_log_tracking_reward_replaces_the_reward_by_the_log_of_the_errors():
    from ctc_gym.sb3 import LogTrackingReward, NativeVecEnv

    venv = LogTrackingReward(NativeVecEnv(2, residual=True, force_limit=0.3554), scale=1e-3)
    venv.seed(0)
    venv.reset()
    for _ in range(300):
        _, rew, _, infos = venv.step(np.full((2, 1), 0.3, dtype=np.float32))
    for r, info in zip(rew, infos):
        e = info["x2_error"] / 1e-3
        assert r == pytest.approx(-np.log1p(e * e) + info["reward_effort"], rel=1e-6)
        assert abs(info["x2_error"]) > 1e-3  # saturated: the log is far from the quadratic
    with pytest.raises(ValueError, match="scale"):
        LogTrackingReward(NativeVecEnv(1), scale=0.0)
