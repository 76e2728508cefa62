"""The controller as a UDP service (``lossympc serve``).

It drives the online controller of :mod:`lossympc.control.controllers` (observer with
intermittent measurements, the scheme's MPC, the control packet of N planned inputs) with
the same calls, in the same order, as the simulator :mod:`lossympc.sim.linear`:
``ctrl.step(y_k or None)`` then, once the actuator's acknowledgement of step k arrives,
``ctrl.applied(u_k, source_k)``. Per plant session (see docs/network.md):

- every datagram from the plant (MEAS with ``y_k``, ACK "step k started" without a
  measurement, FIN at the end) carries the acknowledgements of the last ``h`` steps; the
  service applies them in step order before it solves step k, so the estimate ``x̂_k``
  is the one the simulator's controller would have;
- a MEAS of step k (before step k is solved) is answered at once with the CTRL packet of
  step k; an ACK of step k arms a timer of ``sc_wait`` seconds; if the measurement of step
  k has not come when it fires, step k is solved without it (an S-C loss) and answered;
- a MEAS that comes after its step was solved is late: counted, not used;
- a step the service never heard of (both datagrams lost, or the service was down) is
  replayed from its acknowledgement with ``ctrl.step(None)`` (nothing is sent);
- acknowledgements missing beyond the history (a gap longer than ``h`` steps, e.g. after
  a restart) or inconsistent with what this process sent: the service re-joins cold, with
  ``x̂ = C⁺ y`` (least squares) from the next measurement, and logs a ``join`` event.

Any datagram that does not decode is counted (:class:`~lossympc.netloop.packet.Decoder`)
and dropped; the service keeps running. With ``log`` the service appends one JSON line per
acknowledged step (``k``, ``xhat``, ``xbar``, ``y_received``, ``feasible``, ``status``,
``solve_time``, ``step_time``, ``sent``) and event lines (``{"event": ...}``), flushed
each line so a killed service leaves a readable log.
"""

from __future__ import annotations

import ipaddress
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from lossympc.control.controllers import make_controller
from lossympc.errors import LossyMPCError
from lossympc.netloop.packet import ACK, FIN, MEAS, Decoder, Packet, encode_control, start_seq
from lossympc.netloop.udp import open_udp, recv

__all__ = ["ControllerService", "NetLoopError", "check_bind", "parse_address"]


class NetLoopError(LossyMPCError, ValueError):
    """A bad address, option or run of the network loop (message says what to change)."""


def parse_address(text: str, option: str) -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``; ``PORT`` 0 picks a free port when binding."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or int(port) > 65535:
        raise NetLoopError(f"{option} {text!r}: expected HOST:PORT, e.g. 127.0.0.1:5800")
    try:
        ipaddress.ip_address(host)
    except ValueError:
        raise NetLoopError(
            f"{option} {text!r}: HOST must be an IP address, e.g. 127.0.0.1"
        ) from None
    return host, int(port)


def check_bind(host: str, allow_remote: bool) -> None:
    """Refuse a non-loopback bind address unless ``allow_remote``."""
    if not ipaddress.ip_address(host).is_loopback and not allow_remote:
        raise NetLoopError(
            f"refusing to listen on {host}, which is not a loopback address: the packets are "
            "authenticated but not encrypted; pass --allow-remote to do it anyway"
        )


