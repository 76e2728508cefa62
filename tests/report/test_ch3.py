"""Chapter 3 report: a tiny configuration writes its figures, tables and claims."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lossympc.report import reproduce
from lossympc.report.ch3 import QUICK, THESIS_K, Ch3Config, run_ch3
from lossympc.report.html import Report

PNG = b"\x89PNG\r\n\x1a\n"
TINY = Ch3Config(
    regulation_bounds=(0.005, 1.9),
    regulation_duration=0.4,
    tracking_ratios=(1, 20),
    tracking_duration=0.8,
    bisect_tol=2.0,  # two evaluations: 2.5 and 1.25
    diagnostic_duration=0.2,
    thrust_bounds=(1.9,),
    lyapunov_seeds=(0,),
    hold_ratios=(),
    design_limit_tol=0.5,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict, str]:
    out = tmp_path_factory.mktemp("ch3")
    report = Report("ch3")
    res = run_ch3(out, report, TINY)
    page = report.write(out).read_text()
    return out, res, page


def test_figures_exist_and_are_referenced(tiny):
    out, _, page = tiny
    figs = re.findall(r'<img src="([^"]+)"', page)
    # regulation per bound; translational + rotational per ratio; the thrust reading's
    # regulation per bound; the ratio-1 mechanism
    assert len(figs) == 2 + 2 * 2 + 1 + 1
    for rel in figs:
        assert (out / rel).read_bytes()[:8] == PNG, rel
    names = " ".join(figs)
    for num in ("3_2", "3_4", "3_5", "3_6", "3_11", "3_12"):
        assert f"fig{num}_" in names
    assert "ch3_fig3_4_regulation_thrust_reading.png" in names
    assert "ch3_ratio1_mechanism.png" in names


def test_tables_and_claims(tiny):
    _, res, page = tiny
    assert "Claims of section 3.4" in page and "Parameters we had to choose" in page
    assert page.count("<table") >= 6  # parameters, gains, regulation, bisection, tracking, claims
    assert len(res["regulation"]) == 6 and len(res["tracking"]) == 7  # + the diagnostic run
    assert "readings (issue 9)" in page and "lossympc under it" in page
    failed = [r for r in res["regulation"] if r["T̄d"] == 1.9 and r["scheme"] == "tube"]
    assert failed[0]["status"].startswith("design fails: Assumption 3")
    ok = [r for r in res["tracking"] if r["status"] == "ok"]
    for col in ("first infeasible (s)", "RMS ‖p−pʳ‖ (m)", "p-p θʳ (rad)", "solve median (ms)",
                "solve p95 (ms)", "diverged (s)"):  # fmt: skip
        assert col in ok[0]
    verdicts = {c["verdict"] for c in res["claims"]}
    assert verdicts <= {"agree", "disagree", "partial"} and len(res["claims"]) >= 12
    assert any("12.5" in c["claim"] for c in res["claims"])


def test_gain_and_bisection(tiny):
    _, res, page = tiny
    g = res["gains"]
    assert g["ours"][:4] == pytest.approx(list(THESIS_K[:4]), abs=5e-5)
    assert abs(g["ours"][4] - THESIS_K[4]) > 1.0  # z entries not reproduced
    assert g["z_fit"]["gain"] == pytest.approx(list(THESIS_K[4:]), abs=1e-3)
    assert "-5.0333" in page and "-1.4141" in page
    b = res["bisection"]
    assert [e["T_d bar"] for e in b["evaluations"]] == [2.5, 1.25]
    assert b["largest_feasible"] == 0.0 and b["smallest_infeasible"] == 1.25


def test_ch3_is_a_reproduce_chapter():
    assert "ch3" in reproduce.CHAPTERS and "ch3" in reproduce._RUNNERS
    assert set(QUICK.tracking_ratios) == {1, 3, 5, 20}
    assert QUICK.tracking_duration < 60.0 and QUICK.bisect_tol > 0.02


def test_readings_are_flown_and_judged(tiny):
    _, res, page = tiny
    # under the thrust reading (eps 1e-4) 1.25 N stays feasible, under ours it does not
    b = res["bisection_thrust"]
    assert [e["T_d bar"] for e in b["evaluations"]] == [2.5, 1.25]
    assert b["largest_feasible"] == 1.25 and b["smallest_infeasible"] == 2.5
    lim = {(d["entry"], d["eps"]): d for d in res["design_limits"]}
    assert lim[("inputs", 1e-3)]["smallest_infeasible"] < 1.6  # u_T's bound 1.091 caps it
    assert lim[("thrust", 1e-4)]["largest_feasible"] > 1.5  # ≈ 1.9 N
    by = {c["claim"]: c for c in res["claims"]}
    limit = by["The largest T̄d tube MPC handles is about 1.9 (OCP infeasible above it)"]
    assert limit["reading"].startswith("wind.entry = thrust") and limit["reading_verdict"]
    reg19 = [r for r in res["readings"] if r["reading"] == "thrust" and r["scheme"] == "tube"]
    assert reg19 and reg19[0]["status"] != "design fails"  # the tube exists at 1.9 N
    small = [r for r in res["readings"] if r["reading"] == "small-angle"]
    assert small and small[0]["diverged (s)"] != small[0]["diverged (s)"]  # NaN: no singularity
    assert "plant.kinematics=small-angle" in small[0]["overrides"]
