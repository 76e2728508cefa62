"""Outer (translational) loop of the quadrotor cascade: conventional, tube and Lyapunov MPC.

Common interface: ``OuterController.step(t, state12, ref) -> (T, q_ref, info)`` with the full
plant state ``[p, v, q, omega]`` (12,), a :class:`Reference` ``ref`` and, out, the total thrust
``T`` (N), the reference attitude ``q_ref = (phi^r, theta^r, psi^r)`` (3,) for the inner loop
and ``info`` (``feasible``, ``status``, ``solve_time``, ``iterations``, ``stability``, ``u``,
``fallback``).  Build one with :func:`make_outer`.

``"nominal"`` / ``"tube"`` (sections 3.3.1-3.3.2) act on the linear model (3.21) discretized
at the outer period, state ``[x, vx, y, vy, z, vz]``, input ``[theta^r, phi^r, u_T]``, mapped to
the plant by the thesis' rule ``T = m (g + K_T u_T)``, ``q^r = (phi^r, theta^r, psi^r)``
(:func:`lossympc.models.quadrotor.linear_input_to_plant`).

Tracking form (3.44), our reading.  The MPC regulates the shifted state ``e = x - x^r(t_k)``
with the unchanged model ``e+ = A e + B u``: the reference enters only through the shift
(3.44 as printed, ``e_{k+1} = A e_k + B u_k - x^r_{k+1}``, is not a model in ``e``; the
reference's own motion ``x^r_{k+1} - A x^r_k`` is left to feedback, which with the thesis'
weights costs a few centimetres on (3.41)).  The state set for ``e`` is ``X`` shrunk by the
reference's bounding box (``reference_bound``), so ``e in X (-) box`` implies ``x in X``.
Regulation is ``x^r = 0``.

* ``"nominal"``: (3.19) by :class:`~lossympc.control.linear_mpc.LinearMPC` with
  ``initial="fixed"``, no terminal cost (3.19a), terminal set ``X_f`` (3.19e) = the maximal
  positively invariant set of the LQR gain in ``X ∩ {K x in U}``
  (:func:`~lossympc.control.design.design_nominal`).
* ``"tube"``: (3.23)-(3.26) with ``initial="tube"``: ``W = B [-w, w]^3`` (the wind bound
  ``w`` in the input channels, ``wind_entry="inputs"``, DESIGN.md) or ``W = B_z [-w, w] /
  (m K_T)`` (``wind_entry="thrust"``: ``w`` a force in N along ``z_B``;
  :func:`tube_disturbance_set`), ``K = dlqr(A, B, Q, R)`` at the outer period
  (the thesis' ``K`` is not hard-coded: at 0.02 s its x/y entries are reproduced, its z
  entries do not follow from the stated parameters), ``Z`` the mRPI set, ``X̄ = X ⊖ Z``,
  ``Ū = U ⊖ K Z``, terminal cost ``P`` and set ``X_f``; applied input (3.24).
* ``"lyapunov"``: :class:`~lossympc.control.lyapunov_mpc.LyapunovMPC` on (3.11).

Offset-free action (``offset_free=True``, linear schemes; Pannocchia and Rawlings 2003, Maeder,
Borrelli and Morari 2009): the model (3.21) is augmented with a constant input-channel
disturbance ``d`` (``Bd = B``: the units of the tube's ``wind_bound``, rad, rad, command; a
horizontal force ``F`` is ``d = (F_x, -F_y) / (m g)``), estimated by
:class:`~lossympc.estimation.disturbance.DisturbanceObserver` with the gain of
:func:`~lossympc.estimation.disturbance.input_disturbance_gain`: the state estimate is the
measured ``[p, v]`` when the S-C packet arrives and the model's prediction when it is lost
(``step(..., received=False)``); each channel of ``dhat`` is a first-order filter with pole
``exp(-period / estimator_time_constant)``, projected on ``|dhat_j| <= disturbance_bound``
(scalar or one per channel; default ``wind_bound``).  Target: ``u_s = -dhat``, ``x_s`` the
reference with zero velocity
(:class:`~lossympc.estimation.disturbance.SteadyStateTarget`); the MPC regulates
``e = xhat - x^r - x_s`` with ``v = u - u_s`` in ``U`` shrunk by the estimate's box, so ``u in
U`` whatever ``dhat``.  The tube's ``W`` becomes ``⊕_{i<=T} A^i B [-ebar, ebar]^3`` with
``ebar = wind_bound + disturbance_bound`` and ``T = sensor_max_loss`` (longest S-C loss run),
and ``X`` is further shrunk by the state error after ``T`` lost steps (docs/decisions.md).
``info`` then also has ``d_hat`` and ``target_saturated``.

Infeasible solves (reported as ``feasible=False``): the linear schemes apply the next input of
the last feasible plan with its feedback, ``u = ubar_j + K (e - xbar_j)``, and once the plan is
used up the saturated ``K e``; Lyapunov MPC applies the auxiliary law (3.43) with ``T`` and the
angles clipped to their limits.  Horizon ``N = 20`` outer periods by default (the thesis gives
none): 0.4 s at ratio 1, long enough for the terminal set to be reachable from the initial
errors of section 3.4, and 8 s at ratio 20.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from lossympc.control.design import DesignError, design_nominal, design_tube, tighten
from lossympc.control.linear_mpc import LinearMPC
from lossympc.control.lyapunov_mpc import LyapunovMPC, Method
from lossympc.estimation.disturbance import (
    DisturbanceModel,
    DisturbanceObserver,
    SteadyStateTarget,
    input_disturbance_gain,
)
from lossympc.models.quadrotor import (
    QuadrotorLimits,
    QuadrotorParams,
    linear_discrete,
    linear_input_to_plant,
)
from lossympc.models.wind import WIND_ENTRIES
from lossympc.sets.polytope import Polytope
from lossympc.sets.zonotope import Zonotope

__all__ = [
    "CircleReference",
    "HoverReference",
    "LinearOuter",
    "LyapunovOuter",
    "OuterController",
    "Reference",
    "ReferenceSample",
    "SCHEMES",
    "make_outer",
    "tube_disturbance_set",
]

Scheme = Literal["nominal", "tube", "lyapunov"]
SCHEMES: tuple[str, ...] = ("nominal", "tube", "lyapunov")
_LIN = [0, 3, 1, 4, 2, 5]  # [p, v] -> [x, vx, y, vy, z, vz]
#: Default time constant (s) of the offset-free disturbance estimate (pole exp(-dt / tau)).
ESTIMATOR_TIME_CONSTANT = 1.0


# ----------------------------------------------------------------------------- references
@dataclass(frozen=True)
class ReferenceSample:
    """Reference position, velocity and acceleration, each ``t.shape + (3,)``."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Reference(Protocol):
    """A trajectory ``t -> (p^r, v^r, a^r)``; ``t`` a float or an array of times."""

    def __call__(self, t: float | np.ndarray) -> ReferenceSample: ...

    def bound(self) -> np.ndarray: ...


