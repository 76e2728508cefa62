"""The draws of ``EpisodeRunner._draws`` (link patterns, ``w``, ``v`` of a group of
episodes) compiled with Numba, bit for bit the same.

Bit-identical: the kernel makes NumPy's draws from the same states in the same order:
PCG64's 128-bit LCG step and XSL-RR output (``pcg64.h``; states from
:func:`~lossympc.sim.streams.pcg64_state_words`), ``random()`` = ``(next_uint64 >> 11) *
2**-53``, ``geometric(p)`` by NumPy's search method (its choice for ``p >= 1/3``; one
output per draw, so Bounded's dropout draws, which follow a chunk's received-run draws, are
reached by jump-ahead and both drawn only as far as the pattern needs), ``integers(k)`` by
NumPy's 32-bit Lemire method; then the Python path's arithmetic (``u * (upper - lower) +
lower``, two roundings). tests/sim/test_compiled_draws.py checks each against NumPy.

Compiled: Perfect, Bernoulli and Bounded links (``p`` and ``1 - p`` >= 1/3, or no draws:
``p`` in {0, 1}, ``T = 0``); sets drawn ``"uniform"`` from a box or ``"worst"`` (a vertex).
:func:`build` returns None (draw in Python) for the rest: other link models (subclasses
too), a geometric parameter below 1/3 (NumPy draws it by inversion with its ziggurat
exponential), non-box uniform sets (rejection), ``noise = "ball"``, no Numba. NumPy's
generators are left untouched (the Python path leaves them after the last episode's draws).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lossympc.network.channels import Bernoulli, Bounded, Perfect

try:
    import numba
except ImportError:  # pragma: no cover - numba is optional: the Python path draws
    numba = None

__all__ = ["CompiledDraws", "build", "channel_params", "sampler_params"]

#: Smallest ``p`` that NumPy's ``geometric`` draws by search (distributions.c's literal).
GEOMETRIC_SEARCH_MIN = 0.333333333333333333333333

# channel and sampler kinds of the kernel
_PERFECT, _BERNOULLI, _BOUNDED = 0, 1, 2
_NONE, _BOX, _VERTEX = -1, 0, 1

_U = np.uint64
_M32 = _U(0xFFFFFFFF)
_MULT_HI = _U(2549297995355413924)  # PCG_DEFAULT_MULTIPLIER_128, high and low words
_MULT_LO = _U(4865540595714422341)
_S11, _S32, _S58, _S63, _S64 = _U(11), _U(32), _U(58), _U(63), _U(64)
_ONE, _ZERO = _U(1), _U(0)
_TWO_M53 = 1.0 / 9007199254740992.0
_FIRST_CHUNK, _MAX_CHUNK = 64, 1 << 16  # Bounded's chunks of runs: 64, 128, ... up to this


def _njit(func: Any) -> Any:
    return numba.njit(cache=True)(func) if numba is not None else func


@_njit
def _mul128(a_hi: np.uint64, a_lo: np.uint64, b_hi: np.uint64, b_lo: np.uint64
            ) -> tuple[np.uint64, np.uint64]:  # fmt: skip
    """``a * b`` mod 2^128 as (high, low): ``a_lo * b_lo`` in full from 32-bit halves."""
    a0, a1 = a_lo & _M32, a_lo >> _S32
    b0, b1 = b_lo & _M32, b_lo >> _S32
    p00, p01, p10 = a0 * b0, a0 * b1, a1 * b0
    mid = (p00 >> _S32) + (p01 & _M32) + (p10 & _M32)
    hi = a1 * b1 + (p01 >> _S32) + (p10 >> _S32) + (mid >> _S32)
    lo = (p00 & _M32) | (mid << _S32)
    return hi + a_hi * b_lo + a_lo * b_hi, lo


@_njit
def _add128(a_hi: np.uint64, a_lo: np.uint64, b_hi: np.uint64, b_lo: np.uint64
            ) -> tuple[np.uint64, np.uint64]:  # fmt: skip
    lo = a_lo + b_lo
    return a_hi + b_hi + (_ONE if lo < a_lo else _ZERO), lo


@_njit
def _next64(g: np.ndarray) -> np.uint64:
    """One PCG64 output; ``g`` = (state_hi, state_lo, inc_hi, inc_lo, has32, u32)."""
    hi, lo = _mul128(g[0], g[1], _MULT_HI, _MULT_LO)
    hi, lo = _add128(hi, lo, g[2], g[3])
    g[0], g[1] = hi, lo
    x, r = hi ^ lo, hi >> _S58
    return (x >> r) | (x << ((_S64 - r) & _S63))


@_njit
def _advance(g: np.ndarray, delta: int) -> None:
    """Step ``g``'s state ``delta`` times at once (the LCG's jump-ahead, as
    ``PCG64.advance``): ``state = M^delta state + (M^(delta-1) + ... + 1) inc``."""
    acc_hi, acc_lo, add_hi, add_lo = _ZERO, _ONE, _ZERO, _ZERO
    cur_hi, cur_lo, inc_hi, inc_lo = _MULT_HI, _MULT_LO, g[2], g[3]
    while delta > 0:
        if delta & 1:
            acc_hi, acc_lo = _mul128(acc_hi, acc_lo, cur_hi, cur_lo)
            add_hi, add_lo = _mul128(add_hi, add_lo, cur_hi, cur_lo)
            add_hi, add_lo = _add128(add_hi, add_lo, inc_hi, inc_lo)
        p_hi, p_lo = _add128(cur_hi, cur_lo, _ZERO, _ONE)
        inc_hi, inc_lo = _mul128(p_hi, p_lo, inc_hi, inc_lo)
        cur_hi, cur_lo = _mul128(cur_hi, cur_lo, cur_hi, cur_lo)
        delta >>= 1
    hi, lo = _mul128(acc_hi, acc_lo, g[0], g[1])
    g[0], g[1] = _add128(hi, lo, add_hi, add_lo)


@_njit
def _next_double(g: np.ndarray) -> float:
    return float(_next64(g) >> _S11) * _TWO_M53


@_njit
def _next32(g: np.ndarray) -> np.uint64:
    """NumPy's ``pcg64_next32``: the low half of a draw, its high half kept for the next."""
    if g[4] != _ZERO:
        g[4] = _ZERO
        return g[5]
    v = _next64(g)
    g[4], g[5] = _ONE, v >> _S32
    return v & _M32


