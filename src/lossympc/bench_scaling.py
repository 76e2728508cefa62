"""``lossympc bench --scaling --out DIR``: four scaling curves, their numbers and plots.

Curves (medians over repetitions, spread = min..max of the repetitions' medians; each with
the slope of a straight-line fit of log(median) on log(x), ``np.polyfit`` of degree 1):

``step_vs_N``
    Controller step (observer + QP + buffer + bookkeeping, :func:`bench_step`'s ``ours``)
    of tube MPC on the 6-state quadrotor (3.21) (dt = 0.02 s, K = dlqr(10 I, 0.001 I),
    W = B·[-0.5, 0.5]^3, Table 3.2's boxes) for N in {5, 10, 20, 40, 80}, beside DAQP used
    the normal way (``daqp_warm``: one model set up once on the same rows and bounds,
    warm-started) on the same QP parameters, contenders interleaved
    (:mod:`lossympc.bench_baselines`). Per step, microseconds.
``sets_vs_T``
    O, E, S of ``thesis-ch2`` with certificates (gains fixed to the scenario's design) for
    sensor dropout bound T in {1, 2, 4, 8, 16} (tau and the actuator link as in the
    scenario). Seconds.
``mrpi_vs_n``
    ε-mRPI (ε = 1e-3, W = [-1, 1]^n as a polytope) of dense random coupled systems,
    ‖Φ‖₂ = 0.8 and spectral radius 0.95 (non-normal), n in {2, 4, 6, 8}. Seconds.
``campaign_vs_workers``
    thesis-ch2 campaign throughput with 1 (in process) and 2 workers (a pool forked from
    this process), in episodes per second of episode time (design and pool start excluded)
    and of the whole ``run_campaign`` call (pool start, merge and files included). With two
    points the "fit" is the line through them: slope 1 is perfect scaling.

Files written in DIR: ``scaling.json`` (everything, the contract read by
:mod:`lossympc.report.scaling`), ``scaling.csv`` (one row per curve, series and x) and one
PNG per curve, ``scaling_<curve>.png``. The machine's load average is recorded beside the
numbers; times on a loaded machine are longer and noisier.
"""

from __future__ import annotations

import csv
import io
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ._atomic_io import write_json_atomic, write_text_atomic

CURVES: tuple[str, ...] = ("step_vs_N", "sets_vs_T", "mrpi_vs_n", "campaign_vs_workers")
HORIZONS = (5, 10, 20, 40, 80)
SENSOR_T = (1, 2, 4, 8, 16)
MRPI_N = (2, 4, 6, 8)
WORKERS = (1, 2)
FORMAT = "lossympc-scaling/1"


# ------------------------------------------------------------------ statistics
def loglog_slope(x: Sequence[float], y: Sequence[float]) -> float | None:
    """Slope of the least-squares line of ``log y`` on ``log x`` (``np.polyfit``, degree 1);
    ``None`` with fewer than two finite positive points. ``y ∝ x^slope``."""
    xa, ya = np.asarray(x, float), np.asarray(y, float)
    ok = np.isfinite(xa) & np.isfinite(ya) & (xa > 0) & (ya > 0)
    if np.count_nonzero(ok) < 2:
        return None
    return float(np.polyfit(np.log(xa[ok]), np.log(ya[ok]), 1)[0])


def summarize(samples: Sequence[float]) -> dict[str, float | int]:
    """Median, quartiles, min, max and count of repeated measurements."""
    a = np.asarray(samples, float)
    q25, med, q75 = np.percentile(a, [25, 50, 75])
    return {"median": float(med), "q25": float(q25), "q75": float(q75),
            "min": float(a.min()), "max": float(a.max()), "n": int(a.size)}


def _series(x: Sequence[float], points: list[dict | None], **extra: Any) -> dict[str, Any]:
    med = [p["median"] if p else None for p in points]
    slope = loglog_slope([xi for xi, m in zip(x, med, strict=True) if m is not None],
                         [m for m in med if m is not None])
    return {"points": points, "slope": slope, **extra}