@dataclass(frozen=True)
class HoverReference:
    """Constant position ``p`` (regulation, section 3.4.1: the origin)."""

    p: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        shape = np.shape(t) + (3,)
        p = np.broadcast_to(np.asarray(self.p, dtype=float), shape)
        zero = np.zeros(shape)
        return ReferenceSample(p, zero, zero)

    def bound(self) -> np.ndarray:
        """``|x^r|`` bound per linear-state entry ``[x, vx, y, vy, z, vz]``."""
        b = np.zeros(6)
        b[[0, 2, 4]] = np.abs(self.p)
        return b


@dataclass(frozen=True)
class CircleReference:
    """Tracking reference (3.41): ``x = R cos(a t) cos(b t)``, ``y = R cos(a t) sin(b t)``,
    ``z = H cos(a t)`` with ``R = 10 m``, ``H = 20 m``, ``a = pi/60``, ``b = pi/15`` rad/s;
    velocity and acceleration by exact differentiation."""

    radius: float = 10.0
    height: float = 20.0
    a: float = math.pi / 60.0
    b: float = math.pi / 15.0

    def __call__(self, t: float | np.ndarray) -> ReferenceSample:
        t = np.asarray(t, dtype=float)
        a, b, R, H = self.a, self.b, self.radius, self.height
        ca, sa, cb, sb = np.cos(a * t), np.sin(a * t), np.cos(b * t), np.sin(b * t)
        p = np.stack([R * ca * cb, R * ca * sb, H * ca], axis=-1)
        v = np.stack(
            [R * (-a * sa * cb - b * ca * sb), R * (-a * sa * sb + b * ca * cb), -H * a * sa],
            axis=-1,
        )
        k = a * a + b * b
        acc = np.stack(
            [
                R * (-k * ca * cb + 2 * a * b * sa * sb),
                R * (-k * ca * sb - 2 * a * b * sa * cb),
                -H * a * a * ca,
            ],
            axis=-1,
        )
        return ReferenceSample(p, v, acc)

    def bound(self) -> np.ndarray:
        """``|x^r|`` bound per linear-state entry ``[x, vx, y, vy, z, vz]`` (conservative)."""
        R, H, a, b = self.radius, self.height, self.a, self.b
        vxy = R * (a + b)
        return np.array([R, vxy, R, vxy, H, H * a])


