"""The linear plant in real time, with its actuator buffer and the lossy links built in
(``lossympc plant``).

Step ``k`` starts at ``t_k = t_0 + k dt`` (a fixed grid; a step that starts after its
deadline is a *deadline miss*). The plant

1. measures ``y_k = C x_k + v_k`` (state feedback: ``y_k = x_k``);
2. sends ACK(k) — "step k started", with the acknowledgements of the last ``history``
   steps — on the acknowledgement path, which the link does not drop (the thesis' C-A
   link is acknowledged, DESIGN.md), and MEAS(k) with ``y_k`` and the same
   acknowledgements through the S-C link, which drops it where the link's pattern says so
   and otherwise holds it ``delay + U[0, jitter]`` seconds;
3. waits until the deadline ``t_k + deadline * dt`` for the CTRL packet of step k; each
   authenticated CTRL datagram passes the C-A link (dropped by its pattern, held by its
   delay and jitter, optionally duplicated); a packet of an earlier step, or one that
   comes after the deadline, is *late* and counts as lost; one whose sequence number is
   below the highest seen is *reordered*; a second packet of a step is a *duplicate*;
   both are discarded;
4. applies ``u_k`` from the packet or the buffer (2.25) (:class:`ActuatorBuffer`, with its
   terminal law), and advances ``x_{k+1} = A x_k + B u_k + w_k``.

The link patterns, ``w`` and ``v`` are drawn exactly as :class:`~lossympc.sim.linear.
EpisodeRunner` draws them (``episode_rngs(seed, episode)``), so a run without late packets
is the simulated episode of the same seed; the links' delays use an extra stream
``SeedSequence([seed, episode, 1])``. The link models default to the scenario's channels;
``sensor_link`` / ``actuator_link`` replace them (a table as in ``network.sensor``) while
the design keeps the scenario's bounds.

:meth:`RealTimePlant.run` returns a :class:`PlantLog`; :func:`write_plant_results` writes
``episodes.nc`` / ``summary.parquet`` (as ``simulate``), ``packets.parquet`` (one row per
packet event) and ``network.json`` (counts, links, checks).
"""

from __future__ import annotations

import heapq
import json
import os
import secrets
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lossympc.netloop.packet import (
    ACK,
    CTRL,
    FIN,
    MEAS,
    Ack,
    Decoder,
    PacketError,
    encode_plant,
    start_seq,
)
from lossympc.netloop.service import NetLoopError
from lossympc.netloop.udp import open_udp, recv
from lossympc.network.buffer import ControlPacket
from lossympc.network.channels import channel_from_spec
from lossympc.sim.linear import EpisodeRunner, episode_rngs

__all__ = ["PlantLog", "RealTimePlant", "merge_controller_log", "write_plant_results"]

PACKET_COLUMNS = ("t", "path", "step", "seq", "event")


@dataclass
class PlantLog:
    """What one real-time run recorded.

    ``run``: the arrays of :meth:`EpisodeRunner.run` (``xhat``, ``xbar``, ``feasible``,
    ``status``, ``solve_time``, ``step_time`` are filled from the controller's log by
    :func:`merge_controller_log`; NaN / False / ``"unknown"`` until then). ``extra``: per
    step ``sc_link`` (the S-C link passed MEAS k), ``ca_link`` (its pattern for CTRL k),
    ``ctrl_late`` (a CTRL of step k came after the deadline), ``ctrl_missing`` (no CTRL of
    step k came at all though the C-A link would have passed it: the service did not answer,
    was down, or its OCP was infeasible), ``deadline_miss``, ``lag``
    (s the step started after ``t_k``), ``rtt`` (s from sending MEAS k to delivering CTRL k,
    NaN if none; when CTRL k answered ACK k because MEAS k was late, it can be shorter
    than the links' holding times). ``packets``: rows ``(t, path, step, seq, event)``;
    ``t`` in s from ``t_0``, ``path`` ``sc``, ``ca`` or ``ack``, ``event`` one of ``sent``,
    ``dropped_by_link``, ``received``, ``delivered``, ``late``, ``reordered``,
    ``duplicate``, ``rejected:<kind>``. ``steps``: steps run (fewer than asked when
    interrupted).
    """

    run: dict[str, Any]
    extra: dict[str, np.ndarray]
    packets: list[tuple[float, str, int, int, str]]
    steps: int
    interrupted: bool
    session: int
    info: dict[str, Any] = field(default_factory=dict)