class ControllerService:
    """The controller of ``design.scheme`` for ``scenario`` behind a UDP socket.

    Parameters
    ----------
    scenario, design : the linear scenario and its offline design.
    key : the shared HMAC key (bytes, >= 16).
    listen : ``(host, port)``; port 0 picks a free one (see :attr:`address`).
    dt : sampling period (s); ``sc_wait`` defaults to ``0.2 * dt``.
    log : path of the JSON-lines log, appended to (None: no log).
    allow_remote : allow a non-loopback ``listen`` host.
    max_age : largest clock difference of an accepted datagram (s).
    """

    def __init__(
        self,
        scenario: Any,
        design: Any,
        key: bytes,
        listen: tuple[str, int] = ("127.0.0.1", 0),
        *,
        dt: float,
        sc_wait: float | None = None,
        log: str | Path | None = None,
        allow_remote: bool = False,
        max_age: float = 2.0,
    ) -> None:
        check_bind(listen[0], allow_remote)
        self.ctrl = make_controller(design, scenario)
        self.key = key
        n, m, N = self.ctrl.n, self.ctrl.m, self.ctrl.N
        C = design.C if design.C is not None else np.eye(n)
        self.C_pinv = np.linalg.pinv(np.atleast_2d(np.asarray(C, float)))
        p = self.C_pinv.shape[1]
        self.decoder = Decoder(key, (n, m, p, N), (MEAS, ACK, FIN), max_age=max_age)
        x0 = np.asarray(scenario.x0, float)
        e0 = np.zeros(n) if scenario.e0 is None else np.asarray(scenario.e0, float)
        self.xhat0 = x0 - e0 if self.ctrl.output_feedback else x0
        self.dt = float(dt)
        self.sc_wait = 0.2 * self.dt if sc_wait is None else float(sc_wait)
        try:
            self.sock = open_udp(*listen)
        except OSError as exc:
            raise NetLoopError(
                f"cannot listen on {listen[0]}:{listen[1]}: {exc.strerror}"
            ) from None
        self.address: tuple[str, int] = self.sock.getsockname()
        self._log = open(log, "a", buffering=1) if log is not None else None  # noqa: SIM115
        self.session: int | None = None
        self.peer: tuple[str, int] | None = None
        self.seq = start_seq()
        self.next_step = 0  # the step to solve next
        self.acked = -1  # last step whose acknowledgement was applied
        self.solved = -1  # step of the last ctrl.step call made by this process
        self.sent_steps: set[int] = set()
        self.pending: tuple[int, float] | None = None  # (step, solve-without-y time)
        self.records: dict[int, dict] = {}  # solved, not yet acknowledged
        self.stats = {"solved": 0, "sent": 0, "late_measurements": 0, "joins": 0}
        self._t_recv = 0.0

    # ------------------------------------------------------------------ logging
    def _write(self, obj: dict) -> None:
        if self._log is not None:
            self._log.write(json.dumps(obj) + "\n")

    def counts(self) -> dict[str, Any]:
        """Rejected datagrams by kind, accepted datagrams and the service's counters."""
        return {"rejected": dict(self.decoder.counts), "accepted": self.decoder.accepted,
                **self.stats}

    # ----------------------------------------------------------------- protocol
    def _join(self, pkt: Packet, cold: bool) -> None:
        self.session = pkt.session
        if cold:
            xhat = self.C_pinv @ pkt.y if pkt.y is not None else np.zeros(self.ctrl.n)
            self.stats["joins"] += 1
        else:
            xhat = self.xhat0
        self.ctrl.reset(np.asarray(xhat, float))
        self.next_step, self.acked, self.solved = pkt.step, pkt.step - 1, -1
        self.sent_steps.clear()
        self.records.clear()
        self.pending = None
        self._write({"event": "join" if cold else "session", "k": pkt.step,
                     "session": pkt.session, "t": time.time()})

    def _solve(self, k: int, y: np.ndarray | None) -> None:
        """``ctrl.step`` for step k (y None: lost); send the CTRL packet when feasible."""
        ctrl = self.ctrl
        t0 = time.perf_counter()
        packet = ctrl.step(y)
        sent = False
        if packet is not None and self.peer is not None and k == self.next_step:
            self.seq += 1
            data = encode_control(self.key, self.session or 0, self.seq, k, time.time(),
                                  packet.u0, packet.ubar, packet.xbar_N)
            try:
                self.sock.sendto(data, self.peer)
                sent = True
            except OSError:
                pass
        self.solved = k
        self.stats["solved"] += 1
        if sent:
            self.sent_steps.add(k)
            self.stats["sent"] += 1
        self.records[k] = {
            "k": k, "session": self.session, "xhat": ctrl.xhat.tolist(),
            "y_received": y is not None,
            "feasible": bool(ctrl.feasible), "status": str(ctrl.status),
            "solve_time": float(ctrl.solve_time), "sent": sent,
            "step_time": time.perf_counter() - t0,
        }

    def _apply_acks(self, pkt: Packet) -> bool:
        """Apply the acknowledgements of steps acked+1 .. pkt.step-1; False if one is missing
        or inconsistent (the caller re-joins)."""
        by_step = {a.step: a for a in pkt.acks}
        for j in range(self.acked + 1, pkt.step):
            a = by_step.get(j)
            if a is None:
                return False
            if j != self.solved:
                if j in self.sent_steps or a.source == "new":
                    return False  # the plant applied a packet this process did not send
                self._solve_silent(j)
            elif a.source == "new" and j not in self.sent_steps:
                return False
            self.ctrl.applied(a.u, a.source)
            rec = self.records.pop(j, {"k": j})
            rec["xbar"] = self.ctrl.xbar.tolist()
            rec["source"] = a.source
            self._write(rec)
            self.acked = j
        return True

    def _solve_silent(self, j: int) -> None:
        saved, self.next_step = self.next_step, -1  # never sends
        self._solve(j, None)
        self.next_step = saved

    def handle(self, pkt: Packet, addr: tuple[str, int]) -> None:
        """Process one authenticated datagram from the plant (see the module docstring)."""
        if pkt.session != self.session:
            if pkt.type == FIN:
                return
            self._join(pkt, cold=pkt.step > 0)
        self.peer = addr
        k = pkt.step
        if k > self.acked + 1 and not self._apply_acks(pkt):
            if pkt.type == FIN:
                return
            self._join(pkt, cold=True)
        if pkt.type == FIN:
            self._write({"event": "fin", "k": k, "t": time.time(), **self.counts()})
            self.session = None
            return
        if k > self.next_step:  # steps this process never solved were replayed above
            self.next_step = k
        if k < self.next_step:
            if pkt.type == MEAS:
                self.stats["late_measurements"] += 1
            return
        if pkt.type == MEAS:
            self.pending = None
            self._solve(k, pkt.y)
            self.next_step = k + 1
        elif self.pending is None or self.pending[0] != k:
            self.pending = (k, self._t_recv + self.sc_wait)

    def poll(self, timeout: float) -> None:
        """Wait up to ``timeout`` s for one datagram and handle it; fire a due timer, after
        handling every datagram that is already queued (a measurement that arrived before
        the timer is used)."""
        if self.pending is not None:
            k, due = self.pending
            now = time.perf_counter()
            if now >= due:
                while self.pending is not None and self._receive(0.0):
                    pass
                if self.pending is not None and self.pending[0] == k:
                    self.pending = None
                    if k == self.next_step:
                        self._solve(k, None)
                        self.next_step = k + 1
                return
            timeout = min(timeout, due - now)
        self._receive(max(timeout, 1e-4))

    def _receive(self, timeout: float) -> bool:
        got = recv(self.sock, timeout)
        if got is None:
            return False
        data, addr, self._t_recv = got
        pkt = self.decoder.accept(data, time.time())
        if pkt is not None:
            self.handle(pkt, addr)
        return True

    def serve(self, duration: float | None = None) -> dict[str, Any]:
        """Serve until ``duration`` s have passed (None: until KeyboardInterrupt); returns
        :meth:`counts`. The socket and log are closed on the way out."""
        end = None if duration is None else time.perf_counter() + duration
        try:
            while end is None or time.perf_counter() < end:
                self.poll(0.05)
        except KeyboardInterrupt:
            pass
        finally:
            self.close()
        return self.counts()

    def close(self) -> None:
        """Write the final counts to the log and close the socket and the log."""
        if self._log is not None and not self._log.closed:
            self._write({"event": "stop", "t": time.time(), **self.counts()})
            self._log.close()
        self.sock.close()
