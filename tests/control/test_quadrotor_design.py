"""The quadrotor outer loop's tube design under both wind readings (issue 9): `lossympc sets`
on quadrotor scenarios, Assumption 3's margins and the largest feasible wind bound."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lossympc.cli import main
from lossympc.control.design import DesignError
from lossympc.control.quadrotor_design import (
    _tube_margins,
    max_wind_bound,
    outer_of,
    tube_design,
)
from lossympc.models.lti import dlqr
from lossympc.models.quadrotor import QuadrotorLimits, QuadrotorParams, linear_discrete
from lossympc.scenarios import load_scenario

REG = "thesis-ch3-regulation"
TUBE = ["--set", "control.scheme=tube"]


def _sets(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["sets", REG, *TUBE, *args])
    out, err = capsys.readouterr()
    return code, out, err


def _one_line(code: int, err: str, *fragments: str) -> None:
    assert code == 2 and "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    for f in fragments:
        assert f in lines[0], (f, lines[0])


def test_sets_thrust_reading_185_is_certified(capsys, tmp_path):
    out_json = tmp_path / "q.json"
    code, out, err = _sets(capsys, "--set", "wind.bound=1.85", "--set", "wind.entry=thrust",
                           "--out", str(out_json))  # fmt: skip
    assert code == 0, err
    z_line = next(line for line in out.splitlines() if line.startswith("Z "))
    assert "certified" in z_line and "NOT" not in z_line
    assert "u_T (thrust)" in out and "K = " in out and 'wind.entry = "thrust"' in out
    data = json.loads(out_json.read_text())
    assert data["wind_entry"] == "thrust" and data["certificate"]["Z"]["passed"]
    thrust = next(m for m in data["margins"] if m["row"] == "u_T (thrust)")
    assert 0.99 < thrust["fraction"] < 1.0  # 1.85 is just below the ε = 1e-3 limit
    # W is one generator along B_z: T_d bar / (m K_T) through the thrust column only
    G = np.array(data["W"]["generators"])
    p = QuadrotorParams()
    _, B = linear_discrete(0.02, p)
    assert G.shape == (6, 1)
    np.testing.assert_allclose(G[:, 0], B[:, 2] * 1.85 / (p.mass * p.K_T))


def test_sets_without_out_prints_only(capsys, tmp_path):
    code, out, _ = _sets(capsys, "--set", "wind.bound=0.5")
    assert code == 0 and "Assumption 3" in out and "wrote" not in out
    # a linear scenario still needs --out
    code = main(["sets", "thesis-ch2"])
    _one_line(code, capsys.readouterr()[1], "--out")


def test_sets_thrust_reading_2_fails_naming_assumption3_and_thrust_row(capsys, tmp_path):
    out_json = tmp_path / "q.json"
    code, out, err = _sets(capsys, "--set", "wind.bound=2.0", "--set", "wind.entry=thrust",
                           "--out", str(out_json))  # fmt: skip
    _one_line(code, err, "Assumption 3", "u_T (thrust)", "thrust")
    assert not out_json.exists()


def test_sets_default_reading_limit(capsys):
    # inputs reading: the design limit is 1.014 (ε = 1e-3); 1.0 passes, 1.05 fails on u_T
    code, out, err = _sets(capsys, "--set", "wind.bound=1.0")
    assert code == 0, err
    assert 'wind.entry = "inputs"' in out
    code, _, err = _sets(capsys, "--set", "wind.bound=1.05")
    _one_line(code, err, "Assumption 3", "u_T (thrust)", '"inputs"')
    # the bound that the thrust reading takes fails under the default reading
    code, _, err = _sets(capsys, "--set", "wind.bound=1.85")
    _one_line(code, err, "Assumption 3")


def test_sets_refuses_lyapunov(capsys):
    code = main(["sets", REG, "--set", "control.scheme=lyapunov"])
    _one_line(code, capsys.readouterr()[1], "lyapunov", "control.scheme=tube")


def test_margins_agree_with_design_tube_and_z_is_invariant_by_simulation():
    sc = load_scenario(REG, ["control.scheme=tube", "wind.bound=1.5", "wind.entry=thrust"])
    td = tube_design(sc)
    frac_in = max(m.fraction for m in td.margins if m.kind == "input")
    frac_x = max(m.fraction for m in td.margins if m.kind == "state")
    info = td.design.info["tightening"]
    assert frac_in == pytest.approx(info["input_fraction_used"], rel=1e-9)
    assert frac_x == pytest.approx(info["state_fraction_used"], rel=1e-9)
    # the margins path used by the bisection (no controller built) gives the same numbers
    fast = {m.row: m.used for m in _tube_margins(sc, QuadrotorParams())}
    for m in td.margins:
        assert fast[m.row] == pytest.approx(m.used, rel=1e-9, abs=1e-12)
    # independent check: errors e+ = (A + B K) e + w, w a vertex of W, stay in Z
    outer = td.outer
    Phi = outer.A + outer.B @ outer.K
    Z = td.design.sets["Z"].set
    rng = np.random.default_rng(3)
    e = np.zeros(6)
    G = outer.W.G
    for _ in range(1500):
        e = Phi @ e + G @ rng.choice([-1.0, 1.0], size=G.shape[1])
        assert Z.contains_points(e[None, :], tol=1e-9).all()


def _thrust_limit_exact(dt: float = 0.02) -> float:
    """The thrust reading's exact limit: the z loop is decoupled, the mRPI support along the
    thrust row is sum_i |K_z Phi^i b_z| T_d bar / (m K_T), which must stay below 2 / (m K_T)."""
    p, lim = QuadrotorParams(), QuadrotorLimits()
    A, B = linear_discrete(dt, p)
    K = dlqr(A, B, 10 * np.eye(6), 0.001 * np.eye(3))[0]
    Phi, b, k = A + B @ K, B[:, 2], K[2]
    total, x = 0.0, b.copy()
    for _ in range(20000):
        total += abs(k @ x)
        x = Phi @ x
    return lim.thrust_dev / total


def test_max_wind_bound_thrust_matches_the_exact_limit():
    sc = load_scenario(REG)
    exact = _thrust_limit_exact()
    assert exact == pytest.approx(1.907, abs=1e-3)  # the figure
    r = max_wind_bound(sc, "thrust", eps=1e-6, tol=1e-3)
    assert r.largest_feasible < r.smallest_infeasible <= r.largest_feasible + 1e-3
    assert r.largest_feasible <= exact + 1e-6
    assert abs(r.largest_feasible - exact) < 2e-3
    # ε = 1e-3 (the default) is more conservative: about 1.858 (issue: 1.855)
    r3 = max_wind_bound(sc, "thrust", tol=1e-3)
    assert 1.84 < r3.largest_feasible < exact


def test_max_wind_bound_inputs_bracket_is_confirmed_by_the_full_design():
    sc = load_scenario(REG)
    r = max_wind_bound(sc, "inputs", tol=2e-3)
    assert r.entry == "inputs" and 0.9 < r.largest_feasible < 1.1
    assert r.smallest_infeasible - r.largest_feasible <= 2e-3
    ok = load_scenario(REG, ["control.scheme=tube", f"wind.bound={r.largest_feasible!r}"])
    assert tube_design(ok).margins  # the full design_tube path agrees at both ends
    bad = load_scenario(REG, ["control.scheme=tube", f"wind.bound={r.smallest_infeasible!r}"])
    with pytest.raises(DesignError, match="Assumption 3"):
        outer_of(bad)
    assert len(r.evaluations) <= 12
    with pytest.raises(ValueError, match="entry"):
        max_wind_bound(sc, "torque")


def test_sets_plot_of_a_quadrotor_design(capsys, tmp_path):
    png = tmp_path / "z.png"
    code, out, err = _sets(capsys, "--set", "wind.bound=1.0", "--set", "wind.entry=thrust",
                           "--plot", str(png))  # fmt: skip
    assert code == 0, err
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"wrote {png}" in out
