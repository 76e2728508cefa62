"""A campaign folder is owned by one campaign: lock, manifest before work, verified chunks."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from lossympc._lock import FolderLockedError, folder_lock
from lossympc.cli import main
from lossympc.sim.campaign import (
    CHUNKS_DIR,
    LOCK_FILE,
    MANIFEST_FILE,
    CampaignError,
    load_problem,
    run_campaign,
)
from lossympc.sim.linear import simulate
from lossympc.sim.results import load_results

GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")
ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
TIMING = ("solve_time", "step_time")


def assert_same(ds_a, ds_b, sum_a, sum_b) -> None:
    np.testing.assert_array_equal(ds_a["episode"].values, ds_b["episode"].values)
    for name in ds_a.data_vars:
        if name not in TIMING:
            np.testing.assert_array_equal(ds_a[name].values, ds_b[name].values, err_msg=name)
    pd.testing.assert_frame_equal(sum_a.reset_index(drop=True), sum_b.reset_index(drop=True))


@pytest.fixture(scope="module")
def problem():
    return load_problem("thesis-ch2", [*GAINS, "simulation.steps=30"])


@pytest.fixture(scope="module")
def design(problem):
    return problem.design()


def _interrupted(problem, design, out, episodes=13, seed=1, chunk=3, after=6):
    def stop(info):
        if info.episodes_done >= after:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(problem, design, out, episodes, seed, chunk=chunk, workers=1,
                     on_chunk=stop)  # fmt: skip


def _chunk_files(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / CHUNKS_DIR).iterdir())}


def test_second_campaign_into_a_running_folder_is_refused(tmp_path, capsys, problem, design):
    out = tmp_path / "R"
    args = ["simulate", "thesis-ch2", "--out", str(out), "--episodes", "120", "--chunk", "10",
            "--workers", "1", "--set", GAINS[0], "--set", GAINS[1], "--set",
            "simulation.steps=30"]  # fmt: skip
    first = subprocess.Popen([sys.executable, "-m", "lossympc.cli", *args, "--seed", "0"],
                             env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while not (out / MANIFEST_FILE).exists() and time.monotonic() < deadline:
            assert first.poll() is None, first.communicate()
            time.sleep(0.005)
        # the manifest is written before the design: the first campaign still runs
        code = main([*args, "--seed", "1"])
        err = capsys.readouterr().err
        assert first.poll() is None, "the first campaign ended before the second tried"
        assert code == 2 and len(err.splitlines()) == 1, err
        assert f"PID {first.pid}" in err and "another lossympc campaign" in err
        _, first_err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 0, first_err.decode()
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert manifest["seed"] == 0 and manifest["complete"]
    ds, summary = load_results(out)
    ref, sref = simulate(problem.scenario, 120, 0, design=design)
    assert_same(ds, ref, summary, sref)
    assert ds.attrs["campaign_id"] == manifest["campaign_id"]
    assert not (out / LOCK_FILE).exists()


def test_lock_held_by_another_process_names_it_and_stale_lock_is_taken_over(tmp_path):
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from lossympc._lock import folder_lock\n"
         f"with folder_lock({str(tmp_path)!r}, 'x.lock'):\n"
         "    print('held', flush=True); time.sleep(60)"],
        env=ENV, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(FolderLockedError, match=f"held by PID {holder.pid}\\)"):
            with folder_lock(tmp_path, "x.lock", "campaign"):
                pass
    finally:
        holder.kill()
        holder.wait()
    # SIGKILLed: the lock file (with its PID) stays, the kernel released the lock
    assert (tmp_path / "x.lock").read_text().strip() == str(holder.pid)
    with folder_lock(tmp_path, "x.lock") as lock:
        assert lock.stale_pid == holder.pid
        assert (tmp_path / "x.lock").read_text().strip() == str(os.getpid())
    assert not (tmp_path / "x.lock").exists()


def test_manifest_is_written_before_any_work(tmp_path, problem, monkeypatch):
    out = tmp_path / "m"
    seen = {}

    def design(self):
        seen["manifest"] = json.loads((out / MANIFEST_FILE).read_text())
        seen["locked"] = (out / LOCK_FILE).read_text().strip()
        raise KeyboardInterrupt  # killed during the design

    with monkeypatch.context() as mp:
        mp.setattr(type(problem), "design", design)
        with pytest.raises(KeyboardInterrupt):
            run_campaign(problem, None, out, 7, 3, chunk=2, workers=1)
    m = seen["manifest"]
    assert m["gains"] is None and not m["complete"] and seen["locked"] == str(os.getpid())
    assert (m["seed"], m["episodes"], m["chunk"], m["version"]) == (3, 7, 2, 2)
    assert len(m["campaign_id"]) == 32 and m["lossympc"] and m["scenario"]["design"]["K"]
    # interrupted before the first chunk: --resume finishes that campaign, not a default one
    res = run_campaign(problem, None, out, resume=True, workers=1)
    assert (res.episodes, res.seed, res.chunks_run) == (7, 3, 4)
    assert json.loads((out / MANIFEST_FILE).read_text())["campaign_id"] == m["campaign_id"]


def test_deleted_manifest_resume_refuses_and_deletes_nothing(tmp_path, capsys, problem, design):
    out = tmp_path / "d"
    _interrupted(problem, design, out)
    (out / MANIFEST_FILE).unlink()
    before = _chunk_files(out)
    assert len(before) == 6  # two chunks: npz, parquet, record
    args = ["simulate", "thesis-ch2", "--out", str(out), "--workers", "1", "--set", GAINS[0],
            "--set", GAINS[1], "--set", "simulation.steps=30"]  # fmt: skip
    for extra in (["--resume"], ["--episodes", "13", "--chunk", "3"]):
        code = main([*args, *extra])
        err = capsys.readouterr().err
        assert code == 2 and len(err.splitlines()) == 1 and "nothing was deleted" in err, err
        assert _chunk_files(out) == before
    assert sorted(p.name for p in out.iterdir()) == [CHUNKS_DIR]
    # no folder at all, or an empty one: nothing to resume either
    code = main([*args[:2], "--out", str(tmp_path / "none"), *args[4:], "--resume"])
    assert code == 2 and "does not exist" in capsys.readouterr().err
    assert not (tmp_path / "none").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(CampaignError, match="holds no campaign manifest"):
        run_campaign(problem, design, tmp_path / "empty", resume=True, workers=1)


def test_unreadable_manifest_refuses(tmp_path, problem, design):
    out = tmp_path / "u"
    _interrupted(problem, design, out)
    (out / MANIFEST_FILE).write_text('{"format": "lossympc-campaign", ')
    with pytest.raises(CampaignError, match="unreadable campaign manifest"):
        run_campaign(problem, design, out, resume=True, workers=1)
    assert len(_chunk_files(out)) == 6


def test_edited_trace_refuses_resume_naming_the_file(tmp_path, problem, design):
    trace = tmp_path / "drops.txt"
    trace.write_text("1 1 0 1 1 1 0 1\n")
    sensor = f'network.sensor={{model="trace", file="{trace}"}}'
    traced = load_problem("thesis-ch2", [*GAINS, "simulation.steps=30", sensor])
    out = tmp_path / "t"
    _interrupted(traced, design, out)
    m = json.loads((out / MANIFEST_FILE).read_text())
    assert m["inputs"]["network.sensor.file"]["path"] == str(trace.resolve())
    trace.write_text("1 0 0 1 1 1 0 1\n")  # same length, one drop moved
    edited = load_problem("thesis-ch2", [*GAINS, "simulation.steps=30", sensor])
    with pytest.raises(CampaignError, match=f"input file {trace}.*changed since"):
        run_campaign(edited, design, out, resume=True, workers=1)
    assert len(_chunk_files(out)) == 6


def test_damaged_chunks_are_detected_and_rerun(tmp_path, problem, design):
    out = tmp_path / "c"
    _interrupted(problem, design, out, after=9)  # chunks 0, 1, 2 stored
    chunks = out / CHUNKS_DIR
    npz0 = chunks / "chunk-000000.npz"
    npz0.write_bytes(npz0.read_bytes()[:-50])  # truncated
    with np.load(chunks / "chunk-000001.npz") as z:  # altered: a valid file, other data
        arrays = {k: z[k] for k in z.files}
    arrays["x"] = np.full_like(arrays["x"], 1e6)
    np.savez(chunks / "chunk-000001.npz", **arrays)
    record = json.loads((chunks / "chunk-000002.json").read_text())
    record["campaign_id"] = "0" * 32  # a chunk some other campaign wrote
    (chunks / "chunk-000002.json").write_text(json.dumps(record))
    notes: list[str] = []
    res = run_campaign(problem, design, out, resume=True, workers=1, log=notes.append)
    assert (res.chunks_reused, res.chunks_run) == (0, 5)
    assert any("chunk 0 " in n and "fails its checksum" in n and "running it again" in n
               for n in notes), notes  # fmt: skip
    assert any("chunk 1 " in n and "fails its checksum" in n for n in notes), notes
    assert any("chunk 2 " in n and "another campaign" in n for n in notes), notes
    ds, summary = load_results(out)
    ref, sref = simulate(problem.scenario, 13, 1, design=design)
    assert_same(ds, ref, summary, sref)


def test_cli_says_a_damaged_chunk_is_rerun(tmp_path, capsys, problem, design):
    out = tmp_path / "s"
    _interrupted(problem, design, out)
    pq = out / CHUNKS_DIR / "chunk-000001.parquet"
    pq.write_bytes(pq.read_bytes()[:100])
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--resume", "--workers", "1",
                 "--set", GAINS[0], "--set", GAINS[1], "--set", "simulation.steps=30"])
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "chunk 1 (episodes 3..5) fails its checksum (chunk-000001.parquet" in err
    assert "1 reused, 4 run now" in text