class RealTimePlant:
    """The plant of a linear scenario as a UDP peer of a :class:`ControllerService`.

    Parameters
    ----------
    scenario, design : the linear scenario and its design (for the buffer and the results).
    key : shared HMAC key. controller : ``(host, port)`` of the service.
    dt : sampling period (s). steps : steps to run (default ``scenario.steps``).
    seed, episode : the draws (default ``scenario.seed`` or 0, episode 0).
    deadline : fraction of ``dt`` after ``t_k`` by which CTRL k must be delivered.
    sensor_link, actuator_link : channel tables replacing the scenario's at the link.
    delay, jitter : per-path ``{"sc": s, "ca": s}`` holding time ``delay + U[0, jitter]``.
    duplicate : per-path probability that the link delivers a datagram twice.
    history : acknowledgements repeated in each plant datagram.
    """

    def __init__(
        self,
        scenario: Any,
        design: Any,
        key: bytes,
        controller: tuple[str, int],
        *,
        dt: float,
        steps: int | None = None,
        seed: int | None = None,
        episode: int = 0,
        deadline: float = 0.75,
        sensor_link: dict | None = None,
        actuator_link: dict | None = None,
        delay: dict[str, float] | None = None,
        jitter: dict[str, float] | None = None,
        duplicate: dict[str, float] | None = None,
        history: int = 32,
    ) -> None:
        if not dt > 0:
            raise NetLoopError(f"dt must be > 0 s; got {dt}")
        if not 0 < deadline <= 1:
            raise NetLoopError(f"--deadline must be in (0, 1] (a fraction of dt); got {deadline}")
        if not 1 <= history <= 255:
            raise NetLoopError(f"history must be in 1..255; got {history}")
        self.runner = EpisodeRunner(scenario, design)
        self.scenario, self.design = scenario, design
        self.key, self.controller = key, controller
        self.dt, self.deadline, self.history = float(dt), float(deadline), int(history)
        self.steps = int(scenario.steps if steps is None else steps)
        if self.steps < 1:
            raise NetLoopError(f"steps must be >= 1; got {self.steps}")
        self.seed = int(seed if seed is not None else (scenario.seed or 0))
        self.episode = int(episode)
        self.links = {
            "sc": channel_from_spec(sensor_link) if sensor_link else self.runner.sensor,
            "ca": channel_from_spec(actuator_link) if actuator_link else self.runner.actuator,
        }
        self.link_specs = {k: v.to_spec() for k, v in self.links.items()}
        self.delay = {"sc": 0.0, "ca": 0.0, **(delay or {})}
        self.jitter = {"sc": 0.0, "ca": 0.0, **(jitter or {})}
        self.duplicate = {"sc": 0.0, "ca": 0.0, **(duplicate or {})}
        for name, d in (("delay", self.delay), ("jitter", self.jitter)):
            if any(not v >= 0 for v in d.values()):
                raise NetLoopError(f"{name} must be >= 0 s; got {d}")
        ctrl = self.runner.controller
        n, m, N, p = ctrl.n, ctrl.m, ctrl.N, self.runner.p
        self.decoder = Decoder(key, (n, m, p, N), (CTRL,))
        self.session = secrets.randbits(32)

    def run(self) -> PlantLog:
        """Run in real time; Ctrl-C (KeyboardInterrupt) stops after the current step and
        returns what was recorded."""
        r = self.runner
        steps, dt, n, m, p = self.steps, self.dt, r.n, r.m, r.p
        rngs = episode_rngs(self.seed, self.episode)
        s_ok = self.links["sc"].sample(steps, rngs["sensor"])
        a_ok = self.links["ca"].sample(steps, rngs["actuator"])
        w = r.w_sampler.sample(rngs["w"], steps)
        v = r.v_sampler.sample(rngs["v"], steps) if r.v_sampler is not None else None
        net_rng = np.random.default_rng(np.random.SeedSequence([self.seed, self.episode, 1]))
        x = np.full((steps + 1, n), np.nan)
        u = np.full((steps, m), np.nan)
        y = np.full((steps, p), np.nan)
        src = np.full(steps, "", dtype="<U8")
        got_ctrl = np.zeros(steps, dtype=bool)
        late = np.zeros(steps, dtype=bool)
        miss = np.zeros(steps, dtype=bool)
        lag = np.full(steps, np.nan)
        rtt = np.full(steps, np.nan)
        sent_at = np.full(steps, np.nan)
        packets: list[tuple[float, str, int, int, str]] = []
        buf = r.buffer
        buf.reset()
        x[0] = r.x0
        acks: list[Ack] = []
        sock = open_udp("127.0.0.1" if self.controller[0].startswith("127.") else "0.0.0.0")
        perf = time.perf_counter
        t0 = perf() + 0.05
        state: dict[str, Any] = {"seq": start_seq(), "max_seq": 0, "current": -1,
                                 "deadline": 0.0, "after": 0.0, "got": None}
        seen_steps: set[int] = set()
        queue: list[tuple[float, int, str, Any]] = []  # (due, tiebreak, kind, payload)
        tick = [0]

        def log(path: str, step: int, seq: int, event: str) -> None:
            packets.append((perf() - t0, path, step, seq, event))

        def hold(path: str) -> float:
            j = self.jitter[path]
            return self.delay[path] + (float(net_rng.uniform(0.0, j)) if j > 0 else 0.0)

        def push(due: float, kind: str, payload: Any) -> None:
            tick[0] += 1
            heapq.heappush(queue, (due, tick[0], kind, payload))

        def send(data: bytes, path: str, step: int, seq: int) -> None:
            t_send = perf()  # before the send: the answer can arrive before sendto returns
            try:
                sock.sendto(data, self.controller)
                log(path, step, seq, "sent")
                if path == "sc" and 0 <= step < steps and not np.isfinite(sent_at[step]):
                    sent_at[step] = t_send  # the first copy, if the link duplicated it
            except OSError as exc:  # the controller's port is closed: a lost datagram
                log(path, step, seq, f"send_error:{exc.errno}")

        def plant_packet(ptype: int, k: int, yk: np.ndarray | None) -> tuple[bytes, int]:
            state["seq"] += 1
            data = encode_plant(self.key, ptype, self.session, state["seq"], k, time.time(), m,
                                yk, acks[-self.history:])
            return data, state["seq"]

        def deliver(pkt: Any, now: float) -> None:
            """A CTRL datagram leaves the C-A link at ``now``: reordered, duplicate, late or
            delivered to the actuator."""
            if pkt.seq < state["max_seq"]:
                log("ca", pkt.step, pkt.seq, "reordered")
                return
            state["max_seq"] = pkt.seq
            if pkt.step in seen_steps:
                log("ca", pkt.step, pkt.seq, "duplicate")
                return
            seen_steps.add(pkt.step)
            k = state["current"]
            on_time = now <= state["deadline"] and state["after"] <= now
            if pkt.step == k and on_time and state["got"] is None:
                state["got"] = pkt
                got_ctrl[k] = True
                if np.isfinite(sent_at[k]):
                    rtt[k] = now - sent_at[k]
                log("ca", pkt.step, pkt.seq, "delivered")
            else:
                if 0 <= pkt.step < steps:
                    late[pkt.step] = True
                log("ca", pkt.step, pkt.seq, "late")

        def receive(data: bytes, now: float, copy: tuple[int, int] | None = None) -> None:
            """A datagram reached the plant's socket at ``now`` (``copy``: ``(step, seq)`` of
            the datagram the link duplicated)."""
            try:
                pkt = self.decoder.decode(data, time.time())
            except PacketError as exc:
                self.decoder.counts[exc.kind] += 1
                if copy is not None and exc.kind == "replayed":
                    log("ca", copy[0], copy[1], "duplicate")
                else:
                    log("ca", -1, -1, f"rejected:{exc.kind}")
                return
            self.decoder.accepted += 1
            if pkt.session != self.session:
                log("ca", pkt.step, pkt.seq, "rejected:foreign_session")
                return
            log("ca", pkt.step, pkt.seq, "received")
            if not 0 <= pkt.step < steps or not a_ok[pkt.step]:
                log("ca", pkt.step, pkt.seq, "dropped_by_link")
                return
            if self.duplicate["ca"] > 0 and net_rng.random() < self.duplicate["ca"]:
                push(now + hold("ca"), "raw_copy", (data, (pkt.step, pkt.seq)))
            d = hold("ca")
            if d > 0:
                push(now + d, "ctrl", pkt)
            else:
                deliver(pkt, now)

        def pump(until: float, stop_on_packet: bool) -> None:
            while True:
                now = perf()
                while queue and queue[0][0] <= now:
                    due, _, kind, payload = heapq.heappop(queue)
                    if kind == "ctrl":
                        deliver(payload, due)
                    elif kind == "raw_copy":
                        receive(payload[0], due, copy=payload[1])
                    else:  # a held MEAS: (data, path, step, seq)
                        send(*payload)
                if stop_on_packet and state["got"] is not None:
                    return
                if now >= until:  # what already arrived is judged by its arrival time
                    while (got := recv(sock, 0.0)) is not None:
                        receive(got[0], got[2])
                    return
                nxt = min(until, queue[0][0]) if queue else until
                got = recv(sock, max(nxt - now, 1e-4))
                if got is not None:
                    receive(got[0], got[2])

        done, interrupted = 0, False
        try:
            for k in range(steps):
                t_k = t0 + k * dt
                pump(t_k, stop_on_packet=False)
                start = perf()
                lag[k] = start - t_k
                dl = t_k + self.deadline * dt
                miss[k] = start > dl
                state.update(current=k, deadline=dl, after=start, got=None)
                xk = x[k]
                if r.output_feedback:  # the simulator's arithmetic (lossympc.sim.affine)
                    r.sensor_map.one(xk, None, v[k], y[k])  # type: ignore[index]
                else:
                    y[k] = xk
                data, seq = plant_packet(ACK, k, None)
                send(data, "ack", k, seq)
                data, seq = plant_packet(MEAS, k, y[k])
                if not s_ok[k]:
                    log("sc", k, seq, "dropped_by_link")
                else:
                    copies = 2 if (self.duplicate["sc"] > 0
                                   and net_rng.random() < self.duplicate["sc"]) else 1
                    for _ in range(copies):
                        d = hold("sc")
                        if d > 0:
                            push(perf() + d, "meas", (data, "sc", k, seq))
                        else:
                            send(data, "sc", k, seq)
                pump(dl, stop_on_packet=True)
                pkt = state["got"]
                cp = None if pkt is None else ControlPacket(pkt.u0, pkt.ubar, pkt.xbar_N)
                _, source = buf.step(cp, out=u[k])
                src[k] = source.value
                acks.append(Ack(k, source.value, u[k].copy()))
                del acks[: -self.history]
                r.plant_map.one(xk, u[k], w[k], x[k + 1])  # x+ = A x + B u + w, as simulated
                done = k + 1
        except KeyboardInterrupt:
            interrupted = True
        finally:
            try:
                data, seq = plant_packet(FIN, done, None)
                send(data, "ack", done, seq)
            finally:
                sock.close()
        info = {
            "rejected": dict(self.decoder.counts),
            "accepted": self.decoder.accepted,
            "wall_seconds": perf() - t0,
        }
        return self._log(done, interrupted, x, u, y, src, got_ctrl, s_ok, a_ok, late, miss,
                         lag, rtt, packets, info)

    def _log(self, done, interrupted, x, u, y, src, got_ctrl, s_ok, a_ok, late, miss, lag, rtt,
             packets, info) -> PlantLog:
        s = done
        n = x.shape[1]
        run = {
            "seed": self.seed,
            "episode": self.episode,
            "x": x[:s],
            "x_final": x[s],
            "xhat": np.full((s, n), np.nan),
            "xhat_final": np.full(n, np.nan),
            "xbar": np.full((s, n), np.nan),
            "u": u[:s],
            "y": y[:s],
            "y_received": s_ok[:s].copy(),
            "u_received": got_ctrl[:s],
            "u_source": src[:s],
            "feasible": np.zeros(s, dtype=bool),
            "status": np.full(s, "unknown"),
            "solve_time": np.full(s, np.nan),
            "step_time": np.full(s, np.nan),
        }
        extra = {
            "sc_link": s_ok[:s], "ca_link": a_ok[:s], "ctrl_late": late[:s],
            "ctrl_missing": a_ok[:s] & ~got_ctrl[:s] & ~late[:s],
            "deadline_miss": miss[:s], "lag": lag[:s], "rtt": rtt[:s],
            "controller_record": np.zeros(s, dtype=bool),
        }
        return PlantLog(run, extra, packets, s, interrupted, self.session, info)


