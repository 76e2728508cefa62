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
from lossympc.sim.shared_results import SharedResults, result_arrays, same_rows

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


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_the_record_layout_is_what_run_many_returns(runner, engine, monkeypatch):
    """``record_layout`` names every numeric and boolean array a run gives, with its dtype
    and trailing shape, in both loops, and no string; another ``steps`` changes the step
    axis. A record added to one loop and not to the list the shared memory is built from
    would go over the pipe unseen: this fails instead."""
    from lossympc.sim.linear import EpisodeRunner

    monkeypatch.setenv("LOSSYMPC_ENGINE", engine)
    fresh = EpisodeRunner(runner.scenario, runner.design)
    arrays = fresh.run_many(0, [0, 1])
    assert fresh.engine == ("compiled" if engine == "auto" else "python")
    got = fresh.record_layout()
    numeric = {k: (v.dtype, v.shape[1:]) for k, v in arrays.items() if v.dtype.kind in "biuf"}
    assert got == numeric
    assert "u_source" not in got and "status" not in got
    assert got["x"] == (np.dtype(float), (runner.scenario.steps, 4))
    assert fresh.record_layout(3)["x"] == (np.dtype(float), (3, 4))
    assert {k: (v.dtype, v.shape[1:]) for k, v in fresh.run_many(0, [0], 3).items()
            if v.dtype.kind in "biuf"} == fresh.record_layout(3)  # fmt: skip


@pytest.mark.parametrize("episodes", [0, 1, 7])
def test_one_allocator_for_both_memories(episodes):
    """``result_arrays`` in this process's memory and in a shared mapping: the same names,
    shapes and dtypes, ``episode`` at -1; in the mapping each array starts on a cache line
    inside ``nbytes`` and no two overlap (each filled in turn keeps its own bytes). Odd
    sizes (a 3-byte bool row, a 1-episode run) are where a wrong padding would show."""
    layout = {**_layout(), "flag": (np.dtype(bool), ()), "y": (np.dtype(np.float32), (5,))}
    own = result_arrays(layout, episodes)
    shared = SharedResults(layout, episodes)
    for arrays in (own, shared.arrays):
        assert list(arrays) == list(layout)
        for k, (dtype, shape) in layout.items():
            assert arrays[k].dtype == dtype and arrays[k].shape == (episodes, *shape), k
        assert (arrays["episode"] == -1).all()
    base = np.frombuffer(shared._map, np.uint8).ctypes.data
    for k, a in shared.arrays.items():
        at = a.ctypes.data - base
        assert at % 64 == 0 and at + a.nbytes <= shared.nbytes, k
    for i, a in enumerate(shared.arrays.values()):
        a.view(np.uint8)[...] = i + 1
    for i, a in enumerate(shared.arrays.values()):
        assert (a.view(np.uint8) == i + 1).all()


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
    arrays, summary2 = pool.collect(1, 3, 7, (sent, summary, order), shared.arrays)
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


def test_a_numeric_array_a_child_sent_is_placed_in_its_shared_rows():
    """``put`` sends a numeric array that is not its shared rows rather than lose it; the
    parent's ``collect`` copies it into those rows (the merge reads the shared arrays
    only: before, it was returned but its rows kept what they held), and refuses one of
    another dtype with a CampaignError naming the chunk."""
    shared = SharedResults(_layout(), 6)
    rng = np.random.default_rng(5)
    chunk = _chunk(2, 5, rng)
    rows = shared.arrays["ok"][2:5]
    rows[...] = chunk["ok"]
    chunk["ok"] = rows  # written in place; x and episode are copies: sent
    sent, order = shared.put(2, 5, chunk)
    assert set(sent) == {"x", "episode", "status"}
    pool = campaign._LocalPool.__new__(campaign._LocalPool)
    pool.shared = shared
    arrays, _ = pool.collect(0, 2, 5, (sent, None, order), shared.arrays)
    for k in ("x", "ok", "episode"):
        assert np.shares_memory(arrays[k], shared.arrays[k]), k
        np.testing.assert_array_equal(shared.arrays[k][2:5], chunk[k], err_msg=k)
    assert (shared.arrays["episode"][[0, 1, 5]] == -1).all()
    sent["x"] = sent["x"].astype(np.float32)
    with pytest.raises(campaign.CampaignError, match="chunk 0 from a worker: its 'x' is float32"):
        pool.collect(0, 2, 5, (sent, None, order), shared.arrays)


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


