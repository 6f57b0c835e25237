"""The linearisation of a natural-coordinate model's DAE in independent coordinates.

Coordinate partitioning (:func:`choose_partition`, :class:`Partition`) picks k = n − m
independent coordinates where the constraints' dependent block is well conditioned;
:func:`linearize` linearises the index-1 dynamics at one state by central differences;
:func:`linearize_along` does it at every control instant of a reference, switching partition
where the current one becomes singular, with a zero-order hold at the control period
(:class:`ReferenceLinearization`). The state estimator (:mod:`ctc_gym.estimation`) and the
baselines' LQR and MPC are built on it.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Any

import numpy as np

from ._abi import as_array


class ServoOutput:
    """A general servo output h(q): (n,) -> (l,) as a callable that pickles (an env holding one,
    through its estimator, pickles and deep-copies like any other)."""

    def __init__(self, servo: Any, model: Any) -> None:
        self.servo = servo
        self.params = np.ascontiguousarray(model.params)
        self.n, self.l = model.n, model.l  # noqa: E741

    def __call__(self, q: np.ndarray) -> np.ndarray:
        out = np.empty(self.l)
        self.servo.output(as_array("output_function", "q", q, self.n), self.params, out)
        return out


def output_function(system: Any, model: Any):
    """The servo outputs h(q): (n,) -> (l,) of a registered system's model: the controlled
    coordinates S_cᵀ q, or the system's general servo output when it declares one."""
    servo = getattr(system, "servo", None)
    if servo is None:
        return model.output
    return ServoOutput(servo, model)