# ------------------------------------------------------------------------------ interface
class OuterController(ABC):
    """Outer-loop controller: ``step(t, state12, ref) -> (T, q_ref, info)``.

    ``model`` is the prediction model, ``"linear"`` (3.21) or ``"translational"`` (3.11); in
    the perfect-attitude simulation it is also the plant.  ``period`` is the outer period (s).
    """

    scheme: str
    model: str
    period: float
    psi_ref: float

    @abstractmethod
    def step(
        self, t: float, state12: np.ndarray, ref: Reference, received: bool = True
    ) -> tuple[float, np.ndarray, dict[str, Any]]:
        """One outer update at time ``t`` for the plant state ``state12`` (12,); ``received``
        False: the S-C packet was lost (only controllers with an estimator accept it)."""

    @abstractmethod
    def reset(self) -> None:
        """Forget warm starts and stored plans."""


def _state(state12: np.ndarray) -> np.ndarray:
    x = np.asarray(state12, dtype=float)
    if x.shape != (12,) or not np.all(np.isfinite(x)):
        raise ValueError(f"state12 has shape {x.shape}; pass a finite [p, v, q, omega] 12-vector")
    return x


def _box(lo: np.ndarray, hi: np.ndarray) -> Polytope:
    return Polytope.from_box(lo, hi)


def tube_disturbance_set(
    B: np.ndarray, bound: float, entry: str = "inputs", params: QuadrotorParams | None = None
) -> Zonotope:
    """The tube's disturbance set ``W`` (6-D zonotope) of the linear model (3.22).

    ``B`` (6, 3) is the discrete input matrix of (3.21) (input ``[theta^r, phi^r, u_T]``),
    ``bound`` the wind bound ``T_d bar``.  ``entry="inputs"`` (default): ``W = B [-w, w]^3``,
    the bound in every input channel (rad, rad, thrust command); ``entry="thrust"``:
    ``W = B_z [-w, w] / (m K_T)``, ``T_d`` a force in N along ``z_B`` entering as the thrust
    command deviation (:func:`lossympc.models.wind.linear_wind_matrix`).
    """
    B = np.asarray(B, dtype=float)
    if not (math.isfinite(bound) and bound >= 0):
        raise ValueError(f"bound = {bound!r} must be a finite nonnegative wind bound")
    if entry == "inputs":
        return Zonotope(np.zeros(B.shape[0]), B * float(bound))
    if entry == "thrust":
        p = params or QuadrotorParams()
        return Zonotope(np.zeros(B.shape[0]), B[:, 2:3] * (float(bound) / (p.mass * p.K_T)))
    raise ValueError(
        f"wind_entry = {entry!r}; pass one of {', '.join(repr(e) for e in WIND_ENTRIES)}"
    )


