"""The controller service under bad traffic, and its protocol decisions."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest
from conftest import KEY

from lossympc.netloop.packet import ACK, CTRL, MEAS, Ack, Decoder, encode_plant
from lossympc.netloop.service import ControllerService, NetLoopError, check_bind, parse_address


@pytest.fixture
def service(thesis, tmp_path):
    sc, d = thesis
    svc = ControllerService(sc, d, KEY, dt=0.02, log=tmp_path / "c.jsonl")
    stop = threading.Event()

    def serve():
        while not stop.is_set():
            svc.poll(0.01)

    th = threading.Thread(target=serve, daemon=True)
    th.start()

    def stop_thread():
        stop.set()
        th.join(5)
        svc.close()

    svc.stop_thread = stop_thread
    yield svc
    stop_thread()


def _client():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(10.0)
    return s


def _wait(pred, timeout=5.0):
    end = time.time() + timeout
    while time.time() < end and not pred():
        time.sleep(0.005)
    return pred()


def test_ten_thousand_bad_datagrams_at_the_service(service, tmp_path):
    """Random, truncated, replayed and wrongly-keyed datagrams: none accepted, every one
    counted, the service still answers genuine measurements, the counts are in its log."""
    rng = np.random.default_rng(13)
    cli = _client()
    dec = Decoder(KEY, (2, 1, 1, 10), (CTRL,))
    session, seq = 4242, 1000
    genuine = []
    for k in range(3):  # three genuine steps, each answered
        seq += 1
        acks = [Ack(k - 1, "new", np.zeros(1))] if k else []
        data = encode_plant(KEY, MEAS, session, seq, k, time.time(), 1, np.array([2.0]), acks)
        genuine.append(data)
        cli.sendto(data, service.address)
        reply = dec.decode(cli.recvfrom(65535)[0], time.time())
        assert reply.step == k and reply.session == session
    sent = 0
    for i in range(10_000):
        kind = i % 4
        good = genuine[int(rng.integers(3))]
        if kind == 0:
            data = rng.bytes(int(rng.integers(0, 300)))
        elif kind == 1:
            data = good[: int(rng.integers(0, len(good)))]
        elif kind == 2:
            data = good
        else:
            data = encode_plant(rng.bytes(32), MEAS, session, 5000 + i, 3, time.time(), 1,
                                np.array([0.0]), [])
        cli.sendto(data, service.address)
        sent += 1
        if sent % 200 == 0:  # pace: the kernel drops datagrams beyond the socket buffer
            assert _wait(lambda s=sent: sum(service.decoder.counts.values()) >= s)
    assert _wait(lambda: sum(service.decoder.counts.values()) >= 10_000)
    counts = service.counts()
    assert counts["accepted"] == 3 and sum(counts["rejected"].values()) == 10_000
    assert counts["rejected"]["replayed"] == 2500 and counts["rejected"]["bad_tag"] >= 2500
    assert service.stats["solved"] == 3
    # still alive: the next genuine step is answered
    data = encode_plant(KEY, MEAS, session, 9_999_999, 3, time.time(), 1, np.array([1.5]),
                        [Ack(2, "new", np.zeros(1))])
    cli.sendto(data, service.address)
    assert dec.decode(cli.recvfrom(65535)[0], time.time()).step == 3
    service.stop_thread()
    lines = [json.loads(x) for x in (tmp_path / "c.jsonl").read_text().splitlines()]
    stop = [x for x in lines if x.get("event") == "stop"][-1]
    assert sum(stop["rejected"].values()) == 10_000 and stop["accepted"] == 4


def test_lost_measurement_is_answered_after_the_wait(service):
    """ACK without MEAS: the service solves step k without y after sc_wait and answers."""
    cli = _client()
    dec = Decoder(KEY, (2, 1, 1, 10), (CTRL,))
    t0 = time.perf_counter()
    cli.sendto(encode_plant(KEY, ACK, 77, 1, 0, time.time(), 1, None, []), service.address)
    reply = dec.decode(cli.recvfrom(65535)[0], time.time())
    waited = time.perf_counter() - t0
    assert reply.step == 0 and waited >= service.sc_wait
    assert _wait(lambda: 0 in service.records)  # stored just after the reply is sent
    rec = service.records[0]
    assert rec["y_received"] is False and rec["sent"] is True


def test_missing_acknowledgements_rejoin_cold(service, tmp_path):
    """A measurement whose acknowledgement history does not reach back to the last step the
    service knows (a gap longer than the history): the service re-joins from x̂ = C⁺ y."""
    cli = _client()
    dec = Decoder(KEY, (2, 1, 1, 10), (CTRL,))
    cli.sendto(encode_plant(KEY, MEAS, 5, 1, 0, time.time(), 1, np.array([2.0]), []),
               service.address)
    assert dec.decode(cli.recvfrom(65535)[0], time.time()).step == 0
    acks = [Ack(j, "buffer", np.zeros(1)) for j in range(40, 50)]  # steps 1..39 missing
    cli.sendto(encode_plant(KEY, MEAS, 5, 2, 50, time.time(), 1, np.array([0.3]), acks),
               service.address)
    assert dec.decode(cli.recvfrom(65535)[0], time.time()).step == 50
    assert _wait(lambda: 50 in service.records)  # stored just after the reply is sent
    assert service.stats["joins"] == 1
    np.testing.assert_allclose(service.records[50]["xhat"], [0.3, 0.0])
    service.stop_thread()
    events = [json.loads(x) for x in (tmp_path / "c.jsonl").read_text().splitlines()]
    assert [e["event"] for e in events if "event" in e][:2] == ["session", "join"]


def test_addresses():
    assert parse_address("127.0.0.1:5800", "--listen") == ("127.0.0.1", 5800)
    for bad in ("localhost:1", "127.0.0.1", "127.0.0.1:99999", ":5"):
        with pytest.raises(NetLoopError, match="--listen"):
            parse_address(bad, "--listen")
    check_bind("127.0.0.1", False)
    check_bind("::1", False)
    with pytest.raises(NetLoopError, match="--allow-remote"):
        check_bind("0.0.0.0", False)
    check_bind("0.0.0.0", True)
