"""The gain search (lossympc.control.gain_search) on systems the thesis never saw.

Each test says on which behaviour it would fail. Independent checks: gains recomputed
with SciPy's Riccati solver, phase-map spectral radii, and the reported excess recomputed
from the support of the returned sets.
"""

from __future__ import annotations

import re

import numpy as np
import pytest
import scipy.linalg as sla

from lossympc.control.design import DesignError, design_dropout_output_feedback
from lossympc.models.lti import c2d_zoh, dual_gain
from lossympc.sets.polytope import Polytope
from lossympc.sets.support import support


def _riccati_gain(A, B, Q, R):
    """u = K x with K = -(R + B'PB)^{-1} B'PA, P from SciPy (not lossympc's dlqr)."""
    P = sla.solve_discrete_are(A, B, Q, R)
    return -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)


def unstable_lag_plant(c: float = 1.0):
    """3 states: an unstable position mode (pole 4 rad/s) driven through a first-order
    actuator lag (coupled, non-normal), dt = 0.05 s; the position sensor has gain ``c``
    (an output in other units) and noise ±1e-5 in position units."""
    Ac = np.array([[0.0, 1.0, 0.0], [16.0, -0.1, 1.0], [0.0, 0.0, -5.0]])
    Bc = np.array([[0.0], [0.0], [5.0]])
    A, B = c2d_zoh(Ac, Bc, 0.05)
    C = c * np.array([[1.0, 0.0, 0.0]])
    W = Polytope.from_box([-1e-4] * 3, [1e-4] * 3)
    V = Polytope.from_box([-1e-5 * c], [1e-5 * c])
    X = Polytope.from_box([-1.0, -2.0, -3.0], [1.0, 2.0, 3.0])
    U = Polytope.from_box([-10.0], [10.0])
    return A, B, C, W, V, X, U


Q3, R3 = np.eye(3), np.array([[0.1]])
X0 = np.array([0.1, 0.0, 0.0])


@pytest.fixture(scope="module")
def scaled_sensor_design():
    A, B, C, W, V, X, U = unstable_lag_plant(0.01)
    return design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1),
                                          x0=X0)


def test_fast_observer_found_where_the_old_grid_has_none(scaled_sensor_design):
    """Sensor gain 0.01: the old grid's observers (dual LQR with weights I, r_L I, r_L >= 1)
    are all slow: the phase map A (A + L C) of a one-step dropout has spectral radius > 0.999
    (its unstable mode is only mirrored; the old search raised "no candidate gains give
    invariant sets", benchmarks/bench_design.py shows it). The
    new search weighs the observer by W and V (scale-free) and finds a fast observer whose
    design is certified with x0 feasible. Fails if the search only knows slow observers."""
    A, B, C, W, V, X, U = unstable_lag_plant(0.01)
    for rL in (1.0, 10.0, 100.0, 1e3, 1e4):
        L = dual_gain(A, C, np.eye(3), rL * np.eye(1))
        assert max(abs(np.linalg.eigvals(A @ (A + L @ C)))) > 0.999
    d = scaled_sensor_design
    A1 = A + d.L @ C
    assert max(abs(np.linalg.eigvals(A @ A1))) < 0.95  # a fast observer
    assert d.info["x0_feasible"] is True
    for k in ("O", "E", "S", "X_f"):
        assert d.sets[k].certificate.passed, k


def test_search_is_invariant_to_the_sensor_units(scaled_sensor_design):
    """The same plant with the sensor in position units gives the same observer error map
    A + L C (so the same sets): the observer weights come from W and V, not from 1s.
    Fails if the parametrization depends on the output scale."""
    A, B, C, W, V, X, U = unstable_lag_plant(1.0)
    d1 = design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1), x0=X0)
    d2 = scaled_sensor_design
    np.testing.assert_allclose(A + d1.L @ C, A + d2.L @ (0.01 * np.array([[1.0, 0, 0]])),
                               rtol=1e-6, atol=1e-9)
    assert d1.info["gain_search"]["chosen"]["tightening"] == pytest.approx(
        d2.info["gain_search"]["chosen"]["tightening"], rel=1e-6)


def test_user_R_kept_as_given(scaled_sensor_design):
    """No search asked: K is dlqr(Q, R) with the user's R (SciPy's Riccati, computed here),
    and the chosen row says r_K = 1. Fails if the search scales R (the old grid did)."""
    A, B, _, _, _, _, _ = unstable_lag_plant(0.01)
    d = scaled_sensor_design
    np.testing.assert_allclose(d.K, _riccati_gain(A, B, Q3, R3), rtol=1e-9, atol=1e-12)
    assert d.info["gain_search"]["mode"] == "L"
    assert all(row["r_K"] == 1.0 for row in d.info["gain_search"]["candidates"])


