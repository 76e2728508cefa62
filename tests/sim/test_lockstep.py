"""Episodes run in lock-step (``EpisodeRunner.run_many``, several lanes) give, bit for bit,
what a plain loop that runs one episode alone gives; an episode's values do not depend on
the batch it runs in (alone, among 7, odd lane counts, reversed order, one lane).

The reference below shares nothing with the lock-step code but the channel and set
sampling models: its own controller and buffer (``make_controller``), its own generators
(``SeedSequence([seed, i]).spawn(4)``), and the plant's documented arithmetic written
with Python floats (lossympc.sim.affine: products rounded and added left to right)."""

from __future__ import annotations

import numpy as np
import pytest
from shared_scenarios import GAINS

from lossympc.control.controllers import make_controller
from lossympc.control.design import design_from_scenario
from lossympc.models.lti import c2d_zoh, dlqr, dual_gain, spectral_radius
from lossympc.scenarios import scenario_from_arrays
from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import _VECTOR_LANES, STREAMS, EpisodeRunner

TIMINGS = ("solve_time", "step_time")


@pytest.fixture(autouse=True)
def _python_loop(monkeypatch):
    """These tests are about the Python loop's lanes (lock-step, array and row-by-row
    arithmetic); the compiled loop, which runs episodes one after another, is compared with
    the same reference in test_compiled_loop.py."""
    monkeypatch.setenv("LOSSYMPC_ENGINE", "python")


def affine(M1, a, M2, b, c):
    """``M1 a + M2 b + c``, each product rounded, added left to right (Python floats)."""
    out = []
    for i in range(len(c)):
        acc = float(M1[i][0]) * float(a[0])
        for j in range(1, len(a)):
            acc += float(M1[i][j]) * float(a[j])
        for j in range(len(b)):
            acc += float(M2[i][j]) * float(b[j])
        out.append(acc + float(c[i]))
    return np.array(out)


def reference_episode(runner: EpisodeRunner, seed: int, episode: int) -> dict:
    """One episode alone, plainly: fresh controller, buffer and generators."""
    sc, design = runner.scenario, runner.design
    rngs = dict(zip(STREAMS, (np.random.default_rng(s) for s in
                              np.random.SeedSequence([seed, episode]).spawn(4)), strict=True))
    steps, A, B, C = runner.steps, runner.A, runner.B, runner.C
    s_ok = runner.sensor.sample(steps, rngs["sensor"])
    a_ok = runner.actuator.sample(steps, rngs["actuator"])
    w = runner.w_sampler.sample(rngs["w"], steps)
    of = runner.output_feedback
    v = runner.v_sampler.sample(rngs["v"], steps) if of else None
    ctrl = make_controller(design, sc)
    buf = ctrl.make_buffer()
    ctrl.reset(runner.xhat0)
    x = runner.x0.copy()
    rec = {k: [] for k in ("x", "xhat", "xbar", "u", "y", "u_source", "feasible", "status")}
    for k in range(steps):
        y = affine(C, x, np.zeros((C.shape[0], 0)), [], v[k]) if of else x.copy()
        packet = ctrl.step(y if s_ok[k] else None)
        rec["xhat"].append(ctrl.xhat.copy())
        u, src = buf.step(packet if a_ok[k] else None)
        ctrl.applied(u, src)
        for name, value in (("x", x), ("xbar", ctrl.xbar.copy()), ("u", u), ("y", y),
                            ("u_source", str(src)), ("feasible", ctrl.feasible),
                            ("status", ctrl.status)):  # fmt: skip
            rec[name].append(value)
        x = affine(A, x, B, u, w[k])
    out = {k: np.array(v) for k, v in rec.items()}
    out.update(x_final=x, xhat_final=ctrl.xhat.copy(), y_received=s_ok, u_received=a_ok)
    return out


