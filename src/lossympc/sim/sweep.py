"""Parameter sweeps: one campaign per point of a grid product, one tidy table, plots.

``lossympc sweep SCENARIO --grid network.actuator.T=1,2,3 --grid network.sensor.p=0.2,0.5
--episodes N --out DIR`` runs the product of the grids (the first ``--grid`` varies
slowest). Each value is parsed as a TOML value, as ``--set`` parses it (``1`` is an int,
``0.5`` a float, ``[1.0, 2.0]`` an array, ``tube`` a bare string); values are separated by
commas outside brackets, braces and quotes.

Output in ``DIR``:

- ``points/point-0000/`` ...: each point's campaign (:mod:`lossympc.sim.campaign`);
- ``sweep.parquet``: one row per point (see :func:`point_metrics` for the columns): the
  swept keys, ``point``, ``status`` (``"ok"``, ``"no design"`` or ``"x0 infeasible"``),
  ``design_exists``, ``reason`` (the one-line error where the point did not run) and the
  aggregated metrics (NaN where the point did not run);
- ``sweep_<metric>.png``: each metric against each swept key, one line per combination of
  the other keys' values; a point that did not run is a red ``x`` at the bottom of the axes
  with the annotation "no design" (or "x0 infeasible");
- ``sweep.json``: the sweep's manifest (a sweep id, scenario, grids, N, seed, the SHA-256 of
  every input file), written before any point runs, for ``--resume``;
- ``sweep.lock`` while the sweep runs: the folder is owned by one sweep (a second one is
  refused naming the holder's PID; see :mod:`lossympc._lock`).

``--resume`` needs a readable ``sweep.json`` (absent or unreadable: refused, nothing deleted),
the same arguments and unchanged input files; each point's campaign then resumes (and
verifies its chunks) if it had started, else starts.

A point whose design does not exist (DesignError, NoInvariantSetError) or whose first OCP is
infeasible is a recorded row, not an exception. A grid value that makes the scenario
invalid is a user error: every point's scenario is validated before anything runs.

Designs are cached within a sweep: two points share a design when everything the design
reads is equal (the scenario without ``simulation.steps``, ``seed``, ``disturbance``,
``noise`` and with each channel table replaced by its model name and design ``(tau, T)``), e.g. the
points of a sweep over a drop probability share the design.

Where the points run: with ``--scheduler`` on one Dask client for the whole sweep; on this
machine (``--workers W >= 2``, or by default from 1000 episodes in all on a machine with
several cores) each point's campaign runs on this process and its own pool of ``W - 1``
worker processes forked once that point's design is built (:mod:`lossympc.sim.campaign`:
forking costs milliseconds, and the children inherit the point's design instead of
receiving it pickled); quadrotor
sweeps, whose flights run on Dask only, keep one private LocalCluster for the whole sweep.
"""

from __future__ import annotations

import contextlib
import itertools
import json
import math
import os
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lossympc._atomic_io import (
    atomic_path,
    check_output_dir,
    check_output_file,
    ensure_dir,
    make_dirs,
    read_regular_file,
    remove_created,
    write_json_atomic,
)
from lossympc._lock import folder_lock
from lossympc.errors import LossyMPCError
from lossympc.sim.campaign import (
    MANIFEST_FILE,
    CampaignError,
    Problem,
    _cpus,
    _normal,
    _open,
    _plan,
    check_inputs,
    input_hashes,
    load_problem,
    run_campaign,
)

__all__ = [
    "PLOT_METRICS",
    "SWEEP_FILE",
    "SweepError",
    "Point",
    "parse_grid",
    "plot_sweep",
    "point_metrics",
    "run_sweep",
    "sweep_figure",
]

