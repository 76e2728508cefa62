"""Scenario schema, loading, overrides and the built-in scenarios."""

from __future__ import annotations

import copy
import math
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lossympc.errors import LossyMPCError, ScenarioError
from lossympc.scenarios import (
    SCHEMES,
    apply_overrides,
    builtin_names,
    list_scenarios,
    load_scenario,
    parse_override,
    parse_scenario,
)
from lossympc.sets.polytope import Polytope

SQRT10 = math.sqrt(10.0)
BUILTINS = ("thesis-ch2", "mayne2005-tube", "thesis-ch2-groupB")


def base() -> dict:
    text = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml").read_text()
    return tomllib.loads(text)


def tube_base() -> dict:
    d = base()
    d["scheme"] = "tube"
    del d["system"]["C"], d["sets"]["V"]
    return d


def error_of(data: dict) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, source="test.toml")
    msg = str(info.value)
    assert "\n" not in msg, msg
    assert msg.startswith("test.toml: "), msg
    return info.value


def with_overrides(*overrides: str, data: dict | None = None) -> dict:
    return apply_overrides(base() if data is None else data, list(overrides))


# --------------------------------------------------------------------------- built-ins


def test_builtin_names_and_descriptions():
    assert set(BUILTINS) <= set(builtin_names())
    rows = dict(list_scenarios())
    for name in BUILTINS:
        assert rows[name] and "\n" not in rows[name]
    assert "outer" in rows["thesis-ch2"].lower()


@pytest.mark.parametrize("name", BUILTINS)
def test_builtins_load(name):
    sc = load_scenario(name)
    assert sc.name == name and sc.source == name
    assert sc.scheme in SCHEMES
    assert sc.A.shape == (sc.n, sc.n) and sc.B.shape == (sc.n, sc.m)
    assert sc.x0.shape == (sc.n,)
    for s in (sc.W, sc.X, sc.U):
        assert isinstance(s, Polytope)
    assert sc.raw["name"] == name


def test_thesis_ch2_numbers():
    sc = load_scenario("thesis-ch2")
    assert sc.scheme == "dropout-output-feedback" and sc.output_feedback
    np.testing.assert_array_equal(sc.A, [[1.0, 0.02], [0.0, 1.0]])
    np.testing.assert_array_equal(sc.B, [[0.002], [0.196]])
    np.testing.assert_array_equal(sc.C, [[1.0, 0.0]])
    np.testing.assert_array_equal(sc.Q, np.eye(2))
    np.testing.assert_array_equal(sc.R, [[0.1]])
    assert sc.N == 10 and sc.steps == 50 and sc.K is None and sc.L is None
    np.testing.assert_array_equal(sc.x0, [2.0, 2.0])
    np.testing.assert_array_equal(sc.e0, [0.04, 0.1])
    assert sc.sensor == {"model": "bounded", "tau": 2, "T": 3}
    assert sc.actuator == {"model": "bounded", "tau": 2, "T": 3}
    lo, up = sc.X.bounding_box()
    np.testing.assert_allclose(up, [SQRT10, SQRT10], atol=1e-10)
    np.testing.assert_allclose(lo, [-SQRT10, -SQRT10], atol=1e-10)
    np.testing.assert_allclose(sc.U.bounding_box()[1], [SQRT10], atol=1e-10)
    np.testing.assert_allclose(sc.W.bounding_box()[1], [0.001, 0.001])
    np.testing.assert_allclose(sc.V.bounding_box()[1], [0.01])


def test_groupb_differs_only_in_scheme_and_sensor():
    a, b = load_scenario("thesis-ch2").raw, load_scenario("thesis-ch2-groupB").raw
    assert b["scheme"] == "output-feedback-tube"
    assert b["network"]["sensor"] == {"model": "none"}
    assert b["network"]["actuator"] == {"model": "bounded", "tau": 2, "T": 3}
    for key in ("system", "sets", "simulation"):
        assert a[key] == b[key]
    # Group B states Group A's designed gains instead of searching its own
    # (tests/scenarios/test_ch2_groupB_gains.py checks they are A's)
    assert b["design"]["gain_search"] == "none" and "K" in b["design"] and "L" in b["design"]
    drop = ("K", "L", "gain_search")
    assert {k: v for k, v in a["design"].items() if k not in drop} == {
        k: v for k, v in b["design"].items() if k not in drop
    }


