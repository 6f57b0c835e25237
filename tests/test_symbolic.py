"""Systems declared by their energies (ctc_gym.symbolic) against the hand-written models.

The cart-pole, the crane, the planar quadrotor, the elastic shaft and the ACROBOTER are declared
here from T, V, D, φ and the inputs' power; their generated kernels, mass matrices, derived
quantities, servo output and parameter checks must equal the hand-written ones in
``ctc_gym/models/``, which are the independent check. Comparisons are relative to the largest
entry of each output. The kernel comparisons are marked ``boundscheck``: CI also runs them with
``NUMBA_BOUNDSCHECK=1``, where a generated kernel that writes past an output fails.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import sympy as sp

import ctc_gym
from ctc_gym import symbolic
from ctc_gym.models.acroboter import AcroboterModel
from ctc_gym.models.base import (
    COULOMB_RANGE,
    GRAVITY_RANGE,
    LENGTH_RANGE,
    MASS_RANGE,
    REGISTRY,
    SMOOTHING_RANGE,
    VISCOUS_RANGE,
    System,
)
from ctc_gym.models.cartpole import SYSTEM as CARTPOLE
from ctc_gym.models.cartpole import CartPoleModel
from ctc_gym.models.crane import CraneHoistModel
from ctc_gym.models.shaft import INERTIA_RANGE as SHAFT_INERTIA_RANGE
from ctc_gym.models.shaft import STIFFNESS_RANGE, TORSIONAL_DAMPING_RANGE, ElasticShaftModel
from ctc_gym.models.uav import ARM_RANGE, INERTIA_RANGE, PlanarQuadrotorModel
from ctc_gym.servo import angle_servo

RTOL = 1e-12
SAMPLES = 1000


# ---------------------------------------------------------------------------------- declarations
def _cart_friction(d: symbolic.Declaration):
    c = d.parameter("viscous", 0.0, VISCOUS_RANGE, "N s/m")
    fc = d.parameter("coulomb", 0.0, COULOMB_RANGE, "N")
    vc = d.parameter("coulomb_smoothing", 1e-3, SMOOTHING_RANGE, "m/s")
    v1 = d.velocities[0]
    d.dissipation(c * v1**2 / 2)
    d.applied_forces({d.coordinate_names[0]: -fc * sp.tanh(v1 / vc)})


def declare_cartpole() -> symbolic.Declaration:
    d = symbolic.Declaration("cartpole_declared")
    x1, x2, z2 = d.coordinates(x1="m", x2="m", z2="m")
    v1, v2, w2 = d.velocities
    m1 = d.parameter("m1", 1.0, MASS_RANGE, "kg")
    m2 = d.parameter("m2", 1.0, MASS_RANGE, "kg")
    L = d.parameter("L", 1.0, LENGTH_RANGE, "m")
    g = d.parameter("g", 9.81, GRAVITY_RANGE, "m/s^2")
    (F1,) = d.inputs(F1="N")
    d.kinetic_energy((m1 * v1**2 + m2 * (v2**2 + w2**2)) / 2)
    d.potential_energy(m2 * g * z2)
    _cart_friction(d)
    d.constraints(((x2 - x1) ** 2 + z2**2 - L**2) / 2)
    d.input_power(F1 * v1)
    d.controlled(x2)
    d.derived("psi", sp.atan2(x2 - x1, -z2), "rad")
    return d


def declare_crane() -> symbolic.Declaration:
    d = symbolic.Declaration("crane_declared")
    x1, x2, z2, ell = d.coordinates(x1="m", x2="m", z2="m", l="m")
    v1, v2, w2, vl = d.velocities
    m1 = d.parameter("m1", 1.0, MASS_RANGE, "kg")
    m2 = d.parameter("m2", 1.0, MASS_RANGE, "kg")
    mw = d.parameter("m_w", 0.1, MASS_RANGE, "kg")
    g = d.parameter("g", 9.81, GRAVITY_RANGE, "m/s^2")
    F1, F2 = d.inputs(F1="N", F2="N")
    d.mass_matrix(sp.diag(m1, m2, m2, mw))  # the other way to give the inertia
    d.potential_energy(m2 * g * z2)
    _cart_friction(d)
    d.constraints(((x2 - x1) ** 2 + z2**2 - ell**2) / 2)
    d.input_matrix([[1, 0], [0, 0], [0, 0], [0, 1]])
    d.controlled(x2, z2)
    d.derived("theta", sp.atan2(x2 - x1, -z2), "rad")
    return d


def declare_uav() -> symbolic.Declaration:
    d = symbolic.Declaration("uav_declared")
    xG, zG, xB, zB = d.coordinates(xG="m", zG="m", xB="m", zB="m")
    vG = sp.Matrix(d.velocities[:2])
    vB = sp.Matrix(d.velocities[2:])
    m = d.parameter("m", 0.027, MASS_RANGE, "kg")
    J = d.parameter("J", 1.4e-5, INERTIA_RANGE, "kg m^2")
    dd = d.parameter("d", 0.0397, ARM_RANGE, "m")
    g = d.parameter("g", 9.81, GRAVITY_RANGE, "m/s^2")
    T1, T2 = d.inputs(T1="N", T2="N")
    w = vB - vG
    d.kinetic_energy(m * vG.dot(vG) / 2 + J / dd**2 * w.dot(w) / 2)  # ½ m|Ġ|² + ½ J θ̇²
    d.potential_energy(m * g * zG)
    d.constraints(((xB - xG) ** 2 + (zB - zG) ** 2 - dd**2) / 2)
    normal = sp.Matrix([-(zB - zG), xB - xG]) / dd
    vA = 2 * vG - vB  # A = 2G − B
    d.input_power(T1 * normal.dot(vA) + T2 * normal.dot(vB))
    d.controlled(xG, zG)
    d.derived("theta", sp.atan2(zB - zG, xB - xG), "rad")
    return d


def declare_shaft() -> symbolic.Declaration:
    d = symbolic.Declaration("shaft_declared")
    x1, y1, x2, y2 = d.coordinates(x1="m", y1="m", x2="m", y2="m")
    vx1, vy1, vx2, vy2 = d.velocities
    J1 = d.parameter("J1", 0.01, SHAFT_INERTIA_RANGE, "kg m^2")
    J2 = d.parameter("J2", 0.03, SHAFT_INERTIA_RANGE, "kg m^2")
    k = d.parameter("k", 2.0, STIFFNESS_RANGE, "N m/rad")
    c = d.parameter("c", 0.0, TORSIONAL_DAMPING_RANGE, "N m s/rad")
    r = d.parameter("r", 1.0, LENGTH_RANGE, "m")
    (tau,) = d.inputs(tau="N m")
    d.kinetic_energy((J1 * (vx1**2 + vy1**2) + J2 * (vx2**2 + vy2**2)) / (2 * r**2))
    d.potential_energy(k * (1 - (x1 * x2 + y1 * y2) / r**2))  # k (1 − cos Δθ)
    w1 = (x1 * vy1 - y1 * vx1) / r**2
    w2 = (x2 * vy2 - y2 * vx2) / r**2
    d.dissipation(c * (w2 - w1) ** 2 / 2)
    d.constraints((x1**2 + y1**2 - r**2) / 2, (x2**2 + y2**2 - r**2) / 2)
    d.input_power(tau * w1)
    d.servo_output("theta2", sp.atan2(y2, x2), "rad", period=2 * math.pi)
    d.derived("theta1", sp.atan2(y1, x1), "rad")
    d.derived("theta2", sp.atan2(y2, x2), "rad")
    d.derived("twist", sp.atan2(x1 * y2 - y1 * x2, x1 * x2 + y1 * y2), "rad")
    return d


def declare_acroboter() -> symbolic.Declaration:
    from ctc_gym.models import acroboter as hw

    d = symbolic.Declaration("acroboter_declared")
    xA, xC, zC, l0, xG, zG, xB, zB, l1, l2 = d.coordinates(
        xA="m", xC="m", zC="m", l0="m", xG="m", zG="m", xB="m", zB="m", l1="m", l2="m"
    )
    vA, vCx, vCz, vl0, vGx, vGz, vBx, vBz, vl1, vl2 = d.velocities
    mA = d.parameter("m_A", 5.0, MASS_RANGE, "kg")
    mC = d.parameter("m_C", 0.5, MASS_RANGE, "kg")
    mw0 = d.parameter("m_w0", 0.1, MASS_RANGE, "kg")
    m = d.parameter("m", 2.0, MASS_RANGE, "kg")
    J = d.parameter("J", 0.05, hw.INERTIA_RANGE, "kg m^2")
    dd = d.parameter("d", 0.15, hw.ARM_RANGE, "m")
    a = d.parameter("a", 0.15, hw.SPACING_RANGE, "m")
    b = d.parameter("b", 0.15, hw.HEIGHT_RANGE, "m")
    mw1 = d.parameter("m_w1", 0.1, MASS_RANGE, "kg")
    mw2 = d.parameter("m_w2", 0.1, MASS_RANGE, "kg")
    g = d.parameter("g", 9.81, GRAVITY_RANGE, "m/s^2")
    FA, W0, W1, W2, T = d.inputs(FA="N", W0="N", W1="N", W2="N", T="N")
    G, B, C = sp.Matrix([xG, zG]), sp.Matrix([xB, zB]), sp.Matrix([xC, zC])
    vG, vB = sp.Matrix([vGx, vGz]), sp.Matrix([vBx, vBz])
    eb = (B - G) / dd
    en = sp.Matrix([-eb[1], eb[0]])  # the body normal, R90 e_b
    w1, w2 = G - a * eb + b * en - C, G + a * eb + b * en - C  # P_i − C
    d.kinetic_energy(
        (mA * vA**2 + mC * (vCx**2 + vCz**2) + mw0 * vl0**2 + m * vG.dot(vG)) / 2
        + J / dd**2 * (vB - vG).dot(vB - vG) / 2
        + (mw1 * vl1**2 + mw2 * vl2**2) / 2
    )
    d.potential_energy(mC * g * zC + m * g * zG)
    d.constraints(
        ((xC - xA) ** 2 + zC**2 - l0**2) / 2,
        (w1.dot(w1) - l1**2) / 2,
        (w2.dot(w2) - l2**2) / 2,
        ((B - G).dot(B - G) - dd**2) / 2,
    )
    d.input_power(FA * vA + W0 * vl0 + W1 * vl1 + W2 * vl2 + T * eb.dot(vG))  # the fan pushes G along e_b
    d.controlled(xA, l0, xG, zG, zB)
    d.derived("theta", sp.atan2(zB - zG, xB - xG), "rad")
    d.derived("psi", sp.atan2(xC - xA, -zC), "rad")
    return d


# ---------------------------------------------------------------------------------- random samples
def _cart_params(rng, extra: float) -> np.ndarray:
    m1, m2 = rng.uniform(0.1, 5.0, 2)
    return np.array(
        [m1, m2, extra, rng.uniform(1.0, 20.0), *rng.uniform(0.0, 2.0, 2), rng.uniform(1e-3, 1.0)]
    )


def _state_cartpole(rng):
    return rng.uniform(-2, 2, 3), rng.uniform(-3, 3, 3), _cart_params(rng, rng.uniform(0.2, 3.0))


def _state_crane(rng):
    p = _cart_params(rng, rng.uniform(0.01, 1.0))
    p[[2, 3]] = p[[3, 2]]  # [m1, m2, m_w, g, ...]: m_w third
    p[2], p[3] = rng.uniform(0.01, 1.0), rng.uniform(1.0, 20.0)
    return rng.uniform(-2, 2, 4), rng.uniform(-3, 3, 4), p


def _state_uav(rng):
    p = np.array(
        [rng.uniform(0.01, 2.0), rng.uniform(1e-6, 1e-2), rng.uniform(0.01, 0.5), rng.uniform(1, 20)]
    )
    return rng.uniform(-1, 1, 4), rng.uniform(-3, 3, 4), p


def _state_shaft(rng):
    p = np.array(
        [*rng.uniform(1e-3, 1.0, 2), rng.uniform(0.1, 10.0), rng.uniform(0.0, 1.0), rng.uniform(0.2, 3)]
    )
    return rng.uniform(-2, 2, 4), rng.uniform(-3, 3, 4), p


def _state_acroboter(rng):
    masses = rng.uniform(0.1, 5.0, 4)
    geometry = [
        rng.uniform(1e-3, 1.0),
        rng.uniform(0.05, 1.0),
        rng.uniform(0.05, 1.0),
        rng.uniform(-0.5, 0.5),
    ]
    p = np.array([*masses, *geometry, *rng.uniform(0.1, 5.0, 2), rng.uniform(1.0, 20.0)])
    return rng.uniform(-2, 2, 10), rng.uniform(-3, 3, 10), p


CASES = {
    "cartpole": (declare_cartpole, CartPoleModel, _state_cartpole),
    "crane": (declare_crane, CraneHoistModel, _state_crane),
    "uav": (declare_uav, PlanarQuadrotorModel, _state_uav),
    "shaft": (declare_shaft, ElasticShaftModel, _state_shaft),
    "acroboter": (declare_acroboter, AcroboterModel, _state_acroboter),
}


@pytest.fixture(scope="module")
def built():
    """Each declaration's generated kernels (default cache folder: compiled once, reused)."""
    return {name: decl().build() for name, (decl, _, _) in CASES.items()}


