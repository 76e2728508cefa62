"""Disturbance model, intermittent disturbance observer and target (offset-free MPC)."""

import numpy as np
import pytest
from scipy.signal import cont2discrete

from lossympc.control.design import dlqr
from lossympc.estimation.disturbance import (
    DisturbanceModel,
    DisturbanceModelError,
    DisturbanceObserver,
    SteadyStateTarget,
    check_detectable,
    input_disturbance_gain,
    kalman_gain,
    pole_gain,
)
from lossympc.network.channels import Bounded, respects_bounds


def coupled_plant():
    """4 states, 2 inputs, 2 outputs; open-loop unstable, non-normal, cross-coupled."""
    Ac = np.array([[0.0, 1.0, 0.0, 0.0],
                   [2.0, -0.1, 0.5, 0.0],
                   [0.0, 0.0, 0.0, 1.0],
                   [0.3, 0.0, -1.0, -0.2]])
    Bc = np.array([[0.0, 0.0], [1.0, 0.2], [0.0, 0.0], [-0.3, 1.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    A, B, *_ = cont2discrete((Ac, Bc, C, np.zeros((2, 2))), 0.05)
    return A, B, C


def test_detectability_checks_both_conditions():
    A, B, C = coupled_plant()
    check_detectable(A, C, B, np.zeros((2, 2)))  # input disturbance: fine
    # output that misses the unstable mode pair: (A, C) not detectable
    with pytest.raises(DisturbanceModelError, match="not detectable"):
        check_detectable(A, np.array([[0.0, 0.0, 0.0, 0.0]]), B[:, :1], np.zeros((1, 1)))
    # two disturbances with the same steady effect on y: rank condition fails
    Bd = np.hstack([B[:, :1], B[:, :1]])
    with pytest.raises(DisturbanceModelError, match="rank"):
        DisturbanceModel(A, B, C, Bd)
    with pytest.raises(DisturbanceModelError, match="n_d <= n_y"):
        DisturbanceModel(A, B, C, np.eye(4)[:, :3])


def test_pole_gain_places_the_augmented_error_poles():
    A, B, C = coupled_plant()
    model = DisturbanceModel(A, B, C, B)
    poles = [0.5, 0.55, 0.6, 0.65, 0.7, 0.75]
    obs = DisturbanceObserver(model, pole_gain(model, poles))
    assert np.allclose(np.sort(np.linalg.eigvals(obs.A1).real), poles, atol=1e-6)
    assert np.allclose(obs.A1, model.Aa + obs.L @ model.Ca)  # (2.6) form, L = -Aa M
    with pytest.raises(DisturbanceModelError, match="spectral radius"):
        DisturbanceObserver(model, np.zeros((6, 2)))


@pytest.mark.parametrize("gain", ["kalman", "poles"])
def test_observer_estimates_a_constant_disturbance_through_bounded_dropouts(gain):
    A, B, C = coupled_plant()
    model = DisturbanceModel(A, B, C, B)
    M = (kalman_gain(model, 1e-4, 1e-3, 1e-4) if gain == "kalman"
         else pole_gain(model, [0.6, 0.62, 0.64, 0.66, 0.68, 0.7]))
    obs = DisturbanceObserver(model, M)
    rng = np.random.default_rng(3)
    received = Bounded(2, 3).sample(400, rng)
    assert respects_bounds(received, 2, 3) and (~received).sum() > 80
    d = np.array([0.4, -0.25])
    K = dlqr(A, B, np.eye(4), np.eye(2))[0]  # stabilizing feedback on the estimate
    x, z = np.array([0.2, 0.0, -0.1, 0.0]), obs.initial(np.zeros(4))
    for k in range(400):
        z = obs.correct(z, C @ x if received[k] else None)
        u = K @ z[:4] + rng.normal(0, 0.05, 2)
        x = A @ x + B @ (u + d)
        z = obs.predict(z, u)
    assert np.allclose(z[4:], d, atol=1e-6)
    assert np.allclose(z[:4], x, atol=1e-6)


def test_lost_step_is_predict_only():
    A, B, C = coupled_plant()
    model = DisturbanceModel(A, B, C, B)
    obs = DisturbanceObserver(model, kalman_gain(model, 1e-4, 1e-3, 1e-4))
    z = np.arange(6.0)
    assert np.array_equal(obs.correct(z, None), z)
    assert np.allclose(obs.predict(z, [1.0, 2.0]), model.Aa @ z + model.Ba @ [1.0, 2.0])


def test_target_removes_the_offset_on_a_coupled_plant():
    A, B, C = coupled_plant()
    model = DisturbanceModel(A, B, C, B)
    obs = DisturbanceObserver(model, pole_gain(model, [0.5, 0.52, 0.54, 0.56, 0.58, 0.6]))
    target = SteadyStateTarget(A, B, B, C)
    K = dlqr(A, B, np.eye(4), np.eye(2))[0]
    r, d = np.array([0.3, -0.2]), np.array([0.5, 0.3])
    xs, us, sat = target(d, r)
    assert not sat
    assert np.allclose(A @ xs + B @ us + B @ d, xs) and np.allclose(C @ xs, r)
    x, z = np.zeros(4), obs.initial(np.zeros(4))
    x_plain = np.zeros(4)
    xs0, us0, _ = target(np.zeros(2), r)
    for _ in range(600):
        z = obs.correct(z, C @ x)
        xs, us, _ = target(z[4:], r)
        u = us + K @ (z[:4] - xs)
        x = A @ x + B @ (u + d)
        z = obs.predict(z, u)
        x_plain = A @ x_plain + B @ (us0 + K @ (x_plain - xs0) + d)
    assert np.abs(C @ x - r).max() < 1e-6
    assert np.abs(C @ x_plain - r).max() > 1e-2  # without the estimate: an offset


def test_target_saturates_and_says_so():
    A, B, C = coupled_plant()
    target = SteadyStateTarget(A, B, B, C, u_box=(-0.1 * np.ones(2), 0.1 * np.ones(2)))
    xs, us, sat = target(np.array([0.5, 0.0]), np.zeros(2))
    assert sat and np.all(np.abs(us) <= 0.1 + 1e-12)
    with pytest.raises(DisturbanceModelError, match="cannot all be held"):
        SteadyStateTarget(A, B[:, :1], B, C)


def test_input_disturbance_gain_pole_and_projection():
    A, B, _ = coupled_plant()
    model = DisturbanceModel(A, B, np.eye(4), B)
    obs = DisturbanceObserver(model, input_disturbance_gain(model, 0.8),
                              d_box=(-0.2 * np.ones(2), 0.2 * np.ones(2)))
    # error recursion eps+ = lam eps while every measurement arrives (constant d)
    d = np.array([0.1, -0.05])
    x, z = np.zeros(4), obs.initial(np.zeros(4))
    errs = []
    for _ in range(10):
        z = obs.correct(z, x)
        errs.append(d - z[4:])
        x = A @ x + B @ d
        z = obs.predict(z, np.zeros(2))
    errs = np.array(errs)
    assert np.allclose(errs[2:] / errs[1:-1], 0.8)
    big = obs.correct(obs.initial(np.zeros(4)), np.ones(4) * 100)
    assert np.all(np.abs(big[4:]) <= 0.2)
    with pytest.raises(DisturbanceModelError, match="C = I"):
        input_disturbance_gain(DisturbanceModel(*coupled_plant()[:2], coupled_plant()[2],
                                                coupled_plant()[1]), 0.5)
