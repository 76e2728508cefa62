"""The lagged outer model (issue 14): the translational dynamics seen through the closed
sliding-mode attitude loop, checked against the simulator's own inner loop and plant."""

import numpy as np
import pytest

from lossympc.control.attitude import AttitudeReference, SlidingModeAttitude
from lossympc.control.inner_loop_model import (
    InnerLoopModel,
    lag_measurement,
    lagged_outer_model,
)
from lossympc.models import quadrotor as quad
from lossympc.models.quadrotor import linear_discrete
from lossympc.models.wind import steady_force_input


def fly_commands(commands, ratio, mode, d_force, h=0.02):
    """The cascade of lossympc.sim.quadrotor.simulate ("smc" mode) for a command sequence:
    returns the lagged states at the outer updates (before each command) and after the last."""
    p = quad.QuadrotorParams()
    inner, ref = SlidingModeAttitude(), AttitudeReference(mode)
    x, prev, out = np.zeros(12), None, []
    for k, u in enumerate(commands):
        T, q = quad.linear_input_to_plant(u, 0.0, p)
        ref.update(k * ratio * h, q)
        prev = u[:2] if prev is None else prev
        out.append(lag_measurement(x, prev))
        for j in range(ratio):
            t = (k * ratio + j) * h
            tau = inner.torque(x[6:9], x[9:12], *ref(t))
            x = quad.step(x, np.array([T, *tau]), h, d_force, None, t0=t, params=p)
        prev = u[:2]
    out.append(lag_measurement(x, prev))
    return np.array(out)


@pytest.mark.parametrize("ratio, mode", [(1, "ramp"), (3, "ramp"), (2, "hold")])
@pytest.mark.parametrize("axis", [0, 1, 2])  # theta^r alone (x), phi^r alone (y), u_T alone
def test_lagged_model_reproduces_the_sliding_mode_loop_on_one_axis(ratio, mode, axis):
    """One input channel at a time the linearisation is exact up to ``sin q ~ q`` (no Euler
    coupling, no gyroscopic term; z not compared under a tilt): with a steady force in the
    disturbance channel the model must match the plant to 1e-3; a wrong ramp, sign, hold,
    ratio or disturbance map fails (the attitude is off by 0.05 rad or more then)."""
    rng = np.random.default_rng(ratio + 10 * axis)
    cmds = np.zeros((6, 3))
    cmds[:, axis] = rng.uniform(-0.2, 0.2, 6)
    F = np.array([0.5, -0.4, 0.2])  # N, world frame
    zs = fly_commands(cmds, ratio, mode, d_force=F)
    A, B, Bd = lagged_outer_model(0.02 * ratio, InnerLoopModel(reference_mode=mode))
    d = steady_force_input(F)
    # a tilt costs vertical thrust (T cos q), a second-order effect the model leaves to d_T
    rows = list(range(12)) if axis == 2 else [0, 1, 2, 3, 6, 7, 8, 9, 10, 11]
    for k in range(len(cmds)):
        pred = A @ zs[k] + B @ cmds[k] + Bd @ d
        np.testing.assert_allclose(pred[rows], zs[k + 1][rows], atol=1e-3, rtol=0)
    assert np.abs(zs[1:, 6:10]).max() > 0.05 or axis == 2  # the attitude really moved


def test_lagged_model_without_lag_limit_is_the_thesis_model():
    """With a very fast inner loop the attitude follows its (held) reference almost at once and
    the translational part of the lagged model tends to (3.21); the disturbance, which acts
    without lag, enters as B of (3.21) exactly."""
    A, B, Bd = lagged_outer_model(0.1, InnerLoopModel(lam=2e3, c=4e3, inner_dt=1e-4,
                                                      reference_mode="hold"))  # fmt: skip
    A21, B21 = linear_discrete(0.1)
    np.testing.assert_allclose(A[:6, :6], A21, atol=1e-9)
    # what is left is the loop's lag, 1/lam + 1/c = 0.75 ms of the 0.1 s period: 0.75 %
    # of the velocity entry, 1.5 % of the position entry
    np.testing.assert_allclose(B[:6], B21, rtol=0.02, atol=1e-12)
    assert not np.allclose(B[:6], B21, rtol=1e-3)
    np.testing.assert_allclose(Bd[:6], B21, atol=1e-9)


def test_lagged_model_rejects_bad_periods_and_options():
    with pytest.raises(ValueError, match="whole multiple"):
        lagged_outer_model(0.03, InnerLoopModel(inner_dt=0.02))
    with pytest.raises(ValueError, match="reference_mode"):
        InnerLoopModel(reference_mode="spline")
    with pytest.raises(ValueError, match="lam"):
        InnerLoopModel(lam=-1.0)
