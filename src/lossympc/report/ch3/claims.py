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
#: The reading of T̄d under which the 3.4.1 claims are judged a second time.
THRUST_READING = ("wind.entry = thrust: T̄d a force in N along z_B (W = B_z T̄d/(m K_T)), "
                  "the same disturbance for all three schemes; control.tube_eps = 1e-4")
_THRUST = "regulation:thrust"
Measure = tuple[str, str]  # (what we measured, verdict)


def _both(
    ev: Evidence, measure: Callable[[str], Measure | None], claim: str, thesis: str,
    note: str, reading: str = THRUST_READING, alt_case: str = _THRUST,
) -> list[Claim]:  # fmt: skip
    """A claim judged on the default regulation runs and, where they were flown, on the
    runs of ``alt_case`` (the reading ``reading``)."""
    ours = measure("regulation")
    if ours is None:
        return []
    alt = measure(alt_case) if ev.of(alt_case) else None
    c = Claim(claim, thesis, ours[0], ours[1], note)
    if alt is not None:
        c.reading, c.reading_ours, c.reading_verdict = reading, alt[0], alt[1]
    return [c]


def small_wind_all_stabilize(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        rs = [ev.find(case, s, bound=0.005) for s in SCHEMES]
        if not all(r is not None for r in rs):
            return None
        fin = [r.ok and math.isnan(r.get("diverged_time")) and
               not math.isnan(r.get("settle_time")) for r in rs]  # fmt: skip
        return ("; ".join(f"{LABEL[r.scheme]}: within 10 % after "
                          f"{f(r.get('settle_time'), ' s')}" for r in rs),
                "agree" if all(fin) else "disagree")  # fmt: skip

    return _both(ev, measure, "T̄d = 0.005: all three schemes stabilize the quadrotor "
                 "(Fig. 3.2)", "all three converge to the origin",
                 "perfect attitude; linear plant for conventional/tube, (3.11) for Lyapunov")


def tube_faster(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        n, t = ev.find(case, "nominal", bound=0.005), ev.find(case, "tube", bound=0.005)
        if not (n and t and n.ok and t.ok):
            return None
        return (f"10 % settling: tube {f(t.get('settle_time'), ' s')}, conventional "
                f"{f(n.get('settle_time'), ' s')}; RMS ‖p‖: tube "
                f"{f(t.get('rms_position_error'), ' m')}, conventional "
                f"{f(n.get('rms_position_error'), ' m')}",
                "agree" if t.get("settle_time") < n.get("settle_time") else "disagree")

    return _both(ev, measure, "T̄d = 0.005: the state converges faster under tube MPC than "
                 "conventional MPC", "tube faster (x̄_k|k is a decision variable: more "
                 "aggressive inputs)", "conventional MPC (3.19a) has no terminal cost; tube "
                 "MPC has P")  # fmt: skip


def lyapunov_fluctuates(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        rs = [r for r in (ev.find(case, s, bound=0.005) for s in SCHEMES)
              if r is not None and r.ok]  # fmt: skip
        if not any(r.scheme == "lyapunov" for r in rs):
            return None
        late = {r.scheme: math.hypot(r.get("late_fluct_vxy"), r.get("late_fluct_vz"))
                for r in rs}  # fmt: skip
        return ("late-phase (t ≥ T/2) velocity fluctuation: " + ", ".join(
            f"{LABEL[s]} {f(v, ' m/s')}" for s, v in late.items()),
            "agree" if max(late, key=late.get) == "lyapunov" else "disagree")

    return _both(ev, measure, "T̄d = 0.005: Lyapunov MPC's response shows fluctuations "
                 "(sliding surface)", "visible fluctuations around the sliding surface",
                 "fluctuation as in the next rows; Lyapunov's plant (3.11) takes the wind as "
                 "a force along the thrust; the "
                 "linear plant takes it in all three input channels by default, along z_B "
                 "under the thrust reading")  # fmt: skip


def vertical_disturbance(ev: Evidence) -> list[Claim]:
    v = ev.params["vehicle"]
    out = []
    for b, fig in ((0.5, "3.3"), (1.9, "3.4")):
        def measure(case: str, b: float = b) -> Measure | None:
            rb = [r for r in (ev.find(case, s, bound=b) for s in SCHEMES)
                  if r is not None and r.ok]  # fmt: skip
            if not rb:
                return None
            zbig = [r for r in rb if r.get("late_fluct_vz") > r.get("late_fluct_vxy")]
            return ("late-phase velocity fluctuation vz / (vx, vy): " + ", ".join(
                f"{LABEL[r.scheme]} {f(r.get('late_fluct_vz'))} / "
                f"{f(r.get('late_fluct_vxy'))} m/s" for r in rb),
                "agree" if len(zbig) == len(rb) else "partial" if zbig else "disagree")

        out += _both(
            ev, measure,
            f"T̄d = {b:g}: the disturbance shows mainly in the vertical motion (Fig. {fig})",
            "larger (constant) fluctuations in z than in x, y",
            "fluctuation: RMS over t ≥ T/2 of v minus its centred 1 s moving average (a "
            "convergence still under way does not count); by default our linear plant takes "
            "d in B's three input channels: x, y see g·d "
            f"per rad, z only K_T·d = {v['K_T']:g}·d, so x, y are disturbed "
            f"{v['g'] / v['K_T']:.0f}× more; on (3.11) (Lyapunov) the force acts along the "
            "thrust, i.e. vertically — as it does on every plant under the thrust reading")
    return out


def tube_gap_grows(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        n5, t5, n0, t0 = (ev.find(case, s, bound=b) for b in (0.5, 0.005)
                          for s in ("nominal", "tube"))  # fmt: skip
        if not all(r is not None and r.ok for r in (n5, t5, n0, t0)):
            return None
        d5 = n5.get("rms_position_error") - t5.get("rms_position_error")
        d0 = n0.get("rms_position_error") - t0.get("rms_position_error")
        return (f"RMS ‖p‖ conventional − tube: {f(d0, ' m')} at 0.005, {f(d5, ' m')} at 0.5",
                "agree" if d5 > d0 > 0 else "partial" if d5 > 0 else "disagree")

    return _both(ev, measure, "T̄d = 0.5: tube MPC outperforms conventional MPC, more "
                 "evidently than at 0.005", "the gap grows with T̄d (larger Z, wider choice "
                 "of x̄_k|k)", "")  # fmt: skip


def _limit_text(bis: dict, limits: list[dict], entry: str) -> tuple[str, float]:
    lo, hi = bis["largest_feasible"], bis["smallest_infeasible"]
    last_no = next((e for e in reversed(bis["evaluations"]) if e["stays feasible"] == "no"),
                   None)  # fmt: skip
    design = "; ".join(f"design exists up to {d['largest_feasible']:.4g} (ε = {d['eps']:g})"
                       for d in limits if d["entry"] == entry)  # fmt: skip
    text = (f"flights stay feasible up to {lo:.3g}, fail at {hi:.3g} (bisection, tol "
            f"{bis['tol']:g}; at {hi:.3g}: {last_no['why'] if last_no else '—'})")
    return (design + "; " + text if design else text), lo


def tube_limit(ev: Evidence) -> list[Claim]:
    bis, v = ev.bisection, ev.params["vehicle"]
    if not bis["evaluations"]:
        return []
    ours, lo = _limit_text(bis, ev.design_limits, "inputs")
    c = Claim(
        "The largest T̄d tube MPC handles is about 1.9 (OCP infeasible above it)",
        "T̄d ≈ 1.9", ours, "agree" if abs(lo - 1.9) <= 0.1 else "disagree",
        f"structural in our default reading (wind.entry = inputs): W puts T̄d in u_T's "
        f"channel, whose bound is 2 N/(m K_T) = {v['u_T_bound']:.3f}; a constant disturbance "
        f"needs K z = −d, so K Z ⊂ U is impossible for T̄d > {v['u_T_bound']:.3f} with ANY "
        f"K. As a force in N on the ±{v['thrust_dev']:g} N thrust margin the same argument "
        f"gives ≈ {v['thrust_dev']:g}; the ε-mRPI set's outer margin lowers the design limit "
        "with ε = 1e-3")  # fmt: skip
    if ev.bisection_thrust:
        alt, alo = _limit_text(ev.bisection_thrust, ev.design_limits, "thrust")
        c.reading = THRUST_READING
        c.reading_ours = alt
        c.reading_verdict = "agree" if abs(alo - 1.9) <= 0.1 else "disagree"
    return [c]


def tube_at_19(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        t19, t05 = ev.find(case, "tube", bound=1.9), ev.find(case, "tube", bound=0.5)
        if t19 is None:
            return None
        return (("design fails: " + short(t19.error)) if not t19.ok else
                f"10 % settling {f(t19.get('settle_time'), ' s')} vs "
                f"{f(t05.get('settle_time') if t05 else math.nan, ' s')} at 0.5"
                + ("" if not t19.failed else "; OCP infeasible or diverged"),
                "disagree" if not t19.ok or t19.failed else
                "agree" if t05 and t19.get("settle_time") < t05.get("settle_time") else
                "partial")  # fmt: skip

    return _both(ev, measure, "T̄d = 1.9: tube MPC converges faster than at T̄d = 0.5 "
                 "(Fig. 3.4)", "faster convergence, tube still feasible",
                 "see the previous row; 'partial': feasible, but not faster")


def all_robust(ev: Evidence) -> list[Claim]:
    def measure(case: str) -> Measure | None:
        runs = ev.of(case)
        if not runs:
            return None
        bad = []
        for r in runs:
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
        return (("exceptions: " + "; ".join(bad)) if bad else "every run stays within 25 % "
                "of ‖p0‖ in its second half, every OCP feasible",
                "agree" if not bad else "partial")  # fmt: skip

    return _both(ev, measure, "All three schemes stabilize the quadrotor and are robust to "
                 "the wind gusts (3.4.1)", "all stabilize at 0.005, 0.5 and 1.9",
                 "'stabilize': no divergence and late-phase (t ≥ T/2) RMS ‖p‖ ≤ 0.25 ‖p0‖; "
                 "conventional MPC has no robustness margin: the disturbance can push the "
                 "state out of its feasible set (its fallback then applies)")  # fmt: skip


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


def _fails_text(r: Run) -> str:
    if not r.ok:
        return "design fails"
    text = (f"first infeasible at {f(r.get('first_infeasible_time'), ' s')}, diverged at "
            f"{f(r.get('diverged_time'), ' s')}")
    if not math.isnan(r.get("first_infeasible_time")) and math.isnan(r.get("diverged_time")):
        text += (f"; last infeasible at {f(r.get('last_infeasible_time'), ' s')} "
                 f"({f(100 * r.get('infeasible_fraction'), ' %', 2)} of solves), then "
                 f"tracks to {f(r.get('final_error'), ' m')} (last 1 s)")
    return text


def _fails_verdict(r: Run) -> str:
    tinf = r.get("first_infeasible_time")
    return "agree" if r.failed and 10.0 <= tinf <= 15.0 else "partial" if r.failed else \
        "disagree"  # fmt: skip


def ratio1_tube_fails(ev: Evidence) -> list[Claim]:
    t1 = _trk(ev, "tube", 1)
    if t1 is None:
        return []
    diag = ev.find("diagnostic", "tube")
    small = ev.find("tracking:small-angle", "tube", ratio=1)
    note = ""
    if t1.ok:
        note = (f"mechanism: its first commands reach |θʳ|, |φʳ| = "
                f"{f(t1.get('max_ref_angle_0.2s'), ' rad')} (Table 3.2's limit 2 rad > π/2): "
                "dlqr with R = 0.001 gives ≈ −5 rad per metre, the 1 m initial error "
                "saturates the pitch reference, and the exact-Euler plant reaches the "
                "singularity |θ| = π/2")
    if diag is not None and diag.ok:
        note += (f"; with perfect attitude the same run stays "
                 f"{'feasible' if not diag.failed else 'INFEASIBLE'} "
                 f"({diag.duration:g} s): the failure is the inner loop's")
    if small is not None:
        note += ("; under the small-angle kinematics there is no singularity, so the run "
                 "cannot end there — not reproducible as 12.5 s under either")
    c = Claim("Ratio 1: tube MPC fails to track; its OCP becomes infeasible at about 12.5 s",
              "infeasible near 12.5 s", _fails_text(t1), _fails_verdict(t1), note)
    if small is not None:
        c.reading = ("plant.kinematics = small-angle: the thesis' own kinematics (3.10), "
                     "q' = ω")
        c.reading_ours, c.reading_verdict = _fails_text(small), _fails_verdict(small)
    return [c]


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
    c = Claim(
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
        "aggressive K; it recovers once the error is inside the tube")  # fmt: skip
    alts = [(label, ev.find(case, "tube", ratio=3)) for label, case in
            (("wind.entry = thrust", "tracking:thrust"), ("inner.reference = hold",
                                                          "tracking:hold"))]  # fmt: skip
    alts = [(label, r) for label, r in alts if r is not None and r.ok]
    if alts:
        c.reading = "tube under " + " / ".join(label for label, _ in alts)
        c.reading_ours = "; ".join(
            f"{label}: tube infeasible {f(100 * r.get('infeasible_fraction'), ' %', 2)}"
            + (f" (first {f(r.get('first_infeasible_time'), ' s')}, last "
               f"{f(r.get('last_infeasible_time'), ' s')})"
               if not math.isnan(r.get("first_infeasible_time")) else "")
            + f", RMS t ≥ 5 s {f(r.get('rms_after_5s'), ' m')}" for label, r in alts)
        ok = [r for _, r in alts if tracks(r) and r.get("infeasible_fraction") == 0]
        c.reading_verdict = "agree" if allt and ok else "partial" if allt else "disagree"
    return [c]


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


def _half(q: list[float]) -> str:
    return ("agree" if q and all(0.3 <= v <= 0.7 for v in q) else
            "partial" if q and all(v < 1 for v in q) else "disagree")  # fmt: skip


def ratio5_half_fluctuation(ev: Evidence) -> list[Claim]:
    pairs = _pairs(ev, 3, 5)
    if pairs is None:
        return [_missing("Ratio 5: fluctuation halves vs ratio 3", "≈ 0.5 × ratio 3")]
    q = [b.get("fluct_early") / a.get("fluct_early") for a, b in pairs]
    q1 = [b.get("fluct_from_1s") / a.get("fluct_from_1s") for a, b in pairs]
    c = Claim(
        "Ratio 5: the reference-angle fluctuation is about half of ratio 3's in 0-10 s "
        "(Fig. 3.10)", "≈ 0.5 × ratio 3",
        "ratio-5 / ratio-3 fluctuation (ramped reference, window 0-10 s): " + ", ".join(
            f"{LABEL[a.scheme]} {f(v, '', 2)}" for (a, _), v in zip(pairs, q, strict=True)),
        _half(q),
        "'about half': every ratio in [0.3, 0.7]; the 0-10 s window is dominated by the "
        "initial 1-2 rad transient; ramped reference with the window from 1 s: " + ", ".join(
            f"{LABEL[a.scheme]} {f(v, '', 2)}" for (a, _), v in zip(pairs, q1, strict=True)))
    hold = [(ev.find("tracking:hold", s, ratio=3), ev.find("tracking:hold", s, ratio=5))
            for s in SCHEMES]  # fmt: skip
    hold = [(a, b) for a, b in hold if a is not None and b is not None and a.ok and b.ok]
    if hold:
        qh = [b.get("fluct_from_1s") / a.get("fluct_from_1s") for a, b in hold]
        c.reading = ("inner.reference = hold (the staircase of the outer loop's samples) and "
                     "the fluctuation measured from 1 s to 10 s")
        c.reading_ours = "ratio-5 / ratio-3 fluctuation: " + ", ".join(
            f"{LABEL[a.scheme]} {f(v, '', 2)}" for (a, _), v in zip(hold, qh, strict=True))
        c.reading_verdict = _half(qh)
    return [c]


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


def _seeds_text(runs: list[Run]) -> str:
    bad = [r for r in runs if r.ok and not math.isnan(r.get("first_infeasible_time"))]
    if not bad:
        return f"feasible at every update for all {len(runs)} seeds"
    t = [r.get("first_infeasible_time") for r in bad]
    p = [100 * r.get("infeasible_fraction") for r in bad]
    return (f"{len(bad)} of {len(runs)} seeds infeasible, first at {f(min(t), ' s')}-"
            f"{f(max(t), ' s')}, {f(min(p), ' %', 2)}-{f(max(p), ' %', 2)} of solves")


def ratio20_lyapunov_infeasible(ev: Evidence) -> list[Claim]:
    l20 = _trk(ev, "lyapunov", 20)
    if l20 is None:
        return [_missing("Ratio 20: Lyapunov MPC becomes infeasible", "infeasible")]
    seeds = [r for r in ev.of("tracking:seeds") if r.ratio == 20]
    inf = l20.ok and not math.isnan(l20.get("first_infeasible_time"))
    ours = ("design fails" if not l20.ok else
            f"first infeasible {f(l20.get('first_infeasible_time'), ' s')}, diverged "
            f"{f(l20.get('diverged_time'), ' s')}, RMS t ≥ 5 s "
            f"{f(l20.get('rms_after_5s'), ' m')}")  # fmt: skip
    if seeds:
        ours += f"; over wind seeds: {_seeds_text(seeds)}"
    c = Claim(
        "Ratio 20: Lyapunov MPC's OCP eventually becomes infeasible", "infeasible", ours,
        "agree" if inf else "disagree",
        "what decides is λ_p = c_p (surface slope and reaching rate of (3.34e)/(3.43)), "
        "which the thesis does not give: see the next columns. An earlier version of this "
        "report blamed imposing (3.34e) at the sampling instant; that was wrong (issue 9's "
        "audit: the interval form can be satisfied at every update)")  # fmt: skip
    gain = ev.of("tracking:lyapunov-gain")
    if gain:
        g = ev.cfg.lyapunov_gain
        r20 = [r for r in gain if r.ratio == 20]
        rest = [r for r in gain if r.ratio != 20 and r.ok]
        worst = max((100 * r.get("infeasible_fraction") for r in rest), default=math.nan)
        ours_g = ev.params["lyapunov"]["lam_p"]
        c.reading = f"control.lambda_p = control.c_p = {g:g} (our default: {ours_g:g})"
        c.reading_ours = (f"ratio 20: {_seeds_text(r20)}; ratios "
                          f"{', '.join(str(k) for k in sorted({r.ratio for r in rest}))}: at "
                          f"most {f(worst, ' %', 2)} of solves infeasible, tracking "
                          f"{'all' if all(tracks(r) for r in rest) else 'NOT all'}")
        all20 = r20 and all(r.ok and not math.isnan(r.get("first_infeasible_time")) for r in r20)
        c.reading_verdict = ("agree" if all20 and all(tracks(r) for r in rest) else
                             "partial" if all20 else "disagree")  # fmt: skip
    return [c]


def _failures(runs: list[Run]) -> tuple[str, dict[int, list[str]]]:
    by_ratio: dict[int, list[str]] = {}
    for r in runs:
        if r.failed:
            by_ratio.setdefault(r.ratio, []).append(LABEL[r.scheme])
    ratios = sorted({r.ratio for r in runs})
    return "; ".join(f"ratio {k}: " + (", ".join(by_ratio[k]) + " fail" if k in by_ratio
                                       else "none fails") for k in ratios), by_ratio


def _range_verdict(by_ratio: dict[int, list[str]]) -> str:
    return ("agree" if 1 in by_ratio and 20 in by_ratio and 5 not in by_ratio else
            "partial" if by_ratio else "disagree")  # fmt: skip


def stable_range(ev: Evidence) -> list[Claim]:
    trs = ev.of("tracking")
    if not trs:
        return []
    ours, by_ratio = _failures(trs)
    c = Claim(
        "The loop is stable only for sampling ratios within a certain range",
        "fails at ratio 1 (tube) and 20 (Lyapunov), works at 3 and 5", ours,
        _range_verdict(by_ratio),
        "'fail': design fails, an OCP is infeasible or the state diverges")  # fmt: skip
    seed = next(iter(ev.cfg.lyapunov_seeds), None)
    gain = [r for r in ev.of("tracking:lyapunov-gain") if f"wind.seed={seed}" in r.exp.extra]
    if gain:
        alt = [r for r in trs if r.scheme != "lyapunov"] + gain
        c.reading = f"Lyapunov MPC with λ_p = c_p = {ev.cfg.lyapunov_gain:g} (wind seed {seed})"
        c.reading_ours, alt_by = _failures(alt)
        c.reading_verdict = _range_verdict(alt_by)
    return [c]


def conventional_fastest(ev: Evidence) -> list[Claim]:
    solves = {}
    for s in SCHEMES:
        v = [r.get("solve_time_median") for r in ev.runs
             if r.scheme == s and r.ok and ":" not in r.case]  # fmt: skip
        if v:
            solves[s] = float(np.median(v))
    if len(solves) < 3:
        return []
    return [Claim(
        "Conventional MPC's OCP has the fewest constraints and is the fastest to solve "
        "(3.3.1)", "fastest",
        "median solve time over the default runs: " + ", ".join(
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