def test_mayne_example():
    sc = load_scenario("mayne2005-tube")
    assert sc.scheme == "tube" and not sc.output_feedback
    assert sc.C is None and sc.V is None and sc.p is None
    assert sc.N == 9
    np.testing.assert_array_equal(sc.R, [[0.01]])
    assert sc.x0 in sc.X
    assert np.array([0.0, 2.0]) in sc.X and np.array([0.0, 2.1]) not in sc.X
    assert sc.sensor == {"model": "none"} and sc.actuator == {"model": "none"}


def test_scenario_is_immutable():
    sc = load_scenario("thesis-ch2")
    with pytest.raises(ValueError):
        sc.A[0, 0] = 3.0
    with pytest.raises(AttributeError):
        sc.N = 3  # type: ignore[misc]


# --------------------------------------------------------------------------- overrides


def test_overrides_apply():
    sc = load_scenario(
        "thesis-ch2",
        [
            "design.N=12",
            "network.sensor.T=4",
            "simulation.x0=[1.0, 1.0]",
            'scheme="output-feedback-tube"',
            "name=my-copy",
        ],
    )
    assert sc.N == 12 and sc.sensor["T"] == 4 and sc.sensor["tau"] == 2
    np.testing.assert_array_equal(sc.x0, [1.0, 1.0])
    assert sc.scheme == "output-feedback-tube" and sc.name == "my-copy"
    assert sc.raw["design"]["N"] == 12


def test_override_bare_string_and_whole_table():
    sc = load_scenario("thesis-ch2", ["scheme=tube", 'network.sensor={model="none"}'])
    assert sc.scheme == "tube" and sc.sensor == {"model": "none"}


def test_override_creates_missing_tables():
    sc = load_scenario("mayne2005-tube", ["network.actuator.model=none", "design.K=[[-1.0, -1.5]]"])
    assert sc.actuator == {"model": "none"}
    np.testing.assert_array_equal(sc.K, [[-1.0, -1.5]])


def test_overrides_do_not_touch_input():
    d = base()
    before = copy.deepcopy(d)
    apply_overrides(d, ["design.N=3"])
    assert d == before


def test_misspelt_override_suggests():
    with pytest.raises(ScenarioError, match=r"unknown key 'desing'; did you mean 'design'\?"):
        load_scenario("thesis-ch2", ["desing.N=3"])
    with pytest.raises(ScenarioError, match="network.sensor.tua.*network.sensor.tau"):
        load_scenario("thesis-ch2", ["network.sensor.tua=3"])


@pytest.mark.parametrize(
    "text",
    ["design.N", "=3", "design..N=1", "design.N=", "simulation.x0=[1.0, 1.0", "design.Q=[[1,0]"],
)
def test_malformed_override(text):
    with pytest.raises(ScenarioError, match="override") as info:
        parse_override(text)
    assert "\n" not in str(info.value)


def test_override_through_non_table():
    with pytest.raises(ScenarioError, match="'design.N' is not a table"):
        load_scenario("thesis-ch2", ["design.N.x=1"])


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=1, max_value=500), st.integers(min_value=0, max_value=20))
def test_override_integers_roundtrip(n, t):
    sc = load_scenario("thesis-ch2", [f"design.N={n}", f"network.actuator.T={t}"])
    assert sc.N == n and sc.actuator["T"] == t


# --------------------------------------------------------------------------- loading


