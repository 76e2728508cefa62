"""The command-line interface: listing, error contract (one line, exit 2), ``sets``."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import types
from importlib import resources
from pathlib import Path

import pytest

from lossympc.cli import main, write_json_atomic
from lossympc.errors import LossyMPCError

BUILTINS = ("thesis-ch2", "mayne2005-tube", "thesis-ch2-groupB")
THESIS = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml").read_text()


def run_main(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("lossympc: error: "), err
    for f in fragments:
        assert f in lines[0], err


def scenario_file(tmp_path: Path, old: str = "", new: str = "") -> Path:
    text = THESIS
    if old:
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


# --------------------------------------------------------------------------- scenarios


def test_scenarios_lists_builtins(capsys):
    code, out, err = run_main(capsys, "scenarios")
    assert code == 0 and err == ""
    lines = out.splitlines()
    for name in BUILTINS:
        assert any(line.startswith(name + " ") for line in lines), out
    assert "Group B" in out


def test_help_and_usage_errors(capsys):
    code, out, _ = run_main(capsys, "--help")
    assert code == 0 and "scenarios" in out and "sets" in out
    code, _, err = run_main(capsys)
    assert code == 2 and "Traceback" not in err
    code, _, err = run_main(capsys, "nosuchcommand")
    assert code == 2 and "invalid choice" in err
    code, _, err = run_main(capsys, "sets", "thesis-ch2")  # --out missing
    assert code == 2 and "--out" in err


def test_subprocess_scenarios():
    proc = subprocess.run(
        [sys.executable, "-m", "lossympc.cli", "scenarios"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    for name in BUILTINS:
        assert name in proc.stdout


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["sets", "no-such-scenario", "--out", "{tmp}/s.json"], "unknown scenario"),
        (["sets", "{bad}", "--out", "{tmp}/s.json"], "sytem"),
    ],
)
def test_subprocess_errors(tmp_path, args, fragment):
    bad = scenario_file(tmp_path, "[system]", "[sytem]")
    argv = [a.format(tmp=tmp_path, bad=bad) for a in args]
    proc = subprocess.run(
        [sys.executable, "-m", "lossympc.cli", *argv], capture_output=True, text=True, timeout=60
    )
    assert_one_line_error(proc.returncode, proc.stderr, fragment)
    assert not (tmp_path / "s.json").exists()


# --------------------------------------------------------------------------- error contract


BAD_FILES = [
    ("[system]", "[sytem]", ["unknown key 'sytem'; did you mean 'system'?"]),
    ("A = [[1.0, 0.02], [0.0, 1.0]]", "A = [[nan, 0.02], [0.0, 1.0]]", ["system.A[0][0]", "nan"]),
    ("B = [[0.002], [0.196]]", "B = [[0.002], [0.196], [1.0]]", ["system.B", "3 rows"]),
    ("x0 = [2.0, 2.0]", "x0 = [2.0, 2.0, 2.0]", ["simulation.x0"]),
    (
        "A = [[1.0, 0.02], [0.0, 1.0]]\nB = [[0.002], [0.196]]",
        "A = [[1.5, 0.0], [0.0, 1.0]]\nB = [[0.0], [1.0]]",
        ["system.B", "not stabilizable", "1.5"],
    ),
    (
        'sensor = { model = "bounded", tau = 2, T = 3 }',
        'sensor = { model = "bounded", tau = 0, T = 3 }',
        ["network.sensor.tau", ">= 1"],
    ),
    (
        'actuator = { model = "bounded", tau = 2, T = 3 }',
        'actuator = { model = "bounded", tau = 2, T = -1 }',
        ["network.actuator.T", ">= 0"],
    ),
    ("name = ", "name = = ", ["invalid TOML"]),
]


@pytest.mark.parametrize(("old", "new", "fragments"), BAD_FILES, ids=[b[2][0] for b in BAD_FILES])
def test_bad_scenario_files_exit_2(capsys, tmp_path, old, new, fragments):
    path = scenario_file(tmp_path, old, new)
    out_json = tmp_path / "s.json"
    code, out, err = run_main(capsys, "sets", str(path), "--out", str(out_json))
    assert_one_line_error(code, err, str(path), *fragments)
    assert not out_json.exists()


@pytest.mark.parametrize(
    ("overrides", "fragments"),
    [
        (["design.N=0"], ["design.N", ">= 1"]),
        (["network.sensor.T=-1"], ["network.sensor.T"]),
        (["desing.N=3"], ["did you mean 'design'?"]),
        (["design.N"], ["override 'design.N'"]),
        (["simulation.x0=[1.0, 1.0"], ["override", "not valid TOML"]),
    ],
)
def test_bad_overrides_exit_2(capsys, tmp_path, overrides, fragments):
    argv = ["sets", "thesis-ch2", "--out", str(tmp_path / "s.json")]
    for o in overrides:
        argv += ["--set", o]
    code, _, err = run_main(capsys, *argv)
    assert_one_line_error(code, err, *fragments)


def test_unknown_scenario_lists_builtins(capsys, tmp_path):
    code, _, err = run_main(capsys, "sets", "nope", "--out", str(tmp_path / "s.json"))
    assert_one_line_error(code, err, "unknown scenario 'nope'", *BUILTINS)


def test_missing_scenario_file(capsys, tmp_path):
    path = tmp_path / "missing.toml"
    code, _, err = run_main(capsys, "sets", str(path), "--out", str(tmp_path / "s.json"))
    assert_one_line_error(code, err, "not found", "thesis-ch2")


def test_out_parent_folders_are_checked_before_work(capsys, monkeypatch, tmp_path):
    """Absent parents of --out/--plot are fine (created after the design, see
    tests/test_output_paths.py); a parent that is a file, or --out a folder, is refused
    before the design runs, and nothing is created."""
    calls = install_fake_design(monkeypatch)
    (tmp_path / "file").write_text("")
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path / "file/a/s.json"))
    assert_one_line_error(code, err, "--out", "'" + str(tmp_path / "file") + "' is a regular file")
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path))
    assert_one_line_error(code, err, "is a folder")
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path / "new/s.json"),
                            "--plot", str(tmp_path / "file/p.png"))  # fmt: skip
    assert_one_line_error(code, err, "--plot", "is a regular file, not a folder")
    assert calls == [] and sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_sets_creates_parents_after_the_design(capsys, monkeypatch, tmp_path):
    calls = install_fake_design(monkeypatch)
    out_json, png = tmp_path / "runs/a/s.json", tmp_path / "figs/p.png"
    code, out, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(out_json),
                              "--plot", str(png))  # fmt: skip
    assert code == 0, err
    assert len(calls) == 1 and json.loads(out_json.read_text())["N"] == calls[0].N
    assert png.read_bytes() == b"PNG"
    created = f"created folders {tmp_path / 'runs'}/, {tmp_path / 'runs/a'}/, {tmp_path / 'figs'}/"
    assert created in out.splitlines(), out


def test_sets_failed_write_removes_the_folders_it_created(capsys, monkeypatch, tmp_path):
    install_fake_design(monkeypatch, payload={"bad": float("nan")})
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path / "x/y/s.json"))
    assert_one_line_error(code, err, "JSON")
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- sets (fake design)


class FakeDesign:
    def __init__(self, scenario, payload):
        self.scenario = scenario
        self.payload = payload

    def to_json_dict(self):
        return self.payload

    def summary(self) -> str:
        return f"design of {self.scenario.name}\nN = {self.scenario.N}"

    def plot(self, path) -> None:
        Path(path).write_bytes(b"PNG")


def install_fake_design(monkeypatch, payload=None, error: Exception | None = None) -> list:
    calls: list = []

    def design_from_scenario(scenario):
        calls.append(scenario)
        if error is not None:
            raise error
        import numpy as np

        default = {"Z": {"A": np.eye(2), "b": np.ones(2)}, "N": np.int64(scenario.N)}
        return FakeDesign(scenario, default if payload is None else payload)

    module = types.ModuleType("lossympc.control.design")
    module.design_from_scenario = design_from_scenario
    monkeypatch.setitem(sys.modules, "lossympc.control.design", module)
    return calls


def test_sets_writes_json_and_prints_summary(capsys, monkeypatch, tmp_path):
    calls = install_fake_design(monkeypatch)
    out_json, png = tmp_path / "s.json", tmp_path / "s.png"
    code, out, err = run_main(
        capsys,
        "sets",
        "thesis-ch2",
        "--out",
        str(out_json),
        "--plot",
        str(png),
        "--set",
        "design.N=7",
    )
    assert code == 0, err
    assert calls[0].N == 7
    assert json.loads(out_json.read_text()) == {
        "Z": {"A": [[1.0, 0.0], [0.0, 1.0]], "b": [1.0, 1.0]},
        "N": 7,
    }
    assert png.read_bytes() == b"PNG"
    assert "design of thesis-ch2" in out and str(out_json) in out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "s.png"]


def test_sets_leaves_nothing_half_written(capsys, monkeypatch, tmp_path):
    install_fake_design(monkeypatch, payload={"bad": float("nan")})
    out_json = tmp_path / "s.json"
    out_json.write_text("old")
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(out_json))
    assert_one_line_error(code, err, "JSON")
    assert out_json.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["s.json"]


def test_write_failure_removes_temp_file(monkeypatch, tmp_path):
    path = tmp_path / "a.json"

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr("lossympc.cli.os.replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        write_json_atomic(path, {"x": 1})
    assert list(tmp_path.iterdir()) == []


def test_sets_design_error_is_one_line(capsys, monkeypatch, tmp_path):
    install_fake_design(monkeypatch, error=LossyMPCError("x0 infeasible\nchoose another x0"))
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path / "s.json"))
    assert_one_line_error(code, err, "x0 infeasible; choose another x0")
    assert not (tmp_path / "s.json").exists()


def test_sets_without_design_module(capsys, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "lossympc.control.design", None)
    code, _, err = run_main(capsys, "sets", "thesis-ch2", "--out", str(tmp_path / "s.json"))
    assert_one_line_error(code, err, "lossympc.control.design")


def test_unexpected_errors_keep_traceback(monkeypatch, tmp_path):
    install_fake_design(monkeypatch, error=RuntimeError("bug"))
    with pytest.raises(RuntimeError, match="bug"):
        main(["sets", "thesis-ch2", "--out", str(tmp_path / "s.json")])


GAINS = ("--set", "design.K=[[-5.0384, -5.1384]]", "--set", "design.L=[[-0.1134], [-0.0943]]")
#: Run by a subprocess: HiGHS (scipy's linprog, as lossympc.sets.lp calls it) replaced by a
#: solver that fails, with the exception of FAIL, then ``lossympc sets`` (real design).
SOLVER_FAILS = """
import sys, types
import lossympc.sets.lp as lp
def linprog(*args, **kwargs):
    {fail}
