"""``lossympc hil``: the controller service and the plant as two processes on 127.0.0.1.

The link is built into the plant on both paths (:mod:`lossympc.netloop.plant`), so the
loop is two processes: ``lossympc serve`` (port chosen by the kernel, reported on its
first output line) and ``lossympc plant`` against it, sharing a fresh random key through
``LOSSYMPC_KEY``. When the plant is done the service gets SIGTERM (both commands take it as
Ctrl-C; SIGINT would not reach a child that inherited it ignored, as everything started in
the background by a shell does). Faults on request: the
service killed (SIGKILL) ``--kill-controller-at`` seconds after the plant starts, and
restarted on the same port ``--restart-after`` seconds later. The plant's summary is
printed; ``DIR/network.json`` gets the fault events and the service's output.
"""

from __future__ import annotations

import argparse
import json
import queue
import re
import secrets
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from lossympc._atomic_io import ensure_dir
from lossympc.errors import LossyMPCError

__all__ = ["run_hil"]

_LISTEN = re.compile(r"listening on ([0-9.]+):(\d+)")


class _Proc:
    """A child process whose output lines are collected by a thread."""

    def __init__(self, cmd: list[str], env: dict[str, str]) -> None:
        self.lines: queue.Queue[str] = queue.Queue()
        self.out: list[str] = []
        self.p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, env=env, bufsize=1)
        self.t = threading.Thread(target=self._read, daemon=True)
        self.t.start()

    def _read(self) -> None:
        assert self.p.stdout is not None
        for line in self.p.stdout:
            self.out.append(line.rstrip("\n"))
            self.lines.put(line)

    def wait_line(self, pattern: re.Pattern[str] | str, timeout: float) -> re.Match | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.1)
            except queue.Empty:
                if self.p.poll() is not None and self.lines.empty():
                    return None
                continue
            m = re.search(pattern, line)
            if m:
                return m
        return None

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 15.0) -> int:
        if self.p.poll() is None:
            self.p.send_signal(sig)
            try:
                self.p.wait(timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait()
        self.t.join(5)
        return int(self.p.returncode)


def _scenario_args(args: argparse.Namespace) -> list[str]:
    out = [str(args.scenario)]
    for o in args.overrides:
        out += ["--set", o]
    if args.dt is not None:
        out += ["--dt", repr(args.dt)]
    if getattr(args, "no_cache", False):
        out.append("--no-cache")
    return out


def _link_args(args: argparse.Namespace) -> list[str]:
    out: list[str] = []
    for flag, v in (("--sensor-link", args.sensor_link), ("--actuator-link", args.actuator_link),
                    ("--steps", args.steps), ("--duration", args.duration),
                    ("--seed", args.seed)):
        if v is not None:
            out += [flag, str(v)]
    out += ["--delay", repr(args.delay), "--jitter", repr(args.jitter),
            "--duplicate", repr(args.duplicate), "--deadline", repr(args.deadline)]
    return out


def _start_service(cli: list[str], scen: list[str], env: dict[str, str], log: Path,
                   port: int) -> tuple[_Proc, int]:
    svc = _Proc([*cli, "serve", *scen, "--listen", f"127.0.0.1:{port}", "--log", str(log)], env)
    m = svc.wait_line(_LISTEN, 180)
    if m is None:
        svc.stop(signal.SIGKILL)
        tail = "; ".join(svc.out[-3:]) or "no output"
        raise LossyMPCError(f"hil: the controller service did not start ({tail})")
    return svc, int(m.group(2))


def run_hil(args: argparse.Namespace) -> int:
    """Run the loop of ``args`` (see :func:`lossympc.netloop.commands._add_hil`)."""
    out: Path = args.out
    from lossympc.cli import _is_quadrotor_source, _load

    if _is_quadrotor_source(args):
        raise LossyMPCError(
            f"{args.scenario}: the network loop runs linear scenarios; the quadrotor over the "
            "network is not built yet (use 'lossympc simulate' for it)"
        )
    _load(args)  # a bad scenario fails here, before any process starts or file is written
    ensure_dir(out, "--out")  # with its absent parents (checked by _check_out_dir)
    log = out / "controller.jsonl"
    log.unlink(missing_ok=True)
    from lossympc.netloop.commands import _child_env

    env_child = _child_env(secrets.token_hex(32))
    cli = [sys.executable, "-m", "lossympc.cli"]
    scen = _scenario_args(args)
    faults: list[dict[str, Any]] = []
    services: list[_Proc] = []
    plant: _Proc | None = None
    interrupted = False
    try:
        svc, port = _start_service(cli, scen, env_child, log, 0)
        services.append(svc)
        plant = _Proc([*cli, "plant", *scen, "--controller", f"127.0.0.1:{port}",
                       "--out", str(out), "--controller-log", str(log), *_link_args(args)],
                      env_child)
        if plant.wait_line(r"plant, \d+ steps", 180) is None:
            raise LossyMPCError("hil: the plant did not start; " + "; ".join(plant.out[-3:]))
        t_start = time.monotonic()
        if args.kill_controller_at is not None:
            time.sleep(max(0.0, args.kill_controller_at))
            svc.stop(signal.SIGKILL)
            faults.append({"event": "controller killed", "t": time.monotonic() - t_start})
            if args.restart_after is not None:
                time.sleep(max(0.0, args.restart_after))
                faults.append({"event": "controller restart", "t": time.monotonic() - t_start})
                svc, _ = _start_service(cli, scen, env_child, log, port)
                services.append(svc)
                faults.append({"event": "controller listening", "t": time.monotonic() - t_start})
        plant.p.wait()
        plant.t.join(5)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        rc_plant = plant.stop(signal.SIGTERM, 60) if plant is not None else 2
        for s in services:
            s.stop(signal.SIGTERM)
    errors = []
    if plant is not None:
        for line in plant.out:
            if line.startswith("lossympc: error"):
                errors.append(line.removeprefix("lossympc: error: "))
            else:
                print(line)
    net = out / "network.json"
    if net.is_file():
        from lossympc._atomic_io import write_json_atomic

        data = json.loads(net.read_text())
        data["faults"] = faults
        data["controller_output"] = [line for s in services for line in s.out]
        write_json_atomic(net, data)
        for f in faults:
            print(f"fault: {f['event']} at {f['t']:.2f} s")
        if services and services[-1].out:
            print("controller: " + services[-1].out[-1])
        if args.strict and not data["checks"]["ok"]:
            return 1
    if interrupted:
        return 130
    if rc_plant not in (0, 130):
        why = errors[-1] if errors else f"status {rc_plant}"
        raise LossyMPCError(f"hil: the plant failed: {why}")
    return 0