def merge_controller_log(log: PlantLog, path: str | os.PathLike) -> int:
    """Fill ``xhat``, ``xbar``, ``feasible``, ``status``, ``solve_time``, ``step_time`` and
    ``y_received`` of ``log`` from the service's JSON-lines log (records of ``log``'s session;
    the last record of a step wins, e.g. after a restart). Once a log is merged, a step
    without a record (the service was down) counts as a lost measurement. Returns the steps
    filled."""
    run, s = log.run, log.steps
    filled = 0
    try:
        lines = Path(path).read_text().splitlines()
    except OSError:
        return 0
    for line in lines:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a kill
            continue
        if "event" in rec or rec.get("session") != log.session:
            continue
        k = rec.get("k")
        if not isinstance(k, int) or not 0 <= k < s or "xbar" not in rec:
            continue
        run["xhat"][k] = rec["xhat"]
        run["xbar"][k] = rec["xbar"]
        run["feasible"][k] = bool(rec.get("feasible", False))
        run["status"][k] = str(rec.get("status", ""))
        run["solve_time"][k] = float(rec.get("solve_time", np.nan))
        run["step_time"][k] = float(rec.get("step_time", np.nan))
        run["y_received"][k] = bool(rec.get("y_received", False))
        if not log.extra["controller_record"][k]:
            filled += 1
        log.extra["controller_record"][k] = True
    run["y_received"] &= log.extra["controller_record"]
    return filled


