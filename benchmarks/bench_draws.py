"""The draws of a campaign's episodes: the Python path (``EpisodeRunner._draws``) against the
compiled one (:mod:`lossympc.sim.compiled_draws`), interleaved, medians over repeats.

Per case: ``--episodes`` episodes in groups of 64, each repeat timing, in turn, the Python
states (``EpisodeStreams.prepare``), the Python draws, the state words
(``pcg64_state_words``) and the compiled fill. Reported per simulated step (episodes x
steps). The compiled kernel is compiled (or loaded from Numba's cache) before timing.

Usage::

    python benchmarks/bench_draws.py --repeat 7 --out out/bench_draws.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from lossympc.sim.campaign import load_problem
from lossympc.sim.compiled_draws import build
from lossympc.sim.linear import EpisodeRunner, _Draws
from lossympc.sim.streams import pcg64_state_words

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")


def cases() -> dict[str, EpisodeRunner]:
    from campaign_checks import coupled_problem

    thesis = load_problem("thesis-ch2", list(GAINS))
    coupled = coupled_problem()
    return {
        "thesis-ch2": EpisodeRunner(thesis.scenario, thesis.design()),
        "coupled-4-state (worst)": EpisodeRunner(coupled.scenario, coupled.design()),
    }


def bench(runner: EpisodeRunner, episodes: int, repeat: int, group: int = 64) -> dict:
    steps, eps = runner.steps, list(range(episodes))
    compiled = build(runner)
    assert compiled is not None
    out = _Draws(group, steps, runner.n, runner.p)
    compiled.fill(pcg64_state_words(0, eps[:1]), 0, 1, steps, out)  # compile / load
    times: dict[str, list[float]] = {"prepare": [], "python": [], "words": [], "compiled": []}
    for _ in range(repeat):
        t = time.perf_counter()
        runner._streams.prepare(0, eps)
        times["prepare"].append(time.perf_counter() - t)
        t = time.perf_counter()
        for g in range(0, episodes, group):
            runner._draws(g, min(group, episodes - g), steps)
        times["python"].append(time.perf_counter() - t)
        t = time.perf_counter()
        states = pcg64_state_words(0, eps)
        times["words"].append(time.perf_counter() - t)
        t = time.perf_counter()
        for g in range(0, episodes, group):
            compiled.fill(states, g, min(group, episodes - g), steps, out)
        times["compiled"].append(time.perf_counter() - t)
    per_step = {k: statistics.median(v) / (episodes * steps) * 1e6 for k, v in times.items()}
    return {
        "steps": steps,
        "us_per_step": per_step,
        "draws_speedup": statistics.median(times["python"]) / statistics.median(times["compiled"]),
        "with_states_speedup": (per_step["prepare"] + per_step["python"])
        / (per_step["words"] + per_step["compiled"]),
        "seconds": {k: [round(x, 5) for x in v] for k, v in times.items()},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=4096)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    results = {}
    for name, runner in cases().items():
        r = results[name] = bench(runner, args.episodes, args.repeat)
        us = r["us_per_step"]
        print(f"{name} ({r['steps']} steps): draws {us['python']:.4f} -> {us['compiled']:.4f} "
              f"us/step ({r['draws_speedup']:.1f}x); states {us['prepare']:.4f} -> "
              f"{us['words']:.4f}; both {r['with_states_speedup']:.1f}x")  # fmt: skip
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"numpy": np.__version__, **results}, indent=2))


if __name__ == "__main__":
    main()
