"""Chapter 3 metrics: small functions of one flight's Dataset
(:func:`lossympc.sim.ch3_experiments.fly`).

* *settling time*: the time after which ``||p - p^r||`` stays within 10 % of its initial
  value (NaN when it never does or the run diverged).
* *late RMS*: RMS of the position / velocity error per axis group over ``t >= T/2``.
* *late velocity fluctuation*: the same for the velocity minus its centred 1 s moving
  average, so a slow convergence that is still under way (conventional MPC) does not count
  as fluctuation; only samples whose whole window was flown count.
* *reference-angle fluctuation*: peak-to-peak, over outer updates in a window, of the
  reference roll/pitch minus the feed-forward attitude ``euler_ff`` that produces the
  reference acceleration of (3.41) (so the circle's own, smooth attitude does not count);
  the larger of roll and pitch.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from lossympc._xarray import xr

__all__ = ["final_error", "flight_metrics", "fluctuation", "last_infeasible_time",
           "late_fluctuation", "late_rms", "settle_time", "windows"]  # fmt: skip


def _ok(ds: xr.Dataset) -> np.ndarray:
    return np.isfinite(ds["p"].values).all(axis=1)


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else math.nan


def settle_time(ds: xr.Dataset, fraction: float = 0.1) -> float:
    """Time (s) after which ``||p - p^r||`` stays within ``fraction`` of its initial value."""
    t, ok = ds["t"].values, _ok(ds)
    dist = np.linalg.norm(ds["p"].values - ds["p_ref"].values, axis=1)
    big = np.flatnonzero(~(dist[ok] <= fraction * dist[0]))
    if big.size == 0:
        return 0.0
    if big[-1] + 1 < int(ok.sum()) and math.isnan(ds.attrs.get("diverged_time", math.nan)):
        return float(t[ok][big[-1] + 1])
    return math.nan


def late_rms(ds: xr.Dataset, var: str, cols: list[int]) -> float:
    """RMS of ``var - var_ref`` (``var`` is ``"p"`` or ``"v"``) over the axes ``cols`` and
    ``t >= T/2``."""
    t, ok = ds["t"].values, _ok(ds)
    late = ok & (t >= float(ds.attrs["duration"]) / 2)
    e = (ds[var].values - ds[f"{var}_ref"].values)[late][:, cols]
    return float(np.sqrt(np.mean(e**2))) if e.size else math.nan


def late_fluctuation(ds: xr.Dataset, cols: list[int], span: float = 1.0) -> float:
    """RMS (m/s) over ``t >= T/2`` and the axes ``cols`` of ``v`` minus its centred
    moving average over ``span`` s (odd number of samples); NaN when no sample qualifies."""
    t, ok = ds["t"].values, _ok(ds)
    n = len(t)
    dt = float(t[1] - t[0]) if n > 1 else math.nan
    w = int(round(span / dt)) // 2 * 2 + 1 if n > 1 else 0
    if not 1 < w <= n:
        return math.nan
    v = ds["v"].values[:, cols]
    kernel = np.ones(w) / w
    trend = np.stack([np.convolve(v[:, j], kernel, mode="same") for j in range(v.shape[1])], 1)
    h = w // 2
    inside = np.zeros(n, bool)
    inside[h:n - h] = True
    window_ok = np.convolve(ok.astype(float), np.ones(w), mode="same") == w  # all flown
    sel = inside & window_ok & (t >= float(ds.attrs["duration"]) / 2)
    dev = (v - trend)[sel]
    return float(np.sqrt(np.mean(dev**2))) if dev.size else math.nan


def windows(T: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Early ``[0, min(10, T/2))`` and late ``[max(T - 10, T/2), T)`` windows of a ``T`` s run."""
    return (0.0, min(10.0, T / 2)), (max(T - 10.0, T / 2), T)


def fluctuation(ds: xr.Dataset, window: tuple[float, float]) -> float:
    """Reference-angle fluctuation (rad) over outer updates with ``window[0] <= t <
    window[1]`` (module docstring); NaN with fewer than two updates there."""
    t = ds["t"].values
    upd = ds["outer_update"].values & _ok(ds)
    dev = (ds["euler_ref"].values - ds["euler_ff"].values)[upd][:, :2]
    sel = (t[upd] >= window[0]) & (t[upd] < window[1])
    return float(np.ptp(dev[sel], axis=0).max()) if sel.sum() > 1 else math.nan


def last_infeasible_time(ds: xr.Dataset) -> float:
    """Time (s) of the last infeasible outer solve (NaN: every solve feasible)."""
    bad = ds["outer_update"].values & ~ds["feasible"].values & _ok(ds)
    return float(ds["t"].values[bad][-1]) if bad.any() else math.nan


def final_error(ds: xr.Dataset, span: float = 1.0) -> float:
    """Mean ``||p - p^r||`` (m) over the last ``span`` s flown (NaN when nothing was)."""
    t, ok = ds["t"].values, _ok(ds)
    if not ok.any():
        return math.nan
    sel = ok & (t >= t[ok][-1] - span + 1e-9)
    return float(np.linalg.norm(ds["p"].values[sel] - ds["p_ref"].values[sel], axis=1).mean())


def flight_metrics(ds: xr.Dataset) -> dict[str, float]:
    """Every derived number the chapter 3 tables and claims read from one flight:
    ``settle_time``, ``late_rms_{xy,z,vxy,vz}``, ``late_fluct_{vxy,vz}``,
    ``fluct_early``/``fluct_late`` (:func:`windows`), ``fluct_from_1s`` (1 s to
    ``min(10, T)``), ``yaw_max``, ``rms_after_5s``, ``max_ref_angle_0.2s`` (largest |φʳ|,
    |θʳ| in the first 0.2 s), ``last_infeasible_time`` and ``final_error`` (mean ‖p − pʳ‖
    over the last second)."""
    t, ok = ds["t"].values, _ok(ds)
    err = ds["p"].values - ds["p_ref"].values
    T = float(ds.attrs["duration"])
    out: dict[str, Any] = {"settle_time": settle_time(ds)}
    for name, cols in (("xy", [0, 1]), ("z", [2])):
        out[f"late_rms_{name}"] = late_rms(ds, "p", cols)
        out[f"late_rms_v{name}"] = late_rms(ds, "v", cols)
        out[f"late_fluct_v{name}"] = late_fluctuation(ds, cols)
    early, late = windows(T)
    out["fluct_early"] = fluctuation(ds, early)
    out["fluct_late"] = fluctuation(ds, late)
    out["fluct_from_1s"] = fluctuation(ds, (1.0, min(10.0, T)))
    out["yaw_max"] = float(np.max(np.abs(ds["euler"].values[ok, 2]))) if ok.any() else math.nan
    out["rms_after_5s"] = _rms(err[ok & (t >= 5.0)])
    first = ok & (t < 0.2)
    out["max_ref_angle_0.2s"] = (float(np.max(np.abs(ds["euler_ref"].values[first, :2])))
                                 if first.any() else math.nan)  # fmt: skip
    out["last_infeasible_time"] = last_infeasible_time(ds)
    out["final_error"] = final_error(ds)
    return out
