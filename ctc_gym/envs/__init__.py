"""Gymnasium environments of ctc-gym."""

from .cartpole import CartPoleNatCoordEnv, CartPoleNatCoordResidualEnv
from .crane import CraneHoistNatCoordEnv, CraneHoistNatCoordResidualEnv

__all__ = [
    "CartPoleNatCoordEnv",
    "CartPoleNatCoordResidualEnv",
    "CraneHoistNatCoordEnv",
    "CraneHoistNatCoordResidualEnv",
]
