"""RotorPy as a plant: lossympc's outer-loop MPC flying RotorPy's ``Multirotor``.

The outer loop is :func:`lossympc.control.quadrotor_outer.make_outer` (``"nominal"``,
``"tube"`` or ``"lyapunov"``) built from the *vehicle's own* parameters
(:func:`vehicle_models`); the inner loop is RotorPy's, not ours: the vehicle runs with the
``"cmd_ctatt"`` control abstraction (collective thrust ``cmd_thrust`` and attitude ``cmd_q``),
whose attitude PD law (gains ``kp_att``, ``kd_att`` of the vehicle's parameters) and rotor
allocation replace the sliding-mode loop of :mod:`lossympc.sim.quadrotor`.  The plant is
integrated by RotorPy's own ``Multirotor.step(state, control, dt)`` (rigid body, first-order
motors with ``tau_m``, rotor speeds clipped to the rotor limits, aerodynamics when ``aero``).

Timing.  RotorPy steps every ``dt_inner`` (default 0.01 s, RotorPy's usual 100 Hz; the
attitude PD command is computed from the state at the start of each step and held over it);
the outer MPC runs every ``ratio`` steps, period ``ratio * dt_inner`` (its models are
discretized at that period).  Default ``ratio = 5``: a 0.05 s (20 Hz) outer loop with a 1 s
horizon at ``N = 20``.  At ratio 1 (0.01 s) the 0.2 s horizon makes the nominal scheme (no
terminal cost, (3.19a)) myopic and slow to converge, and the offline design of the terminal
and mRPI sets takes 20-35 s instead of about 2 s.  Step ``k`` records the state at
``t_k = k dt_inner`` and the commands applied on ``[t_k, t_{k+1})``.

State conversion (:func:`state12_from_rotorpy`, :func:`rotorpy_state_from_state12`): RotorPy's
``x``, ``v`` (inertial), ``q`` (body-to-world unit quaternion, scalar last ``[x, y, z, w]``)
and ``w`` (body rates, body frame) map to lossympc's ``[p, v, (phi, theta, psi), omega]`` with
Z-Y-X Euler angles, ``R = Rz(psi) Ry(theta) Rx(phi)``, the rotation (3.1) of
:func:`lossympc.models.quadrotor.rotation_matrix`; ``omega`` is the same body-rate vector.
The outer loop's ``(T, (phi^r, theta^r, psi^r))`` becomes ``cmd_thrust = T`` and
``cmd_q = quat_from_euler(phi^r, theta^r, psi^r)`` (``psi^r = 0``).

Vehicle parameter mapping (:func:`vehicle_models`):

* ``QuadrotorParams``: ``mass``, ``Ixx``, ``Iyy``, ``Izz`` from the vehicle, ``g = 9.81``
  (RotorPy's), ``arm_length`` = distance of rotor 1 from the centre of mass,
  ``yaw_moment_ratio = k_m / k_eta``; ``K_T`` stays 0.7 (it only scales the linear model's
  thrust input ``u_T``, ``T = m (g + K_T u_T)``).
* Thrust range: ``T_max = num_rotors k_eta rotor_speed_max^2`` and
  ``T_min = num_rotors k_eta rotor_speed_min^2``.  lossympc's limits are a symmetric band
  ``m g +- thrust_dev``; ``thrust_dev = thrust_margin * min(m g - T_min, T_max - m g)`` with
  ``thrust_margin = 0.8``: the band lies inside the rotors' range and leaves a fifth of it for
  the attitude controller's differential thrust.
* Attitude limit: ``|phi^r|, |theta^r| <= 0.5 rad`` (about 29 degrees, ``angle_limit``), where
  the small-angle linear model (3.21) is still within about 4 % of ``sin`` and the vertical
  thrust at full tilt, ``T cos 0.5``, still exceeds ``m g`` inside the thrust band of both
  RotorPy vehicles; yaw limit ``pi``.  Position and velocity boxes keep the thesis' Table 3.2
  values (``|p| <= 100 m``, ``|v| <= 10 m/s``).

Weights (:func:`default_weights`).  The thesis' weights make the position loop faster than
RotorPy's attitude PD (natural frequency ``sqrt(kp_att)``, about 23 rad/s on the
Hummingbird) and motors (``tau_m`` = 72 ms on the Crazyflie) can follow.  The defaults here
place the outer loop near ``omega = 3`` rad/s instead.  Linear schemes: the continuous LQR
of each double integrator with ``Q = diag(10, q_v)`` per axis on ``(position, velocity)`` and
weight ``rho = 10 / omega^4`` on the acceleration has poles ``omega (-zeta +- j
sqrt(1 - zeta^2))`` for ``q_v = rho omega^2 (4 zeta^2 - 2)``, ``zeta = 0.9``; the acceleration is
``g theta^r``, ``-g phi^r``, ``K_T u_T``, so ``R = diag(rho g^2, rho g^2, rho K_T^2)``
(``Q = diag(10, 1.38, ...)``, ``R = diag(11.9, 11.9, 0.06)``).  Lyapunov MPC: ``lambda_p = 2``
1/s and, with ``Q = 10 I`` on ``s``, ``R_q = 10 g^2 / p_s^2``, ``R_T = 10 / (m p_s)^2`` so that
``s`` decays near ``p_s = 6`` rad/s (``R_T`` scales with the vehicle's mass); ``c_p = 1``.
``outer_options`` override any of them (``Q``, ``R`` / ``lam_p``, ``c_p``, ``Q``, ``R_q``,
``R_T``, ...).  The tube scheme's disturbance bound (``wind_bound``, in the input channels,
rad / command units) defaults to 0.02: the MPC's model ignores the attitude loop's lag and
drag, and that bound absorbs them without emptying the tightened input set.

Wind (``wind``): ``None`` or ``"none"`` (RotorPy's ``NoWind``), a 3-vector (``ConstantWind``,
m/s, world frame) or any RotorPy wind profile (an object with ``update(t, position) -> (3,)``,
e.g. ``SinusoidWind``; ``DrydenGust`` where RotorPy's optional ``torch`` is installed); the
wind at ``t_k`` and ``p_k`` is held over step ``k``.  It acts through RotorPy's aerodynamic
model (parasitic and rotor drag, induced inflow, translational lift), so it only has an effect
with ``aero=True`` (the default).  Without ``offset_free=True`` (an outer-loop option, see
:mod:`lossympc.control.quadrotor_outer`) none of the outer schemes has integral action and a
constant wind leaves a steady offset.

Determinism.  With the built-in vehicles (``motor_noise_std = 0``) a run is deterministic.
RotorPy draws motor noise from NumPy's global generator, so a custom vehicle with motor noise
is reproducible only under ``np.random.seed``.

Results: the Dataset of :func:`lossympc.sim.quadrotor.simulate` (``t``, ``p``, ``v``,
``euler``, ``euler_ref``, ``omega``, ``thrust`` (commanded by the outer loop), ``torque`` (the
body moment RotorPy's attitude controller commands, after rotor-speed clipping), ``p_ref``,
``v_ref``, ``feasible``, ``solve_time``, ``stability``, ``outer_update``, ``received``,
``d_hat``) plus ``rotor_speeds`` (k, rotor) and ``wind`` (k, axis);
:func:`lossympc.sim.quadrotor.summarize`
applies unchanged (re-exported here as :func:`summarize`).  A run stops early (remaining steps
NaN, ``attrs["diverged_time"]`` set) if the state becomes non-finite, ``|p| > 1e3 m``,
``|v| > 100 m/s`` or ``|omega| > 100 rad/s`` (RotorPy's own fly-away limits).

RotorPy is an optional dependency: every function here that needs it raises a ValueError that
says how to install it (``pip install 'lossympc[rotorpy]'``).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lossympc._xarray import xr
from lossympc.control.quadrotor_outer import OuterController, Reference, make_outer
from lossympc.models.quadrotor import QuadrotorLimits, QuadrotorParams
from lossympc.sim.quadrotor import summarize

__all__ = [
    "DISTURBANCE_FRACTION",
    "ESTIMATOR_TIME_CONSTANT",
    "DT_INNER",
    "RATIO",
    "VEHICLES",
    "default_weights",
    "euler_from_quat",
    "make_rotorpy_outer",
    "quat_from_euler",
    "rotorpy_state_from_state12",
    "simulate_rotorpy",
    "state12_from_rotorpy",
    "summarize",
    "thrust_range",
    "vehicle_models",
    "vehicle_params",
]

DT_INNER = 0.01  # s, RotorPy step (RotorPy's examples use 100 Hz)
VEHICLES: tuple[str, ...] = ("hummingbird", "crazyflie")
ANGLE_LIMIT = 0.5  # rad, |phi^r|, |theta^r| (module docstring)
THRUST_MARGIN = 0.8  # fraction of the rotors' thrust headroom given to the outer loop
TUBE_WIND_BOUND = 0.02  # input-channel disturbance bound of the tube scheme
#: Default clip of the offset-free disturbance estimate on RotorPy, as a fraction of each input
#: channel's half-width (0.2 rad of the 0.5 rad angle limit: about 2 m/s^2 of steady
#: horizontal acceleration; 40 % of the thrust band in the u_T channel).
DISTURBANCE_FRACTION = 0.4
#: Default time constant (s) of the offset-free disturbance estimate on RotorPy: 1/(2 rad/s),
#: below the linear schemes' 3 rad/s loop (LINEAR_BANDWIDTH); measured on rotorpy-hover's gusts
#: (max error over the last second): 0.061 m at 1.0 s, 0.044 m at 0.5 s, 0.030 m at 0.3 s.
ESTIMATOR_TIME_CONSTANT = 0.5
RATIO = 5  # RotorPy steps per outer update: outer period 0.05 s
LINEAR_BANDWIDTH, LINEAR_DAMPING = 3.0, 0.9  # rad/s, -; LQR poles of the linear schemes
LYAPUNOV_LAMBDA, LYAPUNOV_REACHING = 2.0, 6.0  # 1/s, rad/s; sliding surface and s decay
_AXES = ["x", "y", "z"]
_REQUIRED = (
    "mass", "Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz", "num_rotors", "rotor_pos",
    "rotor_directions", "k_eta", "k_m", "rotor_speed_min", "rotor_speed_max", "tau_m",
)  # fmt: skip
_RECORDED = ("p", "v", "euler", "euler_ref", "omega", "torque", "p_ref", "v_ref", "wind")
_MAX_POS, _MAX_SPEED, _MAX_RATE = 1e3, 100.0, 100.0
_INSTALL = "install the 'rotorpy' extra: pip install 'lossympc[rotorpy]'"


def _rotorpy(module: str) -> Any:
    """Import ``rotorpy.<module>`` or raise a ValueError that says how to install it."""
    from importlib import import_module

    try:
        return import_module(f"rotorpy.{module}")
    except ImportError as exc:  # ModuleNotFoundError included
        raise ValueError(f"RotorPy is not available ({exc}); {_INSTALL}") from exc


# ----------------------------------------------------------------------------- vehicles
def vehicle_params(vehicle: str | Mapping[str, Any] = "hummingbird") -> dict[str, Any]:
    """RotorPy's parameter dict ``quad_params`` of ``vehicle`` (a copy).

    ``vehicle`` is ``"hummingbird"``, ``"crazyflie"`` or a RotorPy ``quad_params`` dict.
    """
    if isinstance(vehicle, Mapping):
        missing = [k for k in _REQUIRED if k not in vehicle]
        if missing:
            raise ValueError(
                f"vehicle dict lacks {missing}; pass a RotorPy quad_params dict or one of "
                f"{', '.join(VEHICLES)}"
            )
        return dict(vehicle)
    if vehicle not in VEHICLES:
        raise ValueError(f"vehicle = {vehicle!r}; pass one of {', '.join(VEHICLES)} or a dict")
    return dict(_rotorpy(f"vehicles.{vehicle}_params").quad_params)


def thrust_range(quad_params: Mapping[str, Any]) -> tuple[float, float]:
    """``(T_min, T_max)`` (N): ``num_rotors k_eta rotor_speed_{min,max}^2``."""
    n, k = int(quad_params["num_rotors"]), float(quad_params["k_eta"])
    return (n * k * float(quad_params["rotor_speed_min"]) ** 2,
            n * k * float(quad_params["rotor_speed_max"]) ** 2)  # fmt: skip


def vehicle_models(
    vehicle: str | Mapping[str, Any] = "hummingbird",
    *,
    angle_limit: float = ANGLE_LIMIT,
    thrust_margin: float = THRUST_MARGIN,
    g: float = 9.81,
) -> tuple[QuadrotorParams, QuadrotorLimits]:
    """lossympc's ``(QuadrotorParams, QuadrotorLimits)`` for a RotorPy vehicle.

    See the module docstring for the mapping.  Raises ValueError when the vehicle cannot
    hover inside its rotor limits.
    """
    qp = vehicle_params(vehicle)
    if not (math.isfinite(angle_limit) and 0 < angle_limit < math.pi / 2):
        raise ValueError(f"angle_limit = {angle_limit!r} must lie in (0, pi/2) rad")
    if not (math.isfinite(thrust_margin) and 0 < thrust_margin <= 1):
        raise ValueError(f"thrust_margin = {thrust_margin!r} must lie in (0, 1]")
    rotor = np.asarray(next(iter(qp["rotor_pos"].values())), dtype=float)
    params = QuadrotorParams(
        mass=float(qp["mass"]),
        Ixx=float(qp["Ixx"]),
        Iyy=float(qp["Iyy"]),
        Izz=float(qp["Izz"]),
        g=float(g),
        arm_length=float(np.linalg.norm(rotor)),
        yaw_moment_ratio=float(qp["k_m"]) / float(qp["k_eta"]),
    )
    T_min, T_max = thrust_range(qp)
    mg = params.hover_thrust
    head = min(mg - T_min, T_max - mg)
    if head <= 0:
        raise ValueError(
            f"the vehicle cannot hover: m g = {mg:.4g} N is outside its rotor thrust range "
            f"[{T_min:.4g}, {T_max:.4g}] N; raise rotor_speed_max or lower the mass"
        )
    limits = QuadrotorLimits(
        angle_ref=(float(angle_limit), float(angle_limit), math.pi),
        thrust_dev=float(thrust_margin * head),
    )
    return params, limits


def default_weights(scheme: str, params: QuadrotorParams) -> dict[str, Any]:
    """Outer-loop weights for a RotorPy vehicle (module docstring, "Weights")."""
    g = params.g
    if scheme in ("nominal", "tube"):
        w, z = LINEAR_BANDWIDTH, LINEAR_DAMPING
        rho = 10.0 / w**4
        q_v = rho * w * w * (4.0 * z * z - 2.0)
        return {
            "Q": np.diag([10.0, q_v] * 3),
            "R": np.diag([rho * g * g, rho * g * g, rho * params.K_T**2]),
        }
    if scheme == "lyapunov":
        p_s = LYAPUNOV_REACHING
        return {
            "lam_p": LYAPUNOV_LAMBDA,
            "c_p": 1.0,
            "Q": 10.0,
            "R_q": 10.0 * g * g / p_s**2,
            "R_T": 10.0 / (params.mass * p_s) ** 2,
        }
    raise ValueError(f"scheme = {scheme!r}; pass one of nominal, tube, lyapunov")


def make_rotorpy_outer(
    scheme: str,
    vehicle: str | Mapping[str, Any] = "hummingbird",
    period: float = RATIO * DT_INNER,
    *,
    N: int = 20,
    ref: Reference | None = None,
    wind_bound: float = TUBE_WIND_BOUND,
    angle_limit: float = ANGLE_LIMIT,
    thrust_margin: float = THRUST_MARGIN,
    **outer_options: Any,
) -> OuterController:
    """``make_outer(scheme, period, ...)`` with the vehicle's params and limits.

    ``ref`` (optional) supplies ``reference_bound`` for the linear schemes' tracking form;
    weights default to :func:`default_weights`; with ``offset_free=True`` the estimate's clip
    ``disturbance_bound`` defaults to :data:`DISTURBANCE_FRACTION` of each input half-width
    and ``estimator_time_constant`` to :data:`ESTIMATOR_TIME_CONSTANT`;
    ``outer_options`` go to
    :func:`~lossympc.control.quadrotor_outer.make_outer` and override the defaults.
    """
    params, limits = vehicle_models(vehicle, angle_limit=angle_limit, thrust_margin=thrust_margin)
    opts = default_weights(scheme, params)
    if outer_options.get("offset_free"):
        if outer_options.get("disturbance_bound") is None:
            outer_options["disturbance_bound"] = (
                DISTURBANCE_FRACTION * limits.linear_input_box(params)[1]
            )
        if outer_options.get("estimator_time_constant") is None:
            outer_options["estimator_time_constant"] = ESTIMATOR_TIME_CONSTANT
    if scheme in ("nominal", "tube") and ref is not None and hasattr(ref, "bound"):
        opts["reference_bound"] = ref.bound()
    opts.update(outer_options)
    return make_outer(scheme, period, N=N, wind_bound=wind_bound, params=params, limits=limits,
                      **opts)  # type: ignore[arg-type]  # fmt: skip


# ----------------------------------------------------------------------------- conversions
def quat_from_euler(euler: Sequence[float] | np.ndarray) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` of the Z-Y-X Euler angles ``(phi, theta, psi)``."""
    phi, theta, psi = (0.5 * float(a) for a in np.asarray(euler, dtype=float).reshape(3))
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array(
        [
            sf * ct * cp - cf * st * sp,
            cf * st * cp + sf * ct * sp,
            cf * ct * sp - sf * st * cp,
            cf * ct * cp + sf * st * sp,
        ]
    )


