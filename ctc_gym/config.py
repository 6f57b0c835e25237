"""Validated run configuration, loaded from YAML.

Schema (every key optional; defaults are the paper's, Fig. 3)::

    name: unbounded                 # case name used for output files
    system: cartpole                # which model (see SYSTEMS)
    model: {m1: 1.0, m2: 1.0, L: 1.0, g: 9.81}              # + viscous, coulomb, coulomb_smoothing
    # (system: crane_hoist: model {m1, m2, m_w, g, ...}; trajectory {duration, x2: {x0, moves},
    #  z2: {x0, moves}}, see configs/crane_hoist.yaml)
    controller: {Kp: [8.0, 0.8, 0.8], Kd: [20.0, 4.0, 4.0], h: 0.01,
                 tol_residual: 1.0e-9, tol_step: 1.0e-9, max_iterations: 20}
    plant: {alpha: 5.0, beta: 5.0, force_limit: null, substeps: 2}
    trajectory: {x0: 0.0, duration: 15.0, moves: [{distance: 1.0, steepness: 1.5, center: 6.0}]}

An unknown key, a value of the wrong type or out of range raises ``ValueError`` naming the field
(``controller.Kp``, ``trajectory.moves[0].steepness``, ...) and what is allowed.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._validation import gain_matrix, non_negative, positive, positive_int
from .controller import ComputedTorqueController
from .models.base import NatCoordModel
from .models.cartpole import CartPoleModel
from .models.crane import CraneHoistModel
from .plant import Plant, check_force_limit
from .trajectory import ArctanTrajectory

#: Model classes by the config's ``system`` name.
SYSTEMS: dict[str, Callable[..., NatCoordModel]] = {
    "cartpole": CartPoleModel,
    "crane_hoist": CraneHoistModel,
}

_CONTROLLER_DEFAULTS: dict[str, Any] = {
    "Kp": [8.0, 0.8, 0.8],
    "Kd": [20.0, 4.0, 4.0],
    "h": 0.01,
    "tol_residual": 1e-9,
    "tol_step": 1e-9,
    "max_iterations": 20,
}
_PLANT_DEFAULTS: dict[str, Any] = {"alpha": 5.0, "beta": 5.0, "force_limit": None, "substeps": 2}
_TOP_KEYS = {"name", "system", "model", "controller", "plant", "trajectory"}


def _section(data: dict[str, Any], key: str, defaults: dict[str, Any] | None) -> dict[str, Any]:
    raw = data.get(key, {})
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ValueError(f"{key} must be a mapping; got {raw!r}")
    if defaults is not None:
        unknown = set(raw) - set(defaults)
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in {key}; allowed: {sorted(defaults)}")
        merged = dict(defaults)
        merged.update(raw)
        return merged
    return dict(raw)


@dataclass(frozen=True)
class Config:
    """One run: system, model parameters, controller, plant and trajectory (see module docstring)."""

    name: str = "unbounded"
    system: str = "cartpole"
    model: dict[str, float] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=lambda: dict(_CONTROLLER_DEFAULTS))
    plant: dict[str, Any] = field(default_factory=lambda: dict(_PLANT_DEFAULTS))
    trajectory: Any = field(default_factory=ArctanTrajectory)  # the system's path type

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "/" in self.name:
            raise ValueError(f"name must be a non-empty string without '/'; got {self.name!r}")
        if self.system not in SYSTEMS:
            raise ValueError(f"system must be one of {sorted(SYSTEMS)}; got {self.system!r}")
        model = self.build_model()  # validates model.*
        c = self.controller
        gain_matrix("controller.Kp", c["Kp"], model.n, model.coordinate_names)
        gain_matrix("controller.Kd", c["Kd"], model.n, model.coordinate_names)
        positive("controller.h", c["h"])
        positive("controller.tol_residual", c["tol_residual"])
        positive("controller.tol_step", c["tol_step"])
        positive_int("controller.max_iterations", c["max_iterations"])
        p = self.plant
        non_negative("plant.alpha", p["alpha"])
        non_negative("plant.beta", p["beta"])
        check_force_limit(p["force_limit"], model.l, "plant.force_limit")
        positive_int("plant.substeps", p["substeps"])
        t = self.trajectory.time_grid(c["h"])  # duration must be a multiple of h
        try:  # refuse, now, a trajectory without an oscillation-free analytical reference
            model.analytical_reference(self.trajectory, t[:: max(1, t.size // 300)])
        except NotImplementedError:
            pass

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Build from a plain mapping (as loaded from YAML); see the module docstring."""
        if not isinstance(data, dict):
            raise ValueError(f"a config must be a mapping; got {type(data).__name__}")
        unknown = set(data) - _TOP_KEYS
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in config; allowed: {sorted(_TOP_KEYS)}")
        traj = data.get("trajectory", {}) or {}
        system = data.get("system", "cartpole")
        if system not in SYSTEMS:
            raise ValueError(f"system must be one of {sorted(SYSTEMS)}; got {system!r}")
        parse = getattr(SYSTEMS[system], "trajectory_from_dict", ArctanTrajectory.from_dict)
        return cls(
            name=data.get("name", "unbounded"),
            system=data.get("system", "cartpole"),
            model=_section(data, "model", None),
            controller=_section(data, "controller", _CONTROLLER_DEFAULTS),
            plant=_section(data, "plant", _PLANT_DEFAULTS),
            trajectory=parse(traj),
        )

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> Config:
        """Load and validate a YAML file; the case name defaults to the file's stem."""
        import yaml

        with open(path, encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
        if not isinstance(data, dict):
            raise ValueError(f"{path}: a config must be a mapping at the top level")
        data = dict(data)
        data.setdefault("name", os.path.splitext(os.path.basename(os.fspath(path)))[0])
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from None

    def to_dict(self) -> dict[str, Any]:
        """The resolved config as plain data (JSON/YAML-friendly)."""
        return {
            "name": self.name,
            "system": self.system,
            "model": self.build_model().as_dict(),
            "controller": {
                k: (np.asarray(v).tolist() if k in ("Kp", "Kd") else v) for k, v in self.controller.items()
            },
            "plant": copy.deepcopy(self.plant),
            "trajectory": self.trajectory.to_dict(),
        }

    # ------------------------------------------------------------------ objects
    def build_model(self) -> NatCoordModel:
        """The model with this config's parameters (raises ``ValueError`` naming model.<key>)."""
        cls = SYSTEMS[self.system]
        allowed = list(cls.param_names)
        unknown = set(self.model) - set(allowed)
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in model; allowed: {allowed}")
        return cls(**self.model)

    def build_controller(self, model: NatCoordModel | None = None) -> ComputedTorqueController:
        """The computed-torque controller on the (nominal) ``model``."""
        model = model or self.build_model()
        return ComputedTorqueController(model, **self.controller)

    def build_plant(self, model: NatCoordModel | None = None) -> Plant:
        """The Baumgarte plant simulating ``model`` (default: this config's model)."""
        model = model or self.build_model()
        return Plant(model, h=self.controller["h"], **self.plant)

    @property
    def h(self) -> float:
        """Control period [s]."""
        return float(self.controller["h"])