def _close(name: str, got: np.ndarray, want: np.ndarray, floor: float = 0.0) -> None:
    """``got`` equals ``want`` to RTOL relative to the largest entry of ``want`` (or ``floor``)."""
    scale = max(float(np.max(np.abs(want))) if want.size else 0.0, floor)
    err = float(np.max(np.abs(got - want))) if want.size else 0.0
    assert np.all(np.isfinite(got)), name
    assert err <= RTOL * scale, f"{name}: {err:.3g} > {RTOL:g} x {scale:.3g}"


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", sorted(CASES))
def test_the_generated_kernels_equal_the_hand_written_ones(name, built):
    _, cls, draw = CASES[name]
    gen, hand = built[name].kernels, cls.kernels
    n, m, l, nd = len(cls.coordinate_names), cls.num_constraints, len(cls.input_names), len(cls.derived_names)
    rng = np.random.default_rng(27)
    for _ in range(SAMPLES):
        q, v, p = draw(rng)
        lam, u = rng.uniform(-20, 20, m), rng.uniform(-20, 20, l)
        for kernel, args, shapes in (
            ("phi", (q, p), [(m,)]),
            ("phi_q", (q, p), [(m, n)]),
            ("gamma", (q, v, p), [(m,)]),
            ("contraction", (q, lam, u, p), [(n, n)]),
            ("gen_force", (q, v, p), [(n,)]),
            ("gen_force_jac", (q, v, p), [(n, n), (n, n)]),
            ("input_matrix", (q, p), [(n, l)]),
            ("derived", (q, p), [(nd,)]),
        ):
            got = [np.full(s, np.nan) for s in shapes]  # NaN: an entry not written shows
            want = [np.full(s, np.nan) for s in shapes]
            getattr(gen, kernel)(*args, *got)
            getattr(hand, kernel)(*args, *want)
            for g, w in zip(got, want):
                _close(f"{name}.{kernel}", g, w)


