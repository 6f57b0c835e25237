"""The training-side wrappers of the generalist: the reward relative to the controller alone on
the same episode, the log reward's residual penalty, and the symlog observation normaliser."""

import warnings

import gymnasium as gym
import numpy as np
import pytest

from baselines.train_residual import UsageError, check_hyperparams
from ctc_gym.sb3 import (
    ControllerRelativeReward,
    LogTrackingReward,
    NativeVecEnv,
    SymlogVecNormalize,
    observation_scales,
    symlog,
    unit_scale,
)

#: Short episodes of drawn plants with every effect on, so that a few hundred steps cross several
#: episode boundaries (and the sensor noise, force limit and delay all differ per sub-env).
KW = {
    "trajectory": {"duration": 0.4, "moves": [{"distance": 0.2, "steepness": 1.5, "center": 0.2}]},
    "randomize_trajectory": {"distance": [0.1, 0.3], "steepness": [1.0, 1.5], "center": [0.15, 0.25]},
    "randomize_plant": {
        "m2": [0.8, 1.2],
        "L": [0.95, 1.05],
        "viscous": [0.0, 0.5],
        "force_limit": {"range": [0.3, 1.0], "unbounded_probability": 0.5},
        "actuator_delay_steps": [0, 1, 2],
        "sensor_noise": {"position": [0.0, 1e-3], "velocity": [0.0, 1e-2]},
    },
    "residual_scale": 0.5,
    "preview_steps": 2,
    "preview_dt": 0.1,
}


def _relative(num: int, seed: int, penalty: float = 0.0) -> ControllerRelativeReward:
    venv = NativeVecEnv(num, residual=True, **KW)
    env = ControllerRelativeReward(venv, scale=5e-4, residual_penalty=penalty)
    env.venv.seed(seed)
    return env


def test_relative_reward_of_the_controller_alone_is_exactly_zero_across_episodes():
    env = _relative(3, 11)
    env.reset()
    ends = 0
    zero = np.zeros((3, 1), dtype=np.float32)
    for _ in range(130):  # 40-step episodes: three boundaries per sub-env
        _, rew, done, _ = env.step(zero)
        assert np.all(rew == 0.0)
        ends += int(done.sum())
    assert ends == 9
    env.reset()  # a reset without a new seed continues the generators: still in step
    for _ in range(50):
        _, rew, _, _ = env.step(zero)
        assert np.all(rew == 0.0)


def test_relative_reward_equals_the_log_ratio_to_an_independent_controller_run():
    # The shadow must be the same episode as the controller alone in an independent single env
    # seeded as the sub-env (same plant, path, noise): the reward is then the log-error
    # difference to that run, minus the residual penalty.
    num, seed, scale, w = 2, 3, 5e-4, 0.25
    env = _relative(num, seed, penalty=w)
    env.reset()
    env_id = "ctc_gym:CartPoleNatCoordResidual-v1"
    alone = [gym.make(env_id, **KW) for _ in range(num)]
    for i, e in enumerate(alone):
        e.reset(seed=seed + i)
    rng = np.random.default_rng(0)
    for _ in range(90):  # past one episode boundary (40 steps)
        act = rng.uniform(-1, 1, size=(num, 1)).astype(np.float32)
        _, rew, done, infos = env.step(act)
        for i in range(num):
            _, _, term, trunc, ref = alone[i].step(np.zeros(1, dtype=np.float32))
            mine = np.log1p((infos[i]["x2_error"] / scale) ** 2)
            ctc = np.log1p((ref["x2_error"] / scale) ** 2)
            assert rew[i] == pytest.approx(ctc - mine - w * float(act[i, 0]) ** 2, rel=1e-5, abs=1e-6)
            assert done[i] == (term or trunc)
            if term or trunc:
                alone[i].reset()
    assert np.any(rew != 0.0)