def test_full_search_when_asked_and_python_control_convention():
    """gain_search='K,L' may leave R (r_K != 1) and must not do worse than the default;
    a K in python-control's sign (u = -K x) is refused with a hint, and accepted with
    gain_convention='python-control'. Fails if the full search ignores K or if the sign
    hint is missing."""
    A, B, C, W, V, X, U = unstable_lag_plant(1.0)
    kw = dict(x0=X0)
    d0 = design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1), **kw)
    d = design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1),
                                       gain_search="K,L", **kw)
    g = d.info["gain_search"]
    assert len({row["r_K"] for row in g["candidates"]}) > 1
    assert g["chosen"]["tightening"] <= d0.info["gain_search"]["chosen"]["tightening"] + 1e-12
    K_pc = -d0.K  # what control.dlqr returns for u = -K x
    with pytest.raises(DesignError, match="python-control"):
        design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1),
                                       K=K_pc, L=d0.L, **kw)
    with pytest.raises(DesignError, match="python-control"):
        design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1),
                                       K=d0.K, L=-d0.L, **kw)
    d_pc = design_dropout_output_feedback(A, B, C, W, V, X, U, Q3, R3, 10, (1, 1), (1, 1),
                                          K=K_pc, L=-d0.L, gain_convention="python-control",
                                          **kw)
    np.testing.assert_allclose(d_pc.K, d0.K)
    np.testing.assert_allclose(d_pc.sets["S"].set.b, d0.sets["S"].set.b, rtol=1e-9)


# ---- thesis-ch2 data, used where a 2-state case suffices (fast)
A2 = np.array([[1.0, 0.02], [0.0, 1.0]])
B2 = np.array([[0.002], [0.196]])
C2 = np.array([[1.0, 0.0]])
V2 = Polytope.from_box([-1e-2], [1e-2])
X2 = Polytope.from_box([-np.sqrt(10)] * 2, [np.sqrt(10)] * 2)
U2 = Polytope.from_box([-np.sqrt(10)], [np.sqrt(10)])


def test_no_design_names_set_row_and_excess():
    """W = ±0.05: no candidate fits. The message names the best candidate, the set, the
    constraint row and the excess, and these numbers are true: the same candidate designed
    with its gains fails Assumption 3 on that row by the reported amount (recomputed from
    the returned support). Fails on a generic "no candidate" message or a wrong number."""
    W = Polytope.from_box([-0.05, -0.05], [0.05, 0.05])
    with pytest.raises(DesignError) as exc:
        design_dropout_output_feedback(A2, B2, C2, W, V2, X2, U2, np.eye(2), [[0.1]], 10,
                                       (2, 3), (2, 3), x0=[2.0, 2.0])
    msg = str(exc.value)
    m = re.search(r"best candidate r_K=([\d.e+-]+), r_L=([\d.e+-]+): Assumption 3 fails: "
                  r"(E ⊕ S|K S) uses ([\d.e+-]+) of the (state|input) constraint row "
                  r"\[([^\]]*)\] <= ([\d.e+-]+) \((\d+) % too much\)", msg)
    assert m, msg
    rK, rL, what, used, kind, row, b, pct = m.groups()
    used, b, pct = float(used), float(b), float(pct)
    assert used > b and pct == pytest.approx(round((used / b - 1) * 100), abs=1)
    # recompute with the candidate's own gains (r_L weighs W and V: Σ_w = 0.05², Σ_v = 0.01²)
    K = _riccati_gain(A2, B2, np.eye(2), float(rK) * np.array([[0.1]]))
    L = dual_gain(A2, C2, np.eye(2) * 0.05**2, float(rL) * np.eye(1) * 0.01**2)
    from lossympc.control.design import dropout_sets

    sets = dropout_sets(A2, B2, C2, K, L, W, V2, (2, 3), (2, 3))
    r = np.array([float(v) for v in row.split(",")])
    if what == "E ⊕ S":
        got = support(sets["E"].set, r[None, :])[0] + support(sets["S"].set, r[None, :])[0]
    else:
        got = support(sets["S"].set, (r @ K)[None, :])[0]
    assert got == pytest.approx(used, rel=1e-3)


def test_no_grpi_names_the_set():
    """An unstable plant with long sensor dropouts: the best candidate's O does not exist and
    the message says so (GRPI O) with the gains tried. Fails on a generic message."""
    A = np.array([[1.3, 0.1], [0.0, 1.2]])
    W = Polytope.from_box([-1e-3] * 2, [1e-3] * 2)
    with pytest.raises(DesignError, match=r"best candidate .*GRPI O"):
        design_dropout_output_feedback(A, B2, C2, W, V2, X2, U2, np.eye(2), [[0.1]], 10,
                                       (1, 6), (1, 0))


def test_channel_arguments():
    """Channel tables and objects with .design_bounds give the same sets as the (tau, T)
    tuple; anything else is a DesignError naming the forms (not a bare KeyError)."""
    W = Polytope.from_box([-1e-3] * 2, [1e-3] * 2)
    K = [[-5.0384, -5.1384]]
    L = [[-0.1134], [-0.0943]]
    args = (A2, B2, C2, W, V2, X2, U2, np.eye(2), [[0.1]], 10)

    class Spec:
        design_bounds = (2, 3)

    ref = design_dropout_output_feedback(*args, (2, 3), (2, 3), K=K, L=L)
    table = {"model": "bounded", "tau": 2, "T": 3}
    d1 = design_dropout_output_feedback(*args, table, Spec(), K=K, L=L)
    for k in ("O", "E", "S"):
        np.testing.assert_allclose(d1.sets[k].set.b, ref.sets[k].set.b)
    assert d1.info["sensor_bounds"] == [2, 3] and d1.info["actuator_bounds"] == [2, 3]
    with pytest.raises(DesignError, match="sensor: expected the dwell bounds"):
        design_dropout_output_feedback(*args, "2,3", (2, 3), K=K, L=L)
    with pytest.raises(DesignError, match="gain_search"):
        design_dropout_output_feedback(*args, (2, 3), (2, 3), gain_search="everything")
