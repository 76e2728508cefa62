"""Build a scenario for your own system from NumPy arrays or a python-control ``StateSpace``.

The builders write the same dict a TOML scenario file gives (:func:`scenario_data`) and
pass it through :func:`~lossympc.scenarios.schema.parse_scenario`, so validation and its
one-line :class:`~lossympc.errors.ScenarioError` messages are those of a TOML file; a
message names the builder argument and the scenario key, e.g. ``argument B (system.B)``.

Model (discrete time, step index ``k``, sampling period ``dt`` seconds)::

    x[k+1] = A x[k] + B u[k] + w[k],   w[k] in W
    y[k]   = C x[k] + v[k],            v[k] in V        (no feedthrough: D = 0)
    x[k] in X,  u[k] in U

Sign convention: lossympc writes ``u = K x`` and the observer error matrix ``A + L C``.
Gains from python-control (``control.dlqr``, ``control.place``, ...) use ``u = -K x`` and
``A - L C``; pass them with ``gain_convention="python-control"`` and they are negated
(see :mod:`lossympc.control.conventions`). The resulting :class:`Scenario` always holds
lossympc-convention gains.

python-control is optional: only :func:`scenario_from_statespace` imports it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from lossympc.control.conventions import check_convention, from_convention
from lossympc.errors import ScenarioError
from lossympc.scenarios.scenario import Scenario
from lossympc.scenarios.schema import parse_scenario
from lossympc.sets.polytope import Polytope
from lossympc.sets.zonotope import Zonotope

__all__ = ["scenario_data", "scenario_from_arrays", "scenario_from_statespace"]

#: Builder argument -> scenario key it fills.
ARGUMENT_KEYS: Mapping[str, str] = {
    "name": "name",
    "description": "description",
    "scheme": "scheme",
    "A": "system.A",
    "B": "system.B",
    "C": "system.C",
    "W": "sets.W",
    "V": "sets.V",
    "X": "sets.X",
    "U": "sets.U",
    "E0": "sets.E0",
    "sensor": "network.sensor",
    "actuator": "network.actuator",
    "Q": "design.Q",
    "R": "design.R",
    "N": "design.N",
    "K": "design.K",
    "L": "design.L",
    "Qo": "design.Qo",
    "Ro": "design.Ro",
    "erpi_tau": "design.erpi_tau",
    "x0": "simulation.x0",
    "e0": "simulation.e0",
    "steps": "simulation.steps",
    "seed": "simulation.seed",
    "disturbance": "simulation.disturbance",
    "noise": "simulation.noise",
}

_MATRICES = ("A", "B", "C", "Q", "R", "K", "L", "Qo", "Ro")
_VECTORS = ("x0", "e0")
_SETS = ("W", "V", "X", "U", "E0")
_CHANNELS = ("sensor", "actuator")
_SET_FORMS = (
    "a lossympc Polytope or Zonotope, a (lower, upper) pair of arrays, "
    "or a dict {'lower': ..., 'upper': ...} / {'A': ..., 'b': ...}"
)


def _err(arg: str, problem: str, fix: str, source: str) -> ScenarioError:
    key = ARGUMENT_KEYS.get(arg)
    where = f"argument {arg} ({key})" if key and key != arg else f"argument {arg}"
    return ScenarioError(f"{source}: {where}: {problem}; {fix}", key=key)


def _is_statespace(value: Any) -> bool:
    return all(hasattr(value, a) for a in ("A", "B", "C", "D")) and hasattr(value, "dt")


def _plain(value: Any) -> Any:
    """NumPy arrays and scalars to nested lists and Python numbers (what TOML gives)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return value


def _array(value: Any, arg: str, source: str) -> np.ndarray:
    if _is_statespace(value):
        raise _err(
            arg,
            "is a state-space system, not an array",
            "build from a python-control StateSpace with scenario_from_statespace(sys, ...)",
            source,
        )
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise _err(
            arg, f"cannot be read as an array of numbers ({exc})", "give a NumPy array", source
        ) from None


