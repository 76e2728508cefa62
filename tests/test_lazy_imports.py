"""A ``simulate`` whose design comes from the cache imports no part of SciPy it does not
use: the set engine, the design step and OSQP import theirs (``scipy.spatial``,
``scipy.sparse``, ``scipy.optimize``, ``scipy.signal``) where they are used, not when
lossympc is imported (0.1-0.2 s of every run: benchmarks/README.md). ``scipy.linalg`` is
left out of the check: Numba imports it for BLAS when the compiled loop loads.

Run in fresh interpreters (the import state of this one is the test suite's)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

from shared_scenarios import GAINS

_UNUSED = ("scipy.spatial", "scipy.sparse", "scipy.optimize", "scipy.signal")


def _simulate(out: str, cache: str) -> list[str]:
    """``lossympc simulate thesis-ch2`` (thesis-ch2's gains given) in a fresh interpreter;
    the SciPy modules it imported that it should not have."""
    code = f"""
        import sys
        from lossympc.cli import main
        args = ["simulate", "thesis-ch2", "--episodes", "40", "--workers", "1",
                "--out", {out!r}]
        for s in {list(GAINS)!r}:
            args += ["--set", s]
        assert main(args) == 0
        print(sorted(m for m in sys.modules if m.startswith({_UNUSED!r})))
    """
    got = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True,
                         text=True, timeout=300, check=True,
                         env={**os.environ, "LOSSYMPC_CACHE_DIR": cache})  # fmt: skip
    return eval(got.stdout.strip().splitlines()[-1])  # noqa: S307 - our own list of names


def test_a_cached_simulate_leaves_the_unused_parts_of_scipy_unimported(tmp_path):
    """The first run designs (the sets: SciPy's Qhull and sparse LPs are used, so
    imported); the second takes the design from the cache and imports none of them.
    Fails when one of them is imported at the top of a module on the simulate path again
    (before this test: ``scipy.sparse`` through OSQP, ``scipy.spatial`` through the set
    engine)."""
    cache = str(tmp_path / "cache")
    first = _simulate(str(tmp_path / "a"), cache)
    assert any(m.startswith("scipy.spatial") for m in first)  # the design used Qhull
    assert _simulate(str(tmp_path / "b"), cache) == []