lp.linprog = linprog
import lossympc.sets.invariant as inv  # take the LP path for X_f (the 2-D one needs no LP)
inv._planar = lambda: types.SimpleNamespace(mrpi_planar=lambda *a: None,
                                            mpi_planar=lambda *a: None)
from lossympc.cli import main
raise SystemExit(main(sys.argv[1:]))
"""


def _solver_fails(tmp_path: Path, fail: str) -> subprocess.CompletedProcess:
    argv = ["sets", "thesis-ch2", *GAINS, "--out", str(tmp_path / "runs/s.json")]
    return subprocess.run([sys.executable, "-c", SOLVER_FAILS.format(fail=fail), *argv],
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_lp_failure_is_one_line_and_exit_2(capsys, monkeypatch, tmp_path):
    """An LP the solver gives up on (status 4, numerical difficulties) raises LPError in the
    set engine; the CLI prints it as one line and exits 2, writing nothing."""
    from lossympc.sets import lp

    def numerical_trouble(*args, **kwargs):
        return types.SimpleNamespace(status=4, message="numerical trouble (injected)",
                                     x=None, fun=None, success=False)  # fmt: skip

    monkeypatch.setattr(lp, "linprog", numerical_trouble)
    # thesis-ch2 with fixed gains needs no LP on the exact 2-D path (sets/planar.py): take
    # the general path for X_f so that an LP runs and fails
    from types import SimpleNamespace

    from lossympc.sets import invariant

    monkeypatch.setattr(invariant, "_planar", lambda: SimpleNamespace(
        mrpi_planar=lambda *a: None, mpi_planar=lambda *a: None))
    seen: list[BaseException] = []
    one_line = __import__("lossympc.cli", fromlist=["_one_line"])._one_line
    monkeypatch.setattr("lossympc.cli._one_line", lambda exc: seen.append(exc) or one_line(exc))
    out_json = tmp_path / "runs/s.json"
    code, _, err = run_main(capsys, "sets", "thesis-ch2", *GAINS, "--out", str(out_json))
    assert_one_line_error(code, err, "LP failed", "numerical trouble (injected)")
    assert len(seen) == 1 and isinstance(seen[0], lp.LPError), seen
    assert list(tmp_path.iterdir()) == []


def test_lp_error_and_bug_from_a_subprocess(tmp_path):
    """Through the interpreter (as the console script runs it): an LPError is one stderr line
    and exit 2; a plain RuntimeError (a bug, not a lossympc error) keeps its traceback and
    exits 1."""
    proc = _solver_fails(tmp_path, 'raise lp.LPError("HiGHS gave up (injected)")')
    assert_one_line_error(proc.returncode, proc.stderr, "HiGHS gave up (injected)")
    proc = _solver_fails(tmp_path, 'raise RuntimeError("solver crashed (injected)")')
    assert proc.returncode == 1, proc.stderr
    assert "Traceback (most recent call last)" in proc.stderr
    assert proc.stderr.rstrip().splitlines()[-1] == "RuntimeError: solver crashed (injected)"
    assert "lossympc: error" not in proc.stderr and not (tmp_path / "runs").exists()


def test_write_json_atomic_replaces(tmp_path):
    path = tmp_path / "a.json"
    write_json_atomic(path, {"x": 1})
    write_json_atomic(path, {"x": [1, 2]})
    assert json.loads(path.read_text()) == {"x": [1, 2]}
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


# --------------------------------------------------------------------------- sets (real design)


@pytest.mark.skipif(
    importlib.util.find_spec("lossympc.control.design") is None,
    reason="lossympc.control.design not available yet",
)
def test_sets_real_design_mayne(capsys, tmp_path):
    out_json = tmp_path / "sets.json"
    code, out, err = run_main(capsys, "sets", "mayne2005-tube", "--out", str(out_json))
    assert code == 0, err
    data = json.loads(out_json.read_text())
    assert isinstance(data, dict)
    polys = [v for v in data.values() if isinstance(v, dict) and set(v) == {"A", "b"}]
    assert polys, data.keys()
    for p in polys:
        assert len(p["A"]) == len(p["b"])
    assert str(out_json) in out
