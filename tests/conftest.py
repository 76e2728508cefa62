"""Suite-wide fixtures."""

from __future__ import annotations

import os
import shutil
import tempfile

import pytest

_SESSION_CACHE: list[str] = []


def pytest_configure(config):
    """Before any test module is imported (some copy ``os.environ`` at import), point the
    design cache at a temporary folder: the suite never writes the user's cache."""
    folder = tempfile.mkdtemp(prefix="lossympc-test-design-cache-")
    _SESSION_CACHE.append(folder)
    os.environ["LOSSYMPC_CACHE_DIR"] = folder


def pytest_unconfigure(config):
    for folder in _SESSION_CACHE:
        shutil.rmtree(folder, ignore_errors=True)


@pytest.fixture(autouse=True)
def _design_cache_in_tmp(tmp_path_factory, monkeypatch):
    """Every test (and every CLI subprocess it starts with the current environment) uses
    its own empty design cache folder, so no test depends on another's designs."""
    monkeypatch.setenv("LOSSYMPC_CACHE_DIR", str(tmp_path_factory.mktemp("design-cache")))


@pytest.fixture(autouse=True, scope="session")
def _compiled_loop_ready():
    """Compile the episode loop (lossympc.sim.compiled_loop) once, before the first test:
    Numba caches it on disk, so CLI subprocesses load it (~0.2 s) and no test's time limit
    includes the first compilation (7-12 s on a fresh checkout)."""
    try:
        from lossympc.sim.compiled_loop import warm_up
    except ImportError:  # pragma: no cover - an older tree on PYTHONPATH
        return
    warm_up()
