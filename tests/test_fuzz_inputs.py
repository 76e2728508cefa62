"""Hypothesis fuzzing of scenario files and --set values: every bad input is a one-line
user error (LossyMPCError / ValueError / OSError, what the CLI prints with exit status 2),
never another exception, a long echo of the input, or a hang.

Most examples call the loaders in-process (fast); a few run the CLI as a subprocess to check
the exit status and the single stderr line end to end.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
from contextlib import contextmanager
from datetime import timedelta
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lossympc.errors import LossyMPCError
from lossympc.scenarios import load_scenario
from lossympc.sim.campaign import load_problem

ROOT = Path(__file__).resolve().parents[1]
BUILTIN = ROOT / "src" / "lossympc" / "scenarios" / "builtin"
BASES = ("thesis-ch2", "mayne2005-tube", "thesis-ch3-regulation")
KEYS = (
    "name", "description", "scheme", "kind", "system.A", "system.B", "system.C", "sets.W",
    "sets.V", "sets.X", "sets.U", "sets.E0", "sets.W.lower", "sets.X.A", "network.sensor",
    "network.actuator", "network.sensor.tau", "network.sensor.T", "network.sensor.model",
    "network.sensor.file", "network.sensor.values", "network.actuator.p", "design.N",
    "design.Q", "design.R", "design.K", "design.L", "design.erpi_tau", "simulation.x0",
    "simulation.steps", "simulation.seed", "simulation.e0", "simulation.disturbance",
    "limits", "limits.steps", "limits.N", "control.N", "control.scheme", "control.ratio",
    "wind.bound", "simulation.duration", "plant", "network",
)  # fmt: skip
#: Longest error message accepted (it names the key and the file, with a short excerpt).
MAX_MESSAGE = 1500
OK_ERRORS = (LossyMPCError, ValueError, OSError)


class Hang(Exception):
    pass


@contextmanager
def hard_timeout(seconds: float):
    """Interrupt a call that hangs (SIGALRM; tests run in the main thread)."""

    def on_alarm(signum, frame):
        raise Hang(f"no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def toml_value(v) -> str:
    """A Python value as TOML value text (strings JSON-escaped, which TOML reads)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


scalars = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.sampled_from([0, 1, -1, 2, 3, 10**9, 10**23, 2**63, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e300, -1e300, 5e-324, 0.0, -0.0, 0.5, 1.9]),
    st.booleans(),
    st.text(max_size=30),
    st.sampled_from(["bounded", "bernoulli", "trace", "dos", "none", "gilbert-elliott", "tube",
                     "nominal", "lyapunov", "/dev/zero", "/proc/self/environ", "a\x00b", "é∂"]),
)  # fmt: skip
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=5),
        st.dictionaries(st.sampled_from(["model", "tau", "T", "p", "q", "file", "values",
                                         "lower", "upper", "A", "b", "start", "duration",
                                         "x"]), inner, max_size=4),  # fmt: skip
    ),
    max_leaves=12,
)
keys = st.one_of(
    st.sampled_from(KEYS),
    st.lists(st.text(min_size=1, max_size=8), min_size=1, max_size=4).map(".".join),
    st.integers(min_value=30, max_value=6000).map(lambda n: ".".join(["a"] * n)),
)
small_floats = st.floats(-5, 5, allow_nan=False) | st.sampled_from([0.0, 1.0, float("nan"),
                                                                  float("inf"), 1e300])
matrices = st.integers(1, 4).flatmap(
    lambda c: st.lists(st.lists(small_floats, min_size=c, max_size=c), min_size=1, max_size=4)
)
plausible = st.one_of(
    matrices,
    st.lists(small_floats, min_size=1, max_size=4),
    st.integers(-3, 300),
    st.fixed_dictionaries({"lower": st.lists(small_floats, min_size=1, max_size=3),
                           "upper": st.lists(small_floats, min_size=1, max_size=3)}),
    st.fixed_dictionaries({"model": st.sampled_from(["bounded", "bernoulli", "dos", "none",
                                                     "gilbert-elliott", "trace"])},
                          optional={"tau": st.integers(-1, 300), "T": st.integers(-1, 300),
                                    "p": small_floats, "q": small_floats,
                                    "start": st.integers(-1, 50), "duration": st.integers(-1, 300),
                                    "values": st.lists(st.integers(-1, 2), max_size=8)}),
)  # fmt: skip
known = st.tuples(st.sampled_from(KEYS), plausible | values).map(
    lambda kv: f"{kv[0]}={toml_value(kv[1])}"
)
override_texts = st.one_of(
    known, known, known, known,
    st.tuples(keys, values).map(lambda kv: f"{kv[0]}={toml_value(kv[1])}"),
    st.tuples(keys, st.text(max_size=40)).map(lambda kv: f"{kv[0]}={kv[1]}"),
    st.integers(min_value=40, max_value=20000).map(lambda n: "a=" + "[" * n + "]" * n),
    st.text(max_size=40),
)


