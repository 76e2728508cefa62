"""The compiled draws (lossympc.sim.compiled_draws) are NumPy's, bit for bit.

Each primitive is compared with NumPy's own generator on many states (raw PCG64 outputs,
``random``, ``geometric``, ``integers``, ``advance``), and whole groups of
``EpisodeRunner._draws`` with the Python path, for the channels and sets that are compiled;
the rest must make ``build`` return None (the caller then draws in Python)."""

from __future__ import annotations

import numpy as np
import pytest
from campaign_checks import coupled_problem
from draws_checks import same_as_python
from hypothesis import given, settings
from hypothesis import strategies as st
from shared_scenarios import GAINS

from lossympc.network.channels import (
    Bernoulli,
    Bounded,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
)
from lossympc.sets.polytope import Polytope
from lossympc.sim import compiled_draws as cd
from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import EpisodeRunner, SetSampler, _Draws
from lossympc.sim.streams import pcg64_state_words, pcg64_states

numba = pytest.importorskip("numba")

U128 = st.integers(0, (1 << 128) - 1)
M64 = (1 << 64) - 1


def words(state: int, inc: int) -> np.ndarray:
    """One stream's (1, 1, 4) state words."""
    return np.array([[[state >> 64, state & M64, inc >> 64, inc & M64]]], dtype=np.uint64)


def numpy_gen(state: int, inc: int) -> np.random.Generator:
    bg = np.random.PCG64()
    bg.state = {"bit_generator": "PCG64", "state": {"state": state, "inc": inc},
                "has_uint32": 0, "uinteger": 0}  # fmt: skip
    return np.random.Generator(bg)


@numba.njit
def _kernel(w, what, n, x):
    """n draws of kind ``what`` from state ``w`` (0 raw, 1 random, 2 geometric(x),
    3 integers(x), 4 advance(n) then one raw), as uint64 (random: float64), and the state."""
    g = np.zeros(6, dtype=np.uint64)
    cd._seat(g, w, 0, 0)
    out, dbl = np.empty(n, dtype=np.uint64), np.empty(n)
    if what == 4:
        cd._advance(g, n)
        return np.array([cd._next64(g)]), dbl[:0], g
    for i in range(n):
        if what == 0:
            out[i] = cd._next64(g)
        elif what == 1:
            dbl[i] = cd._next_double(g)
        elif what == 2:
            out[i] = np.uint64(cd._geometric(g, x))
        else:
            out[i] = 0 if x == 1 else cd._bounded32(g, np.uint64(x - 1))
    return out, dbl, g


def state_of(gen: np.random.Generator) -> tuple[int, int]:
    s = gen.bit_generator.state
    return s["state"]["state"], s["has_uint32"]


def check_state(g: np.ndarray, gen: np.random.Generator) -> None:
    state, has32 = state_of(gen)
    assert (int(g[0]) << 64) | int(g[1]) == state
    assert int(g[4]) == has32


@settings(max_examples=60, deadline=None)
@given(state=U128, inc=U128, n=st.integers(1, 300))
def test_raw_outputs_and_random_match_numpy(state, inc, n):
    """PCG64 outputs (``random_raw``) and ``random()`` doubles, bits and final state: catches
    a wrong 128-bit product or carry, the output permutation, or the double's scaling."""
    inc |= 1
    raw, _, g = _kernel(words(state, inc), 0, n, 0.0)
    gen = numpy_gen(state, inc)
    np.testing.assert_array_equal(raw, gen.bit_generator.random_raw(n))
    check_state(g, gen)
    _, dbl, g = _kernel(words(state, inc), 1, n, 0.0)
    gen = numpy_gen(state, inc)
    np.testing.assert_array_equal(dbl.view(np.uint64), gen.random(n).view(np.uint64))
    check_state(g, gen)


def test_extreme_states_match_numpy():
    """All-ones and zero words, where carries out of the low word happen every step."""
    for state, inc in [(0, 1), ((1 << 128) - 1, (1 << 128) - 1), (M64, M64), (1 << 64, 1)]:
        raw, _, g = _kernel(words(state, inc), 0, 50, 0.0)
        gen = numpy_gen(state, inc)
        np.testing.assert_array_equal(raw, gen.bit_generator.random_raw(50))
        check_state(g, gen)


