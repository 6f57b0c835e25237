"""The planar ACROBOTER model: its kernels against theory, the internal dynamics, the numerical
reference, the plant against an independent minimal-coordinate integration, open-loop replay and
closed-loop tracking."""

import math

import numpy as np
import pytest
import sympy as sp
from scipy.integrate import solve_ivp

from ctc_gym.controller import ComputedTorqueController
from ctc_gym.models.acroboter import (
    ACROBOTER_KERNELS,
    SYSTEM,
    TRANSFER,
    AcroboterModel,
    _psi_accel,
    task,
)
from ctc_gym.plant import Plant


@pytest.fixture(scope="module")
def acro() -> AcroboterModel:
    return AcroboterModel()


@pytest.fixture(scope="module")
def transfer():
    return task("transfer")


def _fd(f, x, eps=1e-6):
    """Central finite-difference Jacobian of f at x, shape f(x).shape + (len(x),)."""
    return np.stack([(f(x + eps * e) - f(x - eps * e)) / (2 * eps) for e in np.eye(len(x))], axis=-1)


def _random_minimal(rng, size):
    """Random minimal states [xA, ℓ0, ψ, xG, zG, θ] and rates (size, 12) near the hanging pose."""
    y = np.empty((size, 12))
    y[:, 0] = rng.normal(size=size)
    y[:, 1] = rng.uniform(0.6, 1.4, size)
    y[:, 2] = rng.uniform(-0.4, 0.4, size)
    y[:, 3] = y[:, 0] + y[:, 1] * np.sin(y[:, 2]) + rng.uniform(-0.2, 0.2, size)
    y[:, 4] = -y[:, 1] * np.cos(y[:, 2]) - rng.uniform(0.4, 0.7, size)
    y[:, 5] = rng.uniform(-1.0, 1.0, size)
    y[:, 6:] = rng.normal(size=(size, 6))
    return y


def _points(pose, par):
    """Points of the mechanism from a minimal pose [xA, ℓ0, ψ, xG, zG, θ], written independently of
    the model: A, C = A + ℓ0 (sin ψ, −cos ψ), G, P1,2 = G ∓ a e_b + b e_n with e_b = (cos θ, sin θ),
    e_n = (−sin θ, cos θ)."""
    xA, l0, psi, xG, zG, th = pose
    A = np.array([xA, 0.0])
    C = A + l0 * np.array([np.sin(psi), -np.cos(psi)])
    G = np.array([xG, zG])
    eb, en = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
    return A, C, G, G - par["a"] * eb + par["b"] * en, G + par["a"] * eb + par["b"] * en


# ------------------------------------------------------------------ the model


def test_mass_matrix_is_the_kinetic_energy(acro, rng):
    par = acro.as_dict()
    y = _random_minimal(rng, 40)
    q, qd = acro.state_from_minimal(y)
    assert np.max(np.abs(acro.phi(q))) <= 1e-14
    assert np.max(np.abs(np.einsum("kij,kj->ki", acro.phi_q(q), qd))) <= 1e-13  # tangent velocities
    eps = 1e-6
    for k in range(len(y)):
        pose, rate = y[k, :6], y[k, 6:]
        plus, minus = _points(pose + eps * rate, par), _points(pose - eps * rate, par)
        Cd = (plus[1] - minus[1]) / (2 * eps)
        ld = [
            (np.linalg.norm(plus[i] - plus[1]) - np.linalg.norm(minus[i] - minus[1])) / (2 * eps)
            for i in (3, 4)
        ]
        kinetic = 0.5 * qd[k] @ acro.mass_matrix @ qd[k]
        expected = 0.5 * (
            par["m_A"] * rate[0] ** 2
            + par["m_C"] * Cd @ Cd
            + par["m_w0"] * rate[1] ** 2
            + par["m"] * (rate[3] ** 2 + rate[4] ** 2)
            + par["J"] * rate[5] ** 2
            + par["m_w1"] * ld[0] ** 2
            + par["m_w2"] * ld[1] ** 2
        )
        assert kinetic == pytest.approx(expected, rel=1e-8)
        assert np.allclose(qd[k, 1:3], Cd, rtol=1e-8, atol=1e-9)
        assert np.allclose(qd[k, 8:], ld, rtol=1e-8, atol=1e-9)
    assert np.all(np.linalg.eigvalsh(acro.mass_matrix) > 0)


