"""UDP sockets with kernel receive timestamps, so that lateness is judged by when a datagram
arrived, not by when a busy process got round to reading it.

On Linux the socket option ``SO_TIMESTAMPNS`` (35, not exported by Python's ``socket``)
makes the kernel attach the arrival time (``CLOCK_REALTIME``) to each datagram; elsewhere,
or if the option is refused, the arrival time is the time of the read.
"""

from __future__ import annotations

import socket
import struct
import sys
import time

__all__ = ["open_udp", "recv"]

_SO_TIMESTAMPNS = 35  # Linux: SO_TIMESTAMPNS_OLD == SCM_TIMESTAMPNS
_TIMESPEC = struct.Struct("@qq")


def open_udp(host: str, port: int = 0) -> socket.socket:
    """A UDP socket bound to ``(host, port)`` with kernel timestamps where available."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    if sys.platform.startswith("linux"):
        try:
            sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
        except OSError:
            pass
    try:
        sock.bind((host, port))
    except OSError:
        sock.close()
        raise
    return sock


def recv(sock: socket.socket, timeout: float) -> tuple[bytes, tuple, float] | None:
    """One datagram ``(data, sender, arrival)`` within ``timeout`` s (0: do not wait), or
    None. ``arrival`` is in :func:`time.perf_counter` seconds."""
    sock.settimeout(timeout if timeout > 0 else 0.0)
    try:
        data, anc, _flags, addr = sock.recvmsg(65535, 64)
    except (TimeoutError, BlockingIOError, InterruptedError):
        return None
    except OSError:  # e.g. ICMP port unreachable reported for an earlier send
        return None
    now_perf, now_wall = time.perf_counter(), time.time()
    arrival = now_perf
    for level, kind, raw in anc:
        if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS and len(raw) >= 16:
            sec, nsec = _TIMESPEC.unpack_from(raw)
            arrival = now_perf - max(0.0, now_wall - (sec + nsec * 1e-9))
    return data, addr, arrival