SWEEP_FILE = "sweep.parquet"
_MANIFEST = "sweep.json"
LOCK_FILE = "sweep.lock"
_FORMAT = "lossympc-sweep"
#: Metrics plotted by default (those present and not all-NaN).
PLOT_METRICS = (
    "violation_fraction",
    "infeasible_fraction",
    "mean_cost",
    "mean_final_distance",
    "mean_tracking_error",
    "diverged_fraction",
    "mean_first_infeasible_time",
    "sensor_drop_rate",
    "actuator_drop_rate",
    "bound_broken_fraction",
)
_TOL = 1e-6
_COUNTS = ("episodes", "infeasible_steps", "bound_broken_and_violation", "violation_within_bounds")


class SweepError(LossyMPCError, ValueError):
    """A sweep that cannot run (bad --grid, mismatched resume): message says what to fix."""


# --------------------------------------------------------------------------- grids


def _split_values(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
            cur.append(ch)
        elif ch in "[{":
            depth += 1
            cur.append(ch)
        elif ch in "]}":
            depth -= 1
            cur.append(ch)
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
        else:
            cur.append(ch)
    out.append("".join(cur).strip())
    return out


def parse_grid(texts: Sequence[str]) -> list[tuple[str, list[tuple[str, Any]]]]:
    """``["key=v1,v2", ...]`` -> ``[(key, [(text, value), ...]), ...]``.

    Values are parsed like ``--set`` (:func:`~lossympc.scenarios.parse_override`); ``text``
    is the value as written (passed on as ``key=text``).
    """
    from lossympc.scenarios import parse_override

    grids: list[tuple[str, list[tuple[str, Any]]]] = []
    seen: set[str] = set()
    if not texts:
        raise SweepError("give at least one --grid KEY=V1,V2,...")
    for text in texts:
        key, sep, values = text.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise SweepError(
                f"--grid '{text}': expected KEY=V1,V2,... e.g. network.sensor.T=1,2,3"
            )
        if key in seen:
            raise SweepError(f"--grid '{text}': key {key} is swept twice; merge the values")
        seen.add(key)
        pieces = _split_values(values)
        if any(not p for p in pieces):
            raise SweepError(f"--grid '{text}': empty value (two commas, or a trailing comma)")
        parsed = [(p, parse_override(f"{key}={p}")[1]) for p in pieces]
        grids.append((key, parsed))
    return grids


@dataclass(frozen=True)
class Point:
    """One grid point: its index, its values by key (parsed), its ``--set`` overrides."""

    index: int
    values: dict[str, Any]
    overrides: tuple[str, ...]


def _points(grids: Sequence[tuple[str, list[tuple[str, Any]]]]) -> list[Point]:
    keys = [k for k, _ in grids]
    out = []
    for i, combo in enumerate(itertools.product(*(vals for _, vals in grids))):
        values = {k: v for k, (_, v) in zip(keys, combo, strict=True)}
        overrides = tuple(f"{k}={t}" for k, (t, _) in zip(keys, combo, strict=True))
        out.append(Point(i, values, overrides))
    return out


# --------------------------------------------------------------------------- metrics


def _mean(series: Any) -> float:
    values = np.asarray(series.astype("float64").to_numpy(na_value=np.nan), float)
    return float(np.nanmean(values)) if np.isfinite(values).any() else math.nan


def point_metrics(summary: Any, risk: Mapping[str, Any], tol: float = _TOL) -> dict[str, Any]:
    """Aggregated metrics of one campaign (its summary table and risk report).

    ``episodes``; ``violation_fraction`` (episodes with a state or input constraint broken,
    excess > ``tol``), ``state_violation_fraction``, ``input_violation_fraction``;
    ``infeasible_steps`` (total), ``infeasible_fraction`` (episodes with one);
    ``error_outside_E_fraction``, ``dev_outside_S_fraction`` (NaN where not defined);
    ``mean_cost``, ``mean_final_distance``, ``mean_<col>`` of any ``tracking_error`` column;
    ``converged_fraction``; ``sensor_drop_rate``, ``actuator_drop_rate`` (means);
    ``sensor_bound_broken_fraction``, ``actuator_bound_broken_fraction``,
    ``bound_broken_fraction`` (either channel; NaN without design bounds),
    ``bound_broken_and_violation`` (episodes breaking a bound and a constraint),
    ``violation_within_bounds`` (constraint broken although the bounds held).
    """
    s = summary
    state = np.asarray(s["max_state_excess"], float) > tol
    inp = np.asarray(s["max_input_excess"], float) > tol
    infeasible = np.asarray(s["infeasible_steps"], np.int64)
    out: dict[str, Any] = {
        "episodes": len(s),
        "violation_fraction": float((state | inp).mean()),
        "state_violation_fraction": float(state.mean()),
        "input_violation_fraction": float(inp.mean()),
        "infeasible_steps": int(infeasible.sum()),
        "infeasible_fraction": float((infeasible > 0).mean()),
    }
    for col in ("error_outside_E", "dev_outside_S"):
        v = s[col].astype("float64").to_numpy(na_value=np.nan)
        out[f"{col}_fraction"] = float((v > 0).mean()) if np.isfinite(v).all() else math.nan
    out["mean_cost"] = _mean(s["cost"])
    out["mean_final_distance"] = _mean(s["final_distance"])
    for col in s.columns:
        if "tracking_error" in col:
            out[f"mean_{col}"] = _mean(s[col])
    out["converged_fraction"] = _mean(s["converged"])
    out["sensor_drop_rate"] = _mean(s["sensor_drop_rate"])
    out["actuator_drop_rate"] = _mean(s["actuator_drop_rate"])
    ch = risk["channels"]
    for name in ("sensor", "actuator"):
        f = ch[name]["fraction_breaking_bounds"]
        out[f"{name}_bound_broken_fraction"] = math.nan if f is None else float(f)
    f = risk["fraction_breaking_any_bound"]
    out["bound_broken_fraction"] = math.nan if f is None else float(f)
    within = risk["constraint_broken_within_bounds"]
    if within is None:
        out["bound_broken_and_violation"] = out["violation_within_bounds"] = math.nan
    else:  # every broken constraint is either within the bounds or with a bound broken
        out["bound_broken_and_violation"] = int(risk["episodes_breaking_constraint"] - within)
        out["violation_within_bounds"] = int(within)
    return out


# --------------------------------------------------------------------------- plots


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def _label(v: Any) -> str:
    return json.dumps(v) if not isinstance(v, str) else v


#: what a reader sees instead of a metric's column name (a missing one: the name, spaced)
METRIC_LABELS = {
    "violation_fraction": "fraction of episodes with a violation",
    "infeasible_fraction": "fraction of steps with an infeasible solve",
    "mean_cost": "mean closed-loop cost",
    "mean_final_distance": "mean final distance to the origin",
    "mean_tracking_error": "mean tracking error",
    "diverged_fraction": "fraction of episodes that diverged",
    "mean_first_infeasible_time": "mean time of the first infeasible solve",
    "sensor_drop_rate": "sensor-to-controller drop rate",
    "actuator_drop_rate": "controller-to-actuator drop rate",
    "bound_broken_fraction": "fraction of episodes breaking a dropout bound",
}
_CHANNELS = {"sensor": "sensor", "actuator": "actuator"}
_FIELDS = {"tau": "τ", "T": "T", "p": "p", "q": "q"}


def metric_label(metric: str) -> str:
    """Human label of a sweep metric (``violation_fraction`` -> "fraction of episodes with
    a violation")."""
    return METRIC_LABELS.get(metric, metric.replace("_", " "))


def key_label(key: str, value: Any = None) -> str:
    """Human label of a sweep key, with ``value`` when given (``network.actuator.T``, 1 ->
    "actuator T = 1"; an unknown key keeps its dotted name)."""
    parts = key.split(".")
    if len(parts) == 3 and parts[0] == "network" and parts[1] in _CHANNELS:
        name = f"{_CHANNELS[parts[1]]} {_FIELDS.get(parts[2], parts[2])}"
    else:
        name = key
    return name if value is None else f"{name} = {_label(value)}"


def _is_fraction(metric: str) -> bool:
    return metric.endswith("_fraction") or metric.endswith("_rate")


def sweep_figure(table: Any, metric: str, keys: Sequence[str]) -> Any:
    """A matplotlib Figure: ``metric`` against each key in ``keys`` (one axes per key), one
    line per combination of the other keys' values; points that did not run are red
    ``x`` markers (label ``"no design"`` / ``"x0 infeasible"``) at the bottom of the axes."""
    from itertools import cycle

    from matplotlib.figure import Figure
    from matplotlib.transforms import blended_transform_factory

    fig = Figure(figsize=(5.5 * len(keys), 4.2), layout="constrained")
    axes = fig.subplots(1, len(keys), squeeze=False)[0]
    for ax, key in zip(axes, keys, strict=True):
        # lines that coincide stay distinguishable: each its own marker and dash pattern
        styles = cycle(zip("osD^vP*X", ("-", "--", ":", "-."), strict=False))
        others = [k for k in keys if k != key]
        xs_all = list(dict.fromkeys(table[key].tolist()))
        numeric = all(_is_number(v) for v in xs_all)
        pos = {v: (float(v) if numeric else i) for i, v in enumerate(xs_all)}
        groups = table.groupby(others, sort=False, dropna=False) if others else [((), table)]
        for name, group in groups:
            name = name if isinstance(name, tuple) else (name,)
            label = ", ".join(key_label(k, v) for k, v in zip(others, name, strict=True))
            ok = group[group["status"] == "ok"]
            if ok.empty:
                continue
            x = [pos[v] for v in ok[key]]
            y = ok[metric].astype(float).to_numpy()
            order = np.argsort(x)
            marker, ls = next(styles)
            ax.plot(np.asarray(x)[order], y[order], marker=marker, linestyle=ls,
                    markerfacecolor="none", markersize=7, label=label or None)
        failed = table[table["status"] != "ok"]
        trans = blended_transform_factory(ax.transData, ax.transAxes)
        marks: dict[Any, list[str]] = {}
        for _, row in failed.iterrows():
            reasons = marks.setdefault(pos[row[key]], [])
            if row["status"] not in reasons:
                reasons.append(str(row["status"]))
        legend = " / ".join(dict.fromkeys(r for rs in marks.values() for r in rs))
        for i, (x, reasons) in enumerate(marks.items()):
            ax.plot(
                [x], [0.0], "x", color="red", markersize=11, markeredgewidth=2.5,
                transform=trans, clip_on=False, label=legend if i == 0 else None,
                gid="no-design",
            )
            ax.annotate(
                " / ".join(reasons), (x, 0.0), xycoords=trans, xytext=(0, 9),
                textcoords="offset points", ha="center", va="bottom", rotation=90,
                color="red", fontsize=7,
            )
        if not numeric or len(pos) <= 12:
            ax.set_xticks(list(pos.values()), [_label(v) for v in pos])
        ax.margins(x=0.08)
        if _is_fraction(metric):  # a fraction lives in [0, 1]; room below for the red ×
            ax.set_ylim(-0.08, 1.03)
        ax.set_xlabel(key_label(key))
        ax.set_ylabel(metric_label(metric))
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=7)
    fig.suptitle(f"{metric_label(metric)} over the sweep")
    return fig