def test_kernel_jacobians_match_finite_differences(acro, rng):
    for _ in range(5):
        q = acro.hanging_state(theta=0.3) + 0.05 * rng.normal(size=10)  # off the constraints too
        v = rng.normal(size=10)
        lam, u = rng.normal(size=4), 5.0 * rng.normal(size=5)
        assert np.allclose(acro.phi_q(q), _fd(acro.phi, q), rtol=1e-7, atol=1e-9)
        dphiq = (acro.phi_q(q + 1e-6 * v) - acro.phi_q(q - 1e-6 * v)) / 2e-6
        assert np.allclose(acro.gamma(q, v), dphiq @ v, rtol=1e-7, atol=1e-8)

        def f(x, lam=lam, u=u):
            return acro.phi_q(x).T @ lam - acro.input_matrix(x) @ u

        contraction = acro.contraction(q, lam, u)
        assert np.allclose(contraction, _fd(f, q), rtol=1e-7, atol=1e-8)
        # the fan's term is really there: without −∂(H u)/∂q the contraction is Σ λ Φ_qq only
        no_fan = u.copy()
        no_fan[4] = 0.0
        assert np.max(np.abs(contraction - acro.contraction(q, lam, no_fan))) > 1.0
        dq, dv = np.empty((10, 10)), np.empty((10, 10))
        ACROBOTER_KERNELS.gen_force_jac(q, v, acro.params, dq, dv)
        assert np.allclose(dq, _fd(lambda x, v=v: acro.gen_force(x, v), q), atol=1e-10)
        assert np.allclose(dv, _fd(lambda x, q=q: acro.gen_force(q, x), v), atol=1e-10)
        out = np.empty(2)
        ACROBOTER_KERNELS.derived(q, acro.params, out)
        derived = acro.derived(q)
        assert out == pytest.approx([derived["theta"], derived["psi"]], abs=1e-15)


def test_input_matrix_is_the_virtual_work(acro, rng):
    """H(q)ᵀδq · u equals F_A δxA + Σ W_i δℓ_i + T e_b·δG for admissible δq, with the points and
    the cable lengths taken from the minimal pose, not from the model."""
    par = acro.as_dict()
    for y in _random_minimal(rng, 20):
        pose, dpose = y[:6], rng.normal(size=6)
        q, dq = acro.state_from_minimal(np.concatenate([pose, dpose]))  # dq: tangent to φ = 0
        eps = 1e-6
        plus, minus = _points(pose + eps * dpose, par), _points(pose - eps * dpose, par)
        dl = [
            (np.linalg.norm(plus[i] - plus[1]) - np.linalg.norm(minus[i] - minus[1])) / (2 * eps)
            for i in (3, 4)
        ]
        u = rng.normal(size=5) * 10.0
        eb = np.array([np.cos(pose[5]), np.sin(pose[5])])
        work = u[0] * dpose[0] + u[1] * dpose[1] + u[2] * dl[0] + u[3] * dl[1] + u[4] * eb @ dpose[3:5]
        assert (acro.input_matrix(q) @ u) @ dq == pytest.approx(work, rel=1e-7, abs=1e-9)
    # sign conventions: level body, B to the right of G; the fan pushes along +x, the tilt is 0
    level = acro.hanging_state()
    assert np.allclose(acro.input_matrix(level)[:, 4], np.eye(10)[4])
    assert acro.derived(level)["theta"] == pytest.approx(0.0, abs=1e-15)
    tilted = acro.hanging_state(theta=0.2)
    assert acro.derived(tilted)["theta"] == pytest.approx(0.2, abs=1e-14)  # B above G: θ > 0
    assert np.max(np.abs(acro.phi(tilted))) <= 1e-15


