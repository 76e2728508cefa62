"""The zonotope-form mRPI outer bound on coupled tube designs of 4 and 6 states (issue 8).

Every check is independent of the engine's generator-map certificate: support functions of
boxes and truncated sums by hand (``Σ_i ||Φ^i' d ∘ w||_1``, helpers of
``test_coupled_sets``), invariance by the support inequality ``h_Z(Φ'd) + h_W(d) <= h_Z(d)``
in many random directions, and by simulation from vertices of Z (``c + G sign(G'd)``, exact
extreme points) with every vertex of W, membership decided by an LP written here.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
from scipy.optimize import linprog
from test_coupled_sets import coupled, random_dirs, sum_support, tail_bound, two_masses

from lossympc.control.design import tighten
from lossympc.models.lti import dlqr
from lossympc.sets import LinearSum, NoInvariantSetError, Polytope, Zonotope, mrpi
from lossympc.sets.zonotope_rpi import mrpi_zonotope, zonotope_containment_margin


# --------------------------------------------------------------- independent tools
def zono_support(c: np.ndarray, G: np.ndarray, D: np.ndarray) -> np.ndarray:
    return np.atleast_2d(D) @ c + np.abs(np.atleast_2d(D) @ G).sum(axis=1)


def in_zonotope_lp(c: np.ndarray, G: np.ndarray, X: np.ndarray, tol: float = 1e-9):
    """For every row x of X: is there ``xi`` with ``|xi_j| <= 1 + tol`` and ``G xi = x - c``?
    (a feasibility LP per point, HiGHS)."""
    p = G.shape[1]
    out = []
    for x in np.atleast_2d(X):
        res = linprog(np.zeros(p), A_eq=G, b_eq=x - c, bounds=(-1 - tol, 1 + tol),
                      method="highs")
        assert res.status in (0, 2), res.message
        out.append(res.status == 0)
    return np.array(out)


def check_invariance(Z: Zonotope, Phi: np.ndarray, G: np.ndarray, half: np.ndarray,
                     seed: int, n_dirs: int = 20000, n_vertices: int = 4,
                     n_corners: int = 8) -> None:
    """``Φ Z ⊕ G·box(half) ⊆ Z``: (i) in the support function over ``n_dirs`` random
    directions; (ii) ``Φ v + G w`` in Z (feasibility LP) for vertices v of Z maximizing random
    directions d, each with the vertex of the box aligned with ``G'd`` and ``n_corners``
    others drawn at random."""
    n = Phi.shape[0]
    rng = np.random.default_rng(seed)
    D = random_dirs(n, n_dirs, seed)
    lhs = zono_support(Z.c, Z.G, D @ Phi) + np.abs(D @ G) @ half
    rhs = zono_support(Z.c, Z.G, D)
    assert np.all(lhs <= rhs + 1e-12 * np.max(np.abs(rhs))), np.max(lhs - rhs)
    Dv = random_dirs(n, n_vertices, seed + 1)
    V = Z.c + np.sign(Dv @ Z.G) @ Z.G.T
    m = len(half)
    nxt = []
    for d, v in zip(Dv, V, strict=True):
        corners = np.vstack([np.sign(d @ G), rng.choice([-1.0, 1.0], size=(n_corners, m))])
        nxt.append(Phi @ v + (corners * half) @ G.T)
    assert in_zonotope_lp(Z.c, Z.G, np.vstack(nxt)).all()
    # the LP is not vacuous: the vertices pushed 1 % outwards from the centre leave Z
    assert not in_zonotope_lp(Z.c, Z.G, Z.c + 1.01 * (V - Z.c)).any()


def check_tight(Z: Zonotope, Phi, G, half, seed: int, tol: float = 0.05, s: int = 600):
    """Sound (contains ``F_s``) and within ``tol`` of ``F_s`` + tail bound in 2000 random
    directions; returns (max, median) of the ratio."""
    n = Phi.shape[0]
    D = random_dirs(n, 2000, seed)
    hZ = zono_support(Z.c, Z.G, D)
    lower = sum_support(Phi, G, half, D, s)
    upper = lower + tail_bound(Phi, G, half, s)
    assert np.all(hZ >= lower * (1 - 1e-12))
    ratio = hZ / upper
    assert np.max(ratio) <= 1 + tol, np.max(ratio)
    return float(np.max(ratio)), float(np.median(ratio))


def three_masses(dt: float = 0.1):
    """Three unit masses in a chain, springs k = 1 and light dampers c = 0.05 between
    neighbours; forces on masses 1 and 3; ZOH at dt. States (x1, v1, x2, v2, x3, v3)."""
    k, c = 1.0, 0.05
    Ac = np.zeros((6, 6))
    for i in range(3):
        Ac[2 * i, 2 * i + 1] = 1.0
    for i, j in ((0, 1), (1, 2)):  # spring-damper between masses i and j
        for a, b in ((i, j), (j, i)):
            Ac[2 * a + 1, 2 * a] -= k
            Ac[2 * a + 1, 2 * b] += k
            Ac[2 * a + 1, 2 * a + 1] -= c
            Ac[2 * a + 1, 2 * b + 1] += c
    Bc = np.zeros((6, 2))
    Bc[1, 0] = Bc[5, 1] = 1.0
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((2, 8))]]) * dt)
    return E[:6, :6], E[:6, 6:]


# ------------------------------------------------------------------------ designs
def test_tube_two_masses_4_states_zonotope_within_5_percent_everywhere():
    """The tube design's loop (K = dlqr(I, 0.01), spectral radius 0.955, lightly damped):
    the polytope engine is 2.4x loose in random directions; the zonotope form is certified
    and within 5 % of F_∞'s upper bound in 2000 random directions."""
    A, B = two_masses()
    K, _ = dlqr(A, B, np.eye(4), 0.01 * np.eye(1))
    Phi = A + B @ K
    assert 0.95 < np.max(np.abs(np.linalg.eigvals(Phi))) < 0.96
    half = np.full(4, 0.01)
    W = Polytope.from_box(-half, half)
    Zs = mrpi(Phi, W, 1e-3, form="zonotope")
    Z = Zs.set
    assert isinstance(Z, Zonotope) and Zs.certificate.passed and Zs.certificate.margin > 0
    assert Zs.info["eps_achieved"] <= 1e-3
    worst, _ = check_tight(Z, Phi, np.eye(4), half, 0)
    assert worst <= Zs.info["ratio_bound"] * (1 + 1e-9)  # the bound it reports holds
    check_invariance(Z, Phi, np.eye(4), half, 1)
    # the tube's tightening: X̄ = X ⊖ Z, Ū = U ⊖ K Z from the exact support function
    X = Polytope.from_box(-np.array([1.0, 2, 1, 2]), np.array([1.0, 2, 1, 2]))
    U = Polytope.from_box([-2.0], [2.0])
    Xb, Ub = tighten(X, Z), tighten(U, LinearSum([(K, Z)]))
    assert np.allclose(X.b - Xb.b, zono_support(Z.c, Z.G, X.A))
    assert np.allclose(U.b - Ub.b, zono_support(K @ Z.c, K @ Z.G, U.A))
    assert np.all(Xb.b > 0) and np.all(Ub.b > 0)


