"""Tube MPC with the zonotope Z (issue 8): ``design_tube(..., z_form="zonotope")``.

Coupled 4-state (two masses) and 6-state (three masses) systems of
``tests/sets/test_zonotope_rpi.py``. Checked outside the engine: Z against the truncated sum
``⊕_{i<s} Φ^i W`` by hand in 2000 random directions; Z's invariance by the support inequality;
closed loops with extreme-point disturbances where every OCP is feasible, ``x - x̄_0`` and the
one-step error ``x+ - (A x̄_0 + B ū_0)`` lie in Z (feasibility LP written here), and X, U hold;
the lifted QP against an IPOPT solve of the uncondensed problem (x̄_0..x̄_N, ū, ξ with the
dynamics as equalities, no regularization) built here; ``ocp_feasible`` against the QP.
"""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "sets"))
from test_coupled_sets import random_dirs, two_masses  # noqa: E402
from test_zonotope_rpi import check_tight, in_zonotope_lp, three_masses, zono_support  # noqa: E402

from lossympc.control.controllers import ControllerError, TubeController, make_controller  # noqa: E402
from lossympc.control.design import DesignError, design_tube, ocp_feasible  # noqa: E402
from lossympc.control.qp import ControlError  # noqa: E402
from lossympc.control.tube_zonotope import ZonotopeTubeController, ZonotopeTubeMPC  # noqa: E402
from lossympc.models.lti import dlqr  # noqa: E402
from lossympc.network.buffer import Source  # noqa: E402
from lossympc.sets import Polytope, Zonotope  # noqa: E402

#: off-centre disturbance of the "4c" case: W = w0 + box(half), so Z has a centre c != 0
W0 = np.array([0.004, -0.003, 0.002, 0.004])


def system(n):
    """(A, B, Q, R, W half-widths, X, U, x0) of the coupled 4- or 6-state example ("4c":
    the 4-state one with W centred at W0)."""
    if n in (4, "4c"):
        A, B = two_masses()
        Q, R = np.eye(4), 0.01 * np.eye(1)
        half = np.full(4, 0.01)
        xmax = np.array([1.0, 2, 1, 2])
        U = Polytope.from_box([-2.0], [2.0])
        x0 = np.array([0.6, 0.0, -0.6, 0.0])
    else:
        A, B = three_masses()
        Q, R = np.eye(6), 0.1 * np.eye(2)
        half = np.array([0.01, 0.02, 0.01, 0.02, 0.01, 0.02])
        xmax = np.array([1.0, 2, 1, 2, 1, 2])
        U = Polytope.from_box([-3.0, -3.0], [3.0, 3.0])
        x0 = np.array([0.3, 1.2, 0.0, 0.0, -0.3, -1.2])  # outer masses moving apart
    return A, B, Q, R, half, Polytope.from_box(-xmax, xmax), U, x0


_DESIGNS: dict[int, object] = {}


def design(n: int, N: int = 15):
    if n not in _DESIGNS:
        A, B, Q, R, half, X, U, x0 = system(n)
        w0 = W0 if n == "4c" else 0.0
        W = Polytope.from_box(w0 - half, w0 + half)
        _DESIGNS[n] = design_tube(A, B, W, X, U, Q, R, N, x0=x0, z_form="zonotope", eps=1.0,
                                  rel_eps=0.04)
    return _DESIGNS[n]


