"""Chapter-3 loop parameters as scenario keys (issue 9): defaults are today's values (runs
unchanged), and each key changes what it should."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

from lossympc.control.attitude import AttitudeReference, SlidingModeAttitude
from lossympc.control.design import design_tube
from lossympc.control.lyapunov_mpc import LyapunovMPC
from lossympc.control.quadrotor_design import outer_of, reference_of
from lossympc.control.quadrotor_outer import make_outer
from lossympc.errors import ScenarioError
from lossympc.models.quadrotor import QuadrotorLimits, QuadrotorParams
from lossympc.models.wind import WindGust
from lossympc.scenarios import load_scenario
from lossympc.scenarios.quadrotor import QUADROTOR_SCHEMA
from lossympc.sim import quadrotor_scenario as qs
from lossympc.sim.quadrotor import simulate

TRK = "thesis-ch3-tracking"
REG = "thesis-ch3-regulation"
SHORT = ["simulation.ratio=5", "simulation.duration=0.6"]


def _run(name: str, overrides: list[str]):
    return qs.run_quadrotor_scenario(load_scenario(name, overrides))[0]


def _default(section: str, key: str):
    return QUADROTOR_SCHEMA[section].fields[key].default


def test_schema_defaults_are_the_code_defaults():
    smc = {f.name: f.default for f in SlidingModeAttitude.__dataclass_fields__.values()}
    assert _default("inner", "lambda_q") == smc["lam"]
    assert _default("inner", "c_q") == smc["c"]
    assert _default("inner", "k_q") == smc["k"]
    assert _default("inner", "boundary") == smc["boundary"]
    lyap = inspect.signature(LyapunovMPC).parameters
    assert _default("control", "lambda_p") == lyap["lam_p"].default
    assert _default("control", "c_p") == lyap["c_p"].default
    assert tuple(_default("control", "angle_limits")) == QuadrotorLimits().angle_ref
    assert _default("control", "tube_eps") == inspect.signature(design_tube).parameters[
        "eps"].default  # fmt: skip
    assert _default("inner", "reference") == AttitudeReference().mode
    sim = inspect.signature(simulate).parameters
    assert _default("inner", "reference") == sim["reference_mode"].default
    assert _default("plant", "kinematics") == sim["kinematics"].default
    assert _default("wind", "entry") == "inputs"


@pytest.mark.parametrize("scheme", ["tube", "lyapunov"])
def test_defaults_reproduce_the_run_built_without_the_keys(scheme):
    """The scenario run equals, bit for bit, the run built as before the keys existed."""
    sc = load_scenario(TRK, [f"control.scheme={scheme}", *SHORT])
    ds = qs.run_quadrotor_scenario(sc)[0]
    ref = reference_of(sc)
    outer = make_outer(scheme, sc.outer_dt, N=sc.N, wind_bound=sc.wind_bound,
                       reference_bound=ref.bound())  # fmt: skip
    wind = WindGust.sample(np.random.default_rng(sc.seed), sc.wind_bound)
    old = simulate(outer, ref, duration=sc.duration, ratio=sc.ratio, p0=sc.p0, v0=sc.v0,
                   wind=wind, attitude="smc")  # fmt: skip
    for v in ("p", "v", "euler", "euler_ref", "thrust", "torque"):
        np.testing.assert_array_equal(ds[v].values, old[v].values, err_msg=v)


def test_kinematics_key_reaches_plant_and_inner_loop():
    exact = load_scenario(TRK, SHORT)
    small = load_scenario(TRK, [*SHORT, 'plant.kinematics="small-angle"'])
    assert (exact.kinematics, small.kinematics) == ("exact", "small_angle")
    assert qs.inner_of(exact).frame == "euler" and qs.inner_of(small).frame == "body"
    a, b = qs.run_quadrotor_scenario(exact)[0], qs.run_quadrotor_scenario(small)[0]
    assert b.attrs["kinematics"] == "small_angle"
    assert np.abs(a["euler"].values - b["euler"].values).max() > 1e-6


def test_reference_hold_and_ramp_differ_between_outer_samples():
    ramp = _run(TRK, SHORT)
    hold = _run(TRK, [*SHORT, 'inner.reference="hold"'])
    assert hold.attrs["reference_mode"] == "hold"
    tau_r, tau_h = ramp["torque"].values, hold["torque"].values
    np.testing.assert_array_equal(tau_r[:5], tau_h[:5])  # before the second outer sample
    assert np.abs(tau_r[5:] - tau_h[5:]).max() > 1e-3


def test_smc_gains_reach_the_inner_loop():
    sc = load_scenario(TRK, [*SHORT, "inner.lambda_q=10.0", "inner.c_q=25.0", "inner.k_q=0.5",
                             "inner.boundary=0.1"])  # fmt: skip
    inner = qs.inner_of(sc)
    np.testing.assert_array_equal(inner.lam, 10.0)
    np.testing.assert_array_equal(inner.c, 25.0)
    np.testing.assert_array_equal(inner.k, 0.5)
    assert inner.boundary == 0.1
    a, b = _run(TRK, SHORT), qs.run_quadrotor_scenario(sc)[0]
    assert np.abs(a["torque"].values - b["torque"].values).max() > 1e-3


def test_lambda_p_and_c_p_change_the_lyapunov_constraint():
    base = outer_of(load_scenario(REG, ["control.scheme=lyapunov"])).mpc
    two = outer_of(load_scenario(REG, ["control.scheme=lyapunov", "control.lambda_p=2.0",
                                       "control.c_p=3.0"])).mpc  # fmt: skip
    assert (base.lam_p, base.c_p) == (1.0, 1.0) and (two.lam_p, two.c_p) == (2.0, 3.0)
    p, v = np.array([0.5, 0.3, 0.0]), np.array([0.1, -0.2, 0.05])
    u = np.array([0.2, -0.1, 9.81])
    # (3.34e): s'(lambda_p e_v + u - g e3) + c_p ||s||^2 with s = lambda_p p + v
    for mpc, lam, c in ((base, 1.0, 1.0), (two, 2.0, 3.0)):
        s = lam * p + v
        want = s @ (lam * v + u - np.array([0, 0, 9.81])) + c * (s @ s)
        assert mpc.stability_value(p, v, u) == pytest.approx(want)
    assert base.solve(p, v).u_vir.tolist() != two.solve(p, v).u_vir.tolist()
    # the linear schemes ignore them (a scenario stays valid when the scheme changes)
    outer_of(load_scenario(REG, ["control.scheme=tube", "control.lambda_p=2.0"]))


def test_angle_limits_bound_the_reference_attitude():
    lim = ["control.angle_limits=[0.3, 0.05, 2.0]"]
    tube = outer_of(load_scenario(REG, ["control.scheme=tube", *lim]))
    np.testing.assert_allclose(tube.U_box[1][:2], [0.05, 0.3])  # [theta^r, phi^r]
    lyap = outer_of(load_scenario(REG, ["control.scheme=lyapunov", *lim])).mpc
    assert (lyap.phi_max, lyap.theta_max) == (0.3, 0.05) and lyap.use_phi
    run = ["control.scheme=nominal", "simulation.duration=1.0", "wind.bound=0.0"]
    free, tight = _run(REG, run), _run(REG, [*run, *lim])
    assert np.abs(free["euler_ref"].values[:, 1]).max() > 0.5  # dlqr's -5 rad/m saturates
    assert np.abs(tight["euler_ref"].values[:, 1]).max() <= 0.05 + 1e-7
    assert np.abs(tight["euler_ref"].values[:, 0]).max() <= 0.3 + 1e-7


def test_thrust_wind_only_moves_z_on_the_linear_plant():
    run = ["control.scheme=nominal", "simulation.duration=2.0"]
    calm = _run(REG, [*run, "wind.bound=0.0"])
    thrust = _run(REG, [*run, "wind.bound=1.0", 'wind.entry="thrust"'])
    inputs = _run(REG, [*run, "wind.bound=1.0"])
    xy = slice(0, 2)
    np.testing.assert_allclose(thrust["p"].values[:, xy], calm["p"].values[:, xy], atol=1e-6)
    assert np.abs(thrust["p"].values[:, 2] - calm["p"].values[:, 2]).max() > 1e-4
    assert np.abs(inputs["p"].values[:, xy] - calm["p"].values[:, xy]).max() > 1e-3
    wind = qs.wind_of(load_scenario(REG, ["wind.bound=1.0", 'wind.entry="thrust"']))
    p = QuadrotorParams()
    np.testing.assert_allclose(wind.M_lin, [[0.0], [0.0], [1.0 / (p.mass * p.K_T)]])
    same_draw = qs.wind_of(load_scenario(REG, ["wind.bound=1.0"]))
    np.testing.assert_array_equal(wind.static, same_draw.static)
    assert thrust.attrs["wind_entry"] == "thrust"


@pytest.mark.parametrize(
    ("overrides", "fragments"),
    [
        (['plant.model="rotorpy"', 'plant.kinematics="small-angle"', 'simulation.attitude="smc"'],
         ("plant.kinematics", "nonlinear")),
        (['plant.model="rotorpy"', "inner.lambda_q=5.0", 'simulation.attitude="smc"'],
         ("inner", "nonlinear")),
        (['wind.entry="thrust"', "control.offset_free=true"], ("wind.entry", "offset_free")),
        (['wind.entry="thrust"', "wind.mean=[1.0, 0.0, 0.0]"], ("wind.mean", "thrust")),
        (['wind.entry="thurst"'], ("wind.entry", "did you mean 'thrust'")),
        (['plant.kinematics="small_angle"'], ("plant.kinematics", "small-angle")),
        (["control.angle_limits=[0.3, 0.0, 2.0]"], ("control.angle_limits[1]", "> 0")),
        (["control.angle_limits=[0.3, 4.0, 2.0]"], ("control.angle_limits[1]", "<= 3.14")),
        (["control.lambda_p=0.0"], ("control.lambda_p", "> 0")),
        (['inner.reference="staircase"'], ("inner.reference", "ramp")),
    ],
)
def test_bad_loop_keys_are_refused_with_the_key(overrides, fragments):
    with pytest.raises(ScenarioError) as info:
        load_scenario(REG, overrides)
    msg = str(info.value)
    assert "\n" not in msg
    for f in fragments:
        assert f in msg, (f, msg)
