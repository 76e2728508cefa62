"""The set engine on coupled, non-normal systems of 4 to 8 states (issue 8, item 1).

Every check here is independent of the engine: support functions of boxes and of the
truncated sums ``⊕ Φ^i W`` are evaluated by hand (``Σ_i ||Φ^i' d ∘ w||_1``), invariance
of the returned H-polytopes is re-proved by LPs written here (``scipy.optimize.linprog`` on
the H-representation, never the engine's ``lp.py``), and by simulation from extreme points.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg as sla
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.signal import place_poles

from lossympc.control.design import dropout_sets
from lossympc.errors import LossyMPCError
from lossympc.models.lti import dlqr
from lossympc.sets import (
    NoInvariantSetError,
    Polytope,
    Zonotope,
    erpi,
    grpi,
    max_positively_invariant,
    mrpi,
)
from lossympc.sets.lp import LPError
from lossympc.sets.polytope import EmptySetError, UnboundedSetError
from lossympc.sets.support import LinearSum

mpow = np.linalg.matrix_power


# --------------------------------------------------------------- independent tools
def lp_support(A: np.ndarray, b: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``max d'x`` s.t. ``A x <= b`` for every row of ``D``: one block LP, HiGHS directly."""
    D = np.atleast_2d(D)
    k, n = D.shape
    Ablk = sp.kron(sp.identity(k), sp.csr_matrix(A), format="csr")
    res = linprog(-D.ravel(), A_ub=Ablk, b_ub=np.tile(b, k), bounds=(None, None),
                  method="highs")
    assert res.status == 0, res.message
    return (res.x.reshape(k, n) * D).sum(axis=1)


def vertex_support_fn(P: Polytope):
    """Support function of ``{x : A x <= b}`` from its vertices, enumerated here by Qhull
    (origin interior), cross-checked against HiGHS on 40 random directions."""
    from scipy.spatial import HalfspaceIntersection

    V = HalfspaceIntersection(np.hstack([P.A, -P.b[:, None]]), np.zeros(P.dim)).intersections
    assert np.max(V @ P.A.T - P.b) <= 1e-9 * np.max(P.b)
    D = random_dirs(P.dim, 40, 99)
    assert np.allclose((D @ V.T).max(axis=1), lp_support(P.A, P.b, D), rtol=1e-8,
                       atol=1e-12 * np.max(P.b))
    return lambda G: (np.atleast_2d(G) @ V.T).max(axis=1)


def lp_maximizers(A: np.ndarray, b: np.ndarray, D: np.ndarray) -> np.ndarray:
    D = np.atleast_2d(D)
    k, n = D.shape
    Ablk = sp.kron(sp.identity(k), sp.csr_matrix(A), format="csr")
    res = linprog(-D.ravel(), A_ub=Ablk, b_ub=np.tile(b, k), bounds=(None, None),
                  method="highs")
    assert res.status == 0, res.message
    return res.x.reshape(k, n)


