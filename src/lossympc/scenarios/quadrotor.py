"""Quadrotor scenarios (thesis chapter 3): the ``kind = "quadrotor"`` TOML schema.

A quadrotor scenario names an experiment of section 3.4 rather than a linear system::

    kind = "quadrotor"
    name = "thesis-ch3-tracking"
    description = "..."

    [control]
    scheme = "tube"        # "nominal" | "tube" | "lyapunov"
    N = 20                 # horizon in outer periods (default 20; the thesis gives none)
    tube_bound = 0.5       # optional: the tube's disturbance bound (input channels)
    offset_free = false    # true: disturbance estimator + target (nominal / tube only); the
                           # two keys below are ignored while it is false
    estimator_time_constant = 1.0  # offset_free only: s, pole exp(-dt / tau) of dhat
                                   # (default 1.0 nonlinear plant, 0.5 RotorPy)
    disturbance_bound = 0.3        # offset_free only: |dhat_j| clip (input channels)
    tube_eps = 1e-3        # tube only: relative accuracy of the eps-mRPI set Z
    lambda_p = 1.0         # lyapunov only: sliding surface s = lambda_p e_p + e_v (1/s)
    c_p = 1.0              # lyapunov only: reaching rate of (3.43) and (3.34e) (1/s)
    angle_limits = [2.0, 2.0, 2.0]  # |phi^r|, |theta^r|, |psi^r| <= (rad), Table 3.2

    [wind]
    bound = 0.5            # the thesis' T_d bar (N); RotorPy plant: wind speed bound (m/s)
    seed = 0               # wind realisation
    model = "gust"         # "gust" (3.18) | "dryden" (bounded Dryden turbulence)
    length_scale = 116.0   # dryden only: turbulence scale L (m)
    airspeed = 5.0         # dryden only: airspeed V (m/s); correlation time L / V
    mean = [4.0, -3.0, 0.0]  # steady wind on top of the gusts: nonlinear plant a force (N,
                             # world frame); RotorPy a wind velocity (m/s, world frame)
    entry = "inputs"       # how bound enters the linear model: "inputs" (every input
                           # channel, W = B box) | "thrust" (a force in N along z_B)

    [network]
    sensor = { model = "bounded", tau = 2, T = 3 }  # S-C link of the outer loop
                           # (lossy links need offset_free = true: the estimator predicts)

    [simulation]
    setup = "tracking"     # "regulation" (3.4.1: to the origin) | "tracking" (3.41)
    ratio = 1              # outer period / inner period, integer >= 1
    duration = 60.0        # s
    p0 = [11.0, 0.0, 20.0]
    v0 = [0.0, 2.0, 0.0]
    attitude = "smc"       # "smc" (sliding-mode inner loop) | "perfect" (q = q^r, 3.4.1)

    [plant]
    model = "nonlinear"    # "nonlinear" (3.9)-(3.10) | "rotorpy"
    vehicle = "hummingbird"  # "hummingbird" | "crazyflie" (rotorpy only)
    kinematics = "exact"   # "exact" Euler rates (3.6) | "small-angle" q' = omega (3.8)

    [inner]                # sliding-mode attitude loop (attitude = "smc" only)
    reference = "ramp"     # "ramp" (first-order hold) | "hold" (staircase) | "extrapolate"
    lambda_q = 20.0        # s_q = lambda_q e_q + e_omega (1/s)
    c_q = 40.0             # ds_q/dt = -c_q s_q - k_q sat(s_q / boundary) (1/s)
    k_q = 0.0
    boundary = 0.05

Defaults follow the setup: regulation starts at ``p0 = (0.5, 0.3, 0)``, ``v0 = 0`` with
perfect attitude for 10 s; tracking at ``p0 = (11, 0, 20)``, ``v0 = (0, 2, 0)`` with the
sliding-mode loop for 60 s.  The tube's disturbance bound defaults to ``wind.bound`` on the
nonlinear plant and to the RotorPy plant's own default on ``"rotorpy"`` (whose wind is a wind
speed, not a force).  With ``offset_free`` the tube's bound on the nonlinear plant defaults to
``wind.bound`` plus the largest input-channel component of ``wind.mean``
(:func:`lossympc.models.wind.steady_force_input`), and ``disturbance_bound`` to the tube's
bound (nonlinear plant) or to 40 % of each input channel's half-width (RotorPy,
:data:`lossympc.sim.rotorpy_plant.DISTURBANCE_FRACTION`).
The chapter-3 loop keys (``wind.entry``, ``plant.kinematics``, ``control.lambda_p``,
``control.c_p``, ``control.angle_limits``, ``[inner]``) apply to the nonlinear plant; their
defaults are the values the code used before they were keys.  ``lambda_p``/``c_p`` are read
by Lyapunov MPC only, ``tube_eps`` by tube MPC only, ``[inner]`` with ``attitude = "smc"``
only (ignored otherwise, so ``--set control.scheme=...`` keeps a scenario valid).
Errors are :class:`~lossympc.errors.ScenarioError` with one line naming
the key and the fix, as for the linear schema (:mod:`lossympc.scenarios.schema`).
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from lossympc.errors import ScenarioError
from lossympc.models.wind import DRYDEN_AIRSPEED, DRYDEN_LENGTH_SCALE, WIND_ENTRIES
from lossympc.network.channels import ChannelSpecError, channel_from_spec
from lossympc.scenarios.schema import _fail, _suggest, _unknown_key, _what

__all__ = [
    "ATTITUDES",
    "PLANTS",
    "QUADROTOR_SCHEMA",
    "QuadrotorScenario",
    "SCHEMES",
    "SETUPS",
    "VEHICLES",
    "is_quadrotor",
    "parse_quadrotor_scenario",
    "sensor_max_loss",
]

SCHEMES = ("nominal", "tube", "lyapunov")
SETUPS = ("regulation", "tracking")
ATTITUDES = ("smc", "perfect")
PLANTS = ("nonlinear", "rotorpy")
VEHICLES = ("hummingbird", "crazyflie")

#: Setup-dependent defaults of ``[simulation]`` (section 3.4.1 and 3.4.2).
SETUP_DEFAULTS: Mapping[str, Mapping[str, Any]] = MappingProxyType(
    {
        "regulation": MappingProxyType(
            {"p0": (0.5, 0.3, 0.0), "v0": (0.0, 0.0, 0.0), "duration": 10.0,
             "attitude": "perfect"}
        ),
        "tracking": MappingProxyType(
            {"p0": (11.0, 0.0, 20.0), "v0": (0.0, 2.0, 0.0), "duration": 60.0,
             "attitude": "smc"}
        ),
    }
)  # fmt: skip

_P_MAX, _V_MAX = 100.0, 10.0  # Table 3.2 state box half-widths


@dataclass(frozen=True)
class QKey:
    """One allowed key of the quadrotor schema.

    ``kind``: ``str``, ``choice``, ``int``, ``float``, ``bool``, ``vec3``, ``channel`` (a
    :func:`~lossympc.network.channels.channel_from_spec` table) or ``table``.  ``low``/``high``
    bound numbers (``low_open``: strictly greater than ``low``; for ``vec3`` ``low`` bounds
    every entry and ``high`` their magnitude); ``hint`` is an example.  ``meaning`` and
    ``units`` document the key in ``docs/scenario-schema.md`` (empty: see the module notes).
    """

    kind: str
    required: bool = False
    hint: str = ""
    default: Any = None
    choices: tuple[str, ...] = ()
    low: float | None = None
    low_open: bool = False
    high: float | None = None
    fields: Mapping[str, QKey] = field(default_factory=dict)
    meaning: str = ""
    units: str = ""


#: Wind models of ``wind.model`` (:mod:`lossympc.models.wind`).
WIND_MODELS = ("gust", "dryden")
#: ``plant.kinematics``: the nonlinear plant's Euler-rate map (TOML value -> model's name).
KINEMATICS: Mapping[str, str] = MappingProxyType({"exact": "exact", "small-angle": "small_angle"})
#: ``inner.reference``: shaping of the outer loop's (phi^r, theta^r) samples for the inner loop.
REFERENCE_MODES = ("ramp", "hold", "extrapolate")
#: Chapter-3 loop keys that only the nonlinear plant reads (refused on RotorPy).
NONLINEAR_ONLY = ("wind.entry", "plant.kinematics", "control.lambda_p", "control.c_p",
                  "control.angle_limits", "inner")  # fmt: skip

#: The quadrotor scenario schema (``kind = "quadrotor"``).
QUADROTOR_SCHEMA: Mapping[str, QKey] = MappingProxyType(
    {
        "kind": QKey("choice", True, 'kind = "quadrotor"', choices=("quadrotor",)),
        "name": QKey("str", hint='name = "my-quadrotor"'),
        "description": QKey("str", hint='description = "one line"', default=""),
        "control": QKey(
            "table", True, '[control] with scheme = "tube"',
            fields=MappingProxyType({
                "scheme": QKey("choice", True, 'scheme = "tube"', choices=SCHEMES),
                "N": QKey("int", hint="N = 20", default=20, low=1),
                "tube_bound": QKey("float", hint="tube_bound = 0.5", low=0.0, low_open=True),
                # offset-free action (issue 14); defaults keep the thesis scenarios unchanged
                "offset_free": QKey("bool", hint="offset_free = true", default=False),
                "estimator_time_constant": QKey("float", hint="estimator_time_constant = 1.0",
                                                low=0.0, low_open=True, high=1e3),
                "disturbance_bound": QKey("float", hint="disturbance_bound = 0.3", low=0.0,
                                          low_open=True),
                # chapter-3 loop parameters (issue 9); defaults are the code's, tested equal
                "tube_eps": QKey("float", hint="tube_eps = 1e-4", default=1e-3, low=0.0,
                                 low_open=True, high=0.5, meaning="tube only: relative accuracy "
                                 "ε of the ε-mRPI outer approximation Z (smaller: tighter Z, "
                                 "slower design)"),
                "lambda_p": QKey("float", hint="lambda_p = 2.0", default=1.0, low=0.0,
                                 low_open=True, high=1e3, units="1/s",
                                 meaning="lyapunov only: sliding-surface gain λ_p of s = λ_p "
                                 "(p - p^r) + (v - v^r) (3.28)/(3.42); not in the thesis"),
                "c_p": QKey("float", hint="c_p = 2.0", default=1.0, low=0.0, low_open=True,
                            high=1e3, units="1/s",
                            meaning="lyapunov only: reaching rate c_p of the auxiliary law "
                            "(3.43) and of the Lyapunov constraint (3.34e) s'(ds/dt) <= -c_p "
                            "||s||^2; not in the thesis"),
                "angle_limits": QKey("vec3", hint="angle_limits = [2.0, 2.0, 2.0]",
                                     default=[2.0, 2.0, 2.0], low=0.0, low_open=True,
                                     high=math.pi,
                                     units="rad",
                                     meaning="bounds |phi^r|, |theta^r|, |psi^r| on the "
                                     "reference attitude (Table 3.2): the linear schemes' input "
                                     "box U and Lyapunov MPC's (3.34d)"),
            }),
        ),
        "wind": QKey(
            "table", hint="[wind] with bound = 0.5, seed = 0",
            fields=MappingProxyType({
                "bound": QKey("float", hint="bound = 0.5", default=0.5, low=0.0),
                "seed": QKey("int", hint="seed = 0", default=0, low=0),
                "model": QKey("choice", hint='model = "dryden"', default="gust",
                              choices=WIND_MODELS),
                "length_scale": QKey("float", hint="length_scale = 116.0", low=0.0,
                                     low_open=True, high=1e5),
                "airspeed": QKey("float", hint="airspeed = 5.0", low=0.0, low_open=True,
                                 high=1e3),
                "mean": QKey("vec3", hint="mean = [2.0, 0.0, 0.0]"),
                "entry": QKey("choice", hint='entry = "thrust"', default="inputs",
                              choices=WIND_ENTRIES,
                              meaning="how wind.bound (T̄d) enters the linear model (DESIGN.md): "
                              "\"inputs\" = in every input channel, W = B [-T̄d, T̄d]^3 and "
                              "d = [1, 1, 1] v_d on the linear plant; \"thrust\" = a force in "
                              "N along z_B, W = B_z [-T̄d, T̄d] / (m K_T) and d = [0, 0, 1 / "
                              "(m K_T)] v_d, the linear version of the nonlinear plant's force "
                              "r(q) T_d (which both readings fly)"),
            }),
        ),
        "network": QKey(
            "table", hint='[network] with sensor = { model = "bounded", tau = 2, T = 3 }',
            fields=MappingProxyType({
                "sensor": QKey("channel", hint='sensor = { model = "bounded", tau = 2, T = 3 }'),
            }),
        ),
        "simulation": QKey(
            "table", True, '[simulation] with setup = "tracking"',
            fields=MappingProxyType({
                "setup": QKey("choice", True, 'setup = "tracking"', choices=SETUPS),
                "ratio": QKey("int", hint="ratio = 5", default=1, low=1),
                "duration": QKey("float", hint="duration = 60.0", low=0.0, low_open=True,
                                 high=86400.0),
                "p0": QKey("vec3", hint="p0 = [11.0, 0.0, 20.0]", high=_P_MAX),
                "v0": QKey("vec3", hint="v0 = [0.0, 2.0, 0.0]", high=_V_MAX),
                "attitude": QKey("choice", hint='attitude = "smc"', choices=ATTITUDES),
            }),
        ),
        "plant": QKey(
            "table", hint='[plant] with model = "nonlinear"',
            fields=MappingProxyType({
                "model": QKey("choice", hint='model = "rotorpy"', default="nonlinear",
                              choices=PLANTS),
                "vehicle": QKey("choice", hint='vehicle = "hummingbird"', choices=VEHICLES),
                "kinematics": QKey("choice", hint='kinematics = "small-angle"', default="exact",
                                   choices=tuple(KINEMATICS),
                                   meaning="nonlinear plant's Euler-rate map: \"exact\" q' = "
                                   "W(q)^-1 omega (inverse of (3.6), singular at |theta| = "
                                   "pi/2) or \"small-angle\" q' = omega ((3.8)/(3.10), the "
                                   "thesis' model; the inner loop then works in body rates)"),
            }),
        ),
        "inner": QKey(
            "table", hint="[inner] with reference = \"hold\"",
            meaning="the sliding-mode attitude loop (simulation.attitude = \"smc\"; ignored "
            "with perfect attitude)",
            fields=MappingProxyType({
                "reference": QKey("choice", hint='reference = "hold"', default="ramp",
                                  choices=REFERENCE_MODES,
                                  meaning="shaping of the outer loop's (phi^r, theta^r, psi^r) "
                                  "samples between outer updates: \"ramp\" = first-order hold "
                                  "reaching the new sample one outer period later, \"hold\" = "
                                  "staircase with zero rate, \"extrapolate\" = ramp from the "
                                  "new sample (see lossympc.control.attitude)"),
                "lambda_q": QKey("float", hint="lambda_q = 20.0", default=20.0, low=0.0,
                                 low_open=True, high=1e4, units="1/s",
                                 meaning="sliding-surface gain λ_q of s_q = λ_q e_q + e_omega "
                                 "(3.35), every axis; not in the thesis"),
                "c_q": QKey("float", hint="c_q = 40.0", default=40.0, low=0.0, low_open=True,
                            high=1e4, units="1/s",
                            meaning="reaching rate c_q of ds_q/dt = -c_q s_q (3.36)-(3.37), "
                            "every axis; not in the thesis"),
                "k_q": QKey("float", hint="k_q = 0.5", default=0.0, low=0.0, high=1e4,
                            units="rad/s^2",
                            meaning="switching gain k_q of the term -k_q sat(s_q / Phi) "
                            "(0: none)"),
                "boundary": QKey("float", hint="boundary = 0.05", default=0.05, low=0.0,
                                 low_open=True, high=1e3, units="rad/s",
                                 meaning="boundary-layer width Phi of sat(s_q / Phi)"),
            }),
        ),
    }
)  # fmt: skip


@dataclass(frozen=True, eq=False)
class QuadrotorScenario:
    """A validated quadrotor scenario; build it with :func:`lossympc.scenarios.load_scenario`.

    ``tube_bound`` is the tube design's disturbance bound (None: the plant's default, see the
    module docstring); ``offset_free``, ``estimator_time_constant`` (s), ``disturbance_bound``
    and ``estimator_time_constant`` (None: the plant's default) configure the offset-free
    outer loop; ``wind_mean`` (3,) is the steady wind
    (N on the nonlinear plant, m/s on RotorPy); ``sensor`` the S-C channel table or None;
    ``vehicle`` is None on the nonlinear plant.  Chapter-3 loop parameters (issue 9, keys in
    the module docstring): ``wind_entry`` (``"inputs"`` | ``"thrust"``), ``tube_eps``,
    ``lambda_p``/``c_p`` (Lyapunov MPC, 1/s), ``angle_limits`` (rad), ``kinematics`` (the
    model's name, ``"exact"`` | ``"small_angle"``), ``reference_mode`` and the sliding-mode
    gains ``lambda_q``, ``c_q`` (1/s), ``k_q``, ``smc_boundary``.  ``p0``/``v0`` are
    read-only (3,) arrays.  ``raw`` is the validated TOML dict (after overrides);
    ``source`` the built-in name or file path.  Run it with
    :func:`lossympc.sim.quadrotor_scenario.run_quadrotor_scenario`.
    """

    name: str
    description: str
    scheme: str
    N: int
    tube_bound: float | None
    wind_bound: float
    seed: int
    setup: str
    ratio: int
    duration: float
    p0: np.ndarray
    v0: np.ndarray
    attitude: str
    plant: str
    vehicle: str | None
    raw: dict[str, Any]
    source: str
    kind: str = "quadrotor"
    wind_model: str = "gust"
    wind_length_scale: float = DRYDEN_LENGTH_SCALE
    wind_airspeed: float = DRYDEN_AIRSPEED
    offset_free: bool = False
    estimator_time_constant: float | None = None
    disturbance_bound: float | None = None
    wind_mean: np.ndarray = field(default_factory=lambda: np.zeros(3))
    sensor: dict[str, Any] | None = None
    wind_entry: str = "inputs"
    tube_eps: float = 1e-3
    lambda_p: float = 1.0
    c_p: float = 1.0
    angle_limits: tuple[float, float, float] = (2.0, 2.0, 2.0)
    kinematics: str = "exact"
    reference_mode: str = "ramp"
    lambda_q: float = 20.0
    c_q: float = 40.0
    k_q: float = 0.0
    smc_boundary: float = 0.05

    @property
    def inner_dt(self) -> float:
        """The plant/inner-loop step (s): 0.02 (thesis) or RotorPy's 0.01."""
        return 0.01 if self.plant == "rotorpy" else 0.02

    @property
    def outer_dt(self) -> float:
        """The MPC's period ``ratio * inner_dt`` (s)."""
        return self.ratio * self.inner_dt

    @property
    def steps(self) -> int:
        """Number of inner steps of one run."""
        return int(round(self.duration / self.inner_dt))


def is_quadrotor(data: Mapping[str, Any]) -> bool:
    """Whether a scenario dict (as parsed from TOML) declares ``kind = "quadrotor"``."""
    return data.get("kind") == "quadrotor"


# --------------------------------------------------------------------------- conversion
def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _check_range(x: float, path: str, spec: QKey, what: str = "") -> None:
    if spec.low is not None and (x <= spec.low if spec.low_open else x < spec.low):
        op = ">" if spec.low_open else ">="
        raise _fail(path, f"must be {op} {spec.low:g}, got {x:g}", f"use a value {op} {spec.low:g}")
    if spec.high is not None and x > spec.high:
        raise _fail(path, f"must be <= {spec.high:g}, got {x:g}", f"use a value <= {spec.high:g}")


def _to_value(value: Any, path: str, spec: QKey) -> Any:
    if spec.kind == "str":
        if not isinstance(value, str):
            raise _fail(path, f"expected a string, got {_what(value)}", f"write e.g. {spec.hint}")
        return value
    if spec.kind == "choice":
        valid = ", ".join(f"'{c}'" for c in spec.choices)
        if not isinstance(value, str):
            raise _fail(path, f"expected a string, got {_what(value)}", f"use one of {valid}")
        if value not in spec.choices:
            guess = _suggest(value, list(spec.choices))
            hint = f"did you mean '{guess}'? " if guess else ""
            raise ScenarioError(f"{path}: unknown value {value!r}; {hint}valid values: {valid}",
                                path)  # fmt: skip
        return value
    if spec.kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and math.isfinite(value) and value.is_integer():
                fix = f"write it without a decimal point, e.g. {int(value)}"
            else:
                fix = f"write an integer, e.g. {spec.hint}"
            raise _fail(path, f"expected an integer, got {_what(value)}", fix)
        _check_range(value, path, spec)
        return int(value)
    if spec.kind == "float":
        x = _number(value, path, spec.hint)
        _check_range(x, path, spec)
        return x
    if spec.kind == "vec3":
        if not isinstance(value, list) or len(value) != 3:
            got = f"{len(value)} entries" if isinstance(value, list) else _what(value)
            raise _fail(path, f"expected 3 numbers (x, y, z), got {got}", f"write {spec.hint}")
        out = np.array([_number(v, f"{path}[{i}]", "0.0") for i, v in enumerate(value)])
        if spec.low is not None and np.any(out <= spec.low):
            i = int(np.argmin(out))
            raise _fail(f"{path}[{i}]", f"must be > {spec.low:g}, got {out[i]:g}",
                        f"use a value > {spec.low:g}")  # fmt: skip
        if spec.low is not None and spec.high is not None and np.any(out > spec.high):
            i = int(np.argmax(out))
            raise _fail(f"{path}[{i}]", f"must be <= {spec.high:g}, got {out[i]:g}",
                        f"use a value <= {spec.high:g}")  # fmt: skip
        if spec.low is None and spec.high is not None and np.any(np.abs(out) >= spec.high):
            i = int(np.argmax(np.abs(out)))
            raise _fail(
                f"{path}[{i}]",
                f"|{out[i]:g}| is outside the state box of Table 3.2 (|.| < {spec.high:g})",
                f"use a value strictly between -{spec.high:g} and {spec.high:g}",
            )
        out.setflags(write=False)
        return out
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise _fail(path, f"expected true or false, got {_what(value)}", f"write {spec.hint}")
        return value
    if spec.kind == "channel":
        if not isinstance(value, dict):
            raise _fail(path, f"expected a channel table, got {_what(value)}", f"write {spec.hint}")
        try:
            channel_from_spec(value)
        except ChannelSpecError as exc:
            raise _fail(path, str(exc), f"write e.g. {spec.hint}") from None
        return dict(value)
    raise AssertionError(spec.kind)  # pragma: no cover


def _number(value: Any, path: str, hint: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise _fail(path, f"expected a number, got {_what(value)}", f"write e.g. {hint}")
    if not math.isfinite(value):
        raise _fail(path, f"is {value}", "use a finite number (NaN and inf are not allowed)")
    return float(value)


def _convert(data: Any, fields: Mapping[str, QKey], path: str, hint: str) -> dict[str, Any]:
    if not isinstance(data, dict):
        raise _fail(path, f"expected a table, got {_what(data)}", f"write {hint}")
    where = f"in [{path}]" if path else "at the top level of a quadrotor scenario"
    for k in data:
        if k not in fields:
            raise _unknown_key(path, k, list(fields), where)
    for k, spec in fields.items():
        if spec.required and k not in data:
            raise _fail(_join(path, k), "missing", f"add {spec.hint}")
    out: dict[str, Any] = {}
    for k, value in data.items():
        spec, p = fields[k], _join(path, k)
        if spec.kind == "table":
            out[k] = _convert(value, spec.fields, p, spec.hint)
        else:
            out[k] = _to_value(value, p, spec)
    return out


def _check_semantics(typed: dict[str, Any]) -> None:
    control, wind = typed["control"], typed.get("wind", {})
    sim, plant = typed["simulation"], typed.get("plant", {})
    model = plant.get("model", "nonlinear")
    if model != "rotorpy" and "vehicle" in plant:
        raise _fail(
            "plant.vehicle",
            f"only applies to plant.model = 'rotorpy' (this plant is '{model}')",
            'remove it, or set plant.model = "rotorpy"',
        )
    if model == "rotorpy" and sim.get("attitude") == "perfect":
        raise _fail(
            "simulation.attitude",
            "'perfect' needs plant.model = 'nonlinear' (RotorPy flies its own attitude loop)",
            'use attitude = "smc" or set plant.model = "nonlinear"',
        )
    if wind.get("model", "gust") != "dryden":
        for key in ("length_scale", "airspeed"):
            if key in wind:
                raise _fail(
                    f"wind.{key}",
                    "only applies to wind.model = 'dryden'",
                    'remove it, or set wind.model = "dryden"',
                )
    _check_offset_free(control, typed.get("network", {}))
    if model == "rotorpy":
        for key in NONLINEAR_ONLY:
            section, _, name = key.partition(".")
            if (name in typed.get(section, {})) if name else section in typed:
                raise _fail(key, "only applies to plant.model = 'nonlinear' (RotorPy flies its "
                            "own attitude loop and wind model)",
                            'remove it, or set plant.model = "nonlinear"')  # fmt: skip
    if wind.get("entry", "inputs") != "inputs" and control.get("offset_free", False):
        raise _fail("wind.entry", "'thrust' is not available with control.offset_free = true "
                    "(the disturbance estimate lives in every input channel)",
                    'set wind.entry = "inputs" or control.offset_free = false')  # fmt: skip
    if wind.get("entry", "inputs") != "inputs" and "mean" in wind and np.any(wind["mean"] != 0):
        raise _fail("wind.mean", "a steady world-frame force is not a thrust along z_B, so "
                    "wind.entry = 'thrust' cannot cover it in the tube",
                    'remove wind.mean or set wind.entry = "inputs"')  # fmt: skip
    bound = wind.get("bound", QUADROTOR_SCHEMA["wind"].fields["bound"].default)
    if (control["scheme"] == "tube" and model == "nonlinear" and bound == 0
            and "tube_bound" not in control):  # fmt: skip
        raise _fail(
            "wind.bound",
            "is 0 but scheme 'tube' needs a positive disturbance bound for its tube",
            "set wind.bound > 0 or control.tube_bound > 0",
        )


def _check_offset_free(control: dict[str, Any], network: dict[str, Any]) -> None:
    on = control.get("offset_free", False)
    if on and control["scheme"] == "lyapunov":
        raise _fail(
            "control.offset_free",
            "applies to the linear schemes 'nominal' and 'tube' (Lyapunov MPC has no estimator)",
            'set offset_free = false or scheme = "tube"',
        )
    # estimator_time_constant / disturbance_bound are ignored while offset_free = false, so
    # that --set control.offset_free=false flies the baseline of an offset-free scenario
    sensor = network.get("sensor")
    if sensor is None:
        return
    channel = channel_from_spec(sensor)
    if channel.design_bounds == (1, 0) and channel.expected_drop_rate() == 0:
        return
    if not on:
        raise _fail(
            "network.sensor",
            "a lossy S-C link needs control.offset_free = true (its estimator predicts the "
            "state across lost packets)",
            'set control.offset_free = true or sensor = { model = "none" }',
        )
    if control["scheme"] == "tube" and channel.design_bounds is None:
        raise _fail(
            "network.sensor",
            f"model '{sensor['model']}' bounds no loss run, so the tube cannot cover it",
            'use a channel with a longest loss run (model = "bounded" with T, dos, trace)',
        )


def sensor_max_loss(scenario: QuadrotorScenario) -> int:
    """Longest S-C loss run the tube must cover (``T`` of the channel's design bounds; 0 for a
    perfect or absent link, or a channel with no bound)."""
    if scenario.sensor is None:
        return 0
    bounds = channel_from_spec(scenario.sensor).design_bounds
    return 0 if bounds is None else int(bounds[1])


# --------------------------------------------------------------------------- entry point
def parse_quadrotor_scenario(
    data: Mapping[str, Any], source: str = "<scenario>"
) -> QuadrotorScenario:
    """Validate a ``kind = "quadrotor"`` scenario dict and build a :class:`QuadrotorScenario`.

    Raises :class:`~lossympc.errors.ScenarioError` with a one-line message prefixed by
    ``source``.
    """
    raw = copy.deepcopy(dict(data))
    try:
        typed = _convert(raw, QUADROTOR_SCHEMA, "", 'kind = "quadrotor"')
        _check_semantics(typed)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}", key=exc.key) from None
    control, wind = typed["control"], typed.get("wind", {})
    sim, plant = typed["simulation"], typed.get("plant", {})
    cf, wf = QUADROTOR_SCHEMA["control"].fields, QUADROTOR_SCHEMA["wind"].fields
    sf = QUADROTOR_SCHEMA["simulation"].fields
    setup = sim["setup"]
    model = plant.get("model", "nonlinear")
    defaults = SETUP_DEFAULTS[setup]

    def vec(key: str) -> np.ndarray:
        if key in sim:
            return sim[key]
        a = np.array(defaults[key], dtype=float)
        a.setflags(write=False)
        return a

    attitude = sim.get("attitude", "smc" if model == "rotorpy" else defaults["attitude"])
    default_name = Path(source).stem if source.endswith(".toml") else source
    return QuadrotorScenario(
        name=typed.get("name", default_name),
        description=typed.get("description", ""),
        scheme=control["scheme"],
        N=control.get("N", cf["N"].default),
        tube_bound=control.get("tube_bound"),
        wind_bound=wind.get("bound", wf["bound"].default),
        seed=wind.get("seed", wf["seed"].default),
        wind_model=wind.get("model", wf["model"].default),
        wind_length_scale=wind.get("length_scale", DRYDEN_LENGTH_SCALE),
        wind_airspeed=wind.get("airspeed", DRYDEN_AIRSPEED),
        setup=setup,
        ratio=sim.get("ratio", sf["ratio"].default),
        duration=sim.get("duration", defaults["duration"]),
        p0=vec("p0"),
        v0=vec("v0"),
        attitude=attitude,
        plant=model,
        vehicle=plant.get("vehicle", "hummingbird") if model == "rotorpy" else None,
        raw=raw,
        source=source,
        offset_free=control.get("offset_free", False),
        estimator_time_constant=control.get("estimator_time_constant"),
        disturbance_bound=control.get("disturbance_bound"),
        wind_mean=wind["mean"] if "mean" in wind else _zero3(),
        sensor=typed.get("network", {}).get("sensor"),
        **_loop_parameters(typed),
    )


def _loop_parameters(typed: dict[str, Any]) -> dict[str, Any]:
    """The chapter-3 loop fields of :class:`QuadrotorScenario` (schema defaults when absent)."""

    def get(section: str, key: str) -> Any:
        value = typed.get(section, {}).get(key)
        return QUADROTOR_SCHEMA[section].fields[key].default if value is None else value

    return {
        "wind_entry": get("wind", "entry"),
        "tube_eps": float(get("control", "tube_eps")),
        "lambda_p": float(get("control", "lambda_p")),
        "c_p": float(get("control", "c_p")),
        "angle_limits": tuple(float(v) for v in get("control", "angle_limits")),
        "kinematics": KINEMATICS[get("plant", "kinematics")],
        "reference_mode": get("inner", "reference"),
        "lambda_q": float(get("inner", "lambda_q")),
        "c_q": float(get("inner", "c_q")),
        "k_q": float(get("inner", "k_q")),
        "smc_boundary": float(get("inner", "boundary")),
    }


def _zero3() -> np.ndarray:
    a = np.zeros(3)
    a.setflags(write=False)
    return a
