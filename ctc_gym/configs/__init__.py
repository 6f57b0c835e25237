"""The bundled run configs, shipped inside the package (read with :mod:`importlib.resources`).

Cases (``Config`` YAMLs, see :mod:`ctc_gym.config`): ``paper`` (Fig. 3, unbounded force),
``paper_saturated`` (Fig. 4, |F1| <= 0.3554 N) and ``crane_hoist`` (the hoisting gantry crane).
Scenarios (``scenarios/<name>.yaml``, each the keyword arguments of ``gymnasium.make``):
``paper``, ``paper_saturated``, ``payload_heavy``, ``friction``, ``random_moves``, ``hard``, ...

    >>> from ctc_gym import configs
    >>> cfg = configs.load("paper_saturated")          # a validated Config
    >>> text = configs.read_text("paper")               # the YAML itself
    >>> kwargs = configs.scenario("hard")              # dict for gymnasium.make
"""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from ..config import Config

#: The two paper cases run by ``ctc-gym reproduce`` without ``--config``.
PAPER_CASES = ("paper", "paper_saturated")

_SUFFIX = ".yaml"


def _folder(sub: str | None = None) -> Traversable:
    root = files(__name__)
    return root / sub if sub else root


def _names(folder: Traversable) -> list[str]:
    return sorted(
        p.name[: -len(_SUFFIX)] for p in folder.iterdir() if p.is_file() and p.name.endswith(_SUFFIX)
    )


def case_names() -> list[str]:
    """Names of the bundled cases (``Config`` YAMLs), sorted."""
    return _names(_folder())


def scenario_names() -> list[str]:
    """Names of the bundled scenarios (``gymnasium.make`` keyword arguments), sorted."""
    return _names(_folder("scenarios"))


def _resource(name: str, sub: str | None, known: list[str], what: str) -> Traversable:
    if not isinstance(name, str) or name not in known:
        shown = repr(name) if len(repr(name)) <= 60 else repr(name)[:57] + "..."
        raise FileNotFoundError(f"unknown {what} {shown}; bundled: {', '.join(known)}")
    return _folder(sub) / f"{name}{_SUFFIX}"


def case_resource(name: str) -> Traversable:
    """The bundled case ``name`` as an importlib.resources ``Traversable`` (``.read_text()``)."""
    return _resource(name, None, case_names(), "case")


def read_text(name: str) -> str:
    """The YAML text of the bundled case ``name``."""
    return case_resource(name).read_text(encoding="utf-8")


def load(name: str) -> Config:
    """The bundled case ``name`` as a validated :class:`~ctc_gym.config.Config`."""
    from ..config import Config

    return Config.from_yaml(name)


def scenario(name: str) -> dict[str, Any]:
    """The ``gymnasium.make`` keyword arguments of the bundled scenario ``name``."""
    from ..config import load_yaml_text

    res = _resource(name, "scenarios", scenario_names(), "scenario")
    data = load_yaml_text(res.read_text(encoding="utf-8"), f"scenarios/{name}{_SUFFIX}")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"scenarios/{name}{_SUFFIX}: a scenario must be a mapping of environment arguments")
    return data