@pytest.mark.parametrize("p", [1 / 3, 0.4, 0.556, 1 - 0.556, 0.9, 1.0])
@settings(max_examples=25, deadline=None)
@given(state=U128, inc=U128, n=st.integers(1, 400))
def test_geometric_matches_numpy(p, state, inc, n):
    """``geometric(p)`` for p >= 1/3 (NumPy's search method): catches another search (the
    sum or product updated in another order), a missing draw for p = 1, or a draw too many
    (the final state is compared)."""
    inc |= 1
    got, _, g = _kernel(words(state, inc), 2, n, p)
    gen = numpy_gen(state, inc)
    np.testing.assert_array_equal(got.astype(np.int64), gen.geometric(p, size=n))
    check_state(g, gen)


@pytest.mark.parametrize("k", [1, 2, 3, 4, 7, 16, 3 << 30, (1 << 32) - 1])
@settings(max_examples=20, deadline=None)
@given(state=U128, inc=U128, n=st.integers(1, 300))
def test_integers_match_numpy(k, state, inc, n):
    """``integers(k, size=n)`` (32-bit Lemire): catches the 32-bit halves taken in the wrong
    order, the half kept for the next draw lost, or a wrong rejection threshold (k = 3 2^30
    rejects a quarter of its draws; k = 1 draws nothing)."""
    inc |= 1
    got, _, g = _kernel(words(state, inc), 3, n, float(k))
    gen = numpy_gen(state, inc)
    np.testing.assert_array_equal(got.astype(np.int64), gen.integers(k, size=n))
    check_state(g, gen)


@settings(max_examples=40, deadline=None)
@given(state=U128, inc=U128, delta=st.integers(0, 1 << 20))
def test_advance_matches_numpy(state, inc, delta):
    """The jump-ahead Bounded uses to reach its dropout draws: catches a wrong power or sum
    of the multiplier (the state after ``delta`` steps differs)."""
    inc |= 1
    got, _, g = _kernel(words(state, inc), 4, delta, 0.0)
    gen = numpy_gen(state, inc)
    gen.bit_generator.advance(delta)
    assert got[0] == gen.bit_generator.random_raw()
    check_state(g, gen)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 1 << 70),
       eps=st.lists(st.integers(0, 1 << 70) | st.integers(0, 50), max_size=12))  # fmt: skip
def test_state_words_are_numpys_and_the_python_ints_join_them(seed, eps):
    """``pcg64_state_words`` holds the states NumPy's own ``SeedSequence`` and ``PCG64``
    give (large seeds and episodes, of mixed word counts, included: catches a hash, a
    seeding step, a row or a word out of place), and ``pcg64_states`` the same as ints."""
    got = pcg64_state_words(seed, eps)
    assert got.shape == (len(eps), 4, 4) and got.dtype == np.uint64
    ints = pcg64_states(seed, eps)
    assert len(ints) == len(eps)
    for r, e in enumerate(eps):
        for j in range(4):
            ref = np.random.PCG64(np.random.SeedSequence([seed, e], spawn_key=(j,))).state
            state, inc = ref["state"]["state"], ref["state"]["inc"]
            np.testing.assert_array_equal(got[r, j], words(state, inc)[0, 0])
            assert ints[r][j] == (state, inc)


def test_no_streams_still_give_one_row_per_episode():
    """``streams=0``: an empty list per episode (an earlier join by slicing gave none)."""
    assert pcg64_states(3, [0, 1, 2], streams=0) == [[], [], []]
    assert pcg64_state_words(3, [0, 1], streams=0).shape == (2, 0, 4)


# --------------------------------------------------------------------------- whole groups


@pytest.fixture(scope="module")
def thesis():
    p = load_problem("thesis-ch2", list(GAINS))
    return EpisodeRunner(p.scenario, p.design())


@pytest.fixture(scope="module")
def coupled():
    p = coupled_problem()
    return EpisodeRunner(p.scenario, p.design())