def plot_sweep(
    table: Any, keys: Sequence[str], out_dir: str | os.PathLike, metrics: Sequence[str] = ()
) -> dict[str, Path]:
    """Write ``sweep_<metric>.png`` for each metric (default: :data:`PLOT_METRICS` present in
    ``table``; all-NaN metrics too when no point ran, showing the markers only)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    folder = Path(out_dir)
    any_ran = bool((table["status"] == "ok").any())
    if not any_ran and not metrics:  # only markers to draw: one plot shows where and why
        table = table.copy()
        if "violation_fraction" not in table.columns:
            table["violation_fraction"] = math.nan
        metrics = ["violation_fraction"]
    if not metrics:
        metrics = [
            m for m in PLOT_METRICS
            if m in table.columns and (not any_ran or table[m].astype(float).notna().any())
        ]
    written = {}
    for metric in metrics:
        fig = sweep_figure(table, metric, keys)
        FigureCanvasAgg(fig)
        path = folder / f"sweep_{metric}.png"
        with atomic_path(path) as tmp, tmp.open("wb") as fh:
            fig.savefig(fh, format="png", dpi=100)
        written[metric] = path
    return written


# --------------------------------------------------------------------------- the sweep


def _design_key(problem: Problem) -> str:
    """What the design reads: the scenario without the simulation-only keys, each channel as
    its model and design bounds (see the module docstring)."""
    raw = _normal(problem.raw)
    sim = {k: v for k, v in raw.get("simulation", {}).items()
           if k not in ("steps", "seed", "disturbance", "noise")}
    net = {
        name: [str(getattr(problem.scenario, name).get("model")), problem.bounds.get(name)]
        for name in ("sensor", "actuator")
    }
    rest = {k: v for k, v in raw.items() if k not in ("simulation", "network", "name",
                                                       "description")}
    return json.dumps({"rest": rest, "simulation": sim, "network": _normal(net)},
                      sort_keys=True)


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip() or type(exc).__name__
    return "; ".join(line.strip() for line in text.splitlines() if line.strip())


def _point_workers(workers: int | None, scheduler: str | None, episodes: int) -> int:
    """Worker processes of each point's campaign when the sweep runs on this machine,
    planned as a campaign of ``episodes`` (all points') episodes would be: 1 (in this
    process) or the local pool's size."""
    if _plan(workers, scheduler, None, episodes) != "local":
        return 1
    return workers if workers is not None else _cpus()