def _still(model, q):
    """A 1 s path that holds the outputs of the configuration q (10,) still."""
    held = {
        name: {"x0": float(q[i]), "moves": [{"distance": 0.0}]}
        for name, i in zip(task("transfer").names, model.controlled)
    }
    return model.trajectory_from_dict({"duration": 1.0, **held})


def test_hanging_at_rest_holds_the_weight_with_the_winches(acro):
    """At rest the winches pull (W_i = −tension < 0), the main cable carries (m + m_C) g, the
    secondary cables share m g along their directions, the climber and the fan do nothing."""
    traj = _still(acro, acro.hanging_state())
    ref = acro.analytical_reference(traj, np.linspace(0.0, 1.0, 11))
    mass, mC, g = acro.param("m"), acro.param("m_C"), acro.param("g")
    u = ref.force
    assert np.allclose(u[:, [0, 4]], 0.0, atol=1e-12)
    assert np.allclose(u[:, 1], -(mass + mC) * g, rtol=1e-12)
    P1, P2 = acro.attachment_points(ref.q[0])
    C = ref.q[0, 1:3]
    cos1 = (C[1] - P1[1]) / np.linalg.norm(C - P1)
    assert np.allclose(u[:, 2:4], -0.5 * mass * g / cos1, rtol=1e-12)  # vertical parts share m g
    assert np.allclose(ref.extras["tension"][:, 1:], -u[:, 2:4], rtol=1e-12)
    assert np.allclose(ref.derived["psi"].value, 0.0, atol=1e-12)


def test_internal_dynamics_is_an_undamped_swing(acro):
    """With the outputs held at the hanging pose, the linearised internal dynamics ψ̈ = f(ψ, ψ̇)
    has the eigenvalues ±iω, ω² = g (m ℓ0/h + m + m_C)/(m_C ℓ0) (10.97 rad/s for the defaults)."""
    y = np.zeros((3, 5))
    y[0] = [0.0, 1.0, 0.0, -1.55, -1.55]
    p, M = acro.params, np.ascontiguousarray(acro.mass_matrix)
    e = 1e-6
    a_psi = (_psi_accel(y, e, 0.0, p, M) - _psi_accel(y, -e, 0.0, p, M)) / (2 * e)
    a_rate = (_psi_accel(y, 0.0, e, p, M) - _psi_accel(y, 0.0, -e, p, M)) / (2 * e)
    eig = np.linalg.eigvals(np.array([[0.0, 1.0], [a_psi, a_rate]]))
    omega = acro.internal_frequency(zC=-1.0, zG=-1.55)
    assert omega == pytest.approx(10.9725, abs=1e-4)
    assert np.allclose(np.sort(eig.imag), [-omega, omega], rtol=1e-7)
    assert np.max(np.abs(eig.real)) <= 1e-6


def _open_loop_eigenvalues(model, zG=-1.55):
    """Eigenvalues of the plant's ODE (with its Baumgarte terms) linearised about the hanging pose
    (ℓ0 = 1 m, centre at zG [m]) at rest under the inputs that hold it, by finite differences."""
    q0 = model.hanging_state(zG=zG)
    hold = model.analytical_reference(_still(model, q0), np.array([0.0])).force[0]
    plant = Plant(model)
    x0 = np.concatenate([q0, np.zeros(10)])

    def f(x):
        return np.concatenate([x[10:], plant.acceleration(x[:10], x[10:], hold)[0]])

    return np.linalg.eigvals(_fd(f, x0))


def test_open_loop_hanging_pose_is_neutrally_stable(acro):
    """Under constant inputs the hanging pose has no growing mode (the body's roll on its cable
    pair is stable, b > a²/c_v); with the attachments close to G (a = 0.2, b = 0.05 m, c_v = 0.4 m)
    it has one, +4.01 1/s (module docstring)."""
    assert np.max(_open_loop_eigenvalues(acro).real) <= 1e-3
    low = _open_loop_eigenvalues(AcroboterModel(a=0.2, b=0.05), zG=-1.45)
    assert np.max(low.real) == pytest.approx(4.01, abs=0.01)


