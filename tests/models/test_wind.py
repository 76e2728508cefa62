"""Tests of the wind-gust model (3.17)-(3.18) and the linear disturbance set."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lossympc.models import quadrotor as qd
from lossympc.models.wind import WindGust, dryden_psd, linear_disturbance_set

T_GRID = np.linspace(0.0, 60.0, 3001)


@pytest.mark.parametrize("bound", [0.005, 0.5, 1.9])
def test_gust_respects_bound_over_seeds_and_times(bound):
    """The thesis' three bounds T_d_bar of section 3.4.1, 300 seeds, 60 s at 20 ms."""
    peak = 0.0
    for seed in range(300):
        gust = WindGust.sample(np.random.default_rng(seed), bound)
        Td = gust.thrust(T_GRID)
        tau = gust.torque(T_GRID)
        d = gust.input_disturbance(T_GRID)
        assert Td.shape == T_GRID.shape and tau.shape == d.shape == (T_GRID.size, 3)
        tol = bound * (1 + 1e-12)
        assert np.max(np.abs(Td)) <= tol
        assert np.max(np.abs(tau)) <= tol
        assert np.max(np.abs(d)) <= tol
        env_T, env_tau, env_d = gust.envelope()
        assert env_T == pytest.approx(bound) and np.all(env_tau <= tol) and np.all(env_d <= tol)
        peak = max(peak, float(np.max(np.abs(Td))))
    assert peak > 0.8 * bound  # the bound is nearly reached by some realisation


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    bound=st.floats(0.0, 10.0),
    torque_bound=st.floats(0.0, 10.0),
    n_v=st.integers(1, 3),
    n_sines=st.integers(0, 5),
)
def test_gust_bound_property(seed, bound, torque_bound, n_v, n_sines):
    rng = np.random.default_rng(seed)
    M2 = rng.normal(size=(3, n_v))
    gust = WindGust.sample(
        rng, bound, torque_bound=torque_bound, n_sines=n_sines, M1=np.ones((1, n_v)), M2=M2
    )
    t = rng.uniform(0, 100, size=500)
    assert np.all(np.abs(gust.thrust(t)) <= bound * (1 + 1e-12) + 1e-300)
    assert np.all(np.abs(gust.torque(t)) <= torque_bound * (1 + 1e-12) + 1e-300)


def test_gust_is_reproducible_and_shapes():
    a = WindGust.sample(np.random.default_rng(7), 0.5)
    b = WindGust.sample(np.random.default_rng(7), 0.5)
    np.testing.assert_array_equal(a.thrust(T_GRID), b.thrust(T_GRID))
    assert np.shape(a.thrust(1.0)) == ()
    assert a.torque(1.0).shape == (3,)
    assert a.force(1.0).shape == (3,)
    assert a.force(T_GRID).shape == (T_GRID.size, 3)
    # thesis defaults M1 = [[1]], M2 = ones(3, 1): every torque equals T_d
    np.testing.assert_allclose(a.torque(T_GRID), np.repeat(a.thrust(T_GRID)[:, None], 3, 1))
    # (3.18) written out
    t = 2.3
    v = a.static[0] + np.sum(a.amplitudes[0] * np.sin(a.frequencies[0] * t + a.phases[0]))
    assert a.thrust(t) == pytest.approx(v)


def test_force_is_thrust_along_body_z():
    gust = WindGust.sample(np.random.default_rng(1), 0.5)
    q = np.array([0.2, -0.1, 0.7])
    np.testing.assert_allclose(gust.force(3.0, q), qd.thrust_direction(q) * gust.thrust(3.0))
    np.testing.assert_allclose(gust.force(3.0), [0.0, 0.0, gust.thrust(3.0)])
    qs = np.tile(q, (T_GRID.size, 1))
    assert gust.force(T_GRID, qs).shape == (T_GRID.size, 3)


def test_gust_drives_plant_step():
    """The wind plugs into the plant as callables of (t, x)."""
    gust = WindGust.sample(np.random.default_rng(2), 0.5)
    x = np.zeros(12)
    x_calm = qd.step(x, qd.hover_input(), 0.02)
    x_wind = qd.step(
        x,
        qd.hover_input(),
        0.02,
        force=lambda t, x: gust.force(t, x[6:9]),
        torque=lambda t, x: gust.torque(t),
        t0=1.0,
    )
    np.testing.assert_allclose(x_calm, 0.0, atol=1e-15)
    assert np.abs(x_wind[5]) > 0 and np.abs(x_wind[9:12]).max() > 0


def test_zero_gust():
    gust = WindGust.zero()
    np.testing.assert_array_equal(gust.thrust(T_GRID), 0.0)
    assert WindGust.sample(np.random.default_rng(0), 0.0).envelope()[0] == 0.0


