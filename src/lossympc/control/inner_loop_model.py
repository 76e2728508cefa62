"""Linear model of the translational dynamics seen through the closed sliding-mode attitude
loop, for the offset-free estimator's prediction across lost S-C packets (issue 14).

The outer MPC's own model (3.21) takes the attitude equal to its reference at once.  On the
nonlinear plant the attitude follows ``q^r`` through the inner loop of
:class:`~lossympc.control.attitude.SlidingModeAttitude` (poles ``lambda_q``, ``c_q``) fed by
:class:`~lossympc.control.attitude.AttitudeReference`; an estimator that predicts the state
over lost packets with (3.21) then believes a commanded tilt acted immediately, and its
prediction is off by the loop's lag (docs/decisions.md, "Steady wind on the sliding-mode
plant", for what this does and does not fix).  This module gives the estimator the inner
loop, linearised at hover:

* per tilt axis the sliding-mode law enforces, with the torque held over each inner step
  ``h`` (zero-order hold, as the simulator applies it), ``q'' = -(lambda + c) (q' - r') -
  lambda c (q - r)`` evaluated at the step's start, ``r(t)`` the reference of
  ``reference_mode`` (``"ramp"``: from the previous command to the new one over the outer
  period; ``"hold"``: the new command; ``"extrapolate"``: the new command plus the ramp's
  rate);
* ``x'' = g (theta + d_theta)``, ``y'' = -g (phi + d_phi)``, ``z'' = K_T (u_T + d_T)``, integrated
  exactly over each inner step (``q`` is a quadratic in time there); the disturbance ``d`` is in
  the input units of (3.21), so ``Bd`` here and ``B`` of (3.21) agree on ``[p, v]``.

State (12,): ``[x, vx, y, vy, z, vz, theta, theta', phi, phi', theta^r_prev, phi^r_prev]``
(the first six in the order of (3.21); the last two are the previous outer command, which the
ramp starts from), input ``u = [theta^r, phi^r, u_T]`` (3,), disturbance ``d`` (3,).  Angles
in rad, rates in rad/s, SI units otherwise.  Yaw is held at its reference and not modelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from lossympc.models.quadrotor import QuadrotorParams, euler_rate_matrix

__all__ = ["InnerLoopModel", "LAG_STATE_SIZE", "lagged_outer_model", "lag_measurement"]

#: Size of the lagged model's state (see the module docstring).
LAG_STATE_SIZE = 12
_ATT = [6, 7, 8, 9]  # theta, theta', phi, phi'
_PREV = [10, 11]


@dataclass(frozen=True)
class InnerLoopModel:
    """The inner loop the outer estimator assumes: sliding-mode gains ``lam`` and ``c`` (1/s,
    roll and pitch; scalars), its period ``inner_dt`` (s) and the attitude reference's
    ``reference_mode`` (``"ramp"``, ``"hold"`` or ``"extrapolate"``); defaults are those of
    :class:`~lossympc.control.attitude.SlidingModeAttitude` and
    :func:`lossympc.sim.quadrotor.simulate`."""

    lam: float = 20.0
    c: float = 40.0
    inner_dt: float = 0.02
    reference_mode: Literal["ramp", "hold", "extrapolate"] = "ramp"

    def __post_init__(self) -> None:
        for name in ("lam", "c", "inner_dt"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"InnerLoopModel.{name} = {v!r} must be a positive number")
        if self.reference_mode not in ("ramp", "hold", "extrapolate"):
            raise ValueError(
                f"InnerLoopModel.reference_mode = {self.reference_mode!r}; pass 'ramp', "
                "'hold' or 'extrapolate' (the simulator's attitude reference mode)"
            )


def _propagate(z: np.ndarray, u: np.ndarray, d: np.ndarray, ratio: int, h: float,
               inner: InnerLoopModel, p: QuadrotorParams) -> np.ndarray:  # fmt: skip
    """One outer period of the linear cascade (module docstring); linear in (z, u, d)."""
    z = np.array(z, dtype=float)
    g, lam, c = p.g, inner.lam, inner.c
    period = ratio * h
    for j in range(ratio):
        for k, (ax, iq, ui, s) in enumerate(((0, 6, 0, 1.0), (2, 8, 1, -1.0))):
            q, dq, prev, cmd = z[iq], z[iq + 1], z[_PREV[k]], u[ui]
            rate = (cmd - prev) / period
            if inner.reference_mode == "ramp":
                r, dr = prev + rate * j * h, rate
            elif inner.reference_mode == "hold":
                r, dr = cmd, 0.0
            else:
                r, dr = cmd + rate * j * h, rate
            a = -(lam + c) * (dq - dr) - lam * c * (q - r)
            th = q * h + dq * h**2 / 2 + a * h**3 / 6  # integral of q over the step
            th2 = q * h**2 / 2 + dq * h**3 / 6 + a * h**4 / 24  # double integral
            x, v = z[ax], z[ax + 1]
            z[ax] = x + v * h + s * g * (th2 + d[ui] * h**2 / 2)
            z[ax + 1] = v + s * g * (th + d[ui] * h)
            z[iq], z[iq + 1] = q + dq * h + a * h**2 / 2, dq + a * h
        acc = p.K_T * (u[2] + d[2])
        z[4], z[5] = z[4] + z[5] * h + acc * h**2 / 2, z[5] + acc * h
    z[_PREV] = u[:2]
    return z


def lagged_outer_model(
    period: float, inner: InnerLoopModel | None = None, params: QuadrotorParams | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A (12, 12), B (12, 3), Bd (12, 3))`` with ``z+ = A z + B u + Bd d`` over one outer
    ``period`` (s, a whole multiple of ``inner.inner_dt``); state, input and disturbance of the
    module docstring.  Raises ValueError when ``period`` is not such a multiple."""
    inner = inner or InnerLoopModel()
    params = params or QuadrotorParams()
    ratio = round(period / inner.inner_dt)
    if ratio < 1 or abs(ratio * inner.inner_dt - period) > 1e-9:
        raise ValueError(
            f"outer period {period!r} s is not a whole multiple of the inner period "
            f"{inner.inner_dt!r} s; build the outer loop with period = ratio * inner_dt"
        )
    n = LAG_STATE_SIZE
    zero3 = np.zeros(3)
    A = np.column_stack([_propagate(e, zero3, zero3, ratio, inner.inner_dt, inner, params)
                         for e in np.eye(n)])  # fmt: skip
    B = np.column_stack([_propagate(np.zeros(n), e, zero3, ratio, inner.inner_dt, inner, params)
                         for e in np.eye(3)])  # fmt: skip
    Bd = np.column_stack([_propagate(np.zeros(n), zero3, e, ratio, inner.inner_dt, inner, params)
                          for e in np.eye(3)])  # fmt: skip
    return A, B, Bd


def lag_measurement(state12: np.ndarray, prev_command: np.ndarray) -> np.ndarray:
    """The lagged model's state (12,) from the plant state ``[p, v, q, omega]`` (12,) and the
    previous outer command ``[theta^r, phi^r]`` (2,): Euler rates from the body rates by
    ``q' = W(q)^{-1} omega`` (3.6)."""
    x = np.asarray(state12, dtype=float)
    dq = euler_rate_matrix(x[6:9]) @ x[9:12]
    out = np.empty(LAG_STATE_SIZE)
    out[:6] = x[[0, 3, 1, 4, 2, 5]]
    out[_ATT] = (x[7], dq[1], x[6], dq[0])
    out[_PREV] = np.asarray(prev_command, dtype=float).reshape(2)
    return out
