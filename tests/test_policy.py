"""The reference policy on every registered system, and the checked boundary to the kernels.

``ComputedTorquePolicy`` must run the residual env's own controller (same form, same kernels,
same sizes) on every system, the elastic shaft's general servo form included; a wrong array size
handed to a controller kernel must be a ``ValueError`` naming the array, never a write past its
end. The tests marked ``boundscheck`` also run in CI with ``NUMBA_BOUNDSCHECK=1``, where any
out-of-bounds index inside a kernel is an ``IndexError``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from ctc_gym.control import ControllerBinding
from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models import REGISTRY
from ctc_gym.plant import Plant
from ctc_gym.policies import ComputedTorquePolicy
from ctc_gym.servo import GeneralServoController

ROOT = Path(__file__).resolve().parents[1]
SYSTEMS = sorted(name for name, system in REGISTRY.items() if system.environments)


def _ids(name: str) -> tuple[str, str]:
    system = REGISTRY[name]
    return f"ctc_gym:{system.env_name(False)}-v1", f"ctc_gym:{system.env_name(True)}-v1"


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", SYSTEMS)
def test_policy_equals_the_residual_envs_controller_through_resets(name):
    """On the plain env the policy's force equals, to 1e-9 of the input scale, the internal
    controller of the residual env with a zero residual: at every step of three episodes (two
    resets in between), with sensor noise so that the measurement path is exercised too."""
    plain_id, resid_id = _ids(name)
    kwargs = dict(max_episode_steps=80)
    plain, resid = gym.make(plain_id, **kwargs), gym.make(resid_id, **kwargs)
    scale = plain.unwrapped.options.force_scale
    policy = ComputedTorquePolicy(plain)
    state = None
    worst, steps = 0.0, 0
    for episode in range(3):
        obs, _ = plain.reset(seed=40 + episode)
        _, rinfo = resid.reset(seed=40 + episode)
        start = True
        while True:
            a, state = policy.predict(obs, state, np.array([start]))
            start = False
            # info's force_reference: the internal controller's inputs for the coming period
            worst = max(worst, float(np.max(np.abs(a * scale - rinfo["force_reference"]))) / scale)
            obs, _, te, tr, info = plain.step(a)
            _, _, rte, rtr, rinfo = resid.step(np.zeros(resid.action_space.shape, resid.action_space.dtype))
            worst = max(worst, float(np.max(np.abs(info["force_applied"] - rinfo["force_applied"]))) / scale)
            steps += 1
            assert (te, tr) == (rte, rtr)
            if te or tr:
                break
    assert steps >= 3 * 80 * 0.9
    assert worst <= 1e-9, worst


@pytest.mark.boundscheck
@pytest.mark.parametrize("name", SYSTEMS)
def test_policy_on_the_vector_env_equals_the_policy_on_single_envs(name):
    plain_id, _ = _ids(name)
    n = 2
    vec = gym.make_vec(plain_id, num_envs=n, vectorization_mode="vector_entry_point", max_episode_steps=40)
    singles = [gym.make(plain_id, max_episode_steps=40) for _ in range(n)]
    vpolicy, spolicies = ComputedTorquePolicy(vec), [ComputedTorquePolicy(e) for e in singles]
    vobs, _ = vec.reset(seed=3)
    sobs = [e.reset(seed=3 + i)[0] for i, e in enumerate(singles)]
    vstate, sstates = None, [None] * n
    for k in range(30):
        va, vstate = vpolicy.predict(vobs, vstate, np.full(n, k == 0))
        for i in range(n):
            sa, sstates[i] = spolicies[i].predict(sobs[i], sstates[i], np.array([k == 0]))
            np.testing.assert_array_equal(va[i], sa)
            sobs[i] = singles[i].step(sa)[0]
        vobs = vec.step(va)[0]


def test_the_quick_start_loop_runs_to_the_end_on_every_system_in_a_fresh_process():
    """A heap corruption aborts or kills the process: only a subprocess can see it as a failure."""
    code = textwrap.dedent(
        f"""
        import gymnasium as gym, numpy as np
        from ctc_gym.policies import ComputedTorquePolicy
        for name in {SYSTEMS!r}:
            from ctc_gym.models import REGISTRY
            env = gym.make("ctc_gym:" + REGISTRY[name].env_name(False) + "-v1")
            policy = ComputedTorquePolicy(env)
            obs, info = env.reset(seed=0); state, start = None, True
            steps = 0
            while True:
                action, state = policy.predict(obs, state, np.array([start])); start = False
                obs, r, terminated, truncated, info = env.step(action)
                steps += 1
                if terminated or truncated:
                    break
            print(name, steps, terminated, info.get("termination_reason", ""), flush=True)
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=900, env=env
    )
    assert proc.returncode == 0, f"exit {proc.returncode}\n{proc.stdout}\n{proc.stderr[-3000:]}"
    lines = proc.stdout.split("\n")
    for name in SYSTEMS:
        row = next(line for line in lines if line.startswith(name + " "))
        assert row.split()[2] == "False", row  # ran to truncation: no termination on any system


