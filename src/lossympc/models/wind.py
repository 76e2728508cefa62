"""Wind-gust disturbance of thesis section 3.2.3, (3.17)-(3.18).

Each wind-speed component is a static speed plus sinusoids (3.18),
``v_{d,k}(t) = v0_k + sum_i a_{i,k} sin(w_{i,k} t + alpha_{i,k})``, and the disturbances are
linear in it (3.17): thrust ``T_d = M1 v_d`` and torque ``tau_d = M2 v_d`` (the thesis prints
``tau_d = M2 tau_d``; read ``M2 v_d``).  Defaults follow section 3.4.1: one speed component,
``M1 = I_{1x1} = [[1]]`` and ``M2 = I_{3x1}`` read as a column of ones (so the yaw torque is
disturbed, as the thesis' remark on yaw in 3.4.2 requires).

For the linear model (3.22) the disturbance enters through ``B``: ``w_k = B d(t_k)`` with
``d = M_lin v_d`` in the input space ``[theta^r, phi^r, u_T]`` and ``|d_j| <= T_d_bar``; with
``T_d_bar = 0.5`` and ``dt = 0.02`` the x-velocity changes by at most ``0.5 g dt = 0.0981``,
the figure quoted in 3.4.1.

How ``T_d_bar`` enters the linear model is a reading (DESIGN.md, ``wind.entry``;
:data:`WIND_ENTRIES`, :func:`linear_wind_matrix`):

``"inputs"`` (default, the reading above)
    ``M_lin = [1, 1, 1]^T``: ``d = v_d`` in every input channel, ``W = B [-T_d_bar, T_d_bar]^3``.
``"thrust"``
    (3.17) with ``M1 = I_{1x1}``: ``T_d`` is a scalar force in N along ``z_B``; in the linear
    model it is the thrust-command deviation ``T_d / (m K_T)`` (``T = m (g + K_T u_T)``), so
    ``M_lin = [0, 0, 1 / (m K_T)]^T`` and ``W = B_z [-1, 1] T_d_bar / (m K_T)``: at level
    attitude the linear plant then feels the acceleration ``T_d / m`` along ``z`` that the
    nonlinear plant's force ``r(q) T_d`` gives it.

The thesis leaves the distributions open; :meth:`WindGust.sample` draws (our choice)
``v0 ~ U(-1, 1)``, ``a ~ U(0, 1)``, ``w ~ U(0.5, 5) rad/s``, ``alpha ~ U(0, 2 pi)``, three
sinusoids per component, then scales ``v0`` and ``a`` together so that the worst case
``|v0| + sum |a|`` of every output row equals its bound: the bound can never be exceeded.

Dryden turbulence (:meth:`WindGust.dryden`, ``wind.model = "dryden"``): the same sum of
sinusoids, drawn by the spectral representation method (Shinozuka) so that its spectrum is
the Dryden spectrum of MIL-F-8785C / MIL-HDBK-1797 (:func:`dryden_psd`): ``n`` jittered
frequencies ``w_i`` on ``(0, w_max]``, amplitudes ``a_i = sqrt(2 Phi(w_i) dw)``, uniform
phases, zero static speed; then scaled, like the gust, so its worst case equals the bound.
The bound therefore holds surely (what the tube design needs), and the spectrum's shape
(correlation time ``L / V``) is Dryden's; the variance is set by the bound, not by a
turbulence intensity.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from lossympc.models.quadrotor import QuadrotorParams, thrust_direction

DEFAULT_FREQUENCY_RANGE = (0.5, 5.0)  # rad/s, our choice (not in the thesis)
DEFAULT_N_SINES = 3  # sinusoids per speed component, our choice (n_k of (3.18))
#: Dryden defaults (our choice): MIL-F-8785C low-altitude scale at h = 20 m (the tracking
#: altitude of 3.4.2), L_u = h / (0.177 + 0.000823 h)^1.2 in feet = 116 m; 5 m/s airspeed.
DRYDEN_LENGTH_SCALE = 116.0
DRYDEN_AIRSPEED = 5.0
DRYDEN_N_SINES = 64
#: Readings of how the wind bound enters the linear model (module docstring, ``wind.entry``).
WIND_ENTRIES = ("inputs", "thrust")


def dryden_psd(
    omega: float | np.ndarray,
    length_scale: float,
    airspeed: float,
    sigma: float = 1.0,
    component: str = "longitudinal",
) -> np.ndarray:
    """One-sided Dryden spectrum ``Phi(w)`` (per rad/s) of a turbulence speed at temporal
    frequency ``w`` (MIL-F-8785C), integrating to ``sigma^2`` over ``w >= 0``:
    longitudinal ``sigma^2 (2 L / (pi V)) / (1 + (L w / V)^2)``, lateral/vertical
    ``sigma^2 (L / (pi V)) (1 + 3 (L w / V)^2) / (1 + (L w / V)^2)^2``."""
    x = np.asarray(omega, dtype=float) * length_scale / airspeed
    base = sigma**2 * length_scale / (np.pi * airspeed)
    if component == "longitudinal":
        return 2.0 * base / (1.0 + x**2)
    if component in ("lateral", "vertical"):
        return base * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
    raise ValueError(
        f"component = {component!r}; use 'longitudinal', 'lateral' or 'vertical'"
    )


@dataclass(frozen=True, eq=False)
class WindGust:
    """One wind-gust realisation (3.17)-(3.18); arrays are read-only copies.

    ``static`` (n_v,) m/s, ``amplitudes``/``frequencies`` (rad/s)/``phases`` (rad) (n_v, n_s),
    ``M1`` (1, n_v), ``M2`` (3, n_v), ``M_lin`` (3, n_v) (linear-model input channels).
    """

    static: np.ndarray
    amplitudes: np.ndarray
    frequencies: np.ndarray
    phases: np.ndarray
    M1: np.ndarray = field(default_factory=lambda: np.ones((1, 1)))
    M2: np.ndarray = field(default_factory=lambda: np.ones((3, 1)))
    M_lin: np.ndarray = field(default_factory=lambda: np.ones((3, 1)))

    def __post_init__(self) -> None:
        static = _readonly(np.atleast_1d(np.asarray(self.static, dtype=float)), "static")
        if static.ndim != 1:
            raise ValueError(f"static has shape {static.shape}; pass a 1-D array (n_v,)")
        n_v = static.shape[0]
        object.__setattr__(self, "static", static)
        shape = None
        for name in ("amplitudes", "frequencies", "phases"):
            a = _readonly(np.asarray(getattr(self, name), dtype=float), name)
            if a.ndim == 1 and n_v == 1:
                a = _readonly(a.reshape(1, -1), name)
            if a.ndim != 2 or a.shape[0] != n_v or (shape is not None and a.shape != shape):
                raise ValueError(
                    f"{name} has shape {a.shape}; amplitudes, frequencies and phases must all "
                    f"be (n_v, n_s) with n_v = len(static) = {n_v}"
                )
            shape = a.shape
            object.__setattr__(self, name, a)
        for name, rows in (("M1", 1), ("M2", 3), ("M_lin", 3)):
            M = _readonly(np.asarray(getattr(self, name), dtype=float), name)
            if M.shape != (rows, n_v):
                raise ValueError(
                    f"{name} has shape {M.shape}; pass a ({rows}, {n_v}) matrix "
                    f"(rows: outputs, columns: the {n_v} wind-speed components)"
                )
            object.__setattr__(self, name, M)

    # --------------------------------------------------------------- construction
    @classmethod
    def sample(
        cls,
        rng: np.random.Generator,
        bound: float,
        *,
        torque_bound: float | None = None,
        input_bound: float | None = None,
        n_sines: int = DEFAULT_N_SINES,
        frequency_range: tuple[float, float] = DEFAULT_FREQUENCY_RANGE,
        M1: np.ndarray | None = None,
        M2: np.ndarray | None = None,
        M_lin: np.ndarray | None = None,
    ) -> WindGust:
        """Random gust whose ``|T_d(t)|`` never exceeds ``bound`` (the thesis' ``T_d_bar``).

        ``|tau_d,j(t)| <= torque_bound`` and ``|d_j(t)| <= input_bound`` (both default to
        ``bound``).  The number of speed components ``n_v`` is the column count of the given
        matrices (default 1, the thesis' choice).
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                f"rng is {type(rng).__name__}; pass a numpy.random.Generator, "
                "e.g. numpy.random.default_rng(seed)"
            )
        bounds = _bounds(bound, torque_bound, input_bound)
        if int(n_sines) != n_sines or n_sines < 0:
            raise ValueError(f"n_sines = {n_sines!r} must be a nonnegative integer")
        lo, hi = (float(v) for v in frequency_range)
        if not (0 <= lo <= hi and math.isfinite(hi)):
            raise ValueError(
                f"frequency_range = {frequency_range!r} must be (low, high) rad/s with "
                "0 <= low <= high"
            )
        M1, M2, M_lin, n_v = _matrices(M1, M2, M_lin)

        n_s = int(n_sines)
        static = rng.uniform(-1.0, 1.0, size=n_v)
        amplitudes = rng.uniform(0.0, 1.0, size=(n_v, n_s))
        frequencies = rng.uniform(lo, hi, size=(n_v, n_s))
        phases = rng.uniform(0.0, 2.0 * np.pi, size=(n_v, n_s))
        return cls(static, amplitudes, frequencies, phases, M1, M2, M_lin)._scaled(bounds)

    @classmethod
    def dryden(
        cls,
        rng: np.random.Generator,
        bound: float,
        *,
        length_scale: float = DRYDEN_LENGTH_SCALE,
        airspeed: float = DRYDEN_AIRSPEED,
        component: str = "longitudinal",
        n_sines: int = DRYDEN_N_SINES,
        max_frequency: float | None = None,
        torque_bound: float | None = None,
        input_bound: float | None = None,
        M1: np.ndarray | None = None,
        M2: np.ndarray | None = None,
        M_lin: np.ndarray | None = None,
    ) -> WindGust:
        """Bounded Dryden turbulence (module docstring): spectrum :func:`dryden_psd` with
        scale ``length_scale`` (m) at ``airspeed`` (m/s), ``component`` ``"longitudinal"``
        or ``"lateral"`` (also the vertical form); frequencies up to ``max_frequency``
        (default ``20 V / L`` rad/s, 97 % of the longitudinal variance); worst case scaled
        to the bounds as in :meth:`sample`."""
        if not isinstance(rng, np.random.Generator):
            raise ValueError(
                f"rng is {type(rng).__name__}; pass a numpy.random.Generator, "
                "e.g. numpy.random.default_rng(seed)"
            )
        bounds = _bounds(bound, torque_bound, input_bound)
        for name, v in (("length_scale", length_scale), ("airspeed", airspeed)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} = {v!r} must be a finite positive number")
        if int(n_sines) != n_sines or n_sines < 1:
            raise ValueError(f"n_sines = {n_sines!r} must be a positive integer")
        w_max = 20.0 * airspeed / length_scale if max_frequency is None else float(max_frequency)
        if not (math.isfinite(w_max) and w_max > 0):
            raise ValueError(f"max_frequency = {max_frequency!r} must be positive (rad/s)")
        M1, M2, M_lin, n_v = _matrices(M1, M2, M_lin)
        n_s = int(n_sines)
        dw = w_max / n_s
        frequencies = (np.arange(n_s) + rng.uniform(0.0, 1.0, size=(n_v, n_s))) * dw
        psd = dryden_psd(frequencies, length_scale, airspeed, component=component)
        amplitudes = np.sqrt(2.0 * psd * dw)
        phases = rng.uniform(0.0, 2.0 * np.pi, size=(n_v, n_s))
        raw = cls(np.zeros(n_v), amplitudes, frequencies, phases, M1, M2, M_lin)
        return raw._scaled(bounds)

    def _scaled(self, bounds: dict[str, float]) -> WindGust:
        """This gust times the largest factor that keeps every output within its bound."""
        thrust_env, torque_env, input_env = self.envelope()
        limits = np.concatenate(
            [
                np.full(1, bounds["bound"]),
                np.full(3, bounds["torque_bound"]),
                np.full(3, bounds["input_bound"]),
            ]
        )
        env = np.concatenate([np.atleast_1d(thrust_env), torque_env, input_env])
        active = env > 0
        scale = float(np.min(limits[active] / env[active])) if np.any(active) else 0.0
        return type(self)(
            self.static * scale, self.amplitudes * scale, self.frequencies, self.phases,
            self.M1, self.M2, self.M_lin,
        )  # fmt: skip

    @classmethod
    def zero(cls, n_v: int = 1) -> WindGust:
        """No wind (thesis defaults for ``M1``, ``M2``, ``M_lin``)."""
        return cls(
            np.zeros(n_v),
            np.zeros((n_v, 0)),
            np.zeros((n_v, 0)),
            np.zeros((n_v, 0)),
            np.ones((1, n_v)),
            np.ones((3, n_v)),
            np.ones((3, n_v)),
        )

    # --------------------------------------------------------------- evaluation
    def speed(self, t: float | np.ndarray) -> np.ndarray:
        """Wind speed ``v_d(t)`` of (3.18), shape ``t.shape + (n_v,)``."""
        t = np.asarray(t, dtype=float)[..., None, None]
        waves = self.amplitudes * np.sin(self.frequencies * t + self.phases)
        return self.static + waves.sum(axis=-1)

    def thrust(self, t: float | np.ndarray) -> np.ndarray:
        """Thrust disturbance ``T_d(t) = M1 v_d(t)`` (N) along ``z_B``, shape ``t.shape``."""
        return self.speed(t) @ self.M1[0]

    def torque(self, t: float | np.ndarray) -> np.ndarray:
        """Body torque disturbance ``tau_d(t) = M2 v_d(t)`` (N m), shape ``t.shape + (3,)``."""
        return self.speed(t) @ self.M2.T

    def force(self, t: float | np.ndarray, q: np.ndarray | None = None) -> np.ndarray:
        """Inertial force ``r(q) T_d(t)`` (N) for :func:`lossympc.models.quadrotor.f`.

        ``q`` (..., 3) is the attitude (broadcast against ``t``); ``None`` means level flight
        (``r = e3``).  Shape ``broadcast(t.shape, q.shape[:-1]) + (3,)``.
        """
        Td = np.asarray(self.thrust(t))[..., None]
        r = np.array([0.0, 0.0, 1.0]) if q is None else thrust_direction(q)
        return r * Td

    def input_disturbance(self, t: float | np.ndarray) -> np.ndarray:
        """Linear-model disturbance ``d(t) = M_lin v_d(t)`` in ``[theta^r, phi^r, u_T]``.

        The state disturbance of (3.22) is ``w_k = B d(t_k)``; shape ``t.shape + (3,)``.
        """
        return self.speed(t) @ self.M_lin.T

    def envelope(self) -> tuple[float, np.ndarray, np.ndarray]:
        """Worst-case ``(max|T_d|, max|tau_d| (3,), max|d| (3,))`` over all times."""
        env_v = np.abs(self.static) + np.abs(self.amplitudes).sum(axis=-1)
        return (
            float(np.abs(self.M1[0]) @ env_v),
            np.abs(self.M2) @ env_v,
            np.abs(self.M_lin) @ env_v,
        )


def steady_force_input(force: np.ndarray, params: QuadrotorParams | None = None) -> np.ndarray:
    """Input-channel equivalent ``d = [F_x / (m g), -F_y / (m g), F_z / (m K_T)]`` of a steady
    world-frame force ``F`` (3,) N on the linear model (3.21): ``B d`` is the acceleration
    ``F / m`` (input ``[theta^r, phi^r, u_T]``, sign of (3.15))."""
    p = params or QuadrotorParams()
    F = np.asarray(force, dtype=float).reshape(3)
    return np.array([F[0] / (p.mass * p.g), -F[1] / (p.mass * p.g), F[2] / (p.mass * p.K_T)])


def linear_wind_matrix(entry: str = "inputs", params: QuadrotorParams | None = None) -> np.ndarray:
    """``M_lin`` (3, 1) of one speed component for the reading ``entry`` (module docstring).

    Input channels ``[theta^r, phi^r, u_T]`` (rad, rad, thrust command): ``"inputs"`` gives
    ``[1, 1, 1]^T`` (``d = v_d`` in every channel), ``"thrust"`` gives
    ``[0, 0, 1 / (m K_T)]^T`` (``T_d`` in N as a thrust-command deviation, (3.13)-(3.14)).
    """
    p = params or QuadrotorParams()
    if entry == "inputs":
        return np.ones((3, 1))
    if entry == "thrust":
        return np.array([[0.0], [0.0], [1.0 / (p.mass * p.K_T)]])
    raise ValueError(
        f"entry = {entry!r}; pass one of {', '.join(repr(e) for e in WIND_ENTRIES)} "
        "(how the wind bound enters the linear model)"
    )


class LinearDisturbanceSet(NamedTuple):
    """``W = B [lower, upper]``: a box in input space mapped into the state space by ``B``."""

    lower: np.ndarray
    upper: np.ndarray
    B: np.ndarray

    def vertices(self) -> np.ndarray:
        """The ``2^m`` images ``B d`` of the box's corners, (2^m, n); W is their hull."""
        m = self.lower.shape[0]
        corners = np.array(
            [
                [self.upper[j] if (k >> j) & 1 else self.lower[j] for j in range(m)]
                for k in range(2**m)
            ]
        )
        return corners @ self.B.T

    def state_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Tightest box ``(lo, hi)`` in state space containing W."""
        Bp, Bn = np.clip(self.B, 0, None), np.clip(self.B, None, 0)
        return Bp @ self.lower + Bn @ self.upper, Bp @ self.upper + Bn @ self.lower


def linear_disturbance_set(B: np.ndarray, bound: float | np.ndarray) -> LinearDisturbanceSet:
    """Disturbance set of (3.22) entering through ``B``: ``W = B [-bound, bound]^m``.

    ``bound`` is ``T_d_bar`` (scalar) or one half-width per input channel (m,).
    """
    B = np.atleast_2d(np.asarray(B, dtype=float))
    m = B.shape[1]
    b = np.asarray(bound, dtype=float)
    if b.ndim == 0:
        b = np.full(m, float(b))
    if b.shape != (m,) or not np.all(np.isfinite(b)) or np.any(b < 0):
        raise ValueError(
            f"bound = {bound!r} must be a finite nonnegative scalar or {m} half-widths, one per "
            "column of B"
        )
    return LinearDisturbanceSet(-b, b.copy(), B.copy())


def _bounds(
    bound: float, torque_bound: float | None, input_bound: float | None
) -> dict[str, float]:
    bounds = {
        "bound": bound,
        "torque_bound": bound if torque_bound is None else torque_bound,
        "input_bound": bound if input_bound is None else input_bound,
    }
    for name, b in bounds.items():
        if not (math.isfinite(b) and b >= 0):
            raise ValueError(f"{name} = {b!r} must be a finite nonnegative number")
    return bounds


def _matrices(
    M1: np.ndarray | None, M2: np.ndarray | None, M_lin: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """``(M1, M2, M_lin, n_v)`` with the thesis' defaults for those not given."""
    given = [np.asarray(M, dtype=float) for M in (M1, M2, M_lin) if M is not None]
    n_v = given[0].shape[-1] if given and given[0].ndim == 2 else 1
    M1 = np.ones((1, n_v)) if M1 is None else M1
    M2 = np.ones((3, n_v)) if M2 is None else M2
    M_lin = np.ones((3, n_v)) if M_lin is None else M_lin
    return M1, M2, M_lin, n_v


def _readonly(a: np.ndarray, name: str) -> np.ndarray:
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains non-finite values; pass finite numbers")
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
