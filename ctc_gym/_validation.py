"""Input checks that raise a ``ValueError`` naming the field and the allowed range."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_float(name: str, value: Any) -> float:
    """Return ``value`` as a float; raise ``ValueError`` if it is not a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{name} must be a finite real number; got {short_repr(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite real number; got {v}")
    return v


def positive(name: str, value: Any) -> float:
    """A finite float > 0."""
    v = finite_float(name, value)
    if not v > 0.0:
        raise ValueError(f"{name} must be > 0; got {v}")
    return v


def non_negative(name: str, value: Any) -> float:
    """A finite float >= 0."""
    v = finite_float(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0; got {v}")
    return v


def in_range(name: str, value: Any, low: float, high: float) -> float:
    """A finite float in the closed interval [low, high]."""
    v = finite_float(name, value)
    if not low <= v <= high:
        raise ValueError(f"{name} must be in [{low:g}, {high:g}]; got {v}")
    return v


def positive_int(name: str, value: Any, minimum: int = 1) -> int:
    """An integer >= ``minimum`` (bools are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer >= {minimum}; got {short_repr(value)}")
    if int(value) < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}; got {value}")
    return int(value)


def bounded_int(name: str, value: Any, low: int, high: int) -> int:
    """An integer in [low, high] (bools are refused)."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name} must be an integer in [{low}, {high}]; got {short_repr(value)}")
    if not low <= int(value) <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}]; got {int(value)}")
    return int(value)


def short_repr(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (error messages never print a huge value)."""
    try:
        text = repr(value)
    except Exception:  # a broken __repr__ must not hide the real error
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


#: Largest accepted gain entry (|K_ij|) [N/m or N·s/m].
MAX_GAIN = 1e6


def gain_matrix(name: str, value: Any, n: int, coordinate_names: tuple[str, ...]) -> np.ndarray:
    """A gain given as n diagonal entries or an n x n matrix -> (n, n) float64 array, each entry
    finite with |K_ij| <= MAX_GAIN."""
    try:
        if isinstance(value, (str, bytes, dict)):
            raise TypeError
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(
            f"{name} must be a list of {n} numbers or a {n}x{n} matrix; got {short_repr(value)}"
        ) from None
    if arr.shape == (n,):
        arr = np.diag(arr)
    elif arr.shape != (n, n):
        coords = ", ".join(coordinate_names)
        raise ValueError(
            f"{name} must have {n} entries (one per coordinate [{coords}]) or be a {n}x{n} "
            f"matrix; got shape {arr.shape}"
        )
    if not np.all(np.isfinite(arr)) or np.max(np.abs(arr)) > MAX_GAIN:
        raise ValueError(
            f"{name} must be finite with entries in [-{MAX_GAIN:g}, {MAX_GAIN:g}]; "
            f"got {short_repr(arr.tolist())}"
        )
    return arr


def checked_mapping(name: str, value: Any, allowed: set[str] | tuple[str, ...]) -> dict[str, Any]:
    """``value`` as a dict whose keys are all in ``allowed`` ({} for None), or a one-line
    ``ValueError`` naming ``name`` and the unknown keys."""
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be a mapping; got {short_repr(value)}")
    unknown = set(value) - set(allowed)
    if unknown:
        shown = sorted(short_repr(k, 40) for k in unknown)
        raise ValueError(f"unknown key(s) {shown} in {name}; allowed: {sorted(allowed)}")
    return dict(value)
