"""DAQP through its C API (control/daqp_direct.py) against ``daqp.Model`` and a cold solve.

What these catch: a wrong struct layout or update mask (a different minimizer, exit flag or
iteration count than ``daqp.Model`` on the same warm-started sequence), a warm start that
leaks across a cold restart, an infeasible step reported as feasible, ``f = None`` losing
the objective, the fast path silently not being used on a known DAQP, and the fallback
to ``daqp.Model`` not working when the C path is refused.
"""

from __future__ import annotations

from importlib import metadata

import daqp
import numpy as np
import pytest

from lossympc.control import daqp_direct
from lossympc.control import qp as qp_module
from lossympc.control.linear_mpc import LinearMPC
from lossympc.control.qp import ParametricQP, solve_daqp_raw
from lossympc.models.lti import dlqr
from lossympc.sets.polytope import Polytope


def coupled_tube(seed: int = 2, N: int = 6, initial: str = "tube") -> LinearMPC:
    """A coupled, open-loop unstable 4-state, 2-input tube OCP with a non-box tube
    (``initial="fixed"``: the nominal OCP, whose linear term varies with the state)."""
    rng = np.random.default_rng(seed)
    n, m = 4, 2
    A = np.eye(n) + 0.1 * rng.normal(size=(n, n)) + 0.05 * np.triu(np.ones((n, n)), 1)
    B = 0.5 * rng.normal(size=(n, m))
    Q, R = np.eye(n), 0.1 * np.eye(m)
    _, P = dlqr(A, B, Q, R)
    H = np.vstack([np.eye(n), -np.eye(n), [[1, 1, 0, 0], [-1, -1, 0, 0], [0, 1, -1, 1]]])
    S = Polytope(H, np.full(H.shape[0], 0.1))
    box = Polytope.from_box
    return LinearMPC(
        A, B, Q, R, P, N, box([-2.0] * n, [2.0] * n), box([-1.0] * m, [1.0] * m),
        box([-0.5] * n, [0.5] * n), initial=initial, S=S if initial == "tube" else None,
    )  # fmt: skip


