"""Compiling the model-generic kernels once per model, with numba's on-disk cache.

The plant and controller kernels are written once, as plain functions that call the model
functions through module-level names (``phi_f``, ``phi_q_f``, ...). :func:`specialize` binds those
names to one model's compiled functions and compiles the result with ``numba.njit(cache=True)``.

Why not closures: numba keys the cache of a closure on its pickled free variables, and a pickled
dispatcher carries a per-process id, so closures over model functions recompile in every process
(seconds per environment, per subprocess worker). Here each specialised kernel gets its own
qualified name, ``<name>__<tag>``, where the tag hashes the model's name, its kernels' source
files and this package's numerics; the cache therefore stays valid across processes and is
invalidated when any of that source changes.
"""

from __future__ import annotations

import hashlib
import inspect
import types
from collections.abc import Callable, Iterable
from typing import Any

from numba import njit

_FILES_HASHED: dict[str, str] = {}


def _file_digest(path: str) -> str:
    if path not in _FILES_HASHED:
        with open(path, "rb") as fh:
            _FILES_HASHED[path] = hashlib.sha256(fh.read()).hexdigest()
    return _FILES_HASHED[path]


def source_tag(*objects: Any) -> str:
    """A short hash of the source files that define ``objects`` (functions, dispatchers, modules)."""
    h = hashlib.sha256()
    for obj in objects:
        target = getattr(obj, "py_func", obj)
        if isinstance(target, str):
            h.update(target.encode())
            continue
        h.update(_file_digest(inspect.getfile(target)).encode())
    return h.hexdigest()[:12]


def specialize(
    module: types.ModuleType,
    names: Iterable[str],
    bindings: dict[str, Any],
    tag: str,
    parallel: Iterable[str] = (),
) -> dict[str, Callable]:
    """Compile the functions ``names`` of ``module`` with the global names in ``bindings`` bound.

    Returns a dict name -> numba dispatcher. The functions may call each other by name; those
    calls resolve to the specialised versions.
    """
    names = list(names)
    parallel = set(parallel)
    env = dict(vars(module))
    env.update(bindings)
    out: dict[str, Callable] = {}
    for name in names:
        template = getattr(module, name)
        fn = types.FunctionType(template.__code__, env, name, template.__defaults__)
        fn.__qualname__ = f"{name}__{tag}"
        fn.__module__ = module.__name__
        fn.__doc__ = template.__doc__
        disp = njit(cache=True, parallel=name in parallel)(fn)
        env[name] = disp
        out[name] = disp
    return out
