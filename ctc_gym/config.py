"""Validated run configuration, loaded from YAML.

Schema (every key optional; defaults are the paper's, Fig. 3), with the cart-pole as the example::

    name: unbounded                 # case name used for output files
    system: cartpole                # which model (see SYSTEMS; default DEFAULT_SYSTEM)
    model: {m1: 1.0, m2: 1.0, L: 1.0, g: 9.81}              # + viscous, coulomb, coulomb_smoothing
    # (system: crane_hoist: model {m1, m2, m_w, g, ...}; trajectory {duration, x2: {x0, moves},
    #  z2: {x0, moves}}, see the bundled case ctc_gym/configs/crane_hoist.yaml)
    controller: {Kp: [8.0, 0.8, 0.8], Kd: [20.0, 4.0, 4.0], h: 0.01,   # Kp, Kd: the system's
                 tol_residual: 1.0e-9, tol_step: 1.0e-9, max_iterations: 20}   # default_gains
    plant: {alpha: 5.0, beta: 5.0, force_limit: null, substeps: 2}
    trajectory: {x0: 0.0, duration: 15.0, moves: [{distance: 1.0, steepness: 1.5, center: 6.0}]}

An unknown key, a value of the wrong type or out of range raises ``ValueError`` naming the field
(``controller.Kp``, ``trajectory.moves[0].steepness``, ...) and what is allowed. Every number has
a bound (see ``BOUNDS``); a run has at most ``MAX_STEPS`` control instants (duration / h + 1).

:meth:`Config.from_yaml` takes a path or the name of a bundled case (``"paper"``,
``"paper_saturated"``, ``"crane_hoist"``; see :mod:`ctc_gym.configs`). YAML is read with a safe
loader that also refuses documents over ``MAX_YAML_BYTES``, nesting deeper than ``MAX_YAML_DEPTH``
and aliases that expand to more than ``MAX_YAML_NODES`` nodes (no "billion laughs").
"""

from __future__ import annotations

import copy
import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from . import _bundled, schema
from ._validation import gain_matrix, in_range
from ._yaml import MAX_YAML_BYTES, MAX_YAML_DEPTH, _clip, load_yaml_text
from .controller import ComputedTorqueController
from .models import DEFAULT_SYSTEM, REGISTRY
from .models.base import NatCoordModel
from .plant import Plant, check_force_limit
from .trajectory import ArctanTrajectory


class _Systems(Mapping):
    """Model classes by the config's ``system`` name: a view of the system registry."""

    def __getitem__(self, name: str) -> type[NatCoordModel]:
        return REGISTRY[name].model

    def __iter__(self):
        return iter(REGISTRY)

    def __len__(self) -> int:
        return len(REGISTRY)


#: Model classes by the config's ``system`` name (every registered system).
SYSTEMS: Mapping[str, type[NatCoordModel]] = _Systems()

#: Kp, Kd: each system's ``default_gains`` (see _controller_defaults).
_CONTROLLER_DEFAULTS: dict[str, Any] = schema.defaults("controller")
_PLANT_DEFAULTS: dict[str, Any] = schema.defaults("plant")
_TOP_KEYS = {"name", "system", "model", "controller", "plant", "trajectory"}

