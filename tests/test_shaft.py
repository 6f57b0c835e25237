"""The elastic shaft (motor, torsional spring, rotor): kernels, servo constraint, plant, flat reference."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ctc_gym.models.shaft import (
    DEFAULT_H,
    DEFAULT_PEAK_TORQUE,
    DEFAULT_TORQUE_LIMIT,
    ElasticShaftModel,
)
from ctc_gym.plant import Plant
from ctc_gym.trajectory import ArctanTrajectory

EPS = 1e-6  # central-difference step


def _fd(f, x, eps=EPS):
    """Central-difference Jacobian of f at x: (*f.shape, x.size)."""
    cols = [(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(x.size)]
    return np.stack(cols, axis=-1)


def _quarter_turn(steepness=2.0, duration=12.0):
    return ArctanTrajectory.from_dict(
        {
            "x0": 0.0,
            "duration": duration,
            "moves": [{"distance": math.pi / 2, "steepness": steepness, "center": 6.0}],
        }
    )


@pytest.fixture(scope="module")
def shaft():
    return ElasticShaftModel()


@pytest.fixture(scope="module")
def default_traj(shaft):
    return shaft.trajectory_from_dict({})


# ------------------------------------------------------------------ kernels
def test_model_derivatives_match_finite_differences(rng):
    m = ElasticShaftModel(J1=0.02, J2=0.05, k=3.0, c=0.07, r=0.7)
    p = m.params
    q, v = rng.normal(size=4), rng.normal(size=4)  # the formulas hold off the circles too
    assert np.allclose(m.phi_q(q), _fd(m.phi, q), atol=1e-8)
    dphiq = (m.phi_q(q + EPS * v) - m.phi_q(q - EPS * v)) / (2 * EPS)
    assert np.allclose(m.gamma(q, v), dphiq @ v, atol=1e-8)
    lam, u = np.array([1.7, -0.4]), np.array([0.9])
    f = lambda x: m.phi_q(x).T @ lam - m.input_matrix(x) @ u  # noqa: E731
    assert np.allclose(m.contraction(q, lam, u), _fd(f, q), atol=1e-7)
    assert np.any(np.abs(_fd(lambda x: m.input_matrix(x) @ u, q)) > 0.1)  # H(q) u does depend on q
    dq, dv = np.empty((4, 4)), np.empty((4, 4))
    m.kernels.gen_force_jac(q, v, p, dq, dv)
    assert np.allclose(dq, _fd(lambda x: m.gen_force(x, v), q), atol=1e-7)
    assert np.allclose(dv, _fd(lambda x: m.gen_force(q, x), v), atol=1e-7)
    assert np.max(np.abs(dv)) > 0.01  # the damper is in it


def test_forces_do_the_virtual_work_of_the_torques(rng):
    """On the circles: Hᵀδq = δθ1, Qᵀδq = (k sin Δθ + c Δθ̇)(δθ1 − δθ2), and the kinetic energy
    ½ q̇ᵀMq̇ is ½ Σ J_i ω_i² — the signs of the model, checked in angles."""
    J1, J2, k, c, r = 0.02, 0.05, 3.0, 0.07, 0.7
    m = ElasticShaftModel(J1=J1, J2=J2, k=k, c=c, r=r)
    th1, th2, w1, w2 = rng.normal(size=4)
    q, qd = m.state_from_minimal(th1, th2, w1, w2)
    dq1 = np.array([-q[1], q[0], 0, 0])  # ∂q/∂θ1
    dq2 = np.array([0, 0, -q[3], q[2]])  # ∂q/∂θ2
    H, Q = m.input_matrix(q)[:, 0], m.gen_force(q, qd)
    assert H @ dq1 == pytest.approx(1.0, abs=1e-14) and H @ dq2 == 0.0
    torque = k * math.sin(th2 - th1) + c * (w2 - w1)
    assert Q @ dq1 == pytest.approx(torque, abs=1e-13)
    assert Q @ dq2 == pytest.approx(-torque, abs=1e-13)
    assert 0.5 * qd @ m.mass_matrix @ qd == pytest.approx(0.5 * (J1 * w1**2 + J2 * w2**2), rel=1e-13)
    assert np.allclose(m.phi(q), 0.0, atol=1e-15) and np.allclose(m.phi_q(q) @ qd, 0.0, atol=1e-15)


def test_derived_kernel_and_output_give_the_angles(rng):
    m = ElasticShaftModel(r=0.3)
    th1, th2 = rng.uniform(-3.1, 3.1, size=2)
    q, _ = m.state_from_minimal(th1, th2, 0.0, 0.0)
    out = np.empty(3)
    m.kernels.derived(q, m.params, out)
    twist = math.remainder(th2 - th1, 2 * math.pi)
    assert np.allclose(out, [th1, th2, twist], atol=1e-14)
    d = m.derived(q)
    assert np.allclose([d["theta1"], d["theta2"], d["twist"]], out, atol=1e-15)
    assert m.output(q) == pytest.approx([th2], abs=1e-14)
    assert m.derived_names == ("theta1", "theta2", "twist") and len(m.derived_units) == 3


def test_servo_kernels_match_finite_differences(shaft, rng):
    """φ_s, its Jacobian and its time-derivative terms along an arbitrary smooth q(t), θ2ᵈ(t)."""
    k = shaft.servo_kernels
    p = shaft.params
    a, b = rng.normal(size=4), rng.normal(size=4)

    def q_of(t):  # any smooth curve in R⁴ (the servo formulas do not need the circles)
        return np.array([np.sin(a[i] * t + b[i]) + a[i] * t for i in range(4)])

    def ref_of(t):  # θ2ᵈ and its first two derivatives
        return np.array([0.3 + 0.8 * t + 0.5 * t * t, 0.8 + t, 1.0])

    def phi(t):
        out = np.empty(1)
        k.phi(q_of(t), ref_of(t), p, out)
        return out

    t0, dt = 0.37, 1e-4
    q = q_of(t0)
    qd = (q_of(t0 + dt) - q_of(t0 - dt)) / (2 * dt)
    qdd = (q_of(t0 + dt) - 2 * q + q_of(t0 - dt)) / dt**2
    ref = ref_of(t0)
    jac, jt, dtj = np.empty((1, 4)), np.empty(1), np.empty((1, 4))
    k.jac(q, ref, p, jac)
    k.dt(q, ref, p, jt)
    k.dt_jac(q, ref, p, dtj)
    dd = np.empty(1)
    k.ddt(q, qd, ref, p, dd)
    phidot = (phi(t0 + dt) - phi(t0 - dt)) / (2 * dt)
    phiddot = (phi(t0 + dt) - 2 * phi(t0) + phi(t0 - dt)) / dt**2
    assert jac @ qd + jt == pytest.approx(phidot, abs=1e-7)
    assert jac @ qdd + dd == pytest.approx(phiddot, abs=1e-5)

    def at(fn, x, v=None):  # a servo kernel's (1,) output at q = x (and q̇ = v)
        out = np.empty(1)
        fn(x, ref, p, out) if v is None else fn(x, v, ref, p, out)
        return out

    assert np.allclose(jac, _fd(lambda x: at(k.phi, x), q), atol=1e-8)
    assert np.allclose(dtj, _fd(lambda x: at(k.dt, x), q), atol=1e-8)
    ddq, ddv = np.empty((1, 4)), np.empty((1, 4))
    k.ddt_jac(q, qd, ref, p, ddq, ddv)
    assert np.allclose(ddq, _fd(lambda x: at(k.ddt, x, qd), q), atol=1e-7)
    assert np.allclose(ddv, _fd(lambda v: at(k.ddt, q, v), qd), atol=1e-7)
    # the branch: r cos(θ2 − θ2ᵈ) > 0 at the target, < 0 half a turn away
    qa, _ = shaft.state_from_minimal(0.0, 1.2, 0.0, 0.0)
    qb, _ = shaft.state_from_minimal(0.0, 1.2 + math.pi, 0.0, 0.0)
    target = np.array([1.2, 0.0, 0.0])
    assert k.branch(qa, target, p) == pytest.approx(1.0) and k.branch(qb, target, p) == pytest.approx(-1.0)


# ------------------------------------------------------------------ plant
def _minimal_rhs(J1, J2, k, c, tau):
    """Motor and rotor in their angles y = [θ1, θ2, ω1, ω2], written from the free-body diagrams
    (independent of the natural-coordinate kernels): the shaft's torque on the rotor is
    −k sin(θ2 − θ1) − c (ω2 − ω1), and its opposite on the motor."""

    def rhs(_t, y):
        th1, th2, w1, w2 = y
        shaft_on_rotor = -k * math.sin(th2 - th1) - c * (w2 - w1)
        return [w1, w2, (tau - shaft_on_rotor) / J1, shaft_on_rotor / J2]

    return rhs


def _wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@pytest.mark.parametrize("damped", [False, True], ids=["reference_torque", "damped_arbitrary_torque"])
def test_plant_matches_minimal_coordinate_integration(shaft, default_traj, damped):
    """The Baumgarte DAE (h = 0.01 s, torque held per step) against solve_ivp in (θ1, θ2).

    Measured: 4e-9 rad on the reference torque, 1.8e-8 rad damped (twist up to 0.018 rad). The
    difference is the plant's RK4 error on the 16 rad/s torsional mode, so it grows with the
    mode's amplitude (9e-8 rad at 0.065 rad of twist)."""
    h = DEFAULT_H
    if damped:
        m = ElasticShaftModel(c=0.02, r=0.5)
        steps = 600
        tk = np.arange(steps) * h
        taus = 0.03 * np.sin(1.3 * tk) + 0.01 * np.sign(np.sin(4.1 * tk))
        y = np.array([0.2, 0.21, 0.1, 0.15])  # twisted and spinning at the start
    else:
        m = shaft
        t = default_traj.time_grid(h)
        ref = m.analytical_reference(default_traj, t)
        taus = ref.force[:-1]
        th1, th2 = ref.derived["theta1"], ref.derived["theta2"]
        y = np.array([th1.value[0], th2.value[0], th1.rate[0], th2.rate[0]])
    J1, J2, k, c = (m.param(n) for n in ("J1", "J2", "k", "c"))
    plant = Plant(m, h=h)
    plant.reset(*m.state_from_minimal(*y))
    worst = 0.0
    for tau in taus:
        y = solve_ivp(
            _minimal_rhs(J1, J2, k, c, tau), (0.0, h), y, method="DOP853", rtol=1e-12, atol=1e-13
        ).y[:, -1]
        plant.step(tau)
        d = m.derived(plant.q)
        worst = max(worst, abs(_wrap(d["theta1"] - y[0])), abs(_wrap(d["theta2"] - y[1])))
    assert worst <= 1e-7
    pos, vel = plant.constraint_residuals()
    assert pos < 1e-10 and vel < 1e-9


