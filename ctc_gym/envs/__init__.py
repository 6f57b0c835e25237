"""Gymnasium environments of ctc-gym."""

from .cartpole import CartPoleNatCoordEnv, CartPoleNatCoordResidualEnv

__all__ = ["CartPoleNatCoordEnv", "CartPoleNatCoordResidualEnv"]