def euler_from_quat(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """Z-Y-X Euler angles ``(phi, theta, psi)`` of a quaternion ``[x, y, z, w]``."""
    x, y, z, w = (float(a) for a in np.asarray(q, dtype=float).reshape(4))
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (math.isfinite(n) and n > 0):
        raise ValueError(f"q = {q!r} is not a nonzero finite quaternion [x, y, z, w]")
    x, y, z, w = x / n, y / n, z / n, w / n
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.array([phi, theta, psi])


def state12_from_rotorpy(state: Mapping[str, Any]) -> np.ndarray:
    """lossympc's ``[p, v, (phi, theta, psi), omega]`` (12,) from a RotorPy state dict."""
    return np.concatenate(
        [
            np.asarray(state["x"], dtype=float).reshape(3),
            np.asarray(state["v"], dtype=float).reshape(3),
            euler_from_quat(state["q"]),
            np.asarray(state["w"], dtype=float).reshape(3),
        ]
    )


def rotorpy_state_from_state12(
    x12: Sequence[float] | np.ndarray,
    rotor_speeds: Sequence[float] | np.ndarray,
    wind: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
) -> dict[str, np.ndarray]:
    """RotorPy state dict (``x, v, q, w, wind, rotor_speeds``) from a 12-state."""
    x12 = np.asarray(x12, dtype=float)
    if x12.shape != (12,):
        raise ValueError(f"x12 has shape {x12.shape}; pass [p, v, (phi, theta, psi), omega]")
    return {
        "x": x12[:3].copy(),
        "v": x12[3:6].copy(),
        "q": quat_from_euler(x12[6:9]),
        "w": x12[9:12].copy(),
        "wind": np.asarray(wind, dtype=float).reshape(3).copy(),
        "rotor_speeds": np.asarray(rotor_speeds, dtype=float).copy(),
    }


def _wind_profile(wind: Any) -> Any:
    if wind is None or (isinstance(wind, str) and wind == "none"):
        return _rotorpy("wind.default_winds").NoWind()
    if isinstance(wind, str):
        raise ValueError(
            f"wind = {wind!r}; pass None, 'none', a constant wind 3-vector (m/s) or a RotorPy "
            "wind profile object with update(t, position)"
        )
    if callable(getattr(wind, "update", None)):
        return wind
    w = np.asarray(wind, dtype=float)
    if w.shape != (3,) or not np.all(np.isfinite(w)):
        raise ValueError(
            f"wind has shape {w.shape}; pass None, 'none', a finite 3-vector (m/s, ConstantWind) "
            "or a RotorPy wind profile object with update(t, position)"
        )
    return _rotorpy("wind.default_winds").ConstantWind(*w.tolist())


# ----------------------------------------------------------------------------- simulation
def simulate_rotorpy(
    scheme: str | OuterController,
    ref: Reference,
    *,
    duration: float,
    ratio: int = RATIO,
    p0: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    v0: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
    vehicle: str | Mapping[str, Any] = "hummingbird",
    wind: Any = None,
    N: int = 20,
    dt_inner: float = DT_INNER,
    aero: bool = True,
    integrator_kwargs: dict[str, Any] | None = None,
    angle_limit: float = ANGLE_LIMIT,
    thrust_margin: float = THRUST_MARGIN,
    wind_bound: float = TUBE_WIND_BOUND,
    attrs: dict[str, Any] | None = None,
    sensor: np.ndarray | None = None,
    **outer_options: Any,
) -> xr.Dataset:
    """Fly ``scheme`` on RotorPy's ``vehicle`` along ``ref`` for ``duration`` seconds.

    ``scheme``: ``"nominal"``, ``"tube"``, ``"lyapunov"`` (built by
    :func:`make_rotorpy_outer` for the period ``ratio * dt_inner`` with ``N``, ``wind_bound``,
    ``angle_limit``, ``thrust_margin`` and ``outer_options``) or a prebuilt
    :class:`~lossympc.control.quadrotor_outer.OuterController` of that period.  ``p0``,
    ``v0``: initial position and velocity (level, zero rates, rotors at hover speed).
    ``wind``: see the module docstring.  ``aero``, ``integrator_kwargs``: RotorPy
    ``Multirotor`` options.  ``sensor``: S-C reception pattern, one bool per outer update (a
    lost packet makes the offset-free outer loop predict; see
    :func:`lossympc.sim.quadrotor.simulate`).  Returns the Dataset of the module docstring.
    """
    if isinstance(ratio, bool) or int(ratio) != ratio or ratio < 1:
        raise ValueError(f"ratio = {ratio!r} must be a positive integer (outer/RotorPy steps)")
    ratio = int(ratio)
    if not (math.isfinite(dt_inner) and dt_inner > 0):
        raise ValueError(f"dt_inner = {dt_inner!r} must be a positive RotorPy step in seconds")
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration = {duration!r} must be a positive time in seconds")
    qp = vehicle_params(vehicle)
    Multirotor = _rotorpy("vehicles.multirotor").Multirotor
    period = ratio * dt_inner
    if isinstance(scheme, OuterController):
        outer = scheme
        if abs(outer.period - period) > 1e-9:
            raise ValueError(
                f"the outer controller runs at {outer.period} s but ratio * dt_inner = {period} "
                "s; build it with period = ratio * dt_inner"
            )
    else:
        outer = make_rotorpy_outer(
            scheme, qp, period, N=N, ref=ref, wind_bound=wind_bound, angle_limit=angle_limit,
            thrust_margin=thrust_margin, **outer_options,
        )  # fmt: skip
    params = vehicle_models(qp, angle_limit=angle_limit, thrust_margin=thrust_margin)[0]
    profile = _wind_profile(wind)
    n_rot = int(qp["num_rotors"])
    hover_speed = math.sqrt(params.hover_thrust / (n_rot * float(qp["k_eta"])))
    p0 = np.asarray(p0, dtype=float).reshape(3)
    v0 = np.asarray(v0, dtype=float).reshape(3)
    x12 = np.concatenate([p0, v0, np.zeros(6)])
    state = rotorpy_state_from_state12(x12, np.full(n_rot, hover_speed))
    vehicle_obj = Multirotor(
        qp, initial_state=state, control_abstraction="cmd_ctatt", aero=bool(aero),
        integrator_kwargs=integrator_kwargs,
    )  # fmt: skip
    f_to_TM, k_eta = vehicle_obj.f_to_TM, vehicle_obj.k_eta
    w_lo, w_hi = vehicle_obj.rotor_speed_min, vehicle_obj.rotor_speed_max

    K = int(round(duration / dt_inner))
    if sensor is not None:
        sensor = np.asarray(sensor, dtype=bool).reshape(-1)
        if sensor.size < -(-K // ratio):
            raise ValueError(
                f"sensor has {sensor.size} entries but the run has {-(-K // ratio)} outer "
                "updates; pass one reception flag per outer update"
            )
    received = np.ones(K, dtype=bool)
    d_hat = np.full((K, 3), np.nan)
    rec = {name: np.full((K, 3), np.nan) for name in _RECORDED}
    rotor = np.full((K, n_rot), np.nan)
    thrust = np.full(K, np.nan)
    feasible = np.zeros(K, dtype=bool)
    solve_time = np.full(K, np.nan)
    stability = np.full(K, np.nan)
    updated = np.zeros(K, dtype=bool)
    t_all = np.arange(K) * dt_inner
    refs = ref(t_all)
    rec["p_ref"][:] = refs.p
    rec["v_ref"][:] = refs.v
    outer.reset()
    diverged = math.nan
    control: dict[str, Any] = {}
    T, q_ref, info = 0.0, np.zeros(3), {}
    wall0 = time.perf_counter()
    for k in range(K):
        t = k * dt_inner
        x12 = state12_from_rotorpy(state)
        if k % ratio == 0:
            if sensor is None:
                T, q_ref, info = outer.step(t, x12, ref)
            else:
                T, q_ref, info = outer.step(t, x12, ref, received=bool(sensor[k // ratio]))
            control = {"cmd_thrust": float(T), "cmd_q": quat_from_euler(q_ref)}
            updated[k] = True
        if sensor is not None:
            received[k] = bool(sensor[k // ratio])
        if "d_hat" in info:
            d_hat[k] = info["d_hat"]
        state["wind"] = np.asarray(profile.update(t, state["x"]), dtype=float).reshape(3)
        cmd = np.clip(vehicle_obj.get_cmd_motor_speeds(state, control), w_lo, w_hi)
        rec["p"][k], rec["v"][k] = x12[:3], x12[3:6]
        rec["euler"][k], rec["omega"][k] = x12[6:9], x12[9:12]
        rec["euler_ref"][k] = q_ref
        rec["torque"][k] = (f_to_TM @ (k_eta * cmd**2))[1:4]
        rec["wind"][k] = state["wind"]
        rotor[k] = state["rotor_speeds"]
        thrust[k] = T
        feasible[k] = info["feasible"]
        solve_time[k] = info["solve_time"]
        stability[k] = info["stability"]
        state = vehicle_obj.step(state, control, dt_inner)
        if (
            not all(np.all(np.isfinite(state[key])) for key in ("x", "v", "q", "w"))
            or np.max(np.abs(state["x"])) > _MAX_POS
            or np.linalg.norm(state["v"]) > _MAX_SPEED
            or np.linalg.norm(state["w"]) > _MAX_RATE
        ):
            diverged = t + dt_inner
            break
    wall = time.perf_counter() - wall0

    vec = ("k", "axis")
    ds = xr.Dataset(
        {
            "t": ("k", t_all),
            **{name: (vec, arr) for name, arr in rec.items()},
            "rotor_speeds": (("k", "rotor"), rotor),
            "thrust": ("k", thrust),
            "feasible": ("k", feasible),
            "solve_time": ("k", solve_time),
            "stability": ("k", stability),
            "outer_update": ("k", updated),
            "received": ("k", received),
            "d_hat": (vec, d_hat),
        },
        coords={"k": np.arange(K), "axis": _AXES, "rotor": np.arange(n_rot)},
    )
    ds["d_hat"].attrs["description"] = "offset-free disturbance estimate (input channels)"
    ds["p"].attrs["units"] = "m"
    ds["v"].attrs["units"] = "m/s"
    ds["euler"].attrs.update(units="rad", description="(roll, pitch, yaw) about x, y, z")
    ds["euler_ref"].attrs.update(units="rad", description="reference attitude from the outer loop")
    ds["omega"].attrs["units"] = "rad/s"
    ds["thrust"].attrs.update(units="N", description="collective thrust command (cmd_thrust)")
    ds["torque"].attrs.update(units="N m", description="RotorPy attitude controller's moment")
    ds["rotor_speeds"].attrs["units"] = "rad/s"
    ds["wind"].attrs.update(units="m/s", description="wind velocity, world frame")
    ds["solve_time"].attrs["units"] = "s"
    ds["t"].attrs.update(units="s", long_name="time since the flight's start")
    ds = ds.assign_coords(time=("k", t_all, {
        "standard_name": "time", "long_name": "time since the flight's start", "units": "s"}))
    name = vehicle if isinstance(vehicle, str) else "custom"
    ds.attrs.update(
        {
            "scheme": getattr(outer, "scheme", type(outer).__name__),
            "plant": "rotorpy",
            "vehicle": name,
            "mass": params.mass,
            "ratio": ratio,
            "inner_dt": float(dt_inner),
            "outer_dt": float(outer.period),
            "attitude": "rotorpy-cmd_ctatt",
            "aero": int(bool(aero)),
            "wind_profile": type(profile).__name__,
            "duration": K * dt_inner,
            "diverged_time": diverged,
            "wall_time": wall,
            **(attrs or {}),
        }
    )
    return ds
