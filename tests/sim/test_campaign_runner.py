"""Chunk tasks reuse one runner per worker thread, and give what a fresh runner gives."""

from __future__ import annotations

import pickle
import threading
import uuid

import numpy as np

from lossympc.sim import campaign
from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import EpisodeRunner

GAINS = ["design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]"]


def test_chunk_tasks_in_two_threads_match_fresh_runners():
    problem = load_problem("thesis-ch2", [*GAINS, "simulation.steps=30"])
    design = problem.design()
    blob = pickle.dumps((problem.scenario, design, None))
    token = uuid.uuid4().hex
    ranges = [(0, 30), (30, 60)]
    got: dict[int, dict] = {}

    def work(start: int, stop: int) -> None:
        for _ in range(2):  # the second chunk reuses this thread's runner
            got[start] = campaign._run_chunk(token, blob, 7, start, stop)[0]

    threads = [threading.Thread(target=work, args=r) for r in ranges]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for start, stop in ranges:
        ref = EpisodeRunner(problem.scenario, design).run_many(7, range(start, stop))
        for name in ("x", "xhat", "xbar", "u", "u_source", "feasible"):
            np.testing.assert_array_equal(got[start][name], ref[name], err_msg=name)
    info = campaign._worker_runner.cache_info()
    assert info.hits >= 2  # built once per thread, reused by its second chunk


def test_default_chunk_fills_the_lock_step_lanes_on_a_private_cluster():
    """On a LocalCluster of known size, chunks are large enough for every lock-step lane
    (16 lanes x 64 episodes) where the campaign allows 4 chunks per worker; a cluster of
    unknown size keeps ~40 small chunks; in process ~10 chunks."""
    from lossympc.sim.campaign import default_chunk
    from lossympc.sim.linear import _EPISODES_PER_LANE, DEFAULT_LANES

    full = DEFAULT_LANES * _EPISODES_PER_LANE
    assert default_chunk(10_000, workers=2) >= full
    assert default_chunk(10_000, workers=2) * 2 * 4 >= 10_000 - 2 * full  # ~4 per worker
    assert default_chunk(800, workers=2) == 100  # small campaigns: still 4 per worker
    assert default_chunk(10_000) == 250
    assert default_chunk(10_000, in_process=True) == 1000
    assert default_chunk(1, workers=4) == 1
