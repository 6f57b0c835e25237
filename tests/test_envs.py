import os
import pickle
import subprocess
import sys
import warnings

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ctc_gym  # noqa: F401 - registers the ids
from ctc_gym.envs import CartPoleNatCoordEnv, CartPoleNatCoordResidualEnv
from ctc_gym.envs.vector import NatCoordVectorEnv
from ctc_gym.policies import ComputedTorquePolicy

IDS = ["ctc_gym:CartPoleNatCoord-v1", "ctc_gym:CartPoleNatCoordResidual-v1"]
SHORT = {"trajectory": {"duration": 2.0, "moves": [{"distance": 0.3, "steepness": 1.5, "center": 1.0}]}}
HARD = dict(
    force_limit=0.3554,
    plant_params={"m2": 1.3},
    friction={"viscous": 0.5, "coulomb": 0.05},
    sensor_noise={"position": 1e-3, "velocity": 1e-2},
    actuator_delay_steps=1,
)


#: every registered id, the crane's included (tests/test_crane_env.py tests the rest of them)
ALL_IDS = IDS + ["ctc_gym:CraneHoistNatCoord-v1", "ctc_gym:CraneHoistNatCoordResidual-v1"]


@pytest.mark.parametrize("env_id", ALL_IDS)
def test_check_env_passes_without_warnings(env_id):
    for mode in (None, "rgb_array", "human"):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            check_env(gym.make(env_id, render_mode=mode).unwrapped, skip_render_check=mode is None)
        assert [str(w.message) for w in caught] == []


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode_and_different_seeds_differ(env_id):
    def run(seed):
        env = gym.make(env_id, randomize_trajectory=True, sensor_noise={"position": 1e-3}, **HARD_NO_NOISE)
        obs, info = env.reset(seed=seed)
        rng = np.random.default_rng(0)
        out = [obs]
        for _ in range(200):
            obs, r, te, tr, _ = env.step(rng.uniform(-0.2, 0.2, size=1))
            out.append(np.append(obs, r))
        return info["trajectory"], np.concatenate(out)

    HARD_NO_NOISE = {"force_limit": 0.3554}
    t1, a = run(7)
    t2, b = run(7)
    t3, c = run(8)
    assert t1 == t2 and np.array_equal(a, b)
    assert t1 != t3 and not np.allclose(a, c)


@pytest.mark.parametrize("residual", [False, True])
def test_single_and_vector_env_agree_across_resets(residual):
    kwargs = dict(
        SHORT,
        randomize_trajectory={"distance": [0.2, 0.4], "steepness": [1.0, 1.5], "center": [0.8, 1.2]},
        **HARD,
    )
    n = 3
    vec = NatCoordVectorEnv(num_envs=n, residual=residual, **kwargs)
    singles = [(CartPoleNatCoordResidualEnv if residual else CartPoleNatCoordEnv)(**kwargs) for _ in range(n)]
    vobs, _ = vec.reset(seed=11)
    sobs = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    assert np.allclose(vobs, np.stack(sobs), atol=1e-12, rtol=0)
    rng = np.random.default_rng(3)
    pending = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(450):  # 200-step episodes: crosses two autoresets
        act = rng.uniform(-1.2, 1.2, size=(n, 1))
        vobs, vrew, vterm, vtrunc, vinfo = vec.step(act)
        for i, e in enumerate(singles):
            if pending[i]:  # NEXT_STEP autoreset: this step resets sub-env i
                o, _ = e.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, info = e.step(act[i])
                for key, val in info.items():  # every info value, as the single env has it
                    assert vinfo[f"_{key}"][i], key
                    if isinstance(val, str):
                        assert vinfo[key][i] == val
                    else:
                        assert np.allclose(vinfo[key][i], val, atol=1e-9, rtol=0), key
            assert np.max(np.abs(vobs[i] - o)) <= 1e-9
            assert abs(vrew[i] - r) <= 1e-9 and vterm[i] == te and vtrunc[i] == tr
        pending = vterm | vtrunc
    assert resets >= 2 * n