@pytest.mark.parametrize("steps", [50, 0, 1, 192, 193, 700, 3000])
def test_thesis_ch2_groups_equal_the_python_path(thesis, steps):
    """thesis-ch2 (Bounded (2, 3, 0.556) on both links, a uniform box W and V): 50 steps is
    one chunk laid out at once in Python; 193 and more are sampled row by row there, in
    chunks of 64, 128, ... runs (3000 steps cross chunk boundaries, so the jump to the
    dropout draws and to the next chunk is used). Catches any draw or run out of place."""
    n = 256 if steps <= 200 else 48
    same_as_python(thesis, 3, list(range(n)), steps)
    same_as_python(thesis, 2**40 + 1, [7, 2**33, 0, 5], steps)


@settings(max_examples=80, deadline=None)
@given(
    tau=st.integers(1, 5), T=st.integers(0, 5),
    p=st.sampled_from([0.0, 1 / 3, 0.4, 0.5, 0.556, 0.6, 2 / 3, 1.0]) | st.floats(1 / 3, 2 / 3),
    steps=st.integers(0, 420), bern=st.floats(0, 1), seed=st.integers(0, 2**64),
)  # fmt: skip
def test_bounded_and_bernoulli_channels_equal_the_python_path(thesis, tau, T, p, steps, bern, seed):
    """Bounded with any (tau, T) and p (its no-draw branches p = 0, p = 1, T = 0, steps =
    0 included; short and long episodes) on the sensor, Bernoulli on the actuator: catches
    a run cut at the wrong step, a branch drawing when Python does not, or a Bernoulli
    step received when its draw is below p."""
    sensor, actuator = thesis.sensor, thesis.actuator
    try:
        thesis.sensor, thesis.actuator = Bounded(tau, T, p), Bernoulli(bern)
        same_as_python(thesis, seed, list(range(9)), steps, group=4)
        thesis.sensor, thesis.actuator = Perfect(), Bounded(tau, T, p)
        same_as_python(thesis, seed, list(range(5)), steps, group=5)
    finally:
        thesis.sensor, thesis.actuator = sensor, actuator


@pytest.mark.parametrize("p", [0.0, 1 / 3, 0.5, 0.556, 2 / 3, 1.0])
def test_bounded_branches_equal_the_python_path(thesis, p):
    """Every branch of Bounded on a grid: no draws (p = 0, T = 0, steps = 0), the periodic
    pattern (p = 1), one chunk laid out at once, and row by row in chunks (steps >
    64 (tau + 1)); on either link. Catches a branch that draws when Python does not, or
    lays out other runs (a p = 1 drawn as runs never ends: geometric(0))."""
    sensor, actuator = thesis.sensor, thesis.actuator
    try:
        for tau in (1, 2, 3):
            for T in (0, 1, 3):
                for steps in (0, 1, 5, 50, 129, 193, 700):
                    thesis.sensor, thesis.actuator = Bounded(tau, T, p), Bounded(T + 1, tau, p)
                    same_as_python(thesis, tau + 7 * T, list(range(6)), steps, group=4)
    finally:
        thesis.sensor, thesis.actuator = sensor, actuator


def test_coupled_output_feedback_groups_equal_the_python_path(coupled):
    """The coupled 4-state plant (output feedback, worst-case W and V: a vertex per step,
    drawn with integers; Bounded (1, 1)): catches the vertices indexed wrongly or v
    skipped. Then the same plant with uniform boxes (4-D W, 2-D V)."""
    same_as_python(coupled, 11, list(range(200)), 25)
    w, v = coupled.w_sampler, coupled.v_sampler
    try:
        coupled.w_sampler = SetSampler.from_polytope(coupled.scenario.W, "uniform")
        coupled.v_sampler = SetSampler.from_polytope(coupled.scenario.V, "uniform")
        same_as_python(coupled, 11, list(range(200)), 25)
        same_as_python(coupled, 0, list(range(10)), 300)
    finally:
        coupled.w_sampler, coupled.v_sampler = w, v


class _OwnBounded(Bounded):
    """A subclass may draw otherwise: never compiled."""


