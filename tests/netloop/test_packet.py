"""The datagram format: round trips, and every kind of bad datagram rejected and counted."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from lossympc.netloop.packet import (
    ACK,
    CTRL,
    HEADER,
    MEAS,
    REJECT_KINDS,
    Ack,
    Decoder,
    PacketError,
    PacketKeyError,
    ReplayWindow,
    encode_control,
    encode_plant,
    load_key,
)

KEY = b"k" * 32
DIMS = (4, 2, 3, 6)  # n, m, p, N: not the thesis' sizes


def _plant_decoder(key=KEY):
    return Decoder(key, DIMS, (MEAS, ACK))


def _meas(seq, step=0, key=KEY, t=None, session=7):
    rng = np.random.default_rng(seq)
    acks = [Ack(step - 1 - i, "buffer", rng.normal(size=2)) for i in range(min(step, 3))]
    return encode_plant(key, MEAS, session, seq, step, time.time() if t is None else t, 2,
                        rng.normal(size=3), acks)


def test_round_trip_plant_and_control():
    now = time.time()
    acks = [Ack(4, "new", np.array([1.0, -2.0])), Ack(5, "terminal", np.array([0.5, 0.25]))]
    y = np.array([0.1, -0.2, 0.3])
    pkt = _plant_decoder().decode(encode_plant(KEY, MEAS, 9, 1, 6, now, 2, y, acks), now)
    assert (pkt.type, pkt.session, pkt.seq, pkt.step) == (MEAS, 9, 1, 6)
    np.testing.assert_array_equal(pkt.y, y)
    assert [(a.step, a.source) for a in pkt.acks] == [(4, "new"), (5, "terminal")]
    np.testing.assert_array_equal(pkt.acks[1].u, [0.5, 0.25])
    dec = Decoder(KEY, DIMS, (CTRL,))
    ubar = np.arange(12.0).reshape(6, 2)
    c = dec.decode(encode_control(KEY, 9, 1, 6, now, [1.0, 2.0], ubar, np.ones(4)), now)
    np.testing.assert_array_equal(c.ubar, ubar)
    np.testing.assert_array_equal(c.u0, [1.0, 2.0])
    assert c.xbar_N.shape == (4,)


def test_each_kind_is_named():
    now = time.time()
    good = _meas(1, 2)
    dec = _plant_decoder()
    cases = {
        "truncated": good[:-1],
        "foreign": b"XX" + good[2:],
        "version": good[:2] + b"\x09" + good[3:],
        "malformed": good + b"\x00",
        "bad_tag": _meas(2, 2, key=b"w" * 32),
        "stale": _meas(3, 2, t=now - 60),
    }
    for kind, data in cases.items():
        with pytest.raises(PacketError) as info:
            dec.decode(data, now)
        assert info.value.kind == kind, kind
    dec.decode(good, now)
    with pytest.raises(PacketError) as info:
        dec.decode(good, now)
    assert info.value.kind == "replayed"
    # a CTRL packet sent to the plant-side decoder is the wrong type
    ctrl = encode_control(KEY, 7, 5, 1, now, [0.0, 0.0], np.zeros((6, 2)), np.zeros(4))
    with pytest.raises(PacketError) as info:
        dec.decode(ctrl, now)
    assert info.value.kind == "malformed"
    # right key, wrong dimensions (a controller for another plant)
    other = encode_plant(KEY, MEAS, 7, 9, 1, now, 1, np.zeros(3), [])
    with pytest.raises(PacketError) as info:
        dec.decode(other, now)
    assert info.value.kind == "malformed"


def test_replay_window():
    w = ReplayWindow(8)
    for s in (1, 2, 5, 3):
        assert w.check(s)
        w.record(s)
    assert not w.check(5) and not w.check(1) and w.check(4)
    w.record(20)
    assert not w.check(12) and w.check(13) and not w.check(20)


def test_ten_thousand_bad_datagrams_none_accepted():
    """Random bytes, truncations, bit flips, replays, wrong keys, wrong sessions' replays:
    none is accepted and decode raises nothing but PacketError."""
    rng = np.random.default_rng(2024)
    dec = _plant_decoder()
    now = time.time()
    sent = [_meas(s, s % 9) for s in range(1, 201)]
    for d in sent:  # the genuine traffic, accepted once
        assert dec.accept(d, now) is not None
    kinds = {"random": 0, "truncated": 0, "flipped": 0, "replayed": 0, "wrong_key": 0,
             "random_header": 0}
    for i in range(10_000):
        what = list(kinds)[i % len(kinds)]
        kinds[what] += 1
        good = sent[int(rng.integers(len(sent)))]
        if what == "random":
            data = rng.bytes(int(rng.integers(0, 400)))
        elif what == "truncated":
            data = good[: int(rng.integers(0, len(good)))]
        elif what == "flipped":
            b = bytearray(good)
            pos = int(rng.integers(len(b)))
            b[pos] ^= 1 << int(rng.integers(8))
            data = bytes(b)
        elif what == "replayed":
            data = good
        elif what == "wrong_key":
            data = _meas(10_000 + i, 3, key=rng.bytes(32))
        else:  # a header that parses, random rest
            data = HEADER.pack(b"LM", 1, MEAS, 7, 500 + i, 1, now, 40) + rng.bytes(72)
        try:
            pkt = dec.decode(data, now)
        except PacketError as exc:
            assert exc.kind in REJECT_KINDS
        else:
            pytest.fail(f"a {what} datagram was accepted: {pkt}")
    assert dec.accepted == 200
    # accept() counts: replay the whole set once more
    for d in sent:
        assert dec.accept(d, now) is None
    assert dec.counts["replayed"] == 200


def test_load_key(tmp_path):
    with pytest.raises(PacketKeyError, match="LOSSYMPC_KEY"):
        load_key(env={})
    with pytest.raises(PacketKeyError, match="at least 16"):
        load_key(env={"LOSSYMPC_KEY": "short"})
    assert load_key(env={"LOSSYMPC_KEY": "x" * 20}) == b"x" * 20
    f = tmp_path / "key"
    f.write_bytes(b"s" * 32 + b"\n")
    os.chmod(f, 0o644)
    with pytest.raises(PacketKeyError, match="chmod 600"):
        load_key(f, env={})
    os.chmod(f, 0o600)
    assert load_key(f, env={"LOSSYMPC_KEY": "y" * 20}) == b"s" * 32
    with pytest.raises(PacketKeyError, match="cannot read"):
        load_key(tmp_path / "missing", env={})
