"""Forking after a threaded step, copying and pickling environments."""

from __future__ import annotations

import copy
import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numba
import numpy as np
import pytest

import ctc_gym  # noqa: F401
from ctc_gym.envs.vector import NatCoordVectorEnv

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")

ROOT = Path(__file__).resolve().parents[1]

FORK_SCRIPT = textwrap.dedent(
    """
    import multiprocessing as mp
    import numba
    import numpy as np
    from ctc_gym.envs.vector import NatCoordVectorEnv

    def child(env, actions, conn):
        obs, *_ = env.step(actions)  # the threaded step, in the forked child
        conn.send(obs)

    if __name__ == "__main__":
        env = NatCoordVectorEnv(num_envs=64, residual=True)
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
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_THREADING_LAYER"}
    env["PYTHONPATH"] = str(ROOT)
    proc = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path, env=env
    )
    out = proc.stdout + proc.stderr
    assert "exitcode 0" in proc.stdout and "ok" in proc.stdout, out
    assert "fork() called from a process already using GNU OpenMP" not in out


KW = {
    "trajectory": {"duration": 1.0, "moves": [{"distance": 0.2, "steepness": 1.5, "center": 0.5}]},
    "randomize_trajectory": {"distance": [0.1, 0.3], "steepness": [1.0, 1.5], "center": [0.4, 0.6]},
    "sensor_noise": {"position": 1e-3},
    "force_limit": 0.3,
}


def _kernels(sim) -> dict[str, object]:
    """Every compiled kernel a SimBatch calls, by name."""
    groups = {"pk": sim.pk, "ck": sim.ctrl.kernels, "ek": sim.ek}
    return {f"{group}.{name}": getattr(k, name) for group, k in groups.items() for name in k._fields}


def _signatures(sim) -> dict[str, int]:
    return {name: len(disp.signatures) for name, disp in _kernels(sim).items()}


def _copies(env):
    return {"deepcopy": copy.deepcopy(env), "pickle": pickle.loads(pickle.dumps(env))}


def test_copied_vector_env_steps_identically_without_compiling_again():
    env = NatCoordVectorEnv(num_envs=3, residual=True, **KW)
    env.reset(seed=4)
    rng = np.random.default_rng(0)
    for _ in range(5):
        env.step(rng.uniform(-1, 1, (3, 1)))
    before = _signatures(env._sim)
    copies = _copies(env)
    for _ in range(120):  # 100-step episodes: the copies reset alike too
        act = rng.uniform(-1, 1, (3, 1))
        ref = env.step(act)
        for name, other in copies.items():
            got = other.step(act)
            for a, b in zip(ref[:4], got[:4]):
                assert np.array_equal(a, b), name
    for name, other in copies.items():
        assert all(k is _kernels(env._sim)[n] for n, k in _kernels(other._sim).items()), name
        assert not other._sim.pn.flags.writeable, name  # read-only as in the original
    assert _signatures(env._sim) == before  # nothing was compiled for the copies' argument types


def test_copied_single_env_steps_identically_without_compiling_again():
    env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", **KW)
    env.reset(seed=2)
    sim = env.unwrapped._sim
    env.step(np.zeros(1))
    before = _signatures(sim)
    copies = _copies(env)
    for k in range(30):
        act = np.array([np.sin(k)])
        ref = env.step(act)
        for name, other in copies.items():
            got = other.step(act)
            assert np.array_equal(ref[0], got[0]) and ref[1] == got[1], name
    assert _signatures(sim) == before


@pytest.mark.parametrize("vector", [False, True])
def test_rendered_rgb_array_env_pickles_and_renders_alike(vector):
    if vector:
        env = NatCoordVectorEnv(num_envs=2, residual=True, render_mode="rgb_array", **KW)
    else:
        env = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", render_mode="rgb_array", **KW)
    env.reset(seed=1)
    frame = env.render()
    assert frame.std() > 0
    for name, other in _copies(env).items():
        assert np.array_equal(other.render(), frame), name
        other.close()
    env.close()
