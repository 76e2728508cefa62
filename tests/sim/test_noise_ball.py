"""``simulation.noise``: w and v from the scenario's boxes (default) or from the largest
2-norm ball inside each set, the thesis' ``||w|| <= 0.001``, ``||v|| <= 0.01`` (issue 9).
"""

from __future__ import annotations

import numpy as np
import pytest

from lossympc.control.design import design_from_scenario
from lossympc.scenarios import load_scenario
from lossympc.scenarios.build import scenario_from_arrays
from lossympc.sets.polytope import Polytope
from lossympc.sim.linear import (
    EpisodeRunner,
    SetSampler,
    SimulationError,
    episode_rngs,
    simulate,
)

# Draws of episode 7 of seed 3 for thesis-ch2's W and V, taken with the sampler as it was
# before simulation.noise existed (main at 74dd037): the default must not change a bit.
W_BEFORE = [[-0.0005475349874508355, -0.00019156781958981118],
            [0.0004816508888143469, -0.0005267493056133936],
            [0.00020318051519086942, 0.0005365616720216359],
            [0.0008223095619515214, 0.0008618818242942241]]  # fmt: skip
V_BEFORE = [[0.00018548543641439506], [0.0017800029380112426], [0.008515219776513592],
            [0.005083544108922741]]  # fmt: skip


def _implied_w(sc, ds) -> np.ndarray:
    """w_k = x_{k+1} - A x_k - B u_k, from the recorded trajectory alone."""
    x = np.concatenate([ds["x"].values, ds["x_final"].values[:, None]], axis=1)
    return x[:, 1:] - x[:, :-1] @ sc.A.T - ds["u"].values @ sc.B.T


@pytest.fixture(scope="module")
def thesis():
    sc = load_scenario("thesis-ch2")
    return sc, design_from_scenario(sc)  # the design does not read simulation.noise


def test_box_default_unchanged_bit_for_bit(thesis):
    sc, d = thesis
    assert sc.noise == "box"
    for kw in ({}, {"noise": "box"}):
        r = episode_rngs(3, 7)
        w = SetSampler.from_polytope(sc.W, sc.disturbance, "sets.W", **kw).sample(r["w"], 4)
        v = SetSampler.from_polytope(sc.V, sc.disturbance, "sets.V", **kw).sample(r["v"], 4)
        assert w.tolist() == W_BEFORE and v.tolist() == V_BEFORE
    # a whole episode: the key written out gives the same run as the key left out, and the
    # plant saw exactly the draws above
    sc_box = load_scenario("thesis-ch2", ["simulation.noise=box"])
    ep = EpisodeRunner(sc, d).run(3, 7)
    ep_box = EpisodeRunner(sc_box, d).run(3, 7)
    for name in ("x", "x_final", "xhat", "xbar", "u", "y"):
        np.testing.assert_array_equal(ep[name], ep_box[name], err_msg=name)
    x = np.vstack([ep["x"], ep["x_final"]])
    w_seen = x[1:] - x[:-1] @ sc.A.T - ep["u"] @ sc.B.T
    np.testing.assert_allclose(w_seen[:4], W_BEFORE, rtol=0, atol=1e-15)
    np.testing.assert_allclose(ep["y"][:4] - ep["x"][:4] @ sc.C.T, V_BEFORE, rtol=0, atol=1e-15)
    # the reason for the option: the box's corners exceed the thesis' ball
    ds, _ = simulate(sc, 4, 0, design=d)
    assert ds.attrs["noise"] == "box"
    assert np.linalg.norm(_implied_w(sc, ds), axis=-1).max() > 1e-3


def test_ball_run_respects_the_thesis_radius(thesis):
    _, d = thesis
    sc = load_scenario("thesis-ch2", ["simulation.noise=ball"])
    ds, s = simulate(sc, 6, 0, design=d)
    assert ds.attrs["noise"] == "ball"
    nw = np.linalg.norm(_implied_w(sc, ds), axis=-1)
    assert nw.max() <= 1e-3 * (1 + 1e-9) and nw.max() > 0.9e-3
    v = ds["y"].values - ds["x"].values @ sc.C.T
    assert np.abs(v).max() <= 1e-2 * (1 + 1e-9) and np.abs(v).max() > 0.9e-2
    assert (s["max_state_excess"] == 0).all() and (s["dev_outside_S"] == 0).all()


