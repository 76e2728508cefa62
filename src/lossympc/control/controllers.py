"""Online controllers: one object per closed loop, built once from a :class:`Design`.

Every controller does all offline work (condensing the OCP, setting up the QP solver, the
observer) in its constructor; an online step only updates vectors. The protocol, per step
``k`` (the simulator in :mod:`lossympc.sim.linear` drives it):

1. ``packet = ctrl.step(y)`` with the S-C packet of step ``k`` (``None`` when lost). The
   controller solves its OCP on the current estimate ``x̂_k`` and returns the C-A packet
   (:class:`~lossympc.network.buffer.ControlPacket`), or ``None`` when the OCP is
   infeasible or the solver failed (recorded in :attr:`feasible` / :attr:`status`; the
   actuator buffer then carries on with its stored plan). It never raises on that.
2. The actuator (an :class:`~lossympc.network.buffer.ActuatorBuffer` made by
   :meth:`MPCController.make_buffer`) applies ``u_k`` from the packet if the C-A link
   delivered it, else from its buffer (2.25).
3. ``ctrl.applied(u_k, source)``: the C-A link is acknowledged (DESIGN.md), so the
   controller learns the applied input; it updates the nominal state of the active plan
   (:attr:`xbar`) and its estimate ``x̂_{k+1}`` with the *applied* input.

Schemes (:func:`make_controller` picks one from ``design.scheme``):

- ``nominal`` (3.19): ``x̄_0 = x̂``, no tightening, no terminal cost (3.19a); ``u = ū_0``.
- ``tube`` (3.23)-(3.26): ``x - x̄_0 ∈ Z``, ``u = ū_0 + K (x - x̄_0)`` (3.24).
- ``output-feedback-tube`` (Mayne et al. 2006, the thesis' Group B): observer (2.6) on
  every received measurement, tube OCP on ``x̂`` with ``x̂ - x̄_0 ∈ S``,
  ``u = ū_0 + K (x̂ - x̄_0)``; on a C-A loss the actuator applies zero.
- ``dropout-output-feedback`` (2.25)-(2.38): observer (2.6), OCP (2.33)-(2.38) on ``x̂``
  with ``x̂ - x̄_0 ∈ S`` (2.35); the packet holds ``u_0 = ū_0 + K (x̂ - x̄_0)`` (2.23),
  the plan ``ū`` and ``x̄_N``; on a C-A loss the actuator applies the plan, then the
  terminal law (2.25).

State feedback (``nominal``, ``tube``): the sensor sends the state itself. On an S-C loss
the controller predicts ``x̂_k = A x̂_{k-1} + B u_{k-1}`` ((2.6b) with ``C = I``); the
tube guarantee ``x - x̄ ∈ Z`` of (3.23) assumes no S-C loss.

``xbar`` (the nominal state ``x̄_k``) is that of the *active* plan, the last one the
actuator received, at ``j <= k``: ``x̄_{k|j}``, propagated along the plan
(``x̄_{i+1} = A x̄_i + B ū_i``) and with ``Φ_K = A + B K`` beyond ``N`` — the state that
Theorem 3 bounds, ``x̂_k - x̄_k ∈ S``. Where the actuator applies no plan (``zero`` on a
Group B loss, ``none`` before the first packet) it is the current solution ``x̄_{k|k}``
(NaN when that solve failed).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lossympc.control.design import Design
from lossympc.control.linear_mpc import LinearMPC
from lossympc.errors import LossyMPCError
from lossympc.estimation.observer import IntermittentObserver
from lossympc.network.buffer import ActuatorBuffer, ControlPacket, Source

__all__ = [
    "CONTROLLERS",
    "ControllerError",
    "DropoutOutputFeedbackController",
    "MPCController",
    "NominalController",
    "OutputFeedbackTubeController",
    "TubeController",
    "make_controller",
]


class ControllerError(LossyMPCError, ValueError):
    """A design or scenario that no controller can be built from (message says why)."""


class MPCController:
    """Common mechanics of the four schemes (see the module docstring).

    Parameters
    ----------
    design : the offline :class:`~lossympc.control.design.Design`.
    initial : ``"fixed"`` (``x̄_0 = x̂``, (3.19)) or ``"tube"`` (``x̂ - x̄_0 ∈ tube``).
    tube : the set bounding ``x̂ - x̄_0`` (S or Z) for ``initial="tube"``.
    feedback : whether ``u_0 = ū_0 + K (x̂ - x̄_0)`` (2.23)/(3.24) or ``u_0 = ū_0``.
    observer : the observer (2.6) for output feedback, or None for state feedback.
    on_loss : the actuator's behaviour on a C-A loss, ``"plan"`` (2.25) or ``"zero"``.
    terminal_cost : use ``P`` of the design in (2.33) (False: (3.19a)).
    solver : QP solver of :class:`~lossympc.control.linear_mpc.LinearMPC`.
    """

    scheme: str = ""

    def __init__(
        self,
        design: Design,
        Q: np.ndarray,
        R: np.ndarray,
        *,
        initial: str,
        tube: Any,
        feedback: bool,
        observer: IntermittentObserver | None,
        on_loss: str,
        terminal_cost: bool = True,
        solver: str = "daqp",
    ) -> None:
        A = np.asarray(design.A, dtype=float)
        B = np.asarray(design.B, dtype=float)
        K = np.atleast_2d(np.asarray(design.K, dtype=float))
        n, m = B.shape
        N = int(design.N)
        self.design = design
        self.n, self.m, self.N = n, m, N
        self.A, self.B, self.K = A, B, K
        self.Phi_K = A + B @ K
        self.on_loss = on_loss
        self.output_feedback = observer is not None
        self.observer = observer
        self.feedback = bool(feedback)
        tube_mode = initial == "tube"
        # The step's outputs besides the plan, rows [u0 | xbar_N] (and xbar_0 in fixed
        # mode; in tube mode it is z[:n] itself), are an affine map of the minimizer z and
        # of x̂: W z + V x̂ (xbar = Ez z + Et x̂, (2.23)).
        I = np.eye(n)
        Et0 = np.zeros((n, n)) if tube_mode else I
        EtN = np.zeros((n, n)) if tube_mode else np.linalg.matrix_power(A, N)
        Vu = K @ (I - Et0) if self.feedback else np.zeros((m, n))
        V = np.vstack([Vu, EtN] if tube_mode else [Vu, EtN, Et0])
        rows = np.flatnonzero(np.any(V != 0.0, axis=1))
        lo, hi = (int(rows[0]), int(rows[-1]) + 1) if rows.size else (0, 0)
        self.mpc = LinearMPC(
            A,
            B,
            Q,
            R,
            design.P if terminal_cost else None,
            N,
            design.X_bar,
            design.U_bar,
            design.X_f,
            initial=initial,  # type: ignore[arg-type]
            S=tube if tube_mode else None,
            solver=solver,  # type: ignore[arg-type]
            aux=V[lo:hi] if hi > lo else None,  # V x̂ comes out of the QP's own product
        )
        mpc = self.mpc
        nz = mpc.qp.n_z
        nx0 = n if tube_mode else 0
        Ez = mpc.Ez
        Eu0 = np.zeros((m, nz))
        Eu0[:, nx0 : nx0 + m] = np.eye(m)
        Wu = Eu0 - K @ Ez[:n] if self.feedback else Eu0
        W = np.vstack([Wu, Ez[N * n :]] if tube_mode else [Wu, Ez[N * n :], Ez[:n]])
        self._W = np.ascontiguousarray(W)
        self._aux = mpc.aux_value
        self._has_aux = hi > lo
        self._nx0 = nx0
        # on [x̂ | 1] (a view of the estimate below); the solver writes z into the slot
        self._solve_into = mpc.qp.solve_affine_into
        # plan rows x̄_{j+p|j} = Ez_p z + Et_p x̂_j, evaluated only on steps that need one
        self._Ez_rows = [np.ascontiguousarray(Ez[i * n : (i + 1) * n]) for i in range(N + 1)]
        self._Et_rows = (
            None
            if tube_mode
            else [np.ascontiguousarray(mpc.Et[i * n : (i + 1) * n]) for i in range(N + 1)]
        )
        self._Et_x = np.empty(n)  # Et_p x̂_j, by the same BLAS call as Ez_p z
        self._aux_lo = lo  # aux goes to rest[lo:hi] of a solution slot
        self._cand = _Slot(N, n, m, nz, nx0, lo, hi)  # the current solution
        self._plan = _Slot(N, n, m, nz, nx0, lo, hi)  # the active plan (last "new" ack)
        # estimate: v = [x̂ | u | y] (two, alternating), x̂+ = [A1 B -L] v or [A B] v[:n+m]
        ny = 0 if observer is None else observer.C.shape[0]
        # (with a zero column for the constant 1 that follows x̂ in v)
        if observer is None:
            self._M_recv = None
            lost = np.hstack([A, B])
        else:
            recv, lost = observer.stacked()
            self._M_recv = np.ascontiguousarray(np.insert(recv, n, 0.0, axis=1))
        self._M_lost = np.ascontiguousarray(np.insert(lost, n, 0.0, axis=1))
        self._v = [_Estimate(n, m, ny), _Estimate(n, m, ny)]
        self._vi = 0
        self._est = self._v[0]
        self._xhat = self._est.x
        self._pending = False  # state feedback: x̂ = A x̂ + B u not yet formed (lazy)
        self._y_ok = False
        self._xa, self._xb = np.full(n, np.nan), np.full(n, np.nan)
        self._xbar = self._xa
        self._cand_ok = False
        self._p = -1
        self.feasible = False
        self.status = ""
        self.solve_time = 0.0
        self.iterations = 0

    # ------------------------------------------------------------------ setup
    def make_buffer(self) -> ActuatorBuffer:
        """The actuator buffer that matches this controller (horizon, K, on-loss rule)."""
        return ActuatorBuffer.from_system(self.A, self.B, self.K, self.N, self.on_loss)

    def reset(self, xhat0: np.ndarray) -> None:
        """Start an episode from the estimate ``x̂_0`` (cold solver start, no plan)."""
        xhat0 = np.asarray(xhat0, dtype=float)
        if xhat0.shape != (self.n,):
            raise ControllerError(f"x̂0 must have shape ({self.n},); got {xhat0.shape}")
        np.copyto(self._xhat, xhat0)
        self.mpc.qp.reset()
        self._pending = False
        self._cand_ok = False
        self._y_ok = False
        self._p = -1
        self._xa.fill(np.nan)
        self._xbar = self._xa
        self._plan.z = None
        self.feasible = False
        self.status = ""
        self.solve_time = 0.0
        self.iterations = 0

    # ----------------------------------------------------------------- online
    @property
    def xhat(self) -> np.ndarray:
        """The estimate ``x̂_k`` the current step uses (a view; copy it to keep it).

        After :meth:`applied` it is ``x̂_{k+1}``.
        """
        if self._pending:
            self._predict()
        return self._xhat

    @property
    def xbar(self) -> np.ndarray:
        """Nominal state of the active plan at the step last acknowledged (a view)."""
        return self._xbar

    def _swap_estimate(self) -> _Estimate:
        self._vi ^= 1
        nxt = self._v[self._vi]
        self._est = nxt
        self._xhat = nxt.x
        return nxt

    def _predict(self) -> None:
        """State feedback, no new state: x̂ = A x̂ + B u (2.6b with C = I)."""
        cur = self._est
        self._M_lost.dot(cur.xu, out=self._v[self._vi ^ 1].x)
        self._swap_estimate()
        self._pending = False

    def step(self, y: np.ndarray | None) -> ControlPacket | None:
        """Solve the OCP for step ``k``; ``y`` is the received S-C packet or None (lost).

        Returns the C-A packet, or None when the OCP is infeasible or the solver failed.
        The packet's arrays belong to the controller: they hold this solution until the
        step after the actuator acknowledged a newer one (copy them to keep them).
        """
        if self.output_feedback:  # y enters at the next update of the estimate
            if y is None:
                self._y_ok = False
            else:
                self._est.y[...] = y
                self._y_ok = True
        elif y is not None:  # state feedback: the packet is the state
            self._xhat[...] = y
            self._pending = False
        elif self._pending:
            self._predict()
        c = self._cand
        t0 = _perf()
        ok, status, iters = self._solve_into(self._est.x1, c.zbuf)
        self.solve_time = _perf() - t0
        self.status = status
        self.iterations = iters
        if not ok:
            self.feasible = self._cand_ok = False
            return None
        self.feasible = self._cand_ok = True
        c.z = c.zbuf
        self._W.dot(c.zbuf, out=c.rest)
        if self._has_aux:
            c.aux_dst += self._aux
        return c.packet

    def _plan_row(self, p: int) -> None:
        """``x̄`` := the active plan's predicted state ``p`` steps after it was made."""
        out = self._xb if self._xbar is self._xa else self._xa
        plan = self._plan
        if plan.z is None:  # no plan of this process is active (e.g. after a cold re-join,
            out.fill(np.nan)  # the actuator still plays an older process' plan): x̄ unknown
        else:
            self._Ez_rows[p].dot(plan.z, out=out)
            if self._Et_rows is not None:
                self._Et_rows[p].dot(plan.theta, out=self._Et_x)
                out += self._Et_x
        self._xbar = out

    def applied(self, u: np.ndarray, source: Source | str) -> None:
        """Acknowledgement of the C-A link: the actuator applied ``u`` from ``source``.

        Updates :attr:`xbar` (the active plan's ``x̄_k``) and advances the estimate to
        ``x̂_{k+1}`` with the applied input ((2.6), or the prediction for state feedback).
        """
        kind = _KIND.get(source)
        if kind is None:
            raise ControllerError(
                f"source must be one of {', '.join(s.value for s in Source)}; got {source!r}"
            )
        if kind == 0:  # new: the candidate becomes the active plan
            c = self._cand
            self._cand, self._plan = self._plan, c
            if self._Et_rows is not None:
                c.theta[...] = self._xhat
            self._p = 0
            self._xbar = c.x0
        elif kind == 1:  # buffer
            self._p += 1
            self._plan_row(self._p)
        elif kind == 2:  # terminal law
            self._p += 1
            if self._p <= self.N:
                self._plan_row(self._p)
            else:
                out = self._xb if self._xbar is self._xa else self._xa
                self.Phi_K.dot(self._xbar, out=out)
                self._xbar = out
        else:  # zero input on a loss (Group B) or no packet yet: no plan is applied
            if kind == 3:
                self._p += 1
            out = self._xb if self._xbar is self._xa else self._xa
            if self._cand_ok:
                out[...] = self._cand.x0
            else:
                out.fill(np.nan)
            self._xbar = out
        est = self._est
        est.u[...] = u
        if self._M_recv is None:
            self._pending = True
            return
        self._vi ^= 1
        nxt = self._v[self._vi]
        if self._y_ok:
            self._M_recv.dot(est.full, out=nxt.x)
        else:
            self._M_lost.dot(est.xu, out=nxt.x)
        self._est = nxt
        self._xhat = nxt.x