def _inverse_dynamics_condition(model, q, internal):
    """Condition number of the matrix [M e | Φ_qᵀ | −H] that the inverse dynamics solves for the
    internal acceleration, λ and u at q, with e = ∂q̈/∂(internal acceleration) at fixed outputs:
    the swing ψ (outputs with ℓ0) or zC (outputs with xC instead)."""
    e = np.zeros(10)
    l0 = np.hypot(q[1] - q[0], q[2])
    if internal == "psi":
        psi = math.atan2(q[1] - q[0], -q[2])
        e[1:3] = l0 * np.array([math.cos(psi), math.sin(psi)])
    else:
        e[2], e[3] = 1.0, q[2] / l0
    for i, P in zip((8, 9), model.attachment_points(q)):
        e[i] = -(P - q[1:3]) @ e[1:3] / q[i]
    A = np.column_stack([model.mass_matrix @ e, model.phi_q(q).T, -model.input_matrix(q)])
    return np.linalg.cond(A)


def test_the_main_cable_length_is_a_regular_fifth_output(acro):
    """With ℓ0 as the fifth output the inverse dynamics is well conditioned in the hanging pose;
    with xC instead it is singular there (the main cable's tension has no horizontal part)."""
    for offset in (0.0, 0.05, 0.2):
        q = acro.hanging_state()
        q[0] -= offset  # the climber off the connector's vertical: the main cable tilted
        q[3] = np.hypot(q[1] - q[0], q[2])
        assert _inverse_dynamics_condition(acro, q, "psi") < 20.0
        cond_xc = _inverse_dynamics_condition(acro, q, "zC")
        assert cond_xc > 1e12 if offset == 0.0 else cond_xc < 100.0


@pytest.mark.parametrize(
    "field, value",
    [
        ("m_A", 0.0),
        ("m_C", -1.0),
        ("m_w0", np.nan),
        ("m", 1e5),
        ("J", 0.0),
        ("d", 1e-3),
        ("a", 0.0),
        ("b", 2.0),
        ("m_w1", 0.0),
        ("m_w2", np.inf),
        ("g", 0.0),
    ],
)
def test_invalid_parameters_name_the_field(field, value):
    with pytest.raises(ValueError, match=rf"acro\.{field} must"):
        AcroboterModel(**{field: value}, prefix="acro")


def test_invalid_parameter_types_are_refused():
    with pytest.raises(ValueError, match=r"model\.d must be a finite real number"):
        AcroboterModel(d="0.15")
    with pytest.raises(ValueError, match=r"model\.J must be a finite real number"):
        AcroboterModel(J=True)


def test_tasks_are_path_trajectories(acro):
    assert acro.trajectory_from_dict({}).to_dict() == acro.trajectory_from_dict(TRANSFER).to_dict()
    assert task("transfer").names == ("xA", "l0", "xG", "zG", "zB")
    with pytest.raises(ValueError, match="unknown ACROBOTER task"):
        task("loop")


def test_scene_draws_the_state(acro):
    q = acro.hanging_state(xA=0.3, theta=0.2)
    desired = q[list(acro.controlled)] + 0.01
    scene = SYSTEM.scene(q, desired, np.array([1.0, -24.0, -10.0, -10.0, 0.5]))
    assert scene.links[0] == ((0.3, 0.0), (q[1], q[2]))  # the main cable from the climber
    for link, P in zip(scene.links[1:3], acro.attachment_points(q)):  # the secondary cables
        assert link[0] == (q[1], q[2]) and np.allclose(link[1], P, atol=1e-15)
    assert scene.targets == ((desired[2], desired[3]),)  # the desired centre
    assert [a[2] for a in scene.arrows] == [1.0, 0.5]  # climber force and fan thrust
    assert "tilt +11.5 deg" in scene.label


# ------------------------------------------------------------------ the reference


def _fd_time(x, dt):
    """Fourth-order central first derivative along axis 0 (drops two samples at each end)."""
    return (-x[4:] + 8 * x[3:-1] - 8 * x[1:-3] + x[:-4]) / (12 * dt)