def _replay(model, traj, h, at_midpoints):
    """Feed the reference torque open loop (held per step, sampled at the step starts or at the
    midpoints) from the reference's initial state; return max |θ2 − θ2ᵈ| [rad] over the task."""
    t = traj.time_grid(h)
    ref = model.analytical_reference(traj, t)
    taus = model.analytical_reference(traj, t[:-1] + h / 2).force if at_midpoints else ref.force[:-1]
    plant = Plant(model, h=h)
    plant.reset(ref.q[0], ref.qdot[0])
    worst = 0.0
    for i, tau in enumerate(taus):
        plant.step(tau)
        worst = max(worst, abs(model.output(plant.q)[0] - ref.derived["theta2"].value[i + 1]))
    return worst, float(np.max(np.abs(ref.derived["theta2"].rate)))


def test_reference_replayed_open_loop_stays_on_target(shaft, default_traj):
    """Open loop, the torque sampled at the step starts lags the exact one by h/2 on average, so
    θ2 trails the target by ≈ (h/2) θ̇2ᵈ (4.9 mrad at h = 0.01 s), halving with h; sampled at the
    midpoints the hold is second-order accurate (5.4e-6 rad at h = 0.01 s, / 4 at h / 2)."""
    e_start, rate = _replay(shaft, default_traj, 0.01, False)
    e_start2, _ = _replay(shaft, default_traj, 0.005, False)
    assert 0.9 <= e_start / (0.005 * rate) <= 1.1
    assert e_start < 6e-3
    assert 1.8 <= e_start / e_start2 <= 2.2
    e_mid, _ = _replay(shaft, default_traj, 0.01, True)
    e_mid2, _ = _replay(shaft, default_traj, 0.005, True)
    assert e_mid < 1e-5
    assert 3.2 <= e_mid / e_mid2 <= 4.8


