"""The ``serve``, ``plant`` and ``hil`` subcommands (registered by :mod:`lossympc.cli`).

Heavy modules are imported inside the command functions so that ``lossympc --help`` stays
fast. Errors follow the CLI's rule: a :class:`~lossympc.errors.LossyMPCError` becomes one
line on stderr and exit status 2. Ctrl-C (SIGINT) or SIGTERM ends ``serve`` with status 0
and ``plant`` after the current step with its files written (status 130).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from pathlib import Path
from typing import Any

from lossympc.errors import LossyMPCError

__all__ = ["register"]

DEFAULT_DT = 0.02


def _sigterm_as_interrupt() -> None:
    def handler(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, handler)


def _common(p: argparse.ArgumentParser) -> None:
    from lossympc.cli import _add_scenario_args

    _add_scenario_args(p)
    p.add_argument("--key-file", type=Path, default=None, metavar="FILE",
                   help="shared HMAC key (chmod 600); default: the LOSSYMPC_KEY variable")
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help=f"sampling period in s (default: system.dt if given, else {DEFAULT_DT})")
    p.add_argument("--no-cache", dest="no_cache", action="store_true",
                   help="design afresh and leave the design cache alone (default: reuse the "
                   "design of the same scenario from the cache, as 'simulate' does; a "
                   "restarted controller then re-joins without redoing the gain search)")


def _link_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--sensor-link", default=None, metavar="TABLE",
                   help="S-C link model instead of the scenario's, TOML table, e.g. "
                   "'{model=\"bernoulli\", p=0.3}' (the design keeps the scenario's bounds)")
    p.add_argument("--actuator-link", default=None, metavar="TABLE",
                   help="C-A link model instead of the scenario's (as --sensor-link)")
    p.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="hold each datagram S seconds on both links (default 0)")
    p.add_argument("--jitter", type=float, default=0.0, metavar="S",
                   help="plus U[0, S] seconds on both links (default 0)")
    p.add_argument("--duplicate", type=float, default=0.0, metavar="P",
                   help="probability that a link delivers a datagram twice (default 0)")
    p.add_argument("--deadline", type=float, default=0.75, metavar="F",
                   help="CTRL k must arrive within F*dt of t_k (default 0.75)")
    p.add_argument("--seed", type=int, default=None, metavar="S",
                   help="seed of the link patterns and disturbances (default simulation.seed)")
    steps = p.add_mutually_exclusive_group()
    steps.add_argument("--steps", type=int, default=None, metavar="N",
                       help="steps to run (default simulation.steps)")
    steps.add_argument("--duration", type=float, default=None, metavar="S",
                       help="seconds to run (steps = S / dt)")


def _scenario_design(args: argparse.Namespace) -> tuple[Any, Any, float]:
    from lossympc.cli import _is_quadrotor_source, _load

    if _is_quadrotor_source(args):
        raise LossyMPCError(
            f"{args.scenario}: the network loop runs linear scenarios; the quadrotor over the "
            "network is not built yet (use 'lossympc simulate' for it)"
        )
    scenario = _load(args)
    dt = args.dt if args.dt is not None else float(
        scenario.raw.get("system", {}).get("dt", DEFAULT_DT))
    if not dt > 0:
        raise LossyMPCError(f"--dt must be > 0; got {dt}")
    from lossympc.control.design_cache import cached_design

    found = cached_design(scenario, use_cache=not getattr(args, "no_cache", False))
    return scenario, found.design, dt


def _table(text: str | None, option: str) -> dict | None:
    import tomllib

    if text is None:
        return None
    try:
        spec = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError as exc:
        raise LossyMPCError(f"{option} {text}: not a TOML table ({exc})") from None
    if not isinstance(spec, dict):
        raise LossyMPCError(f"{option} {text}: expected a table like {{model=\"bernoulli\"}}")
    from lossympc.network.channels import channel_from_spec

    channel_from_spec(spec)  # raises a ChannelSpecError naming the problem
    return spec


# --------------------------------------------------------------------------- serve


def _add_serve(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("serve", help="the controller as a UDP service (authenticated packets)")
    _common(p)
    p.add_argument("--listen", default="127.0.0.1:5800", metavar="HOST:PORT",
                   help="address to listen on (default 127.0.0.1:5800; port 0: any free)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --listen address (packets are not encrypted)")
    p.add_argument("--sc-wait", type=float, default=None, metavar="S",
                   help="after 'step k started', wait S s for y_k before solving without it "
                   "(default 0.2*dt)")
    p.add_argument("--log", type=Path, default=None, metavar="FILE.jsonl",
                   help="append one JSON line per acknowledged step and per event")
    p.add_argument("--for", dest="serve_for", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: until Ctrl-C)")
    p.set_defaults(func=_cmd_serve)


def _cmd_serve(args: argparse.Namespace) -> int:
    from lossympc.netloop.packet import load_key
    from lossympc.netloop.service import ControllerService, check_bind, parse_address

    host, port = parse_address(args.listen, "--listen")
    check_bind(host, args.allow_remote)
    key = load_key(args.key_file)
    if args.log is not None and not args.log.parent.is_dir():
        raise LossyMPCError(f"--log {args.log}: folder '{args.log.parent}' does not exist")
    scenario, design, dt = _scenario_design(args)
    _sigterm_as_interrupt()
    svc = ControllerService(scenario, design, key, (host, port), dt=dt, sc_wait=args.sc_wait,
                            log=args.log, allow_remote=args.allow_remote)
    h, pt = svc.address[:2]
    print(f"{scenario.name}: scheme {design.scheme}, listening on {h}:{pt}", flush=True)
    counts = svc.serve(args.serve_for)
    rej = ", ".join(f"{k} {v}" for k, v in counts["rejected"].items())
    print(f"stopped: {counts['accepted']} datagrams accepted, {counts['solved']} steps solved, "
          f"{counts['sent']} control packets sent, {counts['joins']} cold joins; rejected: {rej}",
          flush=True)
    return 0


# --------------------------------------------------------------------------- plant


def _add_plant(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("plant", help="the plant in real time against a controller service; "
                       "DIR/episodes.nc, summary.parquet, packets.parquet, network.json")
    _common(p)
    p.add_argument("--controller", required=True, metavar="HOST:PORT",
                   help="address of 'lossympc serve'")
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="results folder")
    p.add_argument("--controller-log", type=Path, default=None, metavar="FILE.jsonl",
                   help="the service's --log, read at the end for x̂, x̄ and the OCP status "
                   "(without it they are NaN and the E and S checks are skipped)")
    _link_args(p)
    p.set_defaults(func=_cmd_plant)


def _check_link_args(args: argparse.Namespace) -> None:
    """The checks ``plant`` and ``hil`` share (before any design or process starts)."""
    if args.duration is not None and not args.duration > 0:
        raise LossyMPCError(f"--duration must be > 0 s; got {args.duration}")
    if args.steps is not None and args.steps < 1:
        raise LossyMPCError(f"--steps must be >= 1; got {args.steps}")
    if args.seed is not None and args.seed < 0:
        raise LossyMPCError(f"--seed must be >= 0; got {args.seed}")
    if not 0 <= args.duplicate <= 1:
        raise LossyMPCError(f"--duplicate must be a probability; got {args.duplicate}")
    for flag in ("delay", "jitter"):
        if not getattr(args, flag) >= 0:
            raise LossyMPCError(f"--{flag} must be >= 0 s; got {getattr(args, flag)}")
    if not 0 < args.deadline <= 1:
        raise LossyMPCError(f"--deadline must be in (0, 1] (a fraction of dt); got "
                            f"{args.deadline}")
    if args.dt is not None and not args.dt > 0:
        raise LossyMPCError(f"--dt must be > 0; got {args.dt}")
    _table(args.sensor_link, "--sensor-link")
    _table(args.actuator_link, "--actuator-link")


def _plant_from_args(args: argparse.Namespace, scenario: Any, design: Any, dt: float,
                     key: bytes) -> Any:
    from lossympc.netloop.plant import RealTimePlant
    from lossympc.netloop.service import parse_address

    controller = parse_address(args.controller, "--controller")
    steps = args.steps
    if args.duration is not None:
        steps = max(1, round(args.duration / dt))
    both = lambda v: {"sc": v, "ca": v}  # noqa: E731
    return RealTimePlant(
        scenario, design, key, controller, dt=dt, steps=steps, seed=args.seed,
        deadline=args.deadline,
        sensor_link=_table(args.sensor_link, "--sensor-link"),
        actuator_link=_table(args.actuator_link, "--actuator-link"),
        delay=both(args.delay), jitter=both(args.jitter), duplicate=both(args.duplicate),
    )


def _cmd_plant(args: argparse.Namespace) -> int:
    import time

    from lossympc.cli import _check_out_dir
    from lossympc.netloop.packet import load_key
    from lossympc.netloop.plant import merge_controller_log, write_plant_results
    from lossympc.netloop.service import parse_address

    _check_out_dir(args.out)
    parse_address(args.controller, "--controller")
    _check_link_args(args)
    key = load_key(args.key_file)
    scenario, design, dt = _scenario_design(args)
    plant = _plant_from_args(args, scenario, design, dt, key)
    _sigterm_as_interrupt()
    print(f"{scenario.name}: plant, {plant.steps} steps at dt = {dt:g} s against "
          f"{args.controller}", flush=True)
    log = plant.run()
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the files get written whatever comes
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if args.controller_log is not None:
        time.sleep(0.2)  # the service logs the last acknowledgements
        merge_controller_log(log, args.controller_log)
    meta = _meta(args, plant, dt)
    checks = write_plant_results(args.out, log, scenario, design, meta)
    _print_summary(scenario, design, log, checks, args.out)
    return 130 if log.interrupted else 0


def _meta(args: argparse.Namespace, plant: Any, dt: float) -> dict[str, Any]:
    return {
        "dt": dt, "deadline": plant.deadline, "controller": args.controller,
        "links": plant.link_specs, "delay": plant.delay, "jitter": plant.jitter,
        "duplicate": plant.duplicate, "seed": plant.seed,
    }


def _print_summary(scenario: Any, design: Any, log: Any, checks: dict, out: Path) -> None:
    import numpy as np

    rtt = log.extra["rtt"]
    rtt_ok = rtt[np.isfinite(rtt)]
    med = f"{np.median(rtt_ok) * 1e3:.2f} ms" if rtt_ok.size else "n/a"
    print(f"{scenario.name}: scheme {design.scheme}, 1 episode x {log.steps} steps over UDP"
          f"{' (interrupted)' if log.interrupted else ''}, seed {log.run['seed']}, "
          f"{log.info['wall_seconds']:.2f} s, median round trip {med}")
    lines = []
    for name, label in (("state", "state constraint"), ("input", "input constraint"),
                        ("error_in_E", "x - x̂ in E"),
                        ("dev_in_S_buffered", "x̂ - x̄ in S on buffered steps"),
                        ("dev_in_Z", "x - x̄ in Z")):
        if name in checks:
            c = checks[name]
            lines.append(f"{label}: {'ok' if c['ok'] else 'BROKEN at steps ' + _few(c['steps'])}")
    for name, label in (("sc_pattern", "S-C"), ("ca_pattern", "C-A")):
        c = checks[name]
        if c["bounds"] is None:
            lines.append(f"{label} pattern: drop rate {c['drop_rate']:.3f}, no design bounds")
        else:
            tau, T = c["bounds"]
            state = "within" if c["ok"] else "BROKE"
            where = "" if c["ok"] else " at steps " + _few(c["steps"])
            lines.append(f"{label} pattern: drop rate {c['drop_rate']:.3f}, {state} "
                         f"tau={tau}, T={T}{where}")
    def count(name: str) -> int:
        return len(checks.get(name, {"steps": []})["steps"])

    lines.append(f"deadline misses: {count('deadline_misses')}, late control packets: "
                 f"{count('late_packets')}, missing control packets: {count('missing_packets')}"
                 f", late measurements: {count('late_measurements')}, steps without a "
                 f"controller record: {checks['unknown']['steps']}")
    src = log.run["u_source"]
    lines.append("inputs applied: " + ", ".join(
        f"{s} {int((src == s).sum())}" for s in ("new", "buffer", "terminal", "zero", "none")
        if (src == s).any()))
    for line in lines:
        print(line)
    print(f"guarantees {'hold' if checks['ok'] else 'BROKEN'} on the log")
    print(f"wrote {out / 'episodes.nc'}, {out / 'summary.parquet'}, {out / 'packets.parquet'} "
          f"and {out / 'network.json'}")


def _few(steps: list[int]) -> str:
    return ", ".join(map(str, steps[:8])) + (f" ... ({len(steps)} steps)" if len(steps) > 8
                                             else "")


# --------------------------------------------------------------------------- hil


def _add_hil(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("hil", help="controller and plant as processes on 127.0.0.1, the "
                       "guarantees checked on the log")
    from lossympc.cli import _add_scenario_args

    _add_scenario_args(p)
    p.add_argument("--out", required=True, type=Path, metavar="DIR", help="results folder")
    p.add_argument("--dt", type=float, default=None, metavar="S",
                   help=f"sampling period in s (default: system.dt if given, else {DEFAULT_DT})")
    p.add_argument("--no-cache", dest="no_cache", action="store_true",
                   help="design afresh in the controller and the plant (default: both reuse the "
                   "design cache, so a restarted controller re-joins without a gain search)")
    _link_args(p)
    p.add_argument("--kill-controller-at", type=float, default=None, metavar="S",
                   help="fault: SIGKILL the controller S seconds after the plant starts")
    p.add_argument("--restart-after", type=float, default=None, metavar="S",
                   help="fault: restart the killed controller S seconds later")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 1 when a guarantee is broken on the log")
    p.set_defaults(func=_cmd_hil)


def _cmd_hil(args: argparse.Namespace) -> int:
    from lossympc.cli import _check_out_dir
    from lossympc.netloop.hil import run_hil

    _check_out_dir(args.out)
    _check_link_args(args)
    if args.restart_after is not None and args.kill_controller_at is None:
        raise LossyMPCError("--restart-after needs --kill-controller-at")
    for flag in ("kill_controller_at", "restart_after"):
        v = getattr(args, flag)
        if v is not None and not v >= 0:
            raise LossyMPCError(f"--{flag.replace('_', '-')} must be >= 0 s; got {v}")
    return run_hil(args)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``serve``, ``plant`` and ``hil`` to the CLI's subparsers."""
    _add_serve(sub)
    _add_plant(sub)
    _add_hil(sub)


def _python() -> str:
    return sys.executable or "python3"


def _child_env(key_hex: str) -> dict[str, str]:
    env = dict(os.environ)
    env["LOSSYMPC_KEY"] = key_hex
    return env
