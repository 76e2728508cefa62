"""The typed channel specification: one owner for a channel table.

A channel table (``network.sensor`` / ``network.actuator`` of a scenario, ``--channel`` of
``lossympc risk``, or a dict given to the Python API) is parsed and validated once, by
:meth:`ChannelSpec.parse`, against :data:`CHANNEL_MODELS`, the only table that lists the
channel models and their keys. Everything downstream (the simulator's channel, the design
bounds, the risk of a probabilistic link, the schema reference) reads a
:class:`ChannelSpec`. A new channel model is a class in :mod:`lossympc.network.channels` and an
entry of :data:`CHANNEL_MODELS` (its keys and how to build it); nothing else lists models
(the risk of a new probabilistic model also needs its run-length chain in
:mod:`lossympc.network.risk`).

The design bounds ``(tau, T)`` are those of the thesis' Assumption 1 (Sec. 2.2): ``tau`` is
the minimum length of a run of consecutive *received* packets (every received run that is
followed by a dropout has length ``>= tau >= 1``) and ``T`` the maximum length of a run of
consecutive *dropouts* (``T >= 0``; ``T = 0`` means no packet is ever lost). Both count
sampling steps. A ``bounded`` channel produces only sequences that respect its ``(tau, T)``;
a ``bernoulli`` or ``gilbert-elliott`` channel may break any finite bounds, so its table may
name the bounds the design assumes (``{model = "bernoulli", p = 0.2, tau = 2, T = 3}``): the
guarantee then holds on the realizations that respect them
(:func:`lossympc.network.risk.violation_probability` gives how often they do not).
"""

from __future__ import annotations

import difflib
import math
import numbers
import os
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from lossympc.network.channels import (
    BOUNDED_DEFAULT_P,
    Bernoulli,
    Bounded,
    Channel,
    ChannelSpecError,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
    TraceFileError,
)

__all__ = [
    "CHANNEL_MODELS",
    "ChannelKey",
    "ChannelModel",
    "ChannelSpec",
    "channel_design_bounds",
]


# --------------------------------------------------------------------------- the key table


@dataclass(frozen=True)
class ChannelKey:
    """One key of a channel table besides ``model``.

    ``kind``: ``"int"`` (integer ``>= minimum``), ``"prob"`` (real in [0, 1]), ``"file"``
    (a path) or ``"bits"`` (array of 0/1). ``required``: the model needs it. ``default``: the
    value used when it is absent (``None``: no default). ``bound``: a design bound ``tau``/``T``
    of a probabilistic model (both or neither must be given). ``meaning``/``units``: for the
    schema reference; ``example``: a ``key = value`` shown in error messages.
    """

    name: str
    kind: str
    meaning: str
    units: str = ""
    required: bool = False
    minimum: int | None = None
    default: Any = None
    bound: bool = False
    example: str = ""


@dataclass(frozen=True)
class ChannelModel:
    """One channel model: canonical ``name``, accepted ``aliases``, a one-line ``summary``,
    its ``keys``, ``build`` (the runtime channel of a validated spec) and whether its
    realizations may break every finite ``(tau, T)``."""

    name: str
    summary: str
    keys: tuple[ChannelKey, ...]
    build: Callable[[ChannelSpec], Channel] = field(compare=False, repr=False)
    aliases: tuple[str, ...] = ()
    probabilistic: bool = False

    def key(self, name: str) -> ChannelKey | None:
        """The key called ``name``, or None."""
        return next((k for k in self.keys if k.name == name), None)


_TAU_MEANING = (
    "minimum length of a run of consecutive received packets: every received run that is "
    "followed by a dropout has at least tau packets (Assumption 1)"
)
_T_MEANING = (
    "maximum length of a run of consecutive dropouts (Assumption 1); 0 = no packet is lost"
)


def _bound_keys() -> tuple[ChannelKey, ChannelKey]:
    note = "; design bound assumed by the design (give both tau and T, or neither)"
    return (
        ChannelKey("tau", "int", _TAU_MEANING + note, "steps", minimum=1, bound=True,
                   example="tau = 2"),
        ChannelKey("T", "int", _T_MEANING + note, "steps", minimum=0, bound=True,
                   example="T = 3"),
    )


