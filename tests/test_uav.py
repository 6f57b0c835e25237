"""The planar quadrotor (UAV) model: its kernels against theory, the plant against an independent
minimal-coordinate integration, the flat reference, open-loop replay and closed-loop tracking."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models.uav import (
    CLIMB_AND_MOVE,
    LATERAL_MOVE,
    THRUST_RANGE,
    UAV_KERNELS,
    PlanarQuadrotorModel,
    task,
)
from ctc_gym.plant import Plant


@pytest.fixture(scope="module")
def uav() -> PlanarQuadrotorModel:
    return PlanarQuadrotorModel()


@pytest.fixture(scope="module")
def lateral():
    return task("lateral_move")


def _random_minimal(rng, size):
    """Random minimal states [xG, zG, θ, ẋG, żG, θ̇] (size, 6)."""
    y = rng.normal(size=(size, 6))
    y[:, 2] = rng.uniform(-np.pi, np.pi, size)
    y[:, 5] *= 5.0
    return y


def _pose_points(y, d):
    """Rotor points A (at the −arm end) and B from a pose [xG, zG, θ], written independently of
    the model: B = G + d (cos θ, sin θ), A = G − d (cos θ, sin θ)."""
    G = np.array(y[:2])
    r = d * np.array([np.cos(y[2]), np.sin(y[2])])
    return G - r, G + r


def _fd(f, x, eps=1e-6):
    """Central finite-difference Jacobian of f at x, shape f(x).shape + (len(x),)."""
    return np.stack([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(len(x))], axis=-1)


# ------------------------------------------------------------------ the model


def test_mass_matrix_is_the_kinetic_energy(uav, rng):
    mass, J = uav.param("m"), uav.param("J")
    y = _random_minimal(rng, 50)
    q, qd = uav.state_from_minimal(y)
    assert np.max(np.abs(uav.phi(q))) <= 1e-15
    assert np.max(np.abs(np.einsum("kij,kj->ki", uav.phi_q(q), qd))) <= 1e-15  # tangent velocities
    # independent: B's velocity from the pose map by finite differences of B(G, θ) along the motion
    eps = 1e-7
    for k in range(len(y)):
        _, Bp = _pose_points(y[k, :3] + eps * y[k, 3:], uav.param("d"))
        _, Bm = _pose_points(y[k, :3] - eps * y[k, 3:], uav.param("d"))
        assert np.allclose((Bp - Bm) / (2 * eps), qd[k, 2:], rtol=1e-7, atol=1e-8)
    kinetic = 0.5 * np.einsum("ki,ij,kj->k", qd, uav.mass_matrix, qd)
    expected = 0.5 * mass * (y[:, 3] ** 2 + y[:, 4] ** 2) + 0.5 * J * y[:, 5] ** 2
    assert np.allclose(kinetic, expected, rtol=1e-12, atol=0)
    assert np.all(np.linalg.eigvalsh(uav.mass_matrix) > 0)


def test_kernel_jacobians_match_finite_differences(uav, rng):
    for _ in range(5):
        q = rng.normal(size=4) * 0.05 + np.array([0.3, 1.0, 0.33, 1.02])  # off the constraint too
        v = rng.normal(size=4)
        lam, u = rng.normal(size=1), rng.uniform(0.0, 0.3, size=2)
        assert np.allclose(uav.phi_q(q), _fd(uav.phi, q), rtol=1e-7, atol=1e-10)
        dphiq = (uav.phi_q(q + 1e-6 * v) - uav.phi_q(q - 1e-6 * v)) / 2e-6
        assert np.allclose(uav.gamma(q, v), dphiq @ v, rtol=1e-7, atol=1e-10)

        def f(x, lam=lam, u=u):
            return uav.phi_q(x)[0] * lam[0] - uav.input_matrix(x) @ u

        contraction = uav.contraction(q, lam, u)
        assert np.allclose(contraction, _fd(f, q), rtol=1e-7, atol=1e-8)
        # the input term is really there: without −∂(H u)/∂q the contraction would be λ Φ_qq only
        assert np.max(np.abs(contraction - uav.contraction(q, lam, np.zeros(2)))) > 1.0
        dq, dv = np.empty((4, 4)), np.empty((4, 4))
        UAV_KERNELS.gen_force_jac(q, v, uav.params, dq, dv)
        assert np.allclose(dq, _fd(lambda x, v=v: uav.gen_force(x, v), q), atol=1e-10)
        assert np.allclose(dv, _fd(lambda x, q=q: uav.gen_force(q, x), v), atol=1e-10)
        out = np.empty(1)
        UAV_KERNELS.derived(q, uav.params, out)
        assert out[0] == pytest.approx(uav.derived(q)["theta"], abs=1e-15)


def test_input_matrix_is_the_thrusts_virtual_work(uav, rng):
    """H(q)ᵀδq · u equals T1 n·δA + T2 n·δB for admissible δq, with A, B and n = (−sin θ, cos θ)
    taken from the pose (G, θ), not from the model."""
    d = uav.param("d")
    for y in _random_minimal(rng, 20):
        pose, dpose = y[:3], rng.normal(size=3)
        q, _ = uav.state_from_minimal(y)
        eps = 1e-7
        Ap, Bp = _pose_points(pose + eps * dpose, d)
        Am, Bm = _pose_points(pose - eps * dpose, d)
        dA, dB = (Ap - Am) / (2 * eps), (Bp - Bm) / (2 * eps)
        dq = np.concatenate([dpose[:2], dB])  # tangent to the constraint
        assert abs(uav.phi_q(q)[0] @ dq) <= 1e-8
        n = np.array([-np.sin(pose[2]), np.cos(pose[2])])
        u = rng.uniform(0.0, THRUST_RANGE[1], size=2)
        work = u[0] * n @ dA + u[1] * n @ dB
        assert (uav.input_matrix(q) @ u) @ dq == pytest.approx(work, rel=1e-7, abs=1e-12)
        # the same as resultant force on G and moment d (T2 − T1) about it
        assert work == pytest.approx((u[0] + u[1]) * n @ dpose[:2] + d * (u[1] - u[0]) * dpose[2], rel=1e-7)
    # sign convention: level, B to the right of G, positive thrusts push up
    level = np.array([0.0, 1.0, d, 1.0])
    assert np.allclose(uav.input_matrix(level) @ np.array([1.0, 1.0]), [0, 2, 0, 0])
    assert uav.derived(np.array([0.0, 0.0, 0.0, d]))["theta"] == pytest.approx(np.pi / 2)


def test_controller_jacobian_eq21_matches_finite_differences(uav, rng):
    """The controller's analytic eq. (21) Jacobian, which uses the contraction with ∂(H u)/∂q."""
    Kp, Kd = uav.default_gains
    ctrl = ComputedTorqueController(uav, Kp=Kp, Kd=Kd, h=0.01)
    assert uav.num_unknowns == 7
    d = uav.param("d")
    th = 0.2
    z = np.array([0.3 + d * np.cos(th), 1.0 + d * np.sin(th), 0.05, -0.02, 0.12, 0.15, 0.01])
    z += 1e-3 * rng.normal(size=7)
    args = (
        z[:2] - 0.01 * z[2:4],
        z[2:4],
        np.array([[0.3, 1.0], [0.1, 0.05], [0.2, -0.1]]),
        np.array([0.301, 0.999, 0.3 + d * np.cos(th), 1.0 + d * np.sin(th)]),
        0.1 * rng.normal(size=4),
    )
    J = ctrl.full_jacobian(z, *args)
    fd = np.empty_like(J)
    for i in range(7):
        e = np.zeros(7)
        e[i] = 1e-7
        fd[:, i] = (ctrl.full_residual(z + e, *args) - ctrl.full_residual(z - e, *args)) / 2e-7
    assert np.allclose(J, fd, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize(
    "field, value",
    [("m", 0.0), ("m", -1.0), ("J", 0.0), ("J", 1e3), ("d", 1e-4), ("d", 100.0), ("g", 0.0), ("g", np.nan)],
)
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"quad\.{field} must"):
        PlanarQuadrotorModel(**{field: value}, prefix="quad")


