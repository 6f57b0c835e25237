"""A control engineer's baseline for saturation: linear time-varying MPC with the path previewed,
for every registered system.

The model is the nominal DAE linearised numerically at every instant of the nominal model's
analytical reference (:func:`~baselines.linear.linearize_along`, the generic LQR's linearisation
repeated along the path), so it lives with the baselines, like :mod:`baselines.lqr`. The QP of
each control step is assembled from blocks precomputed at reset (:class:`BlockQP`).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit

from .linear import ReferenceLinearization, linearize_along, output_function


def stage_weights(
    lin: ReferenceLinearization, out_weights: np.ndarray, q_rate: float, q_eps: float = 0.0
) -> np.ndarray:
    """Q_j (N, 2k, 2k): the state weight of instant j, C_jᵀ diag(out_weights) C_j on the
    linearised outputs plus ``q_rate`` on the rates q̇_i (SI units) and ``q_eps`` on the whole
    state. ``out_weights`` (l,): per output, in 1 / (its unit)²."""
    nx = lin.x_ref.shape[1]
    Q = np.einsum("jai,a,jak->jik", lin.C, np.asarray(out_weights, dtype=np.float64), lin.C)
    Q[:, nx // 2 :, nx // 2 :] += q_rate * np.eye(nx // 2)
    Q += q_eps * np.eye(nx)
    return Q


def tracking_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """K_j (N, l, 2k): the finite-horizon LQR gains of δx_{j+1} = A_j δx_j + B_j δu_j with cost
    Σ δx_jᵀ Q_j δx_j + δu_jᵀ R δu_j, from the backward Riccati recursion started at P_N = Q_N
    (A (N, 2k, 2k), B (N, 2k, l), Q (N, 2k, 2k), R (l, l)); δu_j = −K_j δx_j."""
    N = A.shape[0]
    K = np.zeros((N, B.shape[2], A.shape[1]))
    P = Q[-1]
    for j in range(N - 1, -1, -1):
        BtP = B[j].T @ P
        K[j] = np.linalg.solve(R + BtP @ B[j], BtP @ A[j])
        P = Q[j] + A[j].T @ P @ (A[j] - B[j] @ K[j])
        P = 0.5 * (P + P.T)
    return K


class BlockQP:
    """One MPC horizon of H = nb · b steps, the input held over each block of b steps, as a
    dense QP in nb · l unknowns, from blocks precomputed at every instant s of a linearisation
    (A_s (2k, 2k), B_s (2k, l), stage weights Q_s (2k, 2k), an input weight R (l, l) per step):

        δx_{s+r} = Φ_r(s) δx_s + Γ_r(s) v       (r = 1 .. b; v the block's input),
        cost of the block = Σ_{r=1..b} δx_{s+r}ᵀ Q_{s+r} δx_{s+r} + b vᵀ R v
                          = [δx_s; v]ᵀ W(s) [δx_s; v].

    The horizon from instant s_0, with ξ_i the state at the start s_i = s_0 + i b of block i
    (ξ_0 = δx_0, measured) and ξ_{i+1} = Φ_b(s_i) ξ_i + Γ_b(s_i) v_i, is

        min_v Σ_i [ξ_i; v_i]ᵀ W(s_i) [ξ_i; v_i]   s.t.  lo_i ≤ v_i ≤ hi_i,

    exactly the H-step problem (every step's state is costed; the bounds of every step of a
    block reduce to one box on its input). It is solved in the pre-stabilised unknowns w:
    v_i = w_i − K_{s_i} ξ_i with K_s the gains of the block-level Riccati recursion of the same
    cost (s, s + b, s + 2b, ...), a one-to-one change of unknowns that keeps the optimum and
    makes the Hessian about as well conditioned as R + ΓᵀPΓ (in v it reaches condition numbers
    of 4e12 on the quadrotor, where OSQP stalls); the boxes become rows lower-triangular in w
    with the identity on w_i (always feasible). Precomputed per start s: ``Phi`` (S, 2k, 2k) =
    Φ_b − Γ_b K, ``Gam`` (S, 2k, l) = Γ_b, ``W`` (S, 2k + l, 2k + l) (of [ξ; w]), ``K`` (S, l,
    2k), S = N − b for N instants (the caller pads the linearisation past its end).
    :meth:`condensed` builds one horizon in O(nb²) small products: with
    Λ_i = W_xx(s_i) + Φ_iᵀ Λ_{i+1} Φ_i (Λ_nb = 0), D_i = W_ux(s_i) + Γ_iᵀ Λ_{i+1} Φ_i and
    ξ_i = Ψ_i ξ_0 + Σ_{j<i} G_ij w_j, the Hessian's blocks are D_i G_ij (j < i) and
    W_uu(s_i) + Γ_iᵀ Λ_{i+1} Γ_i (j = i), the linear term D_i Ψ_i ξ_0, and the box rows
    v_i = −K_{s_i} Σ_{j<i} G_ij w_j + w_i − K_{s_i} Ψ_i ξ_0."""

    def __init__(
        self, A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, block: int, blocks: int
    ) -> None:
        N, nx, nu = B.shape
        if N <= block * blocks:
            raise ValueError(f"need more than block × blocks = {block * blocks} instants; got {N}")
        self.nx, self.nu, self.block, self.blocks = nx, nu, block, blocks
        S = N - block
        Phi = np.broadcast_to(np.eye(nx), (S, nx, nx)).copy()
        Gam = np.zeros((S, nx, nu))
        W = np.zeros((S, nx + nu, nx + nu))
        for r in range(block):
            Phi = A[r : r + S] @ Phi
            Gam = A[r : r + S] @ Gam + B[r : r + S]
            M = np.concatenate([Phi, Gam], axis=2)  # (S, nx, nx + nu)
            W += np.swapaxes(M, 1, 2) @ Q[r + 1 : r + 1 + S] @ M
        W[:, nx:, nx:] += block * R
        W = 0.5 * (W + np.swapaxes(W, 1, 2))
        K = np.zeros((S, nu, nx))  # block-level Riccati, s ← s + b
        Pn = np.zeros((S + block, nx, nx))
        for s_ in range(S - 1, -1, -1):
            PG = Pn[s_ + block] @ Gam[s_]
            K[s_] = np.linalg.solve(W[s_, nx:, nx:] + Gam[s_].T @ PG, W[s_, nx:, :nx] + PG.T @ Phi[s_])
            Acl = Phi[s_] - Gam[s_] @ K[s_]
            M = np.concatenate([np.eye(nx), -K[s_]])  # [ξ; v] under v = −K ξ
            Pn[s_] = M.T @ W[s_] @ M + Acl.T @ Pn[s_ + block] @ Acl
            Pn[s_] = 0.5 * (Pn[s_] + Pn[s_].T)
        T = np.zeros((S, nx + nu, nx + nu))  # [ξ; v] = T [ξ; w]
        T[:, :nx, :nx] = np.eye(nx)
        T[:, nx:, :nx] = -K
        T[:, nx:, nx:] = np.eye(nu)
        self.Phi = Phi - Gam @ K
        self.Gam, self.K = Gam, K
        self.W = np.swapaxes(T, 1, 2) @ W @ T
        self.W = 0.5 * (self.W + np.swapaxes(self.W, 1, 2))
        nv = blocks * nu
        self.num_vars = nv
        # P_index, A_index: the entries of P's upper triangle and of G in OSQP's CSC order
        rows, cols = np.triu_indices(nv)
        order = np.lexsort((rows, cols))  # CSC: column by column, rows ascending
        self.P_index = (rows[order], cols[order])
        width = np.repeat((np.arange(blocks) + 1) * nu, nu)  # block i's rows: w_0 .. w_i
        rows = np.repeat(np.arange(nv), width)
        cols = np.concatenate([np.arange(w) for w in width])
        order = np.lexsort((rows, cols))
        self.A_index = (rows[order], cols[order])

    @property
    def starts(self) -> int:
        """The number of instants a horizon can start at (its last block must fit)."""
        return self.W.shape[0] - (self.blocks - 1) * self.block

    def condensed(self, s0: int, x0: np.ndarray) -> tuple[np.ndarray, ...]:
        """The dense QP of the horizon from instant s0 and δx_0 = x0 (2k,): ½ wᵀ P w + qᵀ w with
        P (nb l, nb l), q (nb l,), and the block inputs v = G w + g, G (nb l, nb l) (lower block
        triangular, identity diagonal), g (nb l,)."""
        idx = s0 + self.block * np.arange(self.blocks)
        nv = self.num_vars
        P, G = np.empty((nv, nv)), np.empty((nv, nv))
        q, g = np.empty(nv), np.empty(nv)
        x0 = np.asarray(x0, dtype=np.float64)
        _condense(self.Phi[idx], self.Gam[idx], self.W[idx], self.K[idx], x0, P, q, G, g)
        return P, q, G, g

    def matrices(self, s0: int, x0: np.ndarray) -> tuple[np.ndarray, ...]:
        """OSQP's data of the horizon from instant s0 and δx_0 = x0 (2k,): the CSC data of P's
        upper triangle, q, the CSC data of the box rows' matrix G, and their offsets g."""
        P, q, G, g = self.condensed(s0, x0)
        return P[self.P_index], q, G[self.A_index], g

    def csc(self, Px: np.ndarray, Ax: np.ndarray) -> tuple[Any, Any]:
        """P's upper triangle and the box rows' matrix G as scipy CSC matrices with the data
        ``Px``, ``Ax`` (the fixed patterns :meth:`matrices` fills)."""
        import scipy.sparse as sp

        out = []
        for data, idx, shape in (
            (Px, self.P_index, (self.num_vars, self.num_vars)),
            (Ax, self.A_index, (self.num_vars, self.num_vars)),
        ):
            m = sp.csc_matrix((np.ones(data.size), idx), shape=shape)
            m.sort_indices()
            m.data[:] = data
            out.append(m)
        return out[0], out[1]


@njit(cache=True)
def _condense(Phi, Gam, W, K, x0, P, q, G, g):  # pragma: no cover - compiled
    """:meth:`BlockQP.condensed`'s recursions, as loops (the blocks are small and many): Phi
    (nb, nx, nx), Gam (nb, nx, nu), W (nb, nx + nu, nx + nu), K (nb, nu, nx) at the block
    starts, x0 (nx,); writes P (nb nu, nb nu) and q (nb nu,) (2× the Hessian and 2× the gradient
    at w = 0 of the cost), G (nb nu, nb nu) and g (nb nu,) (the block inputs v = G w + g)."""
    nb, nx, _ = Phi.shape
    nu = Gam.shape[2]
    lam = np.zeros((nx, nx))  # Λ_{i+1}
    D = np.zeros((nb, nu, nx))
    diag = np.zeros((nb, nu, nu))
    for i in range(nb - 1, -1, -1):
        gl = Gam[i].T @ lam  # Γ_iᵀ Λ_{i+1}
        D[i] = W[i, nx:, :nx] + gl @ Phi[i]
        diag[i] = W[i, nx:, nx:] + gl @ Gam[i]
        if i > 0:
            lam = W[i, :nx, :nx] + Phi[i].T @ (lam @ Phi[i])
    nv = nb * nu
    Gs = np.zeros((nx, nv))  # ξ_i = psi + Gs w
    psi = x0.copy()
    P[:, :] = 0.0
    G[:, :] = 0.0
    for i in range(nb):
        r0 = i * nu
        for a in range(nu):
            for c in range(r0):
                acc = 0.0
                for e in range(nx):
                    acc += D[i, a, e] * Gs[e, c]
                P[r0 + a, c] = 2.0 * acc
                P[c, r0 + a] = 2.0 * acc
            for c in range(nu):
                P[r0 + a, r0 + c] = diag[i, a, c] + diag[i, c, a]
            acc = 0.0
            for e in range(nx):
                acc += D[i, a, e] * psi[e]
            q[r0 + a] = 2.0 * acc
            # v_i = w_i − K ξ_i
            acc = 0.0
            for e in range(nx):
                acc -= K[i, a, e] * psi[e]
            g[r0 + a] = acc
            for c in range(r0):
                acc = 0.0
                for e in range(nx):
                    acc -= K[i, a, e] * Gs[e, c]
                G[r0 + a, c] = acc
            G[r0 + a, r0 + a] = 1.0
        if i + 1 < nb:
            width = r0 + nu
            Gs[:, :width] = Phi[i] @ Gs[:, :width].copy()
            Gs[:, r0:width] += Gam[i]
            psi = Phi[i] @ psi


def pad(lin: ReferenceLinearization, extra: int) -> ReferenceLinearization:
    """``lin`` with its last instant repeated ``extra`` times (the path at rest past its end)."""

    def rep(a: np.ndarray) -> np.ndarray:
        return np.concatenate([a, np.repeat(a[-1:], extra, axis=0)])

    return ReferenceLinearization(
        lin.model,
        lin.partitions + [lin.partitions[-1]] * extra,
        rep(lin.x_ref),
        rep(lin.u_ref),
        rep(lin.y_ref),
        rep(lin.A),
        rep(lin.B),
        rep(lin.C),
        lin.reference_residual,
    )


def input_bounds(opts: Any) -> tuple[np.ndarray, np.ndarray]:
    """The inputs' hard bounds (lo, hi), each (l,) [input units], of an env's options: its
    declared limits (``force_limit``, asymmetric ones included) within the action range
    ±``force_scale``."""
    fs = opts.force_scale
    return np.maximum(opts.force_lower, -fs), np.minimum(opts.force_upper, fs)


class MPCPolicy:
    """Linear time-varying model-predictive control about the *nominal* model's analytical
    reference, on the plain env ``<Stem>NatCoord-v1`` of any registered system.

    Model: the nominal DAE in k = n − m independent coordinates (coordinate partitioning, as
    :class:`~baselines.lqr.GeneralLQRPolicy`; switched along the path where a partition turns
    singular), state x = [q_i, q̇_i] (2k,), linearised by finite differences at every control
    instant of the reference and discretised with a zero-order hold at h
    (:func:`~baselines.linear.linearize_along`), in deviations δx = x − xᵃⁿ(t_j),
    δu = u − uᵃⁿ(t_j) from the nominal model's exact inverse dynamics (which previews the path, as
    the observation's preview does). At every control step t_k it solves, by OSQP (warm-started
    from the previous step's solution), the QP

        min Σ_{j=1..H} [Σ_a q_out ((C_j δx_j)_a / s_a)² + q_rate |δq̇_i,j|²] + Σ_{j<H} r |δu_j / u_s|²
        s.t. δx_{j+1} = A_j δx_j + B_j δu_j,   lo ≤ uᵃⁿ(t_{k+j}) + δu_j ≤ hi,

    with A_j, B_j, C_j the linearisation at t_{k+j} (time-varying along the horizon), s_a the
    declared tracking scale of output a (``Quantity.scale``: the error that costs one unit of
    reward), u_s the env's ``force_scale``, over a horizon of ``horizon`` seconds with δu held
    over blocks of ``block`` steps (fewer unknowns, the same preview; :class:`BlockQP`, which
    also pre-stabilises the unknowns so that OSQP meets a well-conditioned QP), and applies the
    first input. The bounds lo, hi (l,) are the env's declared input limits (``force_limit``,
    asymmetric ones included, e.g. a rotor's [0, T_max]) within the action range ±force_scale
    (:func:`input_bounds`): hard constraints at every step of the horizon.

    Solver: OSQP to ``eps`` (absolute and relative, default 1e-3) from ``rho`` (default 10, on
    the scaled problem), at most ``max_iter`` iterations, then, where a bound is active, solution
    polishing (the guessed active set's KKT system solved exactly; measured: the polished first
    input within 1e-6 N of an exact bounded least-squares solution on the quadrotor, where 1e-7
    without polishing took 4000 iterations). The weights: ``q_out`` (per output error over its
    scale, squared), ``q_rate`` [s²/m²], ``r`` (per input over force_scale, squared); on the
    cart-pole the defaults are the cart-pole-only MPC's (1e4 m⁻² on x2, 1e-2 N⁻²).

    It uses what the computed-torque controller has: the measured state in the observation, the
    nominal model, the input limits and the episode's path (from ``info["trajectory"]`` at reset,
    :meth:`on_reset`). It does not know the true plant. ``solve_times`` collects the wall time
    of each control step's QP (its assembly from the precomputed blocks, the update and the
    solve) [s]; ``reset_time`` the last reset's linearisation and precomputation [s] (kept per
    trajectory: a repeated path costs it once).

    Attributes after a reset: ``linearization`` (the padded
    :class:`~baselines.linear.ReferenceLinearization`), ``qp`` (its :class:`BlockQP`),
    ``lower``, ``upper`` (l,) [input units], ``H`` (steps), ``block``; ``solver_status`` counts
    the OSQP statuses of the solves.
    """

    #: The systems it acts on: every registered one.
    systems = None

    def __init__(
        self,
        env: Any,
        horizon: float = 3.0,  # [s]
        block: int = 5,
        q_out: float = 1.0,
        q_rate: float = 1.0,
        r: float = 1.0,
        eps: float = 1e-3,
        rho: float = 10.0,
        max_iter: int = 1000,
    ) -> None:
        base = getattr(env, "unwrapped", env)
        opts = getattr(base, "options", None)
        if opts is None or opts.residual:
            raise ValueError("MPCPolicy acts on the plain env <Stem>NatCoord-v1 of a system")
        if not (isinstance(block, int) and block >= 1):
            raise ValueError(f"block must be an integer >= 1; got {block!r}")
        if not horizon > 0:
            raise ValueError(f"horizon must be > 0 s; got {horizon!r}")
        self.options = opts
        self.slices = base.obs_slices
        self.model = opts.nominal
        self.output = output_function(opts.system, self.model)
        self.H = max(block, int(round(horizon / opts.h)) // block * block)
        self.block = block
        self._weights = (q_out, q_rate, r)
        self._osqp = {"eps_abs": eps, "eps_rel": eps, "rho": rho, "max_iter": max_iter}
        self.lower, self.upper = input_bounds(opts)
        self._cache: dict[str, tuple[ReferenceLinearization, BlockQP]] = {}
        self.linearization: ReferenceLinearization | None = None
        self.qp: BlockQP | None = None
        self._solver = None
        self.solve_times: list[float] = []
        self.solver_status: dict[str, int] = {}
        self.reset_time = 0.0

    def _linearize(self, traj: Any) -> tuple[ReferenceLinearization, BlockQP]:
        """The padded linearisation along the nominal reference of ``traj`` and its blocks."""
        opts, model = self.options, self.model
        key = repr(traj.to_dict()) if hasattr(traj, "to_dict") else repr(traj)
        if key in self._cache:
            return self._cache[key]
        ref = model.analytical_reference(traj, traj.time_grid(opts.h))
        u = np.asarray(ref.force, dtype=np.float64).reshape(ref.t.size, model.l)
        lin = pad(
            linearize_along(model, ref.q, ref.qdot, u, opts.h, output=self.output, qddot=ref.qddot),
            self.H + self.block + 1,
        )
        q_out, q_rate, r = self._weights
        scales = np.array([q.scale for q in opts.system.outputs])
        Q = stage_weights(lin, q_out / scales**2, q_rate)
        R = (r / opts.force_scale**2) * np.eye(model.l)
        qp = BlockQP(lin.A, lin.B, Q, R, self.block, self.H // self.block)
        if len(self._cache) >= 8:
            self._cache.pop(next(iter(self._cache)))
        self._cache[key] = (lin, qp)
        return lin, qp

    def reset(self, trajectory: dict | Any) -> None:
        """Linearise along the nominal reference of ``trajectory`` (a trajectory object or its
        config mapping, ``info["trajectory"]``) and set up a fresh solver (episodes are
        independent)."""
        import osqp

        t0 = time.perf_counter()
        model = self.model
        traj = trajectory if hasattr(trajectory, "time_grid") else model.trajectory_from_dict(trajectory)
        self.linearization, self.qp = self._linearize(traj)
        qp = self.qp
        Px, q, Ax, g = qp.matrices(0, np.zeros(qp.nx))
        lo, hi = self._bounds(0, g)
        P, A = qp.csc(Px, Ax)
        self._solver = osqp.OSQP()
        self._solver.setup(P, q, A, lo, hi, verbose=False, warm_starting=True, polishing=False, **self._osqp)
        self.reset_time = time.perf_counter() - t0

    def on_reset(self, info: dict) -> None:
        """:meth:`reset` with the reset's info; a randomised plant's input limit (``info["plant"]``)
        is known to its controller, as to the computed-torque one."""
        if "plant" in info:
            raw = info["plant"]["force_limit"]
            opts = self.options
            if isinstance(raw, dict):  # drawn asymmetric bounds, as the kwarg writes them
                lo, hi = (
                    np.asarray(raw["lower"], dtype=np.float64),
                    np.asarray(raw["upper"], dtype=np.float64),
                )
            else:
                raw = raw if isinstance(raw, list) else [raw] * self.model.l
                limit = np.array([np.inf if v is None else float(v) for v in raw])
                lo, hi = opts.force_lower, opts.force_upper
                if not np.allclose(
                    limit, np.maximum(-lo, hi)
                ):  # else the env's own (maybe asymmetric) bounds
                    lo, hi = -limit, limit
            fs = opts.force_scale
            self.lower, self.upper = np.maximum(lo, -fs), np.minimum(hi, fs)
        self.reset(info["trajectory"])

    def _bounds(self, k: int, g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The box rows' limits of the horizon from instant k, for block inputs v = G w + g:
        the tightest of lo − uᵃⁿ_j, hi − uᵃⁿ_j over each block's steps j, minus g."""
        nb, b, nu = self.H // self.block, self.block, self.model.l
        u = self.linearization.u_ref[k : k + self.H].reshape(nb, b, nu)
        lo = (self.lower - u).max(axis=1).reshape(-1)
        hi = (self.upper - u).min(axis=1).reshape(-1)
        bad = lo > hi  # the reference moves by more than the bounds' width within a block
        mid = 0.5 * (lo + hi)
        lo[bad], hi[bad] = mid[bad], mid[bad]
        return lo - g, hi - g

    def force(self, observation: np.ndarray) -> np.ndarray:
        """The commanded inputs u (l,) [input units] within the bounds, for one observation
        (obs_dim,)."""
        if self.linearization is None:
            raise RuntimeError("call reset(trajectory) (or on_reset(info)) before predict")
        sl, lin, qp = self.slices, self.linearization, self.qp
        k = int(round(float(observation[sl["phase"]][0]) * self.options.steps))
        k = min(max(k, 0), qp.starts - 1)
        t0 = time.perf_counter()
        x0 = lin.deviation(k, observation[sl["q"]], observation[sl["qdot"]])
        P, q, G, g = qp.condensed(k, x0)
        lo, hi = self._bounds(k, g)
        solver = self._solver
        solver.update(q=q, l=lo, u=hi, Px=P[qp.P_index], Ax=G[qp.A_index])
        res = solver.solve(raise_error=False)
        if res.x is not None and np.all(np.isfinite(res.x)):
            z = G @ res.x
            if np.any((z - lo < -res.y) | (hi - z < res.y)):  # OSQP's own test of an active bound
                # Polish (solve the guessed active set's KKT system exactly) only then: with no
                # active bound OSQP 1.x prints a line on every polishing solve, verbose or not.
                solver.update_settings(polishing=True)
                res = solver.solve(raise_error=False)
                solver.update_settings(polishing=False)
        self.solve_times.append(time.perf_counter() - t0)
        status = str(res.info.status)
        self.solver_status[status] = self.solver_status.get(status, 0) + 1
        w = res.x[: qp.nu] if res.x is not None else None
        w = w if w is not None and np.all(np.isfinite(w)) else np.zeros(qp.nu)
        du = w - qp.K[k] @ x0  # the first block's input v_0 = w_0 − K ξ_0
        return np.clip(lin.u_ref[k] + du, self.lower, self.upper)

    def predict(self, observation: np.ndarray, state=None, episode_start=None, deterministic: bool = True):
        """The normalised action u / force_scale, (l,) for one observation (obs_dim,) or (B, l)
        for a batch (B, obs_dim); ``state`` is passed through."""
        obs = np.atleast_2d(np.asarray(observation, dtype=np.float64))
        out = np.empty((obs.shape[0], self.model.l))
        for b in range(obs.shape[0]):
            out[b] = self.force(obs[b]) / self.options.force_scale
        return (out[0] if np.asarray(observation).ndim == 1 else out), state
