"""Natural-coordinate models: the interface and the systems built on it."""

from .base import ModelKernels, NatCoordModel
from .cartpole import CartPoleModel
from .crane import CraneHoistModel

__all__ = ["CartPoleModel", "CraneHoistModel", "ModelKernels", "NatCoordModel"]
