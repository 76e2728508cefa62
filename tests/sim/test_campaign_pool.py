"""``workers=W >= 2``: a pool of processes forked from this one (pipes only, no sockets),
children that ignore SIGINT and die with the parent, a dead child reported in one line and
resumable, Ctrl-C that stops everything, the spawn fallback with the same results.

The plant is not the thesis' one: coupled, open-loop unstable, 4 states, 2 inputs, 2 outputs
(the CLI tests use thesis-ch2 with fixed gains: the CLI loads scenarios by name).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import psutil
import pytest
from campaign_checks import (
    assert_same,
    children,
    coupled_problem,
    group_alive,
    tmp_files,
    wait_gone,
)
from shared_scenarios import GAINS

from lossympc.cli import main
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

ROOT = Path(__file__).resolve().parents[2]
SETS = ("--set", GAINS[0], "--set", GAINS[1], "--set", "simulation.steps=150")
LINUX = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")


@pytest.fixture(scope="module")
def problem():
    return coupled_problem()


@pytest.fixture(scope="module")
def design(problem):
    return design_from_scenario(problem.scenario)


@pytest.fixture(scope="module")
def reference(problem, design, tmp_path_factory):
    out = tmp_path_factory.mktemp("one") / "r"
    run_campaign(problem, design, out, 10, 4, chunk=3, workers=1)
    return load_results(out)


def _sigint_ignored(pid: int) -> bool:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigIgn:"):
            return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))
    raise AssertionError("no SigIgn line")


def _conns(pid: int) -> set[tuple]:
    return {(c.family, c.type, c.laddr, c.raddr, c.status)
            for c in psutil.Process(pid).net_connections(kind="all")}  # fmt: skip


@LINUX
def test_the_pool_has_no_socket_its_children_ignore_sigint_and_fork_before_our_threads(
    tmp_path, problem, design, reference, monkeypatch
):
    """No socket is opened (a LocalCluster listens on several), the children ignore SIGINT
    (this process does not), and the fork happens before the progress bar's monitor thread
    starts (the bar is on here: that thread exists while the chunks run)."""
    for t in threading.enumerate():  # a bar another test left open keeps its monitor
        if type(t).__name__ == "TMonitor":
            t.exit()  # (tqdm starts a new one with the next bar)
    me = os.getpid()
    before = _conns(me)
    earlier = {t.ident for t in threading.enumerate()}  # not this campaign's
    at_fork: list[list[str]] = []
    fork = os.fork

    def watched_fork():
        if os.getpid() == me:
            at_fork.append([f"{type(t).__name__}:{t.name}" for t in threading.enumerate()
                            if t.ident not in earlier])  # fmt: skip
        return fork()

    monkeypatch.setattr(os, "fork", watched_fork)
    seen: dict[str, object] = {}
    ours = signal.getsignal(signal.SIGINT)  # default, or ignored when pytest runs in background

    def look(info):
        if seen:
            return
        kids = children()
        seen["kids"] = kids
        seen["ignored"] = [_sigint_ignored(k) for k in kids]
        seen["kid_conns"] = set().union(*(_conns(k) for k in kids))
        seen["new_conns"] = _conns(me) - before
        seen["handler"] = signal.getsignal(signal.SIGINT)
        seen["threads"] = [type(t).__name__ for t in threading.enumerate()]

    res = run_campaign(problem, design, tmp_path / "p", 10, 4, chunk=3, workers=3,
                       on_chunk=look, progress=True)  # fmt: skip
    assert res.where == "on 3 workers: this process and 2 forked worker processes"
    assert len(at_fork) == 2  # both children forked from here
    assert at_fork == [[], []]  # no thread started by this campaign existed at the forks
    assert "TMonitor" in seen["threads"]  # the bar's thread ran meanwhile (the check matters)
    assert len(seen["kids"]) == 2 and all(seen["ignored"])
    assert seen["handler"] is ours  # the campaign leaves this process's handling of Ctrl-C
    assert seen["new_conns"] == set()
    assert seen["kid_conns"] <= before  # at most what they inherited; none listens
    assert not [c for c in seen["kid_conns"] if c[-1] == psutil.CONN_LISTEN]
    assert_same(load_results(tmp_path / "p"), reference)
    assert not wait_gone(seen["kids"], 5), "children left running after the campaign"


def _dying_at(start_at: int, monkeypatch) -> None:
    """Chunks starting at episode ``start_at`` end their (forked) process at once (this
    process runs chunks too: the first ones go to the children, so ``start_at=0`` is run
    by a child)."""
    call = campaign._ChunkRunner.__call__

    def dying(self, seed, start, stop, into=None):
        if start == start_at and os.getpid() != PARENT:
            os._exit(7)
        return call(self, seed, start, stop, into)

    monkeypatch.setattr(campaign._ChunkRunner, "__call__", dying)


PARENT = os.getpid()


def test_a_child_that_dies_is_one_clear_error_and_resume_finishes(
    tmp_path, problem, design, reference, monkeypatch
):
    out = tmp_path / "d"
    before = children()
    _dying_at(0, monkeypatch)
    with pytest.raises(CampaignError) as info:
        run_campaign(problem, design, out, 10, 4, chunk=3, workers=2)
    msg = str(info.value)
    assert "\n" not in msg and "worker process died (exit status 7)" in msg, msg
    assert "while running chunk 0 (episodes 0..2);" in msg, msg  # the child's, not ours
    assert "finished so far are kept" in msg and "--resume" in msg
    assert not wait_gone(children() - before), "pool processes left running"
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    assert json.loads((out / MANIFEST_FILE).read_text())["complete"] is False
    assert not (out / "episodes.nc").exists()
    monkeypatch.undo()
    res = run_campaign(problem, design, out, resume=True, workers=2)
    assert res.chunks_run + res.chunks_reused == 4 and res.chunks_run >= 1
    assert_same(load_results(out), reference)


def test_cli_a_dead_worker_is_exit_status_2_in_one_line(tmp_path, capsys, monkeypatch):
    out = tmp_path / "c"
    args = ["simulate", "thesis-ch2", "--out", str(out), "--episodes", "20", "--chunk", "5",
            "--workers", "2", "--set", GAINS[0], "--set", GAINS[1], "--set",
            "simulation.steps=20"]  # fmt: skip
    _dying_at(0, monkeypatch)
    code = main(args)
    _, err = capsys.readouterr()
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("lossympc: error: a worker process died")
    assert "Traceback" not in err and "--resume" in err
    monkeypatch.undo()
    assert main([*args, "--resume"]) == 0
    ds, _ = load_results(out)
    assert ds["episode"].values.tolist() == list(range(20))


def _start_cli(out: Path, *extra: str) -> subprocess.Popen:
    args = ["simulate", "thesis-ch2", "--out", str(out), "--episodes", "200", "--seed", "9",
            "--chunk", "2", "--workers", "3", *SETS, *extra]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    return subprocess.Popen([sys.executable, "-m", "lossympc.cli", *args],
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, env=env,
                            preexec_fn=_as_from_a_terminal)  # fmt: skip


def _as_from_a_terminal() -> None:
    """The child's SIGINT as a command typed at a terminal has it (a shell running pytest in
    the background, ``make test &``, would have it ignored for all its children)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for_chunks(proc: subprocess.Popen, out: Path, n: int) -> None:
    deadline = time.monotonic() + 150
    while time.monotonic() < deadline and proc.poll() is None:
        if len(list((out / CHUNKS_DIR).glob("chunk-*.json"))) >= n:
            return
        time.sleep(0.01)
    raise AssertionError(proc.stderr.read().decode() if proc.poll() is not None else "slow")


