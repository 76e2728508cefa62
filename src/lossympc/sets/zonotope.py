"""Zonotopes ``{c + G xi : ||xi||_inf <= 1}``.

Closed under linear maps and Minkowski sums (generators concatenate), with an
exact support function ``h(d) = d'c + ||G'd||_1``: the natural representation
of sums like ``W ⊕ A W ⊕ ... ⊕ A^{s-1} W`` for box disturbances.
"""

from __future__ import annotations

from itertools import product
from typing import Any

import numpy as np

from .polytope import Polytope


class Zonotope:
    """Zonotope with centre ``c`` (n,) and generators ``G`` (n, p)."""

    __slots__ = ("c", "G")
    __array_ufunc__ = None

    def __init__(self, c: Any, G: Any) -> None:
        c = np.asarray(c, dtype=float).reshape(-1)
        G = np.asarray(G, dtype=float).reshape(c.size, -1)
        if not (np.all(np.isfinite(c)) and np.all(np.isfinite(G))):
            raise ValueError("zonotope data contains NaN or inf")
        G = G[:, np.linalg.norm(G, axis=0) > 0]
        c.setflags(write=False)
        G.setflags(write=False)
        self.c = c
        self.G = G

    @classmethod
    def from_box(cls, lower: Any, upper: Any) -> Zonotope:
        lo = np.asarray(lower, dtype=float).reshape(-1)
        up = np.asarray(upper, dtype=float).reshape(-1)
        if lo.shape != up.shape or np.any(lo > up):
            raise ValueError("box bounds must have equal length and lower <= upper")
        return cls((lo + up) / 2, np.diag((up - lo) / 2))

    @property
    def dim(self) -> int:
        return self.c.size

    @property
    def n_generators(self) -> int:
        return self.G.shape[1]

    def __repr__(self) -> str:
        return f"Zonotope(dim={self.dim}, generators={self.n_generators})"

    def support(self, D: Any) -> np.ndarray | float:
        D = np.asarray(D, dtype=float)
        single = D.ndim == 1
        D = np.atleast_2d(D)
        h = D @ self.c + np.abs(D @ self.G).sum(axis=1)
        return float(h[0]) if single else h

    def linear_map(self, M: Any) -> Zonotope:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        return Zonotope(M @ self.c, M @ self.G)

    def __rmatmul__(self, M: Any) -> Zonotope:
        return self.linear_map(M)

    def minkowski_sum(self, other: Zonotope | np.ndarray) -> Zonotope:
        if isinstance(other, np.ndarray):
            return Zonotope(self.c + other, self.G)
        return Zonotope(self.c + other.c, np.hstack([self.G, other.G]))

    def __add__(self, other: Any) -> Zonotope | Polytope:
        if isinstance(other, Polytope):
            return other.minkowski_sum(self)
        return self.minkowski_sum(other)

    def scale(self, alpha: float) -> Zonotope:
        return Zonotope(alpha * self.c, alpha * self.G)

    def __mul__(self, alpha: float) -> Zonotope:
        return self.scale(float(alpha))

    __rmul__ = __mul__

    @property
    def vertices(self) -> np.ndarray:
        """Vertices (exact): angular sweep in 2-D, sign enumeration and hull otherwise."""
        n, p = self.G.shape
        if p == 0:
            return self.c[None, :]
        if n == 2:
            return _vertices_2d(self.c, self.G)
        if p > 16:
            raise ValueError(
                f"vertex enumeration of a {n}-D zonotope with {p} generators is too costly;"
                " use its support function or a template outer approximation"
            )
        signs = np.array(list(product([-1.0, 1.0], repeat=p)))
        return Polytope.from_vertices(self.c + signs @ self.G.T).vertices

    def to_polytope(self) -> Polytope:
        """Exact H-representation (through the vertices)."""
        return Polytope.from_vertices(self.vertices)

    def bounding_box(self) -> tuple[np.ndarray, np.ndarray]:
        r = np.abs(self.G).sum(axis=1)
        return self.c - r, self.c + r

    def contains_points(self, X: Any, tol: float = 1e-9) -> np.ndarray | bool:
        """Membership of points ``X`` ((n,) or (k, n), units of x), up to ``tol`` (relative
        in the generator coefficients): through the vertices when they are cheap (2-D, or at
        most 16 generators), else one LP per point, ``min ||xi||_inf`` s.t. ``G xi = x - c``."""
        n, p = self.G.shape
        if n == 2 or p <= 16:
            return self.to_polytope().contains_points(X, tol)
        X = np.asarray(X, dtype=float)
        single = X.ndim == 1
        pts = np.atleast_2d(X)
        out = np.array([self.gauge(x) <= 1.0 + tol for x in pts])
        return bool(out[0]) if single else out

    def gauge(self, x: Any) -> float:
        """``min ||xi||_inf`` over ``G xi = x - c`` (``inf`` when ``x - c`` is outside the span
        of the generators): ``x`` lies in the zonotope iff the gauge is at most 1."""
        from scipy.optimize import linprog

        from .lp import LPError

        n, p = self.G.shape
        d = np.asarray(x, dtype=float).reshape(-1) - self.c
        if p == 0:
            return 0.0 if np.allclose(d, 0.0) else np.inf
        # variables (xi, t): min t, G xi = d, -t <= xi <= t
        cost = np.zeros(p + 1)
        cost[-1] = 1.0
        eye = np.eye(p)
        A_ub = np.block([[eye, -np.ones((p, 1))], [-eye, -np.ones((p, 1))]])
        res = linprog(cost, A_ub=A_ub, b_ub=np.zeros(2 * p),
                      A_eq=np.hstack([self.G, np.zeros((n, 1))]), b_eq=d,
                      bounds=[(None, None)] * p + [(0, None)], method="highs")
        if res.status == 2:
            return np.inf
        if res.status != 0:
            raise LPError(f"zonotope membership LP failed: {res.message}")
        return float(res.x[-1])


def _vertices_2d(c: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Vertices of a planar zonotope by sorting generators by angle."""
    G = G.copy()
    flip = (G[1] < 0) | ((G[1] == 0) & (G[0] < 0))
    G[:, flip] *= -1
    order = np.argsort(np.arctan2(G[1], G[0]))
    G = G[:, order]
    start = c - G.sum(axis=1)
    path = np.cumsum(np.hstack([2 * G, -2 * G]), axis=1)
    V = np.vstack([start, (start[:, None] + path).T[:-1]])
    return Polytope.from_vertices(V).vertices
