"""Properties of the pieces behind the template engine above three states (hypothesis):
duality bounds are upper bounds, the adapted template closes chains, and the policy
iteration returns invariant template sets. Exact supports come from LPs solved here."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

from lossympc.sets.directions import adapted_directions
from lossympc.sets.policy import policy_fixed_point, proven_bounds

SETTINGS = settings(max_examples=15, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])


def lp_support(A, b, D):
    D = np.atleast_2d(D)
    k, n = D.shape
    res = linprog(-D.ravel(), A_ub=sp.kron(sp.identity(k), sp.csr_matrix(A), format="csr"),
                  b_ub=np.tile(b, k), bounds=(None, None), method="highs")
    assert res.status == 0
    return (res.x.reshape(k, n) * D).sum(axis=1)


def random_template(rng, n, k):
    F = rng.standard_normal((k, n))
    F = np.vstack([np.eye(n), -np.eye(n), F / np.linalg.norm(F, axis=1, keepdims=True)])
    return F, rng.uniform(0.5, 2.0, len(F))


@SETTINGS
@given(seed=st.integers(0, 10**6), n=st.integers(4, 6), local=st.sampled_from([2, 5, None]))
def test_duality_bounds_are_upper_bounds(seed, n, local):
    rng = np.random.default_rng(seed)
    F, c = random_template(rng, n, 30)
    G = rng.standard_normal((12, n))
    G = np.vstack([G, 2.5 * F[7], -0.3 * F[3]])  # include exact multiples of rows
    ub = proven_bounds(F, c, G, local)
    exact = lp_support(F, c, G)
    assert np.all(ub >= exact - 1e-9 * np.max(np.abs(exact)))
    # a query along a template row takes the exact multiplier: no worse than 2.5 c_7
    assert ub[-2] <= 2.5 * c[7] * (1 + 1e-12)


@SETTINGS
@given(seed=st.integers(0, 10**6), n=st.integers(4, 6))
def test_adapted_template_closes_chains_of_a_nilpotent_map(seed, n):
    """With no weight cut-off the closure of a nilpotent map is finite and contains every
    normalized ``M'^j f`` of every base direction (until it vanishes)."""
    rng = np.random.default_rng(seed)
    M = np.triu(rng.standard_normal((n, n)), 1)  # strictly upper triangular: M^n = 0
    base = np.vstack([np.eye(n), -np.eye(n)])
    F = adapted_directions([M], base, weight_tol=0.0, cap=10_000)
    assert np.allclose(np.linalg.norm(F, axis=1), 1.0)
    assert np.allclose(F[: 2 * n], base)
    for f in base:
        g = f
        for _ in range(n):
            g = M.T @ g
            if np.linalg.norm(g) < 1e-12 * np.linalg.norm(M) ** n:
                break
            u = g / np.linalg.norm(g)
            assert np.max(F @ u) >= 1 - 1e-9


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10**6), n=st.integers(4, 5), m=st.integers(1, 3))
def test_policy_iteration_returns_an_invariant_template_set(seed, n, m):
    rng = np.random.default_rng(seed)
    maps = []
    for _ in range(m):
        Mx = rng.standard_normal((n, n))
        maps.append(0.7 * Mx / np.linalg.norm(Mx, 2))  # common contraction: a set exists
    base = np.vstack([np.eye(n), -np.eye(n)])
    F = adapted_directions(maps, base, weight_tol=1e-3, cap=80)
    offs = np.vstack([rng.uniform(0.1, 1.0) * np.abs(F) @ rng.uniform(0.1, 1.0, n)
                      for _ in maps])
    res = policy_fixed_point(F, maps, offs, offs.max(axis=0))
    assert res.converged
    c = res.c * (1 + 1e-7)
    for M, r in zip(maps, offs, strict=True):
        lhs = lp_support(F, c, F @ M) + r
        assert np.all(lhs <= c + 1e-8 * np.max(c))