# ------------------------------------------------------------------ (a) step vs N
def _quadrotor_tube(N: int):
    """:func:`lossympc.bench.quadrotor_tube_controller` from a quarter of its start: inside
    the feasible region for every N here (the full x0 makes N = 5 and N = 10 infeasible at
    most steps, timing DAQP's infeasibility detection instead of a solve)."""
    from .bench import quadrotor_tube_controller

    x0 = np.array([0.5, 0.0, -0.375, 0.0, 0.05, 0.0])
    ctrl, A, B = quadrotor_tube_controller(N, x0)
    return ctrl, A, B, x0


def step_vs_N(reps: int, steps: int, horizons: Sequence[int] = HORIZONS,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Curve (a): per-step microseconds of ours and of warm raw DAQP against N.

    ``infeasible_steps`` counts the steps whose QP was infeasible (the controller sent
    nothing): those time DAQP's infeasibility detection, so a fair curve has none."""
    from . import bench_baselines as bb
    from .control import daqp_direct

    use_c = daqp_direct.available()
    names = ("daqp_warm", "daqp_c_warm") if use_c else ("daqp_warm",)
    ours, daqp, daqp_c, ratio, ratio_c, qp_sizes, infeasible = [], [], [], [], [], [], []
    for N in horizons:
        ctrl, A, B, x0 = _quadrotor_tube(N)
        w = (B @ np.random.default_rng(N).uniform(-0.5, 0.5, (3, steps))).T
        qp_sizes.append(int(ctrl.mpc.qp.n_z))
        ep = bb.closed_loop_episode(ctrl, A, B, x0, w)
        _, u0 = bb.replay(ctrl, ep)
        infeasible.append(int(np.isnan(u0).any(axis=1).sum()))
        res = bb.bench_step(ctrl, ep, reps=reps, baselines=names)
        ours.append(_from_bench(res["contenders"]["ours"]))
        daqp.append(_from_bench(res["contenders"]["daqp_warm"]))
        ratio.append(float(res["ratio"]["daqp_warm"]))
        extra = ""
        if use_c:
            daqp_c.append(_from_bench(res["contenders"]["daqp_c_warm"]))
            ratio_c.append(float(res["ratio"]["daqp_c_warm"]))
            extra = f"  daqp_c_warm {daqp_c[-1]['median']:7.1f} us  ratio {ratio_c[-1]:.2f}"
        log(f"step vs N: N = {N:3d}  ours {ours[-1]['median']:7.1f} us"
            f"  daqp_warm {daqp[-1]['median']:7.1f} us  ratio {ratio[-1]:.2f}{extra}")
    series = {"ours (tube MPC step)": _series(horizons, ours),
              "daqp_warm (raw DAQP, warm)": _series(horizons, daqp)}
    if use_c:
        series["daqp_c_warm (DAQP C API, warm)"] = _series(horizons, daqp_c)
    note = ("baselines: lossympc.bench_baselines, one DAQP model set up once on the same rows"
            " and bounds, warm-started, interleaved with ours on the same QP parameters;"
            " daqp_warm through daqp.Model, daqp_c_warm through DAQP's C API (the floor)")
    return {"title": "Controller step vs horizon N (6-state quadrotor, tube MPC)",
            "x_name": "N", "x_label": "horizon N", "y_label": "step time (µs)", "unit": "us",
            "x": list(horizons), "series": series, "ratio_vs_daqp_warm": ratio,
            **({"ratio_vs_daqp_c_warm": ratio_c} if use_c else {}),
            "qp_variables": qp_sizes, "infeasible_steps": infeasible,
            "steps_per_rep": steps, "note": note}


def _from_bench(st: dict[str, Any]) -> dict[str, float | int]:
    """Per-call statistics of :func:`bench_step` in this module's point form (spread: the
    repetitions' medians, min..max; quartiles over all calls)."""
    return {"median": st["median_us"], "q25": st["q25_us"], "q75": st["q75_us"],
            "min": st["rep_median_min_us"], "max": st["rep_median_max_us"], "n": st["reps"]}


# ------------------------------------------------------------------ (b) sets vs T
def sets_vs_T(reps: int, Ts: Sequence[int] = SENSOR_T,
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Curve (b): seconds for thesis-ch2's O, E, S with certificates against sensor T."""
    from .control.design import design_from_scenario, dropout_sets
    from .scenarios import load_scenario

    sc = load_scenario("thesis-ch2")
    d = design_from_scenario(sc)
    sensor_tau = sc.sensor["tau"]
    actuator = (sc.actuator["tau"], sc.actuator["T"])
    samples: dict[int, list[float]] = {T: [] for T in Ts}
    facets: dict[int, int] = {}
    for _ in range(reps):  # repetitions outside, so slow drifts of the load hit every T
        for T in Ts:
            t0 = time.perf_counter()
            s = dropout_sets(sc.A, sc.B, sc.C, d.K, d.L, sc.W, sc.V, (sensor_tau, T), actuator)
            samples[T].append(time.perf_counter() - t0)
            if not all(v.certificate.passed for v in s.values()):
                raise RuntimeError(f"sets vs T: a certificate failed at T = {T}")
            facets[T] = int(s["O"].set.n_constraints)
    pts = [summarize(samples[T]) for T in Ts]
    for T, p in zip(Ts, pts, strict=True):
        log(f"sets vs T: T = {T:2d}  {p['median']:.3f} s [{p['min']:.3f}..{p['max']:.3f}]")
    return {"title": "thesis-ch2 O, E, S with certificates vs sensor dropout bound T",
            "x_name": "T", "x_label": "sensor dropout bound T (steps)",
            "y_label": "seconds", "unit": "s", "x": list(Ts),
            "series": {f"O, E, S (tau = {sensor_tau})": _series(Ts, pts)},
            "O_facets": [facets[T] for T in Ts],
            "note": "gains fixed to the scenario's design; actuator link "
                    f"(tau, T) = {actuator}"}


# ------------------------------------------------------------------ (c) mRPI vs n
def coupled_system(n: int, kind: str, seed: int = 0) -> np.ndarray:
    """A dense random Φ (n, n): ``"norm0.8"`` scaled to ‖Φ‖₂ = 0.8, ``"rho0.95"`` to spectral
    radius 0.95 (non-normal, ‖Φ‖₂ > 1). Same generator as benchmarks/bench_sets.py."""
    M = np.random.default_rng(1000 * n + seed).standard_normal((n, n))
    if kind == "norm0.8":
        return 0.8 * M / np.linalg.norm(M, 2)
    return 0.95 * M / np.max(np.abs(np.linalg.eigvals(M)))


def mrpi_vs_n(reps: int, ns: Sequence[int] = MRPI_N,
              kinds: Sequence[str] = ("norm0.8", "rho0.95"),
              log: Callable[[str], None] = print) -> dict[str, Any]:
    """Curve (c): ε-mRPI seconds of coupled systems against the state dimension n."""
    from .sets import Polytope, mrpi

    series, methods = {}, {}
    for kind in kinds:
        samples: dict[int, list[float]] = {n: [] for n in ns}
        for _ in range(reps):
            for n in ns:
                Phi = coupled_system(n, kind)
                W = Polytope.from_box(-np.ones(n), np.ones(n))
                t0 = time.perf_counter()
                Z = mrpi(Phi, W, 1e-3)
                samples[n].append(time.perf_counter() - t0)
                if not Z.certificate.passed:
                    raise RuntimeError(f"mRPI vs n: certificate failed (n = {n}, {kind})")
                methods[f"{kind} n={n}"] = Z.info.get("method")
        pts = [summarize(samples[n]) for n in ns]
        label = "‖Φ‖₂ = 0.8" if kind == "norm0.8" else "ρ(Φ) = 0.95, non-normal"
        series[label] = _series(ns, pts)
        for n, p in zip(ns, pts, strict=True):
            log(f"mRPI vs n: {kind:8s} n = {n}  {p['median']:.3f} s"
                f" [{p['min']:.3f}..{p['max']:.3f}]")
    return {"title": "ε-mRPI (ε = 1e-3) of coupled systems vs state dimension n",
            "x_name": "n", "x_label": "states n", "y_label": "seconds", "unit": "s",
            "x": list(ns), "series": series, "methods": methods,
            "note": "W = [-1, 1]^n; n = 2 Raković 2005 on exact polygons, n >= 4 adapted"
                    " template with LP-duality certificate"}


# ------------------------------------------------------------- (d) campaign vs workers
def campaign_vs_workers(reps: int, episodes: int, workers: Sequence[int] = WORKERS,
                        log: Callable[[str], None] = print) -> dict[str, Any]:
    """Curve (d): thesis-ch2 episodes per second (episode time only) against workers."""
    from .sim.campaign import load_problem, run_campaign

    problem = load_problem("thesis-ch2")
    design = problem.design()
    rate: dict[int, list[float]] = {w: [] for w in workers}
    wall: dict[int, list[float]] = {w: [] for w in workers}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(reps):
            for w in workers:
                t0 = time.perf_counter()
                res = run_campaign(problem, design, Path(tmp, f"w{w}r{r}"), episodes, 0,
                                   workers=w, progress=False)
                wall[w].append(time.perf_counter() - t0)
                rate[w].append(episodes / res.seconds)
    pts = [summarize(rate[w]) for w in workers]
    whole = [summarize([episodes / t for t in wall[w]]) for w in workers]
    for w, p, q in zip(workers, pts, whole, strict=True):
        log(f"campaign vs workers: {w} worker(s)  {p['median']:.0f} episodes/s"
            f" [{p['min']:.0f}..{p['max']:.0f}] of episode time, {q['median']:.0f}/s"
            f" [{q['min']:.0f}..{q['max']:.0f}] of the whole run")
    return {"title": f"thesis-ch2 campaign throughput vs workers ({episodes} episodes)",
            "x_name": "workers", "x_label": "workers", "y_label": "episodes per second",
            "unit": "1/s", "x": list(workers),
            "series": {"episodes/s (episode time)": _series(workers, pts),
                       "episodes/s (whole run_campaign)": _series(workers, whole)},
            "wall_s_median": [statistics.median(wall[w]) for w in workers],
            "episodes": episodes,
            "note": "1 worker: in process; 2: a pool forked from this process (no Dask);"
                    " episode time excludes the design and the pool start, the whole run"
                    " (wall_s_median) includes the pool start and stop, the merge and the"
                    " files. With two points the slope is the line through them."}


# ------------------------------------------------------------------ output
def plot_curve(curve: dict[str, Any], path: Path) -> None:
    """Log-log plot of one curve: medians with min..max bars and the fitted lines; the
    legend gives each series' slope."""
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.2, 3.6))
    x = np.asarray(curve["x"], float)
    for (label, s), mk in zip(curve["series"].items(), "osd^", strict=False):
        ok = [i for i, p in enumerate(s["points"]) if p]
        xs = x[ok]
        med = np.array([s["points"][i]["median"] for i in ok])
        lo = np.array([s["points"][i]["min"] for i in ok])
        hi = np.array([s["points"][i]["max"] for i in ok])
        slope = s["slope"]
        lab = f"{label}: slope {slope:.2f}" if slope is not None else label
        line = ax.errorbar(xs, med, yerr=[med - lo, hi - med], fmt=mk, capsize=3, label=lab)
        if slope is not None and len(xs) >= 2:
            c = np.polyfit(np.log(xs), np.log(med), 1)
            xf = np.geomspace(xs.min(), xs.max(), 50)
            ax.plot(xf, np.exp(np.polyval(c, np.log(xf))), "--", lw=1,
                    color=line[0].get_color())
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xticks(x)
    ax.set_xticklabels([f"{v:g}" for v in x])
    ax.xaxis.set_minor_locator(matplotlib.ticker.NullLocator())
    ax.set_xlabel(curve["x_label"])
    ax.set_ylabel(curve["y_label"])
    ax.set_title(curve["title"], fontsize=8.5)
    ax.grid(True, which="major", alpha=0.3)
    ax.legend(fontsize=7.5, loc="best")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def to_csv(curves: dict[str, dict[str, Any]]) -> str:
    """One row per curve, series and x: median, quartiles, min, max, repetitions, slope."""
    buf = io.StringIO()
    wr = csv.writer(buf, lineterminator="\n")
    wr.writerow(["curve", "series", "x_name", "x", "unit", "median", "q25", "q75", "min",
                 "max", "reps", "loglog_slope"])
    for name, c in curves.items():
        for label, s in c["series"].items():
            for xv, p in zip(c["x"], s["points"], strict=True):
                if p is None:
                    continue
                wr.writerow([name, label, c["x_name"], xv, c["unit"], f"{p['median']:.6g}",
                             f"{p['q25']:.6g}", f"{p['q75']:.6g}", f"{p['min']:.6g}",
                             f"{p['max']:.6g}", p["n"],
                             "" if s["slope"] is None else f"{s['slope']:.4f}"])
    return buf.getvalue()