def box_support(half: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Support of ``{|w_i| <= half_i}`` in the rows of ``D``."""
    return np.abs(np.atleast_2d(D)) @ np.asarray(half, dtype=float)


def sum_support(Phi: np.ndarray, G: np.ndarray, half: np.ndarray, D: np.ndarray, s: int):
    """``h`` of ``⊕_{i<s} Φ^i G box(half)`` in the rows of D (by hand)."""
    h = np.zeros(len(D))
    P = np.eye(Phi.shape[0])
    for _ in range(s):
        h += box_support(half, D @ P @ G)
        P = Phi @ P
    return h


def tail_bound(Phi: np.ndarray, G: np.ndarray, half: np.ndarray, s: int) -> float:
    """Upper bound on ``max_{|d|=1} h_{Φ^s F_∞}(d)``: ``Σ_{j>=s} ||Φ^j G||_2 |half|_2``,
    the series summed with ``||Φ^{p}||_2 < 1`` (p found here)."""
    p, Pp = 1, Phi.copy()
    while np.linalg.norm(Pp, 2) >= 1:
        Pp, p = Pp @ Phi, p + 1
    theta = np.linalg.norm(Pp, 2)
    head = sum(np.linalg.norm(mpow(Phi, s + r) @ G, 2) for r in range(p))
    return float(head / (1 - theta) * np.linalg.norm(half))


def unit(D: np.ndarray) -> np.ndarray:
    return D / np.linalg.norm(D, axis=1, keepdims=True)


def random_dirs(n: int, k: int, seed: int) -> np.ndarray:
    return unit(np.random.default_rng(seed).standard_normal((k, n)))


def check_mrpi_vertices(Z: Polytope, Phi: np.ndarray, G: np.ndarray, half: np.ndarray,
                        seed: int) -> None:
    """Simulation from extreme points: ``Φ v + G w`` stays in Z for maximizers ``v`` of Z in
    random directions and every vertex ``w`` of the disturbance box (a necessary condition
    checked outside the engine; 1e-7 relative slack for LP round-off)."""
    n = Phi.shape[0]
    V = lp_maximizers(Z.A, Z.b, random_dirs(n, 60, seed))
    m = len(half)
    corners = np.array(np.meshgrid(*[[-h, h] for h in half], indexing="ij")).reshape(m, -1).T
    nxt = (V @ Phi.T)[:, None, :] + (corners @ G.T)[None, :, :]
    viol = np.max(nxt.reshape(-1, n) @ Z.A.T - Z.b, axis=1)
    assert np.max(viol) <= 1e-7 * np.max(np.abs(Z.b))


# ------------------------------------------------------------------------ systems
def two_masses(dt: float = 0.1):
    """Two unit masses joined by a spring (k = 1) and a light damper (c = 0.05); force on
    mass 1; ZOH at dt. States (x1, v1, x2, v2)."""
    k, c = 1.0, 0.05
    Ac = np.array([[0, 1, 0, 0], [-k, -c, k, c], [0, 0, 0, 1], [k, c, -k, -c]], dtype=float)
    Bc = np.array([[0.0], [1.0], [0.0], [0.0]])
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 5))]]) * dt)
    return E[:4, :4], E[:4, 4:]


def cart_pole(dt: float = 0.05):
    """Linearized cart-pole about upright (M = 1, m = 0.1, l = 0.5), outputs x and θ."""
    M, m, l, g = 1.0, 0.1, 0.5, 9.81
    Ac = np.array([[0, 1, 0, 0], [0, 0, -m * g / M, 0], [0, 0, 0, 1],
                   [0, 0, (M + m) * g / (M * l), 0]])
    Bc = np.array([[0.0], [1 / M], [0.0], [-1 / (M * l)]])
    E = sla.expm(np.block([[Ac, Bc], [np.zeros((1, 5))]]) * dt)
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    return E[:4, :4], E[:4, 4:], C


def coupled(n: int, seed: int, rho: float = 0.95) -> np.ndarray:
    """A dense random (so coupled, non-normal) matrix scaled to spectral radius rho."""
    M = np.random.default_rng(seed).standard_normal((n, n))
    return rho * M / np.max(np.abs(np.linalg.eigvals(M)))


# ------------------------------------------------------------------------- mRPI
def _mrpi_checks(Phi, G, half, eps, extra, seed):
    n = Phi.shape[0]
    W = LinearSum([(G, Zonotope.from_box(-half, half))]) if G.shape[1] < n else (
        Polytope.from_box(-half, half))
    Z = mrpi(Phi, W, eps, extra_directions=extra)
    assert Z.certificate.passed
    check_mrpi_vertices(Z.set, Phi, G, half, seed)
    s = 400
    # sound: Z contains the truncated sum (unseen random directions)
    D = random_dirs(n, 200, seed)
    hZ = lp_support(Z.set.A, Z.set.b, D)
    assert np.all(hZ >= sum_support(Phi, G, half, D, s) * (1 - 1e-9))
    # tight: within 5 % of an upper bound of F_∞ in the directions asked for (the facets of
    # X and rows of K a tube design tightens with); unseen directions are looser (a
    # polytope of a few hundred facets cannot follow F_∞ to 5 % everywhere in 4-8 states)
    Dx = unit(extra)
    upper = sum_support(Phi, G, half, Dx, s) + tail_bound(Phi, G, half, s)
    hZx = lp_support(Z.set.A, Z.set.b, Dx)
    assert np.all(hZx <= 1.05 * upper), np.max(hZx / upper)
    return Z, hZ / sum_support(Phi, G, half, D, s)


def test_two_masses_tube_mrpi_coupled_4_states():
    A, B = two_masses()
    K, _ = dlqr(A, B, np.eye(4), 0.01 * np.eye(1))
    Phi = A + B @ K
    assert 0.94 < np.max(np.abs(np.linalg.eigvals(Phi))) < 0.97  # lightly damped loop
    half = np.full(4, 0.01)
    X = np.vstack([np.eye(4), -np.eye(4)])
    Z, _ = _mrpi_checks(Phi, np.eye(4), half, 1e-4, np.vstack([X, K]), 0)
    assert "switching" not in str(Z.info)


def test_two_masses_flat_disturbance_through_B():
    A, B = two_masses()
    K, _ = dlqr(A, B, np.eye(4), 0.01 * np.eye(1))
    _mrpi_checks(A + B @ K, B, np.array([0.5]), 1e-4, np.vstack([np.eye(4), K]), 1)


def test_coupled_6_state_mrpi_not_block_decomposable():
    Phi = coupled(6, 11, 0.9)
    assert np.all(np.abs(Phi) > 0)  # dense: no block structure to exploit
    X = np.vstack([np.eye(6), -np.eye(6), random_dirs(6, 2, 5)])  # box and two odd facets
    Z, _ = _mrpi_checks(Phi, np.eye(6), np.ones(6), 5e-2, X, 2)
    assert Z.info["method"].startswith("adapted template")


def test_coupled_8_state_mrpi_certified():
    M = np.random.default_rng(8).standard_normal((8, 8))
    Phi = 0.8 * M / np.linalg.norm(M, 2)  # ||Φ||_2 = 0.8
    Z = mrpi(Phi, Polytope.from_box(-np.ones(8), np.ones(8)), 1e-3)
    assert Z.certificate.passed
    check_mrpi_vertices(Z.set, Phi, np.eye(8), np.ones(8), 3)
    D = random_dirs(8, 100, 6)
    assert np.all(lp_support(Z.set.A, Z.set.b, D)
                  >= sum_support(Phi, np.eye(8), np.ones(8), D, 200) * (1 - 1e-9))
    assert Z.info["eps_achieved"] <= 1e-3


def test_zero_disturbance_block_gives_the_origin():
    P1 = np.array([[0.9, 0.2], [-0.1, 0.8]])
    P2 = np.array([[0.5, 0.3], [0.0, 0.7]])
    Phi = sla.block_diag(P1, P2)
    W = Zonotope(np.zeros(4), np.array([[0.1, 0.0], [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]]))
    Z = mrpi(Phi, W, 1e-4)
    assert Z.certificate.passed
    h = lp_support(Z.set.A, Z.set.b, np.vstack([np.eye(4), -np.eye(4)]))
    assert np.allclose(h[[2, 3, 6, 7]], 0.0, atol=1e-12)  # z-block: {0}
    assert np.all(h[[0, 1, 4, 5]] >= 0.1 - 1e-12)  # x-block: at least W


def test_single_unstable_map_message_names_closed_loop_not_switching():
    Phi = coupled(4, 2, 1.02)
    with pytest.raises(NoInvariantSetError) as exc:
        mrpi(Phi, Polytope.from_box(-np.ones(4), np.ones(4)))
    msg = str(exc.value)
    assert "1.0200" in msg and "spectral radius" in msg
    assert "switch" not in msg
    # one-map ERPI (no dropouts allowed, dwell 1): a closed loop, not a switched system
    with pytest.raises(NoInvariantSetError) as exc2:
        erpi(Phi, Phi, Polytope.from_box(-np.ones(4), np.ones(4)), 1, 0)
    assert "switch" not in str(exc2.value) and "closed loop" in str(exc2.value)


def test_single_stable_non_normal_map_does_not_blow_up():
    """Spectral radius 0.97 with a large transient (||Φ^k|| peaks above 10): a set exists
    and is found, certified, in 5 states."""
    rng = np.random.default_rng(21)
    T = np.triu(rng.standard_normal((5, 5)), 1) + np.diag([0.97, -0.9, 0.8, 0.5, 0.2])
    S = rng.standard_normal((5, 5))
    Phi = S @ T @ np.linalg.inv(S)
    assert max(np.linalg.norm(mpow(Phi, k), 2) for k in range(1, 30)) > 10
    Z = mrpi(Phi, Polytope.from_box(-np.ones(5), np.ones(5)), 1e-2)
    assert Z.certificate.passed
    check_mrpi_vertices(Z.set, Phi, np.eye(5), np.ones(5), 4)


# --------------------------------------------------- dropout sets, cart-pole 4 x 2
@pytest.fixture(scope="module")
def cart_pole_sets():
    A, B, C = cart_pole()
    K, _ = dlqr(A, B, np.diag([10.0, 1, 10, 1]), 1e-3 * np.eye(1))
    L = -place_poles(A.T, C.T, [0.6, 0.62, 0.64, 0.65]).gain_matrix.T  # A + L C
    w, v = np.full(4, 1e-3), np.full(2, 1e-3)
    W, V = Polytope.from_box(-w, w), Polytope.from_box(-v, v)
    sets = dropout_sets(A, B, C, K, L, W, V, (1, 2), (1, 2))
    return A, B, C, K, L, w, v, sets


def _sum_terms_support(terms, D):
    """``h`` of ``⊕ M_j box(half_j)``, terms ``(M_j, half_j)``, by hand."""
    return sum(box_support(hf, D @ M) for M, hf in terms)


def test_cart_pole_dropout_sets_invariant_under_every_phase_map(cart_pole_sets):
    """(τ, T) = (1, 2) on both links. O: every phase map ``A^b A1^a`` (a = 1, b <= 2) with its
    disturbance sum maps O into O; E: contains O and every error reached inside a phase;
    S: every ERPI map ``A^b Φ`` with ``D = -L C E ⊕ -L V`` maps S into S. Supports of the
    H-polytopes from their vertices enumerated here (cross-checked with linprog), of the
    boxes by hand."""
    A, B, C, K, L, w, v, sets = cart_pole_sets
    O, E, S = sets["O"].set, sets["E"].set, sets["S"].set
    A1, Phi, I4 = A + L @ C, A + B @ K, np.eye(4)
    W1 = [(I4, w), (L, v)]  # W1 = W ⊕ L V
    T = 2
    maps = [mpow(A, b) @ A1 for b in range(T + 1)]
    # disturbance of the phase (1 reception, b dropouts): A^b W1 ⊕ ⊕_{j<b} A^j W
    terms = [[(mpow(A, b) @ M, h) for M, h in W1] + [(mpow(A, j), w) for j in range(b)]
             for b in range(T + 1)]
    kO, kE, kS = len(O.b), len(E.b), len(S.b)
    sO, sE, sS = vertex_support_fn(O), vertex_support_fn(E), vertex_support_fn(S)
    hO = sO(np.vstack([O.A @ M for M in maps] + [E.A @ M for M in maps]
                            + [E.A]))
    for b in range(T + 1):
        lhs = hO[b * kO:(b + 1) * kO] + _sum_terms_support(terms[b], O.A)
        assert np.all(lhs <= O.b + 1e-9 * np.max(O.b)), b
        off = (T + 1) * kO + b * kE  # E holds the error after the reception and b drops
        lhs = hO[off:off + kE] + _sum_terms_support(terms[b], E.A)
        assert np.all(lhs <= E.b + 1e-9 * np.max(E.b)), b
    assert np.all(hO[-kE:] <= E.b + 1e-12)  # O ⊆ E
    # S: Φ then b dropouts; D enters through Φ^0 and A^j, j < b: D = -L C E ⊕ -L V
    hS = sS(np.vstack([S.A @ mpow(A, b) @ Phi for b in range(T + 1)]))
    hD_E = sE(np.vstack([S.A @ mpow(A, j) @ (-L @ C) for j in range(T + 1)]))
    for b in range(T + 1):
        lhs = hS[b * kS:(b + 1) * kS].copy()
        for j in [b] + list(range(b)):  # A^b Φ^0 D and A^j D
            lhs += hD_E[j * kS:(j + 1) * kS] + box_support(v, S.A @ mpow(A, j) @ (-L))
        assert np.all(lhs <= S.b + 1e-9 * np.max(S.b)), b


def test_cart_pole_dropout_sets_by_simulation(cart_pole_sets):
    """Error dynamics under random admissible sensor sequences (runs of drops <= 2) and
    vertex disturbances: phase-start errors stay in O and every error stays in E."""
    A, B, C, K, L, w, v, sets = cart_pole_sets
    O, E = sets["O"].set, sets["E"].set
    rng = np.random.default_rng(0)
    A1 = A + L @ C
    n_traj, n_steps = 200, 120
    e = np.zeros((n_traj, 4))
    drops = np.zeros(n_traj, dtype=int)
    tolO, tolE = 1e-9 * np.max(O.b), 1e-9 * np.max(E.b)
    for _ in range(n_steps):
        wk = rng.choice([-1.0, 1.0], size=(n_traj, 4)) * w
        vk = rng.choice([-1.0, 1.0], size=(n_traj, 2)) * v
        lose = (rng.random(n_traj) < 0.5) & (drops < 2)
        # with tau = 1 every reception may start a phase: the error then lies in O
        if np.any(~lose):
            assert np.max(e[~lose] @ O.A.T - O.b) <= tolO
        e = np.where(lose[:, None], e @ A.T + wk, e @ A1.T + wk + vk @ L.T)
        drops = np.where(lose, drops + 1, 0)
        assert np.max(e @ E.A.T - E.b) <= tolE


def test_cart_pole_terminal_set(cart_pole_sets):
    A, B, C, K, *_ = cart_pole_sets
    X = Polytope.from_box(-np.array([1.0, 2, 0.3, 2]), np.array([1.0, 2, 0.3, 2]))
    U = Polytope.from_box([-10.0], [10.0])
    Xf = max_positively_invariant(A + B @ K, X & Polytope(U.A @ K, U.b))
    assert Xf.certificate.passed
    P = Xf.set
    assert np.all(lp_support(P.A, P.b, P.A @ (A + B @ K)) <= P.b + 1e-9)


def test_unstable_plant_with_long_dropouts_gets_the_lower_bound():
    A, B, C = cart_pole()
    L = -place_poles(A.T, C.T, [0.6, 0.62, 0.64, 0.65]).gain_matrix.T
    A1 = A + L @ C
    T = 8
    rho = {b: np.max(np.abs(np.linalg.eigvals(mpow(A, b) @ A1))) for b in range(T + 1)}
    b_bad = min(b for b in rho if rho[b] >= 1)
    W = Polytope.from_box(-np.full(4, 1e-3), np.full(4, 1e-3))
    with pytest.raises(NoInvariantSetError) as exc:
        grpi(A1, A, W, W, 1, T)
    msg = str(exc.value)
    assert f"A^{b_bad} (A+LC)^1" in msg and f"{rho[b_bad]:.4f}" in msg
    assert "joint spectral radius" in msg


def test_set_errors_are_lossympc_errors():
    for cls in (NoInvariantSetError, LPError, EmptySetError, UnboundedSetError):
        assert issubclass(cls, LossyMPCError)
    assert issubclass(NoInvariantSetError, ValueError)