def _load(base: str, overrides: list[str] | tuple[str, ...]) -> None:
    if base == "thesis-ch3-regulation" or str(base).endswith("quad.toml"):
        load_scenario(base, overrides)
    else:
        load_problem(base, overrides)


def _check_user_error(call) -> None:
    try:
        with hard_timeout(10):
            call()
    except OK_ERRORS as exc:
        msg = str(exc)
        assert msg.strip(), f"empty message from {type(exc).__name__}"
        assert len(msg) <= MAX_MESSAGE, f"{len(msg)}-character message: {msg[:300]}..."
    except RecursionError:
        pytest.fail("RecursionError (a traceback on the CLI)")
    except Hang as exc:
        pytest.fail(str(exc))


FUZZ = settings(
    max_examples=350, deadline=timedelta(seconds=3), database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.function_scoped_fixture],
)  # fmt: skip


@FUZZ
@given(base=st.sampled_from(BASES), typed=st.lists(known, min_size=1, max_size=3),
       other=st.none() | st.none() | override_texts)  # fmt: skip
def test_fuzz_set_values(base, typed, other):
    overrides = [*typed, *([other] if other is not None else [])]
    _check_user_error(lambda: _load(base, overrides))


def _mutations():
    line_edit = st.tuples(st.integers(0, 60), st.sampled_from(["drop", "dup", "insert", "swap"]),
                          st.text(max_size=40))  # fmt: skip
    return st.lists(line_edit, min_size=1, max_size=4)


@settings(FUZZ, max_examples=200)
@given(base=st.sampled_from(BASES), edits=_mutations(), raw=st.binary(max_size=64),
       use_raw=st.integers(0, 9))  # fmt: skip
def test_fuzz_scenario_files(tmp_path_factory, base, edits, raw, use_raw):
    lines = (BUILTIN / f"{base}.toml").read_text().splitlines()
    for at, op, text in edits:
        i = at % max(len(lines), 1)
        if op == "drop" and lines:
            lines.pop(i)
        elif op == "dup" and lines:
            lines.insert(i, lines[i])
        elif op == "insert":
            lines.insert(i, text)
        elif lines:  # swap a number on the line for a random token
            lines[i] = lines[i].replace("2", text[:8] or "1e400", 1)
    folder = tmp_path_factory.mktemp("fz")
    name = "quad.toml" if base == "thesis-ch3-regulation" else "s.toml"
    path = folder / name
    data = "\n".join(lines).encode("utf-8", "surrogatepass")
    path.write_bytes(raw + data if use_raw == 0 else data)
    _check_user_error(lambda: _load(str(path), ()))


def test_deep_toml_file_is_one_line_error(tmp_path):
    path = tmp_path / "deep.toml"
    path.write_text("a = " + "[" * 100_000 + "]" * 100_000 + "\n")
    _check_user_error(lambda: load_problem(str(path)))


CLI_CASES = [
    ["sets", "thesis-ch2", "--out", "{out}/s.json", "--set", "a" + ".a" * 5000 + "=1"],
    ["simulate", "thesis-ch2", "--out", "{out}/r", "--set", "design.N=1e300"],
    ["simulate", "thesis-ch2", "--out", "{out}/r", "--set",
     'network.sensor={model="trace", file="/proc/self/environ"}'],
    ["risk", "--channel", '{model="trace", file="/proc/self/environ"}', "--horizon", "10"],
]  # fmt: skip


@pytest.mark.parametrize("argv", CLI_CASES, ids=["deep-key", "float-N", "environ", "risk"])
def test_cli_bad_input_exits_2_with_one_line(tmp_path, argv):
    argv = [a.replace("{out}", str(tmp_path)) for a in argv]
    proc = subprocess.run([sys.executable, "-m", "lossympc.cli", *argv], capture_output=True,
                          text=True, timeout=60, env={"PYTHONPATH": str(ROOT / "src"),
                                                      "PATH": "/usr/bin:/bin"})  # fmt: skip
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lossympc: error: "), proc.stderr
    assert "Traceback" not in proc.stderr and len(lines[0]) <= MAX_MESSAGE
    assert "PYTHONPATH" not in proc.stderr  # the environment is never echoed
    assert list(tmp_path.iterdir()) == []