@pytest.mark.parametrize("name", sorted(CASES))
def test_the_mass_matrix_and_the_numpy_derived_quantities_equal(name, built):
    decl, cls, draw = CASES[name]
    gen = built[name]
    rng = np.random.default_rng(5)
    for _ in range(20):
        _, _, p = draw(rng)
        kwargs = dict(zip(cls.param_names, p))
        hand = cls(**kwargs)
        _close(f"{name}.mass_matrix", gen.mass_matrix(p), hand.mass_matrix)
    q = rng.uniform(-2, 2, (7, 5, len(cls.coordinate_names)))
    want = cls().derived(q)
    got = dict(zip(cls.derived_names, gen.derived(q, cls().params)))
    assert list(got) == list(want)
    for key in want:
        assert got[key].shape == (7, 5)
        _close(f"{name}.derived[{key}]", got[key], want[key])


@pytest.mark.boundscheck
def test_the_generated_servo_output_equals_the_angle_servo(built):
    gen, hand = built["shaft"].servo, angle_servo(-1, -1, 2, 3)
    assert gen.period == hand.period == (2 * math.pi,)
    rng = np.random.default_rng(3)
    for _ in range(SAMPLES):
        q, v, p = _state_shaft(rng)
        for kernel, args, shapes in (
            ("output", (q, p), [(1,)]),
            ("output_jac", (q, p), [(1, 4)]),
            ("output_gamma", (q, v, p), [(1,)]),
            ("output_gamma_jac", (q, v, p), [(1, 4), (1, 4)]),
        ):
            got = [np.full(s, np.nan) for s in shapes]
            want = [np.full(s, np.nan) for s in shapes]
            getattr(gen, kernel)(*args, *got)
            getattr(hand, kernel)(*args, *want)
            for g, w in zip(got, want):
                _close(f"shaft.{kernel}", g, w)


