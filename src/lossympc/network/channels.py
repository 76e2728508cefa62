"""Packet-reception models for the S-C and C-A links (thesis Sec. 2.2).

Every model is a frozen dataclass with

- ``sample(steps, rng) -> np.ndarray``: a boolean array of shape ``(steps,)``,
  ``True`` where the packet of that step is received. The result depends only on
  the model, ``steps`` and the state of ``rng``; models that draw random numbers
  do so in chunks whose sizes do not depend on ``steps``, so ``sample(n, rng)``
  is a prefix of ``sample(m, rng')`` (n <= m) when ``rng`` and ``rng'`` start
  in the same state.
- ``design_bounds``: ``(tau, T)`` when the model guarantees Assumption 1 (every
  received run followed by a dropout has length >= tau >= 1, every dropout run
  has length <= T >= 0), else ``None``. ``T = 0`` means no packet is ever lost.
  When no received run is ever followed by a dropout, any ``tau`` is valid and
  ``1`` is reported.
- ``expected_drop_rate()``: the long-run fraction of lost packets.
- ``to_spec()``: a table that :func:`channel_from_spec` turns back into the model.

:func:`sample_batch` draws the patterns of many episodes, one generator each, row ``r``
equal to ``sample(steps, rngs[r])``; :class:`Bounded` and :class:`Bernoulli` do the
work after the draws with array operations over all rows (the draws are the same).

Run-length conventions used by :func:`run_lengths` and :func:`respects_bounds`:
a sequence respects ``(tau, T)`` iff it is a prefix of an infinite sequence that
satisfies Assumption 1; i.e. every dropout run (the first and the last included)
is at most ``T`` long, and every received run that is followed by a dropout (the
first included) is at least ``tau`` long; only the final received run, which may
still continue, can be shorter than ``tau``. A leading dropout run is allowed, as
the thesis allows a dwell time of (2.7b) before the first phase (Sec. 2.3).
"""

from __future__ import annotations

import math
import numbers
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np

from lossympc.errors import LossyMPCError, ScenarioError

__all__ = [
    "BOUNDED_DEFAULT_P",
    "Bernoulli",
    "Bounded",
    "Channel",
    "ChannelError",
    "ChannelSpecError",
    "DoS",
    "GilbertElliott",
    "Perfect",
    "Trace",
    "TraceFileError",
    "channel_from_spec",
    "drop_rate",
    "respects_bounds",
    "run_lengths",
    "sample_batch",
]

#: Default ``p`` of :class:`Bounded`: for ``tau=2, T=3`` the long-run drop rate is
#: 0.39993 (the root of 3p^3 + 3p^2 + p - 2 = 0 is p = 0.55613), matching the
#: thesis' "endures 40% packet dropouts" (Sec. 2.5).
BOUNDED_DEFAULT_P = 0.556

_FIRST_CHUNK = 64
_MAX_CHUNK = 1 << 16
_RD = np.array([True, False])  # received run, then dropout run
_DR = ~_RD


class ChannelError(LossyMPCError, ValueError):
    """Invalid argument passed to a channel model or channel utility."""


class ChannelSpecError(ChannelError, ScenarioError):
    """Invalid channel parameters or channel table (one-line message); ``key`` is the dotted
    path of the offending key (e.g. ``"network.sensor.p"``) when there is one."""


class TraceFileError(ChannelSpecError):
    """A trace file that cannot be read or holds a token other than 0 or 1."""


@runtime_checkable
class Channel(Protocol):
    """Common interface of the packet-reception models."""

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Boolean reception pattern of shape ``(steps,)`` (True = received)."""
        ...

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(tau, T)`` of Assumption 1 when guaranteed, else None."""
        ...

    def expected_drop_rate(self) -> float:
        """Long-run fraction of lost packets."""
        ...

    def to_spec(self) -> dict[str, Any]:
        """Table accepted by :func:`channel_from_spec`."""
        ...


# --------------------------------------------------------------------------- validation


def _int(value: Any, name: str, minimum: int, err: type[ChannelError] = ChannelSpecError) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise err(f"{name} must be an integer >= {minimum}; got {value!r}")
    if value < minimum:
        raise err(f"{name} must be an integer >= {minimum}; got {value}")
    return int(value)