#: Every channel model and its keys: the one table (validation, docs, error messages).
CHANNEL_MODELS: Mapping[str, ChannelModel] = MappingProxyType(
    {
        "none": ChannelModel(
            "none",
            "lossless link: every packet is received; design bounds (1, 0)",
            (),
            lambda s: Perfect(),
            aliases=("perfect",),
        ),
        "bounded": ChannelModel(
            "bounded",
            "random drops that respect (tau, T) by construction; design bounds (tau, T)",
            (
                ChannelKey("tau", "int", _TAU_MEANING, "steps", True, 1, example="tau = 2"),
                ChannelKey("T", "int", _T_MEANING, "steps", True, 0, example="T = 3"),
                ChannelKey(
                    "p",
                    "prob",
                    "after the first tau receptions of a received run, each step starts a "
                    "dropout with probability p; a dropout run continues with probability p "
                    "while it is shorter than T",
                    required=False,
                    default=BOUNDED_DEFAULT_P,
                    example="p = 0.556",
                ),
            ),
            lambda s: Bounded(s.tau, s.T, s.param("p")),
        ),
        "bernoulli": ChannelModel(
            "bernoulli",
            "i.i.d. drops with probability p (Remark 1); no design bounds unless tau, T given",
            (
                ChannelKey("p", "prob", "probability that a packet is dropped (i.i.d.)",
                           required=True, example="p = 0.2"),
                *_bound_keys(),
            ),
            lambda s: Bernoulli(s.param("p")),
            probabilistic=True,
        ),
        "gilbert-elliott": ChannelModel(
            "gilbert-elliott",
            "two-state Markov losses, gap law (2.3); no design bounds unless tau, T given",
            (
                ChannelKey("p", "prob", "Pr{dropped | previous packet dropped}",
                           required=True, example="p = 0.2"),
                ChannelKey("q", "prob", "Pr{received | previous packet received}",
                           required=True, example="q = 0.5"),
                *_bound_keys(),
            ),
            lambda s: GilbertElliott(s.param("p"), s.param("q")),
            aliases=("ge", "gilbert"),
            probabilistic=True,
        ),
        "dos": ChannelModel(
            "dos",
            "deterministic denial-of-service windows [start + i period, ... + duration)",
            (
                ChannelKey("start", "int", "first step of the first attack window", "steps",
                           True, 0, example="start = 10"),
                ChannelKey("duration", "int", "length of each attack window", "steps", True, 0,
                           example="duration = 5"),
                ChannelKey("period", "int", "steps between window starts; 0 or absent: one "
                           "window", "steps", False, 0, example="period = 20"),
            ),
            lambda s: DoS(s.param("start"), s.param("duration"), s.param("period")),
        ),
        "trace": ChannelModel(
            "trace",
            "replay of a recorded 0/1 sequence (1 = received), repeated when too short; "
            "give exactly one of file, values",
            (
                ChannelKey("file", "file", "0/1 tokens separated by spaces, commas or newlines "
                           "('#' starts a comment); a relative path starts from the scenario "
                           "file's folder", example='file = "trace.csv"'),
                ChannelKey("values", "bits", "the sequence itself (1 = received, 0 = lost)",
                           example="values = [1, 1, 0, 1]"),
            ),
            lambda s: s._trace,
        ),
    }
)

_ALIASES = {a: m.name for m in CHANNEL_MODELS.values() for a in m.aliases}


# --------------------------------------------------------------------------- validation


def _fail(path: str, problem: str, fix: str, cls: type[ChannelSpecError] = ChannelSpecError):
    return cls(f"{path}: {problem}; {fix}", key=path)


def _what(value: Any) -> str:
    if isinstance(value, bool | np.bool_):
        return f"a boolean ({str(bool(value)).lower()})"
    if isinstance(value, numbers.Integral):
        return f"an integer ({value})"
    if isinstance(value, numbers.Real):
        return f"a float ({value})"
    if isinstance(value, str):
        return f"a string ({value!r})"
    if isinstance(value, list | tuple | np.ndarray):
        return "an array"
    if isinstance(value, Mapping):
        return "a table"
    return f"a {type(value).__name__} ({value!r})"


def _suggest(key: str, allowed: Sequence[str]) -> str | None:
    lower = {a.lower(): a for a in allowed}
    if key.lower() in lower:
        return lower[key.lower()]
    close = difflib.get_close_matches(key.lower(), list(lower), n=1, cutoff=0.6)
    return lower[close[0]] if close else None