@contextlib.contextmanager
def _client(
    workers: int | None,
    scheduler: str | None,
    episodes: int,
    tls: Mapping[str, str] | None,
    local_dask: bool = False,
) -> Iterator[Any]:
    """The sweep's Dask client: connected to ``scheduler`` for the whole sweep; on this
    machine None (each point's campaign forks its own pool: :func:`_point_workers`), except
    with ``local_dask`` (quadrotor flights, which run on Dask only): one LocalCluster for the
    whole sweep, planned as a campaign of ``episodes`` episodes would be."""
    plan = _plan(workers, scheduler, None, episodes)
    if plan == "local" and not local_dask:
        yield None
        return
    with contextlib.ExitStack() as stack:
        client, _ = _open(stack, plan, workers, scheduler, None, tls)
        yield client


def run_sweep(
    scenario: str | os.PathLike,
    grids: Sequence[str],
    episodes: int | None,
    out_dir: str | os.PathLike,
    *,
    overrides: Sequence[str] = (),
    seed: int | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    chunk: int | None = None,
    resume: bool = False,
    progress: bool | None = None,
    plot: bool = True,
    log: Any = None,
    force: bool = False,
    tls: Mapping[str, str] | None = None,
) -> Any:
    """Run the sweep (see the module docstring); return the ``sweep.parquet`` table.

    ``overrides`` (``--set``) apply to every point before the grid values. ``log(text)`` is
    called with one line per point (and notes). ``force`` accepts an ``out_dir`` that is a
    symbolic link to a folder; ``tls`` as in :func:`~lossympc.sim.campaign.run_campaign`.
    Raises :class:`SweepError` / ScenarioError for user errors (bad grid, invalid scenario at
    a point, resume mismatch, folder in use).
    """
    folder = Path(out_dir)
    check_output_dir(folder, "--out", follow_symlink=force)
    if force and folder.is_symlink():  # --force: write into the folder the link points to
        folder = Path(os.path.realpath(folder))
    for name in (_MANIFEST, SWEEP_FILE):
        check_output_file(folder / name, "--out: file")
    if resume and not folder.is_dir():
        raise SweepError(
            f"--resume: {folder} does not exist, so there is no sweep to resume; run without "
            "--resume to start one"
        )
    created = make_dirs(folder, "--out", follow_symlink=force)  # --out and absent parents
    ensure_dir(folder, "--out")
    try:
        with folder_lock(folder, LOCK_FILE, "sweep"):
            return _run_sweep(
                scenario, grids, episodes, folder, overrides=overrides, seed=seed,
                workers=workers, scheduler=scheduler, chunk=chunk, resume=resume,
                progress=progress, plot=plot, log=log, tls=tls,
            )
    finally:
        remove_created(created)  # where still empty: a refused sweep leaves nothing behind


