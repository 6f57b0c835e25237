import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.interpolate import CubicSpline

from ctc_gym.models import CartPoleModel
from ctc_gym.models.cartpole import epsilon_reference, solve_reference
from ctc_gym.plant import Plant
from ctc_gym.trajectory import ArctanTrajectory, Move


@pytest.fixture(scope="module")
def ref(model, trajectory):
    return solve_reference(model, trajectory, trajectory.time_grid(0.01))


def test_exact_reference_residual(ref):
    assert ref.residual <= 1e-6
    assert ref.iterations >= 3


def test_residual_of_eq27_by_independent_finite_differences(model, trajectory):
    """Sample x1(t), psi(t) on a fine grid, differentiate numerically, plug into eq. (27)."""
    dt = 1e-3
    t = np.arange(0.0, 15.0 + dt / 2, dt)
    r = solve_reference(model, trajectory, t)
    x1, psi = r.coordinate("x1"), r.derived["psi"].value
    d2 = lambda y: (-y[4:] + 16 * y[3:-1] - 30 * y[2:-2] + 16 * y[1:-3] - y[:-4]) / (12 * dt**2)  # noqa: E731
    res27 = np.cos(psi[2:-2]) * d2(x1) + model.L * d2(psi) + model.g * np.sin(psi[2:-2])
    assert np.max(np.abs(res27)) <= 1e-6
    res28 = x1 + model.L * np.sin(psi) - trajectory(t)[0]
    assert np.max(np.abs(res28)) <= 1e-12
    assert np.allclose(r.qddot[:, 0], np.gradient(r.qdot[:, 0], dt), atol=1e-5)


def test_reference_peak_force_and_start_state(ref):
    # docs/paper_notes.md: the reference's peak force is 0.727 N (0.3554 N is 49 % of it).
    assert np.max(np.abs(ref.force)) == pytest.approx(0.727, abs=1e-3)
    psi0 = ref.derived["psi"].value[0]
    assert abs(psi0) < 1e-3 and psi0 < 0  # the payload lags the accelerating cart
    assert np.allclose(ref.lam[0], 9.81, atol=1e-4)  # hanging at rest: λ = m2 g / L


def test_open_loop_replay_keeps_payload_on_path(model, trajectory):
    """Feeding F1an(t) (continuous) into the DAE plant keeps x2 on x2d."""
    t_fine = np.arange(0.0, 15.0 + 1e-9, 1e-3)
    r = solve_reference(model, trajectory, t_fine)
    force = CubicSpline(t_fine, r.force)
    plant = Plant(model)

    def rhs(t, y):
        qdd, _ = plant.acceleration(y[:3], y[3:], np.array([force(t)]))
        return np.concatenate([y[3:], qdd])

    y0 = np.concatenate([r.q[0], r.qdot[0]])
    t_eval = np.linspace(0, 15, 301)
    sol = solve_ivp(rhs, (0, 15), y0, t_eval=t_eval, method="DOP853", rtol=1e-11, atol=1e-12)
    err = sol.y[1] - trajectory(t_eval)[0]
    assert np.max(np.abs(err)) <= 1e-7


def test_too_fast_move_is_refused(model):
    traj = ArctanTrajectory(moves=(Move(1.0, 2.0, 6.0),))
    with pytest.raises(ValueError, match="steepness"):
        solve_reference(model, traj, traj.time_grid(0.01))


def test_slower_and_longer_rope_accepted():
    model = CartPoleModel(L=1.1)
    traj = ArctanTrajectory(moves=(Move(0.5, 1.0, 5.0),))
    r = solve_reference(model, traj, traj.time_grid(0.01))
    assert r.residual <= 1e-9


def test_epsilon_method_matches_exact_after_filtering(model, trajectory, ref):
    t = trajectory.time_grid(0.01)
    eps = epsilon_reference(model, trajectory, t)
    inner = (t >= 1.0) & (t <= 14.0)
    raw = np.max(np.abs(eps["force"] - ref.force)[inner])
    filt = np.max(np.abs(eps["force_filtered"] - ref.force)[inner])
    assert raw > 1.0  # the permanent ripple the paper shows (docs/paper_notes.md: about ±2 N)
    assert filt < 1e-2  # ... and that a 3 Hz zero-phase low-pass removes