def test_invalid_parameter_types_are_refused():
    with pytest.raises(ValueError, match=r"model\.d must be a finite real number"):
        PlanarQuadrotorModel(d="0.04")
    with pytest.raises(ValueError, match=r"model\.J must be a finite real number"):
        PlanarQuadrotorModel(J=True)


def test_tasks_are_path_trajectories(uav):
    assert uav.trajectory_from_dict({}).to_dict() == uav.trajectory_from_dict(LATERAL_MOVE).to_dict()
    assert task("climb_and_move").to_dict() == uav.trajectory_from_dict(CLIMB_AND_MOVE).to_dict()
    with pytest.raises(ValueError, match="unknown UAV task"):
        task("loop")


# ------------------------------------------------------------------ the flat reference


def _fd_time(x, dt):
    """Fourth-order central first derivative along axis 0 (drops two samples at each end)."""
    return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)


@pytest.mark.parametrize("name", ["lateral_move", "climb_and_move"])
def test_flat_reference_is_consistent(uav, name):
    traj = task(name)
    dt = 1e-3
    t = np.arange(0.0, traj.duration + dt / 2, dt)
    ref = uav.analytical_reference(traj, t, midpoints=False)
    assert ref.residual <= 1e-12
    assert ref.force.shape == (t.size, 2) and ref.lam.shape == (t.size,)
    assert np.allclose(ref.q[:, :2].T, traj(t)[0], atol=0)  # G on the path
    # derivatives are those of the samples (independent check by 4th-order finite differences,
    # whose error ~dt⁴ f⁽⁵⁾ is larger on the climb-and-move: its pitch acceleration peaks at
    # 505 rad/s², the lateral move's at 12 rad/s²; bounds ~3x the measured errors)
    tol = {"lateral_move": (3e-10, 6e-9, 6e-9, 3e-7), "climb_and_move": (3e-6, 3e-4, 4e-5, 1e-2)}[name]
    assert np.max(np.abs(_fd_time(ref.q, dt) - ref.qdot[2:-2])) <= tol[0]
    assert np.max(np.abs(_fd_time(ref.qdot, dt) - ref.qddot[2:-2])) <= tol[1]
    theta = ref.derived["theta"]
    assert np.allclose(theta.value, uav.derived(ref.q)["theta"], atol=1e-14)
    assert np.max(np.abs(_fd_time(theta.value, dt) - theta.rate[2:-2])) <= tol[2]
    # the total thrust m |G̈ + g e_z| and the moment balance J θ̈ = d (T2 − T1), with θ̈ by
    # differencing the pitch of the reference's q twice
    J, d, mass, g = (uav.param(k) for k in ("J", "d", "m", "g"))
    acc = traj(t, 2)[2]
    assert np.allclose(ref.force.sum(axis=1), mass * np.hypot(acc[0], acc[1] + g), rtol=1e-12)
    theta_dd = _fd_time(_fd_time(np.unwrap(uav.derived(ref.q)["theta"]), dt), dt)
    diff = d * (ref.force[4:-4, 1] - ref.force[4:-4, 0]) / J
    assert np.max(np.abs(theta_dd - diff)) <= tol[3]
    assert np.allclose(ref.lam, uav.b * theta.rate**2, rtol=1e-12)  # centripetal: λ = b θ̇²


