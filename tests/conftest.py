"""Suite-wide fixtures."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _design_cache_in_tmp(tmp_path_factory, monkeypatch):
    """Every test (and every CLI subprocess it starts) uses its own empty design cache
    folder, never the user's cache: ``LOSSYMPC_CACHE_DIR`` points into pytest's tmp dirs."""
    monkeypatch.setenv("LOSSYMPC_CACHE_DIR", str(tmp_path_factory.mktemp("design-cache")))
