"""The optimized episode loop gives, bit for bit, what a plain closed loop gives for the same
seed; ``run_many`` equals ``run`` episode by episode; the faster stream construction is
``SeedSequence([seed, episode]).spawn(4)``."""

from __future__ import annotations

import numpy as np
import pytest

from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import STREAMS, EpisodeRunner, episode_rngs

GAINS = ["design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]"]
TIMINGS = ("solve_time", "step_time")


def reference_episode(runner: EpisodeRunner, seed: int, episode: int) -> dict:
    """The closed loop of lossympc.sim.linear written plainly (allocating, no views)."""
    seq = np.random.SeedSequence([seed, episode])
    rngs = dict(zip(STREAMS, (np.random.default_rng(s) for s in seq.spawn(4)), strict=True))
    steps = runner.steps
    s_ok = runner.sensor.sample(steps, rngs["sensor"])
    a_ok = runner.actuator.sample(steps, rngs["actuator"])
    w = runner.w_sampler.sample(rngs["w"], steps)
    v = runner.v_sampler.sample(rngs["v"], steps) if runner.output_feedback else None
    ctrl, buf = runner.controller, runner.buffer
    ctrl.reset(runner.xhat0)
    buf.reset()
    x = runner.x0.copy()
    rec = {k: [] for k in ("x", "xhat", "xbar", "u", "y", "u_source", "feasible", "status")}
    for k in range(steps):
        y = runner.C @ x + v[k] if runner.output_feedback else x.copy()
        packet = ctrl.step(y if s_ok[k] else None)
        rec["xhat"].append(ctrl.xhat.copy())
        u, src = buf.step(packet if a_ok[k] else None)
        ctrl.applied(u, src)
        for name, value in (("x", x), ("xbar", ctrl.xbar.copy()), ("u", u), ("y", y),
                            ("u_source", str(src)), ("feasible", ctrl.feasible),
                            ("status", ctrl.status)):  # fmt: skip
            rec[name].append(value)
        x = runner.A @ x + runner.B @ u + w[k]
    out = {k: np.array(v) for k, v in rec.items()}
    out.update(x_final=x, xhat_final=ctrl.xhat.copy(), y_received=s_ok, u_received=a_ok)
    return out


CASES = {
    # output feedback with dropouts on both links (observer, buffer, terminal law)
    "dropout-output-feedback": ("thesis-ch2", GAINS),
    # state feedback, with long dropouts so the buffer runs into the terminal law
    "tube-lossy": ("mayne2005-tube", ["network.actuator={model='bounded', tau=1, T=12, p=1.0}",
                                      "network.sensor={model='bounded', tau=1, T=4}"]),
    # 'worst' disturbances (vertices), output-feedback tube MPC
    "output-feedback-tube-worst": ("thesis-ch2", [*GAINS, "scheme='output-feedback-tube'",
                                                  "simulation.disturbance='worst'"]),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def runner(request):
    name, overrides = CASES[request.param]
    problem = load_problem(name, overrides)
    return EpisodeRunner(problem.scenario, problem.design())


def test_loop_matches_a_plain_closed_loop_bit_for_bit(runner):
    for episode in (0, 7, 31):
        got = runner.run(5, episode)
        ref = reference_episode(runner, 5, episode)
        for name, want in ref.items():
            np.testing.assert_array_equal(got[name], want, err_msg=name)
        assert got["u_source"].dtype == np.dtype("<U8")
        assert got["x"].shape == (runner.steps, runner.n)
        assert np.all(got["step_time"] > 0) and np.all(got["solve_time"] >= 0)


def test_run_many_equals_run_episode_by_episode(runner):
    many = runner.run_many(2, [4, 0, 9])
    np.testing.assert_array_equal(many["episode"], [4, 0, 9])
    for e, episode in enumerate((4, 0, 9)):
        one = runner.run(2, episode)
        for name, value in one.items():
            if name in ("seed", "episode") or name in TIMINGS:
                continue
            np.testing.assert_array_equal(many[name][e], value, err_msg=name)
            assert many[name].dtype == value.dtype or name == "status", name
    assert runner.run_many(2, [])["x"].shape == (0, runner.steps, runner.n)


def test_episode_rngs_are_the_spawned_streams():
    for seed, episode in ((0, 0), (3, 17), (2**40, 5)):
        got = episode_rngs(seed, episode)
        spawned = np.random.SeedSequence([seed, episode]).spawn(4)
        for name, child in zip(STREAMS, spawned, strict=True):
            np.testing.assert_array_equal(got[name].random(5),
                                          np.random.default_rng(child).random(5))


def test_chunk_summary_and_dataset_from_arrays_match_the_episode_path(runner):
    import pandas as pd

    from lossympc.sim.results import (
        dataset_from_arrays,
        episodes_dataset,
        summarize,
        summary_from_arrays,
    )

    sc, design = runner.scenario, runner.design
    arrays = runner.run_many(1, range(3, 9))
    ds = dataset_from_arrays(arrays, sc, design, 1)
    ref = episodes_dataset([runner.run(1, i) for i in range(3, 9)], sc, design, 1)
    for name in ref.data_vars:
        if name not in TIMINGS:
            np.testing.assert_array_equal(ds[name].values, ref[name].values, err_msg=name)
    assert repr(ds.attrs) == repr(ref.attrs) and list(ds.coords) == list(ref.coords)
    pd.testing.assert_frame_equal(summary_from_arrays(arrays, sc, design, 1), summarize(ds))