def test_relative_reward_refuses_what_it_cannot_pair():
    with pytest.raises(ValueError, match="residual"):
        ControllerRelativeReward(NativeVecEnv(1, residual=False))
    with pytest.raises(ValueError, match="scale"):
        ControllerRelativeReward(NativeVecEnv(1), scale=2.0)
    with pytest.raises(ValueError, match="residual_penalty"):
        ControllerRelativeReward(NativeVecEnv(1), residual_penalty=-1.0)
    unseeded = ControllerRelativeReward(NativeVecEnv(1))
    with pytest.raises(ValueError, match="seed"):
        unseeded.reset()


def test_log_tracking_residual_penalty_replaces_the_effort_term():
    env = LogTrackingReward(NativeVecEnv(2, residual=True, force_limit=0.5), scale=1e-3, residual_penalty=0.5)
    env.seed(0)
    env.reset()
    act = np.array([[0.4], [-0.8]], dtype=np.float32)
    for _ in range(50):
        _, rew, _, infos = env.step(act)
    for i in range(2):
        e = infos[i]["x2_error"] / 1e-3
        assert rew[i] == pytest.approx(-np.log1p(e * e) - 0.5 * float(act[i, 0]) ** 2, rel=1e-6)


def test_unit_scales():
    assert unit_scale("m") == 1e-3
    assert unit_scale("m/s") == pytest.approx(1e-2)
    assert unit_scale("rad/s^2") == pytest.approx(1e-1)
    assert unit_scale("N") == 0.1
    assert unit_scale("kg") == 1.0 and unit_scale("m/h") == 1.0


def test_symlog_normaliser_statistics_transform_and_pickle(tmp_path):
    venv = NativeVecEnv(2, residual=True, **KW)
    venv.seed(0)
    norm = SymlogVecNormalize(venv, norm_reward=False, clip_obs=1e6)
    scales = observation_scales(venv)
    assert scales.shape == venv.observation_space.shape
    first = norm.reset()
    raw = [norm.get_original_obs()]
    for _ in range(60):
        norm.step(np.zeros((2, 1), dtype=np.float32))
        raw.append(norm.get_original_obs())
    raw = np.concatenate(raw)
    y = symlog(raw, scales)
    # The running statistics are those of symlog(x) (RunningMeanStd starts from count 1e-4).
    assert np.allclose(norm.obs_rms.mean, y.mean(axis=0), rtol=1e-3, atol=1e-6)
    assert np.allclose(norm.obs_rms.var, y.var(axis=0), rtol=1e-2, atol=1e-4)
    x = raw[-2:]
    z = norm.normalize_obs(x)
    assert np.allclose(z, (symlog(x, scales) - norm.obs_rms.mean) / np.sqrt(norm.obs_rms.var + norm.epsilon))
    assert np.allclose(norm.unnormalize_obs(z), x, rtol=1e-5, atol=1e-9)  # z is float32
    assert first.shape == (2, scales.size)
    norm.save(tmp_path / "v.pkl")
    back = SymlogVecNormalize.load(str(tmp_path / "v.pkl"), NativeVecEnv(2, residual=True, **KW))
    assert type(back) is SymlogVecNormalize
    assert np.array_equal(back.normalize_obs(x), z)
    with pytest.raises(ValueError, match="scales"):
        SymlogVecNormalize(venv, scales=np.ones(3))


def test_training_config_accepts_the_new_keys_and_bounds_them():
    check_hyperparams("ppo", {"reward": "relative_log", "residual_penalty": 0.01}, "t")
    check_hyperparams("ppo", {"normalize": {"norm_obs": True, "symlog": True}}, "t")
    with pytest.raises(UsageError, match="residual_penalty"):
        check_hyperparams("ppo", {"residual_penalty": -0.1}, "t")
    with pytest.raises(UsageError, match="reward"):
        check_hyperparams("ppo", {"reward": "quadratic"}, "t")
    with pytest.raises(UsageError, match="normalize"):
        check_hyperparams("ppo", {"normalize": {"symlog": "yes"}}, "t")


