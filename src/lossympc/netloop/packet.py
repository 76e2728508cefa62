"""Versioned, authenticated binary datagrams between plant and controller (UDP).

Layout, version 1 (all integers and floats big-endian, ``struct`` format in brackets)::

    offset  size  field
    0       2     magic   b"LM"                                  [2s]
    2       1     version 1                                      [B]
    3       1     type    1 MEAS, 2 CTRL, 3 ACK, 4 FIN           [B]
    4       4     session random id of the plant's run           [I]
    8       4     seq     per-sender packet counter, from 1      [I]
    12      4     step    the step k the packet belongs to       [I]
    16      8     time    sender's clock, s since the epoch      [d]
    24      2     length  payload bytes                          [H]
    26      L     payload (below)
    26+L    32    tag     HMAC-SHA256(key, bytes 0 .. 26+L-1)

Payloads:

- MEAS, ACK, FIN (plant -> controller): ``p, m, h`` [BBB], then ``y`` (p f64, ``p = 0``
  for ACK/FIN), then ``h`` acknowledgements, each ``step`` [I], ``source`` [B] (index in
  :data:`SOURCES`) and the applied input ``u`` (m f64). MEAS carries the measurement of
  step k, ACK says "step k has started" without a measurement (the acknowledgement
  path), FIN ends the run; all three repeat the acknowledgements of the last ``h`` steps
  before k, so one lost datagram loses no acknowledgement.
- CTRL (controller -> plant): ``n, m, N`` [BBB], then ``u0`` (m f64), ``ubar`` (N*m f64,
  row-major), ``xbar_N`` (n f64): the control packet (2.25) of step k.

:class:`Decoder` checks, in this order, and counts each rejection under its kind
(:data:`REJECT_KINDS`): ``truncated`` (shorter than header + tag, or than the length
field says), ``foreign`` (wrong magic), ``version`` (unknown version), ``malformed``
(longer than the length field says, unknown type, payload that does not parse, wrong
dimensions, non-finite numbers), ``bad_tag`` (HMAC mismatch: wrong key or altered
bytes), ``stale`` (timestamp further than ``max_age`` seconds from the receiver's clock)
and ``replayed`` (sequence number already seen or older than the replay window of
``window`` packets of its session). The tag is checked before the payload is parsed, so
unauthenticated bytes are never interpreted beyond the fixed header. The only exception
:meth:`Decoder.decode` raises is :class:`PacketError` (``kind`` says which check failed);
:meth:`Decoder.accept` returns None instead and counts.

What is not protected: payloads are not encrypted (anyone on the path reads them), and
the key is a shared secret the user distributes (file or ``LOSSYMPC_KEY``).
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
import struct
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lossympc.errors import LossyMPCError

__all__ = [
    "ACK",
    "CTRL",
    "FIN",
    "HEADER",
    "KEY_ENV",
    "MAGIC",
    "MEAS",
    "REJECT_KINDS",
    "SOURCES",
    "TAG_SIZE",
    "VERSION",
    "Ack",
    "Decoder",
    "PacketKeyError",
    "Packet",
    "PacketError",
    "ReplayWindow",
    "encode_control",
    "encode_plant",
    "load_key",
    "start_seq",
]

MAGIC = b"LM"
VERSION = 1
MEAS, CTRL, ACK, FIN = 1, 2, 3, 4
TYPES = {MEAS: "MEAS", CTRL: "CTRL", ACK: "ACK", FIN: "FIN"}
HEADER = struct.Struct("!2sBBIIIdH")
TAG_SIZE = 32
KEY_ENV = "LOSSYMPC_KEY"
MIN_KEY_BYTES = 16
#: Index of each buffer source in an acknowledgement (values of network.buffer.Source).
SOURCES = ("new", "buffer", "terminal", "zero", "none")
REJECT_KINDS = ("truncated", "foreign", "version", "malformed", "bad_tag", "stale", "replayed")

_DIMS = struct.Struct("!BBB")
_ACK_HEAD = struct.Struct("!IB")
_U32 = 1 << 32


class PacketError(LossyMPCError, ValueError):
    """A datagram that is rejected; ``kind`` is one of :data:`REJECT_KINDS`."""

    def __init__(self, kind: str, message: str) -> None:
        super().__init__(f"{kind}: {message}")
        self.kind = kind


class PacketKeyError(LossyMPCError, ValueError):
    """No usable packet key (message says how to give one)."""


def load_key(key_file: str | os.PathLike | None = None, env: dict | None = None) -> bytes:
    """The shared HMAC key: the bytes of ``key_file`` (surrounding whitespace stripped), else
    the environment variable ``LOSSYMPC_KEY`` (UTF-8). At least 16 bytes; a key file must not
    be readable by group or others (``chmod 600``)."""
    env = os.environ if env is None else env
    if key_file is not None:
        path = Path(key_file)
        try:
            mode = path.stat().st_mode
            key = path.read_bytes().strip()
        except OSError as exc:
            raise PacketKeyError(f"--key-file {path}: cannot read it ({exc.strerror})") from None
        if mode & (stat.S_IRWXG | stat.S_IRWXO):
            raise PacketKeyError(f"--key-file {path}: readable by others; run 'chmod 600 {path}'")
        where = f"--key-file {path}"
    else:
        text = env.get(KEY_ENV)
        if not text:
            raise PacketKeyError(
                f"no packet key: set {KEY_ENV} (at least {MIN_KEY_BYTES} characters, e.g. "
                f"'export {KEY_ENV}=$(openssl rand -hex 32)') or pass --key-file FILE"
            )
        key = text.encode()
        where = KEY_ENV
    if len(key) < MIN_KEY_BYTES:
        raise PacketKeyError(
            f"{where}: the key has {len(key)} bytes; give at least {MIN_KEY_BYTES}"
        )
    return key


@dataclass(frozen=True)
class Ack:
    """The actuator applied ``u`` (m,) from ``source`` (one of :data:`SOURCES`) at ``step``."""

    step: int
    source: str
    u: np.ndarray


@dataclass(frozen=True)
class Packet:
    """A decoded, authenticated datagram.

    ``y`` (p,) for MEAS (None otherwise); ``acks`` for MEAS/ACK/FIN; ``u0`` (m,), ``ubar``
    (N, m), ``xbar_N`` (n,) for CTRL (None otherwise). ``time`` is the sender's clock (s).
    """

    type: int
    session: int
    seq: int
    step: int
    time: float
    y: np.ndarray | None = None
    acks: tuple[Ack, ...] = ()
    u0: np.ndarray | None = None
    ubar: np.ndarray | None = None
    xbar_N: np.ndarray | None = None


def _seal(key: bytes, body: bytes) -> bytes:
    return body + hmac.new(key, body, hashlib.sha256).digest()


def _header(ptype: int, session: int, seq: int, step: int, t: float, length: int) -> bytes:
    for name, v in (("session", session), ("seq", seq), ("step", step)):
        if not 0 <= v < _U32:
            raise PacketError("malformed", f"{name} {v} does not fit in 32 bits")
    if length > 0xFFFF:
        raise PacketError("malformed", f"payload of {length} bytes exceeds 65535")
    return HEADER.pack(MAGIC, VERSION, ptype, session, seq, step, t, length)


def encode_plant(
    key: bytes,
    ptype: int,
    session: int,
    seq: int,
    step: int,
    t: float,
    m: int,
    y: np.ndarray | None,
    acks: list[Ack] | tuple[Ack, ...],
) -> bytes:
    """A MEAS (with ``y`` (p,)), ACK or FIN datagram (``y`` None) carrying ``acks``."""
    if ptype not in (MEAS, ACK, FIN) or (ptype == MEAS) != (y is not None):
        raise PacketError("malformed", "MEAS carries y; ACK and FIN carry none")
    yv = np.zeros(0) if y is None else np.asarray(y, dtype=">f8").ravel()
    parts = [_DIMS.pack(yv.size, m, len(acks)), yv.astype(">f8").tobytes()]
    for a in acks:
        parts.append(_ACK_HEAD.pack(a.step, SOURCES.index(str(a.source))))
        parts.append(np.asarray(a.u, dtype=">f8").reshape(m).tobytes())
    payload = b"".join(parts)
    return _seal(key, _header(ptype, session, seq, step, t, len(payload)) + payload)


def encode_control(
    key: bytes,
    session: int,
    seq: int,
    step: int,
    t: float,
    u0: np.ndarray,
    ubar: np.ndarray,
    xbar_N: np.ndarray,
) -> bytes:
    """A CTRL datagram: ``u0`` (m,), ``ubar`` (N, m), ``xbar_N`` (n,)."""
    u0 = np.asarray(u0, dtype=">f8").ravel()
    ubar = np.asarray(ubar, dtype=">f8").reshape(-1, u0.size)
    xN = np.asarray(xbar_N, dtype=">f8").ravel()
    payload = (
        _DIMS.pack(xN.size, u0.size, ubar.shape[0]) + u0.tobytes() + ubar.tobytes() + xN.tobytes()
    )
    return _seal(key, _header(CTRL, session, seq, step, t, len(payload)) + payload)


def start_seq() -> int:
    """First sequence number of a sender: its clock in ms modulo 2^31, so a restarted sender
    continues above its predecessor's numbers (while it sent fewer than 1000 packets/s)."""
    return int(time.time() * 1000) % (1 << 31)


