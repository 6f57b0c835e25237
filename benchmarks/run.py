"""Throughput of the core, with Gymnasium's CartPole-v1 step measured in the same run as yardstick.

Run: ``python -m benchmarks.run`` (add ``--quick`` for fewer repetitions, ``--first-use`` for the
cold/warm first-use table of :mod:`benchmarks.first_use`, ``--source DIR`` to measure another
checkout — e.g. the previous commit exported to a folder — in the same run, alternating with this
one, for a before/after table). Prints Markdown tables of medians; the numbers in the README come
from this command. The environment table
measures each of our environments and its Gymnasium yardstick in alternation, round by round,
and judges the targets on the median of the per-round ratios (their range is printed too).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from collections.abc import Callable

import numpy as np


def _median_per_call(fn: Callable[[], object], calls: int, repeats: int) -> float:
    """Median over ``repeats`` batches of the mean time per call [s]."""
    fn()  # warm-up (compilation, caches)
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        samples.append((time.perf_counter() - t0) / calls)
    return statistics.median(samples)


def _interleaved(fns: dict[str, tuple[Callable[[], object], int]], rounds: int) -> dict[str, list[float]]:
    """Per-call times [s] of several functions measured in alternation: each of ``rounds``
    rounds times ``calls`` calls of every function in turn, so that the yardstick and the
    measured code share the machine's state (its load and clock drift over seconds on this
    shared machine), and a ratio taken within a round is fair even when the machine is not."""
    for fn, _ in fns.values():
        fn()  # warm-up (compilation, caches)
    out: dict[str, list[float]] = {name: [] for name in fns}
    for _ in range(rounds):
        for name, (fn, calls) in fns.items():
            t0 = time.perf_counter()
            for _ in range(calls):
                fn()
            out[name].append((time.perf_counter() - t0) / calls)
    return out


def cartpole_v1_stepper(calls: int) -> Callable[[], object]:
    """One env.step of Gymnasium's CartPole-v1 through gymnasium.make, random pre-drawn actions."""
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    env.reset(seed=0)
    actions = np.random.default_rng(0).integers(0, 2, size=calls)
    it = iter(())

    def one():
        nonlocal it
        try:
            a = next(it)
        except StopIteration:
            it = iter(actions)
            a = next(it)
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()

    return one


def bench_cartpole_v1(calls: int, repeats: int) -> float:
    return _median_per_call(cartpole_v1_stepper(calls), calls, repeats)


def env_stepper(env_id: str, **kwargs) -> Callable[[], object]:
    """One env.step through gymnasium.make (default wrappers), zero/constant actions."""
    import gymnasium as gym

    import ctc_gym  # noqa: F401

    env = gym.make(env_id, **kwargs)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape)

    def one():
        _, _, term, trunc, _ = env.step(action)
        if term or trunc:
            env.reset()

    return one


def vector_stepper(make: Callable[[int], object], num_envs: int) -> Callable[[], object]:
    """One step of a vector env of ``num_envs`` sub-envs (zero actions; autoresets included)."""
    env = make(num_envs)
    env.reset(seed=0)
    actions = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)
    return lambda: env.step(actions)


def bench_reset_randomized(repeats: int) -> float:
    import gymnasium as gym

    env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", randomize_trajectory=True)
    env.reset(seed=0)
    return _median_per_call(lambda: env.reset(), 10, repeats)


