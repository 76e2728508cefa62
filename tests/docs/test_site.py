"""The documentation site: its generated pages are true to the code, and the site builds
with every warning an error and shows the API the issue names, with parameters."""

from __future__ import annotations

import importlib.util
import io
import os
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from contextlib import redirect_stdout
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs" / "_hooks"))

import generate  # noqa: E402

from lossympc.cli import build_parser, main  # noqa: E402


def _help_of(args: list[str], monkeypatch) -> str:
    monkeypatch.setenv("COLUMNS", str(generate.HELP_COLUMNS))
    out = io.StringIO()
    with redirect_stdout(out):
        assert main([*args, "--help"]) == 0
    return out.getvalue()


def test_cli_reference_is_every_commands_help(monkeypatch):
    page = generate.cli_reference_markdown()
    names = list(generate.subcommands(build_parser()))
    assert {"scenarios", "sets", "simulate", "sweep", "risk", "reproduce", "bench"} <= set(names)
    sections = re.findall(r"^## `lossympc ?([a-z-]*)`\n+```text\n(.*?)\n```", page, re.S | re.M)
    assert [name for name, _ in sections] == ["", *names]
    for name, body in sections:
        expected = _help_of([name] if name else [], monkeypatch)
        assert body == expected.rstrip(), f"the reference of '{name}' is not its --help"


def test_pattern_marks_follow_assumption_1():
    # the drawn pattern: shortest received run before a dropout = 2, longest dropout run = 3
    marks = generate.pattern_marks(generate.FIGURE_PATTERN)
    assert marks == {"tau": (5, 2), "T": (7, 3)}
    # the final received run may still continue: it does not set tau
    assert generate.pattern_marks((1, 1, 1, 0, 1))["tau"] == (0, 3)
    # a leading dropout run counts for T
    assert generate.pattern_marks((0, 0, 0, 0, 1, 1, 0, 1))["T"] == (0, 4)
    with pytest.raises(ValueError, match="received run followed by a dropout"):
        generate.pattern_marks((1, 1, 1))


def test_dropout_figure_is_valid_svg_with_both_marks():
    svg = generate.dropout_pattern_svg()
    root = ET.fromstring(svg)
    ns = "{http://www.w3.org/2000/svg}"
    texts = [t.text for t in root.iter(f"{ns}text")]
    assert "τ = 2" in texts and "T = 3" in texts
    titles = [t.text for t in root.iter(f"{ns}title")]
    assert len(titles) == len(generate.FIGURE_PATTERN)
    assert titles.count("k = 7: dropped") == 1 and titles[0] == "k = 0: received"


def test_page_markers_are_replaced():
    md = "a\n<!-- generated: dropout-figure -->\nb\n<!-- generated: cli-reference -->\n"
    out = generate.on_page_markdown(md)
    assert "<!-- generated" not in out and "<svg" in out and "## `lossympc sets`" in out


API = {
    "api/sets": {
        "lossympc.sets.polytope.Polytope": ["A", "b"],
        "lossympc.sets.invariant.mrpi": ["Phi", "W", "eps"],
        "lossympc.sets.invariant.grpi": ["A1", "A2", "W1", "W2", "tau", "T"],
    },
    "api/control": {"lossympc.control.design.design_from_scenario": ["sc"]},
    "api/sim": {
        "lossympc.sim.linear.simulate": ["scenario", "episodes", "seed", "out_dir"],
        "lossympc.sim.campaign.run_campaign": ["problem", "episodes", "workers", "scheduler"],
    },
}


@pytest.mark.skipif(importlib.util.find_spec("mkdocs") is None,
                    reason="the docs extra is not installed (pip install -e '.[docs]')")
def test_site_builds_strict_with_the_api(tmp_path):
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path)],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    for page, objects in API.items():
        html = (tmp_path / f"{page}.html").read_text(encoding="utf-8")
        for obj, params in objects.items():
            assert f'id="{obj}"' in html, f"{obj} is not on {page}"
            signature = html.split(f'id="{obj}"', 1)[1][:20000]
            for p in params:
                assert re.search(rf">{re.escape(p)}</span>", signature), f"{obj}: no {p}"
    concepts = (tmp_path / "concepts.html").read_text(encoding="utf-8")
    assert "<svg" in concepts and "τ = 2" in concepts
    cli = (tmp_path / "cli.html").read_text(encoding="utf-8")
    assert "lossympc simulate" in cli and "--scheduler" in cli
    for name in ("own-system", "lossy-link", "campaign", "quadrotor"):
        assert (tmp_path / "tutorials" / f"{name}.html").is_file()


def test_sphinx_roles_become_optional_cross_references():
    from types import SimpleNamespace

    import sphinx_roles

    module = SimpleNamespace(is_class=False, is_module=True, parent=None,
                             members={"helper": 1}, path="pkg.mod")
    func = SimpleNamespace(is_class=False, is_module=False, parent=module, members={},
                           path="pkg.mod.f")
    text = "See :func:`~pkg.other.g`, :class:`helper` and :meth:`x.y.z()`; `plain` stays."
    out = sphinx_roles.rewrite(text, func)
    assert out == (
        'See <autoref identifier="pkg.other.g" optional><code>g</code></autoref>, '
        '<autoref identifier="pkg.mod.helper" optional><code>helper</code></autoref> and '
        '<autoref identifier="x.y.z" optional><code>x.y.z()</code></autoref>; `plain` stays.'
    )
    assert sphinx_roles.rewrite(":func:`unknown`", func).count('identifier="unknown"') == 1
