"""Policy iteration on LP multipliers for template fixed points.

Costan, Gaubert, Goubault, Martel & Putot (CAV 2005); Gaubert, Goubault, Taly & Zennou
(ESOP 2007), "policy iteration for template polyhedra". The template map

    T(c)_i = max( floor_i, max_m h_{P(c)}(M_m' f_i) + r_{m,i} ),   P(c) = {x : F x <= c},

is bounded above by the max-affine map ``T_Λ(c) = max_m (Λ_m c + r_m)`` for any
multipliers ``Λ_m[i] >= 0`` with ``F' Λ_m[i] = M_m' f_i`` (weak LP duality: every
``x ∈ P(c)`` has ``f_i' M_m x = Λ_m[i] F x <= Λ_m[i] c``). Hence a fixed point of
``T_Λ`` is a post-fixed point of ``T``: the set ``P(c)`` is invariant. One round solves
the support LPs at the current ``c`` (one block LP, multipliers from HiGHS), then the
least fixed point of ``T_Λ`` exactly (Howard's policy iteration on the max: a few dense
linear solves); rounds repeat until ``c`` stops decreasing. Queries ``M_m' f_i`` that are
a multiple of a template row (the chains of :mod:`.directions`) take the exact multiplier
``||M_m' f_i|| e_j`` and never reach the LP.

A round whose multipliers admit no finite fixed point (the set is still far from
invariant) takes one ordinary value-iteration step ``c <- T(c)`` instead.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .lp import LPError, local_support_duals, support_duals

if TYPE_CHECKING:
    import scipy.sparse as sp


@dataclass
class PolicyResult:
    """Outcome of :func:`policy_fixed_point`: ``c`` post-fixed (``T(c) <= c``) when
    ``converged``; ``rounds`` LP rounds, ``lp_queries`` support LPs in all."""

    c: np.ndarray
    converged: bool
    rounds: int
    lp_queries: int
    seconds: float
    reason: str = ""
    policy: tuple | None = None  # (Lam, r) of the last multipliers, for a strict re-solve

    def strict(self, slack: np.ndarray) -> np.ndarray | None:
        """Fixed point of the last multipliers' map with offsets raised by ``slack``: then
        ``T(c) <= T_Λ(c) <= c - slack``, a strict margin that absorbs LP round-off."""
        if self.policy is None:
            return None
        Lam, r = self.policy
        rs = r + np.asarray(slack)[None, :]
        return _howard(Lam, rs, self.c)


def _exact_multipliers(F: np.ndarray, G: np.ndarray, tol: float = 1e-11):
    """For each query row ``g`` of ``G``: ``(j, s)`` with ``g = s F_j`` (``j = -1`` if none;
    ``s = 0, j = -2`` for a zero query)."""
    nF = np.linalg.norm(F, axis=1)
    nG = np.linalg.norm(G, axis=1)
    j = np.full(len(G), -1)
    s = np.zeros(len(G))
    zero = nG <= 1e-300
    j[zero] = -2
    nz = ~zero
    if np.any(nz):
        U = G[nz] / nG[nz, None]
        C = U @ (F / nF[:, None]).T
        best = np.argmax(C, axis=1)
        ok = C[np.arange(len(best)), best] >= 1.0 - tol
        idx = np.flatnonzero(nz)
        sel = idx[ok]
        diff = np.linalg.norm(U[ok] - F[best[ok]] / nF[best[ok], None], axis=1)
        good = diff <= 1e-8
        j[sel[good]] = best[ok][good]
        s[sel[good]] = nG[sel[good]] / nF[best[ok][good]]
    return j, s


def _howard(Lam: sp.csr_matrix, r: np.ndarray, c_hint: np.ndarray, max_iter: int = 100):
    """Least fixed point of ``c -> max_m (Lam_m c + r_m)`` by Howard's policy iteration on the
    max (``Lam`` sparse ``(M k, k) >= 0``, block ``m`` = rows ``m k .. m k + k - 1``; ``r``
    ``(M, k)``); None when a policy met has no finite fixed point (spectral radius >= 1)."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    M, k = r.shape
    rows = np.arange(k)
    vals = (Lam @ c_hint).reshape(M, k) + r
    sigma = np.argmax(vals, axis=0)
    scale = max(float(np.max(np.abs(r))), float(np.max(np.abs(c_hint))), 1e-300)
    eye = sp.identity(k, format="csc")
    c = None
    for _ in range(max_iter):
        Ls = Lam[sigma * k + rows]
        rs = r[sigma, rows]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                c_new = spla.spsolve((eye - Ls).tocsc(), rs)
            except RuntimeError:
                return None
        if not np.all(np.isfinite(c_new)) or np.max(np.abs(c_new)) > 1e12 * scale:
            return None
        # a stable policy has (I - Ls)^{-1} = sum Ls^j >= 0
        if np.any(c_new < min(0.0, float(np.min(r))) - 1e-9 * scale):
            return None
        c = c_new
        vals = (Lam @ c).reshape(M, k) + r
        cur = vals[sigma, rows]
        better = vals.max(axis=0) > cur + 1e-12 * scale
        if not np.any(better):
            return c
        sigma = np.where(better, np.argmax(vals, axis=0), sigma)
    return c


