"""Linear models of the classical baselines.

The cart-pole linearised about the hanging rope in closed form (the model of the cart-pole LQR,
the MPC and the physical-limit computation), and, for any natural-coordinate model, the
numerical linearisation of its DAE in independent coordinates chosen by coordinate partitioning
(:func:`choose_partition`, :func:`linearize`; the model of the generic LQR).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ctc_gym._abi import as_array


def linear_model(m1: float, m2: float, L: float, g: float, c: float, h: float) -> tuple[np.ndarray, ...]:
    """The cart-pole linearised about the hanging rope in s = [x1, ψ, ẋ1, ψ̇] (m, rad, m/s,
    rad/s) with viscous cart friction c [N·s/m], discretised with a zero-order hold at h [s]:
    s_{k+1} = A s_k + B F_k, and the linearised payload position x2 ≈ C s = x1 + L ψ."""
    from scipy.signal import cont2discrete

    a = np.array(
        [
            [0.0, 0.0, 1.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [0.0, m2 * g / m1, -c / m1, 0.0],
            [0.0, -(m1 + m2) * g / (m1 * L), c / (m1 * L), 0.0],
        ]
    )
    b = np.array([[0.0], [0.0], [1.0 / m1], [-1.0 / (m1 * L)]])
    ad, bd, *_ = cont2discrete((a, b, np.eye(4), np.zeros((4, 1))), h, method="zoh")
    return ad, bd[:, 0], np.array([1.0, L, 0.0, 0.0])


def reference_table(options: Any, trajectory: Any) -> np.ndarray:
    """The nominal model's analytical reference of an episode in minimal coordinates, one row per
    control instant: [x1, ψ, ẋ1, ψ̇, F1] (N, 5) (m, rad, m/s, rad/s, N). ``trajectory``: an
    ``ArctanTrajectory`` or its config mapping (``info["trajectory"]`` of a reset)."""
    from ctc_gym.trajectory import ArctanTrajectory

    traj = trajectory if isinstance(trajectory, ArctanTrajectory) else ArctanTrajectory.from_dict(trajectory)
    ref = options.nominal.analytical_reference(traj, traj.time_grid(options.h))
    psi = ref.derived["psi"]
    return np.column_stack([ref.coordinate("x1"), psi.value, ref.qdot[:, 0], psi.rate, np.ravel(ref.force)])


def minimal_state(obs: np.ndarray, slices: dict[str, slice], L: float, steps: int) -> tuple[np.ndarray, int]:
    """The measured minimal state s = [x1, ψ, ẋ1, ψ̇] of one observation (obs_dim,) of the plain
    cart-pole env, and the index k of its control instant (from the task phase)."""
    k = int(round(float(obs[slices["phase"]][0]) * steps))
    return minimal_from_natural(obs[slices["q"]], obs[slices["qdot"]], L), k


def minimal_from_natural(q: np.ndarray, qdot: np.ndarray, L: float) -> np.ndarray:
    """s = [x1, ψ, ẋ1, ψ̇] from the cart-pole's natural coordinates q = [x1, x2, z2] and q̇ (each
    (3,), m and m/s) for a rope of length L [m]."""
    x1, x2, z2 = q
    v1, v2, w2 = qdot
    psi = np.arctan2(x2 - x1, -z2)
    dpsi = ((v2 - v1) * np.cos(psi) + w2 * np.sin(psi)) / L
    return np.array([x1, psi, v1, dpsi])


# ---------------------------------------------------------------------------------- any model
def output_function(system: Any, model: Any):
    """The servo outputs h(q): (n,) -> (l,) of a registered system's model: the controlled
    coordinates S_cᵀ q, or the system's general servo output when it declares one."""
    servo = getattr(system, "servo", None)
    if servo is None:
        return model.output
    params = np.ascontiguousarray(model.params)

    def h(q: np.ndarray) -> np.ndarray:
        out = np.empty(model.l)
        servo.output(as_array("output_function", "q", q, model.n), params, out)
        return out

    return h