def _prob(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ChannelSpecError(f"{name} must be a probability in [0, 1]; got {value!r}")
    value = float(value)
    if math.isnan(value) or not 0.0 <= value <= 1.0:
        raise ChannelSpecError(f"{name} must be a probability in [0, 1]; got {value}")
    return value


def _steps_rng(steps: Any, rng: Any) -> int:
    steps = _int(steps, "steps", 0, ChannelError)
    if not isinstance(rng, np.random.Generator):
        raise ChannelError(
            f"rng must be a numpy.random.Generator (e.g. np.random.default_rng(seed)); "
            f"got {type(rng).__name__}"
        )
    return steps


def _as_received(received: Any, name: str = "received") -> np.ndarray:
    r = np.asarray(received)
    if r.ndim != 1:
        raise ChannelError(f"{name} must be a 1-D sequence of 0/1 or bool; got shape {r.shape}")
    if r.dtype == bool:
        return r
    if not np.issubdtype(r.dtype, np.number):
        raise ChannelError(f"{name} must hold only 0/1 (or bool); got dtype {r.dtype}")
    bad = np.flatnonzero((r != 0) & (r != 1))
    if bad.size:
        raise ChannelError(
            f"{name} must hold only 0/1 (or bool); entry {int(bad[0])} is {r[bad[0]].item()!r}"
        )
    return r.astype(bool)


def _emit(
    pieces: list[np.ndarray], pattern: np.ndarray, size: int, lengths: np.ndarray, remaining: int
) -> int:
    """Append runs ``pattern`` x ``size`` of ``lengths``, cut to ``remaining`` steps; return
    the steps still missing."""
    ends = np.cumsum(lengths)
    if ends[-1] >= remaining:
        last = int(np.searchsorted(ends, remaining))
        lengths = lengths[: last + 1].copy()
        lengths[last] -= ends[last] - remaining
    pieces.append(np.repeat(np.tile(pattern, size)[: lengths.size], lengths))
    return max(remaining - int(ends[-1]), 0)


def _lay_out(pattern: np.ndarray, lengths: np.ndarray, steps: int) -> np.ndarray:
    """``(b, steps)``: row ``r`` is the runs ``lengths[r]`` (alternating ``pattern``), cut
    to ``steps``; each row's lengths must add up to at least ``steps`` (what :func:`_emit`
    builds from one chunk)."""
    b, runs = lengths.shape
    if b == 0 or steps == 0:
        return np.ones((b, steps), dtype=bool)
    ends = np.minimum(np.cumsum(lengths, axis=1), steps)
    cut = np.diff(ends, axis=1, prepend=0)
    return np.repeat(np.tile(pattern, b * runs // 2), cut.ravel()).reshape(b, steps)


def _rows(channel: Channel, steps: int, rngs: Iterable[np.random.Generator]) -> np.ndarray:
    rows = [channel.sample(steps, rng) for rng in rngs]
    return np.stack(rows) if rows else np.ones((0, steps), dtype=bool)


def sample_batch(
    channel: Channel, steps: int, rngs: Iterable[np.random.Generator]
) -> np.ndarray:
    """The reception patterns of many episodes, ``(b, steps)`` bool: row ``r`` is
    ``channel.sample(steps, rngs[r])``, bit for bit.

    ``rngs`` is consumed in order, each generator's draws made before the next one is
    taken, so an iterator may hand out one generator re-seeded for each row. Models with
    a ``sample_batch`` method use it; any other model is sampled row by row.
    """
    batch = getattr(channel, "sample_batch", None)
    if batch is not None:
        return batch(steps, rngs)
    return _rows(channel, steps, rngs)


def _chunks():
    size = _FIRST_CHUNK
    while True:
        yield size
        size = min(2 * size, _MAX_CHUNK)


def _bounds_of_periodic(values: np.ndarray) -> tuple[int, int] | None:
    """``(tau, T)`` of the infinite sequence ``values`` repeated forever."""
    if not values.any():
        return None
    if values.all():
        return (1, 0)
    twice = np.concatenate([values, values])
    lengths, kinds = _runs(twice)
    complete_received = lengths[:-1][kinds[:-1]]
    return (int(complete_received.min()), int(lengths[~kinds].max()))


def _runs(r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run lengths and run values (True = received run) of a 1-D bool array."""
    if r.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool)
    edges = np.flatnonzero(r[1:] != r[:-1]) + 1
    bounds = np.concatenate(([0], edges, [r.size]))
    return np.diff(bounds), r[bounds[:-1]]


# --------------------------------------------------------------------------- utilities


def run_lengths(received: Any) -> tuple[np.ndarray, np.ndarray]:
    """Lengths of the received runs and of the dropout runs, each in order of occurrence.

    The first and last runs are included even though they may be cut by the ends of
    the sequence.
    """
    lengths, kinds = _runs(_as_received(received))
    return lengths[kinds], lengths[~kinds]


def respects_bounds(received: Any, tau: int, T: int) -> bool:
    """Whether ``received`` is a prefix of a sequence meeting Assumption 1 with ``(tau, T)``.

    Every dropout run must be at most ``T`` long; every received run followed by a
    dropout (the first run included) at least ``tau`` long; the final received run may
    be shorter than ``tau`` because it may still continue (Definition 1, (2.11)-(2.12)).
    """
    tau = _int(tau, "tau", 1, ChannelError)
    T = _int(T, "T", 0, ChannelError)
    lengths, kinds = _runs(_as_received(received))
    if lengths.size == 0:
        return True
    if (lengths[~kinds] > T).any():
        return False
    complete = lengths[:-1][kinds[:-1]]
    return bool((complete >= tau).all())


def drop_rate(received: Any) -> float:
    """Fraction of lost packets in ``received``."""
    r = _as_received(received)
    if r.size == 0:
        raise ChannelError("received is empty; drop_rate needs at least one step")
    return 1.0 - float(np.count_nonzero(r)) / r.size


# --------------------------------------------------------------------------- models


@dataclass(frozen=True)
class Perfect:
    """Lossless link (spec model ``"none"``): every packet is received."""

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """All-True array of shape ``(steps,)``; ``rng`` is not used."""
        return np.ones(_steps_rng(steps, rng), dtype=bool)

    @property
    def design_bounds(self) -> tuple[int, int]:
        """``(1, 0)``: no dropout ever."""
        return (1, 0)

    def expected_drop_rate(self) -> float:
        """0."""
        return 0.0

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "none"}``."""
        return {"model": "none"}


@dataclass(frozen=True)
class Bounded:
    """Random drops that satisfy Assumption 1 with ``(tau, T)`` by construction.

    The sequence starts with a received run (the thesis' example receives the first
    two measurements, Sec. 2.5). Within a received run the first ``tau`` packets are
    received; afterwards each step starts a dropout with probability ``p``. A dropout
    run continues with probability ``p`` while its length is below ``T``. Hence
    received runs have length ``tau + G`` with ``G ~ Geometric`` (failures before the
    first drop, mean ``(1-p)/p``), dropout runs ``min(G', T)`` with
    ``Pr{G' = j} = p^(j-1) (1-p)``. ``T = 0`` or ``p = 0`` never drops; ``p = 1``
    gives the periodic pattern of ``tau`` receptions and ``T`` dropouts.

    The default ``p = 0.556`` gives, for ``tau=2, T=3``, a long-run drop rate of
    0.3999 (:meth:`expected_drop_rate`); measured: 0.400 over 10^6 steps, 0.388 on
    average over 50-step episodes (the leading received run lowers short episodes).
    """

    tau: int
    T: int
    p: float = BOUNDED_DEFAULT_P

    def __post_init__(self) -> None:
        object.__setattr__(self, "tau", _int(self.tau, "tau", 1))
        object.__setattr__(self, "T", _int(self.T, "T", 0))
        object.__setattr__(self, "p", _prob(self.p, "p"))

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Reception pattern of shape ``(steps,)`` meeting ``respects_bounds(., tau, T)``."""
        steps = _steps_rng(steps, rng)
        tau, T, p = self.tau, self.T, self.p
        if steps == 0 or T == 0 or p == 0.0:
            return np.ones(steps, dtype=bool)
        if p == 1.0:
            return np.resize(np.repeat([True, False], [tau, T]), steps)
        pieces: list[np.ndarray] = []
        remaining = steps
        for size in _chunks():
            lengths = np.empty(2 * size, dtype=np.int64)
            # geometric() saturates at int64 max for tiny p; runs are cut at steps below
            lengths[0::2] = np.minimum(rng.geometric(p, size=size), steps) + (tau - 1)
            lengths[1::2] = np.minimum(rng.geometric(1.0 - p, size=size), T)
            remaining = _emit(pieces, _RD, size, lengths, remaining)
            if remaining == 0:
                break
        return np.concatenate(pieces)

    def sample_batch(self, steps: int, rngs: Iterable[np.random.Generator]) -> np.ndarray:
        """``(b, steps)``: row ``r`` is ``sample(steps, rngs[r])`` (see :func:`sample_batch`).

        When one chunk of runs covers ``steps`` for certain (``steps <= 64 (tau + 1)``),
        each row is one chunk's draws and the runs are laid out for all rows at once.
        """
        steps = _int(steps, "steps", 0, ChannelError)
        tau, T, p, size = self.tau, self.T, self.p, _FIRST_CHUNK
        if steps == 0 or T == 0 or p == 0.0 or p == 1.0 or steps > size * (tau + 1):
            return _rows(self, steps, rngs)
        received, dropped = [], []
        for rng in rngs:
            _steps_rng(steps, rng)
            received.append(rng.geometric(p, size=size))
            dropped.append(rng.geometric(1.0 - p, size=size))
        b = len(received)
        lengths = np.empty((b, 2 * size), dtype=np.int64)
        if b:
            lengths[:, 0::2] = np.minimum(np.stack(received), steps) + (tau - 1)
            lengths[:, 1::2] = np.minimum(np.stack(dropped), T)
        return _lay_out(_RD, lengths, steps)

    @property
    def design_bounds(self) -> tuple[int, int]:
        """``(tau, T)``."""
        return (self.tau, self.T)

    def expected_drop_rate(self) -> float:
        """Renewal-reward rate ``E[D] / (E[R] + E[D])``.

        ``E[R] = tau + (1-p)/p`` and ``E[D] = sum_{j<T} p^j``.
        """
        if self.T == 0 or self.p == 0.0:
            return 0.0
        mean_received = self.tau + (1.0 - self.p) / self.p
        mean_dropped = sum(self.p**j for j in range(self.T))
        return mean_dropped / (mean_received + mean_dropped)

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "bounded", "tau": ..., "T": ..., "p": ...}``."""
        return {"model": "bounded", "tau": self.tau, "T": self.T, "p": self.p}


@dataclass(frozen=True)
class Bernoulli:
    """I.i.d. drops with probability ``p`` (Remark 1)."""

    p: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _prob(self.p, "p"))

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Reception pattern: step k received iff ``U_k >= p``, ``U_k ~ U[0, 1)``."""
        steps = _steps_rng(steps, rng)
        return rng.random(steps) >= self.p

    def sample_batch(self, steps: int, rngs: Iterable[np.random.Generator]) -> np.ndarray:
        """``(b, steps)``: row ``r`` is ``sample(steps, rngs[r])`` (see :func:`sample_batch`)."""
        steps = _int(steps, "steps", 0, ChannelError)
        rows = []
        for rng in rngs:
            _steps_rng(steps, rng)
            rows.append(rng.random(steps))
        if not rows:
            return np.ones((0, steps), dtype=bool)
        return np.stack(rows) >= self.p

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(1, 0)`` for ``p = 0``; otherwise no bound on dropout runs (None)."""
        return (1, 0) if self.p == 0.0 else None

    def expected_drop_rate(self) -> float:
        """``p``."""
        return self.p

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "bernoulli", "p": ...}``."""
        return {"model": "bernoulli", "p": self.p}


@dataclass(frozen=True)
class GilbertElliott:
    """Two-state Markov (Gilbert-Elliott) losses with the gap law (2.3).

    Mapping to (2.3): ``q = Pr{received | previous received}`` and
    ``p = Pr{dropped | previous dropped}``. With ``k_i`` the instants of reception,
    ``Pr{k_{i+1} - k_i = 1} = q`` and ``Pr{k_{i+1} - k_i = j} = (1-q)(1-p) p^(j-2)``
    for ``j >= 2``, i.e. a gap ``j`` is ``j - 1`` consecutive dropouts. The sequence
    starts with a reception at step 0 (``k_0 = 0``). Stationary drop rate:
    ``(1-q) / ((1-p) + (1-q))``.
    """

    p: float
    q: float

    def __post_init__(self) -> None:
        object.__setattr__(self, "p", _prob(self.p, "p"))
        object.__setattr__(self, "q", _prob(self.q, "q"))

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Reception pattern of shape ``(steps,)``; step 0 is received."""
        steps = _steps_rng(steps, rng)
        if steps == 0 or self.q == 1.0:
            return np.ones(steps, dtype=bool)
        pieces = [np.ones(1, dtype=bool)]
        remaining = steps - 1
        for size in _chunks():
            if remaining == 0:
                break
            direct = rng.random(size) < self.q
            if self.p == 1.0:
                drops = np.full(size, steps, dtype=np.int64)  # a dropout never ends
            else:
                drops = np.minimum(rng.geometric(1.0 - self.p, size=size), steps)
            drops[direct] = 0
            lengths = np.empty(2 * size, dtype=np.int64)
            lengths[0::2] = drops
            lengths[1::2] = 1
            remaining = _emit(pieces, _DR, size, lengths, remaining)
        return np.concatenate(pieces)

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(1, 0)`` if ``q = 1``, ``(1, 1)`` if ``p = 0``, else None (unbounded runs)."""
        if self.q == 1.0:
            return (1, 0)
        if self.p == 0.0:
            return (1, 1)
        return None

    def gap_probability(self, j: int) -> float:
        """``Pr{k_{i+1} - k_i = j}`` of (2.3)."""
        j = _int(j, "j", 1, ChannelError)
        if j == 1:
            return self.q
        return (1.0 - self.q) * (1.0 - self.p) * self.p ** (j - 2)

    def expected_drop_rate(self) -> float:
        """Stationary drop rate ``(1-q) / ((1-p) + (1-q))`` (0 when ``q = 1``)."""
        if self.q == 1.0:
            return 0.0
        return (1.0 - self.q) / ((1.0 - self.p) + (1.0 - self.q))

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "gilbert-elliott", "p": ..., "q": ...}``."""
        return {"model": "gilbert-elliott", "p": self.p, "q": self.q}


@dataclass(frozen=True)
class DoS:
    """Deterministic denial-of-service windows.

    Packets are dropped during ``[start + i*period, start + i*period + duration)``
    for ``i = 0, 1, ...``; ``period`` 0 or None means the single window ``i = 0``.
    ``0 < period <= duration`` drops everything from ``start`` on.
    """

    start: int
    duration: int
    period: int | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "start", _int(self.start, "start", 0))
        object.__setattr__(self, "duration", _int(self.duration, "duration", 0))
        period = None if self.period is None else _int(self.period, "period", 0)
        object.__setattr__(self, "period", period or None)

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Reception pattern of shape ``(steps,)``; ``rng`` is not used."""
        k = np.arange(_steps_rng(steps, rng)) - self.start
        if self.period is None:
            attacked = (k >= 0) & (k < self.duration)
        else:
            attacked = (k >= 0) & (k % self.period < self.duration)
        return ~attacked

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(tau, duration)``; tau is the shortest received run before a window."""
        if self.duration == 0:
            return (1, 0)
        if self.period is not None and self.period <= self.duration:
            return None
        gaps = [self.start] if self.start > 0 else []
        if self.period is not None:
            gaps.append(self.period - self.duration)
        return (min(gaps, default=1), self.duration)

    def expected_drop_rate(self) -> float:
        """``duration / period`` (capped at 1); 0 for a single window."""
        if self.period is None:
            return 0.0
        return min(1.0, self.duration / self.period)

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "dos", "start": ..., "duration": ..., "period": ...}``."""
        spec: dict[str, Any] = {"model": "dos", "start": self.start, "duration": self.duration}
        if self.period is not None:
            spec["period"] = self.period
        return spec


_TOKEN = re.compile(r"[^\s,]+")


@dataclass(frozen=True)
class Trace:
    """Replay of a recorded 0/1 sequence (1 = received), repeated when too short.

    ``design_bounds`` are those of the trace repeated forever, so they also hold for
    every prefix.
    """

    values: tuple[int, ...]
    path: str | None = field(default=None, compare=False)
    _array: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        values = self.values
        if isinstance(values, np.ndarray):
            values = values.tolist()
        if isinstance(values, str | bytes) or not isinstance(values, Sequence):
            raise ChannelSpecError(
                f"values must be a sequence of 0/1; got {type(self.values).__name__}"
            )
        if len(values) == 0:
            raise ChannelSpecError("values is empty; give at least one 0/1 value")
        for i, v in enumerate(values):
            if isinstance(v, bool | np.bool_):
                continue
            if not isinstance(v, numbers.Integral) or v not in (0, 1):
                raise ChannelSpecError(f"values[{i}] is {v!r}; a trace holds only 0 and 1")
        clean = tuple(int(v) for v in values)
        array = np.array(clean, dtype=bool)
        array.setflags(write=False)
        object.__setattr__(self, "values", clean)
        object.__setattr__(self, "_array", array)

    @classmethod
    def from_file(cls, path: str | Path) -> Trace:
        """Read 0/1 tokens separated by whitespace, commas or newlines; ``#`` starts a comment."""
        from lossympc._atomic_io import read_regular_file

        path = Path(path)
        try:  # a regular file of bounded size only: never a FIFO or a device (issue 12)
            data = read_regular_file(path, 1 << 30, "trace file")
            text = data.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise TraceFileError(
                f"trace file {str(path)!r} is not UTF-8 text (byte {exc.start}); write 0/1 "
                "tokens"
            ) from None
        except (OSError, ValueError) as exc:
            raise TraceFileError(f"{exc}") from None
        values: list[int] = []
        for lineno, line in enumerate(text.splitlines(), start=1):
            for m in _TOKEN.finditer(line.split("#", 1)[0]):
                token = m.group()
                if token not in ("0", "1"):
                    raise TraceFileError(
                        f"trace file {str(path)!r}: token {token[:12]!r}"
                        f"{'...' if len(token) > 12 else ''} (entry {len(values) + 1}, "
                        f"line {lineno}, column {m.start() + 1}) is not 0 or 1"
                    )
                values.append(int(token))
        if not values:
            raise TraceFileError(f"trace file {str(path)!r} holds no 0/1 values")
        return cls(tuple(values), path=str(path))

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """The trace, cyclically repeated or cut to ``(steps,)``; ``rng`` is not used."""
        return np.resize(self._array, _steps_rng(steps, rng))

    @property
    def design_bounds(self) -> tuple[int, int] | None:
        """``(tau, T)`` of the periodic repetition; None if it never receives."""
        return _bounds_of_periodic(self._array)

    def expected_drop_rate(self) -> float:
        """Fraction of zeros in the trace."""
        return drop_rate(self._array)

    def to_spec(self) -> dict[str, Any]:
        """``{"model": "trace", "file": ...}`` if read from a file, else with ``values``."""
        if self.path is not None:
            return {"model": "trace", "file": self.path}
        return {"model": "trace", "values": list(self.values)}


# --------------------------------------------------------------------------- spec tables


def channel_from_spec(spec: Mapping[str, Any], base_dir: str | Path | None = None) -> Channel:
    """Build a channel model from a table, e.g. ``{"model": "bernoulli", "p": 0.3}``.

    Shorthand for ``ChannelSpec.parse(spec, "channel", base_dir).channel()``
    (:class:`~lossympc.network.spec.ChannelSpec`, whose key table lists the models and their
    keys); design bounds ``tau``/``T`` in a probabilistic table are accepted and do not change
    the model. A relative trace ``file`` is resolved against ``base_dir`` when given. Raises
    :class:`ChannelSpecError` with a one-line message.
    """
    from lossympc.network.spec import ChannelSpec

    return ChannelSpec.coerce(spec, "channel", base_dir).channel()