def _make_solver(F: np.ndarray, Q: np.ndarray, local_rows: int | None):
    """Support-LP multipliers at ``c`` for the queries ``Q`` (all rows or the nearest ones)."""
    k, n = F.shape
    if local_rows is None or local_rows + 2 * n >= k or len(Q) == 0:
        return lambda c: _robust_duals(F, c, Q)
    Fu = F / np.linalg.norm(F, axis=1, keepdims=True)
    Qu = Q / np.linalg.norm(Q, axis=1, keepdims=True)
    near = np.argsort(-(Qu @ Fu.T), axis=1)[:, :local_rows]
    E = np.vstack([np.eye(n), -np.eye(n)])
    axes = [int(i) for i in np.flatnonzero(np.max(Fu @ E.T, axis=1) >= 1 - 1e-12)]
    rows = [np.unique(np.concatenate([nr, axes])) for nr in near]
    width = max(len(x) for x in rows)
    # pad with repeats of the first row (a duplicate constraint changes nothing)
    R = np.array([np.concatenate([x, np.full(width - len(x), x[0])]) for x in rows], dtype=int)

    cache = _BasisCache(F, Q, R)

    def solve(c: np.ndarray) -> np.ndarray:
        lam = np.zeros((len(Q), k))
        keep = cache.reuse(c, lam)
        todo = np.flatnonzero(~keep)
        if len(todo):
            try:
                _, lt, X = local_support_duals(F, c, Q[todo], R[todo], return_x=True)
                cache.store(todo, c, lt, X)
            except LPError:  # HiGHS gave up on the small LPs: all rows, one LP per query
                lt = _robust_duals(F, c, Q[todo])
            lam[todo] = lt
        return lam

    return solve


class _BasisCache:
    """Optimal bases of the local support LPs, reused while they stay optimal.

    A basis ``B`` (n rows) with multiplier ``μ = F_B'^{-1} g >= 0`` is optimal at ``c`` iff
    its vertex ``x = F_B^{-1} c_B`` satisfies the query's rows; ``μ`` does not depend on
    ``c``, so between policy rounds most queries need no LP (simplex warm start by hand).
    """

    def __init__(self, F: np.ndarray, Q: np.ndarray, R: np.ndarray) -> None:
        self.F, self.Q, self.R = F, Q, R
        n = F.shape[1]
        self.B = np.zeros((len(Q), n), dtype=int)
        self.mu = np.zeros((len(Q), n))
        self.ok = np.zeros(len(Q), dtype=bool)
        self.FB_inv = np.zeros((len(Q), n, n))

    def store(self, idx: np.ndarray, c: np.ndarray, lam: np.ndarray, X: np.ndarray) -> None:
        F, n = self.F, self.F.shape[1]
        scale = max(1.0, float(np.max(np.abs(c))))
        for q, lq, x in zip(idx, lam, X, strict=True):
            rows = self.R[q]
            slack = c[rows] - F[rows] @ x
            tight = np.unique(rows[slack <= 1e-9 * scale])
            order = tight[np.argsort(-lq[tight])]
            chosen: list[int] = []
            for j in order:
                trial = F[chosen + [int(j)]]
                if np.linalg.matrix_rank(trial, tol=1e-9) == len(chosen) + 1:
                    chosen.append(int(j))
                if len(chosen) == n:
                    break
            self.ok[q] = False
            if len(chosen) < n:
                continue
            FB = F[chosen]
            try:
                inv = np.linalg.inv(FB)
            except np.linalg.LinAlgError:
                continue
            mu = inv.T @ self.Q[q]
            if np.min(mu) < -1e-10 * max(1.0, float(np.max(np.abs(mu)))):
                continue
            self.B[q], self.mu[q], self.FB_inv[q], self.ok[q] = chosen, np.maximum(mu, 0), inv, True

    def reuse(self, c: np.ndarray, lam: np.ndarray) -> np.ndarray:
        """Fill ``lam`` for the queries whose stored basis is still optimal at ``c``."""
        keep = self.ok.copy()
        idx = np.flatnonzero(keep)
        if len(idx) == 0:
            return keep
        x = np.einsum("qij,qj->qi", self.FB_inv[idx], c[self.B[idx]])
        F = self.F
        scale = max(1.0, float(np.max(np.abs(c))))
        Rq = self.R[idx]
        viol = np.einsum("qrj,qj->qr", F[Rq], x) - c[Rq]
        good = np.max(viol, axis=1) <= 1e-9 * scale
        keep[idx[~good]] = False
        gi = idx[good]
        for q in gi:
            lam[q, self.B[q]] = self.mu[q]
        return keep


