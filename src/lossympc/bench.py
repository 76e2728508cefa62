"""``lossympc bench``: the controller's step beside fair raw-solver baselines, and throughput.

Cases:

* ``tube-quadrotor-6state-N20``: tube MPC on the 6-state model (3.21), dt = 0.02 s,
  K = dlqr(10 I, 0.001 I), W = B·[-0.5, 0.5]^3, Table 3.2 limits, N = 20; one 300-step
  closed-loop run (:func:`quadrotor_tube_controller`, :func:`quadrotor_tube_episode`);
* ``dropout-output-feedback-thesis-ch2``: the proposed scheme on ``thesis-ch2``, 6 episodes
  of 50 steps with the scenario's lossy links.

For each case the recorded episodes are replayed: ``ours`` is our whole online step
(``ctrl.step`` + actuator buffer + ``ctrl.applied``: observer or prediction, QP, feedback,
bookkeeping) and every baseline of :mod:`lossympc.bench_baselines` solves the same
sequence of QPs (the QP parameters ``x̂_k`` our step used), each contender in its own loop,
interleaved over repetitions: ``daqp_warm`` (DAQP set up once on the same two-sided rows and
simple bounds, update + warm start), ``daqp_solver_only`` (its update + solve calls alone),
``daqp_cold`` (``daqp.solve`` each call), ``osqp_warm`` (OSQP set up once, update + warm
start). ``ratio[b]`` is our median over ``b``'s median; ``overhead_us`` is our median minus
``daqp_warm``'s; ``first_input[b]`` compares the first inputs. ``episodes_per_s``:
``thesis-ch2`` episodes (50 steps) on one core, in process.
"""

from __future__ import annotations

import os
import time
from types import SimpleNamespace
from typing import Any

import numpy as np

from .bench_baselines import Episode, bench_step, closed_loop_episode, episode_from_run
from .control.controllers import MPCController, make_controller
from .control.design import design_from_scenario, design_tube
from .models.lti import dlqr
from .models.quadrotor import QuadrotorLimits, linear_discrete
from .scenarios import load_scenario
from .sets.polytope import Polytope
from .sets.support import LinearSum
from .sets.zonotope import Zonotope
from .sim.linear import EpisodeRunner

__all__ = [
    "GOALS",
    "quadrotor_tube_controller",
    "quadrotor_tube_episode",
    "run_bench",
    "summary_lines",
    "thesis_ch2_case",
]

#: Goals of issue 11 (recorded, never asserted in tests).
GOALS = {
    "ratio.daqp_warm": "<= 1.1 (tube-quadrotor-6state-N20)",
    "overhead_us": "<= 5 (ours - daqp_warm, both cases)",
    "episodes_per_s": ">= 300 (thesis-ch2, one core)",
}

#: Initial state of the quadrotor case, inside the feasible region for every N >= 5.
QUAD_X0 = np.array([2.0, 0.0, -1.5, 0.0, 0.2, 0.0])


def quadrotor_tube_controller(
    N: int = 20, x0: np.ndarray = QUAD_X0
) -> tuple[MPCController, np.ndarray, np.ndarray]:
    """Tube MPC on the linearized 6-state quadrotor (3.21), horizon ``N``; ``(ctrl, A, B)``.

    dt = 0.02 s, Q = 10 I, R = 0.001 I, K = dlqr(Q, R), W = B·[-0.5, 0.5]^3, X and U the
    boxes of Table 3.2 (:class:`~lossympc.models.quadrotor.QuadrotorLimits`); ``x0`` (6,)
    is the state the design's feasibility check uses.
    """
    A, B = linear_discrete(0.02)
    lim = QuadrotorLimits()
    X = Polytope.from_box(*lim.linear_state_box())
    U = Polytope.from_box(*lim.linear_input_box())
    Q, R = 10 * np.eye(6), 0.001 * np.eye(3)
    K, _ = dlqr(A, B, Q, R)
    W = LinearSum([(B, Zonotope.from_box([-0.5] * 3, [0.5] * 3))])
    design = design_tube(A, B, W, X, U, Q, R, int(N), K=K, x0=x0)
    return make_controller(design, SimpleNamespace(Q=Q, R=R)), A, B


def quadrotor_tube_episode(
    ctrl: MPCController, A: np.ndarray, B: np.ndarray, steps: int = 300, seed: int = 0
) -> Episode:
    """One closed-loop run from :data:`QUAD_X0` with ``w_k = B d_k``, ``d_k`` uniform in
    [-0.5, 0.5]^3 (seeded), no packet loss."""
    rng = np.random.default_rng(seed)
    w = rng.uniform(-0.5, 0.5, (steps, B.shape[1])) @ B.T
    return closed_loop_episode(ctrl, A, B, QUAD_X0, w)


