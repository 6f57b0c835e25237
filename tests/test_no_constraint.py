"""A system without geometric constraints (m = 0) works through the whole stack: two carts joined
by a spring, the first pushed, the second tracked (relative degree 4, its own flat output)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from numba import njit

import ctc_gym
from ctc_gym.models.base import REGISTRY, ModelKernels, NatCoordModel, Quantity, ReferenceTrajectory, System


@njit(cache=True)
def _phi(q, p, out):
    pass


@njit(cache=True)
def _phi_q(q, p, out):
    pass


@njit(cache=True)
def _gamma(q, v, p, out):
    pass


@njit(cache=True)
def _contraction(q, lam, u, p, out):
    for i in range(2):
        for j in range(2):
            out[i, j] = 0.0


@njit(cache=True)
def _gen_force(q, v, p, out):
    f = p[2] * (q[1] - q[0])
    out[0] = f
    out[1] = -f


@njit(cache=True)
def _gen_force_jac(q, v, p, dq, dv):
    k = p[2]
    dq[0, 0] = -k
    dq[0, 1] = k
    dq[1, 0] = k
    dq[1, 1] = -k
    for i in range(2):
        for j in range(2):
            dv[i, j] = 0.0


@njit(cache=True)
def _input_matrix(q, p, out):
    out[0, 0] = 1.0
    out[1, 0] = 0.0


@njit(cache=True)
def _derived(q, p, out):
    out[0] = q[1] - q[0]


K = ModelKernels(_phi, _phi_q, _gamma, _contraction, _gen_force, _gen_force_jac, _input_matrix, _derived)


class TwoMass(NatCoordModel):
    """Carts x1 (pushed by F) and x2 joined by a spring k: M = diag(m1, m2), Q = k(x2 − x1)[1, −1]."""

    name = "twomass"
    coordinate_names = ("x1", "x2")
    coordinate_units = ("m", "m")
    input_names = ("F",)
    input_units = ("N",)
    num_constraints = 0
    controlled = (1,)
    param_names = ("m1", "m2", "k")
    derived_names = ("stretch",)
    derived_units = ("m",)
    kernels = K
    default_gains = ((8.0, 0.8), (20.0, 4.0))

    def __init__(self, m1=1.0, m2=1.0, k=10.0, *, prefix="model"):
        self.params = np.array([m1, m2, k], float)
        self.mass_matrix = np.diag([m1, m2])

    def derived(self, q):
        q = np.asarray(q)
        return {"stretch": q[..., 1] - q[..., 0]}

    def analytical_reference(self, traj, t, **kw):
        """x2 is flat: x1 = x2 + m2 ẍ2/k, F = m1 ẍ1 − k(x2 − x1)."""
        m1, m2, k = self.params
        d = traj(t, 2)
        tay = traj.taylor(t, 4)  # Taylor coefficients: the k-th derivative is k! tay[k]
        x2, v2, a2 = d[0], d[1], d[2]
        j2, s2 = 6.0 * tay[3], 24.0 * tay[4]
        x1, v1, a1 = x2 + m2 * a2 / k, v2 + m2 * j2 / k, a2 + m2 * s2 / k
        force = m1 * a1 - k * (x2 - x1)
        q, qd, qdd = np.stack([x1, x2], 1), np.stack([v1, v2], 1), np.stack([a1, a2], 1)
        return ReferenceTrajectory(t, q, qd, qdd, force, np.zeros((t.size, 0)), 0.0, 0, self.coordinate_names)


SYSTEM = System(
    name="twomass_test",
    stem="TwoMassTest",
    model=TwoMass,
    title="two carts and a spring",
    description="a test system without constraints",
    outputs=(Quantity("x2", "m", 0.01),),
    derived=(Quantity("stretch", "m", 0.05),),
)


@pytest.fixture(scope="module")
def ids():
    registered = ctc_gym.register_system(SYSTEM)
    yield registered
    REGISTRY.pop(SYSTEM.name)
    for env_id in registered:
        gym.registry.pop(env_id, None)


def test_a_system_without_constraints_runs_and_tracks(ids):
    assert "TwoMassTestNatCoordResidual-v1" in ids
    env = gym.make("TwoMassTestNatCoordResidual-v1")
    check_env(env.unwrapped, skip_render_check=True)
    env.reset(seed=0)
    worst = 0.0
    while True:
        _, _, terminated, truncated, info = env.step(np.zeros(1, dtype=np.float32))
        assert not terminated, info.get("termination_reason")
        worst = max(worst, abs(info["x2_error"]))
        if truncated:
            break
    assert worst < 2e-3  # 1.06 mm: the computed-torque controller on a spring, h = 10 ms
    assert info["constraint_residual"] == 0.0


def test_its_vector_env_equals_its_single_env(ids):
    vec = gym.make_vec("TwoMassTestNatCoord-v1", num_envs=2, vectorization_mode="vector_entry_point")
    single = gym.make("TwoMassTestNatCoord-v1")
    vo, _ = vec.reset(seed=4)
    np.testing.assert_array_equal(vo[1], single.reset(seed=5)[0])
    for k in range(50):
        a = np.full((2, 1), 0.01 * k, dtype=np.float32)
        vo, vr, _, _, _ = vec.step(a)
        o, r, _, _, _ = single.step(a[1])
        np.testing.assert_array_equal(vo[1], o)
        assert vr[1] == r


def test_the_batched_accessors_take_a_zero_width_multiplier():
    """With m = 0 the multipliers λ have width 0: the accessors still take a batch of them."""
    model = TwoMass()
    q = np.zeros((3, model.n))
    lam = np.zeros((3, 0))
    u = np.ones((3, model.l))
    assert model.phi(q).shape == (3, 0)
    assert model.contraction(q, lam, u).shape == (3, model.n, model.n)