class ReplayWindow:
    """Sliding window over sequence numbers (as IPsec's): accepts each number once, and none
    older than ``size`` below the highest accepted."""

    def __init__(self, size: int = 64) -> None:
        self.size = int(size)
        self.top = 0
        self.mask = 0  # bit i: top - i was accepted

    def check(self, seq: int) -> bool:
        """Whether ``seq`` would be accepted (does not record it)."""
        if seq > self.top:
            return True
        off = self.top - seq
        return off < self.size and not (self.mask >> off) & 1 and seq > 0

    def record(self, seq: int) -> None:
        """Record an accepted ``seq``."""
        if seq > self.top:
            shift = seq - self.top
            self.mask = ((self.mask << shift) | 1) & ((1 << self.size) - 1)
            self.top = seq
        else:
            self.mask |= 1 << (self.top - seq)


@dataclass
class Decoder:
    """Authenticates and parses datagrams, with a replay window per session.

    ``dims``: ``(n, m, p, N)`` the packets must match (state, input, output, horizon);
    ``accept_types``: the packet types this receiver takes; ``max_age``: largest
    ``|receiver clock - packet time|`` in seconds; ``window``: replay window (packets);
    ``sessions``: how many sessions' windows are kept (oldest forgotten first).
    """

    key: bytes
    dims: tuple[int, int, int, int]
    accept_types: tuple[int, ...]
    max_age: float = 2.0
    window: int = 64
    sessions: int = 8
    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REJECT_KINDS, 0))
    accepted: int = 0
    _windows: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def accept(self, data: bytes, now: float) -> Packet | None:
        """The packet, or None (rejection counted in :attr:`counts`)."""
        try:
            pkt = self.decode(data, now)
        except PacketError as exc:
            self.counts[exc.kind] += 1
            return None
        self.accepted += 1
        return pkt

    def decode(self, data: bytes, now: float) -> Packet:
        """Check ``data`` (see the module docstring) at receiver time ``now`` (s since the
        epoch) and record its sequence number; raises :class:`PacketError` only."""
        try:
            return self._decode(bytes(data), float(now))
        except PacketError:
            raise
        except Exception as exc:  # defensive: any parsing surprise is a malformed datagram
            raise PacketError("malformed", f"{type(exc).__name__}: {exc}") from None

    def _decode(self, data: bytes, now: float) -> Packet:
        if len(data) < HEADER.size + TAG_SIZE:
            raise PacketError("truncated", f"{len(data)} bytes, header and tag need 58")
        magic, version, ptype, session, seq, step, t, length = HEADER.unpack_from(data)
        if magic != MAGIC:
            raise PacketError("foreign", f"magic {magic!r} is not {MAGIC!r}")
        if version != VERSION:
            raise PacketError("version", f"version {version}, this decoder reads {VERSION}")
        total = HEADER.size + length + TAG_SIZE
        if len(data) < total:
            raise PacketError("truncated", f"{len(data)} bytes, the length field says {total}")
        if len(data) > total:
            raise PacketError("malformed", f"{len(data)} bytes, the length field says {total}")
        body, tag = data[:-TAG_SIZE], data[-TAG_SIZE:]
        if not hmac.compare_digest(hmac.new(self.key, body, hashlib.sha256).digest(), tag):
            raise PacketError("bad_tag", "HMAC-SHA256 tag does not match (wrong key?)")
        if ptype not in self.accept_types:
            raise PacketError("malformed", f"type {ptype} is not accepted here")
        pkt = self._payload(ptype, session, seq, step, t, memoryview(body)[HEADER.size :])
        if not (abs(now - t) <= self.max_age):
            raise PacketError("stale", f"timestamp {t:.3f} is {now - t:+.3f} s from now")
        win = self._windows.get(session)
        if win is None:
            win = ReplayWindow(self.window)
        if not win.check(seq):
            raise PacketError("replayed", f"sequence {seq} already seen or too old")
        win.record(seq)
        self._windows[session] = win
        self._windows.move_to_end(session)
        while len(self._windows) > self.sessions:
            self._windows.popitem(last=False)
        return pkt

    def _payload(
        self, ptype: int, session: int, seq: int, step: int, t: float, pl: memoryview
    ) -> Packet:
        n, m, p, N = self.dims
        if len(pl) < _DIMS.size:
            raise PacketError("malformed", "payload too short for its dimensions")
        a, b, c = _DIMS.unpack_from(pl)
        off = _DIMS.size

        def floats(count: int) -> np.ndarray:
            nonlocal off
            end = off + 8 * count
            if end > len(pl):
                raise PacketError("malformed", "payload shorter than its dimensions say")
            v = np.frombuffer(pl[off:end], dtype=">f8").astype(float)
            if not np.isfinite(v).all():
                raise PacketError("malformed", "non-finite number")
            off = end
            return v

        if ptype == CTRL:
            if (a, b, c) != (n, m, N):
                raise PacketError("malformed", f"dims {(a, b, c)}, expected {(n, m, N)}")
            u0, ubar, xN = floats(m), floats(N * m).reshape(N, m), floats(n)
            if off != len(pl):
                raise PacketError("malformed", "trailing payload bytes")
            return Packet(CTRL, session, seq, step, t, u0=u0, ubar=ubar, xbar_N=xN)
        want_p = p if ptype == MEAS else 0
        if (a, b) != (want_p, m):
            raise PacketError("malformed", f"dims {(a, b)}, expected {(want_p, m)}")
        y = floats(a) if ptype == MEAS else None
        acks = []
        for _ in range(c):
            if off + _ACK_HEAD.size > len(pl):
                raise PacketError("malformed", "acknowledgement cut short")
            s, src = _ACK_HEAD.unpack_from(pl, off)
            off += _ACK_HEAD.size
            if src >= len(SOURCES):
                raise PacketError("malformed", f"source index {src}")
            acks.append(Ack(s, SOURCES[src], floats(m)))
        if off != len(pl):
            raise PacketError("malformed", "trailing payload bytes")
        return Packet(ptype, session, seq, step, t, y=y, acks=tuple(acks))
