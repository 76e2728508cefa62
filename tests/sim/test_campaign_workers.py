"""A local pool's children store their chunks themselves (the checkpoint, read and verified
by --resume) and return the arrays: same results as one worker, damaged chunks caught on
resume, nothing left on error.

The plant is not the thesis' one: coupled, open-loop unstable, 4 states, 2 inputs, 2 outputs.
"""

from __future__ import annotations

import functools
import json
import operator
import os

import pandas as pd
import pytest
from campaign_checks import assert_same, children, coupled_problem, tmp_files, wait_gone

from lossympc.control.design import design_from_scenario
from lossympc.sim import campaign
from lossympc.sim.campaign import (
    CHUNKS_DIR,
    LOCK_FILE,
    MANIFEST_FILE,
    CampaignError,
    run_campaign,
)
from lossympc.sim.results import load_results


@pytest.fixture(scope="module")
def problem():
    return coupled_problem()


@pytest.fixture(scope="module")
def design(problem):
    return design_from_scenario(problem.scenario)


@pytest.fixture(scope="module")
def reference(problem, design, tmp_path_factory):
    out = tmp_path_factory.mktemp("one") / "r"
    res = run_campaign(problem, design, out, 10, 4, chunk=3, workers=1)
    assert res.where == "in this process"
    return load_results(out)


def _note_pid(path, what):
    with open(path, "a") as f:
        f.write(f"{what} {os.getpid()}\n")


def test_two_workers_store_their_chunks_and_match_one_worker(tmp_path, problem, design,
                                                             reference, monkeypatch):  # fmt: skip
    """The forked child (it inherits these patches) and this process store the chunks they
    ran: the child gets the first chunk, this process the next one, then whoever is free;
    the runner is built once, in this process, warmed up before the fork and inherited by
    the child (no child builds one, on any chunk)."""
    notes = tmp_path / "notes"
    store, init = campaign._store_chunk, campaign._ChunkRunner.__init__
    monkeypatch.setattr(campaign, "_store_chunk",
                        lambda *a, **k: _note_pid(notes, "stored") or store(*a, **k))
    monkeypatch.setattr(campaign._ChunkRunner, "__init__",
                        lambda self, *a: _note_pid(notes, "runner") or init(self, *a))
    ticks = []
    out = tmp_path / "two"
    res = run_campaign(problem, design, out, 10, 4, chunk=3, workers=2, on_chunk=ticks.append)
    assert res.where == "on 2 workers: this process and 1 forked worker process"
    assert res.chunks_run == 4
    lines = [ln.split() for ln in notes.read_text().splitlines()]
    stored = [int(pid) for what, pid in lines if what == "stored"]
    built = [int(pid) for what, pid in lines if what == "runner"]
    assert len(stored) == 4 and len(set(stored)) == 2  # each chunk once, by both processes
    assert os.getpid() in stored  # this process worked too
    assert built == [os.getpid()]  # one runner, before the fork
    assert sorted(t.chunk for t in ticks) == [0, 1, 2, 3]  # a tick per chunk, in this process
    assert [t.episodes_done for t in ticks] == sorted(t.episodes_done for t in ticks)
    assert ticks[-1].episodes_done == 10 and {t.stop - t.start for t in ticks} == {3, 1}
    assert_same(load_results(out), reference)
    assert sorted(p.name for p in out.iterdir()) == [MANIFEST_FILE, "episodes.nc",
                                                     "summary.parquet"]  # fmt: skip


def test_a_truncated_chunk_written_by_a_worker_is_rerun_on_resume(tmp_path, problem, design,
                                                                  reference):  # fmt: skip
    out = tmp_path / "r"

    def stop(info):
        if info.episodes_done >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(problem, design, out, 10, 4, chunk=3, workers=2, on_chunk=stop)
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    records = sorted((out / CHUNKS_DIR).glob("chunk-*.json"))
    assert len(records) >= 2
    victim = out / CHUNKS_DIR / records[0].name.replace(".json", ".npz")
    victim.write_bytes(victim.read_bytes()[:-40])
    notes: list[str] = []
    res = run_campaign(problem, design, out, resume=True, workers=1, log=notes.append)
    j = int(victim.stem.split("-")[1])
    assert any(f"chunk {j} " in n and "fails its checksum" in n for n in notes), notes
    assert res.chunks_reused == len(records) - 1 and res.chunks_run == 4 - res.chunks_reused
    assert_same(load_results(out), reference)


def test_an_error_in_the_workers_leaves_nothing_half_written(tmp_path, problem, design):
    out = tmp_path / "e"
    before = children()
    broken = functools.partial(operator.truediv, 1, 0)  # called as factory(scenario, design)
    with pytest.raises(TypeError):
        run_campaign(problem, design, out, 10, 4, chunk=3, workers=2,
                     controller_factory=broken, check_x0=False)  # fmt: skip
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    assert not (out / "episodes.nc").exists() and not (out / "summary.parquet").exists()
    assert json.loads((out / MANIFEST_FILE).read_text())["complete"] is False  # resumable
    assert not wait_gone(children() - before), "pool processes left running"


def test_a_stored_chunk_loads_for_its_campaign_only(tmp_path, problem, design):
    runner = campaign._ChunkRunner(problem.scenario, design, None)
    campaign._store_chunk(tmp_path, 0, 0, 2, runner(4, 0, 2), "c" * 32)
    arrays, summary = campaign._load_chunk(tmp_path, 0, 0, 2, "c" * 32)
    assert summary["episode"].tolist() == [0, 1] and arrays["x"].shape[0] == 2
    with pytest.raises(CampaignError, match="another campaign"):
        campaign._load_chunk(tmp_path, 0, 0, 2, "d" * 32)


def test_the_limit_set_is_computed_once_per_design(problem, design, monkeypatch):
    """Every chunk's summary and the merged dataset need the outer bound of E + S; in 4-D
    its supports are LPs (~1 s), once per design, not once per chunk."""
    import copy

    from lossympc.sim.results import dataset_from_arrays, summary_from_arrays

    fresh = copy.deepcopy(design)  # other set objects: nothing cached for them yet
    fresh._limit = None  # (a copy would bring along what the design computed before)
    parts = [fresh.sets["E"].set, fresh.sets["S"].set]
    calls = []
    cls = type(parts[0])
    original = cls.support
    monkeypatch.setattr(cls, "support", lambda self, D: calls.append(id(self)) or original(self, D))
    arrays = campaign._ChunkRunner(problem.scenario, fresh, None).runner.run_many(0, range(2))
    first = summary_from_arrays(arrays, problem.scenario, fresh, 0)
    n = len(calls)
    assert n >= 2
    again = summary_from_arrays(arrays, problem.scenario, fresh, 0)
    dataset_from_arrays(arrays, problem.scenario, fresh, 0)
    assert len(calls) == n
    pd.testing.assert_frame_equal(first, again)
