"""The report's "Scaling" section: reads a ``scaling.json`` written by
``lossympc bench --scaling --out DIR`` (:mod:`lossympc.bench_scaling`) and its PNG plots;
it computes nothing.

Where the numbers come from, first found wins: ``source`` if given, else
``<report folder>/scaling/scaling.json`` (what ``make bench`` writes for ``make run``), else
the figures committed with the repository (``benchmarks/figures/scaling.json`` of a source
checkout). Without any, the section says how to make one.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from .html import Report

FORMAT = "lossympc-scaling/1"
_REPO_FIGURES = Path(__file__).resolve().parents[3] / "benchmarks" / "figures"


def find_scaling(out_dir: str | Path, source: str | Path | None = None) -> Path | None:
    """The ``scaling.json`` to show (see the module docstring), or None."""
    if source is not None:
        return Path(source)
    for p in (Path(out_dir) / "scaling" / "scaling.json", _REPO_FIGURES / "scaling.json"):
        if p.is_file():
            return p
    return None


def load_scaling(path: str | Path) -> dict[str, Any]:
    """Read and check a scaling file.

    Raises
    ------
    ValueError
        When the file is not a ``lossympc-scaling/1`` document (says which key is wrong).
    """
    doc = json.loads(Path(path).read_text())
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} file (written by lossympc bench --scaling)")
    for key in ("curves", "figures"):
        if not isinstance(doc.get(key), dict):
            raise ValueError(f"{path}: key {key!r} missing or not an object")
    return doc


def slope_rows(doc: dict[str, Any]) -> list[dict[str, Any]]:
    """One table row per curve and series: x values, medians, log-log slope."""
    rows = []
    for c in doc["curves"].values():
        for label, s in c["series"].items():
            pts = s["points"]
            med = ", ".join("–" if p is None else f"{p['median']:.3g}" for p in pts)
            rows.append({
                "curve": c["title"],
                "series": label,
                "x": f"{c['x_name']} = " + ", ".join(f"{x:g}" for x in c["x"]),
                "median": f"{med} ({c['unit']})",
                "log-log slope": "–" if s["slope"] is None else round(s["slope"], 2),
                "measured (1-min load)": f"{c.get('created', doc.get('created', '?'))}"
                                         f" ({_num(c.get('load_average_1min'))})",
            })
    return rows


def add_scaling_section(report: Report, out_dir: str | Path,
                        source: str | Path | None = None) -> dict[str, Any]:
    """Add the section to ``report``; the PNGs are copied to ``out_dir/figures/``.

    Returns ``{"source": path or None, "curves": [...names]}`` for results.json.
    """
    report.heading("Scaling")
    path = find_scaling(out_dir, source)
    if path is None:
        report.paragraph(
            "No scaling measurements found: run `lossympc bench --scaling --out DIR/scaling`"
            " (or `make bench`) before `lossympc reproduce --out DIR`.")
        return {"source": None, "curves": []}
    doc = load_scaling(path)
    report.paragraph(
        f"Read from `{path}` (measured {doc.get('created', '?')}, "
        f"{'quick' if doc.get('quick') else 'full'} mode, 1-minute load average "
        f"{_num(doc.get('load_average_1min'))} on {doc.get('cpus', '?')} CPUs). Medians over "
        "repetitions, bars min..max; slope of the straight-line fit of log(median) on log(x)"
        f" ({doc.get('slope_fit', 'np.polyfit')}).")
    report.table(slope_rows(doc), caption="Scaling curves and their fitted log-log slopes")
    figs = Path(out_dir) / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    for name, rel in doc["figures"].items():
        src = path.parent / rel
        if not src.is_file():
            report.paragraph(f"Plot `{rel}` of curve {name} is missing beside `{path}`.")
            continue
        dst = figs / f"scaling_{name}.png"
        shutil.copyfile(src, dst)
        c = doc["curves"].get(name, {})
        report.figure(f"figures/{dst.name}", f"{c.get('title', name)}. {c.get('note', '')}")
    return {"source": str(path), "curves": list(doc["curves"])}


def _num(v: Any) -> str:
    return "?" if v is None else f"{v:.1f}"
