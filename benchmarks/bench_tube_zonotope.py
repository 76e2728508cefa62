"""Tube MPC on the zonotope Z (issue 8): generators, design, QP setup and per-step solve times.

    .venv/bin/python benchmarks/bench_tube_zonotope.py [--steps 100] [--out FILE.json]

The coupled 4-state (two masses) and 6-state (three masses) systems of
``tests/control/test_tube_zonotope.py``, ``design_tube(z_form="zonotope")`` at several
``rel_eps`` (and the polytope Z for comparison at n = 4), then a closed loop from the test's x0 with
random vertex disturbances (DAQP, warm-started). Times are wall-clock seconds on this machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "control"))
sys.path.insert(0, str(ROOT / "tests" / "sets"))

from test_tube_zonotope import system  # noqa: E402

from lossympc.control.controllers import make_controller  # noqa: E402
from lossympc.control.design import design_tube  # noqa: E402
from lossympc.network.buffer import Source  # noqa: E402
from lossympc.sets import Polytope  # noqa: E402


def run(n: int, form: str, rel_eps: float | None, steps: int) -> dict:
    A, B, Q, R, half, X, U, x0 = system(n)
    W = Polytope.from_box(-half, half)
    t0 = time.perf_counter()
    kw = {"z_form": "zonotope", "eps": 1.0 if rel_eps else 1e-3, "rel_eps": rel_eps} if (
        form == "zonotope") else {}
    d = design_tube(A, B, W, X, U, Q, R, 15, x0=x0, **kw)
    t_design = time.perf_counter() - t0
    t0 = time.perf_counter()
    ctrl = make_controller(d, SimpleNamespace(Q=Q, R=R))
    t_setup = time.perf_counter() - t0
    rng = np.random.default_rng(0)
    ctrl.reset(x0)
    x, ts, its, infeasible = x0.copy(), [], [], 0
    for _ in range(steps):
        pkt = ctrl.step(x)
        ts.append(ctrl.solve_time)
        its.append(ctrl.iterations)
        if pkt is None:
            infeasible += 1
            break
        u = pkt.u0.copy()
        ctrl.applied(u, Source.NEW)
        x = A @ x + B @ u + rng.choice([-1.0, 1.0], size=len(half)) * half
    Z = d.tube
    gens = Z.G.shape[1] if form == "zonotope" else None
    return {
        "n": n, "form": form, "rel_eps": rel_eps, "generators": gens,
        "facets": None if gens else int(Z.A.shape[0]), "x0_feasible": d.info["x0_feasible"],
        "design_s": t_design, "setup_s": t_setup, "first_solve_s": ts[0],
        "step_median_s": float(np.median(ts[1:])), "step_max_s": float(np.max(ts[1:])),
        "iterations_max": int(max(its)), "infeasible": infeasible,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    rows = []
    for n in (4, 6):
        cases = [("zonotope", 0.04), ("zonotope", 0.02)]
        if n == 4:  # the polytope mRPI at n = 6 takes minutes (benchmarks/README.md)
            cases.insert(0, ("polytope", None))
        for form, rel in cases:
            r = run(n, form, rel, args.steps)
            rows.append(r)
            size = f"{r['generators']} gen" if r["generators"] else f"{r['facets']} facets"
            print(f"n={n} {form:8s} rel_eps={rel!s:5s} {size:12s} x0 ok={r['x0_feasible']!s:5s}"
                  f" design {r['design_s']:.2f} s, setup {r['setup_s']:.2f} s, first solve"
                  f" {r['first_solve_s'] * 1e3:.1f} ms, step median"
                  f" {r['step_median_s'] * 1e3:.2f} ms / max {r['step_max_s'] * 1e3:.1f} ms,"
                  f" max it {r['iterations_max']}, infeasible {r['infeasible']}")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
