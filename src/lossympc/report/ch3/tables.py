"""Chapter 3 tables: one row per run, the parameters we had to choose, the tube gain."""

from __future__ import annotations

import math
from typing import Any

from .experiments import Evidence, Run
from .figures import LABEL

__all__ = ["design_limit_rows", "gain_rows", "parameter_rows", "reading_row", "run_row", "short"]


def short(msg: str) -> str:
    """``msg`` on one line, whole: the report's tables wrap long cells, they never cut them."""
    return " ".join(msg.split())


def _ms(v: float) -> float:
    return v * 1e3


def run_row(run: Run) -> dict[str, Any]:
    """One table row of ``run``: status, feasibility, errors, angles, solve times, wall."""
    reg = run.case.startswith("regulation")
    if reg:
        head: dict[str, Any] = {"T̄d": run.bound}
    else:
        head = {"ratio": run.ratio, "outer period (s)": round(0.02 * run.ratio, 3)}
    head["scheme"] = LABEL[run.scheme]
    if run.case == "diagnostic":
        head["scheme"] += ", perfect attitude (diagnostic)"
    if not run.ok:
        return {**head, "status": "design fails: " + short(run.error)}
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
    if reg:
        row["settle 10 % (s)"] = g("settle_time")
        row["late RMS x,y (m)"] = g("late_rms_xy")
        row["late RMS z (m)"] = g("late_rms_z")
        row["late RMS vx,vy (m/s)"] = g("late_rms_vxy")
        row["late RMS vz (m/s)"] = g("late_rms_vz")
        row["late fluct. vx,vy (m/s)"] = g("late_fluct_vxy")
        row["late fluct. vz (m/s)"] = g("late_fluct_vz")
    row.update({
        "p-p φʳ (rad)": g("ref_angle_ptp_roll"),
        "p-p θʳ (rad)": g("ref_angle_ptp_pitch"),
        "p-p ψʳ (rad)": g("ref_angle_ptp_yaw"),
    })  # fmt: skip
    if not reg:
        row["fluct. early (rad)"] = g("fluct_early")
        row["fluct. late (rad)"] = g("fluct_late")
        row["fluct. 1-10 s (rad)"] = g("fluct_from_1s")
        row["last infeasible (s)"] = g("last_infeasible_time")
    row.update({
        "solve median (ms)": _ms(g("solve_time_median")),
        "solve p95 (ms)": _ms(g("solve_time_p95")),
        "diverged (s)": g("diverged_time"),
        "wall (s)": round(run.wall, 2),
    })  # fmt: skip
    return row



def reading_row(run: Run) -> dict[str, Any]:
    """:func:`run_row` of a flight under a thesis' reading, led by its case and overrides."""
    row = run_row(run)
    head = {"reading": run.case.split(":", 1)[1], "overrides": ", ".join(run.exp.extra)}
    return {**head, **row}


def design_limit_rows(limits: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per reading of :func:`~lossympc.sim.ch3_experiments.design_wind_limits`."""
    return [{"wind.entry": d["entry"], "ε (control.tube_eps)": f"{d['eps']:g}",
             "design exists up to": round(d["largest_feasible"], 4),
             "fails from": round(d["smallest_infeasible"], 4),
             "designs tried": d["evaluations"], "seconds": d["seconds"]}
            for d in limits]  # fmt: skip


def parameter_rows(ev: Evidence) -> list[dict[str, str]]:
    """The parameters we had to choose, with their values as the runs used them."""
    cfg, bis, p = ev.cfg, ev.bisection, ev.params
    n = p["N"]
    reg_seed = next((r.flight.scenario.seed for r in ev.of("regulation")), "—")
    smc, ly, wind = p["smc"], p["lyapunov"], p["wind"]
    freq = tuple(wind["frequency_range"])
    return [
        {"parameter": "horizon N", "value": f"{n} outer periods ({n * 0.02:g} s at ratio 1, "
         f"{n * 0.4:g} s at ratio 20)", "why": "not in the thesis; long enough for X_f to be "
         "reachable from section 3.4's initial errors"},
        {"parameter": "tube gain K", "value": "dlqr(A, B, 10 I, 0.001 I) at the outer period",
         "why": "the thesis' z entries do not follow from its parameters (see 'Tube gain')"},
        {"parameter": "tube disturbance set W (wind.entry)",
         "value": ("B [−T̄d, T̄d]³ (input channels): wind.entry = inputs"
                   if p["wind_entry"] == "inputs" else
                   "B_z [−T̄d, T̄d]/(m K_T) (thrust force in N): wind.entry = thrust"),
         "why": "DESIGN.md: 'velocity changes by 0.0981' = 0.5 g 0.02 reads it in every input "
         "channel; '≈ 1.9' and 'mainly vertical' read it as a thrust force (both judged "
         "below)"},
        {"parameter": "mRPI tolerance (control.tube_eps)",
         "value": f"ε = {p['tube_eps']:g} (outer ε-approximation of Z)",
         "why": "(3.25) is an infinite sum"},
        {"parameter": "wind realisation", "value": f"seed {reg_seed} (regulation), {p['seed']} "
         f"(tracking); {wind['n_sines']} sinusoids, ω ~ U{freq} rad/s, "
         "v0 ~ U(−1, 1), a ~ U(0, 1), scaled so the worst case equals T̄d",
         "why": "the thesis draws them 'randomly' without distributions"},
        {"parameter": "wind matrices", "value": "M1 = [1], M2 = [1 1 1]ᵀ, M_lin = [1 1 1]ᵀ",
         "why": "(3.17) with the thesis' I_{1×1}, I_{3×1}"},
        {"parameter": "attitude (SMC) gains ([inner])", "value": f"λ_q = {smc['lam']}, "
         f"c_q = {smc['c']}, k_q = {smc['k']}, boundary {smc['boundary']:g} ({smc['frame']} "
         f"frame); inner.reference = {p['reference_mode']}",
         "why": "not in the thesis; 2 % settling ≈ 0.22 s at 0.02 s"},
        {"parameter": "kinematics (plant.kinematics)", "value": p["kinematics"],
         "why": "the exact Euler rates (inverse of (3.6)); the thesis' (3.10) is small-angle"},
        {"parameter": "reference angle limits (control.angle_limits)",
         "value": f"{p['vehicle']['angle_ref']} rad", "why": "Table 3.2"},
        {"parameter": "Lyapunov MPC (control.lambda_p, control.c_p)",
         "value": f"λ_p = {ly['lam_p']:g}, c_p = {ly['c_p']:g}, "
         f"Q = {ly['Q']}, R_q = {ly['R_q']}, R_T = {ly['R_T']:g}, SQP",
         "why": "λ_p, c_p not in the thesis; weights as 3.4.1"},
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


def gain_rows(gains: dict[str, Any]) -> list[dict[str, Any]]:
    """The six nonzero entries of the thesis' quoted K beside dlqr's."""
    names = ("K_x,x", "K_x,vx", "K_y,y", "K_y,vy", "K_z,z", "K_z,vz")
    rows = []
    for i, name in enumerate(names):
        th, us = gains["thesis"][i], gains["ours"][i]
        rows.append({"entry": name, "thesis": f"{th:.4f}", "dlqr": f"{us:.4f}",
                     "match (4 d.p.)": "yes" if abs(th - us) < 5e-5 else "no"})  # fmt: skip
    return rows
