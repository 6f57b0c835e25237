"""Checks for a system of your own, the same the bundled systems pass.

``check_system(system)`` runs every check below on a registered :class:`~ctc_gym.models.System`
(``ctc_gym.register_system`` first) and returns what each measured; a failing check raises
``AssertionError`` naming the check and the quantity that failed. Each check is also a function
of its own, for a test suite that wants one test per check (``tests/test_registry.py`` does
that for every bundled system):

- :func:`check_api`: Gymnasium's ``check_env`` on every id of the system, and its generated
  manual has the sections, the observation shape and the outputs with their units;
- :func:`check_determinism`: the same seed gives the same episode, bit for bit;
- :func:`check_vector`: the native vector env equals single envs, plain and residual;
- :func:`check_layout`: each block of the observation holds the state it names;
- :func:`check_jacobians`: Φ_q, the contraction ∂(Φ_qᵀλ − Hu)/∂q, ∂Q/∂q, ∂Q/∂q̇ and Φ̇_q q̇
  against central finite differences of the model's own functions;
- :func:`check_plant`: the compiled Baumgarte/RK4 plant against scipy's DOP853 on the index-1
  DAE, written here with NumPy, under the reference's inputs;
- :func:`check_reference`: the analytical inputs, held, drive the plant along the desired
  outputs open loop;
- :func:`check_tracking`: the controller alone keeps every output within one reward scale of its
  path over the default task, and its error shrinks with the control period h.

Every check runs in seconds on a compiled system (the first call compiles its kernels).
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The checks of :func:`check_system`, in order.
CHECKS = ("api", "determinism", "vector", "layout", "jacobians", "plant", "reference", "tracking")


def _ids(system: Any) -> list[str]:
    return [f"ctc_gym:{i}" for i in system.ids()]


def _make(system: Any, residual: bool, **kwargs: Any):
    import gymnasium as gym

    return gym.make(f"ctc_gym:{system.env_name(residual)}-v1", **kwargs)


def _rollout(env, seed: int, steps: int = 120, scale: float = 0.05) -> np.ndarray:
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    for _ in range(steps):
        a = (scale * rng.uniform(-1, 1, size=env.action_space.shape)).astype(env.action_space.dtype)
        obs, r, te, tr, _ = env.step(a)
        out.append(np.append(obs, [r, te, tr]))
        if te or tr:
            break
    return np.concatenate(out)


def check_api(system: Any) -> None:
    """``check_env`` (render check aside) on every registered id of ``system``, and the manual:
    its sections, the observation shape, each output with its unit, the residual action."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    for env_id in _ids(system):
        env = gym.make(env_id)
        check_env(env.unwrapped, skip_render_check=True)
        doc = type(env.unwrapped).__doc__ or ""
        for section in (
            "## Description",
            "## Action Space",
            "## Observation Space",
            "## Rewards",
            "## Arguments",
        ):
            assert section in doc, f"{env_id}: the manual has no {section!r}"
        assert f"({env.observation_space.shape[0]},)" in doc, f"{env_id}: the manual's observation shape"
        for q in system.outputs:
            assert f"{q.label}ᵈ" in doc and q.unit in doc, (
                f"{env_id}: the manual omits output {q.name} [{q.unit}]"
            )
        residual = env_id.split(":")[-1].startswith(system.env_name(True))
        action = doc.split("## Action Space")[1].split("##")[0]
        assert ("residual" in action) == residual, f"{env_id}: the manual's action space"
        env.close()


def check_determinism(system: Any, seed: int = 3) -> None:
    """Two envs of every id, reset with the same seed and given the same actions, give the same
    observations, rewards and flags, bit for bit."""
    import gymnasium as gym

    for env_id in _ids(system):
        a, b = gym.make(env_id), gym.make(env_id)
        np.testing.assert_array_equal(_rollout(a, seed), _rollout(b, seed), err_msg=f"{env_id}: same seed")


def check_vector(system: Any, residual: bool | None = None, n: int = 3, steps: int = 60) -> None:
    """The native vector env (``vector_entry_point``) equals ``n`` single envs seeded 10 + i:
    observations, rewards, flags, ``info["q"]`` and the output errors, bit for bit (plain and
    residual, or the one ``residual`` names)."""
    import gymnasium as gym

    for res in (False, True) if residual is None else (residual,):
        env_id = f"ctc_gym:{system.env_name(res)}-v1"
        vec = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point")
        singles = [gym.make(env_id) for _ in range(n)]
        vo, _ = vec.reset(seed=10)
        for i, e in enumerate(singles):
            np.testing.assert_array_equal(
                vo[i], e.reset(seed=10 + i)[0], err_msg=f"{env_id}: reset of env {i}"
            )
        rng = np.random.default_rng(0)
        for _ in range(steps):
            a = (0.05 * rng.uniform(-1, 1, size=(n,) + singles[0].action_space.shape)).astype(np.float32)
            vo, vr, vte, vtr, vinfo = vec.step(a)
            for i, e in enumerate(singles):
                o, r, te, tr, info = e.step(a[i])
                np.testing.assert_array_equal(o, vo[i], err_msg=f"{env_id}: observation of env {i}")
                assert (r, te, tr) == (vr[i], vte[i], vtr[i]), f"{env_id}: reward or flags of env {i}"
                np.testing.assert_array_equal(info["q"], vinfo["q"][i], err_msg=f"{env_id}: q of env {i}")
                errors = [info[f"{q.name}_error"] for q in system.outputs]
                np.testing.assert_array_equal(vec.unwrapped.output_errors()[i], errors)
            if (vte | vtr).any():
                break
        vec.close()


