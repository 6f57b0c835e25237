"""Gymnasium environments of the hoisting gantry crane: ``CraneHoistNatCoord-v1`` and
``CraneHoistNatCoordResidual-v1`` — the same environment code as the cart-pole's."""

from __future__ import annotations

from .cartpole import CartPoleNatCoordEnv


class CraneHoistNatCoordEnv(CartPoleNatCoordEnv):
    """
    ## Description

    A gantry crane that also winds its rope (``ctc_gym.models.crane``): cart x1 pushed by F1,
    payload (x2, z2) on a rope of length ℓ wound by a winch (reflected inertia m_w) with force F2
    along the rope. Natural coordinates q = [x1, x2, z2, ℓ], one constraint, two inputs, three
    degrees of freedom. The task: the payload follows a planar path (x2ᵈ(t), z2ᵈ(t)) — by default
    lift 0.5 m, traverse 1.5 m, lower. Simulated as the Baumgarte DAE of eq. (25) exactly as the
    cart-pole, scored against the crane's flatness-based inverse dynamics of the simulated plant.

    ## Action Space

    `Box(-1, 1, (2,), float64)`: [F1, F2] / `force_scale` (20 N by default: F2 holds the payload's
    weight, ≈ −9.8 N), saturated to `force_limit` (a number or a list of two, N) when set. In
    `CraneHoistNatCoordResidual-v1` the action is a residual × `residual_scale` added to the
    computed-torque controller's forces. Clipping, NaN handling as in `CartPoleNatCoord-v1`.

    ## Observation Space

    `Box(low, high, (40,), float64)` (50 in the residual env), bounds ±1e6, θ in [−π, π], phase in
    [0, 1]; measured quantities include the sensor noise:

    | index | observation | unit |
    |---|---|---|
    | 0–3 | x1, x2, z2, ℓ (measured) | m |
    | 4–7 | their rates | m/s |
    | 8–9 | x2ᵈ, z2ᵈ | m |
    | 10–11 | ẋ2ᵈ, ż2ᵈ | m/s |
    | 12–13 | ẍ2ᵈ, z̈2ᵈ | m/s² |
    | 14–15 | x2 − x2ᵈ, z2 − z2ᵈ | m |
    | 16–17 | their rates | m/s |
    | 18 | θ, rope angle from the vertical (measured) | rad |
    | 19 | phase t/T | 1 |
    | 20–39 | preview: (x2ᵈ, z2ᵈ)(t + j·0.1 s) − (x2ᵈ, z2ᵈ)(t), j = 1..10, interleaved | m |
    | 40–41 | (residual env) F1, F2 of the reference controller | N |
    | 42–45 | (residual env) its desired x1, x2, z2, ℓ | m |
    | 46–49 | (residual env) their desired rates | m/s |

    ## Rewards

    `reward_tracking` = −w_tracking ((x2 − x2ᵈ)² + (z2 − z2ᵈ)²)/(0.01 m)²,
    `reward_swing` = −w_swing ((θ − θᵃⁿ)/0.05 rad)², `reward_effort` = −w_effort |F/force_scale|²;
    the reward is their sum, each term is in `info`.

    ## Starting State, Episode End, Arguments

    As `CartPoleNatCoord-v1` (see its docstring), with the crane's parameters in `model` /
    `plant_params` (`m1`, `m2`, `m_w`, `g`, friction), the gains defaulting to K_P = diag(8, 0.8,
    0.8, 8), K_D = diag(20, 4, 4, 20), and `trajectory` in the crane's schema
    `{duration, x2: {x0, moves}, z2: {x0, moves}}`; paths the flatness reference refuses (payload
    falling faster than g, rope outside 0.5–2 m) raise. `randomize_trajectory` is not available
    for the crane. `info` reports `x2_error`, `z2_error`, `x1_ref`, `l_ref`, `theta_ref`,
    `force_ref` (2,), `force_applied` (2,), and the rest as the cart-pole.

    ## Vectorized environment

    `gymnasium.make_vec("ctc_gym:CraneHoistNatCoord-v1", num_envs=N,
    vectorization_mode="vector_entry_point")`.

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

    _system = "crane_hoist"


class CraneHoistNatCoordResidualEnv(CraneHoistNatCoordEnv):
    __doc__ = CraneHoistNatCoordEnv.__doc__
    _residual = True