def _check_uniform_ball(smp: SetSampler, c: np.ndarray, r: float, P: Polytope, n: int) -> None:
    z = smp.sample(np.random.default_rng(5), n)
    d = z.shape[1]
    dist = np.linalg.norm(z - c, axis=1)
    assert dist.max() <= r * (1 + 1e-12)  # inside the ball ...
    assert P.contains_points(z).all()  # ... hence inside the set
    assert dist.max() > 0.995 * r  # fills it up to its boundary
    # uniform in volume: P(|z - c| <= r/2) = 2^-d, P(<= 0.9 r) = 0.9^d (binomial 5 sigma)
    for q in (0.5, 0.9):
        p = q**d
        assert abs(np.mean(dist <= q * r) - p) < 5 * np.sqrt(p * (1 - p) / n), (q, d)
    # no preferred direction
    assert np.all(np.abs(np.mean(z - c, axis=0)) < 5 * r / np.sqrt(n))


def test_ball_of_a_box_is_the_thesis_ball():
    W = Polytope.from_box([-1e-3, -1e-3], [1e-3, 1e-3])
    smp = SetSampler.from_polytope(W, "uniform", noise="ball")
    np.testing.assert_array_equal(smp.center, [0.0, 0.0])
    assert smp.radius == 1e-3
    _check_uniform_ball(smp, np.zeros(2), 1e-3, W, 20_000)


def test_ball_of_a_rotated_shifted_4d_polytope():
    """A rotated, shifted 4-D cube written in H-form (not axis-aligned, so the Chebyshev LP
    is used): its largest ball is centred at the cube's centre with the half-width."""
    rng = np.random.default_rng(1)
    Qr, _ = np.linalg.qr(rng.standard_normal((4, 4)))
    mid, half = np.array([2.0, -1.0, 0.5, 3.0]), 1.5
    cube = Polytope.from_box(mid - half, mid + half)
    P = Polytope(cube.A @ Qr.T, cube.b)  # {Qr z : z in cube}
    smp = SetSampler.from_polytope(P, "uniform", "sets.W", noise="ball")
    np.testing.assert_allclose(smp.center, Qr @ mid, atol=1e-7)
    assert smp.radius == pytest.approx(half, abs=1e-7)
    _check_uniform_ball(smp, Qr @ mid, smp.radius, P, 40_000)


def test_worst_in_a_ball_is_on_its_sphere():
    V = Polytope.from_box([-0.01, -0.02, -0.01], [0.01, 0.02, 0.01])  # unequal: r = 0.01
    smp = SetSampler.from_polytope(V, "worst", noise="ball")
    z = smp.sample(np.random.default_rng(2), 5000)
    np.testing.assert_allclose(np.linalg.norm(z, axis=1), 0.01, rtol=1e-12)
    assert np.all(np.abs(z.mean(axis=0)) < 5 * 0.01 / np.sqrt(5000))


def test_bad_noise_values_are_refused():
    flat = Polytope.from_box([-1.0, 0.0], [1.0, 0.0])
    with pytest.raises(SimulationError, match="sets.W is flat.*noise = 'box'"):
        SetSampler.from_polytope(flat, "uniform", "sets.W", noise="ball")
    with pytest.raises(SimulationError, match="noise must be 'box' or 'ball'"):
        SetSampler.from_polytope(flat, "uniform", noise="sphere")


def test_builder_passes_noise_on():
    A = np.array([[1.1, 0.2, 0.0], [0.0, 0.9, 0.3], [0.1, 0.0, 0.8]])  # coupled, unstable
    B = np.array([[0.0], [0.0], [1.0]])
    sc = scenario_from_arrays(A, B, scheme="nominal", W=(-1e-3 * np.ones(3), 1e-3 * np.ones(3)),
                              X=(-np.ones(3), np.ones(3)), U=([-1.0], [1.0]), Q=np.eye(3),
                              R=np.eye(1), N=5, x0=[0.1, 0.0, 0.0], noise="ball")  # fmt: skip
    assert sc.noise == "ball" and sc.raw["simulation"]["noise"] == "ball"
    ds, _ = simulate(sc, 3, 0)
    nw = np.linalg.norm(_implied_w(sc, ds), axis=-1)
    assert nw.max() <= 1e-3 * (1 + 1e-9)