class LinearOuter(OuterController):
    """Conventional (3.19) or tube (3.23) MPC on (3.21) in tracking form; see module docstring.

    ``design`` holds the offline design (:class:`~lossympc.control.design.Design`).
    """

    model = "linear"

    def __init__(
        self,
        scheme: Literal["nominal", "tube"],
        period: float,
        *,
        N: int = 20,
        wind_bound: float = 0.5,
        Q: Any = None,
        R: Any = None,
        reference_bound: np.ndarray | None = None,
        psi_ref: float = 0.0,
        params: QuadrotorParams | None = None,
        limits: QuadrotorLimits | None = None,
        solver: Literal["daqp", "osqp"] = "daqp",
        offset_free: bool = False,
        estimator_time_constant: float = ESTIMATOR_TIME_CONSTANT,
        disturbance_bound: float | np.ndarray | None = None,
        sensor_max_loss: int = 0,
        wind_entry: str = "inputs",
        tube_eps: float = 1e-3,
    ) -> None:
        if scheme not in ("nominal", "tube"):
            raise ValueError(f"scheme = {scheme!r}; LinearOuter runs 'nominal' or 'tube'")
        if not (math.isfinite(period) and period > 0):
            raise ValueError(f"period = {period!r} must be a positive outer period in seconds")
        if wind_entry not in WIND_ENTRIES:
            raise ValueError(
                f"wind_entry = {wind_entry!r}; pass one of "
                f"{', '.join(repr(e) for e in WIND_ENTRIES)}"
            )
        if offset_free and wind_entry != "inputs":
            raise ValueError(
                f"offset_free needs wind_entry = 'inputs' (its estimate lives in the input "
                f"channels); got {wind_entry!r}: set wind.entry = \"inputs\" or offset_free = "
                "false"
            )
        if not (isinstance(tube_eps, (int, float)) and 0 < tube_eps < 1):
            raise ValueError(f"tube_eps = {tube_eps!r} must lie in (0, 1) (relative mRPI accuracy)")
        self.wind_entry, self.tube_eps = wind_entry, float(tube_eps)
        self.scheme, self.period, self.psi_ref = scheme, float(period), float(psi_ref)
        self.params = params or QuadrotorParams()
        self.limits = limits or QuadrotorLimits()
        Q = 10.0 * np.eye(6) if Q is None else np.asarray(Q, dtype=float)
        R = 0.001 * np.eye(3) if R is None else np.asarray(R, dtype=float)
        A, B = linear_discrete(self.period, self.params)
        xlo, xhi = self.limits.linear_state_box()
        if reference_bound is not None:
            rb = np.asarray(reference_bound, dtype=float).reshape(6)
            if np.any(rb < 0) or np.any(rb >= xhi):
                raise ValueError(
                    f"reference_bound = {rb.tolist()} must be nonnegative and inside the state "
                    f"box {xhi.tolist()}"
                )
            xlo, xhi = xlo + rb, xhi - rb
        ulo, uhi = self.limits.linear_input_box(self.params)
        self.U_box = (ulo, uhi)
        self.offset_free = bool(offset_free)
        self.estimator: DisturbanceObserver | None = None
        extra_x: list[Zonotope] = []
        if self.offset_free:
            w_d = _offset_free_checks(
                wind_bound, estimator_time_constant, disturbance_bound, sensor_max_loss, uhi
            )
            model = DisturbanceModel(A, B, np.eye(6), B)  # d: input-channel disturbance
            pole = math.exp(-self.period / float(estimator_time_constant))
            box = (-w_d, w_d.copy())
            self.estimator = DisturbanceObserver(
                model, input_disturbance_gain(model, pole), d_box=box
            )
            # u_s = -dhat (B full column rank); the MPC's v = u - u_s lives in U (-) box
            self.target = SteadyStateTarget(A, B, B, np.eye(6)[[0, 2, 4]], u_box=box)
            self.estimator_pole, self.disturbance_bound = pole, w_d
            self.sensor_max_loss = int(sensor_max_loss)
            ulo, uhi = ulo + w_d, uhi - w_d
            if scheme == "tube" and sensor_max_loss > 0:  # state error after lost steps
                extra_x.append(_loss_error_set(A, B, wind_bound + w_d, sensor_max_loss - 1))
        elif sensor_max_loss:
            raise ValueError(
                "sensor_max_loss > 0 needs offset_free = True: only the offset-free estimator "
                "predicts the state across lost S-C packets"
            )
        X, U = _box(xlo, xhi), _box(ulo, uhi)
        if extra_x:
            X = tighten(X, *(z for z in extra_x))
        if scheme == "nominal":
            d = design_nominal(A, B, X, U, Q, R, N)
            self.mpc = LinearMPC(A, B, Q, R, None, N, X, U, d.X_f, solver=solver)
        else:
            if not (math.isfinite(wind_bound) and wind_bound > 0):
                raise ValueError(
                    f"wind_bound = {wind_bound!r}: tube MPC needs a positive disturbance bound"
                )
            if self.offset_free:  # docs/decisions.md: W of the offset-free tube
                W = _loss_error_set(A, B, wind_bound + self.disturbance_bound,
                                    self.sensor_max_loss)  # fmt: skip
            else:
                W = tube_disturbance_set(B, wind_bound, wind_entry, self.params)
            try:
                d = design_tube(A, B, W, X, U, Q, R, N, eps=self.tube_eps)
            except DesignError as exc:
                if not self.offset_free:
                    raise
                raise DesignError(
                    f"{exc} [offset-free tube: W covers |d - dhat| <= wind_bound + "
                    f"disturbance_bound over {self.sensor_max_loss + 1} step(s); lower "
                    "tube_bound / disturbance_bound or the sensor channel's longest loss T]"
                ) from None
            self.mpc = LinearMPC(
                A, B, Q, R, d.P, N, d.X_bar, d.U_bar, d.X_f,
                initial="tube", S=d.sets["Z"].set, solver=solver,
            )  # fmt: skip
        self.design = d
        self.W = W if scheme == "tube" else None
        self.K = d.K
        self.A, self.B, self.N = A, B, int(N)
        self.reset()

    def reset(self) -> None:
        self.mpc.qp.reset()
        self._plan: Any = None
        self._j = 0
        self._z: np.ndarray | None = None  # estimator prior z_{k|k-1} = [x; d]

    def step(self, t, state12, ref, received: bool = True):
        """One outer update; ``received`` is False when the S-C packet of ``state12`` was lost
        (offset-free only: the estimator then predicts; ``state12`` is not read)."""
        r = ref(float(t))
        xr = np.concatenate([r.p, r.v])[_LIN]
        u_s = np.zeros(3)
        saturated = False
        if self.estimator is None:
            if not received:
                raise ValueError(
                    "a lost S-C packet (received=False) needs offset_free=True: without the "
                    "estimator there is no state to control on"
                )
            e = _state(state12)[_LIN] - xr
        else:
            if self._z is None:  # x_hat_0: the initial state is known, dhat_0 = 0
                self._z = self.estimator.initial(_state(state12)[_LIN])
            y = _state(state12)[_LIN] if received else None
            z = self.estimator.correct(self._z, y)
            x_s, u_s, saturated = self.target(z[6:], np.zeros(3))
            e = z[:6] - xr - x_s
        sol = self.mpc.solve(e)
        fallback = not sol.feasible
        if sol.feasible:
            self._plan, self._j = sol, 0
            u = sol.control(e, self.K if self.scheme == "tube" else None)
        else:
            self._j += 1
            if self._plan is not None and self._j < self.N:
                u = self._plan.ubar[self._j] + self.K @ (e - self._plan.xbar[self._j])
            else:
                u = self.K @ e
            u = np.clip(u, *self.U_box)
        if self.estimator is not None:
            u = u + u_s  # inside U when feasible (v in U (-) box, |u_s| <= box)
            if fallback:
                u = np.clip(u, *self.U_box)
            self._z = self.estimator.predict(z, u)
        T, q = linear_input_to_plant(u, self.psi_ref, self.params)
        info = {
            "feasible": bool(sol.feasible),
            "status": sol.status,
            "solve_time": float(sol.solve_time),
            "iterations": int(sol.iterations),
            "stability": math.nan,
            "u": u,
            "fallback": fallback,
        }
        if self.estimator is not None:
            info["d_hat"] = z[6:].copy()
            info["target_saturated"] = saturated
        return float(T), np.asarray(q, dtype=float), info