#: Closed ranges [low, high] of every number a config accepts (SI units). Model parameters not
#: listed here get ``BOUNDS["model.*"]``; moves are checked per move (``trajectory.moves[j].*``).
BOUNDS: dict[str, tuple[float, float]] = {
    # model.<parameter>: the system's own ranges, checked when the model is built (each model
    # class declares its parameters' ranges); this one only keeps every number finite and sane.
    "model.*": (-1e6, 1e6),
    "controller.Kp": (-1e6, 1e6),  # every entry
    "controller.Kd": (-1e6, 1e6),  # every entry
    # controller.h, .tol_residual, .tol_step, .max_iterations, plant.*: ctc_gym.schema (below)
    "trajectory.duration": (1e-3, 1e5),  # s
    "trajectory.x0": (-1e3, 1e3),  # m
    "trajectory.distance": (-1e3, 1e3),  # m
    "trajectory.steepness": (1e-6, 1e3),  # 1/s
    "trajectory.center": (-1e5, 1e5),  # s
    **{name: setting.range for name, setting in schema.SETTINGS.items()},
}
#: Most control instants (duration / h + 1) in one run: bounds memory and run time.
MAX_STEPS = 200_001
#: Most moves per path and most entries of any list in a config.
MAX_LIST = 100
#: A config's name: the stem of its output files.
NAME_PATTERN = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.+=-]{0,63}")


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (error messages never print huge values)."""
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _check_plain(value: Any, where: str, depth: int = 0) -> None:
    """Keys are strings, lists have at most ``MAX_LIST`` entries, integers fit a float."""
    if depth > MAX_YAML_DEPTH:
        raise ValueError(f"{where or 'config'}: nested deeper than {MAX_YAML_DEPTH} levels")
    if isinstance(value, dict):
        for k, v in value.items():
            if not isinstance(k, str):
                raise ValueError(f"{where or 'config'}: keys must be strings; got {_short(k)}")
            _check_plain(v, f"{where}.{k}" if where else k, depth + 1)
    elif isinstance(value, (list, tuple)):
        if len(value) > MAX_LIST:
            raise ValueError(f"{where} has {len(value)} entries; at most {MAX_LIST} allowed")
        for j, v in enumerate(value):
            _check_plain(v, f"{where}[{j}]", depth + 1)
    elif isinstance(value, int) and not isinstance(value, bool) and abs(value) > 2**53:
        raise ValueError(f"{where} must be a number of magnitude <= 2**53; got {_short(value)}")


def _bounded(name: str, value: Any, key: str | None = None) -> float:
    low, high = BOUNDS[key or name]
    return in_range(name, value, low, high)


def _bounded_int(name: str, value: Any) -> int:
    low, high = (int(b) for b in BOUNDS[name])
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not low <= value <= high:
        raise ValueError(f"{name} must be an integer in [{low}, {high}]; got {_short(value)}")
    return int(value)


def _check_path(traj: Any, prefix: str) -> None:
    """Bounds of an arctan path (``x0``, ``moves[j].{distance, steepness, center}``)."""
    _bounded(f"{prefix}.x0", traj.x0, "trajectory.x0")
    if len(traj.moves) > MAX_LIST:
        raise ValueError(f"{prefix}.moves has {len(traj.moves)} moves; at most {MAX_LIST} allowed")
    for j, mv in enumerate(traj.moves):
        for attr in ("distance", "steepness", "center"):
            _bounded(f"{prefix}.moves[{j}].{attr}", getattr(mv, attr), f"trajectory.{attr}")


def _controller_defaults(system: str) -> dict[str, Any]:
    """The controller defaults with the system's own ``default_gains`` (Kp, Kd)."""
    gains = SYSTEMS[system].default_gains
    return {"Kp": list(gains[0]), "Kd": list(gains[1]), **_CONTROLLER_DEFAULTS}


def _section(data: dict[str, Any], key: str, defaults: dict[str, Any] | None) -> dict[str, Any]:
    raw = data.get(key, {})
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ValueError(f"{key} must be a mapping; got {_short(raw)}")
    if defaults is not None:
        unknown = set(raw) - set(defaults)
        if unknown:
            raise ValueError(f"unknown key(s) {sorted(unknown)} in {key}; allowed: {sorted(defaults)}")
        merged = dict(defaults)
        merged.update(raw)
        return merged
    return dict(raw)


def _check_system(system: Any) -> str:
    if not isinstance(system, str) or system not in SYSTEMS:
        raise ValueError(f"system must be one of {sorted(SYSTEMS)}; got {_short(system)}")
    return system


