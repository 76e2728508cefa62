"""Simulation results: ``DIR/episodes.nc`` (xarray, NetCDF4 via h5netcdf) and
``DIR/summary.parquet`` (one row per episode).

``episodes.nc`` has dimensions ``episode``, ``k`` (steps ``0..steps-1``), ``state``,
``input``, ``output`` and the per-step variables of :mod:`lossympc.sim.linear` (``x``,
``xhat``, ``xbar``, ``u``, ``y``, ``y_received``, ``u_received``, ``u_source``,
``feasible``, ``status``, ``solve_time``, ``step_time``) plus ``x_final``, ``xhat_final``
(the step after the last). Its attributes make it self-describing: ``scenario``,
``scheme``, ``seed``, ``steps``, ``N``, ``disturbance``, ``K``, ``L``, ``P``, ``Q``, ``R``,
``x0``, ``e0``, ``sensor``, ``actuator`` (JSON strings) and the sets the checks need, in
the sets-JSON form ``{"A": [[...]], "b": [...]}``: ``X``, ``U``, ``E`` (estimation error
bound, when the design has one), ``tube`` (S, or Z for tube MPC; ``tube_name`` says which)
and ``limit_set`` (an outer bound of ``E ⊕ S`` / ``Z``, Theorem 5, built from the facet
normals of each part; exact in 2-D).

Summary columns (all recomputed from the dataset by :func:`summarize`):
``episode``, ``seed``, ``sensor_drop_rate``, ``actuator_drop_rate``,
``max_state_excess`` (``max_k max(A_X x_k - b_X, 0)`` over ``x_0..x_steps``),
``max_input_excess`` (same for ``U``), ``infeasible_steps``,
``error_outside_E`` (steps with ``x - x̂ ∉ E`` over ``0..steps``; NA without E),
``dev_outside_S`` (steps with ``x̂ - x̄ ∉ S``, or ``x - x̄ ∉ Z`` for tube; NA for nominal;
steps without a nominal state are not counted), ``cost`` (``sum_k x'Qx + u'Ru``),
``final_distance`` (``||x_final||_2``) and ``converged`` (``x_final`` in ``limit_set``; NA
for nominal). Membership uses the absolute tolerance ``tol`` (default 1e-6, the QP
solver's feasibility tolerance) on rows normalized to unit length.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lossympc._atomic_io import check_output_dir, check_output_file, ensure_dir, mkstemp
from lossympc.errors import LossyMPCError

__all__ = [
    "EPISODES_FILE",
    "SUMMARY_FILE",
    "ResultsError",
    "episodes_dataset",
    "load_results",
    "set_from_attr",
    "summarize",
    "write_results",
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


class ResultsError(LossyMPCError, ValueError):
    """Results that cannot be written or read (message says which file and why)."""


def _xr() -> Any:
    import xarray as xr

    return xr


def _json(obj: Any) -> str:
    def default(o: Any) -> Any:
        if hasattr(o, "tolist"):
            return o.tolist()
        if hasattr(o, "A") and hasattr(o, "b"):
            return {"A": np.asarray(o.A).tolist(), "b": np.asarray(o.b).tolist()}
        raise TypeError(f"cannot write {type(o).__name__} to JSON")

    return json.dumps(obj, default=default)


def _set_json(P: Any) -> str:
    return _json({"A": np.asarray(P.A).tolist(), "b": np.asarray(P.b).tolist()})


def set_from_attr(ds: Any, name: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(A, b)`` of a set stored in the dataset's attributes, or None if absent."""
    text = ds.attrs.get(name, "")
    if not text:
        return None
    d = json.loads(text)
    A = np.asarray(d["A"], dtype=float).reshape(len(d["b"]), -1)
    return A, np.asarray(d["b"], dtype=float)


