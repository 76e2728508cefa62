"""The chunks' numeric arrays in memory shared with forked pool children
(:mod:`lossympc.sim.shared_results`): what a child writes is what the parent reads, row for
row, across a real fork; arrays that are not their shared rows go over the pipe; rows
nobody wrote fail the merge's episode check; a pool chunk sends only its strings and
summary.

The system is not the thesis' one: coupled, open-loop unstable, 4 states, 2 outputs."""

from __future__ import annotations

import multiprocessing as mp
import sys

import numpy as np
import pytest
from campaign_checks import coupled_problem

from lossympc.control.design import design_from_scenario
from lossympc.sim import campaign
from lossympc.sim.shared_results import SharedResults, layout_of, result_arrays, same_rows

FORK = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="needs fork")


@pytest.fixture(scope="module")
def runner():
    problem = coupled_problem()
    return campaign._ChunkRunner(problem.scenario, design_from_scenario(problem.scenario), None)


def _layout():
    return {"x": (np.dtype(float), (3, 2)), "ok": (np.dtype(bool), (3,)),
            "episode": (np.dtype(np.int64), ())}  # fmt: skip


def _chunk(start, stop, rng):
    e = stop - start
    return {"x": rng.normal(size=(e, 3, 2)), "ok": rng.random((e, 3)) < 0.5,
            "status": np.array([["solved"] * 3] * e),
            "episode": np.arange(start, stop)}  # fmt: skip


def test_layout_leaves_out_strings_and_keeps_trailing_shapes(runner):
    arrays = runner.runner.run_many(0, [0, 1])
    got = layout_of(arrays)
    assert "u_source" not in got and "status" not in got
    assert got["x"] == (np.dtype(float), (runner.scenario.steps, 4))
    assert got["episode"] == (np.dtype(np.int64), ())
    assert got["feasible"][0] == np.dtype(bool)


def test_put_keeps_the_arrays_written_in_place_and_sends_the_rest_in_order():
    shared = SharedResults(_layout(), 10)
    assert (shared.arrays["episode"] == -1).all()  # unwritten rows are not episodes
    rng = np.random.default_rng(3)
    a = _chunk(4, 7, rng)
    rows = {k: shared.arrays[k][4:7] for k in ("ok", "episode")}
    for k, v in rows.items():  # as the episode loop does with run_many's out
        v[...] = a[k]
        a[k] = v
    a["x"] = a["x"].astype(np.float32)  # not its shared rows (another dtype): sent
    rest, order = shared.put(4, 7, a)
    assert set(rest) == {"x", "status"} and order == ("x", "ok", "status", "episode")
    got = shared.take(4, 7, rest, order)
    assert list(got) == list(order)
    for k in a:
        np.testing.assert_array_equal(got[k], a[k])
    assert got["x"].dtype == np.float32
    assert (shared.arrays["episode"][:4] == -1).all() and (shared.arrays["episode"][7:] == -1).all()
    fresh = _chunk(0, 2, rng)  # arrays of the right layout that are not the rows: sent, not lost
    rest, _ = shared.put(0, 2, fresh)
    assert set(rest) == set(fresh) and (shared.arrays["episode"][:2] == -1).all()


def _child_runs(runner, shared, start, stop, q):
    arrays, _ = runner(5, start, stop, shared.arrays)
    rest, order = shared.put(start, stop, campaign._strings_as_bytes(arrays))
    q.put((sorted(rest), order))


