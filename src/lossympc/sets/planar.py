"""Exact planar (2-D) fast paths for the mRPI and the maximal positively invariant set.

In the plane every polytope of this engine is a polygon whose vertices are cheap and exact
(sorting edges by angle, one Qhull call), so the LP work of the general path can be replaced:

* **mRPI** (Raković et al. 2005): the truncated sum ``F_s = ⊕_{i<s} Φ^i W`` is built as a
  polygon by merging the edge vectors of the ``Φ^i W`` sorted by angle (the Minkowski sum
  of convex polygons), instead of a zonotope/polytope sum followed by an SVD-based hull;
  the full-dimensionality and interior-origin checks of W read W's vertices instead of a
  Chebyshev LP.
* **X_f** (Gilbert & Tan 1991): each redundancy test ``max_{x in O_k} H Φ^{k+1} x <= h``
  is a maximum over the vertices of ``O_k`` (one half-space intersection), and redundant
  rows are those that do not support an edge of the polygon.

Certificates are kept and are exact in the plane: the support of a polygon is the maximum
over its vertices, so ``Φ Z ⊕ W ⊆ Z`` (resp. ``Φ O ⊆ O``) is checked facet by facet on
the vertices of ``Φ Z`` and of W, with the same margin definition as the LP certificate
(``Certificate.method = "vertices (2-D, exact)"``).

Each function returns ``None`` where its preconditions fail (W flat or not containing the
origin in its interior, X without the origin in its interior, Qhull trouble); the caller
then takes the general LP path, so the results never depend on whether the fast path ran.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .polytope import Polytope
from .support import LinearSum
from .template import Certificate, NoInvariantSetError
from .zonotope import Zonotope

CERT_METHOD = "vertices (2-D, exact)"


# ------------------------------------------------------------------ polygons
def polygon(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(A, b, V)`` of the convex hull of 2-D points: unit outer normals ``A`` (k, 2),
    offsets ``b`` (k,), vertices ``V`` counter-clockwise; ``None`` when the hull is flat."""
    from scipy.spatial import ConvexHull, QhullError

    P = np.asarray(points, dtype=float)
    if P.ndim != 2 or P.shape[1] != 2 or len(P) < 3:
        return None
    centre = P.mean(axis=0)
    try:
        hull = ConvexHull(P - centre)  # centred: Qhull's offsets then carry no large shift
    except QhullError:
        return None
    scale = max(1.0, float(np.abs(P).max()))
    if hull.volume <= 1e-24 * scale * scale:
        return None
    A = hull.equations[:, :2]
    b = -hull.equations[:, 2] + A @ centre
    return A, b, P[hull.vertices]


def minkowski_sum_vertices(polygons: list[np.ndarray]) -> np.ndarray:
    """Vertices (a superset: collinear points may remain) of ``P_1 ⊕ ... ⊕ P_m``.

    Each entry is the (q_i, 2) vertex array of a convex polygon in counter-clockwise order
    (a clockwise order, e.g. the image of a ccw polygon under a map with negative
    determinant, must be reversed by the caller; a degenerate polygon — a segment or a
    point — may come in either order). The sum's boundary is the union of all edge vectors
    sorted by angle, started at the sum of the lowest (then leftmost) vertices: O(q log q)
    for q edges in all, exact up to rounding.
    """
    starts, edges = [], []
    for V in polygons:
        V = np.asarray(V, dtype=float)
        k = int(np.lexsort((V[:, 0], V[:, 1]))[0])
        starts.append(V[k])
        if len(V) > 1:
            edges.append(np.roll(V, -1, axis=0) - V)
    start = np.sum(starts, axis=0)
    if not edges:
        return start[None, :]
    E = np.vstack(edges)
    E = E[np.abs(E).max(axis=1) > 0]
    ang = np.mod(np.arctan2(E[:, 1], E[:, 0]), 2 * np.pi)
    E = E[np.argsort(ang, kind="stable")]
    return start + np.vstack([np.zeros((1, 2)), np.cumsum(E, axis=0)[:-1]])


def _ccw(V: np.ndarray, M: np.ndarray) -> np.ndarray:
    """``V M'`` (the image of a ccw polygon under M) in counter-clockwise order."""
    W = V @ M.T
    return W[::-1] if np.linalg.det(M) < 0 else W


def _vertices_of(W: Any) -> np.ndarray | None:
    """Exact vertices of a planar Polytope, Zonotope or LinearSum of them (None otherwise)."""
    if isinstance(W, Polytope):
        return W.vertices
    if isinstance(W, Zonotope):
        return W.vertices
    if isinstance(W, LinearSum):
        parts = []
        for M, T in W.terms:
            V = _vertices_of(T)
            if V is None or np.asarray(M).shape != (2, 2):
                return None
            parts.append(V @ np.asarray(M, dtype=float).T)
        pts = minkowski_sum_vertices([_ccw_order(V) for V in parts])
        return pts
    return None