def _limit_set(parts: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    H = np.vstack([np.asarray(P.A, float) for P in parts])
    h = sum(np.asarray(P.support(H), float) for P in parts)
    return H, np.asarray(h)


def episodes_dataset(runs: Sequence[dict], scenario: Any, design: Any, seed: int) -> Any:
    """Stack episode dicts of :meth:`EpisodeRunner.run` into the ``episodes.nc`` dataset."""
    xr = _xr()
    if not runs:
        raise ResultsError("no episodes to store")
    first = runs[0]
    steps, n = first["x"].shape
    m, p = first["u"].shape[1], first["y"].shape[1]
    data: dict[str, Any] = {}
    for name, (inner, desc) in _STEP_VARS.items():
        arr = np.stack([r[name] for r in runs])
        dims = ("episode", "k") if inner is None else ("episode", "k", inner)
        data[name] = (dims, arr, {"description": desc})
    for name in ("x_final", "xhat_final"):
        data[name] = (("episode", "state"), np.stack([r[name] for r in runs]))
    coords = {
        "episode": np.array([r["episode"] for r in runs], dtype=np.int64),
        "k": np.arange(steps, dtype=np.int64),
        "state": np.arange(n, dtype=np.int64),
        "input": np.arange(m, dtype=np.int64),
        "output": np.arange(p, dtype=np.int64),
    }
    sets = design.sets
    tube_name = "Z" if design.scheme == "tube" else ("S" if "S" in sets else "")
    attrs: dict[str, Any] = {
        "title": "lossympc closed-loop episodes",
        "scenario": str(scenario.name),
        "scheme": str(design.scheme),
        "seed": int(seed),
        "steps": int(steps),
        "N": int(design.N),
        "disturbance": str(scenario.disturbance),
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
        "X": _set_json(design.X if design.X is not None else scenario.X),
        "U": _set_json(design.U if design.U is not None else scenario.U),
        "E": _set_json(sets["E"].set) if "E" in sets else "",
        "tube_name": tube_name,
        "tube": _set_json(sets[tube_name].set) if tube_name else "",
        "stream_rule": "np.random.SeedSequence([seed, episode]).spawn(4): sensor, actuator, w, v",
    }
    parts = [sets[k].set for k in ("E", tube_name) if k and k in sets]
    if parts:
        H, h = _limit_set(parts)
        attrs["limit_set"] = _json({"A": H, "b": h})
    else:
        attrs["limit_set"] = ""
    return xr.Dataset(data, coords=coords, attrs=attrs)


def _outside(points: np.ndarray, hrep: tuple[np.ndarray, np.ndarray], tol: float) -> np.ndarray:
    """``(..., d)`` points -> bool ``(...)``: outside ``{z : A z <= b + tol}``."""
    A, b = hrep
    return np.any(points @ A.T - b > tol, axis=-1)


def _excess(points: np.ndarray, hrep: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    A, b = hrep
    ex = points @ A.T - b
    return np.maximum(ex.max(axis=(-1, -2)), 0.0)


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
    else:
        cols["dev_outside_S"] = pd.array([pd.NA] * n_ep, "Int64")
    cols["cost"] = np.einsum("ekn,nm,ekm->e", x, Q, x) + np.einsum("ekn,nm,ekm->e", u, R, u)
    cols["final_distance"] = np.linalg.norm(xf, axis=1)
    lim = set_from_attr(ds, "limit_set")
    if lim is not None:
        cols["converged"] = pd.array(~_outside(xf, lim, tol), "boolean")
    else:
        cols["converged"] = pd.array([pd.NA] * n_ep, "boolean")
    return pd.DataFrame(cols)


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


def write_results(out_dir: str | os.PathLike, ds: Any, summary: Any) -> tuple[Path, Path]:
    """Write ``episodes.nc`` and ``summary.parquet`` into ``out_dir`` atomically.

    Both go to temporary files in ``out_dir`` first and are renamed only when both are
    complete; on any error the temporary files are removed and existing results stay.
    ``out_dir`` is created if its parent exists.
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
            ds.to_netcdf(t_nc, engine="h5netcdf")
        except ImportError as exc:
            raise ResultsError(f"cannot write {nc}: {exc} (h5netcdf needs h5py)") from None
        t_pq = _tmp(folder, SUMMARY_FILE)
        tmps.append(t_pq)
        summary.to_parquet(t_pq, engine="pyarrow", index=False)
        os.replace(t_nc, nc)
        os.replace(t_pq, pq)
    finally:
        for t in tmps:
            t.unlink(missing_ok=True)
    return nc, pq


def load_results(out_dir: str | os.PathLike) -> tuple[Any, Any]:
    """``(dataset, summary)`` from a results folder written by :func:`write_results`."""
    import pandas as pd

    folder = Path(out_dir)
    nc, pq = folder / EPISODES_FILE, folder / SUMMARY_FILE
    for f in (nc, pq):
        if not f.is_file():
            raise ResultsError(f"{f}: not found; run 'lossympc simulate ... --out {folder}'")
    try:
        ds = _xr().load_dataset(nc, engine="h5netcdf")
    except ImportError as exc:
        raise ResultsError(f"cannot read {nc}: {exc} (h5netcdf needs h5py)") from None
    return ds, pd.read_parquet(pq)