def _offset_free_checks(wind_bound, tau, disturbance_bound, max_loss, uhi) -> float:
    """Validate the offset-free options; return the estimate's clip ``w_d``."""
    if not (isinstance(tau, (int, float)) and math.isfinite(tau) and tau > 0):
        raise ValueError(
            f"estimator_time_constant = {tau!r} must be a positive time in seconds"
        )
    if isinstance(max_loss, bool) or int(max_loss) != max_loss or max_loss < 0:
        raise ValueError(f"sensor_max_loss = {max_loss!r} must be a nonnegative integer")
    raw = wind_bound if disturbance_bound is None else disturbance_bound
    w_d = np.array(np.broadcast_to(np.asarray(raw, dtype=float), (3,)))
    if not (np.all(np.isfinite(w_d)) and np.all(w_d > 0)):
        raise ValueError(
            f"disturbance_bound = {raw!r} must be positive (a scalar or one per input channel): "
            "it bounds the disturbance estimate (input units) the target may cancel"
        )
    if np.any(w_d >= uhi):
        raise ValueError(
            f"disturbance_bound = {np.round(w_d, 4).tolist()} leaves no input: the input box "
            f"half-widths are {np.round(uhi, 4).tolist()}; pass a smaller disturbance_bound"
        )
    return w_d


