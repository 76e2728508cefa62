"""Run a Markdown tutorial as a reader would: its code blocks in order, in one folder.

Blocks (fenced with three backticks at the start of a line):

- ``python``: executed in one namespace shared by the page's Python blocks;
- a block with ``title="NAME"`` (e.g. ``toml title="motor.toml"``): written to ``NAME``;
- ``console``: each line ``$ lossympc ...`` (``\\`` continues a line) runs through
  :func:`lossympc.cli.main` and must exit 0; ``$VAR`` is taken from the environment. The
  other lines are the output the page shows: each must match a line the commands printed,
  with every number read as "any number" (``...`` lines are skipped). Only ``lossympc``
  commands are allowed.
- ``sh`` (only with ``sh=True``, e.g. the README's command list): each line is a command
  (``\\`` continues it, ``#`` starts a comment), run like a console line; only ``lossympc``.

Directives, as HTML comments on the line(s) right before a block (invisible on the site):

- ``<!-- test: requires MODULE -->``: skip the block (and report it) when MODULE is missing;
- ``<!-- test: replace "OLD" "NEW" -->``: run the block with OLD replaced by NEW (a quick
  variant of a long run; the page shows the real one);
- ``<!-- test: skip REASON -->``: do not run the block (e.g. it needs a real cluster).
"""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import re
import shlex
from dataclasses import dataclass, field
from pathlib import Path

_FENCE = re.compile(r"^```([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)
_DIRECTIVE = re.compile(r"<!--\s*test:\s*(.*?)\s*-->")
_TITLE = re.compile(r'title="([^"]+)"')
_NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?")


@dataclass
class Block:
    """One fenced block of a page."""

    lang: str
    info: str
    code: str
    line: int
    directives: list[str] = field(default_factory=list)


def parse_blocks(text: str) -> list[Block]:
    """The fenced blocks of ``text`` with the directives written right before each one."""
    blocks = []
    for m in _FENCE.finditer(text):
        info = m.group(1).strip()
        lang = info.split()[0] if info else ""
        before = text[: m.start()].rstrip("\n").split("\n")
        directives = []
        while before and _DIRECTIVE.fullmatch(before[-1].strip()):
            directives.insert(0, _DIRECTIVE.fullmatch(before[-1].strip()).group(1))
            before.pop()
        line = text.count("\n", 0, m.start()) + 1
        blocks.append(Block(lang, info, m.group(2).rstrip("\n"), line, directives))
    return blocks


def _normal(line: str) -> str:
    return " ".join(_NUMBER.sub("#", line).split())


def console_commands(code: str) -> tuple[list[str], list[str]]:
    """``(commands, shown output lines)`` of a console block."""
    commands, shown, current = [], [], None
    for raw in code.splitlines():
        if current is not None:
            current += " " + raw.strip()
        elif raw.startswith("$ "):
            current = raw[2:].strip()
        else:
            if raw.strip() and raw.strip() != "...":
                shown.append(raw)
            continue
        if current.endswith("\\"):
            current = current[:-1].rstrip()
        else:
            commands.append(current)
            current = None
    if current is not None:
        raise ValueError(f"a console line ends with '\\' and nothing follows: {current}")
    return commands, shown


def sh_commands(code: str) -> list[str]:
    """The commands of a ``sh`` block: one a line (``\\`` continues a line), blank and
    comment-only lines left out (comments after a command are dropped by the shell split)."""
    commands, current = [], ""
    for raw in code.splitlines():
        line = raw.strip()
        if not current and (not line or line.startswith("#")):
            continue
        current = f"{current} {line}".strip()
        if current.endswith("\\"):
            current = current[:-1].rstrip()
        else:
            commands.append(current)
            current = ""
    if current:
        raise ValueError(f"a sh line ends with '\\' and nothing follows: {current}")
    return commands


@dataclass
class PageResult:
    """What :func:`run_page` did."""

    ran: list[int] = field(default_factory=list)  # line numbers of the blocks run
    skipped: list[tuple[int, str]] = field(default_factory=list)
    namespace: dict = field(default_factory=dict)
    output: str = ""
    commands: list[str] = field(default_factory=list)  # the command lines run, as run


def _apply(block: Block) -> tuple[str, str | None]:
    """The code to run (replacements applied), or a reason to skip."""
    code = block.code
    for d in block.directives:
        kind, _, rest = d.partition(" ")
        if kind == "requires":
            if importlib.util.find_spec(rest.strip()) is None:
                return code, f"needs {rest.strip()}"
        elif kind == "replace":
            old, new = shlex.split(rest)
            if old not in code:
                raise AssertionError(f"line {block.line}: 'replace' text {old!r} not in block")
            code = code.replace(old, new)
        elif kind == "skip":
            return code, rest or "skip"
        else:
            raise AssertionError(f"line {block.line}: unknown test directive {d!r}")
    return code, None


def _run_command(command: str, where: str, comments: bool = False) -> str:
    """Run one ``lossympc ...`` line through :func:`lossympc.cli.main` (must exit 0); return
    what it printed (stdout and stderr)."""
    from lossympc.cli import main

    args = [os.path.expandvars(a) for a in shlex.split(command, comments=comments)]
    if args[0] != "lossympc":
        raise AssertionError(f"{where}: only lossympc commands run: {command}")
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        rc = main(args[1:])
    assert rc == 0, f"{where}: `{command}` exited {rc}:\n{out.getvalue()}"
    return out.getvalue()


def run_page(path: Path, folder: Path, *, sh: bool = False) -> PageResult:
    """Run every block of ``path`` in order with ``folder`` as the working directory."""
    return run_text(path.read_text(encoding="utf-8"), path.name, folder, sh=sh)


def run_text(text: str, name: str, folder: Path, *, sh: bool = False) -> PageResult:
    """Run every block of the Markdown ``text`` (called ``name`` in messages) in order with
    ``folder`` as the working directory; ``sh``: run ``sh`` blocks too."""
    result = PageResult(namespace={"__name__": "__tutorial__"})
    old_cwd, old_env = os.getcwd(), dict(os.environ)
    os.chdir(folder)
    try:
        for block in parse_blocks(text):
            title = _TITLE.search(block.info)
            langs = ("python", "console", "sh") if sh else ("python", "console")
            if not (block.lang in langs or title):
                continue
            code, reason = _apply(block)
            where = f"{name}:{block.line}"
            if reason is not None:
                result.skipped.append((block.line, reason))
                continue
            if title:
                Path(title.group(1)).write_text(code + "\n", encoding="utf-8")
            elif block.lang == "python":
                exec(compile(code, where, "exec"), result.namespace)
            elif block.lang == "sh":
                for command in sh_commands(code):
                    result.output += _run_command(command, where, comments=True)
                    result.commands.append(command)
            else:
                commands, shown = console_commands(code)
                printed = io.StringIO()
                for command in commands:
                    printed.write(_run_command(command, where))
                    result.commands.append(command)
                lines = {_normal(x) for x in printed.getvalue().splitlines()}
                for want in shown:
                    assert _normal(want) in lines, (
                        f"{where}: the page shows the output line\n  {want}\n"
                        f"but the commands printed\n{printed.getvalue()}"
                    )
                result.output += printed.getvalue()
            result.ran.append(block.line)
    finally:
        os.chdir(old_cwd)
        os.environ.clear()
        os.environ.update(old_env)
    return result
