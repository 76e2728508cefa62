"""Offset-free outer loop on the quadrotor's nonlinear plant (issue 14).

The plant is the rigid body (3.9)-(3.10) with the sliding-mode attitude loop (``attitude =
"smc"``, 50 Hz), hovering at the origin in a steady 5 N wind force ``(4, -3, 0)`` N (no
gusts), the thesis' weights ``Q = 10 I``, ``R = 0.001 I``.  The outer loop runs at 10 Hz
(ratio 5, as in section 3.4.3 and in every flight stack: the position loop slower than the
attitude loop; docs/decisions.md "Steady wind on the sliding-mode plant").  Measured (6 s
flights, mean over the last second): without offset-free action nominal 0.21 m, tube 0.20 m;
with it 0.006 m and 0.005 m.  At ratio 1 (outer 50 Hz) the same weights make the horizontal velocity
loop deadbeat (LQR x-gain 5.0 rad/m): the plain offset is then only |d| / K_x = 0.039 m
(tube) and 0.093 m (nominal), and Bounded(2, 3) dropouts destabilize that loop in 3 of 10
patterns whatever the estimator's prediction model (docs/decisions.md).
"""

import functools

import numpy as np
import pytest

from lossympc.control.inner_loop_model import InnerLoopModel
from lossympc.control.quadrotor_outer import HoverReference, make_outer
from lossympc.models.quadrotor import QuadrotorLimits, QuadrotorParams
from lossympc.models.wind import steady_force_input
from lossympc.network.channels import Bounded
from lossympc.sim.quadrotor import INNER_DT, simulate

FORCE = np.array([4.0, -3.0, 0.0])  # N, world frame
BOUND = 0.3  # tube disturbance bound and estimate clip (input units)
RATIO = 5  # outer 10 Hz, inner 50 Hz


@functools.cache
def outer_for(scheme, offset_free, ratio=RATIO, max_loss=0, lag=False):
    """Designs are cached: simulate() resets the controller (plans, estimator) per flight."""
    opts = dict(offset_free=True, disturbance_bound=BOUND, sensor_max_loss=max_loss,
                attitude_lag=InnerLoopModel() if lag else None) if offset_free else {}
    return make_outer(scheme, INNER_DT * ratio, wind_bound=BOUND, **opts)


@functools.cache
def fly(scheme, offset_free, ratio=RATIO, duration=6.0):
    return simulate(outer_for(scheme, offset_free, ratio), HoverReference(), duration=duration,
                    ratio=ratio, attitude="smc", wind_force=FORCE)  # fmt: skip


def last_second_error(ds):
    t = ds["t"].values
    sel = t >= t[-1] - 1.0 + 1e-9
    return float(np.linalg.norm(ds["p"].values[sel], axis=1).mean())


def within_limits(ds, lim=None):
    lim, par = lim or QuadrotorLimits(), QuadrotorParams()
    eul = ds["euler_ref"].values
    T = ds["thrust"].values
    lo, hi = lim.thrust_box(par)
    ok_u = (np.abs(eul[:, 0]) <= lim.angle_ref[0] + 1e-9).all() and \
        (np.abs(eul[:, 1]) <= lim.angle_ref[1] + 1e-9).all() and \
        ((T >= lo - 1e-9) & (T <= hi + 1e-9)).all()
    ok_x = (np.abs(ds["p"].values) <= 100).all() and (np.abs(ds["v"].values) <= 10).all()
    return bool(ok_u and ok_x)


@pytest.mark.parametrize("scheme", ["nominal", "tube"])
def test_offset_free_removes_the_steady_wind_offset_on_the_nonlinear_plant(scheme):
    plain, free = fly(scheme, False), fly(scheme, True)
    e_plain, e_free = last_second_error(plain), last_second_error(free)
    assert e_plain >= 0.1  # issue 14: >= 0.1 m without
    assert e_free <= 0.02
    # the estimate converges to the force's input-channel equivalent (x and y channels;
    # z also absorbs the thrust lost to the tilt, a model error of (3.21))
    d = steady_force_input(FORCE)
    assert np.allclose(free["d_hat"].values[-1, :2], d[:2], rtol=0.05)
    assert np.isnan(plain["d_hat"].values).all()
    for ds in (plain, free):
        assert np.isnan(ds.attrs["diverged_time"]) and within_limits(ds)
        if scheme == "tube":
            assert ds["feasible"].values[ds["outer_update"].values].all()


def test_at_ratio_one_the_plain_offset_is_the_stiff_gains_static_offset():
    """Outer loop at 50 Hz: offset-free action still removes the offset, but without it the
    tube sits at the LQR gain's static offset ``|(d_x / K_x, d_y / K_y)|`` (inside Z its
    nominal plan is zero and ``u = K x``), 0.039 m at 5 N; the nominal scheme (no terminal
    cost, 0.4 s horizon) holds less stiffly.  Fails if the tube's offset had another cause."""
    tube = outer_for("tube", False, 1)
    d = steady_force_input(FORCE)
    static = float(np.hypot(d[0] / tube.K[0, 0], d[1] / tube.K[1, 2]))
    assert 0.035 < static < 0.045
    e_tube = last_second_error(fly("tube", False, 1))
    e_nom = last_second_error(fly("nominal", False, 1))
    assert e_tube == pytest.approx(static, rel=0.1)
    assert 0.02 < e_tube < e_nom < 0.1
    for scheme in ("nominal", "tube"):
        assert last_second_error(fly(scheme, True, 1)) <= 0.02