def env_table(quick: bool) -> list[str]:
    """The environment benchmark as Markdown rows."""
    from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv

    from ctc_gym.envs.vector import CartPoleNatCoordVectorEnv, NatCoordVectorEnv

    calls, rounds = (500, 5) if quick else (1000, 21)
    single = _interleaved(
        {
            "yard": (cartpole_v1_stepper(calls), calls),
            "plain": (env_stepper("ctc_gym:CartPoleNatCoord-v1"), calls),
            "resid": (env_stepper("ctc_gym:CartPoleNatCoordResidual-v1"), calls),
        },
        rounds,
    )
    n = 1024
    vsteps = 20 if quick else 50
    vec = _interleaved(
        {
            "yard": (vector_stepper(lambda k: CartPoleVectorEnv(num_envs=k), n), vsteps * 8),
            "plain": (vector_stepper(lambda k: CartPoleNatCoordVectorEnv(num_envs=k), n), vsteps),
            "resid": (
                vector_stepper(lambda k: NatCoordVectorEnv(num_envs=k, residual=True), n),
                vsteps,
            ),
        },
        rounds,
    )
    reset = bench_reset_randomized(3 if quick else 5)
    med = statistics.median

    def ratios(times: dict[str, list[float]], key: str, inverse: bool) -> list[float]:
        pairs = zip(times[key], times["yard"])
        return sorted(y / t if inverse else t / y for t, y in pairs)

    def us(x: float) -> str:
        return f"{x * 1e6:.1f} µs"

    def mps(per_call: float) -> str:
        return f"{n / per_call / 1e6:.2f} M/s"

    def spread(r: list[float], fmt: str) -> str:
        return f"{med(r):{fmt}} ({r[0]:{fmt}}–{r[-1]:{fmt}})"

    r_plain, r_resid = ratios(single, "plain", False), ratios(single, "resid", False)
    v_plain, v_resid = ratios(vec, "plain", True), ratios(vec, "resid", True)
    # The controller's cost in the loop, round by round: residual vector env / plain vector env.
    v_ctrl = sorted(p / r for p, r in zip(vec["plain"], vec["resid"]))
    rows = [
        "| what | median | ratio (range over rounds) | target | met |",
        "|---|---|---|---|---|",
        f"| CartPole-v1 via gymnasium.make, env.step (yardstick) | {us(med(single['yard']))} | 1.0 | — | |",
        f"| CartPoleNatCoord-v1 via gymnasium.make, env.step | {us(med(single['plain']))} | "
        f"{spread(r_plain, '.2f')}× | — | |",
        f"| CartPoleNatCoordResidual-v1 via gymnasium.make, env.step | {us(med(single['resid']))} | "
        f"{spread(r_resid, '.2f')}× | ≤ 1.5× | {'yes' if med(r_resid) <= 1.5 else 'NO'} |",
        f"| CartPoleVectorEnv, N = {n} (yardstick) | {mps(med(vec['yard']))} env-steps | 1.0 | — | |",
        f"| CartPoleNatCoordVectorEnv (plain), N = {n} | {mps(med(vec['plain']))} env-steps | "
        f"{spread(v_plain, '.3f')} | ≥ 0.1 | {'yes' if med(v_plain) >= 0.1 else 'NO'} |",
        f"| CartPoleNatCoordVectorEnv (residual, controller in the loop), N = {n} | "
        f"{mps(med(vec['resid']))} env-steps | {spread(v_resid, '.3f')} | — | |",
        f"| residual vector env ÷ plain vector env, N = {n} (the controller's cost; regression guard) | "
        f"— | {spread(v_ctrl, '.3f')} | ≥ 0.6 | {'yes' if med(v_ctrl) >= 0.6 else 'NO'} |",
        f"| reset with a new randomised trajectory (reference solve included) | "
        f"{reset * 1e3:.1f} ms | — | ≤ 50 ms | {'yes' if reset <= 0.05 else 'NO'} |",
    ]
    return rows


_CHILD_BENCH = r"""
import json, sys, time, statistics
import numpy as np, gymnasium as gym
sys.path.insert(0, sys.argv[1])
import ctc_gym
from gymnasium.envs.classic_control.cartpole import CartPoleVectorEnv
from ctc_gym.envs.vector import NatCoordVectorEnv
calls, vsteps = int(sys.argv[2]), int(sys.argv[3])
env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1"); env.reset(seed=0)
yard = gym.make("CartPole-v1"); yard.reset(seed=0)
a0 = np.zeros(1, np.float32)
def single():
    for _ in range(calls):
        _, _, te, tr, _ = env.step(a0)
        if te or tr: env.reset()
def yardstick():
    for k in range(calls):
        _, _, te, tr, _ = yard.step(k & 1)
        if te or tr: yard.reset()
venv = NatCoordVectorEnv(num_envs=1024, residual=True); venv.reset(seed=0)
vyard = CartPoleVectorEnv(num_envs=1024); vyard.reset(seed=0)
za = np.zeros((1024, 1), np.float32); ya = np.zeros(1024, np.int64)
def vec():
    for _ in range(vsteps): venv.step(za)
def vy():
    for _ in range(vsteps * 8): vyard.step(ya)
out = {}
runs = (("single", single, calls), ("yard", yardstick, calls),
        ("vec", vec, vsteps), ("vyard", vy, vsteps * 8))
for name, fn, n in runs:
    fn(); t0 = time.perf_counter(); fn(); out[name] = (time.perf_counter() - t0) / n
print(json.dumps(out))
"""


