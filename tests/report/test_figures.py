"""The report's small pieces a reader sees: table cells, heading ids, sweep-plot labels."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lossympc.report.html import Report, _fmt
from lossympc.sim.sweep import key_label, metric_label, sweep_figure


def test_repeated_headings_get_unique_ids():
    r = Report("t")
    ids = [r.heading("Parameters we had to choose", 3) for _ in range(3)]
    assert ids == ["parameters-we-had-to-choose", "parameters-we-had-to-choose-2",
                   "parameters-we-had-to-choose-3"]
    assert r.render().count('id="parameters-we-had-to-choose"') == 1


def test_backticks_become_code_and_are_escaped():
    r = Report("t")
    r.paragraph("run `lossympc simulate <x>` now")
    r.table([{"how": "as `lossympc sets` does"}])
    html = r.render()
    assert "<code>lossympc simulate &lt;x&gt;</code>" in html
    assert "<code>lossympc sets</code>" in html and "`" not in html.split("<body>")[1]
    r2 = Report("t")
    r2.paragraph("an odd ` stays")  # unpaired: shown as typed, never an open <code>
    assert "an odd ` stays" in r2.render() and "<code>" not in r2.render()


@pytest.mark.parametrize("v, text", [
    (0.2125086477076681, "0.213"), (1.0, "1"), (12345.678, "12,346"), (-0.000123456, "-0.000123"),
    (math.nan, "—"), (math.inf, "∞"), (3, "3"), (True, "True"), ("a", "a"),
])  # fmt: skip
def test_cells_are_rounded_to_three_significant_digits(v, text):
    assert _fmt(v) == text


def test_wide_tables_scroll_in_their_own_box():
    css = Report("t").render()
    assert "display: block" in css and "overflow-x: auto" in css


def test_sweep_labels_ranges_and_styles():
    assert metric_label("violation_fraction") == "fraction of episodes with a violation"
    assert key_label("network.actuator.T", 1) == "actuator T = 1"
    assert key_label("network.sensor.tau") == "sensor τ"
    assert key_label("design.N", 5) == "design.N = 5"
    assert metric_label("some_new_metric") == "some new metric"
    table = pd.DataFrame({
        "network.sensor.T": [1, 2, 1, 2],
        "network.actuator.T": [1, 1, 3, 3],
        "status": ["ok"] * 4,
        "violation_fraction": [0.0, 0.0, 0.0, 0.0],  # two lines on top of each other
    })  # fmt: skip
    fig = sweep_figure(table, "violation_fraction", ["network.sensor.T", "network.actuator.T"])
    ax = fig.axes[0]
    assert ax.get_xlabel() == "sensor T" and ax.get_ylabel() == metric_label("violation_fraction")
    lo, hi = ax.get_ylim()
    assert lo < 0 < 1 < hi and hi - lo < 1.2  # the whole [0, 1] of a fraction, a small margin
    lines = [ln for ln in ax.get_lines() if ln.get_gid() != "no-design"]
    assert len(lines) == 2
    assert len({(ln.get_marker(), ln.get_linestyle()) for ln in lines}) == 2
    assert {t.get_text() for t in ax.get_legend().get_texts()} == {"actuator T = 1",
                                                                 "actuator T = 3"}
    assert np.allclose(lines[0].get_ydata(), lines[1].get_ydata())
