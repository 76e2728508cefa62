"""The CLI leaves the objects alive at exit out of the final garbage collection
(``gc.freeze`` in an ``atexit`` handler), and only at exit: a process that calls ``main``
and goes on keeps collecting them."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

SRC = str(Path(__file__).resolve().parents[1] / "src")

SCRIPT = """
import atexit, gc
atexit.register(lambda: print("frozen at exit:", gc.get_freeze_count() > 0, flush=True))
import lossympc.cli as cli
for _ in range(3):
    assert cli.main(["scenarios"]) == 0
print("frozen after main:", gc.get_freeze_count() > 0, flush=True)
"""


def test_objects_are_frozen_at_exit_only():
    env = {**os.environ, "PYTHONPATH": SRC}
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True,
                         env=env, check=True, timeout=120).stdout  # fmt: skip
    assert "frozen after main: False" in out
    assert "frozen at exit: True" in out


def test_main_registers_the_handler_once(monkeypatch):
    import atexit

    import lossympc.cli as cli

    calls = []
    monkeypatch.setattr(cli, "_EXIT_FREEZE", [])
    monkeypatch.setattr(atexit, "register", lambda f, *a, **k: calls.append(f))
    for _ in range(3):
        cli._freeze_at_exit()
    assert len(calls) == 1
