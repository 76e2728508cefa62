"""One channel table everywhere: ``sets``, ``simulate``, ``risk``, ``load_scenario``,
``parse_scenario`` and the Python API read ``{model = "bernoulli", ..., tau, T}`` alike;
``lossympc scenarios --schema`` prints the schema reference."""

from __future__ import annotations

import dataclasses
import json
import tomllib
from importlib import resources

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.network import Bernoulli, ChannelSpec
from lossympc.scenarios import load_scenario, parse_scenario

# fixed gains: the design then depends on the channels only through their (tau, T)
GAINS = ["design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]"]
BERNOULLI = 'network.sensor={model="bernoulli", p=0.2, tau=2, T=3}'
BOUNDED = 'network.sensor={model="bounded", tau=2, T=3}'
SETS = ("O", "E", "S", "X_f", "X_bar", "U_bar")


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def sets_json(capsys, tmp_path, name: str, *overrides: str) -> dict:
    out = tmp_path / f"{name}.json"
    argv = ["sets", "thesis-ch2", "--out", str(out)]
    for o in (*GAINS, *overrides):
        argv += ["--set", o]
    code, _, err = run(capsys, *argv)
    assert code == 0, err
    return json.loads(out.read_text())


def test_sets_with_a_bernoulli_table_gives_the_sets_of_the_bounded_link(capsys, tmp_path):
    bern = sets_json(capsys, tmp_path, "bern", BERNOULLI)
    bounded = sets_json(capsys, tmp_path, "bounded", BOUNDED)
    for name in SETS:
        assert bern[name] == bounded[name], name
    # the comparison sees the bounds: other bounds give another O
    other = sets_json(capsys, tmp_path, "other", 'network.sensor={model="bernoulli", p=0.2, '
                      "tau=1, T=4}")  # fmt: skip
    assert other["O"] != bounded["O"]


def test_sets_without_design_bounds_says_to_add_them(capsys, tmp_path):
    out = tmp_path / "s.json"
    code, _, err = run(capsys, "sets", "thesis-ch2", "--out", str(out),
                       "--set", 'network.sensor={model="bernoulli", p=0.2}')  # fmt: skip
    assert code == 2 and len(err.splitlines()) == 1, err
    assert "network.sensor: model 'bernoulli' guarantees no dropout bounds" in err
    assert "add design bounds tau and T" in err and not out.exists()


@pytest.mark.parametrize(
    ("table", "fragment"),
    [
        ('{model="bernoulli", p=0.2, T=3}', "network.sensor.tau: missing; design bounds need both"),
        ('{model="bernoulli", p=0.2, tau=0, T=3}', "network.sensor.tau: must be >= 1"),
        ('{model="bernoulli", p=2.0, tau=1, T=3}', "network.sensor.p"),
        ('{model="none", tau=1, T=3}', "network.sensor.tau: is not a key of model 'none'"),
    ],
)
@pytest.mark.parametrize("command", ["sets", "simulate"])
def test_bad_channel_tables_exit_2_naming_the_key(capsys, tmp_path, command, table, fragment):
    out = tmp_path / ("s.json" if command == "sets" else "run")
    code, _, err = run(capsys, command, "thesis-ch2", "--out", str(out),
                       "--set", f"network.sensor={table}")  # fmt: skip
    assert code == 2 and "Traceback" not in err and len(err.splitlines()) == 1, err
    assert err.startswith("lossympc: error: thesis-ch2: ") and fragment in err, err
    assert not out.exists()


def test_simulate_records_the_bernoulli_table_with_its_bounds(capsys, tmp_path):
    out = tmp_path / "run"
    argv = ["simulate", "thesis-ch2", "--out", str(out), "--episodes", "3"]
    for o in (*GAINS, BERNOULLI, "simulation.steps=10"):
        argv += ["--set", o]
    code, stdout, err = run(capsys, *argv)
    assert code == 0, err
    assert "sensor channel broke its design bounds tau=2, T=3" in stdout
    risk = json.loads((out / "risk.json").read_text())
    assert risk["channels"]["sensor"]["design_bounds"] == [2, 3]
    assert risk["channels"]["sensor"]["probabilistic"] is True


def test_load_parse_and_python_api_agree():
    via_load = load_scenario("thesis-ch2", [BERNOULLI])
    text = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml").read_text()
    data = tomllib.loads(text)
    data["network"]["sensor"] = {"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}
    via_parse = parse_scenario(data)
    api = ChannelSpec.bernoulli(0.2, tau=2, T=3)
    for sc in (via_load, via_parse):
        assert sc.sensor == api and sc.sensor.design_bounds == (2, 3)
        assert sc.sensor.channel() == Bernoulli(0.2)
        assert sc.sensor == {"model": "bernoulli", "p": 0.2, "tau": 2, "T": 3}
    # the Python API: a scenario whose channel is a ChannelSpec designs like the bounded link
    from lossympc.control.design import design_from_scenario

    base = load_scenario("thesis-ch2", GAINS)
    with_api = dataclasses.replace(base, sensor=api)
    d_api, d_bounded = design_from_scenario(with_api), design_from_scenario(base)
    for name in ("O", "E", "S"):
        a, b = d_api.sets[name].set, d_bounded.sets[name].set
        assert np.array_equal(a.A, b.A) and np.array_equal(a.b, b.b), name


def test_scenarios_schema_prints_the_reference(capsys):
    from lossympc.scenarios.schema_doc import render_markdown

    code, out, err = run(capsys, "scenarios", "--schema")
    assert code == 0 and err == ""
    assert out == render_markdown()
    assert "`design.erpi_tau`" in out and "### `gilbert-elliott`" in out


def test_risk_reads_the_same_table(capsys):
    code, out, err = run(capsys, "risk", "--channel", '{model="ge", p=0.5, q=0.7, tau=1, T=13}',
                         "--horizon", "50")  # fmt: skip
    assert code == 0, err
    assert out.startswith("given tau = 1, T = 13: probability 0.000841")
    code, _, err = run(capsys, "risk", "--channel", '{model="ge", p=0.5}', "--horizon", "50")
    assert code == 2 and "--channel.q: missing" in err and len(err.splitlines()) == 1
