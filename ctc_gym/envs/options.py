"""The environments' arguments, validated once: :func:`parse_options` turns the keyword
arguments of ``gymnasium.make`` (or of the env classes) into a frozen :class:`EnvOptions`, or
raises a one-line ``ValueError`` naming the argument and its range. Also what an id fixes
(:func:`take_id_arguments`) and the per-episode draws of ``randomize_plant`` (:func:`draw_plant`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .. import schema
from .._validation import bounded_int, checked_mapping, finite_float, in_range, short_repr
from ..models import DEFAULT_SYSTEM
from ..models.base import NatCoordModel, System, get_system
from ..plant import check_force_limit
from ..trajectory import ArctanTrajectory, Move

_KNOWN_KWARGS = (
    "system",
    "model",
    "controller",
    "plant",
    "force_limit",
    "force_scale",
    "residual_scale",
    "trajectory",
    "randomize_trajectory",
    "plant_params",
    "friction",
    "actuator_delay_steps",
    "sensor_noise",
    "reward_weights",
    "preview_steps",
    "preview_dt",
    "max_tracking_error",
    "max_constraint_residual",
    "render_mode",
    "action_dtype",
    "randomize_plant",
    "observation_filters",
    "estimator",
)
_CONTROLLER_KEYS = {"Kp", "Kd", "h", "tol_residual", "tol_step", "max_iterations"}
_PLANT_KEYS = {"alpha", "beta", "substeps"}
#: The ``randomize_trajectory`` ranges, in the order each reset draws them.
RANDOM_KEYS = ("distance", "steepness", "center")
#: Ranges used when ``randomize_trajectory=True``.
DEFAULT_RANDOMIZATION = {"distance": (0.5, 1.0), "steepness": (0.8, 1.5), "center": (4.0, 8.0)}

# Bounds of the numeric arguments (closed intervals), from physics and memory. Every accepted
# number has one; a value outside is refused at construction with the range in the message.
MAX_EPISODE_STEPS = 100_000  #: control steps per episode (duration / h)
# The settings a config shares (controller.*, plant.*) are declared once in ctc_gym.schema and
# checked by _setting().
FORCE_RANGE = schema.bounds("plant.force_limit")  #: force_limit, force_scale, residual_scale [N]
MAX_DELAY_STEPS = 1000  #: actuator_delay_steps
LIMIT_SCALE_RANGE = (1e-3, 1e3)  #: randomize_plant.force_limit.scale: a factor on the fixed bounds
MAX_PREVIEW_STEPS = 1000  #: preview_steps
MAX_OBSERVATION_FILTERS = 4  #: observation_filters: at most this many time constants
FILTER_TAU_MAX = 100.0  #: observation_filters: time constants in [controller.h, this] [s]
POSITION_NOISE_MAX = 0.1  #: sensor_noise.position [m]: small against the geometry
VELOCITY_NOISE_MAX = 1.0  #: sensor_noise.velocity [m/s]
WEIGHT_RANGE = (0.0, 1e3)  #: reward_weights.*
TRACKING_ERROR_RANGE = (1e-6, 100.0)  #: max_tracking_error [m]
CONSTRAINT_RESIDUAL_RANGE = (1e-12, 1.0)  #: max_constraint_residual [m]
MAX_NOISE_BYTES = 2 * 2**30  #: memory of one batch's sensor-noise table


def _setting(name: str, value: Any) -> Any:
    """``value`` of the shared run setting ``name`` (``ctc_gym.schema``), checked against its
    declared range (an integer setting accepts integers only)."""
    s = schema.SETTINGS[name]
    if s.integer:
        return bounded_int(name, value, int(s.low), int(s.high))
    return in_range(name, value, s.low, s.high)


@dataclass(frozen=True)
class PlantRandomization:
    """The validated ``randomize_plant`` ranges: what each reset draws for the simulated plant.

    ``params``: (name, low, high) per model parameter drawn uniformly; ``force_limit``: (low,
    high) [N] of a uniform limit (every input the same) or None (the fixed ``force_limit``);
    ``limit_scale``: (low, high) of a uniform factor on the env's fixed bounds (``force_lower``,
    ``force_upper``: asymmetric and per-input bounds keep their shape) or None;
    ``unbounded_probability``: the probability of no limit at all; ``delays``: the actuator
    delays [steps] drawn with equal probability, or None (the fixed one); ``noise_position``,
    ``noise_velocity``: (low, high) of the sensor-noise standard deviations [m, m/s], or None;
    ``nominal_probability``: the probability that an episode draws nothing and runs the env's
    fixed plant (its ``plant_params``, ``friction``, ``force_limit``, delay and noise).
    """

    params: tuple[tuple[str, float, float], ...]
    force_limit: tuple[float, float] | None
    unbounded_probability: float
    delays: tuple[int, ...] | None
    noise_position: tuple[float, float] | None
    noise_velocity: tuple[float, float] | None
    nominal_probability: float = 0.0
    limit_scale: tuple[float, float] | None = None


@dataclass(frozen=True)
class EnvOptions:
    """The validated constructor arguments of the environments (see the env docstring)."""

    system: System
    residual: bool
    nominal: NatCoordModel
    plant_model: NatCoordModel
    Kp: np.ndarray
    Kd: np.ndarray
    h: float
    tol_residual: float
    tol_step: float
    max_iterations: int
    alpha: float
    beta: float
    substeps: int
    force_limit: np.ndarray
    force_lower: np.ndarray
    force_upper: np.ndarray
    force_scale: float
    residual_scale: float
    trajectory: ArctanTrajectory
    randomize: dict[str, tuple[float, float]] | None
    delay: int
    noise_position: float
    noise_velocity: float
    reward_weights: np.ndarray
    preview_offsets: np.ndarray
    preview_dt: float
    max_tracking_error: float
    max_constraint_residual: float
    render_mode: str | None
    action_dtype: type = np.float64
    randomize_plant: PlantRandomization | None = None
    observation_filters: tuple[float, ...] = ()
    estimator: Any = None  #: an EstimatorSettings, or None (no estimator)
    kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def max_delay(self) -> int:
        """The longest actuator delay an episode can have [steps]."""
        r = self.randomize_plant
        return max(self.delay, max(r.delays)) if r is not None and r.delays else self.delay

    @property
    def noise_possible(self) -> bool:
        """Whether an episode can have sensor noise."""
        r = self.randomize_plant
        levels = [self.noise_position, self.noise_velocity]
        if r is not None:
            levels += [r.noise_position[1] if r.noise_position else 0.0]
            levels += [r.noise_velocity[1] if r.noise_velocity else 0.0]
        return max(levels) > 0

    @property
    def steps(self) -> int:
        """Control steps per episode (duration / h)."""
        return int(round(self.trajectory.duration / self.h))


def _observation_filters(value: Any, h: float) -> tuple[float, ...]:
    """``observation_filters``: None or a list of up to four distinct time constants [s]."""
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)) or len(value) > MAX_OBSERVATION_FILTERS:
        raise ValueError(
            f"observation_filters must be a list of at most {MAX_OBSERVATION_FILTERS} time constants [s]; "
            f"got {short_repr(value)}"
        )
    taus = tuple(in_range(f"observation_filters[{i}]", v, h, FILTER_TAU_MAX) for i, v in enumerate(value))
    if len(set(taus)) != len(taus):
        raise ValueError(f"observation_filters must be distinct; got {list(taus)}")
    return taus


def _estimator(value: Any) -> Any:
    """``estimator``: None, ``"kalman"``, ``"kalman+disturbance"`` or a mapping of settings
    (:func:`ctc_gym.estimation.parse_estimator`)."""
    from ..estimation import parse_estimator

    return parse_estimator(value)


#: The action dtype each registered version fixes.
VERSION_DTYPES = {"v0": "float64", "v1": "float32"}


def take_id_arguments(
    cls_name: str, system: str | None, fixed_residual: bool, kwargs: dict[str, Any]
) -> None:
    """Apply, in place, what a registered class and its id fix, refusing what contradicts them.

    A registered class (``CartPoleNatCoordEnv``, ...) fixes ``system`` and ``residual``; an id
    (``...-v1``, through the private ``_version`` that its registration passes) also fixes
    ``action_dtype``. Giving any of them to ``gymnasium.make``/``make_vec`` of the id is a
    one-line ``ValueError`` naming the argument (``system`` equal to the class's is accepted).
    """
    version = kwargs.pop("_version", None)
    if system is None:
        return
    if "residual" in kwargs:
        other = "the plain id" if fixed_residual else "the Residual id"
        raise ValueError(
            f"residual is fixed by {cls_name} (residual={fixed_residual}); use {other} instead of "
            f"residual={short_repr(kwargs['residual'])}"
        )
    if kwargs.setdefault("system", system) != system:
        raise ValueError(f"system must be {system!r} for {cls_name}; got {short_repr(kwargs['system'])}")
    if version is not None:
        if version not in VERSION_DTYPES:
            raise ValueError(f"unknown version {short_repr(version)}; known: {sorted(VERSION_DTYPES)}")
        if "action_dtype" in kwargs:
            raise ValueError(
                f"action_dtype is fixed by the id's version ({version}: {VERSION_DTYPES[version]}); got "
                f"action_dtype={short_repr(kwargs['action_dtype'])}"
            )
        kwargs["action_dtype"] = VERSION_DTYPES[version]


def parse_options(residual: bool, render_modes: list[str], **kwargs: Any) -> EnvOptions:
    """Validate the environment kwargs; raise ``ValueError`` naming the field on bad input."""
    unknown = set(kwargs) - set(_KNOWN_KWARGS)
    if unknown:
        raise ValueError(f"unknown argument(s) {sorted(unknown)}; allowed: {sorted(_KNOWN_KWARGS)}")
    system = kwargs.get("system", DEFAULT_SYSTEM)
    sys_ = get_system(system)
    if not sys_.environments:
        raise ValueError(f"system {system!r} has no environments yet (its servo outputs are not coordinates)")
    cls = sys_.model
    model_kw = checked_mapping("model", kwargs.get("model"), cls.param_names)
    nominal = cls(**model_kw, prefix="model")
    plant_kw = dict(nominal.as_dict())
    given_params = checked_mapping("plant_params", kwargs.get("plant_params"), cls.param_names)
    plant_kw.update(given_params)
    if kwargs.get("friction") and not sys_.friction:
        raise ValueError(f"friction: the {system} system has no friction to set")
    friction = checked_mapping("friction", kwargs.get("friction"), tuple(sys_.friction))
    for key, target in sys_.friction.items():
        if key in friction:
            if target in given_params:  # one value per parameter: never one silently ignored
                raise ValueError(
                    f"give {target} in friction or in plant_params, not both "
                    f"(friction.{key} = {short_repr(friction[key])}, "
                    f"plant_params.{target} = {short_repr(given_params[target])})"
                )
            plant_kw[target] = friction[key]
    try:
        plant_model = cls(**plant_kw, prefix="plant_params")
    except ValueError as exc:
        msg = str(exc)
        for key, target in sys_.friction.items():
            msg = msg.replace(f"plant_params.{target} ", f"friction.{key} ") if key in friction else msg
        raise ValueError(msg) from None

    ctrl = {
        "Kp": cls.default_gains[0],
        "Kd": cls.default_gains[1],
        **schema.defaults("controller"),
    }
    ctrl.update(checked_mapping("controller", kwargs.get("controller"), _CONTROLLER_KEYS))
    from .._validation import gain_matrix

    Kp = gain_matrix("controller.Kp", ctrl["Kp"], nominal.n, nominal.coordinate_names)
    Kd = gain_matrix("controller.Kd", ctrl["Kd"], nominal.n, nominal.coordinate_names)
    h = _setting("controller.h", ctrl["h"])
    plant = {k: v for k, v in schema.defaults("plant").items() if k in _PLANT_KEYS}
    plant.update(checked_mapping("plant", kwargs.get("plant"), _PLANT_KEYS))

    trajectory = parse_trajectory("trajectory", kwargs.get("trajectory"), cls, None)
    if trajectory.duration / h > MAX_EPISODE_STEPS + 0.5:  # before the time grid is allocated
        raise ValueError(
            f"trajectory.duration / controller.h must be at most {MAX_EPISODE_STEPS} steps; "
            f"got {trajectory.duration:g} s / {h:g} s = {trajectory.duration / h:.6g}"
        )
    steps = trajectory.time_grid(h).size - 1

    randomize = kwargs.get("randomize_trajectory")
    if randomize is not None and randomize is not False and not isinstance(randomize, (bool, dict)):
        raise ValueError(
            "randomize_trajectory must be None, True, False or a mapping of [low, high] ranges "
            f"{list(RANDOM_KEYS)}; got {short_repr(randomize)}"
        )
    if randomize not in (None, False) and not isinstance(trajectory, ArctanTrajectory):
        raise ValueError(
            f"randomize_trajectory is only available for single-coordinate arctan "
            f"paths; the {system} path has {nominal.l} coordinates"
        )
    if randomize is True:
        randomize = dict(DEFAULT_RANDOMIZATION)
    elif randomize is None or randomize is False:
        randomize = None
    else:
        randomize = checked_mapping("randomize_trajectory", randomize, RANDOM_KEYS)
        filled = {}
        for key in RANDOM_KEYS:
            rng = randomize.get(key, DEFAULT_RANDOMIZATION[key])
            if not isinstance(rng, (list, tuple)) or len(rng) != 2:
                raise ValueError(
                    f"randomize_trajectory.{key} must be a [low, high] pair; got {short_repr(rng)}"
                )
            lo = finite_float(f"randomize_trajectory.{key}[0]", rng[0])
            hi = finite_float(f"randomize_trajectory.{key}[1]", rng[1])
            if hi < lo:
                raise ValueError(f"randomize_trajectory.{key} must have low <= high; got {rng!r}")
            filled[key] = (lo, hi)
        if filled["steepness"][0] <= 0:
            raise ValueError("randomize_trajectory.steepness must be > 0")
        randomize = filled

    delay = bounded_int("actuator_delay_steps", kwargs.get("actuator_delay_steps", 0), 0, MAX_DELAY_STEPS)
    noise = checked_mapping("sensor_noise", kwargs.get("sensor_noise"), ("position", "velocity"))
    weights = {"tracking": 1.0, "swing": 0.1, "effort": 0.01}
    weights.update(checked_mapping("reward_weights", kwargs.get("reward_weights"), tuple(weights)))
    for key, val in weights.items():
        weights[key] = in_range(f"reward_weights.{key}", val, *WEIGHT_RANGE)
    preview_steps = bounded_int("preview_steps", kwargs.get("preview_steps", 10), 0, MAX_PREVIEW_STEPS)
    preview_dt = in_range("preview_dt", kwargs.get("preview_dt", 0.1), h, trajectory.duration)
    stride = preview_dt / h
    if abs(stride - round(stride)) > 1e-9 or round(stride) < 1:
        raise ValueError(
            f"preview_dt ({preview_dt:g} s) must be a positive multiple of controller.h ({h:g} s)"
        )
    offsets = np.arange(1, int(preview_steps) + 1, dtype=np.int64) * int(round(stride))
    if offsets.size and offsets[-1] > steps:
        raise ValueError(
            f"preview_steps × preview_dt ({offsets[-1] * h:g} s) must be at most the episode's "
            f"duration ({trajectory.duration:g} s)"
        )
    limits = _force_bounds(kwargs.get("force_limit"), nominal)
    render_mode = kwargs.get("render_mode")
    if render_mode is not None and (not isinstance(render_mode, str) or render_mode not in render_modes):
        raise ValueError(f"render_mode must be None or one of {render_modes}; got {short_repr(render_mode)}")
    opts = EnvOptions(
        system=sys_,
        residual=residual,
        nominal=nominal,
        plant_model=plant_model,
        Kp=Kp,
        Kd=Kd,
        h=h,
        tol_residual=_setting("controller.tol_residual", ctrl["tol_residual"]),
        tol_step=_setting("controller.tol_step", ctrl["tol_step"]),
        max_iterations=_setting("controller.max_iterations", ctrl["max_iterations"]),
        alpha=_setting("plant.alpha", plant["alpha"]),
        beta=_setting("plant.beta", plant["beta"]),
        substeps=_setting("plant.substeps", plant["substeps"]),
        force_limit=limits[0],
        force_lower=limits[1],
        force_upper=limits[2],
        force_scale=in_range("force_scale", kwargs.get("force_scale", cls.default_force_scale), *FORCE_RANGE),
        residual_scale=in_range(
            "residual_scale", kwargs.get("residual_scale", cls.default_residual_scale()), *FORCE_RANGE
        ),
        trajectory=trajectory,
        randomize=randomize,
        delay=int(delay),
        noise_position=in_range("sensor_noise.position", noise.get("position", 0.0), 0.0, POSITION_NOISE_MAX),
        noise_velocity=in_range("sensor_noise.velocity", noise.get("velocity", 0.0), 0.0, VELOCITY_NOISE_MAX),
        reward_weights=np.array([weights["tracking"], weights["swing"], weights["effort"]]),
        preview_offsets=offsets,
        preview_dt=preview_dt,
        max_tracking_error=in_range(
            "max_tracking_error", kwargs.get("max_tracking_error", 1.0), *TRACKING_ERROR_RANGE
        ),
        max_constraint_residual=in_range(
            "max_constraint_residual", kwargs.get("max_constraint_residual", 1e-3), *CONSTRAINT_RESIDUAL_RANGE
        ),
        render_mode=render_mode,
        action_dtype=_action_dtype(kwargs.get("action_dtype", "float64")),
        randomize_plant=parse_plant_randomization(
            kwargs.get("randomize_plant"), cls, plant_model.as_dict(), limits[1], limits[2]
        ),
        observation_filters=_observation_filters(kwargs.get("observation_filters"), h),
        estimator=_estimator(kwargs.get("estimator")),
        kwargs=dict(kwargs),
    )
    plants = [plant_model]
    if opts.randomize_plant is not None:
        plants = _parameter_corners(plant_model, opts.randomize_plant)
    if randomize is not None:  # the hardest corner must have a reference, or refuse now
        corner = ArctanTrajectory(
            x0=trajectory.x0,
            duration=trajectory.duration,
            moves=(
                Move(
                    max(abs(randomize["distance"][0]), abs(randomize["distance"][1])),
                    randomize["steepness"][1],
                    0.5 * trajectory.duration,
                ),
            ),
        )
        for pm in plants:
            try:
                pm.analytical_reference(corner, corner.time_grid(h))  # with off-grid checks
            except ValueError as exc:
                raise ValueError(
                    f"randomize_trajectory: the fastest move in the ranges is refused: {exc}"
                ) from None
    else:  # refuse, now, a trajectory without an oscillation-free reference (off-grid checks)
        for pm in plants:
            try:
                pm.analytical_reference(trajectory, trajectory.time_grid(h))
            except ValueError as exc:
                if pm is plant_model:
                    raise
                raise ValueError(
                    f"randomize_plant: the plant {pm!r} in the ranges is refused: {exc}"
                ) from None
    return opts


_PLANT_EXTRAS = ("force_limit", "actuator_delay_steps", "sensor_noise", "nominal_probability")


def _range_pair(name: str, value: Any, low: float, high: float) -> tuple[float, float]:
    """A validated [lo, hi] pair inside [low, high]."""
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"{name} must be a [low, high] pair; got {short_repr(value)}")
    lo = in_range(f"{name}[0]", value[0], low, high)
    hi = in_range(f"{name}[1]", value[1], low, high)
    if hi < lo:
        raise ValueError(f"{name} must have low <= high; got {short_repr(value)}")
    return lo, hi


def parse_plant_randomization(
    raw: Any,
    cls: type[NatCoordModel],
    fixed: dict[str, float],
    force_lower: np.ndarray | None = None,
    force_upper: np.ndarray | None = None,
) -> PlantRandomization | None:
    """Validate ``randomize_plant`` for a model class ``cls`` whose fixed plant parameters are
    ``fixed``; every corner of the parameter ranges must make a valid model. ``force_lower``,
    ``force_upper`` (l,) [N]: the env's fixed bounds, which ``force_limit.scale`` scales (None:
    unbounded)."""
    if force_lower is None or force_upper is None:
        force_lower = force_upper = np.array([np.inf])
    if raw is None:
        return None
    raw = checked_mapping("randomize_plant", raw, tuple(cls.param_names) + _PLANT_EXTRAS)
    params = []
    for name in cls.param_names:  # the model's order: the order of the draws
        if name in raw:
            params.append((name, *_range_pair(f"randomize_plant.{name}", raw[name], -np.inf, np.inf)))
    for corner in ({n: lo for n, lo, _ in params}, {n: hi for n, _, hi in params}):
        cls(**dict(fixed, **corner), prefix="randomize_plant")  # the model's own ranges
    limit, scale, p_unbounded = None, None, 0.0
    if "force_limit" in raw:
        fl = checked_mapping(
            "randomize_plant.force_limit", raw["force_limit"], ("range", "scale", "unbounded_probability")
        )
        if ("range" in fl) == ("scale" in fl):
            raise ValueError(
                "randomize_plant.force_limit needs a range: [low, high] [N] (the same limit on every "
                "input) or a scale: [low, high] (a factor on the env's force_limit bounds), not both"
            )
        if "range" in fl:
            limit = _range_pair("randomize_plant.force_limit.range", fl["range"], *FORCE_RANGE)
        else:
            scale = _range_pair("randomize_plant.force_limit.scale", fl["scale"], *LIMIT_SCALE_RANGE)
            if not (np.all(np.isfinite(force_lower)) and np.all(np.isfinite(force_upper))):
                raise ValueError(
                    "randomize_plant.force_limit.scale scales the env's force_limit bounds: give a "
                    "finite force_limit for every input"
                )
        p_unbounded = in_range(
            "randomize_plant.force_limit.unbounded_probability",
            fl.get("unbounded_probability", 0.0),
            0.0,
            1.0,
        )
    delays = None
    if "actuator_delay_steps" in raw:
        d = raw["actuator_delay_steps"]
        if not isinstance(d, (list, tuple)) or not d:
            raise ValueError(
                "randomize_plant.actuator_delay_steps must be a non-empty list of integers; "
                f"got {short_repr(d)}"
            )
        delays = tuple(
            int(bounded_int(f"randomize_plant.actuator_delay_steps[{i}]", v, 0, MAX_DELAY_STEPS))
            for i, v in enumerate(d)
        )
    noise = checked_mapping("randomize_plant.sensor_noise", raw.get("sensor_noise"), ("position", "velocity"))
    npos = nvel = None
    if "position" in noise:
        npos = _range_pair(
            "randomize_plant.sensor_noise.position", noise["position"], 0.0, POSITION_NOISE_MAX
        )
    if "velocity" in noise:
        nvel = _range_pair(
            "randomize_plant.sensor_noise.velocity", noise["velocity"], 0.0, VELOCITY_NOISE_MAX
        )
    p_nominal = in_range("randomize_plant.nominal_probability", raw.get("nominal_probability", 0.0), 0.0, 1.0)
    return PlantRandomization(tuple(params), limit, p_unbounded, delays, npos, nvel, p_nominal, scale)


def _parameter_corners(opts_plant: NatCoordModel, r: PlantRandomization) -> list[NatCoordModel]:
    """The plants at the corners of the randomised parameter box (at most 64; beyond that the
    extremes of each parameter with the others at their fixed values)."""
    cls, fixed = type(opts_plant), opts_plant.as_dict()
    ranges = [(n, lo, hi) for n, lo, hi in r.params if hi > lo]
    if len(ranges) <= 6:
        corners = [{}]
        for name, lo, hi in ranges:
            corners = [dict(c, **{name: v}) for c in corners for v in (lo, hi)]
    else:
        corners = [{name: v} for name, lo, hi in ranges for v in (lo, hi)]
    fixed_draws = {n: lo for n, lo, hi in r.params if hi == lo}
    return [cls(**dict(fixed, **fixed_draws, **c), prefix="randomize_plant") for c in corners]


def draw_plant(opts: EnvOptions, rng: np.random.Generator) -> dict[str, Any]:
    """One episode's simulated plant under ``randomize_plant`` (draws from ``rng`` in this order:
    the parameters in the model's order, the force limit (unbounded or not, then its value or
    its scale: then ``bounds`` holds the scaled (lower, upper) (l,) [N] pair), the
    delay, the two noise levels; only what is randomised is drawn). With a ``nominal_probability``
    p > 0 one uniform draw comes first: below p the episode draws nothing more and runs the fixed
    plant."""
    r = opts.randomize_plant
    if r.nominal_probability > 0 and float(rng.uniform()) < r.nominal_probability:
        return {
            "model": opts.plant_model,
            "force_limit": opts.force_limit.copy(),
            "bounds": (opts.force_lower.copy(), opts.force_upper.copy()),
            "delay": opts.delay,
            "noise": (opts.noise_position, opts.noise_velocity),
        }
    values = opts.plant_model.as_dict()
    for name, lo, hi in r.params:
        values[name] = float(rng.uniform(lo, hi))
    model = type(opts.plant_model)(**values, prefix="randomize_plant")
    limit, bounds = opts.force_limit, None
    if r.force_limit is not None:
        unbounded = r.unbounded_probability > 0 and float(rng.uniform()) < r.unbounded_probability
        value = float(rng.uniform(*r.force_limit))
        limit = np.full(opts.nominal.l, np.inf if unbounded else value)
    elif r.limit_scale is not None:
        unbounded = r.unbounded_probability > 0 and float(rng.uniform()) < r.unbounded_probability
        factor = float(rng.uniform(*r.limit_scale))
        if unbounded:
            limit = np.full(opts.nominal.l, np.inf)
        else:
            bounds = (factor * opts.force_lower, factor * opts.force_upper)
            limit = np.maximum(-bounds[0], bounds[1])
    delay = opts.delay if r.delays is None else int(r.delays[int(rng.integers(len(r.delays)))])
    npos = opts.noise_position if r.noise_position is None else float(rng.uniform(*r.noise_position))
    nvel = opts.noise_velocity if r.noise_velocity is None else float(rng.uniform(*r.noise_velocity))
    out = {"model": model, "force_limit": limit, "delay": delay, "noise": (npos, nvel)}
    if bounds is not None:
        out["bounds"] = bounds
    return out


def _force_bounds(raw: Any, model: NatCoordModel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``force_limit``: None (unbounded), a number or a list of l numbers (|u_i| ≤ F_max,i), or
    a mapping ``{lower: [...], upper: [...]}`` of l numbers each (lower_i < upper_i, e.g. a rotor's
    [0, T_max]). Returns (the symmetric limit max(|lower|, |upper|), lower, upper), each (l,) [N]."""
    l, top = model.l, FORCE_RANGE[1]  # noqa: E741
    if not isinstance(raw, dict):
        limit = check_force_limit(raw, l, "force_limit", top, FORCE_RANGE[0])
        return limit, -limit, limit.copy()
    bounds = checked_mapping("force_limit", raw, ("lower", "upper"))
    if set(bounds) != {"lower", "upper"}:
        raise ValueError("force_limit as a mapping needs both lower and upper: lists of one bound per input")
    out = {}
    for key in ("lower", "upper"):
        vals = bounds[key]
        if not isinstance(vals, (list, tuple)) or len(vals) != l:
            raise ValueError(f"force_limit.{key} must be a list of {l} numbers; got {short_repr(vals)}")
        out[key] = np.array([in_range(f"force_limit.{key}[{i}]", v, -top, top) for i, v in enumerate(vals)])
    lo, hi = out["lower"], out["upper"]
    bad = np.flatnonzero(~(lo < hi))
    if bad.size:
        i = int(bad[0])
        raise ValueError(
            f"force_limit.lower[{i}] must be below force_limit.upper[{i}]; got {lo[i]:g} >= {hi[i]:g}"
        )
    return np.maximum(-lo, hi), lo, hi


