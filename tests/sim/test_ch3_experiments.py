"""Chapter 3's library experiments: flights as results, the bisection, the gain analysis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lossympc.control.gain_fit import axis_lqr_gain, fit_axis_problem, tube_gain_analysis
from lossympc.models.lti import dlqr
from lossympc.sim import ch3_experiments as lib

THESIS_K = (-5.0333, -5.1343, 5.0333, 5.1343, -1.4141, -1.4563)


def test_feedforward_attitude_produces_the_acceleration():
    # (3.11) at yaw 0: v' = r(q) e3 T/m - g e3; the thrust direction is R(φ, θ, 0) e3
    rng = np.random.default_rng(3)
    acc = rng.uniform(-4.0, 4.0, size=(50, 3))
    q = lib.feedforward_attitude(acc)
    phi, theta = q[:, 0], q[:, 1]
    direction = np.stack([np.cos(phi) * np.sin(theta), -np.sin(phi),
                          np.cos(phi) * np.cos(theta)], axis=-1)  # fmt: skip
    want = acc + np.array([0.0, 0.0, 9.81])
    want /= np.linalg.norm(want, axis=1, keepdims=True)
    assert np.allclose(direction, want, atol=1e-9)
    assert np.all(q[:, 2] == 0.0)


def test_fly_returns_the_design_message_instead_of_raising():
    f = lib.fly("thesis-ch3-regulation", ["control.scheme=tube", "wind.bound=1.2",
                                          "simulation.duration=0.2"])  # fmt: skip
    assert not f.ok and f.failed and f.ds is None
    assert "Assumption 3" in f.error and math.isnan(f.get("rms_position_error"))


def test_fly_carries_the_feedforward_attitude_of_its_reference():
    f = lib.fly("thesis-ch3-tracking", ["control.scheme=nominal", "simulation.duration=0.3"])
    assert f.ok and f.summary["scheme"] == "nominal"
    ff = f.ds["euler_ff"].values
    assert ff.shape == f.ds["euler"].shape and np.abs(ff[:, :2]).max() > 0.01  # the circle tilts
    hover = lib.fly("thesis-ch3-regulation", ["control.scheme=nominal",
                                              "simulation.duration=0.1"])  # fmt: skip
    assert np.all(hover.ds["euler_ff"].values == 0.0)  # hovering needs no tilt


def test_bisection_brackets_the_tube_limit():
    # the default reading's structural limit is u_T's bound 2 / (m K_T) = 1.091 (design)
    b = lib.bisect_tube_wind_bound(0.0, 2.5, tol=0.7, duration=0.1)
    assert [e["T_d bar"] for e in b["evaluations"]] == [2.5, 1.25, 0.625]
    assert [e["stays feasible"] for e in b["evaluations"]] == ["no", "no", "yes"]
    assert b["largest_feasible"] == 0.625 and b["smallest_infeasible"] == 1.25
    assert b["evaluations"][0]["why"].startswith("design fails: Assumption 3")
    with pytest.raises(ValueError, match="lo < hi"):
        lib.bisect_tube_wind_bound(1.0, 0.5)


def test_axis_gain_is_dlqr_and_the_fit_recovers_a_problem():
    b, r, dt, q = 3.7, 0.02, 0.05, 4.0  # not the thesis' axis
    A = np.array([[1.0, dt], [0.0, 1.0]])
    B = b * np.array([[dt * dt / 2], [dt]])
    K = axis_lqr_gain(b, r, dt, q)
    assert np.allclose(K, dlqr(A, B, q * np.eye(2), np.array([[r]]))[0][0])
    assert np.all(np.abs(np.linalg.eigvals(A + B @ K[None, :])) < 1)  # u = K x stabilizes
    b_fit, r_fit = fit_axis_problem(K, dt, q)
    assert b_fit == pytest.approx(b, rel=1e-5) and r_fit == pytest.approx(r, rel=1e-5)
    with pytest.raises(ValueError, match="positive"):
        axis_lqr_gain(-1.0, r)


def test_tube_gain_analysis_reproduces_x_y_and_explains_z():
    g = tube_gain_analysis(THESIS_K)
    assert g["ours"][:4] == pytest.approx(list(THESIS_K[:4]), abs=5e-5)
    assert abs(g["ours"][4] - THESIS_K[4]) > 1.0
    assert g["z_fit"]["gain"] == pytest.approx(list(THESIS_K[4:]), abs=1e-3)
    assert g["z_at_KT"]["gain"][0] == pytest.approx(THESIS_K[4], abs=1e-6)
    with pytest.raises(ValueError, match="6 nonzero"):
        tube_gain_analysis(THESIS_K[:4])


def test_loop_parameters_are_the_defaults_the_flights_use():
    p = lib.loop_parameters()
    assert p["lyapunov"]["lam_p"] > 0 and len(p["smc"]["lam"]) == 3
    assert p["vehicle"]["u_T_bound"] == pytest.approx(2.0 / (p["vehicle"]["mass"]
                                                            * p["vehicle"]["K_T"]))  # fmt: skip
