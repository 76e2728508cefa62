"""`lossympc reproduce` announces each part as it starts, its steps, and its end with the
elapsed time, on stderr, on tiny stand-in parts (the real --quick run is checked in
test_reproduce.py)."""

from __future__ import annotations

import io
import itertools

import pytest

from lossympc.cli import main
from lossympc.report import reproduce as rep
from lossympc.report.progress import Progress, format_seconds


def _tiny(name: str, fail: bool = False):
    def run(out, report, quick, log):
        report.paragraph(f"part {name}")
        log(f"{name} step one done")
        if fail:
            raise RuntimeError(f"{name} broke")
        return {"quick": quick}

    return run


@pytest.fixture
def tiny_parts(monkeypatch):
    parts = {"ch2": _tiny("ch2"), "ch3": _tiny("ch3"), "campaigns": _tiny("campaigns")}
    monkeypatch.setattr(rep, "_RUNNERS", parts)
    return parts


def _clock(step: float = 2.0):
    ticks = itertools.count()
    return lambda: step * next(ticks)


def test_lines_in_order_with_elapsed_times(tiny_parts, tmp_path):
    buf = io.StringIO()
    prog = Progress(["ch2", "campaigns"], stream=buf, bar=False, clock=_clock())
    path = rep.reproduce(tmp_path / "r", only=["ch2", "campaigns"], quick=True, progress=prog)
    assert path.is_file()
    assert buf.getvalue().splitlines() == [
        "reproduce: [1/2] ch2: " + rep._WHAT["ch2"] + " ...",
        "reproduce:       ch2: ch2 step one done (2.0 s)",
        "reproduce: [1/2] ch2 done in 4.0 s",
        "reproduce: [2/2] campaigns: " + rep._WHAT["campaigns"] + " ...",
        "reproduce:       campaigns: campaigns step one done (2.0 s)",
        "reproduce: [2/2] campaigns done in 4.0 s",
        "reproduce: 2 parts done in 14.0 s",  # clock: 0 at the start, +2 a call
    ]


def test_a_failing_part_is_announced_and_raises(tiny_parts, tmp_path, monkeypatch):
    monkeypatch.setitem(tiny_parts, "ch3", _tiny("ch3", fail=True))
    buf = io.StringIO()
    prog = Progress(list(rep.CHAPTERS), stream=buf, bar=False, clock=_clock(1.0))
    with pytest.raises(RuntimeError, match="ch3 broke"):
        rep.reproduce(tmp_path / "r", progress=prog)
    lines = buf.getvalue().splitlines()
    assert lines[-1] == "reproduce: [2/3] ch3 failed after 2.0 s"
    assert not any("campaigns" in x for x in lines)
    assert not (tmp_path / "r" / "report.html").exists()


def test_cli_prints_progress_on_stderr_and_the_report_on_stdout(tiny_parts, tmp_path, capsys):
    assert main(["reproduce", "--out", str(tmp_path / "r"), "--only", "ch3"]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == f"wrote {tmp_path / 'r' / 'report.html'}"
    lines = err.splitlines()
    assert lines[0] == "reproduce: [1/1] ch3: " + rep._WHAT["ch3"] + " ..."
    assert lines[1].startswith("reproduce:       ch3: ch3 step one done (")
    assert lines[2].startswith("reproduce: [1/1] ch3 done in ") and lines[2].endswith(" s")
    assert lines[3].startswith("reproduce: 1 part done in ")


def test_silent_when_asked(tiny_parts, tmp_path, capsys):
    rep.reproduce(tmp_path / "r", only=["ch2"], progress=False)
    assert capsys.readouterr().err == ""


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_bar_on_a_terminal_keeps_the_lines(tiny_parts, tmp_path):
    term = _Terminal()
    prog = Progress(["ch2"], stream=term)
    assert prog._bar is not None
    rep.reproduce(tmp_path / "r", only=["ch2"], progress=prog)
    text = term.getvalue()
    assert "reproduce: [1/1] ch2 done in " in text and "parts [" in text  # the bar drew
    assert prog._bar is None  # closed at the end


def test_format_seconds():
    assert format_seconds(7.84) == "7.8 s"
    assert format_seconds(89.9) == "89.9 s"
    assert format_seconds(161) == "2 min 41 s"
