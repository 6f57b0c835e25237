"""Ahead-of-time kernels: would a ``numba.pycc`` build make the residual env's first step fast?

Run: ``python -m benchmarks.aot [--rounds K] [--cold-rounds N | --no-cold] [--keep DIR]``. A
measurement, not a feature: nothing here is used by the library, and no file of ``ctc_gym`` is
edited — the compiled kernels are swapped into the imported modules of this benchmark's own
subprocesses only. ``numba.pycc`` is pending deprecation (since numba 0.57; numba is developing
a replacement), so the numbers answer "what would AOT buy", not "switch to pycc".

Why: a fresh process on a warm numba cache still takes seconds to its first step of
``ctc_gym:CartPoleNatCoordResidual-v1`` (:mod:`benchmarks.first_use`), most of it loading the
kernels from numba's cache and importing numba, not running them. An extension module compiled
ahead of time needs neither. Three steps, in a temporary folder (kept with ``--keep DIR``):

1. **Build.** One extension module, ``ctc_aot``, with ``numba.pycc`` of the seven entry points
   that Python calls at ``make``/``reset``/``step`` of the residual env: ``step_range`` and
   ``observe`` (env kernels), ``project`` and ``residuals`` (plant), ``ctrl_reset`` (the
   controller's reset), ``info_block`` (per-step info) and ``fixed_point`` (the cart-pole
   reference solver). Their argument types are ``numba.typeof`` of the real arguments of a freshly
   made env, as ``SimBatch`` passes them; their return types are written in :func:`return_types`.
   The build runs in a subprocess on an empty ``NUMBA_CACHE_DIR`` (a build from nothing, as on a
   wheel builder) with pycc's defaults: generic CPU (portable, unlike the JIT's host CPU) and
   numba's reference-counting runtime (``fixed_point`` returns new arrays). Printed: wall clock,
   CPU time (the build process and the C compiler it runs), time in ``cc.compile()``, module size.
   Without ``numba.pycc`` or a working C compiler the run stops with one line saying which (exit 2).
2. **Check.** In one process, the AOT kernels swapped into the real env (:func:`swap_in`) and the
   JIT env run the same seeded episodes of random actions, each reset with a new randomised
   trajectory (so each solves a new reference through ``fixed_point``); observation, reward,
   termination flags and every numeric info value are compared bitwise. Printed: how many values,
   the largest absolute difference, and any numba kernel the AOT env still compiled or loaded
   (expected: none). A difference stops the run (exit 1): the timings would be of other code.
3. **Time.** Fresh processes, interleaved round by round (so that drifting load on a shared
   machine hits every row alike); wall clock from the parent's launch to the child's first step
   returning (``time.time()`` on both sides; interpreter exit excluded):

   * **JIT, warm cache**: the env as installed, on the environment's own numba cache, after one
     untimed process that fills it — every process after the first runs so;
   * **JIT, empty cache**: on a new empty ``NUMBA_CACHE_DIR``, every kernel compiles — the first
     process after an install or an edit of the kernels (about a minute: one round by default,
     ``--cold-rounds N``, ``--no-cold`` to skip);
   * **AOT, numba imported**: the AOT kernels swapped in, ``ctc_gym`` importing numba as usual
     (it builds its dispatchers, never calls them);
   * **AOT, numba stub**: the same with a stand-in for numba first on ``PYTHONPATH``: a package
     named ``numba`` whose ``njit`` returns a plain wrapper around the Python function (counting
     its calls, expected: none) — it stands in for a ``ctc_gym`` restructured never to import
     numba when it has AOT kernels, which does not exist;
   * ``import numpy, gymnasium`` and ``import numba``: the import floors;
   * Gymnasium's **CartPole-v1** through the same make/reset/step: the yardstick.

How to read the table (median and range over rounds): AOT-with-numba against JIT-warm is what
loading cached kernels costs; AOT-with-stub against AOT-with-numba is importing numba (compare
the ``import numba`` row); AOT-with-stub against ``import numpy, gymnasium`` and CartPole-v1 is
what ``ctc_gym`` itself costs at first use. JIT-warm minus AOT-with-stub is the most an AOT build
could save per process; the build time is what it would cost on every release, per platform,
Python and numba version — and JIT-empty is what it would save on a user's first process.
"""

from __future__ import annotations

import argparse
import contextlib
import inspect
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import Any

ENV_ID = "ctc_gym:CartPoleNatCoordResidual-v1"
#: Name of the extension module the build writes (``ctc_aot.<platform tag>.so``).
MODULE = "ctc_aot"
_REPO = str(Path(__file__).resolve().parents[1])