def _matrix(value: Any, arg: str, source: str) -> list[list[float]]:
    a = _array(value, arg, source)
    if a.ndim == 0:
        a = a.reshape(1, 1)
    if a.ndim != 2:
        fix = (
            "give a 2-D array: np.atleast_2d(v) for a row, v.reshape(-1, 1) for a column"
            if a.ndim == 1
            else "give a 2-D array"
        )
        raise _err(arg, f"expected a 2-D array (a matrix), got shape {a.shape}", fix, source)
    if a.size == 0:
        raise _err(arg, f"is empty (shape {a.shape})", "give at least one row and column", source)
    return a.tolist()


def _vector(value: Any, arg: str, source: str) -> list[float]:
    a = _array(value, arg, source)
    if a.ndim == 0:
        a = a.reshape(1)
    if a.ndim == 2 and 1 in a.shape:
        a = a.reshape(-1)
    if a.ndim != 1:
        raise _err(
            arg, f"expected a 1-D array (n entries), got shape {a.shape}", "ravel it", source
        )
    return a.tolist()


def _box_of(P: Polytope) -> tuple[np.ndarray, np.ndarray] | None:
    """``(lower, upper)`` when ``P`` is an axis-aligned box, else ``None``."""
    if np.all(np.count_nonzero(P.A, axis=1) == 1):
        try:
            return P.bounding_box()
        except ValueError:
            return None
    return None


def _set(value: Any, arg: str, source: str) -> dict[str, Any]:
    if isinstance(value, Zonotope):
        G = value.G
        if G.shape[1] == 0 or np.all(np.count_nonzero(G, axis=0) == 1):
            lo, up = value.bounding_box()  # an axis-aligned box (or a point)
            return {"lower": lo.tolist(), "upper": up.tolist()}
        try:
            value = value.to_polytope()
        except ValueError as exc:
            raise _err(
                arg, str(exc), "give a Polytope outer approximation instead", source
            ) from None
    if isinstance(value, Polytope):
        box = _box_of(value)
        if box is not None:
            return {"lower": box[0].tolist(), "upper": box[1].tolist()}
        return {"A": value.A.tolist(), "b": value.b.tolist()}
    if isinstance(value, Mapping):
        table = _plain(value)
        for k in ("lower", "upper", "b"):
            if k in table:
                table[k] = _vector(table[k], f"{arg}", source)
        if "A" in table:
            table["A"] = _matrix(table["A"], arg, source)
        return table
    if isinstance(value, tuple | list) and len(value) == 2:
        lo, up = (_vector(v, arg, source) for v in value)
        return {"lower": lo, "upper": up}
    raise _err(arg, f"expected a set, got {type(value).__name__}", f"give {_SET_FORMS}", source)


def _channel(value: Any, arg: str, source: str) -> dict[str, Any]:
    if hasattr(value, "to_table") and callable(value.to_table):
        value = value.to_table()
    if isinstance(value, str):
        value = {"model": value}
    if not isinstance(value, Mapping):
        raise _err(
            arg,
            f"expected a channel, got {type(value).__name__}",
            'give a dict like {"model": "bounded", "tau": 2, "T": 3} or an object with a '
            "to_table() method (e.g. lossympc.network.spec.ChannelSpec)",
            source,
        )
    return _plain(value)


def _integer(value: Any) -> Any:
    if isinstance(value, np.integer):
        return int(value)
    return _plain(value)