def _run_sweep(
    scenario: str | os.PathLike,
    grids: Sequence[str],
    episodes: int | None,
    folder: Path,
    *,
    overrides: Sequence[str],
    seed: int | None,
    workers: int | None,
    scheduler: str | None,
    chunk: int | None,
    resume: bool,
    progress: bool | None,
    plot: bool,
    log: Any,
    tls: Mapping[str, str] | None,
) -> Any:
    """:func:`run_sweep` once the folder is locked."""
    import pandas as pd

    from lossympc.scenarios import load_scenario, load_scenario_data
    from lossympc.scenarios.quadrotor import is_quadrotor
    from lossympc.sim.linear import EpisodeRunner, SimulationError, check_initial_feasibility

    mpath = folder / _MANIFEST
    old = _read_sweep_manifest(mpath)
    if resume and old is None:
        raise SweepError(
            f"--resume: {folder} holds no sweep manifest ({_MANIFEST}), so there is nothing to "
            "resume; nothing was deleted. Run without --resume (in another --out) to start one"
        )
    if resume and (old.get("version") != 2 or not isinstance(old.get("sweep_id"), str)):
        raise SweepError(
            f"--resume: {mpath} was written by another lossympc version (format version "
            f"{old.get('version')}); finish it with that version or pick another --out"
        )
    if episodes is None:
        episodes = int(old["episodes"]) if resume and old is not None else 1
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise SweepError(f"--episodes must be an integer >= 1; got {episodes!r}")
    from lossympc.limits import check, limits_of

    lim = limits_of(scenario, overrides)
    check(lim, "episodes", "--episodes", episodes)
    # counted before the values are parsed: a huge grid is refused at once
    check(lim, "grid", "--grid (points)",
          math.prod(len(_split_values(t.partition("=")[2])) for t in grids))  # fmt: skip
    grid = parse_grid(grids)
    keys = [k for k, _ in grid]
    points = _points(grid)
    base_data = load_scenario_data(scenario, overrides)[0]
    quad = is_quadrotor(base_data)
    if quad and chunk is not None:
        raise SweepError("--chunk: a quadrotor sweep runs whole flights per task; leave it out")
    if quad:
        problems = [load_scenario(scenario, [*overrides, *p.overrides]) for p in points]
    else:
        problems = [load_problem(scenario, [*overrides, *p.overrides]) for p in points]
    # the base (before the grid values) need not be a valid scenario: only compared on resume
    base = _normal(base_data)
    from lossympc.scenarios import builtin_names

    files: dict[str, str] = {}
    src = Path(os.fspath(scenario)).expanduser()
    if os.fspath(scenario) not in builtin_names() and src.is_file():
        files["scenario"] = str(src.resolve())  # quadrotor scenarios too
    for point, problem in zip(points, problems, strict=True):
        for role, path in getattr(problem, "inputs", {}).items():
            files[role if role == "scenario" else f"point-{point.index:04d}.{role}"] = path
    inputs = input_hashes(files)

    manifest = {
        "format": _FORMAT,
        "version": 2,
        "sweep_id": old["sweep_id"] if resume and old is not None else uuid.uuid4().hex,
        "inputs": inputs,
        "scenario": os.fspath(scenario),
        "overrides": list(overrides),
        "grids": list(grids),
        "episodes": episodes,
        "seed": seed,
        "chunk": chunk,
        "base": base,
        "complete": False,
    }
    if old is not None and not old.get("complete") and not resume:
        raise SweepError(
            f"--out {folder} holds an unfinished sweep; add --resume to finish it, or use "
            "another --out"
        )
    if resume and old is not None:
        diff = [k for k in ("base", "grids", "overrides", "episodes", "seed", "chunk")
                if old.get(k) != manifest[k]]
        if diff:
            raise SweepError(
                f"--resume: this sweep was started with different {', '.join(diff)}; rerun "
                "with the original arguments or use another --out"
            )
        try:
            check_inputs(old.get("inputs"), inputs, "sweep")
        except CampaignError as exc:
            raise SweepError(str(exc)) from None
    designs: dict[str, tuple[Any, str | None]] = {}
    rows = []
    # connect (or start the cluster) before writing anything: a failure leaves no trace
    local_workers = _point_workers(workers, scheduler, episodes * len(points))
    with _client(workers, scheduler, episodes * len(points), tls, local_dask=quad) as client:
        if not resume and old is not None:  # a finished earlier sweep here: replace it
            _clear_previous(folder)
        write_json_atomic(mpath, manifest)
        ensure_dir(folder / "points", "sweep points folder")
        for point, problem in zip(points, problems, strict=True):
            if quad:
                rows.append(_quadrotor_point(point, problem, keys, folder, episodes, seed,
                                             client, resume, log))  # fmt: skip
                continue
            key = _design_key(problem)
            if key not in designs:
                try:
                    designs[key] = (problem.design(), None)
                except (LossyMPCError, ValueError, np.linalg.LinAlgError) as exc:
                    designs[key] = (None, _one_line(exc))
            design, reason = designs[key]
            row: dict[str, Any] = {k: _cell(point.values[k]) for k in keys}
            row["point"] = point.index
            pdir = folder / "points" / f"point-{point.index:04d}"
            row["dir"] = None
            if design is None:
                row.update(status="no design", design_exists=False, reason=reason)
                rows.append(row)
                _say(log, point, "no design: " + str(reason))
                continue
            try:
                check_initial_feasibility(EpisodeRunner(problem.scenario, design))
            except SimulationError as exc:
                row.update(status="x0 infeasible", design_exists=True, reason=_one_line(exc))
                rows.append(row)
                _say(log, point, "x0 infeasible")
                continue
            result = run_campaign(
                problem, design, pdir, episodes, seed, chunk=chunk, client=client,
                workers=local_workers if client is None else None,
                resume=resume and (pdir / MANIFEST_FILE).is_file(), progress=progress,
                check_x0=False, log=log,
            )
            row.update(status="ok", design_exists=True, reason=None)
            row["dir"] = str(pdir.relative_to(folder))
            row.update(point_metrics(result.summary, result.risk))
            row["seconds"] = result.seconds
            rows.append(row)
            _say(log, point, f"{result.episodes} episodes, violation fraction "
                             f"{row['violation_fraction']:.3g}, {result.seconds:.1f} s")
    table = pd.DataFrame(rows)
    for key in keys:  # a column of mixed kinds (e.g. 1 and "tube") is stored as text
        kinds = {type(v) for v in table[key]}
        if len(kinds) > 1 and not all(_is_number(v) for v in table[key]):
            table[key] = [_label(v) for v in table[key]]
    table["design_exists"] = table["design_exists"].astype(bool)
    for col in ("dir", "reason"):
        table[col] = table[col].astype("string")
    for col in _COUNTS:
        if col in table.columns:
            table[col] = table[col].astype("Int64")
    with atomic_path(folder / SWEEP_FILE) as tmp:
        table.to_parquet(tmp, engine="pyarrow", index=False)
    plots = plot_sweep(table, keys, folder) if plot else {}
    table.attrs["plots"] = [str(p) for p in plots.values()]
    write_json_atomic(mpath, {**manifest, "complete": True})
    return table


