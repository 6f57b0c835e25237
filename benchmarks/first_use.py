"""First use of an environment: a fresh process from ``import`` to its first ``step``.

Run: ``python -m benchmarks.first_use [--env ID[,ID...] | --env all] [--rounds K] [--source DIR]``.
Each round starts two fresh subprocesses for the env id(s) (``all``: every registered system's
residual -v1 env, made and stepped in one process):

* **cold**: ``NUMBA_CACHE_DIR`` points at an empty folder, so every kernel the env uses compiles;
* **warm**: a second process on the cache the cold one left, as every later process runs;

and Gymnasium's ``CartPole-v1`` through the same steps as the yardstick. Each process measures
import + ``gymnasium.make`` + first ``reset`` + first ``step`` [s] (wall clock and CPU time: on a
shared machine the CPU time is the steadier figure) and lists what numba compiled, per
kernel, from numba's compile events (inclusive of the kernels compiled inside it; a kernel
loaded from the cache fires no event, so a warm process lists none).
``--source DIR`` measures another checkout of the package (e.g. the previous commit, exported
to a folder) in the same run, for a before/after table.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

#: The program each subprocess runs: it prints one JSON line.
_CHILD = r"""
import json, sys, time
t0 = time.perf_counter(); c0 = time.process_time()
import numba
from numba.core import event

class _Rec(event.Listener):
    def __init__(self):
        self.open, self.done = {}, []
    def on_start(self, ev):
        self.open[id(ev.data["dispatcher"]), str(ev.data["args"])] = time.perf_counter()
    def on_end(self, ev):
        key = id(ev.data["dispatcher"]), str(ev.data["args"])
        name = ev.data["dispatcher"].py_func.__qualname__.split("__")[0]
        self.done.append((name, time.perf_counter() - self.open.pop(key, time.perf_counter())))

rec = _Rec()
event.register("numba:compile", rec)
import gymnasium as gym
import numpy as np
env_ids = sys.argv[1].split(",")
if not env_ids[0].startswith("CartPole-v"):
    import ctc_gym  # noqa: F401
t_import = time.perf_counter() - t0
envs = [gym.make(i) for i in env_ids]
t_make = time.perf_counter() - t0
for env in envs:
    env.reset(seed=0)
t_reset = time.perf_counter() - t0
for env in envs:
    env.step(env.action_space.sample() * 0)
t_step = time.perf_counter() - t0
print(json.dumps({"import": t_import, "make": t_make, "reset": t_reset, "total": t_step,
                  "cpu": time.process_time() - c0, "kernels": rec.done}))
"""


def run_child(env_id: str, cache_dir: str, source: str) -> dict:
    """One fresh process on the package in folder ``source``: times [s] and numba's per-kernel
    compile/load times."""
    env = dict(os.environ, NUMBA_CACHE_DIR=cache_dir)
    env["PYTHONPATH"] = source + os.pathsep + env.get("PYTHONPATH", "")
    # cwd too: ``python -c`` puts the working directory ahead of PYTHONPATH
    out = subprocess.run(
        [sys.executable, "-c", _CHILD, env_id],
        env=env,
        cwd=source,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def _kernel_table(kernels: list[tuple[str, float]]) -> dict[str, float]:
    agg: dict[str, float] = {}
    for name, sec in kernels:
        agg[name] = max(agg.get(name, 0.0), sec)  # inclusive: the outermost call counts
    return dict(sorted(agg.items(), key=lambda kv: -kv[1]))


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--env",
        default="CartPoleNatCoordResidual-v1",
        help="an env id, several joined by commas (one process makes and steps each), or 'all': "
        "every registered system's residual -v1 env",
    )
    parser.add_argument("--rounds", type=int, default=1)
    parser.add_argument("--source", action="append", default=[], help="another checkout to compare")
    parser.add_argument("--kernels", action="store_true", help="list per-kernel times")
    args = parser.parse_args(argv)
    here = str(Path(__file__).resolve().parents[1])
    if args.env == "all":
        from ctc_gym.models import REGISTRY

        args.env = ",".join(
            f"{REGISTRY[name].env_name(True)}-v1" for name in sorted(REGISTRY) if REGISTRY[name].environments
        )
    sources = [("this checkout", here)] + [(s, s) for s in args.source]
    rows = []
    for label, src in sources:
        cold, warm, yard, kern = [], [], [], {}
        for _ in range(args.rounds):
            with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
                c = run_child(args.env, cache, src)
                w = run_child(args.env, cache, src)
                y = run_child("CartPole-v1", cache, src)
            cold.append(c)
            warm.append(w)
            yard.append(y)
            kern = {"cold": _kernel_table(c["kernels"]), "warm": _kernel_table(w["kernels"])}
        rows.append((label, cold, warm, yard))
        if args.kernels:
            print(f"\n{label}: per-kernel compile (cold) / load (warm) [s], last round")
            for kind in ("cold", "warm"):
                print(f"  {kind}: " + ", ".join(f"{k} {v:.2f}" for k, v in kern[kind].items()))
    print(
        f"\n| {args.env}: import → make → reset → first step | cold cache wall (cpu) | warm cache wall (cpu) "
        "| CartPole-v1 wall | target |"
    )
    print("|---|---|---|---|---|")
    med = statistics.median

    def fmt(xs: list[dict]) -> str:
        tot = sorted(x["total"] for x in xs)
        return f"{med(tot):.2f} s ({med(x['cpu'] for x in xs):.2f} s)" + (
            f" [{tot[0]:.2f}–{tot[-1]:.2f}]" if len(tot) > 1 else ""
        )

    for label, cold, warm, yard in rows:
        print(
            f"| {label} | {fmt(cold)} | {fmt(warm)} | {med(y['total'] for y in yard):.2f} s | "
            "cold ≤ 15 s CPU per system, warm ≤ 1.0 s |"
        )


if __name__ == "__main__":
    main()
