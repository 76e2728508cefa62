"""Risk of probabilistic channels: exact DP against enumeration and simulation."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.errors import ScenarioError
from lossympc.network.channels import (
    Bernoulli,
    Bounded,
    ChannelError,
    DoS,
    GilbertElliott,
    Perfect,
    respects_bounds,
)
from lossympc.network.risk import (
    is_probabilistic,
    respects_bounds_rows,
    smallest_design_bounds,
    violation_probability,
)
from lossympc.network.spec import ChannelSpec


def _sequence_probability(channel, bits) -> float:
    """Probability of one reception pattern under a Bernoulli or Gilbert-Elliott channel."""
    prob = 1.0
    for k, b in enumerate(bits):
        if isinstance(channel, Bernoulli):
            p_recv = 1.0 - channel.p
        elif k == 0:
            p_recv = 1.0
        else:
            p_recv = channel.q if bits[k - 1] else 1.0 - channel.p
        prob *= p_recv if b else 1.0 - p_recv
    return prob


@pytest.mark.parametrize(
    "channel", [Bernoulli(0.3), Bernoulli(0.0), GilbertElliott(0.5, 0.7), GilbertElliott(0.0, 0.2)]
)
def test_dp_equals_enumeration(channel):
    for h in (1, 2, 4, 8):
        patterns = [np.array(b, dtype=bool) for b in itertools.product([1, 0], repeat=h)]
        weights = [_sequence_probability(channel, b) for b in patterns]
        for tau, T in [(1, 0), (1, 1), (2, 1), (1, 3), (3, 2), (2, 0), (4, 4)]:
            exact = sum(w for b, w in zip(patterns, weights, strict=True)
                        if not respects_bounds(b, tau, T))  # fmt: skip
            assert violation_probability(channel, h, tau, T) == pytest.approx(exact, abs=1e-13)


@pytest.mark.parametrize(
    ("channel", "horizon", "bounds"),
    [
        (Bernoulli(0.3), 40, [(1, 3), (2, 3), (1, 5)]),
        (GilbertElliott(0.5, 0.7), 50, [(1, 5), (2, 4), (1, 8)]),
        (Bounded(2, 3, 0.5), 30, [(2, 3), (1, 2), (3, 3)]),
    ],
)
def test_dp_matches_simulation(channel, horizon, bounds):
    rng = np.random.default_rng(11)
    n = 20_000
    samples = np.array([channel.sample(horizon, rng) for _ in range(n)])
    for tau, T in bounds:
        p = violation_probability(channel, horizon, tau, T)
        emp = 1.0 - respects_bounds_rows(samples, tau, T).mean()
        sigma = np.sqrt(max(p * (1 - p), 1e-12) / n)
        assert abs(emp - p) <= 4.5 * sigma + 1e-9, (tau, T, p, emp)
    tau, T = channel.design_bounds if channel.design_bounds else (1, horizon)
    if isinstance(channel, Bounded):
        assert violation_probability(channel, horizon, tau, T) == 0.0


def test_deterministic_and_perfect_channels():
    assert violation_probability(Perfect(), 50, 3, 0) == 0.0
    dos = DoS(start=10, duration=4)
    assert violation_probability(dos, 30, 1, 4) == 0.0
    assert violation_probability(dos, 30, 1, 3) == 1.0
    assert smallest_design_bounds(dos, 30, 1e-3) == (10, 4, 0.0)
    assert violation_probability({"model": "bernoulli", "p": 0.2, "tau": 1, "T": 3}, 10, 1, 3) \
        == violation_probability(Bernoulli(0.2), 10, 1, 3)  # fmt: skip


@pytest.mark.parametrize(
    ("channel", "horizon", "level"),
    [(GilbertElliott(0.5, 0.7), 50, 1e-3), (Bernoulli(0.2), 200, 1e-6), (Bernoulli(0.02), 50, 0.5)],
)
def test_smallest_design_bounds_is_minimal(channel, horizon, level):
    tau, T, prob = smallest_design_bounds(channel, horizon, level)
    assert prob < level
    assert prob == violation_probability(channel, horizon, tau, T)
    if T > 0:  # one dropout fewer is too risky, even with tau = 1
        assert violation_probability(channel, horizon, 1, T - 1) >= level
    if tau < horizon:  # a larger tau is too risky at this T
        assert violation_probability(channel, horizon, tau + 1, T) >= level


def test_smallest_design_bounds_ge_example():
    tau, T, prob = smallest_design_bounds({"model": "gilbert-elliott", "p": 0.5, "q": 0.7}, 50,
                                          1e-3)  # fmt: skip
    assert (tau, T) == (1, 13) and 5e-4 < prob < 1e-3


def test_respects_bounds_rows_equals_scalar():
    rng = np.random.default_rng(3)
    for _ in range(200):
        steps = int(rng.integers(0, 16))
        r = rng.random((6, steps)) < rng.random()
        for tau in (1, 2, 3, 6):
            for T in (0, 1, 2, 5):
                expect = [respects_bounds(row, tau, T) for row in r]
                assert respects_bounds_rows(r, tau, T).tolist() == expect


def test_bad_arguments():
    with pytest.raises(ChannelError, match="level"):
        smallest_design_bounds(Bernoulli(0.2), 10, 0.0)
    with pytest.raises(ChannelError, match="horizon"):
        smallest_design_bounds(Bernoulli(0.2), 0, 0.1)
    with pytest.raises(ChannelError, match="tau"):
        violation_probability(Bernoulli(0.2), 10, 0, 1)
    with pytest.raises(ChannelError, match="2-D"):
        respects_bounds_rows(np.ones(3, bool), 1, 1)


def test_design_bounds_in_probabilistic_tables_do_not_change_the_risk():
    table = {"model": "bernoulli", "p": 0.2, "tau": 1, "T": 3}
    assert violation_probability(table, 30, 2, 2) == violation_probability(Bernoulli(0.2), 30, 2, 2)
    assert is_probabilistic(table) and is_probabilistic(GilbertElliott(0.1, 0.2))
    assert not is_probabilistic({"model": "bounded", "tau": 2, "T": 3})
    with pytest.raises(ScenarioError, match="network.sensor.T: missing; design bounds need both"):
        ChannelSpec.parse({"model": "ge", "p": 0.2, "q": 0.5, "tau": 3}, "network.sensor")
    with pytest.raises(ScenarioError, match="network.actuator.T") as info:
        ChannelSpec.parse({"model": "bernoulli", "p": 0.2, "tau": 1, "T": -1}, "network.actuator")
    assert info.value.key == "network.actuator.T"


def test_risk_cli(capsys):
    code = main(["risk", "--channel", '{model="gilbert-elliott", p=0.5, q=0.7}', "--horizon",
                 "50", "--level", "1e-3"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.startswith("tau = 1, T = 13: probability 0.000841") and "T = 12" in out
    code = main(["risk", "--channel", "{model=", "--horizon", "50"])
    _, err = capsys.readouterr()
    assert code == 2 and err.startswith("lossympc: error: --channel") and len(err.splitlines()) == 1
    code = main(["risk", "--channel", '{model="bernoulli", p=0.2}', "--horizon", "5",
                 "--level", "1.5"])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2 and "level" in err and len(err.splitlines()) == 1


def test_bounded_channel_longer_than_the_horizon_is_cheap_and_exact():
    huge = Bounded(2, 10**9, 0.5)
    capped = Bounded(2, 20, 0.5)
    for tau, T in [(1, 3), (2, 5), (3, 19)]:
        assert violation_probability(huge, 20, tau, T) == violation_probability(capped, 20, tau, T)


def test_risk_cli_given_design_bounds(capsys):
    code = main(["risk", "--channel", '{model="bernoulli", p=0.2, tau=1, T=3}', "--horizon",
                 "50"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    assert out.startswith("given tau = 1, T = 3: probability 0.0590027")
    code = main(["risk", "--channel", '{model="bernoulli", p=0.2, T=3}', "--horizon", "50"])
    _, err = capsys.readouterr()
    assert code == 2 and "need both tau and T (got only T)" in err and len(err.splitlines()) == 1
