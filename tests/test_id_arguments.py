"""What an id fixes, and where the native vector env must equal Gymnasium's own wrappers.

Over every registered id: the arguments an id fixes (``residual``, ``system``, ``action_dtype``)
are refused by ``make`` and ``make_vec`` in one line naming them; each system's residual scale
keeps an untrained agent near the controller; ``terminated``/``truncated`` of the native vector
env equal ``SyncVectorEnv`` + ``TimeLimit``, the coincident case included; a parameter given in
two places is refused.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ctc_gym.envs.vector import _end_step
from ctc_gym.models import REGISTRY

SYSTEMS = sorted(name for name, system in REGISTRY.items() if system.environments)
IDS = [f"ctc_gym:{i}" for name in SYSTEMS for i in REGISTRY[name].ids()]
VEC = dict(vectorization_mode="vector_entry_point")


@pytest.mark.parametrize("env_id", IDS)
def test_arguments_fixed_by_the_id_are_refused_by_make_and_make_vec(env_id):
    residual = "Residual" in env_id
    version = env_id.rsplit("-", 1)[1]
    other_dtype = "float64" if version == "v1" else "float32"
    for make in (
        lambda **kw: gym.make(env_id, **kw),
        lambda **kw: gym.make_vec(env_id, num_envs=2, **VEC, **kw),
    ):
        for value in (True, False):
            with pytest.raises(ValueError, match=r"^residual is fixed by \w+ \(residual=" + str(residual)):
                make(residual=value)
        for dtype in ("float32", "float64"):
            with pytest.raises(ValueError, match=rf"^action_dtype is fixed by the id's version \({version}"):
                make(action_dtype=dtype)
        other = next(name for name in SYSTEMS if not env_id.split(":")[1].startswith(REGISTRY[name].stem))
        with pytest.raises(ValueError, match="^system must be"):
            make(system=other)
    env = gym.make(env_id)  # and the id's own choices hold
    assert env.action_space.dtype == np.dtype("float32" if version == "v1" else "float64")
    assert env.unwrapped.options.residual == residual
    assert other_dtype != env.action_space.dtype


@pytest.mark.parametrize("name", SYSTEMS)
def test_untrained_gaussian_residuals_keep_every_system_near_the_controller(name):
    """A freshly initialised Gaussian policy, clipped to [-1, 1], runs at least 90 % of the default
    episode on 5 seeds: the residual scale is the system's own (a fraction of its input range)."""
    system = REGISTRY[name]
    env = gym.make(f"ctc_gym:{system.env_name(True)}-v1")
    opts = env.unwrapped.options
    assert opts.residual_scale == pytest.approx(system.model.default_residual_scale())
    assert f"(default {opts.residual_scale:g})" in type(env.unwrapped).__doc__  # the manual states it
    for seed in range(5):
        rng = np.random.default_rng(seed)
        env.reset(seed=seed)
        steps = 0
        while True:
            action = np.clip(rng.normal(size=env.action_space.shape), -1, 1).astype(np.float32)
            _, _, terminated, truncated, info = env.step(action)
            steps += 1
            if terminated or truncated:
                break
        assert steps >= 0.9 * opts.steps, (seed, steps, info.get("termination_reason"))


def test_end_step_truncates_as_time_limit_when_a_termination_falls_on_the_last_step():
    active = np.ones(4, dtype=bool)
    rew = np.zeros((4, 3))
    term = np.array([1, 0, 1, 0])  # env 0 and 2 terminate
    kstep = np.array([50, 50, 30, 30])  # envs 0, 1 at the time limit
    flags = [np.empty(4, dtype=bool) for _ in range(3)]
    _end_step(active, rew, term, kstep, 1500, 50, np.empty(4), *flags)
    terminated, truncated, _ = flags
    assert terminated.tolist() == [True, False, True, False]
    assert truncated.tolist() == [True, True, False, False]  # TimeLimit: whatever terminated is
    _end_step(active, rew, term, kstep, 50, np.iinfo(np.int64).max, np.empty(4), *flags)
    assert flags[1].tolist() == [False, True, False, False]  # the env's own end: only if not terminated


def test_the_coincident_case_truncates_as_time_limit():
    """The quadrotor case: a termination on step 49 of max_episode_steps = 50. The native vector
    env terminates where SyncVectorEnv does, and truncates as TimeLimit's rule says, counted
    here independently (steps since each sub-env's last reset)."""
    kw = dict(max_episode_steps=50)
    env_id = "ctc_gym:PlanarQuadrotorNatCoord-v1"
    native = gym.make_vec(env_id, num_envs=2, **VEC, **kw)
    sync = gym.make_vec(env_id, num_envs=2, vectorization_mode="sync", **kw)
    rng = np.random.default_rng(0)
    native.reset(seed=5)
    sync.reset(seed=5)
    elapsed = np.zeros(2, dtype=int)
    done = np.zeros(2, dtype=bool)
    seen = False
    for k in range(50):
        a = rng.uniform(-1, 1, (2, 2))
        _, _, term, trunc, _ = native.step(a)
        s_term = sync.step(a)[2]
        np.testing.assert_array_equal(term, s_term, err_msg=f"step {k}: terminated")
        elapsed = np.where(done, 0, elapsed + 1)  # a sub-env that ended resets at this step
        expect = np.where(done, False, elapsed >= 50)  # TimeLimit: at the limit, whatever terminated is
        np.testing.assert_array_equal(trunc & ~done, expect, err_msg=f"step {k}: truncated")
        seen = seen or bool((term & trunc).any())
        done = term | trunc
    assert seen, "the case no longer has a termination on the last step"


@pytest.mark.parametrize("name", SYSTEMS)
def test_native_vector_flags_equal_sync_with_time_limit_on_every_system(name):
    env_id = f"ctc_gym:{REGISTRY[name].env_name(False)}-v1"
    kw = dict(max_episode_steps=30)
    native = gym.make_vec(env_id, num_envs=3, **VEC, **kw)
    sync = gym.make_vec(env_id, num_envs=3, vectorization_mode="sync", **kw)
    native.reset(seed=1)
    sync.reset(seed=1)
    rng = np.random.default_rng(2)
    ends = 0
    for _ in range(70):  # past two time limits, with large actions that terminate some episodes
        a = rng.uniform(-1, 1, (3,) + native.single_action_space.shape)
        n_out, s_out = native.step(a), sync.step(a)
        np.testing.assert_array_equal(n_out[0], s_out[0])
        for i in (1, 2, 3):
            np.testing.assert_array_equal(n_out[i], s_out[i])
        ends += int((n_out[2] | n_out[3]).sum())
    assert ends >= 3


@pytest.mark.parametrize("name", [n for n in SYSTEMS if REGISTRY[n].friction])
def test_a_parameter_given_in_friction_and_in_plant_params_is_refused(name):
    system = REGISTRY[name]
    key, target = next(iter(system.friction.items()))
    env_id = f"ctc_gym:{system.env_name(True)}-v1"
    with pytest.raises(ValueError, match=rf"^give {target} in friction or in plant_params, not both"):
        gym.make(env_id, plant_params={target: -1.0}, friction={key: 0.0})
    with pytest.raises(ValueError, match=rf"plant_params.{target} must be in"):
        gym.make(env_id, plant_params={target: -1.0})  # alone: checked
    with pytest.raises(ValueError, match=rf"friction.{key} must be in"):
        gym.make(env_id, friction={key: -1.0})