# ------------------------------------------------------------------ the flat reference
def test_reference_satisfies_the_model(shaft, default_traj):
    t = np.arange(0.0, 12.0 + 5e-4, 1e-3)
    ref = shaft.analytical_reference(default_traj, t)
    assert ref.residual <= 1e-12
    assert ref.force.shape == t.shape and ref.lam.shape == (t.size, 2) and ref.q.shape == (t.size, 4)
    th1, th2, tw = (ref.derived[n] for n in ("theta1", "theta2", "twist"))
    J1, J2, k = (shaft.param(n) for n in ("J1", "J2", "k"))
    # the rotor's and the motor's equations in angles, and the rim reactions
    assert np.max(np.abs(J2 * th2.accel + k * np.sin(tw.value))) <= 1e-14
    assert np.max(np.abs(J1 * th1.accel - ref.force - k * np.sin(tw.value))) <= 1e-14
    lam = np.stack([J1 * th1.rate**2 + k * np.cos(tw.value), J2 * th2.rate**2 + k * np.cos(tw.value)], axis=1)
    assert np.allclose(ref.lam, lam, atol=1e-13)
    # θ1's rate and acceleration are its exact derivatives; the twist is θ2 − θ1
    assert np.allclose(np.gradient(th1.value, t)[2:-2], th1.rate[2:-2], atol=2e-6)
    assert np.allclose(np.gradient(th1.rate, t)[2:-2], th1.accel[2:-2], atol=2e-5)
    for a, b in zip(tw, (th2.value - th1.value, th2.rate - th1.rate, th2.accel - th1.accel)):
        assert np.allclose(a, b, atol=1e-15)
    # q̇, q̈ are the derivatives of q; the derived kernel reads the angles back
    assert np.allclose(np.gradient(ref.q, t, axis=0)[2:-2], ref.qdot[2:-2], atol=2e-6)
    assert np.allclose(np.gradient(ref.qdot, t, axis=0)[2:-2], ref.qddot[2:-2], atol=2e-5)
    d = shaft.derived(ref.q)
    assert np.allclose(d["theta1"], th1.value) and np.allclose(d["twist"], tw.value)
    # the servo constraint and its derivatives vanish on the reference, on its branch
    sk, p = shaft.servo_kernels, shaft.params
    worst = 0.0
    for i in range(0, t.size, 50):
        r_i = np.array([th2.value[i], th2.rate[i], th2.accel[i]])
        ph, jac, jt, dd = np.empty(1), np.empty((1, 4)), np.empty(1), np.empty(1)
        sk.phi(ref.q[i], r_i, p, ph)
        sk.jac(ref.q[i], r_i, p, jac)
        sk.dt(ref.q[i], r_i, p, jt)
        sk.ddt(ref.q[i], ref.qdot[i], r_i, p, dd)
        worst = max(worst, abs(ph[0]), abs(jac[0] @ ref.qdot[i] + jt[0]), abs(jac[0] @ ref.qddot[i] + dd[0]))
        assert sk.branch(ref.q[i], r_i, p) > 0.0
    assert worst <= 1e-14


