"""Domain randomisation (``randomize_plant``): what each reset draws, that the drawn plant is the
one simulated and scored, refusals with the field named, and vector = single."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import ctc_gym  # noqa: F401  (registers the ids)
from ctc_gym import configs

RESIDUAL = "ctc_gym:CartPoleNatCoordResidual-v1"
PLAIN = "ctc_gym:CartPoleNatCoord-v1"
# A short episode keeps the tests quick: one move in the first 3 s.
SHORT = {
    "trajectory": {"duration": 3.0, "moves": [{"distance": 0.5, "steepness": 1.5, "center": 1.5}]},
    "preview_steps": 5,
}
RANGES = {
    "m1": [0.8, 1.2],
    "m2": [0.7, 1.4],
    "L": [0.9, 1.1],
    "viscous": [0.0, 0.6],
    "coulomb": [0.0, 0.06],
    "force_limit": {"range": [0.3, 1.0], "unbounded_probability": 0.3},
    "actuator_delay_steps": [0, 1, 2],
    "sensor_noise": {"position": [0.0, 0.001], "velocity": [0.0, 0.01]},
}


def _rollout(env, seed=None, options=None, steps=300, scale=0.3):
    obs, info = env.reset(seed=seed, options=options)
    rng = np.random.default_rng(1)
    out = [obs]
    for _ in range(steps):
        obs, r, term, trunc, _ = env.step(rng.uniform(-scale, scale, size=(1,)).astype(np.float32))
        out.append(np.append(obs, r))
        if term or trunc:
            break
    return np.concatenate(out), info


def test_every_reset_draws_inside_the_ranges_and_reports_the_draw():
    env = gym.make(RESIDUAL, randomize_plant=RANGES, **SHORT)
    draws = [env.reset(seed=s)[1]["plant"] for s in range(40)]
    for name in ("m1", "m2", "L", "viscous", "coulomb"):
        vals = np.array([d[name] for d in draws])
        assert np.all(vals >= RANGES[name][0]) and np.all(vals <= RANGES[name][1]), name
        assert np.ptp(vals) > 0.3 * (RANGES[name][1] - RANGES[name][0]), name  # really drawn
    limits = [d["force_limit"] for d in draws]
    unbounded = sum(x is None for x in limits)
    assert 3 <= unbounded <= 25  # probability 0.3 of 40
    assert all(0.3 <= x <= 1.0 for x in limits if x is not None)
    assert {d["actuator_delay_steps"] for d in draws} == {0, 1, 2}
    assert all(0.0 <= d["sensor_noise_position"] <= 0.001 for d in draws)
    assert all(0.0 <= d["sensor_noise_velocity"] <= 0.01 for d in draws)
    assert all(d["g"] == 9.81 and d["coulomb_smoothing"] == 1e-3 for d in draws)  # not randomised


def test_the_same_seed_gives_the_same_plant_and_episode():
    a, b = (gym.make(RESIDUAL, randomize_plant=RANGES, **SHORT) for _ in range(2))
    ra, ia = _rollout(a, seed=5)
    rb, ib = _rollout(b, seed=5)
    assert ia["plant"] == ib["plant"]
    np.testing.assert_array_equal(ra, rb)
    rc, ic = _rollout(a, seed=6)
    assert ic["plant"] != ia["plant"]


@pytest.mark.parametrize("env_id", [RESIDUAL, PLAIN])
def test_the_drawn_plant_is_simulated_and_scored_as_if_it_were_fixed(env_id):
    """An env that draws a plant behaves exactly as an env given that plant as fixed arguments
    (no noise here: the noise draws would differ)."""
    ranges = {k: v for k, v in RANGES.items() if k != "sensor_noise"}
    ranges["force_limit"] = {"range": [0.3, 0.5]}  # always saturating on this move
    rand = gym.make(env_id, randomize_plant=ranges, **SHORT)
    scale = 0.3 if env_id == RESIDUAL else 0.02
    r_obs, info = _rollout(rand, seed=11, scale=scale)
    d = info["plant"]
    assert d["actuator_delay_steps"] > 0 or d["m2"] != 1.0
    fixed = gym.make(
        env_id,
        plant_params={k: d[k] for k in ("m1", "m2", "L", "viscous", "coulomb")},
        force_limit=d["force_limit"],
        actuator_delay_steps=d["actuator_delay_steps"],
        **SHORT,
    )
    f_obs, f_info = _rollout(fixed, seed=11, scale=scale)
    np.testing.assert_array_equal(r_obs, f_obs)
    assert f_info["force_ref"] == info["force_ref"]  # the drawn plant's analytical reference


def test_unbounded_probability_one_never_limits_and_zero_always_does():
    never = gym.make(
        RESIDUAL, randomize_plant={"force_limit": {"range": [0.3, 0.4], "unbounded_probability": 1}}
    )
    always = gym.make(RESIDUAL, randomize_plant={"force_limit": {"range": [0.3, 0.4]}})
    assert all(never.reset(seed=s)[1]["plant"]["force_limit"] is None for s in range(5))
    assert all(0.3 <= always.reset(seed=s)[1]["plant"]["force_limit"] <= 0.4 for s in range(5))


def test_the_nominal_controller_is_unchanged_by_the_draws():
    """The internal controller keeps the nominal model: with a zero residual the first force of
    two plants differs only through the measurement, not through the model."""
    env = gym.make(RESIDUAL, randomize_plant={"m2": [0.7, 1.4]}, **SHORT)
    env.reset(seed=0)
    assert env.unwrapped.options.nominal.as_dict()["m2"] == 1.0
    assert env.unwrapped.options.plant_model.as_dict()["m2"] == 1.0


def test_nominal_probability_runs_the_fixed_plant_and_keeps_the_draws_otherwise():
    fixed = {"force_limit": 0.5, "actuator_delay_steps": 1}
    kw = dict(SHORT, **fixed)
    mixed = gym.make(RESIDUAL, randomize_plant=dict(RANGES, nominal_probability=0.5), **kw)
    plain = gym.make(RESIDUAL, randomize_plant=RANGES, **kw)
    fixed_env = gym.make(RESIDUAL, **kw)
    nominal = 0
    for s in range(40):
        plant = mixed.reset(seed=s)[1]["plant"]
        if plant["actuator_delay_steps"] == 1 and plant["force_limit"] == 0.5 and plant["m2"] == 1.0:
            nominal += 1
            assert plant["viscous"] == 0.0 and plant["sensor_noise_velocity"] == 0.0
            if nominal == 1:  # the episode is the fixed env's, step for step (no noise in either)
                a, _ = _rollout(mixed, seed=s)
                b, _ = _rollout(fixed_env, seed=s)
                assert np.array_equal(a, b)
    assert 10 <= nominal <= 30  # Binomial(40, 0.5): outside this with probability < 1e-3
    never = gym.make(RESIDUAL, randomize_plant=dict(RANGES, nominal_probability=0.0), **kw)
    assert never.reset(seed=7)[1]["plant"] == plain.reset(seed=7)[1]["plant"]  # p = 0: the same draws
    always = gym.make(RESIDUAL, randomize_plant=dict(RANGES, nominal_probability=1.0), **kw)
    assert all(always.reset(seed=s)[1]["plant"]["m1"] == 1.0 for s in range(3))


@pytest.mark.parametrize(
    "ranges, field",
    [
        ({"mass": [1, 2]}, "unknown key"),
        ({"m1": [2.0, 1.0]}, "randomize_plant.m1 must have low <= high"),
        ({"m1": [0.5]}, "randomize_plant.m1 must be a [low, high] pair"),
        ({"m1": [1.0, 1e9]}, "randomize_plant.m1"),
        ({"L": [float("nan"), 1.0]}, "randomize_plant.L"),
        ({"force_limit": [0.3, 1.0]}, "randomize_plant.force_limit must be a mapping"),
        ({"force_limit": {"unbounded_probability": 0.5}}, "randomize_plant.force_limit needs a range"),
        ({"force_limit": {"range": [0.3, 1.0], "unbounded_probability": 1.5}}, "unbounded_probability"),
        ({"force_limit": {"range": [0.0, 1.0]}}, "randomize_plant.force_limit.range[0]"),
        ({"actuator_delay_steps": []}, "randomize_plant.actuator_delay_steps"),
        ({"actuator_delay_steps": [0, 1.5]}, "randomize_plant.actuator_delay_steps[1]"),
        ({"actuator_delay_steps": [0, 5000]}, "randomize_plant.actuator_delay_steps[1]"),
        ({"sensor_noise": {"position": [0.0, 1.0]}}, "randomize_plant.sensor_noise.position[1]"),
        ({"sensor_noise": {"speed": [0.0, 1.0]}}, "unknown key"),
        ("heavy", "randomize_plant must be a mapping"),
        ({"m1": [0.8, 1.2], "nominal_probability": -0.1}, "randomize_plant.nominal_probability"),
    ],
)
def test_bad_ranges_are_refused_naming_the_field(ranges, field):
    with pytest.raises(ValueError) as err:
        gym.make(RESIDUAL, randomize_plant=ranges)
    assert field in str(err.value)
    assert "\n" not in str(err.value)


def test_a_corner_without_a_reference_is_refused_at_construction():
    """A steep move that a 1 m rope follows can be refused for a longer one: every corner of the
    parameter box is checked, so no reset can fail later."""
    steep = {"trajectory": {"moves": [{"distance": 1.0, "steepness": 1.6, "center": 6.0}]}}
    gym.make(RESIDUAL, **steep)  # the nominal plant has a reference
    gym.make(RESIDUAL, randomize_plant={"L": [0.5, 1.0]}, **steep)  # shorter ropes too
    with pytest.raises(ValueError, match="randomize_plant"):
        gym.make(RESIDUAL, randomize_plant={"L": [1.0, 3.0]}, **steep)


def test_vector_env_equals_single_envs_with_randomised_plants_across_autoreset():
    kw = dict(randomize_plant=RANGES, **SHORT)
    n = 3
    vec = gym.make_vec(RESIDUAL, num_envs=n, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(RESIDUAL, **kw) for _ in range(n)]
    vo, vinfo = vec.reset(seed=20)
    so = [e.reset(seed=20 + i) for i, e in enumerate(singles)]
    np.testing.assert_array_equal(vo, np.stack([o for o, _ in so]))
    for i, (_, info) in enumerate(so):
        assert vinfo["plant"]["m1"][i] == info["plant"]["m1"]
        assert vinfo["plant"]["force_limit"][i] == info["plant"]["force_limit"]
    rng = np.random.default_rng(0)
    done = np.zeros(n, dtype=bool)
    resets = 0
    for _ in range(700):  # past two episode ends (300 steps each)
        a = (0.2 * rng.uniform(-1, 1, size=(n, 1))).astype(np.float32)
        vo, vr, vte, vtr, vinfo = vec.step(a)
        for i, env in enumerate(singles):
            if done[i]:
                o, info = env.reset()
                assert vinfo["_plant"][i] and vinfo["plant"]["m2"][i] == info["plant"]["m2"]
                resets += 1
            else:
                o, r, te, tr, _ = env.step(a[i])
                assert (r, te, tr) == (vr[i], vte[i], vtr[i])
            np.testing.assert_array_equal(o, vo[i])
        done = vte | vtr
    assert resets >= 2 * n


def test_the_training_scenario_is_bundled_with_the_documented_ranges():
    kw = configs.scenario("randomized")
    r = kw["randomize_plant"]
    assert r["m1"] == [0.8, 1.2] and r["m2"] == [0.7, 1.4] and r["L"] == [0.9, 1.1]
    assert r["viscous"] == [0.0, 0.6] and r["coulomb"] == [0.0, 0.06]
    assert r["force_limit"]["range"] == [0.3, 1.0] and 0 < r["force_limit"]["unbounded_probability"] < 1
    assert r["actuator_delay_steps"] == [0, 1, 2]
    assert r["sensor_noise"] == {"position": [0.0, 0.001], "velocity": [0.0, 0.01]}
    assert kw["randomize_trajectory"] == configs.scenario("random_moves")["randomize_trajectory"]
    gym.make(RESIDUAL, **kw).reset(seed=0)


def test_a_scale_keeps_the_shape_of_asymmetric_bounds_and_the_kernel_clips_to_them():
    """``force_limit.scale`` draws one factor s per episode and bounds the input to
    [s·lower, s·upper] of the fixed (here asymmetric) limit: the info reports the pair, and the
    applied force under a large push stays inside it, reaching the scaled bound."""
    fixed = {"lower": [-0.3], "upper": [0.6]}
    env = gym.make(
        RESIDUAL, force_limit=fixed, randomize_plant={"force_limit": {"scale": [0.5, 2.0]}}, **SHORT
    )
    factors = set()
    for seed in range(4):
        _, info = env.reset(seed=seed)
        lim = info["plant"]["force_limit"]
        lo, hi = lim["lower"][0], lim["upper"][0]
        s = hi / 0.6
        assert 0.5 <= s <= 2.0 and lo == pytest.approx(-0.3 * s, rel=1e-12)
        factors.add(round(s, 9))
        applied = []
        for _ in range(30):
            _, _, term, trunc, info = env.step(np.array([1.0], dtype=np.float32))  # push up
            applied.append(float(np.ravel(info["force_applied"])[0]))
            if term or trunc:
                break
        assert max(applied) == pytest.approx(hi, rel=1e-12)  # the kernel clips to the scaled bound
        assert min(applied) >= lo
    assert len(factors) == 4  # a new factor every episode


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"randomize_plant": {"force_limit": {"scale": [0.5, 2.0]}}}, "give a finite force_limit"),
        (
            {
                "force_limit": 0.5,
                "randomize_plant": {"force_limit": {"scale": [0.5, 2.0], "range": [0.3, 1]}},
            },
            "not both",
        ),
        (
            {"force_limit": 0.5, "randomize_plant": {"force_limit": {"scale": [0.0, 2.0]}}},
            "force_limit.scale[0]",
        ),
        (
            {"force_limit": 0.5, "randomize_plant": {"force_limit": {"scale": [2.0, 1.0]}}},
            "force_limit.scale",
        ),
    ],
)
def test_bad_scales_are_refused_naming_the_field(kwargs, field):
    with pytest.raises(ValueError) as err:
        gym.make(RESIDUAL, **kwargs)
    assert field in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("system", ["crane_hoist", "uav", "elastic_shaft", "acroboter"])
def test_every_system_has_a_randomized_scenario_that_draws_its_declared_parameters(system):
    from baselines.common import RESIDUAL_ID, load_scenario, scenario_env_id

    stem = {"crane_hoist": "crane", "elastic_shaft": "shaft"}.get(system, system)
    kw = load_scenario(f"{stem}_randomized")
    assert kw["system"] == system
    env = gym.make(scenario_env_id(RESIDUAL_ID, kw), **kw)
    names = [n for n in kw["randomize_plant"] if n in env.unwrapped.options.nominal.param_names]
    assert names
    draws = [env.reset(seed=s)[1]["plant"] for s in range(4)]
    for n in names:
        lo, hi = kw["randomize_plant"][n]
        values = {d[n] for d in draws}
        assert len(values) == 4 and all(lo <= v <= hi for v in values), n
