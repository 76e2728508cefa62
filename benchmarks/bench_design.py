"""Gain search, old grid vs new search: time, chosen gains and the tightening reached.

Cases (lossympc's convention u = K x, observer A + L C):

* ``thesis-ch2``: the built-in scenario, (tau, T) = (2, 3) on both links;
* ``3-state``: an unstable position mode behind a first-order actuator lag (coupled,
  non-normal), (1, 1) on both links; and the same plant with the sensor in other units
  (gain 0.01), where the old grid's observers are all slow;
* ``cart-pole``: linearized cart-pole (4 states, outputs x and θ), (1, 2) on both links,
  W = V = ±2e-5 (the Done-when test of tests/control/test_design_coupled.py).

"old" is the grid search of lossympc before issue 8 (K = dlqr(Q, r_K R), r_K in {1e-3..1};
L = dual dlqr(A', C', I, r_L I)', r_L in {1..1e4}; uncertified sets on 24 directions in
2-D; x0 checked for every candidate), reproduced here. "new" is
:func:`lossympc.control.gain_search.search_gains` in its default mode ("L": K = dlqr(Q, R)
as given, L searched) and with ``mode="K,L"``.

    PYTHONPATH=src python benchmarks/bench_design.py --repeat 3 --out bench_design.json
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from typing import Any

import numpy as np
import scipy.linalg as sla

from lossympc.control.design import dropout_sets, ocp_feasible, tighten
from lossympc.control.gain_search import search_gains
from lossympc.models.lti import c2d_zoh, dlqr, dual_gain
from lossympc.scenarios import load_scenario
from lossympc.sets.invariant import max_positively_invariant
from lossympc.sets.polytope import Polytope
from lossympc.sets.support import LinearSum, support
from lossympc.sets.template import NoInvariantSetError, default_directions


# ------------------------------------------------------------ the old search
def old_search_gains(A, B, C, Q, R, W, V, X, U, N, sensor, actuator, *, x0=None):
    """The pre-issue-8 grid search (kept here for comparison only)."""
    n, p = A.shape[0], C.shape[0]
    F = default_directions(n, 24) if n == 2 else None
    best = None
    for rK in [1e-3, 1e-2, 1e-1, 1.0]:
        Kc = dlqr(A, B, Q, rK * R)[0]
        for rL in list(np.logspace(0, 4, 5)):
            Lc = dual_gain(A, C, np.eye(n), rL * np.eye(p))
            try:
                sets = dropout_sets(A, B, C, Kc, Lc, W, V, sensor, actuator, directions=F,
                                    rtol=1e-6, certify=False)
            except (NoInvariantSetError, ValueError):
                continue
            E, S = sets["E"].set, sets["S"].set
            score = max(float(np.max((support(E, X.A) + support(S, X.A)) / X.b)),
                        float(np.max(support(S, U.A @ Kc) / U.b)))
            feas = None
            if score < 1 and x0 is not None:
                Xb, Ub = tighten(X, E, S), tighten(U, LinearSum([(Kc, S)]))
                try:
                    Xf = max_positively_invariant(A + B @ Kc, Xb & Polytope(Ub.A @ Kc, Ub.b)).set
                    feas = ocp_feasible(A, B, N, Xb, Ub, Xf, x0, S)[0]
                except NoInvariantSetError:
                    feas = False
            key = (0 if (feas or x0 is None) and score < 1 else 1, score)
            if best is None or key < best[0]:
                best = (key, Kc, Lc, {"r_K": rK, "r_L": float(rL), "tightening": score,
                                      "x0_feasible": feas})
    if best is None:
        raise ValueError("gain search: no candidate gains give invariant sets; give K and L")
    return best[1], best[2], {"chosen": best[3], "evaluations": 20}


# ------------------------------------------------------------------- cases
def thesis_ch2() -> dict:
    sc = load_scenario("thesis-ch2")
    return dict(A=sc.A, B=sc.B, C=sc.C, Q=sc.Q, R=sc.R, W=sc.W, V=sc.V, X=sc.X, U=sc.U,
                N=sc.N, sensor=(2, 3), actuator=(2, 3), x0=sc.x0 - sc.e0)


def three_state(c: float = 1.0) -> dict:
    Ac = np.array([[0.0, 1.0, 0.0], [16.0, -0.1, 1.0], [0.0, 0.0, -5.0]])
    A, B = c2d_zoh(Ac, np.array([[0.0], [0.0], [5.0]]), 0.05)
    return dict(A=A, B=B, C=c * np.array([[1.0, 0.0, 0.0]]), Q=np.eye(3), R=np.array([[0.1]]),
                W=Polytope.from_box([-1e-4] * 3, [1e-4] * 3),
                V=Polytope.from_box([-1e-5 * c], [1e-5 * c]),
                X=Polytope.from_box([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0]),
                U=Polytope.from_box([-10.0], [10.0]), N=10, sensor=(1, 1), actuator=(1, 1),
                x0=np.array([0.1, 0.0, 0.0]))


def cart_pole() -> dict:
    M, m, ll, g = 1.0, 0.1, 0.5, 9.81
    Ac = np.array([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1],
                   [0, 0, (M + m) * g / (M * ll), 0]])
    Bc = np.array([[0.0], [1 / M], [0.0], [-1 / (M * ll)]])
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 5))]]) * 0.05)
    return dict(A=E[:4, :4], B=E[:4, 4:], C=np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]),
                Q=np.diag([10.0, 1, 10, 1]), R=np.array([[1e-3]]),
                W=Polytope.from_box([-2e-5] * 4, [2e-5] * 4),
                V=Polytope.from_box([-2e-5] * 2, [2e-5] * 2),
                X=Polytope.from_box([-1, -2, -0.4, -3], [1, 2, 0.4, 3]),
                U=Polytope.from_box([-10], [10]), N=10, sensor=(1, 2), actuator=(1, 2),
                x0=np.array([0.05, 0, 0.02, 0]))


CASES = {"thesis-ch2": thesis_ch2, "3-state": three_state,
         "3-state, sensor gain 0.01": lambda: three_state(0.01), "cart-pole": cart_pole}


def _run(fn, repeat: int) -> dict[str, Any]:
    times, out, err = [], None, None
    for _ in range(repeat):
        t0 = time.perf_counter()
        try:
            out = fn()
        except Exception as exc:  # noqa: BLE001 - a failed search is a result here
            err = f"{type(exc).__name__}: {str(exc)[:160]}"
        times.append(time.perf_counter() - t0)
        if time.perf_counter() - t0 > 60:  # one run is enough for slow cases
            break
    res: dict[str, Any] = {"median_s": statistics.median(times), "runs": len(times)}
    if err and out is None:
        res["error"] = err
    else:
        K, L, info = out
        ch = info["chosen"]
        res.update(K=np.round(K, 4).tolist(), L=np.round(L, 4).tolist(),
                   tightening=ch["tightening"], x0_feasible=ch["x0_feasible"],
                   evaluations=info["evaluations"],
                   chosen={k: ch.get(k) for k in ("r_K", "r_L", "rho") if k in ch})
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--cases", nargs="*", default=list(CASES))
    ap.add_argument("--no-old", action="store_true", help="skip the old grid (slow)")
    ap.add_argument("--workers", type=int, default=None)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    results: dict[str, Any] = {}
    for name in args.cases:
        p = CASES[name]()
        pos = [p[k] for k in ("A", "B", "C", "Q", "R", "W", "V", "X", "U", "N", "sensor",
                              "actuator")]
        row: dict[str, Any] = {}
        if not args.no_old:
            row["old"] = _run(lambda: old_search_gains(*pos, x0=p["x0"]), args.repeat)  # noqa: B023
        for mode in ("L", "K,L"):
            row[f"new {mode}"] = _run(lambda: search_gains(*pos, x0=p["x0"], mode=mode,  # noqa: B023
                                                           workers=args.workers), args.repeat)
        results[name] = row
        for k, v in row.items():
            what = v.get("error") or (f"tightening {v['tightening']:.4f}, x0 feasible"
                                      f" {v['x0_feasible']}, {v['evaluations']} candidates,"
                                      f" {v['chosen']}, K {v['K']}")
            print(f"{name:26s} {k:8s} {v['median_s']:7.2f} s  {what}", flush=True)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(results, fh, indent=1, default=float)


if __name__ == "__main__":
    sys.exit(main())
