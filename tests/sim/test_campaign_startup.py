"""What an in-process ``simulate`` campaign imports and re-reads (its fixed costs)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")


def test_in_process_simulate_imports_no_cluster_nor_unused_scipy(tmp_path):
    """``simulate --workers 1`` with the design in the cache needs neither distributed
    (xarray's to_netcdf imported it to pick a lock), nor scipy.signal / scipy.optimize
    (imported at module level by the gain search and the scenario schema: ~0.7 s), nor tqdm
    without a terminal."""
    code = (
        "import sys, json\n"
        "from lossympc.cli import main\n"
        f"rc = main(['simulate', 'thesis-ch2', '--episodes', '30', '--workers', '1', '--out', "
        f"{str(tmp_path / 'r')!r}, '--set', {GAINS[0]!r}, '--set', {GAINS[1]!r}, "
        "'--set', 'simulation.steps=20'])\n"
        "mods = ('distributed', 'scipy.signal', 'scipy.optimize', 'tqdm', 'matplotlib')\n"
        "print(json.dumps([rc, [m for m in mods if m in sys.modules]]))\n"
    )
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"),
           "LOSSYMPC_CACHE_DIR": str(tmp_path / "cache")}  # fmt: skip
    for _ in range(2):  # the first run designs (scipy.optimize: the sets' LPs) and caches
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                             text=True, timeout=120, stdin=subprocess.DEVNULL)  # fmt: skip
        assert out.returncode == 0, out.stderr
    rc, loaded = json.loads(out.stdout.splitlines()[-1])
    assert rc == 0 and loaded == [], loaded
    assert (tmp_path / "r" / "episodes.nc").is_file()