def test_task_thrust_ranges(uav):
    """The lateral move stays inside the rotors' [0, T_max]; the climb-and-move leaves it at both
    ends (T_max exceeded by 21 mN, zero by 3 mN)."""
    lo, hi = THRUST_RANGE
    t = np.arange(0.0, 6.0 + 1e-9, 1e-3)
    f = uav.analytical_reference(task("lateral_move"), t).force
    assert lo < f.min() and f.max() < hi
    hover = uav.hover_thrust
    assert np.allclose(f[[0, -1]], hover, rtol=2e-3)  # starts and ends close to hover
    t = np.arange(0.0, 4.0 + 1e-9, 1e-3)
    f = uav.analytical_reference(task("climb_and_move"), t).force
    assert f.min() < lo - 2e-3 and f.max() > hi + 0.015


def test_reference_refuses_free_fall(uav):
    # dropping 1 m with a peak deceleration of 0.21 k² = 13 m/s² > g: the thrust passes through zero
    fall = {"duration": 4.0, "xG": {"x0": 0.0, "moves": [{"distance": 0.0}]}}
    fall["zG"] = {"x0": 2.0, "moves": [{"distance": -1.0, "steepness": 8.0, "center": 2.0}]}
    traj = uav.trajectory_from_dict(fall)
    for dt in (1e-3, 0.01, 0.02):  # whether or not a sample hits the zero
        with pytest.raises(ValueError, match="zero total thrust"):
            uav.analytical_reference(traj, np.arange(0.0, 4.0 + dt / 2, dt))
    gentle = dict(fall, zG={"x0": 2.0, "moves": [{"distance": -1.0, "steepness": 4.0, "center": 2.0}]})
    uav.analytical_reference(uav.trajectory_from_dict(gentle), np.arange(0.0, 4.0, 0.01))


# ------------------------------------------------------------------ plant and control


def _minimal_rhs(mass, J, d, g):
    """The rigid body in minimal coordinates y = [xG, zG, θ, ẋG, żG, θ̇], written independently:
    m G̈ = (T1 + T2)(−sin θ, cos θ) − m g e_z,  J θ̈ = d (T2 − T1)."""

    def rhs(_t, y, u):
        total = u[0] + u[1]
        return [y[3], y[4], y[5], -total * np.sin(y[2]) / mass, total * np.cos(y[2]) / mass - g,
                d * (u[1] - u[0]) / J]  # fmt: skip

    return rhs


