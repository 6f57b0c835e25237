"""The run settings shared by a config file (:class:`ctc_gym.config.Config`) and the environments
(:func:`ctc_gym.envs.options.parse_options`): each declared once, with its default, its closed
range, its unit and what it means.

Both readers take their defaults and their bounds from :data:`SETTINGS`, and their error
messages name the setting and this range, so a number accepted by one is accepted by the other.
The model's own parameters are declared with each system (``ctc_gym.models``); the arguments
that only an environment has (delay, noise, rewards, ...) are bounded in
:mod:`ctc_gym.envs.options`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Setting:
    """One run setting: ``name`` as the config and the env arguments spell it (``section.key``),
    its ``default``, the closed range [``low``, ``high``] of accepted values, its ``unit`` ("" if
    dimensionless) and a one-line ``doc``. ``integer`` settings accept integers only."""

    name: str
    default: Any
    low: float
    high: float
    unit: str
    doc: str
    integer: bool = False

    @property
    def key(self) -> str:
        """The name within its section (``"h"`` for ``"controller.h"``)."""
        return self.name.rsplit(".", 1)[-1]

    @property
    def range(self) -> tuple[float, float]:
        return (self.low, self.high)


#: Every shared run setting by name.
SETTINGS: dict[str, Setting] = {
    s.name: s
    for s in (
        Setting("controller.h", 0.01, 1e-4, 0.1, "s", "control period (the backward-Euler step)"),
        Setting(
            "controller.tol_residual",
            1e-9,
            1e-15,
            1e-3,
            "",
            "Newton converges when no residual entry exceeds this in magnitude",
        ),
        Setting(
            "controller.tol_step",
            1e-9,
            1e-15,
            1e-3,
            "",
            "and when no relative step abs(Δw_i) / (1 + abs(w_i)) exceeds this",
        ),
        Setting(
            "controller.max_iterations", 20, 1, 1000, "", "Newton iterations per control step", integer=True
        ),
        Setting("plant.alpha", 5.0, 0.0, 1e3, "1/s", "Baumgarte stabilisation α of the plant"),
        Setting("plant.beta", 5.0, 0.0, 1e3, "1/s", "Baumgarte stabilisation β of the plant"),
        Setting(
            "plant.force_limit",
            None,
            1e-6,
            1e4,
            "N (N·m for a torque)",
            "input bound, every finite entry (null: unbounded)",
        ),
        Setting("plant.substeps", 2, 1, 1000, "", "RK4 substeps of the plant per control step", integer=True),
    )
}


def defaults(section: str) -> dict[str, Any]:
    """The defaults of one section (``"controller"`` or ``"plant"``) by key."""
    return {s.key: s.default for s in SETTINGS.values() if s.name.startswith(section + ".")}


def bounds(name: str) -> tuple[float, float]:
    """The closed range of setting ``name``."""
    return SETTINGS[name].range