@FORK
def test_what_forked_children_write_is_what_the_parent_reads(runner):
    """Two forked children run their chunks into the shared rows (the pool's path): the
    parent reads the episodes a run in this process gives, and the children sent only
    their strings."""
    runner.warm_up(5)
    shared = SharedResults(runner.layout, 9)
    ctx = mp.get_context("fork")
    q = ctx.Queue()
    procs = [ctx.Process(target=_child_runs, args=(runner, shared, a, b, q))
             for a, b in ((0, 4), (4, 9))]  # fmt: skip
    for p in procs:
        p.start()
    replies = [q.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(30)
        assert p.exitcode == 0
    assert all(rest == ["status", "u_source"] for rest, _ in replies)
    want, _ = runner(5, 0, 9)
    for k in shared.arrays:
        if k not in ("solve_time", "step_time"):  # clocks, not results
            np.testing.assert_array_equal(shared.arrays[k], want[k], err_msg=k)


def test_a_pool_chunk_sends_only_strings_and_summary(runner, monkeypatch):
    """In a (simulated) forked child: the reply carries the strings and the summary, the
    numbers are in the shared rows, and together they are the chunk's arrays."""
    runner.warm_up(5)
    shared = SharedResults(runner.layout, 12)
    monkeypatch.setitem(campaign._child, "runner", runner)
    monkeypatch.setitem(campaign._child, "shared", shared)
    sent, summary, order = campaign._pool_chunk(5, 1, 3, 7, None, "")
    assert set(sent) == {"u_source", "status"}
    pool = campaign._LocalPool.__new__(campaign._LocalPool)
    pool.shared = shared
    arrays, summary2 = pool.collect(3, 7, (sent, summary, order))
    want, want_summary = runner(5, 3, 7)
    assert list(arrays) == list(want)
    for k, v in want.items():
        if k in ("solve_time", "step_time"):  # clocks, not results
            assert arrays[k].shape == v.shape
        else:
            np.testing.assert_array_equal(arrays[k], v)
    assert summary2["episode"].tolist() == [3, 4, 5, 6] == want_summary["episode"].tolist()
    assert (shared.arrays["episode"][:3] == -1).all()
    assert (shared.arrays["episode"][7:] == -1).all()


def test_a_chunk_run_into_the_whole_result_writes_its_rows_only(runner):
    """``_ChunkRunner(..., into=full)``: the chunk's numeric arrays are views of its rows of
    ``full`` (written there by the episode loop), with the values of a run into new arrays;
    other rows keep what they held."""
    runner.warm_up(5)
    full = {k: np.full((12, *shape), 7, dtype) for k, (dtype, shape) in runner.layout.items()}
    arrays, summary = runner(5, 3, 7, full)
    want, want_summary = runner(5, 3, 7)
    for k, v in want.items():
        if k in full:
            assert same_rows(arrays[k], full[k][3:7]), k
        if k not in ("solve_time", "step_time"):  # clocks, not results
            np.testing.assert_array_equal(arrays[k], v, err_msg=k)
    for k, v in full.items():
        mark = np.array(7).astype(v.dtype)
        assert (v[:3] == mark).all() and (v[7:] == mark).all(), k
    assert summary["episode"].tolist() == want_summary["episode"].tolist() == [3, 4, 5, 6]


def test_the_merge_copies_only_the_parts_that_are_not_their_rows():
    """``campaign._stacked``: parts that are ``full``'s rows stay, others are copied in (the
    result is ``full`` itself), and parts that do not fit (rows, dtype) are stacked anew
    (the merge's checks then see what the chunks hold); ``same_rows`` tells a part that is
    those rows from a copy, other rows, other columns or another dtype of them."""
    full = result_arrays({"x": (np.dtype(float), (2,))}, 5)["x"]
    full[:2] = [[1, 1], [2, 2]]
    other = np.array([[3.0, 3], [4, 4], [5, 5]])
    got = campaign._stacked([full[:2], other], full)
    assert got is full
    np.testing.assert_array_equal(full, [[1, 1], [2, 2], [3, 3], [4, 4], [5, 5]])
    for pieces in ([full[:2], other[:2]], [full[:2], other.astype(np.float32)]):
        got = campaign._stacked(pieces, full)
        assert got is not full
        assert not np.shares_memory(got, full)
    assert same_rows(full[1:3], full[1:3]) and not same_rows(full[1:3], full[1:3].copy())
    assert not same_rows(full[1:3], full[2:4]) and not same_rows(full[:, :1], full[:, 1:])
    assert not same_rows(full[1:3], full[1:3].view(np.int64))
    full.flags.writeable = False  # parts that are its rows are not written again
    assert campaign._stacked([full[:2], full[2:]], full) is full
    episodes = result_arrays({"episode": (np.dtype(np.int64), ())}, 3)["episode"]
    assert (episodes == -1).all()  # rows nobody wrote fail the merge's episode check