def test_vector_env_actions_and_info_arrays():
    vec = NatCoordVectorEnv(num_envs=3, residual=True, **SHORT)
    _, info0 = vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"sub-env\(s\) \[1\] got non-finite"):
        vec.step(np.array([[0.0], [np.nan], [0.0]]))
    with pytest.raises(ValueError, match=r"shape \(3, 1\)"):
        vec.step(np.zeros(2))
    _, _, _, _, info = vec.step(np.array([[2.0], [-0.5], [-7.0]]))
    assert info["action_clipped"].tolist() == [True, False, True]
    ref = info0["force_reference"]  # the controller's force at t0, held over the step
    expect = ref + vec.options.residual_scale * np.array([1.0, -0.5, -1.0])
    assert np.allclose(info["force_applied"], expect, atol=1e-12)
    kept = {k: np.array(v, copy=True) for k, v in info.items() if not k.startswith("_")}
    vec.step(np.zeros((3, 1)))  # a later step must not change the arrays handed out before
    for key, val in kept.items():
        assert np.array_equal(info[key], val), key
    clone = pickle.loads(pickle.dumps(vec))  # the shared `_key` masks stay read-only
    _, _, _, _, cinfo = clone.step(np.zeros((3, 1)))
    assert cinfo["_q"].all() and not cinfo["_q"].flags.writeable


@pytest.mark.boundscheck
def test_zero_residual_equals_reference_policy():
    kwargs = dict(
        force_limit=0.3554, sensor_noise={"position": 1e-3, "velocity": 1e-2}, plant_params={"m2": 1.3}
    )
    plain = gym.make(IDS[0], **kwargs)
    resid = gym.make(IDS[1], **kwargs)
    policy = ComputedTorquePolicy(plain)
    obs, _ = plain.reset(seed=5)
    robs, rinfo = resid.reset(seed=5)
    state, start = None, True
    worst = 0.0
    for _ in range(1500):
        a, state = policy.predict(obs, state, np.array([start]))
        start = False
        # the policy's force equals the residual env's internal controller force at this instant
        worst = max(worst, abs(a[0] * 10.0 - robs[23]))
        obs, _, te, tr, info = plain.step(a)
        robs, _, rte, rtr, rinfo = resid.step(np.zeros(1))
        worst = max(worst, abs(info["force_applied"] - rinfo["force_applied"]))
        if te or tr:
            break
    assert worst <= 1e-9


def test_reward_terms_sum_to_reward():
    env = gym.make(IDS[1], **HARD)
    env.reset(seed=0)
    rng = np.random.default_rng(1)
    for _ in range(300):
        _, r, te, tr, info = env.step(rng.uniform(-1, 1, size=1))
        terms = sorted(k for k in info if k.startswith("reward_"))
        # the cart-pole's derived quantity is ψ; its old name reward_swing is an alias, not a term
        assert terms == ["reward_effort", "reward_psi", "reward_swing", "reward_tracking"]
        assert info["reward_swing"] == info["reward_psi"]
        assert r == pytest.approx(
            info["reward_tracking"] + info["reward_psi"] + info["reward_effort"], rel=1e-12, abs=1e-15
        )
        assert info["reward_tracking"] <= 0 and info["reward_effort"] <= 0