#: The numba stand-in of the "AOT, numba stub" row, {path: source}: just what ``ctc_gym`` uses
#: of numba at import and construction; ``njit`` functions run as Python, counted.
_STUB = {
    "numba/__init__.py": '''"""Not numba: a stand-in that lets ctc_gym import without it (benchmarks.aot)."""
import os as _os
import types as _types

from .core.dispatcher import CALLS, Dispatcher

__version__ = "stub"
config = _types.SimpleNamespace(THREADING_LAYER="forksafe", NUMBA_NUM_THREADS=_os.cpu_count() or 1)
prange = range


def get_num_threads():
    return 1


def njit(*args, **options):
    if args and callable(args[0]):
        return Dispatcher(args[0], options)
    return lambda fn: Dispatcher(fn, options)


jit = njit
''',
    "numba/core/__init__.py": "",
    "numba/core/dispatcher.py": """CALLS = [0]  # calls of any stub dispatcher: an AOT env should make none


class Dispatcher:
    def __init__(self, fn, options):
        self.py_func = fn
        self.targetoptions = options
        self.signatures = []

    def __call__(self, *args, **kwargs):
        CALLS[0] += 1
        return self.py_func(*args, **kwargs)
""",
}


# ---------------------------------------------------------------------------- the AOT module
def entry_points(env: Any) -> dict[str, tuple[Callable, tuple]]:
    """{name: (numba dispatcher, arguments)} of the entry points Python calls at make/reset/step
    of the residual env ``env`` (as made by ``gymnasium.make``, not yet reset), with arguments of
    the real types, as ``SimBatch`` and the env pass them (their values only serve the typing)."""
    import numpy as np

    from ctc_gym.envs import layout
    from ctc_gym.models import cartpole

    u = env.unwrapped
    sim = u._sim
    world = sim._world()
    b = 0
    opts = u.options
    return {
        "step_range": (sim.ek.step_range, (0, 1, 0, sim._all) + world),
        "observe": (sim.ek.observe, (0,) + world),
        "project": (
            sim.pk.project,
            (sim.q[b].copy(), sim.v[b].copy(), sim.pp[b], sim.minvp[b], 1e-14, 50)
            + (sim._pws0, sim._pwm0, sim._piws0),
        ),
        "residuals": (
            sim.pk.residuals,
            (sim.q[b], sim.v[b], sim.pp[b], sim._pws0, sim._pwm0, sim._piws0),
        ),
        "ctrl_reset": (
            sim.ck.reset,
            (sim.w[b], sim.w_prev[b], sim.qu_prev[b], sim.yu_prev[b], sim.q[b] + 0.0, sim.v[b] + 0.0)
            + (np.zeros((3, sim.l)), sim.pn, sim.minvn, opts.h, opts.tol_residual, opts.max_iterations)
            + (sim._cws0, sim._cwm0, sim._ciws0),
        ),
        "info_block": (layout.info_block, u._info_call()),
        "fixed_point": (cartpole._fixed_point, (np.zeros((10, 27)), 1.0, 9.81, 10)),
    }


def return_types() -> dict[str, Any]:
    """The numba return type of each entry point of :func:`entry_points`."""
    from numba import types

    f8 = types.float64
    return {
        "step_range": types.none,
        "observe": types.boolean,
        "project": types.int64,
        "residuals": types.UniTuple(f8, 2),
        "ctrl_reset": types.int64,
        "info_block": types.none,
        "fixed_point": types.Tuple((types.Array(f8, 3, "C"), types.Array(f8, 2, "C"))),
    }


def _build_here(out_dir: str, name: str) -> None:
    """Subprocess of :func:`build`: compile the module, print one JSON line (or exit 2 with the
    missing piece)."""
    t0 = time.perf_counter()
    import warnings

    try:
        from numba.core.errors import NumbaPendingDeprecationWarning

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)  # said in the docstring
            from numba.pycc import CC
            from numba.pycc.platform import external_compiler_works
    except ImportError as exc:
        print(json.dumps({"missing": f"numba.pycc is not importable ({exc})"}))
        sys.exit(2)
    if not external_compiler_works():
        print(json.dumps({"missing": "numba.pycc found no working C compiler (install gcc or set CC)"}))
        sys.exit(2)
    import gymnasium as gym
    import numba

    cc = CC(name)
    cc.output_dir = out_dir
    ret = return_types()
    sigs = {}
    for entry, (disp, args) in entry_points(gym.make(ENV_ID)).items():
        sig = ret[entry](*(numba.typeof(a) for a in args))
        sigs[entry] = str(sig)
        cc.export(entry, sig)(disp.py_func)
    t1 = time.perf_counter()
    cc.compile()
    t2 = time.perf_counter()
    path = os.path.join(out_dir, cc.output_file)
    print(json.dumps({"module": path, "compile_wall": t2 - t1, "setup_wall": t1 - t0, "signatures": sigs}))


