"""Scaling curves (lossympc.bench_scaling) and the report section that reads them."""

from __future__ import annotations

import ast
import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest

from lossympc import bench_scaling as bs
from lossympc.cli import main
from lossympc.report.html import Report
from lossympc.report.scaling import add_scaling_section, load_scaling


def test_loglog_slope_recovers_power_law():
    x = np.array([5, 10, 20, 40, 80.0])
    assert bs.loglog_slope(x, 3.0 * x**1.5) == pytest.approx(1.5, abs=1e-12)
    assert bs.loglog_slope(x, 7.0 * x**-0.5) == pytest.approx(-0.5, abs=1e-12)
    # non-positive or missing points are left out, fewer than two give None
    assert bs.loglog_slope([1, 2, 4], [0.0, 2.0, 8.0]) == pytest.approx(2.0)
    assert bs.loglog_slope([1, 2], [1.0, float("nan")]) is None


def test_summarize_median_and_spread():
    s = bs.summarize([3.0, 1.0, 2.0, 10.0])
    assert (s["median"], s["min"], s["max"], s["n"]) == (2.5, 1.0, 10.0, 4)


def _synthetic() -> dict:
    x = [2, 4, 8]
    pts = [bs.summarize([v, 1.1 * v, 0.9 * v]) for v in (1.0, 4.0, 16.0)]
    return {"fake": {"title": "fake curve", "x_name": "n", "x_label": "n", "y_label": "s",
                     "unit": "s", "x": x, "series": {"a": bs._series(x, pts),
                                                     "b": bs._series(x, [pts[0], None, None])},
                     "note": "synthetic"}}


def test_write_scaling_files_and_report_section(tmp_path):
    doc = bs.write_scaling(tmp_path / "scaling", _synthetic(), quick=True, seconds=1.0)
    assert doc["curves"]["fake"]["series"]["a"]["slope"] == pytest.approx(2.0)
    assert doc["curves"]["fake"]["series"]["b"]["slope"] is None  # one point: no fit
    png = tmp_path / "scaling" / "scaling_fake.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader(io.StringIO((tmp_path / "scaling" / "scaling.csv").read_text())))
    assert [(r["series"], r["x"]) for r in rows] == [("a", "2"), ("a", "4"), ("a", "8"),
                                                     ("b", "2")]
    assert float(rows[0]["loglog_slope"]) == pytest.approx(2.0)
    # the report finds DIR/scaling/scaling.json, copies the plot, shows the slope
    rep = Report("t")
    info = add_scaling_section(rep, tmp_path)
    html = rep.render()
    assert info["source"].endswith("scaling.json") and info["curves"] == ["fake"]
    assert "fake curve" in html and "figures/scaling_fake.png" in html and ">2<" in html
    assert (tmp_path / "figures" / "scaling_fake.png").is_file()
    rep.write(tmp_path)  # every figure it references exists


def test_report_rejects_foreign_json(tmp_path):
    p = tmp_path / "scaling.json"
    p.write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(ValueError, match="lossympc-scaling/1"):
        load_scaling(p)


def test_report_scaling_imports_no_computation():
    """report/scaling.py only reads: no lossympc.control, .models, .sets, .bench_scaling."""
    src = Path(bs.__file__).parent / "report" / "scaling.py"
    mods = set()
    for node in ast.walk(ast.parse(src.read_text())):
        if isinstance(node, ast.ImportFrom):
            mods.add(("." * node.level) + (node.module or ""))
        elif isinstance(node, ast.Import):
            mods.update(a.name for a in node.names)
    assert not [m for m in mods if any(k in m for k in ("control", "models", "sets",
                                                          "bench", "sim"))], mods


def test_mrpi_and_sets_curves_small():
    c = bs.mrpi_vs_n(1, ns=(2, 4), kinds=("norm0.8",), log=lambda s: None)
    s = c["series"]["‖Φ‖₂ = 0.8"]
    assert [p["n"] for p in s["points"]] == [1, 1] and s["slope"] is not None
    assert c["methods"]["norm0.8 n=2"] == "rakovic2005"
    t = bs.sets_vs_T(1, Ts=(1, 4), log=lambda s: None)
    assert t["x"] == [1, 4] and all(p["median"] > 0 for p in
                                    next(iter(t["series"].values()))["points"])


