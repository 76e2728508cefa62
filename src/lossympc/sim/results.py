"""Simulation results: ``DIR/episodes.nc`` (xarray, NetCDF4: written with netCDF4 where it
is installed, else h5netcdf; read with h5netcdf) and
``DIR/summary.parquet`` (one row per episode); the layout is documented in docs/results.md.

``episodes.nc`` has dimensions ``episode``, ``k`` (steps ``0..steps-1``), ``state``,
``input``, ``output`` (named coordinates ``x1..``, ``u1..``, ``y1..`` with ``*_units``
beside; ``"1"`` where the scenario gives no units), a ``time`` coordinate ``k dt`` in
seconds along ``k`` when the scenario knows its sampling period ``dt``, and the per-step
variables of :mod:`lossympc.sim.linear` (``x``, ``xhat``, ``xbar``, ``u``, ``y``,
``y_received``, ``u_received``, ``u_source``, ``feasible``, ``status``, ``solve_time``,
``step_time``) plus ``x_final``, ``xhat_final`` (the step after the last), each with
``long_name`` and, where it has one, ``units`` (CF conventions). The design's sets are
variables ``set_<name>_A`` (``set_<name>_facet``, ``state`` or ``input``) and
``set_<name>_b``, the set ``{z : A z <= b}``: ``X``, ``U``, ``X_bar``, ``U_bar``, every set
of the design (``O``, ``E``, ``S``, ``Z``, ``X_f``) and ``limit`` (an outer bound of
``E ⊕ S`` / ``Z``, Theorem 5, built from the facet normals of each part; exact in 2-D);
the attribute ``sets`` lists them and ``tube_name`` says which of S/Z is the tube. Other
attributes: ``scenario``, ``scheme``, ``seed``, ``steps``, ``dt``, ``N``, ``disturbance``,
``noise``,
``K``, ``L``, ``P``, ``Q``, ``R``, ``x0``, ``e0``, ``sensor``, ``actuator`` (JSON strings).
Files of the earlier layout (sets as JSON ``{"A", "b"}`` attributes ``X``, ``U``, ``E``,
``tube``, ``limit_set``) are still read by :func:`set_from_attr` and :func:`summarize`.

Summary columns (all recomputed from the dataset by :func:`summarize`; meaning and units in
:data:`SUMMARY_COLUMNS`, also written into the Parquet schema):
``episode``, ``seed``, ``sensor_drop_rate``, ``actuator_drop_rate``,
``max_state_excess`` (``max_k max(A_X x_k - b_X, 0)`` over ``x_0..x_steps``; ``inf`` for a
diverged episode, some ``x_k`` not finite),
``max_input_excess`` (same for ``U``), ``infeasible_steps``,
``error_outside_E`` (steps with ``x - x̂ ∉ E`` over ``0..steps``; NA without E),
``dev_outside_S`` (steps with ``x̂ - x̄ ∉ S``, or ``x - x̄ ∉ Z`` for tube; NA for nominal;
steps without a nominal state are not counted; on a step that applies a new plan the OCP
imposes ``x̂ - x̄_0 ∈ S``, so only the others can fail), ``buffered_steps`` (the steps on
a buffered plan, the test of Theorem 3; for tube MPC also steps with a lost state packet)
and ``dev_outside_S_buffered`` (those outside the tube), ``cost`` (``sum_k x'Qx + u'Ru``),
``final_distance`` (``||x_final||_2``) and ``converged`` (``x_final`` in ``limit_set``; NA
for nominal). Membership uses the absolute tolerance ``tol`` (default 1e-6, the QP
solver's feasibility tolerance) on rows normalized to unit length.
"""

from __future__ import annotations

import json
import os
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lossympc._atomic_io import check_output_dir, check_output_file, ensure_dir, mkstemp
from lossympc.errors import LossyMPCError

__all__ = [
    "EPISODES_FILE",
    "SUMMARY_FILE",
    "ResultsError",
    "dataset_from_arrays",
    "episodes_dataset",
    "load_results",
    "set_from_attr",
    "QUADROTOR_SUMMARY_COLUMNS",
    "SUMMARY_COLUMNS",
    "summarize",
    "summary_from_arrays",
    "summary_columns",
    "write_results",
    "tube_check",
    "violation_counts",
]

EPISODES_FILE = "episodes.nc"
SUMMARY_FILE = "summary.parquet"
DEFAULT_TOL = 1e-6

_STEP_VARS = {
    "x": ("state", "state x_k"),
    "xhat": ("state", "estimate used by the controller at k"),
    "xbar": ("state", "nominal state of the active plan at k"),
    "u": ("input", "applied input u_k"),
    "y": ("output", "measurement sent by the sensor at k"),
    "y_received": (None, "S-C packet of step k received"),
    "u_received": (None, "C-A link delivered step k's packet"),
    "u_source": (None, "where u_k came from: new, buffer, terminal, zero, none"),
    "feasible": (None, "OCP of step k feasible"),
    "status": (None, "QP solver status of step k"),
    "solve_time": (None, "QP solve wall-clock seconds"),
    "step_time": (None, "controller online work at k, seconds"),
}


