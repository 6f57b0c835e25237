"""The manual (class docstring) of each registered environment, written from its system's
declaration and the layouts, so that ``help()`` on every registered env is right for that system.
"""

from __future__ import annotations

import inspect

from .. import schema
from ..models.base import System
from . import core, options
from .layout import INFO_FLAGS, OBS_BOUND, info_fields, observation_fields


def _range(lo: int, hi: int) -> str:
    return f"{lo}" if hi == lo else f"{lo}–{hi}"


def _bound(x: float) -> str:
    if abs(x) >= OBS_BOUND:
        return f"{'−' if x < 0 else ''}1e6"
    return {3.141592653589793: "π", -3.141592653589793: "−π"}.get(x, f"{x:g}")


def _fmt(v: float) -> str:
    return f"{v:g}"


def _defaults(system: System) -> list[tuple[str, float, str]]:
    """(parameter, default, unit) of the system's model."""
    sig = inspect.signature(system.model.__init__)
    units = system.param_units or ("",) * len(system.model.param_names)
    return [(p, sig.parameters[p].default, u) for p, u in zip(system.model.param_names, units)]


def manual(system: System, residual: bool) -> str:
    """The Markdown manual of ``system``'s plain or residual environment."""
    opts = options.parse_options(residual, ["human", "rgb_array"], system=system.name, action_dtype="float32")
    m = opts.nominal
    env_id = f"{system.env_name(residual)}-{system.versions[-1]}"
    plain_id = f"{system.env_name(False)}-{system.versions[-1]}"
    inputs = ", ".join(f"{n} [{u}]" for n, u in zip(m.input_names, m.input_units))
    l = m.l  # noqa: E741
    out: list[str] = [f"{system.title}: ``{env_id}``.", "", "## Description", "", system.description, ""]
    out += [
        f"Simulated as the Baumgarte-stabilised DAE of natural coordinates (α = β = {opts.alpha:g} by "
        f"default), {opts.substeps} RK4 sub-steps per control period of {opts.h:g} s with the inputs "
        "held constant; scored against the exact analytical inverse dynamics of the *simulated* "
        f"plant. From the paper: {system.figure or 'a system of the same formalism'}.",
        "",
        "## Action Space",
        "",
    ]
    if residual:
        out.append(
            f"`Box(-1, 1, ({l},), float32)`: a normalised *residual* added to the inputs ({inputs}) of "
            "the backward-Euler computed-torque controller that runs inside the environment on the "
            "measured state with the nominal `model`: u = u_ctc + action · `residual_scale` "
            f"(default {opts.residual_scale:g}). A zero action reproduces the controller exactly."
        )
    else:
        out.append(
            f"`Box(-1, 1, ({l},), float32)`: the inputs ({inputs}) normalised by `force_scale` "
            f"(default {opts.force_scale:g}): u = action · force_scale."
        )
    out += [
        "",
        "The inputs are then saturated to `force_limit` when that is set. Out-of-range actions are "
        'clipped to the box and flagged in `info["action_clipped"]`; NaN or infinite actions raise '
        "`ValueError`.",
        "",
        "## Observation Space",
        "",
        f"`Box(low, high, ({sum(f.size for f in observation_fields(opts))},), float64)` (with the "
        "default preview); measured quantities include the sensor noise:",
        "",
        "| index | observation | unit | low | high |",
        "|---|---|---|---|---|",
    ]
    o = 0
    for f in observation_fields(opts):
        if f.size == 0:
            continue
        units = sorted(set(f.units), key=f.units.index)
        labels = ", ".join(f.labels) if f.size <= 6 else f"{f.labels[0]}, …, {f.labels[-1]}"
        out.append(
            f"| {_range(o, o + f.size - 1)} | {f.meaning}: {labels} | {', '.join(units)} | "
            f"{_bound(min(f.low))} | {_bound(max(f.high))} |"
        )
        o += f.size
    out += [
        "",
        "The first blocks (measured q, q̇ and the desired outputs with their two derivatives) are "
        "everything the computed-torque controller needs, so :class:`ctc_gym.policies."
        "ComputedTorquePolicy` acts from observations alone.",
        "",
        "## Rewards",
        "",
        "After each step, at the new instant (weights from `reward_weights`, defaults in brackets):",
        "",
    ]
    track = " + ".join(f"(({q.label} − {q.label}ᵈ) / {_fmt(q.scale)} {q.unit})²" for q in system.outputs)
    out.append(f"- `reward_tracking` = −w_tracking [{opts.reward_weights[0]:g}] · ({track})")
    term = system.derived_term
    if system.derived:
        derived = " + ".join(
            f"(({q.label} − {q.label}ᵃⁿ) / {_fmt(q.scale)} {q.unit})²" for q in system.derived
        )
        w = opts.reward_weights[1]
        out.append(f"- `{term}` = −w_swing [{w:g}] · ({derived}), ᵃⁿ the analytical reference")
    else:
        out.append(f"- `{term}` = 0 (the system declares no derived quantity)")
    out += [
        f"- `reward_effort` = −w_effort [{opts.reward_weights[2]:g}] · Σ (u_applied / force_scale)²",
        "",
        "The reward is their sum; each term is in `info`. True, not measured, positions are scored.",
    ]
    old = {new: o for new, o in system.aliases.items() if new.startswith("reward_")}
    if old:
        kept = ", ".join(f"`{o}` (= `{n}`)" for n, o in old.items())
        out.append(f"`info` also keeps the old name(s) {kept}: aliases, not terms of the sum.")
    out += [
        "",
        "## Starting State",
        "",
        "The analytical reference's own state at t = 0 (consistent with the motion, projected onto the "
        "constraints). The internal controller's desired state starts on its own (nominal) model's "
        "constraints, also when the simulated plant differs.",
        "",
        "## Episode End",
        "",
        f"- Truncation: at t = duration (`duration / h` steps; {opts.steps} by default), also without "
        "a `TimeLimit` wrapper.",
        '- Termination, with `info["termination_reason"]`: `"non_finite_state"`; '
        '`"constraint_violated"` when a constraint residual exceeds `max_constraint_residual` '
        f'({opts.max_constraint_residual:g}); `"output_off_path"` when an output is more than '
        f'`max_tracking_error` ({opts.max_tracking_error:g}) off its path; `"observation_out_of_bounds"` '
        "when an entry would leave ±1e6 (it is clipped to the bound). Observations are never NaN.",
    ]
    reasons = {new: o for new, o in system.aliases.items() if new in core.TERMINATION_REASONS.values()}
    if reasons:
        kept = "; ".join(f'`"{o}"` for `"{n}"`' for n, o in reasons.items())
        out.append(f'  The old name is also reported, as `info["{core.LEGACY_REASON_KEY}"]`: {kept}.')
    out += [
        "",
        "## Info",
        "",
        "| key | size | unit | meaning |",
        "|---|---|---|---|",
    ]
    for f in info_fields(opts):
        name = system.derived_term if f.name == core.LAYOUT_DERIVED_TERM else f.name
        out.append(f"| `{name}` | {f.size} | {', '.join(sorted(set(f.units)))} | {f.meaning} |")
        for new, o in system.aliases.items():
            if new == name:
                out.append(f"| `{o}` | {f.size} | {', '.join(sorted(set(f.units)))} | alias of `{new}` |")
    for key, kind, meaning in INFO_FLAGS:
        if residual or not key.startswith("newton"):
            out.append(f"| `{key}` | {kind} | | {meaning} |")
    if reasons:
        key = core.LEGACY_REASON_KEY
        out.append(f"| `{key}` | str | | the old name of `termination_reason` (only then) |")
    params = ", ".join(f"{p}: {d:g} {u}".rstrip() for p, d, u in _defaults(system))
    gains = m.default_gains
    out += [
        "",
        "## Arguments",
        "",
        "```python",
        f'gymnasium.make("ctc_gym:{env_id}", force_limit=...)',
        "```",
        "",
        "| argument | default | meaning |",
        "|---|---|---|",
        f"| `model` | `{{{params}}}` | the controller's nominal model |",
        "| `plant_params` | `{}` | the simulated plant's own parameters where they differ from `model` |",
        f"| `controller` | `{{Kp: {list(gains[0])}, Kd: {list(gains[1])}, h: {opts.h:g}}}` | gains per "
        "coordinate, period [s], Newton `tol_residual`, `tol_step`, `max_iterations` |",
        f"| `plant` | `{{alpha: {opts.alpha:g}, beta: {opts.beta:g}, substeps: {opts.substeps}}}` | "
        "Baumgarte parameters [1/s], RK4 sub-steps |",
        "| `force_limit` | `None` | saturation |u_i| ≤ F_max [input units]; a number or one per input; "
        "None = unbounded |",
        f"| `force_scale` | {opts.force_scale:g} | input per unit action (plain env) |",
        f"| `residual_scale` | {opts.residual_scale:g} | input per unit action (residual env) |",
        "| `trajectory` | the system's default task | desired path (config schema of the system) |",
    ]
    if len(system.model.input_names) == 1:
        out.append(
            "| `randomize_trajectory` | `None` | `True` or `{distance: [lo, hi], steepness: .., "
            "center: ..}`: one arctan move per reset |"
        )
    if system.friction:
        out.append(f"| `friction` | `{{}}` | `{{{', '.join(system.friction)}}}` of the simulated plant |")
    out += [
        "| `actuator_delay_steps` | 0 | the input commanded at step k is applied at step k + delay |",
        "| `sensor_noise` | `{}` | `{position, velocity}`: std of Gaussian noise on the measured q, q̇ |",
        "| `randomize_plant` | `None` | ranges drawn per reset: `{<model parameter>: [lo, hi], "
        "force_limit: {range: [lo, hi] or scale: [lo, hi], unbounded_probability: p}, "
        "actuator_delay_steps: [k, ...], "
        "sensor_noise: {position: [lo, hi], velocity: [lo, hi]}, nominal_probability: p}` "
        "(p: the probability of an episode with the fixed plant, nothing drawn; `range`: the same "
        "limit on every input, `scale`: a factor on the fixed `force_limit` bounds, asymmetric ones "
        "included) |",
        "| `reward_weights` | `{tracking: 1, swing: 0.1, effort: 0.01}` | see Rewards |",
        f"| `preview_steps`, `preview_dt` | {opts.preview_offsets.size}, {opts.preview_dt:g} s | "
        "the path preview |",
        "| `observation_filters` | `None` | up to 4 time constants τ [s] in [h, 100]: the observation "
        "gets, per τ, a copy of itself low-pass filtered (y ← y + (1 − e^(−h/τ))(x − y), started at "
        "the episode's first observation; blocks `filtered:<τ>` of `obs_slices`): a short history |",
        '| `estimator` | `None` | `"kalman"`, `"kalman+disturbance"` or a mapping of settings '
        "(`ctc_gym.estimation.parse_estimator`): the observation keeps the measurement and appends a "
        "Kalman estimate of q, q̇ (blocks `estimate_q`, `estimate_qdot`) and, with the disturbance "
        "state, of the input offsets (`estimate_disturbance`); the residual env's controller and "
        "`ComputedTorquePolicy` act on the estimate and cancel the offsets |",
        f"| `max_tracking_error` | {opts.max_tracking_error:g} | termination bound |",
        f"| `max_constraint_residual` | {opts.max_constraint_residual:g} | termination bound |",
        '| `render_mode` | `None` | `"human"` or `"rgb_array"` |',
        '| `action_dtype` | `"float32"` (-v1), `"float64"` (-v0) | dtype of the action space |',
        "",
        "The run settings a config file shares (declared once, in `ctc_gym.schema`):",
        "",
        "| setting | default | range | unit | meaning |",
        "|---|---|---|---|---|",
        *(
            f"| `{st.name}` | {st.default} | [{st.low:g}, {st.high:g}] | {st.unit or '-'} | {st.doc} |"
            for st in schema.SETTINGS.values()
        ),
        "",
        "Every number has a range, and a value outside it raises `ValueError` naming the argument and "
        "the range (the constants are in `ctc_gym.schema`, `ctc_gym.envs.options` and "
        "`ctc_gym.models.base`). "
        '`reset(options={"trajectory": {...}})` sets the trajectory of one episode. All randomness '
        "comes from `self.np_random`.",
        "",
        "## Vectorized environment",
        "",
        f'`gymnasium.make_vec("ctc_gym:{env_id}", num_envs=N, vectorization_mode="vector_entry_point")` '
        "steps all N plants (and controllers) in one compiled, multi-threaded call; sub-env i seeded "
        "with s + i matches a single env seeded with s + i exactly.",
        "",
        "## Version History",
        "",
    ]
    if "v0" in system.versions:
        out += [
            "- v0: initial version (float64 actions). In ctc-gym 0.1.1 the internal controller's desired "
            "state starts on the nominal model's constraints (a fix: before, a plant with another rope "
            "length got kilonewton forces).",
            "- v1 (ctc-gym 0.2.0): float32 action space (Gymnasium's MuJoCo convention); otherwise v0.",
        ]
    else:
        out.append("- v1: initial version (float32 actions).")
    renamed = (
        "- After ctc-gym 0.2.0 (names only; dynamics, observations and rewards unchanged): the "
        f'tracking termination is `"output_off_path"` and the derived quantities\' reward term '
        f"`{system.derived_term}` (`reward_` and the names of the system's derived quantities)."
    )
    if system.aliases:
        kept = ", ".join(f"`{o}` for `{n}`" for n, o in system.aliases.items())
        renamed += f" These ids keep the old names in `info` as aliases: {kept} (see Rewards, Episode End)."
    out.append(renamed)
    out += [f"- {line}" for line in system.history]
    if residual:
        out += ["", f"The plain environment without the controller is `{plain_id}`."]
    return "\n".join(out) + "\n"