def kkt_acceleration(model: Any, q: np.ndarray, qdot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """The index-1 acceleration of the DAE at (q, q̇) (n,) [m, m/s] under inputs u (l,) [N]:

        [[M, Φ_qᵀ], [Φ_q, 0]] [q̈; λ] = [Q(q, q̇) + H(q) u; −Φ̇_q q̇]

    (no Baumgarte terms: on the constraint manifold the plant's eq. (25) reduces to it).
    Returns q̈ (n,) [m/s²] and λ (m,)."""
    n, m = model.n, model.m
    jac = model.phi_q(q)
    rhs = np.concatenate([model.gen_force(q, qdot) + model.input_matrix(q) @ u, -model.gamma(q, qdot)])
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = model.mass_matrix
    kkt[:n, n:] = jac.T
    kkt[n:, :n] = jac
    sol = np.linalg.solve(kkt, rhs)
    return sol[:n], sol[n:]


def choose_partition(model: Any, q0: np.ndarray, prefer_ratio: float = 0.5) -> tuple[tuple[int, ...], ...]:
    """Split the n coordinates into n − m independent and m dependent ones at q0 (n,) by QR with
    column pivoting of Φ_q(q0) (m, n): the dependent block Φ_d must be well conditioned, since the
    dependent coordinates are solved from φ = 0 and q̇_d = −Φ_d⁻¹ Φ_i q̇_i.

    The dependent coordinates are taken among the uncontrolled ones when that block's smallest
    singular value is at least ``prefer_ratio`` times that of the best block over all columns
    (then the outputs are states of the linear model); otherwise the best block is used.
    Returns ``(independent, dependent)`` index tuples, each sorted. Raises ``ValueError`` if
    Φ_q(q0) has not full row rank."""
    from scipy.linalg import qr

    jac = np.atleast_2d(model.phi_q(q0))
    n, m = model.n, model.m
    if m == 0:
        return tuple(range(n)), ()

    def pivoted(cols: list[int]) -> tuple[list[int], float]:
        if len(cols) < m:
            return [], 0.0
        _, _, piv = qr(jac[:, cols], pivoting=True, mode="economic")
        dep = [cols[i] for i in piv[:m]]
        return dep, float(np.linalg.svd(jac[:, dep], compute_uv=False)[-1])

    best, s_best = pivoted(list(range(n)))
    if not s_best > 1e-9 * max(1.0, float(np.abs(jac).max())):
        raise ValueError(f"{model.name}: Φ_q at the linearisation point has not full row rank")
    pref, s_pref = pivoted(list(model.uncontrolled))
    dep = pref if s_pref >= prefer_ratio * s_best else best
    return tuple(i for i in range(n) if i not in dep), tuple(sorted(dep))


@dataclass
class Partition:
    """Coordinate partitioning of a model near q0: the state x = [q_i, q̇_i] (2k,), k = n − m,
    of the independent coordinates, the dependent ones following from the constraints."""

    model: Any
    independent: tuple[int, ...]
    dependent: tuple[int, ...]
    q0: np.ndarray

    @property
    def size(self) -> int:
        """k = n − m, the number of independent coordinates."""
        return len(self.independent)

    def state(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """x = [q_i, q̇_i] of natural coordinates q, q̇ (..., n): shape (..., 2k)."""
        i = list(self.independent)
        return np.concatenate([np.asarray(q)[..., i], np.asarray(qdot)[..., i]], axis=-1)

    def natural(self, x: np.ndarray, tol: float = 1e-13, max_iter: int = 50) -> tuple[np.ndarray, np.ndarray]:
        """(q, q̇) (n,) on the constraint manifold from x = [q_i, q̇_i] (2k,): q_d by Newton on
        φ(q) = 0 from q0's dependent coordinates, q̇_d = −Φ_d⁻¹ Φ_i q̇_i. Raises ``ValueError``
        if Newton does not converge (x is outside the partition's chart)."""
        model, i, d, k = self.model, list(self.independent), list(self.dependent), self.size
        q = np.array(self.q0, dtype=np.float64)
        q[i] = x[:k]
        scale = 1.0 + float(np.abs(q).max())
        for _ in range(max_iter):
            r = model.phi(q)
            if float(np.abs(r).max(initial=0.0)) <= tol * scale:
                break
            q[d] -= np.linalg.solve(model.phi_q(q)[:, d], r)
        else:
            raise ValueError(f"{model.name}: the dependent coordinates did not converge (x = {x})")
        v = np.zeros(model.n)
        v[i] = x[k:]
        if d:
            jac = model.phi_q(q)
            v[d] = -np.linalg.solve(jac[:, d], jac[:, i] @ x[k:])
        return q, v


@dataclass
class LinearModel:
    """ẋ ≈ f0 + A (x − x0) + B (u − u0) of a model in the state x = [q_i, q̇_i] (2k,) of a
    :class:`Partition`, and its outputs y ≈ h(q(x0)) + C (x − x0) (l,). ``A`` (2k, 2k), ``B``
    (2k, l), ``C`` (l, 2k); ``f0`` (2k,): the state derivative at the linearisation point (zero
    at an equilibrium), ``x0`` (2k,), ``u0`` (l,) [N]."""

    partition: Partition
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    f0: np.ndarray
    x0: np.ndarray
    u0: np.ndarray

    def discretize(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(A_d (2k, 2k), B_d (2k, l)): the zero-order-hold discretisation at h [s],
        x_{k+1} − x_ref ≈ A_d (x_k − x_ref) + B_d (u_k − u_ref)."""
        from scipy.linalg import expm

        nx, nu = self.B.shape
        aug = np.zeros((nx + nu, nx + nu))
        aug[:nx, :nx] = self.A
        aug[:nx, nx:] = self.B
        e = expm(aug * h)
        return e[:nx, :nx], e[:nx, nx:]


def linearize(
    model: Any,
    q0: np.ndarray,
    qdot0: np.ndarray,
    u0: np.ndarray,
    output: Any = None,
    partition: Partition | None = None,
    rel_step: float = 1e-6,
) -> LinearModel:
    """Linearise the DAE of ``model`` at (q0, q̇0) (n,) [m, m/s] and inputs u0 (l,) [N] in the
    independent coordinates of ``partition`` (default: :func:`choose_partition` at q0) by central
    finite differences of ẋ = [q̇_i, q̈_i(q(x), q̇(x), u)] (:func:`kkt_acceleration`) and of the
    outputs ``output(q)`` (default ``model.output``). Steps: ``rel_step`` (1 + |x0_j|) per state
    entry, ``rel_step`` max(1, max |u0|) [N] per input (central differences: truncation and
    round-off errors both ~1e-10 relative at the default)."""
    q0 = np.asarray(q0, dtype=np.float64)
    u0 = np.atleast_1d(np.asarray(u0, dtype=np.float64))
    if partition is None:
        ind, dep = choose_partition(model, q0)
        partition = Partition(model, ind, dep, q0.copy())
    output = model.output if output is None else output
    k, l = partition.size, model.l
    ind = list(partition.independent)
    x0 = partition.state(q0, np.asarray(qdot0, dtype=np.float64))

    def f(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        q, v = partition.natural(x)
        qdd, _ = kkt_acceleration(model, q, v, u)
        return np.concatenate([x[k:], qdd[ind]])

    def y(x: np.ndarray) -> np.ndarray:
        return np.asarray(output(partition.natural(x)[0]), dtype=np.float64)

    A = np.zeros((2 * k, 2 * k))
    C = np.zeros((l, 2 * k))
    for j in range(2 * k):
        e = np.zeros(2 * k)
        e[j] = rel_step * (1.0 + abs(x0[j]))
        A[:, j] = (f(x0 + e, u0) - f(x0 - e, u0)) / (2 * e[j])
        C[:, j] = (y(x0 + e) - y(x0 - e)) / (2 * e[j])
    B = np.zeros((2 * k, l))
    du = rel_step * max(1.0, float(np.abs(u0).max(initial=0.0)))
    for j in range(l):
        e = np.zeros(l)
        e[j] = du
        B[:, j] = (f(x0, u0 + e) - f(x0, u0 - e)) / (2 * du)
    return LinearModel(partition, A, B, C, f(x0, u0), x0, u0)
