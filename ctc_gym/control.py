"""The computed-torque controller of a system, as every caller gets it: one place that knows its
kernels, the sizes of its memory and workspaces, and calls it with checked arrays.

A system's servo constraints h(q) = p(t) come in two forms (see :mod:`ctc_gym.models.base`):

* **closed form** — the outputs are coordinates, h(q) = S_cᵀq (the cart-pole, the crane, the
  quadrotor, the ACROBOTER): the kernels of :mod:`ctc_gym.controller`, Newton in
  w = [y_u, u, λ] (n + m unknowns) with the memory (q_u, y_u) (n − l each);
* **general form** — any smooth output (the elastic shaft's rotor angle): the kernels of
  :mod:`ctc_gym.servo`, Newton in w = [y, u, λ(, μ1, μ2)] with the memory (q, y) (n each).

:class:`ControllerBinding` picks the form from the system's declaration and is what the
environments, the vector environment, :class:`~ctc_gym.policies.ComputedTorquePolicy` and the
Python controllers use, so the sizes cannot disagree between them. Its :meth:`reset` and
:meth:`step` check every array against those sizes before the kernel runs (the kernels have no
bounds checks: a short array would be written past its end); a mismatch is a ``ValueError``
naming the array.

Sizes, for n coordinates, m constraints, l inputs:

=================  ===============================  ===========================================
array              closed form                      general form (level 0 / 1)
=================  ===============================  ===========================================
``w``              (n + m,)                         (n + l + m,) / (n + 3l + m,)
``w_prev``         (2 (n + m) + 1,)                 (2 · len(w) + 1,)
``q_prev, y_prev``  (n − l,) each                   (n,) each
``ws``             (6 (n + m) + 7n + m,) or more    (10 (n + 3l + m) + 6n + 3l + 2m,) or more
``wm``             (11, n + m, n + m) or more       (20, d, d) or more, d = max(n + 3l + m, n)
``iws`` (int64)    (n + m,) or more                 (n + 3l + m,) or more
=================  ===============================  ===========================================
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from . import controller as closed
from . import servo as general
from ._abi import I64, CheckedKernel, inp, out, scratch
from .models.base import NatCoordModel

NUM_STATS = closed.NUM_STATS


class Memory(NamedTuple):
    """The controller's memory between steps (one environment): ``w`` the last Newton solution,
    ``w_prev`` the two before it and the choice of warm start, ``q_prev``/``y_prev`` the last
    desired state (its uncontrolled part in the closed form, all of it in the general form)."""

    w: np.ndarray
    w_prev: np.ndarray
    q_prev: np.ndarray
    y_prev: np.ndarray


class Workspace(NamedTuple):
    """Scratch of one kernel call: float vector ``ws``, float matrices ``wm``, int ``iws``."""

    ws: np.ndarray
    wm: np.ndarray
    iws: np.ndarray


class ControllerBinding:
    """The controller of one nominal model in one servo form (see the module docstring).

    Args:
        model: the controller's nominal model.
        servo: the system's general servo output (:class:`ctc_gym.servo.ServoKernels`), or None
            for the closed form (the outputs are ``model.controlled``).
        servo_level: the general form's level, ``"position"`` or ``"velocity+acceleration"``
            (ignored by the closed form).

    Use :meth:`for_system` to take the form from a registered system's declaration.
    """

    def __init__(self, model: NatCoordModel, servo: Any = None, servo_level: str = "position") -> None:
        n, m, l = model.n, model.m, model.l  # noqa: E741
        self.model = model
        self.n, self.m, self.l = n, m, l
        self.general = servo is not None
        self.servo = servo
        if self.general:
            if servo_level not in general.LEVELS:
                raise ValueError(
                    f"controller.servo_level must be one of {list(general.LEVELS)}; got {servo_level!r}"
                )
            self.servo_level = servo_level
            self.level = general.LEVELS[servo_level]
            self.kernels: Any = general.servo_controller_kernels(model.kernels, servo, n, m, l)
            self.nw = general.num_unknowns(n, m, l, self.level)
            self.nmem = n
            ws, wm = general.workspace_shapes(n, m, l)
            self.niws = n + 3 * l + m
            self.u_offset = n
        else:
            self.servo_level = "closed"
            self.level = 0
            self.kernels = closed.controller_kernels(model.kernels, model.controlled, n, m)
            self.nw = n + m
            self.nmem = n - l
            ws, wm = closed.workspace_shapes(n, m, l)
            self.niws = n + m
            self.u_offset = n - l
        self.nhist = 2 * self.nw + 1
        #: Identifies the compiled controller (form, model, sources) for the kernels that call it.
        self.tag: str = self.kernels.step.py_func.__qualname__
        self.ws_shape: tuple[int] = ws
        self.wm_shape: tuple[int, int, int] = wm
        self.npar = int(np.asarray(model.params).size)
        who = f"{type(model).__name__} controller"
        self._reset = CheckedKernel(f"{who} reset", self.kernels.reset, self._reset_specs())
        self._step = CheckedKernel(f"{who} step", self.kernels.step, self._step_specs())

    @classmethod
    def for_system(cls, model: NatCoordModel, system: Any) -> ControllerBinding:
        """The binding of ``model`` in the servo form ``system`` declares (``system.servo``,
        ``system.servo_level``)."""
        return cls(model, system.servo, system.servo_level)

    # ------------------------------------------------------------------ sizes and allocation
    @property
    def state_size(self) -> int:
        """Length of :meth:`Memory` packed in one row: len(w) + len(w_prev) + 2 · len(q_prev)."""
        return self.nw + self.nhist + 2 * self.nmem

    def memory(self) -> Memory:
        """A zeroed memory of the right sizes."""
        return Memory(np.zeros(self.nw), np.zeros(self.nhist), np.zeros(self.nmem), np.zeros(self.nmem))

    def unpack(self, row: np.ndarray) -> Memory:
        """Views of one packed memory row (:attr:`state_size`,) as a :class:`Memory`."""
        if row.shape != (self.state_size,):
            raise ValueError(f"controller state must have shape ({self.state_size},); got {row.shape}")
        a = self.nw
        b = a + self.nhist
        c = b + self.nmem
        return Memory(row[:a], row[a:b], row[b:c], row[c:])

    def workspace(self) -> Workspace:
        """A zeroed workspace of the sizes the kernels need."""
        ws, wm = np.zeros(self.ws_shape), np.zeros(self.wm_shape)
        return Workspace(ws, wm, np.zeros(self.niws, dtype=np.int64))

    def inputs(self, w: np.ndarray) -> np.ndarray:
        """The inputs u (l,) [N] in a solution ``w``."""
        return w[self.u_offset : self.u_offset + self.l]

    # ------------------------------------------------------------------ checked calls
    def _memory_specs(self) -> list:
        return [
            out("w", self.nw),
            out("w_prev", self.nhist),
            out("q_prev", self.nmem),
            out("y_prev", self.nmem),
        ]

    def _work_specs(self) -> list:
        ws, wm = scratch("ws", *self.ws_shape), scratch("wm", *self.wm_shape)
        return [ws, wm, scratch("iws", self.niws, dtype=I64)]

    def _reset_specs(self) -> list:
        n, l = self.n, self.l  # noqa: E741
        meas = [inp("q", n), inp("qdot", n), inp("desired", 3, l)]
        tail = [inp("params", self.npar), inp("mass_inv", n, n), None, None, None]
        return self._memory_specs() + [None] + meas + tail + self._work_specs()

    def _step_specs(self) -> list:
        n, l = self.n, self.l  # noqa: E741
        mid = [inp("desired", 3, l), inp("q", n), inp("qdot", n), inp("params", self.npar)]
        mid += [inp("mass_inv", n, n), inp("Kp", n, n), inp("Kd", n, n), None, None, None, None, None]
        outs = [out("q_des", n), out("qdot_des", n), out("stats", NUM_STATS)]
        return self._memory_specs() + [None] + mid + outs + self._work_specs()

    def reset(
        self,
        mem: Memory,
        q: np.ndarray,
        qdot: np.ndarray,
        desired: np.ndarray,
        params: np.ndarray,
        mass_inv: np.ndarray,
        h: float,
        tol: float,
        max_iterations: int,
        work: Workspace,
    ) -> int:
        """Start ``mem`` from a measurement q, q̇ (n,) and the desired outputs (3, l) at t_0, made
        consistent with the model's constraints (see :func:`ctc_gym.controller.reset`). Returns
        the projection iterations, or −1 if nothing usable could be built."""
        return int(
            self._reset(*mem, self.level, q, qdot, desired, params, mass_inv, h, tol, max_iterations, *work)
        )

    def control(
        self,
        mem: Memory,
        desired: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
        params: np.ndarray,
        mass_inv: np.ndarray,
        opts: Any,
        q_des: np.ndarray,
        qdot_des: np.ndarray,
        stats: np.ndarray,
        work: Workspace,
        start: bool = False,
    ) -> bool:
        """One control step with the gains and tolerances of ``opts`` (an env's options:
        ``Kp``, ``Kd`` (n, n), ``h`` [s], ``tol_residual``, ``tol_step``, ``max_iterations``):
        with ``start``, ``mem`` first restarts from the measurement (:meth:`reset`, ``stats``
        zeroed), then :meth:`step`. Returns False, with nothing stepped, if the restart found no
        usable memory."""
        if start:
            tols = (opts.h, opts.tol_residual, opts.max_iterations)
            if self.reset(mem, q, qdot, desired, params, mass_inv, *tols, work) < 0:
                return False
            stats[:] = 0.0
        self.step(
            mem,
            desired,
            q,
            qdot,
            params,
            mass_inv,
            opts.Kp,
            opts.Kd,
            opts.h,
            opts.tol_residual,
            opts.tol_step,
            opts.max_iterations,
            False,
            q_des,
            qdot_des,
            stats,
            work,
        )
        return True

    def step(
        self,
        mem: Memory,
        desired: np.ndarray,
        q: np.ndarray,
        qdot: np.ndarray,
        params: np.ndarray,
        mass_inv: np.ndarray,
        Kp: np.ndarray,
        Kd: np.ndarray,
        h: float,
        tol_residual: float,
        tol_step: float,
        max_iterations: int,
        want_cond: bool,
        q_des: np.ndarray,
        qdot_des: np.ndarray,
        stats: np.ndarray,
        work: Workspace,
    ) -> None:
        """One control step in place: ``mem`` advances, the desired state goes to ``q_des``,
        ``qdot_des`` (n,) and the Newton statistics to ``stats`` (``STAT_*`` of
        :mod:`ctc_gym.controller`; ``stats[STAT_CONVERGED] = −1`` if the inputs were not finite)."""
        self._step(
            *mem,
            self.level,
            desired,
            q,
            qdot,
            params,
            mass_inv,
            Kp,
            Kd,
            h,
            tol_residual,
            tol_step,
            max_iterations,
            want_cond,
            q_des,
            qdot_des,
            stats,
            *work,
        )
