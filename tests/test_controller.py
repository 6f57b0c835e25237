import numpy as np
import pytest

from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models import CartPoleModel


def _point(rng):
    q = np.array([0.1, 0.12, -0.99]) + 0.01 * rng.normal(size=3)
    v = 0.1 * rng.normal(size=3)
    z = np.array([0.1, -0.99, 0.2, 0.01, 0.3, 9.8]) + 0.05 * rng.normal(size=6)
    qu_prev = z[:2] - 0.01 * z[2:4]
    yu_prev = z[2:4] + 0.01 * rng.normal(size=2)
    desired = np.array([0.12, 0.2, 0.05])
    return z, qu_prev, yu_prev, desired, q, v


@pytest.mark.parametrize("friction", [False, True])
def test_full_jacobian_eq21_matches_finite_differences(rng, friction):
    model = CartPoleModel(viscous=0.4, coulomb=0.05, coulomb_smoothing=0.1) if friction else CartPoleModel()
    ctrl = ComputedTorqueController(model, h=0.01)
    for _ in range(5):
        z, qu_prev, yu_prev, desired, q, v = _point(rng)
        J = ctrl.full_jacobian(z, qu_prev, yu_prev, desired, q, v)
        fd = np.empty_like(J)
        for i in range(z.size):
            e = np.zeros_like(z)
            e[i] = 1e-6 * max(1.0, abs(z[i]))
            fp = ctrl.full_residual(z + e, qu_prev, yu_prev, desired, q, v)
            fm = ctrl.full_residual(z - e, qu_prev, yu_prev, desired, q, v)
            fd[:, i] = (fp - fm) / (2 * e[i])
        assert np.allclose(J, fd, rtol=1e-7, atol=1e-8), np.max(np.abs(J - fd))
        # Block structure of eq. (21): first block row [I, -hI, 0, 0], last row [Φ_q S_u, 0, 0, 0].
        assert np.allclose(J[:2], np.hstack([np.eye(2), -0.01 * np.eye(2), np.zeros((2, 2))]))
        assert np.allclose(J[5, 2:], 0.0)


def test_step_solves_the_full_system_eq20(model):
    """The reduced Newton iteration returns a root of the printed system (16)-(19)."""
    ctrl = ComputedTorqueController(model, h=0.01)
    q = np.array([0.0, 0.0, -1.0])
    v = np.zeros(3)
    ctrl.reset(q, v)
    desired = np.array([0.001, 0.01, 0.05])
    for k in range(5):
        qu_prev, yu_prev = ctrl.memory
        ctrl.step(q, v, desired * (k + 1))
        z = ctrl.unknowns()
        F = ctrl.full_residual(z, qu_prev, yu_prev, desired * (k + 1), q, v)
        assert np.max(np.abs(F)) <= 1e-9
        assert ctrl.converged and not ctrl.svd_used
        assert 1.0 < ctrl.condition < 1e9


def test_newton_not_converged_is_flagged_and_finite(model):
    ctrl = ComputedTorqueController(model, h=0.01, max_iterations=1, tol_residual=1e-14)
    q = np.array([0.0, 0.0, -1.0])
    ctrl.reset(q, np.zeros(3))
    u = ctrl.step(q, np.zeros(3), np.array([0.3, 1.0, 5.0]))
    assert not ctrl.converged
    assert np.all(np.isfinite(u)) and np.all(np.isfinite(ctrl.q_des))


def test_step_before_reset_and_bad_desired_raise(model):
    ctrl = ComputedTorqueController(model)
    with pytest.raises(RuntimeError, match="reset"):
        ctrl.step(np.zeros(3), np.zeros(3), np.zeros(3))
    ctrl.reset(np.array([0, 0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match="desired"):
        ctrl.step(np.array([0, 0, -1.0]), np.zeros(3), np.array([np.nan, 0, 0]))


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"Kp": [1.0, 2.0]}, "controller.Kp"),
        ({"Kd": np.ones((2, 2))}, "controller.Kd"),
        ({"h": 0.0}, "controller.h"),
        ({"h": -0.01}, "controller.h"),
        ({"max_iterations": 0}, "controller.max_iterations"),
        ({"Kp": [1.0, np.inf, 1.0]}, "controller.Kp"),
    ],
)
def test_bad_controller_arguments_raise(model, kwargs, field):
    with pytest.raises(ValueError, match=field):
        ComputedTorqueController(model, **kwargs)


def test_reset_puts_the_memory_on_the_models_constraint(model):
    """A measurement off the model's constraint (a plant with a 10 % longer rope) starts the
    desired state on it: φ(qᵈ) = 0 and Φ_q yᵈ = 0 at t_0, with x2ᵈ, ẋ2ᵈ as asked."""
    h = 0.01
    ctrl = ComputedTorqueController(model, h=h)
    psi, L_plant = 0.1, 1.1
    q = np.array([0.2, 0.2 + L_plant * np.sin(psi), -L_plant * np.cos(psi)])
    v = np.array([0.3, 0.3 + 0.5 * L_plant * np.cos(psi), 0.5 * L_plant * np.sin(psi)])
    desired = np.array([q[1] + 0.01, v[1], 0.0])
    ctrl.reset(q, v, desired)
    yu = ctrl.memory[1]
    qu = ctrl.memory[0] + h * yu  # the desired state at t_0
    qd = np.array([qu[0], desired[0], qu[1]])
    yd = np.array([yu[0], desired[1], yu[1]])
    assert abs(0.5 * ((qd[1] - qd[0]) ** 2 + qd[2] ** 2 - model.L**2)) <= 1e-9
    assert abs(np.array([qd[0] - qd[1], qd[1] - qd[0], qd[2]]) @ yd) <= 1e-9
    # A payload hanging at rest on the longer rope, asked to stay: the first force is the small
    # PD pull towards the measurement, not the kilonewtons of a desired state jumping 10 cm.
    q = np.array([0.2, 0.2, -L_plant])
    ctrl.reset(q, np.zeros(3), np.array([0.2, 0.0, 0.0]))
    u = ctrl.step(q, np.zeros(3), np.array([0.2, 0.0, 0.0]))
    assert ctrl.converged and abs(u[0]) < 1e-6


def test_reset_keeps_a_consistent_measurement_as_it_is(model):
    h = 0.01
    ctrl = ComputedTorqueController(model, h=h)
    psi, w = 0.1, 0.5
    q = np.array([0.2, 0.2 + np.sin(psi), -np.cos(psi)])
    v = np.array([0.3, 0.3 + np.cos(psi) * w, np.sin(psi) * w])
    ctrl.reset(q, v, np.array([q[1], v[1], 0.0]))
    assert np.array_equal(ctrl.memory[0], q[[0, 2]] - h * v[[0, 2]])
    assert np.array_equal(ctrl.memory[1], v[[0, 2]])
    ctrl.reset(q, v)  # desired None: the measured controlled coordinates
    assert np.array_equal(ctrl.memory[0], q[[0, 2]] - h * v[[0, 2]])
    with pytest.raises(ValueError, match="finite"):
        ctrl.reset(q, v, np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(RuntimeError, match="reset"):  # a refused reset leaves no usable memory
        ctrl.step(q, v, np.array([q[1], v[1], 0.0]))
