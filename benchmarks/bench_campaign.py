"""Campaign throughput against the controller-bound limit (issue 11, item 3).

The controller-bound limit of a scenario is ``episodes / sum(step_time)`` =
``1 / (mean controller step time x steps per episode)`` episodes per second: what the
episodes would reach if nothing but the controller's online work (``step_time``:
``ctrl.step`` + ``ctrl.applied``, as recorded by the simulator; the actuator buffer is not
in it) took time. The median-step figure ``1 / (median step x steps)`` of earlier stops is
reported beside it (:func:`limit_of`: not a bound when the step times are skewed).
Every figure below is given as episodes/s and as a fraction of the limit measured in the
same process, with the 1-minute load average beside it (the machine is shared).

1. ``loop``: the bare episode loop, ``EpisodeRunner.run_many`` over ``--loop-episodes``
   episodes, ``--repeats`` times (median and range), the compiled loop
   (:mod:`lossympc.sim.compiled_loop`) and the Python loop interleaved, each against the
   limit of its own controller step (the compiled controller step is about 5x shorter, so
   its limit is 5x higher), and the compiled loop against the Python controller's limit;
   the two loops' records are compared on every repeat.
2. ``cli``: ``lossympc simulate SCENARIO --episodes N --workers 1`` as a user runs it, one
   process, start-up included (Python, imports, scenario, design, episodes, merge, files);
   first with an empty design cache (the design is computed and stored), then again (the
   design comes from the cache). The limit is taken from that run's own ``step_time``.
3. ``workers``: the same campaign (fixed design, checkpointed) with ``workers=1`` and
   ``workers=W`` (this process and ``W - 1`` processes forked from it), after one untimed
   campaign that warms the process up; the episodes
   (``CampaignResult.seconds``: after the pool start, to the last chunk stored and
   verified) and the whole ``run_campaign`` call (pool start and stop, merge and files
   included); CPU seconds of this process and of the worker processes (``RUSAGE_CHILDREN``:
   the pool's children are reaped before ``run_campaign`` returns); results checked
   identical. ``--worker-pairs`` pairs, interleaved (1, W, W, 1, ...), median and range of
   the speed-ups; before each pair, the machine's parallel capacity: W forked processes
   running the bare loop at once against one alone (a shared or hyper-threaded machine
   gives less than W; the pool cannot beat it). Each run also records the CPU time the
   hypervisor took from this VM while it ran (``/proc/stat``'s ``steal``, all vCPUs), and
   the speed-ups are also given over the pairs in which less than 1 % was taken.
4. ``phases``: seconds per phase of ``simulate --workers W`` (benchmarks/profile_simulate.py
   in a subprocess), empty design cache and cached.
5. ``cli-ab``: the ``cli`` command with a cached design, this code against another
   checkout's (``--ab-pythonpath OTHER/src``), interleaved over ``--ab-pairs`` pairs.

    .venv/bin/python benchmarks/bench_campaign.py [--episodes 10000] [--workers 2] [--out F]
        [--parts loop,cli,workers,phases,cli-ab] [--ab-pythonpath OTHER/src]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from lossympc.sim.campaign import load_problem, run_campaign
from lossympc.sim.linear import EpisodeRunner
from lossympc.sim.results import load_results


def load() -> float:
    return round(os.getloadavg()[0], 2)


def steal_s() -> float | None:
    """CPU seconds the hypervisor has given this VM's vCPUs to others since boot, over all
    vCPUs (``/proc/stat``'s ``steal`` column); ``None`` where the kernel does not say. The
    difference across a run is time the run's cores were taken from it: a noisy host made
    visible (cache and memory contention from neighbours are not in it)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK") if fields[0] == "cpu" else None
    except (OSError, IndexError, ValueError):
        return None


def _stolen(before: float | None) -> float | None:
    after = steal_s()
    return None if before is None or after is None else after - before


def _same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit for bit (NaN where an older plan plays equals itself; -0.0 is not +0.0)."""
    return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(
        np.ascontiguousarray(a).view(np.uint8), np.ascontiguousarray(b).view(np.uint8))


def limit_of(step_time: np.ndarray, steps: int) -> float:
    """The median-step limit ``1 / (median step_time x steps)`` (the figure of earlier
    stops). Not a bound when the step times are skewed: a loop with no overhead at all
    reaches only ``median / mean`` of it."""
    return 1.0 / (float(np.median(step_time)) * steps)


def total_limit_of(step_time: np.ndarray) -> float:
    """The controller-bound limit: episodes per second of recorded controller time,
    ``episodes / sum(step_time)`` = ``1 / (mean step_time x steps)``: what the loop would
    reach if nothing but the controller took time."""
    return step_time.shape[0] / float(np.sum(step_time))


def _loop_figures(rates, cpu_rates, limits, fracs, totals, steps) -> dict[str, Any]:
    tfr = [r / t for r, t in zip(rates, totals, strict=True)]
    return {
        "total_limit_per_s": float(np.median(totals)),
        "mean_step_us": 1e6 / (float(np.median(totals)) * steps),
        "fraction_of_total_limit": float(np.median(tfr)),
        "fraction_of_total_limit_range": [min(tfr), max(tfr)],
        "episodes_per_s": float(np.median(rates)), "episodes_per_s_range": [min(rates), max(rates)],
        "limit_per_s": float(np.median(limits)),
        "median_step_us": 1e6 / (float(np.median(limits)) * steps),
        "fraction_of_limit": float(np.median(fracs)), "fraction_range": [min(fracs), max(fracs)],
        # per second of this process's CPU time: what an idle core gives, about
        "episodes_per_cpu_s": float(np.median(cpu_rates)),
        "cpu_fraction_of_limit": float(np.median(cpu_rates)) / float(np.median(limits)),
    }  # fmt: skip


def bench_loop(problem: Any, design: Any, episodes: int, repeats: int) -> dict[str, Any]:
    """The compiled loop (``LOSSYMPC_ENGINE=auto``) and the Python loop (``python``),
    interleaved (A, B, B, A, ...), each against the limit of its own controller step; the
    two loops' records compared (timings aside) on every repeat."""
    engines = ("auto", "python")
    runners, got = {}, {e: ([], [], [], [], []) for e in engines}
    before = os.environ.get("LOSSYMPC_ENGINE")
    try:
        for e in engines:
            os.environ["LOSSYMPC_ENGINE"] = e
            runners[e] = EpisodeRunner(problem.scenario, design)
            # warm up: compiles or loads the kernel; the Python loop builds all its lanes
            runners[e].run_many(0, range(episodes))
        loads = []
        for r in range(repeats):
            arrays = {}
            for e in engines if r % 2 == 0 else engines[::-1]:
                os.environ["LOSSYMPC_ENGINE"] = e
                t0, c0 = time.perf_counter(), time.process_time()
                arrays[e] = runners[e].run_many(r, range(episodes))
                rate = episodes / (time.perf_counter() - t0)
                rates, cpu_rates, limits, fracs, totals = got[e]
                cpu_rates.append(episodes / (time.process_time() - c0))
                lim = limit_of(arrays[e]["step_time"], runners[e].steps)
                rates.append(rate), limits.append(lim), fracs.append(rate / lim)
                totals.append(total_limit_of(arrays[e]["step_time"]))
            loads.append(load())
            differ = [k for k, v in arrays["python"].items()
                      if k not in ("solve_time", "step_time")
                      and not _same_bits(arrays["auto"][k], v)]  # fmt: skip
            if differ:
                raise AssertionError(f"repeat {r}: the loops' records differ in {differ}")
    finally:
        if before is None:
            os.environ.pop("LOSSYMPC_ENGINE", None)
        else:
            os.environ["LOSSYMPC_ENGINE"] = before
    steps = runners["auto"].steps
    comp = _loop_figures(*got["auto"], steps)
    py = _loop_figures(*got["python"], steps)
    res = {"episodes": episodes, "repeats": repeats, "engine": runners["auto"].engine, **comp,
           "python_loop": py, "load_average": loads, "records_compared_bit_for_bit": repeats,
           "fraction_of_python_limit": comp["episodes_per_s"] / py["limit_per_s"],
           "fraction_of_python_total_limit":
               comp["episodes_per_s"] / py["total_limit_per_s"]}  # fmt: skip
    for label, f in (("compiled loop", comp), ("python loop", py)):
        print(f"{label}: {f['episodes_per_s']:.0f} episodes/s; controller-bound limit "
              f"{f['total_limit_per_s']:.0f}/s (mean step {f['mean_step_us']:.2f} us): "
              f"{f['fraction_of_total_limit']:.1%} (range "
              f"{f['fraction_of_total_limit_range'][0]:.1%}-"
              f"{f['fraction_of_total_limit_range'][1]:.1%}); median-step limit "
              f"{f['limit_per_s']:.0f}/s (median step {f['median_step_us']:.2f} us): "
              f"{f['fraction_of_limit']:.1%} (range {f['fraction_range'][0]:.1%}-"
              f"{f['fraction_range'][1]:.1%}); per CPU second {f['episodes_per_cpu_s']:.0f}/s"
              f" = {f['cpu_fraction_of_limit']:.1%} of the median-step limit", flush=True)
    print(f"compiled loop / the Python controller's limits: "
          f"{res['fraction_of_python_total_limit']:.1%} (controller-bound), "
          f"{res['fraction_of_python_limit']:.1%} (median step);"
          f" records identical in all {repeats} repeats; engine {res['engine']}; "
          f"load {loads}", flush=True)  # fmt: skip
    return res


def bench_cli(scenario: str, overrides: list[str], episodes: int, tmp: Path) -> dict[str, Any]:
    exe = str(Path(sys.executable).with_name("lossympc"))
    env = dict(os.environ, LOSSYMPC_CACHE_DIR=str(tmp / "cache"))
    sets = [a for o in overrides for a in ("--set", o)]
    out: dict[str, Any] = {}
    for label in ("first run (empty cache)", "second run (cached design)"):
        folder = tmp / f"cli-{len(out)}"
        cmd = [exe, "simulate", scenario, *sets, "--out", str(folder), "--episodes",
               str(episodes), "--workers", "1"]  # fmt: skip
        before, st0 = load(), steal_s()
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
        wall = time.perf_counter() - t0
        stolen = _stolen(st0)
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)
        ds, _ = load_results(folder)
        lim = limit_of(ds["step_time"].values, int(ds.attrs["steps"]))
        tot = total_limit_of(ds["step_time"].values)
        row = {
            "total_limit_per_s": tot, "fraction_of_total_limit": episodes / wall / tot,
            "command": " ".join(["lossympc", *cmd[1:3], *(f"'{a}'" for a in sets),
                                 "--episodes", str(episodes), "--workers", "1"]),
            "wall_s": wall, "episodes_per_s": episodes / wall, "limit_per_s": lim,
            "fraction_of_limit": episodes / wall / lim, "load_average": [before, load()],
            "cpu_s": cpu, "cpu_fraction_of_limit": episodes / cpu / lim, "stolen_s": stolen,
            "design_line": next((ln for ln in proc.stdout.splitlines()
                                 if ln.startswith("design:")), ""),
        }  # fmt: skip
        out[label] = row
        print(f"cli, {label}: {wall:.2f} s wall, {row['episodes_per_s']:.0f} episodes/s, "
              f"{row['fraction_of_total_limit']:.1%} of the controller-bound limit "
              f"{tot:.0f}/s, {row['fraction_of_limit']:.1%} of the median-step limit "
              f"{lim:.0f}/s; CPU {cpu:.2f} s = "
              f"{row['cpu_fraction_of_limit']:.1%}; {row['design_line']}; "
              f"load {row['load_average']}; stolen by the host {_fmt_s(stolen)}", flush=True)
    return out