_perf = time.perf_counter

#: ``applied``'s branch per source (plain strings work too: Source is a StrEnum).
_KIND = {Source.NEW: 0, Source.BUFFER: 1, Source.TERMINAL: 2, Source.ZERO: 3, Source.NONE: 4}


class _Slot:
    """Storage of one solution: ``post = [z (nz) | u0 (m) | xbar_N (n)]``, and
    ``xbar_0 (n)`` after them in fixed mode (in tube mode ``z = [xbar_0 | ubar]``, so it
    is ``z[:n]``). The solver writes the minimizer into ``zbuf = post[:nz]``; the packet's
    arrays are views of ``post`` (``data = [ubar | u0 | xbar_N]``, contiguous in both
    modes). ``z`` is ``zbuf`` once a solve succeeded into it, None otherwise; ``theta``
    (fixed mode) is the estimate the plan was made from."""

    __slots__ = ("post", "zbuf", "ubar", "rest", "aux_dst", "x0", "packet", "z", "theta")

    def __init__(self, N: int, n: int, m: int, nz: int, nx0: int, lo: int, hi: int) -> None:
        k = N * m
        self.post = np.zeros(nz + m + n + (0 if nx0 else n))
        self.zbuf = self.post[:nz]
        self.rest = self.post[nz:]
        self.aux_dst = self.rest[lo:hi]
        self.ubar = self.post[nx0 : nx0 + k]
        self.x0 = self.post[:n] if nx0 else self.post[nz + m + n :]
        self.packet = ControlPacket(
            self.post[nz : nz + m],
            self.ubar.reshape(N, m),
            self.post[nz + m : nz + m + n],
            data=self.post[nx0 : nz + m + n],
        )
        self.z: np.ndarray | None = None
        self.theta = np.zeros(n)


