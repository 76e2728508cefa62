"""Chapter 3 reproduced: section 3.4's runs, Figures 3.2-3.12 equivalents, tables and claims.

Every run is a built-in quadrotor scenario with ``--set``-style overrides
(``thesis-ch3-regulation`` for 3.4.1, ``thesis-ch3-tracking`` for 3.4.2-3.4.3), run by
:func:`lossympc.sim.quadrotor_scenario.run_quadrotor_scenario`.  A scheme whose offline design
fails (tube MPC when ``K Z`` does not fit in ``U``) is reported with the design's message.

Definitions used in the tables and claims:

* *stays feasible* (tube bisection): the tube design exists (Assumption 3 holds) and, over the
  3.4.1 regulation run, no OCP is infeasible and the state does not diverge; the largest such
  ``T_d bar`` is bracketed by bisection on ``[0, 2.5]`` (``0`` itself is not run: the tube
  needs a positive bound; the wind shape is the same draw for every bound, scaled).
* *reference-angle fluctuation*: peak-to-peak, over outer updates in a window, of the
  reference roll/pitch minus the feed-forward attitude that produces the reference
  acceleration of (3.41) (so the circle's own, smooth attitude does not count); the larger of
  roll and pitch.
* *settling time* (regulation): the time after which ``||p - p^r||`` stays within 10 % of its
  initial value.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from ..control.attitude import SlidingModeAttitude
from ..control.design import DesignError
from ..control.lyapunov_mpc import LyapunovMPC
from ..control.quadrotor_outer import CircleReference, HoverReference, Reference
from ..models.lti import dlqr
from ..models.quadrotor import (
    QuadrotorLimits,
    QuadrotorParams,
    linear_discrete,
    thrust_attitude_from_acceleration,
)
from ..models.wind import DEFAULT_FREQUENCY_RANGE, DEFAULT_N_SINES
from ..scenarios import load_scenario
from ..sim.quadrotor_scenario import run_quadrotor_scenario
from .html import Claim, Report
from .progress import quiet

__all__ = ["FULL", "QUICK", "THESIS_K", "Ch3Config", "run_ch3"]

SCHEMES = ("nominal", "tube", "lyapunov")
LABEL = {"nominal": "conventional", "tube": "tube", "lyapunov": "Lyapunov"}
COLOR = {"nominal": "tab:blue", "tube": "tab:red", "lyapunov": "tab:green"}
#: The tube gain quoted in section 3.4.1 (nonzero entries: x, y, z axes).
THESIS_K = (-5.0333, -5.1343, 5.0333, 5.1343, -1.4141, -1.4563)
_REG_FIGS = {0.005: "3.2", 0.5: "3.3", 1.9: "3.4"}
_TRACK_FIGS = {1: ("3.5", "3.6"), 3: ("3.7", "3.8"), 5: ("3.9", "3.10"), 20: ("3.11", "3.12")}
_AXES = ("x", "y", "z")
_P0_NORM = math.hypot(0.5, 0.3)  # |p0| of section 3.4.1
_ANGLES = ("roll φ", "pitch θ", "yaw ψ")


@dataclass(frozen=True)
class Ch3Config:
    """What :func:`run_ch3` runs.  Durations in seconds of simulated time."""

    regulation_bounds: tuple[float, ...] = (0.005, 0.5, 1.9)
    regulation_duration: float = 10.0
    tracking_ratios: tuple[int, ...] = (1, 3, 5, 20)
    tracking_duration: float = 60.0
    schemes: tuple[str, ...] = SCHEMES
    bisect_range: tuple[float, float] = (0.0, 2.5)
    bisect_tol: float = 0.02
    bisect_duration: float | None = None  # None: regulation_duration
    diagnostics: bool = True  # tube at ratio 1 with perfect attitude (cause of its failure)
    diagnostic_duration: float = 20.0
    overrides: tuple[str, ...] = ()  # extra --set overrides for every run (e.g. control.N=10)
    dpi: int = 90
    steady_wind_duration: float | None = None  # s; None: no steady-wind section (issue 14)


FULL = Ch3Config(steady_wind_duration=10.0)
QUICK = Ch3Config(regulation_duration=5.0, tracking_duration=15.0, bisect_tol=0.16,
                  diagnostic_duration=5.0, steady_wind_duration=5.0)  # fmt: skip


@dataclass
class _Run:
    case: str  # "regulation" | "tracking" | "diagnostic"
    scheme: str
    bound: float
    ratio: int
    duration: float
    ds: xr.Dataset | None = None
    summary: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    extra: dict[str, float] = field(default_factory=dict)
    wall: float = 0.0

    @property
    def ok(self) -> bool:
        return self.ds is not None

    @property
    def failed(self) -> bool:
        """Design failed, an OCP was infeasible, or the state diverged."""
        if not self.ok:
            return True
        s = self.summary
        return not (math.isnan(s["first_infeasible_time"]) and math.isnan(s["diverged_time"]))

    def get(self, key: str) -> float:
        if key in self.extra:
            return self.extra[key]
        return float(self.summary.get(key, math.nan))


# ----------------------------------------------------------------------------- running
def _run(name: str, case: str, scheme: str, bound: float, ratio: int, duration: float,
         overrides: Sequence[str]) -> _Run:  # fmt: skip
    sets = [f"control.scheme={scheme}", f"wind.bound={bound!r}", f"simulation.ratio={ratio}",
            f"simulation.duration={duration!r}", *overrides]  # fmt: skip
    sc = load_scenario(name, sets)
    run = _Run(case, scheme, bound, ratio, duration)
    t0 = time.perf_counter()
    try:
        run.ds, run.summary = run_quadrotor_scenario(sc)
    except DesignError as exc:
        run.error = str(exc)
    run.wall = time.perf_counter() - t0
    if run.ds is not None:
        run.extra = _metrics(run.ds, sc.setup)
    return run


def _windows(T: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """Early ``[0, min(10, T/2))`` and late ``[max(T - 10, T/2), T)`` windows."""
    return (0.0, min(10.0, T / 2)), (max(T - 10.0, T / 2), T)


def _metrics(ds: xr.Dataset, setup: str) -> dict[str, float]:
    """Settling time, late-phase RMS per axis, angle fluctuation, yaw amplitude."""
    t = ds["t"].values
    ok = np.isfinite(ds["p"].values).all(axis=1)
    err = ds["p"].values - ds["p_ref"].values
    dist = np.linalg.norm(err, axis=1)
    out: dict[str, float] = {}
    big = np.flatnonzero(~(dist[ok] <= 0.1 * dist[0]))
    n_ok = int(ok.sum())
    if big.size == 0:
        out["settle_time"] = 0.0
    elif big[-1] + 1 < n_ok and math.isnan(ds.attrs.get("diverged_time", math.nan)):
        out["settle_time"] = float(t[ok][big[-1] + 1])
    else:
        out["settle_time"] = math.nan
    T = float(ds.attrs["duration"])
    late = ok & (t >= T / 2)
    verr = ds["v"].values - ds["v_ref"].values
    for name, cols in (("xy", [0, 1]), ("z", [2])):
        e, ev = err[late][:, cols], verr[late][:, cols]
        out[f"late_rms_{name}"] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
        out[f"late_rms_v{name}"] = float(np.sqrt(np.mean(ev**2))) if ev.size else math.nan
    # fluctuation of the reference attitude about the feed-forward attitude
    upd = ds["outer_update"].values & ok
    acc = reference_of_ds(ds)(t[upd]).a
    _, phi_ff, theta_ff = thrust_attitude_from_acceleration(acc)
    dev = ds["euler_ref"].values[upd][:, :2] - np.stack([phi_ff, theta_ff], axis=-1)
    for label, (a, b) in zip(("early", "late"), _windows(T), strict=True):
        sel = (t[upd] >= a) & (t[upd] < b)
        out[f"fluct_{label}"] = float(np.ptp(dev[sel], axis=0).max()) if sel.sum() > 1 else (
            math.nan)  # fmt: skip
    out["yaw_max"] = float(np.max(np.abs(ds["euler"].values[ok, 2]))) if n_ok else math.nan
    out["rms_after_5s"] = _rms(err[ok & (t >= 5.0)])
    if setup == "tracking":
        first = ok & (t < 0.2)
        out["max_ref_angle_0.2s"] = float(np.max(np.abs(ds["euler_ref"].values[first, :2])))
    return out


def reference_of_ds(ds: xr.Dataset) -> Reference:
    """The reference a run tracked (from its ``setup`` attribute)."""
    return CircleReference() if ds.attrs.get("setup") == "tracking" else HoverReference()


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) if len(e) else math.nan


def _bisect(cfg: Ch3Config) -> dict[str, Any]:
    """Largest ``T_d bar`` at which tube MPC stays feasible (module docstring)."""
    lo, hi = (float(v) for v in cfg.bisect_range)
    duration = cfg.bisect_duration or cfg.regulation_duration
    evals: list[dict[str, Any]] = []

    def feasible(bound: float) -> bool:
        r = _run("thesis-ch3-regulation", "bisection", "tube", bound, 1, duration,
                 cfg.overrides)  # fmt: skip
        if not r.ok:
            why = "design fails: " + _short(r.error)
        elif not math.isnan(r.get("first_infeasible_time")):
            why = f"OCP infeasible at {r.get('first_infeasible_time'):.2f} s"
        elif not math.isnan(r.get("diverged_time")):
            why = f"diverged at {r.get('diverged_time'):.2f} s"
        else:
            why = "design exists, every OCP feasible"
        good = r.ok and not r.failed
        evals.append({"T_d bar": bound, "stays feasible": "yes" if good else "no", "why": why,
                      "seconds": round(r.wall, 2)})  # fmt: skip
        return good

    top_ok = feasible(hi)
    if top_ok:
        lo = hi
    else:
        while hi - lo > cfg.bisect_tol:
            mid = 0.5 * (lo + hi)
            if feasible(mid):
                lo = mid
            else:
                hi = mid
    return {"largest_feasible": lo, "smallest_infeasible": math.inf if top_ok else hi,
            "evaluations": evals, "duration": duration, "tol": cfg.bisect_tol}  # fmt: skip


def _short(msg: str, n: int = 0) -> str:
    """``msg`` on one line, whole: the report's tables wrap long cells, they never cut them
    (``n`` is kept for callers and ignored)."""
    return " ".join(msg.split())


# ----------------------------------------------------------------------------- gains
def _axis_gain(b: float, r: float, dt: float = 0.02, q: float = 10.0) -> np.ndarray:
    """dlqr gain of one axis ``[p, v]`` with input gain ``b`` (ZOH), ``Q = q I``, ``R = r``."""
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = b * np.array([[dt * dt / 2], [dt]])
    return dlqr(A, B, q * np.eye(2), np.array([[r]]))[0][0]


def _gains(params: QuadrotorParams) -> dict[str, Any]:
    """dlqr's K at 0.02 s (Q = 10 I, R = 0.001 I) beside the thesis', and what z needs."""
    from scipy.optimize import brentq, least_squares

    A, B = linear_discrete(0.02, params)
    K = dlqr(A, B, 10.0 * np.eye(6), 0.001 * np.eye(3))[0]
    ours = [K[0, 0], K[0, 1], K[1, 2], K[1, 3], K[2, 4], K[2, 5]]
    target = np.array(THESIS_K[4:])
    fit = least_squares(lambda z: _axis_gain(math.exp(z[0]), math.exp(z[1])) - target,
                        [0.0, math.log(1e-3)], xtol=1e-14, ftol=1e-14)  # fmt: skip
    b_fit, r_fit = (math.exp(v) for v in fit.x)
    b_t = params.K_T
    r_pos = math.exp(brentq(lambda lr: _axis_gain(b_t, math.exp(lr))[0] - target[0], -10, 10))
    b_r = least_squares(lambda z: _axis_gain(math.exp(z[0]), 1e-3) - target, [math.log(30.0)])
    b_r = math.exp(b_r.x[0])
    return {
        "K": K.tolist(),
        "ours": [float(v) for v in ours],
        "thesis": list(THESIS_K),
        "z_fit": {"b_z": b_fit, "R_z": r_fit, "gain": _axis_gain(b_fit, r_fit).tolist()},
        "z_at_KT": {"b_z": b_t, "R_z": r_pos, "gain": _axis_gain(b_t, r_pos).tolist()},
        "z_at_R": {"b_z": b_r, "R_z": 1e-3, "gain": _axis_gain(b_r, 1e-3).tolist()},
    }


# ----------------------------------------------------------------------------- figures
def _save(fig: Any, out: Path, name: str, plt: Any, dpi: int) -> str:
    fig.tight_layout()
    fig.savefig(out / "figures" / name, dpi=dpi)
    plt.close(fig)
    return f"figures/{name}"


def _mark(ax: Any, run: _Run) -> None:
    t_inf = run.get("first_infeasible_time")
    t_div = run.get("diverged_time")
    if not math.isnan(t_inf):
        ax.axvline(t_inf, color="k", ls=":", lw=0.8)
    if not math.isnan(t_div):
        ax.axvline(t_div, color="m", ls="--", lw=0.8)


def _why_blank(runs: list[_Run]) -> str:
    """Caption sentences for what a figure of ``runs`` does not show, and why (empty panels
    of failed designs, curves that stop at a divergence, the marker lines)."""
    notes = []
    for run in runs:
        name = LABEL[run.scheme]
        if not run.ok:
            notes.append(f"{name}: no curve, the offline design fails (message in the table)")
            continue
        t_div, t_inf = run.get("diverged_time"), run.get("first_infeasible_time")
        if not math.isnan(t_div):
            notes.append(f"{name}: diverged at {t_div:.2f} s (magenta dashed line); the "
                         "curve stops or leaves the axes there")  # fmt: skip
        if not math.isnan(t_inf):
            notes.append(f"{name}: first infeasible solve at {t_inf:.2f} s (black dotted line)")
    return (" " + "; ".join(notes) + ".") if notes else ""


def _fig_regulation(bound: float, runs: list[_Run], out: Path, plt: Any, dpi: int) -> str:
    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for run in runs:
        if not run.ok:
            for ax in axes:
                ax.plot([], [], color=COLOR[run.scheme], label=f"{LABEL[run.scheme]}: design "
                        "fails")  # fmt: skip
            continue
        t, p = run.ds["t"].values, run.ds["p"].values
        for i, ax in enumerate(axes):
            ax.plot(t, p[:, i], color=COLOR[run.scheme], lw=1.1, label=LABEL[run.scheme])
            _mark(ax, run)
    for i, ax in enumerate(axes):
        ax.axhline(0.0, color="0.5", lw=0.6)
        ax.set_ylabel(f"{_AXES[i]} (m)")
    axes[0].legend(fontsize=8, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    num = _REG_FIGS.get(bound)
    title = f"Fig. {num}: " if num else ""
    axes[0].set_title(f"{title}translational motion, regulation, T̄d = {bound:g}")
    tag = num.replace(".", "_") if num else f"bound{bound:g}"
    return _save(fig, out, f"ch3_fig{tag}_regulation.png", plt, dpi)


def _fig_tracking(ratio: int, runs: list[_Run], out: Path, plt: Any, dpi: int,
                  rotational: bool) -> str:  # fmt: skip
    fig, axes = plt.subplots(3, len(runs), figsize=(4.2 * len(runs), 7.5), sharex=True,
                             squeeze=False)  # fmt: skip
    for j, run in enumerate(runs):
        axes[0, j].set_title(LABEL[run.scheme] + ("" if run.ok else " (design fails)"))
        if not run.ok:  # say why the column is empty, in the panels themselves
            for i in range(3):
                axes[i, j].text(0.5, 0.5, "not flown:\nthe offline design fails\n(see the table)",
                                transform=axes[i, j].transAxes, ha="center", va="center",
                                color="0.4", fontsize=9)  # fmt: skip
            axes[-1, j].set_xlabel("t (s)")
            continue
        t = run.ds["t"].values
        if rotational:
            act, ref = run.ds["euler"].values, run.ds["euler_ref"].values
        else:
            act, ref = run.ds["p"].values, run.ds["p_ref"].values
        for i in range(3):
            ax = axes[i, j]
            ax.plot(t, ref[:, i], color="0.3", ls=":" if rotational else "--", lw=1.0,
                    label="reference")  # fmt: skip
            ax.plot(t, act[:, i], color=COLOR[run.scheme], lw=1.0, label="actual")
            _mark(ax, run)
            if j == 0:
                name = _ANGLES[i] if rotational else _AXES[i]
                ax.set_ylabel(f"{name} ({'rad' if rotational else 'm'})")
        axes[-1, j].set_xlabel("t (s)")
    axes[0, 0].legend(fontsize=8)
    nums = _TRACK_FIGS.get(ratio)
    num = nums[1 if rotational else 0] if nums else None
    kind = "rotational" if rotational else "translational"
    fig.suptitle((f"Fig. {num}: " if num else "") + f"{kind} motion, tracking (3.41), "
                 f"sampling ratio {ratio}")  # fmt: skip
    tag = num.replace(".", "_") if num else f"ratio{ratio}_{kind}"
    return _save(fig, out, f"ch3_fig{tag}_{kind}.png", plt, dpi)


# ----------------------------------------------------------------------------- tables
def _ms(v: float) -> float:
    return v * 1e3


def _row(run: _Run) -> dict[str, Any]:
    if run.case == "regulation":
        head: dict[str, Any] = {"T̄d": run.bound}
    else:
        head = {"ratio": run.ratio, "outer period (s)": round(0.02 * run.ratio, 3)}
    head["scheme"] = LABEL[run.scheme]
    if run.case == "diagnostic":
        head["scheme"] += ", perfect attitude (diagnostic)"
    if not run.ok:
        return {**head, "status": "design fails: " + _short(run.error, 90)}
    g = run.get
    status = "ok"
    if not math.isnan(g("diverged_time")):
        status = "diverged"
    elif not math.isnan(g("first_infeasible_time")):
        status = "infeasible solves"
    row = {
        **head,
        "status": status,
        "first infeasible (s)": g("first_infeasible_time"),
        "infeasible solves (%)": 100 * g("infeasible_fraction"),
        "RMS ‖p−pʳ‖ (m)": g("rms_position_error"),
        "RMS t≥5 s (m)": g("rms_after_5s"),
    }
    if run.case == "regulation":
        row["settle 10 % (s)"] = g("settle_time")
        row["late RMS x,y (m)"] = g("late_rms_xy")
        row["late RMS z (m)"] = g("late_rms_z")
        row["late RMS vx,vy (m/s)"] = g("late_rms_vxy")
        row["late RMS vz (m/s)"] = g("late_rms_vz")
    row.update({
        "p-p φʳ (rad)": g("ref_angle_ptp_roll"),
        "p-p θʳ (rad)": g("ref_angle_ptp_pitch"),
        "p-p ψʳ (rad)": g("ref_angle_ptp_yaw"),
    })  # fmt: skip
    if run.case != "regulation":
        row["fluct. early (rad)"] = g("fluct_early")
        row["fluct. late (rad)"] = g("fluct_late")
    row.update({
        "solve median (ms)": _ms(g("solve_time_median")),
        "solve p95 (ms)": _ms(g("solve_time_p95")),
        "diverged (s)": g("diverged_time"),
        "wall (s)": round(run.wall, 2),
    })  # fmt: skip
    return row


def _parameters(cfg: Ch3Config, bis: dict[str, Any]) -> list[dict[str, str]]:
    att = SlidingModeAttitude()
    lyap = LyapunovMPC(0.02, 2)
    reg = load_scenario("thesis-ch3-regulation")
    trk = load_scenario("thesis-ch3-tracking")
    n = reg.N
    return [
        {"parameter": "horizon N", "value": f"{n} outer periods ({n * 0.02:g} s at ratio 1, "
         f"{n * 0.4:g} s at ratio 20)", "why": "not in the thesis; long enough for X_f to be "
         "reachable from section 3.4's initial errors"},
        {"parameter": "tube gain K", "value": "dlqr(A, B, 10 I, 0.001 I) at the outer period",
         "why": "the thesis' z entries do not follow from its parameters (see 'Tube gain')"},
        {"parameter": "tube disturbance set W", "value": "B [−T̄d, T̄d]³ (input channels)",
         "why": "DESIGN.md: 'velocity changes by 0.0981' = 0.5 g 0.02"},
        {"parameter": "mRPI tolerance", "value": "ε = 1e-3 (outer ε-approximation of Z)",
         "why": "(3.25) is an infinite sum"},
        {"parameter": "wind realisation", "value": f"seed {reg.seed} (regulation), {trk.seed} "
         f"(tracking); {DEFAULT_N_SINES} sinusoids, ω ~ U{DEFAULT_FREQUENCY_RANGE} rad/s, "
         "v0 ~ U(−1, 1), a ~ U(0, 1), scaled so the worst case equals T̄d",
         "why": "the thesis draws them 'randomly' without distributions"},
        {"parameter": "wind matrices", "value": "M1 = [1], M2 = [1 1 1]ᵀ, M_lin = [1 1 1]ᵀ",
         "why": "(3.17) with the thesis' I_{1×1}, I_{3×1}"},
        {"parameter": "attitude (SMC) gains", "value": f"λ_q = {att.lam.tolist()}, "
         f"c_q = {att.c.tolist()}, k_q = {att.k.tolist()} (Euler-rate frame, ramped reference)",
         "why": "not in the thesis; 2 % settling ≈ 0.22 s at 0.02 s"},
        {"parameter": "Lyapunov MPC", "value": f"λ_p = {lyap.lam_p:g}, c_p = {lyap.c_p:g}, "
         f"Q = {np.diag(lyap.Q).tolist()}, R_q = {np.diag(lyap.R_q).tolist()}, "
         f"R_T = {lyap.R_T:g}, SQP", "why": "λ_p, c_p not in the thesis; weights as 3.4.1"},
        {"parameter": "on an infeasible solve", "value": "linear: rest of the last plan with "
         "feedback, then saturated K e; Lyapunov: auxiliary law (3.43), clipped",
         "why": "the thesis does not say what is applied"},
        {"parameter": "divergence", "value": "|p| > 1e3 m, non-finite, or |θ| → π/2 (Euler "
         "singularity)", "why": "a run stops there"},
        {"parameter": "tracking form", "value": "MPC on e = x − xʳ(t_k), X shrunk by the "
         "reference's bounding box", "why": "(3.44) as printed is not a model in e"},
        {"parameter": "tube bisection", "value": f"[{cfg.bisect_range[0]:g}, "
         f"{cfg.bisect_range[1]:g}], tolerance {bis['tol']:g}, {bis['duration']:g} s runs",
         "why": "definition in 'Largest bound'"},
        {"parameter": "durations", "value": f"regulation {cfg.regulation_duration:g} s, "
         f"tracking {cfg.tracking_duration:g} s", "why": "the thesis' plots' lengths are not "
         "stated"},
    ]  # fmt: skip


# ----------------------------------------------------------------------------- claims
class _Find:
    def __init__(self, runs: list[_Run]) -> None:
        self.runs = runs

    def __call__(self, case: str, scheme: str, *, bound: float | None = None,
                 ratio: int | None = None) -> _Run | None:  # fmt: skip
        for r in self.runs:
            if r.case == case and r.scheme == scheme and (bound is None or r.bound == bound) \
                    and (ratio is None or r.ratio == ratio):  # fmt: skip
                return r
        return None


def _f(v: float, unit: str = "", nd: int = 3) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v:.{nd}g}{unit}"


def _missing(claim: str, thesis: str) -> Claim:
    return Claim(claim, thesis, "not run in this configuration", "partial", "")


def _tracks(r: _Run | None) -> bool:
    return r is not None and r.ok and math.isnan(r.get("diverged_time")) and \
        r.get("rms_after_5s") < 0.5  # fmt: skip


def _claims(runs: list[_Run], bis: dict[str, Any], gains: dict[str, Any],
            params: QuadrotorParams, limits: QuadrotorLimits) -> list[Claim]:  # fmt: skip
    find = _Find(runs)
    C: list[Claim] = []
    ours_g, th = gains["ours"], gains["thesis"]
    xy_ok = np.allclose(ours_g[:4], th[:4], atol=5e-5)
    zf = gains["z_fit"]
    C.append(Claim(
        "The tube gain K is the LQR-optimal state feedback",
        "K = [−5.0333 −5.1343 5.0333 5.1343 −1.4141 −1.4563]",
        f"dlqr (0.02 s, Q = 10 I, R = 0.001 I): x, y: {np.round(ours_g[:4], 4).tolist()}; "
        f"z: {np.round(ours_g[4:], 4).tolist()}",
        "partial" if xy_ok else "disagree",
        f"x and y reproduced{'' if xy_ok else ' NOT'}; the z entries need an input gain "
        f"b_z ≈ {zf['b_z']:.4g} (K_T = {params.K_T:g}) with R_z ≈ {zf['R_z']:.4g} — not the "
        "stated parameters; K is not hard-coded (DESIGN.md)"))  # fmt: skip

    # --- 3.4.1
    def reg(scheme: str, b: float) -> _Run | None:
        return find("regulation", scheme, bound=b)

    rs = [reg(s, 0.005) for s in SCHEMES]
    if all(r is not None for r in rs):
        fin = {r.scheme: r.ok and math.isnan(r.get("diverged_time"))
               and not math.isnan(r.get("settle_time")) for r in rs}  # fmt: skip
        C.append(Claim(
            "T̄d = 0.005: all three schemes stabilize the quadrotor (Fig. 3.2)",
            "all three converge to the origin",
            "; ".join(f"{LABEL[r.scheme]}: within 10 % after {_f(r.get('settle_time'), ' s')}"
                      for r in rs),
            "agree" if all(fin.values()) else "disagree",
            "perfect attitude; linear plant for conventional/tube, (3.11) for Lyapunov"))
        n, t = reg("nominal", 0.005), reg("tube", 0.005)
        if n.ok and t.ok:
            C.append(Claim(
                "T̄d = 0.005: the state converges faster under tube MPC than conventional MPC",
                "tube faster (x̄_k|k is a decision variable: more aggressive inputs)",
                f"10 % settling: tube {_f(t.get('settle_time'), ' s')}, conventional "
                f"{_f(n.get('settle_time'), ' s')}; RMS ‖p‖: tube "
                f"{_f(t.get('rms_position_error'), ' m')}, conventional "
                f"{_f(n.get('rms_position_error'), ' m')}",
                "agree" if t.get("settle_time") < n.get("settle_time") else "disagree",
                "conventional MPC (3.19a) has no terminal cost; tube MPC has P"))
        ly = reg("lyapunov", 0.005)
        if ly.ok:
            late = {r.scheme: math.hypot(r.get("late_rms_vxy"), r.get("late_rms_vz"))
                    for r in rs if r.ok}  # fmt: skip
            top = max(late, key=late.get)
            C.append(Claim(
                "T̄d = 0.005: Lyapunov MPC's response shows fluctuations (sliding surface)",
                "visible fluctuations around the sliding surface",
                "late-phase (t ≥ T/2) RMS velocity: " + ", ".join(
                    f"{LABEL[s]} {_f(v, ' m/s')}" for s, v in late.items()),
                "agree" if top == "lyapunov" else "disagree",
                "Lyapunov's plant (3.11) takes the wind as a force along the thrust; the "
                "linear plant takes it in all three input channels"))  # fmt: skip
    for b, fig in ((0.5, "3.3"), (1.9, "3.4")):
        rb = [reg(s, b) for s in SCHEMES]
        rb = [r for r in rb if r is not None and r.ok]
        if not rb:
            continue
        zbig = [r for r in rb if r.get("late_rms_vz") > r.get("late_rms_vxy")]
        C.append(Claim(
            f"T̄d = {b:g}: the disturbance shows mainly in the vertical motion (Fig. {fig})",
            "larger (constant) fluctuations in z than in x, y",
            "late-phase RMS velocity vz / (vx, vy): " + ", ".join(
                f"{LABEL[r.scheme]} {_f(r.get('late_rms_vz'))} / {_f(r.get('late_rms_vxy'))} "
                "m/s" for r in rb),
            "agree" if len(zbig) == len(rb) else "partial" if zbig else "disagree",
            "our linear plant takes d in B's three input channels (DESIGN.md): x, y see g·d "
            f"per rad, z only K_T·d = {params.K_T:g}·d, so x, y are disturbed "
            f"{params.g / params.K_T:.0f}× more; on (3.11) (Lyapunov) the force acts along the "
            "thrust, i.e. vertically"))  # fmt: skip
    n5, t5, n0, t0 = reg("nominal", 0.5), reg("tube", 0.5), reg("nominal", 0.005), \
        reg("tube", 0.005)  # fmt: skip
    if all(r is not None and r.ok for r in (n5, t5, n0, t0)):
        d5 = n5.get("rms_position_error") - t5.get("rms_position_error")
        d0 = n0.get("rms_position_error") - t0.get("rms_position_error")
        C.append(Claim(
            "T̄d = 0.5: tube MPC outperforms conventional MPC, more evidently than at 0.005",
            "the gap grows with T̄d (larger Z, wider choice of x̄_k|k)",
            f"RMS ‖p‖ conventional − tube: {_f(d0, ' m')} at 0.005, {_f(d5, ' m')} at 0.5",
            "agree" if d5 > d0 > 0 else "partial" if d5 > 0 else "disagree", ""))
    lo, hi = bis["largest_feasible"], bis["smallest_infeasible"]
    uT = limits.thrust_dev / (params.mass * params.K_T)
    last_no = next((e for e in reversed(bis["evaluations"]) if e["stays feasible"] == "no"),
                   None)  # fmt: skip
    C.append(Claim(
        "The largest T̄d tube MPC handles is about 1.9 (OCP infeasible above it)",
        "T̄d ≈ 1.9",
        f"stays feasible up to {lo:.3g}, fails at {hi:.3g} (bisection, tol {bis['tol']:g}); "
        f"at {hi:.3g}: {last_no['why'] if last_no else '—'}",
        "agree" if abs(lo - 1.9) <= 0.1 else "disagree",
        f"structural in our reading: W puts T̄d in u_T's channel, whose bound is "
        f"2 N/(m K_T) = {uT:.3f}; a constant disturbance needs K z = −d, so K Z ⊂ U is "
        f"impossible for T̄d > {uT:.3f} with ANY K. If the thesis' T̄d is a force in N on the "
        f"±{limits.thrust_dev:g} N thrust margin, the same argument gives ≈ "
        f"{limits.thrust_dev:g}, consistent with its 1.9"))  # fmt: skip
    t19, t05 = reg("tube", 1.9), reg("tube", 0.5)
    if t19 is not None:
        C.append(Claim(
            "T̄d = 1.9: tube MPC converges faster than at T̄d = 0.5 (Fig. 3.4)",
            "faster convergence, tube still feasible",
            ("design fails: " + _short(t19.error, 80)) if not t19.ok else
            f"10 % settling {_f(t19.get('settle_time'), ' s')} vs "
            f"{_f(t05.get('settle_time') if t05 else math.nan, ' s')} at 0.5",
            "disagree" if not t19.ok else
            "agree" if t05 and t19.get("settle_time") < t05.get("settle_time") else "disagree",
            "see the previous row"))  # fmt: skip
    allreg = [r for r in runs if r.case == "regulation"]
    if allreg:
        bad = []
        for r in allreg:
            late = math.hypot(r.get("late_rms_xy"), r.get("late_rms_z"))
            if not r.ok:
                bad.append(f"{LABEL[r.scheme]} @ {r.bound:g}: design fails")
            elif not math.isnan(r.get("diverged_time")):
                bad.append(f"{LABEL[r.scheme]} @ {r.bound:g}: diverged")
            elif not late <= 0.25 * _P0_NORM:
                bad.append(f"{LABEL[r.scheme]} @ {r.bound:g}: late RMS ‖p‖ {_f(late, ' m')}")
            if r.ok and not math.isnan(r.get("first_infeasible_time")):
                bad.append(f"{LABEL[r.scheme]} @ {r.bound:g}: OCP infeasible from "
                           f"{r.get('first_infeasible_time'):.2f} s")
        C.append(Claim(
            "All three schemes stabilize the quadrotor and are robust to the wind gusts "
            "(3.4.1)", "all stabilize at 0.005, 0.5 and 1.9",
            ("exceptions: " + "; ".join(bad)) if bad else "every run stays within 25 % of "
            "‖p0‖ in its second half, every OCP feasible",
            "agree" if not bad else "partial",
            "'stabilize': no divergence and late-phase (t ≥ T/2) RMS ‖p‖ ≤ 0.25 ‖p0‖; "
            "conventional MPC has no robustness margin: the disturbance can push the state out "
            "of its feasible set (its fallback then applies)"))  # fmt: skip

    # --- 3.4.2
    def trk(scheme: str, ratio: int) -> _Run | None:
        return find("tracking", scheme, ratio=ratio)

    n1, t1, l1 = trk("nominal", 1), trk("tube", 1), trk("lyapunov", 1)
    if n1 and l1:
        C.append(Claim(
            "Ratio 1: conventional and Lyapunov MPC track (3.41) (Fig. 3.5)",
            "both track the reference",
            f"RMS error t ≥ 5 s: conventional {_f(n1.get('rms_after_5s'), ' m')}, Lyapunov "
            f"{_f(l1.get('rms_after_5s'), ' m')}",
            "agree" if _tracks(n1) and _tracks(l1) else "disagree", ""))
    if t1:
        diag = find("diagnostic", "tube")
        tinf, tdiv = t1.get("first_infeasible_time"), t1.get("diverged_time")
        fails = t1.failed
        verdict = ("agree" if fails and 10.0 <= tinf <= 15.0 else
                   "partial" if fails else "disagree")  # fmt: skip
        note = ""
        if t1.ok:
            note = (f"its first commands reach |θʳ|, |φʳ| = "
                    f"{_f(t1.get('max_ref_angle_0.2s'), ' rad')} (limit 2): dlqr with R = 0.001 "
                    "gives ≈ −5 rad per metre, and the 1 m initial error saturates the pitch "
                    "reference, which the inner loop cannot follow (Euler singularity)")
        if diag is not None and diag.ok:
            note += (f"; with perfect attitude the same run stays "
                     f"{'feasible' if not diag.failed else 'INFEASIBLE'} "
                     f"({diag.duration:g} s): the failure is the inner loop's")
        C.append(Claim(
            "Ratio 1: tube MPC fails to track; its OCP becomes infeasible at about 12.5 s",
            "infeasible near 12.5 s",
            ("design fails" if not t1.ok else
             f"first infeasible at {_f(tinf, ' s')}, diverged at {_f(tdiv, ' s')}"),
            verdict, note))  # fmt: skip
        if t1.ok and n1 and l1 and n1.ok and l1.ok:
            tj, nj, lj = (r.get("ref_angle_max_jump") for r in (t1, n1, l1))
            C.append(Claim(
                "Ratio 1: tube MPC's reference angles vary too much for the inner loop "
                "(Fig. 3.6)", "largest reference-angle variations",
                f"largest change of (φʳ, θʳ) between updates: tube {_f(tj, ' rad')}, "
                f"conventional {_f(nj, ' rad')}, Lyapunov {_f(lj, ' rad')}",
                "agree" if tj > max(nj, lj) else "disagree", ""))
    yaw = [r for r in (n1, l1) if r is not None and r.ok]
    if yaw:
        ymax = max(r.get("yaw_max") for r in yaw)
        C.append(Claim(
            "Ratio 1: yaw varies with small amplitude, driven by the disturbance torque only",
            "small yaw (I_xx = I_yy, so I_zz ψ̈ = τ_ψ)",
            "max |ψ|: " + ", ".join(f"{LABEL[r.scheme]} {_f(r.get('yaw_max'), ' rad')}"
                                    for r in yaw),
            "agree" if ymax < 0.05 else "disagree",
            "ψʳ = 0; the wind's yaw torque is bounded by T̄d = 0.5 N m"))  # fmt: skip

    # --- 3.4.3
    r3 = [trk(s, 3) for s in SCHEMES]
    if all(r is not None for r in r3):
        allt = all(_tracks(r) for r in r3)
        t3 = r3[1]
        C.append(Claim(
            "Ratio 3: all three schemes track; tube MPC's OCP is feasible at every instant "
            "(Fig. 3.7)", "all track; tube always feasible",
            "; ".join(f"{LABEL[r.scheme]}: RMS t ≥ 5 s {_f(r.get('rms_after_5s'), ' m')}, "
                      f"infeasible {_f(100 * r.get('infeasible_fraction'), ' %', 2)}"
                      + (f" (first {_f(r.get('first_infeasible_time'), ' s')})"
                         if r.ok and not math.isnan(r.get("first_infeasible_time")) else "")
                      for r in r3 if r.ok),
            "agree" if allt and t3.ok and t3.get("infeasible_fraction") == 0 else
            "partial" if allt else "disagree",
            "the tube's early infeasible solves come from the initial 1 m error and its "
            "aggressive K; it recovers once the error is inside the tube"))  # fmt: skip
        ok3 = [r for r in r3 if r.ok]
        dec = [r for r in ok3 if r.get("fluct_late") < r.get("fluct_early")]
        C.append(Claim(
            "Ratio 3: reference-angle fluctuations appear and decrease over time (Fig. 3.8)",
            "fluctuations shrink over time",
            "fluctuation early → late: " + ", ".join(
                f"{LABEL[r.scheme]} {_f(r.get('fluct_early'))} → {_f(r.get('fluct_late'))} rad"
                for r in ok3),
            "agree" if len(dec) == len(ok3) else "partial" if dec else "disagree",
            "fluctuation: p-p of (φʳ, θʳ) minus the feed-forward attitude of (3.41)"))
    else:
        C.append(_missing("Ratio 3: all three track; tube feasible everywhere", "all track"))
    r5 = [trk(s, 5) for s in SCHEMES]
    if all(r is not None for r in r5) and all(r is not None for r in r3):
        pairs = [(a, b) for a, b in zip(r3, r5, strict=True) if a.ok and b.ok]
        q = [b.get("fluct_early") / a.get("fluct_early") for a, b in pairs]
        C.append(Claim(
            "Ratio 5: the reference-angle fluctuation is about half of ratio 3's in 0-10 s "
            "(Fig. 3.10)", "≈ 0.5 × ratio 3",
            "ratio-5 / ratio-3 fluctuation (early window): " + ", ".join(
                f"{LABEL[a.scheme]} {_f(v, '', 2)}" for (a, _), v in zip(pairs, q, strict=True)),
            "agree" if q and all(0.3 <= v <= 0.7 for v in q) else
            "partial" if q and all(v < 1 for v in q) else "disagree", ""))  # fmt: skip
        rq = [(a, b) for a, b in pairs]
        better = [b.get("rms_after_5s") <= a.get("rms_after_5s") for a, b in rq]
        C.append(Claim(
            "Ratio 5: a longer outer period improves the control performance (vs ratio 3)",
            "better performance at 5 than at 3",
            "RMS error t ≥ 5 s, ratio 3 → 5: " + ", ".join(
                f"{LABEL[a.scheme]} {_f(a.get('rms_after_5s'))} → {_f(b.get('rms_after_5s'))} m"
                for a, b in rq),
            "agree" if all(better) else "partial" if any(better) else "disagree",
            "the thesis judges by the angle fluctuations; a longer period also delays the "
            "feedback, which costs tracking accuracy"))  # fmt: skip
    else:
        C.append(_missing("Ratio 5: fluctuation halves vs ratio 3", "≈ 0.5 × ratio 3"))
    r20 = [trk(s, 20) for s in SCHEMES]
    if all(r is not None for r in r20):
        if all(r is not None for r in r5):
            pairs = [(a, b) for a, b in zip(r5, r20, strict=True) if a.ok and b.ok]
            more = {w: all(b.get(f"fluct_{w}") > a.get(f"fluct_{w}") for a, b in pairs)
                    for w in ("early", "late")}
            C.append(Claim(
                "Ratio 20: more fluctuation of the three angles appears (Figs. 3.11-3.12)",
                "more fluctuation than at ratio 5",
                "fluctuation ratio 5 → 20, early / late window: " + ", ".join(
                    f"{LABEL[a.scheme]} {_f(a.get('fluct_early'))} → "
                    f"{_f(b.get('fluct_early'))} / {_f(a.get('fluct_late'))} → "
                    f"{_f(b.get('fluct_late'))} rad" for a, b in pairs),
                "agree" if all(more.values()) else "partial" if any(more.values()) else
                "disagree",
                "early window: the initial transient, which the 8 s horizon at ratio 20 "
                "makes gentler; late window: the 0.4 s hold of (φʳ, θʳ)"))  # fmt: skip
        l20 = r20[2]
        inf = l20.ok and not math.isnan(l20.get("first_infeasible_time"))
        C.append(Claim(
            "Ratio 20: Lyapunov MPC's OCP eventually becomes infeasible", "infeasible",
            ("design fails" if not l20.ok else
             f"first infeasible {_f(l20.get('first_infeasible_time'), ' s')}, diverged "
             f"{_f(l20.get('diverged_time'), ' s')}, RMS t ≥ 5 s "
             f"{_f(l20.get('rms_after_5s'), ' m')}"),
            "agree" if inf else "disagree",
            "" if inf else "likely: our (3.34e) is imposed at the sampling instant, where the "
            "auxiliary law (3.43) is always a feasible point while its thrust and angles are "
            "inside the limits, and our inner loop (λ_q = 20, c_q = 40, ramped reference) "
            "follows 0.4 s steps; the thesis gives neither N nor its inner-loop gains"))
    else:
        C.append(_missing("Ratio 20: Lyapunov MPC becomes infeasible", "infeasible"))
    trs = [r for r in runs if r.case == "tracking"]
    if trs:
        by_ratio: dict[int, list[str]] = {}
        for r in trs:
            if r.failed:
                by_ratio.setdefault(r.ratio, []).append(LABEL[r.scheme])
        ratios = sorted({r.ratio for r in trs})
        C.append(Claim(
            "The loop is stable only for sampling ratios within a certain range",
            "fails at ratio 1 (tube) and 20 (Lyapunov), works at 3 and 5",
            "; ".join(f"ratio {k}: " + (", ".join(by_ratio[k]) + " fail" if k in by_ratio
                                        else "none fails") for k in ratios),
            "agree" if 1 in by_ratio and 20 in by_ratio and 5 not in by_ratio else
            "partial" if by_ratio else "disagree",
            "'fail': design fails, an OCP is infeasible or the state diverges"))  # fmt: skip
    solves = {}
    for s in SCHEMES:
        v = [r.get("solve_time_median") for r in runs if r.scheme == s and r.ok]
        if v:
            solves[s] = float(np.median(v))
    if len(solves) == 3:
        C.append(Claim(
            "Conventional MPC's OCP has the fewest constraints and is the fastest to solve "
            "(3.3.1)", "fastest",
            "median solve time over all runs: " + ", ".join(
                f"{LABEL[s]} {_f(1e3 * v, ' ms')}" for s, v in solves.items()),
            "agree" if min(solves, key=solves.get) == "nominal" else "partial",
            "DAQP for the linear schemes, SQP on DAQP for Lyapunov MPC; this machine"))
    return C


# ----------------------------------------------------------------------------- entry point
def run_ch3(out_dir: str | Path, report: Report, cfg: Ch3Config = FULL, *,
            log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the chapter 3 experiments, write figures under ``out_dir/figures`` and add the
    section to ``report``.  Returns the measured numbers (JSON-friendly).  ``log`` is called
    with a short line as each step finishes (``lossympc reproduce`` prints them)."""
    log = log or quiet
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_start = time.perf_counter()
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    params, limits = QuadrotorParams(), QuadrotorLimits()
    timings: dict[str, float] = {}

    t0 = time.perf_counter()
    runs: list[_Run] = []
    for b in cfg.regulation_bounds:
        for s in cfg.schemes:
            runs.append(_run("thesis-ch3-regulation", "regulation", s, b, 1,
                             cfg.regulation_duration, cfg.overrides))  # fmt: skip
    timings["regulation"] = time.perf_counter() - t0
    log(f"regulation: {len(runs)} flights done")
    t0 = time.perf_counter()
    bis = _bisect(cfg) if "tube" in cfg.schemes else {
        "largest_feasible": math.nan, "smallest_infeasible": math.nan, "evaluations": [],
        "duration": 0.0, "tol": cfg.bisect_tol}  # fmt: skip
    timings["bisection"] = time.perf_counter() - t0
    log("bisection of the largest feasible wind bound done")
    t0 = time.perf_counter()
    for ratio in cfg.tracking_ratios:
        for s in cfg.schemes:
            runs.append(_run("thesis-ch3-tracking", "tracking", s, 0.5, ratio,
                             cfg.tracking_duration, cfg.overrides))  # fmt: skip
    if cfg.diagnostics and "tube" in cfg.schemes and 1 in cfg.tracking_ratios:
        runs.append(_run("thesis-ch3-tracking", "diagnostic", "tube", 0.5, 1,
                         cfg.diagnostic_duration,
                         ("simulation.attitude=perfect", *cfg.overrides)))  # fmt: skip
    timings["tracking"] = time.perf_counter() - t0
    log("tracking flights done")
    gains = _gains(params)

    t0 = time.perf_counter()
    reg_figs = []
    for b in cfg.regulation_bounds:
        group = [r for r in runs if r.case == "regulation" and r.bound == b]
        reg_figs.append((b, _fig_regulation(b, group, out, plt, cfg.dpi), _why_blank(group)))
    trk_figs = []
    for ratio in cfg.tracking_ratios:
        group = [r for r in runs if r.case == "tracking" and r.ratio == ratio]
        trk_figs.append((ratio, _fig_tracking(ratio, group, out, plt, cfg.dpi, False),
                         _fig_tracking(ratio, group, out, plt, cfg.dpi, True),
                         _why_blank(group)))  # fmt: skip
    timings["figures"] = time.perf_counter() - t0
    log("figures done")
    claims = _claims(runs, bis, gains, params, limits)

    # ---- the report section
    report.heading("Chapter 3: MPC for quadrotors (section 3.4)")
    report.paragraph(
        "Conventional (3.19), tube (3.23)-(3.26) and Lyapunov (3.34) MPC as the outer loop of "
        "the quadrotor; every run is a built-in scenario (thesis-ch3-regulation, "
        "thesis-ch3-tracking) with overrides, e.g. `lossympc simulate thesis-ch3-tracking "
        "--set control.scheme=tube --set simulation.ratio=5`. Regulation (3.4.1) uses perfect "
        "attitude with each controller's own model as the plant; tracking (3.4.2-3.4.3) the "
        "nonlinear rigid body (3.9)-(3.10) with the sliding-mode inner loop at 0.02 s. In the "
        "figures a dotted vertical line marks the first infeasible OCP, a dashed one the "
        "divergence.")
    report.heading("Parameters we had to choose", 3)
    report.table(_parameters(cfg, bis))
    report.heading("Tube gain K", 3)
    report.table(_gain_rows(gains, params), caption="K = dlqr(A, B, 10 I, 0.001 I), dt = 0.02 s"
                 " (u = K x), beside the thesis' quoted K")  # fmt: skip
    zf, zk, zr = gains["z_fit"], gains["z_at_KT"], gains["z_at_R"]
    report.paragraph(
        f"The x and y entries are dlqr's. The z entries are not: with the stated K_T = "
        f"{params.K_T:g} (input gain of u_T) dlqr gives {np.round(gains['ours'][4:], 4).tolist()}."
        f" Only the pair (b_z, R_z) = ({zf['b_z']:.4g}, {zf['R_z']:.4g}) reproduces "
        f"{np.round(zf['gain'], 4).tolist()} (the entries' ratio fixes R_z / b_z² = "
        f"{zf['R_z'] / zf['b_z'] ** 2:.3g}, their size b_z). Keeping b_z = K_T, R_z = "
        f"{zk['R_z']:.4g} matches the position entry but gives "
        f"{np.round(zk['gain'], 4).tolist()}; keeping R_z = 0.001, the closest is b_z = "
        f"{zr['b_z']:.4g} with {np.round(zr['gain'], 4).tolist()}. lossympc uses dlqr's K.")
    report.heading("3.4.1 Regulation with different models", 3)
    for b, rel, why in reg_figs:
        num = _REG_FIGS.get(b)
        report.figure(rel, f"{'Fig. ' + num + ' — ' if num else ''}translational motion, "
                      f"regulation from (0.5, 0.3, 0) m, T̄d = {b:g}, perfect attitude."
                      f"{why}")
    report.table([_row(r) for r in runs if r.case == "regulation"],
                 caption=f"regulation runs ({cfg.regulation_duration:g} s)")  # fmt: skip
    report.heading("Largest bound at which tube MPC stays feasible", 4)
    report.paragraph(
        "'Stays feasible': the tube design exists (Assumption 3: Z ⊂ X, K Z ⊂ U) and over the "
        f"{bis['duration']:g} s regulation run no OCP is infeasible and the state does not "
        f"diverge. Bisection on [{cfg.bisect_range[0]:g}, {cfg.bisect_range[1]:g}] to "
        f"{bis['tol']:g}: largest feasible {bis['largest_feasible']:.4g}, smallest infeasible "
        f"{bis['smallest_infeasible']:.4g} (thesis: about 1.9).")
    report.table(bis["evaluations"], caption="bisection evaluations, in order")
    report.heading("3.4.2-3.4.3 Tracking (3.41) at sampling ratios " +
                   ", ".join(str(r) for r in cfg.tracking_ratios), 3)  # fmt: skip
    for ratio, rel_t, rel_r, why in trk_figs:
        nums = _TRACK_FIGS.get(ratio, (None, None))
        for rel, num, kind in ((rel_t, nums[0], "translational motion: position (solid) vs "
                                "reference (dashed)"),
                               (rel_r, nums[1], "rotational motion: Euler angles (solid) and "
                                "reference angles from the outer loop (dotted)")):  # fmt: skip
            report.figure(rel, f"{'Fig. ' + num + ' — ' if num else ''}{kind}, ratio {ratio} "
                          f"(outer period {0.02 * ratio:g} s), per scheme.{why}")  # fmt: skip
    report.table([_row(r) for r in runs if r.case in ("tracking", "diagnostic")],
                 caption=f"tracking runs ({cfg.tracking_duration:g} s; T̄d = 0.5); fluctuation "
                 "windows early/late; the diagnostic row is not in the thesis")  # fmt: skip
    report.heading("Claims of section 3.4", 3)
    report.claims(claims)
    steady: list[dict[str, Any]] = []
    if cfg.steady_wind_duration:
        from .steady_wind import run_steady_wind

        t0 = time.perf_counter()
        steady = run_steady_wind(out, report, plt, cfg.dpi, cfg.steady_wind_duration)
        timings["steady_wind"] = time.perf_counter() - t0

    timings["total"] = time.perf_counter() - t_start
    return {
        "config": {k: (list(v) if isinstance(v, tuple) else v)
                   for k, v in cfg.__dict__.items()},  # fmt: skip
        "regulation": [_row(r) for r in runs if r.case == "regulation"],
        "tracking": [_row(r) for r in runs if r.case in ("tracking", "diagnostic")],
        "bisection": bis,
        "gains": gains,
        "claims": [{"claim": c.claim, "verdict": c.verdict, "ours": c.ours} for c in claims],
        "steady_wind": steady,
        "timings": timings,
    }


def _gain_rows(gains: dict[str, Any], params: QuadrotorParams) -> list[dict[str, Any]]:
    names = ("K_x,x", "K_x,vx", "K_y,y", "K_y,vy", "K_z,z", "K_z,vz")
    rows = []
    for i, name in enumerate(names):
        th, us = gains["thesis"][i], gains["ours"][i]
        rows.append({"entry": name, "thesis": f"{th:.4f}", "dlqr": f"{us:.4f}",
                     "match (4 d.p.)": "yes" if abs(th - us) < 5e-5 else "no"})  # fmt: skip
    return rows
