"""Every registered system gets the same checks: the Gymnasium API, determinism, vector = single,
the layouts against the state they describe, the model's Jacobians against finite differences,
the plant against an independent integration and the analytical reference replayed open loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scipy.integrate import solve_ivp

import ctc_gym
from ctc_gym.envs.layout import observation_fields
from ctc_gym.models import REGISTRY
from ctc_gym.plant import Plant

SYSTEMS = sorted(name for name, system in REGISTRY.items() if system.environments)
IDS = [f"ctc_gym:{i}" for name in SYSTEMS for i in REGISTRY[name].ids()]
STEPS = 120


def _rollout(env, seed, steps=STEPS, scale=0.05):
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        a = (scale * rng.uniform(-1, 1, size=env.action_space.shape)).astype(env.action_space.dtype)
        obs, r, te, tr, info = env.step(a)
        out.append(np.append(obs, [r, te, tr]))
        if te or tr:
            break
    return np.concatenate(out)


def test_every_system_is_registered_with_every_version():
    registered = set(gym.registry)
    for name in SYSTEMS:
        for env_id in REGISTRY[name].ids():
            assert env_id in registered, env_id
    assert {"cartpole", "crane_hoist", "uav", "elastic_shaft", "acroboter"} <= set(SYSTEMS)


@pytest.mark.parametrize("env_id", IDS)
def test_check_env_and_the_manual(env_id):
    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    doc = type(env.unwrapped).__doc__
    system, residual = ctc_gym.models.base.system_of(env_id)
    sections = ("## Description", "## Action Space", "## Observation Space", "## Rewards", "## Arguments")
    assert all(section in doc for section in sections)
    assert f"({env.observation_space.shape[0]},)" in doc  # the manual's shape is the env's
    for q in system.outputs:
        assert f"{q.label}ᵈ" in doc and q.unit in doc
    assert ("residual" in doc.split("## Action Space")[1].split("##")[0]) == residual


@pytest.mark.parametrize("env_id", IDS)
def test_same_seed_same_episode(env_id):
    a, b = gym.make(env_id), gym.make(env_id)
    np.testing.assert_array_equal(_rollout(a, 3), _rollout(b, 3))


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("residual", [False, True])
def test_vector_env_equals_single_envs(name, residual):
    system = REGISTRY[name]
    env_id = f"ctc_gym:{system.env_name(residual)}-v1"
    n = 3
    vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
    singles = [gym.make(env_id) for _ in range(n)]
    vo, _ = vec.reset(seed=10)
    for i, e in enumerate(singles):
        np.testing.assert_array_equal(vo[i], e.reset(seed=10 + i)[0])
    rng = np.random.default_rng(0)
    for _ in range(60):
        a = (0.05 * rng.uniform(-1, 1, size=(n,) + singles[0].action_space.shape)).astype(np.float32)
        vo, vr, vte, vtr, vinfo = vec.step(a)
        for i, e in enumerate(singles):
            o, r, te, tr, info = e.step(a[i])
            np.testing.assert_array_equal(o, vo[i])
            assert (r, te, tr) == (vr[i], vte[i], vtr[i])
            np.testing.assert_array_equal(info["q"], vinfo["q"][i])
            errors = [info[f"{o.name}_error"] for o in system.outputs]
            np.testing.assert_array_equal(vec.unwrapped.output_errors()[i], errors)
        if (vte | vtr).any():
            break


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_observation_layout_is_what_the_kernel_writes(name):
    """Each block of the declared layout holds the state it names (no noise: measured = true)."""
    system = REGISTRY[name]
    env = gym.make(f"ctc_gym:{system.env_name(True)}-v1")
    obs, info = env.reset(seed=0)
    for _ in range(30):
        obs, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    u = env.unwrapped
    sl = u.obs_slices
    m, opts = u.options.nominal, u.options
    assert [f.name for f in observation_fields(opts)][:2] == ["q", "qdot"]
    np.testing.assert_array_equal(obs[sl["q"]], info["q"])
    np.testing.assert_array_equal(obs[sl["qdot"]], info["qdot"])
    t = info["t"]
    des = opts.trajectory(np.array([t]), 2).reshape(3, m.l)
    np.testing.assert_allclose(obs[sl["desired"]], des.reshape(-1), rtol=0, atol=1e-12)
    errs = [info[f"{q.name}_error"] for q in system.outputs]
    np.testing.assert_allclose(obs[sl["error"]], errs, rtol=0, atol=1e-12)
    for q in system.derived:
        derived = m.derived(info["q"])[q.name]
        np.testing.assert_allclose(obs[sl[f"derived:{q.name}"]], derived, rtol=0, atol=1e-12)
    assert obs[sl["phase"]][0] == pytest.approx(t / opts.trajectory.duration)
    np.testing.assert_allclose(obs[sl["force_reference"]], np.atleast_1d(info["force_reference"]))
    assert env.observation_space.shape[0] == max(s.stop for s in sl.values())


def _random_state(model, rng):
    """A configuration near the reference's start, projected onto the constraints, and rates."""
    traj = model.trajectory_from_dict({})
    ref = model.analytical_reference(traj, np.array([0.0, 0.01]))
    plant = Plant(model)
    q = ref.q[0] + 0.01 * rng.standard_normal(model.n)
    v = ref.qdot[0] + 0.1 * rng.standard_normal(model.n)
    plant.reset(q, v)
    return plant.q, plant.qdot