def test_load_from_path(tmp_path):
    text = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml").read_text()
    path = tmp_path / "mine.toml"
    path.write_text(text.replace('name = "thesis-ch2"\n', ""))
    sc = load_scenario(path, ["design.N=5"])
    assert sc.name == "mine" and sc.source == str(path) and sc.N == 5


def test_trace_file_relative_to_scenario(tmp_path):
    (tmp_path / "trace.csv").write_text("1\n0\n1\n")
    d = with_overrides('network.sensor={model="trace", file="trace.csv"}')
    sc = parse_scenario(d, source="x.toml", base_dir=tmp_path)
    assert Path(sc.sensor["file"]) == tmp_path / "trace.csv"
    assert d["network"]["sensor"]["file"] == "trace.csv"


def test_trace_values():
    sc = parse_scenario(with_overrides("network.sensor={model='trace', values=[1, 0, true]}"))
    assert sc.sensor["values"] == [1, 0, 1]


def test_other_channel_models_accepted():
    sc = parse_scenario(
        with_overrides(
            "network.sensor={model='bernoulli', p=0.3}",
            "network.actuator={model='gilbert-elliott', p=0.1, q=1}",
        )
    )
    assert sc.sensor == {"model": "bernoulli", "p": 0.3}
    assert sc.actuator["q"] == 1.0
    sc = parse_scenario(with_overrides("network.sensor={model='dos', start=5, duration=3}"))
    assert sc.sensor["duration"] == 3
    sc = parse_scenario(with_overrides("network.sensor.p=0.3"))
    assert sc.sensor == {"model": "bounded", "tau": 2, "T": 3, "p": 0.3}


def test_unknown_name_lists_builtins():
    with pytest.raises(ScenarioError) as info:
        load_scenario("thesis-ch3")
    msg = str(info.value)
    assert "unknown scenario 'thesis-ch3'" in msg and "did you mean 'thesis-ch2'" in msg
    for name in BUILTINS:
        assert name in msg


def test_missing_file_lists_builtins(tmp_path):
    with pytest.raises(ScenarioError, match="not found.*thesis-ch2"):
        load_scenario(str(tmp_path / "nope.toml"))
    with pytest.raises(ScenarioError, match="is a folder"):
        load_scenario(str(tmp_path))


