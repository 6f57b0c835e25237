"""The MPC and the physical limit on every registered system (baselines/mpc.py,
baselines/limits.py, the linearisation along a reference in baselines/linear.py).

Episodes are short: each system's default path with its moves' centres compressed into
``DURATION`` seconds (the same moves, so the same input levels), and MPC horizons of 0.5 s."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("osqp")

from baselines.limits import _bracket, comparison_table, hold_defects, optimal_inputs  # noqa: E402
from baselines.linear import (  # noqa: E402
    Partition,
    linearize_along,
    output_function,
    partitions_along,
    zoh_discretize,
)
from baselines.mpc import BlockQP, MPCPolicy, input_bounds, stage_weights  # noqa: E402
from ctc_gym.models import REGISTRY  # noqa: E402
from ctc_gym.plant import Plant  # noqa: E402

SYSTEMS = sorted(REGISTRY)
#: Length of the short tasks [s].
DURATION = 2.0
#: The MPC horizon of the short tasks [s].
HORIZON = 0.5
#: The cart-pole-only MPC this one replaced (linearised by hand about the hanging rope, OSQP on
#: the condensed open-loop QP), on :func:`test_cartpole_mpc_is_not_worse_than_before`'s case:
#: RMS x2 error 48.388 mm (measured; the generic MPC gives 48.382).
CARTPOLE_BEFORE_MM = 48.388


def short_task(trajectory: dict, duration: float) -> dict:
    """A system's path (its config mapping) with ``duration`` [s] and every move's centre scaled
    by duration / the old duration (the moves themselves unchanged)."""
    out = copy.deepcopy(trajectory)
    scale = duration / out["duration"]

    def walk(node):
        if isinstance(node, dict):
            for key in node:
                if key == "duration":
                    node[key] = duration
                elif key == "center":
                    node[key] *= scale
                else:
                    walk(node[key])
        elif isinstance(node, list):
            for item in node:
                walk(item)

    walk(out)
    return out


def make_env(name: str, duration: float = DURATION, **kwargs) -> gym.Env:
    sys_ = REGISTRY[name]
    env_id = f"ctc_gym:{sys_.env_name(False)}-v1"
    default = gym.make(env_id).unwrapped.options.trajectory.to_dict()
    return gym.make(env_id, trajectory=short_task(default, duration), **kwargs)


def run(env: gym.Env, policy: MPCPolicy | None) -> dict:
    """One episode (seed 0) of ``policy`` (None: zero input): the RMS of the output errors' norm
    [outputs' unit], the commanded inputs (T, l) and the applied ones (T, l), and whether it ran
    to the end."""
    opts = env.unwrapped.options
    names = [q.name for q in opts.system.outputs]
    obs, info = env.reset(seed=0)
    if policy is not None:
        policy.on_reset(info)
    errors, commanded, applied = [], [], []
    while True:
        u = policy.force(obs) if policy is not None else np.zeros(opts.nominal.l)
        obs, _, terminated, truncated, info = env.step(u / opts.force_scale)
        commanded.append(u)
        applied.append(np.asarray(info["force_applied"], dtype=np.float64))
        errors.append([info[f"{n}_error"] for n in names])
        if terminated or truncated:
            break
    err = np.linalg.norm(np.asarray(errors), axis=1)
    return {
        "rms": float(np.sqrt(np.mean(err**2))),
        "commanded": np.array(commanded),
        "applied": np.array(applied),
        "completed": bool(not terminated and len(errors) == opts.steps),
    }


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", SYSTEMS)
def test_mpc_tracks_a_short_task_better_than_no_input(name, capfd):
    env = make_env(name)
    mpc = run(env, MPCPolicy(env, horizon=HORIZON))
    zero = run(env, None)
    assert mpc["completed"]
    # measured: 1.9e-5 (crane) .. 2.5e-4 (shaft) of the zero input's error (cart-pole 14 µm
    # against 135 mm)
    assert mpc["rms"] < 1e-2 * zero["rms"], f"{name}: MPC {mpc['rms']:.3g}, zero input {zero['rms']:.3g}"
    assert "Polishing" not in capfd.readouterr().out  # OSQP's unconditional print is avoided


@pytest.mark.parametrize("name", SYSTEMS)
def test_mpc_keeps_asymmetric_input_bounds(name):
    """Bounds around each input's reference, asymmetric and binding (the upper one cuts 30 % off
    the top of the reference's range): every commanded input stays inside, and the upper bound
    is reached."""
    base = make_env(name)
    opts = base.unwrapped.options
    ref = opts.nominal.analytical_reference(opts.trajectory, opts.trajectory.time_grid(opts.h))
    u_ref = np.asarray(ref.force).reshape(ref.t.size, opts.nominal.l)
    lo_ref, hi_ref = u_ref.min(axis=0), u_ref.max(axis=0)
    span = np.maximum(hi_ref - lo_ref, 1e-3 * opts.force_scale)
    lower = np.maximum(lo_ref - span, -opts.force_scale)
    upper = np.minimum(hi_ref - 0.3 * span, opts.force_scale)
    env = make_env(name, force_limit={"lower": lower.tolist(), "upper": upper.tolist()})
    pol = MPCPolicy(env, horizon=HORIZON)
    np.testing.assert_array_equal(pol.lower, lower)
    np.testing.assert_array_equal(pol.upper, upper)
    out = run(env, pol)
    tol = 1e-12 * opts.force_scale
    assert np.all(out["commanded"] >= lower - tol) and np.all(out["commanded"] <= upper + tol)
    assert np.all(out["applied"] >= lower - tol) and np.all(out["applied"] <= upper + tol)
    assert np.any(np.isclose(out["commanded"], upper, rtol=0, atol=1e-9 * opts.force_scale))


def test_mpc_keeps_the_quadrotors_rotor_range():
    """The quadrotor's rotors in [0, 0.135] N (as in ``uav_saturated``: hover needs 0.1324 N, the
    short task's reference up to 0.1365 N): never below zero, never above the top, and it still
    follows the path (measured 1.7 mm RMS; the commanded thrusts stay in [0.128, 0.135] N)."""
    env = make_env("uav", force_limit={"lower": [0.0, 0.0], "upper": [0.135, 0.135]})
    out = run(env, MPCPolicy(env, horizon=HORIZON))
    assert out["completed"]
    assert out["commanded"].min() >= 0.0 and out["commanded"].max() <= 0.135
    assert np.any(out["commanded"] == 0.135)
    assert out["rms"] < 5e-3


def test_cartpole_mpc_is_not_worse_than_before():
    """A short saturated cart-pole move (the default move centred at 1.2 s of 3 s, |F| <= 0.3554
    N, a 1 s horizon): no worse than the cart-pole-only MPC it replaced (0.1 % for round-off)."""
    env = make_env("cartpole", duration=3.0, force_limit=0.3554)
    out = run(env, MPCPolicy(env, horizon=1.0))
    assert out["completed"]
    assert np.abs(out["commanded"]).max() <= 0.3554
    assert 1e3 * out["rms"] <= CARTPOLE_BEFORE_MM * (1 + 1e-3)


def test_block_qp_is_the_blocked_horizon_problem():
    """:class:`BlockQP`'s condensed QP against a direct simulation of its cost: for any two
    choices of the unknowns w, the QP's objective differs by what the simulated cost of their
    block inputs v = G w + g differs by; and G w + g are the inputs applied."""
    rng = np.random.default_rng(0)
    nx, nu, block, blocks, N = 4, 2, 3, 4, 30
    Ac = rng.standard_normal((N, nx, nx))
    Bc = rng.standard_normal((N, nx, nu))
    A, B = zoh_discretize(Ac, Bc, 0.05)
    M = rng.standard_normal((N, nx, nx))
    Q = M @ np.swapaxes(M, 1, 2)
    R = np.diag([0.3, 2.0])
    qp = BlockQP(A, B, Q, R, block, blocks)
    s0, x0 = 5, rng.standard_normal(nx)
    P, q, G, g = qp.condensed(s0, x0)
    np.testing.assert_allclose(P, P.T, rtol=1e-12, atol=1e-12 * np.abs(P).max())

    def cost(v: np.ndarray) -> float:
        x, total = x0.copy(), 0.0
        for j in range(block * blocks):
            u = v[(j // block) * nu : (j // block + 1) * nu]
            total += u @ R @ u
            x = A[s0 + j] @ x + B[s0 + j] @ u
            total += x @ Q[s0 + j + 1] @ x
        return total

    w1, w2 = rng.standard_normal(qp.num_vars), rng.standard_normal(qp.num_vars)
    quad = [0.5 * w @ P @ w + q @ w for w in (w1, w2)]
    sim = [cost(G @ w + g) for w in (w1, w2)]
    assert quad[0] - quad[1] == pytest.approx(sim[0] - sim[1], rel=1e-9)
    # the pre-stabilisation is one-to-one: identity on each block's own unknowns
    for i in range(blocks):
        np.testing.assert_array_equal(G[i * nu : (i + 1) * nu, i * nu : (i + 1) * nu], np.eye(nu))
        assert not np.any(G[i * nu : (i + 1) * nu, (i + 1) * nu :])


def test_limit_qp_agrees_with_bounded_least_squares():
    """:func:`optimal_inputs` (sparse, OSQP) against scipy's bounded least squares on the
    condensed problem, on a small time-varying case with asymmetric bounds, a target and an
    affine offset."""
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(3)
    N, nx, nu, ny = 40, 4, 2, 2
    A, B = zoh_discretize(rng.standard_normal((N, nx, nx)), rng.standard_normal((N, nx, nu)), 0.05)
    C = rng.standard_normal((N, ny, nx))
    x0 = rng.standard_normal(nx)
    target = 0.5 * rng.standard_normal((N, ny))
    offset = 0.01 * rng.standard_normal((N, nx))
    lower = np.tile([-0.2, 0.0], (N, 1))  # asymmetric: the second input only pushes
    upper = np.tile([0.5, 0.3], (N, 1))
    u, x = optimal_inputs(A, B, C, x0, lower, upper, target=target, offset=offset, eps=1e-8)
    # condensed: x_j = free_j + Σ_{i<j} S_ji u_i
    S = np.zeros((N, nx, N * nu))
    free = np.zeros((N, nx))
    xs, Ss = x0.copy(), np.zeros((nx, N * nu))
    for j in range(N):
        xs = A[j] @ xs + offset[j]
        Ss = A[j] @ Ss
        Ss[:, j * nu : (j + 1) * nu] += B[j]
        free[j], S[j] = xs, Ss
    Mat = np.einsum("jai,jik->jak", C, S).reshape(N * ny, N * nu)
    rhs = (target - np.einsum("jai,ji->ja", C, free)).reshape(-1)
    exact = lsq_linear(Mat, rhs, bounds=(lower.reshape(-1), upper.reshape(-1)), method="bvls", tol=1e-14)
    cost = np.sum((Mat @ u.reshape(-1) - rhs) ** 2)
    assert cost == pytest.approx(2 * exact.cost, rel=1e-6)  # lsq_linear's cost is ½|r|²
    np.testing.assert_allclose(u.reshape(-1), exact.x, atol=1e-5)
    assert np.all(u >= lower) and np.all(u <= upper)
    np.testing.assert_allclose(x, free + np.einsum("jik,k->ji", S, u.reshape(-1)), atol=1e-8)


def test_batched_zero_order_hold_matches_expm():
    from scipy.linalg import expm

    rng = np.random.default_rng(5)
    A, B = 30 * rng.standard_normal((3, 4, 4)), rng.standard_normal((3, 4, 2))
    Ad, Bd = zoh_discretize(A, B, 0.01)
    for j in range(3):
        aug = np.zeros((6, 6))
        aug[:4, :4], aug[:4, 4:] = A[j], B[j]
        e = expm(0.01 * aug)
        np.testing.assert_allclose(Ad[j], e[:4, :4], rtol=1e-12, atol=1e-13 * np.abs(e).max())
        np.testing.assert_allclose(Bd[j], e[:4, 4:], rtol=1e-12, atol=1e-13 * np.abs(e).max())


def test_linearisation_along_the_shaft_switches_charts_consistently():
    """The shaft's rim points turn a quarter turn, so the partition that starts well conditioned
    turns singular: the linearisation switches chart on the way, and across the switch A δx still
    predicts one period of the nonlinear plant, read in the new chart."""
    env = make_env("elastic_shaft", duration=12.0)  # the full quarter turn
    opts = env.unwrapped.options
    model = opts.nominal
    t = opts.trajectory.time_grid(opts.h)
    ref = model.analytical_reference(opts.trajectory, t)
    u = np.asarray(ref.force).reshape(t.size, model.l)
    parts = partitions_along(model, ref.q)
    assert len(set(parts)) == 2
    j = next(i for i in range(t.size - 1) if parts[i + 1] != parts[i])  # the last instant before
    sl = slice(0, j + 2)
    output = output_function(opts.system, model)
    lin = linearize_along(model, ref.q[sl], ref.qdot[sl], u[sl], opts.h, output=output, qddot=ref.qddot[sl])
    assert lin.partitions == parts[: j + 2]
    assert lin.reference_residual < 1e-6
    plant = Plant(model, h=opts.h, alpha=opts.alpha, beta=opts.beta, substeps=opts.substeps)
    part = Partition(model, *lin.partitions[j], ref.q[j].copy())

    def step(dx: np.ndarray) -> np.ndarray:
        q, v = part.natural(lin.x_ref[j] + dx)
        plant.reset(q, v, project=False)
        plant.step(u[j])
        return lin.deviation(j + 1, plant.q, plant.qdot)

    base = step(np.zeros(lin.x_ref.shape[1]))
    rng = np.random.default_rng(2)
    for _ in range(3):
        dx = 1e-6 * rng.standard_normal(lin.x_ref.shape[1])
        pred = lin.A[j] @ dx
        assert np.linalg.norm(step(dx) - base - pred) <= 1e-3 * np.linalg.norm(pred)


def test_hold_defects_are_what_the_linear_model_misses():
    """Replaying the reference inputs held over each period, the plant's deviation from the
    reference follows δx_{j+1} = A_j δx_j + c_j with the hold defects c_j (the quadrotor, open-loop
    unstable, over the first second of its short task)."""
    env = make_env("uav")
    opts = env.unwrapped.options
    plant = opts.plant_model
    t = opts.trajectory.time_grid(opts.h)[:101]
    ref = plant.analytical_reference(opts.trajectory, t)
    u = np.asarray(ref.force).reshape(t.size, plant.l)
    lin = linearize_along(plant, ref.q, ref.qdot, u, opts.h, qddot=ref.qddot)
    c = hold_defects(plant, opts, lin, ref.q, ref.qdot)
    sim = Plant(plant, h=opts.h, alpha=opts.alpha, beta=opts.beta, substeps=opts.substeps)
    sim.reset(ref.q[0], ref.qdot[0], project=False)
    dx_lin = np.zeros(lin.x_ref.shape[1])
    for j in range(t.size - 1):
        sim.step(u[j])
        dx_lin = lin.A[j] @ dx_lin + c[j]
    dx_sim = lin.deviation(t.size - 1, sim.q, sim.qdot)
    drift = np.abs(dx_sim).max()
    assert drift > 1e-3  # the held input drifts off the reference (measured 6.5e-3, SI units) ...
    # ... as the defects predict, up to the nonlinearity at that drift (measured 0.6 %)
    assert np.abs(dx_lin - dx_sim).max() < 0.02 * drift


def test_input_bounds_are_the_declared_limits_within_the_action_range():
    env = make_env("acroboter", force_limit=[3.0, 30.0, 15.0, 15.0, 5.0])
    lo, hi = input_bounds(env.unwrapped.options)
    np.testing.assert_array_equal(hi, [3.0, 25.0, 15.0, 15.0, 5.0])  # one unit of action: 25 N
    np.testing.assert_array_equal(lo, -hi)


def test_stage_weights_divide_each_output_by_its_scale():
    env = make_env("acroboter")
    opts = env.unwrapped.options
    model = opts.nominal
    t = opts.trajectory.time_grid(opts.h)[:3]
    ref = model.analytical_reference(opts.trajectory, t)
    lin = linearize_along(model, ref.q, ref.qdot, np.asarray(ref.force).reshape(3, model.l), opts.h)
    scales = np.array([q.scale for q in opts.system.outputs])
    Q = stage_weights(lin, 1.0 / scales**2, q_rate=0.0)
    dx = np.linalg.lstsq(lin.C[1], scales * np.eye(model.l)[4], rcond=None)[0]  # zB off by its scale
    assert dx @ Q[1] @ dx == pytest.approx(1.0, rel=1e-9)


def test_the_limit_is_bracketed_only_where_the_linearisation_holds():
    def row(low: float, high: float, replays: list[tuple[float, bool]]) -> dict:
        return {
            "linear": {"low": {"rms": low}, "high": {"rms": high}},
            "replay": {f"r{i}": {"rms": v, "completed": c} for i, (v, c) in enumerate(replays)},
        }

    holds = _bracket(row(10.0, 8.0, [(10.5, True), (30.0, True)]))
    assert (holds["limit_lower"], holds["limit_upper"]) == (8.0, 10.5)
    worse = _bracket(row(10.0, 10.0, [(15.0, True), (9.0, False)]))  # a diverged replay is no bound
    assert (worse["limit_lower"], worse["limit_upper"]) == (None, 15.0)
    assert "poor" in worse["note"]
    better = _bracket(row(10.0, 10.0, [(6.0, True)]))  # the plant beats its linearisation
    assert (better["limit_lower"], better["limit_upper"]) == (None, 6.0)
    none = _bracket(row(10.0, 10.0, [(1.0, False)]))
    assert none["limit_upper"] is None and "not a bound" in none["note"]


def test_the_comparison_puts_each_policy_beside_the_limit_in_the_limits_unit():
    def ev(scen: str, policy: str, mean: float, unit: str = "mrad") -> dict:
        return {"scenario": scen, "policy": policy, "metrics": {f"rms_output_error_{unit}": {"mean": mean}}}

    limits = [
        {"scenario": "s", "unit": "mrad", "limit_lower": 4.0, "limit_upper": 5.0},
        {"scenario": "t", "unit": "mm", "limit_lower": None, "limit_upper": 2.0},
    ]
    evaluated = [
        ev("s", "ctc", 20.0),
        ev("s", "mpc", 8.0),
        ev("s", "agent_a", 6.0),
        ev("s", "agent_b", 7.0),
        ev("s", "lqr", 9.0, unit="mm"),  # another unit: not this limit's metric
        ev("t", "ctc", 3.0, unit="mm"),
    ]
    lines = comparison_table(limits, evaluated).splitlines()
    s = next(x for x in lines if x.startswith("| `s`")).split(" | ")
    assert s[1:7] == ["mrad", "20", "—", "6 (`agent_a`)", "8", "4–5"]
    assert s[7].rstrip(" |") == "1.20–1.50"  # the best causal policy (6) over the bracket
    t = next(x for x in lines if x.startswith("| `t`")).split(" | ")
    assert t[6] == "≤ 2" and t[7].rstrip(" |") == "1.50"
    # an MPC variant joins MPC's cell with its solve time, and counts as a causal policy
    fine = {**ev("s", "mpc:block=1", 4.5), "solve_time_us": {"median": 2.5e5, "max": 9e5}}
    lines = comparison_table(limits, [*evaluated, fine]).splitlines()
    s = next(x for x in lines if x.startswith("| `s`")).split(" | ")
    assert s[5] == "8 / 4.5 (block=1, 250 ms)" and s[7].rstrip(" |") == "0.90–1.12"


def test_mpc_takes_a_drawn_asymmetric_bound_from_the_reset_info():
    """Under ``randomize_plant.force_limit.scale`` the quadrotor's rotors are bounded to
    [0, s·0.135] N with a new s per episode: MPC reads that pair, not a symmetric ±limit."""
    env = make_env(
        "uav",
        force_limit={"lower": [0.0, 0.0], "upper": [0.135, 0.135]},
        randomize_plant={"force_limit": {"scale": [1.5, 2.0]}},
    )
    policy = MPCPolicy(env)
    _, info = env.reset(seed=3)
    policy.on_reset(info)
    drawn = info["plant"]["force_limit"]
    np.testing.assert_array_equal(policy.lower, [0.0, 0.0])
    np.testing.assert_allclose(policy.upper, drawn["upper"], rtol=1e-12)
    assert 1.5 * 0.135 <= policy.upper[0] <= 2.0 * 0.135