def check_layout(system: Any, steps: int = 30) -> None:
    """Each block of the residual env's observation holds what it names, after ``steps`` steps
    of the controller alone (no noise: measured = true): q, q̇, the desired outputs, the errors,
    the derived quantities, the phase and the controller's force."""
    from .envs.layout import observation_fields

    env = _make(system, True)
    obs, info = env.reset(seed=0)
    for _ in range(steps):
        obs, _, _, _, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    u = env.unwrapped
    sl, opts = u.obs_slices, u.options
    m = opts.nominal
    assert [f.name for f in observation_fields(opts)][:2] == ["q", "qdot"], "the observation starts with q, q̇"
    np.testing.assert_array_equal(obs[sl["q"]], info["q"])
    np.testing.assert_array_equal(obs[sl["qdot"]], info["qdot"])
    des = opts.trajectory(np.array([info["t"]]), 2).reshape(3, m.l)
    np.testing.assert_allclose(obs[sl["desired"]], des.reshape(-1), rtol=0, atol=1e-12, err_msg="desired")
    errs = [info[f"{q.name}_error"] for q in system.outputs]
    np.testing.assert_allclose(obs[sl["error"]], errs, rtol=0, atol=1e-12, err_msg="error")
    for q in system.derived:
        derived = m.derived(info["q"])[q.name]
        np.testing.assert_allclose(obs[sl[f"derived:{q.name}"]], derived, rtol=0, atol=1e-12, err_msg=q.name)
    assert abs(obs[sl["phase"]][0] - info["t"] / opts.trajectory.duration) < 1e-12, "phase"
    np.testing.assert_allclose(obs[sl["force_reference"]], np.atleast_1d(info["force_reference"]))
    assert env.observation_space.shape[0] == max(s.stop for s in sl.values()), (
        "the layout covers the observation"
    )


def _random_state(model, rng):
    """A configuration near the reference's start, projected onto the constraints, and rates."""
    from .plant import Plant

    ref = model.analytical_reference(model.trajectory_from_dict({}), np.array([0.0, 0.01]))
    plant = Plant(model)
    plant.reset(
        ref.q[0] + 0.01 * rng.standard_normal(model.n), ref.qdot[0] + 0.1 * rng.standard_normal(model.n)
    )
    return plant.q, plant.qdot


def check_jacobians(system: Any, seed: int = 1, eps: float = 1e-6) -> None:
    """The model's Jacobians against central differences (step ``eps``) of its own functions at
    a random consistent state: Φ_q of φ, the contraction of Φ_qᵀλ − H(q)u, ∂Q/∂q, ∂Q/∂q̇, and
    Φ̇_q q̇ against d/dt Φ_q along q̇."""
    model = system.model()
    rng = np.random.default_rng(seed)
    q, v = _random_state(model, rng)
    lam, u = rng.standard_normal(model.m), rng.standard_normal(model.l)
    jac = model.phi_q(q)
    contraction = model.contraction(q, lam, u)
    dQ = np.zeros((2, model.n, model.n))
    model.kernels.gen_force_jac(q, v, model.params, dQ[0], dQ[1])

    def gen(qq):
        return model.phi_q(qq).T @ lam - model.input_matrix(qq) @ u

    for j in range(model.n):
        e = np.zeros(model.n)
        e[j] = eps
        name = model.coordinate_names[j]
        np.testing.assert_allclose(
            (model.phi(q + e) - model.phi(q - e)) / (2 * eps),
            jac[:, j],
            atol=1e-7,
            err_msg=f"phi_q, column {name}",
        )
        np.testing.assert_allclose(
            (gen(q + e) - gen(q - e)) / (2 * eps),
            contraction[:, j],
            atol=1e-6,
            err_msg=f"contraction, column {name}",
        )
        np.testing.assert_allclose(
            (model.gen_force(q + e, v) - model.gen_force(q - e, v)) / (2 * eps),
            dQ[0][:, j],
            atol=1e-6,
            err_msg=f"dQ/dq, column {name}",
        )
        np.testing.assert_allclose(
            (model.gen_force(q, v + e) - model.gen_force(q, v - e)) / (2 * eps),
            dQ[1][:, j],
            atol=1e-5,
            err_msg=f"dQ/dqdot, column {name}",
        )
    dphiq = (model.phi_q(q + eps * v) - model.phi_q(q - eps * v)) / (2 * eps)
    np.testing.assert_allclose(model.gamma(q, v), dphiq @ v, atol=1e-6, err_msg="gamma")


