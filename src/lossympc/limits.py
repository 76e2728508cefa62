"""Bounded work: sizes checked against limits before any design, simulation or file write.

Every scenario goes through :func:`split_limits` (called by
:func:`~lossympc.scenarios.load_scenario_data`) before it is validated, and the CLI checks
its own sizes (``--episodes``, the sweep grid, ``risk --horizon``) with :func:`check`. A size
over its limit is a :class:`LimitError` naming the key, the value, the limit, why the limit
is there and how to raise it: ``--set limits.<key>=<value>`` (or a ``[limits]`` table in the
scenario file). The ``limits`` table is removed from the scenario before it is validated: it
changes what may run, never the results.

Defaults (what each bounds; estimates for one core and float64):

- ``states`` = 64: n, m, p and the width of every matrix; set operations (support
  functions, one LP per facet, Minkowski sums) grow faster than n^2 per facet;
- ``facets`` = 20000: rows of a set written as ``{A x <= b}`` (each costs LPs in the design);
- ``N`` = 500: the MPC horizon (``design.N``, quadrotor ``control.N``): the condensed QP has
  N m variables and a dense (N m)^2 Hessian (500 x 8 inputs: 128 MB);
- ``tau`` = 100, ``T`` = 100, ``phases`` = 10000: channel bounds (``tau``, ``T``, a DoS
  ``duration``, a trace's longest loss run, ``design.erpi_tau``): the design forms about
  tau x (T + 1) phase maps (powers of A) with an LP containment check each;
- ``steps`` = 100000: steps of one episode (a DoS ``start``/``period`` too);
- ``episodes`` = 10000000 and ``samples`` = 20000000: episodes x (steps + 1) recorded
  states per variable (20e6 x 8 B = 160 MB per state component in ``episodes.nc``);
- ``trace_bytes`` = 8 MiB and ``trace_length`` = 1000000: a trace file's size and an inline
  ``values`` list (a 50 MB trace took minutes in ``simulate``);
- ``grid`` = 10000: points of a sweep (one campaign each);
- ``horizon`` = 100000: ``risk --horizon`` (the dynamic programme is horizon x tau x T).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from lossympc.errors import ScenarioError

__all__ = [
    "DEFAULTS", "WHY", "LimitError", "Limits", "check", "limits_of", "override_limits",
    "split_limits",
]

DEFAULTS: Mapping[str, int] = {
    "states": 64,
    "facets": 20_000,
    "N": 500,
    "tau": 100,
    "T": 100,
    "phases": 10_000,
    "steps": 100_000,
    "episodes": 10_000_000,
    "samples": 20_000_000,
    "trace_bytes": 8 << 20,
    "trace_length": 1_000_000,
    "grid": 10_000,
    "horizon": 100_000,
}

WHY: Mapping[str, str] = {
    "states": "set operations grow faster than n^2 per facet",
    "facets": "every facet costs linear programmes in the design",
    "N": "the condensed QP has N*m variables and an (N*m)^2 Hessian",
    "tau": "the design forms about tau*(T+1) phase maps, an LP check each",
    "T": "the design forms about tau*(T+1) phase maps, an LP check each",
    "phases": "the design forms about tau*(T+1) phase maps, an LP check each",
    "steps": "one episode's run time and memory grow with its steps",
    "episodes": "the chunk list and the results grow with the episodes",
    "samples": "episodes.nc holds episodes*(steps+1) values per recorded variable",
    "trace_bytes": "a trace is read and replayed whole",
    "trace_length": "a trace is read and replayed whole",
    "grid": "a sweep runs one campaign per grid point",
    "horizon": "the risk computation is horizon*tau*T",
}

#: Largest scenario nesting accepted (tables in tables, arrays in arrays).
MAX_DEPTH = 32


class LimitError(ScenarioError):
    """A size over its limit (the message names key, value, limit, reason and the fix)."""


@dataclass(frozen=True)
class Limits:
    """The limits in force: :data:`DEFAULTS` updated by a scenario's ``[limits]`` table."""

    values: Mapping[str, int]

    @classmethod
    def from_table(cls, table: Any, source: str = "<scenario>") -> Limits:
        """Validate a ``limits`` table (keys of :data:`DEFAULTS`, integers >= 1)."""
        if table is None:
            return cls(dict(DEFAULTS))
        if not isinstance(table, Mapping):
            raise ScenarioError(
                f"{source}: limits: expected a table like limits.steps = 200000; got "
                f"{type(table).__name__}", key="limits",
            )
        values = dict(DEFAULTS)
        for key, value in table.items():
            if key not in DEFAULTS:
                raise ScenarioError(
                    f"{source}: limits.{str(key)[:40]}: unknown limit; known: "
                    f"{', '.join(DEFAULTS)}", key=f"limits.{str(key)[:40]}",
                )
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ScenarioError(
                    f"{source}: limits.{key}: expected an integer >= 1; got {_short(value)}",
                    key=f"limits.{key}",
                )
            values[key] = value
        return cls(values)

    def __getitem__(self, key: str) -> int:
        return self.values[key]


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def check(limits: Limits, key: str, what: str, value: int, source: str = "") -> None:
    """Raise :class:`LimitError` if ``value`` (the size ``what``, e.g. ``"design.N"``) is over
    ``limits[key]``."""
    limit = limits[key]
    if value > limit:
        where = f"{source}: " if source else ""
        raise LimitError(
            f"{where}{what} = {value} is over the limit {key} = {limit} ({WHY[key]}); if you "
            f"mean it, raise the limit with --set limits.{key}={value}",
            key=what,
        )