def _canonical(raw: Any) -> str | None:
    if not isinstance(raw, str):
        return None
    name = raw.strip().lower().replace("_", "-")
    return _ALIASES.get(name, name)


def _model_of(table: Mapping[str, Any], where: str) -> ChannelModel:
    path = f"{where}.model"
    valid = ", ".join(repr(m) for m in CHANNEL_MODELS)
    if "model" not in table:
        raise _fail(path, "missing", f"add model = one of {valid}")
    raw = table["model"]
    name = _canonical(raw)
    if name in CHANNEL_MODELS:
        return CHANNEL_MODELS[name]
    if not isinstance(raw, str):
        raise _fail(path, f"expected a string, got {_what(raw)}", f"use one of {valid}")
    guess = _suggest(raw, [*CHANNEL_MODELS, *_ALIASES])
    hint = f"did you mean '{_ALIASES.get(guess, guess)}'? " if guess else ""
    raise ChannelSpecError(f"{path}: unknown value {raw!r}; {hint}valid values: {valid}", path)


def _check_keys(table: Mapping[str, Any], model: ChannelModel, where: str) -> None:
    names = [k.name for k in model.keys]
    for k in table:
        if k == "model" or k in names:
            continue
        path = f"{where}.{k}"
        if not isinstance(k, str):
            raise _fail(path, "is not a string key", "use the key names of the model")
        owners = [m.name for m in CHANNEL_MODELS.values() if m.key(k) is not None]
        if owners:
            raise _fail(
                path,
                f"is not a key of model '{model.name}' (it belongs to model '{owners[0]}')",
                "remove it (with --set, replace the whole table: "
                f'{where}={{model="{model.name}"}})',
            )
        guess = _suggest(k, names)
        if guess is not None:
            msg = f"unknown key '{path}'; did you mean '{where}.{guess}'?"
        elif names:
            msg = f"unknown key '{path}'; valid keys for model '{model.name}' are: model, " + (
                ", ".join(names)
            )
        else:
            msg = f"unknown key '{path}'; model '{model.name}' takes no keys besides model"
        raise ChannelSpecError(msg, path)
    for key in model.keys:
        if key.required and key.name not in table:
            raise _fail(f"{where}.{key.name}", "missing", f"add {key.example}")
    bounds = [key.name for key in model.keys if key.bound and key.name in table]
    if len(bounds) == 1:
        (only,) = bounds
        missing = "T" if only == "tau" else "tau"
        raise _fail(
            f"{where}.{missing}",
            f"missing; design bounds need both tau and T (got only {only})",
            f"give both (e.g. {where} = {{model = \"{model.name}\", ..., tau = 1, T = 3}}), "
            "or neither",
        )


def _to_int(value: Any, path: str, key: ChannelKey) -> int:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        if isinstance(value, numbers.Real) and math.isfinite(value) and float(value).is_integer():
            fix = f"write it without a decimal point, e.g. {int(value)}"
        else:
            fix = f"write an integer, e.g. {key.example}"
        raise _fail(path, f"expected an integer, got {_what(value)}", fix)
    if key.minimum is not None and value < key.minimum:
        raise _fail(
            path, f"must be >= {key.minimum}, got {value}", f"use an integer >= {key.minimum}"
        )
    return int(value)


def _to_prob(value: Any, path: str, key: ChannelKey) -> float:
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise _fail(path, f"expected a number, got {_what(value)}", f"write e.g. {key.example}")
    p = float(value)
    if not math.isfinite(p):
        raise _fail(path, f"is {p}", "use a finite number (NaN and inf are not allowed)")
    if not 0.0 <= p <= 1.0:
        raise _fail(
            path, f"is a probability and must lie in [0, 1], got {p}", "use 0 <= value <= 1"
        )
    return p


def _to_bits(value: Any, path: str, key: ChannelKey) -> tuple[int, ...]:
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if not isinstance(value, list | tuple) or not value:
        raise _fail(
            path, f"expected a non-empty array of 0/1, got {_what(value)}", f"write {key.example}"
        )
    out = []
    for i, x in enumerate(value):
        if isinstance(x, bool | np.bool_):
            out.append(int(x))
        elif isinstance(x, numbers.Integral) and x in (0, 1):
            out.append(int(x))
        else:
            raise _fail(f"{path}[{i}]", f"expected 0 or 1, got {_what(x)}", f"write {key.example}")
    return tuple(out)


