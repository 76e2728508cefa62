"""Linear programs behind the set operations (HiGHS through SciPy).

The support function of an H-polytope in many directions is solved as one
block-diagonal LP: the problem separates per direction, so one solve gives
every optimum and costs far less than one LP call per direction.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import LossyMPCError

_OPTIONS = {"primal_feasibility_tolerance": 1e-9, "dual_feasibility_tolerance": 1e-9}


class LPError(LossyMPCError, RuntimeError):
    """An LP failed for a numerical reason (not infeasibility or unboundedness)."""


def linprog(*args: Any, **kwargs: Any) -> Any:
    """:func:`scipy.optimize.linprog`, imported on the first LP (scipy.optimize costs ~0.3 s
    to import; a campaign whose design comes from the cache solves none)."""
    from scipy.optimize import linprog as scipy_linprog

    return scipy_linprog(*args, **kwargs)


def _linprog(c: np.ndarray, A: Any, b: np.ndarray, bounds: Any = (None, None)) -> Any:
    """HiGHS, with a verdict of infeasibility confirmed without presolve.

    HiGHS' presolve reports some feasible, unbounded LPs as infeasible (or as "unbounded
    or infeasible"); that made the support of a non-empty unbounded polyhedron ``-inf``.
    """
    res = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs", options=_OPTIONS)
    if res.status in (2, 4):
        again = linprog(c, A_ub=A, b_ub=b, bounds=bounds, method="highs",
                        options={**_OPTIONS, "presolve": False})
        if again.status in (0, 2, 3):
            return again
    return res


def _feasible(A: np.ndarray, b: np.ndarray) -> bool:
    """Is ``A x <= b`` feasible? (Phase-one LP; settles HiGHS' "unbounded or infeasible".)"""
    n = A.shape[1]
    res = _linprog(np.zeros(n), A, b)
    if res.status in (0, 3):
        return True
    if res.status == 2:
        return False
    raise LPError(f"feasibility LP failed: {res.message}")


def support_lp(A: np.ndarray, b: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Support values ``max_{A x <= b} d'x`` for every row ``d`` of ``D``.

    Returns ``+inf`` for unbounded directions and ``-inf`` for every direction
    when the polytope is empty.
    """
    return support_points(A, b, D)[0]


def support_points(A: np.ndarray, b: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Support values and maximizers (rows; NaN where there is none) for every row of ``D``."""
    import scipy.sparse as sp

    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    k, n = D.shape
    if k == 0:
        return np.zeros(0), np.zeros((0, n))
    Ablk = sp.kron(sp.identity(k, format="csr"), sp.csr_matrix(A), format="csr")
    bblk = np.tile(b, k)
    res = _linprog(-D.ravel(), Ablk, bblk)
    if res.status == 0:
        X = res.x.reshape(k, n)
        return np.einsum("ij,ij->i", D, X), X
    if res.status == 2 or (res.status == 4 and not _feasible(A, b)):
        return np.full(k, -np.inf), np.full((k, n), np.nan)
    if res.status in (3, 4):
        # Some direction is unbounded: fall back to one LP per direction.
        out = np.empty(k)
        X = np.full((k, n), np.nan)
        for i, d in enumerate(D):
            r = _linprog(-d, A, b)
            if r.status == 0:
                out[i] = -r.fun
                X[i] = r.x
            elif r.status in (3, 4):  # feasible (checked above), so 4 means unbounded
                out[i] = np.inf
            else:
                raise LPError(f"support LP failed: {r.message}")
        return out, X
    raise LPError(f"support LP failed: {res.message}")


def support_duals(A: np.ndarray, b: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Support values of ``P = {x : A x <= b}`` in the rows of ``D`` and LP dual multipliers.

    Returns ``(h, Lam)`` with ``h`` of shape ``(k,)`` and ``Lam`` of shape ``(k, m)``
    (``m = len(b)``): ``Lam[q] >= 0`` with ``A' Lam[q] ≈ D[q]`` and ``Lam[q] @ b ≈ h[q]``
    (HiGHS' marginals of the one block LP). By weak duality ``h_{P(c)}(D[q]) <= Lam[q] @ c``
    for every ``c`` whenever ``A' Lam[q] = D[q]`` exactly, which is what makes the multipliers
    a reusable, certifiable bound (the policy iteration of ``policy.py``). Raises
    :class:`LPError` when some direction is unbounded or ``P`` is empty.
    """
    import scipy.sparse as sp

    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    k, n = D.shape
    m = len(b)
    if k == 0:
        return np.zeros(0), np.zeros((0, m))
    Ablk = sp.kron(sp.identity(k, format="csr"), sp.csr_matrix(A), format="csr")
    res = _linprog(-D.ravel(), Ablk, np.tile(b, k))
    if res.status != 0:
        raise LPError(f"support LP with multipliers failed: {res.message}")
    X = res.x.reshape(k, n)
    lam = np.maximum(-np.asarray(res.ineqlin.marginals, dtype=float), 0.0).reshape(k, m)
    return np.einsum("ij,ij->i", D, X), lam


def local_support_duals(
    A: np.ndarray, b: np.ndarray, D: np.ndarray, rows: np.ndarray, *, return_x: bool = False
) -> tuple[np.ndarray, ...]:
    """Like :func:`support_duals`, but query ``q`` sees only the constraints ``rows[q]``
    (an index array per query, e.g. the facets nearest to ``D[q]`` and the ``±e_i``).

    Dropping constraints enlarges the polytope, so each value is an upper bound on the true
    support and each multiplier (zero on the dropped rows) is dual feasible for the full
    system: the bounds stay sound, at a fraction of the LP size. With ``return_x`` the
    maximizers (``(k, n)``) come third.
    """
    import scipy.sparse as sp

    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    D = np.atleast_2d(np.asarray(D, dtype=float))
    k, n = D.shape
    m = len(b)
    if k == 0:
        return np.zeros(0), np.zeros((0, m))
    rows = np.asarray(rows)
    r = rows.shape[1]
    data = A[rows].reshape(k * r, n)
    ri = np.repeat(np.arange(k * r), n)
    ci = (np.arange(k)[:, None, None] * n + np.arange(n)[None, None, :]).repeat(r, axis=1)
    Ablk = sp.csr_matrix((data.ravel(), (ri, ci.ravel())), shape=(k * r, k * n))
    res = _linprog(-D.ravel(), Ablk, b[rows].ravel())
    if res.status != 0:
        raise LPError(f"support LP with multipliers failed: {res.message}")
    X = res.x.reshape(k, n)
    mu = np.maximum(-np.asarray(res.ineqlin.marginals, dtype=float), 0.0).reshape(k, r)
    lam = np.zeros((k, m))
    np.add.at(lam, (np.repeat(np.arange(k), r), rows.ravel()), mu.ravel())
    if return_x:
        return np.einsum("ij,ij->i", D, X), lam, X
    return np.einsum("ij,ij->i", D, X), lam


def chebyshev_ball(A: np.ndarray, b: np.ndarray, r_max: float = 1.0) -> tuple[np.ndarray, float]:
    """Centre and radius of the largest ball (capped at ``r_max``) inside ``A x <= b``.

    Radius ``-inf`` means the polytope is empty, ``0`` that it is flat (lower-dimensional),
    ``+inf`` (only with ``r_max = inf``) that it holds arbitrarily large balls.
    """
    m, n = A.shape
    norms = np.linalg.norm(A, axis=1)
    c = np.zeros(n + 1)
    c[-1] = -1.0
    Aub = np.hstack([A, norms[:, None]])
    # r >= 0: with a free radius the LP is always feasible and an empty polytope
    # came back as a ball of negative radius instead of being reported empty.
    bounds = [(None, None)] * n + [(0.0, r_max)]
    res = _linprog(c, Aub, b, bounds)
    if res.status == 2 or (res.status == 4 and not _feasible(A, b)):
        return np.full(n, np.nan), -np.inf
    if res.status in (3, 4):
        return np.full(n, np.nan), np.inf
    if res.status != 0:
        raise LPError(f"Chebyshev LP failed: {res.message}")
    return res.x[:n], float(res.x[-1])


def max_slack(A: np.ndarray, b: np.ndarray, i: int) -> float:
    """``max b_i - a_i'x`` over the polytope: zero means row ``i`` holds with equality.

    ``+inf`` when the slack is unbounded (the polytope is unbounded along ``-a_i``).
    """
    res = _linprog(A[i], A, b)
    if res.status in (3, 4) and _feasible(A, b):
        return np.inf
    if res.status != 0:
        raise LPError(f"slack LP failed: {res.message}")
    return float(b[i] - res.fun)
