"""Natural-coordinate models: the interface and the systems built on it."""

from .base import ModelKernels, NatCoordModel
from .cartpole import CartPoleModel

__all__ = ["CartPoleModel", "ModelKernels", "NatCoordModel"]
