import numpy as np
import pytest

from ctc_gym.models import REGISTRY, get_system
from ctc_gym.scoring import (
    SCALED_SCORE,
    display_unit,
    episode_metrics,
    metric_names,
    metric_unit,
    score_label,
    score_name,
    summarize,
)

#: The cart-pole's metric names before the scoring read the declaration (Evaluate's JSON keeps
#: them, in this order); the scaled norm comes after them.
CARTPOLE_METRICS = (
    "rms_x2_error_mm",
    "max_x2_error_mm",
    "rms_x1_error_mm",
    "max_x1_error_mm",
    "rms_z2_error_mm",
    "max_z2_error_mm",
    "rms_psi_error_mrad",
    "max_psi_error_mrad",
    "rms_force_error_N",
    "max_force_error_N",
    "max_force_N",
    "effort_N2s",
    "saturated_fraction",
    "max_constraint_residual_m",
    "steps",
    "rms_output_error_mm",
    "max_output_error_mm",
)


def _cartpole(T=1000, h=0.01):
    """Synthetic cart-pole signals: output x2; uncontrolled x1, z2; derived ψ."""
    t = np.arange(1, T + 1) * h
    s = dict(
        output_errors=0.003 * np.sin(2 * np.pi * t)[:, None],  # RMS of a sine = amplitude / sqrt(2)
        coordinate_errors=np.column_stack([np.full(T, 0.002), np.zeros(T)]),  # x1 2 mm off, z2 on
        # ψ = π − 0.001 against ψᵃⁿ = −π + 0.001: 2 mrad apart across the ±π cut
        derived_errors=np.full((T, 1), (np.pi - 0.001) - (-np.pi + 0.001)),
        force=np.where(t <= 5.0, 2.0, 0.0),  # 2 N for 5 s
        force_ref=np.zeros(T),
        saturated=t <= 2.5,
        constraint_residual=np.zeros(T),
    )
    s["force"][700] = -1500.0  # one spike: it barely moves the RMS-type scores, the peak shows it
    s["force_ref"][700] = 0.5
    s["constraint_residual"][10] = 3e-9
    return s


def test_known_answers_in_mm_the_cartpole():
    m = episode_metrics("cartpole", 0.01, **_cartpole())
    assert list(m) == [*CARTPOLE_METRICS, SCALED_SCORE, "max_scaled_output_error"]
    assert list(m) == metric_names("cartpole")
    assert m["rms_x2_error_mm"] == pytest.approx(3.0 / np.sqrt(2), rel=1e-6)
    assert m["max_x2_error_mm"] == pytest.approx(3.0, rel=1e-3)
    assert m["rms_x1_error_mm"] == pytest.approx(2.0) and m["max_x1_error_mm"] == pytest.approx(2.0)
    assert m["rms_z2_error_mm"] == 0.0
    assert m["rms_psi_error_mrad"] == pytest.approx(2.0, rel=1e-6)
    assert m["effort_N2s"] == pytest.approx(4.0 * 5.0 + 1500.0**2 * 0.01)
    assert m["rms_force_error_N"] == pytest.approx(np.sqrt((4 * 500 + 1500.5**2) / 1000))
    assert m["max_force_N"] == 1500.0 and m["max_force_error_N"] == 1500.5
    assert m["saturated_fraction"] == pytest.approx(0.25)
    assert m["max_constraint_residual_m"] == 3e-9 and m["steps"] == 1000
    # one output: its norm is its error; over its tracking scale (0.01 m): 3 mm / 10 mm
    assert m["rms_output_error_mm"] == m["rms_x2_error_mm"]
    assert m[SCALED_SCORE] == pytest.approx(0.3 / np.sqrt(2), rel=1e-6)
    # the cart-pole declares its headline: the payload error in mm, as before
    assert score_name("cartpole") == "rms_x2_error_mm" and score_label("cartpole") == "RMS x2 − x2ᵈ [mm]"


def test_known_answers_in_mrad_the_shaft():
    """The shaft's output is the rotor angle θ2 in rad (tracking scale 0.01 rad): scored in
    mrad, wrapped across ±π, and its headline is the scaled norm (it declares none)."""
    shaft = get_system("elastic_shaft")
    assert [(q.name, q.unit, q.scale) for q in shaft.outputs] == [("theta2", "rad", 0.01)]
    T = 4
    out = np.array([0.004, -0.002, 2 * np.pi + 0.002, -0.004])[:, None]  # wrapped: ±4, ±2 mrad
    coords = np.zeros((T, 4))  # x1, y1, x2, y2 [m]
    coords[:, 1] = [0.001, -0.001, 0.001, -0.001]  # y1: 1 mm RMS
    derived = np.zeros((T, 3))  # theta1, theta2, twist [rad]
    derived[:, 0] = 0.003
    derived[:, 1] = 0.5  # an output of that name is scored against its desired path instead
    m = episode_metrics(shaft, 0.01, out, coords, derived, np.ones(T), np.ones(T), np.zeros(T), np.zeros(T))
    assert list(m) == metric_names(shaft)
    assert m["rms_theta2_error_mrad"] == pytest.approx(np.sqrt(10.0), rel=1e-12)  # √((16+4+4+16)/4)
    assert m["max_theta2_error_mrad"] == pytest.approx(4.0, rel=1e-9)
    assert m["rms_output_error_mrad"] == pytest.approx(np.sqrt(10.0), rel=1e-12)
    assert "rms_output_error_mm" not in m  # the old name, in the wrong unit
    assert m["rms_y1_error_mm"] == pytest.approx(1.0) and m["rms_x1_error_mm"] == 0.0
    assert m["rms_theta1_error_mrad"] == pytest.approx(3.0) and m["rms_twist_error_mrad"] == 0.0
    assert m[SCALED_SCORE] == pytest.approx(np.sqrt(10.0) / 10.0, rel=1e-12)  # mrad / 10 mrad
    assert m["max_scaled_output_error"] == pytest.approx(0.4, rel=1e-9)
    assert m["rms_force_error_N"] == 0.0 and m["effort_N2s"] == pytest.approx(0.04)
    assert score_name(shaft) == SCALED_SCORE and metric_unit(SCALED_SCORE) == "1"


