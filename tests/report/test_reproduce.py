"""`lossympc reproduce --quick`: the report, its figures and tables, and a real browser."""

from __future__ import annotations

import contextlib
import io
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from lossympc.cli import main
from lossympc.report.html import Claim, Report


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """The report folder of ``lossympc reproduce --quick`` and what it printed on stderr."""
    out = tmp_path_factory.mktemp("report")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert main(["reproduce", "--quick", "--out", str(out)]) == 0
    return out, err.getvalue()


@pytest.fixture(scope="module")
def quick_report(quick_run: tuple[Path, str]) -> Path:
    return quick_run[0]


def test_reproduce_announces_each_part_with_its_time(quick_run: tuple[Path, str]) -> None:
    lines = quick_run[1].splitlines()
    for i, part in enumerate(("ch2", "ch3", "campaigns"), 1):
        start = [k for k, x in enumerate(lines) if x.startswith(f"reproduce: [{i}/3] {part}: ")]
        end = [k for k, x in enumerate(lines)
               if re.fullmatch(rf"reproduce: \[{i}/3\] {part} done in [0-9.]+ s|"
                               rf"reproduce: \[{i}/3\] {part} done in \d+ min \d+ s", x)]
        steps = [x for x in lines if re.match(rf"reproduce: +{part}: .* done \(", x)]
        assert len(start) == 1 and len(end) == 1 and start[0] < end[0], (part, lines)
        assert steps, f"{part} reported no step"
    assert re.match(r"reproduce: 3 parts done in ", lines[-1]), lines[-1]


def test_report_has_every_figure_and_table(quick_report: Path) -> None:
    page = (quick_report / "report.html").read_text()
    figs = re.findall(r'<img src="([^"]+)"', page)
    names = {Path(f).name for f in figs}
    expected = {f"ch2_fig2_{i}_{n}.png" for i, n in ((3, "grpi"), (4, "states"), (5, "error"),
                                                    (6, "inputs"))}  # fmt: skip
    expected |= {"ch2_convergence.png", "campaigns_sweep_violation_fraction.png"}
    expected |= {f"ch3_fig3_{i}_regulation.png" for i in (2, 3, 4)}
    expected |= {f"ch3_fig3_{i}_translational.png" for i in (5, 7, 9, 11)}
    expected |= {f"ch3_fig3_{i}_rotational.png" for i in (6, 8, 10, 12)}
    # the thesis' readings (issue 9): regulation with T̄d as a thrust force, ratio-1 mechanism
    expected |= {f"ch3_fig3_{i}_regulation_thrust_reading.png" for i in (2, 3, 4)}
    expected |= {"ch3_ratio1_mechanism.png"}
    assert expected <= names, sorted(expected - names)
    for heading in ("Chapter 2", "Chapter 3", "Campaigns, sweeps and risk"):
        assert f">{heading}" in page, heading
    for rel in figs:
        png = quick_report / rel
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", rel
    assert page.count("<table") >= 3
    assert "Claims of section 2.5" in page
    assert "disagree" in page or "agree" in page


def test_report_refuses_missing_figures(tmp_path: Path) -> None:
    r = Report("t")
    r.figure("figures/none.png", "missing")
    with pytest.raises(FileNotFoundError, match="none.png"):
        r.write(tmp_path)
    assert not (tmp_path / "report.html").exists()


def test_claims_render_verdicts(tmp_path: Path) -> None:
    r = Report("t")
    r.claims([Claim("c", "thesis says", "we measured", "disagree", "why")])
    html = r.render()
    assert "class='disagree'" in html and "we measured" in html


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def test_report_in_headless_chromium(quick_report: Path, tmp_path: Path) -> None:
    exe = _chromium()
    if exe is None:
        pytest.skip("Chromium is not installed (make test installs Debian's chromium as root)")
    cmd = [
        exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync",
        f"--user-data-dir={tmp_path / 'profile'}", "--virtual-time-budget=15000",
        "--window-size=1400,1000", "--hide-scrollbars", "--dump-dom",
        (quick_report / "report.html").as_uri(),
    ]
    dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
    m = re.search(r'data-images="(\d+)" data-images-ok="(\d+)" data-tables="(\d+)"', dom)
    assert m, "the page did not finish loading in Chromium"
    images, ok, tables = map(int, m.groups())
    assert images >= 4 and ok == images, f"{images - ok} of {images} images did not decode"
    assert tables >= 3
    widths = re.search(r'data-scroll-width="(\d+)" data-client-width="(\d+)" '
                       r'data-doc-scroll-width="(\d+)" data-doc-client-width="(\d+)"', dom)
    assert widths, "the page did not report its widths"
    sw, cw, dsw, dcw = map(int, widths.groups())
    assert 1000 <= dcw <= 1400, f"the window is not 1400 px wide ({dcw} px)"
    assert sw <= cw and dsw <= dcw, f"the page scrolls sideways at 1400 px: {sw} > {cw} or " \
        f"{dsw} > {dcw} (a table or figure wider than the page)"
    ids = re.search(r'data-ids="(\d+)" data-ids-unique="(\d+)"', dom)
    assert ids and ids.group(1) == ids.group(2), f"duplicate element ids: {ids and ids.groups()}"


def test_report_tables_are_whole_rounded_and_plain(quick_report: Path) -> None:
    """No cell cut with an ellipsis, no 17-digit float, no raw JSON object, no literal
    Markdown backticks, one id per heading."""
    page = (quick_report / "report.html").read_text()
    cells = re.findall(r"<td[^>]*>(.*?)</td>", page, flags=re.S)
    assert cells
    assert not [c for c in cells if c.endswith("…")], "a table cell is cut with '…'"
    long_floats = [c for c in cells if re.search(r"\d\.\d{7,}", c)]
    assert not long_floats, long_floats[:3]
    assert not [c for c in cells if c.lstrip().startswith("{&quot;")], "raw JSON in a table"
    text = re.sub(r"<[^>]+>", "", re.sub(r"<(script|style).*?</\1>", "", page, flags=re.S))
    assert "`" not in text, text[max(0, text.index("`") - 60):text.index("`") + 60]
    ids = re.findall(r'<h\d id="([^"]+)"', page)
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