def compare_table(other: str, quick: bool) -> list[str]:
    """This checkout against ``other`` (a folder holding another version of the package): each
    round runs one fresh process per checkout, in alternation, timing the residual env step and
    CartPole-v1's, and the residual vector env (N = 1024) and CartPoleVectorEnv, in that process;
    the ratios are taken within the process."""
    import json
    import subprocess
    import sys
    from pathlib import Path

    here = str(Path(__file__).resolve().parents[1])
    calls, vsteps, rounds = (500, 10, 3) if quick else (2000, 30, 7)
    res: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
    for _ in range(rounds):
        for label, src in (("before", other), ("after", here)):
            out = subprocess.run(
                [sys.executable, "-c", _CHILD_BENCH, src, str(calls), str(vsteps)],
                capture_output=True,
                text=True,
                check=True,
            )
            res[label].append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = statistics.median
    rows = [
        "| before/after (fresh process per round) | residual env step | × CartPole-v1 (range) "
        "| residual vector N=1024 | ÷ CartPoleVectorEnv rate (range) |",
        "|---|---|---|---|---|",
    ]
    for label in ("before", "after"):
        rs = res[label]
        r1 = sorted(r["single"] / r["yard"] for r in rs)
        r2 = sorted(r["vyard"] / r["vec"] for r in rs)
        rows.append(
            f"| {label} | {med(r['single'] for r in rs) * 1e6:.1f} µs | "
            f"{med(r1):.2f}× ({r1[0]:.2f}–{r1[-1]:.2f}) | "
            f"{1024 / med(r['vec'] for r in rs) / 1e6:.2f} M/s | {med(r2):.3f} ({r2[0]:.3f}–{r2[-1]:.3f}) |"
        )
    return rows


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--only", choices=["core", "envs"], help="run one of the two tables")
    parser.add_argument("--first-use", action="store_true", help="also the first-use table")
    parser.add_argument("--source", help="another checkout, measured in alternation (env table)")
    args = parser.parse_args(argv)
    if args.first_use:
        from benchmarks import first_use

        first_use.main(["--kernels"] + (["--source", args.source] if args.source else []))
        print()
    if args.source:
        print("\n".join(compare_table(args.source, args.quick)))
        print()
    if args.only != "core":
        print("\n".join(env_table(args.quick)))
        print()
    if args.only == "envs":
        return
    calls, repeats = (2000, 5) if args.quick else (20000, 7)

    from ctc_gym.config import Config
    from ctc_gym.models.cartpole import solve_reference
    from ctc_gym.reproduce import CONFIG_DIR, default_configs, reproduce

    cfg = Config.from_yaml(CONFIG_DIR / "paper.yaml")
    model = cfg.build_model()
    traj = cfg.trajectory
    t = traj.time_grid(cfg.h)
    desired = traj(t, 2)
    ref = solve_reference(model, traj, t)

    plant = cfg.build_plant(model)
    plant.reset(ref.q[0], ref.qdot[0])
    ctrl = cfg.build_controller(model)
    ctrl.reset(plant.q, plant.qdot)
    q, v = plant.q, plant.qdot
    k = [0]

    def ctrl_step():
        i = k[0] % t.size
        k[0] += 1
        ctrl.step(q, v, desired[:, i])

    u = np.array([0.1])
    rows = [
        ("Gymnasium CartPole-v1 env.step (yardstick)", bench_cartpole_v1(calls, repeats), None),
        (
            "controller step (ComputedTorqueController.step)",
            _median_per_call(ctrl_step, calls, repeats),
            50e-6,
        ),
        (
            "plant step, one 10 ms period (Plant.step)",
            _median_per_call(lambda: plant.step(u), calls, repeats),
            20e-6,
        ),
        (
            "reference solve, default 15 s task (1501 instants)",
            _median_per_call(lambda: solve_reference(model, traj, t), 3, repeats),
            0.2,
        ),
    ]
    from ctc_gym.models import cartpole

    def reproduce_fresh(tmp):
        cartpole._EPS_CACHE.clear()  # time the paper's ε-method reference too, every run
        reproduce(default_configs(), tmp)

    with tempfile.TemporaryDirectory() as tmp:
        rows.append(
            (
                "`ctc-gym reproduce`, both paper cases with figures (in process)",
                _median_per_call(lambda: reproduce_fresh(tmp), 1, 3 if args.quick else 5),
                10.0,
            )
        )
    yard = rows[0][1]

    def fmt(sec: float) -> str:
        if sec < 1e-3:
            return f"{sec * 1e6:.1f} µs"
        if sec < 1.0:
            return f"{sec * 1e3:.1f} ms"
        return f"{sec:.2f} s"

    print("| what | median | × CartPole-v1 step | target | met |")
    print("|---|---|---|---|---|")
    for name, sec, target in rows:
        met = "" if target is None else ("yes" if sec <= target else "NO")
        print(f"| {name} | {fmt(sec)} | {sec / yard:.1f} | {fmt(target) if target else '—'} | {met} |")


if __name__ == "__main__":
    main()
