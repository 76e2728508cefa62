"""Dual-loop quadrotor simulation, thesis sections 3.4.1-3.4.3.

Timing.  The inner period is ``inner_dt`` (0.02 s); the outer controller runs every ``ratio``
inner steps (outer period ``ratio * inner_dt``, the period its linear models are discretized
at); the inner loop runs at every inner step; the plant is integrated over each inner step
by RK4 with the inputs held.  Step ``k`` records the state at ``t_k = k inner_dt`` and the
inputs applied on ``[t_k, t_{k+1})``.

Attitude (``attitude``):

``"smc"``
    The cascade of 3.4.2-3.4.3: the nonlinear rigid body (3.9)-(3.10) (exact Euler-rate
    kinematics), thrust ``T`` from the outer loop and torque from
    :class:`~lossympc.control.attitude.SlidingModeAttitude` tracking the outer loop's ``q^r``
    (rates by finite differences across outer updates,
    :class:`~lossympc.control.attitude.AttitudeReference`).  Wind: force ``r(q) T_d(t)``
    along the body ``z`` axis and body torque ``tau_d(t)`` (:class:`WindGust`).
``"perfect"``
    Section 3.4.1: the attitude equals its reference instantly and the outer controller's
    own model is the plant: the linear model (3.21)/(3.22) for ``"nominal"``/``"tube"``,
    ``x+ = A x + B (u + d(t_k))`` at the inner period with the wind's input-channel
    disturbance ``d`` (the disturbance enters through ``B``, DESIGN.md), or the translational
    model (3.11) with the wind force ``r(q^r) T_d(t)`` for ``"lyapunov"``.

Results: an :class:`xarray.Dataset` with dims ``k`` (inner step) and ``axis`` (``x, y, z``;
for angles roll, pitch, yaw are the rotations about ``x, y, z``): ``t``, ``p``, ``v``,
``euler``, ``euler_ref``, ``omega``, ``thrust``, ``torque``, ``p_ref``, ``v_ref``,
``feasible`` and ``solve_time`` (of the last outer solve), ``stability`` (Lyapunov MPC's
(3.34e) value at the last outer solve, NaN otherwise), ``outer_update`` (True where the
outer loop ran), ``received`` (the S-C packet of the current outer period arrived; all True
without ``sensor``) and ``d_hat`` (the offset-free disturbance estimate, NaN without it).
A run stops early, and the remaining steps are NaN, if the state leaves
``|p| <= 1e3``, becomes non-finite or, in ``"smc"`` mode with exact kinematics, reaches
``|theta| = pi/2`` (the Euler-angle singularity of (3.6)); its
``attrs["diverged_time"]`` is then the time, else NaN.
"""

from __future__ import annotations

import math
import time
from typing import Any, Literal

import numpy as np

from lossympc._xarray import xr
from lossympc.control.attitude import AttitudeReference, RefMode, SlidingModeAttitude
from lossympc.control.quadrotor_outer import (
    CircleReference,
    HoverReference,
    OuterController,
    Reference,
    make_outer,
)
from lossympc.models import quadrotor as quad
from lossympc.models.quadrotor import QuadrotorParams
from lossympc.models.wind import WindGust, steady_force_input

__all__ = [
    "INNER_DT",
    "regulation_setup",
    "run_regulation",
    "run_tracking",
    "simulate",
    "summarize",
    "tracking_setup",
]

INNER_DT = 0.02  # s, section 3.4.1
AttitudeMode = Literal["smc", "perfect"]
_AXES = ["x", "y", "z"]
_DIVERGE_POS = 1e3


def _wind_functions(wind: WindGust):
    """Fast scalar ``(T_d(t), tau_d(t))`` closures (3.17)-(3.18) for the RK4 stages."""
    static = wind.static.tolist()
    waves = [
        list(zip(wind.amplitudes[i].tolist(), wind.frequencies[i].tolist(),
                 wind.phases[i].tolist(), strict=True))
        for i in range(len(static))
    ]  # fmt: skip
    m1 = wind.M1[0].tolist()
    m2 = wind.M2.tolist()
    ml = wind.M_lin.tolist()

    def speed(t: float) -> list[float]:
        return [
            s + sum(a * math.sin(w * t + al) for a, w, al in wv)
            for s, wv in zip(static, waves, strict=True)
        ]

    def thrust(t: float) -> float:
        return sum(c * s for c, s in zip(m1, speed(t), strict=True))

    def torque(t: float) -> tuple[float, float, float]:
        sp = speed(t)
        return tuple(sum(c * s for c, s in zip(row, sp, strict=True)) for row in m2)

    def input_dist(t: float) -> np.ndarray:
        sp = speed(t)
        return np.array([sum(c * s for c, s in zip(row, sp, strict=True)) for row in ml])

    return thrust, torque, input_dist


