"""Offline design (section 2.4 and tube MPC), checked against the thesis' requirements with
independent computations: vertex enumeration of the returned sets, hand-written support
functions, and a stacked (non-condensed) feasibility LP of the OCP (2.33)-(2.38) whose
solution is replayed through the nominal model.

The gain search is slow-ish, so each design is computed once per module.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.optimize import linprog

from lossympc.control.design import (
    DesignError,
    design_dropout_output_feedback,
    design_tube,
    ocp_feasible,
)
from lossympc.models.lti import dlqr, dual_gain
from lossympc.sets.polytope import Polytope

TOL = 1e-9
mpow = np.linalg.matrix_power

# ---- thesis section 2.5
A = np.array([[1.0, 0.02], [0.0, 1.0]])
B = np.array([[0.002], [0.196]])
C = np.array([[1.0, 0.0]])
R10 = np.sqrt(10.0)
W = Polytope.from_box([-1e-3, -1e-3], [1e-3, 1e-3])
V = Polytope.from_box([-1e-2], [1e-2])
X = Polytope.from_box([-R10, -R10], [R10, R10])
U = Polytope.from_box([-R10], [R10])
Q = np.eye(2)
R = np.array([[0.1]])
N = 10
SENSOR = ACTUATOR = (2, 3)
X0 = np.array([2.0, 2.0])


def hv(P: Polytope, D: np.ndarray) -> np.ndarray:
    """Support by the vertices of P."""
    return np.max(np.atleast_2d(D) @ P.vertices.T, axis=1)


def inside(P: Polytope, pts: np.ndarray, tol: float = TOL) -> bool:
    return bool(np.max(np.atleast_2d(pts) @ P.A.T - P.b) <= tol)


def stacked_ocp(A, B, N, Xbar, Ubar, Xf, x, tube):
    """Feasibility of (2.34)-(2.38) with decision ``(x̄_0..x̄_N, ū_0..ū_{N-1})`` and
    ``x - x̄_0 ∈ tube``. Returns the witness ``(xs, us)`` or None."""
    n, m = B.shape
    nx, nz = n * (N + 1), n * (N + 1) + m * N

    def xi(i):
        return slice(i * n, (i + 1) * n)

    def ui(i):
        return slice(nx + i * m, nx + (i + 1) * m)

    Aeq, beq = [], []
    for i in range(N):
        row = np.zeros((n, nz))
        row[:, xi(i + 1)] = np.eye(n)
        row[:, xi(i)] = -A
        row[:, ui(i)] = -B
        Aeq.append(row)
        beq.append(np.zeros(n))
    Aub, bub = [], []
    for i in range(N + 1):
        H = Xbar if i < N else Xf
        row = np.zeros((len(H.b), nz))
        row[:, xi(i)] = H.A
        Aub.append(row)
        bub.append(H.b)
    for i in range(N):
        row = np.zeros((len(Ubar.b), nz))
        row[:, ui(i)] = Ubar.A
        Aub.append(row)
        bub.append(Ubar.b)
    row = np.zeros((len(tube.b), nz))
    row[:, xi(0)] = -tube.A  # tube.A (x - x̄0) <= tube.b
    Aub.append(row)
    bub.append(tube.b - tube.A @ x)
    res = linprog(np.zeros(nz), A_ub=np.vstack(Aub), b_ub=np.concatenate(bub),
                  A_eq=np.vstack(Aeq), b_eq=np.concatenate(beq), bounds=(None, None),
                  method="highs")
    if res.status == 2:
        return None
    assert res.status == 0, res.message
    z = res.x
    return z[:nx].reshape(N + 1, n), z[nx:].reshape(N, m)


def replay_witness(A, B, N, Xbar, Ubar, Xf, x, tube, witness) -> None:
    """The witness satisfies every OCP constraint when replayed through x̄+ = A x̄ + B ū."""
    xs, us = witness
    xb = xs[0]
    assert inside(tube, x - xb, 1e-7)
    for i in range(N):
        assert inside(Xbar, xb, 1e-7), i
        assert inside(Ubar, us[i], 1e-7), i
        xb = A @ xb + B @ us[i]
    assert inside(Xf, xb, 1e-7)


def check_design_sets(d, X, U, Q, R, tube_names) -> None:
    """Assumption 3, the tightened sets and the terminal conditions (2.41)-(2.42)."""
    K = d.K
    parts = [d.sets[k].set for k in tube_names]
    tube = parts[-1]
    # Assumption 3: ⊕ parts ⊂ X (strictly), K tube ⊂ U
    used = sum(hv(P, X.A) for P in parts)
    assert np.all(used < X.b)
    assert np.all(hv(tube, U.A @ K) < U.b)
    # X̄ = X ⊖ parts, Ū = U ⊖ K tube: nonempty, and X̄ ⊕ parts ⊆ X, Ū ⊕ K tube ⊆ U
    Xb, Ub = d.X_bar, d.U_bar
    assert np.all(Xb.b > 0) and np.all(Ub.b > 0)  # 0 strictly inside: nonempty, full-dim
    assert np.all(hv(Xb, X.A) + used <= X.b + TOL)
    assert np.all(hv(Ub, U.A) + hv(tube, U.A @ K) <= U.b + TOL)
    # and exactly so (the tightening is not over-conservative)
    assert np.allclose(hv(Xb, X.A) + used, X.b, atol=1e-7)
    # (2.41): Φ X_f ⊆ X_f, X_f ⊆ X̄, K X_f ⊆ Ū
    Phi = d.A + d.B @ K
    Xf = d.X_f
    assert d.sets["X_f"].certificate.passed
    Vf = Xf.vertices
    assert inside(Xf, Vf @ Phi.T)
    assert inside(Xb, Vf)
    assert inside(Ub, Vf @ K.T)
    # (2.42): V_f(Φ x) + l(x, K x) <= V_f(x), i.e. Φ'PΦ - P + Q + K'RK ⪯ 0
    M = Phi.T @ d.P @ Phi - d.P + Q + K.T @ R @ K
    assert np.max(np.linalg.eigvalsh((M + M.T) / 2)) <= 1e-9 * np.linalg.norm(d.P)
    assert np.all(np.linalg.eigvalsh(d.P) > 0)
    for name in ("X_f",) + tuple(tube_names):
        assert d.sets[name].certificate.passed, name


# ------------------------------------------------------------------ fixtures
@pytest.fixture(scope="module")
def searched():
    d = design_dropout_output_feedback(A, B, C, W, V, X, U, Q, R, N, SENSOR, ACTUATOR, x0=X0,
                                       gain_search="K,L")
    return d


@pytest.fixture(scope="module")
def fixed():
    K = dlqr(A, B, np.eye(2), np.array([[0.1]]))[0]
    L = dual_gain(A, C, np.eye(2), np.eye(1))
    d = design_dropout_output_feedback(A, B, C, W, V, X, U, Q, R, N, SENSOR, ACTUATOR,
                                       K=K, L=L, x0=X0)
    return d


# --------------------------------------------------------------- dropout OF
def test_gain_search_finds_stabilizing_gains(searched):
    d = searched
    assert d.K.shape == (1, 2) and d.L.shape == (2, 1)
    assert max(abs(np.linalg.eigvals(A + B @ d.K))) < 1
    assert max(abs(np.linalg.eigvals(A + d.L @ C))) < 1
    g = d.info["gain_search"]
    assert g["chosen"]["x0_feasible"] is True
    assert g["evaluations"] >= 1


def test_searched_design_x0_feasible(searched):
    d = searched
    assert d.info["x0_feasible"] is True
    wit = stacked_ocp(A, B, N, d.X_bar, d.U_bar, d.X_f, X0, d.sets["S"].set)
    assert wit is not None
    replay_witness(A, B, N, d.X_bar, d.U_bar, d.X_f, X0, d.sets["S"].set, wit)


def test_searched_design_sets(searched):
    check_design_sets(searched, X, U, Q, R, ("E", "S"))
    for k in ("O", "E", "S", "X_f"):
        assert searched.sets[k].certificate.passed, k
    assert searched.info["erpi_tau"] == 1


def test_searched_design_S_holds_reoptimized_plans(searched):
    """The design's S bounds ẽ for plans "one reception then 0..T+ losses" (dwell-1
    Algorithm 2): A^b Φ S ⊕ ⊕_{j<=b} A^j D ⊆ S for b = 0..T+, D = -L C E ⊕ -L V, by
    vertices of S and of D (no LP)."""
    d = searched
    S, E = d.sets["S"].set, d.sets["E"].set
    Dv = (-(E.vertices @ (d.L @ C).T)[:, None, :]
          - (V.vertices @ d.L.T)[None, :, :]).reshape(-1, 2)
    Phi = A + B @ d.K
    for b in range(ACTUATOR[1] + 1):
        h = hv(S, S.A @ mpow(A, b) @ Phi)
        h = h + sum(np.max(S.A @ mpow(A, j) @ Dv.T, axis=1) for j in range(b + 1))
        assert np.all(h <= S.b + TOL), b


def test_sets_json_contract(searched):
    out = json.loads(json.dumps(searched.to_json_dict()))
    for key in ("O", "E", "S", "X_f", "X_bar", "U_bar"):
        assert set(out[key]) >= {"A", "b"}
        P = Polytope(out[key]["A"], out[key]["b"])
        assert P.dim == 2 or key == "U_bar"


def test_textbook_gains_x0_infeasible_but_1_1_feasible(fixed):
    """K = dlqr(A, B, I, 0.1), L = dual_gain(A, C, I, 1): S is about ±1.37 and x0 = (2, 2)
    is outside the OCP's feasible region, (1, 1) inside (DESIGN.md)."""
    d = fixed
    check_design_sets(d, X, U, Q, R, ("E", "S"))
    S = d.sets["S"].set
    lo, hi = S.bounding_box()
    assert 1.0 < hi[0] < 2.0
    assert d.info["x0_feasible"] is False
    assert stacked_ocp(A, B, N, d.X_bar, d.U_bar, d.X_f, X0, S) is None
    x1 = np.array([1.0, 1.0])
    wit = stacked_ocp(A, B, N, d.X_bar, d.U_bar, d.X_f, x1, S)
    assert wit is not None
    replay_witness(A, B, N, d.X_bar, d.U_bar, d.X_f, x1, S, wit)
    assert ocp_feasible(A, B, N, d.X_bar, d.U_bar, d.X_f, x1, S)[0]