def _ccw_order(V: np.ndarray) -> np.ndarray:
    """Points of a convex polygon in counter-clockwise order (hull vertices; a segment or a
    point as is)."""
    poly = polygon(V)
    return V if poly is None else poly[2]


# --------------------------------------------------------------------- mRPI
def mrpi_planar(Phi: np.ndarray, W: Any, eps: float, s_max: int, t0: float):
    """Raković et al. 2005 in the plane with exact polygons (see the module docstring).

    Parameters
    ----------
    Phi : (2, 2) ndarray
        Closed-loop matrix ``x+ = Φ x + w`` (spectral radius < 1, checked by the caller).
    W : Polytope, Zonotope or LinearSum
        Disturbance set in R^2; the fast path applies when W is full-dimensional with the
        origin in its interior (else ``None`` is returned).
    eps : float
        Requested outer tolerance ``F_∞ ⊆ Z ⊆ F_∞ ⊕ ε B_∞``.
    s_max : int
        Largest number of terms of the truncated sum.
    t0 : float
        ``time.perf_counter()`` at the caller's start (for the certificate's seconds).

    Returns
    -------
    InvariantSet or None
        Same contract and ``info`` keys as :func:`lossympc.sets.invariant.mrpi`
        (``method = "rakovic2005"``, plus ``fast_path = "planar"``).
    """
    from .invariant import InvariantSet  # invariant.py imports this module lazily

    Phi = np.asarray(Phi, dtype=float)
    if Phi.shape != (2, 2):
        return None
    Wv = _vertices_of(W)
    if Wv is None:
        return None
    poly = polygon(Wv)
    if poly is None:
        return None  # flat W: the lifted (k-step) path of the general code
    Ga, gb, Wv = poly  # H-form and ccw vertices of W
    if isinstance(W, Polytope):
        Ga, gb = W.A, W.b  # the user's rows, as the LP path uses them for alpha
    scale_w = max(1.0, float(np.max(np.abs(gb))))
    if not np.all(gb > 1e-12 * scale_w):
        return None  # origin not interior
    E = np.vstack([np.eye(2), -np.eye(2)])
    Pk, hsum_E, mats = np.eye(2), np.zeros(4), []
    alpha = np.inf
    for s in range(1, s_max + 1):
        mats.append(Pk)
        hsum_E += (E @ Pk @ Wv.T).max(axis=1)
        Pk = Phi @ Pk
        Ms = float(np.max(hsum_E))
        alpha = float(np.max((Ga @ Pk @ Wv.T).max(axis=1) / gb))
        if alpha <= eps / (eps + Ms):
            break
    else:
        raise NoInvariantSetError(f"mRPI: ε = {eps} not reached within s = {s_max} terms")
    scale = 1.0 / (1.0 - alpha)
    pts = minkowski_sum_vertices([_ccw(Wv, M) for M in mats])
    Z = polygon(scale * pts)
    if Z is None:
        return None
    A, b, V = Z
    Zp = Polytope(A, b, _vertices=V)
    cert = rpi_certificate_planar(Zp, Phi, Wv, "mRPI", s, time.perf_counter() - t0)
    info = {"s": s, "alpha": alpha, "eps_requested": eps,
            "eps_achieved": alpha * scale * Ms, "method": "rakovic2005", "fast_path": "planar"}
    return InvariantSet(Zp, cert, info)


def rpi_certificate_planar(
    Z: Polytope, Phi: np.ndarray, Wv: np.ndarray, name: str, iters: int, seconds: float
) -> Certificate:
    """Exact check of ``Φ Z ⊕ W ⊆ Z`` in the plane: for every facet ``a'x <= b`` of Z,
    margin ``b - max_v a'Φ v - max_w a'w`` over the vertices v of Z and w of W (the supports
    of polygons are attained at vertices). Same margin as the LP certificate."""
    A = Z.A
    margin = Z.b - (A @ Phi @ Z.vertices.T).max(axis=1) - (A @ Wv.T).max(axis=1)
    m = float(np.min(margin))
    return Certificate(name, m, m / float(np.max(np.abs(Z.b))), iters, seconds, 1, len(Z.b),
                       method=CERT_METHOD)


