"""Systems from outside the package: modules named on a command line, and installed packages.

A system of your own is registered by :func:`ctc_gym.register_system`, which its module calls
when it is imported. Two ways make the tools see it:

- ``--import MODULE`` (repeatable) on ``ctc-gym reproduce`` and on the baselines' scripts
  (``baselines.evaluate``, ``baselines.limits``, ``baselines.train_residual``) imports the module
  first (:func:`import_modules`); the module must be importable (on ``sys.path``, e.g. the current
  folder or an installed package);
- an installed package declares an entry point in the group ``ctc_gym.systems``
  (:data:`ENTRY_POINT_GROUP`), which ``import ctc_gym`` loads (:func:`load_entry_points`). In the
  package's ``pyproject.toml``::

      [project.entry-points."ctc_gym.systems"]
      my_system = "my_package.my_system:SYSTEM"

  The entry point may name a :class:`~ctc_gym.models.System` (registered then), a function
  returning one or several (called, and each registered), or a module (imported: it registers its
  own). A plugin that fails to load is a warning naming it; the bundled systems stay usable.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import warnings
from collections.abc import Iterable
from typing import Any

#: The entry-point group an installed package exposes its systems in.
ENTRY_POINT_GROUP = "ctc_gym.systems"


def add_import_option(parser: Any) -> None:
    """Add ``--import MODULE`` (repeatable, into ``args.imports``, default ``[]``) to an
    ``argparse`` parser: a module that registers a system of your own, for :func:`import_modules`
    to import before anything names it."""
    parser.add_argument(
        "--import",
        dest="imports",
        action="append",
        default=[],
        metavar="MODULE",
        help="import MODULE first (it registers a system of your own); repeatable",
    )


def import_modules(names: Iterable[str]) -> list[str]:
    """Import every module of ``names`` (each registers its systems as it is imported) and return
    the names. A name that is not a module path, or a module that cannot be imported, is a
    one-line ``ValueError`` naming it; an error of the module's own (a bad declaration, say)
    propagates as raised."""
    done = []
    for name in names:
        if not isinstance(name, str) or not all(part.isidentifier() for part in name.split(".")):
            raise ValueError(f"--import must name a module (dotted Python identifiers); got {name!r}")
        try:
            importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                raise ValueError(
                    f"--import {name}: no module {exc.name!r} on sys.path (run from the folder that holds "
                    "it, or install its package)"
                ) from None
            raise
        done.append(name)
    return done


def _register(obj: Any, where: str) -> list[str]:
    import types

    from . import register_system
    from .models import System

    if isinstance(obj, types.ModuleType):
        return []  # importing it registered its systems
    if isinstance(obj, System):
        return register_system(obj)
    if callable(obj):
        made = obj()
        if made is None:
            return []
        systems = [made] if isinstance(made, System) else list(made)
        if not all(isinstance(s, System) for s in systems):
            raise TypeError(f"{where} returned something other than System objects")
        return [i for s in systems for i in register_system(s)]
    raise TypeError(f"{where} is a {type(obj).__name__}, not a System, a function or a module")


def load_entry_points() -> list[str]:
    """Register the systems of every installed entry point of :data:`ENTRY_POINT_GROUP`; returns
    the Gymnasium ids registered. One that fails is a ``RuntimeWarning`` naming it and is skipped."""
    ids: list[str] = []
    for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
        where = f"entry point {ep.name!r} ({ep.value}) of {ENTRY_POINT_GROUP}"
        try:
            ids += _register(ep.load(), where)
        except Exception as exc:  # noqa: BLE001 - a broken plugin must not break the package
            text = " ".join(str(exc).split())
            warnings.warn(
                f"ctc_gym: {where} not loaded: {type(exc).__name__}: {text}", RuntimeWarning, stacklevel=2
            )
    return ids
