"""Baselines of ``lossympc bench``: the raw solvers solve exactly our QP, and the harness.

On a coupled, non-normal 4-state plant with 2 inputs and 2 outputs (output feedback,
lossy links both ways): raw DAQP (warm, cold, update+solve only) and warm OSQP, driven on
the QP parameters our controller used, give our minimizers and first inputs. No timing is
asserted.
"""

from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from lossympc import bench_baselines as bb
from lossympc.control.controllers import make_controller
from lossympc.control.design import Design
from lossympc.models.lti import dlqr, dual_gain
from lossympc.sets.polytope import Polytope


def coupled_design(scheme: str = "dropout-output-feedback", N: int = 8) -> tuple[Design, Any]:
    rng = np.random.default_rng(4)
    n, m, p = 4, 2, 2
    M = rng.normal(size=(n, n))
    A = np.eye(n) + 0.08 * M + 0.05 * np.triu(np.ones((n, n)), 1)  # coupled, unstable-ish
    B = rng.normal(size=(n, m)) * 0.4
    C = rng.normal(size=(p, n))
    Q, R = np.eye(n), 0.1 * np.eye(m)
    K, P = dlqr(A, B, Q, R)
    L = dual_gain(A, C, np.eye(n), np.eye(p))
    box = Polytope.from_box
    tube = SimpleNamespace(set=box([-0.05] * n, [0.05] * n))
    d = Design(
        scheme=scheme, A=A, B=B, K=K, P=P, N=N,
        X_bar=box([-3.0] * n, [3.0] * n), U_bar=box([-2.0] * m, [2.0] * m),
        X_f=box([-1.0] * n, [1.0] * n), sets={"S": tube, "Z": tube}, L=L, C=C,
    )  # fmt: skip
    return d, SimpleNamespace(Q=Q, R=R)


def episodes(ctrl, d, count=3, steps=40, seed=0):
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        x0 = rng.uniform(-0.8, 0.8, d.A.shape[0])
        w = rng.uniform(-0.01, 0.01, (steps, d.A.shape[0]))
        v = rng.uniform(-0.01, 0.01, (steps, d.C.shape[0])) if ctrl.output_feedback else None
        out.append(bb.closed_loop_episode(
            ctrl, d.A, d.B, x0, w, C=d.C if ctrl.output_feedback else None, v=v,
            y_ok=rng.random(steps) < 0.7, a_ok=rng.random(steps) < 0.7,
        ))  # fmt: skip
    return out



@pytest.mark.parametrize("scheme", ["dropout-output-feedback", "tube", "nominal"])
def test_raw_baselines_solve_exactly_our_qp(scheme):
    d, w = coupled_design(scheme)
    ctrl = make_controller(d, w)
    eps = episodes(ctrl, d)
    thetas, u_ours = bb.replay(ctrl, eps)
    starts = [0, 40, 80]
    qp = ctrl.mpc.qp
    ref = np.array([qp.solve(t).z for t in thetas])
    solved = ~np.isnan(u_ours).any(axis=1)
    assert 20 < solved.sum() <= len(thetas)  # mostly feasible (some infeasible allowed)
    for name in ("daqp_warm", "daqp_c_warm", "daqp_cold", "daqp_solver_only"):
        _, Z = bb.BASELINES[name](qp, thetas, starts).run()
        ok = ~np.isnan(Z).any(axis=1)
        np.testing.assert_allclose(Z[ok], ref[ok], atol=1e-8, err_msg=name)
        u = bb.first_inputs(ctrl, thetas, Z)
        cmp = bb.compare_first_inputs(u_ours, u, tol=1e-8)
        if scheme == "nominal":  # theta-only rows (x in X) are ours alone to check
            assert cmp["fraction_within"] > 0.5, name
        else:
            assert cmp["fraction_within"] == 1.0 and cmp["feasibility_mismatch"] == 0, name
    _, Z = bb.osqp_warm(qp, thetas, starts, eps_abs=1e-10, eps_rel=1e-10).run()
    both = solved & ~np.isnan(Z).any(axis=1)
    np.testing.assert_allclose(bb.first_inputs(ctrl, thetas, Z)[both], u_ours[both], atol=1e-5)
    # the uncondensed (sparse, banded) OCP has the same minimizer
    _, Z = bb.osqp_sparse_warm(ctrl.mpc, thetas, starts, eps_abs=1e-10, eps_rel=1e-10).run()
    both = solved & ~np.isnan(Z).any(axis=1)
    assert both.sum() > 0.5 * solved.sum()
    np.testing.assert_allclose(Z[both], ref[both], atol=1e-5)