def run_scaling(out_dir: str | os.PathLike, *, quick: bool = False,
                curves: Sequence[str] | None = None,
                log: Callable[[str], None] = print) -> dict[str, Any]:
    """Measure the curves (all of :data:`CURVES` by default), write DIR/scaling.json,
    DIR/scaling.csv and DIR/scaling_<curve>.png; return the JSON-able result.

    ``curves``: a subset to (re-)measure; the other curves of an existing DIR/scaling.json
    are kept (each curve records its own date, load average and mode).
    ``quick`` (about a minute on an idle 2-core machine): fewer repetitions, 100 steps per
    step-time repetition and 1000 campaign episodes; the full run uses 7 repetitions
    (3 for the campaign), 300 steps and 4000 episodes.
    """
    names = list(CURVES if curves is None else curves)
    bad = [c for c in names if c not in CURVES]
    if bad:
        raise ValueError(f"unknown scaling curve {bad[0]!r}; choose from {', '.join(CURVES)}")
    out = Path(out_dir)
    reps = 3 if quick else 7
    t0 = time.perf_counter()
    runners: dict[str, Callable[[], dict[str, Any]]] = {
        "step_vs_N": lambda: step_vs_N(reps if not quick else 5, 100 if quick else 300, log=log),
        "sets_vs_T": lambda: sets_vs_T(reps, log=log),
        "mrpi_vs_n": lambda: mrpi_vs_n(reps, log=log),
        "campaign_vs_workers": lambda: campaign_vs_workers(
            2 if quick else 3, 1000 if quick else 4000, log=log),
    }
    results: dict[str, dict[str, Any]] = {}
    if curves is not None and (out / "scaling.json").is_file():
        # re-measure some curves only: keep the others (each carries its own date and load)
        old = json.loads((out / "scaling.json").read_text())
        if old.get("format") == FORMAT:
            results = {k: {"created": old.get("created"), "quick": old.get("quick"),
                           "load_average_1min": old.get("load_average_1min"), **v}
                       for k, v in old["curves"].items() if k in CURVES}
    for n in names:
        t1 = time.perf_counter()
        c = runners[n]()
        c |= {"created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
              "load_average_1min": _load(), "seconds": time.perf_counter() - t1,
              "quick": quick}
        results[n] = c
    results = {k: results[k] for k in CURVES if k in results}
    return write_scaling(out, results, quick=quick, seconds=time.perf_counter() - t0)


def _load() -> float | None:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else None


def write_scaling(out_dir: str | os.PathLike, results: dict[str, dict[str, Any]], *,
                  quick: bool, seconds: float) -> dict[str, Any]:
    """Write measured ``results`` (curve name -> curve dict as the curve functions return)
    as DIR/scaling_<curve>.png, DIR/scaling.csv and, last, DIR/scaling.json; return the
    JSON document."""
    from . import __version__

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figures = {}
    for n, c in results.items():
        plot_curve(c, out / f"scaling_{n}.png")
        figures[n] = f"scaling_{n}.png"
    doc = {"format": FORMAT, "lossympc": __version__, "quick": quick,
           "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "load_average_1min": _load(),
           "cpus": os.cpu_count(), "seconds": seconds,
           "slope_fit": "np.polyfit(log x, log median, 1)[0]",
           "curves": results, "figures": figures}
    write_text_atomic(out / "scaling.csv", to_csv(results))
    write_json_atomic(out / "scaling.json", doc)
    return doc
