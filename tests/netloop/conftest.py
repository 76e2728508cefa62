"""Shared fixtures: scenarios with fixed gains (fast designs) and a loop runner that puts the
controller service in a thread and the plant in the test's thread, over UDP on 127.0.0.1."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from shared_scenarios import GAINS, SECOND  # re-exported: the tests here import them

from lossympc.control.design import design_from_scenario
from lossympc.netloop.plant import RealTimePlant, merge_controller_log, write_plant_results
from lossympc.netloop.service import ControllerService
from lossympc.scenarios import load_scenario

KEY = b"test-key-0123456789abcdef"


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