class ModelFunctions:
    """The model's kernels at one configuration, called directly: φ(q) (m,), Φ_q(q) (m, n),
    Φ̇_q q̇ (m,), Q(q, q̇) (n,) and H(q) (n, l), each a new array, for q, q̇ (n,) [m, m/s]. The
    same values as the model's batched accessors, without their argument handling, which costs
    more than the kernels at these sizes (the linearisations call them thousands of times)."""

    def __init__(self, model: Any) -> None:
        self.model = model
        self.n, self.m, self.l = model.n, model.m, model.l
        self._p = np.ascontiguousarray(model.params, dtype=np.float64)
        self._k = model.kernels

    @staticmethod
    def _vec(x: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(x, dtype=np.float64)

    def phi(self, q: np.ndarray) -> np.ndarray:
        out = np.empty(self.m)
        self._k.phi(self._vec(q), self._p, out)
        return out

    def phi_q(self, q: np.ndarray) -> np.ndarray:
        out = np.empty((self.m, self.n))
        self._k.phi_q(self._vec(q), self._p, out)
        return out

    def gamma(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        out = np.empty(self.m)
        self._k.gamma(self._vec(q), self._vec(qdot), self._p, out)
        return out

    def gen_force(self, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        out = np.empty(self.n)
        self._k.gen_force(self._vec(q), self._vec(qdot), self._p, out)
        return out

    def input_matrix(self, q: np.ndarray) -> np.ndarray:
        out = np.empty((self.n, self.l))
        self._k.input_matrix(self._vec(q), self._p, out)
        return out


_FUNCTIONS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def model_functions(model: Any) -> ModelFunctions:
    """The :class:`ModelFunctions` of ``model`` (made once per model object)."""
    funcs = _FUNCTIONS.get(model)
    if funcs is None:
        funcs = _FUNCTIONS[model] = ModelFunctions(model)
    return funcs


def kkt_acceleration(model: Any, q: np.ndarray, qdot: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, ...]:
    """The index-1 acceleration of the DAE at (q, q̇) (n,) [m, m/s] under inputs u (l,) [N]:

        [[M, Φ_qᵀ], [Φ_q, 0]] [q̈; λ] = [Q(q, q̇) + H(q) u; −Φ̇_q q̇]

    (no Baumgarte terms: on the constraint manifold the plant's eq. (25) reduces to it).
    Returns q̈ (n,) [m/s²] and λ (m,)."""
    n, m = model.n, model.m
    f = model_functions(model)
    jac = f.phi_q(q)
    rhs = np.concatenate([f.gen_force(q, qdot) + f.input_matrix(q) @ u, -f.gamma(q, qdot)])
    kkt = np.zeros((n + m, n + m))
    kkt[:n, :n] = model.mass_matrix
    kkt[:n, n:] = jac.T
    kkt[n:, :n] = jac
    sol = np.linalg.solve(kkt, rhs)
    return sol[:n], sol[n:]


def inverse_dynamics_inputs(
    model: Any, q: np.ndarray, qdot: np.ndarray, qddot: np.ndarray
) -> tuple[np.ndarray, float]:
    """The inputs u (N, l) [N] under which ``model`` moves along q, q̇, q̈ (N, n) [m, m/s, m/s²]:
    the least-squares solution of H(q) u − Φ_qᵀ λ = M q̈ − Q(q, q̇) at each instant, and the
    largest residual of that system [N] (zero for a path the inputs can produce). For a path
    whose analytical force leaves out a term of the model's Q (the cart-pole's reference has no
    friction), these are the inputs that make it a solution of the model."""
    f = model_functions(model)
    q, qdot, qddot = (np.atleast_2d(np.asarray(a, dtype=np.float64)) for a in (q, qdot, qddot))
    u = np.empty((q.shape[0], model.l))
    residual = 0.0
    for j in range(q.shape[0]):
        lhs = np.hstack([f.input_matrix(q[j]), -f.phi_q(q[j]).T])
        rhs = model.mass_matrix @ qddot[j] - f.gen_force(q[j], qdot[j])
        sol, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
        u[j] = sol[: model.l]
        residual = max(residual, float(np.abs(lhs @ sol - rhs).max(initial=0.0)))
    return u, residual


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
        f = model_functions(model)
        q = np.array(self.q0, dtype=np.float64)
        q[i] = x[:k]
        scale = 1.0 + float(np.abs(q).max())
        for _ in range(max_iter):
            r = f.phi(q)
            if float(np.abs(r).max(initial=0.0)) <= tol * scale:
                break
            q[d] -= np.linalg.solve(f.phi_q(q)[:, d], r)
        else:
            raise ValueError(f"{model.name}: the dependent coordinates did not converge (x = {x})")
        v = np.zeros(model.n)
        v[i] = x[k:]
        if d:
            jac = f.phi_q(q)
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

    def f(x: np.ndarray, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        qdd, _ = kkt_acceleration(model, q, v, u)
        return np.concatenate([x[k:], qdd[ind]])

    A = np.zeros((2 * k, 2 * k))
    C = np.zeros((l, 2 * k))
    for j in range(2 * k):
        e = np.zeros(2 * k)
        e[j] = rel_step * (1.0 + abs(x0[j]))
        (qp, vp), (qm, vm) = partition.natural(x0 + e), partition.natural(x0 - e)
        A[:, j] = (f(x0 + e, qp, vp, u0) - f(x0 - e, qm, vm, u0)) / (2 * e[j])
        C[:, j] = (np.asarray(output(qp), dtype=np.float64) - np.asarray(output(qm), dtype=np.float64)) / (
            2 * e[j]
        )
    B = np.zeros((2 * k, l))
    du = rel_step * max(1.0, float(np.abs(u0).max(initial=0.0)))
    q_0, v_0 = partition.natural(x0)
    for j in range(l):
        e = np.zeros(l)
        e[j] = du
        B[:, j] = (f(x0, q_0, v_0, u0 + e) - f(x0, q_0, v_0, u0 - e)) / (2 * du)
    return LinearModel(partition, A, B, C, f(x0, q_0, v_0, u0), x0, u0)


# ---------------------------------------------------------------------------------- along a reference
def _smallest_singular_value(model: Any, q: np.ndarray, dependent: tuple[int, ...]) -> float:
    """σ_min of the dependent block Φ_d(q) (m, m) of a partition (1 with no constraint)."""
    if not dependent:
        return 1.0
    jac = np.atleast_2d(model.phi_q(q))
    return float(np.linalg.svd(jac[:, list(dependent)], compute_uv=False)[-1])


def partitions_along(
    model: Any, q: np.ndarray, switch_ratio: float = 0.5
) -> list[tuple[tuple[int, ...], tuple[int, ...]]]:
    """One coordinate partition ``(independent, dependent)`` per configuration of ``q`` (N, n):
    :func:`choose_partition` at q[0], kept while the smallest singular value of its dependent block
    Φ_d stays at least ``switch_ratio`` times that of :func:`choose_partition`'s block at the same
    configuration, and switched to the latter otherwise (a rotor turning a quarter turn: its rim
    point's x becomes singular as a dependent coordinate, y takes over)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    current = choose_partition(model, q[0])
    out = [current]
    for j in range(1, q.shape[0]):
        if model.m:
            s_cur = _smallest_singular_value(model, q[j], current[1])
            best = choose_partition(model, q[j])
            if best != current and s_cur < switch_ratio * _smallest_singular_value(model, q[j], best[1]):
                current = best
        out.append(current)
    return out


def chart_map(
    model: Any,
    source: tuple[tuple[int, ...], tuple[int, ...]],
    target: tuple[tuple[int, ...], tuple[int, ...]],
    q: np.ndarray,
    qdot: np.ndarray,
    rel_step: float = 1e-6,
) -> np.ndarray:
    """T (2k, 2k): the state deviation in the ``target`` partition's chart from one in the
    ``source`` chart, δx_target ≈ T δx_source, at the configuration (q, q̇) (n,) on the
    constraint manifold (central differences of x ↦ state_target(natural_source(x)))."""
    src = Partition(model, source[0], source[1], np.asarray(q, dtype=np.float64).copy())
    dst = Partition(model, target[0], target[1], src.q0)
    x0 = src.state(q, qdot)
    T = np.zeros((x0.size, x0.size))
    for j in range(x0.size):
        e = np.zeros(x0.size)
        e[j] = rel_step * (1.0 + abs(x0[j]))
        T[:, j] = (dst.state(*src.natural(x0 + e)) - dst.state(*src.natural(x0 - e))) / (2 * e[j])
    return T


def zoh_discretize(A: np.ndarray, B: np.ndarray, h: float, order: int = 14) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisations of a stack of continuous models A (N, nx, nx), B (N, nx,
    nu) at h [s]: (A_d (N, nx, nx), B_d (N, nx, nu)), from exp(h [[A, B], [0, 0]]) by scaling
    and squaring of its Taylor series (``order`` terms at a scaled norm ≤ 1/4: truncation below
    1e-17 relative). The same as :meth:`LinearModel.discretize` for each entry, in one batch of
    small products (scipy's ``expm`` per matrix costs far more here, and more still when the
    BLAS threads compete for cores)."""
    A = np.asarray(A, dtype=np.float64)
    B = np.asarray(B, dtype=np.float64)
    N, nx, nu = B.shape
    d = nx + nu
    X = np.zeros((N, d, d))
    X[:, :nx, :nx] = A * h
    X[:, :nx, nx:] = B * h
    norm = float(np.abs(X).sum(axis=2).max(initial=0.0))
    s = max(0, int(np.ceil(np.log2(norm / 0.25)))) if norm > 0 else 0
    X /= 2.0**s
    eye = np.broadcast_to(np.eye(d), (N, d, d))
    E = eye.copy()
    for j in range(order, 0, -1):  # Horner: I + X/1 (I + X/2 (... (I + X/order)))
        E = eye + (X @ E) / j
    for _ in range(s):
        E = E @ E
    return E[:, :nx, :nx].copy(), E[:, :nx, nx:].copy()


@dataclass
class ReferenceLinearization:
    """The linearisation of a model along a reference sampled at the control instants t_j = j h,
    j = 0 .. N − 1, in deviations δx_j = x_j − x_ref[j], δu_j = u_j − u_ref[j]:

        δx_{j+1} ≈ A[j] δx_j + B[j] δu_j,      y_j − y_ref[j] ≈ C[j] δx_j,

    with δx_j in the chart of ``partitions[j]`` (x = [q_i, q̇_i], 2k entries; a change of
    partition between j and j + 1 is folded into A[j], B[j]) and u held over [t_j, t_j + h].
    ``x_ref`` (N, 2k), ``u_ref`` (N, l) [N], ``y_ref`` (N, l) (the outputs' units), ``A`` (N, 2k,
    2k), ``B`` (N, 2k, l), ``C`` (N, l, 2k); the last A, B map the last instant into its own
    chart. ``reference_residual``: the largest |q̈_i,ref − q̈_i(q_ref, q̇_ref, u_ref)| over the
    instants, the reference's accelerations against the model's [m/s²] (a check that the
    reference solves the model that was linearised; NaN when not checked)."""

    model: Any
    partitions: list[tuple[tuple[int, ...], tuple[int, ...]]]
    x_ref: np.ndarray
    u_ref: np.ndarray
    y_ref: np.ndarray
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    reference_residual: float

    @property
    def size(self) -> int:
        """N, the number of instants."""
        return self.x_ref.shape[0]

    def deviation(self, j: int, q: np.ndarray, qdot: np.ndarray) -> np.ndarray:
        """δx_j (2k,) of a measured (q, q̇) (n,) in the chart of instant j."""
        ind = list(self.partitions[j][0])
        return np.concatenate([np.asarray(q)[ind], np.asarray(qdot)[ind]]) - self.x_ref[j]


def linearize_along(
    model: Any,
    q: np.ndarray,
    qdot: np.ndarray,
    u: np.ndarray,
    h: float,
    output: Any = None,
    qddot: np.ndarray | None = None,
    switch_ratio: float = 0.5,
) -> ReferenceLinearization:
    """Linearise ``model`` at every instant of a reference q, q̇ (N, n) [m, m/s], u (N, l) [N]
    sampled every h [s] (:func:`linearize` at each instant, in the partition
    :func:`partitions_along` gives it, then a zero-order hold at h), with ``output(q)`` the
    outputs (default ``model.output``). ``qddot`` (N, n) [m/s²], the reference's accelerations,
    when given, is checked against the model's (``reference_residual``; NaN without it). Cost: one
    :func:`linearize` per instant (about 5-30 ms each on these models)."""
    q = np.atleast_2d(np.asarray(q, dtype=np.float64))
    qdot = np.atleast_2d(np.asarray(qdot, dtype=np.float64))
    u = np.asarray(u, dtype=np.float64).reshape(q.shape[0], model.l)
    output = model.output if output is None else output
    N = q.shape[0]
    parts = partitions_along(model, q, switch_ratio)
    nx = 2 * len(parts[0][0])
    A = np.empty((N, nx, nx))
    B = np.empty((N, nx, model.l))
    C = np.empty((N, model.l, nx))
    x_ref = np.empty((N, nx))
    residual = 0.0 if qddot is not None else float("nan")
    for j in range(N):
        part = Partition(model, parts[j][0], parts[j][1], q[j].copy())
        lin = linearize(model, q[j], qdot[j], u[j], output=output, partition=part)
        A[j], B[j], C[j], x_ref[j] = lin.A, lin.B, lin.C, lin.x0
        if qddot is not None:
            qdd_i = np.asarray(qddot[j], dtype=np.float64)[list(parts[j][0])]
            residual = max(residual, float(np.abs(lin.f0[part.size :] - qdd_i).max(initial=0.0)))
    A, B = zoh_discretize(A, B, h)
    for j in range(N - 1):
        if parts[j + 1] != parts[j]:
            T = chart_map(model, parts[j], parts[j + 1], q[j + 1], qdot[j + 1])
            A[j], B[j] = T @ A[j], T @ B[j]
    y_ref = np.array([np.asarray(output(qj), dtype=np.float64) for qj in q]).reshape(N, model.l)
    return ReferenceLinearization(model, parts, x_ref, u, y_ref, A, B, C, residual)