def test_training_episodes_of_the_generalist_leave_noise_and_limit_out_and_add_nominal_ones():
    from baselines.common import load_scenario
    from baselines.train_residual import deep_merge, load_hyperparams

    scenario = load_scenario("randomized")
    train = deep_merge(scenario, load_hyperparams("ppo", "randomized")["training_env_kwargs"])
    assert {"sensor_noise", "force_limit"} <= set(scenario["randomize_plant"])
    assert not {"sensor_noise", "force_limit"} & set(train["randomize_plant"])
    rest = {k: v for k, v in scenario["randomize_plant"].items() if k not in ("sensor_noise", "force_limit")}
    assert train["randomize_plant"] == {**rest, "nominal_probability": 0.5}
    assert {k: v for k, v in train.items() if k != "randomize_plant"} == {
        k: v for k, v in scenario.items() if k != "randomize_plant"
    }
    merged = deep_merge({"a": {"b": 1, "c": 2}}, {"a": {"c": None, "d": 3}, "e": 4})
    assert merged == {"a": {"b": 1, "d": 3}, "e": 4}
    env = NativeVecEnv(2, residual=True, **train)
    assert not env.venv.options.noise_possible
    env.reset()
    assert np.isinf(env.venv._sim.drawn[0]["force_limit"]).all()  # no force limit drawn


def test_fine_tuning_from_an_agent_with_frozen_observation_statistics(tmp_path, capsys):
    import pickle

    from baselines.train_residual import ROOT, main

    src = ROOT / "baselines" / "models" / "random_moves"
    out = tmp_path / "ft"
    hp = (
        f"{{init_from: '{src}', normalize: {{norm_obs: true, norm_reward: true, clip_obs: 10.0, "
        "freeze_obs: true}, n_steps: 128, eval_freq: 1024, eval_episodes: 1, learning_rate: 1.0e-4}"
    )
    argv = ["--algo", "ppo", "--scenario", "random_moves", "--timesteps", "2048", "--seed", "0"]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert main([*argv, "--out", str(out), "--hp", hp, "--no-progress"]) == 0
    assert not [w for w in caught if "Monitor" in str(w.message)]  # no double episode statistics
    with open(src / "vecnormalize.pkl", "rb") as fh:
        before = pickle.load(fh).obs_rms
    with open(out / "checkpoints" / "vecnormalize_2048.pkl", "rb") as fh:
        after = pickle.load(fh).obs_rms
    assert np.array_equal(before.mean, after.mean) and np.array_equal(before.var, after.var)
    with open(out / "checkpoints" / "vecnormalize_2048.pkl", "rb") as fh:
        returns = pickle.load(fh).ret_rms  # started afresh: this run's 2048 rewards only
    assert returns.count == pytest.approx(2048, abs=1)
    from stable_baselines3 import PPO

    old = PPO.load(src / "best_model.zip", device="cpu").policy.state_dict()
    new = PPO.load(out / "checkpoints" / "model_2048.zip", device="cpu").policy.state_dict()
    assert any(not np.array_equal(old[k].numpy(), new[k].numpy()) for k in old)  # it trained
    capsys.readouterr()
    bad = main([*argv, "--out", str(tmp_path / "x"), "--hp", f"{{init_from: '{tmp_path}'}}", "--no-progress"])
    assert bad == 2 and "init_from" in capsys.readouterr().err