def test_ctrl_c_on_the_process_group_stops_everything_and_resume_finishes(tmp_path, capsys):
    """SIGINT to the whole group, as a terminal sends it: the children ignore it, the parent
    stops the pool, removes half-written files, says how to resume; nothing survives."""
    out = tmp_path / "i"
    proc = _start_cli(out)
    try:
        _wait_for_chunks(proc, out, 2)
        os.killpg(proc.pid, signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
    err = err.decode()
    assert proc.returncode == 130, err
    assert "interrupted" in err and "--resume" in err and "Traceback" not in err, err
    deadline = time.monotonic() + 20
    while group_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not group_alive(proc.pid), "processes of the interrupted campaign survived"
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    done = len(list((out / CHUNKS_DIR).glob("chunk-*.json")))
    assert 2 <= done < 100
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--resume", "--workers", "2",
                 *SETS])
    text, err = capsys.readouterr()
    assert code == 0, err
    assert f"{done} reused" in text
    assert load_results(out)[0]["episode"].values.tolist() == list(range(200))


@LINUX
def test_children_end_when_the_parent_is_killed_alone(tmp_path):
    """SIGKILL to the parent only (no Ctrl-C, no group): the kernel ends its children
    (PR_SET_PDEATHSIG); without it they would wait on their pipes for ever."""
    out = tmp_path / "k"
    proc = _start_cli(out)
    try:
        _wait_for_chunks(proc, out, 1)
        kids = children(proc.pid)
        assert len(kids) == 2
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
        assert not wait_gone(kids, 10), "children outlived their parent"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
        if group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()


