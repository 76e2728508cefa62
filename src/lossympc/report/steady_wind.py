"""Report section: hover in a steady wind with and without offset-free action (issue 14).

Runs the built-ins ``steady-wind-hover`` (nonlinear plant, sliding-mode loop) and
``rotorpy-steady-wind`` (RotorPy; skipped when RotorPy is absent), each with
``control.offset_free`` true and false, and plots the position error ``||p - p^r||`` over time
(one panel per plant) and the disturbance estimate.  Called from
:func:`lossympc.report.ch3.run_ch3`.
"""

from __future__ import annotations

import importlib.util
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..scenarios import load_scenario
from ..sim.quadrotor_scenario import run_quadrotor_scenario
from .html import Report

__all__ = ["STEADY_WIND_SCENARIOS", "run_steady_wind"]

#: (built-in scenario, plant label) pairs of the section.
STEADY_WIND_SCENARIOS = (
    ("steady-wind-hover", "nonlinear plant, outer loop 10 Hz, 5 N steady force + gusts"),
    ("rotorpy-steady-wind", "RotorPy Hummingbird, 2 m/s steady wind + 0.5 m/s gusts"),
)


def _last_second(ds: Any) -> tuple[float, float]:
    t = ds["t"].values
    e = np.linalg.norm(ds["p"].values - ds["p_ref"].values, axis=1)
    sel = (t >= t[-1] - 1.0 + 1e-9) & np.isfinite(e)
    return (float(e[sel].mean()), float(e[sel].max())) if sel.any() else (math.nan, math.nan)


def run_steady_wind(
    out: Path, report: Report, plt: Any, dpi: int, duration: float,
    scenarios: tuple[tuple[str, str], ...] = STEADY_WIND_SCENARIOS,
) -> list[dict[str, Any]]:  # fmt: skip
    """Fly each scenario of :data:`STEADY_WIND_SCENARIOS` for ``duration`` s with and without
    offset-free action, write ``figures/steady_wind.png`` under ``out`` and add the section to
    ``report`` (``scenarios``: (name, label) pairs, default all).  Returns one
    row per flight (scenario, offset_free, mean/max error over the
    last second in m, infeasible share, final ``d_hat``)."""
    rows: list[dict[str, Any]] = []
    flights = []
    for name, label in scenarios:
        if name.startswith("rotorpy") and importlib.util.find_spec("rotorpy") is None:
            rows.append({"scenario": name, "offset-free": "-", "status": "RotorPy not installed"})
            continue
        for on in (False, True):
            sc = load_scenario(name, [f"simulation.duration={duration}",
                                      f"control.offset_free={'true' if on else 'false'}"])
            ds, summary = run_quadrotor_scenario(sc)
            mean, peak = _last_second(ds)
            rows.append({
                "scenario": name, "offset-free": "yes" if on else "no",
                "mean ‖p‖ last 1 s (m)": round(mean, 4), "max ‖p‖ last 1 s (m)": round(peak, 4),
                "infeasible share": round(float(summary["infeasible_fraction"]), 4),
                "d̂ at the end": np.round(ds["d_hat"].values[-1], 4).tolist() if on else "-",
                "status": "ok" if math.isnan(summary["diverged_time"]) else "diverged",
            })  # fmt: skip
            flights.append((name, label, on, ds))
    names = [n for n, _ in scenarios if any(f[0] == n for f in flights)]
    if names:
        fig, axes = plt.subplots(2, len(names), figsize=(6 * len(names), 6), squeeze=False)
        for j, name in enumerate(names):
            for n, label, on, ds in flights:
                if n != name:
                    continue
                t = ds["t"].values
                e = np.linalg.norm(ds["p"].values - ds["p_ref"].values, axis=1)
                style = {"color": "tab:red" if on else "tab:blue", "lw": 1.1}
                axes[0, j].plot(t, e, label=("with" if on else "without") + " offset-free",
                                **style)  # fmt: skip
                axes[0, j].set_title(label, fontsize=9)
                if on:
                    for i, ax_name in enumerate(("θ (x)", "φ (y)", "u_T (z)")):
                        axes[1, j].plot(t, ds["d_hat"].values[:, i], lw=1.0, label=ax_name)
            axes[0, j].set_ylabel("‖p − pʳ‖ (m)")
            axes[0, j].legend(fontsize=8)
            axes[1, j].set_ylabel("d̂ (input units)")
            axes[1, j].set_xlabel("t (s)")
            axes[1, j].legend(fontsize=8)
        fig.tight_layout()
        fig.savefig(out / "figures" / "steady_wind.png", dpi=dpi)
        plt.close(fig)
    report.heading("Hold position in a steady wind: offset-free MPC (not in the thesis)", 3)
    report.paragraph(
        "The outer loop's model (3.21) augmented with a constant input-channel disturbance, "
        "estimated from the measured state (predict-only on lost S-C packets), and a target "
        "u_s = −d̂ that cancels it (Pannocchia and Rawlings 2003; Maeder, Borrelli and Morari "
        "2009); `control.offset_free = true`. Built-ins steady-wind-hover and "
        "rotorpy-steady-wind, each flown with and without it "
        "(`--set control.offset_free=false`). The tube's W then covers the estimation error "
        "(docs/decisions.md).")
    if names:
        report.figure("figures/steady_wind.png",
                      "Position error with (red) and without (blue) offset-free action, and the "
                      "disturbance estimate d̂ (rad, rad, command units).")  # fmt: skip
    report.table(rows, caption=f"steady-wind flights ({duration:g} s)")
    return rows