def test_tube_coupled_6_states_zonotope_within_5_percent_everywhere():
    """Three masses in a chain (every state coupled), K = dlqr(I, 0.1 I): spectral radius
    about 0.97, lightly damped."""
    A, B = three_masses()
    K, _ = dlqr(A, B, np.eye(6), 0.1 * np.eye(2))
    Phi = A + B @ K
    assert np.all(np.abs(Phi) > 1e-6)  # not decoupled into blocks
    assert np.max(np.abs(np.linalg.eigvals(Phi))) > 0.9
    half = np.array([0.01, 0.02, 0.01, 0.02, 0.01, 0.02])
    W = Polytope.from_box(-half, half)
    Zs = mrpi(Phi, W, 1.0, form="zonotope", rel_eps=0.02)
    assert Zs.certificate.passed and Zs.info["ratio_bound"] <= 1.02
    worst, med = check_tight(Zs.set, Phi, np.eye(6), half, 2)
    assert worst <= 1.02 + 1e-9 and med >= 1.0
    check_invariance(Zs.set, Phi, np.eye(6), half, 3)


def test_flat_disturbance_through_B_and_offset_centre():
    """W = B·[-0.5, 0.5] + w0 (flat, off-centre): k = 4 generator blocks span R^4; centre
    (I - Φ)^{-1} B w0."""
    A, B = two_masses()
    K, _ = dlqr(A, B, np.eye(4), 0.01 * np.eye(1))
    Phi = A + B @ K
    W = LinearSum([(B, Zonotope([0.1], [[0.5]]))])
    Zs = mrpi_zonotope(Phi, W, 1e-4)
    assert Zs.certificate.passed and Zs.info["blocks"] == 4
    c_true = np.linalg.solve(np.eye(4) - Phi, B[:, 0] * 0.1)
    assert np.allclose(Zs.set.c, c_true)
    centred = Zonotope(np.zeros(4), Zs.set.G)
    check_tight(centred, Phi, B, np.array([0.5]), 4)
    # invariance with the offset: shift the box term by B w0 and compare to the centre
    n = 4
    D = random_dirs(n, 5000, 5)
    lhs = zono_support(Zs.set.c, Zs.set.G, D @ Phi) + D @ (B[:, 0] * 0.1) + np.abs(D @ B) @ [0.5]
    assert np.all(lhs <= zono_support(Zs.set.c, Zs.set.G, D) + 1e-12)


