"""Truncated Taylor series ("jets") in time, compiled with numba.

A jet ``a`` of order K holds the Taylor coefficients a[k] = f⁽ᵏ⁾(t)/k!, k = 0..K, of a function
f at one instant t. Arithmetic on jets propagates exact derivatives (Taylor-mode automatic
differentiation), which is how the analytical reference gets ψ(t) and its derivatives pointwise,
with no grid and no finite differences.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def jmul(a, b, order):
    """(a·b) to ``order``."""
    c = np.zeros(order + 1)
    for k in range(order + 1):
        s = 0.0
        for j in range(k + 1):
            s += a[j] * b[k - j]
        c[k] = s
    return c


@njit(cache=True)
def jdiv(a, b, order):
    """(a/b) to ``order``; b[0] != 0."""
    c = np.zeros(order + 1)
    for k in range(order + 1):
        s = a[k]
        for j in range(1, k + 1):
            s -= b[j] * c[k - j]
        c[k] = s / b[0]
    return c


@njit(cache=True)
def jsincos(a, order):
    """(sin a, cos a) to ``order``, by the recurrences s' = c a', c' = −s a'."""
    s = np.zeros(order + 1)
    c = np.zeros(order + 1)
    s[0] = math.sin(a[0])
    c[0] = math.cos(a[0])
    for k in range(1, order + 1):
        ss = 0.0
        cc = 0.0
        for j in range(1, k + 1):
            ss += j * a[j] * c[k - j]
            cc += j * a[j] * s[k - j]
        s[k] = ss / k
        c[k] = -cc / k
    return s, c


@njit(cache=True)
def jatan(a, order):
    """atan(a) to ``order``, from atan(a)' = a' / (1 + a²)."""
    d = jmul(a, a, order)
    d[0] += 1.0
    da = np.zeros(order + 1)
    for k in range(order):
        da[k] = (k + 1) * a[k + 1]
    e = jdiv(da, d, order)
    r = np.zeros(order + 1)
    r[0] = math.atan(a[0])
    for k in range(1, order + 1):
        r[k] = e[k - 1] / k
    return r


@njit(cache=True)
def jderiv2(a, order):
    """Second time derivative, to ``order`` (a must have order + 2)."""
    c = np.zeros(order + 1)
    for k in range(order + 1):
        c[k] = (k + 2) * (k + 1) * a[k + 2]
    return c


@njit(cache=True)
def jsqrt(a, order):
    """sqrt(a) to ``order``; a[0] > 0."""
    s = np.zeros(order + 1)
    s[0] = math.sqrt(a[0])
    for k in range(1, order + 1):
        acc = a[k]
        for j in range(1, k):
            acc -= s[j] * s[k - j]
        s[k] = acc / (2.0 * s[0])
    return s
