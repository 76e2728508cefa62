"""RotorPy as a plant (issue 4 item 6): lossympc's outer MPC on RotorPy's Multirotor."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from lossympc.control.quadrotor_outer import SCHEMES, CircleReference, HoverReference
from lossympc.models.quadrotor import rotation_matrix
from lossympc.sim.rotorpy_plant import (  # importable without RotorPy (imports it lazily)
    VEHICLES,
    euler_from_quat,
    make_rotorpy_outer,
    quat_from_euler,
    rotorpy_state_from_state12,
    simulate_rotorpy,
    state12_from_rotorpy,
    summarize,
    thrust_range,
    vehicle_models,
    vehicle_params,
)

pytest.importorskip("rotorpy")

HOVER = HoverReference((0.0, 0.0, 1.0))
_VARS = ("t", "p", "v", "euler", "euler_ref", "omega", "thrust", "feasible", "solve_time",
         "p_ref", "v_ref", "outer_update", "torque", "rotor_speeds", "wind")  # fmt: skip


def _error(ds) -> np.ndarray:
    return np.linalg.norm(ds["p"].values - ds["p_ref"].values, axis=1)


def test_conversions_match_scipy_and_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(20):
        e = rng.uniform([-1.5, -1.4, -3.1], [1.5, 1.4, 3.1])
        q = quat_from_euler(e)
        # RotorPy's convention: scipy quaternion [x, y, z, w], body-to-world rotation
        R = Rotation.from_quat(q).as_matrix()
        np.testing.assert_allclose(R, rotation_matrix(e), atol=1e-12)
        np.testing.assert_allclose(euler_from_quat(q), e, atol=1e-10)
    x12 = np.r_[1.0, 2.0, 3.0, 0.1, 0.2, 0.3, 0.1, -0.2, 0.3, 0.5, -0.5, 0.2]
    state = rotorpy_state_from_state12(x12, np.full(4, 400.0))
    np.testing.assert_allclose(state12_from_rotorpy(state), x12, atol=1e-12)
    with pytest.raises(ValueError, match="shape"):
        rotorpy_state_from_state12(np.zeros(11), np.zeros(4))


@pytest.mark.parametrize("vehicle", VEHICLES)
def test_vehicle_mapping_and_construction(vehicle):
    qp = vehicle_params(vehicle)
    params, limits = vehicle_models(vehicle)
    assert params.mass == qp["mass"] and params.Ixx == qp["Ixx"] and params.Izz == qp["Izz"]
    T_min, T_max = thrust_range(qp)
    assert T_max == pytest.approx(qp["num_rotors"] * qp["k_eta"] * qp["rotor_speed_max"] ** 2)
    lo, hi = limits.thrust_box(params)
    assert T_min < lo < params.hover_thrust < hi < T_max
    assert limits.angle_ref[:2] == (0.5, 0.5)
    # at full tilt the thrust band still holds the vehicle up
    assert hi * math.cos(limits.angle_ref[0]) > params.hover_thrust
    outer = make_rotorpy_outer("nominal", vehicle, 0.05, ref=HOVER)
    assert outer.params.mass == qp["mass"]
    ds = simulate_rotorpy("lyapunov", HOVER, duration=0.5, p0=(0.0, 0.0, 1.0), vehicle=vehicle)
    assert ds.attrs["vehicle"] == vehicle and ds.attrs["mass"] == qp["mass"]
    assert np.isnan(ds.attrs["diverged_time"]) and _error(ds).max() < 0.01
    # started at the hover point with the rotors at hover speed: thrust ~ m g
    assert ds["thrust"].values[0] == pytest.approx(params.hover_thrust, rel=0.05)


@pytest.mark.parametrize("scheme", SCHEMES)
def test_rotorpy_hover(scheme):
    """Hold (0, 0, 1) from 5 cm off, wind-free (RotorPy's default aero model on)."""
    ds = simulate_rotorpy(scheme, HOVER, duration=2.5, p0=(0.05, 0.0, 1.0))
    for name in _VARS:
        assert name in ds
    e = _error(ds)
    assert np.all(np.isfinite(e)) and np.isnan(ds.attrs["diverged_time"])
    assert e.max() < 0.1  # the brief's hover band; measured max = the initial 0.05 m
    assert e[ds["t"].values >= 1.5].max() < 0.02  # converged (measured < 0.01 m)
    assert ds["feasible"].values.all()
    s = summarize(ds, t_from=1.0)
    assert s["infeasible_fraction"] == 0.0 and s["rms_position_error"] < 0.02
    assert ds["outer_update"].values.sum() == 50  # 2.5 s at the 0.05 s outer period
    assert np.abs(ds["euler"].values[:, :2]).max() < 0.5  # inside the attitude limit


@pytest.mark.parametrize(("scheme", "bound"), [("nominal", 0.1), ("lyapunov", 0.05)])
def test_rotorpy_track(scheme, bound):
    """Circle of radius 1 m, period 10 s at 1.5 m.

    Thresholds: the centripetal acceleration is ``R b^2 = 0.39 m/s^2``; the linear schemes
    have no reference feed-forward (tracking form, quadrotor_outer.py), so a loop of natural
    frequency 3 rad/s lags by about ``0.39 / 3^2 = 0.044`` m (measured RMS 0.063 m; 0.1 m
    bound).  Lyapunov MPC feeds the reference acceleration forward (measured 0.028 m, mostly
    the drag RotorPy's aero model adds; 0.05 m bound).
    """
    b = 2.0 * math.pi / 10.0
    ref = CircleReference(radius=1.0, height=1.5, a=0.0, b=b)
    ds = simulate_rotorpy(scheme, ref, duration=8.0, p0=(1.0, 0.0, 1.5), v0=(0.0, b, 0.0))
    s = summarize(ds, t_from=2.0)
    assert np.isnan(s["diverged_time"]) and s["infeasible_fraction"] == 0.0
    assert s["rms_position_error"] < bound
    assert _error(ds).max() < 2 * bound


def test_wind_specs_and_errors(monkeypatch):
    ds = simulate_rotorpy("lyapunov", HOVER, duration=0.2, p0=(0.0, 0.0, 1.0),
                          wind=(1.0, 0.0, 0.0))  # fmt: skip
    assert ds.attrs["wind_profile"] == "ConstantWind"
    np.testing.assert_allclose(ds["wind"].values, np.tile([1.0, 0.0, 0.0], (20, 1)))
    from rotorpy.wind.default_winds import SinusoidWind

    wind = SinusoidWind(np.array([1.0, 0.0, 0.0]), np.array([1.0, 1.0, 1.0]))
    ds = simulate_rotorpy("lyapunov", HOVER, duration=0.2, p0=(0.0, 0.0, 1.0), wind=wind)
    assert ds.attrs["wind_profile"] == "SinusoidWind"
    with pytest.raises(ValueError, match="wind"):
        simulate_rotorpy("lyapunov", HOVER, duration=0.1, wind="gusty")
    with pytest.raises(ValueError, match="vehicle"):
        simulate_rotorpy("lyapunov", HOVER, duration=0.1, vehicle="blimp")
    outer = make_rotorpy_outer("lyapunov", "hummingbird", 0.02)
    with pytest.raises(ValueError, match="period"):
        simulate_rotorpy(outer, HOVER, duration=0.1)  # default period 5 * 0.01 s
    monkeypatch.setitem(sys.modules, "rotorpy.vehicles.crazyflie_params", None)
    with pytest.raises(ValueError, match=r"pip install 'lossympc\[rotorpy\]'"):
        vehicle_params("crazyflie")


# ----------------------------------------------------------------- offset-free (issue 14)
def _last_second(ds) -> float:
    t = ds["t"].values
    return float(_error(ds)[t >= t[-1] - 1.0 + 1e-9].mean())


@pytest.mark.parametrize("scheme", ["nominal", "tube"])
def test_offset_free_holds_hover_in_a_steady_2ms_wind(scheme):
    """Steady 2 m/s wind along x, no gusts, 4 s from the hover point at 20 Hz.  Measured:
    without 0.124 m (nominal) / 0.118 m (tube), with 0.008 / 0.007 m."""
    kw = dict(duration=4.0, ratio=5, wind=[2.0, 0.0, 0.0])
    plain = simulate_rotorpy(scheme, HoverReference(), **kw)
    free = simulate_rotorpy(scheme, HoverReference(), offset_free=True, **kw)
    assert _last_second(plain) >= 0.1
    assert _last_second(free) <= 0.02
    assert np.isfinite(free["d_hat"].values[-1]).all() and free["d_hat"].values[-1, 0] > 0
    if scheme == "tube":
        assert free["feasible"].values[free["outer_update"].values].all()
        lim = 0.5 + 1e-9  # ANGLE_LIMIT
        assert (np.abs(free["euler_ref"].values[:, :2]) <= lim).all()


def test_offset_free_rotorpy_with_bounded_sc_dropouts():
    from lossympc.network.channels import Bounded

    sensor = Bounded(2, 3).sample(80, np.random.default_rng(2))
    assert (~sensor).sum() > 15
    ds = simulate_rotorpy("nominal", HoverReference(), duration=4.0, ratio=5,
                          wind=[2.0, 0.0, 0.0], offset_free=True, sensor=sensor)  # fmt: skip
    assert not ds["received"].values.all()
    assert _last_second(ds) <= 0.05


def test_rotorpy_hover_scenario_with_offset_free_holds_within_5cm():
    """``lossympc simulate rotorpy-hover --set control.offset_free=true``: its own gusts of up
    to 2 m/s, 10 s; measured max error over the last tenth 0.044 m (0.196 m without)."""
    from lossympc.scenarios import load_scenario
    from lossympc.sim.quadrotor_scenario import run_quadrotor_scenario

    ds, row = run_quadrotor_scenario(load_scenario("rotorpy-hover", ["control.offset_free=true"]))
    t = ds["t"].values
    err = _error(ds)[t >= 0.9 * t[-1] - 1e-9]
    assert err.max() <= 0.05
    assert row["offset_free"] is True and row["infeasible_fraction"] == 0.0