def test_sample_validates():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="bound"):
        WindGust.sample(rng, -1.0)
    with pytest.raises(ValueError, match="Generator"):
        WindGust.sample(0, 1.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="M2"):
        WindGust.sample(rng, 1.0, M2=np.ones((2, 1)))
    with pytest.raises(ValueError, match="frequency_range"):
        WindGust.sample(rng, 1.0, frequency_range=(2.0, 1.0))


def test_arrays_are_read_only():
    gust = WindGust.sample(np.random.default_rng(0), 0.5)
    with pytest.raises(ValueError):
        gust.static[0] = 1.0


def test_linear_disturbance_set_velocity_change_0_0981():
    """Section 3.4.1: with T_d_bar = 0.5 'the velocity may change by 0.0981' = 0.5 g dt."""
    _, B = qd.linear_discrete(0.02)
    W = linear_disturbance_set(B, 0.5)
    lo, hi, BB = W
    np.testing.assert_array_equal(lo, -0.5 * np.ones(3))
    np.testing.assert_array_equal(hi, 0.5 * np.ones(3))
    np.testing.assert_array_equal(BB, B)
    s_lo, s_hi = W.state_box()
    assert s_hi[1] == pytest.approx(0.0981) and s_hi[3] == pytest.approx(0.0981)
    assert s_hi[5] == pytest.approx(0.5 * 0.7 * 0.02)
    np.testing.assert_allclose(s_lo, -s_hi)
    V = W.vertices()
    assert V.shape == (8, 6)
    np.testing.assert_allclose(V.max(axis=0), s_hi)
    with pytest.raises(ValueError, match="bound"):
        linear_disturbance_set(B, [0.1, 0.2])


def test_linear_gust_lies_in_W():
    _, B = qd.linear_discrete(0.02)
    W = linear_disturbance_set(B, 0.5)
    gust = WindGust.sample(np.random.default_rng(3), 0.5)
    w = gust.input_disturbance(T_GRID) @ B.T
    s_lo, s_hi = W.state_box()
    assert np.all(w <= s_hi + 1e-15) and np.all(w >= s_lo - 1e-15)


@pytest.mark.parametrize("component", ["longitudinal", "lateral"])
def test_dryden_psd_integrates_to_variance(component):
    from scipy.integrate import quad

    total, _ = quad(lambda w: dryden_psd(w, 116.0, 5.0, 2.0, component), 0, np.inf)
    assert total == pytest.approx(4.0, rel=1e-6)
    with pytest.raises(ValueError, match="component"):
        dryden_psd(1.0, 116.0, 5.0, component="sideways")


def test_dryden_realizations_have_the_dryden_correlation_and_respect_the_bound():
    L, V, dt = 116.0, 5.0, 0.5
    t = np.arange(0.0, 4000.0, dt)
    lags = np.array([10.0, 23.0, 50.0])
    acf = np.zeros(lags.size)
    for seed in range(20):
        gust = WindGust.dryden(np.random.default_rng(seed), 0.7, length_scale=L, airspeed=V)
        thrust = gust.thrust(t)
        assert np.abs(thrust).max() <= 0.7 + 1e-12
        assert np.abs(gust.torque(t)).max() <= 0.7 + 1e-12
        assert gust.envelope()[0] == pytest.approx(0.7)
        v = thrust - thrust.mean()
        r0 = np.mean(v * v)
        acf += [np.mean(v[: -int(lag / dt)] * v[int(lag / dt):]) / r0 for lag in lags]
    # longitudinal Dryden: R(tau) / R(0) = exp(-V tau / L)
    np.testing.assert_allclose(acf / 20, np.exp(-V * lags / L), atol=0.06)


def test_dryden_validates():
    rng = np.random.default_rng(0)
    for kw, msg in [({"length_scale": 0.0}, "length_scale"), ({"airspeed": -1.0}, "airspeed"),
                    ({"n_sines": 0}, "n_sines")]:  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            WindGust.dryden(rng, 0.5, **kw)


def test_steady_force_input_is_the_force_through_b():
    """``B_c d = F / m`` in the velocity rows of (3.15), for the thesis' and another vehicle."""
    from lossympc.models.wind import steady_force_input

    for params in (qd.QuadrotorParams(), qd.QuadrotorParams(mass=0.5, K_T=0.9)):
        F = np.array([1.5, -2.0, 0.7])
        d = steady_force_input(F, params)
        _, Bc = qd.linear_continuous(params)
        acc = (Bc @ d)[[1, 3, 5]]
        np.testing.assert_allclose(acc, F / params.mass, rtol=1e-12)