def _read_sweep_manifest(path: Path) -> dict[str, Any] | None:
    """The sweep manifest, None if there is none; an unreadable one is an error (never
    "absent": that would let a sweep reuse stale points under other labels)."""
    if not os.path.lexists(path):
        return None
    try:
        data = json.loads(read_regular_file(path, 64 << 20, "sweep manifest"))
    except (OSError, ValueError, LossyMPCError) as exc:
        raise SweepError(
            f"{path}: unreadable sweep manifest ({exc}); nothing was deleted: remove the "
            "folder or pick another --out"
        ) from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        raise SweepError(f"{path}: not a lossympc sweep manifest; pick another --out")
    return data


def _clear_previous(folder: Path) -> None:
    """Remove what an earlier sweep wrote here: its table, plots and point campaigns."""
    import shutil

    (folder / SWEEP_FILE).unlink(missing_ok=True)
    for png in folder.glob("sweep_*.png"):
        png.unlink(missing_ok=True)
    points = folder / "points"
    if points.is_dir():
        for d in points.glob("point-[0-9][0-9][0-9][0-9]"):
            if d.is_dir():
                shutil.rmtree(d, ignore_errors=True)


def _cell(v: Any) -> Any:
    """A swept value as a table cell: scalars as they are, arrays/tables as TOML-like text."""
    if isinstance(v, bool | int | float | str):
        return v
    return json.dumps(_normal(v))