def test_relative_degree_four_for_small_twist(shaft):
    """τ ≈ (J1 + J2) θ̈2ᵈ + J1 J2 θ2ᵈ⁽⁴⁾ / k; the error (from asin's cubic term) falls like the
    6th power of the move's steepness (measured 1.6e-5 at the default 2 1/s, / 67 per halving)."""
    J1, J2, k = (shaft.param(n) for n in ("J1", "J2", "k"))
    t = np.arange(0.0, 12.0 + 5e-3, 1e-2)
    errs = []
    for steepness in (2.0, 1.0, 0.5):
        traj = _quarter_turn(steepness)
        ref = shaft.analytical_reference(traj, t)
        d = traj(t, 4)
        linear = (J1 + J2) * d[2] + J1 * J2 / k * d[4]
        errs.append(np.max(np.abs(ref.force - linear)) / np.max(np.abs(ref.force)))
    assert errs[0] < 5e-5
    assert errs[0] / errs[1] > 30 and errs[1] / errs[2] > 30
    # and the 4th-derivative term matters: the rigid-body law alone is off by far more
    ref = shaft.analytical_reference(_quarter_turn(2.0), t)
    rigid = (J1 + J2) * _quarter_turn(2.0)(t, 2)[2]
    assert np.max(np.abs(ref.force - rigid)) / np.max(np.abs(ref.force)) > 100 * errs[0]


def test_reference_does_not_depend_on_the_radius(default_traj):
    t = np.linspace(0.0, 12.0, 301)
    a = ElasticShaftModel(r=1.0).analytical_reference(default_traj, t)
    b = ElasticShaftModel(r=0.2).analytical_reference(default_traj, t)
    assert np.allclose(a.force, b.force, rtol=1e-12, atol=1e-16)
    for name in ("theta1", "theta2", "twist"):
        assert np.allclose(a.derived[name].value, b.derived[name].value, atol=1e-15)
    assert np.allclose(0.2 * a.q, b.q, atol=1e-15)
    assert np.allclose(a.lam, 0.04 * b.lam, rtol=1e-12)  # λ r² is the same reaction


