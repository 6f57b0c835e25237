"""The state estimator (ctc_gym.estimation): the filter against its Riccati solution, its
consistency (NEES), the disturbance state, the settings' errors, and the estimator in the loop
of the computed-torque controller on the noisy cart-pole."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scipy.linalg import solve_discrete_are
from scipy.stats import chi2

from ctc_gym.estimation import (
    EstimatedState,
    EstimatorSettings,
    KalmanFilter,
    ReferenceKalman,
    estimator_for,
    parse_estimator,
)
from ctc_gym.policies import ComputedTorquePolicy

CARTPOLE = "ctc_gym:CartPoleNatCoord-v1"
NOISE = {"position": 1e-3, "velocity": 1e-2}
#: A short task (one 0.3 m move in 4 s): a few hundred instants to linearise.
SHORT = {"duration": 4.0, "moves": [{"distance": 0.3, "steepness": 1.5, "center": 2.0}]}


@pytest.fixture(scope="module")
def short_estimator():
    """The cart-pole's kalman+disturbance estimator along the short task's reference."""
    env = gym.make(CARTPOLE, sensor_noise=NOISE, trajectory=SHORT)
    est = estimator_for(env, "kalman+disturbance")
    q0 = np.asarray(
        env.unwrapped.options.nominal.analytical_reference(env.unwrapped.options.trajectory, [0.0]).q[0]
    )
    est.start(env.unwrapped.options.trajectory, q0, np.zeros(q0.size))
    return env, est


def _simulate(kf: KalmanFilter, steps: int, rng: np.random.Generator, z0: np.ndarray, P0: np.ndarray):
    """A run of the filter's own linear model from z ~ N(z0... ) with its noises; yields
    (j, true state, filter) after each update."""
    nz = kf.F.shape[-1]
    L_Q = np.linalg.cholesky(kf.Q + 1e-300 * np.eye(nz))
    L_R = np.linalg.cholesky(kf.R)
    z = z0 + np.linalg.cholesky(P0) @ rng.standard_normal(nz)
    kf.reset(z0, P0)
    kf.update(0, kf._at(kf.H, 0) @ z + L_R @ rng.standard_normal(L_R.shape[0]))
    for j in range(steps):
        w = rng.standard_normal(kf.G.shape[-1])
        z = kf._at(kf.F, j) @ z + kf._at(kf.G, j) @ w + L_Q @ rng.standard_normal(nz)
        kf.predict(j, w)
        kf.update(j + 1, kf._at(kf.H, j + 1) @ z + L_R @ rng.standard_normal(L_R.shape[0]))
    return z


def test_steady_state_covariance_is_the_riccati_solution(short_estimator):
    _, est = short_estimator
    kf0 = est.filter
    # The cart-pole's matrices at its first instant (at rest), held constant: a linear case.
    F, G, H, Q, R = kf0.F[0], kf0.G[0], kf0.H[0], kf0.Q, kf0.R
    kf = KalmanFilter(F, G, Q, H, R)
    kf.reset(np.zeros(F.shape[0]), kf0.P)
    for j in range(3000):
        kf.update(j, np.zeros(H.shape[0]))
        kf.predict(j, np.zeros(G.shape[1]))
    prior = solve_discrete_are(F.T, H.T, Q, R)  # the predicted covariance's fixed point
    np.testing.assert_allclose(kf.P, prior, rtol=1e-6, atol=1e-12 * np.abs(prior).max())
    kf.update(0, np.zeros(H.shape[0]))
    S = H @ prior @ H.T + R
    posterior = prior - prior @ H.T @ np.linalg.solve(S, H @ prior)
    np.testing.assert_allclose(kf.P, posterior, rtol=1e-6, atol=1e-12 * np.abs(prior).max())


def test_nees_of_noisy_runs_is_within_the_chi_square_band(short_estimator):
    """Monte-Carlo runs of the time-varying model along the reference (with the disturbance
    state): the normalised estimation error squared at the end, summed over the runs, is
    chi-square with runs × nz degrees of freedom when the covariance is right."""
    _, est = short_estimator
    kf0 = est.filter
    nz, runs, steps = kf0.F.shape[-1], 60, 200
    rng = np.random.default_rng(1)
    P0 = np.diag(np.diag(kf0.P)) + 1e-12 * np.eye(nz)
    total = 0.0
    for _ in range(runs):
        kf = KalmanFilter(kf0.F, kf0.G, kf0.Q, kf0.H, kf0.R)
        z = _simulate(kf, steps, rng, np.zeros(nz), P0)
        e = z - kf.z
        total += float(e @ np.linalg.solve(kf.P, e))
    lo, hi = chi2.ppf([0.0005, 0.9995], runs * nz)
    assert lo < total < hi, (total, lo, hi)
    # A filter that trusts its model ten times too much is caught by the same test.
    total = 0.0
    for _ in range(runs):
        kf = KalmanFilter(kf0.F, kf0.G, kf0.Q, kf0.H, kf0.R)
        z = _simulate(kf, 0, rng, np.zeros(nz), P0)
        kf.P = kf.P / 100.0
        e = z - kf.z
        total += float(e @ np.linalg.solve(kf.P, e))
    assert total > hi


def test_disturbance_state_converges_to_a_constant_input_offset():
    """The nonlinear cart-pole plant pushed by the reference's input plus a constant 0.2 N
    that the estimator is not told about: the offset estimate converges to it."""
    from ctc_gym.plant import Plant

    env = gym.make(CARTPOLE, trajectory=SHORT, sensor_noise=NOISE)
    opts = env.unwrapped.options
    est = estimator_for(env, "kalman+disturbance")
    traj = opts.trajectory
    ref = opts.nominal.analytical_reference(traj, traj.time_grid(opts.h))
    plant = Plant(opts.nominal, opts.h)
    plant.reset(ref.q[0], ref.qdot[0])
    rng = np.random.default_rng(0)

    def measure():
        return plant.q + 1e-3 * rng.standard_normal(3), plant.qdot + 1e-2 * rng.standard_normal(3)

    est.start(traj, *measure())
    offset, d = 0.2, []
    u = np.asarray(ref.force, dtype=np.float64).reshape(-1)
    for j in range(u.size - 1):
        applied = 0.5 * (u[j] + u[j + 1])
        plant.step(np.array([applied + offset]))
        est.step(np.array([applied]), *measure())
        d.append(est.disturbance[0])
    d = np.array(d)
    sigma = float(np.sqrt(est.covariance[-1, -1]))
    assert abs(d[-50:].mean() - offset) < 0.03, d[-50:].mean()
    assert abs(d[-1] - offset) < 4 * sigma + 0.01
    assert abs(d[:5].mean()) < 0.5 * offset  # it starts near zero: the test sees a convergence


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("ekf", "estimator.kind must be one of ['kalman', 'kalman+disturbance']; got 'ekf'"),
        (3, "estimator must be None, one of ['kalman', 'kalman+disturbance'] or a mapping; got 3"),
        ({"kind": "kalman", "gain": 1}, """unknown key(s) ["'gain'"] in estimator; allowed:"""),
        ({"process_noise": -1.0}, "estimator.process_noise must be in [0, 1000]"),
        ({"process_noise": float("nan")}, "estimator.process_noise"),
        ({"disturbance_walk": 2.0}, "estimator.disturbance_walk must be in [0, 1]"),
        ({"initial_disturbance": 11}, "estimator.initial_disturbance must be in [0, 10]"),
        ({"initial_state": 0.0}, "estimator.initial_state must be in [0.001, 1000]"),
        ({"rates": "yes"}, "estimator.rates must be true or false; got 'yes'"),
    ],
)
def test_bad_settings_are_one_line_errors(value, message):
    with pytest.raises(ValueError) as err:
        parse_estimator(value)
    text = str(err.value)
    assert "\n" not in text
    assert message in text, text


def test_settings_round_trip():
    s = parse_estimator({"kind": "kalman+disturbance", "disturbance_walk": 1e-3, "rates": False})
    assert s.disturbance and not s.rates and s.disturbance_walk == 1e-3
    assert parse_estimator(s.as_dict()) == s
    assert parse_estimator("kalman") == EstimatorSettings()
    assert parse_estimator(None) is None


def _episode(env, policy, force_key="force_applied"):
    obs, info = env.reset(seed=100_000)
    state, start, peak, err = None, True, 0.0, []
    while True:
        action, state = policy.predict(obs, state, np.array([start]))
        start = False
        obs, _, terminated, truncated, info = env.step(action)
        peak = max(peak, float(np.abs(info[force_key]).max()))
        err.append(info["x2_error"])
        if terminated or truncated:
            return peak, 1e3 * float(np.sqrt(np.mean(np.square(err)))), info


def test_the_estimator_removes_the_noise_from_the_controllers_input():
    """On the noisy cart-pole (short task) the raw controller's force peaks at tens of newtons;
    on the estimate it stays within a few newtons; with ``kalman`` it also tracks better."""
    kw = {"sensor_noise": NOISE, "trajectory": SHORT}
    raw = gym.make("ctc_gym:CartPoleNatCoordResidual-v1", **kw)  # the controller inside, zero residual
    peak_raw, rms_raw, _ = _episode(raw, ComputedTorquePolicy(raw), "force_reference")
    # The offset state costs accuracy on a nominal plant (its estimate's noise is compensated):
    # measured 1.27 mm against the raw controller's 1.16 mm here, 0.72 against 1.08 mm on the
    # 15 s task; what it buys is the force (and the mismatched plant, see docs/estimation.md).
    for kind, most in (("kalman", 0.5), ("kalman+disturbance", 1.5)):
        env = EstimatedState(gym.make(CARTPOLE, force_scale=1000.0, **kw), kind)
        peak, rms, info = _episode(env, ComputedTorquePolicy(env))
        assert peak < 5.0 < 50.0 < peak_raw, (kind, peak, peak_raw)
        assert rms < most * rms_raw, (kind, rms, rms_raw)
        sim = env.unwrapped._sim
        assert np.abs(info["estimated_q"] - sim.q[0]).max() < 2e-3
        assert info["measured_q"].shape == (3,) and info["estimated_disturbance"].shape == (1,)


def test_wrapper_refuses_no_estimator():
    with pytest.raises(ValueError, match="estimator must be one of"):
        EstimatedState(gym.make(CARTPOLE), None)
    with pytest.raises(ValueError, match="compensate must be true or false"):
        EstimatedState(gym.make(CARTPOLE), "kalman", compensate="no")


def test_reference_kalman_needs_start():
    env = gym.make(CARTPOLE)
    est = estimator_for(env, "kalman")
    assert isinstance(est, ReferenceKalman)
    with pytest.raises(RuntimeError, match="call start"):
        est.step(np.zeros(1), np.zeros(3), np.zeros(3))


# ---------------------------------------------------------------------------------- the env option
ENV_KW = {"sensor_noise": NOISE, "trajectory": SHORT}


def _run(env, actions, seed=7):
    obs = [env.reset(seed=seed)[0]]
    for a in actions:
        obs.append(env.step(a)[0])
    return np.array(obs)


def test_env_estimator_off_is_unchanged_and_on_only_appends():
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, size=(120, 1))
    base = _run(gym.make(CARTPOLE, **ENV_KW), actions)
    off = _run(gym.make(CARTPOLE, estimator=None, **ENV_KW), actions)
    assert np.array_equal(base, off)
    env = gym.make(CARTPOLE, estimator="kalman+disturbance", **ENV_KW)
    on = _run(env, actions)
    W = base.shape[1]
    sl = env.unwrapped.obs_slices
    assert on.shape == (121, W + 3 + 3 + 1) and env.observation_space.shape == (W + 7,)
    assert np.array_equal(on[:, :W], base)  # the raw measurement is kept, bit for bit
    assert (sl["estimate_q"], sl["estimate_qdot"], sl["estimate_disturbance"]) == (
        slice(W, W + 3),
        slice(W + 3, W + 6),
        slice(W + 6, W + 7),
    )
    # The estimate is closer to the truth than the measurement.
    sim = env.unwrapped._sim
    est_err = np.abs(on[-1, sl["estimate_q"]] - sim.q[0]).max()
    assert est_err < 0.5e-3, est_err


def test_vector_env_equals_single_envs_with_the_estimator():
    kw = dict(ENV_KW, estimator={"kind": "kalman+disturbance", "rates": False})
    venv = gym.make_vec(CARTPOLE, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(CARTPOLE, **kw) for _ in range(3)]
    vobs, _ = venv.reset(seed=11)
    sobs = [e.reset(seed=11 + i)[0] for i, e in enumerate(singles)]
    assert all(np.array_equal(vobs[i], sobs[i]) for i in range(3))
    rng = np.random.default_rng(1)
    for _ in range(150):
        a = rng.uniform(-0.05, 0.05, size=(3, 1))
        vobs, _, vterm, vtrunc, _ = venv.step(a)
        for i, e in enumerate(singles):
            o, *_ = e.step(a[i])
            assert np.array_equal(o, vobs[i])


def test_controller_acts_on_the_env_estimate():
    """ComputedTorquePolicy reads the estimate blocks of an env made with ``estimator=``: the
    same numbers as the wrapper around the env without it (to rounding: the wrapper cancels the
    offset in the normalised action, the policy in newtons)."""
    kw = dict(ENV_KW, force_scale=1000.0)
    env = gym.make(CARTPOLE, estimator="kalman+disturbance", **kw)
    wrapped = EstimatedState(gym.make(CARTPOLE, **kw), "kalman+disturbance")
    p1, p2 = ComputedTorquePolicy(env), ComputedTorquePolicy(wrapped)
    np.testing.assert_allclose(_episode(env, p1)[:2], _episode(wrapped, p2)[:2], rtol=1e-6)


RESIDUAL = "ctc_gym:CartPoleNatCoordResidual-v1"


def test_residual_env_controller_acts_on_the_estimate():
    """The residual env's internal controller on the estimate: with a zero residual it is the
    plain env with the same estimator under ComputedTorquePolicy (to rounding: the plain env
    divides and multiplies by force_scale); the observation's force_reference is its input."""
    kw = dict(ENV_KW, estimator="kalman+disturbance")
    renv = gym.make(RESIDUAL, **kw)
    penv = gym.make(CARTPOLE, force_scale=1000.0, **kw)
    pol = ComputedTorquePolicy(penv)
    ro, _ = renv.reset(seed=5)
    po, _ = penv.reset(seed=5)
    sl = renv.unwrapped.obs_slices
    state, start = None, True
    for _ in range(200):
        action, state = pol.predict(po, state, np.array([start]))
        start = False
        np.testing.assert_allclose(ro[sl["force_reference"]], action * 1000.0, rtol=1e-6, atol=1e-9)
        ro, *_, rinfo = renv.step(np.zeros(1))
        po, *_, pinfo = penv.step(action)
        np.testing.assert_allclose(rinfo["force_applied"], pinfo["force_applied"], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose(
            ro[sl["estimate_q"]], po[penv.unwrapped.obs_slices["estimate_q"]], atol=1e-12
        )
    # The raw measurement is kept: the same as the env without the estimator's q block.
    assert sl["q"] == slice(0, 3) and sl["estimate_q"].start == renv.unwrapped.obs_slices["qdot_des"].stop


def test_residual_vector_env_equals_single_envs_with_the_estimator():
    kw = dict(ENV_KW, estimator="kalman+disturbance")
    venv = gym.make_vec(RESIDUAL, num_envs=2, vectorization_mode="vector_entry_point", **kw)
    singles = [gym.make(RESIDUAL, **kw) for _ in range(2)]
    vobs, vinfo = venv.reset(seed=21)
    sres = [e.reset(seed=21 + i) for i, e in enumerate(singles)]
    assert all(np.array_equal(vobs[i], sres[i][0]) for i in range(2))
    rng = np.random.default_rng(2)
    for _ in range(120):
        a = rng.uniform(-0.1, 0.1, size=(2, 1))
        vobs, vrew, *_, vinfo = venv.step(a)
        for i, e in enumerate(singles):
            o, r, *_, info = e.step(a[i])
            assert np.array_equal(o, vobs[i]) and r == vrew[i]
            assert info["newton_iterations"] == vinfo["newton_iterations"][i]


def test_bad_env_estimator_is_a_one_line_error():
    for env_id in (CARTPOLE, RESIDUAL):
        with pytest.raises(ValueError) as err:
            gym.make(env_id, estimator={"kind": "ukf"})
        assert "\n" not in str(err.value) and "estimator.kind must be one of" in str(err.value)


def test_nees_on_the_noisy_plant_is_not_overconfident():
    """On the nonlinear plant under the controller (noisy, short task) the estimate error is
    within what the covariance says: mean NEES of the chart state (4 entries) over the run is
    between a quarter and all of its dimension (measured 1.4-2.5 over three seeds: the process
    noise, which stands for the linearisation's error, makes the filter a little cautious). An
    overconfident filter (the same with a covariance 100× too small) is far above it."""
    kw = dict(ENV_KW, force_scale=1000.0, estimator="kalman")
    env = gym.make(CARTPOLE, **kw)
    pol = ComputedTorquePolicy(env)
    obs, _ = env.reset(seed=0)
    est, sim = env.unwrapped._estimators.estimators[0], env.unwrapped._sim
    state, start, nees, tight = None, True, [], []
    while True:
        action, state = pol.predict(obs, state, np.array([start]))
        start = False
        obs, _, terminated, truncated, _ = env.step(action)
        lin = est.ref.lin
        nx = lin.x_ref.shape[1]
        e = est.filter.z[:nx] - lin.deviation(min(est.index, lin.size - 1), sim.q[0], sim.v[0])
        P = est.filter.P[:nx, :nx]
        nees.append(e @ np.linalg.solve(P, e))
        tight.append(e @ np.linalg.solve(P / 100.0, e))
        if terminated or truncated:
            break
    assert 0.25 * nx < np.mean(nees) < nx, np.mean(nees)
    assert np.mean(tight) > 10 * nx


def test_an_env_with_an_estimator_pickles_on_a_general_servo_system():
    """The elastic shaft's output is a general servo output (not a coordinate): the estimator
    holds it, and the env still pickles and goes on exactly as the original."""
    import pickle

    env = gym.make("ctc_gym:ElasticShaftNatCoordResidual-v1", estimator="kalman", sensor_noise=NOISE)
    env.reset(seed=1)
    zero = np.zeros(env.action_space.shape, dtype=np.float32)
    for _ in range(5):
        env.step(zero)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(3):
        np.testing.assert_array_equal(env.step(zero)[0], twin.step(zero)[0])