def _say(log: Any, point: Point, text: str) -> None:
    if log is not None:
        values = ", ".join(f"{k}={_label(v)}" for k, v in point.values.items())
        log(f"point {point.index}: {values}: {text}")



def _quadrotor_point(
    point: Point,
    scenario: Any,
    keys: Sequence[str],
    folder: Path,
    episodes: int,
    seed: int | None,
    client: Any,
    resume: bool,
    log: Any,
) -> dict[str, Any]:
    """One point of a quadrotor sweep: ``episodes`` flights (wind seeds per flight), results
    in ``points/point-NNNN/``; a scheme without an offline design (e.g. tube MPC whose
    tightening empties U) is a ``"no design"`` row. With ``resume`` a point whose results
    are there is read back, not flown again."""
    from lossympc.control.design import DesignError
    from lossympc.sets.template import NoInvariantSetError
    from lossympc.sim.quadrotor_scenario import flights_metrics, run_quadrotor_flights
    from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE, load_results, write_results

    row: dict[str, Any] = {k: _cell(point.values[k]) for k in keys}
    row["point"] = point.index
    row["dir"] = None
    pdir = folder / "points" / f"point-{point.index:04d}"
    base_seed = int(scenario.seed) if seed is None else int(seed)
    if resume and (pdir / EPISODES_FILE).is_file() and (pdir / SUMMARY_FILE).is_file():
        _, summary = load_results(pdir)
        seconds = math.nan
    else:
        try:
            ds, summary = run_quadrotor_flights(scenario, episodes, base_seed, client)
        except (DesignError, NoInvariantSetError) as exc:
            row.update(status="no design", design_exists=False, reason=_one_line(exc))
            _say(log, point, "no design: " + row["reason"])
            return row
        write_results(pdir, ds, summary)
        seconds = float(summary["wall_time"].sum())
    row.update(status="ok", design_exists=True, reason=None)
    row["dir"] = str(pdir.relative_to(folder))
    row.update(flights_metrics(summary))
    row["seconds"] = seconds
    _say(log, point, f"{row['episodes']} flights, infeasible fraction "
                     f"{row['infeasible_fraction']:.3g}, RMS error "
                     f"{row['mean_tracking_error']:.3g} m")
    return row
