"""MkDocs hook: pages that are generated from the code when the site is built.

- ``<!-- generated: cli-reference -->`` becomes the ``--help`` of ``lossympc`` and of every
  subcommand, taken from the argparse parser itself (:func:`cli_reference_markdown`);
- ``<!-- generated: dropout-figure -->`` becomes an inline SVG of a reception pattern with
  its tight design bounds ``tau`` and ``T`` marked (:func:`dropout_pattern_svg`), the marks
  computed from the pattern by lossympc's own run-length functions.

The functions are plain and importable, so the test suite checks them without MkDocs.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path

# document the source tree beside this file (as mkdocstrings' `paths: [src]` does), not
# whichever lossympc the environment happens to import
_SRC = str(Path(__file__).resolve().parents[2] / "src")
if _SRC not in sys.path:
    sys.path.insert(0, _SRC)

#: Width of the rendered ``--help`` text (argparse reads ``COLUMNS``); fits the page column.
HELP_COLUMNS = 76

#: The pattern drawn on the concepts page: 1 = received, 0 = dropped. Its tight bounds are
#: (tau, T) = (2, 3): the shortest received run followed by a dropout has 2 packets, the
#: longest dropout run 3 (the thesis' example, Sec. 2.5).
FIGURE_PATTERN = (1, 1, 1, 0, 0, 1, 1, 0, 0, 0, 1, 1, 1, 1, 0, 1, 1, 0, 0, 0, 1, 1, 1)


@contextlib.contextmanager
def _columns(width: int) -> Iterator[None]:
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(width)
    try:
        yield
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old


def subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    """The subcommand parsers of ``parser``, by name, in the order of ``--help``."""
    for action in parser._actions:  # argparse keeps no public accessor for these
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def help_text(parser: argparse.ArgumentParser, width: int = HELP_COLUMNS) -> str:
    """``parser.format_help()`` at a fixed width (independent of the terminal)."""
    with _columns(width):
        return parser.format_help()


def cli_reference_markdown(width: int = HELP_COLUMNS) -> str:
    """Markdown: one section per ``lossympc`` subcommand with its ``--help``."""
    from lossympc.cli import build_parser

    parser = build_parser()
    prog = parser.prog
    parts = [f"## `{prog}`\n", "```text\n" + help_text(parser, width).rstrip() + "\n```\n"]
    for name, sub in subcommands(parser).items():
        parts.append(f"## `{prog} {name}`\n")
        parts.append("```text\n" + help_text(sub, width).rstrip() + "\n```\n")
    return "\n".join(parts)


def pattern_marks(pattern: Sequence[int]) -> dict[str, tuple[int, int]]:
    """Where to mark ``tau`` and ``T``: ``{"tau": (start, length), "T": (start, length)}``.

    ``tau`` marks the first shortest received run that is followed by a dropout, ``T`` the
    first longest dropout run; both lengths are the pattern's tight design bounds, which
    lossympc's :func:`~lossympc.network.channels.respects_bounds` confirms (a ``ValueError``
    otherwise, so a wrong figure cannot be built).
    """
    from lossympc.network.channels import respects_bounds

    runs: list[tuple[int, int, int]] = []  # (value, start, length)
    for k, v in enumerate(pattern):
        if runs and runs[-1][0] == v:
            runs[-1] = (v, runs[-1][1], runs[-1][2] + 1)
        else:
            runs.append((int(v), k, 1))
    received = [r for r in runs[:-1] if r[0] == 1]
    dropped = [r for r in runs if r[0] == 0]
    if not received or not dropped:
        raise ValueError("the pattern needs a received run followed by a dropout")
    tau_run = min(received, key=lambda r: r[2])
    T_run = max(dropped, key=lambda r: r[2])
    tau, T = tau_run[2], T_run[2]
    ok = respects_bounds(pattern, tau, T)
    tight = not respects_bounds(pattern, tau + 1, T) and (
        T == 0 or not respects_bounds(pattern, tau, T - 1)
    )
    if not (ok and tight):
        raise ValueError(f"({tau}, {T}) are not the tight design bounds of the pattern")
    return {"tau": (tau_run[1], tau), "T": (T_run[1], T)}


def dropout_pattern_svg(pattern: Sequence[int] = FIGURE_PATTERN) -> str:
    """An inline SVG: one cell per step (filled = received, hatched = dropped), ``tau``
    and ``T`` marked by brackets under the runs that define them."""
    marks = pattern_marks(pattern)
    cell, gap, left, top = 26, 3, 70, 34
    width = left + len(pattern) * (cell + gap) + 10
    height = top + cell + 78
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" '
        f'width="{width}" height="{height}" role="img" '
        'aria-label="A reception pattern with its design bounds tau and T marked" '
        'font-family="sans-serif" font-size="13">',
        '<defs><pattern id="hatch" width="6" height="6" patternUnits="userSpaceOnUse" '
        'patternTransform="rotate(45)"><line x1="0" y1="0" x2="0" y2="6" '
        'stroke="#c0392b" stroke-width="2"/></pattern></defs>',
        f'<text x="4" y="{top + cell - 8}">packet</text>',
        f'<text x="4" y="{top - 10}">step k</text>',
    ]
    for k, v in enumerate(pattern):
        x = left + k * (cell + gap)
        fill = "#2e86c1" if v else "url(#hatch)"
        stroke = "#1b4f72" if v else "#c0392b"
        out.append(f'<rect x="{x}" y="{top}" width="{cell}" height="{cell}" fill="{fill}" '
                   f'stroke="{stroke}"><title>k = {k}: '
                   f'{"received" if v else "dropped"}</title></rect>')
        if k % 5 == 0:
            out.append(f'<text x="{x + cell / 2}" y="{top - 10}" text-anchor="middle">{k}</text>')
    y = top + cell + 12
    for name, (start, length) in marks.items():
        x0 = left + start * (cell + gap)
        x1 = x0 + length * (cell + gap) - gap
        colour = "#1b4f72" if name == "tau" else "#c0392b"
        label = ("τ = " if name == "tau" else "T = ") + str(length)
        x0, x1 = x0 + 2, x1 - 2  # a gap between brackets of neighbouring runs
        out.append(f'<path d="M{x0} {y} v8 H{x1} v-8" fill="none" stroke="{colour}" '
                   'stroke-width="2"/>')
        out.append(f'<text x="{(x0 + x1) / 2}" y="{y + 26}" text-anchor="middle" '
                   f'fill="{colour}" font-weight="bold">{label}</text>')
    ly = height - 14
    out.append(f'<rect x="{left}" y="{ly - 11}" width="12" height="12" fill="#2e86c1"/>'
               f'<text x="{left + 18}" y="{ly}">received</text>')
    out.append(f'<rect x="{left + 100}" y="{ly - 11}" width="12" height="12" '
               'fill="url(#hatch)" stroke="#c0392b"/>'
               f'<text x="{left + 118}" y="{ly}">dropped</text>')
    out.append("</svg>")
    return "\n".join(out)


_GENERATORS = {
    "<!-- generated: cli-reference -->": cli_reference_markdown,
    "<!-- generated: dropout-figure -->": dropout_pattern_svg,
}


def on_page_markdown(markdown: str, **kwargs: object) -> str:
    """MkDocs event: replace each ``<!-- generated: NAME -->`` marker by its content."""
    for marker, make in _GENERATORS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown


if __name__ == "__main__":  # python docs/_hooks/generate.py: print the CLI reference
    print(cli_reference_markdown())
