"""Model mismatch: the built-in controller on the nominal model drives a different plant.

The yardstick is an independent closed loop written here from the equations alone: the plant in
minimal coordinates (x1, ψ) integrated by scipy's LSODA under the same zero-order-hold force, and
the paper's backward-Euler controller (eqs. (16)-(20)) solved by scipy's root finder with a
finite-difference Jacobian. Its memory starts from the controller's own (nominal) model's
analytical reference at t = 0; the plant starts from the simulated plant's own reference state.
Measured positions and velocities enter only through the PD terms.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.integrate import odeint
from scipy.optimize import root

from ctc_gym.models import CartPoleModel
from ctc_gym.policies import ComputedTorquePolicy
from ctc_gym.trajectory import ArctanTrajectory

H = 0.01  # [s]
KP = np.array([8.0, 0.8, 0.8])
KD = np.array([20.0, 4.0, 4.0])
G = 9.81
#: the simulated plants: rope length and mass mismatches of the nominal m1 = m2 = L = 1
PLANTS = [{"L": 0.9}, {"L": 0.95}, {"L": 0.98}, {"L": 1.02}, {"L": 1.1}, {"m1": 1.25}, {"m2": 1.3}]


def _plant_rhs(s, t, m1, m2, L, F):
    psi, v1, w = s[1], s[2], s[3]
    c, sn = np.cos(psi), np.sin(psi)
    a = np.array([[m1 + m2, m2 * L * c], [m2 * L * c, m2 * L * L]])
    b = np.array([F + m2 * L * sn * w * w, -m2 * G * L * sn])
    acc = np.linalg.solve(a, b)
    return [v1, w, acc[0], acc[1]]


def _natural(s, L):
    x1, psi, v1, w = s
    q = np.array([x1, x1 + L * np.sin(psi), -L * np.cos(psi)])
    v = np.array([v1, v1 + L * np.cos(psi) * w, L * np.sin(psi) * w])
    return q, v


def _controller_residual(z, prev, p, qm, vm, m1, m2, L):
    x1d, z2d, v1d, vz2d, u, lam = z
    qd = np.array([x1d, p[0], z2d])
    yd = np.array([v1d, p[1], vz2d])
    phi_q = np.array([x1d - p[0], p[0] - x1d, z2d])
    force = np.array([u, 0.0, -m2 * G]) - phi_q * lam - KP * (qd - qm) - KD * (yd - vm)
    acc = force / np.array([m1, m2, m2])
    return np.array(
        [
            x1d - prev[0] - H * v1d,
            z2d - prev[1] - H * vz2d,
            v1d - prev[2] - H * acc[0],
            vz2d - prev[3] - H * acc[2],
            p[2] - acc[1],
            0.5 * ((p[0] - x1d) ** 2 + z2d**2 - L**2),
        ]
    )


def independent_closed_loop(plant: dict) -> dict:
    nominal = CartPoleModel()
    simulated = CartPoleModel(**plant)
    traj = ArctanTrajectory()
    t = traj.time_grid(H)
    des = traj(t, 2)
    ref_p = simulated.analytical_reference(traj, t)
    ref_n = nominal.analytical_reference(traj, t)
    q0, v0 = ref_p.q[0], ref_p.qdot[0]
    Lp = simulated.L
    psi0 = np.arctan2(q0[1] - q0[0], -q0[2])
    w0 = (v0[1] - v0[0]) / (Lp * np.cos(psi0))
    s = np.array([q0[0], psi0, v0[0], w0])
    qn, vn = ref_n.q[0], ref_n.qdot[0]
    prev = np.array([qn[0] - H * vn[0], qn[2] - H * vn[2], vn[0], vn[2]])
    z = np.array([qn[0], qn[2], vn[0], vn[2], ref_n.force[0], ref_n.lam[0]], dtype=float).ravel()
    forces, errors = [], []
    for k in range(t.size - 1):
        qm, vm = _natural(s, Lp)
        sol = root(
            _controller_residual,
            z,
            args=(prev, des[:, k], qm, vm, nominal.m1, nominal.m2, nominal.L),
            method="hybr",
            options={"xtol": 1e-12},
        )
        assert np.max(np.abs(sol.fun)) < 1e-10, (k, sol.message)
        z = sol.x
        prev = z[:4].copy()
        forces.append(z[4])
        s = odeint(
            _plant_rhs, s, [0.0, H], args=(simulated.m1, simulated.m2, Lp, z[4]), rtol=1e-12, atol=1e-13
        )[-1]
        errors.append(_natural(s, Lp)[0][1] - des[0, k + 1])
    f, e = np.array(forces), np.array(errors)
    return {"max_force": np.abs(f).max(), "max_error": np.abs(e).max(), "rms_error": np.sqrt(np.mean(e**2))}


def env_closed_loop(plant: dict, residual: bool) -> dict:
    env_id = "ctc_gym:CartPoleNatCoordResidual-v1" if residual else "ctc_gym:CartPoleNatCoord-v1"
    env = gym.make(env_id, plant_params=plant)
    policy = ComputedTorquePolicy(env)
    obs, _ = env.reset(seed=0)
    state, start = None, True
    forces, refs, errors = [], [], []
    while True:
        action, state = policy.predict(obs, state, np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        forces.append(float(np.ravel(info["force_applied"])[0]))
        refs.append(float(np.ravel(info["force_ref"])[0]))
        errors.append(info["x2_error"])
        assert not terminated, info.get("termination_reason")
        if truncated:
            break
    f, r, e = np.array(forces), np.array(refs), np.array(errors)
    return {
        "max_force": np.abs(f).max(),
        "max_ref_force": np.abs(r).max(),
        "max_force_error": np.abs(f - r).max(),
        "max_error": np.abs(e).max(),
        "rms_error": np.sqrt(np.mean(e**2)),
    }


@pytest.fixture(scope="module", params=PLANTS, ids=lambda p: ",".join(f"{k}={v}" for k, v in p.items()))
def plant_runs(request):
    plant = request.param
    return plant, independent_closed_loop(plant)


@pytest.mark.parametrize("residual", [True, False], ids=["residual-env", "plain-env+policy"])
def test_mismatched_plant_matches_an_independent_closed_loop(plant_runs, residual):
    plant, ind = plant_runs
    ours = env_closed_loop(plant, residual)
    # The two start the controller's memory differently (ours: the measurement projected onto
    # the nominal constraint; the yardstick: the nominal reference): they agree to about 1e-5
    # relative, not to the bit.
    for key in ("max_force", "max_error", "rms_error"):
        assert ours[key] == pytest.approx(ind[key], rel=1e-4), (key, ours[key], ind[key])
    # No force spike: within 3 % of the simulated plant's own analytical reference force.
    assert ours["max_force"] <= 1.03 * ours["max_ref_force"], ours
    assert ours["max_force_error"] <= 0.1, ours  # [N]
    # Tracking of a PD-stabilised computed-torque controller with a small model error: a few mm.
    assert ours["max_error"] <= 5e-3, ours


def test_crane_payload_mass_mismatch_stays_sane():
    """The crane's rope length is a coordinate, so a heavier payload is its mismatch here: the
    winch carries the extra weight (F2 off by 0.3 kg × g), with no spike and ~1 cm error in x2."""
    env = gym.make("ctc_gym:CraneHoistNatCoordResidual-v1", plant_params={"m2": 1.3})
    env.reset(seed=0)
    forces, refs, errors = [], [], []
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(2))
        assert not terminated, info.get("termination_reason")
        forces.append(np.ravel(info["force_applied"]))
        refs.append(np.ravel(info["force_ref"]))
        errors.append([info["x2_error"], info["z2_error"]])
        if truncated:
            break
    f, r, e = np.array(forces), np.array(refs), np.abs(np.array(errors))
    assert e[:, 0].max() <= 15e-3, e.max(axis=0)
    # Vertically the payload sags until the PD terms on z2 and ℓ (K_P 0.8 + 8 N/m) carry the
    # extra weight: no integral action, so a static offset of 0.3 g / 8.8 = 0.334 m, no more.
    assert e[:, 1].max() == pytest.approx(0.3 * G / (0.8 + 8.0), rel=0.02)
    assert np.abs(f[:, 0]).max() <= 1.03 * np.abs(r[:, 0]).max()
    assert np.abs(f[:, 0] - r[:, 0]).max() <= 0.15
    assert np.abs(f[:, 1] - r[:, 1]).max() == pytest.approx(0.3 * G, rel=0.02)