@pytest.mark.parametrize("name", SYSTEMS)
def test_model_jacobians_match_finite_differences(name):
    model = REGISTRY[name].model()
    rng = np.random.default_rng(1)
    q, v = _random_state(model, rng)
    lam = rng.standard_normal(model.m)
    u = rng.standard_normal(model.l)
    eps = 1e-6
    jac = model.phi_q(q)
    contraction = model.contraction(q, lam, u)
    dQ = np.zeros((2, model.n, model.n))
    model.kernels.gen_force_jac(q, v, model.params, dQ[0], dQ[1])
    for j in range(model.n):
        e = np.zeros(model.n)
        e[j] = eps
        np.testing.assert_allclose((model.phi(q + e) - model.phi(q - e)) / (2 * eps), jac[:, j], atol=1e-7)

        def gen(qq):
            return model.phi_q(qq).T @ lam - model.input_matrix(qq) @ u

        np.testing.assert_allclose((gen(q + e) - gen(q - e)) / (2 * eps), contraction[:, j], atol=1e-6)
        np.testing.assert_allclose(
            (model.gen_force(q + e, v) - model.gen_force(q - e, v)) / (2 * eps), dQ[0][:, j], atol=1e-6
        )
        np.testing.assert_allclose(
            (model.gen_force(q, v + e) - model.gen_force(q, v - e)) / (2 * eps), dQ[1][:, j], atol=1e-5
        )
    # Φ̇_q q̇ = d/dt(Φ_q) q̇ along the motion q + s v
    dphiq = (model.phi_q(q + eps * v) - model.phi_q(q - eps * v)) / (2 * eps)
    np.testing.assert_allclose(model.gamma(q, v), dphiq @ v, atol=1e-6)


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_plant_matches_an_independent_integration_of_the_dae(name):
    """The compiled Baumgarte/RK4 plant against scipy's DOP853 on the index-1 DAE written here
    with numpy (same model functions, another integrator and solver), under the same held
    inputs: the reference's inputs at the step starts."""
    model = REGISTRY[name].model()
    traj = model.trajectory_from_dict({})
    h, steps = 0.01, 100
    t = np.arange(steps + 1) * h
    ref = model.analytical_reference(traj, t)
    u_all = np.asarray(ref.force).reshape(steps + 1, model.l)
    M = model.mass_matrix

    def rhs(_, y, u):
        q, v = y[: model.n], y[model.n :]
        J = model.phi_q(q)
        kkt = np.block([[M, J.T], [J, np.zeros((model.m, model.m))]])
        f = np.concatenate([model.gen_force(q, v) + model.input_matrix(q) @ u, -model.gamma(q, v)])
        return np.concatenate([v, np.linalg.solve(kkt, f)[: model.n]])

    plant = Plant(model, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    y = np.concatenate([plant.q, plant.qdot])
    worst = 0.0
    for k in range(steps):
        plant.step(u_all[k])
        y = solve_ivp(rhs, (0, h), y, args=(u_all[k],), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        worst = max(worst, float(np.max(np.abs(plant.q - y[: model.n]))))
    assert worst < 1e-7, worst


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_reference_replayed_open_loop_keeps_the_outputs_on_target(name):
    """The analytical inputs, sampled at the middle of each period and held, drive the plant along
    the desired outputs over the first second (open loop: no feedback corrects the drift)."""
    model = REGISTRY[name].model()
    traj = model.trajectory_from_dict({})
    h, steps = 0.005, 200
    t = np.arange(steps + 1) * h
    ref = model.analytical_reference(traj, t)
    mid = model.analytical_reference(traj, t[:-1] + 0.5 * h)
    u_mid = np.asarray(mid.force).reshape(steps, model.l)
    plant = Plant(model, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    desired = traj(t, 0).reshape(model.l, -1) if model.l > 1 else traj(t, 0).reshape(1, -1)
    worst = 0.0
    for k in range(steps):
        plant.step(u_mid[k])
        worst = max(worst, float(np.max(np.abs(model.output(plant.q) - desired[:, k + 1]))))
    assert worst < 1e-5, worst


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_controller_tracks_every_system_closely(name):
    """The residual env with a zero action (the controller alone, unbounded) keeps every output
    within a few millimetres of its path over the whole default task."""
    system = REGISTRY[name]
    env = gym.make(f"ctc_gym:{system.env_name(True)}-v1")
    env.reset(seed=0)
    worst = 0.0
    while True:
        _, _, te, tr, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        worst = max(worst, *(abs(info[f"{q.name}_error"]) / q.scale for q in system.outputs))
        assert not te, info.get("termination_reason")
        if tr:
            break
    assert worst < 1.0  # within one reward scale (1 cm here) everywhere


def test_asymmetric_force_bounds_clip_each_input_to_its_own_interval():
    bounds = {"lower": [0.0, 0.05], "upper": [0.2, 0.14]}
    env = gym.make("ctc_gym:PlanarQuadrotorNatCoord-v1", force_limit=bounds)
    env.reset(seed=0)
    scale = env.unwrapped.options.force_scale
    for action, expected in (
        ([1.0, 1.0], [0.2, 0.14]),
        ([-1.0, -1.0], [0.0, 0.05]),
        ([0.3, 0.3], [0.3 * scale, 0.3 * scale]),
    ):
        _, _, _, _, info = env.step(np.array(action, dtype=np.float32))
        np.testing.assert_allclose(info["force_applied"], expected, rtol=1e-6)
        assert info["saturated"] == (not np.allclose(np.float32(action) * scale, expected))


@pytest.mark.parametrize(
    "limit, message",
    [
        ({"lower": [0.0, 0.0]}, "needs both lower and upper"),
        ({"lower": [0.0], "upper": [1.0, 1.0]}, "force_limit.lower must be a list of 2"),
        ({"lower": [0.5, 0.0], "upper": [0.5, 1.0]}, "force_limit.lower[0] must be below"),
        ({"lower": [0.0, 0.0], "upper": [1.0, 1e9]}, "force_limit.upper[1]"),
        ({"lower": [0.0, 0.0], "upper": [1.0, 1.0], "mid": 1}, "unknown key"),
    ],
)
def test_bad_force_bounds_are_refused_naming_the_field(limit, message):
    with pytest.raises(ValueError) as err:
        gym.make("ctc_gym:PlanarQuadrotorNatCoord-v1", force_limit=limit)
    assert message in str(err.value)


@pytest.mark.parametrize("name", SYSTEMS)
def test_every_system_renders_an_rgb_frame(name, monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    system = REGISTRY[name]
    env = gym.make(f"ctc_gym:{system.env_name(True)}-v1", render_mode="rgb_array")
    env.reset(seed=0)
    first = env.render()
    for _ in range(20):
        env.step(np.full(env.action_space.shape, 0.5, dtype=np.float32))
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert frame.std() > 0 and not np.array_equal(frame, first)  # something is drawn, and it moves
    env.close()


def _declared(**model_attrs):
    """The cart-pole's declaration with its model's class attributes changed."""
    import dataclasses

    base = REGISTRY["cartpole"]
    model = type("Changed", (base.model,), model_attrs)
    return dataclasses.replace(base, model=model, name="changed", stem="Changed")


@pytest.mark.parametrize(
    "attrs, message",
    [
        ({"controlled": (2, 5)}, r"controlled must be 1 distinct indices in \[0, 2\]"),
        ({"controlled": (0.5,)}, "controlled must be a tuple of coordinate indices"),
        ({"kernels": None}, "kernels must be a ModelKernels of compiled functions; got NoneType"),
        ({"coordinate_units": ("m",)}, r"coordinate_units must have one unit per coordinate \(3\)"),
        ({"input_names": ()}, "input_names/input_units: 1 to 3 inputs, one unit each; got 0"),
        ({"input_names": ("F", 3)}, "input_names must be a tuple of non-empty strings"),
        ({"num_constraints": 3}, r"num_constraints must be an int in \[0, 2\]"),
        ({"default_gains": ((1.0,), (1.0,))}, "default_gains must be .* two tuples of 3 finite gains"),
        ({"default_force_scale": -1.0}, "default_force_scale must be a finite number > 0"),
    ],
)
def test_a_bad_declaration_is_refused_when_declared_naming_the_field(attrs, message):
    with pytest.raises(ValueError, match=f"^changed: model Changed.{message}") as info:
        _declared(**attrs)
    assert "\n" not in str(info.value)


def test_a_bad_system_field_is_refused_naming_it():
    import dataclasses

    base = REGISTRY["cartpole"]
    for change, message in [
        ({"name": "Bad Name"}, "name must be lower-case"),
        ({"stem": "lower"}, "stem must be a capitalised identifier"),
        ({"servo_level": "jerk"}, "servo_level must be one of"),
        ({"versions": ("v2",)}, "versions must be some of"),
        ({"outputs": ()}, r"outputs must be a tuple of one Quantity per input \(1\)"),
    ]:
        with pytest.raises(ValueError, match=message):
            dataclasses.replace(base, **{"name": "changed", "stem": "Changed", **change})
