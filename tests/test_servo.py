"""General servo constraints h(q) = p(t): derivatives, the Newton system, and the closed loop
against the closed-form controller on the cart-pole and the crane."""

from __future__ import annotations

import numpy as np
import pytest

from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models import CartPoleModel, CraneHoistModel
from ctc_gym.plant import Plant
from ctc_gym.servo import (
    LEVELS,
    GeneralServoController,
    angle_servo,
    coordinate_servo,
    servo_controller_kernels,
)

POSITION, VEL_ACC = "position", "velocity+acceleration"
#: The cart-pole's rope angle ψ = atan2(x2 − x1, −z2) as a servo output (not a coordinate).
ROPE_ANGLE = (2, 0, -1, 1)
#: Saturation: the paper's 0.3554 N (49 % of the reference's peak); for the crane 49 % of the
#: reference's peak cart force and a winch force just below its peak (10.07 N).
LIMITS = {"cartpole": 0.3554, "crane": [0.254, 10.0]}
#: The position-level mode starts with a transient of a few steps (see test_position_level_...).
STARTUP = 0.5  # [s]


def _model(name):
    return CartPoleModel() if name == "cartpole" else CraneHoistModel()


def _fd_jacobian(f, x, rel=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = rel * max(1.0, abs(x[i]))
        cols.append((f(x + e) - f(x - e)) / (2 * e[i]))
    return np.stack(cols, axis=-1)


# ---------------------------------------------------------------------------- servo kernels
@pytest.mark.parametrize("which", ["coordinate", "angle"])
def test_servo_kernels_match_finite_differences(rng, which):
    """H_q = ∂h/∂q, γ_s = (d/dt H_q) q̇ and ∂γ_s/∂(q, q̇) of the two factories, by central
    differences (γ_s along the path q + s q̇)."""
    servo = coordinate_servo((1, 2)) if which == "coordinate" else angle_servo(*ROPE_ANGLE)
    l = 2 if which == "coordinate" else 1  # noqa: E741
    p = CartPoleModel().params
    n = 3

    def out(q):
        o = np.empty(l)
        servo.output(np.ascontiguousarray(q), p, o)
        return o

    def jac(q):
        o = np.empty((l, n))
        servo.output_jac(np.ascontiguousarray(q), p, o)
        return o

    def gamma(q, v):
        o = np.empty(l)
        servo.output_gamma(np.ascontiguousarray(q), np.ascontiguousarray(v), p, o)
        return o

    for _ in range(4):
        q = np.array([0.1, 0.4, -0.9]) + 0.1 * rng.normal(size=3)
        v = rng.normal(size=3)
        assert np.allclose(jac(q), _fd_jacobian(out, q), atol=1e-8)
        eps = 1e-5
        dh = (jac(q + eps * v) - jac(q - eps * v)) / (2 * eps)
        assert np.allclose(gamma(q, v), dh @ v, atol=1e-7)
        dq, dv = np.empty((l, n)), np.empty((l, n))
        servo.output_gamma_jac(q, v, p, dq, dv)
        assert np.allclose(dq, _fd_jacobian(lambda x, v=v: gamma(x, v), q), atol=1e-6)
        assert np.allclose(dv, _fd_jacobian(lambda x, q=q: gamma(q, x), v), atol=1e-6)
    if which == "coordinate":
        q = rng.normal(size=3)
        assert np.array_equal(out(q), q[[1, 2]]) and np.array_equal(jac(q), np.eye(3)[[1, 2]])
    else:
        q = np.array([0.2, 0.2 + np.sin(0.3), -np.cos(0.3)])
        assert np.isclose(out(q)[0], 0.3) and servo.period == (2 * np.pi,)


def test_servo_factories_refuse_bad_indices():
    with pytest.raises(ValueError, match="distinct"):
        coordinate_servo((1, 1))
    with pytest.raises(ValueError, match="distinct"):
        angle_servo(0, 1, 0, 2)
    assert coordinate_servo((1,)) is coordinate_servo([1])  # compiled once per index set


# ---------------------------------------------------------------------------- the Newton system
def _point(rng, model, nw):
    n, l, m = model.n, model.l, model.m  # noqa: E741
    if model.n == 3:
        q = np.array([0.1, 0.12, -0.99])
        lam = [9.8]
    else:
        q = np.array([0.1, 0.31, -1.19, 1.24])
        lam = [7.8]
    q = q + 0.01 * rng.normal(size=n)
    v = 0.1 * rng.normal(size=n)
    w = np.concatenate(
        [0.1 * rng.normal(size=n), 0.3 + rng.normal(size=l), lam, 1e-3 * rng.normal(size=nw - n - l - m)]
    )
    q_prev = q + 0.01 * rng.normal(size=n)
    y_prev = v + 0.01 * rng.normal(size=n)
    desired = np.stack([q_prev[list(model.controlled)], rng.normal(size=l), rng.normal(size=l)])
    return w, q_prev, y_prev, desired, q, v


@pytest.mark.parametrize(
    "name, servo",
    [("cartpole", "coordinate"), ("cartpole", "angle"), ("crane", "coordinate")],
)
@pytest.mark.parametrize("level", [POSITION, VEL_ACC])
def test_jacobians_match_finite_differences(rng, name, servo, level):
    """The analytic Jacobians of the reduced (Newton) and the full system, with friction so that
    ∂Q/∂q̇ is not zero, and with the nonlinear rope-angle output (the γ_s terms)."""
    model = (CartPoleModel if name == "cartpole" else CraneHoistModel)(
        viscous=0.4, coulomb=0.05, coulomb_smoothing=0.1
    )
    ctrl = GeneralServoController(
        model, servo=angle_servo(*ROPE_ANGLE) if servo == "angle" else None, servo_level=level
    )
    n, l, m = model.n, model.l, model.m  # noqa: E741
    nw = n + l + m + 2 * l * LEVELS[level]
    assert ctrl.num_unknowns == n + nw
    for _ in range(3):
        w, *args = _point(rng, model, nw)
        if servo == "angle":
            args[2] = np.array([[0.05], [0.1], [0.2]])
        J = ctrl.reduced_jacobian(w, *args)
        fd = _fd_jacobian(lambda x, a=args: ctrl.reduced_residual(x, *a), w)
        assert np.allclose(J, fd, rtol=1e-7, atol=1e-8), np.max(np.abs(J - fd))
        z = np.concatenate([args[0] + 0.01 * w[:n], w])
        J = ctrl.full_jacobian(z, *args)
        fd = _fd_jacobian(lambda x, a=args: ctrl.full_residual(x, *a), z)
        assert np.allclose(J, fd, rtol=1e-7, atol=1e-8), np.max(np.abs(J - fd))
        # kinematic block rows [I, −hI, 0, ...] and the reduced residual is the full one on them
        assert np.array_equal(J[:n, :n], np.eye(n)) and np.allclose(J[:n, n : 2 * n], -ctrl.h * np.eye(n))
        zr = np.concatenate([args[0] + ctrl.h * w[:n], w])
        if level == VEL_ACC:
            zr[:n] += ctrl.output_jacobian(args[0]).T @ w[n + l + m : n + 2 * l + m]
        F = ctrl.full_residual(zr, *args)
        assert np.allclose(F[:n], 0.0, atol=1e-15)
        assert np.allclose(F[n:], ctrl.reduced_residual(w, *args), rtol=0, atol=1e-14)


@pytest.mark.parametrize("level", [POSITION, VEL_ACC])
def test_step_solves_the_full_system(model, level):
    """Each step returns a root of the printed system, with h(q) = p (and, at velocity and
    acceleration level, H_q y = ṗ) at the desired state."""
    ctrl = GeneralServoController(model, h=0.01, servo_level=level)
    q = np.array([0.0, 0.0, -1.0])
    v = np.zeros(3)
    ctrl.reset(q, v)
    desired = np.array([0.001, 0.01, 0.05])
    for k in range(5):
        q_prev, y_prev = ctrl.memory
        ctrl.step(q, v, desired * (k + 1))
        F = ctrl.full_residual(ctrl.unknowns(), q_prev, y_prev, desired * (k + 1), q, v)
        assert np.max(np.abs(F)) <= 1e-9
        assert ctrl.converged and not ctrl.svd_used and 1.0 < ctrl.condition < 1e12
        assert abs(ctrl.q_des[1] - desired[0] * (k + 1)) <= 1e-12
        if level == VEL_ACC:
            assert abs(ctrl.qdot_des[1] - desired[1] * (k + 1)) <= 1e-12
        assert np.allclose(ctrl.memory[0], ctrl.q_des) and np.allclose(ctrl.memory[1], ctrl.qdot_des)


@pytest.mark.parametrize("level", [POSITION, VEL_ACC])
def test_newton_not_converged_is_flagged_and_finite(model, level):
    ctrl = GeneralServoController(model, h=0.01, max_iterations=1, tol_residual=1e-14, servo_level=level)
    q = np.array([0.0, 0.0, -1.0])
    ctrl.reset(q, np.zeros(3))
    u = ctrl.step(q, np.zeros(3), np.array([0.3, 1.0, 5.0]))
    assert not ctrl.converged and ctrl.iterations == 1
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(ctrl.q_des)) and np.all(np.isfinite(ctrl.lam))
    assert np.isfinite(ctrl.residual) and ctrl.residual > 1e-14
    # with room to iterate, the same step converges
    ctrl = GeneralServoController(model, h=0.01, servo_level=level)
    ctrl.reset(q, np.zeros(3))
    ctrl.step(q, np.zeros(3), np.array([0.3, 1.0, 5.0]))
    assert ctrl.converged and ctrl.residual <= 1e-9


