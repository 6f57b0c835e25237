"""Every registered system gets the same checks: the Gymnasium API, determinism, vector = single,
the layouts against the state they describe, the model's Jacobians against finite differences,
the plant against an independent integration and the analytical reference replayed open loop."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from ctc_gym import testing
from ctc_gym.models import REGISTRY

SYSTEMS = sorted(name for name, system in REGISTRY.items() if system.environments)


def test_every_system_is_registered_with_every_version():
    registered = set(gym.registry)
    for name in SYSTEMS:
        for env_id in REGISTRY[name].ids():
            assert env_id in registered, env_id
    assert {"cartpole", "crane_hoist", "uav", "elastic_shaft", "acroboter"} <= set(SYSTEMS)


# The generic checks of ctc_gym.testing (what a system of your own runs with check_system), one
# test each per bundled system.
@pytest.mark.parametrize("name", SYSTEMS)
def test_check_env_and_the_manual(name):
    testing.check_api(REGISTRY[name])


@pytest.mark.parametrize("name", SYSTEMS)
def test_same_seed_same_episode(name):
    testing.check_determinism(REGISTRY[name])


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", SYSTEMS)
@pytest.mark.parametrize("residual", [False, True])
def test_vector_env_equals_single_envs(name, residual):
    testing.check_vector(REGISTRY[name], residual)


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_observation_layout_is_what_the_kernel_writes(name):
    testing.check_layout(REGISTRY[name])


@pytest.mark.parametrize("name", SYSTEMS)
def test_model_jacobians_match_finite_differences(name):
    testing.check_jacobians(REGISTRY[name])


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_plant_matches_an_independent_integration_of_the_dae(name):
    assert testing.check_plant(REGISTRY[name]) < 1e-7


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_reference_replayed_open_loop_keeps_the_outputs_on_target(name):
    assert testing.check_reference(REGISTRY[name]) < 1e-5


@pytest.mark.parametrize("name", SYSTEMS)
def test_the_controller_tracks_every_system_to_first_order_in_h(name):
    coarse, fine = testing.check_tracking(REGISTRY[name])
    assert coarse < 1.0 and 1.6 < coarse / fine < 2.4  # backward Euler: the error halves with h


def test_check_system_runs_every_check_and_names_the_one_that_fails(monkeypatch):
    """check_system on a bundled system returns each check's measurement; a broken model (here
    its Φ_q scaled) fails the check that sees it, named, and the checks' names are bounded."""
    import dataclasses

    cart = REGISTRY["cartpole"]
    out = testing.check_system(cart, ("jacobians", "plant", "reference"))
    assert set(out) == {"jacobians", "plant", "reference"} and out["plant"] < 1e-7
    wrong = type("WrongPhiQ", (cart.model,), {"phi_q": lambda self, q: 1.01 * cart.model.phi_q(self, q)})
    bad = dataclasses.replace(cart, model=wrong, name="wrong_phi_q", stem="WrongPhiQ")
    with pytest.raises(AssertionError, match="(?s)wrong_phi_q: check 'jacobians' failed: .*phi_q, column"):
        testing.check_system(bad, ("jacobians",))
    with pytest.raises(ValueError, match="checks must be some of"):
        testing.check_system(cart, ("speed",))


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
