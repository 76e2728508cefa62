"""Why S uses dwell 1 on the C-A link, with the gains thesis-ch2 ships (docs/decisions.md).

A controller that re-optimizes at every received step may put ``ẽ = x̂ - x̄_0`` anywhere
in S (constraint (2.35)); relative to one plan the C-A pattern is "one reception, then
b <= T+ losses". So S must satisfy ``A^b Φ S ⊕ ⊕_{j<=b} A^j D ⊆ S`` for b = 0..T+, with
``Φ = A + B K`` and ``D = -L C E ⊕ -L V``. Checked here at S's vertices with D's vertices,
by support sums written in this test: Algorithm 2 with the thesis' τ+ = 2 fails it, the
design's dwell-1 S satisfies it. (tests/sets/test_invariant_sets.py shows the same with
its own fixture gains.)
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from lossympc.control.design import design_from_scenario
from lossympc.scenarios import load_scenario

mpow = np.linalg.matrix_power


def _one_plan_excess(sc, d) -> float:
    """max over b = 0..T+ and facets of h(A^b Φ S ⊕ ⊕_{j<=b} A^j D) - b_S (> 0: S is left)."""
    A, B, C, K, L = sc.A, sc.B, sc.C, d.K, d.L
    Phi = A + B @ K
    S, E = d.sets["S"].set, d.sets["E"].set
    v = np.array([[-1.0], [1.0]]) * sc.V.bounding_box()[1]  # V is the interval [-0.01, 0.01]
    Dv = (-(E.vertices @ (L @ C).T)[:, None, :] - (v @ L.T)[None, :, :]).reshape(-1, 2)
    T = int(sc.actuator["T"])
    worst = -np.inf
    for b in range(T + 1):
        h = np.max(S.vertices @ (mpow(A, b) @ Phi).T @ S.A.T, axis=0)
        for j in range(b + 1):
            h = h + np.max(Dv @ mpow(A, j).T @ S.A.T, axis=0)
        worst = max(worst, float(np.max(h - S.b)))
    return worst


@pytest.fixture(scope="module")
def shipped():
    sc = load_scenario("thesis-ch2")
    return sc, design_from_scenario(sc)


def test_dwell_1_S_holds_one_plan_and_tau2_does_not(shipped):
    sc, d = shipped
    assert d.info["gain_search"]["mode"] == "K,L"  # the shipped gains, searched
    assert _one_plan_excess(sc, d) <= 1e-6
    sc2 = load_scenario("thesis-ch2", [
        f"design.K={json.dumps(d.K.tolist())}", f"design.L={json.dumps(d.L.tolist())}",
        "design.gain_search=none", "design.erpi_tau=2",
    ])  # fmt: skip
    d2 = design_from_scenario(sc2)
    np.testing.assert_array_equal(d2.K, d.K)
    assert d2.sets["S"].certificate.passed  # Algorithm 2's own (τ+ = 2) invariance holds
    assert _one_plan_excess(sc2, d2) > 1e-4  # ... but a re-optimized plan can leave it