# ---------------------------------------------------------------------------------- the model class
@pytest.fixture(scope="module")
def cartpole_class():
    return declare_cartpole().model_class(
        default_gains=CartPoleModel.default_gains, bases=(CartPoleModel,), class_name="DeclaredCartPole"
    )


def test_the_model_class_carries_the_declaration(cartpole_class):
    model = cartpole_class(m2=1.3)
    hand = CartPoleModel(m2=1.3)
    assert cartpole_class.param_names == CartPoleModel.param_names
    assert cartpole_class.coordinate_names == CartPoleModel.coordinate_names
    assert cartpole_class.controlled == CartPoleModel.controlled == (1,)
    assert cartpole_class.param_units == CARTPOLE.param_units
    np.testing.assert_array_equal(model.params, hand.params)
    np.testing.assert_array_equal(model.mass_matrix, hand.mass_matrix)
    assert not model.mass_matrix.flags.writeable and not model.params.flags.writeable
    assert model.replace(L=2.0).L == 2.0 and type(model.replace(L=2.0)) is cartpole_class
    q = np.random.default_rng(0).uniform(-1, 1, (4, 3))
    np.testing.assert_allclose(model.derived(q)["psi"], hand.derived(q)["psi"], rtol=RTOL)
    np.testing.assert_allclose(model.phi_q(q), hand.phi_q(q), rtol=RTOL)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"m1": 0.0}, "model.m1 must be in [0.001, 10000]; got 0.0"),
        ({"L": 1e3}, "model.L must be in [0.01, 100]; got 1000.0"),
        ({"coulomb_smoothing": float("nan")}, "model.coulomb_smoothing must be a finite real number"),
        ({"g": "9.81"}, "model.g must be a finite real number; got '9.81'"),
        ({"g": 0.0, "prefix": "plant_params"}, "plant_params.g must be in [0.1, 100]; got 0.0"),
    ],
)
def test_parameter_errors_are_one_line_naming_the_parameter_and_its_range(cartpole_class, kwargs, message):
    with pytest.raises(ValueError) as err:
        cartpole_class(**kwargs)
    assert str(err.value) == message or str(err.value).startswith(message)
    assert "\n" not in str(err.value)