def test_plant_matches_minimal_coordinate_integration(uav, lateral):
    """Plant (h = 0.01 s, 4 RK4 substeps) vs DOP853 at rtol 1e-12 with the same held thrusts (the
    reference's, sampled at each period's start) over the 6 s lateral move: G agrees to 1e-8 m."""
    h = 0.01
    t = lateral.time_grid(h)
    ref = uav.analytical_reference(lateral, t)
    theta = ref.derived["theta"]
    plant = Plant(uav, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    y = np.array([*ref.q[0, :2], theta.value[0], *ref.qdot[0, :2], theta.rate[0]])
    rhs = _minimal_rhs(*(uav.param(k) for k in ("m", "J", "d", "g")))
    worst = worst_theta = 0.0
    for k in range(t.size - 1):
        u = ref.force[k]
        y = solve_ivp(rhs, (0, h), y, args=(u,), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        plant.step(u)
        worst = max(worst, np.max(np.abs(plant.q[:2] - y[:2])))
        worst_theta = max(worst_theta, abs(uav.derived(plant.q)["theta"] - y[2]))
    assert worst <= 1e-7  # measured 8e-9 m
    assert worst_theta <= 1e-6
    assert max(plant.constraint_residuals()) <= 1e-9
    assert np.max(np.abs(plant.q[:2] - ref.q[-1, :2])) > 1e-4  # held thrusts really drifted it


def _replay(uav, traj, h, horizon, midpoint):
    """Open-loop replay of the reference thrusts held over each period (sampled at the period's
    start, or at its midpoint); returns max |G − Gᵈ| over t <= horizon."""
    t = traj.time_grid(h)
    ref = uav.analytical_reference(traj, t)
    u = uav.analytical_reference(traj, t[:-1] + h / 2).force if midpoint else ref.force
    plant = Plant(uav, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    worst = 0.0
    for k in range(int(round(horizon / h))):
        plant.step(u[k])
        worst = max(worst, np.max(np.abs(plant.q[:2] - ref.q[k + 1, :2])))
    return worst


def test_open_loop_replay_stays_on_target(uav, lateral):
    """The reference's thrusts, replayed without feedback, keep G within 1e-5 m of the path for
    1 s (measured 5.3e-6 m at h = 0.01 s; 4.2 mm after the whole 6 s, since pitch and position are
    a chain of four integrators). It is the zero-order hold: the drift halves with h, and
    sampling the thrusts at mid-period makes it second order (3e-8 m over 1 s)."""
    e = {h: _replay(uav, lateral, h, 1.0, midpoint=False) for h in (0.01, 0.005)}
    assert e[0.01] <= 1e-5
    assert 1.8 <= e[0.01] / e[0.005] <= 2.2
    m = {h: _replay(uav, lateral, h, 1.0, midpoint=True) for h in (0.01, 0.005)}
    assert m[0.01] <= 1e-7
    assert 3.5 <= m[0.01] / m[0.005] <= 4.5
    assert _replay(uav, lateral, 0.01, 6.0, midpoint=False) <= 6e-3


def _closed_loop(uav, traj, h):
    """Computed-torque control (default gains, unbounded thrust) on the plant; returns the max
    |G − Gᵈ| [m] over the run, the max |u − u_ref| [N] and the number of unconverged steps."""
    t = traj.time_grid(h)
    ref = uav.analytical_reference(traj, t)
    desired = traj(t, 2)  # (3, 2, N)
    plant = Plant(uav, h=h)
    plant.reset(ref.q[0], ref.qdot[0])
    Kp, Kd = uav.default_gains
    ctrl = ComputedTorqueController(uav, Kp=Kp, Kd=Kd, h=h)
    ctrl.reset(plant.q, plant.qdot)
    err = force_err = 0.0
    unconverged = 0
    for k in range(t.size):
        q = plant.q
        err = max(err, np.max(np.abs(q[:2] - desired[0, :, k])))
        u = ctrl.step(q, plant.qdot, desired[:, :, k])
        force_err = max(force_err, np.max(np.abs(u - ref.force[k])))
        unconverged += not ctrl.converged
        if k < t.size - 1:
            plant.step(u)
    return err, force_err, unconverged


def test_closed_loop_tracks_lateral_move_first_order_in_h(uav, lateral):
    """Measured max |G − Gᵈ|: 0.86, 0.45, 0.23 mm at h = 0.02, 0.01, 0.005 s; thrusts within
    0.75, 0.37, 0.18 mN of the reference's."""
    runs = {h: _closed_loop(uav, lateral, h) for h in (0.02, 0.01, 0.005)}
    assert all(r[2] == 0 for r in runs.values())
    assert runs[0.01][0] <= 7e-4
    assert runs[0.01][1] <= 6e-4
    for coarse, fine in ((0.02, 0.01), (0.01, 0.005)):
        for i in (0, 1):
            assert 1.7 <= runs[coarse][i] / runs[fine][i] <= 2.3