def test_invalid_toml(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(ScenarioError, match="bad.toml: invalid TOML.*line 1"):
        load_scenario(str(path))


def test_errors_are_value_errors():
    assert issubclass(ScenarioError, LossyMPCError) and issubclass(ScenarioError, ValueError)
    assert ScenarioError("x", key="a.b").key == "a.b"


def test_state_feedback_without_c():
    sc = parse_scenario(tube_base())
    assert sc.C is None and sc.V is None and sc.p is None


# --------------------------------------------------------------------------- bad inputs


def _rename(d: dict, path: str, new: str) -> dict:
    *parents, last = path.split(".")
    node = d
    for p in parents:
        node = node[p]
    node[new] = node.pop(last)
    return d


def _delete(d: dict, path: str) -> dict:
    *parents, last = path.split(".")
    node = d
    for p in parents:
        node = node[p]
    del node[last]
    return d


UNKNOWN = [
    ("system", "sytem", "unknown key 'sytem'; did you mean 'system'?"),
    ("design.N", "NN", "unknown key 'design.NN'; did you mean 'design.N'?"),
    ("design.Q", "q", "did you mean 'design.Q'?"),
    ("sets.W.lower", "lowr", "did you mean 'sets.W.lower'?"),
    ("network.sensor.tau", "tua", "did you mean 'network.sensor.tau'?"),
    ("simulation.steps", "stpes", "did you mean 'simulation.steps'?"),
]


@pytest.mark.parametrize(("path", "new", "expected"), UNKNOWN)
def test_unknown_keys_suggest(path, new, expected):
    assert expected in str(error_of(_rename(base(), path, new)))


def test_unknown_key_without_close_match_lists_valid():
    msg = str(error_of(with_overrides("design.zzzzzz=1")))
    assert "unknown key 'design.zzzzzz'" in msg and "Q, R, N" in msg


# (overrides, key the message must name, extra text it must contain)
BAD = [
    # types
    (['design.N="ten"'], "design.N", "expected an integer"),
    (["design.N=10.0"], "design.N", "without a decimal point"),
    (["design.N=true"], "design.N", "boolean"),
    (['system.A="eye"'], "system.A", "array of rows"),
    (["system.A=[1.0, 2.0]"], "system.A", "array of arrays"),
    (["system.A=[[1.0, 0.02], [0.0]]"], "system.A", "different lengths"),
    (["system.A=[[1.0, 'x'], [0.0, 1.0]]"], "system.A[0][1]", "expected a number"),
    (["system.A=[[]]"], "system.A", "empty row"),
    (["scheme=3"], "scheme", "expected a string"),
    (["simulation.steps=1.5"], "simulation.steps", "integer"),
    (["sets.W=[1, 2]"], "sets.W", "expected a set table"),
    (["sets.W={}"], "sets.W", "empty"),
    (["network.sensor=3"], "network.sensor", "channel table"),
    (["network=1"], "network", "expected a table"),
    (["name=[1]"], "name", "expected a string"),
    # shapes
    (["system.B=[[0.002], [0.196], [1.0]]"], "system.B", "has 3 rows but A has 2"),
    (["system.A=[[1.0, 0.02, 0.0], [0.0, 1.0, 0.0]]"], "system.A", "square"),
    (["system.C=[[1.0, 0.0, 0.0]]"], "system.C", "3 columns"),
    (["simulation.x0=[2.0, 2.0, 2.0]"], "simulation.x0", "3 entries"),
    (["simulation.e0=[0.1]"], "simulation.e0", "1 entry"),
    (["sets.W={lower=[-1,-1,-1], upper=[1,1,1]}"], "sets.W", "dimension 3"),
    (["sets.V={lower=[-1,-1], upper=[1,1]}"], "sets.V", "dimension 2"),
    (["sets.U={lower=[-1,-1], upper=[1,1]}"], "sets.U", "dimension 2"),
    (["sets.E0={lower=[-1], upper=[1]}"], "sets.E0", "dimension 1"),
    (["design.Q=[[1,0,0],[0,1,0],[0,0,1]]"], "design.Q", "3 x 3"),
    (["design.R=[[1,0],[0,1]]"], "design.R", "m x m"),
    (["design.K=[[1.0], [2.0]]"], "design.K", "m x n"),
    (["design.L=[[1.0, 2.0]]"], "design.L", "n x p"),
    (["design.Ro=[[1,0],[0,1]]"], "design.Ro", "p x p"),
    (["sets.W={lower=[0.1, 0.0], upper=[0.0, 0.0]}"], "sets.W", "lower[0] = 0.1 > upper[0] = 0"),
    (["sets.W={lower=[0.0], upper=[0.0, 0.0]}"], "sets.W", "lower has 1 entry but upper has 2"),
    (["sets.X={A=[[1.0, 0.0]], b=[1.0, 2.0]}"], "sets.X", "b has 2 entries"),
    (["sets.X={A=[[1.0, 0.0], [0.0, 1.0]], b=[1.0, 2.0]}"], "sets.X", "unbounded"),
    (["sets.X={A=[[1.0], [-1.0]], b=[-1.0, -1.0]}"], "sets.X", "empty"),
    (["sets.X={lower=[0,0], upper=[1,1], b=[1]}"], "sets.X", "mixes"),
    (["sets.X={lower=[0,0]}"], "sets.X.upper", "missing"),
    # non-finite values
    (["system.A=[[nan, 0.02], [0.0, 1.0]]"], "system.A[0][0]", "nan"),
    (["sets.W={lower=[-0.001, -0.001], upper=[inf, 0.001]}"], "sets.W.upper[0]", "inf"),
    (["simulation.x0=[2.0, -inf]"], "simulation.x0[1]", "finite"),
    (["design.Q=[[1.0, 0.0], [0.0, nan]]"], "design.Q[1][1]", "finite"),
    (["network.sensor={model='bernoulli', p=nan}"], "network.sensor.p", "finite"),
    # matrix properties
    (["design.Q=[[1.0, 0.5], [0.0, 1.0]]"], "design.Q", "not symmetric"),
    (["design.Q=[[1.0, 0.0], [0.0, -1.0]]"], "design.Q", "not positive semidefinite"),
    (["design.R=[[0.0]]"], "design.R", "not positive definite"),
    (["design.R=-1.0"], "design.R", "not positive definite"),
    (["design.Ro=[[-1.0]]"], "design.Ro", "not positive definite"),
    # system properties
    (
        ["system.A=[[1.5, 0.0], [0.0, 1.0]]", "system.B=[[0.0], [1.0]]"],
        "system.B",
        "not stabilizable: the eigenvalue 1.5",
    ),
    (["system.C=[[0.0, 1.0]]"], "system.C", "not detectable: the eigenvalue 1"),
    # integers and probabilities
    (["network.sensor.tau=0"], "network.sensor.tau", ">= 1"),
    (["network.actuator.T=-1"], "network.actuator.T", ">= 0"),
    (["design.N=0"], "design.N", ">= 1"),
    (["simulation.steps=0"], "simulation.steps", ">= 1"),
    (["simulation.seed=-1"], "simulation.seed", ">= 0"),
    (["network.sensor={model='bernoulli', p=1.5}"], "network.sensor.p", "[0, 1]"),
    (["network.sensor={model='gilbert-elliott', p=0.5}"], "network.sensor.q", "missing"),
    (["network.sensor={model='bernouli', p=0.5}"], "network.sensor.model", "'bernoulli'"),
    (["network.sensor={tau=2, T=3}"], "network.sensor.model", "missing"),
    (["network.sensor={model='none', T=3}"], "network.sensor.T", "belongs to model 'bounded'"),
    (["network.sensor={model='bounded', tau=2}"], "network.sensor.T", "missing"),
    (["network.sensor={model='dos', start=-1, duration=5}"], "network.sensor.start", ">= 0"),
    (["network.sensor={model='trace', values=[1, 2]}"], "network.sensor.values[1]", "0 or 1"),
    (["network.sensor={model='trace'}"], "network.sensor", "exactly one"),
    (["network.sensor={model='trace', file='/no/such/trace.csv'}"], "network.sensor.file", "not"),
    # choices
    (["scheme=tubee"], "scheme", "did you mean 'tube'?"),
    (["scheme=mpc"], "scheme", "'nominal', 'tube', 'output-feedback-tube'"),
    (["simulation.disturbance=worse"], "simulation.disturbance", "did you mean 'worst'?"),
]


@pytest.mark.parametrize(("overrides", "key", "text"), BAD, ids=[";".join(b[0]) for b in BAD])
def test_bad_inputs(overrides, key, text):
    err = error_of(with_overrides(*overrides))
    msg = str(err)
    assert key in msg and text in msg, msg
    assert err.key is not None and err.key in msg


@pytest.mark.parametrize(
    "path",
    [
        "scheme",
        "system",
        "system.A",
        "system.B",
        "sets",
        "sets.W",
        "sets.X",
        "sets.U",
        "design",
        "design.Q",
        "design.R",
        "design.N",
        "simulation",
        "simulation.x0",
    ],
)
def test_missing_required(path):
    msg = str(error_of(_delete(base(), path)))
    assert f"{path}: missing" in msg, msg


@pytest.mark.parametrize("path", ["system.C", "sets.V"])
def test_output_feedback_needs_c_and_v(path):
    msg = str(error_of(_delete(base(), path)))
    assert path in msg and "output feedback" in msg, msg


def test_state_feedback_keys_needing_c():
    msg = str(error_of(with_overrides("design.L=[[0.5], [0.5]]", data=tube_base())))
    assert "design.L: needs the output matrix system.C" in msg
    msg = str(error_of(with_overrides("sets.V={lower=[-1], upper=[1]}", data=tube_base())))
    assert "sets.V: needs the output matrix system.C" in msg


def test_detectability_not_needed_for_state_feedback():
    sc = parse_scenario(with_overrides("scheme=tube", "system.C=[[0.0, 1.0]]"))
    assert sc.scheme == "tube"


CHANNEL_SPECS = [
    "{model='none'}",
    "{model='bounded', tau=2, T=3}",
    "{model='bounded', tau=1, T=0, p=0.5}",
    "{model='bernoulli', p=0.3}",
    "{model='gilbert-elliott', p=0.1, q=0.6}",
    "{model='dos', start=3, duration=2, period=10}",
    "{model='trace', values=[1, 1, 0]}",
]


@pytest.mark.parametrize("spec", CHANNEL_SPECS)
def test_validated_channels_build(spec):
    channels = pytest.importorskip("lossympc.network.channels")
    sc = parse_scenario(with_overrides(f"network.sensor={spec}"))
    ch = channels.channel_from_spec(sc.sensor)
    assert ch.sample(5, np.random.default_rng(0)).shape == (5,)


# --------------------------------------------------------------------------- channel tables


def test_bernoulli_table_with_design_bounds_is_accepted():
    """The README's table: accepted by parse_scenario and load_scenario, bounds kept."""
    table = {"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}
    sc = parse_scenario(with_overrides('network.sensor={model="bernoulli", p=0.2, tau=2, T=3}'))
    assert sc.sensor == table and sc.sensor.design_bounds == (2, 3)
    assert sc.sensor.is_probabilistic and sc.actuator.design_bounds == (2, 3)
    loaded = load_scenario("thesis-ch2", ['network.sensor={model="bernoulli", p=0.2, tau=2, T=3}'])
    assert loaded.sensor == sc.sensor
    assert loaded.raw["network"]["sensor"] == table  # the raw table is what was written


# --------------------------------------------------------------------------- schema reference

DOC = Path(__file__).resolve().parents[2] / "docs" / "scenario-schema.md"


def test_schema_reference_is_up_to_date():
    from lossympc.scenarios.schema_doc import REGENERATE, render_markdown

    expected = render_markdown()
    assert DOC.is_file(), f"{DOC} is missing; generate it with: {REGENERATE}"
    assert DOC.read_text(encoding="utf-8") == expected, (
        f"docs/scenario-schema.md is out of date; regenerate it with: {REGENERATE}"
    )


def _schema_keys(fields, prefix=""):
    for name, key in fields.items():
        path = f"{prefix}{name}"
        yield path, key
        yield from _schema_keys(key.fields, f"{path}.")


def test_every_key_is_documented_with_its_meaning():
    from lossympc.network.spec import CHANNEL_MODELS
    from lossympc.scenarios.quadrotor import QUADROTOR_SCHEMA
    from lossympc.scenarios.schema import SCHEMA
    from lossympc.scenarios.schema_doc import render_markdown

    doc = render_markdown()
    for path, key in _schema_keys(SCHEMA):
        assert key.meaning, f"{path} has no meaning in SCHEMA"
        if key.kind != "table":
            assert f"| `{path}` |" in doc, path
        else:
            assert f"## [{path}]" in doc, path
        assert set(key.schemes) <= set(SCHEMES), path
    for name, model in CHANNEL_MODELS.items():
        section = doc.split(f"### `{name}`", 1)[1].split("###", 1)[0]
        for k in model.keys:
            assert f"| `{k.name}` |" in section, (name, k.name)
    for path, key in _schema_keys(QUADROTOR_SCHEMA):
        if key.kind != "table":
            assert f"| `{path}` |" in doc, path
    # keys users could only find by reading schema.py before
    for path in ("design.K", "design.L", "design.erpi_tau", "sets.E0", "simulation.disturbance"):
        assert f"| `{path}` |" in doc