@pytest.mark.parametrize("n", [4, 6])
def test_zonotope_tube_design_certified_and_within_5_percent(n):
    A, B, Q, R, half, X, U, x0 = system(n)
    d = design(n)
    K = d.K
    assert np.allclose(K, dlqr(A, B, Q, R)[0])
    Phi = A + B @ K
    assert np.all(np.abs(Phi) > 1e-6)  # coupled: no zero entry, not decoupled into blocks
    inv = d.sets["Z"]
    Z = inv.set
    assert isinstance(Z, Zonotope) and d.tube is Z and d.info["tube_set"] == "zonotope"
    assert inv.certificate.passed and inv.certificate.margin > 0
    assert d.sets["X_f"].certificate.passed
    # within 5 % of the truncated sum (+ its tail bound) in 2000 random directions, and sound
    worst, med = check_tight(Z, Phi, np.eye(n), half, 10 + n, tol=0.05)
    assert med >= 1.0 and worst <= 1.05
    # invariance by the support inequality h_Z(Φ'd) + h_W(d) <= h_Z(d), outside the engine
    D = random_dirs(n, 5000, 20 + n)
    lhs = zono_support(Z.c, Z.G, D @ Phi) + np.abs(D) @ half
    assert np.all(lhs <= zono_support(Z.c, Z.G, D) + 1e-12)
    # X̄ = X ⊖ Z, Ū = U ⊖ K Z from the exact support functions
    assert np.allclose(X.b - d.X_bar.b, zono_support(Z.c, Z.G, X.A))
    assert np.allclose(U.b - d.U_bar.b, zono_support(K @ Z.c, K @ Z.G, U.A))
    assert d.info["x0_feasible"] is True and d.info["x0_slack"] > 0
    # the sets JSON carries the zonotope as centre and generators, the rest as {A, b}
    js = d.to_json_dict()
    assert np.allclose(js["Z"]["G"], Z.G) and "A" in js["X_f"]
    assert "Z" in d.summary()


@pytest.mark.parametrize("n", [4, 6, "4c"])
def test_zonotope_tube_closed_loop_extreme_disturbances(n):
    """50 steps with vertex disturbances (random, every 4th one the vertex along the
    current error): every OCP feasible, x - x̄_0 ∈ Z and the next error ``x+ - x̄_1`` ∈ Z
    (Z's invariance, not a constraint of the OCP), X and U hold, each plan meets Ū, X̄ and
    X_f, and one of them is active at some step (the test exercises the constraints)."""
    A, B, Q, R, half, X, U, x0 = system(n)
    d = design(n)
    Z = d.tube
    ctrl = make_controller(d, SimpleNamespace(Q=Q, R=R))
    assert isinstance(ctrl, ZonotopeTubeController) and isinstance(ctrl.mpc, ZonotopeTubeMPC)
    with pytest.raises(ControllerError, match="zonotope"):
        TubeController(d, Q, R)
    rng = np.random.default_rng(len(x0) + (n == "4c"))
    w0 = W0 if n == "4c" else 0.0
    ctrl.reset(x0)
    x = x0.copy()
    errs, nexts, active = [], [], 0
    for k in range(50):
        pkt = ctrl.step(x)
        assert pkt is not None and ctrl.feasible, (k, ctrl.status)
        u = pkt.u0.copy()
        ctrl.applied(u, Source.NEW)
        xbar0 = ctrl.xbar.copy()
        errs.append(x - xbar0)
        plan = [xbar0]
        for ui in pkt.ubar:
            plan.append(A @ plan[-1] + B @ ui)
        slack = [np.max(d.U_bar.A @ pkt.ubar.T - d.U_bar.b[:, None]),
                 np.max(d.X_bar.A @ np.array(plan[:-1]).T - d.X_bar.b[:, None]),
                 np.max(d.X_f.A @ plan[-1] - d.X_f.b)]
        assert max(slack) <= 1e-6  # the plan meets Ū, X̄ and X_f
        active += max(slack) > -1e-6
        assert np.all(U.A @ u <= U.b + 1e-9) and np.all(X.A @ x <= X.b + 1e-9)
        if k % 4 == 3:  # push the error outwards along its own direction
            dvec = x - xbar0 - Z.c
            w = w0 + np.sign(dvec + 1e-300) * half
        else:
            w = w0 + rng.choice([-1.0, 1.0], size=len(half)) * half
        x = A @ x + B @ u + w
        nexts.append(x - (A @ xbar0 + B @ pkt.ubar[0]))
    assert active >= 1
    assert in_zonotope_lp(Z.c, Z.G, np.array(errs), tol=1e-6).all()
    assert in_zonotope_lp(Z.c, Z.G, np.array(nexts), tol=1e-6).all()
    # the membership LP has teeth: errors scaled 2x about the centre leave Z somewhere
    big = Z.c + 2.0 * (np.array(nexts) - Z.c)
    assert not in_zonotope_lp(Z.c, Z.G, big).all()