def _robust_duals(F: np.ndarray, c: np.ndarray, Q: np.ndarray) -> np.ndarray:
    try:
        return support_duals(F, c, Q)[1]
    except LPError:
        return np.vstack([support_duals(F, c, q[None, :])[1] for q in Q])


def policy_fixed_point(
    F: np.ndarray,
    maps: list[np.ndarray],
    offsets: np.ndarray,
    c0: np.ndarray,
    *,
    floor: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_rounds: int = 60,
    growth_limit: float = 1e7,
    local_rows: int | None = 32,
) -> PolicyResult:
    """A post-fixed point ``c`` of the template map (module docstring), near its least one.

    Parameters
    ----------
    F : (k, n) template rows; ``P(c) = {x : F x <= c}`` must be bounded (include ``±e_i``).
    maps : list of M (n, n) arrays.
    offsets : (M, k) array, ``r_{m,i} = h_{R_m}(f_i)``.
    c0 : (k,) start (any; a value near the fixed point saves rounds).
    floor : (k,) lower bound the result must keep (e.g. the support of a start set).
    rtol : relative decrease below which the rounds stop.
    local_rows : each support LP sees only this many template rows nearest to its query
        (plus ``±e_i`` when present), a sound upper bound (:func:`local_support_duals`);
        ``None`` uses every row.
    max_rounds : LP rounds at most; growth_limit: stop (not converged) once ``c`` exceeds
        this factor of its start.
    """
    import scipy.sparse as sp

    t0 = time.perf_counter()
    F = np.asarray(F, dtype=float)
    k = F.shape[0]
    Mn = len(maps)
    offsets = np.atleast_2d(np.asarray(offsets, dtype=float))
    G = np.vstack([F @ M for M in maps])
    jx, sx = _exact_multipliers(F, G)
    lp_rows = np.flatnonzero(jx == -1)
    ex = np.flatnonzero(jx >= 0)
    Lam_fixed = sp.csr_matrix((sx[ex], (ex, jx[ex])), shape=(Mn * k, k))
    solve = _make_solver(F, G[lp_rows], local_rows)
    r = offsets.copy()
    if floor is not None:
        r = np.vstack([r, floor])
    c = np.maximum(np.asarray(c0, dtype=float), r.max(axis=0))
    scale0 = max(float(np.max(np.abs(c))), 1e-300)
    queries = 0
    best = None  # the least post-fixed point found so far
    last = None  # (Lam, r, fixed point) of the last multipliers with a finite fixed point
    for rnd in range(1, max_rounds + 1):
        Lam = Lam_fixed
        if len(lp_rows):
            try:
                lam = solve(c)
            except LPError as exc:
                return PolicyResult(c, False, rnd, queries, time.perf_counter() - t0, str(exc))
            queries += len(lp_rows)
            lam[lam < 1e-14 * max(1.0, float(np.max(lam)))] = 0.0
            Lam = Lam_fixed + sp.csr_matrix(
                (lam[lam > 0], (lp_rows[np.nonzero(lam)[0]], np.nonzero(lam)[1])),
                shape=(Mn * k, k))
        if floor is not None:
            Lam = sp.vstack([Lam, sp.csr_matrix((k, k))], format="csr")
        Tc = ((Lam @ c).reshape(-1, k) + r).max(axis=0)
        cf = _howard(Lam.tocsr(), r, np.maximum(Tc, c))
        if cf is None:
            if best is not None:  # keep the post-fixed point already found
                return PolicyResult(last[2], True, rnd, queries, time.perf_counter() - t0,
                                    "multipliers at the last point admit no smaller fixed point",
                                    policy=last[:2])
            # multipliers at c admit no finite fixed point yet: one value-iteration step
            c = np.maximum(Tc, c) * (1 + 1e-3) + 1e-9 * scale0
            top = float(np.max(np.abs(c)))
            if not np.isfinite(top) or top > growth_limit * scale0:
                return PolicyResult(c, False, rnd, queries, time.perf_counter() - t0,
                                    f"the set grew by a factor {top / scale0:.3g}")
            continue
        top = max(float(np.max(np.abs(cf))), 1e-300)
        if top > growth_limit * scale0:
            return PolicyResult(cf, False, rnd, queries, time.perf_counter() - t0,
                                f"the set grew by a factor {top / scale0:.3g}")
        # cf is a fixed point of T_Λ >= T, so post-fixed for T; so is the meet of two
        # post-fixed points of a monotone map
        new = cf if best is None else np.minimum(best, cf)
        if best is not None and np.max(best - new) <= rtol * top:
            return PolicyResult(cf, True, rnd, queries, time.perf_counter() - t0,
                                policy=(Lam.tocsr(), r))
        best = new
        last = (Lam.tocsr(), r, cf)
        c = new
    if best is not None:
        return PolicyResult(last[2], True, max_rounds, queries, time.perf_counter() - t0,
                            "round budget reached (post-fixed, maybe not least)",
                            policy=last[:2])
    return PolicyResult(c, False, max_rounds, queries, time.perf_counter() - t0,
                        f"no invariant template set within {max_rounds} LP rounds")


