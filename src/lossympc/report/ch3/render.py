"""Chapter 3 pages: draw the figures of an :class:`Evidence` and write its report section."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..html import Claim, Report
from .experiments import Evidence
from .figures import (
    REG_FIGS,
    TRACK_FIGS,
    fig_ratio1_mechanism,
    fig_regulation,
    fig_tracking,
    why_blank,
)
from .tables import design_limit_rows, gain_rows, parameter_rows, reading_row, run_row

__all__ = ["Figures", "draw", "write_section"]

#: (bound, path, caption note) per regulation bound; (ratio, path_t, path_r, note) per ratio.
Figures = dict[str, list[tuple[Any, ...]]]


def draw(ev: Evidence, out: Path, plt: Any) -> Figures:
    """Draw Figs. 3.2-3.12 (those of the configured bounds and ratios) under
    ``out/figures``; returns their paths, relative to ``out``, with caption notes."""
    cfg = ev.cfg
    reg = []
    for b in cfg.regulation_bounds:
        group = [r for r in ev.of("regulation") if r.bound == b]
        reg.append((b, fig_regulation(b, group, out, plt, cfg.dpi), why_blank(group)))
    trk = []
    for ratio in cfg.tracking_ratios:
        group = [r for r in ev.of("tracking") if r.ratio == ratio]
        trk.append((ratio, fig_tracking(ratio, group, out, plt, cfg.dpi, False),
                    fig_tracking(ratio, group, out, plt, cfg.dpi, True), why_blank(group)))
    thrust = []
    for b in cfg.thrust_bounds if ev.of("regulation:thrust") else ():
        group = [r for r in ev.of("regulation:thrust") if r.bound == b]
        thrust.append((b, fig_regulation(b, group, out, plt, cfg.dpi, "thrust reading"),
                       why_blank(group)))  # fmt: skip
    mech = []
    t1, small = ev.find("tracking", "tube", ratio=1), ev.find("tracking:small-angle", "tube")
    if t1 is not None and small is not None:
        mech.append((fig_ratio1_mechanism([("exact Euler kinematics (ours)", t1),
                                           ("small-angle kinematics (3.10)", small)],
                                          out, plt, cfg.dpi),))  # fmt: skip
    return {"regulation": reg, "tracking": trk, "thrust": thrust, "mechanism": mech}


def _gain_paragraph(gains: dict[str, Any]) -> str:
    zf, zk, zr = gains["z_fit"], gains["z_at_KT"], gains["z_at_R"]
    return (
        f"The x and y entries are dlqr's. The z entries are not: with the stated K_T = "
        f"{gains['K_T']:g} (input gain of u_T) dlqr gives "
        f"{np.round(gains['ours'][4:], 4).tolist()}."
        f" Only the pair (b_z, R_z) = ({zf['b_z']:.4g}, {zf['R_z']:.4g}) reproduces "
        f"{np.round(zf['gain'], 4).tolist()} (the entries' ratio fixes R_z / b_z² = "
        f"{zf['R_z'] / zf['b_z'] ** 2:.3g}, their size b_z). Keeping b_z = K_T, R_z = "
        f"{zk['R_z']:.4g} matches the position entry but gives "
        f"{np.round(zk['gain'], 4).tolist()}; keeping R_z = 0.001, the closest is b_z = "
        f"{zr['b_z']:.4g} with {np.round(zr['gain'], 4).tolist()}. lossympc uses dlqr's K.")


def write_section(ev: Evidence, figs: Figures, claims: list[Claim], report: Report) -> None:
    """Add the chapter 3 section (parameters, gain, regulation, bisection, tracking, claims)
    to ``report``."""
    cfg, bis = ev.cfg, ev.bisection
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
    report.table(parameter_rows(ev))
    report.heading("Tube gain K", 3)
    report.table(gain_rows(ev.gains), caption="K = dlqr(A, B, 10 I, 0.001 I), dt = 0.02 s"
                 " (u = K x), beside the thesis' quoted K")  # fmt: skip
    report.paragraph(_gain_paragraph(ev.gains))
    report.heading("3.4.1 Regulation with different models", 3)
    for b, rel, why in figs["regulation"]:
        num = REG_FIGS.get(b)
        report.figure(rel, f"{'Fig. ' + num + ' — ' if num else ''}translational motion, "
                      f"regulation from (0.5, 0.3, 0) m, T̄d = {b:g}, perfect attitude."
                      f"{why}")
    report.table([run_row(r) for r in ev.of("regulation")],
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
    for ratio, rel_t, rel_r, why in figs["tracking"]:
        nums = TRACK_FIGS.get(ratio, (None, None))
        for rel, num, kind in ((rel_t, nums[0], "translational motion: position (solid) vs "
                                "reference (dashed)"),
                               (rel_r, nums[1], "rotational motion: Euler angles (solid) and "
                                "reference angles from the outer loop (dotted)")):  # fmt: skip
            report.figure(rel, f"{'Fig. ' + num + ' — ' if num else ''}{kind}, ratio {ratio} "
                          f"(outer period {0.02 * ratio:g} s), per scheme.{why}")  # fmt: skip
    report.table([run_row(r) for r in ev.runs if r.case in ("tracking", "diagnostic")],
                 caption=f"tracking runs ({cfg.tracking_duration:g} s; T̄d = 0.5); fluctuation "
                 "windows early/late; the diagnostic row is not in the thesis")  # fmt: skip
    if cfg.readings and any(":" in r.case for r in ev.runs):
        _write_readings(ev, figs, report)
    report.heading("Claims of section 3.4", 3)
    report.paragraph(
        "Each claim is judged under our defaults and, where another reading of the thesis "
        "changes the outcome, again under that reading, with the scenario key that makes the "
        "difference (every reading is a `--set` away, e.g. `lossympc simulate "
        "thesis-ch3-regulation --set control.scheme=tube --set wind.entry=thrust`).")
    report.claims(claims)


def _write_readings(ev: Evidence, figs: Figures, report: Report) -> None:
    cfg = ev.cfg
    report.heading("The thesis' readings (issue 9)", 3)
    report.paragraph(
        "Where the thesis can be read another way, the same experiments are flown again under "
        "that reading: T̄d as a thrust force in N along z_B (`wind.entry = thrust`, the tube "
        "designed to ε = 1e-4: `control.tube_eps`), Lyapunov MPC with λ_p = c_p = "
        f"{cfg.lyapunov_gain:g} (`control.lambda_p`, `control.c_p`) over wind seeds "
        f"{', '.join(str(s) for s in cfg.lyapunov_seeds)}, the staircase reference for the "
        "inner loop (`inner.reference = hold`) and the small-angle kinematics (3.10) "
        "(`plant.kinematics = small-angle`). The claims table below shows both verdicts.")
    if ev.design_limits:
        report.table(design_limit_rows(ev.design_limits),
                     caption="largest T̄d at which the tube design exists (Assumption 3), "
                     "per reading of T̄d: design only, no flight")  # fmt: skip
    if ev.bisection_thrust:
        b = ev.bisection_thrust
        report.paragraph(
            f"Flights under the thrust reading (same definition as above): largest feasible "
            f"{b['largest_feasible']:.4g}, smallest infeasible {b['smallest_infeasible']:.4g} "
            f"(bisection to {b['tol']:g}).")
        report.table(b["evaluations"], caption="bisection under the thrust reading, in order")
    for b, rel, why in figs.get("thrust", []):
        num = REG_FIGS.get(b)
        report.figure(rel, f"{'Fig. ' + num + ' under the thrust reading — ' if num else ''}"
                      f"regulation, T̄d = {b:g} N along z_B for all three schemes (the same "
                      f"disturbance), perfect attitude.{why}")  # fmt: skip
    for (rel,) in figs.get("mechanism", []):
        report.figure(rel, "Ratio 1, tube MPC: the 1 m initial error saturates θʳ at Table "
                      "3.2's 2 rad, beyond π/2; with the exact Euler kinematics the plant "
                      "reaches the singularity, with the small-angle kinematics (3.10) it "
                      "does not.")  # fmt: skip
    report.table([reading_row(r) for r in ev.runs if ":" in r.case],
                 caption="flights under the thesis' readings")