class _Estimate:
    """``full = [x̂ (n) | 1 | u (m) | y (ny)]`` with views ``x``, ``x1 = [x̂ | 1]``, ``u``,
    ``y``, ``xu = [x̂ | 1 | u]``."""

    __slots__ = ("full", "x", "x1", "u", "y", "xu")

    def __init__(self, n: int, m: int, ny: int) -> None:
        self.full = np.zeros(n + 1 + m + ny)
        self.full[n] = 1.0
        self.x = self.full[:n]
        self.x1 = self.full[: n + 1]
        self.u = self.full[n + 1 : n + 1 + m]
        self.y = self.full[n + 1 + m :]
        self.xu = self.full[: n + 1 + m]


class NominalController(MPCController):
    """Conventional MPC (3.19) on the state (estimate): ``x̄_0 = x̂``, ``u = ū_0``."""

    scheme = "nominal"

    def __init__(self, design: Design, Q: np.ndarray, R: np.ndarray, **kw: Any) -> None:
        super().__init__(
            design,
            Q,
            R,
            initial="fixed",
            tube=None,
            feedback=False,
            observer=None,
            on_loss="plan",
            terminal_cost=False,
            **kw,
        )


class TubeController(MPCController):
    """Tube MPC (3.23)-(3.26), state feedback: ``x - x̄_0 ∈ Z``, ``u = ū_0 + K(x - x̄_0)``."""

    scheme = "tube"

    def __init__(self, design: Design, Q: np.ndarray, R: np.ndarray, **kw: Any) -> None:
        from lossympc.sets.zonotope import Zonotope

        if isinstance(_tube(design, "Z"), Zonotope):
            raise ControllerError(
                "this design's Z is a zonotope (design_tube(z_form='zonotope')): use"
                " make_controller or lossympc.control.tube_zonotope.ZonotopeTubeController"
            )
        super().__init__(
            design,
            Q,
            R,
            initial="tube",
            tube=_tube(design, "Z"),
            feedback=True,
            observer=None,
            on_loss="plan",
            **kw,
        )


