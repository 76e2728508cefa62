"""Chapter 3's experiments as library calls, for the report and for users checking a claim.

* :func:`fly`: one quadrotor scenario (built-in name or TOML path, ``--set``-style overrides)
  through :func:`~lossympc.sim.quadrotor_scenario.run_quadrotor_scenario`; returns a
  :class:`Flight` whose Dataset also carries ``euler_ff``, the feed-forward attitude of the
  reference's acceleration (what the reference-angle fluctuation is measured against), and
  whose ``error`` holds the offline design's message when the scheme has no design.
* :func:`bisect_tube_wind_bound`: the largest ``T_d bar`` at which tube MPC "stays feasible"
  over a regulation flight, by bisection on flights.
* :func:`design_wind_limits`: the largest ``T_d bar`` at which the tube design exists, per
  reading of ``wind.entry`` and ε (:func:`lossympc.control.quadrotor_design.max_wind_bound`).
* :func:`tube_gain_analysis`: dlqr's tube gain beside a quoted one
  (:mod:`lossympc.control.gain_fit`).
* :func:`loop_parameters`: the values of the loop's parameters the thesis does not state
  (sliding-mode gains, Lyapunov MPC's λ_p, c_p and weights, wind draw, vehicle limits).

Nothing here draws or writes files; :mod:`lossympc.report.ch3` reads these results.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lossympc._xarray import xr
from lossympc.control.design import DesignError
from lossympc.control.gain_fit import tube_gain_analysis
from lossympc.control.lyapunov_mpc import LyapunovMPC
from lossympc.control.quadrotor_design import max_wind_bound
from lossympc.models.quadrotor import (
    QuadrotorLimits,
    QuadrotorParams,
    thrust_attitude_from_acceleration,
)
from lossympc.models.wind import DEFAULT_FREQUENCY_RANGE, DEFAULT_N_SINES
from lossympc.scenarios import load_scenario
from lossympc.sim.quadrotor_scenario import inner_of, reference_of, run_quadrotor_scenario

__all__ = [
    "Flight",
    "bisect_tube_wind_bound",
    "design_wind_limits",
    "feedforward_attitude",
    "fly",
    "loop_parameters",
    "tube_gain_analysis",
]


@dataclass
class Flight:
    """One flown (or not flown) quadrotor scenario.

    ``ds``: the episode Dataset of :func:`lossympc.sim.quadrotor.simulate` plus ``euler_ff``
    (k, axis; rad), or None when the offline design fails (``error`` then holds its
    message); ``summary``: :func:`run_quadrotor_scenario`'s flat dict (empty when not
    flown); ``scenario``: the loaded :class:`~lossympc.scenarios.quadrotor.QuadrotorScenario`;
    ``wall``: seconds this call took.
    """

    name: str
    overrides: tuple[str, ...]
    scenario: Any
    ds: xr.Dataset | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    wall: float = 0.0

    @property
    def ok(self) -> bool:
        """The design exists and the flight ran."""
        return self.ds is not None

    @property
    def failed(self) -> bool:
        """Design failed, an outer OCP was infeasible, or the state diverged."""
        if not self.ok:
            return True
        s = self.summary
        return not (math.isnan(s["first_infeasible_time"]) and math.isnan(s["diverged_time"]))

    def get(self, key: str) -> float:
        """A number of ``summary`` as a float (NaN when absent, e.g. not flown)."""
        return float(self.summary.get(key, math.nan))


def feedforward_attitude(acc: np.ndarray, psi: float = 0.0,
                         params: QuadrotorParams | None = None) -> np.ndarray:  # fmt: skip
    """``(φ, θ, ψ)`` (rad) that produce the inertial acceleration ``acc`` (..., 3) m/s² under
    (3.11) at yaw ``psi``: the attitude a reference needs by itself, shape ``acc.shape``."""
    _, phi, theta = thrust_attitude_from_acceleration(acc, psi, params)
    return np.stack([phi, theta, np.full_like(phi, psi)], axis=-1)


def fly(name: str, overrides: Sequence[str] = ()) -> Flight:
    """Load scenario ``name`` with ``overrides`` (``"key=value"`` strings, as
    ``lossympc simulate --set``) and fly it once.

    Returns a :class:`Flight`; a scheme whose offline design fails (e.g. tube MPC whose
    ``K Z`` does not fit in ``U``) is returned with ``ds = None`` and the design's message,
    never raised.  Raises :class:`~lossympc.errors.ScenarioError` for a bad scenario or
    override.
    """
    sc = load_scenario(name, list(overrides))
    flight = Flight(name, tuple(overrides), sc)
    t0 = time.perf_counter()
    try:
        ds, flight.summary = run_quadrotor_scenario(sc)
    except DesignError as exc:
        flight.error = str(exc)
    else:
        acc = reference_of(sc)(ds["t"].values).a
        ff = feedforward_attitude(acc)
        ds["euler_ff"] = (("k", "axis"), ff, {
            "units": "rad", "description": "feed-forward attitude of the reference's "
            "acceleration under (3.11), yaw 0"})  # fmt: skip
        flight.ds = ds
    flight.wall = time.perf_counter() - t0
    return flight


def bisect_tube_wind_bound(
    lo: float = 0.0, hi: float = 2.5, tol: float = 0.02, duration: float = 10.0,
    overrides: Sequence[str] = (), name: str = "thesis-ch3-regulation",
) -> dict[str, Any]:  # fmt: skip
    """Largest ``wind.bound`` at which tube MPC *stays feasible* over a ``duration`` s flight
    of ``name`` (default section 3.4.1's regulation), by bisection on ``[lo, hi]`` to ``tol``.

    *Stays feasible*: the tube design exists (Assumption 3) and no outer OCP is infeasible
    and the state does not diverge.  ``hi`` is flown first; if it stays feasible it is the
    answer.  ``lo`` is never flown (the tube needs a positive bound).  The wind shape is the
    scenario's draw, scaled to each bound.

    Returns
    -------
    dict
        ``largest_feasible``, ``smallest_infeasible`` (inf when ``hi`` stays feasible),
        ``evaluations`` (one row per flight, in order: ``T_d bar``, ``stays feasible``,
        ``why``, ``seconds``), ``duration``, ``tol``.
    """
    if not (hi > lo >= 0 and tol > 0):
        raise ValueError(f"need 0 <= lo < hi and tol > 0; got lo={lo!r}, hi={hi!r}, tol={tol!r}")
    evals: list[dict[str, Any]] = []

    def feasible(bound: float) -> bool:
        f = fly(name, ["control.scheme=tube", f"wind.bound={bound!r}",
                       f"simulation.duration={duration!r}", *overrides])  # fmt: skip
        if not f.ok:
            why = "design fails: " + " ".join(f.error.split())
        elif not math.isnan(f.get("first_infeasible_time")):
            why = f"OCP infeasible at {f.get('first_infeasible_time'):.2f} s"
        elif not math.isnan(f.get("diverged_time")):
            why = f"diverged at {f.get('diverged_time'):.2f} s"
        else:
            why = "design exists, every OCP feasible"
        good = not f.failed
        evals.append({"T_d bar": bound, "stays feasible": "yes" if good else "no", "why": why,
                      "seconds": round(f.wall, 2)})  # fmt: skip
        return good

    lo, hi = float(lo), float(hi)
    top_ok = feasible(hi)
    if top_ok:
        lo = hi
    else:
        while hi - lo > tol:
            mid = 0.5 * (lo + hi)
            if feasible(mid):
                lo = mid
            else:
                hi = mid
    return {"largest_feasible": lo, "smallest_infeasible": math.inf if top_ok else hi,
            "evaluations": evals, "duration": float(duration), "tol": float(tol)}  # fmt: skip


def design_wind_limits(
    readings: Sequence[tuple[str, float | None]] = (("inputs", None), ("thrust", None)),
    tol: float = 1e-3, overrides: Sequence[str] = (), name: str = "thesis-ch3-regulation",
) -> list[dict[str, Any]]:  # fmt: skip
    """Largest ``T_d bar`` for which the tube design of scenario ``name`` exists (Assumption
    3), per ``(wind.entry, ε)`` in ``readings`` (ε None: the scenario's ``control.tube_eps``),
    bracketed to ``tol``.

    Returns
    -------
    list of dict
        One per reading: ``entry``, ``eps``, ``largest_feasible``, ``smallest_infeasible``
        (N under ``"thrust"``, input-channel units under ``"inputs"``), ``evaluations``
        (designs tried), ``seconds``.
    """
    sc = load_scenario(name, list(overrides))
    out = []
    for entry, eps in readings:
        t0 = time.perf_counter()
        r = max_wind_bound(sc, entry, eps=eps, tol=tol)
        out.append({"entry": entry, "eps": float(r.eps),
                    "largest_feasible": float(r.largest_feasible),
                    "smallest_infeasible": float(r.smallest_infeasible),
                    "evaluations": len(r.evaluations),
                    "seconds": round(time.perf_counter() - t0, 2)})  # fmt: skip
    return out


def loop_parameters(name: str = "thesis-ch3-tracking",
                    overrides: Sequence[str] = ()) -> dict[str, Any]:  # fmt: skip
    """The chapter 3 loop's parameters that the thesis does not state, as a run of scenario
    ``name`` uses them (JSON-friendly).

    Returns
    -------
    dict
        ``N`` (horizon, outer periods), ``seed``, ``wind_entry``, ``tube_eps``,
        ``kinematics``, ``reference_mode``, ``smc`` (``lam``, ``c``, ``k``: (3,) lists,
        the sliding-mode gains λ_q, c_q and switching gain; ``boundary``), ``lyapunov``
        (``lam_p``, ``c_p``,
        ``Q``, ``R_q`` diagonals, ``R_T``), ``wind`` (``n_sines``, ``frequency_range`` rad/s),
        ``vehicle`` (``mass`` kg, ``g`` m/s², ``K_T`` 1/kg, ``thrust_dev`` N, ``angle_ref``
        rad, ``u_T_bound`` = thrust_dev / (m K_T), the tube's bound on ``u_T``).
    """
    sc = load_scenario(name, list(overrides))
    att = inner_of(sc)
    lyap = LyapunovMPC(0.02, 2)  # its weights: the schema does not expose them
    params = QuadrotorParams()
    return {
        "N": int(sc.N),
        "seed": int(sc.seed),
        "wind_entry": sc.wind_entry,
        "tube_eps": float(sc.tube_eps),
        "kinematics": sc.kinematics,
        "reference_mode": sc.reference_mode,
        "smc": {"lam": att.lam.tolist(), "c": att.c.tolist(), "k": att.k.tolist(),
                "boundary": float(att.boundary), "frame": att.frame},
        "lyapunov": {"lam_p": float(sc.lambda_p), "c_p": float(sc.c_p),
                     "Q": np.diag(lyap.Q).tolist(), "R_q": np.diag(lyap.R_q).tolist(),
                     "R_T": float(lyap.R_T)},
        "wind": {"n_sines": int(DEFAULT_N_SINES),
                 "frequency_range": [float(v) for v in DEFAULT_FREQUENCY_RANGE]},
        "vehicle": {"mass": float(params.mass), "g": float(params.g), "K_T": float(params.K_T),
                    "thrust_dev": float(QuadrotorLimits().thrust_dev),
                    "angle_ref": [float(v) for v in sc.angle_limits],
                    "u_T_bound": float(QuadrotorLimits().thrust_dev
                                       / (params.mass * params.K_T))},
    }  # fmt: skip