def test_independent_checks_reject_an_unscaled_sum():
    """The checks above have teeth: ``F_s`` itself (weights 1) is not RPI, and its
    generator map (``Φ^s W`` sent back to block 0) has a row sum above 1."""
    A, B = two_masses()
    K, _ = dlqr(A, B, np.eye(4), 0.01 * np.eye(1))
    Phi, half = A + B @ K, np.full(4, 0.01)
    Zs = mrpi(Phi, Polytope.from_box(-half, half), 1e-3, form="zonotope")
    lam_free = Zonotope(Zs.set.c, Zs.set.G / Zs.info["ratio_bound"])  # ⊆ F_s up to weights
    with pytest.raises(AssertionError):
        check_invariance(lam_free, Phi, np.eye(4), half, 1)


def test_containment_margin_by_hand():
    G = np.eye(2)
    assert zonotope_containment_margin(np.zeros(2), 0.5 * G, np.zeros(2), G, 0.5 * G) == (
        pytest.approx(0.5))
    # <2 I> is not inside <I>: any map has row sums 2
    assert zonotope_containment_margin(np.zeros(2), 2 * G, np.zeros(2), G, 2 * G) < 0
    # a wrong map (residual) is charged: H = I, Γ = 0 -> residual 2 / σ = 2
    assert zonotope_containment_margin(np.zeros(2), G, np.zeros(2), G, np.zeros((2, 2))) < 0
    # centre offset of 0.3 against σ = 1 with Γ = 0.5 I: margin 0.2
    m = zonotope_containment_margin(np.array([0.3, 0]), 0.5 * G, np.zeros(2), G, 0.5 * G)
    assert m == pytest.approx(0.2)


def test_2d_zonotope_form_against_exact_polytope():
    """2-D: the polytope form is Raković's exact vertex set; both contain F_∞ and the zonotope
    lies within its ratio bound of it."""
    Phi = np.array([[0.9, 0.3], [-0.2, 0.7]])
    W = Polytope.from_box([-1.0, -0.5], [1.0, 0.5])
    Zp = mrpi(Phi, W, 1e-5)
    Zz = mrpi(Phi, W, 1e-5, form="zonotope")
    D = random_dirs(2, 500, 6)
    hp = (D @ Zp.set.vertices.T).max(axis=1)
    hz = Zz.set.support(D)
    assert np.all(np.abs(hz - hp) <= 2e-5)  # both within eps = 1e-5 of F_∞
    assert Zz.set.contains_points(Zp.set.vertices * (1 - 1e-4)).all()


def test_zonotope_form_errors():
    half = np.ones(4)
    W = Polytope.from_box(-half, half)
    with pytest.raises(NoInvariantSetError, match="spectral radius 1.0200"):
        mrpi(coupled(4, 2, 1.02), W, form="zonotope")
    tri = Polytope(np.array([[1.0, 0], [0, 1.0], [-1.0, -1.0]]), np.ones(3))
    with pytest.raises(ValueError, match="zonotope"):
        mrpi(0.5 * np.eye(2), tri, form="zonotope")
    # W on the x-block only: the z-block is never excited
    Wflat = Zonotope(np.zeros(4), np.array([[0.1, 0], [0, 0.1], [0, 0], [0, 0]]))
    with pytest.raises(NoInvariantSetError, match="does not excite"):
        mrpi(0.5 * np.eye(4), Wflat, form="zonotope")
    with pytest.raises(ValueError, match="form must be"):
        mrpi(0.5 * np.eye(4), W, form="ellipsoid")
    with pytest.raises(ValueError, match="rel_eps needs"):
        mrpi(0.5 * np.eye(4), W, rel_eps=0.1)
    with pytest.raises(NoInvariantSetError, match="not reached within s = 5"):
        mrpi(coupled(4, 2, 0.95), W, 1e-6, form="zonotope", s_max=5)


def test_zonotope_membership_lp_many_generators():
    rng = np.random.default_rng(0)
    Z = Zonotope(np.array([1.0, -1, 0.5]), rng.standard_normal((3, 40)))
    d = random_dirs(3, 5, 1)
    V = Z.c + np.sign(d @ Z.G) @ Z.G.T  # vertices: gauge exactly 1
    assert Z.contains_points(V).all()
    assert not Z.contains_points(Z.c + 1.01 * (V - Z.c)).any()
    assert Z.gauge(Z.c) == pytest.approx(0.0, abs=1e-12)