def test_step_curve_has_the_warm_daqp_baseline():
    c = bs.step_vs_N(1, 15, horizons=(5,), log=lambda s: None)
    assert c["qp_variables"][0] > 0 and c["series"]["ours (tube MPC step)"]["points"][0]
    assert c["series"]["daqp_warm (raw DAQP, warm)"]["points"][0]["median"] > 0
    assert c["ratio_vs_daqp_warm"][0] > 0
    assert c["infeasible_steps"] == [0]  # x0 inside the N = 5 feasible region


def test_campaign_curve_one_worker(tmp_path):
    c = bs.campaign_vs_workers(1, 20, workers=(1,), log=lambda s: None)
    assert c["series"]["episodes/s (episode time)"]["points"][0]["median"] > 0


def test_unknown_curve_is_refused(tmp_path):
    with pytest.raises(ValueError, match="unknown scaling curve 'nope'"):
        bs.run_scaling(tmp_path, curves=["nope"])
    assert not any(tmp_path.iterdir())  # nothing written


def test_cli_scaling_out_is_a_file(tmp_path, capsys):
    """--out must be a folder: a file there is refused before any measurement (exit 2)."""
    f = tmp_path / "f.json"
    f.write_text("{}")
    code = main(["bench", "--scaling", "--out", str(f)])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "--out" in err
    assert "Traceback" not in err and f.read_text() == "{}"


def test_one_curve_remeasured_keeps_the_others(tmp_path, monkeypatch):
    old = _synthetic()["fake"]
    bs.write_scaling(tmp_path, {"mrpi_vs_n": old}, quick=False, seconds=1.0)
    new = dict(old, title="new sets curve")
    monkeypatch.setattr(bs, "sets_vs_T", lambda reps, log=print: dict(new))
    doc = bs.run_scaling(tmp_path, quick=True, curves=["sets_vs_T"], log=lambda s: None)
    assert list(doc["curves"]) == ["sets_vs_T", "mrpi_vs_n"]  # CURVES order
    assert doc["curves"]["mrpi_vs_n"]["title"] == "fake curve"
    assert doc["curves"]["mrpi_vs_n"]["quick"] is False  # provenance of the kept curve
    assert doc["curves"]["sets_vs_T"]["quick"] is True and "created" in doc["curves"]["sets_vs_T"]
    assert set(doc["figures"]) == {"sets_vs_T", "mrpi_vs_n"}


def test_cli_unknown_curve(tmp_path, capsys):
    code = main(["bench", "--scaling", "--curve", "nope", "--out", str(tmp_path / "s")])
    err = capsys.readouterr().err
    assert code == 2 and "--curve nope" in err and not (tmp_path / "s").exists()


def test_report_without_measurements_says_how(tmp_path, monkeypatch):
    import lossympc.report.scaling as rs

    monkeypatch.setattr(rs, "_REPO_FIGURES", tmp_path / "none")
    rep = Report("t")
    assert add_scaling_section(rep, tmp_path) == {"source": None, "curves": []}
    assert "lossympc bench --scaling --out DIR/scaling" in rep.render()


def test_committed_figures_are_a_valid_scaling_file():
    """benchmarks/figures/scaling.json (shown in the README and the report) loads, has the
    four curves, their plots, and slopes that match its own medians."""
    root = Path(bs.__file__).resolve().parents[2] / "benchmarks" / "figures"
    doc = load_scaling(root / "scaling.json")
    assert list(doc["curves"]) == list(bs.CURVES)
    for name, c in doc["curves"].items():
        assert (root / doc["figures"][name]).is_file()
        for s in c["series"].values():
            med = [p["median"] for p in s["points"]]
            assert s["slope"] == pytest.approx(bs.loglog_slope(c["x"], med), abs=1e-12)
