"""Scenario keys of offset-free action (issue 14): control.offset_free, estimator keys,
wind.mean, network.sensor; the steady-wind built-ins."""

import numpy as np
import pytest

from lossympc.errors import ScenarioError
from lossympc.scenarios import list_scenarios, load_scenario
from lossympc.sim.quadrotor_scenario import run_quadrotor_scenario, sensor_pattern

THESIS = ("thesis-ch3-regulation", "thesis-ch3-tracking", "rotorpy-hover", "rotorpy-track")


@pytest.mark.parametrize("name", THESIS)
def test_defaults_leave_the_existing_scenarios_unchanged(name):
    sc = load_scenario(name)
    assert sc.offset_free is False and sc.sensor is None
    np.testing.assert_array_equal(sc.wind_mean, 0.0)


def test_keys_parse_and_reach_the_scenario():
    sc = load_scenario("thesis-ch3-regulation", [
        "control.offset_free=true", "control.estimator_time_constant=0.7",
        "control.disturbance_bound=0.2", "wind.mean=[1.0, 2.0, 0.0]",
        'network.sensor={model = "bounded", tau = 2, T = 3}',
    ])  # fmt: skip
    assert sc.offset_free is True and sc.estimator_time_constant == 0.7
    assert sc.disturbance_bound == 0.2
    np.testing.assert_array_equal(sc.wind_mean, [1.0, 2.0, 0.0])
    assert sc.sensor["T"] == 3
    pattern = sensor_pattern(sc)
    assert pattern.shape == (sc.steps,) and not pattern.all()


@pytest.mark.parametrize(
    ("overrides", "key"),
    [
        (["control.offset_free=1"], "control.offset_free"),
        (["control.scheme=lyapunov", "control.offset_free=true"], "control.offset_free"),
        (["control.offset_free=true", "control.estimator_time_constant=0"],
         "control.estimator_time_constant"),
        (["wind.mean=[1.0, 2.0]"], "wind.mean"),
        (['network.sensor={model = "bounded", tau = 2, T = 3}'], "network.sensor"),
        (["control.offset_free=true", 'network.sensor={model = "bernoulli", p = 0.2}'],
         "network.sensor"),
        (['network.sensor={model = "bounded", tau = 0, T = 3}'], "network.sensor"),
    ],
)
def test_bad_keys_name_the_key(overrides, key):
    with pytest.raises(ScenarioError) as err:
        load_scenario("thesis-ch3-regulation", overrides)
    assert key in str(err.value)


def test_nominal_with_a_bernoulli_sensor_is_allowed_but_not_the_tube():
    sc = load_scenario("thesis-ch3-regulation", [
        "control.scheme=nominal", "control.offset_free=true",
        'network.sensor={model = "bernoulli", p = 0.2}',
    ])  # fmt: skip
    assert sc.sensor["model"] == "bernoulli"


def test_steady_wind_builtins_are_listed_and_offset_free():
    rows = dict(list_scenarios())
    for name, plant in (("steady-wind-hover", "nonlinear"), ("rotorpy-steady-wind", "rotorpy")):
        assert rows[name] and "\n" not in rows[name]
        sc = load_scenario(name)
        assert sc.offset_free and sc.plant == plant and np.any(sc.wind_mean != 0)
        assert sc.wind_bound > 0  # gusts on top of the steady wind


def test_steady_wind_hover_scenario_removes_the_offset():
    """Nonlinear plant, 5 N steady force plus gusts, outer loop at 10 Hz, 6 s: measured
    0.005 m with, 0.20 m without (issue 14: <= 0.02 m vs >= 0.1 m)."""
    def err(overrides):
        ds, row = run_quadrotor_scenario(load_scenario("steady-wind-hover", overrides))
        t = ds["t"].values
        sel = t >= t[-1] - 1.0 + 1e-9
        return float(np.linalg.norm(ds["p"].values[sel], axis=1).mean()), row

    e_free, row = err(["simulation.duration=6.0"])
    e_plain, row_plain = err(["simulation.duration=6.0", "control.offset_free=false"])
    assert row["offset_free"] is True and row["ratio"] == 5
    assert row["infeasible_fraction"] == 0.0 and row_plain["infeasible_fraction"] == 0.0
    assert e_free <= 0.02 and e_plain >= 0.1


def test_steady_wind_hover_with_bounded_dropouts_via_keys():
    """The sliding-mode plant with Bounded(2, 3) S-C dropouts, nominal scheme (the tube's W
    for 3 lost steps does not fit at this bound: a clean DesignError); measured 0.009 m."""
    sc = load_scenario("steady-wind-hover", [
        "simulation.duration=6.0", "control.scheme=nominal",
        'network.sensor={model = "bounded", tau = 2, T = 3}',
    ])  # fmt: skip
    ds, row = run_quadrotor_scenario(sc)
    assert not ds["received"].values.all() and row["infeasible_fraction"] == 0.0
    t = ds["t"].values
    sel = t >= t[-1] - 1.0 + 1e-9
    assert np.linalg.norm(ds["p"].values[sel], axis=1).mean() <= 0.05