def _loss_error_set(A: np.ndarray, B: np.ndarray, e_bar: Any, T: int) -> Zonotope:
    """``⊕_{i=0}^{T} A^i B [-e_bar, e_bar]`` (``e_bar`` scalar or (3,)) as a zonotope
    (docs/decisions.md)."""
    e_bar = np.broadcast_to(np.asarray(e_bar, dtype=float), (B.shape[1],))
    G, Ai = [], np.eye(A.shape[0])
    for _ in range(T + 1):
        G.append(Ai @ B * e_bar)
        Ai = A @ Ai
    return Zonotope(np.zeros(A.shape[0]), np.hstack(G))


class LyapunovOuter(OuterController):
    """Lyapunov MPC (3.34) in tracking form (3.42)-(3.43); ``mpc`` is the solver object."""

    model = "translational"
    scheme = "lyapunov"

    def __init__(self, period: float, *, N: int = 20, psi_ref: float = 0.0,
                 method: Method = "sqp", **kwargs: Any) -> None:  # fmt: skip
        self.mpc = LyapunovMPC(period, N, psi_ref=psi_ref, method=method, **kwargs)
        self.period, self.psi_ref, self.N = float(period), float(psi_ref), int(N)
        self._nodes = self.period * np.arange(self.N + 1)

    def reset(self) -> None:
        self.mpc.reset()

    def step(self, t, state12, ref, received: bool = True):
        if not received:
            raise ValueError(
                "Lyapunov MPC has no estimator: S-C dropouts (received=False) need a linear "
                "scheme with offset_free=True"
            )
        x = _state(state12)
        p, v = x[:3], x[3:6]
        r = ref(float(t) + self._nodes)
        sol = self.mpc.solve(p, v, r.p, r.v, r.a)
        if sol.feasible:
            T, q, u, stab = sol.thrust, sol.q_ref, sol.u_vir, sol.stability
        else:
            u = self.mpc.auxiliary(p, v, r.p[0], r.v[0], r.a[0])
            T, q = self.mpc.split(u)
            lim, mpar = self.mpc.limits, self.mpc.params
            T = float(np.clip(T, *lim.thrust_box(mpar)))
            q[:2] = np.clip(q[:2], -np.array(lim.angle_ref[:2]), np.array(lim.angle_ref[:2]))
            stab = self.mpc.stability_value(p, v, u, r.p[0], r.v[0], r.a[0])
        info = {
            "feasible": bool(sol.feasible),
            "status": sol.status,
            "solve_time": float(sol.solve_time),
            "iterations": int(sol.iterations),
            "stability": float(stab),
            "u": np.asarray(u, dtype=float),
            "fallback": not sol.feasible,
        }
        return float(T), np.asarray(q, dtype=float), info


def make_outer(
    scheme: Scheme,
    period: float,
    *,
    N: int = 20,
    wind_bound: float = 0.5,
    reference_bound: np.ndarray | None = None,
    psi_ref: float = 0.0,
    params: QuadrotorParams | None = None,
    limits: QuadrotorLimits | None = None,
    **kwargs: Any,
) -> OuterController:
    """Build the outer controller ``scheme`` in ``("nominal", "tube", "lyapunov")``.

    ``kwargs`` go to :class:`LinearOuter` (``Q``, ``R``, ``solver``, ``wind_entry``,
    ``tube_eps``; the last two are dropped for Lyapunov MPC, whose plant model takes the wind
    as the force ``r(q) T_d`` whatever the reading) or
    :class:`~lossympc.control.lyapunov_mpc.LyapunovMPC` (``lam_p``, ``c_p``, ``Q``, ``R_q``,
    ``R_T``, ``method``, ...).  ``wind_bound`` and ``reference_bound`` only affect the linear
    schemes (tube disturbance set; state-set shift of the tracking form).
    """
    if scheme == "lyapunov":
        if kwargs.pop("offset_free", False):
            raise ValueError(
                "offset_free applies to the linear schemes 'nominal' and 'tube'; Lyapunov MPC "
                "has no disturbance estimator (set offset_free = false or change the scheme)"
            )
        for key in ("estimator_time_constant", "disturbance_bound", "sensor_max_loss",
                    "wind_entry", "tube_eps"):
            kwargs.pop(key, None)
        return LyapunovOuter(period, N=N, psi_ref=psi_ref, params=params, limits=limits,
                             **kwargs)  # fmt: skip
    if scheme in ("nominal", "tube"):
        return LinearOuter(
            scheme, period, N=N, wind_bound=wind_bound, reference_bound=reference_bound,
            psi_ref=psi_ref, params=params, limits=limits, **kwargs,
        )  # fmt: skip
    raise ValueError(f"scheme = {scheme!r}; pass one of {', '.join(SCHEMES)}")
