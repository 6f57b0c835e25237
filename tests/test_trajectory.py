import numpy as np
import pytest

from ctc_gym.trajectory import ArctanTrajectory, Move


@pytest.mark.parametrize("order", [1, 2, 3, 4, 5])
def test_derivatives_match_finite_differences(order):
    """Each analytic derivative is the central difference of the one below it (so by induction
    all of them are derivatives of x2d itself)."""
    traj = ArctanTrajectory(x0=0.3, moves=(Move(1.0, 1.5, 6.0), Move(-0.4, 0.8, 10.0)))
    t = np.linspace(0.5, 14.5, 57)
    exact = traj(t, order)[order]
    dt = 1e-4
    below = lambda s: traj(s, order - 1)[order - 1]  # noqa: E731
    fd = (below(t + dt) - below(t - dt)) / (2 * dt)
    scale = np.max(np.abs(exact))
    assert np.max(np.abs(fd - exact)) <= 1e-6 * scale


def test_high_orders_consistent_with_lower_ones():
    """The n-th Taylor coefficient integrates to the (n-1)-th: check d/dt of order 7 is order 8."""
    traj = ArctanTrajectory()
    t = np.linspace(0, 15, 31)
    dt = 1e-4
    d8 = traj(t, 8)[8]
    fd = (traj(t + dt, 7)[7] - traj(t - dt, 7)[7]) / (2 * dt)
    assert np.allclose(fd, d8, rtol=1e-5, atol=1e-6 * np.max(np.abs(d8)))


def test_start_and_end_values():
    traj = ArctanTrajectory(x0=0.5, duration=15.0, moves=(Move(2.0, 3.0, 7.0),))
    assert traj(0.0)[0] == pytest.approx(0.5, abs=1e-15)
    assert traj(1e12)[0] == pytest.approx(0.5 + 2.0 * (0.5 + np.arctan(21.0) / np.pi), rel=1e-9)
    assert traj.total_distance == 2.0


def test_time_grid_requires_multiple_of_h():
    traj = ArctanTrajectory(duration=15.0)
    assert traj.time_grid(0.01).size == 1501
    with pytest.raises(ValueError, match="multiple of"):
        traj.time_grid(0.007)


@pytest.mark.parametrize(
    "data, field",
    [
        ({"moves": [{"steepness": -1.0}]}, "trajectory.moves[0].steepness"),
        ({"moves": [{"distance": float("nan")}]}, "trajectory.moves[0].distance"),
        ({"duration": 0}, "trajectory.duration"),
        ({"moves": [{"speed": 1.0}]}, "speed"),
        ({"wobble": 1}, "wobble"),
        ({"moves": []}, "at least one move"),
    ],
)
def test_bad_trajectory_raises_naming_field(data, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        ArctanTrajectory.from_dict(data)
