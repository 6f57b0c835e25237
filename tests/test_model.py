import numpy as np
import pytest

from ctc_gym.models import CartPoleModel


def _fd_jac(f, x, eps=1e-6):
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = eps
        cols.append((f(x + e) - f(x - e)) / (2 * eps))
    return np.stack(cols, axis=-1)


@pytest.fixture
def friction_model():
    return CartPoleModel(m1=1.2, m2=0.8, L=1.3, viscous=0.5, coulomb=0.05, coulomb_smoothing=0.05)


def test_phi_q_is_gradient_of_phi(friction_model, rng):
    m = friction_model
    for _ in range(5):
        q = rng.normal(size=3)
        fd = _fd_jac(lambda x: m.phi(x), q)
        assert np.allclose(m.phi_q(q), fd, atol=1e-8)


def test_gamma_is_time_derivative_of_phi_q_times_qdot(friction_model, rng):
    m = friction_model
    q, v = rng.normal(size=3), rng.normal(size=3)
    dt = 1e-6
    dphiq = (m.phi_q(q + dt * v) - m.phi_q(q - dt * v)) / (2 * dt)
    assert np.allclose(m.gamma(q, v), dphiq @ v, atol=1e-8)


def test_contraction_is_derivative_of_phi_q_t_lambda(friction_model, rng):
    m = friction_model
    q, lam, u = rng.normal(size=3), rng.normal(size=1), rng.normal(size=1)
    f = lambda x: m.phi_q(x).T @ lam - m.input_matrix(x) @ u  # noqa: E731
    assert np.allclose(m.contraction(q, lam, u), _fd_jac(f, q), atol=1e-8)


def test_gen_force_jacobians(friction_model, rng):
    m = friction_model
    q, v = rng.normal(size=3), np.array([0.03, -0.2, 0.1])
    dq = np.empty((3, 3))
    dv = np.empty((3, 3))
    m.kernels.gen_force_jac(q, v, m.params, dq, dv)
    assert np.allclose(dq, _fd_jac(lambda x: m.gen_force(x, v), q), atol=1e-7)
    assert np.allclose(dv, _fd_jac(lambda x: m.gen_force(q, x), v), atol=1e-6)


def test_accessors_broadcast_over_batch(model, rng):
    q = rng.normal(size=(4, 2, 3))
    assert model.phi(q).shape == (4, 2, 1)
    assert model.phi_q(q).shape == (4, 2, 1, 3)
    assert np.allclose(model.phi(q)[1, 0], model.phi(q[1, 0]))
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        model.phi(np.zeros(2))


def test_minimal_coordinates_round_trip(model):
    q, qd = model.state_from_minimal(np.array(0.2), np.array(0.1), np.array(0.3), np.array(-0.4))
    assert abs(model.phi(q)[0]) < 1e-15
    assert abs(model.phi_q(q) @ qd)[0] < 1e-15
    assert model.psi(q) == pytest.approx(0.1)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"m1": 0.0}, "model.m1"),
        ({"m2": -1}, "model.m2"),
        ({"L": float("inf")}, "model.L"),
        ({"g": "9.81"}, "model.g"),
        ({"viscous": -0.1}, "model.viscous"),
    ],
)
def test_bad_parameters_raise_naming_field(kwargs, field):
    with pytest.raises(ValueError, match=field):
        CartPoleModel(**kwargs)
