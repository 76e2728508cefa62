"""A campaign's numeric result arrays in memory shared with the forked children of its pool.

A child of the local pool (:class:`~lossympc.sim.campaign._LocalPool`, forked) writes the
numeric and boolean arrays of each chunk it runs into rows ``start .. stop-1`` of arrays
that this process allocated before the fork (an anonymous ``MAP_SHARED`` mapping, which
both sides see; the episode loop writes there directly, ``EpisodeRunner.run_many``'s
``out``), and sends only the rest (the string arrays, the summary rows) over the pool's
pipe. This process writes its own chunks there too, so the merge copies nothing; a
campaign in one process does the same in :func:`result_arrays`. Sending the arrays instead
cost each child ~8 ms per 1000 thesis-ch2 episodes (pickled, written through the pipe
64 kB at a time, read and unpickled here): 0.08 s of a 0.65 s two-worker campaign of
10,000 episodes (``benchmarks/bench_campaign.py --parts workers``).

Safety. Chunks are disjoint row ranges, so no two processes write the same bytes; this
process reads a chunk's rows only after the child's reply for that chunk arrived (the reply
is sent after the rows are written), and the pool's children have exited before the merge
copies chunks read back by ``--resume`` into the region. The layout is the runner's own
(``EpisodeRunner.record_layout``: the shapes ``run_many`` allocates), so every numeric
array fits it (one that did not would be
refused by ``run_many``'s ``out`` check; :meth:`SharedResults.put` sends any array that
is not its shared rows over the pipe). The ``episode`` column starts at -1, so rows that nobody
wrote fail the merge's check that episodes ``0 .. N-1`` are all there.

A campaign's returned dataset holds these arrays: memory this process maps shared (its
children have exited). A process forked from it later shares them too, so writes there
would be seen here; copy the arrays first where that matters.
"""

from __future__ import annotations

import mmap
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["SharedResults", "nbytes_of", "result_arrays", "same_rows"]

_ALIGN = 64  # bytes: each array starts on a cache line


def result_arrays(
    layout: Mapping[str, tuple[np.dtype, tuple[int, ...]]], episodes: int,
    buffer: Any = None,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Arrays ``{name: (episodes, *shape)}`` of ``layout``, each starting on a cache line of
    ``buffer`` (writable, at least :func:`nbytes_of` bytes: a :class:`SharedResults`
    mapping), or in this process's own memory (a campaign run in one process writes its
    chunks' rows into them). ``episode`` starts at -1: rows that nobody wrote fail the
    merge's check that episodes ``0 .. N-1`` are all there."""
    if buffer is None:
        arrays = {k: np.empty((episodes, *shape), dtype) for k, (dtype, shape) in layout.items()}
    else:
        arrays = {
            k: np.frombuffer(buffer, dtype=dtype, count=count, offset=offset)
            .reshape((episodes, *layout[k][1]))
            for k, (dtype, offset, count) in _places(layout, episodes)[0].items()
        }
    if "episode" in arrays:
        arrays["episode"][:] = -1
    return arrays


def nbytes_of(layout: Mapping[str, tuple[np.dtype, tuple[int, ...]]], episodes: int) -> int:
    """Bytes :func:`result_arrays` needs in a buffer (each array padded to a cache line)."""
    return _places(layout, episodes)[1]


def _places(
    layout: Mapping[str, tuple[np.dtype, tuple[int, ...]]], episodes: int
) -> tuple[dict[str, tuple[np.dtype, int, int]], int]:
    """``({name: (dtype, byte offset, values)}, total bytes)`` of ``layout`` in one buffer."""
    places, total = {}, 0
    for k, (dtype, shape) in layout.items():
        count = episodes * int(np.prod(shape, dtype=np.int64))
        places[k] = (np.dtype(dtype), total, count)
        total += -(-count * np.dtype(dtype).itemsize // _ALIGN) * _ALIGN
    return places, total


def same_rows(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether ``a`` and ``b`` are the same memory (shape, dtype, strides and address): a
    chunk's arrays written in place are not copied again."""
    return (a.shape == b.shape and a.dtype == b.dtype and a.strides == b.strides
            and a.__array_interface__["data"][0] == b.__array_interface__["data"][0])  # fmt: skip


class SharedResults:
    """Arrays ``{name: (episodes, *shape)}`` of ``layout`` in one shared anonymous mapping.

    Create it in the parent before the fork; children call :meth:`put`, the parent
    :meth:`take`. ``nbytes`` is what the mapping reserves (the kernel gives pages only
    when they are first written)."""

    def __init__(
        self, layout: Mapping[str, tuple[np.dtype, tuple[int, ...]]], episodes: int
    ) -> None:
        self.nbytes = nbytes_of(layout, episodes)
        self._map = mmap.mmap(-1, max(self.nbytes, 1))  # Unix default: MAP_SHARED | MAP_ANONYMOUS
        self.arrays: dict[str, np.ndarray] = result_arrays(layout, episodes, self._map)

    def put(
        self, start: int, stop: int, arrays: Mapping[str, np.ndarray]
    ) -> tuple[dict[str, Any], tuple[str, ...]]:
        """In a child, after the chunk's episode loop wrote its numeric arrays into rows
        ``start .. stop-1`` (``run_many``'s ``out``): the arrays that are not those rows (the
        strings; any other array, sent rather than lost) to send over the pipe, and the
        names of all in their order."""
        mine = self.arrays
        rest = {k: v for k, v in arrays.items()
                if k not in mine or not same_rows(v, mine[k][start:stop])}  # fmt: skip
        return rest, tuple(arrays)

    def take(
        self, start: int, stop: int, sent: Mapping[str, Any], order: tuple[str, ...]
    ) -> dict[str, Any]:
        """In the parent, once the child's reply arrived: the chunk's arrays in ``order``,
        rows ``start .. stop-1`` of the shared arrays (views) or what was ``sent`` (a sent
        numeric array is then copied into its rows by the caller,
        ``campaign._LocalPool.collect``: the merge reads the shared arrays only)."""
        return {k: sent[k] if k in sent else self.arrays[k][start:stop] for k in order}