def _to_file(value: Any, path: str, base_dir: str | os.PathLike | None) -> tuple[str, Trace]:
    if not isinstance(value, str | os.PathLike) or not os.fspath(value):
        raise _fail(path, f"expected a path string, got {_what(value)}", 'write file = "t.csv"')
    file = Path(value).expanduser()
    if not file.is_absolute() and base_dir is not None:
        file = Path(base_dir) / file
    try:
        trace = Trace.from_file(file)
    except TraceFileError as exc:
        raise TraceFileError(
            f"{path}: {str(exc).removesuffix('; check the path')}; give a path relative to "
            "the scenario file, or an absolute one",
            key=path,
        ) from None
    return os.fspath(file), trace


_CONVERT = {"int": _to_int, "prob": _to_prob, "bits": _to_bits}


@dataclass(frozen=True)
class _Parsed:
    model: str
    params: tuple[tuple[str, Any], ...]
    tau: int | None
    T: int | None
    trace: Trace | None


def _parse(table: Any, where: str, base_dir: str | os.PathLike | None) -> _Parsed:
    if not isinstance(table, Mapping):
        raise _fail(
            where,
            f"expected a channel table, got {_what(table)}",
            'write e.g. {model = "bernoulli", p = 0.2} (models: '
            + ", ".join(CHANNEL_MODELS) + ")",
        )
    model = _model_of(table, where)
    _check_keys(table, model, where)
    if model.name == "trace" and ("file" in table) == ("values" in table):
        raise _fail(where, "a trace needs exactly one of 'file' or 'values'", "give one of them")
    params: list[tuple[str, Any]] = []
    tau = T = None
    trace = None
    for key in model.keys:
        if key.name not in table:
            continue
        path = f"{where}.{key.name}"
        value = table[key.name]
        if key.kind == "file":
            value, trace = _to_file(value, path, base_dir)
        else:
            value = _CONVERT[key.kind](value, path, key)
        if key.name == "tau":
            tau = value
        elif key.name == "T":
            T = value
        else:
            params.append((key.name, value))
    if model.name == "trace" and params[0][0] == "values":
        trace = Trace(params[0][1])
    return _Parsed(model.name, tuple(params), tau, T, trace)


# --------------------------------------------------------------------------- the spec