def test_reference_is_consistent(acro, transfer):
    dt = 1e-3
    t = np.arange(0.0, transfer.duration + dt / 2, dt)
    ref = acro.analytical_reference(transfer, t)
    assert ref.residual <= 1e-12
    assert ref.force.shape == (t.size, 5) and ref.lam.shape == (t.size, 4)
    assert np.allclose(ref.q[:, list(acro.controlled)].T, transfer(t)[0], atol=0)  # on the outputs
    # the derivatives are those of the samples (4th-order finite differences, error ~dt⁴ f⁽⁵⁾)
    assert np.max(np.abs(_fd_time(ref.q, dt) - ref.qdot[2:-2])) <= 1e-9
    assert np.max(np.abs(_fd_time(ref.qdot, dt) - ref.qddot[2:-2])) <= 1e-7
    for name in ("theta", "psi"):
        der = ref.derived[name]
        assert np.allclose(der.value, acro.derived(ref.q)[name], atol=1e-14)
        assert np.max(np.abs(_fd_time(der.value, dt) - der.rate[2:-2])) <= 1e-9
        assert np.max(np.abs(_fd_time(der.rate, dt) - der.accel[2:-2])) <= 1e-7
    # the task's figures (module docstring of TRANSFER): inputs, swing and tilt
    f = ref.force
    assert -3.7 < f[:, 0].min() and f[:, 0].max() < 5.0
    assert -25.0 < f[:, 1].min() and f[:, 1].max() < -24.4
    assert np.all(f[:, 2:4] < -8.8) and np.all(f[:, 2:4] > -12.0)
    assert np.max(np.abs(f[:, 4])) < 2.8
    assert np.max(np.abs(ref.derived["psi"].value)) < 0.045
    assert ref.derived["theta"].value[-1] == pytest.approx(
        math.asin(0.04 * 2 * math.atan(6) / math.pi / 0.15), abs=1e-9
    )


def test_reference_does_not_depend_on_the_sample_grid_or_the_ode_step(acro, transfer):
    """The internal ODE runs on fixed nodes from t = 0: asking for other times gives the same
    values; halving the RK4 step changes the reference by less than 1e-11 (in m and N)."""
    t = transfer.time_grid(0.01)
    ref = acro.analytical_reference(transfer, t)
    sub = acro.analytical_reference(transfer, t[200:260:3], midpoints=False)
    assert np.allclose(sub.q, ref.q[200:260:3], rtol=0, atol=1e-14)
    assert np.allclose(sub.force, ref.force[200:260:3], rtol=0, atol=1e-12)
    fine = acro.analytical_reference(transfer, t, step=2.5e-4)
    assert np.max(np.abs(fine.q - ref.q)) <= 1e-11
    assert np.max(np.abs(fine.force - ref.force)) <= 1e-10
    # a step 8x coarser is measurably worse: the check has teeth
    coarse = acro.analytical_reference(transfer, t, step=4e-3)
    assert np.max(np.abs(coarse.force - ref.force)) > 1e-9


def test_reference_refuses_slack_cables_and_large_tilts(acro):
    # the unit dropping 0.4 m with a peak downward acceleration 1.9 g: the secondary cables slacken
    drop = dict(TRANSFER)
    drop["zG"] = {"x0": -1.55, "moves": [{"distance": -0.4, "steepness": 15.0, "center": 3.0}]}
    drop["zB"] = drop["zG"]
    with pytest.raises(ValueError, match="go slack"):
        acro.analytical_reference(acro.trajectory_from_dict(drop), np.arange(0.0, 6.0, 0.01))
    tilt = dict(TRANSFER, zB={"x0": -1.55, "moves": [{"distance": 0.4, "steepness": 2.0, "center": 3.0}]})
    with pytest.raises(ValueError, match="tilts the body"):
        acro.analytical_reference(acro.trajectory_from_dict(tilt), np.arange(0.0, 6.0, 0.01))


# ------------------------------------------------------------------ plant and control


