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

Threading layer: the batch kernels run on numba's threads. Importing this module selects numba's
``forksafe`` layer, unless ``NUMBA_THREADING_LAYER`` is set: under the GNU OpenMP layer numba would
otherwise pick on Linux, a ``fork``ed child of a process that ran a threaded step is killed at its
first threaded step ("fork() called from a process already using GNU OpenMP"), which breaks
``SubprocVecEnv`` and ``AsyncVectorEnv`` with the ``fork`` start method. ``forksafe`` is TBB where
the ``tbb`` package is installed (a dependency of ctc-gym on x86-64: as fast as OpenMP, measured
with the residual vector env at N = 1024 on two cores), else numba's own ``workqueue``, which is
fork-safe but on two cores slower than one thread, and runs one parallel kernel at a time. The
choice takes effect if no numba parallel code ran in the process before.
"""

from __future__ import annotations

import hashlib
import inspect
import os
import types
from collections.abc import Callable, Iterable
from typing import Any

import numba
from numba import njit
from numba.core.dispatcher import Dispatcher

# Set in the environment too: numba re-reads its NUMBA_* variables when they change, and
# subprocesses inherit the choice.
os.environ.setdefault("NUMBA_THREADING_LAYER", "forksafe")
numba.config.THREADING_LAYER = os.environ["NUMBA_THREADING_LAYER"]

_FILES_HASHED: dict[str, str] = {}
#: id -> the dispatchers specialize() compiled (held, so that an id is never reused meanwhile).
_SPECIALIZED: dict[int, Dispatcher] = {}


def _file_digest(path: str) -> str:
    if path not in _FILES_HASHED:
        with open(path, "rb") as fh:
            _FILES_HASHED[path] = hashlib.sha256(fh.read()).hexdigest()
    return _FILES_HASHED[path]


def source_tag(*objects: Any) -> str:
    """A short hash of the source files that define ``objects`` (functions, dispatchers, modules)."""
    h = hashlib.sha256()
    h.update(_file_digest(__file__).encode())  # how the kernels are compiled is part of them
    for obj in objects:
        target = getattr(obj, "py_func", obj)
        if isinstance(target, str):
            h.update(target.encode())
            continue
        h.update(_file_digest(inspect.getfile(target)).encode())
    return h.hexdigest()[:12]


def _is_dispatcher(obj: Any) -> bool:
    return isinstance(obj, Dispatcher)


def _private_copy(disp: Dispatcher, tag: str, memo: dict[int, Dispatcher]) -> Dispatcher:
    """A copy of ``disp`` compiled without the reference-counting runtime, calling private copies
    of the dispatchers it uses in turn (see :func:`specialize`)."""
    key = id(disp)
    if key in _SPECIALIZED:  # already compiled without the runtime by specialize()
        return disp
    if key not in memo:
        py = disp.py_func
        env = dict(py.__globals__)
        fn = types.FunctionType(py.__code__, env, py.__name__, py.__defaults__)
        fn.__qualname__ = f"{py.__qualname__}__nonrt_{tag}"
        fn.__module__ = py.__module__
        # Inlined into the kernels: a call passes every array as an exploded struct, which for
        # these small helpers (model functions, 3x3 linear algebra) costs more than their
        # arithmetic; inlined, their loops also see the kernels' constant sizes and unroll.
        copy = njit(cache=True, _nrt=False, inline="always")(fn)
        memo[key] = copy
        for name, val in list(env.items()):
            if _is_dispatcher(val):
                env[name] = _private_copy(val, tag, memo)
    return memo[key]


def specialize(
    module: types.ModuleType,
    names: Iterable[str],
    bindings: dict[str, Any],
    tag: str,
    parallel: Iterable[str] = (),
    inline: Iterable[str] = (),
) -> dict[str, Callable]:
    """Compile the functions ``names`` of ``module`` with the global names in ``bindings`` bound.

    Returns a dict name -> numba dispatcher. The functions may call each other by name; those
    calls resolve to the specialised versions.

    The kernels allocate nothing, so they are compiled without numba's reference-counting
    runtime (``_nrt=False``): with it, every array passed to a helper costs two out-of-line
    atomic reference-count calls, which made up most of a plant step. The numba functions they
    call (model kernels, ``ctc_gym._linalg``) are compiled as private copies under the same
    flags and inlined into their callers, so they never share compiled code with the copies that
    Python calls. Only the ``parallel`` kernels (batch loops over ``prange``) keep the runtime,
    which numba's threading layer needs.
    """
    names = list(names)
    parallel = set(parallel)
    inline = set(inline)
    env = dict(vars(module))
    env.update(bindings)
    memo: dict[int, Dispatcher] = {}
    for name, val in list(env.items()):
        if _is_dispatcher(val):
            env[name] = _private_copy(val, tag, memo)
    out: dict[str, Callable] = {}
    for name in names:
        template = getattr(module, name)
        fn = types.FunctionType(template.__code__, env, name, template.__defaults__)
        fn.__qualname__ = f"{name}__{tag}"
        fn.__module__ = module.__name__
        fn.__doc__ = template.__doc__
        disp = njit(
            cache=True,
            parallel=name in parallel,
            _nrt=name in parallel,
            inline="always" if name in inline else "never",
        )(fn)
        env[name] = disp
        out[name] = disp
        if name not in parallel:
            _SPECIALIZED[id(disp)] = disp
    return out