def coupled_problem():
    """Coupled, open-loop unstable 4-state plant, 2 inputs, 2 outputs (never in the thesis);
    lossy links both ways; worst-case disturbances 300 times the design's ``W``, so some
    OCPs are infeasible (and later ones feasible again)."""
    Ac = np.array([[0, 1, 0, 0], [0.5, -0.2, 0.3, 0], [0, 0, 0, 1], [0.2, 0, -1.0, -0.1]])
    Bc = np.array([[0, 0], [1, 0], [0, 0], [0.3, 1]])
    A, B = c2d_zoh(Ac, Bc, 0.1)
    assert spectral_radius(A) > 1
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Q, R = np.eye(4), 0.1 * np.eye(2)

    def scenario(w_half: float):
        w, v = w_half * np.ones(4), 1e-3 * np.ones(2)
        return scenario_from_arrays(
            A, B, C, scheme="dropout-output-feedback", W=(-w, w), V=(-v, v),
            X=(-3 * np.ones(4), 3 * np.ones(4)), U=(-5 * np.ones(2), 5 * np.ones(2)), Q=Q,
            R=R, N=6, K=dlqr(A, B, Q, R)[0], L=dual_gain(A, C, np.eye(4), np.eye(2)),
            sensor={"model": "bounded", "tau": 1, "T": 2},
            actuator={"model": "bounded", "tau": 1, "T": 2, "p": 0.7},
            x0=[2.5, 0.5, -2.5, 0.3], steps=25, dt=0.1, disturbance="worst",
        )  # fmt: skip

    return scenario(0.3), design_from_scenario(scenario(1e-3))


def _thesis(overrides=()):
    problem = load_problem("thesis-ch2", [*GAINS, *overrides])
    return problem.scenario, problem.design()


def _thesis_overdisturbed():
    """thesis-ch2's design, simulated with worst-case disturbances 400 times its W: some
    OCPs late in the episodes are infeasible."""
    wide = "sets.W={lower=[-0.4, -0.4], upper=[0.4, 0.4]}"
    sc = load_problem("thesis-ch2", [*GAINS, wide, "simulation.disturbance='worst'"]).scenario
    return sc, _thesis()[1]


CASES = {
    "thesis-ch2": lambda: _thesis(),
    "thesis-ch2-infeasible": _thesis_overdisturbed,
    "thesis-other-links-ball": lambda: _thesis([
        "network.sensor={model='bernoulli', p=0.3, tau=1, T=4}",
        "network.actuator={model='gilbert-elliott', p=0.5, q=0.6, tau=1, T=4}",
        "simulation.noise='ball'"]),
    "coupled-4-state": coupled_problem,
    "tube-state-feedback": lambda: (lambda p: (p.scenario, p.design()))(
        load_problem("mayne2005-tube", ["network.actuator={model='bounded', tau=1, T=12, p=1.0}",
                                        "network.sensor={model='bounded', tau=1, T=4}"])),
}


@pytest.fixture(scope="module", params=sorted(CASES))
def case(request):
    sc, design = CASES[request.param]()
    return request.param, sc, design


def assert_same(got: dict, want: dict, context: str) -> None:
    for name, value in want.items():
        if name in ("seed", "episode") or name in TIMINGS:
            continue
        np.testing.assert_array_equal(got[name], value, err_msg=f"{context}: {name}")


def test_lockstep_equals_episodes_run_alone(case):
    name, sc, design = case
    runner = EpisodeRunner(sc, design, lanes=_VECTOR_LANES)
    many = runner.run_many(11, range(2 * _VECTOR_LANES + 3))  # blocks of 8, 8, 3 lanes:
    assert len(runner._lanes) == _VECTOR_LANES  # array and row-by-row arithmetic
    for e in range(2 * _VECTOR_LANES + 3):
        ref = reference_episode(runner, 11, e)
        got = {k: v[e] for k, v in many.items()}
        assert_same(got, ref, f"{name} episode {e}")
    assert many["u_source"].dtype == np.dtype("<U8")
    assert np.all(many["step_time"] > 0) and np.all(many["solve_time"] >= 0)
    if name in ("coupled-4-state", "thesis-ch2-infeasible"):  # infeasible solves recorded
        infeasible = ~many["feasible"]
        assert 0 < infeasible.sum() < infeasible.size
        assert not np.any((many["u_source"] == "new") & infeasible)
        assert "optimal" not in set(many["status"][infeasible])
    if name == "coupled-4-state":  # and feasible again later
        assert np.any(~many["feasible"][:, :-1] & many["feasible"][:, 1:])
    if name == "thesis-ch2":  # losses on both links
        assert 0 < many["y_received"].mean() < 1 and 0 < many["u_received"].mean() < 1


