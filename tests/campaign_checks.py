"""Pieces the campaign tests share (importable: tests/ is on sys.path through the root
conftest): a coupled, open-loop unstable 4-state plant with 2 inputs and 2 outputs the thesis
never saw, the comparison of two campaigns' results, and the looks at processes and files a
run may leave behind."""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil

from lossympc.models.lti import c2d_zoh, dlqr, dual_gain
from lossympc.scenarios.build import scenario_from_arrays
from lossympc.sim.campaign import Problem

#: recorded arrays that are timings (differ between runs of the same episodes)
TIMING = ("solve_time", "step_time")


def coupled_problem() -> Problem:
    """Output feedback on a coupled 4-state plant, unstable in open loop (dt = 0.1, ZOH), 2
    inputs, 2 outputs; worst-case disturbances, 25 steps, channels (τ, T) = (1, 1)."""
    Ac = np.array([[0, 1, 0, 0], [0.5, -0.2, 0.3, 0], [0, 0, 0, 1], [0.2, 0, -1.0, -0.1]])
    Bc = np.array([[0, 0], [1, 0], [0, 0], [0.3, 1]])
    A, B = c2d_zoh(Ac, Bc, 0.1)
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Q, R = np.eye(4), 0.1 * np.eye(2)
    w, v = 1e-3 * np.ones(4), 1e-3 * np.ones(2)
    link = {"model": "bounded", "tau": 1, "T": 1}
    sc = scenario_from_arrays(
        A, B, C, scheme="dropout-output-feedback", W=(-w, w), V=(-v, v),
        X=(-3 * np.ones(4), 3 * np.ones(4)), U=(-5 * np.ones(2), 5 * np.ones(2)), Q=Q, R=R,
        N=8, K=dlqr(A, B, Q, R)[0], L=dual_gain(A, C, np.eye(4), np.eye(2)),
        sensor=link, actuator=link, x0=[0.3, 0, -0.2, 0], steps=25, disturbance="worst",
    )  # fmt: skip
    return Problem.from_scenario(sc)


def assert_same(a, b) -> None:
    """Two ``(dataset, summary)`` results equal bit for bit, timings aside."""
    (ds_a, s_a), (ds_b, s_b) = a, b
    assert sorted(ds_a.data_vars) == sorted(ds_b.data_vars)
    for name in ds_a.data_vars:
        if name not in TIMING:
            np.testing.assert_array_equal(ds_a[name].values, ds_b[name].values, err_msg=name)
    pd.testing.assert_frame_equal(s_a, s_b)


def tmp_files(out: Path) -> list[str]:
    """Names of half-written temporaries left under ``out``."""
    return sorted(p.name for p in out.rglob("*") if p.name.endswith(".tmp"))


def children(pid: int | None = None) -> set[int]:
    """Live descendants of ``pid`` (default this process), multiprocessing's resource
    tracker aside."""
    out = set()
    for p in psutil.Process(pid).children(recursive=True):
        try:
            if p.status() != psutil.STATUS_ZOMBIE and "resource_tracker" not in " ".join(
                p.cmdline()
            ):
                out.add(p.pid)
        except psutil.Error:
            continue
    return out


def wait_gone(pids: set[int], seconds: float = 20) -> set[int]:
    """Those of ``pids`` still alive after up to ``seconds``."""
    deadline = time.monotonic() + seconds
    alive = set(pids)
    while alive and time.monotonic() < deadline:
        alive = {p for p in alive if psutil.pid_exists(p)
                 and psutil.Process(p).status() != psutil.STATUS_ZOMBIE}  # fmt: skip
        time.sleep(0.05)
    return alive


def group_alive(pgid: int) -> list[int]:
    """Live processes of process group ``pgid``."""
    alive = []
    for p in psutil.process_iter(["pid", "status"]):
        try:
            if os.getpgid(p.pid) == pgid and p.info["status"] != psutil.STATUS_ZOMBIE:
                alive.append(p.pid)
        except (ProcessLookupError, psutil.Error):
            continue
    return alive