def test_first_inputs_are_the_controllers_feedback_law():
    d, w = coupled_design("dropout-output-feedback")
    ctrl = make_controller(d, w)
    theta = np.array([0.3, -0.2, 0.1, 0.4])
    z = ctrl.mpc.qp.solve(theta).z
    n, m = 4, 2
    expect = z[n : n + m] + d.K @ (theta - z[:n])  # (2.23)
    np.testing.assert_allclose(bb.first_inputs(ctrl, theta[None], z[None])[0], expect)


def test_compare_first_inputs_counts():
    ref = np.array([[0.0, 1.0], [1.0, 1.0], [np.nan, np.nan], [2.0, 2.0], [np.nan, 0.0]])
    oth = np.array([[0.0, 1.0 + 5e-7], [1.0, 1.1], [np.nan, np.nan], [np.nan, 2.0], [0.0, 0.0]])
    c = bb.compare_first_inputs(ref, oth, tol=1e-6)
    assert c["fraction_within"] == pytest.approx(2 / 5)  # row 0 and row 2 (neither solved)
    assert c["worst"] == pytest.approx(0.1)
    assert c["feasibility_mismatch"] == 2


def test_interleave_alternates_and_reports_spread():
    calls = []

    def make(name, us):
        def run():
            calls.append(name)
            return np.full(5, us * 1e-6), np.zeros((5, 1))

        return bb.Contender(name, name, run)

    stats, times, _ = bb.interleave([make("a", 2.0), make("b", 5.0)], reps=3, warmup=1)
    assert calls == ["a", "b"] * 4
    assert times["a"].shape == (3, 5)
    assert stats["b"]["median_us"] == pytest.approx(5.0)
    assert stats["a"]["rep_median_min_us"] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="reps"):
        bb.interleave([make("a", 1.0)], reps=0)


def test_bench_step_names_every_baseline():
    d, w = coupled_design("tube")
    ctrl = make_controller(d, w)
    res = bb.bench_step(ctrl, episodes(ctrl, d, count=2, steps=20), reps=2, slow_reps=1)
    json.dumps(res)  # JSON-able
    for b in ("daqp_warm", "daqp_c_warm", "daqp_cold", "osqp_warm", "osqp_sparse_warm",
              "daqp_solver_only"):
        assert res["ratio"][b] == pytest.approx(
            res["contenders"]["ours"]["median_us"] / res["contenders"][b]["median_us"])
    assert res["first_input"]["daqp_warm"]["fraction_within"] == 1.0
    assert res["overhead_us"] == pytest.approx(
        res["contenders"]["ours"]["median_us"] - res["contenders"]["daqp_warm"]["median_us"])
    with pytest.raises(ValueError, match="unknown baselines"):
        bb.bench_step(ctrl, episodes(ctrl, d, count=1, steps=5), baselines=("gurobi",))


def test_bench_cli_json_names_baselines_and_ratios(tmp_path, capsys):
    from lossympc.cli import main

    out = tmp_path / "b.json"
    assert main(["bench", "--quick", "--out", str(out)]) == 0
    res = json.loads(out.read_text())
    names = [c["name"] for c in res["cases"]]
    assert names == ["tube-quadrotor-6state-N20", "dropout-output-feedback-thesis-ch2"]
    for c in res["cases"]:
        assert {"daqp_warm", "daqp_cold", "osqp_warm"} <= set(c["ratio"]) <= set(c["contenders"])
        assert c["first_input"]["daqp_warm"]["fraction_within"] == 1.0
        assert c["qp"]["n_z"] > 0 and c["overhead_us"] == pytest.approx(
            c["contenders"]["ours"]["median_us"] - c["contenders"]["daqp_warm"]["median_us"])
    assert res["cases"][0]["qp"]["simple_bounds"] > 0  # the 6-state tube uses DAQP's bounds
    assert "daqp_warm" in capsys.readouterr().out
