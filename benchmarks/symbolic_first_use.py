"""First use of a symbolically declared system: a fresh process from ``import`` to its first step.

Run: ``python -m benchmarks.symbolic_first_use [--rounds K] [--hand-written]``. Each round starts
two fresh subprocesses that declare the cart-pole with :mod:`ctc_gym.symbolic` (its analytical
reference from the hand-written model), register it, make its residual env, reset and step:

* **cold**: ``NUMBA_CACHE_DIR`` and the generated-file folder (``CTC_GYM_SYMBOLIC_CACHE``) are
  empty: the kernels are derived and generated, and every kernel the env uses compiles;
* **warm**: a second process on the caches the cold one left.

``--hand-written`` also times the hand-written cart-pole's residual env from an empty numba
cache, as the yardstick. Each process reports its CPU time (``time.process_time()``, steadier
than the wall clock on a shared machine) and wall time [s] to the first step.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_CHILD = r"""
import json, sys, time
t0 = time.perf_counter(); c0 = time.process_time()
import gymnasium as gym
import numpy as np
import ctc_gym
if sys.argv[1] == "declared":
    from benchmarks.symbolic_first_use import declared_cartpole_system
    ctc_gym.register_system(declared_cartpole_system())
    env_id = "CartPoleDeclaredNatCoordResidual-v1"
else:
    env_id = "CartPoleNatCoordResidual-v1"
t_declare = time.process_time() - c0
env = gym.make(env_id)
env.reset(seed=0)
env.step(np.zeros(env.action_space.shape, dtype=np.float32))
print(json.dumps({"cpu": time.process_time() - c0, "wall": time.perf_counter() - t0,
                  "cpu_declare": t_declare}))
"""


def declared_cartpole_system():
    """The cart-pole declared by its energies, on the hand-written model's reference."""
    import sympy as sp

    from ctc_gym import symbolic
    from ctc_gym.models.base import GRAVITY_RANGE, LENGTH_RANGE, MASS_RANGE, System
    from ctc_gym.models.cartpole import SYSTEM, CartPoleModel

    d = symbolic.Declaration("cartpole_declared")
    x1, x2, z2 = d.coordinates(x1="m", x2="m", z2="m")
    v1, v2, w2 = d.velocities
    m1 = d.parameter("m1", 1.0, MASS_RANGE, "kg")
    m2 = d.parameter("m2", 1.0, MASS_RANGE, "kg")
    L = d.parameter("L", 1.0, LENGTH_RANGE, "m")
    g = d.parameter("g", 9.81, GRAVITY_RANGE, "m/s^2")
    c = d.parameter("viscous", 0.0, (0.0, 1e3), "N s/m")
    fc = d.parameter("coulomb", 0.0, (0.0, 1e3), "N")
    vc = d.parameter("coulomb_smoothing", 1e-3, (1e-6, 10.0), "m/s")
    (F1,) = d.inputs(F1="N")
    d.kinetic_energy((m1 * v1**2 + m2 * (v2**2 + w2**2)) / 2)
    d.potential_energy(m2 * g * z2)
    d.dissipation(c * v1**2 / 2)
    d.applied_forces({x1: -fc * sp.tanh(v1 / vc)})
    d.constraints(((x2 - x1) ** 2 + z2**2 - L**2) / 2)
    d.input_power(F1 * v1)
    d.controlled(x2)
    d.derived("psi", sp.atan2(x2 - x1, -z2), "rad")
    model = d.model_class(default_gains=CartPoleModel.default_gains, bases=(CartPoleModel,))
    return System(
        name="cartpole_declared",
        stem="CartPoleDeclared",
        model=model,
        title=SYSTEM.title,
        description=SYSTEM.description,
        outputs=SYSTEM.outputs,
        derived=SYSTEM.derived,
        friction=SYSTEM.friction,
        param_units=model.param_units,
    )


def run_child(which: str, numba_dir: str, symbolic_dir: str) -> dict:
    root = str(Path(__file__).resolve().parents[1])
    env = dict(os.environ, NUMBA_CACHE_DIR=numba_dir, CTC_GYM_SYMBOLIC_CACHE=symbolic_dir)
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, which], env=env, cwd=root, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--hand-written", action="store_true", help="also time the hand-written cart-pole")
    args = parser.parse_args(argv)
    for k in range(args.rounds):
        with tempfile.TemporaryDirectory() as numba_dir, tempfile.TemporaryDirectory() as sym_dir:
            cold = run_child("declared", numba_dir, sym_dir)
            warm = run_child("declared", numba_dir, sym_dir)
        print(
            f"round {k}: declared cart-pole, first step: cold {cold['cpu']:.1f} s CPU ({cold['wall']:.1f} s "
            f"wall; {cold['cpu_declare']:.2f} s CPU to import, declare and generate), warm "
            f"{warm['cpu']:.1f} s CPU ({warm['wall']:.1f} s wall)",
            flush=True,
        )
        if args.hand_written:
            with tempfile.TemporaryDirectory() as numba_dir, tempfile.TemporaryDirectory() as sym_dir:
                hand = run_child("hand", numba_dir, sym_dir)
            print(
                f"round {k}: hand-written cart-pole, cold: {hand['cpu']:.1f} s CPU "
                f"({hand['wall']:.1f} s wall)"
            )


if __name__ == "__main__":
    main()
