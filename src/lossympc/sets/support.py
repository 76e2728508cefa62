"""Implicit sets given by an exact support function.

``LinearSum`` represents ``⊕_j M_j S_j`` without ever forming it: its support
function is ``h(d) = sum_j h_{S_j}(M_j' d)``. Minkowski sums of linear images
of the disturbance sets (the ``⊕ A^i W`` terms of Algorithms 1 and 2) are kept
this way, so their support values are exact and cheap in any dimension.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np


def support_upper(s: Any, D: np.ndarray, local_rows: int | None = 32) -> np.ndarray:
    """Upper bounds on the support of ``s`` in the rows of ``D``: exact except for polytopes
    above three dimensions (also inside a :class:`LinearSum`), which get bounds proven by LP
    duality on their nearest ``local_rows`` facets (:func:`.policy.proven_bounds`) — sound
    for outer bounds and certificates, and far cheaper than one full LP per direction."""
    from .policy import proven_bounds
    from .polytope import Polytope

    D = np.atleast_2d(np.asarray(D, dtype=float))
    if isinstance(s, LinearSum):
        h = np.zeros(D.shape[0])
        for M, S in s.terms:
            h += support_upper(S, D @ M, local_rows)
        return h
    if isinstance(s, Polytope) and s.dim > 3 and len(D) > 4 and s.n_constraints > 2 * s.dim:
        return proven_bounds(s.A, s.b, D, local_rows)
    return support(s, D)


def support(s: Any, D: np.ndarray) -> np.ndarray:
    """Support values of ``s`` (anything with ``.support``, or a point array) for rows of ``D``."""
    D = np.atleast_2d(np.asarray(D, dtype=float))
    if isinstance(s, np.ndarray):
        return (D @ np.atleast_2d(s).T).max(axis=1)
    return np.atleast_1d(np.asarray(s.support(D), dtype=float))


class LinearSum:
    """``⊕_j M_j S_j`` with an exact support function (an implicit convex set)."""

    __slots__ = ("terms", "dim")
    __array_ufunc__ = None

    def __init__(self, terms: Sequence[tuple[np.ndarray, Any]], dim: int | None = None) -> None:
        clean = []
        for M, S in terms:
            M = np.atleast_2d(np.asarray(M, dtype=float))
            if isinstance(S, LinearSum):
                clean.extend((M @ Mj, Sj) for Mj, Sj in S.terms)
            else:
                clean.append((M, S))
        if not clean and dim is None:
            raise ValueError("LinearSum needs a term or an explicit dimension")
        self.terms = tuple(clean)
        self.dim = clean[0][0].shape[0] if clean else int(dim)
        for M, _ in clean:
            if M.shape[0] != self.dim:
                raise ValueError("LinearSum terms map into spaces of different dimension")

    @classmethod
    def of(cls, S: Any) -> LinearSum:
        if isinstance(S, LinearSum):
            return S
        n = np.atleast_2d(S).shape[1] if isinstance(S, np.ndarray) else S.dim
        return cls([(np.eye(n), S)])

    def support(self, D: Any) -> np.ndarray | float:
        D = np.asarray(D, dtype=float)
        single = D.ndim == 1
        D = np.atleast_2d(D)
        h = np.zeros(D.shape[0])
        for M, S in self.terms:
            h += support(S, D @ M)
        return float(h[0]) if single else h

    def linear_map(self, M: Any) -> LinearSum:
        M = np.atleast_2d(np.asarray(M, dtype=float))
        return LinearSum([(M @ Mj, Sj) for Mj, Sj in self.terms], dim=M.shape[0])

    def __rmatmul__(self, M: Any) -> LinearSum:
        return self.linear_map(M)

    def __add__(self, other: Any) -> LinearSum:
        return LinearSum(list(self.terms) + list(LinearSum.of(other).terms), dim=self.dim)

    @property
    def vertices(self) -> np.ndarray:
        """Vertices by explicit Minkowski sums (only for small, low-dimensional terms)."""
        from .polytope import Polytope

        if not self.terms:
            return np.zeros((1, self.dim))
        P = None
        for M, S in self.terms:
            V = np.atleast_2d(S) if isinstance(S, np.ndarray) else np.atleast_2d(S.vertices)
            img = Polytope.from_vertices(V @ M.T)
            P = img if P is None else P.minkowski_sum(img)
        return P.vertices


def minkowski_power_sum(S: Any, mats: Sequence[np.ndarray]) -> LinearSum:
    """``⊕_j mats[j] S`` as an implicit set."""
    n = np.atleast_2d(mats[0]).shape[0] if len(mats) else S.dim
    return LinearSum([(M, S) for M in mats], dim=n)