@_njit
def _geometric(g: np.ndarray, p: float) -> np.int64:
    """NumPy's ``random_geometric_search`` (trials up to the first success)."""
    x = np.int64(1)
    total = prod = p
    q = 1.0 - p
    u = _next_double(g)
    while u > total:
        prod *= q
        total += prod
        x += 1
    return x


@_njit
def _bounded32(g: np.ndarray, rng: np.uint64) -> np.uint64:
    """NumPy's ``buffered_bounded_lemire_uint32``: uniform in ``[0, rng]``, rng < 2^32 - 1."""
    excl = rng + _ONE
    m = _next32(g) * excl
    left = m & _M32
    if left < excl:
        threshold = (_M32 - rng) % excl
        while left < threshold:
            m = _next32(g) * excl
            left = m & _M32
    return m >> _S32


@_njit
def _seat(g: np.ndarray, states: np.ndarray, row: int, stream: int) -> None:
    for i in range(4):
        g[i] = states[row, stream, i]
    g[4], g[5] = _ZERO, _ZERO


@_njit
def _channel(kind: int, ipar: np.ndarray, fpar: np.ndarray, g: np.ndarray, steps: int,
             out: np.ndarray, gd: np.ndarray) -> None:  # fmt: skip
    """One row of ``sample(steps, rng)`` (``gd``: scratch, 6 words)."""
    if kind == _BERNOULLI:
        p = fpar[0]
        for k in range(steps):
            out[k] = _next_double(g) >= p
        return
    tau, T = ipar[0], ipar[1]
    p, q = fpar[0], fpar[1]
    if kind == _PERFECT or steps == 0 or T == 0 or p == 0.0:
        out[:steps] = True
        return
    if p == 1.0:  # tau received, T dropped, repeated
        for k in range(steps):
            out[k] = k % (tau + T) < tau
        return
    # A chunk is size received-run draws, then size dropout-run draws, one 64-bit output
    # each (the search method): run i's lengths are drawn from g (the chunk's start) and
    # gd (g advanced by size) as far as the pattern needs them.
    pos, size = 0, _FIRST_CHUNK
    while True:
        gd[:] = g
        _advance(gd, size)
        for _ in range(size):
            end = min(pos + min(_geometric(g, p), steps) + (tau - 1), steps)
            out[pos:end] = True
            pos = end
            if pos >= steps:
                return
            end = min(pos + min(_geometric(gd, q), T), steps)
            out[pos:end] = False
            pos = end
            if pos >= steps:
                return
        g[:] = gd  # every draw of the chunk made: the next starts after them
        size = min(2 * size, _MAX_CHUNK)