def test_bad_arguments_raise(model):
    with pytest.raises(ValueError, match="servo_level"):
        GeneralServoController(model, servo_level="acceleration")
    with pytest.raises(ValueError, match="controller.Kp"):
        GeneralServoController(model, Kp=[1.0, 2.0])
    ctrl = GeneralServoController(model)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(np.zeros(3), np.zeros(3), np.zeros(3))
    ctrl.reset(np.array([0, 0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        ctrl.step(np.array([0, 0, -1.0]), np.zeros(3), np.array([np.nan, 0, 0]))
    with pytest.raises(ValueError, match="desired"):
        ctrl.step(np.array([0, 0, -1.0]), np.zeros(3), np.zeros((3, 2)))
    with pytest.raises(ValueError, match="period"):
        servo_controller_kernels(model.kernels, coordinate_servo((1,))._replace(period=(-1.0,)), 3, 1, 1)


@pytest.mark.parametrize("level", [POSITION, VEL_ACC])
def test_reset_projects_onto_constraints_and_output(model, level):
    """A measurement off the model's rope (10 % longer) and off the desired output starts the
    desired state on φ = 0, h = p, Φ_q y = 0, H_q y = ṗ, with the closed form's memory."""
    h = 0.01
    psi, L_plant = 0.1, 1.1
    q = np.array([0.2, 0.2 + L_plant * np.sin(psi), -L_plant * np.cos(psi)])
    v = np.array([0.3, 0.3 + 0.5 * L_plant * np.cos(psi), 0.5 * L_plant * np.sin(psi)])
    desired = np.array([q[1], v[1] + 0.05, 0.0])
    ctrl = GeneralServoController(model, h=h, servo_level=level)
    ctrl.reset(q, v, desired)
    q_prev, y_prev = ctrl.memory
    qd, yd = q_prev + h * y_prev, y_prev
    assert abs(model.phi(qd)[0]) <= 1e-9 and abs(model.phi_q(qd)[0] @ yd) <= 1e-9
    assert abs(qd[1] - desired[0]) <= 1e-9 and abs(yd[1] - desired[1]) <= 1e-9
    cf = ComputedTorqueController(model, h=h)
    cf.reset(q, v, desired)
    assert np.allclose(q_prev[[0, 2]], cf.memory[0], atol=1e-9)
    assert np.allclose(y_prev[[0, 2]], cf.memory[1], atol=1e-9)
    with pytest.raises(ValueError, match="finite"):
        ctrl.reset(q, v, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(q, v, desired)


# ---------------------------------------------------------------------------- closed loop
def _run(model, make_ctrl, h, limit):
    """The paper's task (the model's default trajectory) in closed loop with the plant, started
    on the analytical reference: commanded u (N, l) and tracking error of h(q) (N, l) [m]."""
    traj = model.trajectory_from_dict({})
    t = traj.time_grid(h)
    des = traj(t, 2)
    des = des.reshape(3, 1, -1) if des.ndim == 2 else des
    ref = model.analytical_reference(traj, t)
    plant = Plant(model, h=h, force_limit=limit)
    plant.reset(ref.q[0], ref.qdot[0])
    ctrl = make_ctrl(h)
    ctrl.reset(plant.q, plant.qdot, des[:, :, 0])
    u = np.empty((t.size, model.l))
    err = np.empty((t.size, model.l))
    converged = np.empty(t.size, dtype=bool)
    for k in range(t.size):
        q = plant.q
        err[k] = q[list(model.controlled)] - des[0, :, k]
        u[k] = ctrl.step(q, plant.qdot, des[:, :, k])
        converged[k] = ctrl.converged
        if k < t.size - 1:
            plant.step(u[k])
    return t, u, err, converged


def _pair(name, h, limit, level):
    model = _model(name)
    kp, kd = model.default_gains
    t, u0, e0, c0 = _run(model, lambda hh: ComputedTorqueController(model, Kp=kp, Kd=kd, h=hh), h, limit)
    t, u1, e1, c1 = _run(model, lambda hh: GeneralServoController(model, h=hh, servo_level=level), h, limit)
    return t, u1 - u0, e1 - e0, c0, c1


@pytest.mark.parametrize("name", ["cartpole", "crane"])
@pytest.mark.parametrize("saturated", [False, True])
def test_velocity_acceleration_level_equals_closed_form(name, saturated):
    """With h(q) = S_cᵀq, the velocity+acceleration variant is the closed-form system: the whole
    closed-loop run agrees to Newton tolerance."""
    limit = LIMITS[name] if saturated else None
    t, du, de, c0, c1 = _pair(name, 0.01, limit, VEL_ACC)
    assert c0.all() and c1.all()
    assert np.max(np.abs(du)) < 1e-7  # [N]
    assert np.max(np.abs(de)) < 1e-9  # [m]


@pytest.mark.parametrize("name", ["cartpole", "crane"])
@pytest.mark.parametrize("saturated", [False, True])
def test_position_level_differs_from_closed_form_at_order_h(name, saturated):
    """The position-level mode takes the output's velocity and acceleration from backward
    differences: its force and tracking error differ from the closed form's by O(h). The
    differences are real (not round-off) and shrink at least linearly with h.

    The force is compared after a start-up of ``STARTUP`` s: the position-level system is a
    higher-index DAE (the cart-pole's x2 has relative degree 4 at the vertical), and from a memory
    consistent only at position and velocity level its first few steps carry a force transient
    that grows as h shrinks (measured ~1, 3.6, 13 N at h = 20, 10, 5 ms on the cart-pole, gone
    after ~5 steps); the tracking error is compared over the whole run."""
    limit = LIMITS[name] if saturated else None
    du, de = {}, {}
    for h in (0.02, 0.01, 0.005):
        t, d_u, d_e, c0, c1 = _pair(name, h, limit, POSITION)
        late = t >= STARTUP
        assert c0.all() and c1[late].mean() > 0.99
        du[h] = np.max(np.abs(d_u[late]))
        de[h] = np.max(np.abs(d_e))
    assert du[0.01] > 1e-3 and de[0.01] > 1e-4  # [N], [m]: an O(h) difference, not round-off
    for a, b in ((0.02, 0.01), (0.01, 0.005)):
        assert du[a] / du[b] >= 1.8, (du, de)
        assert de[a] / de[b] >= 1.8, (du, de)


@pytest.mark.parametrize("level", [POSITION, VEL_ACC])
def test_rope_angle_output_tracks_in_closed_loop(model, level):
    """A servo output that is not a coordinate: the cart force makes the rope angle ψ follow
    p(t) = 2π + A(1 − cos ωt) (the 2π tests the angle wrap). Errors are O(h)."""
    errs = {}
    for h in (0.01, 0.005):
        t = np.arange(int(round(3.0 / h)) + 1) * h
        A, om = 0.05, 2.0  # [rad], [rad/s]
        pd = np.stack(
            [2 * np.pi + A * (1 - np.cos(om * t)), A * om * np.sin(om * t), A * om**2 * np.cos(om * t)]
        )
        ctrl = GeneralServoController(model, servo=angle_servo(*ROPE_ANGLE), h=h, servo_level=level)
        plant = Plant(model, h=h)
        plant.reset(np.array([0.0, 0.0, -1.0]), np.zeros(3))
        ctrl.reset(plant.q, plant.qdot, pd[:, 0])
        err = np.empty(t.size)
        for k in range(t.size):
            err[k] = model.psi(plant.q) - (pd[0, k] - 2 * np.pi)
            plant.step(ctrl.step(plant.q, plant.qdot, pd[:, k]))
            assert ctrl.converged
            assert abs(ctrl.output(ctrl.q_des)[0] - (pd[0, k] - 2 * np.pi)) <= 1e-9
        errs[h] = np.max(np.abs(err))
    assert errs[0.01] < 1e-3  # [rad], against a 0.1 rad swing
    assert 1.8 <= errs[0.01] / errs[0.005] <= 2.2
