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
            S=tube if initial == "tube" else None,
            solver=solver,  # type: ignore[arg-type]
        )
        # online state, preallocated
        self._xhat = np.zeros(n)
        self._y: np.ndarray | None = None
        self._y_ok = False
        self._u0 = np.zeros(m)
        self._du = np.zeros(m)
        self._dx = np.zeros(n)
        self._cand_u = np.zeros((N, m))
        self._cand_x = np.full((N + 1, n), np.nan)
        self._plan_x = np.full((N + 1, n), np.nan)
        self._xbar_N = np.zeros(n)
        self._xbar = np.full(n, np.nan)
        self._xbar_next = np.zeros(n)
        self._cand_ok = False
        self._p = -1
        # ControlPacket keeps references to float arrays: one packet, refilled each step
        self._packet = ControlPacket(self._u0, self._cand_u, self._xbar_N)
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
        self._cand_ok = False
        self._y_ok = False
        self._p = -1
        self._xbar.fill(np.nan)
        self._plan_x.fill(np.nan)
        self.feasible = False
        self.status = ""
        self.solve_time = 0.0
        self.iterations = 0

    # ----------------------------------------------------------------- online
    @property
    def xhat(self) -> np.ndarray:
        """The estimate ``x̂_k`` the current step uses (a view; copy it to keep it)."""
        return self._xhat

    @property
    def xbar(self) -> np.ndarray:
        """Nominal state of the active plan at the step last acknowledged (a view)."""
        return self._xbar

    def step(self, y: np.ndarray | None) -> ControlPacket | None:
        """Solve the OCP for step ``k``; ``y`` is the received S-C packet or None (lost).

        Returns the C-A packet (the same object every step, refilled), or None when the
        OCP is infeasible or the solver failed.
        """
        xhat = self._xhat
        if self.output_feedback:
            self._y_ok = y is not None
            if y is not None:
                self._y = np.asarray(y, dtype=float)
        elif y is not None:  # state feedback: the packet is the state
            np.copyto(xhat, y)
        sol = self.mpc.solve(xhat)
        self.feasible = sol.feasible
        self.status = sol.status
        self.solve_time = sol.solve_time
        self.iterations = sol.iterations
        if not sol.feasible:
            self._cand_ok = False
            return None
        self._cand_ok = True
        np.copyto(self._cand_u, sol.ubar)
        np.copyto(self._cand_x, sol.xbar)
        np.copyto(self._xbar_N, sol.xbar[self.N])
        np.copyto(self._u0, sol.ubar[0])
        if self.feedback:
            np.subtract(xhat, sol.xbar[0], out=self._dx)
            np.dot(self.K, self._dx, out=self._du)
            self._u0 += self._du
        return self._packet

    def applied(self, u: np.ndarray, source: Source | str) -> None:
        """Acknowledgement of the C-A link: the actuator applied ``u`` from ``source``.

        Updates :attr:`xbar` (the active plan's ``x̄_k``) and advances the estimate to
        ``x̂_{k+1}`` with the applied input ((2.6), or the prediction for state feedback).
        """
        if source == Source.NEW:
            self._cand_x, self._plan_x = self._plan_x, self._cand_x
            self._p = 0
            np.copyto(self._xbar, self._plan_x[0])
        elif source == Source.BUFFER:
            self._p += 1
            np.copyto(self._xbar, self._plan_x[self._p])
        elif source == Source.TERMINAL:
            self._p += 1
            if self._p <= self.N:
                np.copyto(self._xbar, self._plan_x[self._p])
            else:
                np.dot(self.Phi_K, self._xbar, out=self._xbar_next)
                self._xbar, self._xbar_next = self._xbar_next, self._xbar
        else:  # zero input on a loss (Group B) or no packet yet: no plan is applied
            if source == Source.ZERO:
                self._p += 1
            if self._cand_ok:
                np.copyto(self._xbar, self._cand_x[0])
            else:
                self._xbar.fill(np.nan)
        u = np.asarray(u, dtype=float)
        if self.observer is not None:
            nxt = self.observer.step_unchecked(self._xhat, u, self._y if self._y_ok else None)
        else:
            nxt = self.A @ self._xhat + self.B @ u
        np.copyto(self._xhat, nxt)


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
