"""The controller over UDP on loopback: round-trip latency and the fastest loop rate.

1. Round trip: a client sends MEAS packets (with the acknowledgement of the previous step)
   back to back to ``lossympc serve`` in another process and times each until its CTRL
   packet is back: decode + observer + QP + encode + two loopback hops. Median and p99.
2. Rate: the real-time plant (this process) against the service at shrinking dt, the
   scenario's links on both paths, ``--seconds`` per rate; the largest rate whose log shows
   no deadline miss and no late control packet.

Usage::

    python benchmarks/bench_loop.py --out out/bench_loop.json
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import subprocess
import sys
import time
from typing import Any

import numpy as np

from lossympc.control.design import design_from_scenario
from lossympc.netloop.packet import CTRL, MEAS, Ack, Decoder, encode_plant
from lossympc.netloop.plant import RealTimePlant
from lossympc.scenarios import load_scenario

KEY = os.urandom(16).hex()
GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")


def start_service(scenario: str, overrides: tuple[str, ...], dt: float) -> tuple[Any, int]:
    sets = [a for o in overrides for a in ("--set", o)]
    env = dict(os.environ, LOSSYMPC_KEY=KEY)
    p = subprocess.Popen([sys.executable, "-m", "lossympc.cli", "serve", scenario, *sets,
                          "--listen", "127.0.0.1:0", "--dt", repr(dt)],
                         stdout=subprocess.PIPE, text=True, env=env)
    line = p.stdout.readline()
    if "listening on" not in line:
        p.kill()
        raise SystemExit(f"service did not start: {line!r}")
    return p, int(line.rsplit(":", 1)[1])


def stop(p) -> None:
    p.send_signal(signal.SIGINT)
    p.communicate(timeout=30)


def round_trip(port: int, dims: tuple[int, int, int, int], count: int) -> np.ndarray:
    n, m, p, N = dims
    key = KEY.encode()
    dec = Decoder(key, dims, (CTRL,))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    session = int.from_bytes(os.urandom(4), "big")
    rng = np.random.default_rng(0)
    out = np.empty(count)
    u_prev = np.zeros(m)
    for k in range(count):
        acks = [Ack(k - 1, "new", u_prev)] if k else []
        y = rng.uniform(-0.5, 0.5, p)
        data = encode_plant(key, MEAS, session, k + 1, k, time.time(), m, y, acks)
        t0 = time.perf_counter()
        s.sendto(data, ("127.0.0.1", port))
        reply = dec.decode(s.recvfrom(65535)[0], time.time())
        out[k] = time.perf_counter() - t0
        u_prev = reply.u0
    s.close()
    return out


def rate_sweep(sc, design, overrides, seconds: float, dts: list[float]) -> list[dict]:
    rows = []
    for dt in dts:
        svc, port = start_service(sc.source, overrides, dt)
        try:
            steps = max(50, round(seconds / dt))
            plant = RealTimePlant(sc, design, KEY.encode(), ("127.0.0.1", port), dt=dt,
                                  steps=steps, seed=0)
            log = plant.run()
        finally:
            stop(svc)
        rtt = log.extra["rtt"][np.isfinite(log.extra["rtt"])]
        rows.append({
            "dt": dt, "rate_hz": 1 / dt, "steps": steps,
            "deadline_misses": int(log.extra["deadline_miss"].sum()),
            "late_packets": int(log.extra["ctrl_late"].sum()),
            "max_lag_ms": float(np.max(log.extra["lag"]) * 1e3),
            "rtt_median_ms": float(np.median(rtt) * 1e3) if rtt.size else None,
        })
        print(f"dt = {dt * 1e3:g} ms: {rows[-1]}", flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=2000, help="round trips")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds per rate")
    ap.add_argument("--out", default=None, help="JSON results file")
    args = ap.parse_args()
    sc = load_scenario("thesis-ch2", GAINS)
    design = design_from_scenario(sc)
    ctrl_dims = (2, 1, 1, int(design.N))
    svc, port = start_service("thesis-ch2", GAINS, 0.02)
    try:
        round_trip(port, ctrl_dims, 100)  # warm up
        rt = round_trip(port, ctrl_dims, args.count)
    finally:
        stop(svc)
    res = {
        "scenario": "thesis-ch2",
        "round_trip_median_ms": float(np.median(rt) * 1e3),
        "round_trip_p99_ms": float(np.quantile(rt, 0.99) * 1e3),
        "round_trips": args.count,
    }
    print(f"round trip over loopback: median {res['round_trip_median_ms']:.3f} ms, p99 "
          f"{res['round_trip_p99_ms']:.3f} ms ({args.count} steps)", flush=True)
    rows = rate_sweep(sc, design, GAINS, args.seconds, [0.02, 0.01, 0.005, 0.002, 0.001])
    ok = [r for r in rows if r["deadline_misses"] == 0 and r["late_packets"] == 0]
    res["rates"] = rows
    res["largest_rate_without_misses_hz"] = max((r["rate_hz"] for r in ok), default=None)
    print(f"largest rate without deadline misses or late packets: "
          f"{res['largest_rate_without_misses_hz']} Hz")
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
