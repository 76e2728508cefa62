"""Convex polytopes in H-representation ``{x : A x <= b}``.

Vertices are computed (exactly, by Qhull) when the dimension makes that cheap
and cached on the object. Lower-dimensional polytopes (a segment in the plane,
a polygon in 3-D) are first-class: their affine hull is found and every
operation works inside it. A polytope is immutable.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from ..errors import LossyMPCError
from .lp import chebyshev_ball, support_lp, support_points

if TYPE_CHECKING:
    from scipy.spatial import ConvexHull

#: relative tolerance used for geometric decisions (rank, redundancy, containment)
TOL = 1e-9


class SupportSet(Protocol):
    """Anything with a support function: polytopes, zonotopes, points."""

    @property
    def dim(self) -> int: ...

    def support(self, D: np.ndarray) -> np.ndarray | float: ...


class EmptySetError(LossyMPCError, ValueError):
    """An operation needs a non-empty set."""


class UnboundedSetError(LossyMPCError, ValueError):
    """An operation needs a bounded set."""


def _as_2d(D: np.ndarray, n: int) -> tuple[np.ndarray, bool]:
    D = np.asarray(D, dtype=float)
    single = D.ndim == 1
    D = np.atleast_2d(D)
    if D.shape[1] != n:
        raise ValueError(f"direction has length {D.shape[1]}, expected {n}")
    return D, single


def _affine_hull(points: np.ndarray, tol: float = TOL) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(mean, U, N)``: orthonormal bases of the points' affine hull and of its complement.

    A direction is dropped from the hull when no point deviates along it by more than
    ``100 tol`` relative to the coordinates' magnitude (the flattening error is bounded by
    that; judging by singular values let it grow with the square root of the point count).
    """
    mean = points.mean(axis=0)
    centred = points - mean
    n = points.shape[1]
    _, s, vt = np.linalg.svd(centred, full_matrices=True)
    scale = max(1.0, float(np.abs(points).max()))
    thr = tol * 100 * scale
    rank = int(np.sum(s > thr))
    while rank < n and np.abs(centred @ vt[rank:].T).max() > thr:
        rank += 1
    return mean, vt[:rank].T, vt[rank:].T