def _case(name: str, what: str, ctrl: MPCController, eps: Any, reps: int) -> dict[str, Any]:
    res = bench_step(ctrl, eps, reps=reps)
    out = {"name": name, "what": what, **res}
    out["project_us"] = res["contenders"]["ours"]["median_us"]  # earlier key, kept
    out["ratio_vs_daqp"] = res["ratio"]["daqp_warm"]  # now against the warm baseline
    return out


def thesis_ch2_case(episodes: int = 6, seed: int = 0, reps: int = 20) -> tuple[dict, Any, Any]:
    """The thesis-ch2 case; returns ``(case, scenario, design)``."""
    sc = load_scenario("thesis-ch2")
    design = design_from_scenario(sc)
    runner = EpisodeRunner(sc, design)
    eps = [episode_from_run(runner.run(seed, i), runner.xhat0) for i in range(episodes)]
    what = f"thesis-ch2, scheme {design.scheme}, N = {design.N}, {episodes} episodes"
    case = _case("dropout-output-feedback-thesis-ch2", what, runner.controller, eps, reps)
    return case, sc, design


def episodes_per_second(sc: Any, design: Any, episodes: int = 300, seed: int = 0) -> float:
    """``thesis-ch2`` episodes per second of :class:`EpisodeRunner.run_many` (what
    ``simulate`` and campaigns call; lanes built in a warm-up call first), in this process."""
    runner = EpisodeRunner(sc, design)
    runner.run_many(seed, range(episodes, 2 * episodes))  # warm-up: lanes, caches
    t0 = time.perf_counter()
    runner.run_many(seed, range(episodes))
    return episodes / (time.perf_counter() - t0)


def run_bench(quick: bool = False, reps: int | None = None) -> dict[str, Any]:
    """All cases; ``quick`` shortens every run (for tests). ``reps``: timed repetitions of
    every fast contender (default 30; 3 when quick)."""
    reps = reps or (3 if quick else 30)
    load_before = os.getloadavg()
    ctrl, A, B = quadrotor_tube_controller(20)
    ep = quadrotor_tube_episode(ctrl, A, B, steps=40 if quick else 300)
    quad = _case(
        "tube-quadrotor-6state-N20",
        "tube MPC, 6-state quadrotor (3.21), N = 20, one 300-step closed-loop run",
        ctrl, ep, reps,
    )  # fmt: skip
    ch2, sc, design = thesis_ch2_case(episodes=1 if quick else 6, reps=reps)
    eps = episodes_per_second(sc, design, episodes=10 if quick else 300)
    return {
        "cases": [quad, ch2],
        "episodes_per_s": eps,
        "baselines": {
            "daqp_warm": "DAQP set up once on our solver form, update + warm start",
            "daqp_c_warm": "the same through DAQP's C API (no Python wrapper): the floor",
            "daqp_solver_only": "the update + solve calls of daqp_warm alone",
            "daqp_cold": "daqp.solve (setup + cold solve) each call, same form",
            "osqp_warm": "OSQP set up once, update + warm start, eps 1e-6, no polishing",
            "osqp_sparse_warm": "the same on the uncondensed (sparse, banded) OCP",
        },
        "reps": reps,
        "machine": {
            "cpus": os.cpu_count(),
            "load_avg_before": list(load_before),
            "load_avg_after": list(os.getloadavg()),
        },
        "goals": GOALS,
    }


def summary_lines(res: dict[str, Any]) -> list[str]:
    """Human-readable lines for the CLI: per case, ours and every baseline (µs) and ratios."""
    lines = []
    for c in res["cases"]:
        st = c["contenders"]
        parts = [f"ours {st['ours']['median_us']:.1f} us"]
        for b, r in c["ratio"].items():
            parts.append(f"{b} {st[b]['median_us']:.1f} us (x{r:.2f})")
        lines.append(f"{c['name']}: " + ", ".join(parts))
        agree = c["first_input"].get("daqp_warm")
        over = c.get("overhead_us")
        if agree is not None and over is not None:
            lines.append(
                f"  overhead vs daqp_warm {over:.1f} us; first inputs within "
                f"{agree['tol']:g} of daqp_warm in {100 * agree['fraction_within']:.0f} % "
                f"of steps (worst {agree['worst']:.1e})"
            )
    lines.append(f"thesis-ch2 episodes per second (one core): {res['episodes_per_s']:.0f}")
    la = res["machine"]["load_avg_before"][0]
    lines.append(f"load average at start {la:.1f} on {res['machine']['cpus']} CPUs")
    return lines
