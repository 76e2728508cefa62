"""``lossympc reproduce``: run the thesis' experiments and write ``DIR/report.html``.

Chapters are independent parts (``--only ch2`` runs one); each adds its figures
under ``DIR/figures`` and its section to the report, and the page is written
last, atomically. Each part is announced on stderr as it starts, with its steps as they
finish and its elapsed time at the end (:class:`~lossympc.report.progress.Progress`; a bar
over the parts on a terminal).
"""

from __future__ import annotations

import io
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .html import Report
from .progress import Progress

CHAPTERS = ("ch2", "ch3", "campaigns")

Log = Callable[[str], None]


def _ch2(out: Path, report: Report, quick: bool, log: Log) -> dict[str, Any]:
    from .ch2 import QUICK, Ch2Config, run_ch2

    return run_ch2(out, report, QUICK if quick else Ch2Config(), log=log)


def _ch3(out: Path, report: Report, quick: bool, log: Log) -> dict[str, Any]:
    from .ch3 import FULL, QUICK, run_ch3

    return run_ch3(out, report, QUICK if quick else FULL, log=log)


def _campaigns(out: Path, report: Report, quick: bool, log: Log) -> dict[str, Any]:
    from .campaigns import FULL, QUICK, run_campaigns

    return run_campaigns(out, report, QUICK if quick else FULL, log=log)


_RUNNERS: dict[str, Callable[[Path, Report, bool, Log], dict[str, Any]]] = {
    "ch2": _ch2,
    "ch3": _ch3,
    "campaigns": _campaigns,
}

#: What each part does, for its progress line.
_WHAT = {
    "ch2": "chapter 2 (sets, Group A/B episodes, figures 2.3-2.6, claims)",
    "ch3": "chapter 3 (quadrotor regulation, wind-bound bisection, tracking, figures)",
    "campaigns": "campaigns, sweeps and risk on thesis-ch2",
}


def reproduce(out_dir: str | Path, only: Sequence[str] | None = None,
              quick: bool = False, *, progress: Progress | bool = True) -> Path:
    """Run the selected chapters (all by default) into ``out_dir``; return the report path.

    Parameters
    ----------
    out_dir : str or Path
        Folder of ``report.html``, ``results.json`` and ``figures/`` (created if missing).
    only : sequence of str, optional
        Chapters to run, from :data:`CHAPTERS`; default all.
    quick : bool
        Fewer episodes and shorter flights (minutes instead of tens of minutes).
    progress : Progress or bool
        ``True`` (default): each part's start, steps and elapsed time on stderr;
        ``False``: silent; or a :class:`~lossympc.report.progress.Progress` to use.

    Raises
    ------
    ValueError
        For an unknown chapter name.
    """
    chapters = list(only) if only else list(CHAPTERS)
    unknown = [c for c in chapters if c not in _RUNNERS]
    if unknown:
        raise ValueError(
            f"unknown chapter(s) {', '.join(unknown)}; available: {', '.join(CHAPTERS)}"
        )
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = Report("lossympc — reproduction of the thesis")
    report.paragraph(
        "Every figure and table below was computed by `lossympc reproduce`"
        + (" --quick (fewer episodes, shorter runs)" if quick else "")
        + ". Each claim of the thesis stands beside our measured result, agreeing or not."
    )
    if isinstance(progress, Progress):
        prog = progress
    elif progress:
        prog = Progress(chapters)  # stderr; a bar when stderr is a terminal
    else:
        prog = Progress(chapters, stream=io.StringIO(), bar=False)
    results: dict[str, Any] = {}
    for ch in chapters:
        t0 = time.perf_counter()
        with prog.part(ch, _WHAT.get(ch, "")) as log:
            results[ch] = _RUNNERS[ch](out, report, quick, log)
        results[ch]["seconds"] = time.perf_counter() - t0
    from .scaling import add_scaling_section  # reads lossympc bench --scaling's file

    results["scaling"] = add_scaling_section(report, out)
    (out / "results.json").write_text(json.dumps(results, indent=2, default=str))
    path = report.write(out)
    prog.finish()
    return path
