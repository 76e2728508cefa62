"""A small, dependency-free HTML report: sections, figures, tables and claims.

Figures are PNG files next to the page (``figures/``) referenced relatively, so
the report folder can be moved or served as it is. The page is written
atomically (temporary file, then rename).
"""

from __future__ import annotations

import html
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lossympc._atomic_io import write_text_atomic

# After load, the page records how many images decoded and how many tables it has, so a
# headless browser's DOM dump shows whether the report renders (tests/report).
_SELF_CHECK = (
    "<script>window.addEventListener('load',function(){var im=[].slice.call(document.images);"
    "var b=document.body;b.setAttribute('data-images',im.length);"
    "b.setAttribute('data-images-ok',im.filter(function(i){return i.complete&&"
    "i.naturalWidth>0;}).length);"
    "b.setAttribute('data-tables',document.querySelectorAll('table').length);"
    # the page must not scroll sideways (a wide table scrolls inside its own box)
    "b.setAttribute('data-scroll-width',b.scrollWidth);"
    "b.setAttribute('data-client-width',b.clientWidth);"
    "var de=document.documentElement;b.setAttribute('data-doc-scroll-width',de.scrollWidth);"
    "b.setAttribute('data-doc-client-width',de.clientWidth);"
    "var ids=[].slice.call(document.querySelectorAll('[id]')).map(function(e){return e.id;});"
    "b.setAttribute('data-ids',ids.length);"
    "b.setAttribute('data-ids-unique',ids.filter(function(x,i){return ids.indexOf(x)===i;})"
    ".length);});</script>"
)

_CSS = """
body { font-family: system-ui, sans-serif; max-width: 1100px; margin: 2em auto; padding: 0 1em;
       color: #222; overflow-wrap: break-word; }
h1 { border-bottom: 2px solid #444; } h2 { margin-top: 2em; border-bottom: 1px solid #bbb; }
figure { margin: 1.5em 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.9em; color: #555; }
/* a wide table scrolls inside its own box instead of widening the page */
table { border-collapse: collapse; margin: 1em 0; font-size: 0.9em; display: block;
        max-width: 100%; overflow-x: auto; }
caption { text-align: left; font-style: italic; }
td { overflow-wrap: anywhere; min-width: 4em; } td.num { overflow-wrap: normal; min-width: 0; }
code { background: #f3f3f3; padding: 0 0.2em; border-radius: 3px; }
th, td { border: 1px solid #ccc; padding: 0.3em 0.6em; text-align: left; vertical-align: top; }
th { background: #f0f0f0; } td.num { text-align: right; font-variant-numeric: tabular-nums; }
.agree { color: #17692b; font-weight: bold; } .disagree { color: #a11; font-weight: bold; }
.partial { color: #a66a00; font-weight: bold; } pre { background: #f6f6f6; padding: 0.6em;
  white-space: pre-wrap; overflow-wrap: anywhere; }
"""


@dataclass
class Claim:
    """One statement of the thesis beside what we measured.

    ``ours``/``verdict``: under lossympc's defaults.  Where another reading of the thesis
    changes the outcome, ``reading`` names the parameter and its value under that reading,
    ``reading_ours`` what we measure then and ``reading_verdict`` the verdict (all three
    empty when no other reading applies).
    """

    claim: str
    thesis: str
    ours: str
    verdict: str  # "agree" | "disagree" | "partial"
    note: str = ""
    reading: str = ""
    reading_ours: str = ""
    reading_verdict: str = ""