def proven_bounds(
    F: np.ndarray, c: np.ndarray, G: np.ndarray, local_rows: int | None = 96
) -> np.ndarray:
    """Upper bounds on ``h_{P(c)}(g)``, ``P(c) = {x : F x <= c}``, for every row ``g`` of ``G``,
    each proven by weak LP duality in any dimension.

    Every query gets a multiplier ``λ >= 0``: the exact one ``s e_j`` when ``g = s f_j`` (a
    chain of the adapted template), else the dual of a support LP at ``c`` (restricted to the
    ``local_rows`` nearest rows and ``±e_i``, or all rows with ``None``). The bound is
    ``λ'c + ||F'λ - g||_2 R`` with ``R >= max ||x||_2`` over ``P(c)`` read off the ``±e_i``
    rows (by LP when the template lacks them), so it holds whatever solver produced ``λ``:
    round-off or a restricted LP only loosen it.
    """
    from .template import _radius_bound

    F = np.asarray(F, dtype=float)
    G = np.atleast_2d(np.asarray(G, dtype=float))
    jx, sx = _exact_multipliers(F, G)
    Lam = np.zeros((len(G), F.shape[0]))
    ex = np.flatnonzero(jx >= 0)
    Lam[ex, jx[ex]] = sx[ex]
    rest = np.flatnonzero(jx == -1)
    if len(rest):
        Lam[rest] = _make_solver(F, G[rest], local_rows)(c)
    R = _radius_bound(F, c)
    return Lam @ c + np.linalg.norm(Lam @ F - G, axis=1) * R


def multiplier_margins(
    F: np.ndarray, c: np.ndarray, maps: list[np.ndarray], offsets: np.ndarray,
    floor: np.ndarray | None = None,
) -> np.ndarray:
    """``c_i - max_m (bound_{m,i} + r_{m,i})`` with every bound proven by LP duality
    (:func:`proven_bounds`, multipliers recomputed at ``c``). ``margin >= 0`` for every entry
    proves ``M_m P(c) ⊕ R_m ⊆ P(c)`` for every ``m`` (and that ``P(c)`` contains the set
    whose support is ``floor``)."""
    k = F.shape[0]
    G = np.vstack([F @ M for M in maps])
    bound = proven_bounds(F, c, G, 64)
    need = np.max(bound.reshape(len(maps), k) + np.atleast_2d(offsets), axis=0)
    if floor is not None:
        need = np.maximum(need, floor)
    return c - need
