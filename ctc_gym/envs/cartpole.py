"""Gymnasium environments around the paper's cart-pole: ``CartPoleNatCoord-v1`` and
``CartPoleNatCoordResidual-v1``."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from .batch import SimBatch
from .core import (
    TERMINATION_REASONS,
    info_columns,
    layout,
    observation_slices,
    observation_space,
    parse_options,
    real_array,
    reset_trajectory,
)


class CartPoleNatCoordEnv(gym.Env):
    """
    ## Description

    The cart-pole of Zelei et al., *Computed torque control of under-actuated dynamical systems
    modeled by natural coordinates*: a cart (mass m1, position x1) on a horizontal track, with a
    payload (mass m2) **hanging** below it on a rigid rope of length L — the smallest model of a
    crane. The state is kept in natural coordinates q = [x1, x2, z2] (cart position, payload x
    and z; z up, the payload hangs at z2 ≈ −L) and simulated as the Baumgarte-stabilised DAE of
    the paper's eq. (25) (α = β = 5 by default), two RK4 sub-steps per control period with the
    force held constant. The task: move the **payload** along a prescribed path x2ᵈ(t) (an
    arctan move, by default 1 m centred at t = 6 s) while only the cart is pushed. Scoring is
    against the exact analytical (minimal-coordinate) inverse dynamics of the *simulated* plant.

    ## Action Space

    `Box(-1, 1, (1,), float64)`: the cart force normalised by `force_scale` (N), F = action ·
    force_scale, then saturated to |F| ≤ `force_limit` when that is set. Out-of-range actions
    are clipped to the box and flagged in `info["action_clipped"]`; NaN or infinite actions
    raise `ValueError`.

    ## Observation Space

    `Box(low, high, (23,), float64)` with bounds ±1e6 (effectively unbounded: the episode ends long
    before), ψ in [−π, π] and the phase in [0, 1]. All measured quantities include the sensor noise:

    | index | observation | unit |
    |---|---|---|
    | 0–2 | x1, x2, z2 (measured) | m |
    | 3–5 | ẋ1, ẋ2, ż2 (measured) | m/s |
    | 6 | x2ᵈ(t), desired payload position at the current instant | m |
    | 7 | ẋ2ᵈ(t) | m/s |
    | 8 | ẍ2ᵈ(t) | m/s² |
    | 9 | x2 − x2ᵈ (tracking error, measured) | m |
    | 10 | ẋ2 − ẋ2ᵈ | m/s |
    | 11 | ψ, rope angle from the vertical (measured) | rad |
    | 12 | task phase t/T, in [0, 1] | 1 |
    | 13–22 | preview: x2ᵈ(t + j·0.1 s) − x2ᵈ(t), j = 1..10 (`preview_steps`, `preview_dt`) | m |

    Indices 0–8 are everything the computed-torque controller needs, so
    :class:`ctc_gym.policies.ComputedTorquePolicy` acts from observations alone. The preview
    covers half the pendulum's swing period (2π√(L/g) ≈ 2 s): enough for an agent to start a
    move early when the force limit demands it, also on randomised moves.
    `CartPoleNatCoordResidual-v1` appends 7 entries (30 in all):

    | index | observation | unit |
    |---|---|---|
    | 23 | F1 of the reference controller at this instant (before the residual) | N |
    | 24–26 | x1ᵈ, x2ᵈ, z2ᵈ: the controller's desired coordinates | m |
    | 27–29 | their desired velocities | m/s |

    ## Rewards

    After each step, at the new instant t (weights from `reward_weights`, defaults in brackets):

    - `reward_tracking` = −w_tracking [1] · ((x2 − x2ᵈ) / 0.01 m)²
    - `reward_swing` = −w_swing [0.1] · ((ψ − ψᵃⁿ) / 0.05 rad)², ψᵃⁿ the analytical reference
    - `reward_effort` = −w_effort [0.01] · (F_applied / force_scale)²

    The reward is their sum; each term is in `info`. (True, not measured, positions are scored.)

    ## Starting State

    The analytical reference's own state at t = 0 (consistent with the motion, projected onto the
    constraint; see docs/paper_notes.md, "The paper's task"): starting from rest instead costs a
    32 N force spike. The internal controller's desired state starts on its own (nominal) model's
    constraint (note 11 there), also when the simulated plant differs.

    ## Episode End

    - Truncation: at t = duration (`duration / h` steps; 1500 by default), also without the
      `TimeLimit` wrapper.
    - Termination, with `info["termination_reason"]`: `"non_finite_state"`; `"constraint_violated"`
      when the rope-length residual exceeds `max_constraint_residual` (1e-3 m);
      `"payload_off_path"` when |x2 − x2ᵈ| > `max_tracking_error` (1.0 m);
      `"observation_out_of_bounds"` when an entry would leave ±1e6 (it is clipped to the bound).
      Observations are never NaN and always lie in the observation space: on a non-finite state
      the last finite observation is returned.

    ## Arguments

    ```python
    gymnasium.make("ctc_gym:CartPoleNatCoord-v1", force_limit=0.3554)
    ```

    | argument | default | meaning |
    |---|---|---|
    | `model` | `{m1: 1, m2: 1, L: 1, g: 9.81}` | the controller's nominal model [kg, kg, m, m/s²] |
    | `controller` | `{Kp: [8, .8, .8], Kd: [20, 4, 4], h: 0.01}` | gains [N/m, N·s/m], period [s] |
    | `plant` | `{alpha: 5, beta: 5, substeps: 2}` | Baumgarte parameters [1/s], RK4 sub-steps |
    | `force_limit` | `None` | saturation |F| ≤ F_max [N]; None = unbounded |
    | `force_scale` | 10.0 | N per unit action (plain env) |
    | `residual_scale` | 1.0 | N per unit action (residual env) |
    | `trajectory` | `{x0: 0, duration: 15, moves: [{distance: 1, ...}]}` | desired path (config schema) |
    | `randomize_trajectory` | `None` | `True` or `{distance: [lo, hi], steepness: .., center: ..}` (*) |
    | `plant_params` | `{}` | the simulated plant's own m1, m2, L, g where they differ from `model` |
    | `friction` | `{}` | `{viscous: N·s/m, coulomb: N, smoothing: m/s}` on the simulated cart |
    | `actuator_delay_steps` | 0 | the force commanded at step k is applied at step k + delay |
    | `sensor_noise` | `{}` | `{position: m, velocity: m/s}`: std of Gaussian noise on the measured q, q̇ |
    | `reward_weights` | `{tracking: 1, swing: 0.1, effort: 0.01}` | see Rewards |
    | `preview_steps`, `preview_dt` | 10, 0.1 s | the path preview |
    | `max_tracking_error` | 1.0 m | termination bound |
    | `max_constraint_residual` | 1e-3 m | termination bound |
    | `render_mode` | `None` | `"human"` or `"rgb_array"` |
    | `action_dtype` | `"float32"` (-v1), `"float64"` (-v0) | dtype of the action space (Version History) |

    (*) one move drawn uniformly per reset from the ranges (defaults 0.5–1 m, 0.8–1.5 1/s, 4–8 s);
    ranges that include a move the analytical reference refuses raise at construction.
    Every number has a range, and a value outside it raises `ValueError` naming the argument and
    the range: model masses 1e-3–1e4 kg, L 0.01–100 m, g 0.1–100 m/s², friction 0–1000;
    `controller.h` 1e-4–0.1 s, at most 100,000 steps per episode (duration / h), tolerances
    1e-15–1e-3, `max_iterations` ≤ 1000, gains |K| ≤ 1e6; `plant.alpha`, `beta` 0–1000,
    `substeps` ≤ 1000; forces and scales up to 1e4 N; `actuator_delay_steps`, `preview_steps` ≤
    1000, the preview at most the duration; `sensor_noise` ≤ 0.1 m and 1 m/s; reward weights
    0–1000; `max_tracking_error` ≤ 100 m, `max_constraint_residual` ≤ 1 m (the constants are in
    `ctc_gym.envs.core` and `ctc_gym.models.base`). Actions must be real numbers (complex,
    string or object actions are refused). `reset(options={"trajectory": {...}})`
    sets the trajectory of one episode. All randomness comes from `self.np_random`.

    ## Vectorized environment

    `gymnasium.make_vec("ctc_gym:CartPoleNatCoord-v1", num_envs=N,
    vectorization_mode="vector_entry_point")` gives :class:`CartPoleNatCoordVectorEnv`, which
    steps all N plants and controllers in one compiled, multi-threaded call; sub-env i seeded with
    s + i matches a single env seeded with s + i exactly.

    ## Version History

    - v0: initial version. In ctc-gym 0.1.1 the internal controller's desired state starts on
      the nominal model's constraints (a fix: before, a plant with another rope length got
      kilonewton forces); episodes with a plant mismatch in the rope or sensor noise differ from
      0.1.0, nominal episodes are bit for bit the same.
    - v1 (ctc-gym 0.2.0): the action space is float32 (Gymnasium's MuJoCo convention; SB3's
      `check_env` asks for it); dynamics, observations (float64), rewards and info are those of
      v0 (the same float32 action gives the same step). v0 keeps its float64 action space.
      `action_dtype` ("float32"/"float64") is the argument behind the two.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 100}
    _residual = False
    _system = "cartpole"

    def __init__(self, render_mode: str | None = None, **kwargs: Any) -> None:
        if kwargs.setdefault("system", self._system) != self._system:
            raise ValueError(
                f"system must be {self._system!r} for {type(self).__name__}; got {kwargs['system']!r}"
            )
        self.options = parse_options(
            self._residual, self.metadata["render_modes"], render_mode=render_mode, **kwargs
        )
        opts = self.options
        self.render_mode = render_mode
        self.metadata = dict(self.metadata, render_fps=int(round(1.0 / opts.h)))
        self._sim = SimBatch(opts, 1)
        l = opts.nominal.l  # noqa: E741
        self.action_space = spaces.Box(-1.0, 1.0, shape=(l,), dtype=self.options.action_dtype)
        self.observation_space = observation_space(opts)
        self.obs_slices = observation_slices(opts)
        self._renderer = None
        lay = layout(opts.nominal)
        self._err_cols, self._ref_cols = info_columns(opts.nominal)
        self._force_ref_cols = lay["force_ref"]
        self._pos_cols = lay["pos"]

    # ------------------------------------------------------------------ API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        traj = reset_trajectory(options, self.options)
        self._sim.reset_env(0, self.np_random, traj)
        if self.render_mode == "human":
            self.render()
        return self._sim.obs[0].copy(), self._info(reset=True)

    def step(self, action):
        sim = self._sim
        l = sim.l  # noqa: E741
        if l == 1 and isinstance(action, (float, int, np.floating, np.integer)):
            a = float(action)
            vals = (a,)
        else:
            arr = real_array("action", action)
            if arr.size != l:
                raise ValueError(f"action must have shape ({l},); got shape {arr.shape}")
            vals = tuple(float(x) for x in arr.reshape(-1))
        clipped = False
        for j, a in enumerate(vals):
            if not math.isfinite(a):
                raise ValueError(f"action must be finite; got {list(vals)}")
            if a > 1.0 or a < -1.0:
                clipped = True
                a = 1.0 if a > 1.0 else -1.0
            sim.act[0, j] = a
        sim.step_one(0)
        r = sim.rew[0]
        reward = float(r[0] + r[1] + r[2])
        code = int(sim.term[0])
        terminated = code != 0
        truncated = (not terminated) and int(sim.kstep[0]) >= self.options.steps
        info = self._info()
        info["action_clipped"] = clipped
        if terminated:
            info["termination_reason"] = TERMINATION_REASONS[code]
        if self.render_mode == "human":
            self.render()
        return sim.obs[0].copy(), reward, terminated, truncated, info

    def _info(self, reset: bool = False) -> dict[str, Any]:
        sim = self._sim
        opts = self.options
        row = sim.reference_row(0)
        one = sim.l == 1
        q = sim.q[0]
        info: dict[str, Any] = {
            "t": float(sim.kstep[0]) * opts.h,
            "q": q.copy(),
            "qdot": sim.v[0].copy(),
            "force_applied": float(sim.applied[0, 0]) if one else sim.applied[0].copy(),
            "saturated": bool(sim.sat[0]),
            "constraint_residual": float(sim.cres[0]),
            "reward_tracking": float(sim.rew[0, 0]),
            "reward_swing": float(sim.rew[0, 1]),
            "reward_effort": float(sim.rew[0, 2]),
        }
        for key, c, col in self._err_cols:
            info[key] = float(q[c] - row[col])
        for key, col in self._ref_cols:
            info[key] = float(row[col])
        fref = row[self._force_ref_cols]
        info["force_ref"] = float(fref[0]) if one else fref.copy()
        if opts.residual:
            info["force_reference"] = float(sim.uctc[0, 0]) if one else sim.uctc[0].copy()
            it, res, conv = sim.newton_stats(0)
            info["newton_iterations"] = it
            info["newton_residual"] = res
            info["newton_converged"] = conv
        if reset:
            info["trajectory"] = sim.entries[0]["trajectory"].to_dict()
            if opts.randomize_plant is not None:
                info["plant"] = sim.plant_info(0)
        return info

    # ------------------------------------------------------------------ rendering
    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        from ..render import Renderer

        if self._renderer is None:
            self._renderer = Renderer(self.render_mode, self.metadata["render_fps"])
        sim = self._sim
        row = sim.reference_row(0)
        points = sim.plants[0].render_points(sim.q[0], row[self._pos_cols])
        return self._renderer.draw(
            points, force=float(sim.applied[0, 0]), t=float(sim.kstep[0]) * self.options.h
        )

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


class CartPoleNatCoordResidualEnv(CartPoleNatCoordEnv):
    __doc__ = """Residual-RL variant: the backward-Euler computed-torque controller of the paper runs
    inside the environment on the measured state (with the nominal `model`), and the action is
    a normalised *residual* force added to the controller's before saturation:
    F = F_ctc + action · residual_scale (N, default 1 N). A zero action reproduces the reference
    controller exactly. `info` adds `force_reference` (the controller's F_ctc, N),
    `newton_iterations`, `newton_residual` and `newton_converged`; the observation adds the
    controller's force and desired state (indices 23–29).

    Everything else is as in :class:`CartPoleNatCoordEnv`, whose manual follows.
    """ + (CartPoleNatCoordEnv.__doc__ or "")
    _residual = True
