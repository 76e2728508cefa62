"""The parts of the lock-step loop, each against the plain thing it replaces: the batch
streams against NumPy's own SeedSequence/PCG64, the batch channel and set draws against
one ``sample`` call per episode, the row-by-row plant arithmetic against a Python-float
evaluation and across batch sizes."""

from __future__ import annotations

import numpy as np
import pytest

from lossympc.network.channels import channel_from_spec, sample_batch
from lossympc.sets.polytope import Polytope
from lossympc.sim.affine import AffineMap
from lossympc.sim.linear import SetSampler
from lossympc.sim.streams import EpisodeStreams, pcg64_states


def fresh(seed: int, episode: int, stream: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([seed, episode]).spawn(4)[stream])


SEEDS = [(0, [0, 1, 2]), (7, [5, 2**32 - 1, 2**32, 2**40 + 3, 0]), (2**32, [9]),
         (2**70 + 1, [3, 2**33, 1]), (123456789, list(range(40, 0, -3)))]  # fmt: skip


@pytest.mark.parametrize(("seed", "episodes"), SEEDS)
def test_pcg64_states_are_numpys(seed, episodes):
    states = pcg64_states(seed, episodes)
    for e, row in zip(episodes, states, strict=True):
        for j, (state, inc) in enumerate(row):
            ref = np.random.PCG64(np.random.SeedSequence([seed, e], spawn_key=(j,))).state
            assert (state, inc) == (ref["state"]["state"], ref["state"]["inc"]), (seed, e, j)


def test_reseeded_generators_draw_what_fresh_ones_draw():
    streams = EpisodeStreams()
    episodes = [4, 0, 2**33, 17]
    streams.prepare(9, episodes)
    for j in range(4):
        for e, g in zip(episodes, streams.each(j), strict=True):
            ref = fresh(9, e, j)
            # uint32-buffered integers, doubles, geometric, normals: every kind of draw
            np.testing.assert_array_equal(g.integers(7, size=5), ref.integers(7, size=5))
            np.testing.assert_array_equal(g.random(3), ref.random(3))
            np.testing.assert_array_equal(g.geometric(0.4, 9), ref.geometric(0.4, 9))
            np.testing.assert_array_equal(g.standard_normal(3), ref.standard_normal(3))
    assert list(streams.each(2, 1, 3)) == [streams.generators[2]] * 2


CHANNELS = [
    {"model": "bounded", "tau": 2, "T": 3},
    {"model": "bounded", "tau": 1, "T": 4, "p": 0.9},
    {"model": "bounded", "tau": 1, "T": 2, "p": 1.0},
    {"model": "bounded", "tau": 3, "T": 0},
    {"model": "bernoulli", "p": 0.3},
    {"model": "gilbert-elliott", "p": 0.6, "q": 0.7},
    {"model": "none"},
    {"model": "dos", "start": 3, "duration": 2, "period": 7},
]


@pytest.mark.parametrize("spec", CHANNELS, ids=lambda s: s["model"])
@pytest.mark.parametrize("steps", [0, 1, 50, 129, 300])  # 129, 300: beyond one chunk
def test_sample_batch_equals_one_sample_per_episode(spec, steps):
    ch = channel_from_spec(spec)
    got = sample_batch(ch, steps, (fresh(3, e, 0) for e in range(6)))
    assert got.shape == (6, steps) and got.dtype == bool
    for e in range(6):
        np.testing.assert_array_equal(got[e], ch.sample(steps, fresh(3, e, 0)), err_msg=str(e))
    assert sample_batch(ch, steps, iter(())).shape == (0, steps)


@pytest.mark.parametrize("mode", ["uniform", "worst"])
@pytest.mark.parametrize("noise", ["box", "ball"])
@pytest.mark.parametrize("shape", ["box", "polytope"])
def test_set_sampler_batch_equals_one_sample_per_episode(mode, noise, shape):
    if shape == "box":
        P = Polytope.from_box([-1.0, -2.0, 0.5], [1.0, 0.0, 0.7])
    else:
        P = Polytope(np.array([[1.0, 1, 0], [-1, 0, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]),
                     np.array([1.0, 0.2, 0.3, 0.1, 0.1]))  # fmt: skip
    s = SetSampler.from_polytope(P, mode, noise=noise)
    out = np.full((5, 20, 3), np.nan)
    s.sample_batch((fresh(1, e, 2) for e in range(4)), 20, out)
    for e in range(4):
        np.testing.assert_array_equal(out[e], s.sample(fresh(1, e, 2), 20))
    assert np.isnan(out[4]).all()  # rows past the generators are left alone


def test_affine_map_is_the_fixed_order_sum_and_independent_of_the_batch():
    rng = np.random.default_rng(0)
    M1, M2 = rng.standard_normal((5, 6)), rng.standard_normal((5, 3))
    f = AffineMap(M1, M2)
    a, b, c = rng.standard_normal((9, 6)), rng.standard_normal((9, 3)), rng.standard_normal((9, 5))
    want = np.empty((9, 5))
    for r in range(9):
        for i in range(5):
            acc = float(M1[i, 0]) * float(a[r, 0])
            for j in range(1, 6):
                acc += float(M1[i, j]) * float(a[r, j])
            for j in range(3):
                acc += float(M2[i, j]) * float(b[r, j])
            want[r, i] = acc + float(c[r, i])
    for rows in (1, 2, 5, 9):
        out, tmp = np.empty((rows, 5)), np.empty((rows, 5))
        f.rows(a[:rows], b[:rows], c[:rows], out, tmp)
        np.testing.assert_array_equal(out, want[:rows], err_msg=str(rows))
    one = np.empty(5)
    for r in range(9):
        f.one(a[r], b[r], c[r], one)
        np.testing.assert_array_equal(one, want[r])
    g = AffineMap(M1)  # no second term (the sensor)
    out, tmp = np.empty((9, 5)), np.empty((9, 5))
    g.rows(a, None, c, out, tmp)
    g.one(a[3], None, c[3], one)
    np.testing.assert_array_equal(out[3], one)
    np.testing.assert_allclose(out, a @ M1.T + c, rtol=1e-12, atol=1e-12)
