"""The steady-wind report section (issue 14): figure written, both flights per plant."""

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from lossympc.report.html import Report  # noqa: E402
from lossympc.report.steady_wind import STEADY_WIND_SCENARIOS, run_steady_wind  # noqa: E402


def test_steady_wind_section_writes_its_figure(tmp_path):
    """The nonlinear plant's flights only (RotorPy's are slow; the section runs both)."""
    (tmp_path / "figures").mkdir()
    report = Report("t")
    rows = run_steady_wind(tmp_path, report, plt, 40, 1.0, STEADY_WIND_SCENARIOS[:1])
    page = report.write(tmp_path).read_text()
    assert (tmp_path / "figures" / "steady_wind.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "figures/steady_wind.png" in page and "offset-free" in page
    assert [r["offset-free"] for r in rows] == ["no", "yes"]
    assert all(r["status"] == "ok" for r in rows)
    assert {n for n, _ in STEADY_WIND_SCENARIOS} == {"steady-wind-hover", "rotorpy-steady-wind"}
