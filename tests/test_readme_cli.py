"""Every command of the README's "Command line" section runs, as written or in the quick
variant its ``<!-- test: ... -->`` comments give, from an empty folder, and exits 0.

The commands go through ``lossympc.cli.main`` (the runner of the documentation's tutorials,
tests/docs/tutorial_runner.py, with its ``sh`` blocks). ``my_system.toml`` stands for the
reader's own scenario file: the test puts a copy of the built-in thesis-ch2 TOML there.
"""

from __future__ import annotations

import importlib.util
import sys
from importlib import resources
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent / "docs"))

from tutorial_runner import parse_blocks, run_text, sh_commands  # noqa: E402

README = Path(__file__).resolve().parents[1] / "README.md"


def _section() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("\n## Command line\n", 1)[1]
    return "## Command line\n" + section.split("\n## ", 1)[0]


def test_readme_command_line_section_is_what_the_test_runs():
    """The section's commands are all lossympc commands in sh/console blocks, and the ones the
    prose promises are there (a section emptied or rewritten as text would fail here)."""
    blocks = [b for b in parse_blocks(_section()) if b.lang in ("sh", "console")]
    commands = [c for b in blocks if b.lang == "sh" for c in sh_commands(b.code)]
    assert len(commands) >= 12 and all(c.startswith("lossympc ") for c in commands), commands
    names = {c.split()[1] for c in commands}
    assert names >= {"scenarios", "sets", "simulate", "sweep", "risk", "reproduce", "bench"}
    assert all(b.lang == "sh" for b in blocks)  # console blocks would run without comments


def test_readme_commands_run_from_an_empty_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("COLUMNS", "100")
    own = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml")
    (tmp_path / "my_system.toml").write_text(own.read_text(encoding="utf-8"), encoding="utf-8")
    result = run_text(_section(), "README.md", tmp_path, sh=True)
    rotorpy = importlib.util.find_spec("rotorpy") is not None
    skipped = sorted(reason for _, reason in result.skipped)
    assert skipped == sorted(["needs a Dask scheduler at 10.0.0.5"]
                             + ([] if rotorpy else ["needs rotorpy"])), skipped  # fmt: skip
    # what the commands were to write, written in the folder named (parents created)
    files = ["sets.json", "sets.png", "s.json", "runs/a/summary.parquet",
             "runs/big/campaign.json", "runs/b/risk.json", "sweeps/T/sweep.parquet",
             "out/report.html", "bench.json"]  # fmt: skip
    if rotorpy:
        files += ["runs/quad/episodes.nc", "runs/rotorpy/summary.parquet",
                  "sweeps/wind/sweep.parquet"]  # fmt: skip
    for path in files:
        assert (tmp_path / path).is_file(), f"README command did not write {path}"
    assert "created folder runs/" in result.output.splitlines()
    # the quick variants were run, not the long originals
    assert not any("--episodes 10000" in c or "--episodes 2000 " in c for c in result.commands)
    assert any(c.startswith("lossympc reproduce --out out --quick") for c in result.commands)
