"""Forking after a threaded step, copying and pickling environments."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import numba
import pytest

ROOT = Path(__file__).resolve().parents[1]

FORK_SCRIPT = textwrap.dedent(
    """
    import multiprocessing as mp
    import numba
    import numpy as np
    from ctc_gym.envs.vector import CartPoleNatCoordVectorEnv

    def child(env, actions, conn):
        obs, *_ = env.step(actions)  # the threaded step, in the forked child
        conn.send(obs)

    if __name__ == "__main__":
        env = CartPoleNatCoordVectorEnv(num_envs=64, residual=True)
        assert env._sim.B >= env._sim.PARALLEL_MIN
        env.reset(seed=0)
        actions = np.random.default_rng(0).uniform(-1, 1, (64, 1))
        env.step(actions)  # the threaded step, in the parent
        print("layer", numba.threading_layer())
        ctx = mp.get_context("fork")
        a, b = ctx.Pipe()
        proc = ctx.Process(target=child, args=(env, actions, b))
        proc.start()
        proc.join(300)  # the observations fit the pipe's buffer
        got = a.recv() if a.poll(1) else None
        print("exitcode", proc.exitcode)
        expected, *_ = env.step(actions)
        assert got is not None and np.array_equal(got, expected), "child's step differs"
        print("ok")
    """
)


@pytest.mark.skipif(numba.config.NUMBA_NUM_THREADS < 2, reason="the threaded step needs two threads")
def test_forked_child_steps_after_a_threaded_step_in_the_parent(tmp_path):
    script = tmp_path / "fork_after_step.py"
    script.write_text(FORK_SCRIPT)
    env = {k: v for k, v in __import__("os").environ.items() if k != "NUMBA_THREADING_LAYER"}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env
    )
    out = proc.stdout + proc.stderr
    assert "exitcode 0" in proc.stdout and "ok" in proc.stdout, out
    assert "fork() called from a process already using GNU OpenMP" not in out