def bench_cli_ab(scenario: str, overrides: list[str], episodes: int, tmp: Path,
                 other: str, pairs: int) -> dict[str, Any]:
    """``simulate --episodes N --workers 1`` with a cached design, this code against the
    code at ``other`` (a ``PYTHONPATH``: another checkout's ``src``), in alternating order
    over ``pairs`` pairs; each side's design cache is warmed by one untimed run first.
    Wall clock from ``exec`` to exit; medians, ranges, and the median of the pairwise
    differences (this minus other). The two codes' ``episodes.nc`` are compared bit for bit
    (timings aside): a difference stops the benchmark."""
    exe = str(Path(sys.executable).with_name("lossympc"))
    here = str(Path(__file__).resolve().parents[1] / "src")
    sides = {"this": here, "other": other}
    sets = [a for o in overrides for a in ("--set", o)]
    times: dict[str, list[float]] = {k: [] for k in sides}

    def run(side: str, folder: Path) -> float:
        env = dict(os.environ, PYTHONPATH=sides[side],
                   LOSSYMPC_CACHE_DIR=str(tmp / f"cache-ab-{side}"))  # fmt: skip
        cmd = [exe, "simulate", scenario, *sets, "--out", str(folder), "--episodes",
               str(episodes), "--workers", "1"]  # fmt: skip
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
        return time.perf_counter() - t0

    for side in sides:  # the design cache of each side, and the page cache
        run(side, tmp / f"ab-warm-{side}")
    for r in range(pairs):
        for side in ("this", "other") if r % 2 == 0 else ("other", "this"):
            times[side].append(run(side, tmp / f"ab-{side}-{r}"))
    # the answers: both codes' episodes, bit for bit (the clocks aside)
    ours, theirs = load_results(tmp / "ab-this-0")[0], load_results(tmp / "ab-other-0")[0]
    differ = [k for k in ours.data_vars if k not in ("solve_time", "step_time")
              and not _same_bits(ours[k].values, theirs[k].values)]  # fmt: skip
    if differ or sorted(ours.data_vars) != sorted(theirs.data_vars):
        raise AssertionError(f"cli A/B: the two codes' episodes.nc differ in {differ}")
    diffs = [a - b for a, b in zip(times["this"], times["other"], strict=True)]
    out = {"other_pythonpath": other, "episodes": episodes, "pairs": pairs,
           "seconds": times, "median_s": {k: float(np.median(v)) for k, v in times.items()},
           "median_difference_s": float(np.median(diffs)),
           "this_faster_in": sum(d < 0 for d in diffs)}  # fmt: skip
    print(f"cli A/B, cached design, {pairs} pairs: this {out['median_s']['this']:.3f} s "
          f"{_rng(_span(times['this']))}, other ({other}) {out['median_s']['other']:.3f} s "
          f"{_rng(_span(times['other']))}; this - other, median "
          f"{out['median_difference_s']:+.3f} s; "
          f"this faster in {out['this_faster_in']} of {pairs}", flush=True)  # fmt: skip
    return out