def states(count: int, n: int = 4, seed: int = 3) -> np.ndarray:
    """A random walk through feasible and (far out) infeasible states."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(0.3 * rng.normal(size=(count, n)), axis=0)
    x[count // 3] = 50.0  # surely infeasible: a failed solve in the middle
    return x


def test_fast_path_is_used_on_a_known_daqp():
    if metadata.version("daqp") not in daqp_direct.KNOWN_LAYOUTS:
        pytest.skip("DAQP version without a known layout: daqp.Model is used (fallback)")
    assert daqp_direct.available()
    mpc = coupled_tube()
    assert mpc.qp._direct is not None
    assert mpc.qp.solve_affine == mpc.qp._solve_affine_direct


@pytest.mark.parametrize("initial", ["tube", "fixed"])
def test_direct_matches_model_step_by_step(monkeypatch, initial):
    """Same warm-started sequence (with a failure and cold restarts) on both paths; in
    fixed mode the linear term changes with the state (the f update of the warm mask)."""
    fast = coupled_tube(initial=initial).qp
    monkeypatch.setattr(qp_module.daqp_direct, "available", lambda: False)
    slow = coupled_tube(initial=initial).qp
    assert fast._direct is not None and slow._direct is None and slow._model is not None
    assert fast._f_is_zero == (initial == "tube")
    xs = states(60) * (1.0 if initial == "tube" else 0.3)
    seen_fail = False
    for k, x in enumerate(xs):
        if k in (0, 25):
            fast.reset(), slow.reset()
        a, b = fast.solve_fast(x), slow.solve_fast(x)
        assert a[1] == b[1] and a[2] == b[2], (k, a[1:3], b[1:3])  # status, iterations
        if a[0] is None:
            seen_fail = True
            assert b[0] is None
            continue
        np.testing.assert_array_equal(a[0], b[0])
        if initial == "fixed":  # DAQP's own objective, on both paths
            assert a[3] == b[3] and a[3] == pytest.approx(fast.objective(a[0], x), abs=1e-9)
    assert seen_fail


def test_direct_agrees_with_a_cold_solve_and_reports_infeasibility():
    qp = coupled_tube(seed=5).qp
    for x in states(40, seed=8):
        res = qp.solve(x)
        H, f, G, b = qp.data(x)
        ref = solve_daqp_raw(H, f, G, b, eps=qp.eps)
        assert res.feasible == ref.feasible
        if res.feasible:
            np.testing.assert_allclose(res.z, ref.z, atol=1e-7)
            assert res.fval == pytest.approx(qp.objective(res.z, x), abs=1e-9)
            assert np.isfinite(res.fval)


def test_solve_affine_into_writes_only_on_success():
    qp = coupled_tube().qp
    out = np.full(qp.n_z, 7.0)
    ok, status, _ = qp.solve_affine_into(np.append(np.full(4, 50.0), 1.0), out)
    assert not ok and status != "optimal"
    assert np.all(out == 7.0)
    x = np.array([0.1, -0.1, 0.05, 0.0])
    ok, status, _ = qp.solve_affine_into(np.append(x, 1.0), out)
    assert ok and status == "optimal"
    np.testing.assert_array_equal(out, qp.solve(x).z)


def test_zero_linear_term_goes_to_daqp_as_none_with_the_objective_kept():
    """f0 = 0, F = 0: DAQP gets f = None (no objective from DAQP); solve() computes it."""
    rng = np.random.default_rng(1)
    M = rng.normal(size=(5, 5))
    H = M @ M.T + np.eye(5)
    G = np.vstack([np.eye(5), -np.eye(5), rng.normal(size=(3, 5))])
    S = rng.normal(size=(G.shape[0], 2))
    qp = ParametricQP(H, np.zeros(5), np.zeros((5, 2)), G, np.ones(G.shape[0]), S)
    assert qp._f_is_zero and qp.solver_form().f_is_zero
    for theta in rng.normal(size=(10, 2)) * 0.5:
        res = qp.solve(theta)
        ref = solve_daqp_raw(*qp.data(theta), eps=qp.eps)
        assert res.feasible == ref.feasible
        if res.feasible:
            np.testing.assert_allclose(res.z, ref.z, atol=1e-7)
            assert res.fval == pytest.approx(0.5 * res.z @ H @ res.z, rel=1e-12)


def test_other_daqp_settings_use_daqp_model():
    mpc = LinearMPC(np.eye(2), np.eye(2), np.eye(2), np.eye(2), None, 3,
                    options={"iter_limit": 500})  # fmt: skip
    assert mpc.qp._direct is None and mpc.qp._model is not None
    assert mpc.qp._model.settings["iter_limit"] == 500


def test_unknown_version_or_switch_off_refuses_the_c_path(monkeypatch):
    daqp_direct._library.cache_clear()
    try:
        monkeypatch.setenv("LOSSYMPC_DAQP_DIRECT", "0")
        assert daqp_direct._library() is None
        daqp_direct._library.cache_clear()
        monkeypatch.delenv("LOSSYMPC_DAQP_DIRECT")
        monkeypatch.setattr(daqp_direct, "KNOWN_LAYOUTS", {"0.0.0": (1, 0)})
        assert daqp_direct._library() is None
        with pytest.raises(ValueError, match="not usable"):
            daqp_direct.DirectDAQP(np.eye(1), None, np.zeros((0, 1)), np.ones(1),
                                   -np.ones(1), 1, 1e-6)  # fmt: skip
    finally:
        daqp_direct._library.cache_clear()


def test_direct_model_checks_its_inputs():
    if not daqp_direct.available():
        pytest.skip("no C path here")
    with pytest.raises(ValueError, match="C-contiguous"):
        daqp_direct.DirectDAQP(np.eye(3)[:, ::-1].T[::-1], None, np.zeros((0, 3)),
                               np.ones(3), -np.ones(3), 3, 1e-6)  # fmt: skip
    with pytest.raises(ValueError, match="shapes"):
        daqp_direct.DirectDAQP(np.eye(3), None, np.zeros((1, 3)), np.ones(3),
                               -np.ones(3), 3, 1e-6)  # fmt: skip
    with pytest.raises(ValueError, match="setup failed"):  # not positive definite
        daqp_direct.DirectDAQP(-np.eye(2), None, np.zeros((0, 2)), np.ones(2),
                               -np.ones(2), 2, 1e-6)  # fmt: skip
    assert daqp.__file__