def write_plant_results(out_dir: str | os.PathLike, log: PlantLog, scenario: Any, design: Any,
                        meta: dict[str, Any]) -> dict[str, Any]:
    """Write ``episodes.nc``, ``summary.parquet`` (:mod:`lossympc.sim.results`, the extra
    per-step variables added), ``packets.parquet`` and ``network.json``; returns the checks
    (:func:`lossympc.netloop.check.check_run`)."""
    import pandas as pd

    from lossympc._atomic_io import atomic_path, write_json_atomic
    from lossympc.netloop.check import check_run
    from lossympc.sim.results import episodes_dataset, summarize, write_results

    if log.steps < 1:
        raise NetLoopError("the plant ran no step; nothing to write")
    ds = episodes_dataset([log.run], scenario, design, log.run["seed"])
    for name, arr in log.extra.items():
        ds[name] = (("episode", "k"), arr[None, :])
    summary = summarize(ds)
    checks = check_run(ds, scenario, design)
    ds.attrs["network"] = json.dumps({**meta, "session": log.session, "info": log.info})
    out = Path(out_dir)
    write_results(out, ds, summary)
    df = pd.DataFrame(log.packets, columns=list(PACKET_COLUMNS))
    with atomic_path(out / "packets.parquet", suffix=".parquet") as tmp:
        df.to_parquet(tmp, engine="pyarrow", index=False)
    counts = df.groupby(["path", "event"]).size()
    write_json_atomic(out / "network.json", {
        **meta, "session": log.session, "steps": log.steps, "interrupted": log.interrupted,
        "plant": log.info,
        "packet_counts": {f"{p}/{e}": int(c) for (p, e), c in counts.items()},
        "checks": checks,
    })
    return checks