def test_an_unknown_parameter_is_refused_naming_the_known_ones(cartpole_class):
    with pytest.raises(TypeError, match=r"unexpected keyword argument 'mass'.*'m1', 'm2'"):
        cartpole_class(mass=1.0)


def _bad(step):
    d = symbolic.Declaration("bad")
    x, z = d.coordinates(x="m", z="m")
    step(d, x, z)


@pytest.mark.parametrize(
    "step, message",
    [
        (lambda d, x, z: d.parameter("m", 0.0, (1e-3, 1.0), "kg"), "bad.parameter 'm': default must be in"),
        (lambda d, x, z: d.parameter("x", 1.0, (0.0, 2.0), "kg"), "bad.parameter 'x': the name is taken"),
        (lambda d, x, z: d.parameter("m", 1.0, (2.0, 0.0), "kg"), "range must be finite with low <= high"),
        (lambda d, x, z: d.kinetic_energy(x * d.velocities[0] ** 2), "must not depend on the coordinates"),
        (lambda d, x, z: d.kinetic_energy(d.velocities[0] ** 3), "kinetic_energy: must be a quadratic form"),
        (lambda d, x, z: d.potential_energy(d.velocities[0]), "potential_energy: may depend only on"),
        (lambda d, x, z: d.constraints(sp.Symbol("y") - x), "constraints[0]: may depend only on"),
        (lambda d, x, z: d.mass_matrix([[1, 2], [0, 1]]), "mass_matrix: must be symmetric"),
        (lambda d, x, z: d.applied_forces({"y": 1.0}), "applied_forces: 'y' is not a coordinate"),
        (lambda d, x, z: d.input_power(x), "input_power: declare the inputs first"),
        (
            lambda d, x, z: (d.inputs(F="N"), d.input_power(d.velocities[0] ** 2)),
            "input_power: must be bilinear",
        ),
        (lambda d, x, z: (d.inputs(F="N"), d.input_matrix([[1, 0]])), "input_matrix: must have shape (2, 1)"),
        (lambda d, x, z: (d.inputs(F="N"), d.controlled(x, z)), "controlled: needs 1 distinct coordinates"),
        (lambda d, x, z: (d.inputs(F="N"), d.controlled("w")), "controlled: 'w' is not a coordinate"),
        (lambda d, x, z: d.derived("not a name", x, "m"), "derived 'not a name': a name must be"),
        (lambda d, x, z: d.coordinates(y="m"), "coordinates: already declared"),
        (lambda d, x, z: d.potential_energy(sp.Symbol("x")), "['x'] are not the declaration's symbols"),
        (
            lambda d, x, z: d.parameter("prefix", 1.0, (0.0, 2.0), "-"),
            "parameter 'prefix': the name is taken",
        ),
    ],
)
def test_a_bad_declaration_is_refused_at_once_naming_the_field(step, message):
    with pytest.raises(ValueError) as err:
        _bad(step)
    assert message in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "what, message",
    [
        ("no mass", "bad: declare the kinetic_energy or the mass_matrix"),
        ("no outputs", "bad: declare the outputs"),
        ("bad gains", "bad.model_class: default_gains K_P must be 2 finite entries >= 0"),
        ("no gains", "bad.model_class: give default_gains (K_P, K_D), 2 entries each"),
        ("indefinite", "model: the mass matrix is not positive definite at m=1"),
    ],
)
def test_an_incomplete_declaration_is_refused_when_built(what, message, tmp_path):
    d = symbolic.Declaration("bad")
    x, z = d.coordinates(x="m", z="m")
    m = d.parameter("m", 1.0, (-1.0, 2.0), "kg")
    (F,) = d.inputs(F="N")
    d.input_power(F * d.velocities[0])
    if what != "no mass":
        d.mass_matrix(sp.diag(m, m - 1 if what == "indefinite" else m))
    if what != "no outputs":
        d.controlled(z)
    gains = {"bad gains": ((1.0,), (1.0, 1.0)), "no gains": None}.get(what, ((1.0, 1.0), (1.0, 1.0)))
    with pytest.raises(ValueError) as err:
        d.model_class(default_gains=gains, cache_dir=tmp_path)(m=1.0)
    assert message in str(err.value) and "\n" not in str(err.value)


