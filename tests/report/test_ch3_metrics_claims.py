"""Chapter 3 pipeline pieces on made-up results: metrics of a Dataset, claims of an Evidence.

No flight runs here: the metrics get Datasets whose answers are known in closed form, the
claims get runs whose numbers are set by hand, so each verdict rule is checked on both sides.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import xarray as xr

from lossympc.report.ch3 import claims as C
from lossympc.report.ch3.experiments import Ch3Config, Evidence, Experiment, Run
from lossympc.report.ch3.metrics import (
    final_error,
    fluctuation,
    last_infeasible_time,
    late_fluctuation,
    late_rms,
    settle_time,
)
from lossympc.report.html import Claim, Report
from lossympc.sim.ch3_experiments import Flight

NAN = math.nan


# ----------------------------------------------------------------------------- metrics
def _ds(t: np.ndarray, p: np.ndarray, euler_ref: np.ndarray | None = None,
        feasible: np.ndarray | None = None, ratio: int = 1) -> xr.Dataset:  # fmt: skip
    k = len(t)
    zeros = np.zeros((k, 3))
    upd = np.arange(k) % ratio == 0
    return xr.Dataset(
        {"t": ("k", t), "p": (("k", "axis"), p), "p_ref": (("k", "axis"), zeros),
         "euler_ref": (("k", "axis"), zeros if euler_ref is None else euler_ref),
         "euler_ff": (("k", "axis"), zeros), "outer_update": ("k", upd),
         "feasible": ("k", np.ones(k, bool) if feasible is None else feasible)},
        attrs={"duration": float(t[-1] + t[1] - t[0]), "diverged_time": NAN},
    )  # fmt: skip


def test_settle_time_of_an_exponential_decay():
    t = np.arange(0, 6, 0.02)
    p = np.outer(np.exp(-t), [0.5, 0.3, 0.2])
    # ||p|| <= 0.1 ||p0|| from t = ln 10 on: the first sample after it
    assert settle_time(_ds(t, p)) == pytest.approx(math.log(10), abs=0.02)
    p[-5] = [1.0, 0.0, 0.0]  # a late excursion: settles only after it
    assert settle_time(_ds(t, p)) == pytest.approx(t[-4])


def test_fluctuation_counts_only_its_window_and_outer_updates():
    t = np.arange(0, 12, 0.02)
    ref = np.zeros((len(t), 3))
    ref[:, 1] = 0.1 * np.sign(np.sin(2 * np.pi * t))  # pitch square wave, p-p 0.2
    ref[t < 1.0, 0] = 1.5  # a roll transient before 1 s
    ds = _ds(t, np.zeros((len(t), 3)), ref, ratio=3)
    assert fluctuation(ds, (1.0, 10.0)) == pytest.approx(0.2)
    assert fluctuation(ds, (0.0, 10.0)) == pytest.approx(1.5)  # the transient dominates
    assert math.isnan(fluctuation(ds, (5.0, 5.01)))  # fewer than two updates


def test_late_fluctuation_ignores_a_slow_convergence_but_not_an_oscillation():
    t = np.arange(0, 10, 0.02)
    slow = np.outer(-0.1 * np.exp(-t / 3), [1.0, 1.0, 0.0])  # still converging after 5 s
    wiggle = np.outer(0.01 * np.sin(2 * np.pi * 5 * t), [0.0, 0.0, 1.0])  # 5 Hz in z
    ds = _ds(t, np.zeros((len(t), 3)))
    ds["v"] = (("k", "axis"), slow + wiggle)
    ds["v_ref"] = (("k", "axis"), np.zeros((len(t), 3)))
    assert late_rms(ds, "v", [0, 1]) > 0.01  # the convergence shows in the RMS ...
    assert late_fluctuation(ds, [0, 1]) < 1e-4  # ... not in the fluctuation
    assert late_fluctuation(ds, [2]) == pytest.approx(0.01 / math.sqrt(2), rel=0.02)
    ds["p"][-30:] = np.nan  # diverged before the end: those windows do not count
    assert late_fluctuation(ds, [2]) == pytest.approx(0.01 / math.sqrt(2), rel=0.02)


def test_last_infeasible_time_and_final_error():
    t = np.arange(0, 3, 0.02)
    feas = np.ones(len(t), bool)
    feas[[10, 40, 41]] = False
    p = np.zeros((len(t), 3))
    p[t >= 2.0 - 1e-9, 2] = 0.007
    ds = _ds(t, p, feasible=feas)
    assert last_infeasible_time(ds) == pytest.approx(t[41])
    assert final_error(ds) == pytest.approx(0.007)
    assert math.isnan(last_infeasible_time(_ds(t, p)))


# ----------------------------------------------------------------------------- claims
def _run(case: str, scheme: str, ratio: int = 1, bound: float = 0.5, extra: tuple = (),
         first_inf: float = NAN, diverged: float = NAN, **metrics: float) -> Run:  # fmt: skip
    summary = {"first_infeasible_time": first_inf, "diverged_time": diverged,
               "infeasible_fraction": 0.0 if math.isnan(first_inf) else 0.5}  # fmt: skip
    flight = Flight("made-up", (), None, ds=xr.Dataset(), summary=summary)
    return Run(Experiment(case, scheme, bound, ratio, 10.0, extra), flight,
               {"rms_after_5s": 0.01, **metrics})  # fmt: skip


def _ev(runs: list[Run], **kw) -> Evidence:
    bis = {"largest_feasible": 0.94, "smallest_infeasible": 1.09, "tol": 0.16,
           "evaluations": [{"T_d bar": 1.09, "stays feasible": "no", "why": "design fails"}]}
    params = {"lyapunov": {"lam_p": 1.0}, "vehicle": {"u_T_bound": 1.091, "thrust_dev": 2.0,
                                                      "K_T": 1.818, "g": 9.81}}  # fmt: skip
    return Evidence(Ch3Config(lyapunov_seeds=(0, 1, 2)), runs, bis, {}, params, **kw)


def _lyap_runs(r20_first=(2.0, 2.4, 1.6), rms5: float = 0.01) -> list[Run]:
    runs = [_run("tracking", "lyapunov", 20)]
    for seed, first in zip((0, 1, 2), r20_first, strict=True):
        w = (f"wind.seed={seed}",)
        runs.append(_run("tracking:seeds", "lyapunov", 20, extra=w))
        runs.append(_run("tracking:lyapunov-gain", "lyapunov", 20, extra=w, first_inf=first))
        runs += [_run("tracking:lyapunov-gain", "lyapunov", r, extra=w, rms_after_5s=rms5)
                 for r in (1, 3, 5)]  # fmt: skip
    return runs


def test_ratio20_default_feasible_disagrees_and_the_gain_reading_agrees():
    (c,) = C.ratio20_lyapunov_infeasible(_ev(_lyap_runs()))
    assert (c.verdict, c.reading_verdict) == ("disagree", "agree")
    assert "lambda_p = control.c_p = 2" in c.reading and "3 of 3 seeds" in c.reading_ours
    assert "1.6 s-2.4 s" in c.reading_ours and "sampling instant" in c.note


def test_ratio20_gain_reading_needs_every_seed_and_tracking_elsewhere():
    (c,) = C.ratio20_lyapunov_infeasible(_ev(_lyap_runs(r20_first=(2.0, NAN, 1.6))))
    assert c.reading_verdict == "disagree" and "2 of 3 seeds" in c.reading_ours
    (c,) = C.ratio20_lyapunov_infeasible(_ev(_lyap_runs(rms5=2.0)))  # ratios 1-5 lose track
    assert c.reading_verdict == "partial"


def _fluct_runs(ramp: tuple, hold: tuple) -> list[Run]:
    runs = []
    for s, q_ramp, q_hold in zip(C.SCHEMES, ramp, hold, strict=True):
        runs += [_run("tracking", s, 3, fluct_early=1.0, fluct_from_1s=1.0),
                 _run("tracking", s, 5, fluct_early=q_ramp, fluct_from_1s=q_ramp),
                 _run("tracking:hold", s, 3, fluct_from_1s=1.0),
                 _run("tracking:hold", s, 5, fluct_from_1s=q_hold)]  # fmt: skip
    return runs


@pytest.mark.parametrize(("hold", "verdict"), [
    ((0.46, 0.38, 0.72), "partial"),  # issue 9's numbers: Lyapunov's 0.72 is above 0.7
    ((0.46, 0.38, 0.6), "agree"),
    ((0.46, 1.2, 0.6), "disagree"),
])  # fmt: skip
def test_ratio5_half_fluctuation_under_both_readings(hold, verdict):
    (c,) = C.ratio5_half_fluctuation(_ev(_fluct_runs((0.79, 0.68, 0.98), hold)))
    assert c.verdict == "partial" and c.reading_verdict == verdict
    assert "inner.reference = hold" in c.reading and f"{hold[0]:.2g}" in c.reading_ours


def test_tube_limit_verdict_per_reading():
    thrust = {"largest_feasible": 1.88, "smallest_infeasible": 2.03, "tol": 0.16,
              "evaluations": []}  # fmt: skip
    limits = [{"entry": "inputs", "eps": 1e-3, "largest_feasible": 1.014},
              {"entry": "thrust", "eps": 1e-4, "largest_feasible": 1.902}]  # fmt: skip
    (c,) = C.tube_limit(_ev([], bisection_thrust=thrust, design_limits=limits))
    assert (c.verdict, c.reading_verdict) == ("disagree", "agree")
    assert "1.014" in c.ours and "1.902" in c.reading_ours and "1.902" not in c.ours
    (c,) = C.tube_limit(_ev([], bisection_thrust={**thrust, "largest_feasible": 1.5},
                            design_limits=limits))  # fmt: skip
    assert c.reading_verdict == "disagree"
    (c,) = C.tube_limit(_ev([]))  # no readings flown: one verdict only
    assert c.reading == c.reading_verdict == ""


def test_regulation_claims_take_the_thrust_reading_only_where_flown():
    base = [_run("regulation", s, bound=0.5, late_fluct_vz=0.003, late_fluct_vxy=0.04)
            for s in C.SCHEMES]  # fmt: skip
    (c,) = C.vertical_disturbance(_ev(base))
    assert c.verdict == "disagree" and c.reading == ""
    thrust = [_run("regulation:thrust", s, bound=0.5, late_fluct_vz=0.01, late_fluct_vxy=0.001)
              for s in C.SCHEMES]  # fmt: skip
    (c,) = C.vertical_disturbance(_ev(base + thrust))
    assert (c.verdict, c.reading_verdict) == ("disagree", "agree")
    assert c.reading.startswith("wind.entry = thrust")


def test_claims_skip_what_was_not_run():
    rows = C.judge(_ev([]), C.CLAIMS[1:])  # every claim but the gain's (needs gains)
    # no flight at all: only the bisection's row and three explicit "not run" rows
    assert [r.ours == "not run in this configuration" for r in rows] == [False, True, True,
                                                                         True]  # fmt: skip
    assert rows[0].claim.startswith("The largest T̄d")


def test_claims_table_grows_the_reading_columns_only_when_needed():
    plain = Report("t")
    plain.claims([Claim("c", "t", "ours", "agree")])
    assert "lossympc under it" not in plain.render()
    both = Report("t")
    both.claims([Claim("c", "t", "ours", "agree"),
                 Claim("d", "t", "ours", "disagree", "", "key = v", "alt", "agree")])
    html = both.render()
    assert "lossympc (our default)" in html and "verdict under it" in html
    assert html.count("<td class='agree'>") == 2 and "key = v" in html
