"""Tests of the packet-reception models (thesis Assumption 1, Remark 1 (2.3))."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lossympc.network import (
    BOUNDED_DEFAULT_P,
    Bernoulli,
    Bounded,
    Channel,
    ChannelError,
    ChannelSpecError,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
    TraceFileError,
    channel_from_spec,
    drop_rate,
    respects_bounds,
    run_lengths,
)


def _naive_runs(seq):
    runs = []
    for v in seq:
        if runs and runs[-1][0] == v:
            runs[-1][1] += 1
        else:
            runs.append([v, 1])
    return runs


def _naive_respects(seq, tau, T):
    runs = _naive_runs(seq)
    for i, (v, n) in enumerate(runs):
        if not v and n > T:
            return False
        if v and i < len(runs) - 1 and n < tau:
            return False
    return True


ALL_MODELS = [
    Bounded(2, 3),
    Bounded(1, 1, 0.3),
    Bernoulli(0.3),
    GilbertElliott(0.5, 0.7),
    DoS(3, 2, 7),
    Trace([1, 1, 0, 1, 0, 0]),
    Perfect(),
]


# ----------------------------------------------------------------------------- Bounded


@settings(max_examples=150, deadline=None)
@given(
    tau=st.integers(1, 6),
    T=st.integers(0, 6),
    p=st.floats(0.0, 1.0),
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(0, 400),
)
def test_bounded_respects_assumption_1(tau, T, p, seed, steps):
    r = Bounded(tau, T, p).sample(steps, np.random.default_rng(seed))
    assert r.dtype == bool and r.shape == (steps,)
    assert respects_bounds(r, tau, T)
    # checked again without respects_bounds
    runs = _naive_runs(r.tolist())
    assert all(n <= T for v, n in runs if not v)
    assert all(n >= tau for v, n in runs[:-1] if v)
    if steps:
        assert r[0], "Bounded starts with a received run"
        assert r[: min(tau, steps)].all()


def test_bounded_default_p_gives_about_40_percent():
    ch = Bounded(2, 3)
    assert ch.p == BOUNDED_DEFAULT_P == 0.556
    assert ch.expected_drop_rate() == pytest.approx(0.40, abs=1e-3)
    r = ch.sample(200_000, np.random.default_rng(2024))
    assert drop_rate(r) == pytest.approx(ch.expected_drop_rate(), abs=0.006)
    assert drop_rate(r) == pytest.approx(0.40, abs=0.007)


@pytest.mark.parametrize("tau,T,p", [(1, 1, 0.5), (3, 2, 0.2), (2, 5, 0.8), (4, 3, 0.95)])
def test_bounded_expected_drop_rate_matches_sampling(tau, T, p):
    ch = Bounded(tau, T, p)
    r = ch.sample(100_000, np.random.default_rng(7))
    assert drop_rate(r) == pytest.approx(ch.expected_drop_rate(), abs=0.01)


def test_bounded_extreme_probabilities():
    rng = np.random.default_rng(0)
    assert Bounded(2, 3, 0.0).sample(50, rng).all()
    assert Bounded(2, 0, 0.9).sample(50, rng).all()
    r = Bounded(2, 3, 1.0).sample(12, rng)
    assert r.tolist() == [1, 1, 0, 0, 0, 1, 1, 0, 0, 0, 1, 1]
    assert Bounded(2, 3, 1.0).expected_drop_rate() == pytest.approx(3 / 5)
    assert Bounded(2, 0).expected_drop_rate() == 0.0


def test_bounded_run_length_laws():
    # received runs: tau + Geometric failures (mean (1-p)/p); dropouts: min(Geom, T)
    tau, T, p = 2, 3, 0.5
    rec, drp = run_lengths(Bounded(tau, T, p).sample(200_000, np.random.default_rng(3)))
    assert rec[:-1].mean() == pytest.approx(tau + (1 - p) / p, abs=0.03)
    freq = np.bincount(drp[:-1], minlength=T + 1)[1:] / (drp.size - 1)
    np.testing.assert_allclose(freq, [1 - p, p * (1 - p), p**2], atol=0.01)


# ----------------------------------------------------------------------------- utilities


def test_thesis_remark_2_examples():
    # sigma = 1 (measured) -> True, sigma = 2 (lost) -> False
    good = np.array([1, 1, 2, 2, 2, 1, 1]) == 1
    bad = np.array([1, 1, 2, 2, 2, 2]) == 1
    assert respects_bounds(good, 2, 3)
    assert not respects_bounds(bad, 2, 3)


@pytest.mark.parametrize(
    "seq,tau,T,expected",
    [
        ([], 2, 3, True),
        ([1], 2, 0, True),  # final received run may still continue
        ([1, 0], 2, 3, False),  # initial received run shorter than tau, then a drop
        ([0, 0, 1, 1], 2, 3, True),  # leading dropout run of at most T is allowed
        ([0, 0, 0, 0, 1, 1], 2, 3, False),
        ([1, 1, 0, 0, 0, 0], 2, 3, False),  # final dropout run longer than T
        ([1, 1, 0, 0, 0], 2, 3, True),
        ([1, 1, 0, 1, 0], 2, 3, False),
        ([1, 1, 0, 1], 2, 3, True),
        ([0], 1, 0, False),  # T = 0 allows no dropout at all
    ],
)
def test_respects_bounds_cases(seq, tau, T, expected):
    assert respects_bounds(np.array(seq, dtype=int), tau, T) is expected


@settings(max_examples=200, deadline=None)
@given(
    seq=st.lists(st.booleans(), max_size=40),
    tau=st.integers(1, 4),
    T=st.integers(0, 4),
)
def test_respects_bounds_and_run_lengths_match_naive(seq, tau, T):
    assert respects_bounds(np.array(seq, dtype=bool), tau, T) == _naive_respects(seq, tau, T)
    rec, drp = run_lengths(np.array(seq, dtype=bool))
    runs = _naive_runs(seq)
    assert rec.tolist() == [n for v, n in runs if v]
    assert drp.tolist() == [n for v, n in runs if not v]


def test_run_lengths_and_drop_rate_by_hand():
    rec, drp = run_lengths([1, 1, 0, 0, 0, 1, 0])
    assert rec.tolist() == [2, 1] and drp.tolist() == [3, 1]
    assert drop_rate([1, 1, 0, 0, 0, 1, 0]) == pytest.approx(4 / 7)
    with pytest.raises(ChannelError, match="received is empty"):
        drop_rate([])
    with pytest.raises(ChannelError, match="entry 1 is 2"):
        run_lengths([1, 2])
    with pytest.raises(ChannelError, match="tau"):
        respects_bounds([1, 0], 0, 3)


# ----------------------------------------------------------------------------- Gilbert-Elliott


@pytest.mark.parametrize("p,q", [(0.5, 0.7), (0.8, 0.3), (0.2, 0.9)])
def test_gilbert_elliott_gap_distribution_matches_2_3(p, q):
    ch = GilbertElliott(p, q)
    r = ch.sample(300_000, np.random.default_rng(11))
    assert r[0]
    gaps = np.diff(np.flatnonzero(r))
    n = gaps.size
    for j in range(1, 9):
        prob = ch.gap_probability(j)
        expected = q if j == 1 else (1 - q) * (1 - p) * p ** (j - 2)
        assert prob == pytest.approx(expected)
        sigma = math.sqrt(prob * (1 - prob) / n)
        assert abs(np.mean(gaps == j) - prob) < 5 * sigma + 1e-12, j
    assert drop_rate(r) == pytest.approx(ch.expected_drop_rate(), abs=0.01)


def test_gilbert_elliott_gap_probabilities_sum_to_one():
    ch = GilbertElliott(0.6, 0.4)
    assert sum(ch.gap_probability(j) for j in range(1, 200)) == pytest.approx(1.0)


def test_gilbert_elliott_edge_cases():
    rng = np.random.default_rng(5)
    assert GilbertElliott(0.9, 1.0).sample(100, rng).all()
    r = GilbertElliott(1.0, 0.5).sample(200, rng)  # dropout state is absorbing
    first_drop = int(np.flatnonzero(~r)[0])
    assert not r[first_drop:].any()
    assert GilbertElliott(0.0, 0.0).sample(6, rng).tolist() == [1, 0, 1, 0, 1, 0]
    assert GilbertElliott(0.5, 0.7).design_bounds is None
    assert GilbertElliott(0.0, 0.7).design_bounds == (1, 1)
    assert GilbertElliott(0.5, 1.0).design_bounds == (1, 0)


# ----------------------------------------------------------------------------- others


def test_bernoulli():
    rng = np.random.default_rng(1)
    r = Bernoulli(0.3).sample(100_000, rng)
    assert drop_rate(r) == pytest.approx(0.3, abs=0.01)
    assert Bernoulli(0.0).sample(100, rng).all()
    assert not Bernoulli(1.0).sample(100, rng).any()
    assert Bernoulli(0.3).design_bounds is None
    assert Bernoulli(0.0).design_bounds == (1, 0)


def test_dos_windows():
    rng = np.random.default_rng(0)
    r = DoS(start=2, duration=3, period=7).sample(17, rng)
    lost = np.flatnonzero(~r).tolist()
    assert lost == [2, 3, 4, 9, 10, 11, 16]
    single = DoS(2, 3).sample(17, rng)
    assert np.flatnonzero(~single).tolist() == [2, 3, 4]
    assert DoS(2, 3, 0) == DoS(2, 3, None)
    assert DoS(2, 3, 7).design_bounds == (2, 3)
    assert DoS(5, 3, 7).design_bounds == (4, 3)
    assert DoS(0, 3).design_bounds == (1, 3)
    assert DoS(0, 0, 5).design_bounds == (1, 0)
    assert DoS(1, 3, 3).design_bounds is None
    assert not DoS(1, 3, 3).sample(20, rng)[1:].any()
    assert DoS(2, 3, 7).expected_drop_rate() == pytest.approx(3 / 7)


@pytest.mark.parametrize(
    "model", [m for m in ALL_MODELS if m.design_bounds is not None], ids=lambda m: type(m).__name__
)
def test_design_bounds_hold_for_samples(model):
    bounds = model.design_bounds
    for seed in range(20):
        assert respects_bounds(model.sample(300, np.random.default_rng(seed)), *bounds)


def test_trace_repeats_and_bounds():
    tr = Trace([0, 1, 1, 0])
    assert tr.sample(10, np.random.default_rng(0)).tolist() == [0, 1, 1, 0, 0, 1, 1, 0, 0, 1]
    assert tr.design_bounds == (2, 2)  # the wrap-around joins the two dropouts
    assert Trace([1, 1]).design_bounds == (1, 0)
    assert Trace([0, 0]).design_bounds is None
    assert Trace((True, False)).values == (1, 0)
    assert tr.expected_drop_rate() == 0.5
    with pytest.raises(ChannelSpecError, match=r"values\[2\] is 2"):
        Trace([1, 0, 2])
    with pytest.raises(ChannelSpecError, match="empty"):
        Trace([])


def test_trace_from_file(tmp_path):
    f = tmp_path / "trace.txt"
    f.write_text("# recorded\n1, 1 0\n0\t1,1\n\n0 # last\n")
    tr = Trace.from_file(f)
    assert tr.values == (1, 1, 0, 0, 1, 1, 0)
    assert tr.to_spec() == {"model": "trace", "file": str(f)}


def test_trace_file_errors(tmp_path):
    f = tmp_path / "bad.csv"
    f.write_text("1,0,1\n1, 0.5 ,0\n")
    with pytest.raises(TraceFileError) as info:
        Trace.from_file(f)
    msg = str(info.value)
    assert "bad.csv" in msg and "'0.5'" in msg
    assert "entry 5" in msg and "line 2" in msg and "column 4" in msg
    with pytest.raises(TraceFileError, match="cannot be read"):
        Trace.from_file(tmp_path / "missing.txt")
    (tmp_path / "empty.txt").write_text("# nothing\n")
    with pytest.raises(TraceFileError, match="no 0/1 values"):
        Trace.from_file(tmp_path / "empty.txt")
    (tmp_path / "two.txt").write_text("1 2\n")
    with pytest.raises(TraceFileError, match="'2'"):
        Trace.from_file(tmp_path / "two.txt")


# ----------------------------------------------------------------------------- determinism


@pytest.mark.parametrize("model", ALL_MODELS, ids=lambda m: type(m).__name__)
def test_determinism_shape_and_prefix(model):
    assert isinstance(model, Channel)
    a = model.sample(1000, np.random.default_rng(42))
    b = model.sample(1000, np.random.default_rng(42))
    assert a.dtype == bool and a.shape == (1000,)
    np.testing.assert_array_equal(a, b)
    prefix = model.sample(137, np.random.default_rng(42))
    np.testing.assert_array_equal(prefix, a[:137])
    assert model.sample(0, np.random.default_rng(42)).shape == (0,)
    assert channel_from_spec(model.to_spec()) == model


@pytest.mark.parametrize("model", [Bounded(2, 3), Bernoulli(0.3), GilbertElliott(0.5, 0.7)])
def test_different_seeds_differ(model):
    a = model.sample(500, np.random.default_rng(1))
    b = model.sample(500, np.random.default_rng(2))
    assert not np.array_equal(a, b)


def test_sample_argument_errors():
    with pytest.raises(ChannelError, match="steps"):
        Bounded(2, 3).sample(-1, np.random.default_rng(0))
    with pytest.raises(ChannelError, match="numpy.random.Generator"):
        Bernoulli(0.3).sample(10, 0)


# ----------------------------------------------------------------------------- specs


def test_channel_from_spec_examples(tmp_path):
    (tmp_path / "t.txt").write_text("1 0 1")
    assert channel_from_spec({"model": "bounded", "tau": 2, "T": 3, "p": 0.5}) == Bounded(2, 3, 0.5)
    assert channel_from_spec({"model": "bounded", "tau": 2, "T": 3}).p == BOUNDED_DEFAULT_P
    assert channel_from_spec({"model": "bernoulli", "p": 0.3}) == Bernoulli(0.3)
    ge = {"model": "gilbert-elliott", "p": 0.5, "q": 0.7}
    assert channel_from_spec(ge) == GilbertElliott(0.5, 0.7)
    dos = {"model": "dos", "start": 10, "duration": 5, "period": 20}
    assert channel_from_spec(dos) == DoS(10, 5, 20)
    assert channel_from_spec({"model": "trace", "values": [1, 0, 1]}) == Trace([1, 0, 1])
    assert channel_from_spec({"model": "trace", "file": str(tmp_path / "t.txt")}).values == (
        1,
        0,
        1,
    )
    rel = channel_from_spec({"model": "trace", "file": "t.txt"}, base_dir=tmp_path)
    assert rel.values == (1, 0, 1)
    assert channel_from_spec({"model": "none"}) == Perfect()
    assert channel_from_spec({"model": "Gilbert_Elliott", "p": 0.1, "q": 0.2}).q == 0.2


@pytest.mark.parametrize(
    "spec,match",
    [
        ({"model": "wifi"}, "channel.model: unknown value 'wifi'; valid values: 'none', 'bounded'"),
        ({"tau": 2}, "channel.model: missing; add model = one of 'none'"),
        ({"model": "bounded", "tau": 2, "T": 3, "pp": 0.5}, "did you mean 'channel.p'"),
        ({"model": "bounded", "tau": 2, "T": 3, "zz": 0.5}, "valid keys for model 'bounded' are"),
        ({"model": "none", "p": 0.1}, "channel.p: is not a key of model 'none'"),
        ({"model": "bounded", "tau": 0, "T": 3}, "channel.tau: must be >= 1, got 0"),
        ({"model": "bounded", "tau": 2, "T": -1}, "channel.T: must be >= 0, got -1"),
        ({"model": "bounded", "tau": 2.5, "T": 3}, "channel.tau: expected an integer"),
        ({"model": "bounded", "tau": 2}, "channel.T: missing"),
        ({"model": "bounded", "tau": 2, "T": 3, "p": 1.5}, r"channel.p: .*must lie in \[0, 1\]"),
        ({"model": "bernoulli", "p": float("nan")}, "channel.p: is nan"),
        ({"model": "bernoulli", "p": "0.3"}, "channel.p: expected a number"),
        ({"model": "gilbert-elliott", "p": 0.5, "q": -0.1}, "channel.q: is a probability"),
        ({"model": "dos", "start": -1, "duration": 5}, "channel.start: must be >= 0"),
        ({"model": "trace"}, "exactly one of 'file' or 'values'"),
        ({"model": "trace", "values": [1, 3]}, r"channel.values\[1\]: expected 0 or 1"),
        ({"model": "trace", "file": "/nonexistent/trace.txt"}, "cannot be read"),
    ],
)
def test_channel_from_spec_errors(spec, match):
    with pytest.raises(ChannelSpecError, match=match) as info:
        channel_from_spec(spec)
    assert isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)


def test_channel_from_spec_rejects_non_table():
    with pytest.raises(ChannelSpecError, match="expected a channel table"):
        channel_from_spec([("model", "none")])
