"""State estimation for the controllers: a Kalman filter on the nominal model, linearised along
the episode's analytical reference.

A real system measures its coordinates (and maybe their rates) with noise; a controller that
acts on the raw measurement turns that noise into input noise (the computed-torque controller's
gains act on the rates, so 10 mm/s of noise on a payload's rate becomes hundreds of newtons).
:class:`ReferenceKalman` estimates the state from the measurements and from the inputs the
plant actually received (after saturation), with the nominal model:

* **model**: the DAE linearised at every control instant of the nominal model's analytical
  reference in the independent coordinates of a coordinate partition
  (:func:`ctc_gym.linearization.linearize_along`: partition switched where it becomes singular,
  zero-order hold at the control period h), in deviations from the reference, δx = [δq_i, δq̇_i]
  (2k,), k = n − m;
* **disturbance** (optional): one generalised input offset per input, d (l,) [input units],
  added to the applied input and modelled as a random walk; it absorbs friction and parameter
  mismatch, which otherwise bias a filter built on the nominal model;
* **measurements**: the measured natural coordinates q (n,) and, when ``rates`` is on, q̇ (n,),
  through the chart's linear map (central differences of the chart at the reference);
* **estimate**: mapped back to natural coordinates (q̂, q̂̇) on the constraint manifold by the
  chart (Newton on φ(q) = 0 for the dependent coordinates).

The filter is time-varying (its covariance is propagated along the reference); the gain is not
precomputed, so the same code serves a rotating rotor (the elastic shaft, the ACROBOTER) whose
linearisation changes along the path. :class:`KalmanFilter` is the filter on given matrices.

In the loop: the envs' ``estimator=`` argument (:class:`BatchEstimators`: the estimate appended
to the observation, the residual env's controller acting on it) and the wrapper
:class:`EstimatedState` (the estimate in place of the measurement, for any policy).

Settings (:func:`parse_estimator`): ``"kalman"``, ``"kalman+disturbance"`` or a mapping
``{kind: ..., process_noise: ..., disturbance_walk: ..., rates: ...}``; see
:class:`EstimatorSettings` for their meaning, units, defaults and ranges.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ._validation import checked_mapping, in_range, short_repr

#: The estimator kinds.
KINDS = ("kalman", "kalman+disturbance")
#: ``process_noise`` range [coordinate units / s²].
PROCESS_NOISE_RANGE = (0.0, 1e3)
#: ``disturbance_walk`` range [fraction of the input scale per control step].
DISTURBANCE_WALK_RANGE = (0.0, 1.0)
#: ``initial_disturbance`` range [fraction of the input scale].
INITIAL_DISTURBANCE_RANGE = (0.0, 10.0)
#: ``initial_state`` range [multiples of the sensor noise].
INITIAL_STATE_RANGE = (1e-3, 1e3)
#: Smallest measurement standard deviations the filter assumes [coordinate units, per s]: with
#: noise-free sensors the filter follows the measurement (its covariance stays positive).
POSITION_FLOOR = 1e-6
VELOCITY_FLOOR = 1e-5


@dataclass(frozen=True)
class EstimatorSettings:
    """The validated estimator settings.

    ``disturbance``: whether the state carries one input offset per input (``kind``
    ``"kalman+disturbance"``). ``process_noise`` σ_a: white acceleration noise on each
    independent coordinate [its unit / s², m/s² for the Cartesian ones], held over each control
    step (Q = σ_a² Γ Γᵀ with Γ = [h²/2, h] per coordinate); default 0.001, range [0, 1e3]; it
    stands for what the linearisation along the reference leaves out. ``disturbance_walk``: the
    standard deviation of the offsets' random walk per control step, as a fraction of the
    system's input scale (its model's ``default_force_scale``); default 3.5e-4 (0.0035 N per step
    on the cart-pole), range [0, 1]. It is the one real knob: larger follows a changing mismatch
    faster and lets more noise through. ``initial_disturbance``: the offsets' prior standard
    deviation, a fraction of the input scale (default 0.1, range [0, 10]). ``initial_state``:
    the prior standard deviation of the chart state at t = 0 about the reference's start, in
    multiples of the sensor noise (default 0.1, range [1e-3, 1e3]): the tasks start at rest on
    the reference, and a prior as wide as the noise lets the first, noisy measurement kick the
    controller. ``rates``: whether the measured rates q̇ are
    used (default True); without them the filter estimates them from the positions alone.
    """

    disturbance: bool = False
    process_noise: float = 0.001
    disturbance_walk: float = 3.5e-4
    initial_disturbance: float = 0.1
    rates: bool = True
    initial_state: float = 0.1

    @property
    def kind(self) -> str:
        """``"kalman"`` or ``"kalman+disturbance"``."""
        return KINDS[1] if self.disturbance else KINDS[0]

    def as_dict(self) -> dict[str, Any]:
        """The settings as the mapping :func:`parse_estimator` accepts."""
        return {
            "kind": self.kind,
            "process_noise": self.process_noise,
            "disturbance_walk": self.disturbance_walk,
            "initial_disturbance": self.initial_disturbance,
            "rates": self.rates,
            "initial_state": self.initial_state,
        }


_KEYS = ("kind", "process_noise", "disturbance_walk", "initial_disturbance", "initial_state", "rates")


def parse_estimator(value: Any, name: str = "estimator") -> EstimatorSettings | None:
    """The estimator settings of ``value``: None (no estimator), ``"kalman"``,
    ``"kalman+disturbance"``, an :class:`EstimatorSettings`, or a mapping with ``kind`` and any of
    ``process_noise``, ``disturbance_walk``, ``initial_disturbance``, ``rates``. Bad input is a
    one-line ``ValueError`` naming the field (``name`` and its key) and its allowed values."""
    if value is None or isinstance(value, EstimatorSettings):
        return value
    if isinstance(value, str):
        value = {"kind": value}
    if not isinstance(value, dict):
        raise ValueError(f"{name} must be None, one of {list(KINDS)} or a mapping; got {short_repr(value)}")
    value = checked_mapping(name, value, _KEYS)
    kind = value.get("kind", KINDS[0])
    if not isinstance(kind, str) or kind not in KINDS:
        raise ValueError(f"{name}.kind must be one of {list(KINDS)}; got {short_repr(kind)}")
    rates = value.get("rates", True)
    if not isinstance(rates, (bool, np.bool_)):
        raise ValueError(f"{name}.rates must be true or false; got {short_repr(rates)}")
    defaults = EstimatorSettings()
    return EstimatorSettings(
        disturbance=kind == KINDS[1],
        process_noise=in_range(
            f"{name}.process_noise", value.get("process_noise", defaults.process_noise), *PROCESS_NOISE_RANGE
        ),
        disturbance_walk=in_range(
            f"{name}.disturbance_walk",
            value.get("disturbance_walk", defaults.disturbance_walk),
            *DISTURBANCE_WALK_RANGE,
        ),
        initial_disturbance=in_range(
            f"{name}.initial_disturbance",
            value.get("initial_disturbance", defaults.initial_disturbance),
            *INITIAL_DISTURBANCE_RANGE,
        ),
        rates=bool(rates),
        initial_state=in_range(
            f"{name}.initial_state", value.get("initial_state", defaults.initial_state), *INITIAL_STATE_RANGE
        ),
    )


class KalmanFilter:
    """A discrete time-varying Kalman filter on given matrices, in the state z (nz,):

        z_{j+1} = F_j z_j + G_j w_j + noise (covariance Q_j),     y_j = H_j z_j + noise (R_j),

    with F (N, nz, nz), G (N, nz, nw) (the known input's map), Q (N, nz, nz) or (nz, nz), H (N,
    ny, nz) or (ny, nz), R (ny, ny); instants past N − 1 reuse the last matrices. The update
    uses the Joseph form (the covariance stays symmetric positive definite).

    ``reset(z0, P0)`` sets the prior at instant 0; ``update(j, y)`` folds in the measurement of
    instant j; ``predict(j, w)`` moves the estimate from instant j to j + 1 with the known input w
    (nw,). ``z`` (nz,) and ``P`` (nz, nz) are the current estimate and its error covariance.
    """

    def __init__(
        self,
        F: np.ndarray,
        G: np.ndarray,
        Q: np.ndarray,
        H: np.ndarray,
        R: np.ndarray,
    ) -> None:
        self.F = np.asarray(F, dtype=np.float64)
        self.G = np.asarray(G, dtype=np.float64)
        self.Q = np.asarray(Q, dtype=np.float64)
        self.H = np.asarray(H, dtype=np.float64)
        self.R = np.asarray(R, dtype=np.float64)
        nz = self.F.shape[-1]
        self.z = np.zeros(nz)
        self.P = np.eye(nz)
        self._eye = np.eye(nz)

    def _at(self, a: np.ndarray, j: int, ndim: int = 3) -> np.ndarray:
        return a if a.ndim < ndim else a[min(j, a.shape[0] - 1)]

    def reset(self, z0: np.ndarray, P0: np.ndarray) -> None:
        """The prior at instant 0: mean z0 (nz,), covariance P0 (nz, nz)."""
        self.z = np.array(z0, dtype=np.float64)
        self.P = np.array(P0, dtype=np.float64)

    def predict(self, j: int, w: np.ndarray) -> None:
        """From instant j to j + 1 with the known input w (nw,)."""
        F = self._at(self.F, j)
        self.z = F @ self.z + self._at(self.G, j) @ w
        P = F @ self.P @ F.T + self._at(self.Q, j)
        self.P = 0.5 * (P + P.T)

    def update(self, j: int, y: np.ndarray) -> np.ndarray:
        """Fold in the measurement y (ny,) of instant j; returns the innovation (ny,)."""
        H = self._at(self.H, j)
        PHt = self.P @ H.T
        S = H @ PHt + self.R
        K = np.linalg.solve(S, PHt.T).T
        innovation = y - H @ self.z
        self.z = self.z + K @ innovation
        IKH = self._eye - K @ H
        P = IKH @ self.P @ IKH.T + K @ self.R @ K.T
        self.P = 0.5 * (P + P.T)
        return innovation


@dataclass
class ReferenceModel:
    """The matrices of the estimator along one episode's nominal reference (N instants):
    ``lin`` (the :class:`~ctc_gym.linearization.ReferenceLinearization`: A, B, x_ref, u_ref,
    partitions), ``q_ref``, ``qdot_ref`` (N, n) and the measurement map ``Hq`` (N, 2n, 2k):
    [δq; δq̇] ≈ Hq[j] δx at instant j; ``u_hold`` the held inputs of the reference."""

    lin: Any
    q_ref: np.ndarray
    qdot_ref: np.ndarray
    Hq: np.ndarray

    @property
    def u_hold(self) -> np.ndarray:
        """(N, l): the input held over [t_j, t_j + h] that the linear model deviates from, the
        mean of the reference's inputs at t_j and t_j + h (the held input that moves the model
        along the reference to second order; the input at t_j alone leaves a one-step error
        of B u̇ h / 2)."""
        u = self.lin.u_ref
        return np.vstack([0.5 * (u[:-1] + u[1:]), u[-1:]])


def reference_model(model: Any, trajectory: Any, h: float, output: Any = None) -> ReferenceModel:
    """The nominal ``model`` linearised along its analytical reference of ``trajectory`` at the
    control instants t_j = j h, with the measurement map of each instant (central differences of
    the chart's natural coordinates). Cost: about one :func:`~ctc_gym.linearization.linearize`
    per instant (a few seconds for a 15 s episode at h = 0.01 s)."""
    from .linearization import Partition, linearize_along

    ref = model.analytical_reference(trajectory, trajectory.time_grid(h))
    u = np.asarray(ref.force, dtype=np.float64).reshape(ref.t.size, model.l)
    lin = linearize_along(model, ref.q, ref.qdot, u, h, output=output)
    N, nx = lin.x_ref.shape
    n = model.n
    Hq = np.empty((N, 2 * n, nx))
    rel = 1e-6
    for j in range(N):
        part = Partition(model, lin.partitions[j][0], lin.partitions[j][1], ref.q[j].copy())
        x0 = lin.x_ref[j]
        for c in range(nx):
            e = np.zeros(nx)
            e[c] = rel * (1.0 + abs(x0[c]))
            qp, vp = part.natural(x0 + e)
            qm, vm = part.natural(x0 - e)
            Hq[j, :n, c] = (qp - qm) / (2 * e[c])
            Hq[j, n:, c] = (vp - vm) / (2 * e[c])
    q_ref, qdot_ref = (np.asarray(a, dtype=np.float64) for a in (ref.q, ref.qdot))
    return ReferenceModel(lin, q_ref, qdot_ref, Hq)


class ReferenceKalman:
    """The Kalman estimator of one system's state along an episode's nominal reference.

    ``ReferenceKalman(model, h, settings, input_scale, noise=(σ_q, σ_v), output=None)``:
    ``model`` the nominal model (the controller's), ``h`` the control period [s], ``settings``
    an :class:`EstimatorSettings` (or what :func:`parse_estimator` accepts), ``input_scale``
    the inputs' scale [input units] (the disturbance settings are fractions of it), ``noise``
    the sensor noise standard deviations on q [coordinate units] and q̇ [per s] (floored at
    :data:`POSITION_FLOOR`, :data:`VELOCITY_FLOOR`), ``output`` the servo outputs h(q) (default
    ``model.output``), ``cache`` a dict of linearisations to share with other estimators of the
    same model, h and outputs (default: its own).

    Per episode: :meth:`start` with the episode's trajectory and the first measurement (q, q̇)
    (n,) at t = 0; then, after each control step, :meth:`step` with the input the plant received
    over that step (l,) [input units, after saturation] and the new measurement. Both return the
    estimate (q̂ (n,), q̂̇ (n,)) on the constraint manifold; ``disturbance`` (l,) is the
    estimated input offset [input units] (zeros without the disturbance state), ``covariance``
    the error covariance of [δx; d] (nz, nz), ``index`` the current control instant. The
    linearisation of a trajectory is kept (up to 8 trajectories), so episodes on the same path
    pay for it once.
    """

    def __init__(
        self,
        model: Any,
        h: float,
        settings: Any,
        input_scale: float,
        noise: tuple[float, float] = (0.0, 0.0),
        output: Any = None,
        cache: dict[str, ReferenceModel] | None = None,
    ) -> None:
        self.settings = parse_estimator(settings) or EstimatorSettings()
        self.model = model
        self.h = float(h)
        self.input_scale = float(input_scale)
        self.output = output
        self.noise = (float(noise[0]), float(noise[1]))
        self._cache: dict[str, ReferenceModel] = {} if cache is None else cache
        self.ref: ReferenceModel | None = None
        self.filter: KalmanFilter | None = None
        self.index = 0
        self.q_hat = np.zeros(model.n)
        self.qdot_hat = np.zeros(model.n)

    # ------------------------------------------------------------------ set-up
    def _reference(self, trajectory: Any) -> ReferenceModel:
        traj = trajectory if hasattr(trajectory, "time_grid") else self.model.trajectory_from_dict(trajectory)
        key = repr(traj.to_dict())
        ref = self._cache.get(key)
        if ref is None:
            ref = reference_model(self.model, traj, self.h, self.output)
            if len(self._cache) >= 8:
                self._cache.pop(next(iter(self._cache)))
            self._cache[key] = ref
        return ref

    def _build(self, ref: ReferenceModel) -> KalmanFilter:
        s, model, h = self.settings, self.model, self.h
        lin = ref.lin
        N, nx = lin.x_ref.shape
        k, n, l = nx // 2, model.n, model.l  # noqa: E741
        nd = l if s.disturbance else 0
        nz = nx + nd
        F = np.zeros((N, nz, nz))
        F[:, :nx, :nx] = lin.A
        G = np.zeros((N, nz, l))
        G[:, :nx, :] = lin.B
        if nd:
            F[:, :nx, nx:] = lin.B  # the offset acts as an input
            F[:, nx:, nx:] = np.eye(nd)
        gamma = np.zeros((nx, k))
        gamma[:k] = 0.5 * h * h * np.eye(k)
        gamma[k:] = h * np.eye(k)
        Q = np.zeros((nz, nz))
        Q[:nx, :nx] = s.process_noise**2 * gamma @ gamma.T
        if nd:
            Q[nx:, nx:] = (s.disturbance_walk * self.input_scale) ** 2 * np.eye(nd)
        Q += 1e-18 * np.eye(nz)  # definite also with zero settings
        sq = max(self.noise[0], POSITION_FLOOR)
        sv = max(self.noise[1], VELOCITY_FLOOR)
        ny = 2 * n if s.rates else n
        H = np.zeros((N, ny, nz))
        H[:, :, :nx] = ref.Hq[:, :ny, :]
        R = np.diag(np.r_[np.full(n, sq**2), np.full(ny - n, sv**2)])
        kf = KalmanFilter(F, G, Q, H, R)
        P0 = np.zeros((nz, nz))
        P0[:nx, :nx] = np.diag(
            np.r_[np.full(k, (s.initial_state * sq) ** 2), np.full(k, (s.initial_state * sv) ** 2)]
        )
        if nd:
            P0[nx:, nx:] = (s.initial_disturbance * self.input_scale) ** 2 * np.eye(nd)
        kf.reset(np.zeros(nz), P0)
        return kf

    # ------------------------------------------------------------------ episode
    def start(
        self, trajectory: Any, q: np.ndarray, qdot: np.ndarray, noise: tuple[float, float] | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Start an episode on ``trajectory`` (an object or its config mapping) with the first
        measurement q, q̇ (n,); ``noise`` (σ_q, σ_v), when given, replaces the sensor-noise levels
        (an episode of ``randomize_plant`` draws its own). Returns the estimate (q̂, q̂̇)."""
        if noise is not None:
            self.noise = (float(noise[0]), float(noise[1]))
        self.ref = self._reference(trajectory)
        self.filter = self._build(self.ref)
        self.index = 0
        self._measure(q, qdot)
        return self.q_hat, self.qdot_hat

    def step(self, applied: np.ndarray, q: np.ndarray, qdot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Advance one control step: ``applied`` (l,) the inputs the plant received over it
        [input units], q, q̇ (n,) the measurement at its end; returns the estimate (q̂, q̂̇)."""
        if self.filter is None:
            raise RuntimeError("call start(trajectory, q, qdot) before step")
        lin = self.ref.lin
        j = min(self.index, lin.size - 1)
        self.filter.predict(j, np.asarray(applied, dtype=np.float64).reshape(-1) - self.ref.u_hold[j])
        self.index += 1
        self._measure(q, qdot)
        return self.q_hat, self.qdot_hat

    def _measure(self, q: np.ndarray, qdot: np.ndarray) -> None:
        ref, kf = self.ref, self.filter
        j = min(self.index, ref.lin.size - 1)
        n = self.model.n
        y = np.asarray(q, dtype=np.float64) - ref.q_ref[j]
        if self.settings.rates:
            y = np.concatenate([y, np.asarray(qdot, dtype=np.float64) - ref.qdot_ref[j]])
        kf.update(j, y)
        self._natural(j, kf.z[: ref.lin.x_ref.shape[1]], n)

    def _natural(self, j: int, dx: np.ndarray, n: int) -> None:
        """(q̂, q̂̇) on the manifold from the chart deviation δx of instant j."""
        from .linearization import Partition

        ref = self.ref
        part = Partition(self.model, ref.lin.partitions[j][0], ref.lin.partitions[j][1], ref.q_ref[j])
        try:
            self.q_hat, self.qdot_hat = part.natural(ref.lin.x_ref[j] + dx)
        except (ValueError, np.linalg.LinAlgError):  # outside the chart: its linear map
            lin = ref.Hq[j] @ dx
            self.q_hat, self.qdot_hat = ref.q_ref[j] + lin[:n], ref.qdot_ref[j] + lin[n:]

    @property
    def disturbance(self) -> np.ndarray:
        """The estimated input offsets d (l,) [input units] (zeros without the disturbance state)."""
        if self.filter is None or not self.settings.disturbance:
            return np.zeros(self.model.l)
        return self.filter.z[-self.model.l :].copy()

    @property
    def covariance(self) -> np.ndarray:
        """The error covariance of [δx; d] (nz, nz)."""
        if self.filter is None:
            raise RuntimeError("call start(trajectory, q, qdot) first")
        return self.filter.P.copy()


def estimator_for(env: Any, settings: Any) -> ReferenceKalman:
    """The :class:`ReferenceKalman` of a ctc-gym environment: its nominal model, h, sensor-noise
    levels and servo outputs, with the model's ``default_force_scale`` as the input scale (the
    env's ``force_scale`` is an action normalisation, not a property of the plant)."""
    from .linearization import output_function

    opts = getattr(env, "unwrapped", env).options
    return ReferenceKalman(
        opts.nominal,
        opts.h,
        settings,
        opts.nominal.default_force_scale,
        (opts.noise_position, opts.noise_velocity),
        output_function(opts.system, opts.nominal),
    )


class EstimatedState(gym.Wrapper):
    """A wrapper of a plain ctc-gym environment whose observation carries the estimated state
    in place of the measured one: the blocks ``q`` and ``qdot`` hold (q̂, q̂̇) of a
    :class:`ReferenceKalman` driven by the measurement and by ``info["force_applied"]`` (the
    inputs after saturation and delay), so that any policy reading q and q̇ from the
    observation (:class:`~ctc_gym.policies.ComputedTorquePolicy`, the LQR and MPC baselines)
    acts on the estimate. The other blocks (tracking errors, derived quantities) stay the
    measured ones. ``info`` gains ``measured_q``, ``measured_qdot`` (n,), ``estimated_q``,
    ``estimated_qdot`` (n,) and ``estimated_disturbance`` (l,) [input units].

    ``EstimatedState(env, estimator="kalman", compensate=True)``: ``estimator`` as
    :func:`parse_estimator` accepts (not None). The sensor-noise levels are the env's (or,
    under ``randomize_plant``, the episode's, from ``info["plant"]``). With the disturbance
    state and ``compensate``, the estimated offset is subtracted from the action before the env
    clips and saturates it (u = u_policy − d̂, normalised by ``force_scale``): the policy's
    inputs then act on the plant as on its nominal model, which is what removes the bias of a
    mismatched plant (without it the offset is only estimated).
    """

    def __init__(self, env: Any, estimator: Any = "kalman", compensate: bool = True) -> None:
        settings = parse_estimator(estimator)
        if settings is None:
            raise ValueError(f"estimator must be one of {list(KINDS)} or a mapping; got None")
        if not isinstance(compensate, (bool, np.bool_)):
            raise ValueError(f"compensate must be true or false; got {short_repr(compensate)}")
        super().__init__(env)
        self.compensate = bool(compensate) and settings.disturbance
        base = env.unwrapped
        self._force_scale = base.options.force_scale
        self.slices = base.obs_slices
        self.estimator = estimator_for(base, settings)

    def _swap(self, obs: np.ndarray, info: dict[str, Any]) -> np.ndarray:
        est, sl = self.estimator, self.slices
        info["measured_q"] = obs[sl["q"]].copy()
        info["measured_qdot"] = obs[sl["qdot"]].copy()
        obs = obs.copy()
        obs[sl["q"]] = est.q_hat
        obs[sl["qdot"]] = est.qdot_hat
        info["estimated_q"] = est.q_hat.copy()
        info["estimated_qdot"] = est.qdot_hat.copy()
        info["estimated_disturbance"] = est.disturbance
        return obs

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        sl = self.slices
        noise = None
        if "plant" in info:
            noise = (info["plant"]["sensor_noise_position"], info["plant"]["sensor_noise_velocity"])
        self.estimator.start(info["trajectory"], obs[sl["q"]], obs[sl["qdot"]], noise)
        return self._swap(obs, info), info

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self.compensate:
            act = np.asarray(action, dtype=np.float64).reshape(-1)
            action = act - self.estimator.disturbance / self._force_scale
        obs, reward, terminated, truncated, info = self.env.step(action)
        sl = self.slices
        self.estimator.step(info["force_applied"], obs[sl["q"]], obs[sl["qdot"]])
        return self._swap(obs, info), reward, terminated, truncated, info


class BatchEstimators:
    """The ``estimator`` of B environments (the single env: B = 1; the native vector env: B =
    num_envs), one :class:`ReferenceKalman` per env, sharing the linearisations of the
    trajectories they run.

    Around the compiled step of the simulation ``sim`` (a :class:`~ctc_gym.envs.batch.SimBatch`):
    :meth:`before_step` (the residual env: keep the controller's memory), the step, then
    :meth:`step` for the envs that stepped, and :meth:`start` for those that reset; :meth:`full`
    appends the estimate blocks ([q̂, q̂̇] and, with the disturbance state, d̂) to the
    observations (B, W). Each estimator reads its env's measured q, q̇ (the kernels' ``mq``,
    ``mv``), the inputs applied over the step (``applied``), the episode's trajectory and
    sensor-noise levels.

    In the residual env the compiled step runs the controller on the measurement; here its
    memory is put back as it was before the step and the controller runs again, on the estimate
    (the same :class:`~ctc_gym.control.ControllerBinding` and settings), its inputs minus the
    estimated offsets becoming the inputs the next step applies (``uctc``) and the
    observation's ``force_reference``, ``q_des``, ``qdot_des`` and the Newton statistics being
    the new call's. An env's estimate never depends on the other envs of the batch, so a vector
    env equals its single envs bit for bit."""

    def __init__(self, opts: Any, num: int) -> None:
        from .envs.layout import observation_slices
        from .linearization import output_function

        self.opts = opts
        cache: dict[str, ReferenceModel] = {}
        out = output_function(opts.system, opts.nominal)
        noise = (opts.noise_position, opts.noise_velocity)
        scale = opts.nominal.default_force_scale
        self.estimators = [
            ReferenceKalman(opts.nominal, opts.h, opts.estimator, scale, noise, out, cache=cache)
            for _ in range(num)
        ]
        n, l = opts.nominal.n, opts.nominal.l  # noqa: E741
        self.n, self.l = n, l
        self.blocks = np.zeros((num, 2 * n + (l if opts.estimator.disturbance else 0)))
        self.residual = bool(opts.residual)
        self.slices = observation_slices(opts)
        self._saved: tuple[np.ndarray, ...] | None = None
        self._work: Any = None

    def _write(self, b: int) -> None:
        from .envs.layout import OBS_BOUND

        est, n, row = self.estimators[b], self.n, self.blocks[b]
        row[:n] = est.q_hat
        row[n : 2 * n] = est.qdot_hat
        if row.size > 2 * n:
            row[2 * n :] = est.disturbance
        np.clip(row, -OBS_BOUND, OBS_BOUND, out=row)

    def before_step(self, sim: Any) -> None:
        """Keep the controller's memory of every env (residual env) before a compiled step."""
        if self.residual:
            self._saved = tuple(a.copy() for a in (sim.w, sim.w_prev, sim.qu_prev, sim.yu_prev))

    def _control(self, sim: Any, b: int, start: bool) -> None:
        """Run env b's controller on its estimate (residual env), from the kept memory (a step)
        or from the estimate (``start``)."""
        from .control import Memory
        from .envs.layout import OBS_BOUND

        opts, est = self.opts, self.estimators[b]
        ctrl = sim.ctrl
        if self._work is None:
            self._work = ctrl.workspace()
        mem = Memory(sim.w[b], sim.w_prev[b], sim.qu_prev[b], sim.yu_prev[b])
        yc = np.ascontiguousarray(sim.obs[b, self.slices["desired"]].reshape(3, self.l))
        q, v = np.ascontiguousarray(est.q_hat), np.ascontiguousarray(est.qdot_hat)
        if not start:
            for keep, now in zip(self._saved, mem):
                now[:] = keep[b]
        outs = (sim.qdes[b], sim.ydes[b], sim.stats[b])
        if not ctrl.control(mem, yc, q, v, sim.pn, sim.minvn, opts, *outs, self._work, start=start):
            return  # the measurement's start stays
        sim.uctc[b] = ctrl.inputs(sim.w[b]) - est.disturbance
        sl, ob = self.slices, sim.obs[b]
        ob[sl["force_reference"]] = np.clip(sim.uctc[b], -OBS_BOUND, OBS_BOUND)
        ob[sl["q_des"]] = np.clip(sim.qdes[b], -OBS_BOUND, OBS_BOUND)
        ob[sl["qdot_des"]] = np.clip(sim.ydes[b], -OBS_BOUND, OBS_BOUND)

    def start(self, sim: Any, rows: Any) -> None:
        """Start the estimators of the envs ``rows`` (indices or a mask) on their new episodes."""
        for b in np.arange(sim.B)[rows]:
            b = int(b)
            noise = tuple(float(x) for x in sim.noise_level[b]) if sim.noise_on else (0.0, 0.0)
            self.estimators[b].start(sim.entries[b]["trajectory"], sim.mq[b], sim.mv[b], noise)
            self._write(b)
            if self.residual:
                self._control(sim, b, True)

    def step(self, sim: Any, rows: Any) -> None:
        """Advance the estimators of the envs ``rows`` that stepped (indices or a mask)."""
        for b in np.arange(sim.B)[rows]:
            b = int(b)
            if not (np.isfinite(sim.q[b]).all() and np.isfinite(sim.v[b]).all()):
                continue  # the episode ended on a non-finite state
            self.estimators[b].step(sim.applied[b], sim.mq[b], sim.mv[b])
            self._write(b)
            if self.residual:
                self._control(sim, b, False)

    def full(self, obs: np.ndarray) -> np.ndarray:
        """The observations (B, W) with the estimate blocks appended, (B, W + E)."""
        return np.concatenate([obs, self.blocks], axis=1)
