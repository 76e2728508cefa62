"""Set-engine benchmark: mRPI of random coupled systems (n = 2..8), dropout sets of a coupled
4-state system, the zonotope-form mRPI of coupled tube loops against the polytope engine in
random directions, thesis-ch2 sets, the quadrotor mRPI (and, with --gain-search, the gain search).

Side by side in one process: our template/support-function GRPI against the plain vertex
iteration of Algorithm 1 (Minkowski sums of vertex sets and a convex hull per step) to the
same tolerance; our mRPI against pycvxset's where it is installed (skipped otherwise).
Medians (and min..max) over repeated runs.

    .venv/bin/python benchmarks/bench_sets.py [--repeat 5] [--out FILE.json] [--gain-search]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import scipy.linalg as sla
from scipy.signal import place_poles
from scipy.spatial import ConvexHull

from lossympc.control.design import dropout_sets, search_gains
from lossympc.models.lti import dlqr
from lossympc.models.quadrotor import linear_discrete
from lossympc.scenarios import load_scenario
from lossympc.sets import Polytope, max_positively_invariant, mrpi
from lossympc.sets.lp import support_lp
from lossympc.sets.support import LinearSum, support
from lossympc.sets.zonotope import Zonotope


def _median(fn, repeat: int) -> tuple[float, object]:
    t, out, _ = _timed(fn, repeat)
    return t, out


def _timed(fn, repeat: int) -> tuple[float, object, tuple[float, float]]:
    """Median seconds, last result, (min, max) seconds."""
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out, (min(times), max(times))


def coupled_system(n: int, kind: str, seed: int = 0) -> np.ndarray:
    """A dense random Φ: ``"norm0.8"`` scaled to ||Φ||_2 = 0.8, ``"rho0.95"`` to spectral
    radius 0.95 (non-normal: ||Φ||_2 > 1)."""
    M = np.random.default_rng(1000 * n + seed).standard_normal((n, n))
    if kind == "norm0.8":
        return 0.8 * M / np.linalg.norm(M, 2)
    return 0.95 * M / np.max(np.abs(np.linalg.eigvals(M)))


def _pycvxset_available() -> bool:
    """pycvxset is a comparison only, never a dependency; the package index this project
    installs from has no distribution of it, so its call is not written blind here."""
    import importlib.util

    return importlib.util.find_spec("pycvxset") is not None


def bench_mrpi(repeat: int) -> list[dict]:
    """mRPI of random coupled systems with W = [-1, 1]^n given as a polytope, eps = 1e-3."""
    rows = []
    for n in (2, 4, 6, 8):
        for kind in ("norm0.8", "rho0.95"):
            Phi = coupled_system(n, kind)
            W = Polytope.from_box(-np.ones(n), np.ones(n))
            t, Z, (lo, hi) = _timed(lambda Phi=Phi, W=W: mrpi(Phi, W, 1e-3), repeat)
            # support in 200 unseen random directions against the truncated sum F_400
            D = np.random.default_rng(7).standard_normal((200, n))
            D /= np.linalg.norm(D, axis=1, keepdims=True)
            mats = [np.linalg.matrix_power(Phi, i) for i in range(400)]
            ratio = support_lp(Z.set.A, Z.set.b, D) / support(LinearSum([(M, W) for M in mats]), D)
            row = {"n": n, "system": kind, "seconds_median": t, "seconds_min": lo,
                   "seconds_max": hi, "certified": Z.certificate.passed,
                   "eps_achieved": Z.info["eps_achieved"],
                   "eps_relative": Z.info.get("eps_relative"),
                   "facets": Z.set.n_constraints, "method": Z.info["method"],
                   "random_dir_ratio_max": float(np.max(ratio)),
                   "random_dir_ratio_median": float(np.median(ratio))}
            rows.append(row)
            print(f"mRPI n={n} {kind:8s}: {t:6.3f} s [{lo:.3f}..{hi:.3f}]  certified"
                  f" {row['certified']}  eps {row['eps_achieved']:.2e}"
                  f" (rel {row['eps_relative'] or 0:.1e})  facets {row['facets']:4d}"
                  f"  random-direction ratio max {row['random_dir_ratio_max']:.3f}"
                  f" median {row['random_dir_ratio_median']:.3f}")
    if not _pycvxset_available():
        print("pycvxset: not installed (no distribution in this package index): comparison"
              " skipped")
    return rows


def mass_chain(masses: int, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray]:
    """Unit masses in a chain, springs k = 1 and dampers c = 0.05 between neighbours, forces on
    the first and (for 3 masses) the last mass; ZOH at dt (2·masses states)."""
    n = 2 * masses
    Ac = np.zeros((n, n))
    for i in range(masses):
        Ac[2 * i, 2 * i + 1] = 1.0
    for i in range(masses - 1):
        for a, b in ((i, i + 1), (i + 1, i)):
            Ac[2 * a + 1, [2 * a, 2 * b, 2 * a + 1, 2 * b + 1]] += [-1.0, 1.0, -0.05, 0.05]
    inputs = [0] if masses == 2 else [0, masses - 1]
    Bc = np.zeros((n, len(inputs)))
    for j, i in enumerate(inputs):
        Bc[2 * i + 1, j] = 1.0
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((len(inputs), n + len(inputs)))]]) * dt)
    return E[:n, :n], E[:n, n:]


def _tail(Phi: np.ndarray, half: np.ndarray, s: int) -> float:
    """``Σ_{j>=s} ||Φ^j||_2 |half|_2`` (upper bound on the support of ``Φ^s F_∞``)."""
    p, Pp = 1, Phi.copy()
    while np.linalg.norm(Pp, 2) >= 1:
        Pp, p = Pp @ Phi, p + 1
    head = sum(np.linalg.norm(np.linalg.matrix_power(Phi, s + r), 2) for r in range(p))
    return float(head / (1 - np.linalg.norm(Pp, 2)) * np.linalg.norm(half))


def bench_mrpi_zonotope(repeat: int) -> list[dict]:
    """Issue 8, tube Z in random directions: ``mrpi(..., form="zonotope", rel_eps=0.02)``
    against the polytope engine, on the coupled tube loops (two masses, 4 states, K =
    dlqr(I, 0.01); three masses, 6 states, K = dlqr(I, 0.1 I); W = ±0.01 / ±(0.01, 0.02)) and
    random dense systems (ρ = 0.95, W = ±1). Ratio ``h_Z / (h_{F_600} + tail)`` over 2000
    random unit directions (seed 7)."""
    cases = []
    for masses, r in ((2, 0.01), (3, 0.1)):
        A, B = mass_chain(masses)
        K, _ = dlqr(A, B, np.eye(2 * masses), r * np.eye(B.shape[1]))
        half = np.tile([0.01, 0.02 if masses == 3 else 0.01], masses)
        cases.append((f"{masses} masses tube", A + B @ K, half))
    for n in (4, 6, 8):
        cases.append((f"dense rho0.95 n={n}", coupled_system(n, "rho0.95"), np.ones(n)))
    rows = []
    for name, Phi, half in cases:
        n = len(half)
        W = Polytope.from_box(-half, half)
        D = np.random.default_rng(7).standard_normal((2000, n))
        D /= np.linalg.norm(D, axis=1, keepdims=True)
        hF, P = np.zeros(len(D)), np.eye(n)
        for _ in range(600):
            hF += np.abs(D @ P) @ half
            P = Phi @ P
        upper = hF + _tail(Phi, half, 600)
        t, Z, (lo, hi) = _timed(
            lambda Phi=Phi, W=W: mrpi(Phi, W, 1.0, form="zonotope", rel_eps=0.02), repeat)
        rz = Z.set.support(D) / upper
        t_p, Zp = _median(lambda Phi=Phi, W=W: mrpi(Phi, W, 1e-3), 1)
        rp = support_lp(Zp.set.A, Zp.set.b, D) / upper
        row = {"system": name, "n": n, "seconds_median": t, "seconds_min": lo,
               "seconds_max": hi, "certified": Z.certificate.passed,
               "generators": Z.info["generators"], "s": Z.info["s"],
               "ratio_bound": Z.info["ratio_bound"], "ratio_max": float(np.max(rz)),
               "ratio_median": float(np.median(rz)), "polytope_seconds": t_p,
               "polytope_facets": Zp.set.n_constraints,
               "polytope_ratio_max": float(np.max(rp)),
               "polytope_ratio_median": float(np.median(rp))}
        rows.append(row)
        print(f"mRPI zonotope {name:20s}: {t * 1e3:7.1f} ms [{lo * 1e3:.1f}..{hi * 1e3:.1f}]"
              f"  certified {row['certified']}  {row['generators']} generators (s = {row['s']})"
              f"  ratio max {row['ratio_max']:.4f} median {row['ratio_median']:.4f}"
              f" (bound {row['ratio_bound']:.4f}) | polytope engine {t_p:.2f} s,"
              f" {row['polytope_facets']} facets, max {row['polytope_ratio_max']:.2f}"
              f" median {row['polytope_ratio_median']:.2f}")
    return rows


def cart_pole(dt: float = 0.05):
    """Linearized cart-pole (M = 1, m = 0.1, l = 0.5), outputs x and θ, ZOH at dt."""
    M, m, l, g = 1.0, 0.1, 0.5, 9.81
    Ac = np.array([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1],
                   [0, 0, (M + m) * g / (M * l), 0]])
    Bc = np.array([[0.0], [1 / M], [0.0], [-1 / (M * l)]])
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 5))]]) * dt)
    return E[:4, :4], E[:4, 4:], np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])


def bench_dropout(repeat: int) -> dict:
    """O, E, S (with certificates) and X_f of the cart-pole, (τ, T) = (1, 2) on both links."""
    A, B, C = cart_pole()
    K, _ = dlqr(A, B, np.diag([10.0, 1, 10, 1]), 1e-3 * np.eye(1))
    L = -place_poles(A.T, C.T, [0.6, 0.62, 0.64, 0.65]).gain_matrix.T
    W = Polytope.from_box(-np.full(4, 1e-3), np.full(4, 1e-3))
    V = Polytope.from_box(-np.full(2, 1e-3), np.full(2, 1e-3))
    X = Polytope.from_box(-np.array([1.0, 2, 0.3, 2]), np.array([1.0, 2, 0.3, 2]))
    U = Polytope.from_box([-10.0], [10.0])

    def run():
        sets = dropout_sets(A, B, C, K, L, W, V, (1, 2), (1, 2))
        sets["X_f"] = max_positively_invariant(A + B @ K, X & Polytope(U.A @ K, U.b))
        return sets

    t, sets, (lo, hi) = _timed(run, repeat)
    res = {"seconds_median": t, "seconds_min": lo, "seconds_max": hi,
           **{f"{k}_certified": v.certificate.passed for k, v in sets.items()},
           **{f"{k}_facets": v.set.n_constraints for k, v in sets.items()}}
    print(f"cart-pole O, E, S, X_f with certificates: {t:6.3f} s [{lo:.3f}..{hi:.3f}]"
          f"  (goal <= 5 s)  certified {[v.certificate.passed for v in sets.values()]}"
          f"  facets {[v.set.n_constraints for v in sets.values()]}")
    return res


def vertex_grpi(A1, A2, W1v, W2v, tau, T, rtol=1e-9, max_iter=5000):
    """Baseline: Algorithm 1 on explicit vertex sets (hull after every step)."""
    n = A1.shape[0]
    maps = []
    for a in range(tau, 2 * tau):
        for b in range(T + 1):
            A2b = np.linalg.matrix_power(A2, b)
            R = np.zeros((1, n))
            for i in range(a):
                R = _msum(R, W1v @ (A2b @ np.linalg.matrix_power(A1, i)).T)
            for j in range(b):
                R = _msum(R, W2v @ np.linalg.matrix_power(A2, j).T)
            maps.append((A2b @ np.linalg.matrix_power(A1, a), R))
    V = np.zeros((1, n))
    dirs = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 64, endpoint=False)),
                            np.sin(np.linspace(0, 2 * np.pi, 64, endpoint=False))])
    h_old = np.zeros(len(dirs))
    for it in range(1, max_iter + 1):
        V = np.vstack([_msum(V @ M.T, R) for M, R in maps])
        V = V[ConvexHull(V).vertices] if len(V) > n else V
        h = (dirs @ V.T).max(axis=1)
        if np.max(h - h_old) <= rtol * h.max():
            return V, it
        h_old = h
    return V, max_iter


def _msum(P, Q):
    S = (P[:, None, :] + Q[None, :, :]).reshape(-1, P.shape[1])
    return S[ConvexHull(S).vertices] if len(S) > 3 else S


def _decline_planar():
    """Context: make ``lossympc.sets.invariant`` take its general LP path (the 2-D fast path of
    sets/planar.py declines), as before the fast path existed."""
    import contextlib
    from types import SimpleNamespace

    from lossympc.sets import invariant

    @contextlib.contextmanager
    def ctx():
        old = invariant._planar
        invariant._planar = lambda: SimpleNamespace(mrpi_planar=lambda *a: None,
                                                    mpi_planar=lambda *a: None)
        try:
            yield
        finally:
            invariant._planar = old

    return ctx()


def hull_vertex_sum(Phi: np.ndarray, Wv: np.ndarray, s: int, scale: float) -> np.ndarray:
    """Baseline: ``scale · ⊕_{i<s} Φ^i W`` by plain vertex sums, ``scipy.spatial.ConvexHull``
    after each sum (no H-form, no certificate)."""
    V = Wv.copy()
    Pk = Phi.copy()
    for _ in range(1, s):
        S = (V[:, None, :] + (Wv @ Pk.T)[None, :, :]).reshape(-1, 2)
        V = S[ConvexHull(S).vertices]
        Pk = Phi @ Pk
    return scale * V


def bench_planar(repeat: int) -> list[dict]:
    """2-D fast path (sets/planar.py) vs the LP path vs plain ConvexHull vertex sums,
    interleaved (A, B, C, A, B, C, ...), medians [min..max]; sets compared in 720 directions."""
    rows = []
    D = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 720, endpoint=False)),
                         np.sin(np.linspace(0, 2 * np.pi, 720, endpoint=False))])
    sc = load_scenario("thesis-ch2")
    Kc = np.array([[-5.0384, -5.1376]])
    cases = [(f"mRPI 2-D {kind}", coupled_system(2, kind)) for kind in ("norm0.8", "rho0.95")]
    for name, Phi in cases:
        W = Polytope.from_box(-np.ones(2), np.ones(2))
        fast = mrpi(Phi, W, 1e-3)
        with _decline_planar():
            slow = mrpi(Phi, W, 1e-3)
        s, scale = fast.info["s"], 1 / (1 - fast.info["alpha"])
        Wv = W.vertices
        times: dict[str, list[float]] = {"fast": [], "lp": [], "hull": []}
        for _ in range(repeat):
            for key in times:
                t0 = time.perf_counter()
                if key == "fast":
                    mrpi(Phi, W, 1e-3)
                elif key == "lp":
                    with _decline_planar():
                        mrpi(Phi, W, 1e-3)
                else:
                    Vh = hull_vertex_sum(Phi, Wv, s, scale)
                times[key].append(time.perf_counter() - t0)
        hf = fast.set.support(D)
        rows.append(_planar_row(name, times, hf, support_lp(slow.set.A, slow.set.b, D),
                                (D @ Vh.T).max(axis=1), fast, slow))
    # X_f of thesis-ch2 (maximal positively invariant set): fast vs LP (no hull baseline)
    Phi = sc.A + sc.B @ Kc
    X = sc.X & Polytope(sc.U.A @ Kc, sc.U.b)
    times = {"fast": [], "lp": []}
    for _ in range(repeat):
        for key in times:
            t0 = time.perf_counter()
            if key == "fast":
                fast = max_positively_invariant(Phi, X)
            else:
                with _decline_planar():
                    slow = max_positively_invariant(Phi, X)
            times[key].append(time.perf_counter() - t0)
    rows.append(_planar_row("X_f thesis-ch2 (MPI)", times, fast.set.support(D),
                            support_lp(slow.set.A, slow.set.b, D), None, fast, slow))
    return rows


def _planar_row(name, times, hf, hs, hh, fast, slow) -> dict:
    med = {k: statistics.median(v) for k, v in times.items()}
    row = {"case": name, **{f"{k}_s_median": v for k, v in med.items()},
           **{f"{k}_s_min": min(v) for k, v in times.items()},
           **{f"{k}_s_max": max(v) for k, v in times.items()},
           "lp_over_fast": med["lp"] / med["fast"],
           "max_rel_support_diff_fast_vs_lp": float(np.max(np.abs(hf - hs)) / np.max(hs)),
           "fast_certified": fast.certificate.passed, "lp_certified": slow.certificate.passed,
           "fast_cert_margin": fast.certificate.margin, "lp_cert_margin": slow.certificate.margin,
           "fast_facets": fast.set.n_constraints, "lp_facets": slow.set.n_constraints}
    if hh is not None:
        row["fast_over_hull"] = med["fast"] / med["hull"]
        row["max_rel_support_diff_fast_vs_hull"] = float(np.max(np.abs(hf - hh)) / np.max(hh))
    spread = "  ".join(f"{k} {med[k] * 1e3:.2f} ms [{min(v) * 1e3:.2f}..{max(v) * 1e3:.2f}]"
                       for k, v in times.items())
    print(f"{name:22s}: {spread}  lp/fast {row['lp_over_fast']:.1f}x"
          + (f"  fast/hull {row['fast_over_hull']:.2f}x" if hh is not None else "")
          + f"  |h_fast - h_lp| <= {row['max_rel_support_diff_fast_vs_lp']:.1e} (rel.)"
          f"  certified {row['fast_certified']}/{row['lp_certified']}")
    return row


def compare_template_vertex(O_template: Polytope, Vb: np.ndarray) -> dict:
    """What the "vertex iteration vs template" speed-up compares: the template O (outer bound
    in its template normals, inflated for the certificate) against the vertex-iteration
    polygon, by support functions in 3600 directions."""
    t = np.linspace(0, 2 * np.pi, 3600, endpoint=False)
    D = np.column_stack([np.cos(t), np.sin(t)])
    ratio = O_template.support(D) / (D @ Vb.T).max(axis=1)
    return {"template_over_vertex_max": float(ratio.max()),
            "template_over_vertex_min": float(ratio.min()),
            "template_over_vertex_median": float(np.median(ratio)),
            "template_facets": O_template.n_constraints}


def _template_vs_vertex(repeat: int, K=None, L=None) -> dict:
    """thesis-ch2's GRPI O alone: template engine (with and without its certificate) against
    Algorithm 1 by plain vertex iteration, interleaved; and how the two sets differ."""
    sc = load_scenario("thesis-ch2")
    A, B, C, W, V = sc.A, sc.B, sc.C, sc.W, sc.V
    sensor = (sc.sensor["tau"], sc.sensor["T"])
    if K is None:
        K, L, _ = search_gains(A, B, C, sc.Q, sc.R, W, V, sc.X, sc.U, sc.N, sensor,
                               (sc.actuator["tau"], sc.actuator["T"]), x0=sc.x0 - sc.e0)
    from lossympc.sets import grpi
    from lossympc.sets.template import default_directions, merge_directions

    A1 = A + L @ C
    W1 = LinearSum([(np.eye(2), W), (L, V)])
    W1v = W1.vertices
    F = merge_directions(default_directions(2), np.vstack([K, np.eye(2)]))  # as dropout_sets
    runs = {
        "template_O_certified": lambda: grpi(A1, A, W1, W, *sensor, directions=F),
        "template_O_uncertified": lambda: grpi(A1, A, W1, W, *sensor, directions=F,
                                               certify=False),
        "vertex": lambda: vertex_grpi(A1, A, W1v, W.vertices, *sensor),
    }
    times: dict[str, list[float]] = {k: [] for k in runs}
    out: dict = {}
    for _ in range(repeat):
        for k, fn in runs.items():
            t0 = time.perf_counter()
            out[k] = fn()
            times[k].append(time.perf_counter() - t0)
    O, (Vb, it_b) = out["template_O_certified"], out["vertex"]
    res = {f"{k}_s": statistics.median(v) for k, v in times.items()}
    res |= {f"{k}_s_min": min(v) for k, v in times.items()}
    res |= {f"{k}_s_max": max(v) for k, v in times.items()}
    res |= compare_template_vertex(O.set, Vb)
    res |= {"template_iterations": O.certificate.iterations,
            "template_uncertified_iterations": out["template_O_uncertified"]
            .certificate.iterations,
            "vertex_iterations": it_b, "vertex_vertices": len(Vb), "repeat": repeat,
            "speedup_certified": res["vertex_s"] / res["template_O_certified_s"],
            "speedup_uncertified": res["vertex_s"] / res["template_O_uncertified_s"]}
    print(f"GRPI O of thesis-ch2: vertex iteration {res['vertex_s']:.3f} s ({it_b} it,"
          f" {len(Vb)} vertices); template {res['template_O_certified_s']:.3f} s certified /"
          f" {res['template_O_uncertified_s']:.3f} s not ({O.certificate.iterations} /"
          f" {res['template_uncertified_iterations']} it, {O.set.n_constraints} facets):"
          f" {res['speedup_certified']:.0f}x / {res['speedup_uncertified']:.0f}x;"
          f" h_template / h_vertex in [{res['template_over_vertex_min']:.4f},"
          f" {res['template_over_vertex_max']:.4f}] (median"
          f" {res['template_over_vertex_median']:.4f}) over 3600 directions")
    return res


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--out", default=None)
    ap.add_argument("--gain-search", action="store_true", help="also time the gain search")
    ap.add_argument("--planar-only", action="store_true",
                    help="only the 2-D fast path comparison (and the template/vertex O)")
    args = ap.parse_args()
    planar = bench_planar(args.repeat)
    if args.planar_only:
        res = {"planar": planar, "template_vs_vertex": _template_vs_vertex(args.repeat),
               "repeat": args.repeat}
        if args.out:
            with open(args.out, "w") as fh:
                json.dump(res, fh, indent=2)
        return
    res: dict = {"planar": planar, "mrpi": bench_mrpi(args.repeat),
                 "mrpi_zonotope": bench_mrpi_zonotope(args.repeat),
                 "dropout_cart_pole": bench_dropout(args.repeat)}
    sc = load_scenario("thesis-ch2")
    A, B, C = sc.A, sc.B, sc.C
    W, V = sc.W, sc.V
    sensor = (sc.sensor["tau"], sc.sensor["T"])
    actuator = (sc.actuator["tau"], sc.actuator["T"])
    search = lambda: search_gains(A, B, C, sc.Q, sc.R, W, V, sc.X, sc.U, sc.N,  # noqa: E731
                                  sensor, actuator, x0=sc.x0 - sc.e0)
    if args.gain_search:
        t_search, (K, L, info) = _median(search, max(1, args.repeat // 2))
    else:
        t_search, (K, L, info) = float("nan"), search()
    t_sets, sets = _median(
        lambda: dropout_sets(A, B, C, K, L, W, V, sensor, actuator, certify=False), args.repeat)
    t_cert, sets_c = _median(
        lambda: dropout_sets(A, B, C, K, L, W, V, sensor, actuator, certify=True), args.repeat)
    tv = _template_vs_vertex(max(1, args.repeat // 2), K, L)
    res["template_vs_vertex"] = tv
    t_vert, it_b, nv = tv["vertex_s"], tv["vertex_iterations"], tv["vertex_vertices"]
    # quadrotor 6-state loop (3.21), dt = 0.02, K = dlqr(Q = 10 I, R = 0.001 I)
    Aq, Bq = linear_discrete(0.02)
    Kq, _ = dlqr(Aq, Bq, 10 * np.eye(6), 0.001 * np.eye(3))
    Wq = LinearSum([(Bq, Zonotope.from_box([-0.5] * 3, [0.5] * 3))])
    t_quad, Zq = _median(lambda: mrpi(Aq + Bq @ Kq, Wq, 1e-3), args.repeat)
    res |= {
        "thesis_ch2_sets_s": t_sets,
        "thesis_ch2_sets_with_lp_certificates_s": t_cert,
        "gain_search_s": t_search,
        "gain_search_evaluations": info["evaluations"],
        "grpi_vertex_baseline_s": t_vert,
        "grpi_vertex_baseline_iterations": it_b,
        "grpi_vertex_baseline_vertices": nv,
        "grpi_template_iterations": sets["O"].certificate.iterations,
        "quadrotor_mrpi_s": t_quad,
        "quadrotor_mrpi_eps_achieved": Zq.info["eps_achieved"],
        "quadrotor_mrpi_certified": Zq.certificate.passed,
        "repeat": args.repeat,
    }
    print(f"thesis-ch2 O, E, S (template, no certificate) : {t_sets:8.3f} s  (goal <= 0.5 s)")
    print(f"thesis-ch2 O, E, S with LP certificates       : {t_cert:8.3f} s")
    print(f"Algorithm 1 by vertex iteration (baseline, O) : {t_vert:8.3f} s"
          f"  ({it_b} it, {nv} vertices)")
    if args.gain_search:
        print(f"gain search ({info['evaluations']} candidates)               : {t_search:8.3f} s"
              "  (goal <= 10 s)")
    print(f"quadrotor 6-state mRPI (eps {Zq.info['eps_achieved']:.1e})          :"
          f" {t_quad:8.3f} s  (goal <= 1 s)")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