def test_assumption3_violation_names_the_set(fixed):
    Wbig = Polytope.from_box([-0.05, -0.05], [0.05, 0.05])
    with pytest.raises(DesignError) as exc:
        design_dropout_output_feedback(A, B, C, Wbig, V, X, U, Q, R, N, SENSOR, ACTUATOR,
                                       K=fixed.K, L=fixed.L, x0=X0)
    msg = str(exc.value)
    assert "E ⊕ S" in msg and "X" in msg and "Assumption 3" in msg


def test_initial_error_outside_O_is_covered_by_E():
    """With an initial estimation error e0 outside the default O, E must still hold every
    error reachable at any time (DESIGN.md: "from O and from the initial error set"), since
    (2.28) tightens x̂ by E: e_0 = e0 itself, and its first images A1 e0, A e0 (w = v = 0)."""
    K = dlqr(A, B, np.eye(2), np.array([[0.001]]))[0]
    L = dual_gain(A, C, np.eye(2), 100 * np.eye(1))
    e0 = np.array([0.3, 0.0])
    d = design_dropout_output_feedback(A, B, C, W, V, X, U, Q, R, N, SENSOR, ACTUATOR,
                                       K=K, L=L, x0=X0, e0=e0)
    E = d.sets["E"].set
    A1 = A + L @ C
    for e in (e0, A1 @ e0, A @ e0):
        assert inside(E, e), f"reachable error {e} is not in E"


