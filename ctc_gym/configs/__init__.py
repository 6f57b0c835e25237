"""The bundled run configs, shipped inside the package (read with :mod:`importlib.resources`).

Cases (``Config`` YAMLs, see :mod:`ctc_gym.config`): ``paper`` (Fig. 3, unbounded force),
``paper_saturated`` (Fig. 4, |F1| <= 0.3554 N), ``crane_hoist`` (the hoisting gantry crane),
``uav`` (the planar quadrotor), ``shaft`` and ``shaft_saturated`` (the elastic shaft) and
``acroboter`` (the planar ACROBOTER); :func:`case_names` lists them.
Scenarios (``scenarios/<name>.yaml``, each the keyword arguments of ``gymnasium.make``):
``paper``, ``paper_saturated``, ``payload_heavy``, ``friction``, ``random_moves``, ``hard``, ...

    >>> from ctc_gym import configs
    >>> cfg = configs.load("paper_saturated")          # a validated Config
    >>> text = configs.read_text("paper")               # the YAML itself
    >>> kwargs = configs.scenario("hard")              # dict for gymnasium.make
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from .._bundled import (
    PAPER_CASES,
    case_names,
    case_resource,
    read_text,
    scenario,
    scenario_names,
)

if TYPE_CHECKING:
    from ..config import Config

__all__ = ["PAPER_CASES", "case_names", "case_resource", "load", "read_text", "scenario", "scenario_names"]


def load(name: str) -> Config:
    """The bundled case ``name`` as a validated :class:`~ctc_gym.config.Config`."""
    from ..config import Config

    return Config.from_yaml(name)