def scenario_data(
    A: Any,
    B: Any,
    C: Any = None,
    D: Any = None,
    *,
    scheme: str,
    W: Any,
    X: Any,
    U: Any,
    Q: Any,
    R: Any,
    N: int,
    x0: Any,
    V: Any = None,
    E0: Any = None,
    e0: Any = None,
    sensor: Any = None,
    actuator: Any = None,
    K: Any = None,
    L: Any = None,
    Qo: Any = None,
    Ro: Any = None,
    erpi_tau: int | None = None,
    steps: int = 50,
    seed: int | None = None,
    disturbance: str = "uniform",
    noise: str = "box",
    gain_convention: str = "lossympc",
    name: str = "my-system",
    description: str = "",
    source: str = "scenario_data",
) -> dict[str, Any]:
    """The scenario dict (what a TOML scenario file parses to) for the given arrays.

    Takes the arguments of :func:`scenario_from_arrays` (except ``dt``) and returns plain
    nested lists, numbers and strings, ``K`` and ``L`` already in lossympc's convention.
    It is not validated yet: :func:`~lossympc.scenarios.schema.parse_scenario` does that
    (or write it to a TOML file). Raises :class:`ScenarioError` for arguments that cannot
    be written as a scenario (a 1-D matrix, an object that is not a set, ``D != 0``, an
    unknown ``gain_convention``).
    """
    try:
        convention = check_convention(gain_convention)
    except ValueError as exc:
        raise ScenarioError(f"{source}: argument {exc}", key=None) from None
    given = {
        "A": A, "B": B, "C": C, "Q": Q, "R": R, "K": K, "L": L, "Qo": Qo, "Ro": Ro,
        "x0": x0, "e0": e0, "W": W, "V": V, "X": X, "U": U, "E0": E0,
        "sensor": sensor, "actuator": actuator,
    }  # fmt: skip
    conv: dict[str, Any] = {}
    for arg, value in given.items():
        if value is None:
            continue
        if arg in _MATRICES:
            conv[arg] = _matrix(value, arg, source)
        elif arg in _VECTORS:
            conv[arg] = _vector(value, arg, source)
        elif arg in _SETS:
            conv[arg] = _set(value, arg, source)
        else:
            conv[arg] = _channel(value, arg, source)
    if D is not None:
        d = _array(D, "D", source)
        if d.size and np.any(d != 0):
            raise _err(
                "D",
                f"is nonzero (max |D| = {float(np.abs(d).max()):.3g}); lossympc models "
                "y = C x + v without feedthrough",
                "remove the direct term (e.g. measure before the input acts, or add a "
                "state for it) and pass D = 0 or None",
                source,
            )
        if d.size and "C" in conv and "B" in conv:
            want = (len(conv["C"]), len(conv["B"][0]))
            if d.ndim == 2 and d.shape != want:
                raise _err(
                    "D",
                    f"has shape {d.shape} but C and B give {want}",
                    "give D one row per output and one column per input, or None",
                    source,
                )
    for arg in ("K", "L"):
        if arg in conv:
            conv[arg] = from_convention(conv[arg], convention).tolist()
    data: dict[str, Any] = {"name": name, "description": description, "scheme": scheme}
    data["system"] = {k: conv[k] for k in ("A", "B", "C") if k in conv}
    data["sets"] = {k: conv[k] for k in _SETS if k in conv}
    network = {k: conv[k] for k in _CHANNELS if k in conv}
    if network:
        data["network"] = network
    design: dict[str, Any] = {k: conv[k] for k in ("Q", "R") if k in conv}
    design["N"] = _integer(N)
    for k in ("K", "L", "Qo", "Ro"):
        if k in conv:
            design[k] = conv[k]
    if erpi_tau is not None:
        design["erpi_tau"] = _integer(erpi_tau)
    data["design"] = design
    sim: dict[str, Any] = {"x0": conv.get("x0", x0), "steps": _integer(steps)}
    if "e0" in conv:
        sim["e0"] = conv["e0"]
    if seed is not None:
        sim["seed"] = _integer(seed)
    sim["disturbance"] = disturbance
    if noise != "box":
        sim["noise"] = noise
    data["simulation"] = sim
    return data


def _argument_of(key: str | None) -> str | None:
    if key is None:
        return None
    best = None
    for arg, k in ARGUMENT_KEYS.items():
        if (key == k or key.startswith(k + ".") or key.startswith(k + "[")) and (
            best is None or len(k) > len(ARGUMENT_KEYS[best])
        ):
            best = arg
    return best


def _parse(data: dict[str, Any], source: str) -> Scenario:
    try:
        return parse_scenario(data, source=source)
    except ScenarioError as exc:
        msg, key = str(exc), exc.key
        rest = msg.removeprefix(f"{source}: ")
        arg = _argument_of(key)
        if arg is None or key is None:
            raise
        rest = rest.removeprefix(f"{key}: ")
        if rest.startswith("missing") and "; add " in rest:
            rest = rest[: rest.rindex("; add ")] + f"; pass {arg}=..."
        where = f"argument {arg} ({key})" if key != arg else f"argument {arg}"
        raise ScenarioError(f"{source}: {where}: {rest}", key=key) from None


