"""Shared fixtures: scenarios with fixed gains (fast designs) and a loop runner that puts the
controller service in a thread and the plant in the test's thread, over UDP on 127.0.0.1."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from lossympc.control.design import design_from_scenario
from lossympc.netloop.plant import RealTimePlant, merge_controller_log, write_plant_results
from lossympc.netloop.service import ControllerService
from lossympc.scenarios import load_scenario

KEY = b"test-key-0123456789abcdef"
GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")

# lightly unstable, coupled oscillator with other dropout bounds on each channel
SECOND = """
name = "second-system"
scheme = "dropout-output-feedback"
[system]
A = [[1.02, 0.1], [-0.05, 0.98]]
B = [[0.005], [0.1]]
C = [[1.0, 0.0]]
[sets]
W = { lower = [-0.002, -0.002], upper = [0.002, 0.002] }
V = { lower = [-0.005], upper = [0.005] }
X = { lower = [-4.0, -4.0], upper = [4.0, 4.0] }
U = { lower = [-5.0], upper = [5.0] }
[network]
sensor = { model = "bounded", tau = 3, T = 2 }
actuator = { model = "bounded", tau = 1, T = 4, p = 0.7 }
[design]
Q = [[1.0, 0.0], [0.0, 1.0]]
R = [[0.1]]
N = 12
K = [[-2.978, -3.3974]]
L = [[-0.3502], [-0.1513]]
[simulation]
x0 = [2.5, -1.0]
e0 = [0.01, -0.02]
steps = 40
seed = 7
disturbance = "worst"
"""


@pytest.fixture(scope="session")
def thesis():
    sc = load_scenario("thesis-ch2", GAINS)
    return sc, design_from_scenario(sc)


@pytest.fixture(scope="session")
def second(tmp_path_factory):
    path = tmp_path_factory.mktemp("second") / "second.toml"
    path.write_text(SECOND)
    sc = load_scenario(path)
    return sc, design_from_scenario(sc)


class Loop:
    """A service thread serving one plant run; :meth:`run` returns (log, checks)."""

    def __init__(self, sc, design, folder: Path, dt: float = 0.02, **service_kw) -> None:
        self.sc, self.design, self.folder, self.dt = sc, design, folder, dt
        self.log_path = folder / "controller.jsonl"
        self.service = ControllerService(sc, design, KEY, dt=dt, log=self.log_path, **service_kw)
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._serve, daemon=True)
        self.thread.start()

    def _serve(self) -> None:
        try:
            while not self.stop.is_set():
                self.service.poll(0.02)
        finally:
            self.service.close()

    def run(self, steps: int, seed: int = 0, **plant_kw):
        plant = RealTimePlant(self.sc, self.design, KEY, self.service.address, dt=self.dt,
                              steps=steps, seed=seed, **plant_kw)
        log = plant.run()
        time.sleep(0.1)  # the FIN's acknowledgements reach the service's log
        self.close()
        merge_controller_log(log, self.log_path)
        checks = write_plant_results(self.folder, log, self.sc, self.design, {"dt": self.dt})
        return log, checks

    def close(self) -> None:
        self.stop.set()
        self.thread.join(5)


@pytest.fixture
def loop_factory(tmp_path):
    made = []

    def make(sc, design, **kw):
        lp = Loop(sc, design, tmp_path, **kw)
        made.append(lp)
        return lp

    yield make
    for lp in made:
        lp.close()


def first_anomaly(log) -> int:
    """First step with a late or missing control packet, a deadline miss or a measurement
    the link passed but the service did not use in time (steps if none)."""
    missed_y = log.extra["sc_link"] & ~log.run["y_received"]
    bad = np.flatnonzero(log.extra["ctrl_late"] | log.extra["deadline_miss"] | missed_y
                         | log.extra["ctrl_missing"])
    return int(bad[0]) if bad.size else log.steps


def assert_same_run(log, ref) -> None:
    """The logged run equals the simulated episode ``ref`` up to the first anomaly."""
    upto = first_anomaly(log)
    x, xr = log.run["x"][: upto + 1], ref["x"][: upto + 1]
    diff = np.flatnonzero(np.any(x != xr, axis=1))
    if diff.size:
        k = int(diff[0]) - 1  # x[k+1] differs: step k's input or estimate
        ctx = {name: log.extra[name][max(k - 2, 0): k + 2].tolist()
               for name in ("sc_link", "ca_link", "ctrl_late", "ctrl_missing", "deadline_miss")}
        ctx["u_source"] = log.run["u_source"][max(k - 2, 0): k + 2].tolist()
        ctx["ref_u_source"] = ref["u_source"][max(k - 2, 0): k + 2].tolist()
        ctx["y_received"] = log.run["y_received"][max(k - 2, 0): k + 2].tolist()
        ctx["ref_y_received"] = ref["y_received"][max(k - 2, 0): k + 2].tolist()
        raise AssertionError(f"the run leaves the simulation at step {k} (first anomaly "
                             f"{upto}): {ctx}")
    np.testing.assert_array_equal(log.run["xhat"][:upto], ref["xhat"][:upto])
    np.testing.assert_array_equal(log.run["u_source"][:upto], ref["u_source"][:upto])
