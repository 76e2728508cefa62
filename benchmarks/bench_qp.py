"""Per-call time of our QP layer against raw DAQP / OSQP on the same QPs, interleaved.

For each problem a state sequence is fixed first (a closed-loop run, then random feasible
states); every contender solves exactly that sequence, in order, in its own loop, and the
contenders take turns (A, B, C, ..., A, B, C, ...) for ``--reps`` repetitions. Reported:
median µs per call with the interquartile range, and the first input ``ubar_0`` compared
with ``daqp_warm`` (fraction of calls within 1e-6, worst difference).

Contenders (all solve the same condensed QP; see :mod:`lossympc.bench_baselines`):
  LinearMPC/daqp    LinearMPC.solve(x): QP + predicted trajectory + MPCSolution
  ParamQP/daqp      ParametricQP.solve(x): theta product, DAQP update + warm solve, QPResult
  daqp_warm         raw daqp.Model set up once on the same rows/bounds, update + warm solve
  daqp_solver_only  daqp_warm's update + solve calls alone (the floor)
  daqp_cold         daqp.solve each call (setup + cold solve), same form
  LinearMPC/osqp    LinearMPC.solve(x) on our OSQP backend (set up once, warm started)
  osqp_warm         raw OSQP set up once, update + warm start (eps 1e-6, no polishing)

Run: ``PYTHONPATH=src .venv/bin/python benchmarks/bench_qp.py [--reps 20] [--quick]
[--markdown] [--out FILE.json]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from lossympc import bench_baselines as bb
from lossympc.control.linear_mpc import LinearMPC
from lossympc.models.lti import dlqr


def box(lo: Sequence[float], hi: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    n = len(lo)
    return np.vstack([np.eye(n), -np.eye(n)]), np.concatenate([hi, -np.asarray(lo)])


def double_integrator_2(initial: str = "fixed", solver: str = "daqp") -> LinearMPC:
    """Mayne, Seron & Rakovic (2005): N = 9, |u| <= 1, x2 <= 2, Q = I, R = 0.01."""
    A = np.array([[1.0, 1.0], [0.0, 1.0]])
    B = np.array([[0.5], [1.0]])
    Q, R = np.eye(2), np.array([[0.01]])
    _, P = dlqr(A, B, Q, R)
    X = (np.array([[0.0, 1.0]]), np.array([2.0]))
    U = box([-1.0], [1.0])
    Xf = box([-3.0, -3.0], [3.0, 3.0])
    if initial == "tube":
        S = box([-0.2, -0.2], [0.2, 0.2])
        X = (X[0], np.array([1.8]))
        U = box([-0.8], [0.8])
        return LinearMPC(A, B, Q, R, P, 9, X, U, Xf, initial="tube", S=S, solver=solver)
    return LinearMPC(A, B, Q, R, P, 9, X, U, Xf, solver=solver)


def double_integrator_6(solver: str = "daqp") -> LinearMPC:
    """Three decoupled double integrators, dt = 0.02, N = 20, box constraints."""
    dt, I3, Z3 = 0.02, np.eye(3), np.zeros((3, 3))
    A = np.block([[I3, dt * I3], [Z3, I3]])
    B = np.vstack([dt**2 / 2 * I3, dt * I3])
    Q, R = np.eye(6), 0.01 * np.eye(3)
    _, P = dlqr(A, B, Q, R)
    X = box([-2.0] * 3 + [-1.0] * 3, [2.0] * 3 + [1.0] * 3)
    U = box([-3.0] * 3, [3.0] * 3)
    return LinearMPC(A, B, Q, R, P, 20, X, U, None, solver=solver)


PROBLEMS = [
    ("2-state fixed (MSR05)", lambda s: double_integrator_2("fixed", s), [-5.0, -2.0],
     [-6.0, -3.0], [6.0, 2.0]),
    ("2-state tube", lambda s: double_integrator_2("tube", s), [-5.0, -2.0],
     [-6.0, -3.0], [6.0, 2.0]),
    ("6-state fixed (3 DI)", double_integrator_6, [-1.8, 1.5, 0.5, 0.9, -0.9, 0.0],
     [-2.0] * 3 + [-1.0] * 3, [2.0] * 3 + [1.0] * 3),
]  # fmt: skip


def states(mpc: LinearMPC, x0: np.ndarray, lo, hi, steps: int, n_rand: int, seed: int = 0):
    """Nominal closed-loop states from x0, then random feasible states."""
    rng = np.random.default_rng(seed)
    xs, x = [], np.asarray(x0, dtype=float)
    for _ in range(steps):
        sol = mpc.solve(x)
        if not sol.feasible:
            break
        xs.append(x.copy())
        x = mpc.A @ x + mpc.B @ sol.control(x)
    closed = len(xs)
    while len(xs) < closed + n_rand:
        x = rng.uniform(lo, hi)
        if mpc.solve(x).feasible:
            xs.append(x)
    mpc.qp.reset()
    return np.array(xs), closed


def _mpc_contender(name: str, mpc: LinearMPC, xs: np.ndarray) -> bb.Contender:
    m, T = mpc.m, len(xs)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times, out = np.empty(T), np.full((T, m), np.nan)
        perf, solve = time.perf_counter, mpc.solve
        mpc.qp.reset()
        for k in range(T):
            x = xs[k]
            t0 = perf()
            sol = solve(x)
            times[k] = perf() - t0
            out[k] = sol.ubar[0]
        return times, out

    return bb.Contender(name, f"{name}: LinearMPC.solve", run)


def _pqp_contender(mpc: LinearMPC, xs: np.ndarray) -> bb.Contender:
    qp, T = mpc.qp, len(xs)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times, out = np.empty(T), np.full((T, qp.n_z), np.nan)
        perf, solve = time.perf_counter, qp.solve
        qp.reset()
        for k in range(T):
            x = xs[k]
            t0 = perf()
            res = solve(x)
            times[k] = perf() - t0
            out[k] = res.z
        return times, out

    return bb.Contender("ParamQP/daqp", "ParametricQP.solve", run)


def bench(name: str, mpc: LinearMPC, mpc_osqp: LinearMPC, xs: np.ndarray, reps: int) -> dict:
    qp = mpc.qp
    nx0 = mpc.n if mpc.initial == "tube" else 0
    m = mpc.m
    fast = [
        _mpc_contender("LinearMPC/daqp", mpc, xs),
        _pqp_contender(mpc, xs),
        bb.daqp_warm(qp, xs),
        bb.daqp_solver_only(qp, xs),
    ]
    slow = [bb.daqp_cold(qp, xs), _mpc_contender("LinearMPC/osqp", mpc_osqp, xs),
            bb.osqp_warm(qp, xs)]  # fmt: skip
    stats, _, out = bb.interleave(fast, reps=reps)
    s2, _, o2 = bb.interleave([fast[0], *slow], reps=max(2, reps // 5))
    for c in slow:
        stats[c.name], out[c.name] = s2[c.name], o2[c.name]

    def first(name: str) -> np.ndarray:
        o = out[name]
        return o if o.shape[1] == m else o[:, nx0 : nx0 + m]

    ref = first("daqp_warm")
    lay = qp.layout
    row: dict[str, Any] = {
        "problem": name,
        "n_z": qp.n_z,
        "rows": qp.n_constraints,
        "solver_rows": lay["solver_rows"],
        "simple_bounds": lay["simple_bounds"],
        "stats": stats,
        "first_input_vs_daqp_warm": {
            k: bb.compare_first_inputs(ref, first(k)) for k in stats if k != "daqp_warm"
        },
    }
    row["ours/daqp_warm"] = (
        stats["LinearMPC/daqp"]["median_us"] / stats["daqp_warm"]["median_us"]
    )
    row["ours/daqp_cold"] = (
        stats["LinearMPC/daqp"]["median_us"] / stats["daqp_cold"]["median_us"]
    )
    return row


COLS = ["LinearMPC/daqp", "ParamQP/daqp", "daqp_warm", "daqp_solver_only", "daqp_cold",
        "LinearMPC/osqp", "osqp_warm"]  # fmt: skip


def run(reps: int = 20, quick: bool = False) -> dict[str, Any]:
    """Every problem; returns the JSON-able results."""
    rows = []
    load = os.getloadavg()
    for name, make, x0, lo, hi in PROBLEMS:
        mpc, mpc_osqp = make("daqp"), make("osqp")
        xs, closed = states(mpc, np.array(x0), lo, hi, steps=50, n_rand=50)
        rows.append(bench(name, mpc, mpc_osqp, xs, 3 if quick else reps))
        rows[-1]["states"] = f"{closed} closed-loop + {len(xs) - closed} random"
    return {"rows": rows, "reps": 3 if quick else reps, "load_avg_before": list(load),
            "load_avg_after": list(os.getloadavg()), "cpus": os.cpu_count()}  # fmt: skip


def markdown(res: dict[str, Any]) -> str:
    """The README table: median µs per call [IQR], ratios, first-input agreement."""
    head = ["problem", "n_z", "rows (solver: bounds + rows)", *COLS, "ours / daqp_warm",
            "ours / daqp_cold", "osqp_warm ū₀ within 1e-6"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(s: dict[str, Any]) -> str:
        return f"{s['median_us']:.1f} [{s['q25_us']:.1f}–{s['q75_us']:.1f}]"

    for r in res["rows"]:
        st = r["stats"]
        agree = r["first_input_vs_daqp_warm"]["osqp_warm"]
        lines.append(
            f"| {r['problem']} | {r['n_z']} | {r['rows']} ({r['simple_bounds']} + "
            f"{r['solver_rows']}) | " + " | ".join(cell(st[c]) for c in COLS)
            + f" | {r['ours/daqp_warm']:.2f} | {r['ours/daqp_cold']:.2f} | "
            f"{100 * agree['fraction_within']:.0f} % (worst {agree['worst']:.1e}) |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=20, help="interleaved repetitions")
    ap.add_argument("--quick", action="store_true", help="3 repetitions")
    ap.add_argument("--markdown", action="store_true", help="print the README table")
    ap.add_argument("--out", help="write the results as JSON")
    args = ap.parse_args(argv)
    res = run(args.reps, args.quick)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=1)
    print(markdown(res))
    print("states: " + "; ".join(f"{r['problem']}: {r['states']}" for r in res["rows"]))
    print(f"load average {res['load_avg_before'][0]:.1f} on {res['cpus']} CPUs")
    return 0


if __name__ == "__main__":
    sys.exit(main())
