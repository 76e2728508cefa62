"""The random streams of many episodes at once, drawn exactly as :func:`episode_rngs` draws.

Stream ``j`` of episode ``i`` of base seed ``s`` is
``Generator(PCG64(SeedSequence([s, i], spawn_key=(j,))))`` (see :mod:`lossympc.sim.linear`).
Building four such generators costs about 40 us per episode, most of it in
``SeedSequence`` (hashing) and ``PCG64``'s seeding. :class:`EpisodeStreams` computes the
same 128-bit PCG64 states for a whole batch of episodes with array operations (NumPy's
``SeedSequence`` hash, vectorized over episodes; then PCG64's two seeding steps) and
puts them, one episode at a time, into four generators built once: the draws are those
of fresh generators, bit for bit (tests/sim/test_lockstep_parts.py compares them with NumPy's
own ``SeedSequence`` and ``PCG64`` on many seeds, small and large).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

__all__ = ["EpisodeStreams", "pcg64_state_words", "pcg64_states"]

# NumPy's SeedSequence constants (numpy/random/bit_generator.pyx; O'Neill's seed_seq)
_POOL = 4
_INIT_A, _MULT_A = 0x43B0D7E5, 0x931E8875
_INIT_B, _MULT_B = 0x8B51F9DD, 0x58F38DED
_MIX_L, _MIX_R = 0xCA01F9DD, 0x4973F715
_SHIFT = 16
_M32 = 0xFFFFFFFF
# PCG64's 128-bit LCG multiplier (pcg64.h, PCG_DEFAULT_MULTIPLIER_128)
_PCG_MULT = (2549297995355413924 << 64) + 4865540595714422341
_M128 = (1 << 128) - 1


def _words(value: int) -> list[int]:
    """``value`` as little-endian 32-bit words, as ``SeedSequence`` reads an int."""
    if value <= _M32:
        return [value]
    out = []
    while value > 0:
        out.append(value & _M32)
        value >>= 32
    return out


def _pool(entropy: np.ndarray) -> np.ndarray:
    """``SeedSequence.pool`` of each row of ``entropy`` ((R, len) uint32): (R, 4) uint32."""
    u32 = np.uint32
    hash_const = [_INIT_A]

    def hashmix(value: np.ndarray) -> np.ndarray:
        value = value ^ u32(hash_const[0])
        hash_const[0] = (hash_const[0] * _MULT_A) & _M32
        value = value * u32(hash_const[0])
        return value ^ (value >> u32(_SHIFT))

    def mix(x: np.ndarray, y: np.ndarray) -> np.ndarray:
        r = u32(_MIX_L) * x - u32(_MIX_R) * y
        return r ^ (r >> u32(_SHIFT))

    rows, length = entropy.shape
    zeros = np.zeros(rows, dtype=np.uint32)
    mixer = [hashmix(entropy[:, i] if i < length else zeros) for i in range(_POOL)]
    for i_src in range(_POOL):
        for i_dst in range(_POOL):
            if i_src != i_dst:
                mixer[i_dst] = mix(mixer[i_dst], hashmix(mixer[i_src]))
    for i_src in range(_POOL, length):
        for i_dst in range(_POOL):
            mixer[i_dst] = mix(mixer[i_dst], hashmix(entropy[:, i_src]))
    return np.stack(mixer, axis=1)


def _generate_state(pool: np.ndarray) -> np.ndarray:
    """``SeedSequence.generate_state(4, np.uint64)`` of each pool row: (R, 4) uint64."""
    u32 = np.uint32
    hash_const = _INIT_B
    words = np.empty((pool.shape[0], 8), dtype=np.uint32)
    for i in range(8):
        v = pool[:, i % _POOL] ^ u32(hash_const)
        hash_const = (hash_const * _MULT_B) & _M32
        v = v * u32(hash_const)
        words[:, i] = v ^ (v >> u32(_SHIFT))
    lo, hi = words[:, 0::2].astype(np.uint64), words[:, 1::2].astype(np.uint64)
    return lo | (hi << np.uint64(32))


def _mul64(a: np.ndarray, b: int) -> tuple[np.ndarray, np.ndarray]:
    """The 128-bit product of uint64 ``a`` and the constant ``b``, as (high, low)."""
    m32 = np.uint64(_M32)
    s32 = np.uint64(32)
    a0, a1 = a & m32, a >> s32
    b0, b1 = np.uint64(b & _M32), np.uint64(b >> 32)
    p00, p01, p10, p11 = a0 * b0, a0 * b1, a1 * b0, a1 * b1
    mid = (p00 >> s32) + (p01 & m32) + (p10 & m32)
    return p11 + (p01 >> s32) + (p10 >> s32) + (mid >> s32), (p00 & m32) | (mid << s32)


def _pcg64_seed(
    s_hi: np.ndarray, s_lo: np.ndarray, q_hi: np.ndarray, q_lo: np.ndarray
) -> tuple[tuple[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """PCG64's seeding (``pcg_setseq_128_srandom_r``) of initial state ``s`` and sequence
    ``q`` (128-bit, as uint64 halves), vectorized: ``inc = 2 q + 1``,
    ``state = (inc + s) * MULT + inc`` (mod 2^128). Returns ((state_hi, inc_hi),
    (state_lo, inc_lo))."""
    one = np.uint64(1)
    inc_hi = (q_hi << one) | (q_lo >> np.uint64(63))
    inc_lo = (q_lo << one) | one
    t_lo = inc_lo + s_lo
    t_hi = inc_hi + s_hi + (t_lo < inc_lo).astype(np.uint64)
    m_hi, m_lo = _PCG_MULT >> 64, _PCG_MULT & ((1 << 64) - 1)
    p_hi, p_lo = _mul64(t_lo, m_lo)
    p_hi = p_hi + t_hi * np.uint64(m_lo) + t_lo * np.uint64(m_hi)
    st_lo = p_lo + inc_lo
    st_hi = p_hi + inc_hi + (st_lo < p_lo).astype(np.uint64)
    return (st_hi, inc_hi), (st_lo, inc_lo)


def pcg64_states(
    seed: int, episodes: Sequence[int], streams: int = 4
) -> list[list[tuple[int, int]]]:
    """``(state, inc)`` of ``PCG64(SeedSequence([seed, i], spawn_key=(j,)))``, as Python
    ints, for each episode ``i`` (outer list) and stream ``j < streams`` (inner list): the
    words of :func:`pcg64_state_words` joined.

    ``seed`` and the episodes are ints >= 0 (validated by the caller).
    """
    words = pcg64_state_words(seed, episodes, streams)
    return [[((a << 64) | b, (c << 64) | d) for a, b, c, d in row] for row in words.tolist()]


def pcg64_state_words(seed: int, episodes: Sequence[int], streams: int = 4) -> np.ndarray:
    """``PCG64(SeedSequence([seed, i], spawn_key=(j,)))``'s ``(state, inc)`` as uint64
    words, for each episode ``i`` and stream ``j < streams``:
    ``(len(episodes), streams, 4)``, each ``(state_hi, state_lo, inc_hi, inc_lo)``
    (``state = state_hi * 2^64 + state_lo``, likewise ``inc``).

    ``seed`` and the episodes are ints >= 0 (validated by the caller).
    """
    eps = [int(e) for e in episodes]
    seed_words = _words(int(seed))
    out = np.empty((len(eps), streams, 4), dtype=np.uint64)
    if eps and max(eps) <= _M32:
        groups = {1: np.arange(len(eps))}
    else:
        lens: dict[int, list[int]] = {}
        for r, e in enumerate(eps):  # rows of equal entropy length are hashed together
            lens.setdefault(len(_words(e)), []).append(r)
        groups = {k: np.array(v, dtype=np.intp) for k, v in lens.items()}
    with np.errstate(over="ignore"):
        for ep_len, rows in groups.items():
            run = len(seed_words) + ep_len
            width = max(run, _POOL) + 1  # run entropy, zero-padded to the pool, + spawn key
            ent = np.zeros((rows.size, streams, width), dtype=np.uint32)
            ent[:, :, : len(seed_words)] = seed_words
            if ep_len == 1:
                ent[:, :, len(seed_words)] = np.array(
                    [eps[r] for r in rows.tolist()], dtype=np.uint32
                )[:, None]
            else:
                ent[:, :, len(seed_words) : run] = np.array(
                    [_words(eps[r]) for r in rows.tolist()], dtype=np.uint32
                )[:, None, :]
            ent[:, :, -1] = np.arange(streams, dtype=np.uint32)
            v = _generate_state(_pool(ent.reshape(-1, width)))
            (st_hi, inc_hi), (st_lo, inc_lo) = _pcg64_seed(v[:, 0], v[:, 1], v[:, 2], v[:, 3])
            out[rows] = np.stack([st_hi, st_lo, inc_hi, inc_lo], axis=1).reshape(
                rows.size, streams, 4
            )
    return out


class EpisodeStreams:
    """Four generators (the :data:`~lossympc.sim.linear.STREAMS`), re-seeded per episode.

    ``prepare(seed, episodes)`` computes the states of a batch; ``seat(r)`` puts row ``r``'s
    states into the generators and returns them (the same objects every time, each in
    the state of a fresh ``episode_rngs(seed, episodes[r])`` generator).
    """

    def __init__(self, streams: int = 4) -> None:
        self.bit_generators = [np.random.PCG64() for _ in range(streams)]
        self.generators = [np.random.Generator(bg) for bg in self.bit_generators]
        self._states: list[list[tuple[int, int]]] = []

    def prepare(self, seed: int, episodes: Sequence[int]) -> None:
        """Compute the states of ``episodes`` (base seed ``seed``) for :meth:`seat`."""
        self._states = pcg64_states(seed, episodes, len(self.bit_generators))

    def each(self, stream: int, start: int = 0, stop: int | None = None
             ) -> Iterator[np.random.Generator]:  # fmt: skip
        """Generator ``stream``, in the state of that stream of each prepared episode
        ``episodes[start:stop]`` in turn (re-seeded when the next one is taken: draw from
        it before taking another)."""
        bg, gen = self.bit_generators[stream], self.generators[stream]
        for row in self._states[start:stop]:
            state, inc = row[stream]
            bg.state = {
                "bit_generator": "PCG64",
                "state": {"state": state, "inc": inc},
                "has_uint32": 0,
                "uinteger": 0,
            }
            yield gen

    def seat(self, row: int) -> list[np.random.Generator]:
        """The generators, in the states of episode ``episodes[row]``'s streams."""
        for bg, (state, inc) in zip(self.bit_generators, self._states[row], strict=True):
            bg.state = {
                "bit_generator": "PCG64",
                "state": {"state": state, "inc": inc},
                "has_uint32": 0,
                "uinteger": 0,
            }
        return self.generators