# ---------------------------------------------------------------------------------- the cache file
def test_the_generated_file_is_reused_not_rewritten(tmp_path, monkeypatch):
    first = declare_crane().build(tmp_path)
    stat = os.stat(first.path)
    assert first.path.parent == tmp_path and first.key in first.path.name
    assert first.path.read_text().startswith(f"# ctc-gym generated kernels, key {first.key}\n")
    assert [p.name for p in tmp_path.iterdir() if p.suffix == ".py"] == [first.path.name]
    monkeypatch.setattr(symbolic, "_MODULES", {})  # as a second process: nothing imported yet
    monkeypatch.setattr(symbolic.Declaration, "source", None)  # and nothing may be generated
    second = declare_crane().build(tmp_path)
    assert second.path == first.path and second.key == first.key
    again = os.stat(second.path)
    assert (again.st_ino, again.st_mtime_ns, again.st_size) == (stat.st_ino, stat.st_mtime_ns, stat.st_size)
    assert second.module is not first.module


def test_a_file_without_its_key_is_regenerated(tmp_path):
    d = declare_crane()
    path = tmp_path / f"crane_declared_{d.key()}.py"
    path.write_text("half a file")
    gen = d.build(tmp_path)
    assert gen.path == path and path.read_text().startswith("# ctc-gym generated kernels")
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]  # no temporary file left


def test_the_key_is_the_declaration_not_the_object():
    assert declare_uav().key() == declare_uav().key()
    other = declare_cartpole()
    assert other.key() != declare_crane().key()
    assert declare_cartpole().source() == declare_cartpole().source()


# ---------------------------------------------------------------------------------- end to end
@pytest.fixture(scope="module")
def declared_ids(cartpole_class):
    system = System(
        name="cartpole_declared",
        stem="CartPoleDeclared",
        model=cartpole_class,
        title=CARTPOLE.title,
        description=CARTPOLE.description,
        outputs=CARTPOLE.outputs,
        derived=CARTPOLE.derived,
        friction=CARTPOLE.friction,
        param_units=cartpole_class.param_units,
        scene=CARTPOLE.scene,
    )
    ids = ctc_gym.register_system(system)
    yield ids
    REGISTRY.pop(system.name)
    for env_id in ids:
        gym.registry.pop(env_id, None)


#: Bound on the residual env's ``force_reference`` (the controller's force per unit action):
#: the controller's Newton solve amplifies round-off in φ, so changing the nominal rope length of
#: the hand-written model by one ulp (1 m -> 1 m + 2.2e-16) moves it by up to 1.2e-11 over these
#: 50 steps (measured); the declared kernels, which round φ differently, stay within that.
FORCE_REFERENCE_ATOL = 1e-10


@pytest.mark.parametrize("version", ["NatCoord-v1", "NatCoordResidual-v1"])
def test_an_env_on_the_declared_cartpole_steps_as_the_hand_written_one(declared_ids, version):
    assert f"CartPoleDeclared{version}" in declared_ids
    kwargs = {"model": {"m2": 1.2}, "friction": {"viscous": 0.3, "coulomb": 0.2, "smoothing": 0.01}}
    declared = gym.make(f"CartPoleDeclared{version}", **kwargs)
    hand = gym.make(f"CartPole{version}", **kwargs)
    force = hand.unwrapped.obs_slices.get("force_reference", slice(0, 0))
    rest = np.ones(hand.observation_space.shape, dtype=bool)
    rest[force] = False
    od, _ = declared.reset(seed=11)
    oh, _ = hand.reset(seed=11)
    _close("observation", od[rest], oh[rest])
    rng = np.random.default_rng(2)
    for _ in range(50):
        action = rng.uniform(-1, 1, declared.action_space.shape).astype(np.float32)
        od, rd, td, _, _ = declared.step(action)
        oh, rh, th, _, _ = hand.step(action)
        # the state relative to 1 m and 1 m/s where smaller (it starts at rest): the residual
        # env's force (see FORCE_REFERENCE_ATOL) moves the velocities by ~1e-14 m/s
        _close("plant q", declared.unwrapped._sim.q[0], hand.unwrapped._sim.q[0], floor=1.0)
        _close("plant qdot", declared.unwrapped._sim.v[0], hand.unwrapped._sim.v[0], floor=1.0)
        _close("observation", od[rest], oh[rest], floor=1.0)
        assert np.max(np.abs(od[force] - oh[force]), initial=0.0) <= FORCE_REFERENCE_ATOL
        assert abs(rd - rh) <= RTOL * max(1.0, abs(rh)) and td == th


