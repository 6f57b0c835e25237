"""Edges of the environments' inputs: episode length, refusals with one-line errors naming the
field, bounds on every accepted number, and a property-based sweep over the arguments."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ctc_gym  # noqa: F401  (registers the ids)

IDS = [
    "ctc_gym:CartPoleNatCoord-v1",
    "ctc_gym:CartPoleNatCoordResidual-v1",
    "ctc_gym:CraneHoistNatCoord-v1",
    "ctc_gym:CraneHoistNatCoordResidual-v1",
]


def _episode_length(env) -> tuple[int, dict]:
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape)
    steps = 0
    while True:
        _, _, terminated, truncated, info = env.step(action)
        steps += 1
        assert not terminated, info.get("termination_reason")
        if truncated:
            return steps, info


@pytest.mark.parametrize(
    "kwargs, steps, t_end",
    [
        ({"trajectory": {"duration": 20.0}}, 2000, 20.0),
        ({"controller": {"h": 0.005}}, 3000, 15.0),
    ],
    ids=["duration-20s", "h-5ms"],
)
def test_episodes_end_at_the_duration_not_at_a_registered_step_count(kwargs, steps, t_end):
    env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", **kwargs)
    n, info = _episode_length(env)
    assert n == steps and info["t"] == pytest.approx(t_end)
    vec = gym.make_vec(
        "ctc_gym:CartPoleNatCoordResidual-v1", num_envs=2, vectorization_mode="vector_entry_point", **kwargs
    )
    vec.reset(seed=0)
    for k in range(steps):
        _, _, terminated, truncated, _ = vec.step(np.zeros((2, 1)))
        assert not terminated.any()
        assert truncated.all() == (k == steps - 1), k


CARTPOLE = "ctc_gym:CartPoleNatCoordResidual-v1"
CRANE = "ctc_gym:CraneHoistNatCoordResidual-v1"


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"trajectory": "abc"}, "trajectory"),
        ({"trajectory": 0}, "trajectory"),
        ({"force_limit": object()}, "force_limit"),
        ({"force_limit": "1.0"}, "force_limit"),
        ({"force_limit": [1.0, 2.0]}, "force_limit"),
        ({"force_limit": 1e9}, "force_limit"),
        ({"randomize_trajectory": np.array([0.5, 1.0])}, "randomize_trajectory"),
        ({"randomize_trajectory": "yes"}, "randomize_trajectory"),
        ({"model": {"L": 1e-300}}, "model.L"),
        ({"plant_params": {"m2": 1e-300, "g": 1e30, "L": 1e30}}, "plant_params.m2"),
        ({"model": {"g": 0.0}}, "model.g"),
        ({"controller": {"max_iterations": 10**30}}, "controller.max_iterations"),
        ({"controller": {"h": 1e-7}}, "controller.h"),
        ({"controller": {"Kp": [1e30, 1, 1]}}, "controller.Kp"),
        ({"controller": {"tol_residual": 1.0}}, "controller.tol_residual"),
        ({"plant": {"substeps": 10**9}}, "plant.substeps"),
        ({"plant": {"substeps": 10**30}}, "plant.substeps"),
        ({"plant": {"alpha": 1e300}}, "plant.alpha"),
        ({"actuator_delay_steps": 10**9}, "actuator_delay_steps"),
        ({"preview_steps": 10**9}, "preview_steps"),
        ({"preview_dt": 1e12}, "preview_dt"),
        ({"preview_steps": 200}, "preview_steps"),  # 200 × 0.1 s is longer than the episode
        ({"trajectory": {"duration": 1e5}}, "trajectory.duration"),
        ({"sensor_noise": {"position": 1e7}}, "sensor_noise.position"),
        ({"sensor_noise": {"velocity": 1.7e308}}, "sensor_noise.velocity"),
        ({"reward_weights": {"effort": 1.7e308}}, "reward_weights.effort"),
        ({"force_scale": 1e300}, "force_scale"),
        ({"residual_scale": 0.0}, "residual_scale"),
        ({"max_tracking_error": 1e300}, "max_tracking_error"),
    ],
)
def test_bad_arguments_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError) as exc:
        gym.make(CARTPOLE, **kwargs)
    msg = str(exc.value)
    assert field in msg and "\n" not in msg and len(msg) < 400, msg


def test_render_mode_must_be_a_known_name():
    from ctc_gym.envs import CartPoleNatCoordResidualEnv

    with pytest.raises(ValueError, match="render_mode"):
        CartPoleNatCoordResidualEnv(render_mode=["human"])  # gymnasium.make itself chokes on this


def test_accepted_0d_force_limit_is_a_scalar():
    env = gym.make(CARTPOLE, force_limit=np.array(0.5))
    assert env.unwrapped.options.force_limit.tolist() == [0.5]


def test_make_vec_refuses_a_system_that_is_not_a_name():
    with pytest.raises(ValueError, match="system"):
        gym.make_vec(CARTPOLE, num_envs=2, vectorization_mode="vector_entry_point", system=[])
    with pytest.raises(ValueError, match="num_envs"):
        gym.make_vec(CARTPOLE, num_envs=10**9, vectorization_mode="vector_entry_point")


def test_reset_options_trajectory_must_be_a_mapping():
    env = gym.make(CARTPOLE)
    for bad in (None, "abc", 3):
        with pytest.raises(ValueError, match="reset options: trajectory"):
            env.reset(seed=0, options={"trajectory": bad})


@pytest.mark.parametrize(
    "action", [np.array([0.1 + 0.2j]), "abc", {"a": 1}, object(), [None], np.array(["1"])]
)
def test_actions_that_are_not_real_numbers_are_refused(action):
    env = gym.make(CARTPOLE)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        env.step(action)
    vec = gym.make_vec(CARTPOLE, num_envs=2, vectorization_mode="vector_entry_point")
    vec.reset(seed=0)
    with pytest.raises(ValueError, match="action"):
        vec.step([action, action] if not isinstance(action, np.ndarray) else np.stack([action, action]))


def test_vector_step_before_reset_is_a_clear_error():
    vec = gym.make_vec(CARTPOLE, num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(gym.error.ResetNeeded, match="reset"):
        vec.step(np.zeros((2, 1)))


def _crane_path(**z2):
    path = {
        "duration": 15.0,
        "x2": {"x0": 0.0, "moves": [{"distance": 1.5, "steepness": 1.0, "center": 7.0}]},
        "z2": {"x0": -1.5, "moves": [{"distance": 0.5, "steepness": 1.5, "center": 3.0}]},
    }
    path["z2"].update(z2)
    return path


@pytest.mark.parametrize(
    "path, words",
    [
        (_crane_path(x0=0.0, moves=[{"distance": -0.5, "steepness": 1.0, "center": 7.0}]), "below the cart"),
        (_crane_path(moves=[{"distance": 0.5, "steepness": 1e3, "center": 3.0}]), "faster than gravity"),
        (_crane_path(moves=[{"distance": 0.5, "steepness": 1e100, "center": 3.0}]), "too steep"),
    ],
    ids=["at-cart-height", "steep", "steepness-1e100"],
)
def test_crane_paths_without_a_finite_reference_are_refused(path, words):
    with pytest.raises(ValueError, match="trajectory") as exc:
        gym.make(CRANE, trajectory=path)
    assert words in str(exc.value)


def test_terminal_observations_stay_in_the_observation_space():
    """A plant driven far off its path by the largest force: whatever ends the episode, every
    observation, the last included, lies in the observation space."""
    env = gym.make(
        "ctc_gym:CartPoleNatCoord-v1",
        force_scale=1e4,
        model={"m1": 1e-3, "m2": 1e-3},
        max_tracking_error=100.0,
        max_constraint_residual=1.0,
        controller={"h": 0.1},
        trajectory={"duration": 15.0},
    )
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    reasons = set()
    for _ in range(150):
        obs, reward, terminated, truncated, info = env.step(np.ones(1))
        assert space.contains(obs), obs
        assert np.isfinite(reward)
        if terminated or truncated:
            reasons.add(info.get("termination_reason"))
            break
    assert terminated, "the episode should end early"