@_njit
def _points(kind: int, a: np.ndarray, b: np.ndarray, g: np.ndarray, out: np.ndarray) -> None:
    """One row of ``SetSampler.sample_batch``: ``out`` (steps, d)."""
    steps, d = out.shape
    if kind == _BOX:  # random(out=...), then * (upper - lower), then + lower
        for k in range(steps):
            for j in range(d):
                out[k, j] = _next_double(g) * b[0, j] + a[0, j]
        return
    nv = a.shape[0]  # a vertex: integers(nv, size=steps)
    rng = np.uint64(nv - 1)
    for k in range(steps):
        i = 0 if nv == 1 else np.int64(_bounded32(g, rng))
        for j in range(d):
            out[k, j] = a[i, j]


@_njit
def _fill(states: np.ndarray, start: int, count: int, steps: int,
          s_kind: int, s_ipar: np.ndarray, s_fpar: np.ndarray,
          a_kind: int, a_ipar: np.ndarray, a_fpar: np.ndarray,
          w_kind: int, w_a: np.ndarray, w_b: np.ndarray,
          v_kind: int, v_a: np.ndarray, v_b: np.ndarray,
          s_ok: np.ndarray, a_ok: np.ndarray, w: np.ndarray, v: np.ndarray) -> None:  # fmt: skip
    g, gd = np.zeros(6, dtype=np.uint64), np.zeros(6, dtype=np.uint64)
    for r in range(count):
        row = start + r
        _seat(g, states, row, 0)
        _channel(s_kind, s_ipar, s_fpar, g, steps, s_ok[r], gd)
        _seat(g, states, row, 1)
        _channel(a_kind, a_ipar, a_fpar, g, steps, a_ok[r], gd)
        _seat(g, states, row, 2)
        _points(w_kind, w_a, w_b, g, w[r])
        if v_kind != _NONE:
            _seat(g, states, row, 3)
            _points(v_kind, v_a, v_b, g, v[r])


ChannelParams = tuple[int, np.ndarray, np.ndarray]
SamplerParams = tuple[int, np.ndarray, np.ndarray]


def channel_params(channel: Any) -> ChannelParams | None:
    """``(kind, int params, float params)`` of a channel the kernel draws, else None."""
    ints, floats = np.zeros(2, dtype=np.int64), np.zeros(2)
    kind = type(channel)  # exact types: a subclass may draw otherwise
    if kind is Perfect:
        return _PERFECT, ints, floats
    if kind is Bernoulli:
        floats[0] = channel.p
        return _BERNOULLI, ints, floats
    if kind is Bounded:
        p, q = float(channel.p), 1.0 - float(channel.p)  # q: the dropout runs' parameter
        draws = channel.T != 0 and p not in (0.0, 1.0)
        if draws and not (p >= GEOMETRIC_SEARCH_MIN and q >= GEOMETRIC_SEARCH_MIN):
            return None  # NumPy draws geometric(p < 1/3) by inversion (ziggurat)
        ints[:] = channel.tau, channel.T
        floats[:] = p, q
        return _BOUNDED, ints, floats
    return None


