"""Gymnasium environments of ctc-gym: one generic environment (:class:`NatCoordEnv`) and one
native vector environment (:class:`NatCoordVectorEnv`) for every registered system.

For each system of the registry (:mod:`ctc_gym.models`) this module holds the classes
``<Stem>NatCoordEnv``, ``<Stem>NatCoordResidualEnv`` and their vector versions
``<Stem>NatCoordVectorEnv``, ``<Stem>NatCoordResidualVectorEnv``, each with the system's manual.
"""

from ..models import REGISTRY
from ..models.base import System
from .env import NatCoordEnv, env_class
from .vector import NatCoordVectorEnv, vector_class


def classes_of(system: System) -> dict[str, type]:
    """Make (once) the four environment classes of ``system``; returns them by name."""
    out: dict[str, type] = {}
    if not system.environments:
        return out
    for residual in (False, True):
        for make in (env_class, vector_class):
            cls = make(system, residual)
            out[cls.__name__] = cls
            globals()[cls.__name__] = cls
    return out


__all__ = ["NatCoordEnv", "NatCoordVectorEnv", "classes_of"]
for _system in REGISTRY.values():
    __all__ += sorted(classes_of(_system))