def reference_solve(d, Q, R, x):
    """The lifted tube OCP, uncondensed and unregularized, by IPOPT (CasADi Opti): variables
    x̄_0..x̄_N, ū_0..ū_{N-1}, ξ; x̄_{i+1} = A x̄_i + B ū_i, x̄_0 + G ξ = x - c, |ξ| <= 1,
    x̄_i ∈ X̄ (i < N), x̄_N ∈ X_f, ū_i ∈ Ū; cost Σ 0.5(x̄'Qx̄ + ū'Rū) + 0.5 x̄_N'P x̄_N.
    Returns (x̄_0, ū (N, m), cost)."""
    import casadi as ca

    A, B, N = d.A, d.B, d.N
    n, m = B.shape
    c, G = d.tube.c, d.tube.G
    opti = ca.Opti()
    xb = opti.variable(n, N + 1)
    ub = opti.variable(m, N)
    xi = opti.variable(G.shape[1])
    cost = 0
    for i in range(N):
        opti.subject_to(xb[:, i + 1] == ca.DM(A) @ xb[:, i] + ca.DM(B) @ ub[:, i])
        opti.subject_to(ca.DM(d.X_bar.A) @ xb[:, i] <= ca.DM(d.X_bar.b))
        opti.subject_to(ca.DM(d.U_bar.A) @ ub[:, i] <= ca.DM(d.U_bar.b))
        cost += 0.5 * (ca.bilin(ca.DM(Q), xb[:, i], xb[:, i]) + ca.bilin(ca.DM(R), ub[:, i],
                                                                         ub[:, i]))
    opti.subject_to(ca.DM(d.X_f.A) @ xb[:, N] <= ca.DM(d.X_f.b))
    cost += 0.5 * ca.bilin(ca.DM(d.P), xb[:, N], xb[:, N])
    opti.subject_to(xb[:, 0] + ca.DM(G) @ xi == ca.DM(x - c))
    opti.subject_to(opti.bounded(-1, xi, 1))
    opti.minimize(cost)
    opti.solver("ipopt", {"print_time": False},
                {"print_level": 0, "tol": 1e-11, "sb": "yes", "max_iter": 500})
    sol = opti.solve()
    return (np.asarray(sol.value(xb))[:, 0], np.asarray(sol.value(ub)).T.reshape(N, m),
            float(sol.value(cost)))


@pytest.mark.parametrize("n", [4, 6, "4c"])
def test_lifted_qp_matches_a_direct_generic_solve(n):
    """On the design's x0 (constraints active), 0.9 x0 and a state near the
    origin: DAQP's regularized condensed QP gives the x̄_0, ū and cost of the IPOPT solve."""
    A, B, Q, R, half, X, U, x0 = system(n)
    d = design(n)
    mpc = ZonotopeTubeMPC(d.A, d.B, Q, R, d.P, d.N, d.X_bar, d.U_bar, d.X_f, d.tube)
    bound = 0
    for x in (x0, 0.9 * x0, 0.3 * x0 + 0.01):
        sol = mpc.solve(x)
        assert sol.feasible, sol.status
        xb0, ub, cost = reference_solve(d, Q, R, x)
        scale = max(1.0, np.abs(ub).max())
        assert np.allclose(sol.xbar[0], xb0, atol=2e-5 * scale), np.abs(sol.xbar[0] - xb0).max()
        assert np.allclose(sol.ubar, ub, atol=2e-5 * scale), np.abs(sol.ubar - ub).max()
        ours = 0.5 * sum(xi @ Q @ xi for xi in sol.xbar[:-1]) + 0.5 * sum(
            ui @ R @ ui for ui in sol.ubar) + 0.5 * sol.xbar[-1] @ d.P @ sol.xbar[-1]
        assert ours == pytest.approx(cost, rel=1e-5, abs=1e-8)
        # the plan's x̄_0 satisfies x - x̄_0 = c + G ξ with the returned ξ, |ξ| <= 1
        assert np.allclose(x - sol.xbar[0], d.tube.c + d.tube.G @ mpc.xi, atol=1e-9)
        assert np.abs(mpc.xi).max() <= 1 + 1e-6
        bound += np.sum(np.abs(mpc.xi) >= 1 - 1e-6) > 0
    assert bound >= 1  # the membership binds on at least one of the states


