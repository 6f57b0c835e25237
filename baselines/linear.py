"""Linear models of the classical baselines.

The cart-pole linearised about the hanging rope in closed form (the model of the cart-pole LQR),
and, for any natural-coordinate model, the numerical linearisation of its DAE in independent
coordinates chosen by coordinate partitioning (:func:`choose_partition`, :func:`linearize`; the
model of the generic LQR), and its time-varying linearisation along a whole reference, one
linearisation per control instant (:func:`linearize_along`; the model of the MPC and of the
physical-limit computation).
"""

from __future__ import annotations

from typing import Any

import numpy as np

# The linearisation of any model lives in the package (the estimator uses it); re-exported here.
from ctc_gym.linearization import (  # noqa: F401
    LinearModel,
    ModelFunctions,
    Partition,
    ReferenceLinearization,
    _smallest_singular_value,
    chart_map,
    choose_partition,
    inverse_dynamics_inputs,
    kkt_acceleration,
    linearize,
    linearize_along,
    model_functions,
    output_function,
    partitions_along,
    zoh_discretize,
)


def linear_model(m1: float, m2: float, L: float, g: float, c: float, h: float) -> tuple[np.ndarray, ...]:
    """The cart-pole linearised about the hanging rope in s = [x1, ψ, ẋ1, ψ̇] (m, rad, m/s,
    rad/s) with viscous cart friction c [N·s/m], discretised with a zero-order hold at h [s]:
    s_{k+1} = A s_k + B F_k, and the linearised payload position x2 ≈ C s = x1 + L ψ."""
    from scipy.signal import cont2discrete

    a = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, m2 * g / m1, -c / m1, 0.0],
            [0.0, -(m1 + m2) * g / (m1 * L), c / (m1 * L), 0.0],
        ]
    )
    b = np.array([[0.0], [0.0], [1.0 / m1], [-1.0 / (m1 * L)]])
    ad, bd, *_ = cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), h, method="zoh")
    return ad, bd[:, 0], np.array([1.0, L, 0.0, 0.0])


def reference_table(options: Any, trajectory: Any) -> np.ndarray:
    """The nominal model's analytical reference of an episode in minimal coordinates, one row per
    control instant: [x1, ψ, ẋ1, ψ̇, F1] (N, 5) (m, rad, m/s, rad/s, N). ``trajectory``: an
    ``ArctanTrajectory`` or its config mapping (``info["trajectory"]`` of a reset)."""
    from ctc_gym.trajectory import ArctanTrajectory

    traj = trajectory if isinstance(trajectory, ArctanTrajectory) else ArctanTrajectory.from_dict(trajectory)
    ref = options.nominal.analytical_reference(traj, traj.time_grid(options.h))
    psi = ref.derived["psi"]
    return np.column_stack([ref.coordinate("x1"), psi.value, ref.qdot[:, 0], psi.rate, np.ravel(ref.force)])


def minimal_state(obs: np.ndarray, slices: dict[str, slice], L: float, steps: int) -> tuple[np.ndarray, int]:
    """The measured minimal state s = [x1, ψ, ẋ1, ψ̇] of one observation (obs_dim,) of the plain
    cart-pole env, and the index k of its control instant (from the task phase)."""
    k = int(round(float(obs[slices["phase"]][0]) * steps))
    return minimal_from_natural(obs[slices["q"]], obs[slices["qdot"]], L), k


def minimal_from_natural(q: np.ndarray, qdot: np.ndarray, L: float) -> np.ndarray:
    """s = [x1, ψ, ẋ1, ψ̇] from the cart-pole's natural coordinates q = [x1, x2, z2] and q̇ (each
    (3,), m and m/s) for a rope of length L [m]."""
    x1, x2, z2 = q
    v1, v2, w2 = qdot
    psi = np.arctan2(x2 - x1, -z2)
    dpsi = ((v2 - v1) * np.cos(psi) + w2 * np.sin(psi)) / L
    return np.array([x1, psi, v1, dpsi])
