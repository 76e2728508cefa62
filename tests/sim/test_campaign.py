"""Campaigns: same results for 1 and 2 workers, resume after a killed client or worker."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
import pytest
from campaign_checks import group_alive

from lossympc.cli import main
from lossympc.sim.campaign import (
    CHUNKS_DIR,
    MANIFEST_FILE,
    RISK_FILE,
    CampaignError,
    load_problem,
    local_cluster,
    run_campaign,
)
from lossympc.sim.linear import simulate
from lossympc.sim.results import load_results

GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")
TIMING = ("solve_time", "step_time")
ROOT = Path(__file__).resolve().parents[2]


def assert_same(ds_a, ds_b, sum_a=None, sum_b=None) -> None:
    """Every recorded variable equal, bit for bit (timings excepted)."""
    assert sorted(ds_a.data_vars) == sorted(ds_b.data_vars)
    np.testing.assert_array_equal(ds_a["episode"].values, ds_b["episode"].values)
    for name in ds_a.data_vars:
        if name not in TIMING:
            np.testing.assert_array_equal(ds_a[name].values, ds_b[name].values, err_msg=name)
    if sum_a is not None:
        pd.testing.assert_frame_equal(sum_a.reset_index(drop=True), sum_b.reset_index(drop=True))


@pytest.fixture(scope="module")
def problem():
    return load_problem("thesis-ch2", [*GAINS, "simulation.steps=30"])


@pytest.fixture(scope="module")
def design(problem):
    return problem.design()


def _running_worker(p: psutil.Process) -> bool:
    """A live child other than multiprocessing's resource tracker (which lives as long as
    this interpreter, by design)."""
    try:
        return p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(
            p.cmdline()
        )
    except psutil.Error:
        return False


@pytest.fixture(scope="module")
def client():
    before = {p.pid for p in psutil.Process().children(recursive=True)}
    with local_cluster(2) as c:
        yield c
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        left = [p for p in psutil.Process().children(recursive=True)
                if p.pid not in before and _running_worker(p)]  # fmt: skip
        if not left:
            break
        time.sleep(0.2)
    assert not left, f"cluster processes left running: {left}"


def test_one_and_two_workers_give_identical_files(tmp_path, problem, design, client):
    one, two = tmp_path / "one", tmp_path / "two"
    r1 = run_campaign(problem, design, one, 11, 5, chunk=4, workers=1)
    r2 = run_campaign(problem, design, two, 11, 5, chunk=4, client=client)
    assert r1.where == "in this process" and r1.chunks_run == r2.chunks_run == 3
    ds1, s1 = load_results(one)
    ds2, s2 = load_results(two)
    assert_same(ds1, ds2, s1, s2)
    ref, sref = simulate(problem.scenario, 11, 5, design=design)
    assert_same(ds1, ref, s1, sref)
    assert sorted(p.name for p in one.iterdir()) == [MANIFEST_FILE, "episodes.nc",
                                                     "summary.parquet"]  # fmt: skip
    manifest = json.loads((one / MANIFEST_FILE).read_text())
    assert manifest["complete"] and manifest["episodes"] == 11 and manifest["chunk"] == 4
    assert ds1.attrs["sensor_design_bounds"] == "[2, 3]"


def test_killed_worker_campaign_completes(tmp_path, problem, design, client):
    pids = list(client.run(os.getpid).values())
    assert len(pids) == 2
    killed = []

    def kill_one(info):
        if not killed:
            os.kill(pids[0], signal.SIGKILL)
            killed.append(info.chunk)

    long = load_problem("thesis-ch2", [*GAINS, "simulation.steps=150"])
    res = run_campaign(long, design, tmp_path / "k", 24, 2, chunk=2, client=client,
                       on_chunk=kill_one)  # fmt: skip
    assert killed and res.chunks_run == 12
    ds, summary = load_results(tmp_path / "k")
    assert ds["episode"].values.tolist() == list(range(24))
    ref, sref = simulate(long.scenario, 24, 2, design=design)
    assert_same(ds, ref, summary, sref)
    client.wait_for_workers(2, timeout=60)
    assert pids[0] not in client.run(os.getpid).values()


def test_interrupt_then_resume(tmp_path, problem, design):
    out = tmp_path / "c"

    def interrupt(info):
        if info.episodes_done >= 6:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_campaign(problem, design, out, 13, 1, chunk=3, workers=1, on_chunk=interrupt)
    assert not (out / "episodes.nc").exists()
    assert len(list((out / CHUNKS_DIR).glob("chunk-*.json"))) == 2
    (out / CHUNKS_DIR / "chunk-000002.npz").write_bytes(b"half a chunk")  # no .parquet: redo
    with pytest.raises(CampaignError, match="unfinished campaign.*--resume"):
        run_campaign(problem, design, out, 13, 1, chunk=3, workers=1)
    with pytest.raises(CampaignError, match="episodes 13 \\(now 14\\)"):
        run_campaign(problem, design, out, 14, 1, chunk=3, workers=1, resume=True)
    with pytest.raises(CampaignError, match="chunk 3 \\(now 4\\)"):
        run_campaign(problem, design, out, 13, 1, chunk=4, workers=1, resume=True)
    other = load_problem("thesis-ch2", [*GAINS, "simulation.steps=31"])
    with pytest.raises(CampaignError, match="simulation.steps: 30 -> 31"):
        run_campaign(other, design, out, 13, 1, chunk=3, workers=1, resume=True)
    res = run_campaign(problem, design, out, resume=True, workers=1)  # N, seed, C from manifest
    assert (res.chunks_reused, res.chunks_run, res.episodes, res.seed) == (2, 3, 13, 1)
    ds, summary = load_results(out)
    ref, sref = simulate(problem.scenario, 13, 1, design=design)
    assert_same(ds, ref, summary, sref)
    assert not (out / CHUNKS_DIR).exists()
    again = run_campaign(problem, design, out, resume=True)  # already complete: nothing runs
    assert again.chunks_run == 0 and again.chunks_reused == 5


def test_killed_client_then_cli_resume(tmp_path, capsys, design):
    out = tmp_path / "run"
    args = ["simulate", "thesis-ch2", "--out", str(out), "--episodes", "60", "--seed", "9",
            "--chunk", "2", "--set", GAINS[0], "--set", GAINS[1], "--set", "simulation.steps=150"]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "lossympc.cli", *args, "--workers", "2"],
        start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env,
    )
    try:
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and proc.poll() is None:
            if len(list((out / CHUNKS_DIR).glob("chunk-*.json"))) >= 2:
                break
            time.sleep(0.01)
        assert proc.poll() is None, proc.stderr.read().decode() if proc.stderr else ""
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        if proc.stderr:
            proc.stderr.close()
        deadline = time.monotonic() + 20
        while group_alive(proc.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not group_alive(proc.pid), "processes of the killed campaign survived"
    done = len(list((out / CHUNKS_DIR).glob("chunk-*.json")))
    assert 2 <= done < 30 and not (out / "episodes.nc").exists()

    code = main([*args[:4], "--resume", "--workers", "1", *args[10:]])  # N, seed, C: manifest's
    text, err = capsys.readouterr()
    assert code == 0, err
    assert f"{done} reused" in text and "60 episode(s)" in text
    ds, summary = load_results(out)
    assert ds["episode"].values.tolist() == list(range(60))
    long = load_problem("thesis-ch2", [*GAINS, "simulation.steps=150"])
    ref, sref = simulate(long.scenario, 60, 9, design=design)
    assert_same(ds, ref, summary, sref)


def test_cli_simulate_campaign_errors(tmp_path, capsys):
    out = tmp_path / "x"
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--workers", "0"])
    _, err = capsys.readouterr()
    assert code == 2 and err == "lossympc: error: --workers must be >= 1; got 0\n"
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--scheduler", "nowhere"])
    _, err = capsys.readouterr()
    assert code == 2 and "tcp://HOST:PORT" in err and len(err.splitlines()) == 1
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--workers", "2", "--scheduler",
                 "tcp://127.0.0.1:1"])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2 and "not allowed with argument" in err


def test_probabilistic_channel_writes_risk(tmp_path, capsys):
    out = tmp_path / "b"
    sensor = 'network.sensor={model="bernoulli", p=0.4, tau=1, T=2}'
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--episodes", "12", "--chunk", "5",
                 "--workers", "1", "--set", GAINS[0], "--set", GAINS[1], "--set", sensor,
                 "--set", "simulation.steps=40"])  # fmt: skip
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "sensor channel broke its design bounds tau=1, T=2 in" in text and "risk.json" in text
    risk = json.loads((out / RISK_FILE).read_text())
    ds, summary = load_results(out)
    from lossympc.network.channels import respects_bounds

    broke = [not respects_bounds(r, 1, 2) for r in ds["y_received"].values]
    sensor_risk = risk["channels"]["sensor"]
    assert sensor_risk["episodes_breaking_bounds"] == sum(broke) > 0
    assert sensor_risk["design_bounds"] == [1, 2] and sensor_risk["probabilistic"]
    assert 0 < sensor_risk["probability_breaking_bounds"] < 1
    assert risk["channels"]["actuator"]["episodes_breaking_bounds"] == 0
    assert risk["constraint_broken_within_bounds"] == 0
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    assert manifest["scenario"]["network"]["sensor"] == {"model": "bernoulli", "p": 0.4,
                                                         "tau": 1, "T": 2}  # fmt: skip


def test_a_new_campaign_keeps_foreign_files_in_chunks(tmp_path, problem, design):
    out = tmp_path / "f"
    (out / CHUNKS_DIR).mkdir(parents=True)
    (out / CHUNKS_DIR / "notes.txt").write_text("mine")
    run_campaign(problem, design, out, 3, 0, chunk=2, workers=1)
    assert (out / CHUNKS_DIR / "notes.txt").read_text() == "mine"
    assert [p.name for p in (out / CHUNKS_DIR).iterdir()] == ["notes.txt"]
    manifest = json.loads((out / MANIFEST_FILE).read_text())
    del manifest["gains"], manifest["complete"]
    (out / MANIFEST_FILE).write_text(json.dumps(manifest))
    with pytest.raises(CampaignError, match="manifest lacks gains"):
        run_campaign(problem, design, out, resume=True, workers=1)


@pytest.mark.parametrize("check_x0", [True, False])
def test_a_start_that_does_not_fit_leaves_no_unfinished_campaign(tmp_path, problem, design,
                                                                  check_x0):  # fmt: skip
    """A scenario whose start does not fit the design (3 entries for 2 states) is a
    SimulationError naming it before any episode runs, and the folder keeps no manifest
    or chunk folder (with the first-OCP check off too: the runner is built where the
    design is)."""
    import dataclasses

    from lossympc.sim.linear import SimulationError

    bad = dataclasses.replace(problem, scenario=dataclasses.replace(problem.scenario,
                                                                    x0=np.zeros(3)))  # fmt: skip
    out = tmp_path / "c"
    with pytest.raises(SimulationError, match=r"x0 has shape \(3,\); the plant has 2"):
        run_campaign(bad, design, out, 4, 0, workers=1, check_x0=check_x0)
    assert not (out / MANIFEST_FILE).exists()
    assert not (out / CHUNKS_DIR).exists()