@pytest.fixture(scope="module")
def minimal_rhs(acro):
    """The mechanism in minimal coordinates y = [xA, ℓ0, ψ, xG, zG, θ] by Kane's method, derived
    here with sympy from the points' positions (no natural coordinates, no multipliers): with
    r(y) = [xA, xC, zC, ℓ0, xG, zG, θ, ℓ1, ℓ2] and D = diag(m_A, m_C, m_C, m_w0, m, m, J, m_w1,
    m_w2), Jᵀ D (J ÿ + J̇ẏ) = Jᵀ f, f the gravity, the climber and winch forces and the fan thrust
    (T cos θ, T sin θ) at G."""
    par = acro.as_dict()
    ys = sp.symbols("xA l0 psi xG zG th", real=True)
    vs = sp.symbols("vA vl vpsi vxG vzG vth", real=True)
    xA, l0, psi, xG, zG, th = ys
    xC, zC = xA + l0 * sp.sin(psi), -l0 * sp.cos(psi)
    eb, en = sp.Matrix([sp.cos(th), sp.sin(th)]), sp.Matrix([-sp.sin(th), sp.cos(th)])
    G, C = sp.Matrix([xG, zG]), sp.Matrix([xC, zC])
    attach = [G + s * par["a"] * eb + par["b"] * en for s in (-1, 1)]
    lengths = [sp.sqrt((P - C).dot(P - C)) for P in attach]
    r = sp.Matrix([xA, xC, zC, l0, xG, zG, th, *lengths])
    J = r.jacobian(ys)
    conv = (J * sp.Matrix(vs)).jacobian(ys) * sp.Matrix(vs)
    Jf = sp.lambdify([ys], J, "numpy")
    cf = sp.lambdify([ys, vs], conv, "numpy")
    D = np.diag([par[k] for k in ("m_A", "m_C", "m_C", "m_w0", "m", "m", "J", "m_w1", "m_w2")])
    g = par["g"]

    def rhs(_t, y, u):
        Jy = np.asarray(Jf(y[:6]), dtype=float)
        c = np.asarray(cf(y[:6], y[6:]), dtype=float).reshape(-1)
        fan = u[4] * np.array([np.cos(y[5]), np.sin(y[5])])
        f = np.array([u[0], 0.0, -par["m_C"] * g, u[1], fan[0], fan[1] - par["m"] * g, 0.0, u[2], u[3]])
        acc = np.linalg.solve(Jy.T @ D @ Jy, Jy.T @ (f - D @ c))
        return np.concatenate([y[6:], acc])

    return rhs


def _minimal(ref, k, order=0):
    """Minimal coordinates [xA, ℓ0, ψ, xG, zG, θ] of the reference at sample k (order 0), their
    rates (1) or accelerations (2)."""
    qs = (ref.q, ref.qdot, ref.qddot)[order][k]
    field = ("value", "rate", "accel")[order]
    psi, theta = (getattr(ref.derived[n], field)[k] for n in ("psi", "theta"))
    return np.array([qs[0], qs[3], psi, qs[4], qs[5], theta])


def _minimal_state(ref, k):
    """The minimal state (12,): coordinates and rates at sample k."""
    return np.concatenate([_minimal(ref, k, 0), _minimal(ref, k, 1)])


def test_minimal_model_agrees_with_the_reference(acro, transfer, minimal_rhs):
    """The minimal-coordinate accelerations under the reference's inputs are the reference's."""
    t = np.linspace(0.0, transfer.duration, 25)
    ref = acro.analytical_reference(transfer, t)
    for k in range(t.size):
        acc = minimal_rhs(0.0, _minimal_state(ref, k), ref.force[k])[6:]
        assert np.allclose(acc, _minimal(ref, k, 2), rtol=1e-9, atol=1e-9)


