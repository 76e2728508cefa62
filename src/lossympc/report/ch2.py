"""Chapter 2 reproduced: Figures 2.3-2.6 equivalents, a campaign table and the claims.

Group A is the proposed dropout-output-feedback MPC on ``thesis-ch2``; Group B
is Mayne et al. 2006 (``thesis-ch2-groupB``: no S-C dropouts, zero input on
C-A loss) with the SAME gains K and L as Group A (the thesis: "identical
simulation setups"), the same seeds, hence the same C-A dropout pattern and
the same disturbances.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..scenarios import load_scenario
from ..sim.ch2_experiments import design_groups, with_gains
from ..sim.linear import EpisodeRunner, simulate
from .html import Claim, Report
from .progress import quiet


@dataclass(frozen=True)
class Ch2Config:
    episodes: int = 300
    seed: int = 0
    figure_episode: int = 0
    #: the convergence runs: the thesis' 50 steps are too short to see x reach E ⊕ S
    long_steps: int = 400
    long_episodes: int = 300


QUICK = Ch2Config(episodes=40, long_episodes=40)


def _fmt_matrix(M: np.ndarray) -> str:
    """A gain matrix to 3 significant digits, rows separated by ``;`` (MATLAB style)."""
    rows = np.atleast_2d(np.asarray(M, float))
    return "[" + "; ".join(" ".join(f"{v:.3g}" for v in r) for r in rows) + "]"


def _fmt_gain_search(info: dict[str, Any]) -> str:
    """One sentence for the design's gain search (``design.info['gain_search']``)."""
    g = info.get("gain_search")
    if not g:
        return "none: K and L given by the scenario"
    chosen = dict(g.get("chosen", {}))
    tight = chosen.pop("tightening", None)
    feas = chosen.pop("x0_feasible", None)
    knobs = ", ".join(f"{k} = {v:.3g}" if isinstance(v, float) else f"{k} = {v}"
                      for k, v in chosen.items() if v is not None)
    text = f"{g.get('evaluations', '?')} candidates searched; chosen {knobs or 'the default'}"
    if isinstance(tight, float):
        text += f", tightening {tight:.3g}"
    if feas is not None:
        text += ", x0 feasible" if feas else ", x0 not feasible"
    return text


