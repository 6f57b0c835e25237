"""Access to the bundled run configs (package data under ``ctc_gym/configs/``, read with
:mod:`importlib.resources`); the public face is :mod:`ctc_gym.configs`."""

from __future__ import annotations

from importlib.resources import files
from importlib.resources.abc import Traversable
from typing import Any

from ._yaml import load_yaml_text

#: The two paper cases run by ``ctc-gym reproduce`` without ``--config``.
PAPER_CASES = ("paper", "paper_saturated")

_SUFFIX = ".yaml"


def _folder(sub: str | None = None) -> Traversable:
    root = files(__package__) / "configs"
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


def scenario(name: str) -> dict[str, Any]:
    """The ``gymnasium.make`` keyword arguments of the bundled scenario ``name``."""
    res = _resource(name, "scenarios", scenario_names(), "scenario")
    return parse_scenario(res.read_text(encoding="utf-8"), f"scenarios/{name}{_SUFFIX}")


def parse_scenario(text: str, where: str) -> dict[str, Any]:
    """The ``gymnasium.make`` keyword arguments of a scenario file's ``text`` (``where``: its
    name in errors): a mapping, or nothing ({}); anything else is a one-line ``ValueError``."""
    data = load_yaml_text(text, where)
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a scenario must be a mapping of environment arguments")
    return data