def test_a_chunk_that_arrives_as_its_own_arrays_is_placed_in_its_rows():
    """``campaign._placed`` (a chunk read back by ``--resume`` or sent by a spawned child):
    its numeric arrays are copied into their rows of the campaign's arrays and replaced by
    those rows, other rows and the strings are left alone; one missing or of another dtype
    or shape is a CampaignError naming the chunk and the array; without the campaign's
    arrays (a cluster) the chunk is kept as it came."""
    full = result_arrays({"x": (np.dtype(float), (2,)), "episode": (np.dtype(np.int64), ())}, 5)
    assert (full["episode"] == -1).all()  # rows nobody wrote fail the merge's episode check
    chunk = {"x": np.array([[3.0, 3], [4, 4]]), "status": np.array(["a", "b"]),
             "episode": np.array([2, 3])}  # fmt: skip
    got = campaign._placed(full, 2, 4, chunk, "chunk 1")
    for k in full:
        assert np.shares_memory(got[k], full[k]) and got[k].shape[0] == 2, k
        np.testing.assert_array_equal(full[k][2:4], chunk[k])
    assert got["status"] is chunk["status"]
    assert (full["episode"][[0, 1, 4]] == -1).all()
    bad = [({**chunk, "x": chunk["x"].astype(np.float32)}, r"'x' is float32 \(2, 2\), not float64"),
           ({**chunk, "x": chunk["x"][:, :1]}, r"'x' is float64 \(2, 1\), not float64 \(2, 2\)"),
           ({k: v for k, v in chunk.items() if k != "episode"}, "'episode' is none")]  # fmt: skip
    for arrays, match in bad:
        with pytest.raises(campaign.CampaignError, match=f"chunk 1: its {match}"):
            campaign._placed(full, 2, 4, arrays, "chunk 1")
    kept = campaign._placed({}, 2, 4, chunk, "chunk 1")
    assert all(kept[k] is chunk[k] for k in chunk)


def test_the_merge_takes_the_campaign_arrays_as_they_are(runner):
    """``campaign._merge`` with the campaign's arrays: the numeric records of the dataset
    are built from them with no write (they are read-only here), the strings stacked from
    the parts; a row nobody wrote (episode -1) fails the merge's check."""
    runner.warm_up(5)
    full = result_arrays(runner.layout, 6)
    parts = [runner(5, a, b, full) for a, b in ((0, 4), (4, 6))]
    for v in full.values():
        v.flags.writeable = False
    ds, summary = campaign._merge(parts, 6, runner.scenario, runner.design, 5, full)
    assert np.shares_memory(ds["x"].values, full["x"])  # taken as it is, not stacked anew
    want, _ = runner(5, 0, 6)
    for k in ("x", "u", "xhat"):
        np.testing.assert_array_equal(ds[k].values, want[k], err_msg=k)
    assert ds["u_source"].values.tolist() == want["u_source"].tolist()
    assert summary["episode"].tolist() == list(range(6))
    holes = result_arrays(runner.layout, 6)
    parts = [runner(5, 0, 4, holes)]  # episodes 4 and 5 never ran
    with pytest.raises(campaign.CampaignError, match="merged results hold 6 episodes"):
        campaign._merge(parts, 6, runner.scenario, runner.design, 5, holes)


def test_same_rows_tells_the_rows_from_a_copy_or_other_rows():
    """``same_rows`` (what :meth:`SharedResults.put` keeps): the same memory only, not a
    copy, other rows, other columns or another dtype of them."""
    full = result_arrays({"x": (np.dtype(float), (2,))}, 5)["x"]
    assert same_rows(full[1:3], full[1:3]) and not same_rows(full[1:3], full[1:3].copy())
    assert not same_rows(full[1:3], full[2:4]) and not same_rows(full[:, :1], full[:, 1:])
    assert not same_rows(full[1:3], full[1:3].view(np.int64))