class OutputFeedbackTubeController(MPCController):
    """Group B (Mayne et al. 2006): observer (2.6), ``x̂ - x̄_0 ∈ S``, zero input on C-A loss."""

    scheme = "output-feedback-tube"

    def __init__(self, design: Design, Q: np.ndarray, R: np.ndarray, **kw: Any) -> None:
        super().__init__(
            design,
            Q,
            R,
            initial="tube",
            tube=_tube(design, "S"),
            feedback=True,
            observer=_observer(design),
            on_loss="zero",
            **kw,
        )


class DropoutOutputFeedbackController(MPCController):
    """The thesis' scheme (2.25)-(2.38): observer (2.6), OCP (2.33)-(2.38), plan buffer."""

    scheme = "dropout-output-feedback"

    def __init__(self, design: Design, Q: np.ndarray, R: np.ndarray, **kw: Any) -> None:
        super().__init__(
            design,
            Q,
            R,
            initial="tube",
            tube=_tube(design, "S"),
            feedback=True,
            observer=_observer(design),
            on_loss="plan",
            **kw,
        )


CONTROLLERS: dict[str, type[MPCController]] = {
    c.scheme: c
    for c in (
        NominalController,
        TubeController,
        OutputFeedbackTubeController,
        DropoutOutputFeedbackController,
    )
}


