"""Where the episode loop's time goes outside the controller, measured in place (issue 11).

    .venv/bin/python benchmarks/profile_loop.py [--scenario thesis-ch2] [--episodes 1024]
        [--repeats 12] [--out F]

The lock-step loop (:meth:`lossympc.sim.linear.EpisodeRunner._block`) is run as it is
(``orig``) and in variants with one piece of its per-step work taken out (the source of
``_block`` with a few statements replaced, compiled in this process): the copies of x̂ and
x̄ into the records, the four ``perf_counter`` calls, the per-step records (feasible, solve
time, status), the actuator buffer (``u_source`` then always "new", so the controller's
``applied`` takes its cheapest branch: that variant's saving includes some controller
work). Each variant runs the same ``--episodes`` episodes, interleaved with the others,
``--repeats`` times; the figure is the median CPU time per episode step (``process_time``:
less sensitive to other jobs than the wall clock, not immune) and its saving against
``orig``. The variants compute wrong records: they are timings, not simulations.

A replacement that no longer matches the source (the loop was changed) is reported and its
variant skipped. This profiles the Python loop (``LOSSYMPC_ENGINE=python`` is set): the
compiled loop (:mod:`lossympc.sim.compiled_loop`), which campaigns run by default, has no
such pieces to take out; ``bench_campaign.py --parts loop`` measures both.
"""

from __future__ import annotations

import argparse
import inspect
import json
import os
import textwrap
import time
from pathlib import Path
from typing import Any

import numpy as np

import lossympc.sim.linear as linear
from lossympc.network.buffer import Source
from lossympc.sim.campaign import load_problem

VARIANTS: dict[str, list[tuple[str, str]]] = {
    "orig": [],
    "without x̂/x̄ record copies": [
        ("xhk[...] = ctrl.xhat\n", "pass\n"),
        ("xbk[...] = ctrl.xbar\n", "pass\n"),
    ],
    "without perf_counter": [
        ("t0 = perf()", "t0 = 0.0"),
        ("t1 = perf()", "t1 = 0.0"),
        ("t2 = perf()", "t2 = 0.0"),
        ("(perf() - t2)", "(0.0 - t2)"),
    ],
    "without feasible/solve/status records": [
        ("add_feasible(ctrl.feasible)", "pass"),
        ("add_solve(ctrl.solve_time)", "pass"),
        ("add_status(ctrl.status)", "pass"),
        ("np.array(feasible, dtype=bool).reshape(steps, b).T", "True"),
        ("np.array(solve_time).reshape(steps, b).T", "0.0"),
        ("np.array(status, dtype=str).reshape(steps, b).T", "np.full((b, steps), 'optimal')"),
    ],
    "without actuator buffer": [
        ("src = b_step(packet if a_in else None, out=uk)[1]", "src = _NEW"),
    ],
}


def compile_variants() -> tuple[dict[str, Any], list[str]]:
    src = textwrap.dedent(inspect.getsource(linear.EpisodeRunner._block))
    fns, skipped = {}, []
    for name, reps in VARIANTS.items():
        s = src
        missing = [a for a, _ in reps if a not in s]
        if missing:
            skipped.append(f"{name}: {missing[0]!r} not in _block")
            continue
        for a, b in reps:
            s = s.replace(a, b)
        ns = dict(vars(linear))
        ns["_NEW"] = Source.NEW
        exec(compile(s, f"<_block: {name}>", "exec"), ns)  # noqa: S102 - our own source
        fns[name] = ns["_block"]
    return fns, skipped


def main() -> None:
    # the pieces of the Python loop: the compiled loop (the default) never calls _block
    os.environ["LOSSYMPC_ENGINE"] = "python"
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="thesis-ch2")
    ap.add_argument("--episodes", type=int, default=1024)
    ap.add_argument("--repeats", type=int, default=12)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    problem = load_problem(args.scenario)
    design = problem.design(cache=True)
    runner = linear.EpisodeRunner(problem.scenario, design)
    E, steps = args.episodes, runner.steps
    runner.run_many(0, range(E))  # lanes built, caches warm
    fns, skipped = compile_variants()
    cpu: dict[str, list[float]] = {k: [] for k in fns}
    step_time: list[float] = []
    load0 = os.getloadavg()[0]
    for rep in range(args.repeats):
        for name, fn in fns.items():
            runner._block = fn.__get__(runner)  # type: ignore[method-assign]
            c0 = time.process_time()
            arrays = runner.run_many(rep, range(E))
            cpu[name].append((time.process_time() - c0) / (E * steps) * 1e6)
            if name == "orig":
                step_time.append(float(np.median(arrays["step_time"])) * 1e6)
    del runner._block
    base = float(np.median(cpu["orig"]))
    st = float(np.median(step_time))
    rows = {}
    print(f"{args.scenario}, {E} episodes x {steps} steps, {args.repeats} interleaved repeats; "
          f"load {load0:.2f} -> {os.getloadavg()[0]:.2f}")
    print(f"controller step_time (median, orig) {st:.2f} us per step")
    for name, vals in cpu.items():
        med = float(np.median(vals))
        q1, q3 = np.percentile(vals, [25, 75])
        rows[name] = {"cpu_us_per_step": med, "iqr": [float(q1), float(q3)],
                      "saves_us": base - med}  # fmt: skip
        print(f"  {name:40s} {med:6.2f} us/step [{q1:.2f}-{q3:.2f}]  saves {base - med:+.2f}")
    print(f"  outside step_time (orig): {base - st:.2f} us per step; step_time / CPU per step "
          f"{st / base:.1%}")
    for s in skipped:
        print(f"  skipped: {s}")
    if args.out:
        Path(args.out).write_text(json.dumps({"scenario": args.scenario, "episodes": E,
                                              "step_time_us": st, "variants": rows,
                                              "skipped": skipped}, indent=2) + "\n")  # fmt: skip


if __name__ == "__main__":
    main()
