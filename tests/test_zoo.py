"""configs/train/*.yaml are RL Baselines3 Zoo hyper-parameter files, and mean in the zoo what they
mean in ``baselines.train_residual``."""

import argparse
import glob
import inspect
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("rl_zoo3")

from rl_zoo3.exp_manager import ExperimentManager  # noqa: E402
from rl_zoo3.utils import ALGOS as ZOO_ALGOS  # noqa: E402

from baselines.train_residual import ZOO_ENV_ID, _Trainer, train_config_path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = sorted(glob.glob(str(ROOT / "configs" / "train" / "*.yaml")))


class _BoxEnv:  # what the zoo's action-noise step reads of the training env
    action_space = gym.spaces.Box(-1.0, 1.0, (1,))


def _zoo_preprocess(path: str, tmp_path: Path) -> tuple[ExperimentManager, dict]:
    algo = Path(path).stem
    manager = ExperimentManager(argparse.Namespace(), algo, ZOO_ENV_ID, str(tmp_path), config=path, verbose=0)
    raw, saved = manager.read_hyperparameters()
    hp, _wrapper, _callbacks, _vec_wrapper = manager._preprocess_hyperparams(raw)
    return manager, manager._preprocess_action_noise(hp, saved, _BoxEnv())


def test_every_algorithm_has_a_config():
    assert {Path(p).stem for p in CONFIGS} == {"ppo", "sac", "td3"}


@pytest.mark.parametrize("path", CONFIGS, ids=[Path(p).stem for p in CONFIGS])
def test_zoo_preprocessing_leaves_only_arguments_of_the_algorithm(path, tmp_path):
    manager, hp = _zoo_preprocess(path, tmp_path)
    algo = Path(path).stem
    params = set(inspect.signature(ZOO_ALGOS[algo].__init__).parameters) - {"self", "env"}
    assert set(hp) <= params, sorted(set(hp) - params)
    assert manager.n_timesteps > 0 and manager.normalize is True
    assert manager.normalize_kwargs["norm_obs"] is True


@pytest.mark.parametrize("path", CONFIGS, ids=[Path(p).stem for p in CONFIGS])
def test_zoo_and_train_residual_resolve_the_same_hyperparameters(path, tmp_path, monkeypatch):
    """The zoo's block is train_residual's recipe on a scenario without a block of its own."""
    import stable_baselines3 as sb3

    manager, zoo = _zoo_preprocess(path, tmp_path)
    algo = Path(path).stem
    captured = {}

    def fake(policy, env, **kwargs):
        captured.update(kwargs, policy=policy)

    monkeypatch.setattr(sb3, algo.upper(), fake)
    args = argparse.Namespace(
        algo=algo, scenario="delayed", timesteps=None, seed=0, out=str(tmp_path / "run"),
        resume=False, env_kwargs=None, hp=None, no_progress=True,
    )  # fmt: skip
    trainer = _Trainer(args)
    trainer.build(None)
    assert train_config_path(algo) == Path(path)
    assert trainer.hp["n_timesteps"] == manager.n_timesteps
    assert int(trainer.hp["n_envs"]) == manager.n_envs
    assert {**trainer.hp["normalize"], "gamma": trainer.hp["gamma"]} == manager.normalize_kwargs
    assert trainer.hp["env_kwargs"] == manager.env_kwargs  # no block for the scenario: {}
    for key, val in zoo.items():
        if key in ("learning_rate", "clip_range"):  # the zoo wraps numbers in a constant schedule
            assert val(1.0) == pytest.approx(captured[key])
        elif key == "action_noise":
            assert type(val) is type(captured[key])
            np.testing.assert_array_equal(val._sigma, captured[key]._sigma)
        else:
            assert captured[key] == val, key
    assert set(captured) - {"seed", "device", "verbose"} == set(zoo)


def _zoo(*args, cwd, timeout=600):
    return subprocess.run(
        [sys.executable, "-m", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=cwd,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


@pytest.mark.expensive
@pytest.mark.parametrize(
    "algo, overrides", [("ppo", ["n_steps:32", "batch_size:64"]), ("td3", []), ("sac", [])]
)
def test_zoo_trains_and_enjoys_our_env_with_our_file(algo, overrides, tmp_path):
    common = ["--algo", algo, "--env", ZOO_ENV_ID, "--gym-packages", "ctc_gym", "-f", str(tmp_path / "logs")]
    conf = str(ROOT / "configs" / "train" / f"{algo}.yaml")
    hp = ["--hyperparams", *overrides] if overrides else []
    train = ["--conf-file", conf, "-n", "256", "--eval-freq", "-1", *hp]
    p = _zoo("rl_zoo3.train", *common, *train, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    run = tmp_path / "logs" / algo / f"{ZOO_ENV_ID}_1"
    assert (run / f"{ZOO_ENV_ID}.zip").is_file()
    assert (run / ZOO_ENV_ID / "vecnormalize.pkl").is_file()  # `normalize` reached the zoo
    if algo == "td3":
        assert "Applying normal noise with std 0.05" in p.stdout
    p = _zoo("rl_zoo3.enjoy", *common, "--exp-id", "1", "-n", "30", "--no-render", cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    assert "Loading running average" in p.stdout


@pytest.mark.expensive
def test_record_video_one_liner(tmp_path):
    pytest.importorskip("moviepy")
    logs = tmp_path / "logs"
    base = ["--algo", "td3", "--env", ZOO_ENV_ID, "-f", str(logs)]
    p = _zoo(
        "rl_zoo3.train", *base, "--gym-packages", "ctc_gym", "--conf-file",
        str(ROOT / "configs" / "train" / "td3.yaml"), "-n", "64", "--eval-freq", "-1", cwd=tmp_path,
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    code = "import runpy, ctc_gym; runpy.run_module('rl_zoo3.record_video', run_name='__main__')"
    p = subprocess.run(
        [sys.executable, "-c", code, *base, "--exp-id", "1", "-n", "20", "-o", str(tmp_path / "v")],
        capture_output=True, text=True, timeout=600, cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )  # fmt: skip
    assert p.returncode == 0, p.stderr[-3000:]
    assert list((tmp_path / "v").rglob("*.mp4"))