def _depth(obj: Any, limit: int) -> int:
    """Nesting depth of tables/arrays, counted without recursion, capped at ``limit + 1``."""
    stack = [(obj, 1)]
    deepest = 0
    while stack:
        node, d = stack.pop()
        deepest = max(deepest, d)
        if deepest > limit:
            return deepest
        if isinstance(node, Mapping):
            stack.extend((v, d + 1) for v in node.values())
        elif isinstance(node, list | tuple):
            stack.extend((v, d + 1) for v in node)
    return deepest


def _int(value: Any) -> int | None:
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _rows(value: Any) -> tuple[int, int] | None:
    """``(rows, widest row)`` of a list-of-lists matrix, else None."""
    if not isinstance(value, list):
        return None
    width = max((len(r) for r in value if isinstance(r, list)), default=0)
    return len(value), width


_TOKENS = re.compile(rb"[^\s,]+")


def _longest_loss_run(data: bytes) -> int:
    """Longest run of ``0`` tokens of a trace file (``#`` comments skipped); other tokens
    are the channel reader's business."""
    run = best = 0
    for line in data.splitlines():
        for tok in _TOKENS.findall(line.split(b"#", 1)[0]):
            run = run + 1 if tok == b"0" else 0
            best = max(best, run)
    return best


def _check_channel(lim: Limits, spec: Any, path: str, source: str, base: Path | None) -> None:
    if not isinstance(spec, Mapping):
        return
    for key in ("tau", "T"):
        v = _int(spec.get(key))
        if v is not None:
            check(lim, key, f"{path}.{key}", v, source)
    tau, T = _int(spec.get("tau")), _int(spec.get("T"))
    if tau is not None and T is not None and tau > 0 and T >= 0:
        check(lim, "phases", f"{path}.tau*({path}.T+1)", tau * (T + 1), source)
    if spec.get("model") == "dos":
        v = _int(spec.get("duration"))
        if v is not None:
            check(lim, "T", f"{path}.duration", v, source)
        for key in ("start", "period"):
            v = _int(spec.get(key))
            if v is not None:
                check(lim, "steps", f"{path}.{key}", v, source)
    values = spec.get("values")
    if isinstance(values, list):
        check(lim, "trace_length", f"{path}.values (entries)", len(values), source)
        run = best = 0
        for v in values:
            run = run + 1 if v == 0 and not isinstance(v, bool) else 0
            best = max(best, run)
        check(lim, "T", f"{path}.values (longest run of losses)", best, source)
    file = spec.get("file")
    if isinstance(file, str) and "\0" not in file:
        p = Path(file).expanduser()
        if base is not None and not p.is_absolute():
            p = base / p
        try:
            size = os.stat(p).st_size
        except OSError:
            return  # missing/unreadable: the channel reader says so, naming the file
        check(lim, "trace_bytes", f"{path}.file ({file}: bytes)", size, source)
        from lossympc._atomic_io import read_regular_file

        try:
            data = read_regular_file(p, lim["trace_bytes"], "trace file")
        except ValueError:
            return  # not a regular file: the channel reader says so
        check(lim, "T", f"{path}.file ({file}: longest run of losses)",
              _longest_loss_run(data), source)  # fmt: skip


