"""The hoisting crane through the same controller, plant and reproduce code."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ctc_gym.config import Config
from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models import CraneHoistModel
from ctc_gym.plant import Plant
from ctc_gym.reproduce import CONFIG_DIR, simulate


@pytest.fixture(scope="module")
def crane_config():
    return Config.from_yaml(CONFIG_DIR / "crane_hoist.yaml")


@pytest.fixture(scope="module")
def crane_run(crane_config):
    return simulate(crane_config)


def test_model_derivatives_match_finite_differences(rng):
    m = CraneHoistModel(viscous=0.3, coulomb=0.05, coulomb_smoothing=0.1)
    q, v = np.array([0.1, 0.3, -1.2, 1.25]), rng.normal(size=4)
    eps = 1e-6
    fd = np.stack([(m.phi(q + eps * e) - m.phi(q - eps * e)) / (2 * eps) for e in np.eye(4)], axis=-1)
    assert np.allclose(m.phi_q(q), fd, atol=1e-8)
    dphiq = (m.phi_q(q + eps * v) - m.phi_q(q - eps * v)) / (2 * eps)
    assert np.allclose(m.gamma(q, v), dphiq @ v, atol=1e-8)
    lam, u = np.array([7.0]), np.array([0.3, -9.0])
    f = lambda x: m.phi_q(x).T @ lam - m.input_matrix(x) @ u  # noqa: E731
    fd = np.stack([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(4)], axis=-1)
    assert np.allclose(m.contraction(q, lam, u), fd, atol=1e-7)


def test_jacobian_eq21_matches_finite_differences(rng):
    m = CraneHoistModel(viscous=0.3)
    ctrl = ComputedTorqueController(m, Kp=[8, 0.8, 0.8, 8], Kd=[20, 4, 4, 20], h=0.01)
    assert m.num_unknowns == 7  # 2n - l + m
    z = np.array([0.1, 1.25, 0.05, -0.02, 0.3, -9.5, 7.8]) + 0.01 * rng.normal(size=7)
    args = (
        z[:2] - 0.01 * z[2:4],
        z[2:4],
        np.array([[0.3, -1.2], [0.1, 0.05], [0.2, 0.1]]),
        np.array([0.1, 0.31, -1.19, 1.24]),
        0.1 * rng.normal(size=4),
    )
    J = ctrl.full_jacobian(z, *args)
    fd = np.empty_like(J)
    for i in range(7):
        e = np.zeros(7)
        e[i] = 1e-6 * max(1.0, abs(z[i]))
        fd[:, i] = (ctrl.full_residual(z + e, *args) - ctrl.full_residual(z - e, *args)) / (2 * e[i])
    assert np.allclose(J, fd, rtol=1e-7, atol=1e-8)


def _minimal_rhs(m, u):
    """Crane in minimal coordinates (x1, θ, ℓ), from the embedding Jacobian; independent of the
    DAE code: x2 = x1 + ℓ sin θ, z2 = −ℓ cos θ."""
    M = m.mass_matrix
    m2, g = m.param("m2"), m.param("g")

    def rhs(_t, y):
        x1, th, ell, v1, w, vl = y
        s, c = np.sin(th), np.cos(th)
        J = np.array([[1, 0, 0], [1, ell * c, s], [0, ell * s, -c], [0, 0, 1.0]])
        Jd_qd = np.array([0, -ell * s * w * w + 2 * vl * c * w, ell * c * w * w + 2 * vl * s * w, 0])
        force = np.array([u[0], 0.0, -m2 * g, u[1]])
        acc = np.linalg.solve(J.T @ M @ J, J.T @ (force - M @ Jd_qd))
        return [v1, w, vl, *acc]

    return rhs


def test_plant_matches_minimal_coordinate_integration():
    m = CraneHoistModel()
    h = 0.01
    plant = Plant(m, h=h)
    x1, th, ell, v1, w, vl = 0.0, 0.05, 1.2, 0.1, -0.1, 0.05
    q0 = np.array([x1, x1 + ell * np.sin(th), -ell * np.cos(th), ell])
    qd0 = np.array(
        [v1, v1 + vl * np.sin(th) + ell * np.cos(th) * w, -vl * np.cos(th) + ell * np.sin(th) * w, vl]
    )
    plant.reset(q0, qd0)
    y = np.array([x1, th, ell, v1, w, vl])
    worst = 0.0
    for k in range(1500):
        u = np.array([0.3 * np.sin(0.8 * k * h), -9.81 + 0.5 * np.cos(0.5 * k * h)])
        y = solve_ivp(_minimal_rhs(m, u), (0, h), y, method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        plant.step(u)
        q = plant.q
        worst = max(
            worst, abs(q[1] - (y[0] + y[2] * np.sin(y[1]))), abs(q[2] + y[2] * np.cos(y[1])), abs(q[3] - y[2])
        )
    assert worst <= 1e-7


def test_flat_reference_satisfies_equations_of_motion(crane_config):
    m = crane_config.build_model()
    dt = 1e-3
    t = np.arange(0, 15 + dt / 2, dt)
    ref = m.analytical_reference(crane_config.trajectory, t)
    assert ref.residual <= 1e-9
    d2 = lambda y: (-y[4:] + 16 * y[3:-1] - 30 * y[2:-2] + 16 * y[1:-3] - y[:-4]) / (12 * dt**2)  # noqa: E731
    qdd = np.stack([d2(ref.q[:, j]) for j in range(4)], axis=1)
    q = ref.q[2:-2]
    lam = ref.lam[2:-2]
    u = ref.force[2:-2]
    lhs = qdd * np.diag(m.mass_matrix) + m.phi_q(q)[:, 0, :] * lam[:, None]
    rhs = np.stack(
        [u[:, 0], np.zeros(len(q)), -m.param("m2") * m.param("g") * np.ones(len(q)), u[:, 1]], axis=1
    )
    assert np.max(np.abs(lhs - rhs)) <= 1e-5
    assert np.max(np.abs(m.phi(ref.q))) <= 1e-12


def test_reproduce_crane_tracks_and_matches_flat_forces(crane_run):
    m = crane_run.metrics
    assert m["max_abs_x2_error_m"] <= 1.5e-3 and m["max_abs_z2_error_m"] <= 1.5e-3
    assert m["max_abs_F1_minus_F1an_N"] <= 0.01 and m["max_abs_F2_minus_F2an_N"] <= 0.01
    assert m["newton_nonconverged_steps"] == 0 and m["reference_residual"] <= 1e-9
    for col in ("F1an", "F2an", "F1_cmd", "F2_cmd", "lan", "ld", "l", "thetaan", "x1an", "z2d"):
        assert col in crane_run.columns


def test_crane_errors_shrink_linearly_with_h(crane_config):
    errs = {}
    for h in (0.01, 0.005):
        data = crane_config.to_dict()
        data["controller"]["h"] = h
        run = simulate(Config.from_dict(data))
        c = run.columns
        late = c["t"] >= 0.5  # the first step carries an h-independent start-up error (~3 mN)
        errs[h] = dict(
            run.metrics,
            F1=np.max(np.abs(c["F1_cmd"] - c["F1an"])[late]),
            F2=np.max(np.abs(c["F2_cmd"] - c["F2an"])[late]),
            l=np.max(np.abs(c["ld"] - c["lan"])),
        )
    for key in ("max_abs_x2_error_m", "max_abs_z2_error_m", "F1", "F2", "l"):
        assert 1.7 <= errs[0.01][key] / errs[0.005][key] <= 2.3, key


def test_crane_refuses_impossible_paths():
    bad = {
        "system": "crane_hoist",
        "model": {},
        "controller": {"Kp": [8, 0.8, 0.8, 8], "Kd": [20, 4, 4, 20]},
        "trajectory": {
            "duration": 15,
            "x2": {"x0": 0, "moves": [{"distance": 1.0}]},
            "z2": {"x0": -0.3, "moves": [{"distance": 0.1}]},
        },
    }
    with pytest.raises(ValueError, match="rope length"):
        Config.from_dict(bad)
    bad["trajectory"]["z2"] = {"x0": -1.5}
    bad["model"] = {"mass": 2}
    with pytest.raises(ValueError, match="mass"):
        Config.from_dict(bad)


def test_reference_rope_angle_derivatives_are_exact():
    """The crane's reference gives θ, θ̇, θ̈ in closed form: they match finite differences of θ."""
    from ctc_gym.models.crane import CraneHoistModel

    model = CraneHoistModel()
    traj = model.trajectory_from_dict({})
    t = np.arange(0.0, 15.0, 1e-3)
    theta = model.analytical_reference(traj, t).derived["theta"]
    assert np.allclose(np.gradient(theta.value, t)[2:-2], theta.rate[2:-2], atol=1e-6)
    assert np.allclose(np.gradient(theta.rate, t)[2:-2], theta.accel[2:-2], atol=1e-5)
    assert np.allclose(theta.value, model.derived(model.analytical_reference(traj, t).q)["theta"])
