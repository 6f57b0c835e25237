"""Throughput of the core, with Gymnasium's CartPole-v1 step measured in the same run as yardstick.

Run: ``python -m benchmarks.run`` (add ``--quick`` for fewer repetitions). Prints a Markdown
table of medians; the numbers in the README come from this command.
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


def bench_cartpole_v1(calls: int, repeats: int) -> float:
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

    return _median_per_call(one, calls, repeats)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    args = parser.parse_args(argv)
    calls, repeats = (2000, 5) if args.quick else (20000, 7)

    from ctc_gym.config import Config
    from ctc_gym.reference import solve_reference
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
