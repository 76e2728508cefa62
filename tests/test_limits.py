"""Bounded work: every size case is refused before it starts, in one line naming the key,
the value, the limit and the fix; limits can be raised with --set limits.<key>=..."""

from __future__ import annotations

import os
import time

import pytest

from lossympc.cli import main
from lossympc.limits import DEFAULTS, LimitError, split_limits
from lossympc.scenarios import load_scenario_data
from lossympc.sim.campaign import load_problem

BIG_GRID = ",".join(str(i) for i in range(100_000))


def _cases(tmp_path):
    drop = tmp_path / "drop.txt"
    drop.write_text("1 " * 10 + "0 " * 1000 + "1\n")
    huge = tmp_path / "huge.txt"
    with huge.open("wb") as fh:  # a 50 MB trace (sparse)
        fh.truncate(50 << 20)
    ch2 = ["simulate", "thesis-ch2", "--out", str(tmp_path / "o")]
    a100 = "[" + ",".join("[" + ",".join(["0.0"] * 100) + "]" for _ in range(100)) + "]"
    return [
        ([*ch2, "--set", 'network.sensor={model="bounded", tau=1000000000, T=3}'],
         "network.sensor.tau = 1000000000 is over the limit tau = 100"),
        ([*ch2, "--set", "network.actuator.T=1000000"], "network.actuator.T = 1000000"),
        ([*ch2, "--set", "design.erpi_tau=1000000"], "design.erpi_tau = 1000000"),
        ([*ch2, "--set", 'network.sensor={model="dos", start=0, duration=1000000000}'],
         "network.sensor.duration = 1000000000"),
        ([*ch2, "--set", f'network.sensor={{model="trace", file="{drop}"}}'],
         "longest run of losses) = 1000 is over the limit T = 100"),
        ([*ch2, "--set", f'network.sensor={{model="trace", file="{huge}"}}'],
         f"bytes) = {50 << 20} is over the limit trace_bytes"),
        ([*ch2, "--set", "design.N=10000000"], "design.N = 10000000 is over the limit N = 500"),
        ([*ch2, "--set", "simulation.steps=1000000000"], "simulation.steps = 1000000000"),
        ([*ch2, "--episodes", str(10**23)], f"--episodes = {10**23} is over the limit"),
        ([*ch2, "--episodes", "5000000"], "--episodes x (steps + 1) = 255000000"),
        ([*ch2, "--set", f"system.A={a100}"], "system.A (rows) = 100 is over the limit states"),
        (["simulate", "thesis-ch3-regulation", "--out", str(tmp_path / "q"), "--set",
          "control.N=1000000"], "control.N = 1000000"),
        (["sets", "thesis-ch2", "--out", str(tmp_path / "s.json"), "--set", "design.N=10000000"],
         "design.N = 10000000"),
        (["risk", "--channel", '{model="bernoulli", p=0.1}', "--horizon", "1000000000"],
         "--horizon = 1000000000 is over the limit horizon = 100000"),
        (["sweep", "thesis-ch2", "--out", str(tmp_path / "w"), "--grid",
          f"simulation.steps={BIG_GRID}", "--grid", f"simulation.seed={BIG_GRID}"],
         "--grid (points) = 10000000000 is over the limit grid = 10000"),
    ]


def test_each_size_case_is_refused_fast_with_its_key(tmp_path, capsys):
    for argv, message in _cases(tmp_path):
        t0 = time.monotonic()
        code = main(argv)
        seconds = time.monotonic() - t0
        err = capsys.readouterr().err
        assert code == 2, (argv[:4], err)
        assert len(err.splitlines()) == 1 and message in err, (message, err)
        assert "--set limits." in err, err
        assert seconds <= 2.0, (message, seconds)
    assert sorted(os.listdir(tmp_path)) == ["drop.txt", "huge.txt"]  # nothing written


def test_limits_can_be_raised_and_are_validated(tmp_path, capsys):
    data, _, base = load_scenario_data("thesis-ch2", ["simulation.steps=200000",
                                                      "limits.steps=300000"])  # fmt: skip
    assert data["simulation"]["steps"] == 200000 and "limits" not in data
    with pytest.raises(LimitError, match="simulation.steps = 200000.*limits.steps=200000"):
        load_scenario_data("thesis-ch2", ["simulation.steps=200000"])
    out = tmp_path / "s.json"
    problem = load_problem("thesis-ch2", ["design.N=600", "limits.N=600"])
    assert problem.scenario.N == 600 and "limits" not in problem.raw
    for bad, msg in [("limits.nope=3", "limits.nope: unknown limit"),
                     ("limits.steps=0", "limits.steps: expected an integer >= 1"),
                     ("limits.steps=1.5", "expected an integer"), ("limits=3", "expected a table")]:
        code = main(["sets", "thesis-ch2", "--out", str(out), "--set", bad])
        err = capsys.readouterr().err
        assert code == 2 and msg in err and len(err.splitlines()) == 1, (bad, err)
    code = main(["risk", "--channel", '{model="bernoulli", p=0.1}', "--horizon", "200000",
                 "--set", "limits.horizon=10", "--set", "design.N=3"])  # fmt: skip
    assert code == 2 and "only limits.<key>=<value>" in capsys.readouterr().err


def test_nesting_is_bounded_without_recursion():
    deep: dict = {}
    node = deep
    for _ in range(100_000):
        node["a"] = {}
        node = node["a"]
    with pytest.raises(ValueError, match="nested more than 32 deep"):
        split_limits(deep)
    assert set(DEFAULTS) >= {"states", "N", "tau", "T", "steps", "episodes", "grid",
                             "horizon", "trace_bytes", "trace_length"}  # fmt: skip


def test_risk_reads_only_regular_files(tmp_path, capsys):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path, kind in ((fifo, "a FIFO (named pipe)"), ("/dev/zero", "a character device"),
                       (tmp_path, "a folder")):  # fmt: skip
        t0 = time.monotonic()
        code = main(["risk", "--channel", f'{{model="trace", file="{path}"}}', "--horizon", "50"])
        err = capsys.readouterr().err
        assert code == 2 and f"is {kind}, not a regular file" in err, err
        assert time.monotonic() - t0 < 2