def _hull_h(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """H-representation and vertices of the convex hull of points (any affine dimension).

    For a flat hull the vertices are projected onto it, so that they satisfy the
    inequalities (and ``P.contains(P)`` holds) even when the points were only nearly flat.
    """
    mean, U, N = _affine_hull(points)
    r = U.shape[1]
    eq_A = np.vstack([N.T, -N.T])  # components orthogonal to the hull are fixed
    eq_b = eq_A @ mean
    if r == 0:
        return eq_A, eq_b, mean[None, :]
    Z = (points - mean) @ U
    if r == 1:
        zmin, zmax = Z[:, 0].min(), Z[:, 0].max()
        ineq_A = np.vstack([U.T, -U.T])
        ineq_b = np.array([zmax, -zmin]) + ineq_A @ mean
        verts = np.vstack([mean + U[:, 0] * zmin, mean + U[:, 0] * zmax])
    else:
        from scipy.spatial import ConvexHull  # (here: a point or a segment needs no Qhull)

        hull = ConvexHull(Z)
        G, g = hull.equations[:, :-1], -hull.equations[:, -1]
        ineq_A = G @ U.T
        ineq_b = g + ineq_A @ mean
        verts = points[hull.vertices] if r == len(mean) else mean + Z[hull.vertices] @ U.T
    return np.vstack([ineq_A, eq_A]), np.concatenate([ineq_b, eq_b]), verts


class Polytope:
    """``{x in R^n : A x <= b}``; bounded for the operations that need vertices.

    Construct from inequalities, a box (:meth:`from_box`) or points
    (:meth:`from_vertices`). Arithmetic: ``P + Q`` (Minkowski sum), ``P - Q``
    (Pontryagin difference), ``M @ P`` (linear map), ``a * P`` (scaling),
    ``P & Q`` (intersection).

    Parameters
    ----------
    A : (k, n) array_like
        Facet normals, one inequality ``A[i] @ x <= b[i]`` per row (any scale).
    b : (k,) array_like
        Offsets, in the units of ``x``.

    Raises
    ------
    ValueError
        When the shapes disagree or an entry is not finite.
    """

    __slots__ = ("A", "b", "_vertices")
    __array_ufunc__ = None  # let `M @ P` reach __rmatmul__

    def __init__(self, A: Any, b: Any, *, _vertices: np.ndarray | None = None) -> None:
        A = np.atleast_2d(np.asarray(A, dtype=float))
        b = np.asarray(b, dtype=float).reshape(-1)
        if A.shape[0] != b.shape[0]:
            raise ValueError(f"A has {A.shape[0]} rows but b has {b.shape[0]} entries")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ValueError("polytope data contains NaN or inf")
        norms = np.linalg.norm(A, axis=1)
        keep = norms > TOL
        if np.any(~keep & (b < -TOL)):
            # 0'x <= negative: empty; keep a canonical infeasible pair
            n = A.shape[1]
            A = np.vstack([np.eye(1, n), -np.eye(1, n)])
            b = np.array([-1.0, -1.0])
        else:
            A, b, norms = A[keep], b[keep], norms[keep]
            # rows already of unit norm are kept bit for bit, so that normalizing is
            # idempotent and Polytope.from_dict(P.to_dict()) reproduces P exactly
            norms = np.where(np.abs(norms - 1.0) <= 8 * np.finfo(float).eps, 1.0, norms)
            A = A / norms[:, None]
            b = b / norms
        A.setflags(write=False)
        b.setflags(write=False)
        self.A = A
        self.b = b
        if _vertices is not None:
            _vertices = np.asarray(_vertices, dtype=float)
            _vertices.setflags(write=False)
        self._vertices = _vertices

    # ----------------------------------------------------------------- builders
    @classmethod
    def from_box(cls, lower: Sequence[float], upper: Sequence[float]) -> Polytope:
        """Axis-aligned box ``lower <= x <= upper`` (``lower == upper`` makes it flat)."""
        lo = np.asarray(lower, dtype=float).reshape(-1)
        up = np.asarray(upper, dtype=float).reshape(-1)
        if lo.shape != up.shape:
            raise ValueError(f"box bounds differ in length: {lo.size} vs {up.size}")
        if np.any(lo > up):
            i = int(np.argmax(lo > up))
            raise ValueError(f"box lower bound exceeds upper bound at index {i}")
        n = lo.size
        A = np.vstack([np.eye(n), -np.eye(n)])
        b = np.concatenate([up, -lo])
        corners = np.array(np.meshgrid(*[[lo[i], up[i]] for i in range(n)], indexing="ij"))
        verts = corners.reshape(n, -1).T if n <= 12 else None
        if verts is not None:
            verts = np.unique(verts, axis=0)
        return cls(A, b, _vertices=verts)

    @classmethod
    def from_vertices(cls, points: Any) -> Polytope:
        """Convex hull of points; works when the points span a lower-dimensional set."""
        P = np.atleast_2d(np.asarray(points, dtype=float))
        if P.size == 0:
            raise EmptySetError("from_vertices needs at least one point")
        if not np.all(np.isfinite(P)):
            raise ValueError("vertices contain NaN or inf")
        P = np.unique(P, axis=0)
        A, b, V = _hull_h(P)
        return cls(A, b, _vertices=V)

    @classmethod
    def from_point(cls, x: Any) -> Polytope:
        """The singleton ``{x}``."""
        return cls.from_vertices(np.asarray(x, dtype=float)[None, :])

    @classmethod
    def from_dict(cls, d: dict) -> Polytope:
        """Inverse of :meth:`to_dict`."""
        return cls(d["A"], d["b"])

    def to_dict(self) -> dict:
        """``{"A": [[...]], "b": [...]}`` meaning ``{x : A x <= b}`` (the sets-JSON form)."""
        return {"A": self.A.tolist(), "b": self.b.tolist()}

    # -------------------------------------------------------------- properties
    @property
    def dim(self) -> int:
        """Dimension of the ambient space."""
        return self.A.shape[1]

    @property
    def n_constraints(self) -> int:
        return self.A.shape[0]

    def __repr__(self) -> str:
        return f"Polytope(dim={self.dim}, constraints={self.n_constraints})"

    @property
    def vertices(self) -> np.ndarray:
        """Vertices as rows, computed once; raises for empty or unbounded sets."""
        if self._vertices is None:
            self._vertices = self._compute_vertices()
            self._vertices.setflags(write=False)
        return self._vertices

    def _compute_vertices(self) -> np.ndarray:
        from scipy.spatial import HalfspaceIntersection, QhullError

        A, b, n = self.A, self.b, self.dim
        centre, radius = chebyshev_ball(A, b)
        if radius == -np.inf:
            raise EmptySetError("the polytope is empty")
        scale = max(1.0, float(np.abs(b).max(initial=0.0)))
        thr = TOL * 100 * scale
        if radius <= thr:
            # Flat or thin: find the affine hull from extreme points (LPs), then enumerate
            # inside it. (Choosing implicit equalities by their slack collapsed a thin
            # triangle, whose three nearly tight facets have independent normals, to a point.)
            U, thickness, seeds = _lp_affine_hull(A, b, centre, thr)
            k = U.shape[1]
            if k == 0:
                return centre[None, :]
            if k < n and thickness <= 1e-12 * scale:
                # flat up to rounding: enumerate the slice through the centre
                AU = A @ U
                keep = np.linalg.norm(AU, axis=1) > TOL  # rows acting across the hull only
                # the centre lies in P; clip LP-tolerance negatives of its slacks
                sub = Polytope(AU[keep], np.maximum(b - A @ centre, 0.0)[keep])
                return _dedupe(centre + sub.vertices @ U.T)
            if k < n:
                # thin, not flat: a slice through the centre would lose most of a slightly
                # tilted set, so take the extreme points of its projection onto the hull
                return _dedupe(
                    _extreme_points_in_hull(A, b, centre, U, seeds, 10 * TOL * scale)
                )
        # Qhull does not notice an unbounded intersection with enough halfspaces
        # (it returned the finite "vertices" of e.g. {x, y >= 0, x + y >= 1}).
        h = support_lp(A, b, np.vstack([np.eye(n), -np.eye(n)]))
        if not np.all(np.isfinite(h)):
            raise UnboundedSetError("the polytope is unbounded")
        if n == 1:
            lo, hi = -h[1], h[0]
            return np.array([[lo], [hi]]) if hi > lo else np.array([[lo]])
        try:
            hs = HalfspaceIntersection(np.hstack([A, -b[:, None]]), centre)
        except QhullError as exc:  # pragma: no cover - qhull numerical trouble
            raise ValueError(
                f"vertex enumeration failed (the polytope is numerically thin?): {exc}"
            ) from exc
        V = hs.intersections
        if not np.all(np.isfinite(V)) or np.abs(V).max() > 1e12 * scale:
            raise UnboundedSetError("the polytope is unbounded")
        return _dedupe(V)

    # ----------------------------------------------------------------- queries
    def support(self, D: Any) -> np.ndarray | float:
        """Support function ``h(d) = max_{x in P} d'x`` for one direction or rows of ``D``."""
        D2, single = _as_2d(D, self.dim)
        if self._vertices is not None:
            h = (D2 @ self._vertices.T).max(axis=1)
        else:
            h = support_lp(self.A, self.b, D2)
        return float(h[0]) if single else h

    def is_empty(self) -> bool:
        if self._vertices is not None:
            return False
        return chebyshev_ball(self.A, self.b)[1] == -np.inf

    def is_bounded(self) -> bool:
        if self._vertices is not None:
            return True
        if self.is_empty():
            return True
        n = self.dim
        h = support_lp(self.A, self.b, np.vstack([np.eye(n), -np.eye(n)]))
        return bool(np.all(np.isfinite(h)))

    def is_full_dimensional(self) -> bool:
        _, r = chebyshev_ball(self.A, self.b)
        return r > TOL * 100 * max(1.0, float(np.abs(self.b).max(initial=0.0)))

    def contains_points(self, X: Any, tol: float = 1e-9) -> np.ndarray | bool:
        """Membership of a point or of each row of ``X`` (with an absolute tolerance)."""
        X2, single = _as_2d(X, self.dim)
        inside = np.all(X2 @ self.A.T <= self.b + tol, axis=1)
        return bool(inside[0]) if single else inside

    def __contains__(self, x: Any) -> bool:
        return bool(self.contains_points(x))

    def containment_margin(self, other: SupportSet | np.ndarray) -> float:
        """``min_i b_i - h_other(a_i)``: non-negative iff ``other`` lies inside (an LP check)."""
        h = _support_of(other, self.A)
        return float(np.min(self.b - h, initial=np.inf))  # R^n (no rows) holds everything

    def contains(self, other: SupportSet | np.ndarray, tol: float = 1e-9) -> bool:
        """``other ⊆ self`` by the support function of ``other`` on this polytope's facets."""
        return self.containment_margin(other) >= -tol

    def chebyshev_center(self) -> tuple[np.ndarray, float]:
        """Centre and radius of the largest inscribed ball (radius 0 for flat sets)."""
        c, r = chebyshev_ball(self.A, self.b, r_max=np.inf)
        if r == -np.inf:
            raise EmptySetError("the polytope is empty")
        if r == np.inf:
            raise UnboundedSetError("the polytope holds arbitrarily large balls (unbounded)")
        return c, max(r, 0.0)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        """Tightest axis-aligned box ``(lower, upper)`` around the polytope."""
        n = self.dim
        h = np.asarray(self.support(np.vstack([np.eye(n), -np.eye(n)])))
        if not np.all(np.isfinite(h)):
            raise UnboundedSetError("the polytope is unbounded")
        return -h[n:], h[:n]

    def volume(self) -> float:
        """Lebesgue measure (0 for flat sets)."""
        from scipy.spatial import ConvexHull

        if not self.is_full_dimensional():
            return 0.0
        if self.dim == 1:
            lo, hi = self.bounding_box()
            return float(hi[0] - lo[0])
        return float(ConvexHull(self.vertices).volume)

    # --------------------------------------------------------------- operations
    def remove_redundancy(self) -> Polytope:
        """Drop constraints implied by the others (one LP each; vertices when known)."""
        if self.is_empty():
            return self
        A, b = self.A, self.b
        keep = np.ones(len(b), dtype=bool)
        # duplicates first
        order = np.lexsort(np.round(np.hstack([A, b[:, None]]), 12).T)
        prev = None
        for i in order:
            row = np.round(np.append(A[i], b[i]), 12)
            if prev is not None and np.array_equal(row, prev):
                keep[i] = False
            prev = row
        for i in np.flatnonzero(keep):
            keep[i] = False
            others = np.flatnonzero(keep)
            if len(others) == 0:
                keep[i] = True
                continue
            Ai = np.vstack([A[others], A[i]])
            bi = np.concatenate([b[others], [b[i] + 1.0]])
            h = support_lp(Ai, bi, A[i][None, :])[0]
            if h > b[i] + 1e-9 * max(1.0, abs(b[i])):
                keep[i] = True
        return Polytope(A[keep], b[keep], _vertices=self._vertices)

    def linear_map(self, M: Any) -> Polytope:
        """Image ``{M x : x in P}``; exact H-form for invertible ``M``, vertices otherwise."""
        M = np.atleast_2d(np.asarray(M, dtype=float))
        if M.shape[1] != self.dim:
            raise ValueError(f"map has {M.shape[1]} columns, polytope dimension is {self.dim}")
        if M.shape[0] == M.shape[1] and np.linalg.cond(M) < 1e10:
            Minv = np.linalg.inv(M)
            V = None if self._vertices is None else self._vertices @ M.T
            return Polytope(self.A @ Minv, self.b, _vertices=V)
        return Polytope.from_vertices(self.vertices @ M.T)

    def __rmatmul__(self, M: Any) -> Polytope:
        return self.linear_map(M)

    def scale(self, alpha: float) -> Polytope:
        """``alpha * P`` for a scalar ``alpha >= 0``."""
        if alpha < 0:
            return self.linear_map(alpha * np.eye(self.dim))
        if alpha == 0:
            return Polytope.from_point(np.zeros(self.dim))
        V = None if self._vertices is None else self._vertices * alpha
        return Polytope(self.A, self.b * alpha, _vertices=V)

    def __mul__(self, alpha: float) -> Polytope:
        return self.scale(float(alpha))

    __rmul__ = __mul__

    def translate(self, x: Any) -> Polytope:
        """``P + x``; a scalar is broadcast (so ``sum([P, Q])``, which starts at 0, works)."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size == 1 and self.dim != 1:
            x = np.full(self.dim, x[0])
        if x.size != self.dim:
            raise ValueError(f"translation has length {x.size}, polytope dimension is {self.dim}")
        V = None if self._vertices is None else self._vertices + x
        return Polytope(self.A, self.b + self.A @ x, _vertices=V)

    def minkowski_sum(self, other: Polytope | Any) -> Polytope:
        """``P ⊕ Q`` via vertex sums and a convex hull (exact; any affine dimension)."""
        if isinstance(other, np.ndarray) or np.isscalar(other):
            return self.translate(other)
        Q = _vertices_of(other)
        V = (self.vertices[:, None, :] + Q[None, :, :]).reshape(-1, self.dim)
        return Polytope.from_vertices(V)

    def __add__(self, other: Any) -> Polytope:
        return self.minkowski_sum(other)

    __radd__ = __add__

    def pontryagin_difference(self, other: SupportSet) -> Polytope:
        """``P ⊖ Q = {x : x + q in P for all q in Q}``: ``b_i - h_Q(a_i)`` (exact)."""
        return Polytope(self.A, self.b - _support_of(other, self.A))

    def __sub__(self, other: Any) -> Polytope:
        if isinstance(other, np.ndarray):
            return self.translate(-other)
        return self.pontryagin_difference(other)

    def intersect(self, other: Polytope) -> Polytope:
        if other.dim != self.dim:
            raise ValueError(f"dimensions differ: {self.dim} vs {other.dim}")
        return Polytope(np.vstack([self.A, other.A]), np.concatenate([self.b, other.b]))

    def __and__(self, other: Polytope) -> Polytope:
        return self.intersect(other)

    def plot(self, ax: Any = None, **kwargs: Any) -> Any:
        """Draw a 2-D or 3-D polytope (see :func:`lossympc.sets.plot.plot_set`)."""
        from .plot import plot_set

        return plot_set(self, ax=ax, **kwargs)


def convex_hull_union(sets: Iterable[Any]) -> Polytope:
    """Convex hull of a union of bounded sets (polytopes, zonotopes, point arrays)."""
    pts = [_vertices_of(s) for s in sets]
    if not pts:
        raise EmptySetError("convex_hull_union needs at least one set")
    return Polytope.from_vertices(np.vstack(pts))


def _complement(U: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns) of the orthogonal complement of the columns of ``U``."""
    n, k = U.shape
    if k == 0:
        return np.eye(n)
    q = np.linalg.svd(U, full_matrices=True)[0]
    return q[:, k:]


def _lp_affine_hull(
    A: np.ndarray, b: np.ndarray, p0: np.ndarray, thr: float
) -> tuple[np.ndarray, float, np.ndarray]:
    """The numerical affine hull of ``{A x <= b}`` (a polytope holding ``p0``).

    Returns an orthonormal basis ``U`` of the directions along which the set is wider
    than ``thr``, the largest width across them, and the extreme points found. Points
    are added until every direction orthogonal to their span has width ``<= thr``
    (at most ``n`` rounds of one batched LP).
    """
    n = A.shape[1]
    U = np.zeros((n, 0))
    found = [p0]
    thickness = 0.0
    while U.shape[1] < n:
        C = _complement(U)
        m = C.shape[1]
        h, X = support_points(A, b, np.vstack([C.T, -C.T]))
        if not np.all(np.isfinite(h)):
            raise UnboundedSetError("the polytope is unbounded")
        width = h[:m] + h[m:]
        thickness = float(width.max())
        grown = False
        for j in np.flatnonzero(width > thr):
            for x in (X[j], X[m + j]):
                r = x - p0
                for _ in range(2):  # Gram-Schmidt, twice for stability
                    r = r - U @ (U.T @ r)
                if np.linalg.norm(r) > thr / 4 and U.shape[1] < n:
                    U = np.hstack([U, (r / np.linalg.norm(r))[:, None]])
                    found.append(x)
                    grown = True
        if not grown:
            break
    if U.shape[1] == n:
        thickness = np.inf
    return U, thickness, np.array(found)


def _extreme_points_in_hull(
    A: np.ndarray,
    b: np.ndarray,
    p0: np.ndarray,
    U: np.ndarray,
    seeds: np.ndarray,
    tol: float,
    rounds: int = 60,
) -> np.ndarray:
    """Points of ``{A x <= b}`` whose projections onto ``p0 + span(U)`` are the vertices
    of the projected set: the hull of the points found so far is grown facet by facet
    with support queries along the facet normals until no facet moves by more than tol.
    """

    def query(D: np.ndarray) -> np.ndarray:
        h, X = support_points(A, b, D)
        if not np.all(np.isfinite(h)):
            raise UnboundedSetError("the polytope is unbounded (or too thin for the LP solver)")
        return X

    k = U.shape[1]
    X = np.vstack([seeds, query(np.vstack([U.T, -U.T]))])
    if k == 1:
        t = (X - p0) @ U[:, 0]
        return X[[int(np.argmin(t)), int(np.argmax(t))]]

    def hull_of(X: np.ndarray) -> ConvexHull:
        from scipy.spatial import ConvexHull, QhullError

        Z = (X - p0) @ U
        try:
            return ConvexHull(Z)
        except QhullError:  # pragma: no cover - a thin simplex; joggle it
            return ConvexHull(Z, qhull_options="QJ")

    for _ in range(rounds):
        hull = hull_of(X)
        normals, offsets = hull.equations[:, :k], -hull.equations[:, k]
        Xn = query(normals @ U.T)
        h = np.einsum("ij,ij->i", (Xn - p0) @ U, normals)
        new = h > offsets + tol
        if not np.any(new):
            return X[hull.vertices]
        X = np.vstack([X[hull.vertices], Xn[new]])
    return X[hull_of(X).vertices]  # pragma: no cover - did not settle


def _dedupe(V: np.ndarray) -> np.ndarray:
    scale = max(1.0, float(np.abs(V).max(initial=0.0)))
    key = np.round(V / (scale * 1e-9)).astype(np.int64)
    _, idx = np.unique(key, axis=0, return_index=True)
    return V[np.sort(idx)]


def _vertices_of(s: Any) -> np.ndarray:
    if isinstance(s, np.ndarray):
        return np.atleast_2d(s)
    return np.asarray(s.vertices)


def _support_of(s: Any, D: np.ndarray) -> np.ndarray:
    if isinstance(s, np.ndarray):
        pts = np.atleast_2d(s)
        return (D @ pts.T).max(axis=1)
    return np.atleast_1d(s.support(D))