def _force_fn(thrust_d):
    """Inertial force ``r(q) T_d(t)`` as a ``(t, x) -> (3,)`` plant disturbance."""

    def force(t: float, x: np.ndarray) -> tuple[float, float, float]:
        Td = thrust_d(t)
        phi, theta, psi = float(x[6]), float(x[7]), float(x[8])
        cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
        cp, sp = math.cos(psi), math.sin(psi)
        return ((cf * st * cp + sf * sp) * Td, (cf * st * sp - sf * cp) * Td, cf * ct * Td)

    return force


def _plus_force(force_fn, F: np.ndarray):
    Fx, Fy, Fz = (float(v) for v in F)

    def force(t: float, x: np.ndarray) -> tuple[float, float, float]:
        a, b, c = force_fn(t, x)
        return (a + Fx, b + Fy, c + Fz)

    return force


def _plus_input(input_d, d_lin: np.ndarray):
    return lambda t: input_d(t) + d_lin


def simulate(
    outer: OuterController,
    ref: Reference,
    *,
    duration: float,
    ratio: int = 1,
    p0: np.ndarray = (0.0, 0.0, 0.0),
    v0: np.ndarray = (0.0, 0.0, 0.0),
    wind: WindGust | None = None,
    attitude: AttitudeMode = "smc",
    inner: SlidingModeAttitude | None = None,
    reference_mode: RefMode = "ramp",
    inner_dt: float = INNER_DT,
    kinematics: quad.Kinematics = "exact",
    params: QuadrotorParams | None = None,
    attrs: dict[str, Any] | None = None,
    wind_force: np.ndarray | None = None,
    sensor: np.ndarray | None = None,
) -> xr.Dataset:
    """Closed-loop run of ``outer`` (built for the period ``ratio * inner_dt``) on ``ref``.

    ``wind_force``: a steady wind force (3,) N, world frame, added to the gusts' force (on the
    linear plant of ``attitude = "perfect"``: its input-channel equivalent
    :func:`lossympc.models.wind.steady_force_input`).  ``sensor``: the S-C reception pattern,
    one bool per outer update (True: the outer loop gets ``[p, v]``; False: its estimator
    predicts; needs an offset-free outer controller), e.g. ``Bounded(2, 3).sample(n, rng)``.

    ``p0``, ``v0``: initial position and velocity (level attitude, zero rates). ``wind``:
    a :class:`WindGust` (None: no wind). ``inner``: the attitude controller (default gains;
    ``"smc"`` mode only).  ``kinematics``: the plant's Euler-rate map, ``"exact"`` (inverse of
    (3.6)) or ``"small_angle"`` ((3.8)/(3.10), ``q' = omega``, no singularity; the default
    inner loop then uses ``frame="body"``).  Returns the Dataset of the module docstring.
    """
    params = params or QuadrotorParams()
    if isinstance(ratio, bool) or int(ratio) != ratio or ratio < 1:
        raise ValueError(f"ratio = {ratio!r} must be a positive integer (outer/inner periods)")
    ratio = int(ratio)
    if not (math.isfinite(inner_dt) and inner_dt > 0):
        raise ValueError(f"inner_dt = {inner_dt!r} must be a positive period in seconds")
    if abs(outer.period - ratio * inner_dt) > 1e-9:
        raise ValueError(
            f"the outer controller runs at {outer.period} s but ratio * inner_dt = "
            f"{ratio * inner_dt} s; build it with period = ratio * inner_dt"
        )
    if attitude not in ("smc", "perfect"):
        raise ValueError(f"attitude = {attitude!r}; pass 'smc' or 'perfect'")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration = {duration!r} must be a positive time in seconds")
    K = int(round(duration / inner_dt))
    if kinematics not in ("exact", "small_angle"):
        raise ValueError(f"kinematics = {kinematics!r}; pass 'exact' or 'small_angle'")
    if inner is None:
        frame = "euler" if kinematics == "exact" else "body"
        inner = SlidingModeAttitude(frame=frame, params=params)
    wind = wind or WindGust.zero()
    thrust_d, torque_d, input_d = _wind_functions(wind)
    force_fn = _force_fn(thrust_d)
    n_outer = -(-K // ratio)
    if sensor is not None:
        sensor = np.asarray(sensor, dtype=bool).reshape(-1)
        if sensor.size < n_outer:
            raise ValueError(
                f"sensor has {sensor.size} entries but the run has {n_outer} outer updates; "
                "pass one reception flag per outer update"
            )
    if wind_force is not None:
        F = np.asarray(wind_force, dtype=float).reshape(3)
        if not np.all(np.isfinite(F)):
            raise ValueError(f"wind_force = {wind_force!r} must be a finite 3-vector (N)")
        if np.any(F != 0):
            force_fn = _plus_force(force_fn, F)
            d_lin = steady_force_input(F, params)
            input_d = _plus_input(input_d, d_lin)
    torque_fn = lambda t, x: torque_d(t)  # noqa: E731
    linear_plant = attitude == "perfect" and outer.model == "linear"
    if linear_plant:
        A_in, B_in = quad.linear_discrete(inner_dt, params)

    x = np.zeros(12)
    x[:3], x[3:6] = np.asarray(p0, dtype=float), np.asarray(v0, dtype=float)
    xl = x[[0, 3, 1, 4, 2, 5]].copy()
    att_ref = AttitudeReference(reference_mode)
    outer.reset()

    rec = {name: np.full((K, 3), np.nan) for name in
           ("p", "v", "euler", "euler_ref", "omega", "torque", "p_ref", "v_ref")}  # fmt: skip
    thrust = np.full(K, np.nan)
    feasible = np.zeros(K, dtype=bool)
    solve_time = np.full(K, np.nan)
    stability = np.full(K, np.nan)
    updated = np.zeros(K, dtype=bool)
    received = np.ones(K, dtype=bool)
    d_hat = np.full((K, 3), np.nan)
    t_all = np.arange(K) * inner_dt
    refs = ref(t_all)
    rec["p_ref"][:] = refs.p
    rec["v_ref"][:] = refs.v
    diverged = math.nan
    wall0 = time.perf_counter()
    T, q_ref, info = 0.0, np.zeros(3), {}
    for k in range(K):
        t = k * inner_dt
        if linear_plant:
            x[[0, 3, 1, 4, 2, 5]] = xl
        if k % ratio == 0:
            if sensor is None:
                T, q_ref, info = outer.step(t, x, ref)
            else:
                got = bool(sensor[k // ratio])
                T, q_ref, info = outer.step(t, x, ref, received=got)
            att_ref.update(t, q_ref)
            updated[k] = True
        if sensor is not None:
            received[k] = bool(sensor[k // ratio])
        if "d_hat" in info:
            d_hat[k] = info["d_hat"]
        if attitude == "perfect":
            x[6:9], x[9:12] = q_ref, 0.0
        rec["p"][k], rec["v"][k] = x[:3], x[3:6]
        rec["euler"][k], rec["omega"][k] = x[6:9], x[9:12]
        rec["euler_ref"][k] = q_ref
        thrust[k] = T
        feasible[k] = info["feasible"]
        solve_time[k] = info["solve_time"]
        stability[k] = info["stability"]
        try:
            if linear_plant:
                xl = A_in @ xl + B_in @ (info["u"] + input_d(t))
                rec["torque"][k] = 0.0
            elif attitude == "perfect":  # (3.11): q = q^r held, omega = 0, no torque
                x = quad.step(x, np.array([T, 0.0, 0.0, 0.0]), inner_dt, force_fn,
                              t0=t, params=params, kinematics=kinematics)  # fmt: skip
                rec["torque"][k] = 0.0
            else:
                q_r, dq_r, ddq_r = att_ref(t)
                tau = inner.torque(x[6:9], x[9:12], q_r, dq_r, ddq_r)
                rec["torque"][k] = tau
                u = np.array([T, tau[0], tau[1], tau[2]])
                x = quad.step(x, u, inner_dt, force_fn, torque_fn, t0=t, params=params,
                              kinematics=kinematics)  # fmt: skip
        except ValueError:  # Euler-angle singularity inside the integrator
            diverged = t
            break
        state = np.concatenate([xl, x[6:]]) if linear_plant else x
        if (
            not np.all(np.isfinite(state))
            or np.max(np.abs(state[:6])) > _DIVERGE_POS
            or (attitude == "smc" and kinematics == "exact" and abs(x[7]) >= math.pi / 2 - 1e-6)
        ):
            diverged = t + inner_dt
            break
    wall = time.perf_counter() - wall0

    coords = {"k": np.arange(K), "axis": _AXES}
    vec = ("k", "axis")
    ds = xr.Dataset(
        {
            "t": ("k", t_all),
            **{name: (vec, arr) for name, arr in rec.items()},
            "thrust": ("k", thrust),
            "feasible": ("k", feasible),
            "solve_time": ("k", solve_time),
            "stability": ("k", stability),
            "outer_update": ("k", updated),
            "received": ("k", received),
            "d_hat": (vec, d_hat),
        },
        coords=coords,
    )
    ds["d_hat"].attrs.update(
        description="offset-free disturbance estimate (input channels theta^r, phi^r, u_T; "
        "indexed x, y, z), NaN without offset-free action"
    )
    ds["received"].attrs["description"] = "S-C packet of the current outer period received"
    ds["p"].attrs["units"] = "m"
    ds["v"].attrs["units"] = "m/s"
    ds["euler"].attrs.update(units="rad", description="(roll, pitch, yaw) about x, y, z")
    ds["euler_ref"].attrs.update(units="rad", description="reference attitude from the outer loop")
    ds["omega"].attrs["units"] = "rad/s"
    ds["thrust"].attrs["units"] = "N"
    ds["torque"].attrs["units"] = "N m"
    ds["solve_time"].attrs["units"] = "s"
    ds["t"].attrs.update(units="s", long_name="time since the flight's start")
    ds = ds.assign_coords(time=("k", t_all, {
        "standard_name": "time", "long_name": "time since the flight's start", "units": "s"}))
    ds.attrs.update(
        {
            "scheme": getattr(outer, "scheme", type(outer).__name__),
            "ratio": ratio,
            "inner_dt": inner_dt,
            "outer_dt": outer.period,
            "attitude": attitude,
            "reference_mode": reference_mode,
            "kinematics": kinematics,
            "duration": K * inner_dt,
            "diverged_time": diverged,
            "wall_time": wall,
            **(attrs or {}),
        }
    )
    return ds


def summarize(ds: xr.Dataset, t_from: float = 0.0) -> dict[str, float]:
    """Scalar summary of one run (times in s, errors in m, angles in rad).

    ``first_infeasible_time`` (NaN: every outer solve feasible), ``infeasible_fraction`` (of
    outer updates), ``rms_position_error`` (``sqrt(mean ||p - p^r||^2)``) and its per-axis
    ``rms_error_{x,y,z}``, ``ref_angle_ptp_{roll,pitch,yaw}`` (peak-to-peak of ``q^r``) and
    ``ref_angle_max_jump`` (largest change of ``q^r`` between outer updates, roll/pitch),
    ``solve_time_median``/``solve_time_p95`` over outer updates, ``diverged_time``.
    Statistics over ``t >= t_from`` (infeasibility and solve times over the whole run).
    """
    t = ds["t"].values
    upd = ds["outer_update"].values
    ok = np.isfinite(ds["p"].values).all(axis=1)
    done = upd & ok
    infeas = done & ~ds["feasible"].values
    first = float(t[np.argmax(infeas)]) if infeas.any() else math.nan
    sel = (t >= t_from) & ok
    err = ds["p"].values[sel] - ds["p_ref"].values[sel]
    qr = ds["euler_ref"].values[sel]
    qu = ds["euler_ref"].values[done & (t >= t_from)]
    jumps = np.abs(np.diff(qu[:, :2], axis=0)) if len(qu) > 1 else np.zeros((1, 2))
    st = ds["solve_time"].values[done]
    out = {
        "first_infeasible_time": first,
        "infeasible_fraction": float(infeas.sum() / max(done.sum(), 1)),
        "rms_position_error": float(np.sqrt(np.mean(np.sum(err**2, axis=1)))) if len(err) else
        math.nan,
        "ref_angle_max_jump": float(jumps.max()) if jumps.size else math.nan,
        "solve_time_median": float(np.median(st)) if st.size else math.nan,
        "solve_time_p95": float(np.percentile(st, 95)) if st.size else math.nan,
        "diverged_time": float(ds.attrs.get("diverged_time", math.nan)),
    }  # fmt: skip
    for i, ax in enumerate(_AXES):
        out[f"rms_error_{ax}"] = float(np.sqrt(np.mean(err[:, i] ** 2))) if len(err) else math.nan
    for i, name in enumerate(("roll", "pitch", "yaw")):
        out[f"ref_angle_ptp_{name}"] = float(np.ptp(qr[:, i])) if len(qr) else math.nan
    return out


# ----------------------------------------------------------------------------- setups
def regulation_setup(
    scheme: str,
    bound: float = 0.005,
    *,
    seed: int = 0,
    N: int = 20,
    params: QuadrotorParams | None = None,
    **outer_options: Any,
) -> dict[str, Any]:
    """Section 3.4.1: from ``p0 = (0.5, 0.3, 0)``, ``v0 = 0`` to the origin, perfect attitude,
    ratio 1 (0.02 s), wind bound ``bound`` (thesis: 0.005, 0.5, 1.9).  Returns the keyword
    arguments of :func:`simulate` (plus ``outer``)."""
    params = params or QuadrotorParams()
    outer = make_outer(scheme, INNER_DT, N=N, wind_bound=bound, params=params, **outer_options)
    wind = WindGust.sample(np.random.default_rng(seed), bound)
    return {
        "outer": outer,
        "ref": HoverReference(),
        "ratio": 1,
        "p0": np.array([0.5, 0.3, 0.0]),
        "v0": np.zeros(3),
        "wind": wind,
        "attitude": "perfect",
        "params": params,
        "attrs": {"setup": "regulation", "wind_bound": bound, "seed": seed, "N": N},
    }


def tracking_setup(
    scheme: str,
    ratio: int = 1,
    *,
    bound: float = 0.5,
    seed: int = 0,
    N: int = 20,
    attitude: AttitudeMode = "smc",
    params: QuadrotorParams | None = None,
    **outer_options: Any,
) -> dict[str, Any]:
    """Sections 3.4.2-3.4.3: track (3.41) from ``p0 = (11, 0, 20)``, ``v0 = (0, 2, 0)`` with
    the sliding-mode inner loop, wind bound 0.5, outer period ``ratio * 0.02`` s (thesis:
    ratios 1, 3, 5, 20).  Returns the keyword arguments of :func:`simulate`."""
    params = params or QuadrotorParams()
    ref = CircleReference()
    outer = make_outer(
        scheme, ratio * INNER_DT, N=N, wind_bound=bound, reference_bound=ref.bound(),
        params=params, **outer_options,
    )  # fmt: skip
    wind = WindGust.sample(np.random.default_rng(seed), bound)
    return {
        "outer": outer,
        "ref": ref,
        "ratio": ratio,
        "p0": np.array([11.0, 0.0, 20.0]),
        "v0": np.array([0.0, 2.0, 0.0]),
        "wind": wind,
        "attitude": attitude,
        "params": params,
        "attrs": {"setup": "tracking", "wind_bound": bound, "seed": seed, "N": N},
    }


def run_regulation(
    scheme: str, bound: float = 0.005, *, duration: float = 10.0, seed: int = 0, **kw: Any
) -> xr.Dataset:
    """Run :func:`regulation_setup` for ``duration`` seconds."""
    return simulate(**regulation_setup(scheme, bound, seed=seed, **kw), duration=duration)


def run_tracking(
    scheme: str,
    ratio: int = 1,
    *,
    duration: float = 60.0,
    bound: float = 0.5,
    seed: int = 0,
    reference_mode: RefMode = "ramp",
    kinematics: quad.Kinematics = "exact",
    **kw: Any,
) -> xr.Dataset:
    """Run :func:`tracking_setup` for ``duration`` seconds (``kinematics``: see
    :func:`simulate`)."""
    setup = tracking_setup(scheme, ratio, bound=bound, seed=seed, **kw)
    return simulate(**setup, duration=duration, reference_mode=reference_mode,
                    kinematics=kinematics)  # fmt: skip
