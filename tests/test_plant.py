import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ctc_gym.models import CartPoleModel
from ctc_gym.plant import Plant


def _minimal_rhs(model, force):
    """Eqs. (26)-(27) in minimal coordinates y = [x1, psi, x1dot, psidot], written independently."""
    m1, m2, L, g = model.m1, model.m2, model.L, model.g

    def rhs(_t, y):
        x1, psi, v1, w = y
        c, s = np.cos(psi), np.sin(psi)
        A = np.array([[m1 + m2, L * m2 * c], [c, L]])
        b = np.array([force + L * m2 * s * w * w, -g * s])
        a1, aw = np.linalg.solve(A, b)
        return [v1, w, a1, aw]

    return rhs


def test_plant_matches_minimal_coordinate_integration():
    """Same piecewise-constant force, 15 s: the Baumgarte DAE agrees with eqs. (26)-(27)."""
    model = CartPoleModel(m1=1.0, m2=1.0, L=1.0)
    h = 0.01
    plant = Plant(model, h=h)
    psi0, w0, x10, v10 = 0.05, -0.1, 0.0, 0.2
    q0, qd0 = model.state_from_minimal(np.array(x10), np.array(psi0), np.array(v10), np.array(w0))
    plant.reset(q0, qd0)
    y = np.array([x10, psi0, v10, w0])
    steps = 1500
    t_k = np.arange(steps) * h
    forces = 0.4 * np.sin(0.9 * t_k) + 0.2 * np.sign(np.sin(2.3 * t_k))
    worst = 0.0
    for k in range(steps):
        sol = solve_ivp(_minimal_rhs(model, forces[k]), (0.0, h), y, method="DOP853", rtol=1e-12, atol=1e-13)
        y = sol.y[:, -1]
        plant.step(forces[k])
        x2_min = y[0] + model.L * np.sin(y[1])
        worst = max(worst, abs(plant.q[1] - x2_min), abs(plant.q[0] - y[0]))
    assert worst <= 1e-7
    pos, vel = plant.constraint_residuals()
    assert pos < 1e-10 and vel < 1e-9


def test_initial_state_is_projected_onto_constraints(model):
    plant = Plant(model)
    iters = plant.reset(np.array([0.0, 0.3, -0.8]), np.array([0.1, 0.5, 0.2]))
    assert iters > 0
    pos, vel = plant.constraint_residuals()
    assert pos < 1e-13 and vel < 1e-13
    assert abs(np.hypot(plant.q[1] - plant.q[0], plant.q[2]) - model.L) < 1e-13


def test_saturation_clips_and_flags(model):
    plant = Plant(model, force_limit=0.5)
    plant.reset(np.array([0.0, 0.0, -1.0]), np.zeros(3))
    applied, sat = plant.step(2.0)
    assert applied[0] == 0.5 and sat
    applied, sat = plant.step(-0.2)
    assert applied[0] == -0.2 and not sat


def test_acceleration_satisfies_the_kkt_system(model, rng):
    plant = Plant(model, alpha=5.0, beta=5.0)
    q, v = model.state_from_minimal(np.array(0.1), np.array(0.2), np.array(0.3), np.array(0.4))
    qdd, lam = plant.acceleration(q, v, np.array([0.7]))
    M = model.mass_matrix
    Jq = model.phi_q(q)
    Q = model.gen_force(q, v) + model.input_matrix(q) @ np.array([0.7])
    assert np.allclose(M @ qdd + Jq.T @ lam, Q, atol=1e-12)
    rhs = -model.gamma(q, v) - 2 * 5.0 * Jq @ v - 25.0 * model.phi(q)
    assert np.allclose(Jq @ qdd, rhs, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"h": 0}, "controller.h"),
        ({"force_limit": 0.0}, "plant.force_limit"),
        ({"force_limit": -1}, "plant.force_limit"),
        ({"alpha": -1}, "plant.alpha"),
        ({"substeps": 0}, "plant.substeps"),
    ],
)
def test_bad_plant_arguments_raise(model, kwargs, field):
    with pytest.raises(ValueError, match=field):
        Plant(model, **kwargs)


def test_non_finite_initial_state_raises(model):
    with pytest.raises(ValueError, match="finite"):
        Plant(model).reset(np.array([np.nan, 0, -1.0]), np.zeros(3))
