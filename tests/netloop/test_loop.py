"""The closed loop over UDP on 127.0.0.1: the logged run against the simulator and the
design's guarantees."""

from __future__ import annotations

import collections
import json

import numpy as np
import pandas as pd
import xarray as xr
from conftest import assert_same_run, first_anomaly

from lossympc.netloop.check import bound_breaks
from lossympc.network.channels import respects_bounds
from lossympc.sim.linear import EpisodeRunner


def _breaks_explained(breaks, log, reach: int = 5) -> bool:
    """Every step that broke a pattern's bounds is within ``reach`` steps of a late or
    missing packet, a late measurement or a deadline miss (the machine was loaded), not a
    break the link model made."""
    missed_y = log.extra["sc_link"] & ~log.run["y_received"]
    anomalies = np.flatnonzero(log.extra["ctrl_late"] | log.extra["deadline_miss"] | missed_y
                               | log.extra["ctrl_missing"])
    return all(anomalies.size and np.abs(anomalies - k).min() <= reach for k in breaks)


def assert_guarantees(checks, log, bounds_sc, bounds_ca) -> None:
    """The theorems' claims on the log: where both realized patterns are within the design
    bounds, the constraints hold, x - x̂ ∈ E and x̂ - x̄ ∈ S on buffered steps. A pattern may
    break its bounds only where the log shows a late packet or a deadline miss (a loaded
    machine); then the claims are not owed and only reported."""
    assert checks["sc_pattern"]["bounds"] == list(bounds_sc)
    assert checks["ca_pattern"]["bounds"] == list(bounds_ca)
    for name in ("sc_pattern", "ca_pattern"):
        assert checks[name]["ok"] or _breaks_explained(checks[name]["steps"], log), checks[name]
    if checks["sc_pattern"]["ok"] and checks["ca_pattern"]["ok"]:
        for name in ("state", "input", "error_in_E", "dev_in_S_buffered"):
            assert checks[name]["ok"], (name, checks[name])
        assert checks["ok"]


def test_thesis_ch2_500_steps_bounded_links(thesis, loop_factory, tmp_path):
    """thesis-ch2, 500 steps at 20 ms, bounded (2, 3) on both links: the guarantees hold on
    the log; the run is the simulated episode until the first late packet (on an idle
    machine: all of it)."""
    sc, d = thesis
    log, checks = loop_factory(sc, d).run(500, seed=3)
    assert log.steps == 500 and not log.interrupted
    assert log.extra["controller_record"].all()
    assert_guarantees(checks, log, (2, 3), (2, 3))
    assert checks["dev_in_S_buffered"]["checked"] > 50
    assert "deadline_misses" in checks and "late_packets" in checks
    # both links dropped packets (about 40 %), and the buffer carried the plan
    assert 0.25 < 1 - log.extra["sc_link"].mean() < 0.55
    assert 0.25 < 1 - log.extra["ca_link"].mean() < 0.55
    assert {"new", "buffer"} <= set(log.run["u_source"])
    # same draws as the simulator: identical trajectory up to the first anomaly
    ref = EpisodeRunner(sc, d).run(3, 0, steps=500)
    assert_same_run(log, ref)
    # files as simulate writes them, plus the packet log and network.json
    ds = xr.load_dataset(tmp_path / "episodes.nc", engine="h5netcdf")
    assert ds.sizes["k"] == 500 and "deadline_miss" in ds and "rtt" in ds
    summary = pd.read_parquet(tmp_path / "summary.parquet")
    assert (summary["max_state_excess"].iloc[0] <= 1e-6) == checks["state"]["ok"]
    packets = pd.read_parquet(tmp_path / "packets.parquet")
    events = set(zip(packets.path, packets.event, strict=True))
    assert {("sc", "sent"), ("sc", "dropped_by_link"), ("ca", "delivered"),
            ("ca", "dropped_by_link"), ("ack", "sent")} <= events
    net = json.loads((tmp_path / "network.json").read_text())
    assert net["checks"]["sc_pattern"] == checks["sc_pattern"]
    n_drop = int(((packets.path == "sc") & (packets.event == "dropped_by_link")).sum())
    assert n_drop == int((~log.extra["sc_link"]).sum())


def test_second_system_other_bounds(second, loop_factory):
    """An unstable coupled system, (3, 2) on S-C and (1, 4) on C-A, worst-case noise."""
    sc, d = second
    log, checks = loop_factory(sc, d).run(150, seed=5)
    assert_guarantees(checks, log, (3, 2), (1, 4))
    assert_same_run(log, EpisodeRunner(sc, d).run(5, 0, steps=150))