# ---------------------------------------------------------------- tube (MSR 2005)
def test_tube_mayne_seron_rakovic_2005():
    At = np.array([[1.0, 1.0], [0.0, 1.0]])
    Bt = np.array([[0.5], [1.0]])
    Wt = Polytope.from_box([-0.1, -0.1], [0.1, 0.1])
    Xt = Polytope(np.array([[0.0, 1.0], [1.0, 0.0], [-1.0, 0.0], [0.0, -1.0]]),
                  [2.0, 50.0, 50.0, 50.0])
    Ut = Polytope.from_box([-1.0], [1.0])
    Qt, Rt = np.eye(2), np.array([[0.01]])
    x0 = np.array([-5.0, -2.0])
    d = design_tube(At, Bt, Wt, Xt, Ut, Qt, Rt, 9, x0=x0)
    assert np.allclose(d.K, dlqr(At, Bt, Qt, Rt)[0])
    Z = d.sets["Z"]
    assert Z.certificate.passed, Z.certificate
    # Z is RPI for Φ_K by vertex propagation
    Phi = At + Bt @ d.K
    pts = (Z.set.vertices @ Phi.T)[:, None, :] + Wt.vertices[None, :, :]
    assert inside(Z.set, pts.reshape(-1, 2))
    check_design_sets(d, Xt, Ut, Qt, Rt, ("Z",))
    assert d.info["x0_feasible"] is True
    wit = stacked_ocp(At, Bt, 9, d.X_bar, d.U_bar, d.X_f, x0, Z.set)
    assert wit is not None
    replay_witness(At, Bt, 9, d.X_bar, d.U_bar, d.X_f, x0, Z.set, wit)