def test_a_declared_general_servo_system_gets_its_servo_and_units():
    from ctc_gym.models.shaft import SYSTEM as SHAFT

    d = declare_shaft()
    model = d.model_class(bases=(ElasticShaftModel,), class_name="DeclaredShaft")
    assert model.controlled == () and model.servo_kernels.period == (2 * math.pi,)
    for attr in ("default_gains", "default_force_scale", "default_residual_fraction"):  # the base's
        assert getattr(model, attr) == getattr(ElasticShaftModel, attr)
    system = d.system(
        model,
        name="shaft_declared",
        stem="ShaftDeclared",
        title="t",
        description="d",
        outputs={"theta2": 0.01},
        derived=SHAFT.derived,
    )
    assert system.servo is model.servo_kernels and system.param_units == SHAFT.param_units
    assert system.outputs[0].unit == "rad" and system.outputs[0].scale == 0.01
    with pytest.raises(ValueError, match=r"^shaft_declared.system: outputs \['x9'\] are not outputs"):
        d.system(model, name="s", stem="S", title="t", description="d", outputs={"x9": 0.01})
    with pytest.raises(ValueError, match="model must be a class made by this declaration"):
        d.system(ElasticShaftModel, name="s", stem="S", title="t", description="d", outputs={})


def test_the_documented_example_runs(tmp_path, monkeypatch):
    text = (Path(__file__).resolve().parents[1] / "docs" / "symbolic.md").read_text()
    block = text.split("```python\n", 1)[1].split("```", 1)[0]
    monkeypatch.setenv(symbolic.CACHE_ENV, str(tmp_path))
    scope: dict = {}
    exec(compile(block, "docs/symbolic.md", "exec"), scope)
    model = scope["model"]
    hand = CartPoleModel(m2=1.3)
    np.testing.assert_array_equal(model.mass_matrix, hand.mass_matrix)
    assert model.generated.path.parent == tmp_path
    q = np.array([0.1, 0.4, -0.9])
    np.testing.assert_allclose(model.phi_q(q), hand.phi_q(q), rtol=RTOL)


_SECOND_PROCESS = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
from test_symbolic import declare_crane
gen = declare_crane().build(sys.argv[2])
q, v, p = np.ones(4), np.ones(4), np.ones(7)
gen.kernels.gen_force_jac(q, v, p, np.empty((4, 4)), np.empty((4, 4)))
gen.kernels.phi_q(q, p, np.empty((1, 4)))
stats = [gen.kernels.gen_force_jac.stats, gen.kernels.phi_q.stats]
hits, misses = (sum(len(getattr(s, k)) for s in stats) for k in ("cache_hits", "cache_misses"))
print(json.dumps({"hits": hits, "misses": misses}))
"""


def test_a_second_process_loads_the_kernels_from_numbas_cache(tmp_path):
    import json
    import subprocess
    import sys

    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    args = [sys.executable, "-c", _SECOND_PROCESS, str(Path(__file__).parent), str(tmp_path / "gen")]
    runs = [
        json.loads(subprocess.run(args, env=env, capture_output=True, text=True, check=True).stdout)
        for _ in "ab"
    ]
    assert runs[0] == {"hits": 0, "misses": 2}  # the first process compiles
    assert runs[1] == {"hits": 2, "misses": 0}  # the second loads both kernels from the cache


def test_a_system_without_constraints_is_generated(tmp_path):
    """Two carts and a spring (m = 0): the constraint kernels write nothing, Q is the spring's."""
    d = symbolic.Declaration("two_carts")
    x1, x2 = d.coordinates(x1="m", x2="m")
    v1, v2 = d.velocities
    m1 = d.parameter("m1", 1.0, MASS_RANGE, "kg")
    m2 = d.parameter("m2", 2.0, MASS_RANGE, "kg")
    k = d.parameter("k", 10.0, (0.0, 1e4), "N/m")
    (F,) = d.inputs(F="N")
    d.kinetic_energy((m1 * v1**2 + m2 * v2**2) / 2)
    d.potential_energy(k * (x2 - x1) ** 2 / 2)
    d.input_power(F * v1)
    d.controlled(x2)
    d.derived("stretch", x2 - x1, "m")
    model = d.model_class(default_gains=((8.0, 0.8), (20.0, 4.0)), cache_dir=tmp_path)()
    q = np.array([[0.1, 0.5], [0.0, -0.2]])
    assert model.m == 0 and model.phi(q).shape == (2, 0) and model.phi_q(q).shape == (2, 0, 2)
    np.testing.assert_allclose(
        model.gen_force(q, 0 * q), 10.0 * (q[:, 1:] - q[:, :1]) * [1.0, -1.0], rtol=RTOL
    )
    out = np.full((2, 2), np.nan)
    model.kernels.contraction(q[0], np.zeros(0), np.ones(1), model.params, out)  # −∂(H u)/∂q: H constant
    np.testing.assert_array_equal(out, np.zeros((2, 2)))
    np.testing.assert_array_equal(model.mass_matrix, np.diag([1.0, 2.0]))
    np.testing.assert_allclose(model.derived(q)["stretch"], q[:, 1] - q[:, 0], rtol=RTOL)


