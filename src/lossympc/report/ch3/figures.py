"""Chapter 3 figures: regulation (Figs. 3.2-3.4) and tracking (Figs. 3.5-3.12) from the runs.

Each function draws one PNG under ``out/figures`` and returns its path relative to ``out``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from .experiments import Run

__all__ = ["COLOR", "LABEL", "REG_FIGS", "TRACK_FIGS", "fig_ratio1_mechanism",
           "fig_regulation", "fig_tracking", "why_blank"]  # fmt: skip

LABEL = {"nominal": "conventional", "tube": "tube", "lyapunov": "Lyapunov"}
COLOR = {"nominal": "tab:blue", "tube": "tab:red", "lyapunov": "tab:green"}
#: Thesis figure numbers of the regulation bounds and of the tracking ratios.
REG_FIGS = {0.005: "3.2", 0.5: "3.3", 1.9: "3.4"}
TRACK_FIGS = {1: ("3.5", "3.6"), 3: ("3.7", "3.8"), 5: ("3.9", "3.10"), 20: ("3.11", "3.12")}
_AXES = ("x", "y", "z")
_ANGLES = ("roll φ", "pitch θ", "yaw ψ")


def _save(fig: Any, out: Path, name: str, plt: Any, dpi: int) -> str:
    fig.tight_layout()
    fig.savefig(out / "figures" / name, dpi=dpi)
    plt.close(fig)
    return f"figures/{name}"


def _mark(ax: Any, run: Run) -> None:
    t_inf = run.get("first_infeasible_time")
    t_div = run.get("diverged_time")
    if not math.isnan(t_inf):
        ax.axvline(t_inf, color="k", ls=":", lw=0.8)
    if not math.isnan(t_div):
        ax.axvline(t_div, color="m", ls="--", lw=0.8)


def why_blank(runs: list[Run]) -> str:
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


def fig_regulation(bound: float, runs: list[Run], out: Path, plt: Any, dpi: int,
                   reading: str = "") -> str:  # fmt: skip
    """Position per axis of the regulation ``runs`` at ``bound`` (one curve per scheme);
    ``reading``: a short name of the thesis' reading flown (title and file suffix)."""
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
    num = REG_FIGS.get(bound)
    title = f"Fig. {num}: " if num else ""
    extra = f", {reading}" if reading else ""
    axes[0].set_title(f"{title}translational motion, regulation, T̄d = {bound:g}{extra}")
    tag = num.replace(".", "_") if num else f"bound{bound:g}"
    suffix = "_" + "".join(c if c.isalnum() else "_" for c in reading) if reading else ""
    return _save(fig, out, f"ch3_fig{tag}_regulation{suffix}.png", plt, dpi)


def fig_tracking(ratio: int, runs: list[Run], out: Path, plt: Any, dpi: int,
                 rotational: bool) -> str:  # fmt: skip
    """Per scheme (columns), position or Euler angles (rows) of the tracking ``runs`` at
    ``ratio`` beside their references."""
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
    nums = TRACK_FIGS.get(ratio)
    num = nums[1 if rotational else 0] if nums else None
    kind = "rotational" if rotational else "translational"
    fig.suptitle((f"Fig. {num}: " if num else "") + f"{kind} motion, tracking (3.41), "
                 f"sampling ratio {ratio}")  # fmt: skip
    tag = num.replace(".", "_") if num else f"ratio{ratio}_{kind}"
    return _save(fig, out, f"ch3_fig{tag}_{kind}.png", plt, dpi)



def fig_ratio1_mechanism(runs: list[tuple[str, Run]], out: Path, plt: Any, dpi: int,
                         span: float = 3.0) -> str:  # fmt: skip
    """Tube MPC at ratio 1: pitch reference θʳ and pitch θ over the first ``span`` s for
    each ``(label, run)`` (exact and small-angle kinematics), with the 2 rad reference limit
    and the Euler singularity π/2 — saturation, then the singularity."""
    fig, axes = plt.subplots(1, len(runs), figsize=(6 * len(runs), 3.8), squeeze=False)
    for ax, (label, run) in zip(axes[0], runs, strict=True):
        ax.set_title(f"tube, ratio 1, {label}", fontsize=10)
        if run.ok:
            t = run.ds["t"].values
            sel = t <= span
            ax.plot(t[sel], run.ds["euler_ref"].values[sel, 1], color="0.3", ls=":",
                    label="θʳ (outer loop)")  # fmt: skip
            ax.plot(t[sel], run.ds["euler"].values[sel, 1], color=COLOR["tube"], label="θ")
            _mark(ax, run)
        for v, style, name in ((2.0, "--", "|θʳ| limit 2 rad"),
                               (math.pi / 2, "-.", "π/2 (singularity)")):  # fmt: skip
            ax.axhline(v, color="0.5", ls=style, lw=0.8, label=name)
            ax.axhline(-v, color="0.5", ls=style, lw=0.8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("pitch (rad)")
        ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out, "ch3_ratio1_mechanism.png", plt, dpi)