def parse_trajectory(name: str, raw: Any, cls: type[NatCoordModel], duration: float | None) -> Any:
    """A trajectory from a config mapping (the system's schema; ``duration`` the default for a
    missing one, None for the system's own) or a trajectory object of the system's kind."""
    default = cls.trajectory_from_dict({})
    if raw is None and duration is None:
        return default
    if isinstance(raw, dict):
        data = dict(raw) if duration is None else dict(raw, duration=raw.get("duration", duration))
        return cls.trajectory_from_dict(data)
    if isinstance(raw, type(default)):
        return raw
    raise ValueError(
        f"{name} must be a mapping (the {type(default).__name__} schema) or a "
        f"{type(default).__name__}; got {short_repr(raw)}"
    )


def _action_dtype(value: Any) -> type:
    """``action_dtype``: "float64" (the -v0 ids) or "float32" (the -v1 ids, Gymnasium's MuJoCo
    convention)."""
    if value in ("float64", np.float64):
        return np.float64
    if value in ("float32", np.float32):
        return np.float32
    raise ValueError(f"action_dtype must be 'float32' or 'float64'; got {short_repr(value)}")


def real_array(name: str, value: Any) -> np.ndarray:
    """``value`` as a float64 array; ``ValueError`` naming ``name`` unless it holds real numbers
    (complex numbers, strings, mappings and other objects are refused, not converted)."""
    try:
        arr = np.asarray(value)
    except Exception:  # numpy raises all kinds of errors on odd objects
        arr = None
    if arr is None or arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be real numbers; got {short_repr(value)}")
    return arr.astype(np.float64, copy=False)
