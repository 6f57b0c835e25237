"""Natural-coordinate models: the interface, the registry and the systems built on it.

Every module of this package is a system: importing the package imports each of them, and each
declares its :class:`~ctc_gym.models.base.System` with :func:`~ctc_gym.models.base.register`. A
new system is one new file here (see the README, "Adding a system").
"""

import importlib
import pkgutil

from .base import REGISTRY, ModelKernels, NatCoordModel, Quantity, RenderScene, System, get_system, register
from .cartpole import CartPoleModel
from .crane import CraneHoistModel

for _info in pkgutil.iter_modules(__path__):
    if _info.name != "base" and not _info.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_info.name}")

__all__ = [
    "REGISTRY",
    "CartPoleModel",
    "CraneHoistModel",
    "ModelKernels",
    "NatCoordModel",
    "Quantity",
    "RenderScene",
    "System",
    "get_system",
    "register",
]
