"""``lossympc simulate``: results files, reproducibility, one-line errors (exit 2)."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.sim import load_results

GAINS = ["--set", "design.K=[[-5.0384, -5.1384]]", "--set", "design.L=[[-0.1134], [-0.0943]]"]


def run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def one_line_error(code: int, err: str, *fragments: str) -> None:
    assert code == 2, err
    assert "Traceback" not in err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("lossympc: error: "), err
    for f in fragments:
        assert f in lines[0], err


def test_simulate_writes_results_and_is_reproducible(tmp_path, capsys):
    a, b = tmp_path / "a", tmp_path / "b"
    code, out, err = run(capsys, "simulate", "thesis-ch2", "--out", str(a), "--episodes", "3",
                         "--seed", "4", *GAINS)  # fmt: skip
    assert code == 0, err
    assert "3 episode(s)" in out and "wrote" in out
    assert "state constraint broken: 0" in out and "deviation left the tube: 0" in out
    code, _, err = run(capsys, "simulate", "thesis-ch2", "--out", str(b), "--episodes", "5",
                       "--seed", "4", *GAINS)  # fmt: skip
    assert code == 0, err
    ds3, s3 = load_results(a)
    ds5, s5 = load_results(b)
    assert ds3.sizes["episode"] == 3 and len(s5) == 5
    for name in ("x", "xhat", "xbar", "u", "y", "y_received", "u_received", "u_source"):
        np.testing.assert_array_equal(ds3[name].values, ds5[name].values[:3], err_msg=name)
    assert s3.cost.tolist() == s5.cost[:3].tolist()
    assert ds3.attrs["seed"] == 4 and sorted(p.name for p in a.iterdir()) == [
        "episodes.nc",
        "summary.parquet",
    ]


def test_simulate_default_seed_from_scenario(tmp_path, capsys):
    code, out, err = run(capsys, "simulate", "mayne2005-tube", "--out", str(tmp_path / "m"))
    assert code == 0, err
    ds, summary = load_results(tmp_path / "m")
    assert ds.attrs["seed"] == 0 and ds.attrs["scheme"] == "tube" and len(summary) == 1


def test_infeasible_first_ocp_exits_2(tmp_path, capsys):
    out = tmp_path / "never"
    code, _, err = run(capsys, "simulate", "thesis-ch2", "--out", str(out), *GAINS,
                       "--set", "simulation.x0=[3.0, 3.0]")  # fmt: skip
    one_line_error(code, err, "first OCP", "infeasible", "x0")
    assert not out.exists()


def test_wrong_x0_length_exits_2(tmp_path, capsys):
    code, _, err = run(capsys, "simulate", "thesis-ch2", "--out", str(tmp_path / "o"),
                       "--set", "simulation.x0=[1.0, 2.0, 3.0]")  # fmt: skip
    one_line_error(code, err, "simulation.x0", "3 entries")


def test_bad_trace_file_exits_2(tmp_path, capsys):
    (tmp_path / "trace.txt").write_text("1 1 0\n1 2 1\n")
    text = resources.files("lossympc.scenarios").joinpath("builtin/thesis-ch2.toml").read_text()
    text = text.replace(
        'sensor = { model = "bounded", tau = 2, T = 3 }',
        'sensor = { model = "trace", file = "trace.txt" }',
    )
    scen = tmp_path / "traced.toml"
    scen.write_text(text)
    code, _, err = run(capsys, "simulate", str(scen), "--out", str(tmp_path / "o"))
    one_line_error(code, err, "trace.txt", "'2'", "not 0 or 1")


@pytest.mark.parametrize(
    "args, fragment",
    [
        (["--episodes", "0"], "--episodes"),
        (["--seed", "-1"], "--seed"),
    ],
)
def test_bad_options_exit_2(tmp_path, capsys, args, fragment):
    code, _, err = run(capsys, "simulate", "mayne2005-tube", "--out", str(tmp_path / "o"), *args)
    one_line_error(code, err, fragment)


def test_out_must_be_a_folder(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("")
    code, _, err = run(capsys, "simulate", "mayne2005-tube", "--out", str(f))
    one_line_error(code, err, "is a file")
    code, _, err = run(capsys, "simulate", "mayne2005-tube", "--out", str(f / "b"))
    one_line_error(code, err, f"'{f}' is a regular file, not a folder")


def test_simulate_quadrotor_scenario_flights_are_seeded_per_episode(tmp_path, capsys):
    quad = ["--set", "simulation.duration=1.0", "--set", "wind.bound=0.5"]
    a, b = tmp_path / "a", tmp_path / "b"
    code, out, err = run(capsys, "simulate", "thesis-ch3-regulation", "--out", str(a),
                         "--episodes", "2", "--seed", "3", *quad)  # fmt: skip
    assert code == 0, err
    assert "2 flight(s)" in out
    code, _, err = run(capsys, "simulate", "thesis-ch3-regulation", "--out", str(b),
                       "--episodes", "1", "--seed", "3", *quad)  # fmt: skip
    assert code == 0, err
    ds_a, sum_a = load_results(a)
    ds_b, sum_b = load_results(b)
    assert ds_a.sizes["episode"] == 2 and len(sum_a) == 2
    first, second = ds_a["p"].isel(episode=0).values, ds_a["p"].isel(episode=1).values
    np.testing.assert_array_equal(first, ds_b["p"].isel(episode=0).values)
    assert not np.array_equal(first, second)
    assert sum_a["seed"].iloc[0] == sum_b["seed"].iloc[0] != sum_a["seed"].iloc[1]


def test_quadrotor_scenario_refuses_campaign_flags_and_rotorpy_sets(tmp_path, capsys):
    # `sets` designs a quadrotor scenario's outer loop on the nonlinear plant (issue 9,
    # tests/control/test_quadrotor_design.py); the RotorPy plant builds its own per vehicle
    code, _, err = run(capsys, "sets", "rotorpy-hover", "--out", str(tmp_path / "s.json"))
    one_line_error(code, err, "rotorpy", "nonlinear")
    code, _, err = run(capsys, "simulate", "thesis-ch3-regulation", "--out", str(tmp_path / "q"),
                       "--workers", "2")  # fmt: skip
    one_line_error(code, err, "--workers", "leave --workers out")
    assert not (tmp_path / "q").exists() and not (tmp_path / "s.json").exists()