def test_plant_matches_minimal_coordinate_integration(acro, transfer, minimal_rhs):
    """Plant (h = 0.01 s, 4 RK4 substeps) vs DOP853 at rtol 1e-12 with the same held inputs (the
    reference's, sampled at each period's start) over the 6 s transfer: every output agrees to
    1e-9 m."""
    h = 0.01
    t = transfer.time_grid(h)
    ref = acro.analytical_reference(transfer, t)
    plant = Plant(acro, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    y = _minimal_state(ref, 0)
    worst = 0.0
    for k in range(t.size - 1):
        u = ref.force[k]
        y = solve_ivp(minimal_rhs, (0, h), y, args=(u,), method="DOP853", rtol=1e-12, atol=1e-13).y[:, -1]
        plant.step(u)
        q_min, _ = acro.state_from_minimal(y)
        worst = max(worst, np.max(np.abs(acro.output(plant.q) - acro.output(q_min))))
    assert worst <= 1e-9  # measured 6.0e-11 m (3.7e-12 m with 8 substeps)
    assert max(plant.constraint_residuals()) <= 1e-9
    assert np.max(np.abs(acro.output(plant.q) - acro.output(ref.q[-1]))) > 1e-4  # held inputs drifted it


def _replay(acro, traj, h, horizon):
    """Open-loop replay of the reference inputs sampled at each period's midpoint and held;
    returns max over the outputs and t <= horizon of |h(q) − h(q)ᵈ| [m]."""
    t = traj.time_grid(h)
    ref = acro.analytical_reference(traj, t)
    u = acro.analytical_reference(traj, t[:-1] + h / 2).force
    plant = Plant(acro, h=h, substeps=4)
    plant.reset(ref.q[0], ref.qdot[0])
    worst = 0.0
    for k in range(int(round(horizon / h))):
        plant.step(u[k])
        worst = max(worst, np.max(np.abs(acro.output(plant.q) - acro.output(ref.q[k + 1]))))
    return worst


def test_open_loop_replay_stays_on_target(acro, transfer):
    """The reference's inputs, replayed without feedback, keep every output within 5e-7 m of its
    path for 1 s at h = 0.01 s, the drift falling as h² (midpoint sampling), and within 2e-5 m
    over the whole 6 s transfer (the system is neutrally stable open loop: the climber and the
    winches are free under constant forces)."""
    e = {h: _replay(acro, transfer, h, 1.0) for h in (0.01, 0.005)}
    assert e[0.01] <= 5e-7  # measured 1.7e-7 m; 4.2e-8 m at h = 0.005 s
    assert 3.5 <= e[0.01] / e[0.005] <= 4.5
    assert _replay(acro, transfer, 0.01, 6.0) <= 2e-5  # measured 4.4e-6 m


def _closed_loop(acro, traj, h):
    """Computed-torque control (default gains, unbounded inputs) on the plant; returns the max
    output error [m] over the run, the max |u − u_ref| [N] and the number of unconverged steps."""
    t = traj.time_grid(h)
    ref = acro.analytical_reference(traj, t)
    desired = traj(t, 2)  # (3, 5, N)
    plant = Plant(acro, h=h)
    plant.reset(ref.q[0], ref.qdot[0])
    Kp, Kd = acro.default_gains
    ctrl = ComputedTorqueController(acro, Kp=Kp, Kd=Kd, h=h)
    ctrl.reset(plant.q, plant.qdot)
    err = force_err = 0.0
    unconverged = 0
    for k in range(t.size):
        q = plant.q
        err = max(err, np.max(np.abs(acro.output(q) - desired[0, :, k])))
        u = ctrl.step(q, plant.qdot, desired[:, :, k])
        force_err = max(force_err, np.max(np.abs(u - ref.force[k])))
        unconverged += not ctrl.converged
        if k < t.size - 1:
            plant.step(u)
    return err, force_err, unconverged


def test_closed_loop_tracks_the_transfer_first_order_in_h(acro, transfer):
    """The tracking error and the input error halve with h (backward Euler is first order).
    Measured max output error 0.873, 0.438, 0.219 mm and max |u − u_ref| 0.241, 0.119, 0.059 N
    at h = 0.02, 0.01, 0.005 s."""
    runs = {h: _closed_loop(acro, transfer, h) for h in (0.02, 0.01, 0.005)}
    assert all(r[2] == 0 for r in runs.values())
    assert runs[0.01][0] <= 6e-4
    assert runs[0.01][1] <= 0.15
    for coarse, fine in ((0.02, 0.01), (0.01, 0.005)):
        for i in (0, 1):
            assert 1.7 <= runs[coarse][i] / runs[fine][i] <= 2.3
