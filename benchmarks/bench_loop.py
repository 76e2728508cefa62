"""The controller over UDP on loopback: round-trip latency and the fastest loop rate.

Two cases: thesis-ch2 (fixed gains) and a 6-state linearized quadrotor with tube MPC.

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
        y = rng.uniform(-0.05, 0.05, p)  # near the origin: every OCP feasible
        data = encode_plant(key, MEAS, session, k + 1, k, time.time(), m, y, acks)
        t0 = time.perf_counter()
        s.sendto(data, ("127.0.0.1", port))
        try:
            reply = dec.decode(s.recvfrom(65535)[0], time.time())
        except TimeoutError:  # infeasible OCP: the service sends nothing
            out[k] = np.nan
            u_prev = np.zeros(m)
            continue
        out[k] = time.perf_counter() - t0
        u_prev = reply.u0
    s.close()
    if np.isnan(out).any():
        print(f"  {int(np.isnan(out).sum())} of {count} steps got no reply (infeasible OCP)")
    return out[np.isfinite(out)]


def rate_sweep(sc, design, overrides, seconds: float, dts: list[float]) -> list[dict]:
    rows = []
    for dt in dts:
        svc, port = start_service(sc.source, overrides, dt)  # the service paces by dt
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


def quadrotor_tube_toml(folder: str) -> str:
    """A linear scenario: the 6-state linearized quadrotor (3.20)-(3.21) at dt = 0.02 s,
    tube MPC with Q = 10 I, R = 0.001 I (the thesis' tube weights), Table 3.2's boxes,
    W a box of half-width 0.002 (ours: the scenario schema takes full-dimensional W),
    N = 20 (x0 is infeasible with N = 10)."""
    from lossympc.models.quadrotor import QuadrotorLimits, linear_discrete

    A, B = linear_discrete(0.02)
    lim = QuadrotorLimits()
    (xl, xh), (ul, uh) = lim.linear_state_box(), lim.linear_input_box()

    def f(M) -> str:
        return json.dumps(np.asarray(M, float).tolist())

    text = f"""name = "quadrotor-tube-6"
description = "6-state linearized quadrotor, dt = 0.02 s, tube MPC (bench_loop.py)"
scheme = "tube"
[system]
A = {f(A)}
B = {f(B)}
[sets]
W = {{ lower = {f(-0.002 * np.ones(6))}, upper = {f(0.002 * np.ones(6))} }}
X = {{ lower = {f(xl)}, upper = {f(xh)} }}
U = {{ lower = {f(ul)}, upper = {f(uh)} }}
[design]
Q = {f(10 * np.eye(6))}
R = {f(0.001 * np.eye(3))}
N = 20
[simulation]
x0 = [0.3, 0.0, -0.3, 0.0, 0.2, 0.0]
steps = 100
seed = 0
"""
    path = os.path.join(folder, "quadrotor-tube-6.toml")
    with open(path, "w") as fh:
        fh.write(text)
    return path


def bench_case(name: str, source: str, overrides: tuple[str, ...], args) -> dict:
    sc = load_scenario(source, overrides)
    design = design_from_scenario(sc)
    p = sc.C.shape[0] if design.C is not None and sc.C is not None else sc.n
    dims = (sc.n, sc.m, p, int(design.N))
    svc, port = start_service(source, overrides, 0.02)
    try:
        round_trip(port, dims, 100)  # warm up
        rt = round_trip(port, dims, args.count)
    finally:
        stop(svc)
    res: dict[str, Any] = {
        "scenario": name,
        "round_trip_median_ms": float(np.median(rt) * 1e3),
        "round_trip_p99_ms": float(np.quantile(rt, 0.99) * 1e3),
        "round_trips": args.count,
    }
    print(f"{name}: round trip over loopback: median {res['round_trip_median_ms']:.3f} ms, "
          f"p99 {res['round_trip_p99_ms']:.3f} ms ({args.count} steps)", flush=True)
    rows = rate_sweep(sc, design, overrides, args.seconds, [0.02, 0.01, 0.005, 0.002, 0.001])
    ok = [r for r in rows if r["deadline_misses"] == 0 and r["late_packets"] == 0]
    res["rates"] = rows
    res["largest_rate_without_misses_hz"] = max((r["rate_hz"] for r in ok), default=None)
    print(f"{name}: largest rate without deadline misses or late packets: "
          f"{res['largest_rate_without_misses_hz']} Hz", flush=True)
    return res


def main() -> None:
    import tempfile

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=int, default=2000, help="round trips")
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds per rate")
    ap.add_argument("--out", default=None, help="JSON results file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("thesis-ch2", "thesis-ch2", GAINS),
                 ("quadrotor-tube-6", quadrotor_tube_toml(tmp), ())]
        res = {"cases": [bench_case(name, src, ov, args) for name, src, ov in cases]}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