@pytest.mark.parametrize(
    "sensor",
    [
        GilbertElliott(0.5, 0.6),
        DoS(3, 2, 10),
        Trace((1, 0, 1)),
        _OwnBounded(2, 3),
        Bounded(2, 3, 0.3),
        Bounded(1, 4, 0.7),
    ],  # fmt: skip
)
def test_unsupported_channels_fall_back(thesis, sensor):
    """Channels the kernel does not draw (and Bounded with p or 1 - p below 1/3, which
    NumPy draws by inversion) make ``build`` return None: catches a model compiled that
    would draw other values."""
    saved = thesis.sensor
    try:
        thesis.sensor = sensor
        assert cd.build(thesis) is None
        thesis.sensor, thesis.actuator = thesis.actuator, sensor
        assert cd.build(thesis) is None
    finally:
        thesis.actuator, thesis.sensor = thesis.sensor, saved


def test_thesis_with_bernoulli_and_gilbert_elliott_falls_back():
    """thesis-ch2 with a Bernoulli sensor and a Gilbert-Elliott actuator: not compiled (the
    Gilbert-Elliott link); the Python path stays what it was."""
    p = load_problem(
        "thesis-ch2",
        [
            *GAINS,
            "network.sensor={model='bernoulli', p=0.3, tau=1, T=4}",
            "network.actuator={model='gilbert-elliott', p=0.5, q=0.6, tau=1, T=4}",
        ],
    )
    runner = EpisodeRunner(p.scenario, p.design())
    assert cd.build(runner) is None
    runner.actuator = Perfect()  # the Bernoulli sensor alone is compiled
    same_as_python(runner, 5, list(range(100)), 50)


def test_unsupported_sets_fall_back(thesis):
    """Sets drawn with normal draws (noise = 'ball') or by rejection (a non-box uniform
    polytope) make ``build`` return None."""
    saved = thesis.w_sampler
    tri = Polytope(np.array([[1.0, 0], [0, 1], [-1, -1]]), np.array([1.0, 1, 1]))
    try:
        thesis.w_sampler = SetSampler.from_polytope(thesis.scenario.W, "uniform", noise="ball")
        assert cd.build(thesis) is None
        thesis.w_sampler = SetSampler.from_polytope(tri, "uniform")
        assert cd.build(thesis) is None
        thesis.w_sampler = SetSampler.from_polytope(tri, "worst")  # a vertex: compiled
        same_as_python(thesis, 1, list(range(64)), 50)
    finally:
        thesis.w_sampler = saved


def test_fill_checks_its_arguments(thesis):
    """Wrong states, too few output rows or a ``w``/``v`` of the wrong dimension are
    refused, not read or written out of bounds."""
    compiled = cd.build(thesis)
    states = pcg64_state_words(0, range(4))
    out = _Draws(4, 50, thesis.n, thesis.p)
    with pytest.raises(ValueError, match="uint64"):
        compiled.fill(states.astype(np.int64), 0, 4, 50, out)
    with pytest.raises(ValueError, match="outside"):
        compiled.fill(states, 2, 4, 50, out)
    with pytest.raises(ValueError, match="C-contiguous"):
        compiled.fill(states, 0, 4, 40, out)
    for name, wrong in (("w", _Draws(4, 50, thesis.n + 1, thesis.p)),
                        ("v", _Draws(4, 50, thesis.n, thesis.p + 1))):  # fmt: skip
        with pytest.raises(ValueError, match=f"out.{name} must be"):
            compiled.fill(states, 0, 4, 50, wrong)


def test_constants_that_drift_from_the_python_paths_keep_the_python_draws(thesis, monkeypatch):
    """The kernel's copies of Bounded's chunk sizes and PCG64's multiplier are compared with
    the Python paths' at build: a change on one side only keeps the Python draws."""
    from lossympc.network import channels
    from lossympc.sim import streams

    assert cd.build(thesis) is not None
    monkeypatch.setattr(channels, "_MAX_CHUNK", channels._MAX_CHUNK * 2)
    assert cd.build(thesis) is None
    monkeypatch.undo()
    monkeypatch.setattr(streams, "_PCG_MULT", streams._PCG_MULT + 2)
    assert cd.build(thesis) is None