# ------------------------------------------------------------------ the checked boundary
def _binding_and_start(name: str):
    """The controller binding of a system and a consistent start (q, q̇, desired) from its env."""
    env = gym.make(_ids(name)[0])
    obs, _ = env.reset(seed=0)
    base = env.unwrapped
    sl, model = base.obs_slices, base.options.nominal
    start = (obs[sl["q"]].copy(), obs[sl["qdot"]].copy(), obs[sl["desired"]].reshape(3, model.l).copy())
    return ControllerBinding.for_system(model, base.options.system), start


def _cartpole_binding():
    return _binding_and_start("cartpole")


def _shaft_binding():
    return _binding_and_start("elastic_shaft")


def _reset_args(made):
    b, (q, v, yc) = made
    model = b.model
    return [b.memory(), q, v, yc, np.ascontiguousarray(model.params),
            np.ascontiguousarray(model.mass_inv), 0.01, 1e-9, 20, b.workspace()]  # fmt: skip


@pytest.mark.boundscheck
@pytest.mark.parametrize("make", [_cartpole_binding, _shaft_binding], ids=["closed", "general"])
@pytest.mark.parametrize(
    "field, shrink",
    [("ws", "work"), ("wm", "work"), ("iws", "work"), ("w", "mem"), ("w_prev", "mem"), ("q_prev", "mem")],
)
def test_a_wrong_workspace_size_is_a_value_error_naming_the_array(make, field, shrink):
    made = make()
    b, args = made[0], _reset_args(made)
    group = args[0] if shrink == "mem" else args[-1]
    arr = getattr(group, field)
    small = arr[tuple(slice(0, max(s - 1, 0)) if i == 0 else slice(None) for i, s in enumerate(arr.shape))]
    small = np.ascontiguousarray(small)
    group = group._replace(**{field: small})
    if shrink == "mem":
        args[0] = group
    else:
        args[-1] = group
    with pytest.raises(ValueError, match=rf"\b{field} must be a C-contiguous .* shape"):
        b.reset(*args)


@pytest.mark.parametrize("make", [_cartpole_binding, _shaft_binding], ids=["closed", "general"])
def test_the_binding_refuses_wrong_dtypes_layouts_and_read_only_outputs(make):
    made = make()
    b, args = made[0], _reset_args(made)
    good = b.reset(*args)
    assert good >= 0
    wrong = list(args)
    wrong[-1] = args[-1]._replace(iws=np.zeros(b.niws))  # float where int64 is needed
    with pytest.raises(ValueError, match="iws must be .*int64.*got dtype float64"):
        b.reset(*wrong)
    wrong = list(args)
    wrong[1] = np.zeros(2 * b.n)[::2]  # right shape, not contiguous
    with pytest.raises(ValueError, match="q must be .*non-contiguous"):
        b.reset(*wrong)
    wrong = list(args)
    w = b.memory().w
    w.setflags(write=False)
    wrong[0] = args[0]._replace(w=w)
    with pytest.raises(ValueError, match="w is written by the kernel but is read-only"):
        b.reset(*wrong)
    wrong = list(args)
    wrong[3] = np.zeros((2, b.l))
    with pytest.raises(ValueError, match=r"desired must be .*\(3, 1\)"):
        b.reset(*wrong)