PROFILE = Path(__file__).with_name("profile_simulate.py")


def bench_phases(scenario: str, overrides: list[str], episodes: int, workers: list[int],
                 tmp: Path, pythonpath: str | None = None) -> dict[str, Any]:
    """Seconds per phase of ``simulate --workers W`` (benchmarks/profile_simulate.py in a
    subprocess; ``pythonpath``: the code to profile, e.g. another checkout's src), first
    with an empty design cache, then with it warm."""
    env = dict(os.environ)
    if pythonpath:
        env["PYTHONPATH"] = pythonpath
    sets = [a for o in overrides for a in ("--set", o)]
    out: dict[str, Any] = {}
    for w in workers:
        env["LOSSYMPC_CACHE_DIR"] = str(tmp / f"cache-phases-{w}")  # empty for each W
        for label in ("empty cache", "cached design"):
            folder = tmp / f"phases-{w}-{len(out)}"
            cmd = [sys.executable, str(PROFILE), "simulate", scenario, *sets, "--out",
                   str(folder), "--episodes", str(episodes), "--workers", str(w)]  # fmt: skip
            before = load()
            t0 = time.perf_counter()
            proc = subprocess.run(cmd, check=True, capture_output=True, text=True, env=env)
            wall = time.perf_counter() - t0
            row = json.loads(proc.stdout.strip().splitlines()[-1])
            ds, _ = load_results(folder)
            lim = limit_of(ds["step_time"].values, int(ds.attrs["steps"]))
            row.update(wall_s=wall, startup_and_exit_s=wall - row["main_s"], limit_per_s=lim,
                       fraction_of_limit=episodes / wall / lim, load_average=[before, load()])
            key = f"workers={w}, {label}"
            out[key] = row
            print(f"phases, {key}: {wall:.2f} s wall = {row['fraction_of_limit']:.1%} of the "
                  f"limit {lim:.0f}/s, load {row['load_average']}", flush=True)
            print(f"  {'start-up and exit (interpreter, imports, teardown)':52s} "
                  f"{row['startup_and_exit_s']:6.3f} s", flush=True)
            for name, sec in sorted(row["phases"].items(), key=lambda kv: -kv[1]):
                if sec >= 0.005:
                    print(f"  {name:52s} {sec:6.3f} s  x{row['calls'][name]}", flush=True)
    return out


