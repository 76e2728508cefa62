"""Chapter 3 claims: one small function per claim of section 3.4, each judging the
:class:`~lossympc.report.ch3.experiments.Evidence` and returning its
:class:`~lossympc.report.html.Claim` rows (none when the evidence was not run).

:data:`CLAIMS` lists them in the report's order; :func:`judge` applies them.  Definitions:
*stabilize* = no divergence and late-phase RMS ‖p‖ ≤ 0.25 ‖p0‖; *tracks* = no divergence and
RMS error after 5 s below 0.5 m; *fail* = design fails, an OCP is infeasible or the state
diverges.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from ..html import Claim
from .experiments import SCHEMES, Evidence, Run
from .figures import LABEL
from .tables import short

__all__ = ["CLAIMS", "judge"]

_P0_NORM = math.hypot(0.5, 0.3)  # |p0| of section 3.4.1

ClaimFn = Callable[[Evidence], list[Claim]]


def f(v: float | None, unit: str = "", nd: int = 3) -> str:
    """``v`` to ``nd`` significant digits with ``unit``; a dash for None/NaN."""
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "—"
    return f"{v:.{nd}g}{unit}"


def _missing(claim: str, thesis: str) -> Claim:
    return Claim(claim, thesis, "not run in this configuration", "partial", "")


def tracks(r: Run | None) -> bool:
    """``r`` flew, did not diverge, and its RMS error after 5 s is below 0.5 m."""
    return r is not None and r.ok and math.isnan(r.get("diverged_time")) and \
        r.get("rms_after_5s") < 0.5  # fmt: skip


def _reg(ev: Evidence, scheme: str, b: float) -> Run | None:
    return ev.find("regulation", scheme, bound=b)


def _trk(ev: Evidence, scheme: str, ratio: int) -> Run | None:
    return ev.find("tracking", scheme, ratio=ratio)


# ----------------------------------------------------------------------------- gain
def tube_gain(ev: Evidence) -> list[Claim]:
    g = ev.gains
    ours, th = g["ours"], g["thesis"]
    xy_ok = np.allclose(ours[:4], th[:4], atol=5e-5)
    zf = g["z_fit"]
    return [Claim(
        "The tube gain K is the LQR-optimal state feedback",
        "K = [−5.0333 −5.1343 5.0333 5.1343 −1.4141 −1.4563]",
        f"dlqr (0.02 s, Q = 10 I, R = 0.001 I): x, y: {np.round(ours[:4], 4).tolist()}; "
        f"z: {np.round(ours[4:], 4).tolist()}",
        "partial" if xy_ok else "disagree",
        f"x and y reproduced{'' if xy_ok else ' NOT'}; the z entries need an input gain "
        f"b_z ≈ {zf['b_z']:.4g} (K_T = {g['K_T']:g}) with R_z ≈ {zf['R_z']:.4g} — not the "
        "stated parameters; K is not hard-coded (DESIGN.md)")]  # fmt: skip


# ----------------------------------------------------------------------------- 3.4.1
def small_wind_all_stabilize(ev: Evidence) -> list[Claim]:
    rs = [_reg(ev, s, 0.005) for s in SCHEMES]
    if not all(r is not None for r in rs):
        return []
    fin = [r.ok and math.isnan(r.get("diverged_time")) and not math.isnan(r.get("settle_time"))
           for r in rs]  # fmt: skip
    return [Claim(
        "T̄d = 0.005: all three schemes stabilize the quadrotor (Fig. 3.2)",
        "all three converge to the origin",
        "; ".join(f"{LABEL[r.scheme]}: within 10 % after {f(r.get('settle_time'), ' s')}"
                  for r in rs),
        "agree" if all(fin) else "disagree",
        "perfect attitude; linear plant for conventional/tube, (3.11) for Lyapunov")]


def tube_faster(ev: Evidence) -> list[Claim]:
    n, t = _reg(ev, "nominal", 0.005), _reg(ev, "tube", 0.005)
    if not (n and t and n.ok and t.ok):
        return []
    return [Claim(
        "T̄d = 0.005: the state converges faster under tube MPC than conventional MPC",
        "tube faster (x̄_k|k is a decision variable: more aggressive inputs)",
        f"10 % settling: tube {f(t.get('settle_time'), ' s')}, conventional "
        f"{f(n.get('settle_time'), ' s')}; RMS ‖p‖: tube "
        f"{f(t.get('rms_position_error'), ' m')}, conventional "
        f"{f(n.get('rms_position_error'), ' m')}",
        "agree" if t.get("settle_time") < n.get("settle_time") else "disagree",
        "conventional MPC (3.19a) has no terminal cost; tube MPC has P")]


def lyapunov_fluctuates(ev: Evidence) -> list[Claim]:
    rs = [r for r in (_reg(ev, s, 0.005) for s in SCHEMES) if r is not None and r.ok]
    if not any(r.scheme == "lyapunov" for r in rs):
        return []
    late = {r.scheme: math.hypot(r.get("late_rms_vxy"), r.get("late_rms_vz")) for r in rs}
    top = max(late, key=late.get)
    return [Claim(
        "T̄d = 0.005: Lyapunov MPC's response shows fluctuations (sliding surface)",
        "visible fluctuations around the sliding surface",
        "late-phase (t ≥ T/2) RMS velocity: " + ", ".join(
            f"{LABEL[s]} {f(v, ' m/s')}" for s, v in late.items()),
        "agree" if top == "lyapunov" else "disagree",
        "Lyapunov's plant (3.11) takes the wind as a force along the thrust; the "
        "linear plant takes it in all three input channels")]  # fmt: skip


def vertical_disturbance(ev: Evidence) -> list[Claim]:
    v = ev.params["vehicle"]
    out = []
    for b, fig in ((0.5, "3.3"), (1.9, "3.4")):
        rb = [r for r in (_reg(ev, s, b) for s in SCHEMES) if r is not None and r.ok]
        if not rb:
            continue
        zbig = [r for r in rb if r.get("late_rms_vz") > r.get("late_rms_vxy")]
        out.append(Claim(
            f"T̄d = {b:g}: the disturbance shows mainly in the vertical motion (Fig. {fig})",
            "larger (constant) fluctuations in z than in x, y",
            "late-phase RMS velocity vz / (vx, vy): " + ", ".join(
                f"{LABEL[r.scheme]} {f(r.get('late_rms_vz'))} / {f(r.get('late_rms_vxy'))} "
                "m/s" for r in rb),
            "agree" if len(zbig) == len(rb) else "partial" if zbig else "disagree",
            "our linear plant takes d in B's three input channels (DESIGN.md): x, y see g·d "
            f"per rad, z only K_T·d = {v['K_T']:g}·d, so x, y are disturbed "
            f"{v['g'] / v['K_T']:.0f}× more; on (3.11) (Lyapunov) the force acts along the "
            "thrust, i.e. vertically"))  # fmt: skip
    return out


def tube_gap_grows(ev: Evidence) -> list[Claim]:
    n5, t5, n0, t0 = (_reg(ev, s, b) for b in (0.5, 0.005) for s in ("nominal", "tube"))
    if not all(r is not None and r.ok for r in (n5, t5, n0, t0)):
        return []
    d5 = n5.get("rms_position_error") - t5.get("rms_position_error")
    d0 = n0.get("rms_position_error") - t0.get("rms_position_error")
    return [Claim(
        "T̄d = 0.5: tube MPC outperforms conventional MPC, more evidently than at 0.005",
        "the gap grows with T̄d (larger Z, wider choice of x̄_k|k)",
        f"RMS ‖p‖ conventional − tube: {f(d0, ' m')} at 0.005, {f(d5, ' m')} at 0.5",
        "agree" if d5 > d0 > 0 else "partial" if d5 > 0 else "disagree", "")]


def tube_limit(ev: Evidence) -> list[Claim]:
    bis, v = ev.bisection, ev.params["vehicle"]
    if not bis["evaluations"]:
        return []
    lo, hi = bis["largest_feasible"], bis["smallest_infeasible"]
    last_no = next((e for e in reversed(bis["evaluations"]) if e["stays feasible"] == "no"),
                   None)  # fmt: skip
    return [Claim(
        "The largest T̄d tube MPC handles is about 1.9 (OCP infeasible above it)",
        "T̄d ≈ 1.9",
        f"stays feasible up to {lo:.3g}, fails at {hi:.3g} (bisection, tol {bis['tol']:g}); "
        f"at {hi:.3g}: {last_no['why'] if last_no else '—'}",
        "agree" if abs(lo - 1.9) <= 0.1 else "disagree",
        f"structural in our reading: W puts T̄d in u_T's channel, whose bound is "
        f"2 N/(m K_T) = {v['u_T_bound']:.3f}; a constant disturbance needs K z = −d, so K Z ⊂ U "
        f"is impossible for T̄d > {v['u_T_bound']:.3f} with ANY K. If the thesis' T̄d is a force "
        f"in N on the ±{v['thrust_dev']:g} N thrust margin, the same argument gives ≈ "
        f"{v['thrust_dev']:g}, consistent with its 1.9")]  # fmt: skip


def tube_at_19(ev: Evidence) -> list[Claim]:
    t19, t05 = _reg(ev, "tube", 1.9), _reg(ev, "tube", 0.5)
    if t19 is None:
        return []
    return [Claim(
        "T̄d = 1.9: tube MPC converges faster than at T̄d = 0.5 (Fig. 3.4)",
        "faster convergence, tube still feasible",
        ("design fails: " + short(t19.error)) if not t19.ok else
        f"10 % settling {f(t19.get('settle_time'), ' s')} vs "
        f"{f(t05.get('settle_time') if t05 else math.nan, ' s')} at 0.5",
        "disagree" if not t19.ok else
        "agree" if t05 and t19.get("settle_time") < t05.get("settle_time") else "disagree",
        "see the previous row")]  # fmt: skip


def all_robust(ev: Evidence) -> list[Claim]:
    allreg = ev.of("regulation")
    if not allreg:
        return []
    bad = []
    for r in allreg:
        late = math.hypot(r.get("late_rms_xy"), r.get("late_rms_z"))
        name = f"{LABEL[r.scheme]} @ {r.bound:g}"
        if not r.ok:
            bad.append(f"{name}: design fails")
        elif not math.isnan(r.get("diverged_time")):
            bad.append(f"{name}: diverged")
        elif not late <= 0.25 * _P0_NORM:
            bad.append(f"{name}: late RMS ‖p‖ {f(late, ' m')}")
        if r.ok and not math.isnan(r.get("first_infeasible_time")):
            bad.append(f"{name}: OCP infeasible from {r.get('first_infeasible_time'):.2f} s")
    return [Claim(
        "All three schemes stabilize the quadrotor and are robust to the wind gusts "
        "(3.4.1)", "all stabilize at 0.005, 0.5 and 1.9",
        ("exceptions: " + "; ".join(bad)) if bad else "every run stays within 25 % of "
        "‖p0‖ in its second half, every OCP feasible",
        "agree" if not bad else "partial",
        "'stabilize': no divergence and late-phase (t ≥ T/2) RMS ‖p‖ ≤ 0.25 ‖p0‖; "
        "conventional MPC has no robustness margin: the disturbance can push the state out "
        "of its feasible set (its fallback then applies)")]  # fmt: skip


# ----------------------------------------------------------------------------- 3.4.2
def ratio1_track(ev: Evidence) -> list[Claim]:
    n1, l1 = _trk(ev, "nominal", 1), _trk(ev, "lyapunov", 1)
    if not (n1 and l1):
        return []
    return [Claim(
        "Ratio 1: conventional and Lyapunov MPC track (3.41) (Fig. 3.5)",
        "both track the reference",
        f"RMS error t ≥ 5 s: conventional {f(n1.get('rms_after_5s'), ' m')}, Lyapunov "
        f"{f(l1.get('rms_after_5s'), ' m')}",
        "agree" if tracks(n1) and tracks(l1) else "disagree", "")]


def ratio1_tube_fails(ev: Evidence) -> list[Claim]:
    t1 = _trk(ev, "tube", 1)
    if t1 is None:
        return []
    diag = ev.find("diagnostic", "tube")
    tinf, tdiv = t1.get("first_infeasible_time"), t1.get("diverged_time")
    verdict = ("agree" if t1.failed and 10.0 <= tinf <= 15.0 else
               "partial" if t1.failed else "disagree")  # fmt: skip
    note = ""
    if t1.ok:
        note = (f"its first commands reach |θʳ|, |φʳ| = "
                f"{f(t1.get('max_ref_angle_0.2s'), ' rad')} (limit 2): dlqr with R = 0.001 "
                "gives ≈ −5 rad per metre, and the 1 m initial error saturates the pitch "
                "reference, which the inner loop cannot follow (Euler singularity)")
    if diag is not None and diag.ok:
        note += (f"; with perfect attitude the same run stays "
                 f"{'feasible' if not diag.failed else 'INFEASIBLE'} "
                 f"({diag.duration:g} s): the failure is the inner loop's")
    return [Claim(
        "Ratio 1: tube MPC fails to track; its OCP becomes infeasible at about 12.5 s",
        "infeasible near 12.5 s",
        ("design fails" if not t1.ok else
         f"first infeasible at {f(tinf, ' s')}, diverged at {f(tdiv, ' s')}"),
        verdict, note)]  # fmt: skip


def ratio1_tube_angles(ev: Evidence) -> list[Claim]:
    t1, n1, l1 = (_trk(ev, s, 1) for s in ("tube", "nominal", "lyapunov"))
    if not all(r is not None and r.ok for r in (t1, n1, l1)):
        return []
    tj, nj, lj = (r.get("ref_angle_max_jump") for r in (t1, n1, l1))
    return [Claim(
        "Ratio 1: tube MPC's reference angles vary too much for the inner loop "
        "(Fig. 3.6)", "largest reference-angle variations",
        f"largest change of (φʳ, θʳ) between updates: tube {f(tj, ' rad')}, "
        f"conventional {f(nj, ' rad')}, Lyapunov {f(lj, ' rad')}",
        "agree" if tj > max(nj, lj) else "disagree", "")]


def ratio1_yaw(ev: Evidence) -> list[Claim]:
    yaw = [r for r in (_trk(ev, "nominal", 1), _trk(ev, "lyapunov", 1))
           if r is not None and r.ok]  # fmt: skip
    if not yaw:
        return []
    ymax = max(r.get("yaw_max") for r in yaw)
    return [Claim(
        "Ratio 1: yaw varies with small amplitude, driven by the disturbance torque only",
        "small yaw (I_xx = I_yy, so I_zz ψ̈ = τ_ψ)",
        "max |ψ|: " + ", ".join(f"{LABEL[r.scheme]} {f(r.get('yaw_max'), ' rad')}"
                                for r in yaw),
        "agree" if ymax < 0.05 else "disagree",
        "ψʳ = 0; the wind's yaw torque is bounded by T̄d = 0.5 N m")]  # fmt: skip


# ----------------------------------------------------------------------------- 3.4.3
def ratio3_all_track(ev: Evidence) -> list[Claim]:
    r3 = [_trk(ev, s, 3) for s in SCHEMES]
    if not all(r is not None for r in r3):
        return [_missing("Ratio 3: all three track; tube feasible everywhere", "all track")]
    allt = all(tracks(r) for r in r3)
    t3 = r3[1]
    return [Claim(
        "Ratio 3: all three schemes track; tube MPC's OCP is feasible at every instant "
        "(Fig. 3.7)", "all track; tube always feasible",
        "; ".join(f"{LABEL[r.scheme]}: RMS t ≥ 5 s {f(r.get('rms_after_5s'), ' m')}, "
                  f"infeasible {f(100 * r.get('infeasible_fraction'), ' %', 2)}"
                  + (f" (first {f(r.get('first_infeasible_time'), ' s')})"
                     if not math.isnan(r.get("first_infeasible_time")) else "")
                  for r in r3 if r.ok),
        "agree" if allt and t3.ok and t3.get("infeasible_fraction") == 0 else
        "partial" if allt else "disagree",
        "the tube's early infeasible solves come from the initial 1 m error and its "
        "aggressive K; it recovers once the error is inside the tube")]  # fmt: skip


def ratio3_fluctuation_decreases(ev: Evidence) -> list[Claim]:
    r3 = [r for r in (_trk(ev, s, 3) for s in SCHEMES) if r is not None and r.ok]
    if not r3:
        return []
    dec = [r for r in r3 if r.get("fluct_late") < r.get("fluct_early")]
    return [Claim(
        "Ratio 3: reference-angle fluctuations appear and decrease over time (Fig. 3.8)",
        "fluctuations shrink over time",
        "fluctuation early → late: " + ", ".join(
            f"{LABEL[r.scheme]} {f(r.get('fluct_early'))} → {f(r.get('fluct_late'))} rad"
            for r in r3),
        "agree" if len(dec) == len(r3) else "partial" if dec else "disagree",
        "fluctuation: p-p of (φʳ, θʳ) minus the feed-forward attitude of (3.41)")]


def _pairs(ev: Evidence, a: int, b: int) -> list[tuple[Run, Run]] | None:
    ra, rb = [_trk(ev, s, a) for s in SCHEMES], [_trk(ev, s, b) for s in SCHEMES]
    if not all(r is not None for r in (*ra, *rb)):
        return None
    return [(x, y) for x, y in zip(ra, rb, strict=True) if x.ok and y.ok]


def ratio5_half_fluctuation(ev: Evidence) -> list[Claim]:
    pairs = _pairs(ev, 3, 5)
    if pairs is None:
        return [_missing("Ratio 5: fluctuation halves vs ratio 3", "≈ 0.5 × ratio 3")]
    q = [b.get("fluct_early") / a.get("fluct_early") for a, b in pairs]
    return [Claim(
        "Ratio 5: the reference-angle fluctuation is about half of ratio 3's in 0-10 s "
        "(Fig. 3.10)", "≈ 0.5 × ratio 3",
        "ratio-5 / ratio-3 fluctuation (early window): " + ", ".join(
            f"{LABEL[a.scheme]} {f(v, '', 2)}" for (a, _), v in zip(pairs, q, strict=True)),
        "agree" if q and all(0.3 <= v <= 0.7 for v in q) else
        "partial" if q and all(v < 1 for v in q) else "disagree", "")]  # fmt: skip


def ratio5_better(ev: Evidence) -> list[Claim]:
    pairs = _pairs(ev, 3, 5)
    if pairs is None:
        return []
    better = [b.get("rms_after_5s") <= a.get("rms_after_5s") for a, b in pairs]
    return [Claim(
        "Ratio 5: a longer outer period improves the control performance (vs ratio 3)",
        "better performance at 5 than at 3",
        "RMS error t ≥ 5 s, ratio 3 → 5: " + ", ".join(
            f"{LABEL[a.scheme]} {f(a.get('rms_after_5s'))} → {f(b.get('rms_after_5s'))} m"
            for a, b in pairs),
        "agree" if all(better) else "partial" if any(better) else "disagree",
        "the thesis judges by the angle fluctuations; a longer period also delays the "
        "feedback, which costs tracking accuracy")]  # fmt: skip


def ratio20_more_fluctuation(ev: Evidence) -> list[Claim]:
    pairs = _pairs(ev, 5, 20)
    if not pairs:
        return []
    more = {w: all(b.get(f"fluct_{w}") > a.get(f"fluct_{w}") for a, b in pairs)
            for w in ("early", "late")}
    return [Claim(
        "Ratio 20: more fluctuation of the three angles appears (Figs. 3.11-3.12)",
        "more fluctuation than at ratio 5",
        "fluctuation ratio 5 → 20, early / late window: " + ", ".join(
            f"{LABEL[a.scheme]} {f(a.get('fluct_early'))} → "
            f"{f(b.get('fluct_early'))} / {f(a.get('fluct_late'))} → "
            f"{f(b.get('fluct_late'))} rad" for a, b in pairs),
        "agree" if all(more.values()) else "partial" if any(more.values()) else
        "disagree",
        "early window: the initial transient, which the 8 s horizon at ratio 20 "
        "makes gentler; late window: the 0.4 s hold of (φʳ, θʳ)")]  # fmt: skip


def ratio20_lyapunov_infeasible(ev: Evidence) -> list[Claim]:
    l20 = _trk(ev, "lyapunov", 20)
    if l20 is None:
        return [_missing("Ratio 20: Lyapunov MPC becomes infeasible", "infeasible")]
    inf = l20.ok and not math.isnan(l20.get("first_infeasible_time"))
    return [Claim(
        "Ratio 20: Lyapunov MPC's OCP eventually becomes infeasible", "infeasible",
        ("design fails" if not l20.ok else
         f"first infeasible {f(l20.get('first_infeasible_time'), ' s')}, diverged "
         f"{f(l20.get('diverged_time'), ' s')}, RMS t ≥ 5 s "
         f"{f(l20.get('rms_after_5s'), ' m')}"),
        "agree" if inf else "disagree",
        "" if inf else "likely: our (3.34e) is imposed at the sampling instant, where the "
        "auxiliary law (3.43) is always a feasible point while its thrust and angles are "
        "inside the limits, and our inner loop (λ_q = 20, c_q = 40, ramped reference) "
        "follows 0.4 s steps; the thesis gives neither N nor its inner-loop gains")]


def stable_range(ev: Evidence) -> list[Claim]:
    trs = ev.of("tracking")
    if not trs:
        return []
    by_ratio: dict[int, list[str]] = {}
    for r in trs:
        if r.failed:
            by_ratio.setdefault(r.ratio, []).append(LABEL[r.scheme])
    ratios = sorted({r.ratio for r in trs})
    return [Claim(
        "The loop is stable only for sampling ratios within a certain range",
        "fails at ratio 1 (tube) and 20 (Lyapunov), works at 3 and 5",
        "; ".join(f"ratio {k}: " + (", ".join(by_ratio[k]) + " fail" if k in by_ratio
                                    else "none fails") for k in ratios),
        "agree" if 1 in by_ratio and 20 in by_ratio and 5 not in by_ratio else
        "partial" if by_ratio else "disagree",
        "'fail': design fails, an OCP is infeasible or the state diverges")]  # fmt: skip


def conventional_fastest(ev: Evidence) -> list[Claim]:
    solves = {}
    for s in SCHEMES:
        v = [r.get("solve_time_median") for r in ev.runs if r.scheme == s and r.ok]
        if v:
            solves[s] = float(np.median(v))
    if len(solves) < 3:
        return []
    return [Claim(
        "Conventional MPC's OCP has the fewest constraints and is the fastest to solve "
        "(3.3.1)", "fastest",
        "median solve time over all runs: " + ", ".join(
            f"{LABEL[s]} {f(1e3 * v, ' ms')}" for s, v in solves.items()),
        "agree" if min(solves, key=solves.get) == "nominal" else "partial",
        "DAQP for the linear schemes, SQP on DAQP for Lyapunov MPC; this machine")]


#: The claims of section 3.4, in the report's order.
CLAIMS: tuple[ClaimFn, ...] = (
    tube_gain, small_wind_all_stabilize, tube_faster, lyapunov_fluctuates,
    vertical_disturbance, tube_gap_grows, tube_limit, tube_at_19, all_robust,
    ratio1_track, ratio1_tube_fails, ratio1_tube_angles, ratio1_yaw,
    ratio3_all_track, ratio3_fluctuation_decreases, ratio5_half_fluctuation, ratio5_better,
    ratio20_more_fluctuation, ratio20_lyapunov_infeasible, stable_range, conventional_fastest,
)  # fmt: skip


def judge(ev: Evidence, claims: tuple[ClaimFn, ...] = CLAIMS) -> list[Claim]:
    """Every claim row of ``claims`` on ``ev``, in order."""
    return [c for fn in claims for c in fn(ev)]