#: ``summary.parquet`` columns: ``(meaning, units)``; written into the file's Parquet schema
#: (field metadata ``description`` and ``units``) and documented in docs/results.md.
SUMMARY_COLUMNS: dict[str, tuple[str, str]] = {
    "episode": ("episode index (its random streams: SeedSequence([seed, episode]))", "1"),
    "seed": ("base seed of the run", "1"),
    "sensor_drop_rate": ("fraction of steps whose S-C packet was lost", "1"),
    "actuator_drop_rate": ("fraction of steps whose C-A packet was lost", "1"),
    "max_state_excess": ("max over k = 0..steps and rows of max(A_X x_k - b_X, 0); 0 when x "
                         "stayed in X, inf when some x_k is not finite (diverged)",
                         "state units"),
    "max_input_excess": ("max over k = 0..steps-1 and rows of max(A_U u_k - b_U, 0); 0 when "
                         "u stayed in U, inf when some u_k is not finite", "input units"),
    "infeasible_steps": ("steps whose OCP had no solution", "steps"),
    "error_outside_E": ("steps k = 0..steps with x - xhat outside E (tolerance tol); NA "
                        "without E", "steps"),
    "dev_outside_S": ("steps with xhat - xbar outside S (x - xbar outside Z for tube MPC); NA "
                      "for nominal MPC; steps without a nominal state not counted", "steps"),
    "buffered_steps": ("steps the tube check tests (Theorem 3): the actuator applied a "
                       "buffered plan (u_source buffer or terminal; for tube MPC also a lost "
                       "state packet), with a known xbar; on the other steps the OCP imposes "
                       "xhat - xbar_0 in S; NA for nominal MPC", "steps"),
    "dev_outside_S_buffered": ("buffered_steps with xhat - xbar outside S (x - xbar outside Z "
                               "for tube MPC): the violations of Theorem 3; NA for nominal MPC",
                               "steps"),
    "cost": ("closed-loop cost sum over k = 0..steps-1 of x_k' Q x_k + u_k' R u_k (the "
             "scenario's Q, R; no terminal term)", "1"),
    "final_distance": ("Euclidean norm of x at step `steps`, ||x_final||_2", "state units"),
    "converged": ("x_final inside limit_set, the outer bound of E + S (Z for tube MPC) that "
                  "the state reaches (Theorem 5); NA for nominal MPC", "1"),
}


#: ``summary.parquet`` of quadrotor flights (``lossympc simulate`` on a quadrotor
#: scenario, :func:`lossympc.sim.quadrotor_scenario.run_quadrotor_flights`): one row per
#: flight; ``(meaning, units)``.
QUADROTOR_SUMMARY_COLUMNS: dict[str, tuple[str, str]] = {
    "episode": ("flight index", "1"),
    "base_seed": ("base seed of the run (flight i flies with flight_seed(base_seed, i))", "1"),
    "seed": ("this flight's wind seed, flight_seed(base_seed, episode)", "1"),
    "scenario": ("scenario name", ""),
    "scheme": ("outer-loop MPC scheme", ""),
    "setup": ("regulation (hover) or tracking (circle)", ""),
    "plant": ("plant model: nonlinear (ours) or rotorpy", ""),
    "vehicle": ("RotorPy vehicle name (empty for our nonlinear plant)", ""),
    "ratio": ("outer period / inner period", "1"),
    "wind_bound": ("bound on the wind disturbance", "m/s"),
    "wind_model": ("wind realization model", ""),
    "N": ("MPC horizon", "outer steps"),
    "duration": ("flight duration", "s"),
    "offset_free": ("offset-free disturbance estimation on", "1"),
    "first_infeasible_time": ("time of the first infeasible outer solve; NaN when all were "
                              "feasible", "s"),
    "infeasible_fraction": ("fraction of outer updates whose OCP was infeasible", "1"),
    "rms_position_error": ("sqrt(mean_k ||p_k - p_ref_k||^2)", "m"),
    "rms_error_x": ("RMS of p_x - p_ref_x", "m"),
    "rms_error_y": ("RMS of p_y - p_ref_y", "m"),
    "rms_error_z": ("RMS of p_z - p_ref_z", "m"),
    "ref_angle_ptp_roll": ("peak-to-peak of the reference roll angle", "rad"),
    "ref_angle_ptp_pitch": ("peak-to-peak of the reference pitch angle", "rad"),
    "ref_angle_ptp_yaw": ("peak-to-peak of the reference yaw angle", "rad"),
    "ref_angle_max_jump": ("largest change of the reference roll/pitch between outer "
                           "updates", "rad"),
    "solve_time_median": ("median outer QP solve time", "s"),
    "solve_time_p95": ("95th percentile of the outer QP solve time", "s"),
    "diverged_time": ("time the flight diverged; NaN when it did not", "s"),
    "wall_time": ("wall-clock time of the flight's simulation", "s"),
}