@pytest.mark.parametrize("seed", range(10))
def test_offset_free_with_bounded_sc_dropouts_on_the_sliding_mode_plant(seed):
    """Bounded(2, 3) S-C dropouts (up to 3 lost outer packets, 0.3 s, in a row) on the
    sliding-mode plant at ratio 5, nominal scheme, estimator predicting with the attitude
    loop's lag (lossympc.control.inner_loop_model): every pattern converges (measured: last
    second 0.009-0.018 m).  At ratio 1 the thesis' deadbeat velocity gain diverges in 3 to 6
    of 10 seeded patterns whichever prediction the estimator uses (module docstring)."""
    sensor = Bounded(2, 3).sample(60, np.random.default_rng(seed))
    lost = ~sensor
    assert lost.mean() > 0.25
    assert any(lost[i : i + 3].all() for i in range(len(lost) - 2))  # 3 in a row occur
    ds = simulate(outer_for("nominal", True, lag=True), HoverReference(), duration=6.0,
                  ratio=RATIO, attitude="smc", wind_force=FORCE, sensor=sensor)  # fmt: skip
    assert not ds["received"].values.all()
    assert np.isnan(ds.attrs["diverged_time"]) and within_limits(ds)
    assert last_second_error(ds) <= 0.05
    assert np.allclose(ds["d_hat"].values[-1, :2], steady_force_input(FORCE)[:2], rtol=0.05)


@pytest.mark.parametrize("seed", [0, 3, 4])
def test_offset_free_tube_with_bounded_sc_dropouts_keeps_its_guarantee(seed):
    """Linear plant (3.21) (perfect attitude), where the tube's guarantee applies: a steady
    force plus gusts inside the design bound, S-C packets dropped by Bounded(2, 3); the tube
    covers 3 lost steps."""
    from lossympc.models.wind import WindGust

    force = np.array([0.4, -0.3, 0.0])  # N: d = (0.0156, 0.0117, 0)
    w = 0.03  # design bound on |d_j|: steady part plus gusts
    gust = WindGust.sample(np.random.default_rng(seed), 0.0, input_bound=0.01,
                           M1=np.zeros((1, 3)), M2=np.zeros((3, 3)), M_lin=np.eye(3))
    assert np.all(np.abs(steady_force_input(force)) + gust.envelope()[2] <= w + 1e-12)
    sensor = Bounded(2, 3).sample(400, np.random.default_rng(seed))
    assert (~sensor).mean() > 0.25
    # attitude limit 0.4 rad: the first moves use up to 0.35 rad of it (an active tightening)
    lim = QuadrotorLimits(angle_ref=(0.4, 0.4, 2.0))
    outer = make_outer("tube", 0.02, wind_bound=w, offset_free=True, disturbance_bound=w,
                       sensor_max_loss=3, limits=lim)  # fmt: skip
    ds = simulate(outer, HoverReference(), duration=8.0, p0=(0.12, 0.08, 0.0),
                  attitude="perfect", wind=gust, wind_force=force, sensor=sensor)  # fmt: skip
    upd = ds["outer_update"].values
    assert ds["feasible"].values[upd].all() and within_limits(ds, lim)
    assert np.abs(ds["euler_ref"].values[:, :2]).max() > 0.3
    assert last_second_error(ds) <= 0.05
    # converged: the estimate's last-second mean is the steady part within the gust bound
    t = ds["t"].values
    dh = ds["d_hat"].values[t >= t[-1] - 1.0 + 1e-9].mean(axis=0)
    assert np.all(np.abs(dh - steady_force_input(force)) <= 0.01)


def test_tube_for_lost_steps_grows_w_and_can_fail_cleanly():
    from lossympc.control.design import DesignError

    small = make_outer("tube", 0.02, wind_bound=0.02, offset_free=True, sensor_max_loss=3)
    base = make_outer("tube", 0.02, wind_bound=0.02, offset_free=True)
    # W for 3 lost steps holds the 0-loss W (and is larger)
    assert small.W.G.shape[1] == 4 * base.W.G.shape[1]
    with pytest.raises(DesignError, match="does not fit"):
        make_outer("tube", 0.02, wind_bound=BOUND, offset_free=True, sensor_max_loss=3)


def test_dropouts_without_an_estimator_are_refused():
    outer = make_outer("nominal", 0.02)
    with pytest.raises(ValueError, match="offset_free"):
        simulate(outer, HoverReference(), duration=0.1, sensor=np.zeros(5, dtype=bool))
    with pytest.raises(ValueError, match="offset_free"):
        make_outer("lyapunov", 0.02, offset_free=True)
    with pytest.raises(ValueError, match="sensor_max_loss"):
        make_outer("tube", 0.02, wind_bound=0.1, sensor_max_loss=2)
    with pytest.raises(ValueError, match="disturbance_bound"):
        make_outer("nominal", 0.02, offset_free=True, disturbance_bound=5.0)
    with pytest.raises(ValueError, match="attitude_lag needs offset_free"):
        make_outer("nominal", 0.02, attitude_lag=InnerLoopModel())
    with pytest.raises(ValueError, match="whole multiple"):
        make_outer("nominal", 0.03, offset_free=True, attitude_lag=InnerLoopModel())