def _loop_alone_and_paired(problem: Any, design: Any, episodes: int, workers: int) -> float:
    """The machine's parallel capacity this minute: ``workers`` forked processes each running
    the bare loop over ``episodes`` episodes at once, against one doing it alone (speed-up
    of the total rate; ``workers`` is the ideal). Nothing is shared between them but the
    machine: what a pool of ``workers`` could reach at best."""
    import multiprocessing as mp

    ctx = mp.get_context("fork")
    runner = EpisodeRunner(problem.scenario, design)

    def work(q: Any) -> None:
        runner.run_many(0, range(min(episodes, 1024)))  # lanes built, caches warm
        t0 = time.perf_counter()
        runner.run_many(1, range(episodes))
        q.put(time.perf_counter() - t0)

    def run(n: int) -> list[float]:
        q = ctx.Queue()
        procs = [ctx.Process(target=work, args=(q,)) for _ in range(n)]
        for pr in procs:
            pr.start()
        times = [q.get() for _ in procs]
        for pr in procs:
            pr.join()
        return times

    alone = run(1)[0]
    paired = run(workers)
    return sum(episodes / t for t in paired) / (episodes / alone)


def bench_workers(problem: Any, design: Any, episodes: int, workers: int, tmp: Path,
                  pairs: int = 5) -> dict:
    """``pairs`` interleaved pairs of campaigns, workers=1 and workers=W (order alternating),
    each with the machine's parallel capacity measured just before it."""
    runs: list[dict[str, Any]] = []
    # not timed: the first campaign of a process imports and warms up what every later one
    # reuses (pandas, pyarrow, xarray, the compiled loop); without this the first pair's
    # workers=1 run carried it and flattered the pool (2.2x instead of ~1.7x)
    run_campaign(problem, design, tmp / "warm-up", min(episodes, 2000), 0, workers=1,
                 progress=False)  # fmt: skip
    for r in range(pairs):
        capacity = _loop_alone_and_paired(problem, design, episodes // workers, workers)
        rows: dict[str, Any] = {"parallel_capacity": capacity}
        results = {}
        for w in ((1, workers) if r % 2 == 0 else (workers, 1)):
            before, st0 = load(), steal_s()
            c0, k0 = time.process_time(), resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            res = run_campaign(problem, design, tmp / f"w{w}-{r}", episodes, 0, workers=w,
                               progress=False)  # fmt: skip
            wall = time.perf_counter() - t0
            stolen = _stolen(st0)
            k1 = resource.getrusage(resource.RUSAGE_CHILDREN)  # the workers, once reaped
            client_cpu = time.process_time() - c0
            workers_cpu = (k1.ru_utime - k0.ru_utime) + (k1.ru_stime - k0.ru_stime)
            results[w] = res
            lim = limit_of(res.dataset["step_time"].values, problem.scenario.steps)
            rows[f"workers={w}"] = {
                "seconds": res.seconds, "episodes_per_s": episodes / res.seconds,
                "wall_s": wall, "episodes_per_wall_s": episodes / wall,
                "client_cpu_s": client_cpu, "workers_cpu_s": workers_cpu,
                "fraction_of_one_core_limit": episodes / res.seconds / lim, "where": res.where,
                "load_average": [before, load()], "stolen_s": stolen,
            }  # fmt: skip
            print(f"pair {r}, workers={w}: episodes {res.seconds:.2f} s = "
                  f"{episodes / res.seconds:.0f} episodes/s; whole run_campaign {wall:.2f} s "
                  f"= {episodes / wall:.0f}/s ({res.where}); CPU client {client_cpu:.2f} s + "
                  f"workers {workers_cpu:.2f} s; load {rows[f'workers={w}']['load_average']}; "
                  f"stolen by the host {_fmt_s(stolen)}", flush=True)  # fmt: skip
        for name in ("x", "u", "xhat", "u_source"):
            np.testing.assert_array_equal(results[1].dataset[name].values,
                                          results[workers].dataset[name].values)
        one, many = rows["workers=1"], rows[f"workers={workers}"]
        rows["speedup"] = many["episodes_per_s"] / one["episodes_per_s"]
        rows["speedup_whole_run"] = one["wall_s"] / many["wall_s"]
        # what an idle machine with `workers` cores would give if the CPU work of the run
        # (client + workers) spread evenly over them and nothing waited: an upper bound
        cpu_one = one["client_cpu_s"] + one["workers_cpu_s"]
        cpu_many = many["client_cpu_s"] + many["workers_cpu_s"]
        rows["speedup_cpu_bound"] = cpu_one / (cpu_many / workers)
        print(f"pair {r}: speed-up of {workers} workers over 1: episodes {rows['speedup']:.2f}x, "
              f"whole run {rows['speedup_whole_run']:.2f}x; CPU {cpu_one:.2f} s vs "
              f"{cpu_many:.2f} s (upper bound on {workers} idle cores "
              f"{rows['speedup_cpu_bound']:.2f}x); {workers} bare loops in parallel "
              f"{capacity:.2f}x one alone", flush=True)  # fmt: skip
        runs.append(rows)
    out: dict[str, Any] = {"pairs": runs}
    for key in ("speedup", "speedup_whole_run", "speedup_cpu_bound", "parallel_capacity"):
        vals = [r[key] for r in runs]
        out[key] = float(np.median(vals))
        out[f"{key}_range"] = [min(vals), max(vals)]
    print(f"speed-up of {workers} workers over 1, median of {pairs} pairs [range]: episodes "
          f"{out['speedup']:.2f}x {_rng(out['speedup_range'])}, whole run "
          f"{out['speedup_whole_run']:.2f}x {_rng(out['speedup_whole_run_range'])}; "
          f"{workers} bare loops in parallel {out['parallel_capacity']:.2f}x "
          f"{_rng(out['parallel_capacity_range'])}", flush=True)  # fmt: skip
    # three readings of "on an idle machine" that a shared host's bursts (one pair can give
    # 1.2x, the next 2.5x) do not move as much: noise only adds time, so the fastest run of
    # each kind is the nearest to idle; the pairs measured while the machine gave the W bare
    # loops at least 0.95 W times one alone; and the pairs from which the hypervisor took
    # less than 1 % of either run's core-seconds (wall x the cores it uses)
    for key, label in (("seconds", "episodes"), ("wall_s", "whole run")):
        fast = {w: min(r[f"workers={w}"][key] for r in runs) for w in (1, workers)}
        out[f"speedup_of_fastest_{key}"] = fast[1] / fast[workers]
        print(f"speed-up of the fastest runs, {label}: {fast[1]:.3f} s / {fast[workers]:.3f} s = "
              f"{fast[1] / fast[workers]:.2f}x", flush=True)  # fmt: skip
    cores = os.cpu_count() or 1

    def unstolen(run: dict[str, Any], w: int) -> bool:  # < 1 % of the core-s it could use
        used = min(w, cores)  # steal builds up only on vCPUs that want to run
        return run["stolen_s"] is not None and run["stolen_s"] < 0.01 * run["wall_s"] * used

    quiet = [r for r in runs if r["parallel_capacity"] >= 0.95 * workers]
    calm = [r for r in runs if all(unstolen(r[f"workers={w}"], w) for w in (1, workers))]
    _subset_medians(out, runs, "quiet", quiet, f"with a parallel capacity >= {0.95 * workers:.2f}x")
    _subset_medians(out, runs, "unstolen", calm, "with < 1 % of their core time stolen by the host")
    return out


def _subset_medians(out: dict[str, Any], runs: list[dict[str, Any]], name: str,
                    subset: list[dict[str, Any]], what: str) -> None:
    """The speed-ups' median and range over ``subset`` of the pairs, into ``out`` as
    ``speedup_<name>``, ``speedup_whole_run_<name>`` (and ``..._range``), printed."""
    out[f"{name}_pairs"] = len(subset)
    if not subset:
        print(f"no pair of {len(runs)} {what}", flush=True)
        return
    for key in ("speedup", "speedup_whole_run"):
        vals = [r[key] for r in subset]
        out[f"{key}_{name}"] = float(np.median(vals))
        out[f"{key}_{name}_range"] = [min(vals), max(vals)]
    print(f"median of the {len(subset)} pairs {what} [range]: episodes "
          f"{out[f'speedup_{name}']:.2f}x {_rng(out[f'speedup_{name}_range'])}, whole run "
          f"{out[f'speedup_whole_run_{name}']:.2f}x {_rng(out[f'speedup_whole_run_{name}_range'])}",
          flush=True)  # fmt: skip


def _fmt_s(v: float | None) -> str:
    return "unknown" if v is None else f"{v:.2f} s"


def _span(v: list[float]) -> list[float]:
    return [min(v), max(v)]


def _rng(r: list[float]) -> str:
    return f"[{r[0]:.2f}-{r[1]:.2f}]"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="thesis-ch2")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--episodes", type=int, default=10000)
    ap.add_argument("--loop-episodes", type=int, default=2000)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--worker-pairs", type=int, default=5,
                    help="interleaved pairs of workers=1 / workers=W campaigns")
    ap.add_argument("--parts", default="loop,cli,workers")  # and "phases", "cli-ab"
    ap.add_argument("--ab-pythonpath", default=None,
                    help="the 'cli-ab' part: the src folder of the code to compare with")
    ap.add_argument("--ab-pairs", type=int, default=12, help="pairs of the 'cli-ab' part")
    ap.add_argument("--out", default=None)
    ap.add_argument("--phase-workers", default="1,2",
                    help="--workers values for the 'phases' part")
    ap.add_argument("--phase-pythonpath", default=None,
                    help="PYTHONPATH of the code the 'phases' part profiles (default: this)")
    args = ap.parse_args()
    parts = set(args.parts.split(","))
    if "cli-ab" in parts and not args.ab_pythonpath:
        ap.error("--parts cli-ab needs --ab-pythonpath (another checkout's src)")
    problem = load_problem(args.scenario, args.overrides)
    design = problem.design()
    res: dict[str, Any] = {"scenario": args.scenario, "overrides": args.overrides,
                           "cpus": os.cpu_count()}  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        if "loop" in parts:
            res["loop"] = bench_loop(problem, design, args.loop_episodes, args.repeats)
        if "cli" in parts:
            res["cli"] = bench_cli(args.scenario, args.overrides, args.episodes, Path(tmp))
            if "loop" in res:  # the same commands against the Python controller's limits
                py = res["loop"]["python_loop"]
                for label, row in res["cli"].items():
                    row["fraction_of_python_total_limit"] = (
                        row["episodes_per_s"] / py["total_limit_per_s"])
                    row["fraction_of_python_limit"] = row["episodes_per_s"] / py["limit_per_s"]
                    print(f"cli, {label}, against the Python controller's limits: "
                          f"{row['fraction_of_python_total_limit']:.1%} (controller-bound), "
                          f"{row['fraction_of_python_limit']:.1%} (median step)", flush=True)
        if "cli-ab" in parts:
            res["cli_ab"] = bench_cli_ab(args.scenario, args.overrides, args.episodes,
                                         Path(tmp), args.ab_pythonpath, args.ab_pairs)  # fmt: skip
        if "phases" in parts:
            res["phases"] = bench_phases(args.scenario, args.overrides, args.episodes,
                                         [int(w) for w in args.phase_workers.split(",")],
                                         Path(tmp), args.phase_pythonpath)  # fmt: skip
        if "workers" in parts:
            res["workers"] = bench_workers(problem, design, args.episodes, args.workers,
                                           Path(tmp), args.worker_pairs)  # fmt: skip
    if args.out:
        Path(args.out).write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