def test_a_pool_that_cannot_start_is_one_clear_error(tmp_path, problem, design, monkeypatch):
    fork, forks = os.fork, []

    def second_fails():  # the system refuses the second child (RLIMIT_NPROC, memory)
        if forks:
            raise BlockingIOError(11, "Resource temporarily unavailable")
        forks.append(1)
        return fork()

    before = children()
    monkeypatch.setattr(os, "fork", second_fails)
    out = tmp_path / "f"
    with pytest.raises(CampaignError, match=r"could not start 2 worker processes for "
                       r"--workers 3 \(.*"
                       r"Resource temporarily unavailable\); run in this process with "
                       r"--workers 1"):  # fmt: skip
        run_campaign(problem, design, out, 10, 4, chunk=3, workers=3)
    assert not wait_gone(children() - before, 10), "the child that did start was left"
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    assert json.loads((out / MANIFEST_FILE).read_text())["complete"] is False


def test_spawned_children_give_the_same_results(tmp_path, problem, design, reference,
                                                monkeypatch):  # fmt: skip
    """Where there is no fork: spawned children unpickle the payload, store their chunks,
    same files."""
    monkeypatch.setattr(campaign, "_START_METHOD", "spawn")
    res = run_campaign(problem, design, tmp_path / "s", 10, 4, chunk=3, workers=3)
    assert res.where == "on 3 workers: this process and 2 spawned worker processes"
    assert res.chunks_run == 4
    assert_same(load_results(tmp_path / "s"), reference)


def test_without_checkpoints_the_children_return_the_arrays(problem, design, reference):
    res = run_campaign(problem, design, None, 10, 4, chunk=3, workers=2, checkpoint=False)
    assert res.where == "on 2 workers: this process and 1 forked worker process"
    assert res.chunks_run == 4
    assert_same((res.dataset, res.summary), reference)


def test_a_chunk_that_fails_in_a_child_raises_its_error_and_feeds_it_no_more(
    tmp_path, problem, design, monkeypatch
):
    """An ordinary exception in a child's chunk (not a dead child) is raised here with its
    own type and message, and that child is given no further chunk; this process stops
    after the chunk it is running."""
    notes = tmp_path / "notes"
    call = campaign._ChunkRunner.__call__

    def failing(self, seed, start, stop, into=None):
        with open(notes, "a") as f:
            f.write(f"{os.getpid()} {start}\n")
        if start == 0 and os.getpid() != PARENT:
            raise ValueError("chunk 0 broke")
        if start == 3:  # this process's first chunk ends once the child's error is back
            deadline = time.monotonic() + 60
            while not any(ln.split()[1] == "0" for ln in notes.read_text().splitlines()):
                assert time.monotonic() < deadline, "the child never ran chunk 0"
                time.sleep(0.01)
            time.sleep(1.0)  # its reply: pickled, through the pipe, the pool's thread
        return call(self, seed, start, stop, into)

    monkeypatch.setattr(campaign._ChunkRunner, "__call__", failing)
    out = tmp_path / "f"
    with pytest.raises(ValueError, match="chunk 0 broke"):
        run_campaign(problem, design, out, 30, 4, chunk=3, workers=2)
    ran = [ln.split() for ln in notes.read_text().splitlines()]
    by_child = [int(a) for pid, a in ran if int(pid) != PARENT]
    by_us = [int(a) for pid, a in ran if int(pid) == PARENT]
    assert by_child == [0]  # nothing after the failure
    assert by_us == [3]  # and this process stopped after the chunk it was running
    assert tmp_files(out) == [] and not (out / LOCK_FILE).exists()
    assert json.loads((out / MANIFEST_FILE).read_text())["complete"] is False


def test_forked_children_send_numbers_through_shared_memory(problem, design, reference,
                                                            monkeypatch):  # fmt: skip
    """In a real forked campaign every child's reply carries only the strings and the
    summary (the numbers are in the shared rows), and the results are those of one worker;
    a layout that cannot be mapped falls back to the pipe, same results."""
    replies = []
    collect = campaign._LocalPool.collect

    def spying(self, j, start, stop, reply, full):
        replies.append((sorted(reply[0]), reply[2] is not None))
        return collect(self, j, start, stop, reply, full)

    monkeypatch.setattr(campaign._LocalPool, "collect", spying)
    res = run_campaign(problem, design, None, 10, 4, chunk=2, workers=2, checkpoint=False)
    assert replies and all(r == (["status", "u_source"], True) for r in replies), replies
    assert_same((res.dataset, res.summary), reference)

    def no_room(*a, **k):
        raise OSError(12, "Cannot allocate memory")

    replies.clear()
    monkeypatch.setattr("lossympc.sim.shared_results.SharedResults.__init__", no_room)
    res = run_campaign(problem, design, None, 10, 4, chunk=2, workers=2, checkpoint=False)
    assert replies and all(not shared and "x" in sent for sent, shared in replies), replies
    assert_same((res.dataset, res.summary), reference)