# -------------------------------------------------------- maximal PI (X_f)
def _halfspace_vertices(A: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Vertices of ``{A x <= b}`` (origin interior, bounded) by one Qhull call; None on
    trouble (then the caller takes the LP path)."""
    from scipy.spatial import HalfspaceIntersection, QhullError

    try:
        V = HalfspaceIntersection(np.hstack([A, -b[:, None]]), np.zeros(2)).intersections
    except QhullError:
        return None
    if not np.all(np.isfinite(V)) or np.abs(V).max() > 1e12 * max(1.0, float(np.abs(b).max())):
        return None
    return V


def mpi_planar(Phi: np.ndarray, X: Polytope, k_max: int, t0: float):
    """Gilbert & Tan's maximal positively invariant set in the plane with exact vertices.

    Parameters
    ----------
    Phi : (2, 2) ndarray
        Closed loop ``x+ = Φ x`` (spectral radius < 1, checked by the caller).
    X : Polytope
        Constraint set in R^2; the fast path needs the origin in its interior and X bounded
        (else ``None``: the LP path decides).
    k_max : int
        Largest determinedness index tried.
    t0 : float
        ``time.perf_counter()`` at the caller's start.

    Returns
    -------
    InvariantSet or None
        The same rows, in the same order, as the LP path (``H Φ^k`` stacked, then the rows
        not supporting an edge dropped, of two rows supporting the same edge the later kept),
        with an exact vertex certificate ``Φ O ⊆ O``; ``info["fast_path"] = "planar"``.
    """
    from .invariant import InvariantSet

    Phi = np.asarray(Phi, dtype=float)
    H, h = X.A, X.b
    if Phi.shape != (2, 2) or X.dim != 2 or not np.all(h > 1e-12 * max(1.0, np.abs(h).max())):
        return None
    rows_A, rows_b = [H], [h]
    Pk = np.eye(2)
    V = _halfspace_vertices(H, h)
    if V is None:
        return None
    k = 0
    for k in range(1, k_max + 1):
        Pk = Phi @ Pk
        newA = H @ Pk
        hmax = (newA @ V.T).max(axis=1)
        if np.all(hmax <= h + 1e-9 * np.maximum(1.0, np.abs(h))):
            break
        rows_A.append(newA)
        rows_b.append(h)
        V = _halfspace_vertices(np.vstack(rows_A), np.concatenate(rows_b))
        if V is None:
            return None
    else:
        raise NoInvariantSetError(f"X_f: not finitely determined within {k_max} steps")
    A, b = np.vstack(rows_A), np.concatenate(rows_b)
    keep = _irredundant_rows(A, b, V)
    if keep is None:
        return None
    O = Polytope(A[keep], b[keep], _vertices=V)
    margin = O.b - (O.A @ Phi @ V.T).max(axis=1)
    m = float(np.min(margin))
    cert = Certificate("terminal X_f", m, m / float(np.max(np.abs(O.b))), k,
                       time.perf_counter() - t0, 1, len(O.b), method=CERT_METHOD)
    return InvariantSet(O, cert, {"determinedness_index": k, "fast_path": "planar"})


def _merge_close(V: np.ndarray) -> np.ndarray:
    """Vertices with near-duplicates (Qhull returns a degenerate vertex once per facet pair)
    merged, at 1e-9 of the set's size."""
    tol = 1e-9 * max(1.0, float(np.abs(V).max()))
    out: list[np.ndarray] = []
    for v in V:
        if all(np.abs(v - w).max() > tol for w in out):
            out.append(v)
    return np.array(out)


def _irredundant_rows(A: np.ndarray, b: np.ndarray, V: np.ndarray) -> np.ndarray | None:
    """Mask of the rows of ``{A x <= b}`` (vertices V, full-dimensional) that support an edge,
    mirroring :meth:`Polytope.remove_redundancy`: rows are normalized as Polytope does, exact
    duplicates keep the first, and of distinct rows supporting the same edge the last is
    kept (the LP path drops a row when the remaining ones imply it, scanning in order)."""
    P = Polytope(A, b)
    if P.n_constraints != len(b):
        return None  # zero rows: let the general path handle them
    An, bn = P.A, P.b
    V = _merge_close(V)
    if len(V) < 3:
        return None
    tight = (bn[:, None] - An @ V.T) <= 1e-9 * np.maximum(1.0, np.abs(bn))[:, None]
    keep = np.ones(len(bn), dtype=bool)
    order = np.lexsort(np.round(np.hstack([An, bn[:, None]]), 12).T)
    prev = None
    for i in order:
        row = np.round(np.append(An[i], bn[i]), 12)
        if prev is not None and np.array_equal(row, prev):
            keep[i] = False
        prev = row
    edge = tight.sum(axis=1) >= 2
    for i in np.flatnonzero(keep):
        if not edge[i]:
            keep[i] = False
            continue
        # another kept row through the same two vertices is the same line: it implies row i
        if any(np.sum(tight[j] & tight[i]) >= 2 for j in np.flatnonzero(keep) if j != i):
            keep[i] = False
    return keep


__all__ = [
    "CERT_METHOD",
    "minkowski_sum_vertices",
    "mpi_planar",
    "mrpi_planar",
    "polygon",
    "rpi_certificate_planar",
]