def _tube(design: Design, key: str) -> Any:
    if key not in design.sets:
        raise ControllerError(
            f"scheme '{design.scheme}' needs the set {key} in the design, which has "
            f"{', '.join(design.sets) or 'no sets'}; rebuild it with design_from_scenario"
        )
    return design.sets[key].set


def _observer(design: Design) -> IntermittentObserver:
    if design.L is None or design.C is None:
        raise ControllerError(
            f"scheme '{design.scheme}' is output feedback and needs the design's C and L"
        )
    return IntermittentObserver(design.A, design.B, design.C, design.L)


def make_controller(design: Design, scenario: Any, **kw: Any) -> MPCController:
    """The controller of ``design.scheme`` with the scenario's weights ``Q``, ``R``
    (a :class:`~lossympc.control.tube_zonotope.ZonotopeTubeController` for a tube design
    whose Z is a zonotope).

    ``kw`` (e.g. ``solver="osqp"``) is passed to the controller.
    """
    from lossympc.sets.zonotope import Zonotope

    cls: Any = CONTROLLERS.get(design.scheme)
    if cls is TubeController and isinstance(_tube(design, "Z"), Zonotope):
        from lossympc.control.tube_zonotope import ZonotopeTubeController

        cls = ZonotopeTubeController  # x - x̄_0 ∈ Z lifted onto Z's generators
    if cls is None:
        raise ControllerError(
            f"no controller for scheme '{design.scheme}'; valid: {', '.join(CONTROLLERS)}"
        )
    return cls(design, np.asarray(scenario.Q, float), np.asarray(scenario.R, float), **kw)