def check_plant(system: Any, h: float = 0.01, steps: int = 100, tol: float = 1e-7) -> float:
    """The compiled Baumgarte/RK4 plant (4 substeps) against scipy's DOP853 on the index-1 DAE
    M q̈ + Φ_qᵀλ = Q + Hu, Φ_q q̈ = −Φ̇_q q̇ (written here with NumPy: another integrator and
    solver), under the reference's inputs held over each period; returns the largest coordinate
    difference, which must stay below ``tol``."""
    from scipy.integrate import solve_ivp

    from .plant import Plant

    model = system.model()
    t = np.arange(steps + 1) * h
    ref = model.analytical_reference(model.trajectory_from_dict({}), t)
    u_all = np.asarray(ref.force).reshape(steps + 1, model.l)
    M = model.mass_matrix

    def rhs(_, y, u):
        q, v = y[: model.n], y[model.n :]
        J = model.phi_q(q)
        kkt = np.block([[M, J.T], [J, np.zeros((model.m, model.m))]])
        f = np.concatenate([model.gen_force(q, v) + model.input_matrix(q) @ u, -model.gamma(q, v)])
        return np.concatenate([v, np.linalg.solve(kkt, f)[: model.n]])

    plant = Plant(model, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    y = np.concatenate([plant.q, plant.qdot])
    worst = 0.0
    for k in range(steps):
        plant.step(u_all[k])
        y = solve_ivp(rhs, (0, h), y, args=(u_all[k],), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        worst = max(worst, float(np.max(np.abs(plant.q - y[: model.n]))))
    assert worst < tol, f"plant: {worst:.3g} from an independent integration (tolerance {tol:g})"
    return worst


def check_reference(system: Any, h: float = 0.005, steps: int = 200, tol: float = 1e-5) -> float:
    """The analytical inputs, sampled at the middle of each period and held, drive the plant along
    the desired outputs over ``steps`` periods, open loop; returns the largest output error [the
    outputs' units], which must stay below ``tol``."""
    from .plant import Plant

    model = system.model()
    traj = model.trajectory_from_dict({})
    t = np.arange(steps + 1) * h
    ref = model.analytical_reference(traj, t)
    u_mid = np.asarray(model.analytical_reference(traj, t[:-1] + 0.5 * h).force).reshape(steps, model.l)
    plant = Plant(model, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    desired = traj(t, 0).reshape(model.l, -1)
    worst = 0.0
    for k in range(steps):
        plant.step(u_mid[k])
        worst = max(worst, float(np.max(np.abs(model.output(plant.q) - desired[:, k + 1]))))
    assert worst < tol, (
        f"reference: the outputs drift {worst:.3g} from their path open loop (tolerance {tol:g})"
    )
    return worst


def _tracking(system: Any, **kwargs: Any) -> float:
    env = _make(system, True, **kwargs)
    env.reset(seed=0)
    worst = 0.0
    while True:
        _, _, te, tr, info = env.step(np.zeros(env.action_space.shape, dtype=np.float32))
        worst = max(worst, *(abs(info[f"{q.name}_error"]) / q.scale for q in system.outputs))
        assert not te, f"tracking: the controller alone ended the episode: {info.get('termination_reason')}"
        if tr:
            return worst


def check_tracking(system: Any, h: float = 0.01) -> tuple[float, float]:
    """The controller alone (the residual env with a zero action, unbounded) over the default
    task, at control periods h and h/2: every output stays within one reward scale of its path,
    and the largest error (over the outputs' scales) is at least a quarter smaller at h/2 (the
    backward-Euler controller is first order: the bundled systems' errors halve). Returns both."""
    coarse = _tracking(system, controller={"h": h})
    fine = _tracking(system, controller={"h": h / 2})
    assert coarse < 1.0, f"tracking: {coarse:.3g} reward scales off the path at h = {h:g} s"
    assert fine < 0.75 * coarse, (
        f"tracking: the error does not shrink with h ({coarse:.3g} at h, {fine:.3g} at h/2)"
    )
    return coarse, fine


def check_system(system: Any, checks: tuple[str, ...] = CHECKS) -> dict[str, Any]:
    """Run the ``checks`` (default: all of :data:`CHECKS`) on a registered ``system``; returns
    what each measured (None for a check that measures nothing), or raises the first failing
    check's ``AssertionError``, prefixed with its name."""
    unknown = set(checks) - set(CHECKS)
    if unknown:
        raise ValueError(f"checks must be some of {list(CHECKS)}; got {sorted(unknown)}")
    if not system.environments:
        raise ValueError(f"{system.name}: a system without environments cannot be checked")
    run = {
        "api": check_api,
        "determinism": check_determinism,
        "vector": check_vector,
        "layout": check_layout,
        "jacobians": check_jacobians,
        "plant": check_plant,
        "reference": check_reference,
        "tracking": check_tracking,
    }
    out: dict[str, Any] = {}
    for name in checks:
        try:
            out[name] = run[name](system)
        except AssertionError as exc:
            raise AssertionError(f"{system.name}: check {name!r} failed: {exc}") from exc
    return out