def sampler_params(sampler: Any) -> SamplerParams | None:
    """``(kind, a, b)`` of a :class:`~lossympc.sim.linear.SetSampler` the kernel draws
    (a box: ``a`` the lower corner, ``b`` the widths, each (1, d); a vertex: ``a`` the
    vertices), ``(-1, ., .)`` for None, else None."""
    empty = np.zeros((1, 1))
    if sampler is None:
        return _NONE, empty, empty
    from lossympc.sim.linear import SetSampler

    if type(sampler) is not SetSampler or sampler.center is not None:
        return None
    if sampler.mode == "uniform" and sampler.is_box:
        lower = np.ascontiguousarray(sampler.lower, dtype=float).reshape(1, -1)
        width = np.ascontiguousarray(sampler.upper - sampler.lower, dtype=float)
        return _BOX, lower, width.reshape(1, -1)
    if sampler.mode == "worst" and sampler.vertices is not None:
        verts = np.ascontiguousarray(sampler.vertices, dtype=float)
        if verts.ndim != 2 or not 1 <= verts.shape[0] < 0xFFFFFFFF:
            return None
        return _VERTEX, verts, empty
    return None


class CompiledDraws:
    """The compiled draws of one runner's channels and sets (made by :func:`build`)."""

    def __init__(
        self,
        sensor: ChannelParams,
        actuator: ChannelParams,
        w: SamplerParams,
        v: SamplerParams,
    ) -> None:
        self._args = (*sensor, *actuator, *w, *v)
        #: the last dimension of ``w`` and ``v`` the kernel writes (it checks no bounds)
        self._dims = (w[1].shape[1], None if v[0] == _NONE else v[1].shape[1])

    def fill(self, states: np.ndarray, start: int, count: int, steps: int, out: Any) -> None:
        """Rows ``:count`` of ``out`` (a ``_Draws``: ``s_ok``, ``a_ok`` (>= count, steps)
        bool, ``w`` (>= count, steps, n), ``v`` (>= count, steps, p), C-contiguous) from the
        streams of ``states[start:start+count]`` (``(E, 4, 4)`` uint64, from
        :func:`~lossympc.sim.streams.pcg64_state_words`); ``v`` only when the runner has
        a ``v`` sampler. The same values as ``EpisodeRunner._draws``, bit for bit."""
        if states.dtype != np.uint64 or states.ndim != 3 or states.shape[1:] != (4, 4):
            raise ValueError(f"states must be (E, 4, 4) uint64; got {states.dtype} "
                             f"{states.shape}")  # fmt: skip
        if not 0 <= start <= start + count <= states.shape[0]:
            raise ValueError(f"episodes {start}:{start + count} outside the {states.shape[0]} "
                             "prepared")  # fmt: skip
        arrays = (out.s_ok, out.a_ok, out.w, out.v)
        for a in arrays:
            if a.shape[0] < count or a.shape[1] != steps or not a.flags.c_contiguous:
                raise ValueError(f"out's arrays must be C-contiguous, (>= {count}, {steps}, .)")
        for name, a, d in (("w", out.w, self._dims[0]), ("v", out.v, self._dims[1])):
            if d is not None and a.shape[2:] != (d,):
                raise ValueError(f"out.{name} must be (>= {count}, {steps}, {d}); got {a.shape}")
        _fill(np.ascontiguousarray(states), int(start), int(count), int(steps), *self._args,
              *arrays)  # fmt: skip


def _constants_agree() -> bool:
    """The kernels' copies of the Python paths' constants (kept in this file: Numba's disk
    cache is keyed to it and freezes the globals it read, so constants imported from
    elsewhere could go stale) still equal them: PCG64's multiplier and word mask
    (:mod:`~lossympc.sim.streams`), Bounded's chunk sizes (:mod:`~lossympc.network.channels`)."""
    from lossympc.network import channels
    from lossympc.sim import streams

    return (
        (int(_MULT_HI) << 64) + int(_MULT_LO) == streams._PCG_MULT
        and int(_M32) == streams._M32
        and (_FIRST_CHUNK, _MAX_CHUNK) == (channels._FIRST_CHUNK, channels._MAX_CHUNK)
    )


def build(runner: Any) -> CompiledDraws | None:
    """The compiled draws of ``runner`` (an ``EpisodeRunner``), or None when one of its
    channels or sets is drawn otherwise (see the module docstring) or Numba is missing."""
    if numba is None or not _constants_agree():
        return None
    sensor, actuator = channel_params(runner.sensor), channel_params(runner.actuator)
    w, v = sampler_params(runner.w_sampler), sampler_params(runner.v_sampler)
    if sensor is None or actuator is None or w is None or v is None or w[0] == _NONE:
        return None
    return CompiledDraws(sensor, actuator, w, v)