def test_a_base_class_whose_names_differ_is_refused(tmp_path):
    """A hand-written base reads its parameters by position: a declaration in another order would
    give its reference the wrong values."""
    d = declare_crane()
    with pytest.raises(
        ValueError, match=r"^crane_declared.model_class: bases CartPoleModel.coordinate_names is"
    ):
        d.model_class(default_gains=CraneHoistModel.default_gains, bases=(CartPoleModel,), cache_dir=tmp_path)


def test_the_generated_text_does_not_depend_on_the_hash_seed():
    """Keys and sources are the same in every process (SymPy's ordering is by structure, not by
    Python's randomised string hashes)."""
    import subprocess
    import sys

    code = (
        "import hashlib, sys; sys.path.insert(0, sys.argv[1]); import test_symbolic as T; "
        "decls = [f() for f in (T.declare_cartpole, T.declare_uav, T.declare_shaft)]; "
        "print(hashlib.sha256(''.join(d.key() + d.source() for d in decls).encode()).hexdigest())"
    )
    digests = {
        subprocess.run(
            [sys.executable, "-c", code, str(Path(__file__).parent)],
            env=dict(os.environ, PYTHONHASHSEED=seed),
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        for seed in ("1", "2")
    }
    assert len(digests) == 1


def test_the_declared_cartpoles_vector_env_steps_as_the_hand_written_one(declared_ids):
    declared, hand = (
        gym.make_vec(f"{stem}NatCoordResidual-v1", num_envs=3, vectorization_mode="vector_entry_point")
        for stem in ("CartPoleDeclared", "CartPole")
    )
    rest = np.ones(hand.single_observation_space.shape, dtype=bool)
    rest[gym.make("CartPoleNatCoordResidual-v1").unwrapped.obs_slices["force_reference"]] = False
    od, _ = declared.reset(seed=3)
    oh, _ = hand.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(30):
        action = rng.uniform(-1, 1, (3, 1)).astype(np.float32)
        od, rd, _, _, _ = declared.step(action)
        oh, rh, _, _, _ = hand.step(action)
        _close("observation", od[:, rest], oh[:, rest], floor=1.0)
        assert np.max(np.abs(od[:, ~rest] - oh[:, ~rest])) <= FORCE_REFERENCE_ATOL
        _close("reward", rd, rh, floor=1.0)


@pytest.mark.expensive  # compiles the general-servo controller for the declared shaft (~100 s CPU)
def test_an_env_on_the_declared_shaft_steps_as_the_hand_written_one():
    from ctc_gym.models.shaft import SYSTEM as SHAFT

    d = declare_shaft()
    model = d.model_class(bases=(ElasticShaftModel,), class_name="DeclaredShaft")
    task = {k: getattr(SHAFT, k) for k in ("title", "description", "outputs", "derived", "servo_level")}
    system = d.system(model, name="shaft_declared", stem="ShaftDeclared", **task)
    ids = ctc_gym.register_system(system)
    try:
        declared = gym.make("ShaftDeclaredNatCoordResidual-v1")
        hand = gym.make("ElasticShaftNatCoordResidual-v1")
        _close("observation", declared.reset(seed=5)[0], hand.reset(seed=5)[0], floor=1.0)
        rng = np.random.default_rng(1)
        for _ in range(50):
            action = rng.uniform(-1, 1, (1,)).astype(np.float32)
            od, rd, td, _, _ = declared.step(action)
            oh, rh, th, _, _ = hand.step(action)
            _close("observation", od, oh, floor=1.0)  # measured: within 1.1e-16
            assert abs(rd - rh) <= RTOL * max(1.0, abs(rh)) and td == th
    finally:
        REGISTRY.pop(system.name)
        for env_id in ids:
            gym.registry.pop(env_id, None)


def test_processes_building_at_once_share_one_complete_file(tmp_path):
    import subprocess
    import sys

    code = (
        "import os, sys; sys.path.insert(0, sys.argv[1]); from test_symbolic import declare_uav; "
        "gen = declare_uav().build(sys.argv[2]); print(gen.path, os.stat(gen.path).st_ino)"
    )
    args = [sys.executable, "-c", code, str(Path(__file__).parent), str(tmp_path)]
    procs = [subprocess.Popen(args, stdout=subprocess.PIPE, text=True) for _ in range(4)]
    outputs = {p.communicate(timeout=300)[0] for p in procs}
    assert all(p.returncode == 0 for p in procs)
    assert len(outputs) == 1  # one path, one inode: nobody replaced another's file
    files = [p.name for p in tmp_path.iterdir() if p.name != "__pycache__"]
    assert files == [Path(outputs.pop().split()[0]).name]  # and no temporary file left
