"""The README's "Your own system from Python" example runs as written."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_api_example_runs(capsys):
    pytest.importorskip("control")
    text = README.read_text(encoding="utf-8")
    section = text.split("## Your own system from Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    scope: dict = {}
    exec(compile(code, "README.md", "exec"), scope)
    summary = scope["summary"]
    assert (summary["max_state_excess"] == 0).all() and summary["converged"].all()
    assert scope["sc"].dt == 0.1 and scope["L"] is None
    assert abs(scope["K"] + scope["design"].K).max() < 1e-12  # python-control's sign
