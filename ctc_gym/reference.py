"""The analytical references, by their historical names.

The generic :class:`ReferenceTrajectory` lives in :mod:`ctc_gym.models.base`; each system's
reference lives with its model (the cart-pole's :func:`solve_reference` and
:func:`epsilon_reference` in :mod:`ctc_gym.models.cartpole`, the crane's flatness-based
reference in :mod:`ctc_gym.models.crane`). Prefer ``model.analytical_reference(trajectory, t)``.
"""

from .models.base import Derived, ReferenceTrajectory
from .models.cartpole import JET_ORDER, RESIDUAL_TOL, epsilon_reference, solve_reference

__all__ = [
    "Derived",
    "ReferenceTrajectory",
    "JET_ORDER",
    "RESIDUAL_TOL",
    "epsilon_reference",
    "solve_reference",
]