def test_bernoulli_link_beyond_bounds(thesis, loop_factory):
    """A Bernoulli(0.5) link against a design for (2, 3): the log names the steps that broke
    the bounds, and they are exactly the link pattern's breaks."""
    sc, d = thesis
    link = {"model": "bernoulli", "p": 0.5}
    log, checks = loop_factory(sc, d).run(150, seed=1, sensor_link=link, actuator_link=link)
    sc_pat = log.run["y_received"]
    assert not respects_bounds(sc_pat, 2, 3)
    assert checks["sc_pattern"]["ok"] is False
    assert checks["sc_pattern"]["steps"] == bound_breaks(sc_pat, 2, 3)
    assert checks["sc_pattern"]["steps"]
    # the S-C pattern the controller saw is the link's (no datagram lost on loopback)
    upto = first_anomaly(log)
    np.testing.assert_array_equal(sc_pat[:upto], log.extra["sc_link"][:upto])
    assert checks["ca_pattern"]["ok"] is False and checks["ok"] is False


def test_bound_breaks():
    r = np.array([1, 1, 0, 0, 0, 0, 1, 0, 1, 1, 1], dtype=bool)
    assert bound_breaks(r, 2, 3) == [5, 6]
    assert bound_breaks(r, 1, 4) == []
    assert bound_breaks(np.array([0, 0, 1], dtype=bool), 2, 1) == [1]
    rng = np.random.default_rng(0)
    for _ in range(300):
        r = rng.random(int(rng.integers(1, 30))) < 0.6
        tau, T = int(rng.integers(1, 4)), int(rng.integers(0, 4))
        assert (not bound_breaks(r, tau, T)) == respects_bounds(r, tau, T)


def test_link_delay_jitter_duplicates(thesis, loop_factory, tmp_path):
    """Delay 2 ms + jitter up to 1 ms each way and 40 % duplicated datagrams: inside the
    deadline nothing changes the loop (same run as the simulator); the log shows the
    holding time and every duplicate is discarded (the service counts the MEAS copies as
    replays)."""
    sc, d = thesis
    lp = loop_factory(sc, d)
    hold = {"sc": 0.002, "ca": 0.002}
    log, checks = lp.run(100, seed=2, delay=hold, jitter={"sc": 0.001, "ca": 0.001},
                         duplicate={"sc": 0.4, "ca": 0.4})
    # the C-A hold is in every round trip of a control packet computed from its measurement:
    # the steps the service recorded once, with the measurement. (Under load the service can
    # answer a step before its held measurement arrives, from the plant's ack, and again when
    # it does; the plant takes the first answer, which can come back before the measurement
    # was even sent: that round trip is shorter than the holds.)
    packets = pd.read_parquet(tmp_path / "packets.parquet")
    answers = collections.defaultdict(list)
    for line in lp.log_path.read_text().splitlines():
        rec = json.loads(line)
        if rec.get("session") == log.session and isinstance(rec.get("k"), int) and "xbar" in rec:
            answers[rec["k"]].append(bool(rec.get("y_received")))
    clean = sorted(k for k, ys in answers.items() if ys == [True] and k < log.steps)
    rtt = log.extra["rtt"][clean]
    rtt = rtt[np.isfinite(rtt)]
    assert rtt.size > 15 and rtt.min() >= 0.002
    ca = packets[packets.path == "ca"]
    dups = ca[ca.event == "duplicate"]
    assert len(dups) > 5
    delivered = ca[ca.event == "delivered"]
    assert delivered.step.is_unique and set(dups.step) <= set(ca[ca.event == "received"].step)
    assert lp.service.decoder.counts["replayed"] > 5  # the duplicated measurements
    assert_same_run(log, EpisodeRunner(sc, d).run(2, 0, steps=100))


def test_reordered_and_late_packets_discarded(thesis, loop_factory, tmp_path):
    """C-A jitter up to 2.5 dt reorders control packets: each one below the highest sequence
    number seen is discarded as reordered, each one past its deadline counts as lost, and
    the checks report the C-A pattern those losses made."""
    sc, d = thesis
    log, checks = loop_factory(sc, d).run(60, seed=4, jitter={"sc": 0.0, "ca": 0.05})
    packets = pd.read_parquet(tmp_path / "packets.parquet")
    ca = packets[packets.path == "ca"]
    reordered = ca[ca.event == "reordered"]
    assert len(reordered) > 3
    out_of_order = ca[ca.event.isin(["delivered", "late"])]
    assert out_of_order.seq.is_monotonic_increasing  # nothing older got through
    assert log.extra["ctrl_late"].sum() > 3
    assert checks["late_packets"]["steps"]
    delivered = set(ca[ca.event == "delivered"].step)
    assert delivered == set(np.flatnonzero(log.run["u_received"]))
    assert not delivered & set(reordered.step)