class ResultsError(LossyMPCError, ValueError):
    """Results that cannot be written or read (message says which file and why)."""


def check_storable(design: Any) -> None:
    """Refuse a design whose sets the results file cannot hold (every set is stored as
    H-rows ``{z : A z <= b}``): today the zonotope tube Z of
    ``design_tube(z_form="zonotope")``. Raises :class:`ResultsError` naming the set."""
    for key, inv in getattr(design, "sets", {}).items():
        S = getattr(inv, "set", inv)
        if not (hasattr(S, "A") and hasattr(S, "b")):
            raise ResultsError(
                f"the design's set {key} is a {type(S).__name__} without an H-representation;"
                " the results file stores sets as {A z <= b}: simulate this design with the"
                " controller directly (lossympc.control.controllers.make_controller), or design"
                " with z_form='polytope'"
            )


def _xr() -> Any:
    from lossympc._xarray import xr  # (imported on first use: the CLI starts without it)

    return xr


def _json(obj: Any) -> str:
    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        if hasattr(o, "A") and hasattr(o, "b"):
            return {"A": np.asarray(o.A).tolist(), "b": np.asarray(o.b).tolist()}
        raise TypeError(f"cannot write {type(o).__name__} to JSON")

    return json.dumps(obj, default=default)


def _set_key(ds: Any, name: str) -> str:
    """The variable key of set ``name``: ``"tube"`` is the tube's own name (S or Z),
    ``"limit_set"`` is ``limit``."""
    if name == "tube":
        return str(ds.attrs.get("tube_name", ""))
    if name == "limit_set":
        return "limit"
    return name


