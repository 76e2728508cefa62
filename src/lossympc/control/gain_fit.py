"""Which LQR problem reproduces a quoted gain: the tube gain of thesis section 3.4.1.

The outer loop's linear model (3.21) is three decoupled double integrators ``[p, v]`` with
input gains ``g`` (x: θʳ, y: −φʳ) and ``K_T = 1/m`` (z: ``u_T``).  Section 3.4.1 quotes the
tube gain ``K`` (u = K x, the thesis' and lossympc's sign convention) and says it is the LQR
gain for ``Q = 10 I``, ``R = 0.001 I`` at 0.02 s.  :func:`tube_gain_analysis` computes dlqr's
``K`` for that problem and, for the z axis whose quoted entries do not follow from it, which
input gain ``b_z`` and weight ``R_z`` would reproduce them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from lossympc.models.lti import dlqr
from lossympc.models.quadrotor import QuadrotorParams, linear_discrete

__all__ = ["axis_lqr_gain", "fit_axis_problem", "tube_gain_analysis"]


def axis_lqr_gain(b: float, r: float, dt: float = 0.02, q: float = 10.0) -> np.ndarray:
    """dlqr gain ``(k_p, k_v)`` of one axis ``[p, v]``, ``p' = v``, ``v' = b u`` (ZOH over
    ``dt`` s), with ``Q = q I`` (2×2) and ``R = r``; u = K x (negative entries stabilize).

    Parameters
    ----------
    b : float
        Input gain (acceleration per unit input, > 0).
    r : float
        Input weight (> 0).
    dt : float
        Sampling period in s.
    q : float
        State weight (both states).

    Returns
    -------
    numpy.ndarray
        Shape (2,): the gain on position and on velocity.
    """
    if not (b > 0 and r > 0 and dt > 0 and q > 0):
        raise ValueError(f"b = {b!r}, r = {r!r}, dt = {dt!r}, q = {q!r} must all be positive")
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = b * np.array([[dt * dt / 2], [dt]])
    return dlqr(A, B, q * np.eye(2), np.array([[r]]))[0][0]


def fit_axis_problem(target: Sequence[float], dt: float = 0.02, q: float = 10.0,
                     b0: float = 1.0, r0: float = 1e-3) -> tuple[float, float]:  # fmt: skip
    """The ``(b, r)`` whose :func:`axis_lqr_gain` equals ``target`` = ``(k_p, k_v)`` (least
    squares over ``log b``, ``log r`` from ``(b0, r0)``); the gain's ratio fixes ``r / b²``,
    its size ``b``."""
    from scipy.optimize import least_squares

    tgt = np.asarray(target, dtype=float).reshape(2)
    fit = least_squares(lambda z: axis_lqr_gain(math.exp(z[0]), math.exp(z[1]), dt, q) - tgt,
                        [math.log(b0), math.log(r0)], xtol=1e-14, ftol=1e-14)  # fmt: skip
    return math.exp(fit.x[0]), math.exp(fit.x[1])


def tube_gain_analysis(
    quoted: Sequence[float], dt: float = 0.02, q: float = 10.0, r: float = 1e-3,
    params: QuadrotorParams | None = None,
) -> dict[str, Any]:  # fmt: skip
    """dlqr's tube gain beside a quoted one, and what reproduces the quoted z entries.

    Parameters
    ----------
    quoted : sequence of 6 floats
        The nonzero entries ``(K_x,x, K_x,vx, K_y,y, K_y,vy, K_z,z, K_z,vz)`` of a quoted gain
        (section 3.4.1's, u = K x).
    dt, q, r : float
        Period (s) and weights of the LQR problem ``Q = q I`` (6×6), ``R = r I`` (3×3).
    params : QuadrotorParams, optional
        The vehicle (default Table 3.1's).

    Returns
    -------
    dict
        ``K`` (3×6 list, dlqr), ``ours`` (its six entries in ``quoted``'s order), ``thesis``
        (``quoted``), and for the z axis ``z_fit`` (the ``(b_z, R_z)`` of
        :func:`fit_axis_problem` and its gain), ``z_at_KT`` (``b_z = K_T``, the ``R_z`` that
        matches the position entry) and ``z_at_R`` (``R_z = r``, the closest ``b_z``).
    """
    from scipy.optimize import brentq, least_squares

    params = params or QuadrotorParams()
    quoted = [float(v) for v in quoted]
    if len(quoted) != 6:
        raise ValueError(f"quoted has {len(quoted)} entries; pass the 6 nonzero entries of K")
    A, B = linear_discrete(dt, params)
    K = dlqr(A, B, q * np.eye(6), r * np.eye(3))[0]
    ours = [K[0, 0], K[0, 1], K[1, 2], K[1, 3], K[2, 4], K[2, 5]]
    target = np.array(quoted[4:])
    b_fit, r_fit = fit_axis_problem(target, dt, q, r0=r)
    b_t = params.K_T
    r_pos = math.exp(brentq(lambda lr: axis_lqr_gain(b_t, math.exp(lr), dt, q)[0] - target[0],
                            -10, 10))  # fmt: skip
    b_r = least_squares(lambda z: axis_lqr_gain(math.exp(z[0]), r, dt, q) - target,
                        [math.log(30.0)])  # fmt: skip
    b_r = math.exp(b_r.x[0])
    return {
        "K": K.tolist(),
        "ours": [float(v) for v in ours],
        "thesis": quoted,
        "z_fit": {"b_z": b_fit, "R_z": r_fit, "gain": axis_lqr_gain(b_fit, r_fit, dt, q).tolist()},
        "z_at_KT": {"b_z": b_t, "R_z": r_pos, "gain": axis_lqr_gain(b_t, r_pos, dt, q).tolist()},
        "z_at_R": {"b_z": b_r, "R_z": r, "gain": axis_lqr_gain(b_r, r, dt, q).tolist()},
        "K_T": float(params.K_T),
    }
