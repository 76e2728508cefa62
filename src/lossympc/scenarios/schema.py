"""Scenario schema: the one table of allowed keys, and the validation of a scenario dict.

To add a key, add a :class:`Key` to :data:`SCHEMA` (channel models and their keys live in
:data:`lossympc.network.spec.CHANNEL_MODELS`) and, if it should be a typed attribute, a field to
:class:`~lossympc.scenarios.scenario.Scenario` filled in :func:`parse_scenario`.

Shapes are written with the symbols ``n`` (states: rows of ``system.A``), ``m`` (inputs:
columns of ``system.B``) and ``p`` (outputs: rows of ``system.C``); a key whose shape uses
``p`` needs ``system.C``.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from lossympc.errors import ScenarioError
from lossympc.models.lti import undetectable_modes, unstabilizable_modes
from lossympc.network.spec import ChannelSpec
from lossympc.scenarios.scenario import Scenario
from lossympc.sets.polytope import Polytope

#: Control schemes and whether each one is output feedback (needs ``system.C`` and ``sets.V``).
SCHEMES: Mapping[str, bool] = MappingProxyType(
    {
        "nominal": False,
        "tube": False,
        "output-feedback-tube": True,
        "dropout-output-feedback": True,
    }
)

DISTURBANCES = ("uniform", "worst")
#: Which set ``simulation.noise`` draws w and v from (:mod:`lossympc.sim.linear`).
NOISES = ("box", "ball")


@dataclass(frozen=True)
class Key:
    """One allowed key.

    ``kind`` is one of ``str``, ``choice``, ``int``, ``prob``, ``matrix``, ``vector``, ``bits``,
    ``set``, ``channel``, ``table``. ``shape`` gives the expected shape in symbols (a set's or
    vector's dimension is a 1-tuple). ``prop`` is ``"psd"`` (symmetric positive semidefinite) or
    ``"pd"`` (symmetric positive definite). ``hint`` is an example used in error messages.
    For the reference (``docs/scenario-schema.md``): ``meaning`` says what the key is,
    ``units`` its units, ``schemes`` the schemes that read it (empty: every scheme) and
    ``default_text`` what an absent key means when that is not the literal ``default``.
    """

    kind: str
    required: bool = False
    hint: str = ""
    default: Any = None
    minimum: int | None = None
    choices: tuple[str, ...] = ()
    shape: tuple[str, ...] | None = None
    prop: str | None = None
    fields: Mapping[str, Key] = field(default_factory=dict)
    meaning: str = ""
    units: str = ""
    schemes: tuple[str, ...] = ()
    default_text: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", MappingProxyType(dict(self.fields)))


_SET_HINT = "{ lower = [...], upper = [...] } or { A = [[...]], b = [...] }"
_OF = ("output-feedback-tube", "dropout-output-feedback")
_DROP = ("dropout-output-feedback",)
_STATE = "units of x"


def _set(required: bool, shape: str, meaning: str, units: str, **kw: Any) -> Key:
    return Key("set", required, _SET_HINT, shape=(shape,), meaning=meaning, units=units, **kw)


def _channel(link: str) -> Key:
    name = "sensor-to-controller (S-C)" if link == "sensor" else "controller-to-actuator (C-A)"
    return Key(
        "channel",
        hint=f'{link} = {{ model = "none" }}',
        default_text='{ model = "none" } (lossless)',
        meaning=f"the {name} link: a channel table (see Channel models); every scheme "
        "simulates it, the dropout-output-feedback design reads its design bounds (tau, T)",
    )


#: The scenario schema: top-level keys and sections.
SCHEMA: Mapping[str, Key] = MappingProxyType(
    {
        "name": Key(
            "str", hint='name = "my-scenario"', default_text="the file name without .toml",
            meaning="scenario name shown in outputs and results files",
        ),
        "description": Key(
            "str", hint='description = "one line"', default="",
            meaning="one line shown by `lossympc scenarios`",
        ),
        "scheme": Key(
            "choice", True, 'scheme = "tube"', choices=tuple(SCHEMES),
            meaning="control scheme: nominal (conventional MPC (3.19), no tightening), tube "
            "(state-feedback tube MPC, mRPI tube), output-feedback-tube (observer + tube over "
            "lossless links), dropout-output-feedback (Sec. 2.4: GRPI/ERPI sets for lossy "
            "S-C and C-A links)",
        ),
        "system": Key(
            "table",
            True,
            "[system] with A, B (and C for output feedback)",
            meaning="discrete-time plant x+ = A x + B u + w, y = C x + v (one step = one "
            "sampling period)",
            fields={
                "A": Key("matrix", True, "A = [[...], ...] (n x n)", shape=("n", "n"),
                         meaning="state matrix; (A, B) must be stabilizable"),
                "B": Key("matrix", True, "B = [[...], ...] (n x m)", shape=("n", "m"),
                         meaning="input matrix"),
                "C": Key("matrix", False, "C = [[...]] (p x n)", shape=("p", "n"), schemes=_OF,
                         meaning="output matrix; required by output-feedback schemes, (A, C) "
                         "detectable"),
                "dt": Key("period", False, "dt = 0.02", units="s",
                          default_text="unknown (results have a step index k but no time)",
                          meaning="sampling period of the discrete-time model: results get a "
                          "time coordinate k dt, the network loop steps at it"),
            },
        ),
        "sets": Key(
            "table",
            True,
            "[sets] with W, X, U (and V for output feedback)",
            meaning="polytopes, each a box { lower, upper } or { A, b } meaning {x : A x <= b}",
            fields={
                "W": _set(True, "n", "process disturbance set, w in W (the tube and dropout "
                          "designs bound it; every scheme simulates it)", _STATE),
                "V": _set(False, "p", "measurement noise set, v in V; required by "
                          "output-feedback schemes", "units of y", schemes=_OF),
                "X": _set(True, "n", "state constraint set, x in X", _STATE),
                "U": _set(True, "m", "input constraint set, u in U", "units of u"),
                "E0": _set(False, "n", "initial estimation error set e0 = x0 - xhat0 in E0; "
                           "the observer sets also cover errors starting there", _STATE,
                           schemes=_DROP, default_text="{e0} when simulation.e0 is given"),
            },
        ),
        "network": Key(
            "table",
            False,
            '[network] with sensor = { model = "bounded", tau = 2, T = 3 }',
            meaning="the two lossy links; see Channel models below for the keys of each table",
            default_text="both links lossless",
            fields={
                "sensor": _channel("sensor"),
                "actuator": _channel("actuator"),
            },
        ),
        "design": Key(
            "table",
            True,
            "[design] with Q, R, N",
            meaning="offline design: cost weights, horizon, optional gains (lossympc's "
            "convention: u = K x, observer A + L C)",
            fields={
                "Q": Key("matrix", True, "Q = [[...]] (n x n)", shape=("n", "n"), prop="psd",
                         meaning="state weight of the stage cost x' Q x + u' R u; also the "
                         "LQR weight of K when K is not given"),
                "R": Key("matrix", True, "R = [[...]] (m x m)", shape=("m", "m"), prop="pd",
                         meaning="input weight of the stage cost"),
                "N": Key("int", True, "N = 10", minimum=1, units="steps",
                         meaning="prediction horizon"),
                "K": Key("matrix", False, "K = [[...]] (m x n, u = K x)", shape=("m", "n"),
                         default_text="designed (LQR of Q, R; searched by the dropout design)",
                         meaning="state-feedback gain, u = K x (python-control's dlqr gives "
                         "-K); A + B K must be Schur stable"),
                "L": Key("matrix", False, "L = [[...]] (n x p, A + L C)", shape=("n", "p"),
                         schemes=_OF,
                         default_text="from Qo, Ro when given, else designed (searched by the "
                         "dropout design)",
                         meaning="observer gain, error dynamics A + L C (the sign convention "
                         "of the thesis' observer (2.6))"),
                "Qo": Key("matrix", False, "Qo = [[...]] (n x n)", shape=("n", "n"),
                          prop="psd", schemes=_OF,
                          meaning="observer weight: L from the dual Riccati equation of "
                          "(A', C', Qo, Ro) when L is not given"),
                "Ro": Key("matrix", False, "Ro = [[...]] (p x p)", shape=("p", "p"),
                          prop="pd", schemes=_OF, default_text="identity (with Qo)",
                          meaning="observer output weight of the dual Riccati equation"),
                "gain_search": Key("choice", False, 'gain_search = "L"',
                                   choices=("none", "L", "K,L"), default="L",
                                   schemes=_OF,
                                   meaning="which gains the design searches when they are "
                                   "not given: \"L\" keeps K = dlqr(A, B, Q, R) with the "
                                   "user's R and searches the observer; \"K,L\" also scales "
                                   "R; \"none\" searches nothing (K and L must then be given, "
                                   "or Qo/Ro for L); a given K, L, Qo/Ro always wins"),
                "erpi_tau": Key("int", False, "erpi_tau = 1", minimum=1, default=1,
                                units="steps", schemes=_DROP,
                                meaning="dwell time of Algorithm 2 for the ERPI set S; 1 is "
                                "sound for a controller that re-optimizes at every received "
                                "step, the thesis' tau+ is kept for comparison only"),
            },
        ),
        "simulation": Key(
            "table",
            True,
            "[simulation] with x0",
            meaning="closed-loop episodes (`lossympc simulate`)",
            fields={
                "x0": Key("vector", True, "x0 = [...] (n entries)", shape=("n",),
                          units=_STATE, meaning="initial state; the design reports whether "
                          "the OCP is feasible there"),
                "steps": Key("int", False, "steps = 50", default=50, minimum=1, units="steps",
                             meaning="length of one episode"),
                "e0": Key("vector", False, "e0 = [...] (n entries)", shape=("n",),
                          units=_STATE, schemes=_OF, default_text="0 (xhat0 = x0)",
                          meaning="initial estimation error e0 = x0 - xhat0"),
                "seed": Key("int", False, "seed = 0", minimum=0,
                            default_text="0 (or --seed)",
                            meaning="base seed: episode i of seed s depends only on (s, i)"),
                "disturbance": Key(
                    "choice",
                    False,
                    'disturbance = "uniform"',
                    default="uniform",
                    choices=DISTURBANCES,
                    meaning="how w and v are drawn: uniform in the set, or worst (a random "
                    "vertex of the set; with noise = \"ball\" a random point of its sphere)",
                ),
                "noise": Key(
                    "choice",
                    False,
                    'noise = "ball"',
                    default="box",
                    choices=NOISES,
                    meaning="the set w and v are drawn from: \"box\" is sets.W and sets.V as "
                    "written (the thesis' balls ||w|| <= 0.001, ||v|| <= 0.01 are written as "
                    "boxes, so ||w||_2 reaches sqrt(2) 0.001 = 1.41e-3 in 2-D); \"ball\" is "
                    "the largest 2-norm ball inside each set (for a box of equal half-widths "
                    "r: ||w - centre||_2 <= r, the thesis' ball; unequal half-widths: radius "
                    "the smallest), which lies in the set, so the design's guarantees hold",
                ),
            },
        ),
    }
)  # fmt: skip

#: The two ways to write a set.
SET_FORMS: Mapping[str, Mapping[str, Key]] = MappingProxyType(
    {
        "box": {
            "lower": Key("vector", True, "lower = [...]"),
            "upper": Key("vector", True, "upper = [...]"),
        },
        "halfspace": {
            "A": Key("matrix", True, "A = [[...]] (k x d)"),
            "b": Key("vector", True, "b = [...] (k entries)"),
        },
    }
)



# --------------------------------------------------------------------------- helpers


def _fail(path: str, problem: str, fix: str) -> ScenarioError:
    return ScenarioError(f"{path}: {problem}; {fix}", key=path)


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _suggest(key: str, allowed: list[str]) -> str | None:
    lower = {a.lower(): a for a in allowed}
    if key.lower() in lower:
        return lower[key.lower()]
    close = difflib.get_close_matches(key, allowed, n=1, cutoff=0.6)
    if not close:
        close = difflib.get_close_matches(key.lower(), list(lower), n=1, cutoff=0.6)
        close = [lower[c] for c in close]
    return close[0] if close else None


def _unknown_key(path: str, key: str, allowed: list[str], where: str) -> ScenarioError:
    full = _join(path, key)
    guess = _suggest(key, allowed)
    if guess is not None:
        msg = f"unknown key '{full}'; did you mean '{_join(path, guess)}'?"
    elif allowed:
        msg = f"unknown key '{full}'; valid keys {where} are: {', '.join(allowed)}"
    else:
        msg = f"unknown key '{full}'; {where} takes no keys here, remove it"
    return ScenarioError(msg, key=full)


def _what(value: Any) -> str:
    if isinstance(value, bool):
        return f"a boolean ({str(value).lower()})"
    if isinstance(value, int):
        return f"an integer ({value})"
    if isinstance(value, float):
        return f"a float ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list):
        return "an array"
    if isinstance(value, dict):
        return "a table"
    return f"a {type(value).__name__} ({value})"


def _count(k: int, noun: str) -> str:
    if k == 1:
        return f"{k} {noun}"
    return f"{k} {noun[:-1]}ies" if noun.endswith("y") else f"{k} {noun}s"


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _number(value: Any, path: str, hint: str) -> float:
    if not _is_number(value):
        raise _fail(path, f"expected a number, got {_what(value)}", f"write e.g. {hint}")
    if not math.isfinite(value):
        raise _fail(path, f"is {value}", "use a finite number (NaN and inf are not allowed)")
    return float(value)


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


# --------------------------------------------------------------------------- typed values


def _to_matrix(value: Any, path: str, hint: str) -> np.ndarray:
    if _is_number(value):
        value = [[value]]
    if not isinstance(value, list) or not value:
        raise _fail(
            path,
            f"expected a non-empty array of rows, got {_what(value)}",
            f"write it as {hint}",
        )
    if not all(isinstance(row, list) for row in value):
        raise _fail(
            path,
            "expected an array of rows (an array of arrays)",
            "write a matrix as [[row 1], [row 2], ...], a column as [[a], [b]], a row as [[a, b]]",
        )
    widths = [len(row) for row in value]
    if min(widths) == 0:
        raise _fail(path, "has an empty row", "give every row at least one number")
    if len(set(widths)) > 1:
        raise _fail(
            path,
            f"rows have different lengths {widths}",
            "give every row the same number of columns",
        )
    out = np.empty((len(value), widths[0]))
    for i, row in enumerate(value):
        for j, x in enumerate(row):
            out[i, j] = _number(x, f"{path}[{i}][{j}]", "1.0")
    return _readonly(out)


def _to_vector(value: Any, path: str, hint: str) -> np.ndarray:
    if _is_number(value):
        value = [value]
    if not isinstance(value, list) or not value:
        raise _fail(
            path, f"expected a non-empty array of numbers, got {_what(value)}", f"write {hint}"
        )
    out = np.empty(len(value))
    for i, x in enumerate(value):
        out[i] = _number(x, f"{path}[{i}]", "1.0")
    return _readonly(out)


def _to_int(value: Any, path: str, key: Key) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and math.isfinite(value) and value.is_integer():
            fix = f"write it without a decimal point, e.g. {int(value)}"
        else:
            fix = f"write an integer, e.g. {key.hint}"
        raise _fail(path, f"expected an integer, got {_what(value)}", fix)
    if key.minimum is not None and value < key.minimum:
        raise _fail(
            path, f"must be >= {key.minimum}, got {value}", f"use an integer >= {key.minimum}"
        )
    return value


def _to_prob(value: Any, path: str, key: Key) -> float:
    p = _number(value, path, key.hint)
    if not 0.0 <= p <= 1.0:
        raise _fail(
            path, f"is a probability and must lie in [0, 1], got {p}", "use 0 <= value <= 1"
        )
    return p


def _to_period(value: Any, path: str, key: Key) -> float:
    t = _number(value, path, key.hint)
    if not (math.isfinite(t) and t > 0):
        raise _fail(path, f"is a sampling period and must be a finite number > 0 s, got {t}",
                    f"write e.g. {key.hint}")
    return t


def _to_bits(value: Any, path: str, key: Key) -> list[int]:
    if not isinstance(value, list) or not value:
        raise _fail(path, f"expected a non-empty array of 0/1, got {_what(value)}", key.hint)
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool):
            out.append(int(x))
        elif isinstance(x, int) and x in (0, 1):
            out.append(x)
        else:
            raise _fail(f"{path}[{i}]", f"expected 0 or 1, got {_what(x)}", key.hint)
    return out


def _to_str(value: Any, path: str, key: Key) -> str:
    if not isinstance(value, str):
        raise _fail(path, f"expected a string, got {_what(value)}", f"write e.g. {key.hint}")
    return value


def _to_choice(value: Any, path: str, key: Key) -> str:
    if not isinstance(value, str):
        valid = ", ".join(f"'{c}'" for c in key.choices)
        raise _fail(path, f"expected a string, got {_what(value)}", f"use one of {valid}")
    if value not in key.choices:
        valid = ", ".join(f"'{c}'" for c in key.choices)
        guess = _suggest(value, list(key.choices))
        hint = f"did you mean '{guess}'? " if guess else ""
        raise ScenarioError(f"{path}: unknown value {value!r}; {hint}valid values: {valid}", path)
    return value


def _check_keys(data: dict, fields: Mapping[str, Key], path: str, where: str) -> None:
    for k in data:
        if k not in fields:
            raise _unknown_key(path, k, list(fields), where)
    for k, spec in fields.items():
        if spec.required and k not in data:
            raise _fail(_join(path, k), "missing", f"add {spec.hint}")


def _to_table(value: Any, path: str, key: Key, ctx: _Context) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise _fail(path, f"expected a table, got {_what(value)}", f"write {key.hint}")
    return _convert(value, key.fields, path, ctx, where=f"in [{path}]")


def _to_set(value: Any, path: str, key: Key, ctx: _Context) -> Polytope:
    if not isinstance(value, dict):
        raise _fail(path, f"expected a set table, got {_what(value)}", f"write {path} = {key.hint}")
    keys = set(value)
    if keys & set(SET_FORMS["box"]):
        form = "box"
    elif keys & set(SET_FORMS["halfspace"]):
        form = "halfspace"
    elif not keys:
        raise _fail(path, "is empty", f"write {key.hint}")
    else:
        allowed = [*SET_FORMS["box"], *SET_FORMS["halfspace"]]
        raise _unknown_key(path, next(iter(value)), allowed, f"in {path}")
    other = "halfspace" if form == "box" else "box"
    if keys & set(SET_FORMS[other]):
        raise _fail(
            path,
            "mixes a box (lower, upper) with a half-space form (A, b)",
            "use either { lower, upper } or { A, b }",
        )
    typed = _convert(value, SET_FORMS[form], path, ctx, where=f"in a {form} set")
    try:
        if form == "box":
            lo, up = typed["lower"], typed["upper"]
            if lo.shape != up.shape:
                raise _fail(
                    path,
                    f"lower has {_count(lo.size, 'entry')} but upper has {up.size}",
                    "give lower and upper one entry per dimension",
                )
            bad = np.flatnonzero(lo > up)
            if bad.size:
                i = int(bad[0])
                raise _fail(
                    path,
                    f"lower[{i}] = {lo[i]:g} > upper[{i}] = {up[i]:g}",
                    "make every lower bound <= its upper bound",
                )
            return Polytope.from_box(lo, up)
        A, b = typed["A"], typed["b"]
        if A.shape[0] != b.size:
            raise _fail(
                path,
                f"A has {_count(A.shape[0], 'row')} but b has {_count(b.size, 'entry')}",
                "give b one entry per row of A",
            )
        P = Polytope(A, b)
        if _infeasible(P.A, P.b):
            raise _fail(path, "is empty (no x satisfies A x <= b)", "check the signs in A and b")
        if not P.is_bounded():
            raise _fail(
                path,
                "is unbounded",
                "add rows to A and b that bound every coordinate (e.g. generous box limits)",
            )
        return P
    except ScenarioError:
        raise
    except ValueError as exc:  # raised by Polytope itself
        raise _fail(path, str(exc).rstrip("."), f"write a valid set: {key.hint}") from None


def _infeasible(A: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``A x <= b`` has no solution (one feasibility LP)."""
    from scipy.optimize import linprog  # lazily: ~0.35 s of imports, only for a given set

    res = linprog(np.zeros(A.shape[1]), A_ub=A, b_ub=b, bounds=(None, None), method="highs")
    return res.status == 2


def _to_channel(value: Any, path: str, key: Key, ctx: _Context) -> ChannelSpec:
    # one owner for channel tables: errors are ScenarioErrors naming the key
    return ChannelSpec.parse(value, path, ctx.base_dir)


@dataclass(frozen=True)
class _Context:
    base_dir: Path | None


_CONVERTERS = {
    "str": _to_str,
    "choice": _to_choice,
    "int": _to_int,
    "prob": _to_prob,
    "period": _to_period,
    "bits": _to_bits,
}


def _convert(
    data: dict, fields: Mapping[str, Key], path: str, ctx: _Context, where: str
) -> dict[str, Any]:
    """Check keys of one table and convert each value to its typed form."""
    _check_keys(data, fields, path, where)
    out: dict[str, Any] = {}
    for k, value in data.items():
        spec, p = fields[k], _join(path, k)
        if spec.kind == "matrix":
            out[k] = _to_matrix(value, p, spec.hint)
        elif spec.kind == "vector":
            out[k] = _to_vector(value, p, spec.hint)
        elif spec.kind == "set":
            out[k] = _to_set(value, p, spec, ctx)
        elif spec.kind == "channel":
            out[k] = _to_channel(value, p, spec, ctx)
        elif spec.kind == "table":
            out[k] = _to_table(value, p, spec, ctx)
        else:
            out[k] = _CONVERTERS[spec.kind](value, p, spec)
    return out


# --------------------------------------------------------------------------- semantic checks


def _shape_of(value: Any) -> tuple[int, ...]:
    if isinstance(value, Polytope):
        return (int(value.dim),)
    return tuple(np.shape(value))


def _check_shapes(typed: dict[str, Any], scheme: str) -> dict[str, int]:
    system = typed["system"]
    A = system["A"]
    if A.shape[0] != A.shape[1]:
        raise _fail(
            "system.A",
            f"is {A.shape[0]} x {A.shape[1]} but must be square",
            "give A one row and one column per state",
        )
    dims = {"n": A.shape[0], "m": system["B"].shape[1]}
    if "C" in system:
        dims["p"] = system["C"].shape[0]
    names = {"n": "states", "m": "inputs", "p": "outputs"}
    if SCHEMES[scheme]:
        for path in ("system.C", "sets.V"):
            section, k = path.split(".")
            if k not in typed[section]:
                raise _fail(
                    path,
                    f"missing; scheme '{scheme}' is output feedback and needs it",
                    f"add {SCHEMA[section].fields[k].hint}",
                )
    for section, skey in SCHEMA.items():
        if skey.kind != "table" or section not in typed:
            continue
        for k, spec in skey.fields.items():
            if spec.shape is None or k not in typed[section]:
                continue
            path = f"{section}.{k}"
            if "p" in spec.shape and "p" not in dims:
                raise _fail(path, "needs the output matrix system.C", f"add system.C or remove {k}")
            want = tuple(dims[s] for s in spec.shape)
            got = _shape_of(typed[section][k])
            if got == want:
                continue
            sym = " x ".join(spec.shape)
            legend = ", ".join(f"{s} = {dims[s]} {names[s]}" for s in dict.fromkeys(spec.shape))
            if spec.kind == "set":
                raise _fail(
                    path,
                    f"has dimension {got[0]} but must have dimension {sym} ({legend})",
                    f"give the set {_count(want[0], 'coordinate')}",
                )
            if spec.kind == "vector":
                raise _fail(
                    path,
                    f"has {_count(got[0], 'entry')} but must have {sym} ({legend})",
                    f"give {_count(want[0], 'entry')}",
                )
            shown = " x ".join(str(g) for g in got)
            if path == "system.B":
                problem = f"has {got[0]} rows but A has {want[0]}"
            elif path == "system.C":
                problem = f"has {got[1]} columns but A has {want[1]} states"
            else:
                problem = f"is {shown} but must be {sym} ({legend})"
            raise _fail(
                path, problem, f"give it {_count(want[0], 'row')} and {_count(want[1], 'column')}"
            )
    return dims


def _check_props(typed: dict[str, Any]) -> None:
    for section, skey in SCHEMA.items():
        if skey.kind != "table" or section not in typed:
            continue
        for k, spec in skey.fields.items():
            if spec.prop is None or k not in typed[section]:
                continue
            M, path = typed[section][k], f"{section}.{k}"
            scale = max(1.0, float(np.abs(M).max()))
            if not np.allclose(M, M.T, rtol=0.0, atol=1e-9 * scale):
                raise _fail(path, "is not symmetric", "make it equal to its transpose")
            low = float(np.linalg.eigvalsh((M + M.T) / 2).min())
            if spec.prop == "psd" and low < -1e-9 * scale:
                raise _fail(
                    path,
                    f"is not positive semidefinite (smallest eigenvalue {low:.3g})",
                    "use a symmetric matrix with eigenvalues >= 0",
                )
            if spec.prop == "pd" and low <= 1e-12 * scale:
                raise _fail(
                    path,
                    f"is not positive definite (smallest eigenvalue {low:.3g})",
                    "use a symmetric matrix with eigenvalues > 0",
                )


def _fmt_eig(lam: complex) -> str:
    if abs(lam.imag) < 1e-12:
        return f"{lam.real:.6g}"
    return f"{lam.real:.6g}{lam.imag:+.6g}j"


def _check_system(typed: dict[str, Any], scheme: str) -> None:
    A, B = typed["system"]["A"], typed["system"]["B"]
    bad = unstabilizable_modes(A, B)
    if bad:
        lam = bad[0]
        raise _fail(
            "system.B",
            f"(A, B) is not stabilizable: the eigenvalue {_fmt_eig(lam)} of A "
            f"(|lambda| = {abs(lam):.6g} >= 1) cannot be reached from the inputs",
            "change B (or A) so that every eigenvalue of A with |lambda| >= 1 is controllable",
        )
    C = typed["system"].get("C")
    if SCHEMES[scheme] and C is not None:
        bad = undetectable_modes(A, C)
        if bad:
            lam = bad[0]
            raise _fail(
                "system.C",
                f"(A, C) is not detectable: the eigenvalue {_fmt_eig(lam)} of A "
                f"(|lambda| = {abs(lam):.6g} >= 1) cannot be seen in the outputs",
                "change C (or A) so that every eigenvalue of A with |lambda| >= 1 is observable",
            )


# --------------------------------------------------------------------------- entry point


def parse_scenario(
    data: Mapping[str, Any], source: str = "<scenario>", base_dir: str | os.PathLike | None = None
) -> Scenario:
    """Validate a scenario dict (as parsed from TOML) and build a :class:`Scenario`.

    ``source`` prefixes error messages; ``base_dir`` resolves relative trace file paths.
    Raises :class:`~lossympc.errors.ScenarioError` with a one-line message.
    """
    raw = copy.deepcopy(dict(data))
    ctx = _Context(Path(base_dir) if base_dir is not None else None)
    try:
        typed = _convert(raw, SCHEMA, "", ctx, where="at the top level")
        scheme = typed["scheme"]
        dims = _check_shapes(typed, scheme)
        _check_props(typed)
        _check_system(typed, scheme)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: {exc}", key=exc.key) from None
    system, sets, design = typed["system"], typed["sets"], typed["design"]
    network, sim = typed.get("network", {}), typed["simulation"]
    simkeys = SCHEMA["simulation"].fields
    default_name = Path(source).stem if source.endswith(".toml") else source
    return Scenario(
        name=typed.get("name", default_name),
        description=typed.get("description", SCHEMA["description"].default),
        scheme=scheme,
        A=system["A"],
        B=system["B"],
        C=system.get("C"),
        W=sets["W"],
        V=sets.get("V"),
        X=sets["X"],
        U=sets["U"],
        E0=sets.get("E0"),
        sensor=network.get("sensor", ChannelSpec.none()),
        actuator=network.get("actuator", ChannelSpec.none()),
        Q=design["Q"],
        R=design["R"],
        N=design["N"],
        K=design.get("K"),
        L=design.get("L"),
        Qo=design.get("Qo"),
        Ro=design.get("Ro"),
        x0=sim["x0"],
        steps=sim.get("steps", simkeys["steps"].default),
        e0=sim.get("e0"),
        seed=sim.get("seed"),
        disturbance=sim.get("disturbance", simkeys["disturbance"].default),
        noise=sim.get("noise", simkeys["noise"].default),
        n=dims["n"],
        m=dims["m"],
        p=dims.get("p"),
        raw=raw,
        source=source,
        erpi_tau=design.get("erpi_tau"),
        gain_search=design.get("gain_search"),
        dt=system.get("dt"),
    )