def set_from_attr(ds: Any, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A, b)`` of a set stored in an ``episodes.nc`` dataset, or None if absent.

    Parameters
    ----------
    ds : xarray.Dataset
        An ``episodes.nc`` dataset.
    name : str
        ``"X"``, ``"U"``, ``"E"``, ``"tube"`` (S or Z, see ``ds.attrs["tube_name"]``),
        ``"limit_set"``, or any set stored as ``set_<name>_A`` / ``set_<name>_b``.

    Returns
    -------
    (A, b) : tuple of ndarray, shapes ``(f, d)`` and ``(f,)``, the set ``{z : A z <= b}``;
    None when the file has no such set. Files written before the sets were variables hold
    them as JSON ``{"A", "b"}`` strings in the attributes; those are read too.
    """
    key = _set_key(ds, name)
    if key and f"set_{key}_A" in ds.variables:
        A = np.asarray(ds[f"set_{key}_A"].values, dtype=float)
        return A, np.asarray(ds[f"set_{key}_b"].values, dtype=float)
    text = ds.attrs.get(name, "")
    if not text:
        return None
    d = json.loads(text)
    A = np.asarray(d["A"], dtype=float).reshape(len(d["b"]), -1)
    return A, np.asarray(d["b"], dtype=float)


_SET_NAMES = {
    "X": "state constraint set X",
    "U": "input constraint set U",
    "X_bar": "tightened state constraints for the nominal state",
    "U_bar": "tightened input constraints for the nominal input",
    "X_f": "terminal set of the nominal state",
    "E": "bound on the estimation error x - xhat",
    "S": "bound on the deviation xhat - xbar",
    "Z": "tube: bound on the deviation x - xbar",
    "limit": "outer bound of the limit set E + S (or Z), Theorem 5",
}


def _set_vars(name: str, P: Any, col: str) -> dict[str, Any]:
    """``set_<name>_A`` (facet, col) and ``set_<name>_b`` (facet) of a polytope."""
    A, b = np.asarray(P.A, dtype=float), np.asarray(P.b, dtype=float)
    row = f"set_{name}_facet"
    what = _SET_NAMES.get(name, f"design set {name}")
    return {
        f"set_{name}_A": ((row, col), A.reshape(b.size, -1),
                          {"long_name": f"{what}: facet normals A of {{z : A z <= b}}"}),
        f"set_{name}_b": ((row,), b, {"long_name": f"{what}: offsets b of {{z : A z <= b}}"}),
    }  # fmt: skip


def _units(scenario: Any, attr: str, count: int) -> list[str]:
    """Per-component units from ``scenario.<attr>`` when it has them, else ``"1"`` (the
    TOML schema gives no units: the model's own, unstated units)."""
    units = getattr(scenario, attr, None)
    if units is not None and len(units) == count:
        return [str(s) for s in units]
    return ["1"] * count


def _names(scenario: Any, attr: str, prefix: str, count: int) -> list[str]:
    names = getattr(scenario, attr, None)
    if names is not None and len(names) == count:
        return [str(s) for s in names]
    return [f"{prefix}{i + 1}" for i in range(count)]


class _HRep:
    def __init__(self, A: np.ndarray, b: np.ndarray) -> None:
        self.A, self.b = A, b


_STACKED = (*_STEP_VARS, "x_final", "xhat_final")


def episodes_dataset(runs: Sequence[dict], scenario: Any, design: Any, seed: int) -> Any:
    """Stack episode dicts of :meth:`EpisodeRunner.run` into the ``episodes.nc`` dataset."""
    if not runs:
        raise ResultsError("no episodes to store")
    arrays = {name: np.stack([r[name] for r in runs]) for name in _STACKED}
    arrays["episode"] = np.array([r["episode"] for r in runs], dtype=np.int64)
    return dataset_from_arrays(arrays, scenario, design, seed)


def dataset_from_arrays(
    arrays: Mapping[str, np.ndarray], scenario: Any, design: Any, seed: int
) -> Any:
    """The ``episodes.nc`` dataset from stacked arrays (those of
    :meth:`~lossympc.sim.linear.EpisodeRunner.run_many`: ``x`` ``(E, steps, n)``, ...,
    ``episode`` ``(E,)``); the same dataset :func:`episodes_dataset` builds from the
    episodes one by one."""
    xr = _xr()
    data, coords, attrs = _dataset_parts(arrays, scenario, design, seed)
    return xr.Dataset(data, coords=coords, attrs=attrs)


class _ArrayDataset:
    """The read-only face of an ``episodes.nc`` dataset that :func:`summarize` reads
    (``ds[name].values``, ``ds.variables``, ``ds.attrs``), over plain arrays: a campaign
    chunk's summary without building an xarray Dataset (~10 ms each)."""

    class _Var:
        __slots__ = ("values",)

        def __init__(self, values: np.ndarray) -> None:
            self.values = values

    def __init__(self, data: Mapping[str, Any], attrs: Mapping[str, Any]) -> None:
        self.variables = {k: v[1] if isinstance(v, tuple) else v for k, v in data.items()}
        self.attrs = dict(attrs)

    def __getitem__(self, name: str) -> Any:
        return self._Var(self.variables[name])


def summary_from_arrays(
    arrays: Mapping[str, np.ndarray], scenario: Any, design: Any, seed: int,
    tol: float = DEFAULT_TOL,
) -> Any:
    """:func:`summarize` of :func:`dataset_from_arrays` ``(arrays, ...)``, without building
    the dataset (same rows, same values)."""
    data, coords, attrs = _dataset_parts(arrays, scenario, design, seed)
    data = {**data, "episode": coords["episode"]}
    return summarize(_ArrayDataset(data, attrs), tol)  # type: ignore[arg-type]


def _dataset_parts(
    arrays: Mapping[str, np.ndarray], scenario: Any, design: Any, seed: int
) -> tuple[dict[str, Any], dict[str, Any], dict[str, Any]]:
    """``(data_vars, coords, attrs)`` of the ``episodes.nc`` dataset of ``arrays``."""
    from lossympc.control.design import limit_hrep, tube_name

    if arrays["x"].shape[0] == 0:
        raise ResultsError("no episodes to store")
    _, steps, n = arrays["x"].shape
    m, p = arrays["u"].shape[2], arrays["y"].shape[2]
    names = {
        "state": _names(scenario, "state_names", "x", n),
        "input": _names(scenario, "input_names", "u", m),
        "output": _names(scenario, "output_names", "y", p),
    }
    units = {
        "state": _units(scenario, "state_units", n),
        "input": _units(scenario, "input_units", m),
        "output": _units(scenario, "output_units", p),
    }
    data: dict[str, Any] = {}
    for name, (inner, desc) in _STEP_VARS.items():
        arr = arrays[name]
        dims = ("episode", "k") if inner is None else ("episode", "k", inner)
        var_attrs = {"description": desc, "long_name": desc}
        if inner is not None and len(set(units[inner])) == 1:
            var_attrs["units"] = units[inner][0]
        elif name in ("solve_time", "step_time"):
            var_attrs["units"] = "s"
        data[name] = (dims, arr, var_attrs)
    for name, desc in (("x_final", "state x at step `steps` (after the last)"),
                       ("xhat_final", "estimate at step `steps` (after the last)")):
        var_attrs = {"description": desc, "long_name": desc}
        if len(set(units["state"])) == 1:
            var_attrs["units"] = units["state"][0]
        data[name] = (("episode", "state"), arrays[name], var_attrs)
    coords: dict[str, Any] = {
        "episode": ("episode", np.asarray(arrays["episode"], dtype=np.int64),
                    {"long_name": "episode index (its random streams: stream_rule)"}),
        "k": ("k", np.arange(steps, dtype=np.int64),
              {"long_name": "step index", "units": "1"}),
    }
    for dim, what in (("state", "state"), ("input", "input"), ("output", "measured output")):
        coords[dim] = (dim, np.array(names[dim], dtype=object), {"long_name": f"{what} component"})
        coords[f"{dim}_units"] = (dim, np.array(units[dim], dtype=object),
                                  {"long_name": f"units of each {what} component"})
    dt = getattr(scenario, "dt", None)
    if dt is not None:
        coords["time"] = ("k", np.arange(steps, dtype=float) * float(dt), {
            "standard_name": "time", "long_name": "time since the episode's start (k dt)",
            "units": "s"})  # fmt: skip
    sets = design.sets
    tube = tube_name(design)
    attrs: dict[str, Any] = {
        "title": "lossympc closed-loop episodes",
        "Conventions": "CF-1.8",
        "scenario": str(scenario.name),
        "scheme": str(design.scheme),
        "seed": int(seed),
        "steps": int(steps),
        "dt": float(dt) if dt is not None else float("nan"),
        "N": int(design.N),
        "disturbance": str(scenario.disturbance),
        "noise": str(getattr(scenario, "noise", "box")),
        "K": _json(np.asarray(design.K)),
        "L": _json(None if design.L is None else np.asarray(design.L)),
        "P": _json(np.asarray(design.P)),
        "Q": _json(np.asarray(scenario.Q)),
        "R": _json(np.asarray(scenario.R)),
        "x0": _json(np.asarray(scenario.x0)),
        "e0": _json(None if scenario.e0 is None else np.asarray(scenario.e0)),
        "sensor": _json(dict(scenario.sensor)),
        "actuator": _json(dict(scenario.actuator)),
        "x0_feasible": int(bool(design.info.get("x0_feasible", True))),
        "tube_name": tube,
        "sets": "",
        "stream_rule": "np.random.SeedSequence([seed, episode]).spawn(4): sensor, actuator, w, v",
    }
    stored: dict[str, tuple[Any, str]] = {
        "X": (design.X if design.X is not None else scenario.X, "state"),
        "U": (design.U if design.U is not None else scenario.U, "input"),
        "X_bar": (design.X_bar, "state"),
        "U_bar": (design.U_bar, "input"),
    }
    for key, inv in sets.items():
        stored[key] = (inv.set, "state")
    limit = limit_hrep(design)  # (computed once per design, kept with it)
    if limit is not None:
        stored["limit"] = (_HRep(*limit), "state")
    for key, (P, col) in stored.items():
        if P is None:
            continue
        if np.asarray(P.A).shape[-1] != (n if col == "state" else m):
            raise ResultsError(f"set {key}: {np.asarray(P.A).shape[-1]} columns, expected "
                               f"{n if col == 'state' else m} ({col} space)")
        data.update(_set_vars(key, P, col))
    attrs["sets"] = " ".join(k for k, (P, _) in stored.items() if P is not None)
    return data, coords, attrs


#: Products ``facets x dimension x points`` per block of :func:`_outside`: a block's
#: ``(facets, points)`` values stay in cache, and its product is small enough that OpenBLAS
#: runs it in the calling thread (from 2**18 it wakes its threads, which cost ~10x on a
#: loaded machine, once per block).
_BLOCK = 2**17


def _outside(points: np.ndarray, hrep: tuple[np.ndarray, np.ndarray], tol: float) -> np.ndarray:
    """``(..., d)`` points -> bool ``(...)``: outside ``{z : A z <= b + tol}``, i.e. some row
    has ``A_i z - b_i > tol`` (a NaN row counts as inside, as in ``np.any(A z - b > tol)``).

    Computed in blocks of points as ``A @ Z.T - b[:, None]`` and the NaN-ignoring maximum
    over the rows, without the ``(points, facets)`` temporary of ``points @ A.T`` (27 MB for
    51,000 points of a 66-facet set)."""
    A, b = hrep
    d = points.shape[-1]
    flat = points.reshape(-1, d)
    out = np.zeros(flat.shape[0], dtype=bool)
    if A.shape[0] == 0 or flat.shape[0] == 0:
        return out.reshape(points.shape[:-1])
    step = max(1, _BLOCK // (A.shape[0] * max(d, 1)))
    col = np.asarray(b, dtype=float)[:, None]
    buf = np.empty((A.shape[0], min(step, flat.shape[0])))
    for s in range(0, flat.shape[0], step):
        blk = flat[s:s + step]
        ex = buf[:, : blk.shape[0]]
        np.matmul(A, blk.T, out=ex)
        ex -= col
        np.greater(np.fmax.reduce(ex, axis=0), tol, out=out[s:s + blk.shape[0]])
    return out.reshape(points.shape[:-1])


def _excess(points: np.ndarray, hrep: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Per episode, ``max_k max(A p_k - b, 0)`` over ``points`` ``(E, K, d)``; ``+inf`` for an
    episode with a non-finite point (a diverged run: ``A p - b`` would give NaN, and NaN
    compares as inside every bound)."""
    A, b = hrep
    with np.errstate(invalid="ignore", over="ignore"):
        ex = points @ A.T
        ex -= b
        worst = np.maximum(ex.max(axis=(-1, -2)), 0.0)
    worst[~np.isfinite(points).all(axis=(-1, -2))] = np.inf
    return worst


def summarize(ds: Any, tol: float = DEFAULT_TOL) -> Any:
    """One row per episode, computed from the dataset alone (see the module docstring)."""
    import pandas as pd

    x = ds["x"].values
    xf = ds["x_final"].values
    xs = np.concatenate([x, xf[:, None, :]], axis=1)
    u = ds["u"].values
    X, U = set_from_attr(ds, "X"), set_from_attr(ds, "U")
    assert X is not None and U is not None
    Q = np.asarray(json.loads(ds.attrs["Q"]), float)
    R = np.asarray(json.loads(ds.attrs["R"]), float)
    n_ep = x.shape[0]
    cols: dict[str, Any] = {
        "episode": ds["episode"].values.astype(np.int64),
        "seed": np.full(n_ep, int(ds.attrs["seed"]), dtype=np.int64),
        "sensor_drop_rate": 1.0 - ds["y_received"].values.mean(axis=1),
        "actuator_drop_rate": 1.0 - ds["u_received"].values.mean(axis=1),
        "max_state_excess": _excess(xs, X),
        "max_input_excess": _excess(u, U),
        "infeasible_steps": (~ds["feasible"].values).sum(axis=1).astype(np.int64),
    }
    E = set_from_attr(ds, "E")
    if E is not None:
        xh = np.concatenate([ds["xhat"].values, ds["xhat_final"].values[:, None, :]], axis=1)
        cols["error_outside_E"] = pd.array(_outside(xs - xh, E, tol).sum(axis=1), "Int64")
    else:
        cols["error_outside_E"] = pd.array([pd.NA] * n_ep, "Int64")
    T = set_from_attr(ds, "tube")
    if T is not None:
        base = ds["x"].values if ds.attrs["tube_name"] == "Z" else ds["xhat"].values
        dev = base - ds["xbar"].values
        known = np.all(np.isfinite(dev), axis=-1)
        out = _outside(np.where(known[..., None], dev, 0.0), T, tol) & known
        cols["dev_outside_S"] = pd.array(out.sum(axis=1), "Int64")
        tested = known & _tube_tested(ds)
        cols["buffered_steps"] = pd.array(tested.sum(axis=1), "Int64")
        cols["dev_outside_S_buffered"] = pd.array((out & tested).sum(axis=1), "Int64")
    else:
        for c in ("dev_outside_S", "buffered_steps", "dev_outside_S_buffered"):
            cols[c] = pd.array([pd.NA] * n_ep, "Int64")
    cols["cost"] = np.einsum("ekn,nm,ekm->e", x, Q, x) + np.einsum("ekn,nm,ekm->e", u, R, u)
    cols["final_distance"] = np.linalg.norm(xf, axis=1)
    lim = set_from_attr(ds, "limit_set")
    if lim is not None:
        cols["converged"] = pd.array(~_outside(xf, lim, tol), "boolean")
    else:
        cols["converged"] = pd.array([pd.NA] * n_ep, "boolean")
    return pd.DataFrame(cols)


def _tube_tested(ds: Any) -> np.ndarray:
    """``(episodes, steps)`` bool: steps whose tube membership the OCP does not impose.

    Where the actuator applies a new plan (``u_source`` ``"new"``; also ``"zero"`` and
    ``"none"``, where ``xbar`` is the current solution), ``xbar`` is that plan's ``x̄_0`` and
    the OCP's constraint ``x̂ - x̄_0 ∈ S`` holds it in the tube: such a step cannot fail the
    check. Steps on a buffered plan (``"buffer"``, ``"terminal"``) test Theorem 3 (and the
    Z tube's invariance); for tube MPC (``x - x̄`` in Z) so does a step whose state packet
    was lost (the OCP then constrains the prediction, not ``x``)."""
    src = ds["u_source"].values.astype(str)
    tested = (src == "buffer") | (src == "terminal")
    if ds.attrs.get("tube_name") == "Z":
        tested |= ~ds["y_received"].values.astype(bool)
    return tested


def tube_check(summary: Any) -> dict[str, int] | None:
    """Totals over a summary of the tube check on buffered steps, the test of Theorem 3:
    ``{"buffered steps", "outside the tube", "outside the tube (all steps)"}`` (sums of
    ``buffered_steps``, ``dev_outside_S_buffered``, ``dev_outside_S``); None where the
    scheme has no tube (nominal) or the summary predates the columns."""
    if "buffered_steps" not in summary or summary["buffered_steps"].isna().all():
        return None
    return {
        "buffered steps": int(summary["buffered_steps"].fillna(0).sum()),
        "outside the tube": int(summary["dev_outside_S_buffered"].fillna(0).sum()),
        "outside the tube (all steps)": int(summary["dev_outside_S"].fillna(0).sum()),
    }


def violation_counts(summary: Any, tol: float = DEFAULT_TOL) -> dict[str, int]:
    """Episodes of a ``summary.parquet`` table that broke each guarantee: a state or input
    constraint (excess above ``tol``), an infeasible OCP, the error outside E, the deviation
    ``x̂ − x̄`` outside the tube (the last two count 0 where a scheme has no such set)."""
    return {
        "state constraint broken": int((summary["max_state_excess"] > tol).sum()),
        "input constraint broken": int((summary["max_input_excess"] > tol).sum()),
        "infeasible OCP": int((summary["infeasible_steps"] > 0).sum()),
        "error left E": int((summary["error_outside_E"].fillna(0) > 0).sum()),
        "deviation left the tube": int((summary["dev_outside_S"].fillna(0) > 0).sum()),
    }


def _tmp(folder: Path, name: str) -> Path:
    fd, tmp = mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    return Path(tmp)


def _write_summary(summary: Any, path: Path) -> None:
    """``summary`` as Parquet with each known column's meaning and units in its field
    metadata (``description``, ``units``) and all of them, as JSON, in the schema metadata
    key ``lossympc.columns``."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(summary, preserve_index=False)
    docs = QUADROTOR_SUMMARY_COLUMNS if "base_seed" in table.column_names else SUMMARY_COLUMNS
    known = {c: {"description": d, "units": u} for c, (d, u) in docs.items()
             if c in table.column_names}  # fmt: skip
    fields = [f.with_metadata({k.encode(): v.encode() for k, v in known[f.name].items()})
              if f.name in known else f for f in table.schema]  # fmt: skip
    meta = dict(table.schema.metadata or {})
    meta[b"lossympc.columns"] = json.dumps(known).encode()
    table = table.cast(pa.schema(fields, metadata=meta))
    pq.write_table(table, path)


def summary_columns(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """``{column: {"description", "units"}}`` stored in a ``summary.parquet`` (empty for
    files written before the columns were documented, and for columns not in
    :data:`SUMMARY_COLUMNS`)."""
    import pyarrow.parquet as pq

    schema = pq.read_schema(path)
    out: dict[str, dict[str, str]] = {}
    for f in schema:
        if f.metadata and b"description" in f.metadata:
            out[f.name] = {k.decode(): v.decode() for k, v in f.metadata.items()}
    return out


def write_results(out_dir: str | os.PathLike, ds: Any, summary: Any) -> tuple[Path, Path]:
    """Write ``episodes.nc`` and ``summary.parquet`` into ``out_dir`` atomically.

    Both go to temporary files in ``out_dir`` first and are renamed only when both are
    complete; on any error the temporary files are removed and existing results stay.
    ``out_dir`` and its absent parents are created (``_atomic_io.ensure_dir``: never
    through a link or inside a file).
    """
    folder = Path(out_dir)
    check_output_dir(folder, "--out")  # a real folder, results regular files (no links)
    ensure_dir(folder, "--out")
    nc, pq = folder / EPISODES_FILE, folder / SUMMARY_FILE
    check_output_file(nc, "--out: file")
    check_output_file(pq, "--out: file")
    tmps: list[Path] = []
    try:
        t_nc = _tmp(folder, EPISODES_FILE)
        tmps.append(t_nc)
        try:
            _to_netcdf(ds, t_nc)
        except ImportError as exc:
            raise ResultsError(f"cannot write {nc}: {exc} (install netCDF4, or h5netcdf and "
                               "h5py)") from None
        t_pq = _tmp(folder, SUMMARY_FILE)
        tmps.append(t_pq)
        _write_summary(summary, t_pq)
        os.replace(t_nc, nc)
        os.replace(t_pq, pq)
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)
    return nc, pq


def _ascii_bytes(values: np.ndarray) -> np.ndarray | None:
    """A NumPy unicode array (``<U{n}``) as the same strings in bytes (``S{n}``), or None
    if one is not ASCII; a cast of the code points, no per-string work."""
    n = values.dtype.itemsize // 4
    if n == 0 or values.size == 0:
        return None
    if values.ndim > 1 and values.flags.f_contiguous and not values.flags.c_contiguous:
        out = _ascii_bytes(values.T)  # run_many's strings are (steps, episodes) transposed:
        return None if out is None else out.T  # cast them so, without a 4-byte copy first
    codes = np.ascontiguousarray(values).view(np.uint32)
    if int(codes.max()) >= 128:
        return None
    return codes.astype(np.uint8).view(f"S{n}").reshape(values.shape)


def _ascii_str(raw: np.ndarray) -> np.ndarray:
    """The inverse of :func:`_ascii_bytes`: ASCII bytes (``S{n}``) as unicode (``<U{n}``),
    a cast of the bytes (``raw.astype(str)`` decodes each string: ~5 ms per 50,000). Raises
    ValueError on a byte >= 128 (not what :func:`_ascii_bytes` writes)."""
    n = raw.dtype.itemsize
    if n == 0 or raw.size == 0:
        return raw.astype(str)
    if raw.ndim > 1 and raw.flags.f_contiguous and not raw.flags.c_contiguous:
        return _ascii_str(raw.T).T  # the layout it was stored in (Fortran order)
    codes = np.ascontiguousarray(raw).view(np.uint8)
    if int(codes.max()) >= 128:
        raise ValueError("a byte string holds a non-ASCII byte")
    return codes.astype(np.uint32).view(f"<U{n}").reshape(raw.shape)


#: Encoding keys of a string variable read from a file (dropped before it is written again).
_STRING_ENCODING = frozenset({"char_dim_name", "dtype", "_Encoding", "original_shape", "source"})


def _char_encoded(ds: Any) -> Any:
    """``ds`` with its unicode data variables (``u_source``, ``status``) as NetCDF character
    arrays (a ``string{n}`` dimension, attribute ``_Encoding = "utf-8"``): the file xarray
    writes with ``encoding={name: {"dtype": "S1"}}``, which reads back as the same strings,
    built without xarray's per-string encoding (variable-length strings took ~0.25 s per
    500,000 to write and about as long to read; these take ~0.01 s). Non-ASCII variables
    keep xarray's default (variable-length strings)."""
    out = ds.copy(deep=False)
    for name, var in ds.data_vars.items():
        if var.dtype.kind != "U" or "_Encoding" in var.attrs:
            continue
        raw = _ascii_bytes(var.values)
        if raw is not None:
            out[name] = (var.dims, raw, {**var.attrs, "_Encoding": "utf-8"})
            out[name].encoding = {k: v for k, v in var.encoding.items()  # a file's own string
                                  if k not in _STRING_ENCODING}  # fmt: skip
    return out


def _netcdf4_available() -> bool:
    try:
        import netCDF4  # noqa: F401
    except ImportError:
        return False
    return True


#: Held for the whole of a netCDF-C write (open, variables, data, close): the library is not
#: thread-safe, and xarray's store takes its lock around the data writes only (threads
#: writing results at once crashed in the variables' creation).
_NETCDFC_WRITE = threading.Lock()


def _to_netcdf(ds: Any, path: Path, engine: str | None = None) -> None:
    """Write ``ds`` as a NetCDF4 file (string variables as character arrays,
    :func:`_char_encoded`) through xarray's store for ``engine``: ``"netcdf4"`` (netCDF-C,
    the default where the ``netCDF4`` package is installed: ~0.1 s for 10,000 thesis-ch2
    episodes where h5netcdf's per-variable bookkeeping took ~0.3-0.4 s) or ``"h5netcdf"``;
    xarray encodes the same content for both (read back identical; netCDF-C stores text
    attributes as NC_CHAR where h5netcdf stores NC_STRING), read with h5netcdf either way.

    The locks are this process's: xarray's own call asks dask which scheduler runs
    (importing ``distributed``, ~0.1-0.2 s) to pick a lock, and needs a live scheduler when
    a distributed client is the default (see :func:`_no_distributed_lock`); these arrays
    are NumPy, written here, in this thread. netCDF-C writes are serialized in this process
    by :data:`_NETCDFC_WRITE`."""
    if engine is None:
        engine = "netcdf4" if _netcdf4_available() else "h5netcdf"
    if engine == "netcdf4":
        from xarray.backends import NetCDF4DataStore

        with _NETCDFC_WRITE:
            store = NetCDF4DataStore.open(str(path), mode="w", format="NETCDF4",
                                          lock=threading.Lock())  # fmt: skip
            try:
                _char_encoded(ds).dump_to_store(store)
            finally:
                store.close()
    elif engine == "h5netcdf":
        from xarray.backends import H5NetCDFStore

        store = H5NetCDFStore.open(str(path), mode="w", lock=threading.Lock())
        try:
            _char_encoded(ds).dump_to_store(store)
        finally:
            store.close()
    else:
        raise ValueError(f"engine {engine!r}: use 'netcdf4' or 'h5netcdf'")


def _no_distributed_lock() -> Any:
    """A context in which xarray takes its file lock in this process.

    xarray picks a ``distributed.Lock`` whenever dask's global scheduler is a distributed
    client (one the caller left open, or a dead one a failed run left as the default); the
    lock then needs that scheduler, and a write fails when it is gone. Results files are
    written and read from NumPy arrays here, so the synchronous scheduler is always right.
    """
    import dask

    return dask.config.set(scheduler="synchronous")


def load_results(out_dir: str | os.PathLike) -> tuple[Any, Any]:
    """``(dataset, summary)`` from a results folder written by :func:`write_results`."""
    import pandas as pd

    folder = Path(out_dir)
    nc, pq = folder / EPISODES_FILE, folder / SUMMARY_FILE
    for f in (nc, pq):
        if not f.is_file():
            raise ResultsError(f"{f}: not found; run 'lossympc simulate ... --out {folder}'")
    try:
        with _no_distributed_lock():
            ds = _xr().load_dataset(nc, engine="h5netcdf")
    except ImportError as exc:
        raise ResultsError(f"cannot read {nc}: {exc} (h5netcdf needs h5py)") from None
    for name, var in ds.data_vars.items():  # character arrays decode to object arrays
        if var.dtype == object and var.size and isinstance(var.values.flat[0], str):
            ds[name] = var.copy(data=var.values.astype(str))
    summary = pd.read_parquet(pq)
    summary.attrs["columns"] = summary_columns(pq)
    return ds, summary