def test_the_headline_is_the_scaled_norm_of_the_output_vector():
    """The quadrotor's two outputs (xG, zG in m, scales 0.01 m): errors 3 and 4 mm give a 5 mm
    norm, half a tracking scale."""
    uav = get_system("uav")
    T = 10
    out = np.tile([0.003, 0.004], (T, 1))
    zeros = np.zeros(T)
    m = episode_metrics(
        uav, 0.01, out, np.zeros((T, 2)), np.zeros((T, 1)), np.zeros((T, 2)), np.zeros((T, 2)), zeros, zeros
    )
    assert m["rms_xG_error_mm"] == pytest.approx(3.0) and m["rms_zG_error_mm"] == pytest.approx(4.0)
    assert m["rms_output_error_mm"] == pytest.approx(5.0) and m["max_output_error_mm"] == pytest.approx(5.0)
    assert m[score_name(uav)] == pytest.approx(0.5, rel=1e-12)


@pytest.mark.parametrize("name", sorted(REGISTRY))
def test_every_system_has_its_headline_among_its_metrics(name):
    system = REGISTRY[name]
    names = metric_names(system)
    assert score_name(system) in names and len(set(names)) == len(names)
    for q in system.outputs:  # each output in its own unit, the unit in the name
        unit = display_unit(q.unit)[0]
        assert f"rms_{q.name}_error_{unit}" in names and metric_unit(f"rms_{q.name}_error_{unit}") == unit


def test_display_units():
    assert display_unit("m") == ("mm", 1e3) and display_unit("rad") == ("mrad", 1e3)
    assert display_unit("m/s") == ("m_per_s", 1.0)


def test_summarize_mean_and_std():
    eps = [{"a": 1.0}, {"a": 3.0}]
    assert summarize(eps) == {"a": {"mean": 2.0, "std": 1.0, "max": 3.0}}
    with pytest.raises(ValueError):
        summarize([])


def test_mismatched_lengths_raise():
    s = _cartpole()
    s["coordinate_errors"] = s["coordinate_errors"][:-1]
    with pytest.raises(ValueError, match="same length"):
        episode_metrics("cartpole", 0.01, **s)
    s = _cartpole()
    s["derived_errors"] = np.zeros((1000, 2))
    with pytest.raises(ValueError, match="derived_errors must have 1 column"):
        episode_metrics("cartpole", 0.01, **s)


def test_cartpole_metrics_of_an_episode_are_unchanged():
    """The paper's run (Fig. 3) with the reference controller, scored from the env's info: the
    values the scoring gave before it read the declaration (the same episode, held-out seed)."""
    import gymnasium as gym

    from baselines.common import ReferenceControllerPolicy, load_scenario, rollout

    before = {  # baselines.evaluate --scenarios paper --policies ctc, before the change
        "rms_x2_error_mm": 0.33468424566393307,
        "max_x2_error_mm": 1.0526870049981651,
        "rms_x1_error_mm": 0.31055900417035864,
        "max_x1_error_mm": 1.10816196756236,
        "rms_z2_error_mm": 0.00338316660984152,
        "max_z2_error_mm": 0.02218990758140471,
        "rms_psi_error_mrad": 0.10490151688087222,
        "max_psi_error_mrad": 0.620925753637265,
        "rms_force_error_N": 0.0030240950340233246,
        "max_force_error_N": 0.019569536776762937,
        "max_force_N": 0.7330007196024367,
        "effort_N2s": 0.6566935322852194,
        "saturated_fraction": 0.0,
        "max_constraint_residual_m": 1.9249885263892968e-11,
        "steps": 1500.0,
        "rms_output_error_mm": 0.33468424566393307,
        "max_output_error_mm": 1.0526870049981651,
    }
    env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", **load_scenario("paper"))
    m = rollout(env, ReferenceControllerPolicy(), seed=100_000).metrics()
    assert list(m)[: len(before)] == list(before)
    for key, value in before.items():
        assert m[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key
    assert m[SCALED_SCORE] == pytest.approx(before["rms_x2_error_mm"] / 10.0, rel=1e-12)