def test_no_harm_validation_ranks_every_harmless_policy_above_any_harmful_one(tmp_path):
    """The no-harm score over several scenarios, against ratios computed here from independent
    rollouts of the same seeds: the mean of the per-scenario mean ratios when no scenario is worse
    than the controller, else 1 + the worst scenario mean; eval.csv gets one column per scenario."""

    from baselines.common import RESIDUAL_ID, load_scenario, rollout, scenario_env_id
    from baselines.train_residual import VALIDATION_SEED, append_eval, read_best
    from ctc_gym.scoring import PRIMARY

    hp = {"validation": "no_harm", "validation_scenarios": {"paper": 1, "random_moves": 2}}
    trainer = _trainer(tmp_path, "paper", None, hp)

    def ratio(name, a, n):
        kwargs = {**load_scenario(name), **(trainer.hp.get("env_kwargs") or {})}
        env = gym.make(scenario_env_id(RESIDUAL_ID, kwargs), **kwargs)
        out = []
        for j in range(n):
            mine = rollout(env, _Fixed(a), VALIDATION_SEED + j).metrics()[PRIMARY]
            ctc = rollout(env, _Fixed(0.0), VALIDATION_SEED + j).metrics()[PRIMARY]
            out.append(mine / ctc)
        return float(np.mean(out))

    zero = trainer.validate(_Fixed(0.0), _Identity())
    assert zero == pytest.approx(1.0, abs=1e-12)  # the controller itself: ratio 1 everywhere, no harm
    push = trainer.validate(_Fixed(0.3), _Identity())
    parts = {"paper": ratio("paper", 0.3, 1), "random_moves": ratio("random_moves", 0.3, 2)}
    assert trainer.last_parts == pytest.approx(parts, rel=1e-12)
    assert max(parts.values()) > 1 and push == pytest.approx(1 + max(parts.values()), rel=1e-12)
    csv_path = tmp_path / "eval.csv"
    append_eval(csv_path, 10, zero, None)
    append_eval(csv_path, 20, push, trainer.last_parts)
    text = csv_path.read_text().splitlines()
    assert text[0] == "timesteps,score,paper,random_moves" and text[1].startswith("10,1,")
    assert read_best(csv_path) == pytest.approx(1.0)


def test_validation_measures_an_agent_with_an_estimator_against_the_controller_on_the_measurement(tmp_path):
    """An agent's ``estimator`` is part of the agent: its validation ratio divides by the plain
    controller on the measured state, so a zero residual on the Kalman estimate scores ctc+kf's
    ratio to ctc (well below 1 under sensor noise), from independent rollouts of the same seeds."""

    from baselines.common import RESIDUAL_ID, load_scenario, rollout, scenario_env_id
    from baselines.train_residual import VALIDATION_SEED
    from ctc_gym.scoring import PRIMARY

    trainer = _trainer(
        tmp_path, "noisy", {"estimator": "kalman"}, {"validation": "relative", "eval_episodes": 1}
    )

    score = trainer.validate(_Fixed(0.0), _Identity())
    kwargs = {**load_scenario("noisy"), **trainer.hp["env_kwargs"]}
    plain = {k: v for k, v in kwargs.items() if k != "estimator"}
    mine = rollout(gym.make(scenario_env_id(RESIDUAL_ID, kwargs), **kwargs), _Fixed(0.0), VALIDATION_SEED)
    ctc = rollout(gym.make(scenario_env_id(RESIDUAL_ID, plain), **plain), _Fixed(0.0), VALIDATION_SEED)
    expected = mine.metrics()[PRIMARY] / ctc.metrics()[PRIMARY]
    assert score == pytest.approx(expected, rel=1e-12) and score < 0.8


def _trainer(tmp_path, scenario, env_kwargs, hp):
    """A training run's validation on ``scenario`` (nothing trained or written)."""
    import argparse

    from baselines.train_residual import _Trainer

    args = argparse.Namespace(
        algo="ppo",
        scenario=scenario,
        timesteps=1,
        seed=0,
        out=str(tmp_path),
        resume=False,
        env_kwargs=env_kwargs,
        hp=hp,
    )
    return _Trainer(args)


class _Identity:
    """Observation statistics that change nothing."""

    def normalize_obs(self, obs):
        return obs


class _Fixed:
    """A constant residual on the env's own observation (no normalisation)."""

    def __init__(self, a: float) -> None:
        self.a = a

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        return np.full(1, self.a, dtype=np.float32), state
