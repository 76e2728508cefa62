"""What the first write to fresh memory costs on this machine: the shared region a forked
pool's chunks write their records into (``SharedResults``: an anonymous ``MAP_SHARED``
mapping, 4 kB pages) against an array in this process's own memory (``np.empty``, which
the kernel may back with 2 MB transparent huge pages), the size of a campaign's numeric
records. Each repeat maps or allocates anew and writes one byte per 4 kB page (what the
faults cost; the data's own writes come on top), the two interleaved; medians and ranges.

    .venv/bin/python benchmarks/bench_page_faults.py [--episodes 10000] [--repeat 9]
"""

from __future__ import annotations

import argparse
import json
import mmap
import resource
import statistics
import time
from pathlib import Path

import numpy as np

from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import EpisodeRunner
from lossympc.sim.shared_results import nbytes_of


def _touch(a: np.ndarray) -> tuple[float, int]:
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    t0 = time.perf_counter()
    a[::4096] = 1
    return time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="thesis-ch2")
    ap.add_argument("--episodes", type=int, default=10000)
    ap.add_argument("--repeat", type=int, default=9)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    problem = load_problem(args.scenario, [])
    runner = EpisodeRunner(problem.scenario, problem.cached_design(True).design)
    size = nbytes_of(runner.record_layout(), args.episodes)
    got: dict[str, list[tuple[float, int]]] = {"shared mapping": [], "own memory": []}
    for r in range(args.repeat):
        for kind in ("shared mapping", "own memory") if r % 2 == 0 else ("own memory",
                                                                         "shared mapping"):
            if kind == "shared mapping":
                m = mmap.mmap(-1, size)
                got[kind].append(_touch(np.frombuffer(m, np.uint8)))
                m.close()
            else:
                got[kind].append(_touch(np.empty(size, np.uint8)))
    res: dict = {"scenario": args.scenario, "episodes": args.episodes, "bytes": size}
    for kind, rows in got.items():
        secs, faults = [t for t, _ in rows], [f for _, f in rows]
        res[kind] = {"median_s": statistics.median(secs), "range_s": [min(secs), max(secs)],
                     "median_faults": statistics.median(faults)}  # fmt: skip
        print(f"{kind}: {size / 1e6:.1f} MB ({args.episodes} {args.scenario} episodes' "
              f"records) first written in {res[kind]['median_s'] * 1e3:.1f} ms "
              f"[{min(secs) * 1e3:.1f}-{max(secs) * 1e3:.1f}], "
              f"{res[kind]['median_faults']:.0f} page faults", flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