@dataclass
class Report:
    """Build a report in memory, then :meth:`write` it to ``DIR/report.html``."""

    title: str
    parts: list[str] = field(default_factory=list)
    figures: list[str] = field(default_factory=list)
    _ids: set[str] = field(default_factory=set, repr=False)

    def heading(self, text: str, level: int = 2) -> str:
        """Add a heading; returns its ``id`` (unique in the page: ``-2``, ``-3`` … on repeats)."""
        base = "".join(ch if ch.isalnum() else "-" for ch in text.lower()).strip("-")
        base = re.sub("-+", "-", base) or "section"
        anchor, n = base, 1
        while anchor in self._ids:
            n += 1
            anchor = f"{base}-{n}"
        self._ids.add(anchor)
        self.parts.append(f'<h{level} id="{anchor}">{_inline(text)}</h{level}>')
        return anchor

    def paragraph(self, text: str) -> None:
        """A paragraph; Markdown-style ```code``` spans become ``<code>``."""
        self.parts.append(f"<p>{_inline(text)}</p>")

    def preformatted(self, text: str) -> None:
        self.parts.append(f"<pre>{html.escape(text)}</pre>")

    def figure(self, relpath: str, caption: str) -> None:
        """Reference a PNG already written under the report folder (relative path)."""
        self.figures.append(relpath)
        self.parts.append(
            f'<figure><img src="{html.escape(relpath)}" alt="{html.escape(caption)}">'
            f"<figcaption>{_inline(caption)}</figcaption></figure>"
        )

    def table(self, rows: list[dict[str, Any]], caption: str = "") -> None:
        """A table from a list of dicts (columns: the union of keys, in first-seen order)."""
        cols: list[str] = []
        for r in rows:
            cols.extend(k for k in r if k not in cols)
        out = ["<table>"]
        if caption:
            out.append(f"<caption>{_inline(caption)}</caption>")
        out.append("<tr>" + "".join(f"<th>{html.escape(str(c))}</th>" for c in cols) + "</tr>")
        for r in rows:
            cells = []
            for c in cols:
                v = r.get(c, "")
                cls = ' class="num"' if isinstance(v, int | float) else ""
                cells.append(f"<td{cls}>{_inline(_fmt(v))}</td>")
            out.append("<tr>" + "".join(cells) + "</tr>")
        out.append("</table>")
        self.parts.append("".join(out))

    def claims(self, claims: list[Claim]) -> None:
        """A claims table; with a second reading on any claim, three more columns: the
        parameter of the reading that matches the thesis, our result and verdict under it."""
        alt = any(c.reading for c in claims)
        head = "<th>claim</th><th>thesis</th><th>lossympc" + (" (our default)" if alt else "")
        head += "</th><th>verdict</th>"
        if alt:
            head += ("<th>reading that matches the thesis</th><th>lossympc under it</th>"
                     "<th>verdict under it</th>")
        out = [f"<table class='claims'><tr>{head}<th>note</th></tr>"]
        for c in claims:
            row = (f"<tr><td>{_inline(c.claim)}</td><td>{_inline(c.thesis)}</td>"
                   f"<td>{_inline(c.ours)}</td>{_verdict(c.verdict)}")
            if alt:
                row += (f"<td>{_inline(c.reading)}</td><td>{_inline(c.reading_ours)}</td>"
                        + (_verdict(c.reading_verdict) if c.reading_verdict else "<td></td>"))
            out.append(row + f"<td>{_inline(c.note)}</td></tr>")
        out.append("</table>")
        self.parts.append("".join(out))

    def render(self) -> str:
        body = "\n".join(self.parts)
        return (
            "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
            f"<title>{html.escape(self.title)}</title><style>{_CSS}</style>{_SELF_CHECK}</head>"
            f"<body><h1>{html.escape(self.title)}</h1>\n{body}\n</body></html>\n"
        )

    def write(self, out_dir: str | os.PathLike) -> Path:
        """Write ``out_dir/report.html`` atomically; every referenced figure must exist."""
        out = Path(out_dir)
        missing = [f for f in self.figures if not (out / f).is_file()]
        if missing:
            raise FileNotFoundError(f"report figures missing under {out}: {', '.join(missing)}")
        write_text_atomic(out / "report.html", self.render())
        return out / "report.html"


def _verdict(v: str) -> str:
    return f"<td class='{html.escape(v)}'>{html.escape(v)}</td>"


def _inline(text: str) -> str:
    """Escape ``text`` for HTML; a span between backticks becomes ``<code>``."""
    parts = html.escape(str(text)).split("`")
    if len(parts) % 2 == 0:  # an unpaired backtick: show it as it is
        return "`".join(parts)
    return "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))


def _fmt(v: Any) -> str:
    """A table cell: floats to 3 significant digits (integers when >= 1000), NaN as a dash."""
    if isinstance(v, bool) or not isinstance(v, float):
        return str(v)
    if math.isnan(v):
        return "—"
    if math.isinf(v):
        return "∞" if v > 0 else "−∞"
    if v != 0 and abs(v) >= 1000:
        return f"{v:,.0f}"
    return f"{v:.3g}"