def test_bad_actions():
    env = gym.make(IDS[0])
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(2))
    _, _, _, _, info = env.step(np.array([3.0]))
    assert info["action_clipped"] and info["force_applied"] == pytest.approx(10.0)
    _, _, _, _, info = env.step(np.array([0.5]))
    assert not info["action_clipped"]


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"model": {"m1": -1}}, "model.m1"),
        ({"model": {"mass": 1}}, "mass"),
        ({"plant_params": {"L": 0}}, "plant_params.L"),
        ({"friction": {"viscous": -1}}, "friction.viscous"),
        ({"friction": {"stiction": 1}}, "stiction"),
        ({"controller": {"h": 0}}, "controller.h"),
        ({"controller": {"Kp": [1, 2]}}, "controller.Kp"),
        ({"plant": {"alpha": -1}}, "plant.alpha"),
        ({"force_limit": -0.1}, "force_limit"),
        ({"force_scale": 0}, "force_scale"),
        ({"residual_scale": float("nan")}, "residual_scale"),
        ({"trajectory": {"moves": [{"steepness": 3.0}]}}, "steepness"),
        ({"randomize_trajectory": {"steepness": [1.0, 3.0]}}, "randomize_trajectory"),
        ({"randomize_trajectory": {"distance": [1.0]}}, "randomize_trajectory.distance"),
        ({"actuator_delay_steps": -1}, "actuator_delay_steps"),
        ({"actuator_delay_steps": 1.5}, "actuator_delay_steps"),
        ({"sensor_noise": {"position": -1}}, "sensor_noise.position"),
        ({"reward_weights": {"tracking": -1}}, "reward_weights.tracking"),
        ({"preview_dt": 0.015}, "preview_dt"),
        ({"preview_steps": -2}, "preview_steps"),
        ({"max_tracking_error": 0}, "max_tracking_error"),
        ({"render_mode": "ascii"}, "render_mode"),
        ({"colour": "red"}, "colour"),
    ],
)
def test_invalid_kwargs_raise_naming_them(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        CartPoleNatCoordResidualEnv(**kwargs)


def test_random_actions_under_saturation_and_mismatch_never_nan():
    env = gym.make(IDS[1], **HARD)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    reasons = set()
    for _ in range(4000):
        obs, r, te, tr, info = env.step(rng.uniform(-1.5, 1.5, size=1))
        assert np.all(np.isfinite(obs)) and np.isfinite(r)
        assert env.observation_space.contains(obs)
        if te or tr:
            reasons.add(info.get("termination_reason", "truncated"))
            obs, _ = env.reset()
    assert reasons  # at least one episode ended


def test_off_path_terminates_with_reason():
    env = gym.make(IDS[0])
    env.reset(seed=0)
    steps = 0
    te = False
    while not te and steps < 1500:
        _, _, te, tr, info = env.step(np.array([1.0]))  # 10 N, always
        steps += 1
    assert te and info["termination_reason"] == "output_off_path" and steps < 300
    assert info["legacy_termination_reason"] == "payload_off_path"  # the cart-pole ids' old name


def test_off_path_in_the_vector_env_with_the_old_name_beside():
    venv = gym.make_vec(IDS[0], num_envs=2, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for _ in range(300):
        _, _, te, _, info = venv.step(np.array([[1.0], [0.0]]))  # sub-env 0 pushed off its path
        if te.any():
            break
    assert te.tolist() == [True, False]
    assert info["termination_reason"][0] == "output_off_path"
    assert info["_termination_reason"].tolist() == [True, False]
    assert info["legacy_termination_reason"][0] == "payload_off_path"
    assert info["_legacy_termination_reason"].tolist() == [True, False]
    assert np.array_equal(info["reward_swing"], info["reward_psi"])
    venv.close()


def test_actuator_delay_applies_previous_command():
    env = gym.make(IDS[0], actuator_delay_steps=2)
    env.reset(seed=0)
    cmds = [0.1, -0.2, 0.3, 0.05, 0.0]
    applied = [env.step(np.array([c]))[4]["force_applied"] for c in cmds]
    assert applied[:2] == [0.0, 0.0]
    assert np.allclose(applied[2:], 10.0 * np.array(cmds[:3]))


def test_sensor_noise_statistics():
    env = gym.make(IDS[0], sensor_noise={"position": 2e-3, "velocity": 1e-2})
    obs, info = env.reset(seed=0)
    dq, dv = [], []
    for _ in range(1000):
        obs, _, _, _, info = env.step(np.zeros(1))
        dq.append(obs[0:3] - info["q"])
        dv.append(obs[3:6] - info["qdot"])
    assert np.std(dq) == pytest.approx(2e-3, rel=0.1)
    assert np.std(dv) == pytest.approx(1e-2, rel=0.1)


def test_plant_mismatch_degrades_the_reference_controller():
    def max_err(**kw):
        env = gym.make(IDS[1], **kw)
        env.reset(seed=0)
        errs = []
        for _ in range(1500):
            _, _, te, tr, info = env.step(np.zeros(1))
            errs.append(abs(info["x2_error"]))
        return max(errs)

    nominal = max_err()
    assert nominal == pytest.approx(1.053e-3, abs=2e-5)  # the paper's Fig. 3 case
    assert max_err(plant_params={"m2": 1.3}) > 2 * nominal
    assert max_err(friction={"viscous": 0.5, "coulomb": 0.05}) > 5 * nominal


def test_reset_options_set_the_trajectory():
    env = gym.make(IDS[0])
    _, info = env.reset(
        seed=0, options={"trajectory": {"moves": [{"distance": -0.5, "steepness": 1.0, "center": 5.0}]}}
    )
    assert info["trajectory"]["moves"][0]["distance"] == -0.5
    with pytest.raises(ValueError, match="steepness"):
        env.reset(options={"trajectory": {"moves": [{"steepness": 4.0}]}})
    with pytest.raises(ValueError, match="options"):
        env.reset(options={"wind": 3})


def test_pickle_and_subproc_vec_env():
    env = gym.make(IDS[1], **HARD)
    env.reset(seed=2)
    env.step(np.array([0.1]))
    clone = pickle.loads(pickle.dumps(env))
    a = env.step(np.array([0.2]))
    b = clone.step(np.array([0.2]))
    assert np.array_equal(a[0], b[0]) and a[1] == b[1]
    from stable_baselines3.common.vec_env import SubprocVecEnv

    venv = SubprocVecEnv([lambda: gym.make(IDS[1], **SHORT) for _ in range(2)])
    try:
        venv.seed(0)
        obs = venv.reset()
        assert obs.shape == (2, 30)
        obs, rew, done, infos = venv.step(np.zeros((2, 1)))
        assert np.all(np.isfinite(obs)) and len(infos) == 2
    finally:
        venv.close()


def test_make_vec_and_make_without_prior_import():
    code = (
        "import gymnasium as gym, numpy as np; e = gym.make('ctc_gym:CartPoleNatCoord-v1'); "
        "e.reset(seed=0); print(e.step(np.zeros(1))[0].shape); "
        "v = gym.make_vec('ctc_gym:CartPoleNatCoordResidual-v1', num_envs=3, "
        "vectorization_mode='vector_entry_point'); print(type(v).__name__, v.reset(seed=0)[0].shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "(23,)" in out.stdout and "CartPoleNatCoordResidualVectorEnv (3, 30)" in out.stdout


def test_rendering_rgb_array_and_human_headless():
    env = gym.make(IDS[0], render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    for _ in range(300):
        env.step(np.zeros(1))
    f1 = env.render()
    assert f0.shape == (400, 600, 3) and f0.dtype == np.uint8
    assert not np.array_equal(f0, f1)
    env.close()
    human = gym.make(IDS[0], render_mode="human")
    human.reset(seed=0)
    human.step(np.zeros(1))
    human.close()


def test_policy_is_evaluable_by_sb3():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = make_vec_env(IDS[0], n_envs=2, seed=0, env_kwargs=SHORT)
    policy = ComputedTorquePolicy(venv.envs[0])
    mean, std = evaluate_policy(policy, venv, n_eval_episodes=2)
    assert np.isfinite(mean) and mean > -1.0  # tracks a 0.3 m move within millimetres


def test_short_ppo_learn_on_residual_env():
    from stable_baselines3 import PPO

    env = gym.make(IDS[1], **SHORT)
    model = PPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=1, seed=0, device="cpu")
    model.learn(total_timesteps=512)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert action.shape == (1,)


def test_vector_env_tables_stay_right_past_the_table_cache():
    """More randomised episodes than the episode-table cache holds (64): each sub-env must keep
    observing its own trajectory (table slots are reused as old tables are evicted)."""
    kwargs = dict(
        SHORT, randomize_trajectory={"distance": [0.2, 0.4], "steepness": [1.0, 1.5], "center": [0.8, 1.2]}
    )
    vec = NatCoordVectorEnv(num_envs=2, residual=True, max_episode_steps=1, **kwargs)
    singles = [CartPoleNatCoordResidualEnv(**kwargs) for _ in range(2)]
    vobs, _ = vec.reset(seed=40)
    sobs = [e.reset(seed=40 + i)[0] for i, e in enumerate(singles)]
    for _ in range(70):
        vec.step(np.zeros((2, 1)))  # ends every episode
        vobs, *_ = vec.step(np.zeros((2, 1)))  # NEXT_STEP autoreset: new randomised episodes
        sobs = [e.reset()[0] for e in singles]
        assert np.array_equal(vobs, np.stack(sobs))


def test_threaded_vector_step_equals_the_serial_one():
    # From PARALLEL_MIN envs on, the batch is stepped in parallel chunks that share scratch slots
    # (one per chunk); the result must not depend on that: same as the one-thread serial loop.
    import numba

    from ctc_gym.envs.batch import SimBatch

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("one thread only: the parallel path cannot run")
    kwargs = dict(
        residual=True,
        randomize_trajectory={"distance": [0.2, 0.4], "steepness": [1.0, 1.5], "center": [0.8, 1.2]},
        sensor_noise={"position": 1e-4, "velocity": 1e-3},
        force_limit=0.5,
    )
    n = SimBatch.PARALLEL_MIN + 32
    runs = []
    threads = numba.get_num_threads()
    try:
        for k in (1, 2):
            numba.set_num_threads(k)
            env = NatCoordVectorEnv(num_envs=n, **kwargs)
            obs, _ = env.reset(seed=5)
            rng = np.random.default_rng(0)
            out = [obs]
            for _ in range(120):
                obs, rew, term, trunc, _ = env.step(rng.uniform(-1, 1, (n, 1)))
                out += [obs, rew[:, None]]
            runs.append(np.concatenate(out, axis=1))
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(runs[0], runs[1])
    # The parallel loop must call the serial step with signed integers: with prange's unsigned
    # index as the scratch slot, numba compiled a second step whose index arithmetic ran in
    # float64 (the same results at twice the cost, which no equality test sees). A kernel loaded
    # from the cache records no callee types, so the loop is typed anew here (not run: no env is
    # active).
    chunks = env._sim.ek.step_chunks
    numba.njit(parallel=True)(chunks.py_func)(1, np.zeros(n, dtype=bool), *env._sim._world())
    callee = chunks.py_func.__globals__["step_range"]
    assert callee.signatures
    for sig in callee.signatures:
        assert [str(t) for t in sig[:3]] == ["int64"] * 3, sig[:3]


@pytest.mark.parametrize("stem", ["CartPoleNatCoordResidual", "CraneHoistNatCoord"])
def test_v1_has_float32_actions_and_v0_still_steps_the_same(stem):
    """v1 differs from v0 only in the action dtype: the same float32 actions give the same steps."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # gymnasium: "v0 is out of date"
        old = gym.make(f"ctc_gym:{stem}-v0")
    new = gym.make(f"ctc_gym:{stem}-v1")
    assert new.action_space.dtype == np.float32 and old.action_space.dtype == np.float64
    o0, _ = old.reset(seed=4)
    o1, _ = new.reset(seed=4)
    assert np.array_equal(o0, o1)
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = rng.uniform(-1.2, 1.2, size=new.action_space.shape).astype(np.float32)
        r0, r1 = old.step(a), new.step(a)
        assert np.array_equal(r0[0], r1[0]) and r0[1:4] == r1[1:4]
    vec = gym.make_vec(f"ctc_gym:{stem}-v1", num_envs=2, vectorization_mode="vector_entry_point")
    assert vec.single_action_space.dtype == np.float32
