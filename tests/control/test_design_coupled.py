"""Done-when test of issue 8 (design side): a coupled 4-state plant with two outputs and
lossy links on both channels, designed automatically (no K, L given).

Linearized cart-pole about upright (unstable, coupled), outputs cart position and pole
angle, (tau, T) = (1, 2) on the S-C and C-A links. Checked independently of the set
engine's certificates: every admissible phase map sends O, E and S into themselves, by
LPs written here on the H-representations (scipy linprog) and box supports by hand; and
100 closed-loop episodes break no constraint.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import linprog

from lossympc.control.design import design_from_scenario
from lossympc.scenarios.schema import parse_scenario
from lossympc.sim.linear import simulate
from lossympc.sim.results import violation_counts

mpow = np.linalg.matrix_power
T = 2  # longest run of losses on both links (tau = 1)
W_HALF, V_HALF = 2e-5, 2e-5


def cart_pole(dt: float = 0.05):
    """M = 1 kg cart, m = 0.1 kg point mass on a 0.5 m pole, force input; ZOH at dt."""
    M, m, ll, g = 1.0, 0.1, 0.5, 9.81
    Ac = np.array([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1],
                   [0, 0, (M + m) * g / (M * ll), 0]])
    Bc = np.array([[0.0], [1 / M], [0.0], [-1 / (M * ll)]])
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 5))]]) * dt)
    return E[:4, :4], E[:4, 4:], np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])


def scenario():
    A, B, C = cart_pole()
    link = {"model": "bounded", "tau": 1, "T": T}
    return parse_scenario({
        "scheme": "dropout-output-feedback",
        "system": {"A": A.tolist(), "B": B.tolist(), "C": C.tolist()},
        "sets": {"W": {"lower": [-W_HALF] * 4, "upper": [W_HALF] * 4},
                 "V": {"lower": [-V_HALF] * 2, "upper": [V_HALF] * 2},
                 "X": {"lower": [-1.0, -2.0, -0.4, -3.0], "upper": [1.0, 2.0, 0.4, 3.0]},
                 "U": {"lower": [-10.0], "upper": [10.0]}},
        "network": {"sensor": link, "actuator": link},
        "design": {"Q": np.diag([10.0, 1.0, 10.0, 1.0]).tolist(), "R": [[1e-3]], "N": 10},
        "simulation": {"x0": [0.05, 0.0, 0.02, 0.0], "steps": 40, "seed": 3,
                       "disturbance": "worst"},
    }, "cart-pole")


@pytest.fixture(scope="module")
def designed():
    sc = scenario()
    return sc, design_from_scenario(sc)


def lp_support(P, D: np.ndarray) -> np.ndarray:
    """max d_i'x over {x : P.A x <= P.b} for every row d_i of D: one block-diagonal LP
    (the blocks are independent, so its optimum is the sum of the row maxima), solved by
    HiGHS on the set scaled to unit size with tight tolerances (the sets are ~1e-3 across)."""
    s = float(np.max(P.b))
    k, n = D.shape
    res = linprog(-D.ravel(), A_ub=sp.kron(sp.eye(k), sp.csr_matrix(P.A), format="csr"),
                  b_ub=np.tile(P.b / s, k), bounds=(None, None), method="highs",
                  options={"primal_feasibility_tolerance": 1e-10,
                           "dual_feasibility_tolerance": 1e-10})
    assert res.status == 0, res.message
    x = res.x.reshape(k, n)
    assert np.max(x @ P.A.T - P.b / s) <= 1e-9  # each maximizer lies in the set
    return np.einsum("ij,ij->i", D, x) * s


def box(half: float, G: np.ndarray) -> np.ndarray:
    """Support of the box [-half, half]^k in the rows of G."""
    return half * np.abs(G).sum(axis=1)


def test_designed_automatically(designed):
    sc, d = designed
    assert sc.K is None and sc.L is None
    g = d.info["gain_search"]
    assert g["chosen"]["x0_feasible"] is True and d.info["x0_feasible"] is True
    A, B, C = cart_pole()
    assert max(abs(np.linalg.eigvals(A + B @ d.K))) < 1
    assert max(abs(np.linalg.eigvals(A + d.L @ C))) < 1


def test_O_E_S_invariant_under_every_phase_map(designed):
    """O: ``A^b A1 O ⊕ A^b (W ⊕ L V) ⊕ ⊕_{j<b} A^j W ⊆ O`` for b = 0..T (one reception, b
    losses); E ⊇ O and every error inside a phase; S: ``A^b Φ S ⊕ ⊕_{j<=b} A^j D ⊆ S`` with
    ``D = -L C E ⊕ -L V`` (dwell-1 ERPI). Fails if a set is not invariant (any facet)."""
    _, d = designed
    A, B, C = cart_pole()
    K, L = d.K, d.L
    O, E, S = (d.sets[k].set for k in ("O", "E", "S"))
    A1, Phi = A + L @ C, A + B @ K
    for b in range(T + 1):
        Mb = mpow(A, b)
        for P, name in ((O, "O"), (E, "E")):
            F = P.A
            lhs = (lp_support(O, F @ Mb @ A1) + box(W_HALF, F @ Mb) + box(V_HALF, F @ Mb @ L)
                   + sum(box(W_HALF, F @ mpow(A, j)) for j in range(b)))
            assert np.all(lhs <= P.b + 1e-8 * np.max(P.b)), (name, b, np.max(lhs - P.b))
        F = S.A
        lhs = lp_support(S, F @ Mb @ Phi)
        for j in range(b + 1):  # D through A^j, j = 0..b
            G = F @ mpow(A, j)
            lhs = lhs + lp_support(E, -G @ L @ C) + box(V_HALF, G @ L)
        assert np.all(lhs <= S.b + 1e-8 * np.max(S.b)), ("S", b, np.max(lhs - S.b))
    assert np.all(lp_support(O, E.A) <= E.b + 1e-8 * np.max(E.b))  # O ⊆ E


def test_100_episodes_break_no_constraint(designed):
    sc, d = designed
    _, summary = simulate(sc, episodes=100, design=d)
    counts = violation_counts(summary)
    assert counts == {k: 0 for k in counts}, counts
    assert (summary["sensor_drop_rate"] > 0).all() or (summary["actuator_drop_rate"] > 0).any()