def _rho(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


def _check_gain_signs(sc: Scenario, convention: str, source: str) -> None:
    """Refuse a K (L) that does not make A + B K (A + L C) Schur, with a hint when the
    negated gain would: the caller most likely used the other sign convention."""
    other = "python-control" if convention == "lossympc" else "lossympc"
    style = {
        "lossympc": "u = K x, A + L C",
        "python-control": "u = -K x, A - L C, as control.dlqr and control.place give",
    }
    checks = []
    if sc.K is not None:
        checks.append(("K", sc.A + sc.B @ sc.K, sc.A - sc.B @ sc.K, "A + B K"))
    if sc.L is not None and sc.C is not None:
        checks.append(("L", sc.A + sc.L @ sc.C, sc.A - sc.L @ sc.C, "A + L C"))
    for arg, closed, flipped, what in checks:
        r = _rho(closed)
        if r < 1:
            continue
        r_flip = _rho(flipped)
        how = f"{arg} as given" if convention == "lossympc" else f"{arg} = minus the given gain"
        problem = (
            f"does not stabilize: the spectral radius of {what} is {r:.4g} >= 1 "
            f"({how}, gain_convention={convention!r}: {style[convention]})"
        )
        if r_flip < 1:
            raise _err(
                arg,
                f"{problem}, but the opposite sign gives {r_flip:.4g} < 1",
                f"did you pass a {other} gain ({style[other]})? use gain_convention={other!r}",
                source,
            )
        raise _err(
            arg, problem, f"give a stabilizing gain, or leave {arg} out to have it designed", source
        )


def _check_dt(dt: Any, source: str) -> float | None:
    if dt is None:
        return None
    if isinstance(dt, bool) or not isinstance(dt, int | float | np.integer | np.floating):
        raise _err("dt", f"expected a number of seconds, got {type(dt).__name__}", "e.g. dt=0.1",
                   source)  # fmt: skip
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise _err("dt", f"must be a finite sampling period > 0 s, got {dt}", "e.g. dt=0.1", source)
    return dt


def scenario_from_arrays(
    A: Any,
    B: Any,
    C: Any = None,
    D: Any = None,
    *,
    scheme: str,
    W: Any,
    X: Any,
    U: Any,
    Q: Any,
    R: Any,
    N: int,
    x0: Any,
    dt: float | None = None,
    V: Any = None,
    E0: Any = None,
    e0: Any = None,
    sensor: Any = None,
    actuator: Any = None,
    K: Any = None,
    L: Any = None,
    Qo: Any = None,
    Ro: Any = None,
    erpi_tau: int | None = None,
    steps: int = 50,
    seed: int | None = None,
    disturbance: str = "uniform",
    noise: str = "box",
    gain_convention: str = "lossympc",
    name: str = "my-system",
    description: str = "",
) -> Scenario:
    """A validated :class:`Scenario` for ``x+ = A x + B u + w``, ``y = C x + v``.

    Parameters
    ----------
    A : array_like, (n, n)
        Discrete-time state matrix (one step of ``dt`` seconds).
    B : array_like, (n, m)
        Input matrix. ``u`` enters in its own units (SI).
    C : array_like, (p, n), optional
        Output matrix; needed by the output-feedback schemes (``"output-feedback-tube"``,
        ``"dropout-output-feedback"``). State-feedback schemes measure ``x`` itself.
    D : array_like, (p, m), optional
        Must be ``None`` or all zeros: lossympc has no feedthrough.
    scheme : {"nominal", "tube", "output-feedback-tube", "dropout-output-feedback"}
    W : set, dimension n
        Process disturbance set (``w[k] in W``), in state units per step.
    X : set, dimension n
        State constraint set.
    U : set, dimension m
        Input constraint set.
    Q : array_like, (n, n)
        Stage state weight, symmetric positive semidefinite (cost ``x'Qx + u'Ru``).
    R : array_like, (m, m)
        Stage input weight, symmetric positive definite; a number for one input.
    N : int
        Prediction horizon in steps (>= 1).
    x0 : array_like, (n,)
        Initial state of the simulated plant.
    dt : float, optional
        Sampling period in seconds, kept as ``Scenario.dt`` (the design does not use it;
        :func:`lossympc.control.interop.to_statespace` can).
    V : set, dimension p, optional
        Measurement noise set (``v[k] in V``); needed by the output-feedback schemes.
    E0 : set, dimension n, optional
        Set of initial estimation errors the design must cover.
    e0 : array_like, (n,), optional
        Initial estimation error ``x0 - xhat0`` of the simulation.
    sensor, actuator : dict, object with ``to_table()``, or str, optional
        The S-C and C-A channels, e.g. ``{"model": "bounded", "tau": 2, "T": 3}``
        (``tau``: shortest run of deliveries, ``T``: longest run of losses, in steps), a
        channel spec object with ``to_table()``, or a model name such as ``"none"``.
        Missing: a perfect link.
    K : array_like, (m, n), optional
        Feedback gain, in ``gain_convention``. Left out: designed (LQR of ``Q``, ``R`` or
        the scheme's gain search).
    L : array_like, (n, p), optional
        Observer gain, in ``gain_convention``. Left out: designed.
    Qo, Ro : array_like, (n, n) and (p, p), optional
        Observer weights for a dual-Riccati ``L``.
    erpi_tau : int, optional
        Dwell time of the ERPI set S (see :mod:`lossympc.control.design`).
    steps : int
        Steps per simulated episode.
    seed : int, optional
        Base seed of the simulation.
    disturbance : {"uniform", "worst"}
        How the simulation draws ``w`` and ``v`` from ``W`` and ``V``.
    noise : {"box", "ball"}
        Draw ``w``, ``v`` from the sets as given, or from the largest 2-norm ball inside
        each (``simulation.noise``).
    gain_convention : {"lossympc", "python-control"}
        ``"lossympc"``: ``K``, ``L`` mean ``u = K x`` and observer error ``A + L C``.
        ``"python-control"``: they mean ``u = -K x`` and ``A - L C`` (``control.dlqr``,
        ``control.place``, ``control.dlqe``) and are negated here.
    name, description : str
        Shown in reports and results.

    A set is a :class:`~lossympc.sets.polytope.Polytope`, a
    :class:`~lossympc.sets.zonotope.Zonotope`, a ``(lower, upper)`` pair of arrays (a box),
    or the TOML form as a dict (``{"lower": ..., "upper": ...}`` or ``{"A": ..., "b": ...}``
    meaning ``{x : A x <= b}``).

    Returns
    -------
    Scenario
        With ``K`` and ``L`` in lossympc's convention (``u = K x``, ``A + L C``) and ``dt``.
        Pass it to :func:`lossympc.control.design.design_from_scenario` and
        :func:`lossympc.sim.linear.simulate`.

    Raises
    ------
    ScenarioError
        One line naming the argument and its scenario key, e.g. ``argument B (system.B):
        has 3 rows but A has 4; ...``; also when a given ``K`` or ``L`` does not stabilize,
        with a hint when the other ``gain_convention`` would.
    """
    source = "scenario_from_arrays"
    dt = _check_dt(dt, source)
    data = scenario_data(
        A, B, C, D, scheme=scheme, W=W, X=X, U=U, Q=Q, R=R, N=N, x0=x0, V=V, E0=E0, e0=e0,
        sensor=sensor, actuator=actuator, K=K, L=L, Qo=Qo, Ro=Ro, erpi_tau=erpi_tau,
        steps=steps, seed=seed, disturbance=disturbance, noise=noise,
        gain_convention=gain_convention,
        name=name, description=description, source=source,
    )  # fmt: skip
    sc = _parse(data, source)
    _check_gain_signs(sc, gain_convention, source)
    return dataclasses.replace(sc, dt=dt)


def scenario_from_statespace(sys: Any, *, dt: float | None = None, **options: Any) -> Scenario:
    """A validated :class:`Scenario` from a python-control ``StateSpace``.

    Parameters
    ----------
    sys : control.StateSpace
        ``x+ = A x + B u``, ``y = C x + D u`` with ``D = 0`` (refused otherwise). Discrete
        time: ``A, B, C`` are used as they are and ``dt`` is ``sys.dt`` (seconds; ``None``
        when ``sys.dt is True``, i.e. an unspecified period). Continuous time
        (``sys.dt == 0``): refused unless ``dt`` is given, then discretized by zero-order
        hold with ``control.c2d(sys, dt, "zoh")``.
    dt : float, optional
        Sampling period in seconds: the ZOH period for a continuous ``sys``; for a discrete
        ``sys`` it must equal ``sys.dt`` (or fill in an unspecified one).
    **options
        Every keyword argument of :func:`scenario_from_arrays` except ``A``, ``B``, ``C``,
        ``D`` and ``dt``: ``scheme``, ``W``, ``X``, ``U``, ``Q``, ``R``, ``N``, ``x0`` (all
        required), ``V``, ``sensor``, ``K``, ``L``, ``gain_convention``, ... in the state
        coordinates of ``sys``.

    Returns
    -------
    Scenario
        As :func:`scenario_from_arrays` (gains in lossympc's convention, ``u = K x``).

    Raises
    ------
    ImportError
        python-control is not installed (``pip install lossympc[control]``).
    ScenarioError
        ``sys`` is not a StateSpace, is continuous without ``dt``, has ``D != 0``, or has
        an unspecified time base; or any argument is invalid (as in
        :func:`scenario_from_arrays`).
    """
    from lossympc.control.interop import require_control

    control = require_control()
    source = "scenario_from_statespace"
    for arg in ("A", "B", "C", "D"):
        if arg in options:
            raise _err(arg, "is taken from sys", f"remove {arg}=, or use scenario_from_arrays",
                       source)  # fmt: skip
    if not isinstance(sys, control.StateSpace):
        kind = type(sys).__name__
        fix = (
            "convert it with control.ss(sys) and give X, W, x0 ... in that realization's "
            "state coordinates"
            if isinstance(sys, control.LTI)
            else "give a control.StateSpace, or use scenario_from_arrays(A, B, C, ...)"
        )
        raise _err("sys", f"expected a control.StateSpace, got {kind}", fix, source)
    dt = _check_dt(dt, source)
    if np.any(np.asarray(sys.D) != 0):
        raise _err(
            "sys",
            f"has a nonzero D (max |D| = {float(np.abs(sys.D).max()):.3g}); lossympc models "
            "y = C x + v without feedthrough",
            "remove the direct term (e.g. add a state for it) so that D = 0",
            source,
        )
    if sys.dt is None:
        raise _err(
            "sys",
            "has an unspecified time base (dt=None)",
            "build it with control.ss(A, B, C, 0, dt) for discrete time, or dt=0 for "
            "continuous time and pass dt= here to discretize",
            source,
        )
    if sys.isctime(strict=True):
        if dt is None:
            raise _err(
                "sys",
                "is continuous-time; lossympc designs discrete-time controllers",
                "discretize it first (control.c2d(sys, dt)) or pass dt= (seconds) to "
                "discretize by zero-order hold",
                source,
            )
        sys = control.c2d(sys, dt, method="zoh")
    elif sys.dt is not True:
        if dt is not None and not math.isclose(dt, float(sys.dt), rel_tol=1e-12):
            raise _err(
                "dt",
                f"is {dt} s but sys is discrete with dt = {sys.dt} s",
                "leave dt out (it is taken from sys), or resample sys first",
                source,
            )
        dt = float(sys.dt)
    A, B, C = (np.asarray(M, dtype=float) for M in (sys.A, sys.B, sys.C))
    opts = dict(options)
    data_opts = {k: v for k, v in opts.items() if k != "name"}
    try:
        data = scenario_data(A, B, C, name=opts.get("name", "my-system"), source=source,
                             **data_opts)  # fmt: skip
    except TypeError as exc:
        raise ScenarioError(
            f"{source}: {exc}; see scenario_from_arrays for the arguments"
        ) from None
    sc = _parse(data, source)
    _check_gain_signs(sc, opts.get("gain_convention", "lossympc"), source)
    return dataclasses.replace(sc, dt=dt)