def vector_manual(system: System, residual: bool) -> str:
    """The manual of ``system``'s native vector environment (the single env's follows it)."""
    env_id = f"{system.env_name(residual)}-{system.versions[-1]}"
    head = (
        f"``num_envs`` copies of ``{env_id}`` stepped in one compiled, multi-threaded call, as one "
        ":class:`gymnasium.vector.VectorEnv`:\n\n"
        f'    gymnasium.make_vec("ctc_gym:{env_id}", num_envs=N, vectorization_mode="vector_entry_point")\n\n'
        "Same arguments as the single env, plus ``num_envs`` (1–65536) and ``max_episode_steps`` "
        "(default: duration / h). Autoreset mode NEXT_STEP (as Gymnasium's own vector envs): the "
        "step after an episode ends resets that sub-env and returns its first observation with "
        "reward 0. ``reset(seed=s)`` seeds sub-env i with s + i, as ``SyncVectorEnv`` does; each "
        "sub-env then produces exactly the observations, rewards and flags of a single env seeded "
        "with s + i. ``info`` holds, for every key of the single env's info, an array over the "
        "sub-envs and the usual ``_key`` mask (``plant`` at reset and autoreset: a mapping of "
        "arrays with its own masks). Rendering: ``rgb_array`` only, one frame per sub-env.\n\n"
        "The single environment's manual follows.\n\n"
    )
    return head + manual(system, residual)