def test_default_task_numbers(shaft, default_traj):
    t = default_traj.time_grid(1e-3)
    ref = shaft.analytical_reference(default_traj, t)
    peak = float(np.max(np.abs(ref.force)))
    assert peak == pytest.approx(DEFAULT_PEAK_TORQUE, rel=2e-3)
    assert 0.45 <= DEFAULT_TORQUE_LIMIT / peak <= 0.55
    assert default_traj.duration == 12.0 and default_traj.total_distance == pytest.approx(math.pi / 2)
    assert default_traj.time_grid(DEFAULT_H).size == 1201
    assert np.max(np.abs(ref.derived["twist"].value)) < 0.05  # a small twist: ~1.1 degrees
    assert shaft.mode_frequency == pytest.approx(math.sqrt(2.0 * (100.0 + 100.0 / 3.0)))


def test_reference_refusals(shaft, default_traj):
    t = default_traj.time_grid(0.01)
    with pytest.raises(ValueError, match=r"model\.c"):
        ElasticShaftModel(c=0.01).analytical_reference(default_traj, t)
    with pytest.raises(ValueError, match="twist of 90 degrees"):
        ElasticShaftModel(k=0.01).analytical_reference(default_traj, t)  # J2 θ̈2ᵈ / k = 3.9
    with pytest.raises(ValueError, match="twist of 90 degrees"):  # a move too fast for the shaft
        shaft.analytical_reference(_quarter_turn(steepness=16.0), t)
    with pytest.raises(ValueError, match="ArctanTrajectory"):
        shaft.analytical_reference(lambda t, order=0: t, t)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"J1": -1.0}, "model.J1"),
        ({"J1": 0.0}, "model.J1"),
        ({"J2": float("nan")}, "model.J2"),
        ({"k": 0.0}, "model.k"),
        ({"k": float("inf")}, "model.k"),
        ({"c": -0.1}, "model.c"),
        ({"r": 0.0}, "model.r"),
        ({"J2": "heavy"}, "model.J2"),
    ],
)
def test_invalid_parameters_raise(kwargs, field):
    with pytest.raises(ValueError, match=field.replace(".", r"\.")):
        ElasticShaftModel(**kwargs)


def test_prefix_and_replace():
    with pytest.raises(ValueError, match=r"plant\.k must be in \[0\.001, 1e\+06\]"):
        ElasticShaftModel(k=-2.0, prefix="plant")
    m = ElasticShaftModel().replace(c=0.05)
    assert m.param("c") == 0.05 and m.param("J1") == 0.01
    with pytest.raises(ValueError, match="unknown elastic-shaft parameter"):
        m.replace(mass=1.0)


def test_closed_loop_tracking_error_shrinks_linearly_with_h():
    """The general-servo controller (velocity+acceleration level) on the default quarter turn:
    the rotor angle's largest error halves with the control period."""
    from ctc_gym.plant import Plant
    from ctc_gym.servo import GeneralServoController, angle_servo

    model = ElasticShaftModel()
    traj = model.trajectory_from_dict({})
    worst = []
    for h in (0.02, 0.01, 0.005):
        t = traj.time_grid(h)
        ref = model.analytical_reference(traj, t)
        des = traj(t, 2).reshape(3, 1, -1)
        ctrl = GeneralServoController(
            model, angle_servo(-1, -1, 2, 3), h=h, servo_level="velocity+acceleration"
        )
        plant = Plant(model, h=h)
        plant.reset(ref.q[0], ref.qdot[0])
        ctrl.reset(plant.q, plant.qdot, des[:, :, 0])
        err = 0.0
        for k in range(t.size - 1):
            plant.step(ctrl.step(plant.q, plant.qdot, des[:, :, k]))
            assert ctrl.converged
            err = max(err, abs(float(model.output(plant.q)[0]) - des[0, 0, k + 1]))
        worst.append(err)
    assert worst[1] < 3e-3  # 2.64 mrad at h = 10 ms
    for coarse, fine in zip(worst, worst[1:]):
        assert 1.7 < coarse / fine < 2.3, worst