def test_an_episode_does_not_depend_on_its_batch(case):
    name, sc, design = case
    alone = EpisodeRunner(sc, design).run(3, 5)
    for lanes, episodes in ((7, [0, 1, 2, 3, 4, 5, 6]), (3, [9, 5, 2, 8, 1]),
                            (9, list(range(12, 3, -1))), (11, list(range(11))),
                            (1, [5, 0]), (32, [5])):
        runner = EpisodeRunner(sc, design, lanes=lanes)
        many = runner.run_many(3, episodes)
        e = episodes.index(5)
        assert_same({k: v[e] for k, v in many.items()}, alone,
                    f"{name}, lanes {lanes}, episodes {episodes}")
        assert len(runner._lanes) == min(lanes, len(episodes))  # built only when needed


def test_one_given_controller_runs_one_lane(case):
    name, sc, design = case
    runner = EpisodeRunner(sc, design, controller=make_controller(design, sc))
    assert runner.lanes == 1
    many = runner.run_many(2, [3, 1, 4, 1, 5])
    other = EpisodeRunner(sc, design, lanes=8).run_many(2, [1, 5, 3, 4])
    for e, ep in enumerate([3, 1, 4, 1, 5]):
        j = [1, 5, 3, 4].index(ep)
        assert_same({k: v[e] for k, v in many.items()}, {k: v[j] for k, v in other.items()},
                    f"{name} episode {ep}")


def test_lanes_must_be_positive():
    sc, design = _thesis()
    from lossympc.sim.linear import SimulationError

    for bad in (0, -1, 1.5, True):
        with pytest.raises(SimulationError, match="lanes"):
            EpisodeRunner(sc, design, lanes=bad)


def test_default_lanes_are_built_as_episodes_pay_for_them():
    """One lane per _EPISODES_PER_LANE episodes of a call (a single episode builds none),
    at most DEFAULT_LANES; later calls use the lanes already built; values never change."""
    from lossympc.sim.linear import _EPISODES_PER_LANE, _VECTOR_LANES, DEFAULT_LANES

    sc, design = _thesis()
    runner = EpisodeRunner(sc, design)
    assert runner.lanes == DEFAULT_LANES
    first = runner.run_many(0, range(10))
    assert len(runner._lanes) == 1
    runner.run_many(0, range(_VECTOR_LANES * _EPISODES_PER_LANE))
    assert len(runner._lanes) == _VECTOR_LANES
    again = runner.run_many(0, range(10))  # now in lock-step, with array arithmetic
    for name, value in first.items():
        if name not in TIMINGS:
            np.testing.assert_array_equal(again[name], value, err_msg=name)
    runner.run_many(0, range(_EPISODES_PER_LANE * DEFAULT_LANES + 1))
    assert len(runner._lanes) == DEFAULT_LANES


def test_long_episodes_use_fewer_lanes_and_smaller_draw_groups(monkeypatch):
    """The scratch holds a row view per lane and step, the draws all values of a group:
    both are capped (here scaled down), with the same results."""
    import lossympc.sim.linear as linear

    sc, design = _thesis()
    want = EpisodeRunner(sc, design, lanes=1).run_many(4, range(7), steps=30)
    monkeypatch.setattr(linear, "_MAX_LANE_STEPS", 100)  # 3 lanes of 30 steps
    monkeypatch.setattr(linear, "_MAX_DRAW_VALUES", 30 * 5 * 2)  # 2 episodes per group
    runner = EpisodeRunner(sc, design, lanes=8)
    got = runner.run_many(4, range(7), steps=30)
    assert len(runner._lanes) == 3
    for name, value in want.items():
        if name not in TIMINGS:
            np.testing.assert_array_equal(got[name], value, err_msg=name)
