"""The guarantees checked on the log of a network run (``episodes.nc`` of one episode).

:func:`check_run` reports, each with the steps where it failed:

- ``state`` / ``input``: ``x_k ∈ X`` (``k = 0..steps``), ``u_k ∈ U``;
- ``error_in_E``: ``x_k - x̂_k ∈ E`` on steps with a controller record (the others are
  counted as ``unknown``);
- ``dev_in_S_buffered``: ``x̂_k - x̄_k ∈ S`` on steps whose input came from the buffer or
  the terminal law (Theorem 3's claim for dropout steps); for tube MPC ``dev_in_Z``:
  ``x_k - x̄_k ∈ Z`` on every step with a nominal state;
- ``sc_pattern`` / ``ca_pattern``: the realized reception patterns — S-C: the controller
  used ``y_k``; C-A: the actuator received CTRL k in time — against the design's
  ``(τ, T)`` of each channel (:func:`~lossympc.control.design.channel_bounds`), with the
  steps that broke them (dropout steps beyond ``T``, receptions of a run shorter than
  ``τ``);
- ``deadline_misses``, ``late_packets``, ``late_measurements``: steps the plant started
  after its deadline, CTRL packets that came after theirs, measurements the link passed
  that reached the service after it had solved their step without them; and
  ``missing_packets``: steps whose CTRL packet never came though the C-A link would have
  passed it (service down, too slow to answer, or infeasible).

Membership uses the tolerance of :mod:`lossympc.sim.results` (1e-6 on normalized rows).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from lossympc.sim.results import DEFAULT_TOL, set_from_attr

__all__ = ["bound_breaks", "check_run"]


def _steps(mask: np.ndarray) -> list[int]:
    return [int(i) for i in np.flatnonzero(mask)]


def _outside(points: np.ndarray, hrep: tuple[np.ndarray, np.ndarray], tol: float) -> np.ndarray:
    A, b = hrep
    norms = np.linalg.norm(A, axis=1)
    return np.any((points @ A.T - b) / norms > tol, axis=-1)


def bound_breaks(received: np.ndarray, tau: int, T: int) -> list[int]:
    """Steps of ``received`` (bool, True = received) that break ``(tau, T)``: every dropout
    step after the ``T``-th of its run, and every reception of a run that is followed by a
    dropout and shorter than ``tau``; empty iff ``channels.respects_bounds`` holds."""
    r = np.asarray(received, dtype=bool)
    bad: list[int] = []
    i = 0
    while i < r.size:
        j = i
        while j < r.size and r[j] == r[i]:
            j += 1
        if not r[i] and j - i > T:
            bad.extend(range(i + T, j))
        if r[i] and j < r.size and j - i < tau:
            bad.extend(range(i, j))
        i = j
    return bad


def check_run(ds: Any, scenario: Any, design: Any, tol: float = DEFAULT_TOL) -> dict[str, Any]:
    """The checks of the module docstring on episode 0 of ``ds``; each entry has ``ok`` and
    ``steps`` (where it failed) or the pattern's bounds."""
    from lossympc.control.design import DesignError, channel_bounds

    e = ds.isel(episode=0)
    x = np.vstack([e["x"].values, e["x_final"].values[None, :]])
    u = e["u"].values
    xhat = e["xhat"].values
    xbar = e["xbar"].values
    out: dict[str, Any] = {}
    X, U = set_from_attr(ds, "X"), set_from_attr(ds, "U")
    bad_x = _outside(x, X, tol)
    bad_u = _outside(u, U, tol)
    out["state"] = {"ok": not bad_x.any(), "steps": _steps(bad_x)}
    out["input"] = {"ok": not bad_u.any(), "steps": _steps(bad_u)}
    known = np.isfinite(xhat).all(axis=1)
    out["unknown"] = {"steps": int((~known).sum())}
    E = set_from_attr(ds, "E")
    if E is not None:
        err = np.where(known[:, None], x[:-1] - np.nan_to_num(xhat), 0.0)
        bad = _outside(err, E, tol) & known
        out["error_in_E"] = {"ok": not bad.any(), "steps": _steps(bad)}
    S = set_from_attr(ds, "tube")
    if S is not None and ds.attrs.get("tube_name") == "S":
        src = e["u_source"].values.astype(str)
        buffered = np.isin(src, ("buffer", "terminal")) & known & np.isfinite(xbar).all(axis=1)
        dev = np.where(buffered[:, None], np.nan_to_num(xhat - xbar), 0.0)
        bad = _outside(dev, S, tol) & buffered
        out["dev_in_S_buffered"] = {
            "ok": not bad.any(), "steps": _steps(bad), "checked": int(buffered.sum())
        }
    elif S is not None and ds.attrs.get("tube_name") == "Z":
        have = np.isfinite(xbar).all(axis=1)
        bad = _outside(np.where(have[:, None], np.nan_to_num(x[:-1] - xbar), 0.0), S, tol) & have
        out["dev_in_Z"] = {"ok": not bad.any(), "steps": _steps(bad), "checked": int(have.sum())}
    for name, which, var in (("sc_pattern", "sensor", "y_received"),
                             ("ca_pattern", "actuator", "u_received")):
        spec = getattr(scenario, which)
        pattern = e[var].values.astype(bool)
        try:
            tau, T = channel_bounds(spec, which)
        except DesignError:
            out[name] = {"ok": None, "bounds": None, "steps": [],
                         "drop_rate": float(1 - pattern.mean())}
            continue
        breaks = bound_breaks(pattern, tau, T)
        out[name] = {"ok": not breaks, "bounds": [tau, T], "steps": breaks,
                     "drop_rate": float(1 - pattern.mean())}
    if "deadline_miss" in e:
        out["deadline_misses"] = {"steps": _steps(e["deadline_miss"].values.astype(bool))}
    if "ctrl_late" in e:
        out["late_packets"] = {"steps": _steps(e["ctrl_late"].values.astype(bool))}
    if "ctrl_missing" in e:
        out["missing_packets"] = {"steps": _steps(e["ctrl_missing"].values.astype(bool))}
    if "sc_link" in e and "controller_record" in e:
        rec = e["controller_record"].values.astype(bool)
        lost = e["sc_link"].values.astype(bool) & rec & ~e["y_received"].values.astype(bool)
        out["late_measurements"] = {"steps": _steps(lost)}
    out["ok"] = all(v.get("ok") is not False for v in out.values() if isinstance(v, dict))
    return out