def test_padded_workspaces_are_accepted_and_give_the_same_step():
    """Workspaces may be larger than needed (the environments pad them per cache line)."""
    made = _shaft_binding()
    b, args = made[0], _reset_args(made)
    mem_a, mem_b = b.memory(), b.memory()
    work = b.workspace()
    big = type(work)(np.zeros(work.ws.size + 17), np.zeros(tuple(s + 2 for s in work.wm.shape)),
                     np.zeros(work.iws.size + 3, dtype=np.int64))  # fmt: skip
    outs = []
    for mem, wk in ((mem_a, work), (mem_b, big)):
        a = list(args)
        a[0], a[-1] = mem, wk
        assert b.reset(*a) >= 0
        qdes, ydes, stats = np.zeros(b.n), np.zeros(b.n), np.zeros(5)
        kp = np.eye(b.n)
        b.step(mem, a[3], a[1], a[2], a[4], a[5], kp, kp, 0.01, 1e-9, 1e-9, 20, False, qdes, ydes, stats, wk)
        outs.append(np.concatenate([mem.w, qdes, ydes]))
    np.testing.assert_array_equal(outs[0], outs[1])


def test_the_python_controllers_and_plant_refuse_wrong_shapes_naming_the_argument():
    from ctc_gym.models import CartPoleModel

    model = CartPoleModel()
    ctc = ComputedTorqueController(model)
    z = np.zeros(model.num_unknowns)
    with pytest.raises(ValueError, match="z must have shape"):
        ctc.full_residual(z[:-1], np.zeros(2), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="qu_prev must have shape"):
        ctc.full_jacobian(z, np.zeros(1), np.zeros(2), np.zeros(3), np.zeros(3), np.zeros(3))
    system = REGISTRY["elastic_shaft"]
    shaft = system.model()
    gen = GeneralServoController(shaft, system.servo, servo_level=system.servo_level)
    with pytest.raises(ValueError, match="q must have shape"):
        gen.output(np.zeros(shaft.n - 1))
    with pytest.raises(ValueError, match="w must have shape"):
        gen.reduced_residual(np.zeros(3), np.zeros(shaft.n), np.zeros(shaft.n), np.zeros(3),
                             np.zeros(shaft.n), np.zeros(shaft.n))  # fmt: skip
    plant = Plant(model)
    with pytest.raises(ValueError, match="Plant.acceleration: q must have shape"):
        plant.acceleration(np.zeros(2), np.zeros(3), np.zeros(1))
    with pytest.raises(ValueError, match="Plant.step: u must have shape"):
        plant.step(np.zeros(2))


# ------------------------------------------------------------------ a sweep of actions and arguments
_ALL_IDS = [f"ctc_gym:{i}" for name in SYSTEMS for i in REGISTRY[name].ids()]


@pytest.mark.boundscheck
@pytest.mark.parametrize("env_id", _ALL_IDS)
def test_any_actions_and_actuation_arguments_run_inside_the_space(env_id):
    """Hypothesis draws actuation arguments (limits, delay, noise, preview) and actions far out of
    range, non-finite ones refused: every id either refuses the arguments in one line naming one
    of them, or runs with observations inside its space and finite rewards."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    kwargs_st = st.fixed_dictionaries(
        {},
        optional={
            "force_limit": st.one_of(st.none(), st.floats(0.01, 50.0), st.sampled_from([0.0, -1.0, 1e300])),
            "actuator_delay_steps": st.integers(-1, 4),
            "sensor_noise": st.fixed_dictionaries(
                {}, optional={"position": st.floats(0, 2e-3), "velocity": st.floats(0, 2e-2)}
            ),
            "preview_steps": st.integers(0, 6),
        },
    )

    @settings(max_examples=4, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
    @given(kwargs=kwargs_st, seed=st.integers(0, 2**31 - 1), amp=st.sampled_from([1.0, 3.0, 1e6]))
    def run(kwargs, seed, amp):
        try:
            env = gym.make(env_id, max_episode_steps=60, **kwargs)
        except ValueError as exc:
            assert "\n" not in str(exc) and any(k in str(exc) for k in kwargs), str(exc)
            return
        rng = np.random.default_rng(seed)
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for _ in range(60):
            obs, reward, te, tr, _ = env.step(amp * rng.uniform(-1, 1, size=env.action_space.shape))
            assert env.observation_space.contains(obs) and np.isfinite(reward)
            if te or tr:
                obs, _ = env.reset()
        with pytest.raises(ValueError):
            env.step(np.full(env.action_space.shape, np.nan))

    run()
