"""Natural-coordinate models: the interface, the registry and the systems built on it.

Every module of this package is a system: importing the package imports each of them, and each
declares its :class:`~ctc_gym.models.base.System` with :func:`~ctc_gym.models.base.register`. A
new system is one new file here (see the README, "Adding a system").

:data:`DEFAULT_SYSTEM` is the one place that names the system a caller gets without choosing
one (``NatCoordEnv()``, a config or a scenario without ``system:``, the scripts' defaults), and
:data:`DEFAULT_SCENARIO` the scenario a training script gets.
"""

import importlib
import pkgutil

from .base import REGISTRY, ModelKernels, NatCoordModel, Quantity, RenderScene, System, get_system, register
from .cartpole import CartPoleModel
from .crane import CraneHoistModel

#: The system of the registry used where none is given (the paper's Fig. 3 example).
DEFAULT_SYSTEM = "cartpole"
#: The bundled scenario (``ctc_gym/configs/scenarios/``) a script trains on when none is given:
#: a scenario of :data:`DEFAULT_SYSTEM` (the paper's Fig. 4, a saturated input).
DEFAULT_SCENARIO = "paper_saturated"

for _info in pkgutil.iter_modules(__path__):
    if _info.name != "base" and not _info.name.startswith("_"):
        importlib.import_module(f"{__name__}.{_info.name}")

__all__ = [
    "REGISTRY",
    "CartPoleModel",
    "CraneHoistModel",
    "DEFAULT_SCENARIO",
    "DEFAULT_SYSTEM",
    "ModelKernels",
    "NatCoordModel",
    "Quantity",
    "RenderScene",
    "System",
    "get_system",
    "register",
]
