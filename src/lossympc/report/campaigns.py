"""Campaigns, sweeps and risk in the report: the guarantee at scale and where it stops.

Three experiments on ``thesis-ch2`` (none of them in the thesis, which shows single runs):

1. a large campaign on local worker processes: every episode keeps the constraints, the error
   stays in E and the deviation in S (the thesis' claim, checked on thousands of
   realizations), and how fast;
2. a sweep over the dropout bounds of both channels: where the design stops existing (the
   sets no longer fit in the constraints, or x0 leaves the feasible region);
3. probabilistic channels: the smallest design bounds ``(tau, T)`` for a risk level from the
   exact run-length dynamic program (Remark 1's approximation done exactly), and a
   campaign with Bernoulli channels comparing the empirical fraction of realizations that
   break the bounds with that probability.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..sim.sweep import metric_label
from .html import Claim, Report
from .progress import quiet


@dataclass(frozen=True)
class CampaignsConfig:
    episodes: int = 10000
    workers: int = 2
    sensor_T: tuple[int, ...] = (1, 2, 4, 8, 16, 32)
    actuator_T: tuple[int, ...] = (1, 3, 6, 12)
    sweep_episodes: int = 100
    #: quick mode fixes the base design's K, L at every sweep point (no gain search)
    fixed_gains: bool = False
    risk_episodes: int = 2000
    risk_p: float = 0.2
    horizon_levels: tuple[float, ...] = (1e-1, 1e-2, 1e-3)


FULL = CampaignsConfig()
QUICK = CampaignsConfig(
    episodes=1000, sensor_T=(2, 8, 32), actuator_T=(3, 12), sweep_episodes=10,
    fixed_gains=True, risk_episodes=300,
)  # fmt: skip


def _matrix(M: np.ndarray) -> str:
    return str(np.round(np.asarray(M, float), 6).tolist())


def run_campaigns(
    out_dir: str | Path, report: Report, cfg: CampaignsConfig = FULL, *,
    log: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Run the three experiments into ``out_dir/campaigns``, add the section to ``report``
    (figures copied under ``out_dir/figures``). Returns the measured numbers. ``log`` is
    called with a short line as each experiment finishes (``lossympc reproduce`` prints
    them)."""
    log = log or quiet
    from ..network.risk import smallest_design_bounds, violation_probability
    from ..sim.campaign import load_problem, run_campaign
    from ..sim.results import violation_counts
    from ..sim.sweep import run_sweep

    out = Path(out_dir)
    work = out / "campaigns"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    results: dict[str, Any] = {}
    report.heading("Campaigns, sweeps and risk (thesis-ch2)")
    report.paragraph(
        "The thesis shows single realizations. Here the guarantee is checked on many random "
        "admissible dropout patterns and disturbances, the dropout bounds are swept to see "
        "where the design stops existing, and probabilistic channels are related to the "
        "design bounds they break."
    )

    # 1. a large campaign on local worker processes
    problem = load_problem("thesis-ch2")
    design = problem.design()
    res = run_campaign(problem, design, work / "large", cfg.episodes, 0, workers=cfg.workers)
    log(f"campaign of {cfg.episodes} episodes done ({res.where})")
    bad = {f"episodes: {k}": v for k, v in violation_counts(res.summary).items()}
    rate = cfg.episodes / max(res.seconds, 1e-9)
    results["large"] = {"episodes": cfg.episodes, "seconds": res.seconds,
                        "episodes_per_s": rate, "where": res.where, **bad}  # fmt: skip
    report.heading("A campaign of random realizations", 3)
    report.table(
        [{"episodes": cfg.episodes, "steps": problem.scenario.steps, "where": res.where,
          "seconds": res.seconds, "episodes/s": rate, **bad}],  # fmt: skip
        caption="thesis-ch2, bounded channels (τ, T) = (2, 3) both, uniform disturbances; "
        "lossympc simulate thesis-ch2 --episodes N --workers 2",
    )
    clean = not any(bad.values())
    report.claims([
        Claim(
            "constraints hold and OCPs stay feasible under admissible dropouts (Theorems 3-4)",
            "proved; shown on one run",
            f"{cfg.episodes} episodes: " + ", ".join(f"{k} {v}" for k, v in bad.items()),
            "agree" if clean else "disagree",
        )
    ])

    # 2. sweep over the dropout bounds of both channels
    overrides: list[str] = []
    if cfg.fixed_gains:
        overrides = [f"design.K={_matrix(design.K)}", f"design.L={_matrix(design.L)}"]
    grids = [
        "network.sensor.T=" + ",".join(map(str, cfg.sensor_T)),
        "network.actuator.T=" + ",".join(map(str, cfg.actuator_T)),
    ]
    table = run_sweep("thesis-ch2", grids, cfg.sweep_episodes, work / "sweep",
                      overrides=overrides, workers=cfg.workers, progress=False)  # fmt: skip
    log(f"sweep of {len(table)} dropout-bound points done")
    figs = []
    for metric in ("violation_fraction", "mean_cost"):
        src = work / "sweep" / f"sweep_{metric}.png"
        dst = out / "figures" / f"campaigns_sweep_{metric}.png"
        shutil.copyfile(src, dst)
        figs.append((dst.relative_to(out).as_posix(), metric))
    report.heading("Where the design stops existing: sweep of the dropout bounds", 3)
    report.paragraph(
        f"{len(table)} points (sensor T × actuator T, τ = 2 both), {cfg.sweep_episodes} "
        "episodes per point; a red × marks a point without a design (Assumption 3 fails or "
        "no invariant set) or with x0 outside the feasible region. Gains: "
        + ("K and L of the base design at every point (quick mode)." if cfg.fixed_gains
           else "searched at every point, as `lossympc sets` does.")
        + f" Command: `lossympc sweep thesis-ch2 --grid {grids[0]} --grid {grids[1]} "
        f"--episodes {cfg.sweep_episodes} --out DIR`"
    )
    for rel, metric in figs:
        report.figure(rel, f"{metric_label(metric).capitalize()} against the dropout bounds; "
                      "one line (own marker and dash) per value of the other bound. Points "
                      "without a design are red × at the bottom.")
    rows = []
    for _, r in table.iterrows():
        rows.append({
            "sensor T": int(r["network.sensor.T"]), "actuator T": int(r["network.actuator.T"]),
            "status": r["status"],
            "violation fraction": float(r["violation_fraction"]) if r["status"] == "ok"
            else float("nan"),
            "mean cost": float(r["mean_cost"]) if r["status"] == "ok" else float("nan"),
            "why not": "" if r["reason"] is None or r["status"] == "ok" else str(r["reason"]),
        })  # fmt: skip
    report.table(rows, caption="sweep points")
    ran = table[table["status"] == "ok"]
    results["sweep"] = {
        "points": len(table), "ran": len(ran),
        "violations": int((ran["violation_fraction"] > 0).sum()),
    }  # fmt: skip

    # 3. probabilistic channels
    horizon = int(problem.scenario.steps)
    channels = [
        ("bernoulli p = 0.1", {"model": "bernoulli", "p": 0.1}),
        ("bernoulli p = 0.2", {"model": "bernoulli", "p": 0.2}),
        ("bernoulli p = 0.4", {"model": "bernoulli", "p": 0.4}),
        (
            "gilbert-elliott p = 0.5, q = 0.7 (P(lost | lost) = p, P(received | received) = q)",
            {"model": "gilbert-elliott", "p": 0.5, "q": 0.7},
        ),
    ]
    rows = []
    for label, ch in channels:
        row: dict[str, Any] = {"channel": label}
        for level in cfg.horizon_levels:
            tau, T, prob = smallest_design_bounds(ch, horizon, level)
            row[f"(τ, T) at {level:g}"] = f"({tau}, {T}), P = {prob:.2g}"
        rows.append(row)
    report.heading("Probabilistic channels: design bounds for a risk level", 3)
    report.paragraph(
        f"The smallest dropout bound T (then the largest τ) whose probability of being broken "
        f"within {horizon} steps is below the level, computed exactly by dynamic programming "
        "over run lengths (lossympc risk --channel TABLE --horizon STEPS --level P)."
    )
    report.table(rows, caption=f"design bounds over a horizon of {horizon} steps")
    p = cfg.risk_p
    spec = f'{{model="bernoulli", p={p}, tau=1, T=3}}'
    rproblem = load_problem("thesis-ch2", [f"network.sensor={spec}", f"network.actuator={spec}"])
    rres = run_campaign(rproblem, None, work / "risk", cfg.risk_episodes, 0,
                        workers=cfg.workers)  # fmt: skip
    log(f"risk campaign of {cfg.risk_episodes} episodes done")
    risk = rres.risk
    exact = violation_probability({"model": "bernoulli", "p": p}, horizon, 1, 3)
    rows = []
    for name in ("sensor", "actuator"):
        c = risk["channels"][name]
        rows.append({
            "channel": name, "model": f"bernoulli p = {p}", "design (τ, T)": "(1, 3)",
            "episodes breaking the bounds": c["episodes_breaking_bounds"],
            "fraction": c["fraction_breaking_bounds"], "exact probability": exact,
            "of them with a constraint broken": c["breaking_bounds_and_constraint"],
        })  # fmt: skip
    report.table(rows, caption=f"{cfg.risk_episodes} episodes with Bernoulli channels in both "
                 "links; the design assumes (τ, T) = (1, 3)")  # fmt: skip
    se = np.sqrt(exact * (1 - exact) / cfg.risk_episodes)
    fracs = [risk["channels"][n]["fraction_breaking_bounds"] for n in ("sensor", "actuator")]
    within = risk["constraint_broken_within_bounds"]
    report.claims([
        Claim(
            "the fraction of realizations breaking (τ, T) matches the exact probability",
            "Remark 1: an approximation of the probability",
            f"empirical {fracs[0]:.4f} / {fracs[1]:.4f} vs exact {exact:.4f} "
            f"(±{2 * se:.4f} at 2σ)",
            "agree" if all(abs(f - exact) <= 3 * se for f in fracs) else "disagree",
            "the dynamic program is exact; the thesis gives no number",
        ),
        Claim(
            "no constraint is broken while the realization respects the design bounds",
            "implied by Theorems 3-4",
            f"{within} of {cfg.risk_episodes - risk['episodes_breaking_any_bound']} episodes "
            f"within the bounds broke a constraint; {risk['episodes_breaking_constraint']} in "
            "all",
            "agree" if within == 0 else "disagree",
        ),
    ])
    results["risk"] = {"exact": exact, "fractions": fracs, "within_bounds_broken": within}
    return results
