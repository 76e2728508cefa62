"""The comparison of the compiled draws with the Python ones (importable: tests/ is on
sys.path through the root conftest; ``benchmarks/bench_draws.py`` checks what it times with
it too)."""

from __future__ import annotations

import numpy as np

from lossympc.sim import compiled_draws as cd
from lossympc.sim.linear import EpisodeRunner, _Draws
from lossympc.sim.streams import pcg64_state_words


def same_as_python(runner: EpisodeRunner, seed: int, episodes: list[int], steps: int,
                   group: int = 64) -> None:  # fmt: skip
    """Every group of ``group`` episodes of ``runner._draws`` (the Python path:
    ``_cdraws`` unset) equals the compiled fill, bit for bit (an AssertionError names the
    first that does not). The fill's output starts as the opposite of what it should write
    (links False, draws NaN), so a branch that writes nothing fails, and the rows past the
    group must stay as they were, in all four arrays."""
    compiled = cd.build(runner)
    assert compiled is not None
    runner._cdraws = None  # runner._draws draws in Python, whatever ran before
    runner._streams.prepare(seed, episodes)
    states = pcg64_state_words(seed, episodes)
    out = _Draws(group + 3, steps, runner.n, runner.p)  # more rows than filled
    for g0 in range(0, len(episodes), group):
        g = min(group, len(episodes) - g0)
        want = runner._draws(g0, g, steps)
        for name, blank in (("s_ok", False), ("a_ok", False), ("w", np.nan), ("v", np.nan)):
            getattr(out, name)[...] = blank
        compiled.fill(states, g0, g, steps, out)
        assert not out.s_ok[g:].any() and not out.a_ok[g:].any(), f"group {g0}: rows past it"
        assert np.isnan(out.w[g:]).all() and np.isnan(out.v[g:]).all(), f"group {g0}: rows past it"
        for name in ("s_ok", "a_ok", "w", "v"):
            a, b = getattr(want, name)[:g], getattr(out, name)[:g]
            if name in ("w", "v"):
                if name == "v" and runner.v_sampler is None:
                    continue
                a, b = a.view(np.uint64), b.view(np.uint64)
            np.testing.assert_array_equal(b, a, err_msg=f"{name}, group {g0}")
