"""Template directions adapted to the maps of a recursion.

A template fixed point ``c_i = max_m h_{P(c)}(M_m' f_i) + r_{m,i}`` is exact along a
direction ``f_i`` when ``M_m' f_i`` is itself (a multiple of) a template direction:
then ``h_{P(c)}(M_m' f_i) = ||M_m' f_i|| c_j`` needs no approximation. Closing a base
template under the adjoint maps, ``f -> M_m' f / ||M_m' f||``, therefore makes the
fixed point exact up to the chain tails, whose weight ``||M_{m_k}' ... M_{m_1}' f||``
(how much the tail can still contribute, relative to the set's size) decays for
contractive maps. For one map ``Φ`` (an mRPI set) the chains are ``f, Φ'f, Φ'^2 f, ...``.

Base directions: ``±e_i``, the caller's directions (facets of X, rows of K, ...) and the
axes of a Lyapunov ellipsoid of the maps (:func:`lyapunov_metric`), which follow the
shape of the set where the coordinate axes do not; chain weights are measured in the
dual norm of that ellipsoid, in which the maps contract.
"""

from __future__ import annotations

import heapq

import numpy as np


def unit_rows(F: np.ndarray) -> np.ndarray:
    """Rows of ``F`` scaled to unit Euclidean length (zero rows dropped)."""
    F = np.atleast_2d(np.asarray(F, dtype=float))
    nr = np.linalg.norm(F, axis=1)
    return F[nr > 0] / nr[nr > 0, None]


def _contraction(P: np.ndarray, maps: list[np.ndarray]) -> float:
    """``max_m ||M_m||_P`` (induced by ``||x||_P = sqrt(x'Px)``)."""
    Lc = np.linalg.cholesky(P)  # P = Lc Lc'
    Li = np.linalg.inv(Lc)
    return max(float(np.linalg.norm(Lc.T @ M @ Li.T, 2)) for M in maps)


def lyapunov_metric(maps: list[np.ndarray]) -> np.ndarray:
    """A quadratic norm ``x'Px`` in which the maps contract as much as we can cheaply find:
    among the Lyapunov solutions ``M_m' P_m M_m - P_m = -I`` of the stable maps and their
    normalized sum, the one with the least ``max_m ||M_m||_P``; the identity when no map is
    stable. (Only a heuristic for the template's weights and axes; nothing relies on it.)"""
    from scipy.linalg import solve_discrete_lyapunov

    n = maps[0].shape[0]
    cands = [np.eye(n)]
    for M in maps:
        if np.max(np.abs(np.linalg.eigvals(M))) < 1.0 - 1e-9:
            Pm = solve_discrete_lyapunov(M.T, np.eye(n))
            cands.append((Pm + Pm.T) / (2 * np.trace(Pm)))
    if len(cands) > 2:
        cands.append(sum(cands[1:]) / (len(cands) - 1))
    best, val = cands[0], np.inf
    for P in cands:
        try:
            v = _contraction(P, maps)
        except np.linalg.LinAlgError:
            continue
        if v < val:
            best, val = P, v
    return best


def lyapunov_axes(maps: list[np.ndarray], P: np.ndarray | None = None) -> np.ndarray:
    """``±`` eigenvectors of the metric ``P`` (default :func:`lyapunov_metric`): the axes of
    an ellipsoid the maps contract, which follow the set's shape where ``±e_i`` do not."""
    P = lyapunov_metric(maps) if P is None else P
    _, V = np.linalg.eigh(P)
    return np.vstack([V.T, -V.T])


def adapted_directions(
    maps: list[np.ndarray],
    base: np.ndarray,
    *,
    weight_tol: float = 1e-3,
    cos_tol: float = 1e-10,
    cap: int = 400,
    metric: np.ndarray | None = None,
) -> np.ndarray:
    """Close a base template under the adjoint maps ``f -> M_m' f / ||M_m' f||``.

    Parameters
    ----------
    maps : list of (n, n) arrays
        The maps ``M_m`` of the recursion ``x+ = M_m x + r``.
    base : (k, n) array
        Base directions (kept first, in order, normalized, duplicates removed).
    weight_tol : float
        A child is added only while its weight, the product of the norms
        ``||M_m' f||`` along its chain (base weight 1), is at least this.
    cos_tol : float
        A child within ``1 - cos`` of ``cos_tol`` of an existing direction is not added
        (the default only merges directions that coincide to round-off, which keeps the
        chains exact).
    cap : int
        At most this many directions in all (the heaviest chains are expanded first).
    metric : (n, n) positive definite ``P``, optional
        Weights are measured in the dual norm ``sqrt(g' P^{-1} g)`` (relative to the chain's
        base): with ``P`` a norm the maps contract (:func:`lyapunov_metric`), the weights
        decay along every chain even for non-normal maps whose Euclidean norm exceeds 1.

    Returns
    -------
    (K, n) array of unit rows, ``K <= max(cap, k)``; the first rows are the base.
    """
    maps = [np.atleast_2d(np.asarray(M, dtype=float)) for M in maps]
    n = maps[0].shape[0]
    Pinv = np.linalg.inv(metric) if metric is not None else np.eye(n)

    def dnorm(v: np.ndarray) -> float:
        return float(np.sqrt(max(v @ Pinv @ v, 0.0)))

    B = unit_rows(base)
    out: list[np.ndarray] = []

    def is_new(u: np.ndarray) -> bool:
        if not out:
            return True
        return bool(np.max(np.asarray(out) @ u) < 1.0 - cos_tol)

    heap: list[tuple[float, int, np.ndarray]] = []
    tick = 0
    for f in B:
        if is_new(f):
            out.append(f)
            heapq.heappush(heap, (-1.0, tick, f))
            tick += 1
    while heap and len(out) < cap:
        negw, _, f = heapq.heappop(heap)
        for M in maps:
            g = M.T @ f
            ng = float(np.linalg.norm(g))
            if ng == 0.0:
                continue
            w = -negw * dnorm(g) / dnorm(f)
            if w < weight_tol:
                continue
            u = g / ng
            if is_new(u):
                out.append(u)
                heapq.heappush(heap, (-w, tick, u))
                tick += 1
                if len(out) >= cap:
                    break
    return np.asarray(out)
