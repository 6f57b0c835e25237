"""Shape and dtype checks at the boundary between Python and the compiled kernels.

The kernels run without bounds checks: an array one entry too short is not an error there but a
write past its end, which corrupts the heap silently. Every kernel that Python calls is therefore
either handed arrays from the one allocator that knows its sizes (the environments' world arrays,
:mod:`ctc_gym.envs.state`) or called through :class:`CheckedKernel`, which compares each array
argument with the shape the kernel's sizes give and raises a one-line ``ValueError`` naming the
array before anything is written.

A specification is a tuple, one entry per positional argument of the kernel: ``None`` for a
scalar (numba checks those itself), or an :class:`Array`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import numpy as np

F64 = np.dtype(np.float64)
I64 = np.dtype(np.int64)


class Array(NamedTuple):
    """What one array argument of a kernel must be.

    ``shape``: the exact shape, or with ``at_least`` the smallest one (workspaces, which a caller
    may pad); ``dtype``: float64 or int64. Every array must be C-contiguous (numba would compile
    another specialisation for any other layout) and writeable if the kernel writes into it.
    """

    name: str
    shape: tuple[int, ...]
    dtype: np.dtype = F64
    at_least: bool = False
    writes: bool = False


def out(name: str, *shape: int, dtype: np.dtype = F64) -> Array:
    """An array the kernel writes into, of exactly ``shape``."""
    return Array(name, tuple(shape), dtype, False, True)


def inp(name: str, *shape: int, dtype: np.dtype = F64) -> Array:
    """An array the kernel only reads, of exactly ``shape``."""
    return Array(name, tuple(shape), dtype, False, False)


def scratch(name: str, *shape: int, dtype: np.dtype = F64) -> Array:
    """A workspace: at least ``shape`` along every axis, written."""
    return Array(name, tuple(shape), dtype, True, True)


def _refuse(where: str, spec: Array, got: str) -> ValueError:
    """The one-line error of an array that is not what ``spec`` asks for (built only on failure:
    formatting a dtype costs more than the checks)."""
    want = f"a C-contiguous {spec.dtype} array of shape {'at least ' if spec.at_least else ''}{spec.shape}"
    return ValueError(f"{where}: {spec.name} must be {want}; got {got}")


def check_array(where: str, spec: Array, a: Any) -> None:
    """Raise ``ValueError`` unless ``a`` is what ``spec`` asks for (``where``: the kernel's name)."""
    if not isinstance(a, np.ndarray):
        raise _refuse(where, spec, type(a).__name__)
    if a.dtype != spec.dtype:
        raise _refuse(where, spec, f"dtype {a.dtype}")
    if a.ndim != len(spec.shape):
        raise _refuse(where, spec, f"shape {a.shape}")
    if spec.at_least:
        if any(have < need for have, need in zip(a.shape, spec.shape)):
            raise _refuse(where, spec, f"shape {a.shape}")
    elif a.shape != spec.shape:
        raise _refuse(where, spec, f"shape {a.shape}")
    if not a.flags.c_contiguous:
        raise _refuse(where, spec, "a non-contiguous array")
    if spec.writes and not a.flags.writeable:
        raise ValueError(f"{where}: {spec.name} is written by the kernel but is read-only")


class CheckedKernel:
    """A compiled kernel behind a check of every array argument (see the module docstring).

    ``kernel``: the numba dispatcher; ``specs``: one entry per positional argument (``None`` for a
    scalar). Calling it checks, then calls the kernel with the same arguments; ``unchecked`` is the
    kernel itself, for callers whose arrays come from the allocator that knows its sizes.
    """

    __slots__ = ("name", "unchecked", "specs")

    def __init__(self, name: str, kernel: Callable, specs: Sequence[Array | None]) -> None:
        self.name = name
        self.unchecked = kernel
        self.specs = tuple(specs)

    def __call__(self, *args: Any) -> Any:
        if len(args) != len(self.specs):
            raise TypeError(f"{self.name} takes {len(self.specs)} arguments; got {len(args)}")
        for spec, a in zip(self.specs, args):
            if spec is not None:
                check_array(self.name, spec, a)
        return self.unchecked(*args)


def as_array(where: str, name: str, a: Any, *shape: int) -> np.ndarray:
    """``a`` as a C-contiguous float64 array of exactly ``shape`` (a copy only if needed), or a
    ``ValueError`` naming it: for user input on its way to a kernel."""
    try:
        arr = np.ascontiguousarray(a, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{where}: {name} must be a real array of shape {shape}; got {type(a).__name__}"
        ) from None
    if arr.shape != shape:
        raise ValueError(f"{where}: {name} must have shape {shape}; got {arr.shape}")
    return arr
