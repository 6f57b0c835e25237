"""The cart-pole linearised about the hanging rope, the model of the classical baselines (LQR,
MPC) and of the physical-limit computation."""

from __future__ import annotations

import numpy as np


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