def run_ch2(out_dir: str | Path, report: Report, cfg: Ch2Config = Ch2Config(), *,
            log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the chapter 2 experiments, write figures under ``out_dir/figures`` and add the
    section to ``report``. Returns the measured numbers. ``log`` is called with a short line
    as each step finishes (``lossympc reproduce`` prints them)."""
    log = log or quiet
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    groups = design_groups()
    sc_a, design_a, sc_b, design_b = (groups.scenario_a, groups.design_a, groups.scenario_b,
                                      groups.design_b)  # fmt: skip
    K, L = design_a.K, design_a.L
    log("designs of Group A and Group B done")
    ds_a, sum_a = simulate(sc_a, cfg.episodes, cfg.seed, design=design_a)
    ds_b, sum_b = simulate(sc_b, cfg.episodes, cfg.seed, design=design_b)
    ep_a = EpisodeRunner(sc_a, design_a).run(cfg.seed, cfg.figure_episode)
    ep_b = EpisodeRunner(sc_b, design_b).run(cfg.seed, cfg.figure_episode)
    log(f"{cfg.episodes} episodes per group done")

    figs = []
    # thesis-ch2 is dimensionless (section 2.5 gives no units): say so on every axis
    xlo, xhi = _box(design_a.X if design_a.X is not None else sc_a.X, 2)
    ulo, uhi = _box(design_a.U if design_a.U is not None else sc_a.U, 1)
    # Figure 2.3: GRPI set O, E, and the estimation error trajectory
    fig, ax = plt.subplots(figsize=(8.5, 5.5))
    # O filled, E on top hatched and unfilled: where they coincide (they often do) both show
    design_a.sets["O"].set.plot(ax=ax, color="0.6", edgecolor="k",
                                label="O (GRPI, phase starts)")  # fmt: skip
    design_a.sets["E"].set.plot(ax=ax, color="tab:red", fill=False, linestyle="--",
                                hatch="//", linewidth=1.8,
                                label="E (every reachable error; O ⊆ E)")  # fmt: skip
    e = np.vstack([ep_a["x"] - ep_a["xhat"], ep_a["x_final"] - ep_a["xhat_final"]])
    ax.plot(e[:, 0], e[:, 1], "b.-", lw=0.8, ms=3, label="e_k = x_k − x̂_k")
    ax.plot(*e[0], "ko", label="e_0")
    ax.set_xlabel("e1 (–, dimensionless)")
    ax.set_ylabel("e2 (–)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    ax.set_title("Fig. 2.3: GRPI set of the estimation error")
    figs.append(_save(fig, out, "ch2_fig2_3_grpi.png", plt))

    # Figure 2.4: real, estimated and nominal states
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
    k = np.arange(len(ep_a["x"]))
    for i, axi in enumerate(axes):
        axi.plot(k, ep_a["x"][:, i], "k-", label="real x")
        axi.plot(k, ep_a["xhat"][:, i], "b--", label="estimated x̂")
        axi.plot(k, ep_a["xbar"][:, i], "r:", label="nominal x̄")
        _bounds(axi, xlo[i], xhi[i], f"X bound on x{i + 1}")
        axi.set_xlabel("time step k")
        axi.set_ylabel(f"x{i + 1} (–)")
        axi.legend(fontsize=8)
    axes[0].set_title("Fig. 2.4: state trajectories (Group A)")
    figs.append(_save(fig, out, "ch2_fig2_4_states.png", plt))

    # Figure 2.5: estimation error of Group A vs Group B
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    e_b = ep_b["x"] - ep_b["xhat"]
    for i, axi in enumerate(axes):
        axi.plot(k, e[:-1, i], "b-", label="Group A (S-C dropouts)")
        axi.plot(k, e_b[:, i], "r--", label="Group B (no S-C dropouts)")
        drops = np.flatnonzero(~ep_a["y_received"])
        axi.plot(drops, np.zeros_like(drops, dtype=float), "kx", ms=4, label="S-C dropout (A)")
        axi.set_xlabel("time step k")
        axi.set_ylabel(f"e{i + 1} = x{i + 1} − x̂{i + 1} (–)")
        axi.legend(fontsize=8)
    axes[0].set_title("Fig. 2.5: estimation error comparison")
    figs.append(_save(fig, out, "ch2_fig2_5_error.png", plt))

    # Figure 2.6: real states and inputs of A vs B (two rows, so each panel is wide)
    fig, axd = plt.subplot_mosaic([["x1", "x2"], ["u", "u"]], figsize=(12, 8))
    for i in range(2):
        axi = axd[f"x{i + 1}"]
        axi.plot(k, ep_a["x"][:, i], "b-", label="Group A")
        axi.plot(k, ep_b["x"][:, i], "r--", label="Group B")
        _bounds(axi, xlo[i], xhi[i], "X bound")
        axi.set_ylabel(f"x{i + 1} (–)")
    axu = axd["u"]
    axu.step(k, ep_a["u"][:, 0], "b-", where="post", label="Group A")
    axu.step(k, ep_b["u"][:, 0], "r--", where="post", label="Group B")
    _bounds(axu, ulo[0], uhi[0], "U bound")
    axu.set_ylabel("u applied (–)")
    for axi in axd.values():
        axi.set_xlabel("time step k")
        axi.legend(fontsize=9)
        axi.grid(alpha=0.3)
    axd["x1"].set_title("Fig. 2.6: real states and inputs")
    figs.append(_save(fig, out, "ch2_fig2_6_inputs.png", plt))

    # Convergence (Theorem 5): the same episodes, run for long_steps
    longer = [f"simulation.steps={cfg.long_steps}"]
    ds_la, _ = simulate(load_scenario("thesis-ch2", longer), cfg.long_episodes, cfg.seed,
                        design=design_a)  # fmt: skip
    ds_lb, _ = simulate(with_gains("thesis-ch2-groupB", K, L, longer), cfg.long_episodes,
                        cfg.seed, design=design_b)  # fmt: skip
    ES = design_a.sets["E"].set.minkowski_sum(design_a.sets["S"].set)
    conv = _convergence(ds_la["x"].values, ds_lb["x"].values, ES)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    ES.plot(ax=axes[0], color="0.8", label="E ⊕ S")
    for xe in ds_la["x"].values[:10]:
        axes[0].plot(xe[:, 0], xe[:, 1], "-", lw=0.7)
    axes[0].plot(*sc_a.x0, "ko", label="x0")
    axes[0].set_xlabel("x1 (–)")
    axes[0].set_ylabel("x2 (–)")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"Group A, 10 episodes of {cfg.long_steps} steps")
    kk = np.arange(cfg.long_steps)
    for name, xs, style in (("Group A", ds_la["x"].values, "b"),
                            ("Group B", ds_lb["x"].values, "r")):  # fmt: skip
        nx = np.max(np.abs(xs), axis=2)
        axes[1].semilogy(kk, np.median(nx, axis=0), style + "-", label=f"{name} median")
        axes[1].fill_between(kk, np.percentile(nx, 5, axis=0), np.percentile(nx, 95, axis=0),
                             color=style, alpha=0.15, label=f"{name} 5-95 %")  # fmt: skip
    axes[1].axvline(sc_a.steps, color="k", ls=":", label=f"the thesis' {sc_a.steps} steps")
    axes[1].set_xlabel("time step k")
    axes[1].set_ylabel("‖x_k‖∞ (–)")
    axes[1].legend(fontsize=8)
    axes[1].set_title("Convergence to E ⊕ S (Theorem 5)")
    figs.append(_save(fig, out, "ch2_convergence.png", plt))

    rows = [_campaign_row("A (proposed)", sum_a, ds_a),
            _campaign_row("B (Mayne 2006)", sum_b, ds_b)]
    res = _claims(design_a, design_b, ep_a, ep_b, sum_a, sum_b, rows, conv)

    report.heading("Chapter 2: output-feedback MPC under packet dropouts")
    report.paragraph(
        f"Scenario thesis-ch2 (section 2.5); {cfg.episodes} episodes of "
        f"{sc_a.steps} steps per group, seed {cfg.seed}; figures show episode "
        f"{cfg.figure_episode}. The thesis gives no K or L: the design step searched "
        "them (see 'Parameters'). The example is dimensionless (section 2.5 gives no units): "
        "axes marked (–); time is the step index k. Grey dash-dot lines are the bounds of X "
        "and U."
    )
    report.heading("Parameters we had to choose", 3)
    report.table(
        [
            {"parameter": "K", "value": _fmt_matrix(K),
             "how": design_a.info.get("gain_search", {}).get("parametrization", "given")},
            {"parameter": "L", "value": _fmt_matrix(L), "how": "same search (A1 = A + L C)"},
            {"parameter": "gain search", "value": _fmt_gain_search(design_a.info),
             "how": "smallest "
             "tightening among candidates with x0 feasible"},
            {"parameter": "ERPI dwell", "value": str(design_a.info.get("erpi_tau", "—")),
             "how": "re-optimizing controller: S must absorb 1 reception then T+ losses"},
            {"parameter": "W, V", "value": "boxes ±0.001, ±0.01",
             "how": "outer boxes of the thesis' 2-norm balls"},
            {"parameter": "Group B gains", "value": "same K, L as Group A", "how": "fair"},
        ]
    )
    for rel, cap in zip(figs, [
        "Fig. 2.3 — O (grey fill), E (red hatching, dashed outline; where only the hatched "
        "grey shows, E and O coincide) and the estimation error of one Group A episode.",
        "Fig. 2.4 — real, estimated and nominal states (Group A).",
        "Fig. 2.5 — estimation error: Group A (S-C dropouts) vs Group B (none).",
        "Fig. 2.6 — real states and inputs, Group A vs Group B (zero input on C-A loss); "
        "grey dash-dot lines: the bounds of X and U.",
        f"Convergence over {cfg.long_steps} steps ({cfg.long_episodes} episodes per group): "
        "the real state enters E ⊕ S and stays (Theorem 5).",
    ], strict=True):
        report.figure(rel, cap)
    report.heading("Campaign", 3)
    report.table(rows, caption="per group, over all episodes")
    report.heading("Claims of section 2.5", 3)
    report.claims(res["claims"])
    return {"rows": rows, "K": K.tolist(), "L": L.tolist(), **res["numbers"]}


def _box(P: Any, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Bounding box ``(lo, hi)`` of polytope ``P`` (``±inf`` where unknown or unbounded)."""
    try:
        lo, hi = P.bounding_box()
        return np.asarray(lo, float), np.asarray(hi, float)
    except Exception:  # noqa: BLE001 - a figure without constraint lines, never a failure
        return np.full(n, -np.inf), np.full(n, np.inf)


def _bounds(ax: Any, lo: float, hi: float, label: str) -> None:
    """Draw the constraint ``lo <= . <= hi`` as grey dash-dot lines (finite ends only)."""
    first = True
    for v in (lo, hi):
        if np.isfinite(v):
            ax.axhline(v, color="0.4", ls="-.", lw=1, label=label if first else None)
            first = False


def _save(fig: Any, out: Path, name: str, plt: Any) -> str:
    fig.tight_layout()
    fig.savefig(out / "figures" / name, dpi=110)
    plt.close(fig)
    return f"figures/{name}"


def _campaign_row(name: str, summ: Any, ds: Any) -> dict[str, Any]:
    steps = ds.sizes["k"]
    return {
        "group": name,
        "episodes": int(len(summ)),
        "S-C drop rate": float(summ["sensor_drop_rate"].mean()),
        "C-A drop rate": float(summ["actuator_drop_rate"].mean()),
        "max state excess": float(summ["max_state_excess"].max()),
        "max input excess": float(summ["max_input_excess"].max()),
        "infeasible steps": int(summ["infeasible_steps"].sum()),
        "error outside E (steps)": _int_or_nan(summ["error_outside_E"].sum()),
        "x̂-x̄ outside S (steps)": _int_or_nan(summ["dev_outside_S"].sum()),
        # only steps on a buffered plan test Theorem 3 (a new plan's OCP imposes x̂ − x̄0 ∈ S)
        "buffered steps": _int_or_nan(summ["buffered_steps"].sum()),
        "x̂-x̄ outside S, buffered": _int_or_nan(summ["dev_outside_S_buffered"].sum()),
        "mean final |x|": float(summ["final_distance"].mean()),
        "mean cost": float(summ["cost"].mean()),
        "steps": int(steps),
    }


def _int_or_nan(v: Any) -> Any:
    try:
        return int(v)
    except (TypeError, ValueError):
        return float("nan")


def _settle_step(x: np.ndarray, radius: float) -> int:
    """First step after which ``|x|_inf`` stays below ``radius`` (len if never)."""
    big = np.flatnonzero(np.max(np.abs(x), axis=1) > radius)
    return int(big[-1] + 1) if len(big) else 0


def _entry_steps(xs: np.ndarray, region: Any) -> np.ndarray:
    """Per episode, the first step from which ``x_k`` stays in ``region`` (len if never)."""
    n_ep, n_k, _ = xs.shape
    inside = region.contains_points(xs.reshape(-1, xs.shape[2])).reshape(n_ep, n_k)
    out = np.full(n_ep, n_k)
    for i, row in enumerate(inside):
        outside = np.flatnonzero(~row)
        out[i] = 0 if outside.size == 0 else (outside[-1] + 1)
    return out


def _convergence(xs_a: np.ndarray, xs_b: np.ndarray, ES: Any) -> dict[str, Any]:
    n_k = xs_a.shape[1]
    entry = _entry_steps(xs_a, ES)
    settle_a = np.array([_settle_step(x, 0.1) for x in xs_a])
    settle_b = np.array([_settle_step(x, 0.1) for x in xs_b])
    return {
        "steps": n_k,
        "episodes": int(xs_a.shape[0]),
        "entered": int((entry < n_k).sum()),
        "entry_median": float(np.median(entry)),
        "entry_max": int(entry.max()),
        "settle_a_median": float(np.median(settle_a)),
        "settle_b_median": float(np.median(settle_b)),
        "faster_a": float(np.mean(settle_a < settle_b)),
        "slower_a": float(np.mean(settle_a > settle_b)),
    }


def _claims(design_a, design_b, ep_a, ep_b, sum_a, sum_b, rows, conv) -> dict[str, Any]:
    a, b = rows
    O = design_a.sets["O"].set
    ea = ep_a["x"] - ep_a["xhat"]
    eb = ep_b["x"] - ep_b["xhat"]
    err_a, err_b = float(np.mean(np.abs(ea[3:]))), float(np.mean(np.abs(eb[3:])))
    settle_a = _settle_step(ep_a["x"], 0.1)
    settle_b = _settle_step(ep_b["x"], 0.1)
    drop = 0.5 * (a["S-C drop rate"] + a["C-A drop rate"])
    claims = [
        Claim("Estimation errors stay in the GRPI set / E for all admissible dropouts",
              "confined to O (Fig. 2.3), and to E at every time",
              f"error outside E in {a['error outside E (steps)']} steps of "
              f"{a['episodes'] * a['steps']}; e0 in O: {bool(O.contains_points(ea[0]))}",
              "agree" if a["error outside E (steps)"] == 0 else "disagree",
              "E is the hull of every reachable error (Corollary 1 as printed is wrong)"),
        Claim("x̂ − x̄ is bounded by S", "deviations always bounded by S (Fig. 2.4)",
              f"outside S on {a['x̂-x̄ outside S, buffered']} of {a['buffered steps']} "
              f"buffered steps (the test of Theorem 3), {a['x̂-x̄ outside S (steps)']} of all",
              "agree" if a["x̂-x̄ outside S (steps)"] == 0 and a["buffered steps"] > 0
              else "disagree",
              "S computed for a re-optimizing controller (dwell 1); a step that starts a new "
              "plan cannot fail (its OCP imposes x̂ − x̄0 ∈ S), nor can Group B"),
        Claim("Constraints hold and every OCP is feasible (recursive feasibility)",
              "stability and recursive feasibility validated under 40 % dropouts",
              f"max state excess {a['max state excess']:.2e}, max input excess "
              f"{a['max input excess']:.2e}, infeasible steps {a['infeasible steps']}",
              "agree" if a["max state excess"] <= 1e-9 and a["max input excess"] <= 1e-9
              and a["infeasible steps"] == 0 else "disagree", ""),
        Claim("The network endures about 40 % packet dropouts",
              "40 % packet dropouts", f"realized mean drop rate {drop:.1%} (S-C "
              f"{a['S-C drop rate']:.1%}, C-A {a['C-A drop rate']:.1%})",
              "agree" if 0.3 <= drop <= 0.5 else "partial",
              "episodes start with a received run (the thesis measures the first two)"),
        Claim("The real state is steered to S ⊕ E around the origin (Theorem 5)",
              "x_k ends in S ⊕ E (Fig. 2.4)",
              f"{conv['entered']} of {conv['episodes']} episodes of {conv['steps']} steps "
              f"enter E ⊕ S and stay (median step {conv['entry_median']:.0f}, latest "
              f"{conv['entry_max']}); after the thesis' {a['steps']} steps mean |x| is "
              f"{a['mean final |x|']:.3g}",
              "agree" if conv["entered"] == conv["episodes"] else "disagree",
              f"{a['steps']} steps (1 s) are too short to see it; the thesis' figure "
              "cannot be checked"),
        Claim("Group A's estimation error exceeds Group B's once S-C losses start",
              "larger in Group A from the third iteration (Fig. 2.5)",
              f"mean |e| after k=3: A {err_a:.3g}, B {err_b:.3g} (episode shown)",
              "agree" if err_a > err_b else "disagree", ""),
        Claim("Group A converges faster than Group B (buffer compensation)",
              "A converges faster (Fig. 2.6)",
              f"median steps to stay in |x|∞ < 0.1 over {conv['steps']} steps: A "
              f"{conv['settle_a_median']:.0f}, B {conv['settle_b_median']:.0f}; A faster in "
              f"{conv['faster_a']:.0%} of episodes, slower in {conv['slower_a']:.0%}; mean "
              f"cost ({a['steps']} steps) A {a['mean cost']:.3g}, B {b['mean cost']:.3g}",
              "agree" if conv["settle_a_median"] <= conv["settle_b_median"]
              and a["mean cost"] <= b["mean cost"]
              else "partial" if conv["settle_a_median"] <= conv["settle_b_median"]
              or a["mean cost"] <= b["mean cost"] else "disagree",
              "Group B gets zero input on every C-A loss (same seeds, same dropouts), but "
              "its Ū is tightened by less (no ERPI set), so it pushes harder when a packet "
              f"gets through (u_0 = {ep_b['u'][0, 0]:.3g} vs {ep_a['u'][0, 0]:.3g} in the "
              "episode shown)"),
        Claim("Group B (Mayne 2006) keeps the constraints despite C-A dropouts",
              "(not claimed; Group B has no guarantee under C-A loss)",
              f"max state excess {b['max state excess']:.2e}, infeasible steps "
              f"{b['infeasible steps']}", "partial", "for information"),
    ]
    return {"claims": claims, "numbers": {"settle_a": settle_a, "settle_b": settle_b,
                                          "err_a": err_a, "err_b": err_b,
                                          "convergence": conv}}