def split_limits(
    data: Mapping[str, Any], source: str = "<scenario>", base_dir: str | os.PathLike | None = None
) -> tuple[dict[str, Any], Limits]:
    """Check a scenario dict (TOML, overrides applied, not yet validated) against its
    limits; return it without its ``limits`` table, and the limits.

    Raises :class:`LimitError` (a :class:`~lossympc.errors.ScenarioError`) naming the first
    size over its limit, or ScenarioError for a malformed ``limits`` table or a nesting
    deeper than :data:`MAX_DEPTH`."""
    if _depth(data, MAX_DEPTH) > MAX_DEPTH:
        raise ScenarioError(
            f"{source}: tables or arrays nested more than {MAX_DEPTH} deep; a scenario needs "
            "a few levels (e.g. sets.W.A = [[...]])"
        )
    out = dict(data)
    lim = Limits.from_table(out.pop("limits", None), source)
    base = Path(base_dir) if base_dir is not None else None
    system = out.get("system") if isinstance(out.get("system"), Mapping) else {}
    for name in ("A", "B", "C"):
        shape = _rows(system.get(name))
        if shape is not None:
            check(lim, "states", f"system.{name} (rows)", shape[0], source)
            check(lim, "states", f"system.{name} (columns)", shape[1], source)
    sets = out.get("sets") if isinstance(out.get("sets"), Mapping) else {}
    for name, spec in sets.items():
        if isinstance(spec, Mapping):
            shape = _rows(spec.get("A"))
            if shape is not None:
                check(lim, "facets", f"sets.{name}.A (rows)", shape[0], source)
                check(lim, "states", f"sets.{name}.A (columns)", shape[1], source)
            for key in ("lower", "upper", "b"):
                if isinstance(spec.get(key), list) and key != "b":
                    check(lim, "states", f"sets.{name}.{key} (entries)", len(spec[key]), source)
    for table in ("design", "control"):
        t = out.get(table)
        if isinstance(t, Mapping):
            v = _int(t.get("N"))
            if v is not None:
                check(lim, "N", f"{table}.N", v, source)
            v = _int(t.get("erpi_tau"))
            if v is not None:
                check(lim, "tau", f"{table}.erpi_tau", v, source)
            for name in ("Q", "R", "K", "L", "Qo", "Ro"):
                shape = _rows(t.get(name))
                if shape is not None:
                    check(lim, "states", f"{table}.{name} (rows)", shape[0], source)
                    check(lim, "states", f"{table}.{name} (columns)", shape[1], source)
    sim = out.get("simulation")
    if isinstance(sim, Mapping):
        v = _int(sim.get("steps"))
        if v is not None:
            check(lim, "steps", "simulation.steps", v, source)
        for key in ("x0", "e0"):
            if isinstance(sim.get(key), list):
                check(lim, "states", f"simulation.{key} (entries)", len(sim[key]), source)
        duration, dt = sim.get("duration"), sim.get("dt")
        if isinstance(duration, int | float) and isinstance(dt, int | float) and dt > 0:
            steps = duration / dt
            if math.isfinite(steps):
                check(lim, "steps", "simulation.duration/dt", int(steps), source)
    net = out.get("network")
    if isinstance(net, Mapping):
        for name in ("sensor", "actuator"):
            _check_channel(lim, net.get(name), f"network.{name}", source, base)
    return out, lim


def limits_of(name_or_path: str | os.PathLike, overrides: Any = ()) -> Limits:
    """The limits in force for a scenario (its ``[limits]`` table, then ``--set limits.*``)."""
    from lossympc.scenarios.loader import _read_source, apply_overrides

    data = apply_overrides(_read_source(os.fspath(name_or_path))[0], list(overrides))
    return Limits.from_table(data.get("limits"), str(name_or_path))


def override_limits(overrides: Any) -> Limits:
    """The limits given by ``limits.<key>=<value>`` overrides alone (commands without a
    scenario, e.g. ``risk``); any other key is refused."""
    from lossympc.scenarios.loader import apply_overrides

    for text in overrides:
        if not str(text).strip().startswith("limits."):
            raise ScenarioError(
                f"--set {str(text)[:60]}: only limits.<key>=<value> applies here"
            )
    return Limits.from_table(apply_overrides({}, list(overrides)).get("limits"), "--set")