@dataclass(frozen=True, eq=False)
class ChannelSpec(Mapping[str, Any]):
    """A validated channel table; also a read-only mapping equal to :meth:`to_table`.

    Build it with :meth:`parse` (a table), :meth:`coerce` (a spec, a table or a channel
    model) or a convenience constructor (:meth:`none`, :meth:`bounded`, :meth:`bernoulli`,
    :meth:`gilbert_elliott`, :meth:`dos`, :meth:`trace`); calling ``ChannelSpec(model, params,
    tau, T)`` directly validates the same way.

    Attributes:
        model: canonical model name, a key of :data:`CHANNEL_MODELS` (aliases such as
            ``"perfect"``, ``"ge"``, ``"Gilbert_Elliott"`` are mapped to it).
        params: the model parameters given, as ``(key, value)`` pairs in the order of the key
            table, without ``tau``/``T``; absent optional keys take their defaults in
            :meth:`channel` (e.g. ``bounded``'s ``p = 0.556``). A trace file is stored as its
            resolved path.
        tau: the table's ``tau`` (steps): the ``bounded`` model's minimum received run, or a
            design bound of a probabilistic model; None when absent.
        T: the table's ``T`` (steps): maximum dropout run, same roles as ``tau``.
        base_dir: the folder a relative trace ``file`` was resolved against (information only).

    As a mapping it reads like the table (``spec["model"]``, ``dict(spec)``, ``spec ==
    {"model": "none"}``), so code that took channel tables keeps working.
    """

    model: str
    params: tuple[tuple[str, Any], ...] = ()
    tau: int | None = None
    T: int | None = None
    base_dir: str | None = field(default=None, compare=False, repr=False)
    _trace: Trace | None = field(default=None, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        params = dict(self.params) if not isinstance(self.params, Mapping) else self.params
        table: dict[str, Any] = {"model": self.model, **params}
        if self.tau is not None:
            table["tau"] = self.tau
        if self.T is not None:
            table["T"] = self.T
        self._set(_parse(table, "channel", self.base_dir))

    def _set(self, parsed: _Parsed) -> None:
        for name in ("model", "params", "tau", "T"):
            object.__setattr__(self, name, getattr(parsed, name))
        object.__setattr__(self, "_trace", parsed.trace)

    # ----------------------------------------------------------------- construction

    @classmethod
    def parse(
        cls,
        table: Mapping[str, Any],
        where: str = "channel",
        base_dir: str | os.PathLike | None = None,
    ) -> ChannelSpec:
        """Validate a channel table (e.g. ``{"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}``).

        ``where`` names the table in error messages and in the error's ``key`` (e.g.
        ``"network.sensor"`` gives ``"network.sensor.p: ..."``); ``base_dir`` is the folder a
        relative trace ``file`` starts from (the trace file is read here). Raises
        :class:`~lossympc.network.channels.ChannelSpecError` (also a ``ScenarioError`` and a
        ``ValueError``) with a one-line message naming the key and the fix.
        """
        parsed = _parse(table, where, base_dir)
        spec = object.__new__(cls)
        spec._set(parsed)
        object.__setattr__(spec, "base_dir", None if base_dir is None else os.fspath(base_dir))
        return spec

    @classmethod
    def coerce(
        cls,
        value: ChannelSpec | Mapping[str, Any] | Channel | None,
        where: str = "channel",
        base_dir: str | os.PathLike | None = None,
    ) -> ChannelSpec:
        """``value`` as a spec: a :class:`ChannelSpec` as is, a table through :meth:`parse`, a
        channel model (``Bernoulli(0.2)``, ...) through its ``to_spec()``, None as ``none``."""
        if isinstance(value, ChannelSpec):
            return value
        if value is None:
            return cls.none()
        if not isinstance(value, Mapping) and isinstance(value, Channel):
            return cls.parse(value.to_spec(), where, base_dir)
        return cls.parse(value, where, base_dir)

    @classmethod
    def none(cls) -> ChannelSpec:
        """Lossless link: every packet received; design bounds ``(1, 0)``."""
        return cls("none")

    @classmethod
    def bounded(cls, tau: int, T: int, p: float | None = None) -> ChannelSpec:
        """Random drops that respect Assumption 1 with ``(tau, T)`` by construction.

        ``tau >= 1``: minimum run of consecutive received packets (steps); ``T >= 0``: maximum
        run of consecutive dropouts (steps); ``p`` in [0, 1]: probability that drives the
        drops (default 0.556, a 40 % long-run drop rate for (2, 3)). Design bounds ``(tau, T)``.
        """
        return cls("bounded", () if p is None else (("p", p),), tau, T)

    @classmethod
    def bernoulli(cls, p: float, tau: int | None = None, T: int | None = None) -> ChannelSpec:
        """I.i.d. drops: each packet is lost with probability ``p`` in [0, 1].

        ``tau``, ``T`` (both or neither): the design bounds assumed (minimum received run,
        maximum dropout run, in steps); the guarantee holds on realizations that respect them.
        """
        return cls("bernoulli", (("p", p),), tau, T)

    @classmethod
    def gilbert_elliott(
        cls, p: float, q: float, tau: int | None = None, T: int | None = None
    ) -> ChannelSpec:
        """Two-state Markov losses (2.3): ``p = Pr{dropped | previous dropped}``, ``q =
        Pr{received | previous received}``; ``tau``, ``T`` as in :meth:`bernoulli`."""
        return cls("gilbert-elliott", (("p", p), ("q", q)), tau, T)

    @classmethod
    def dos(cls, start: int, duration: int, period: int | None = None) -> ChannelSpec:
        """Denial-of-service windows ``[start + i*period, start + i*period + duration)``
        (steps); ``period`` None or 0: one window."""
        params: tuple[tuple[str, Any], ...] = (("start", start), ("duration", duration))
        if period is not None:
            params += (("period", period),)
        return cls("dos", params)

    @classmethod
    def trace(
        cls,
        values: Sequence[int] | None = None,
        file: str | os.PathLike | None = None,
        base_dir: str | os.PathLike | None = None,
    ) -> ChannelSpec:
        """Replay of a 0/1 sequence (1 = received): ``values`` or a ``file`` (exactly one)."""
        table: dict[str, Any] = {"model": "trace"}
        if values is not None:
            table["values"] = values
        if file is not None:
            table["file"] = file
        return cls.parse(table, "channel", base_dir)

    def with_design_bounds(self, tau: int, T: int) -> ChannelSpec:
        """The same channel with the table's ``tau``/``T`` replaced (models that have them)."""
        return ChannelSpec.parse({**self.to_table(), "tau": tau, "T": T}, "channel")

    # ----------------------------------------------------------------- reading

    def to_table(self) -> dict[str, Any]:
        """The table (a new dict): ``model``, the given parameters, then ``tau``, ``T`` if set.
        ``ChannelSpec.parse(spec.to_table()) == spec``; trace values come out as a list."""
        table: dict[str, Any] = {"model": self.model}
        for k, v in self.params:
            table[k] = list(v) if isinstance(v, tuple) else v
        if self.tau is not None:
            table["tau"] = self.tau
        if self.T is not None:
            table["T"] = self.T
        return table

    def param(self, name: str) -> Any:
        """The value of parameter ``name``: given, else the key table's default (None if none)."""
        given = dict(self.params)
        if name in given:
            return given[name]
        key = CHANNEL_MODELS[self.model].key(name)
        return None if key is None else key.default

    def channel(self) -> Channel:
        """The runtime packet-reception model (:mod:`lossympc.network.channels`)."""
        return CHANNEL_MODELS[self.model].build(self)

    @property
    def is_probabilistic(self) -> bool:
        """Whether realizations may break every finite ``(tau, T)`` (bernoulli, gilbert-elliott)."""
        return CHANNEL_MODELS[self.model].probabilistic

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(tau, T)`` the design may assume: the table's ``tau``/``T`` when given (bounded, or
        a probabilistic model's explicit bounds), else what the model guarantees (none and
        lossless cases ``(1, 0)``, DoS windows, a trace repeated forever); None when nothing
        bounds the dropout runs (a probabilistic model without explicit bounds)."""
        if self.tau is not None and self.T is not None:
            return (self.tau, self.T)
        bounds = self.channel().design_bounds
        return None if bounds is None else (int(bounds[0]), int(bounds[1]))

    def require_design_bounds(self, where: str = "channel") -> tuple[int, int]:
        """:attr:`design_bounds`, or a :class:`ChannelSpecError` saying to add ``tau``/``T``."""
        bounds = self.design_bounds
        if bounds is not None:
            return bounds
        if self.is_probabilistic:
            fix = (f"add design bounds tau and T to {where} (e.g. {where} = {{model = "
                   f"\"{self.model}\", ..., tau = 1, T = 3}}); the guarantee holds while the "
                   "realization respects them")
        else:
            fix = "use a channel whose dropout runs are bounded"
        raise _fail(where, f"model '{self.model}' guarantees no dropout bounds", fix)

    # ----------------------------------------------------------------- mapping protocol

    def __getitem__(self, key: str) -> Any:
        return self.to_table()[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self.to_table())

    def __len__(self) -> int:
        return len(self.to_table())

    def __eq__(self, other: object) -> bool:
        if isinstance(other, Mapping):
            return self.to_table() == dict(other)
        return NotImplemented

    def __hash__(self) -> int:
        return hash((self.model, self.params, self.tau, self.T))

    def __repr__(self) -> str:
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_table().items() if k != "model")
        return f"ChannelSpec({self.model!r}{', ' if args else ''}{args})"


def channel_design_bounds(
    value: ChannelSpec | Mapping[str, Any] | Channel | tuple[int, int] | None,
    where: str = "channel",
) -> tuple[int, int]:
    """Design ``(tau, T)`` of a channel given as a spec, a table, a channel model or an
    explicit pair ``(tau, T)`` (None: a lossless link, ``(1, 0)``). Raises
    :class:`ChannelSpecError` naming ``where`` when the channel guarantees no bounds."""
    if isinstance(value, tuple | list) and not isinstance(value, Mapping):
        if len(value) != 2:
            raise _fail(where, f"expected (tau, T), got {len(value)} values",
                        "give a pair (tau, T) or a channel table")
        tau = _to_int(value[0], f"{where}[0]", ChannelKey("tau", "int", "", minimum=1,
                                                        example="tau = 2"))
        T = _to_int(value[1], f"{where}[1]", ChannelKey("T", "int", "", minimum=0,
                                                      example="T = 3"))
        return (tau, T)
    return ChannelSpec.coerce(value, where).require_design_bounds(where)
