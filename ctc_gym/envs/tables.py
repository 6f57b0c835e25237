"""The episode tables: per control instant, the desired outputs and the analytical reference
of the simulated plant, built (and cached) from the options and an episode's trajectory; and that
trajectory, drawn per episode or asked for by ``reset(options=...)``.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

import numpy as np

from .._validation import short_repr
from ..models.base import NatCoordModel
from ..trajectory import ArctanTrajectory, Move
from .layout import table_columns
from .options import RANDOM_KEYS, EnvOptions, parse_trajectory


def sample_trajectory(opts: EnvOptions, rng: np.random.Generator) -> ArctanTrajectory:
    """A randomised one-move trajectory (3 uniform draws from ``rng``) or the fixed one."""
    if opts.randomize is None:
        return opts.trajectory
    r = opts.randomize
    draws = [float(rng.uniform(*r[key])) for key in RANDOM_KEYS]
    return ArctanTrajectory(x0=opts.trajectory.x0, duration=opts.trajectory.duration, moves=(Move(*draws),))


_TABLES: OrderedDict[tuple, dict[str, Any]] = OrderedDict()
_TABLE_CACHE_SIZE = 64


def episode_table(
    opts: EnvOptions, traj: ArctanTrajectory, plant: NatCoordModel | None = None
) -> dict[str, Any]:
    """Per-instant table of desired path and analytical reference (of the simulated plant).

    Rows k = 0 .. N + max(preview); the reference columns past N repeat the last instant. Also
    the reference's initial state. Cached per (plant parameters, trajectory, h, preview).
    ``plant``: the simulated plant (default ``opts.plant_model``).
    """
    pm = opts.plant_model if plant is None else plant
    extra = int(opts.preview_offsets[-1]) if opts.preview_offsets.size else 0
    key = (type(pm).__name__, tuple(pm.params), traj, opts.h, extra)
    if key in _TABLES:
        _TABLES.move_to_end(key)
        return _TABLES[key]
    N = int(round(traj.duration / opts.h))
    t_all = np.arange(N + 1 + extra) * opts.h
    # Midpoint (off-grid) residual checks are done once, on the hardest move, at construction.
    ref = pm.analytical_reference(traj, t_all[: N + 1], midpoints=False)
    if not all(np.all(np.isfinite(a)) for a in (ref.q, ref.qdot, ref.force)):
        raise ValueError("trajectory: the analytical reference is not finite; the path is too steep")
    lay = table_columns(pm)
    l = pm.l  # noqa: E741
    tab = np.empty((N + 1 + extra, lay["width"].stop))
    d = traj(t_all, 2)
    d = d.reshape(3, l, -1) if d.ndim == 2 else d
    tab[:, lay["pos"]] = d[0].T
    tab[:, lay["vel"]] = d[1].T
    tab[:, lay["acc"]] = d[2].T
    qref = np.vstack([ref.q, np.repeat(ref.q[-1:], extra, axis=0)])
    tab[:, lay["q_ref"]] = qref
    der = pm.derived(qref)
    for j, name in enumerate(pm.derived_names):
        tab[:, lay["derived_ref"].start + j] = der[name]
    force = np.asarray(ref.force).reshape(N + 1, l)
    tab[:, lay["force_ref"]] = np.vstack([force, np.repeat(force[-1:], extra, axis=0)])
    entry = {"table": tab, "q0": ref.q[0].copy(), "qdot0": ref.qdot[0].copy(), "steps": N, "trajectory": traj}
    _TABLES[key] = entry
    while len(_TABLES) > _TABLE_CACHE_SIZE:
        _TABLES.popitem(last=False)
    return entry


def reset_trajectory(options: dict[str, Any] | None, opts: EnvOptions) -> ArctanTrajectory | None:
    """The trajectory that ``reset(options=...)`` asks for, validated, or None."""
    if options is None:
        return None
    if not isinstance(options, dict) or set(options) - {"trajectory"}:
        raise ValueError(f"reset options must be {{'trajectory': ...}}; got {short_repr(options)}")
    if "trajectory" not in options:
        return None
    duration = opts.trajectory.duration
    traj = parse_trajectory("reset options: trajectory", options["trajectory"], type(opts.nominal), duration)
    if abs(traj.duration - duration) > 1e-12:
        raise ValueError(f"reset options: trajectory.duration must equal the env's ({duration:g} s)")
    return traj