@dataclass(frozen=True)
class Config:
    """One run: system, model parameters, controller, plant and trajectory (see module docstring).

    ``controller`` and ``plant`` are completed with the defaults (the controller's gains are the
    system's ``default_gains``); every value is checked against ``BOUNDS``.
    """

    name: str = "unbounded"
    system: str = DEFAULT_SYSTEM
    model: dict[str, float] = field(default_factory=dict)
    controller: dict[str, Any] = field(default_factory=dict)
    plant: dict[str, Any] = field(default_factory=dict)
    trajectory: Any = None  # the system's path type; None: the system's default

    def __post_init__(self) -> None:
        try:
            self._validate()
        except ValueError as exc:
            raise ValueError(_clip(str(exc))) from None

    def _validate(self) -> None:
        if not isinstance(self.name, str) or not NAME_PATTERN.fullmatch(self.name):
            raise ValueError(
                "name must be 1 to 64 characters from A-Z a-z 0-9 _ . + = - (not starting with "
                f"'.', '+', '=' or '-'); got {_short(self.name)}"
            )
        system = _check_system(self.system)
        for key, defaults in (("controller", _controller_defaults(system)), ("plant", _PLANT_DEFAULTS)):
            section = _section({key: getattr(self, key)}, key, defaults)
            object.__setattr__(self, key, section)
        if self.trajectory is None:
            parse = getattr(SYSTEMS[system], "trajectory_from_dict", ArctanTrajectory.from_dict)
            object.__setattr__(self, "trajectory", parse({}))
        if not isinstance(self.model, dict):
            raise ValueError(f"model must be a mapping; got {_short(self.model)}")
        model = self.build_model()  # validates model.* by the model's own ranges (unknown keys, signs)
        for key, value in self.model.items():  # and a generic bound on any the model leaves open
            if key in SYSTEMS[system].param_names:
                _bounded(f"model.{key}", value, "model.*")
        c = self.controller
        for gain in ("Kp", "Kd"):
            arr = gain_matrix(f"controller.{gain}", c[gain], model.n, model.coordinate_names)
            low, high = BOUNDS[f"controller.{gain}"]
            if not np.all((arr >= low) & (arr <= high)):
                raise ValueError(
                    f"controller.{gain} entries must be in [{low:g}, {high:g}]; got {_short(arr.tolist())}"
                )
        h = _bounded("controller.h", c["h"])
        _bounded("controller.tol_residual", c["tol_residual"])
        _bounded("controller.tol_step", c["tol_step"])
        _bounded_int("controller.max_iterations", c["max_iterations"])
        p = self.plant
        _bounded("plant.alpha", p["alpha"])
        _bounded("plant.beta", p["beta"])
        limits = check_force_limit(p["force_limit"], model.l, "plant.force_limit")
        low, high = BOUNDS["plant.force_limit"]
        finite = limits[np.isfinite(limits)]
        if np.any((finite < low) | (finite > high)):
            raise ValueError(
                f"plant.force_limit must be null or in [{low:g}, {high:g}] N; got {_short(p['force_limit'])}"
            )
        _bounded_int("plant.substeps", p["substeps"])
        traj = self.trajectory
        duration = _bounded("trajectory.duration", traj.duration)
        components = getattr(traj, "components", None)
        if components is None:
            _check_path(traj, "trajectory")
        else:
            for cname, comp in zip(traj.names, components):
                _check_path(comp, f"trajectory.{cname}")
        steps = duration / h + 1
        if steps > MAX_STEPS + 0.5:
            raise ValueError(
                f"trajectory.duration / controller.h + 1 must be at most {MAX_STEPS} control instants; "
                f"got {math.floor(steps + 0.5)} ({duration:g} s / {h:g} s)"
            )
        t = traj.time_grid(h)  # duration must be a multiple of h
        try:  # refuse, now, a trajectory without an oscillation-free analytical reference
            model.analytical_reference(traj, t[:: max(1, t.size // 300)])
        except NotImplementedError:
            pass

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Config:
        """Build from a plain mapping (as loaded from YAML); see the module docstring."""
        if not isinstance(data, dict):
            raise ValueError(f"a config must be a mapping; got {type(data).__name__}")
        try:
            _check_plain(data, "")
            unknown = set(data) - _TOP_KEYS
            if unknown:
                raise ValueError(f"unknown key(s) {sorted(unknown)} in config; allowed: {sorted(_TOP_KEYS)}")
            system = _check_system(data.get("system", DEFAULT_SYSTEM))
            traj = data.get("trajectory")
            if traj is None:
                traj = {}
            if not isinstance(traj, dict):
                raise ValueError(
                    f"trajectory must be a mapping (omit it for the default); got {_short(traj)}"
                )
            parse = getattr(SYSTEMS[system], "trajectory_from_dict", ArctanTrajectory.from_dict)
            controller = _section(data, "controller", _controller_defaults(system))
            plant = _section(data, "plant", _PLANT_DEFAULTS)
            model = _section(data, "model", None)
            trajectory = parse(traj)
        except ValueError as exc:
            raise ValueError(_clip(str(exc))) from None
        return cls(
            name=data.get("name", "unbounded"),
            system=system,
            model=model,
            controller=controller,
            plant=plant,
            trajectory=trajectory,
        )

    @classmethod
    def from_yaml(cls, path: str | os.PathLike) -> Config:
        """Load and validate a YAML file, or the bundled case of that name (``"paper"``, ...).

        A plain name without a folder or suffix that names a bundled case (see
        :func:`ctc_gym.configs.case_names`) loads that case; anything else is a path. The case
        name defaults to the file's stem. Errors are one-line ``ValueError`` /
        ``FileNotFoundError`` messages starting with the path.
        """
        label = os.fspath(path)
        if isinstance(label, bytes):
            label = os.fsdecode(label)
        stem = os.path.splitext(os.path.basename(label))[0]
        bundled = _bundled.case_names()
        if isinstance(path, str) and path in bundled:
            text = _bundled.read_text(path)
        else:
            if not os.path.isfile(label):
                what = "a file" if os.path.exists(label) else "found"
                known = ", ".join(bundled)
                raise FileNotFoundError(
                    _clip(f"config {label!r} not {what}; give a YAML file or a bundled case ({known})")
                )
            with open(label, "rb") as fh:
                raw = fh.read(MAX_YAML_BYTES + 1)
            if len(raw) > MAX_YAML_BYTES:
                raise ValueError(f"{label}: the document is larger than {MAX_YAML_BYTES} bytes")
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise ValueError(f"{label}: not UTF-8 text (byte {exc.start})") from None
        data = load_yaml_text(text, label)
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ValueError(f"{label}: a config must be a mapping at the top level")
        data = dict(data)
        if "name" not in data and not NAME_PATTERN.fullmatch(stem):
            raise ValueError(
                _clip(
                    f"{label}: the file name {_short(stem)} is not a valid case name; set name: in the file"
                )
            )
        data.setdefault("name", stem)
        try:
            return cls.from_dict(data)
        except ValueError as exc:
            raise ValueError(_clip(f"{label}: {exc}")) from None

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
        """The computed-torque controller on the (nominal) ``model``: closed-form servo
        constraints, or their general form where the system's outputs are not coordinates."""
        model = model or self.build_model()
        system = REGISTRY[self.system]
        if system.servo is not None:
            from .servo import GeneralServoController

            return GeneralServoController(
                model, system.servo, servo_level=system.servo_level, **self.controller
            )
        return ComputedTorqueController(model, **self.controller)

    def build_plant(self, model: NatCoordModel | None = None) -> Plant:
        """The Baumgarte plant simulating ``model`` (default: this config's model)."""
        model = model or self.build_model()
        return Plant(model, h=self.controller["h"], **self.plant)

    @property
    def h(self) -> float:
        """Control period [s]."""
        return float(self.controller["h"])
