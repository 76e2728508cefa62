"""The 2-D fast path (sets/planar.py) against the general LP path, with independent checks.

The LP path is forced by replacing ``invariant._planar`` with a module whose fast paths
decline (return None), so both results come from the same public call.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

from lossympc.sets import Polytope, invariant, max_positively_invariant, mrpi
from lossympc.sets.planar import CERT_METHOD, minkowski_sum_vertices, polygon
from lossympc.sets.zonotope import Zonotope

_DECLINE = SimpleNamespace(mrpi_planar=lambda *a: None, mpi_planar=lambda *a: None)
SETTINGS = settings(max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])


def _lp_path(fn, *args, **kw):
    old = invariant._planar
    invariant._planar = lambda: _DECLINE
    try:
        return fn(*args, **kw)
    finally:
        invariant._planar = old


def _stable(seed: int, rho: float) -> np.ndarray:
    """A dense random 2x2 matrix scaled to spectral radius ``rho`` (either sign of det,
    complex or real eigenvalues, non-normal)."""
    M = np.random.default_rng(seed).standard_normal((2, 2))
    return rho * M / np.max(np.abs(np.linalg.eigvals(M)))


def _lp_support(A, b, D):
    """Support of {A x <= b} in the rows of D, by linprog written here (not the package's)."""
    out = []
    for d in D:
        r = linprog(-d, A_ub=A, b_ub=b, bounds=[(None, None)] * A.shape[1], method="highs")
        assert r.status == 0
        out.append(-r.fun)
    return np.array(out)


def _directions(k: int = 40, seed: int = 3) -> np.ndarray:
    D = np.random.default_rng(seed).standard_normal((k, 2))
    return D / np.linalg.norm(D, axis=1, keepdims=True)


@SETTINGS
@given(seed=st.integers(0, 10_000), rho=st.floats(0.2, 0.93),
       half=st.tuples(st.floats(0.05, 3.0), st.floats(0.05, 3.0)))
@example(seed=132, rho=0.6875, half=(1.0, 0.5))  # LP path off by 1.1e-8 relative (CI run)
def test_mrpi_fast_path_equals_lp_path(seed, rho, half):
    Phi = _stable(seed, rho)
    W = Polytope.from_box(-np.array(half), np.array(half))
    fast = mrpi(Phi, W, 1e-3)
    slow = _lp_path(mrpi, Phi, W, 1e-3)
    assert fast.info["fast_path"] == "planar" and "fast_path" not in slow.info
    assert fast.info["s"] == slow.info["s"]
    D = _directions()
    hf, hs = fast.set.support(D), _lp_support(slow.set.A, slow.set.b, D)
    # the LP path's own rows are LP solutions (tolerance ~1e-9 per solve, compounded over the
    # facets): 1e-6 relative; a wrong edge order or start vertex is off by O(1)
    assert np.max(np.abs(hf - hs)) <= 1e-6 * np.max(np.abs(hs))
    # the fast certificate, re-done here by LP: Φ Z ⊕ W ⊆ Z facet by facet
    Z = fast.set
    hW = np.abs(Z.A) @ np.array(half)
    margin = Z.b - _lp_support(Z.A, Z.b, Z.A @ Phi) - hW
    assert fast.certificate.method == CERT_METHOD and fast.certificate.passed
    assert np.min(margin) >= -1e-7 * np.max(Z.b)  # linprog (HiGHS) is accurate to ~1e-7
    assert abs(np.min(margin) - fast.certificate.margin) <= 1e-6 * np.max(Z.b)


def test_mrpi_fast_path_zonotope_and_polytope_w():
    """A non-box W (hexagon zonotope, and the same set as an H-polytope)."""
    Phi = _stable(11, 0.85)
    Wz = Zonotope(np.zeros(2), np.array([[1.0, 0.3, -0.2], [0.1, 0.8, 0.5]]))
    Wp = Wz.to_polytope()
    D = _directions()
    ref = _lp_path(mrpi, Phi, Wp, 1e-3).set
    for W in (Wz, Polytope(Wp.A, Wp.b)):  # a polytope given without its vertices
        Z = mrpi(Phi, W, 1e-3)
        assert Z.info.get("fast_path") == "planar"
        assert np.allclose(Z.set.support(D), _lp_support(ref.A, ref.b, D), rtol=1e-6)


def test_mrpi_simulation_stays_inside():
    """Independent: trajectories from the vertices of Z under random w in W stay in Z."""
    Phi = _stable(5, 0.9)
    W = Polytope.from_box([-1.0, -0.2], [1.0, 0.2])
    Z = mrpi(Phi, W, 1e-3).set
    rng = np.random.default_rng(0)
    X = Z.vertices.copy()
    for _ in range(200):
        X = X @ Phi.T + rng.uniform([-1, -0.2], [1, 0.2], size=X.shape)
        assert np.all(X @ Z.A.T <= Z.b + 1e-9 * np.max(Z.b))


def test_flat_w_declines_to_general_path():
    """W = B·[-1, 1] is a segment: the fast path declines, the lifted path answers."""
    Phi = _stable(2, 0.8)
    W = Zonotope(np.zeros(2), np.array([[0.0], [1.0]]))
    Z = mrpi(Phi, W, 1e-3)
    assert "fast_path" not in Z.info and Z.certificate.passed


@SETTINGS
@given(seed=st.integers(0, 10_000), rho=st.floats(0.3, 0.97),
       half=st.tuples(st.floats(0.1, 5.0), st.floats(0.1, 5.0)))
def test_mpi_fast_path_same_rows_as_lp_path(seed, rho, half):
    Phi = _stable(seed, rho)
    X = Polytope.from_box(-np.array(half), np.array(half))
    fast = max_positively_invariant(Phi, X)
    slow = _lp_path(max_positively_invariant, Phi, X)
    assert fast.info["fast_path"] == "planar"
    assert fast.info["determinedness_index"] == slow.info["determinedness_index"]
    assert fast.set.A.shape == slow.set.A.shape
    assert np.allclose(fast.set.A, slow.set.A, atol=1e-12)
    assert np.allclose(fast.set.b, slow.set.b, atol=1e-12)
    # certificate re-done by LP here: Φ O ⊆ O
    O = fast.set
    margin = O.b - _lp_support(O.A, O.b, O.A @ Phi)
    assert np.min(margin) >= -1e-7 * np.max(O.b)  # linprog (HiGHS) is accurate to ~1e-7
    assert abs(np.min(margin) - fast.certificate.margin) <= 1e-6 * np.max(O.b)


def test_thesis_ch2_terminal_set_unchanged():
    """X_f of the thesis example by both paths: same rows, same offsets."""
    from lossympc.scenarios import load_scenario

    sc = load_scenario("thesis-ch2")
    K = np.array([[-5.0384, -5.1376]])
    X = sc.X & Polytope(sc.U.A @ K, sc.U.b)
    fast = max_positively_invariant(sc.A + sc.B @ K, X)
    slow = _lp_path(max_positively_invariant, sc.A + sc.B @ K, X)
    assert fast.info["fast_path"] == "planar"
    np.testing.assert_allclose(fast.set.A, slow.set.A, atol=1e-12)
    np.testing.assert_allclose(fast.set.b, slow.set.b, atol=1e-12)


@SETTINGS
@given(seed=st.integers(0, 10_000), k=st.integers(1, 6))
def test_minkowski_sum_vertices_matches_brute_force(seed, k):
    rng = np.random.default_rng(seed)
    polys = []
    for i in range(k):
        P = rng.standard_normal((int(rng.integers(1, 7)), 2))
        if i % 3 == 2:
            P = np.outer(rng.standard_normal(3), rng.standard_normal(2))  # a segment
        poly = polygon(P)
        polys.append(P if poly is None else poly[2])
    pts = minkowski_sum_vertices(polys)
    brute = polys[0]
    for P in polys[1:]:
        brute = (brute[:, None, :] + P[None, :, :]).reshape(-1, 2)
    D = _directions(64, seed)
    np.testing.assert_allclose((D @ pts.T).max(axis=1), (D @ brute.T).max(axis=1),
                               atol=1e-9 * max(1.0, np.abs(brute).max()))
    if len(brute) >= 3 and polygon(brute) is not None:
        assert len(ConvexHull(pts).vertices) == len(ConvexHull(brute).vertices)


def test_polygon_flat_is_none():
    assert polygon(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])) is None


@pytest.mark.parametrize("rho", [0.5, 0.95])
def test_unstable_or_ill_posed_still_raise(rho):
    """The fast path does not bypass the caller's checks."""
    from lossympc.sets.template import NoInvariantSetError

    Phi = _stable(1, 1.0 / rho)
    with pytest.raises(NoInvariantSetError):
        mrpi(Phi, Polytope.from_box([-1, -1], [1, 1]))
