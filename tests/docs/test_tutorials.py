"""Every tutorial of the documentation site runs as written (quick variants where the page
says so), and the runner that executes them catches what it must."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

from tutorial_runner import console_commands, parse_blocks, run_page  # noqa: E402

TUTORIALS = Path(__file__).resolve().parents[2] / "docs" / "tutorials"
PAGES = sorted(TUTORIALS.glob("*.md"))


def test_there_are_tutorials():
    assert {p.stem for p in PAGES} >= {"own-system", "lossy-link", "campaign", "quadrotor"}


@pytest.mark.parametrize("page", PAGES, ids=[p.stem for p in PAGES])
def test_tutorial_runs(page, tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    result = run_page(page, tmp_path)
    assert result.ran, f"{page.name}: no block ran"
    check = CHECKS.get(page.stem)
    if check is not None:
        check(result, tmp_path)


# ------------------------------------------------------------------ what each page claims


def _own_system(result, folder: Path) -> None:
    ns = result.namespace
    # the TOML scenario and the Python one are the same motor; both designs certified
    assert (folder / "motor.toml").is_file() and (folder / "sets.json").is_file()
    design = ns["design"]
    assert design.scheme == "dropout-output-feedback" and design.A.shape == (3, 3)
    assert all(s.certificate.passed for s in design.sets.values())
    assert (ns["summary"]["max_state_excess"] == 0).all()


def _lossy_link(result, folder: Path) -> None:
    ns = result.namespace
    tau, T = ns["bounds"]
    assert ns["p_break"] <= 1e-3 < ns["p_tighter"]
    assert (folder / "lossy-run" / "risk.json").is_file()
    assert (folder / "p-sweep" / "sweep.parquet").is_file()
    assert T >= 1 and tau >= 1


def _campaign(result, folder: Path) -> None:
    assert (folder / "campaign" / "campaign.json").is_file()
    assert (folder / "cluster" / "summary.parquet").is_file()
    ns = result.namespace
    assert len(ns["common"]) >= 10 and ns["identical"]
    assert ns["result"].chunks_run == 2 and ns["a"]["cost"].nunique() > 1


def _quadrotor(result, folder: Path) -> None:
    assert (folder / "quad" / "episodes.nc").is_file()
    assert (folder / "sweep-wind" / "sweep.parquet").is_file()
    assert result.namespace["summary"]["rms_position_error"] < 1.0


CHECKS = {
    "own-system": _own_system,
    "lossy-link": _lossy_link,
    "campaign": _campaign,
    "quadrotor": _quadrotor,
}


# ------------------------------------------------------------------ the runner itself


def _page(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "page.md"
    p.write_text(text, encoding="utf-8")
    return p


def test_runner_fails_on_a_failing_command(tmp_path):
    page = _page(tmp_path, "```console\n$ lossympc sets no-such-scenario --out s.json\n```\n")
    with pytest.raises(AssertionError, match="exited 2"):
        run_page(page, tmp_path)


def test_runner_fails_when_the_shown_output_is_not_printed(tmp_path):
    page = _page(tmp_path, "```console\n$ lossympc scenarios\nno such line 12\n```\n")
    with pytest.raises(AssertionError, match="shows the output line"):
        run_page(page, tmp_path)


def test_runner_reads_numbers_as_any_number_and_shares_one_namespace(tmp_path):
    text = (
        "```python\nx = 41\n```\n\n```python\ny = x + 1\n```\n\n"
        '```toml title="a.toml"\nk = 1\n```\n\n'
        "```console\n$ lossympc risk --channel '{model=\"bernoulli\", p=0.1}' \\\n"
        "    --horizon 20\ntau = 9, T = 9: probability 0.5 that 7 steps break them (level 0.1)\n"
        "```\n"
    )
    res = run_page(_page(tmp_path, text), tmp_path)
    assert res.namespace["y"] == 42 and (tmp_path / "a.toml").read_text() == "k = 1\n"
    assert len(res.ran) == 4


def test_runner_directives(tmp_path):
    text = (
        "<!-- test: requires no_such_module_xyz -->\n```python\nraise SystemExit(3)\n```\n\n"
        '<!-- test: replace "1/0" "2" -->\n```python\nz = 1/0\n```\n\n'
        "<!-- test: skip needs a cluster -->\n```console\n$ lossympc nonsense\n```\n"
    )
    res = run_page(_page(tmp_path, text), tmp_path)
    assert res.namespace["z"] == 2
    assert [r for _, r in res.skipped] == ["needs no_such_module_xyz", "needs a cluster"]


def test_runner_refuses_other_commands_and_stale_replacements(tmp_path):
    with pytest.raises(AssertionError, match="only lossympc"):
        run_page(_page(tmp_path, "```console\n$ rm -rf /tmp/x\n```\n"), tmp_path)
    stale = '<!-- test: replace "absent" "x" -->\n```python\ny = 1\n```\n'
    with pytest.raises(AssertionError, match="not in block"):
        run_page(_page(tmp_path, stale), tmp_path)


def test_console_parsing():
    cmds, shown = console_commands("$ lossympc a \\\n   --b 1\nout 1\n...\n$ lossympc c\n")
    assert cmds == ["lossympc a --b 1", "lossympc c"] and shown == ["out 1"]
    blocks = parse_blocks("<!-- test: skip x -->\n```console\n$ a\n```\ntext\n```python\nb\n```\n")
    assert [(b.lang, b.directives) for b in blocks] == [("console", ["skip x"]), ("python", [])]