def test_ocp_feasible_agrees_with_the_qp():
    """``ocp_feasible`` (LP with the lifted membership) and the QP agree on random states,
    some feasible and some not."""
    A, B, Q, R, half, X, U, x0 = system(4)
    d = design(4)
    mpc = ZonotopeTubeMPC(d.A, d.B, Q, R, d.P, d.N, d.X_bar, d.U_bar, d.X_f, d.tube)
    rng = np.random.default_rng(3)
    xs = rng.uniform(-0.7, 0.7, (16, 4)) * np.array([1, 2, 1, 2])
    verdicts = []
    for x in xs:
        feas, t = ocp_feasible(d.A, d.B, d.N, d.X_bar, d.U_bar, d.X_f, x, d.tube)
        mpc.qp.reset()
        sol = mpc.solve(x)
        if abs(t) > 1e-6:
            assert sol.feasible == feas, (x, t, sol.status)
        verdicts.append(feas)
    assert any(verdicts) and not all(verdicts)
    # far outside: infeasible is a verdict (negative slack), not an exception
    feas, t = ocp_feasible(d.A, d.B, d.N, d.X_bar, d.U_bar, d.X_f, 10 * x0, d.tube)
    assert feas is False and t < -1.0
    assert not mpc.solve(10 * x0).feasible


def test_z_form_errors():
    A, B, Q, R, half, X, U, x0 = system(4)
    W = Polytope.from_box(-half, half)
    with pytest.raises(DesignError, match="z_form must be"):
        design_tube(A, B, W, X, U, Q, R, 5, z_form="ellipsoid")
    with pytest.raises(DesignError, match="rel_eps needs z_form='zonotope'"):
        design_tube(A, B, W, X, U, Q, R, 5, rel_eps=0.05)
    tri = Polytope(np.array([[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0],
                             [-1.0, -1, -1, -1]]), 0.01 * np.ones(5))
    with pytest.raises(ValueError, match="zonotope"):
        design_tube(A, B, tri, X, U, Q, R, 5, z_form="zonotope")
    with pytest.raises(ControlError, match="Z must be a 4-D Zonotope"):
        ZonotopeTubeMPC(A, B, Q, R, None, 5, X, U, None, W)
    with pytest.raises(ControlError, match="reg must be positive"):
        ZonotopeTubeMPC(A, B, Q, R, None, 5, X, U, None, Zonotope(np.zeros(4), np.eye(4)),
                        reg=0.0)


def test_simulate_refuses_a_zonotope_design_before_running(tmp_path):
    """The results file stores sets as H-rows: ``simulate`` with a zonotope-Z design raises a
    ResultsError naming Z before any episode runs, and writes nothing."""
    from lossympc.scenarios.build import scenario_from_arrays
    from lossympc.sim.linear import simulate
    from lossympc.sim.results import ResultsError

    A, B, Q, R, half, X, U, x0 = system(4)
    sc = scenario_from_arrays(A, B, scheme="tube", W=Polytope.from_box(-half, half), X=X, U=U,
                              Q=Q, R=R, N=15, x0=x0, steps=5)
    out = tmp_path / "res"
    with pytest.raises(ResultsError, match="set Z is a Zonotope"):
        simulate(sc, design=design(4), out_dir=out)
    assert not out.exists()
