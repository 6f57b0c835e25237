"""Desired payload paths: the arctan family of the paper, C∞ with analytic derivatives.

    x2ᵈ(t) = x0 + Σ_j (D_j/π) [atan(k_j (t − tc_j)) + atan(k_j tc_j)]

so that x2ᵈ(0) = x0 and each move j travels D_j metres, centred at tc_j seconds, with steepness
k_j (1/s; the peak speed of a move is D_j k_j/π). The paper needs at least four continuous
derivatives (the force depends on the fourth derivative of x2ᵈ); the reference solver uses many
more, all computed in closed form:

    dⁿ/duⁿ atan(u) = (−1)ⁿ⁻¹ (n − 1)! · Im[(u − i)⁻ⁿ],   n ≥ 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import finite_float, positive


@dataclass(frozen=True)
class Move:
    """One arctan move of ``distance`` metres, ``steepness`` 1/s, centred at ``center`` s."""

    distance: float = 1.0  # [m]
    steepness: float = 1.5  # [1/s]
    center: float = 6.0  # [s]

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance", finite_float("distance", self.distance))
        object.__setattr__(self, "steepness", positive("steepness", self.steepness))
        object.__setattr__(self, "center", finite_float("center", self.center))


@dataclass(frozen=True)
class ArctanTrajectory:
    """A sum of arctan moves starting from ``x0`` (m), over ``duration`` seconds.

    Calling it gives derivatives: ``traj(t, order=2)`` is an array of shape (3, *t.shape)
    holding x2ᵈ, ẋ2ᵈ, ẍ2ᵈ (m, m/s, m/s²) at the times ``t`` (s).
    """

    x0: float = 0.0  # [m]
    duration: float = 15.0  # [s]
    moves: tuple[Move, ...] = field(default_factory=lambda: (Move(),))

    def __post_init__(self) -> None:
        object.__setattr__(self, "x0", finite_float("trajectory.x0", self.x0))
        object.__setattr__(self, "duration", positive("trajectory.duration", self.duration))
        moves = self.moves
        if isinstance(moves, (Move, dict)) or not hasattr(moves, "__iter__"):
            raise ValueError(f"trajectory.moves must be a list of moves; got {moves!r}")
        checked = []
        for j, mv in enumerate(moves):
            checked.append(_as_move(mv, f"trajectory.moves[{j}]"))
        if not checked:
            raise ValueError("trajectory.moves must hold at least one move")
        object.__setattr__(self, "moves", tuple(checked))

    @classmethod
    def from_dict(cls, data: dict[str, Any], prefix: str = "trajectory") -> ArctanTrajectory:
        """Build from the config schema ``{x0, duration, moves: [{distance, steepness, center}]}``."""
        if not isinstance(data, dict):
            raise ValueError(f"{prefix} must be a mapping; got {data!r}")
        allowed = {"x0", "duration", "moves"}
        unknown = set(data) - allowed
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in {prefix}; allowed: {sorted(allowed)}")
        moves = data.get("moves", [{}])
        if not isinstance(moves, (list, tuple)):
            raise ValueError(f"{prefix}.moves must be a list of moves; got {moves!r}")
        return cls(
            x0=data.get("x0", 0.0),
            duration=data.get("duration", 15.0),
            moves=tuple(_as_move(mv, f"{prefix}.moves[{j}]") for j, mv in enumerate(moves)),
        )

    def to_dict(self) -> dict[str, Any]:
        """The config schema form (inverse of :meth:`from_dict`)."""
        return {
            "x0": self.x0,
            "duration": self.duration,
            "moves": [
                {"distance": m.distance, "steepness": m.steepness, "center": m.center} for m in self.moves
            ],
        }

    @property
    def total_distance(self) -> float:
        """x2ᵈ(∞) − x0 [m]."""
        return float(sum(m.distance for m in self.moves))

    def taylor(self, t: np.ndarray | float, order: int) -> np.ndarray:
        """Taylor coefficients x2ᵈ⁽ⁿ⁾(t)/n!, n = 0..order: array (order + 1, *shape(t))."""
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros((order + 1,) + t.shape)
        out[0] = self.x0
        for mv in self.moves:
            a = mv.distance / math.pi
            k = mv.steepness
            u = k * (t - mv.center)
            out[0] += a * (np.arctan(u) + math.atan(k * mv.center))
            if order >= 1:
                w = 1.0 / (u - 1j)  # |w| <= 1: stable for any order
                wn = np.ones_like(w)
                kn = 1.0
                for n in range(1, order + 1):
                    wn = wn * w
                    kn *= k
                    out[n] += a * kn * ((-1.0) ** (n - 1) / n) * wn.imag
        return out

    def __call__(self, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        """Derivatives x2ᵈ⁽ⁿ⁾(t), n = 0..order: array (order + 1, *shape(t)) in m/sⁿ."""
        coeffs = self.taylor(t, order)
        fact = np.array([math.factorial(n) for n in range(order + 1)], dtype=np.float64)
        return coeffs * fact.reshape((-1,) + (1,) * (coeffs.ndim - 1))

    def time_grid(self, h: float) -> np.ndarray:
        """Control instants 0, h, ..., duration (s); the duration must be a multiple of h."""
        h = positive("controller.h", h)
        steps = self.duration / h
        n = int(round(steps))
        if abs(steps - n) > 1e-9 * max(1.0, steps) or n < 1:
            raise ValueError(
                f"trajectory.duration ({self.duration:g} s) must be a positive multiple of "
                f"controller.h ({h:g} s)"
            )
        return np.arange(n + 1) * h


def _as_move(mv: Any, prefix: str) -> Move:
    if isinstance(mv, Move):
        return mv
    if not isinstance(mv, dict):
        raise ValueError(f"{prefix} must be a mapping {{distance, steepness, center}}; got {mv!r}")
    allowed = {"distance", "steepness", "center"}
    unknown = set(mv) - allowed
    if unknown:
        raise ValueError(f"unknown key(s) {sorted(unknown)} in {prefix}; allowed: {sorted(allowed)}")
    try:
        return Move(**mv)
    except ValueError as exc:
        raise ValueError(f"{prefix}.{exc}") from None


@dataclass(frozen=True)
class PathTrajectory:
    """A planar path: one :class:`ArctanTrajectory` per controlled coordinate (same duration).

    ``path(t, order)`` is an array (order + 1, l, *shape(t)): derivative n of component j.
    Config schema: ``{duration: 15, x2: {x0: 0, moves: [...]}, z2: {x0: -1.5, moves: [...]}}``
    (component names as the model's controlled coordinates).
    """

    components: tuple[ArctanTrajectory, ...]
    names: tuple[str, ...]

    def __post_init__(self) -> None:
        if len(self.components) != len(self.names) or not self.components:
            raise ValueError("trajectory: one component per controlled coordinate is needed")
        durations = {c.duration for c in self.components}
        if len(durations) != 1:
            raise ValueError(f"trajectory: all components must have the same duration; got {durations}")

    @property
    def duration(self) -> float:
        return self.components[0].duration

    @classmethod
    def from_dict(
        cls, data: dict[str, Any], names: tuple[str, ...], prefix: str = "trajectory"
    ) -> PathTrajectory:
        if not isinstance(data, dict):
            raise ValueError(f"{prefix} must be a mapping; got {data!r}")
        allowed = {"duration", *names}
        unknown = set(data) - allowed
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in {prefix}; allowed: {sorted(allowed)}")
        duration = data.get("duration", 15.0)
        comps = []
        for name in names:
            sub = data.get(name)
            if sub is None:
                raise ValueError(f"{prefix}.{name} is required: {{x0, moves}} of that coordinate")
            if not isinstance(sub, dict):
                raise ValueError(f"{prefix}.{name} must be a mapping {{x0, moves}}; got {sub!r}")
            comps.append(ArctanTrajectory.from_dict(dict(sub, duration=duration), prefix=f"{prefix}.{name}"))
        return cls(components=tuple(comps), names=tuple(names))

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"duration": self.duration}
        for name, comp in zip(self.names, self.components):
            d = comp.to_dict()
            d.pop("duration")
            out[name] = d
        return out

    def taylor(self, t: np.ndarray | float, order: int) -> np.ndarray:
        """Taylor coefficients, (order + 1, l, *shape(t))."""
        return np.stack([c.taylor(t, order) for c in self.components], axis=1)

    def __call__(self, t: np.ndarray | float, order: int = 0) -> np.ndarray:
        return np.stack([c(t, order) for c in self.components], axis=1)

    def time_grid(self, h: float) -> np.ndarray:
        return self.components[0].time_grid(h)
