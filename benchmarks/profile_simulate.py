"""Seconds per phase of one ``lossympc simulate ...`` run, in this process (issue 11, item 3).

    python benchmarks/profile_simulate.py simulate thesis-ch2 --episodes 10000 --workers 1 --out F

Runs the CLI's ``main`` with timers around its phases (each phase includes the imports it
triggers) and prints one JSON line: ``{"phases": {name: seconds}, "calls": {...}, "main_s",
"startup_s"}``; ``startup_s`` is interpreter start + ``import lossympc.cli`` (measured from
the process' creation time). Timers wrap module attributes, so a function that is missing in
the code under test (an older checkout on ``PYTHONPATH``) is skipped.
"""

from __future__ import annotations

import collections
import functools
import importlib
import json
import os
import sys
import time

acc: dict[str, float] = collections.defaultdict(float)
calls: collections.Counter = collections.Counter()

PHASES = [  # (module, attribute, phase)
    ("lossympc.sim.campaign", "load_problem", "scenario load"),
    ("lossympc.limits", "limits_of", "limits check"),
    ("lossympc.cli", "_import_design", "import design module"),
    ("lossympc.sim.campaign", "input_hashes", "input checksums"),
    ("lossympc.sim.campaign", "Problem.cached_design", "design (cache lookup or gain search)"),
    ("lossympc.sim.campaign", "_open", "cluster start"),
    ("lossympc.sim.linear", "check_initial_feasibility", "x0 feasibility check"),
    ("lossympc.sim.campaign", "_ChunkRunner.__init__", "runner build"),
    ("lossympc.sim.linear", "EpisodeRunner.run_many", "episode loop (run_many)"),
    ("lossympc.sim.results", "summary_from_arrays", "chunk summaries"),
    ("lossympc.sim.campaign", "_store_chunk", "chunk files (write)"),
    ("lossympc.sim.campaign", "_load_chunk", "chunk files (read, verify)"),
    ("lossympc.sim.campaign", "_run_on_dask", "dask run (whole)"),
    ("lossympc.sim.campaign", "_LocalPool.start", "pool start (imports, fork)"),
    ("lossympc.sim.campaign", "_run_on_pool", "pool run (whole)"),
    ("lossympc.sim.campaign", "_LocalPool.close", "pool stop (children exit, reaped)"),
    ("lossympc.sim.campaign", "_merge", "merge"),
    ("lossympc.sim.campaign", "campaign_risk", "risk"),
    ("lossympc.sim.results", "write_results", "episodes.nc + summary.parquet"),
    ("lossympc.sim.campaign", "write_json_atomic", "manifest writes"),
    ("lossympc.sim.campaign", "_clear_chunks", "chunk folder cleanup"),
]


def _wrap(modname: str, attr: str, label: str) -> None:
    try:
        owner: object = importlib.import_module(modname)
        *path, name = attr.split(".")
        for p in path:
            owner = getattr(owner, p)
        f = getattr(owner, name)
    except (ImportError, AttributeError):
        return

    @functools.wraps(f)
    def timed(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            acc[label] += time.perf_counter() - t
            calls[label] += 1

    setattr(owner, name, timed)


def main() -> None:
    import lossympc.cli as cli

    t0 = time.perf_counter()
    for mod, attr, label in PHASES:
        _wrap(mod, attr, label)
    wrap_s = time.perf_counter() - t0  # imports of the modules wrapped (counted apart)
    t = time.perf_counter()
    with open(os.devnull, "w") as null:
        stdout, sys.stdout = sys.stdout, null
        try:
            rc = cli.main(sys.argv[1:])
        finally:
            sys.stdout = stdout
    main_s = time.perf_counter() - t
    print(json.dumps({"rc": rc, "wrap_imports_s": wrap_s,
                      "main_s": main_s, "phases": dict(acc), "calls": dict(calls)}))  # fmt: skip


if __name__ == "__main__":
    main()