def _child_env(pythonpath: list[str], cache_dir: str | None = None) -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(pythonpath + [env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    return env


def _run_function(call: str, pythonpath: list[str], cwd: str, cache_dir: str | None = None) -> dict:
    """Run ``benchmarks.aot.<call>`` in a fresh process; its last stdout line, as JSON. A failure
    without that line stops the run (exit 1) with the end of its stderr."""
    code = f"import benchmarks.aot as m; m.{call}"
    out = subprocess.run(
        [sys.executable, "-c", code],
        env=_child_env(pythonpath + [_REPO], cache_dir),
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    lines = out.stdout.strip().splitlines()
    if lines and lines[-1].startswith("{"):
        res = json.loads(lines[-1])
        res["returncode"] = out.returncode
        return res
    tail = out.stderr.strip().splitlines()[-1:] or ["no output"]
    sys.exit(f"aot: {call.split('(')[0]} failed (exit {out.returncode}): {tail[0]}")


def build(out_dir: str, name: str = MODULE) -> dict:
    """Build the extension module ``name`` into ``out_dir`` in a fresh process on an empty numba
    cache; its path, size [bytes], wall clock and CPU time [s] (the build process and its
    children, the C compiler included), time in ``cc.compile()`` and the exported signatures."""
    with tempfile.TemporaryDirectory(prefix="numba-cache-", dir=out_dir) as cache:
        c0, t0 = os.times(), time.perf_counter()
        res = _run_function(f"_build_here({out_dir!r}, {name!r})", [], out_dir, cache)
        wall, c1 = time.perf_counter() - t0, os.times()
    if "missing" in res:
        print(f"aot: cannot build: {res['missing']}", file=sys.stderr)
        sys.exit(2)
    res["wall"] = wall
    res["cpu"] = (c1.children_user - c0.children_user) + (c1.children_system - c0.children_system)
    res["size"] = os.path.getsize(res["module"])
    return res


def swap_in(aot: ModuleType) -> Callable[[], None]:
    """Make every env made from now on call the AOT module ``aot``'s functions instead of the
    numba dispatchers (by replacing them in the imported ``ctc_gym`` modules, from outside);
    returns the function that undoes it. The timed subprocesses run this function's source."""
    import ctc_gym.envs.batch as batch
    import ctc_gym.envs.env as env_module
    import ctc_gym.models.cartpole as cartpole

    saved = cartpole._fixed_point, env_module.info_block, batch.SimBatch._compile
    compile_jit = batch.SimBatch._compile

    def _compile(self):
        compile_jit(self)  # builds the dispatchers (not compiled); replaced here, never called
        self.pk = self.pk._replace(project=aot.project, residuals=aot.residuals)
        self.ck = self.ck._replace(reset=aot.ctrl_reset)
        self.ek = self.ek._replace(observe=aot.observe, step_range=aot.step_range)

    cartpole._fixed_point = aot.fixed_point  # called by solve_reference, at each new trajectory
    env_module.info_block = aot.info_block  # the per-step info
    batch.SimBatch._compile = _compile

    def undo() -> None:
        cartpole._fixed_point, env_module.info_block, batch.SimBatch._compile = saved

    return undo


# ---------------------------------------------------------------------------- the check
def _rollout(episodes: int, steps: int, seed: int) -> Any:
    """Every number of ``episodes`` seeded episodes (at most ``steps`` steps of random actions,
    randomised trajectory) of a new residual env, concatenated."""
    import gymnasium as gym
    import numpy as np

    env = gym.make(ENV_ID, randomize_trajectory=True)
    rng = np.random.default_rng(seed)

    def flat(obs, info, *more) -> list:
        vals = [obs] + [info[k] for k in sorted(info) if not isinstance(info[k], dict)] + list(more)
        return [np.asarray(v, dtype=np.float64).ravel() for v in vals]

    out = []
    for ep in range(episodes):
        obs, info = env.reset(seed=seed + ep)
        out += flat(obs, info)
        for _ in range(steps):
            a = rng.uniform(-1, 1, size=env.action_space.shape).astype(env.action_space.dtype)
            obs, reward, term, trunc, info = env.step(a)
            out += flat(obs, info, reward, term, trunc)
            if term or trunc:
                break
    return np.concatenate(out)


def _compare_here(name: str, episodes: int, steps: int, seed: int) -> None:
    """Subprocess of :func:`compare`: print one JSON line."""
    import gc
    import importlib

    import numpy as np
    from numba.core.dispatcher import Dispatcher

    from ctc_gym.envs import core

    undo = swap_in(importlib.import_module(name))
    aot = _rollout(episodes, steps, seed)
    # In this process no kernel ran before: a dispatcher with a signature is one the AOT env used.
    used = [o for o in gc.get_objects() if isinstance(o, Dispatcher) and o.signatures]
    used_names = sorted({d.py_func.__qualname__.split("__")[0] for d in used})
    undo()
    core._TABLES.clear()  # the episode tables (references) of the same seeds: solved again by the JIT
    jit = _rollout(episodes, steps, seed)
    same = aot.shape == jit.shape
    print(
        json.dumps(
            {
                "values": int(aot.size),
                "same_length": same,
                "equal": bool(same and np.array_equal(aot, jit, equal_nan=True)),
                "max_abs_diff": float(np.nanmax(np.abs(aot - jit))) if same else None,
                "jit_kernels_in_aot_env": used_names,
            }
        )
    )


def compare(build_dir: str, name: str = MODULE, episodes: int = 3, steps: int = 500, seed: int = 3) -> dict:
    """AOT against JIT on the same seeded episodes, in one fresh process (warm numba cache): the
    number of values compared, whether all are bitwise equal, the largest absolute difference,
    and the numba kernels the AOT env still compiled or loaded."""
    return _run_function(f"_compare_here({name!r}, {episodes}, {steps}, {seed})", [build_dir], build_dir)


# ---------------------------------------------------------------------------- the timing
#: The timed subprocess (after the source of :func:`swap_in`): ``argv[1]`` is the case; prints
#: one JSON line with the time of the first step's end and what numba did.
_FIRST_STEP = r"""
import sys, time
case = sys.argv[1]
if case == "import numpy, gymnasium":
    import numpy, gymnasium
elif case == "import numba":
    import numba
else:
    import gymnasium
    if case == "aot":
        import importlib
        swap_in(importlib.import_module(sys.argv[3]))
    env = gymnasium.make(sys.argv[2])
    env.reset(seed=0)
    env.step(env.action_space.sample() * 0)
t = time.time()
import gc, json
out = {"t": t}
if case in ("jit", "aot"):
    import numba
    from numba.core.dispatcher import Dispatcher
    out["numba"] = numba.__version__
    out["jit_kernels"] = sum(1 for o in gc.get_objects() if isinstance(o, Dispatcher) and o.signatures)
    if numba.__version__ == "stub":
        out["stub_calls"] = numba.core.dispatcher.CALLS[0]
print(json.dumps(out))
"""


def first_step(case: str, env_id: str, pythonpath: list[str], cwd: str, cache_dir: str | None) -> dict:
    """One fresh process of ``case`` (``jit``, ``aot``, ``import numpy, gymnasium`` or ``import
    numba``): wall clock [s] from launch to the end of its first step (or imports), with what
    numba compiled or loaded in it (``jit_kernels``) and the stub's Python calls."""
    program = "from __future__ import annotations\n" + inspect.getsource(swap_in) + _FIRST_STEP
    env = _child_env(pythonpath, cache_dir)
    t0 = time.time()
    out = subprocess.run(
        [sys.executable, "-c", program, case, env_id, MODULE],
        env=env,
        cwd=cwd,
        capture_output=True,
        text=True,
    )
    if out.returncode:
        tail = out.stderr.strip().splitlines()[-1:] or ["no output"]
        sys.exit(f"aot: the {case!r} process for {env_id} failed: {tail[0]}")
    res = json.loads(out.stdout.strip().splitlines()[-1])
    res["wall"] = res.pop("t") - t0
    return res


def time_first_steps(root: str, build_dir: str, stub_dir: str, rounds: int, cold_rounds: int) -> dict:
    """{row label: [per-round result of :func:`first_step`]}, the rows interleaved round by round;
    ``cold_rounds`` rounds of the empty-cache row (each on a new cache folder under ``root``)."""
    cases: dict[str, tuple[str, str, list[str], bool]] = {  # label: case, env id, path, empty cache
        "JIT, warm numba cache": ("jit", ENV_ID, [], False),
        "JIT, empty numba cache": ("jit", ENV_ID, [], True),
        "AOT module, ctc_gym importing numba": ("aot", ENV_ID, [build_dir], False),
        "AOT module, numba replaced by the import stub": ("aot", ENV_ID, [stub_dir, build_dir], False),
        "`import numpy, gymnasium`": ("import numpy, gymnasium", "", [], False),
        "`import numba`": ("import numba", "", [], False),
        "Gymnasium CartPole-v1 (yardstick)": ("jit", "CartPole-v1", [], False),
    }
    first_step("jit", ENV_ID, [], root, None)  # fills the environment's numba cache, untimed
    n = {label: cold_rounds if c[3] else rounds for label, c in cases.items()}
    res: dict[str, list[dict]] = {label: [] for label in cases if n[label]}
    for r in range(max(rounds, cold_rounds)):
        for label, (case, env_id, path, cold) in cases.items():
            if r >= n[label]:
                continue
            if cold:
                with tempfile.TemporaryDirectory(prefix="numba-cache-", dir=root) as cache:
                    res[label].append(first_step(case, env_id, path, root, cache))
            else:
                res[label].append(first_step(case, env_id, path, root, None))
    return res


# ---------------------------------------------------------------------------- the report
def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--rounds", type=int, default=5, help="fresh processes per row (default 5)")
    parser.add_argument("--cold-rounds", type=int, default=1, help="of the empty-cache row (default 1)")
    parser.add_argument("--no-cold", action="store_true", help="skip the empty-cache row (--cold-rounds 0)")
    parser.add_argument("--keep", metavar="DIR", help="build and keep everything in DIR (and results.json)")
    args = parser.parse_args(argv)
    cold_rounds = 0 if args.no_cold else args.cold_rounds
    t_run = time.perf_counter()
    if args.keep:
        os.makedirs(args.keep, exist_ok=True)
        folder = contextlib.nullcontext(str(Path(args.keep).resolve()))
    else:
        folder = tempfile.TemporaryDirectory(prefix="ctc-aot-")
    with folder as root:
        build_dir, stub_dir = os.path.join(root, "build"), os.path.join(root, "stub")
        os.makedirs(build_dir, exist_ok=True)
        for rel, src in _STUB.items():
            path = Path(stub_dir, rel)
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(src)

        b = build(build_dir)
        print(
            f"build of {Path(b['module']).name} ({len(b['signatures'])} entry points, numba.pycc, "
            f"empty numba cache): {b['wall']:.1f} s wall, {b['cpu']:.1f} s CPU "
            f"(cc.compile() {b['compile_wall']:.1f} s wall), {b['size'] / 1e3:.0f} kB"
        )
        episodes = 3
        c = compare(build_dir, episodes=episodes)
        left = ", ".join(c["jit_kernels_in_aot_env"]) or "none"
        print(
            f"AOT vs JIT, {episodes} seeded episodes (random actions and trajectories): "
            f"{c['values']} values, "
            f"{'bitwise equal' if c['equal'] else 'DIFFERENT'} (max |diff| {c['max_abs_diff']}); "
            f"numba kernels the AOT env compiled or loaded: {left}"
        )
        if not c["equal"]:
            sys.exit(1)

        res = time_first_steps(root, build_dir, stub_dir, args.rounds, cold_rounds)
        med = statistics.median
        for label, recs in res.items():
            if label.startswith("AOT"):
                kernels = max(r["jit_kernels"] for r in recs)
                calls = max(r.get("stub_calls") or 0 for r in recs)
                if kernels or calls:
                    print(f"note: {label}: {kernels} numba kernels compiled or loaded, {calls} stub calls")
        print(
            f"\nfresh process, launch → end of the first step of {ENV_ID} (make, reset(seed=0), step); "
            f"{args.rounds} rounds, interleaved\n"
        )
        print("| first step of the residual env | wall clock |")
        print("|---|---|")
        for label, recs in res.items():
            w = sorted(r["wall"] for r in recs)
            spread = f" ({w[0]:.2f}–{w[-1]:.2f})" if len(w) > 1 else " (1 run)"
            print(f"| {label} | {med(w):.2f} s{spread} |")
        if args.keep:
            with open(os.path.join(root, "results.json"), "w") as fh:
                json.dump({"build": b, "compare": c, "first_step": res}, fh, indent=1)
    print(f"\nwhole run: {time.perf_counter() - t_run:.0f} s")


if __name__ == "__main__":
    main()
