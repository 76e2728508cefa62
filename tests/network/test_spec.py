"""The typed channel specification: parse/to_table round trip, refusals, design bounds."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lossympc.errors import ScenarioError
from lossympc.network import (
    CHANNEL_MODELS,
    Bernoulli,
    Bounded,
    ChannelSpec,
    ChannelSpecError,
    DoS,
    GilbertElliott,
    Perfect,
    Trace,
    channel_design_bounds,
    channel_from_spec,
    respects_bounds,
)

# --------------------------------------------------------------------------- valid tables

probs = st.floats(0.0, 1.0, allow_nan=False)
taus = st.integers(1, 50)
Ts = st.integers(0, 50)


@st.composite
def bounds(draw):
    """Either no design bounds or both."""
    if draw(st.booleans()):
        return {"tau": draw(taus), "T": draw(Ts)}
    return {}


@st.composite
def tables(draw):
    model = draw(st.sampled_from(list(CHANNEL_MODELS)))
    if model == "none":
        return {"model": draw(st.sampled_from(["none", "perfect", "None"]))}
    if model == "bounded":
        t = {"model": "bounded", "tau": draw(taus), "T": draw(Ts)}
        if draw(st.booleans()):
            t["p"] = draw(probs)
        return t
    if model == "bernoulli":
        return {"model": "bernoulli", "p": draw(probs), **draw(bounds())}
    if model == "gilbert-elliott":
        name = draw(st.sampled_from(["gilbert-elliott", "ge", "Gilbert_Elliott", "gilbert"]))
        return {"model": name, "p": draw(probs), "q": draw(probs), **draw(bounds())}
    if model == "dos":
        t = {"model": "dos", "start": draw(st.integers(0, 30)),
             "duration": draw(st.integers(0, 10))}  # fmt: skip
        if draw(st.booleans()):
            t["period"] = draw(st.integers(0, 40))
        return t
    values = draw(st.lists(st.sampled_from([0, 1, True, False]), min_size=1, max_size=20))
    return {"model": "trace", "values": values}


@settings(max_examples=300, deadline=None)
@given(tables())
def test_parse_to_table_round_trip(table):
    spec = ChannelSpec.parse(table, "network.sensor")
    again = ChannelSpec.parse(spec.to_table(), "network.sensor")
    assert again == spec and hash(again) == hash(spec)
    assert again.to_table() == spec.to_table()
    assert dict(spec) == spec.to_table() and spec == spec.to_table()
    assert pickle.loads(pickle.dumps(spec)) == spec
    # the model name is canonical, the parameters are those given (aliases mapped)
    assert spec.model in CHANNEL_MODELS
    given_keys = set(table) - {"model"}
    assert set(spec.to_table()) - {"model"} == given_keys
    # the runtime channel is what the spec describes, and rebuilds the same spec
    ch = spec.channel()
    assert ChannelSpec.coerce(ch).channel() == ch
    assert channel_from_spec(table) == ch


@settings(max_examples=200, deadline=None)
@given(tables(), st.integers(0, 10**6))
def test_design_bounds_are_explicit_or_guaranteed(table, seed):
    """Explicit bounds are taken as given; bounds the model guarantees hold on its samples."""
    spec = ChannelSpec.parse(table)
    b = spec.design_bounds
    if "tau" in table:
        assert b == (table["tau"], table["T"])
        if spec.is_probabilistic:
            return  # assumed by the design, not guaranteed
    if b is None:
        assert spec.is_probabilistic or spec.model in ("dos", "trace")
        return
    received = spec.channel().sample(200, np.random.default_rng(seed))
    assert respects_bounds(received, *b)


# --------------------------------------------------------------------------- design bounds


@pytest.mark.parametrize(
    ("spec", "expected"),
    [
        (ChannelSpec.none(), (1, 0)),
        (ChannelSpec.bounded(2, 3), (2, 3)),
        (ChannelSpec.bounded(1, 0, p=0.5), (1, 0)),
        (ChannelSpec.bernoulli(0.2), None),
        (ChannelSpec.bernoulli(0.0), (1, 0)),  # never drops
        (ChannelSpec.bernoulli(0.2, tau=2, T=3), (2, 3)),
        (ChannelSpec.gilbert_elliott(0.5, 0.7), None),
        (ChannelSpec.gilbert_elliott(0.0, 0.7), (1, 1)),  # a dropout never continues
        (ChannelSpec.gilbert_elliott(0.5, 0.7, tau=1, T=4), (1, 4)),
        (ChannelSpec.dos(5, 2, 10), (5, 2)),  # 5 steps before the first window, 8 between
        (ChannelSpec.dos(3, 2, 4), (2, 2)),
        (ChannelSpec.dos(0, 3), (1, 3)),
        (ChannelSpec.dos(0, 3, 2), None),  # windows overlap: everything is lost
        (ChannelSpec.trace([1, 1, 0, 1, 1, 1, 0, 0]), (2, 2)),
        (ChannelSpec.trace([0, 0]), None),
    ],
)
def test_design_bounds_per_model(spec, expected):
    assert spec.design_bounds == expected
    if expected is None:
        with pytest.raises(ChannelSpecError, match="network.sensor: model .* guarantees no"):
            spec.require_design_bounds("network.sensor")
    else:
        assert channel_design_bounds(spec.to_table(), "network.sensor") == expected


def test_bernoulli_with_bounds_is_the_bernoulli_channel():
    spec = ChannelSpec.parse({"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3})
    assert spec.channel() == Bernoulli(0.2) and spec.is_probabilistic
    assert spec == ChannelSpec.bernoulli(0.2, tau=2, T=3)
    assert spec != ChannelSpec.bernoulli(0.2)
    assert spec.with_design_bounds(1, 4).design_bounds == (1, 4)
    assert spec.to_table() == {"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}


def test_constructors_match_channel_models(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("1 1 0\n1\n")
    assert ChannelSpec.none().channel() == Perfect()
    assert ChannelSpec.bounded(2, 3).channel() == Bounded(2, 3)
    assert ChannelSpec.bounded(2, 3, 0.3).channel() == Bounded(2, 3, 0.3)
    assert ChannelSpec.gilbert_elliott(0.1, 0.9).channel() == GilbertElliott(0.1, 0.9)
    assert ChannelSpec.dos(1, 2, 5).channel() == DoS(1, 2, 5)
    assert ChannelSpec.trace([1, 0]).channel() == Trace([1, 0])
    spec = ChannelSpec.trace(file="t.txt", base_dir=tmp_path)
    assert spec.channel().values == (1, 1, 0, 1)
    assert spec["file"] == str(path)  # resolved: the table works from any folder
    assert ChannelSpec.parse(spec.to_table()) == spec
    assert ChannelSpec("ge", {"p": 0.1, "q": 0.2}) == ChannelSpec.gilbert_elliott(0.1, 0.2)
    assert ChannelSpec.coerce(None) == ChannelSpec.none()
    assert ChannelSpec.coerce(Bernoulli(0.3)) == ChannelSpec.bernoulli(0.3)
    assert channel_design_bounds((2, 3)) == (2, 3)
    assert channel_design_bounds(None) == (1, 0)


# --------------------------------------------------------------------------- refusals

# (table, key the message and ``err.key`` must name, text the message must contain)
INVALID = [
    (3, "ch", "expected a channel table"),
    ({}, "ch.model", "missing"),
    ({"tau": 2, "T": 3}, "ch.model", "missing"),
    ({"model": 3}, "ch.model", "expected a string"),
    ({"model": "wifi"}, "ch.model", "unknown value 'wifi'"),
    ({"model": "bernouli", "p": 0.1}, "ch.model", "did you mean 'bernoulli'?"),
    ({"model": "none", "T": 3}, "ch.T", "belongs to model 'bounded'"),
    ({"model": "bounded", "tau": 2, "T": 3, "q": 0.1}, "ch.q", "belongs to model 'gilbert"),
    ({"model": "bounded", "tua": 2, "T": 3}, "ch.tua", "did you mean 'ch.tau'?"),
    ({"model": "bounded", "tau": 2, "T": 3, "zzz": 1}, "ch.zzz", "valid keys for model"),
    ({"model": "bounded", "T": 3}, "ch.tau", "missing"),
    ({"model": "bounded", "tau": 2}, "ch.T", "missing"),
    ({"model": "bounded", "tau": 0, "T": 3}, "ch.tau", ">= 1"),
    ({"model": "bounded", "tau": 2, "T": -1}, "ch.T", ">= 0"),
    ({"model": "bounded", "tau": 2.0, "T": 3}, "ch.tau", "without a decimal point"),
    ({"model": "bounded", "tau": True, "T": 3}, "ch.tau", "boolean"),
    ({"model": "bounded", "tau": 2, "T": 3, "p": 1.5}, "ch.p", "[0, 1]"),
    ({"model": "bernoulli"}, "ch.p", "missing"),
    ({"model": "bernoulli", "p": float("nan")}, "ch.p", "finite"),
    ({"model": "bernoulli", "p": "0.2"}, "ch.p", "expected a number"),
    ({"model": "bernoulli", "p": 0.2, "T": 3}, "ch.tau", "need both tau and T (got only T)"),
    ({"model": "bernoulli", "p": 0.2, "tau": 1}, "ch.T", "need both tau and T (got only tau)"),
    ({"model": "bernoulli", "p": 0.2, "tau": 0, "T": 3}, "ch.tau", ">= 1"),
    ({"model": "ge", "p": 0.2}, "ch.q", "missing"),
    ({"model": "gilbert-elliott", "p": 0.2, "q": -0.1}, "ch.q", "[0, 1]"),
    ({"model": "dos", "duration": 5}, "ch.start", "missing"),
    ({"model": "dos", "start": -1, "duration": 5}, "ch.start", ">= 0"),
    ({"model": "dos", "start": 1, "duration": 5, "period": -2}, "ch.period", ">= 0"),
    ({"model": "trace"}, "ch", "exactly one of 'file' or 'values'"),
    ({"model": "trace", "values": [1], "file": "x"}, "ch", "exactly one"),
    ({"model": "trace", "values": []}, "ch.values", "non-empty"),
    ({"model": "trace", "values": [1, 2]}, "ch.values[1]", "0 or 1"),
    ({"model": "trace", "file": "/no/such/trace.csv"}, "ch.file", "cannot be read"),
    ({"model": "trace", "file": 3}, "ch.file", "path string"),
]


@pytest.mark.parametrize(("table", "key", "text"), INVALID, ids=[str(i[0]) for i in INVALID])
def test_invalid_tables_are_refused_naming_the_key(table, key, text):
    with pytest.raises(ChannelSpecError) as info:
        ChannelSpec.parse(table, "ch")
    err = info.value
    msg = str(err)
    assert isinstance(err, ScenarioError) and isinstance(err, ValueError)
    assert err.key == key, msg
    assert msg.startswith(f"{key}:") or msg.startswith(f"unknown key '{key}'"), msg
    assert text in msg, msg
    assert "\n" not in msg


def test_direct_construction_validates():
    with pytest.raises(ChannelSpecError, match="channel.p: is a probability"):
        ChannelSpec.bernoulli(1.5)
    with pytest.raises(ChannelSpecError, match="channel.T: missing; design bounds need both"):
        ChannelSpec.bernoulli(0.2, tau=2)
    with pytest.raises(ChannelSpecError, match="channel.model: unknown value 'wifi'"):
        ChannelSpec("wifi")


def test_trace_file_with_a_bad_token_names_the_key(tmp_path):
    (tmp_path / "bad.csv").write_text("1, 0, 2\n")
    with pytest.raises(ChannelSpecError, match=r"network.sensor.file: trace file .*'2'") as info:
        ChannelSpec.parse({"model": "trace", "file": "bad.csv"}, "network.sensor", tmp_path)
    assert info.value.key == "network.sensor.file"


def test_one_key_table_every_model_has_a_channel():
    """Every model of the key table builds a channel and documents each key."""
    examples = {
        "none": {}, "bounded": {"tau": 1, "T": 1}, "bernoulli": {"p": 0.5},
        "gilbert-elliott": {"p": 0.5, "q": 0.5}, "dos": {"start": 0, "duration": 1},
        "trace": {"values": [1, 0]},
    }  # fmt: skip
    assert set(examples) == set(CHANNEL_MODELS)
    for name, model in CHANNEL_MODELS.items():
        spec = ChannelSpec.parse({"model": name, **examples[name]})
        assert spec.channel().sample(3, np.random.default_rng(0)).shape == (3,)
        for key in model.keys:
            assert key.meaning and key.example.startswith(f"{key.name} = "), (name, key.name)
