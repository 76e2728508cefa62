"""Chapter 3 reproduced: section 3.4's runs, Figures 3.2-3.12 equivalents, tables and claims.

A pipeline of small modules:

* :mod:`.experiments`: which scenario flights to run (:func:`~.experiments.plan`) and
  running them into an :class:`~.experiments.Evidence` (flights, tube-bound bisection, gains,
  loop parameters), all through :mod:`lossympc.sim.ch3_experiments`;
* :mod:`.metrics`: numbers derived from one flight's Dataset;
* :mod:`.claims`: one function per claim (:data:`~.claims.CLAIMS`);
* :mod:`.figures`, :mod:`.tables`, :mod:`.render`: the figures, tables and HTML section.

No module here builds a controller, a model or a gain: those live in the library and reach
the report through the results.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..html import Report
from ..progress import quiet
from .claims import judge
from .experiments import FULL, QUICK, THESIS_K, Ch3Config, run_experiments
from .render import draw, write_section
from .tables import reading_row, run_row

__all__ = ["FULL", "QUICK", "THESIS_K", "Ch3Config", "run_ch3"]


def run_ch3(out_dir: str | Path, report: Report, cfg: Ch3Config = FULL, *,
            log: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Run the chapter 3 experiments, write figures under ``out_dir/figures`` and add the
    section to ``report``.  Returns the measured numbers (JSON-friendly).  ``log`` is called
    with a short line as each step finishes (``lossympc reproduce`` prints them)."""
    log = log or quiet
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t_start = time.perf_counter()
    out = Path(out_dir)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    ev = run_experiments(cfg, log)
    t0 = time.perf_counter()
    figs = draw(ev, out, plt)
    ev.timings["figures"] = time.perf_counter() - t0
    log("figures done")
    claims = judge(ev)
    write_section(ev, figs, claims, report)
    steady: list[dict[str, Any]] = []
    if cfg.steady_wind_duration:
        from ..steady_wind import run_steady_wind

        t0 = time.perf_counter()
        steady = run_steady_wind(out, report, plt, cfg.dpi, cfg.steady_wind_duration)
        ev.timings["steady_wind"] = time.perf_counter() - t0
    ev.timings["total"] = time.perf_counter() - t_start
    return {
        "config": {k: (list(v) if isinstance(v, tuple) else v)
                   for k, v in cfg.__dict__.items()},  # fmt: skip
        "regulation": [run_row(r) for r in ev.of("regulation")],
        "tracking": [run_row(r) for r in ev.runs if r.case in ("tracking", "diagnostic")],
        "readings": [reading_row(r) for r in ev.runs if ":" in r.case],
        "bisection": ev.bisection,
        "bisection_thrust": ev.bisection_thrust,
        "design_limits": ev.design_limits,
        "gains": ev.gains,
        "parameters": ev.params,
        "claims": [{"claim": c.claim, "verdict": c.verdict, "ours": c.ours,
                    "reading": c.reading, "reading_verdict": c.reading_verdict}
                   for c in claims],  # fmt: skip
        "steady_wind": steady,
        "timings": ev.timings,
    }
