"""The mRPI outer bound as a zonotope, in any dimension: Raković et al. (2005) on generators.

For ``x+ = Φ x + w``, ``w ∈ W = c_W + <G_W>`` (a box, a zonotope, or ``B·box``), the truncated
sum ``F_s = ⊕_{i<s} Φ^i W`` is a zonotope with generator blocks ``G_i = Φ^i G_W``. Raković
et al. scale it by ``(1-α)^{-1}`` where ``Φ^s W ⊆ α W``; here the same argument is written on
generators, which also covers a flat ``W`` and makes the certificate an explicit matrix:

* the first ``k`` blocks span R^n (``k = 1`` for a full-dimensional W); ``Φ^s G_W`` is written
  as ``Σ_{i<k} G_i Γ_i`` (least-norm solution);
* block weights ``1 <= λ_0 <= ... <= λ_{s-1} = Λ`` solve the recursion below, and
  ``Z = c_Z + <[λ_0 G_0, ..., λ_{s-1} G_{s-1}]>`` with ``c_Z = (I - Φ)^{-1} c_W``;
* the generators of ``Φ Z ⊕ W`` are then ``Z``'s generators times a matrix ``Γ`` with every
  row's absolute sum ``<= 1 - μ`` (block ``i+1`` copies ``Φ·`` block ``i``; the last block
  goes back to the first ``k`` through ``Γ_i``; ``W`` is ``1/λ_0`` times block 0), so
  ``Φ Z ⊕ W ⊆ Z``: a zonotope containment proved by :func:`zonotope_containment_margin`.

Since every weight is at most ``Λ``, ``F_∞ ⊆ Z ⊆ Λ F_s ⊆ Λ F_∞``: the support function of Z is
within the factor ``Λ`` of the minimal RPI set's in *every* direction (a polytope with a few
thousand facets cannot do that above four states, see benchmarks/mrpi-random-directions.md).
The support function of Z is exact and costs one matrix product; its H-representation is not
computed (a zonotope with ``n·s`` generators has up to ``2 C(n·s, n-1)`` facets).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np

from .invariant import InvariantSet, as_zonotope
from .template import Certificate, NoInvariantSetError
from .zonotope import Zonotope

if TYPE_CHECKING:
    import scipy.sparse as sp

_EPS = np.finfo(float).eps


def zonotope_containment_margin(
    c_H: np.ndarray, H: np.ndarray, c_G: np.ndarray, G: np.ndarray, Gamma: Any
) -> float:
    """Proof margin of ``c_H + <H> ⊆ c_G + <G>`` given a generator map ``Γ``.

    With ``H = G Γ + E``: ``c_H + <H> ⊆ c_G + (ρ + e/σ) <G>``, ``ρ`` the largest absolute row
    sum of ``Γ``, ``e = ||c_H - c_G||_2 + Σ_j ||E_j||_2`` (plus a bound on the rounding of this
    very computation) and ``σ`` the smallest singular value of ``G`` (``<G>`` contains the ball
    of radius ``σ``). The margin ``1 - ρ - e/σ >= 0`` proves the containment.

    Parameters
    ----------
    c_H, H : (n,), (n, q) arrays
        Centre and generators of the inner zonotope.
    c_G, G : (n,), (n, m) arrays
        Centre and generators of the outer zonotope; ``G`` must have rank n.
    Gamma : (m, q) array or sparse matrix
        Claimed map with ``H ≈ G Γ``.

    Returns
    -------
    float
        ``1 - ρ - e/σ`` (dimensionless; ``-inf`` when ``G`` has rank < n).
    """
    import scipy.sparse as sp

    Gam = sp.csr_matrix(Gamma)
    H = np.asarray(H, dtype=float)
    G = np.asarray(G, dtype=float)
    n, m = G.shape
    if Gam.shape != (m, H.shape[1]):
        raise ValueError(f"Gamma must be {m}x{H.shape[1]}, got {Gam.shape[0]}x{Gam.shape[1]}")
    sigma = float(np.linalg.svd(G, compute_uv=False)[-1]) if m >= n else 0.0
    sigma *= 1.0 - 1e-12 * n  # rounding of the SVD itself
    if sigma <= 0.0:
        return -np.inf
    rho = float(np.max(abs(Gam).sum(axis=1))) if Gam.nnz else 0.0
    GGam = np.asarray((Gam.T @ G.T).T)
    E = H - GGam
    absGG = np.asarray((abs(Gam).T @ np.abs(G).T).T)
    # floating-point error of forming G Γ and H - G Γ (Higham's bound, generous)
    rnd = (Gam.getnnz(axis=0).max(initial=0) + 2) * _EPS * (absGG + np.abs(H))
    e = float(np.linalg.norm(np.asarray(c_H, float) - np.asarray(c_G, float)))
    e += float(np.linalg.norm(E, axis=0).sum() + np.linalg.norm(rnd, axis=0).sum())
    return 1.0 - rho - e / sigma


def _weights(r: np.ndarray, s: int, q: float) -> np.ndarray | None:
    """Block weights ``λ_0..λ_{s-1}`` (None when the recursion has no solution yet).

    Rows of ``Γ`` in block ``i < k``: ``λ_{i-1}/λ_i + (Λ/λ_i) r_i <= q`` (``λ_{-1} = 1``: W's
    generators); in block ``i >= k``: ``λ_{i-1}/λ_i <= q``. Taking equality,
    ``λ_i = (λ_{i-1} + Λ r_i)/q`` then ``λ_i = λ_{i-1}/q``, and ``Λ = λ_{s-1}`` solves a linear
    equation."""
    k = len(r)
    a = q ** (-k)
    b = float(sum(r[i] * q ** (-(k - i)) for i in range(k)))
    c = q ** (-(s - k))
    if c * b >= 1.0:
        return None
    Lam = c * a / (1.0 - c * b)
    lam = np.empty(s)
    prev = 1.0
    for i in range(s):
        lam[i] = (prev + Lam * r[i]) / q if i < k else prev / q
        prev = lam[i]
    return lam


def mrpi_zonotope(
    Phi: Any,
    W: Any,
    eps: float = 1e-3,
    *,
    rel_eps: float | None = None,
    s_max: int = 10000,
    mu: float = 1e-9,
) -> InvariantSet:
    """Certified RPI outer bound of the minimal RPI set of ``x+ = Φ x + w`` as a zonotope.

    See the module docstring for the construction. ``s`` (terms of the truncated sum) is the
    smallest with ``Z ⊆ F_∞ ⊕ eps·B_∞`` (from ``h_Z <= Λ h_{F_∞}``) and, when ``rel_eps`` is
    given, ``Λ <= 1 + rel_eps``: then ``h_Z(d) <= (1 + rel_eps) h_{F_∞}(d)`` for every ``d``.

    Parameters
    ----------
    Phi : (n, n) array_like
        Closed-loop matrix ``A + B K`` (lossympc's sign: ``u = K x``); spectral radius < 1.
    W : set
        Zonotopic disturbance set in R^n, units of x: a box :class:`Polytope`, a
        :class:`Zonotope`, or a :class:`LinearSum` of them (e.g. ``B·box``). Its generators
        and those of ``Φ W, ..., Φ^{n-1} W`` must span R^n (every mode is excited).
    eps : float
        Absolute accuracy (units of x) of the outer bound.
    rel_eps : float, optional
        Relative accuracy in every direction (e.g. 0.02 for 2 %).
    s_max : int
        Largest number of terms of the truncated sum.
    mu : float
        Strict row margin of the generator map (absorbs rounding; inflates Z by about
        ``(1 - mu)^{-s}``, so accuracies below about ``s·mu`` of the set's size are out of
        reach).

    Returns
    -------
    InvariantSet
        ``.set`` a :class:`Zonotope`; ``.certificate`` the proof margin of
        ``Φ Z ⊕ W ⊆ Z`` (:func:`zonotope_containment_margin`, method "zonotope generator
        map"); ``.info`` ``s``, ``blocks`` (k), ``ratio_bound`` (Λ), ``eps_achieved`` (a bound
        on ``max_j h_Z(±e_j) - h_{F_∞}(±e_j)``), ``eps_relative`` (``Λ - 1``), ``generators``.

    Raises
    ------
    NoInvariantSetError
        When Φ has spectral radius >= 1, ``W`` leaves a mode unexcited, or the accuracy is not
        reached within ``s_max`` terms.
    ValueError
        When ``W`` is not a zonotope, or an accuracy is not positive.
    """
    t0 = time.perf_counter()
    Phi = np.atleast_2d(np.asarray(Phi, dtype=float))
    n = Phi.shape[0]
    if Phi.shape != (n, n) or not np.all(np.isfinite(Phi)):
        raise ValueError(f"Phi must be a finite square matrix, got shape {Phi.shape}")
    if not eps > 0 or (rel_eps is not None and not rel_eps > 0):
        raise ValueError(f"eps and rel_eps must be positive, got {eps} and {rel_eps}")
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    if rho >= 1.0:
        raise NoInvariantSetError(
            f"mRPI: the closed loop has spectral radius {rho:.4f} >= 1; no bounded RPI set"
            " exists; use a stabilizing gain"
        )
    Wz = as_zonotope(W)
    if Wz is None or Wz.dim != n:
        raise ValueError(
            "mRPI (zonotope form): W must be an n-D zonotope (a box Polytope, a Zonotope or a"
            " LinearSum of them such as B·box); use form='polytope' for other sets"
        )
    GW = Wz.G
    p = GW.shape[1]
    cZ = np.linalg.solve(np.eye(n) - Phi, Wz.c)
    blocks = [GW]
    k = 0
    if p:
        for k in range(1, n + 1):
            if np.linalg.matrix_rank(np.hstack(blocks), tol=1e-12 * np.abs(GW).max()) == n:
                break
            blocks.append(Phi @ blocks[-1])
        else:
            k = 0
    if k == 0:
        raise NoInvariantSetError(
            "mRPI (zonotope form): W does not excite every mode of Φ (W, Φ W, ..., Φ^{n-1} W"
            " do not span R^n), so the minimal RPI set is flat; use form='polytope'"
        )
    basis_pinv = np.linalg.pinv(np.hstack(blocks))
    q = 1.0 - mu
    h_sum = np.abs(np.hstack(blocks[:k])).sum(axis=1)  # h_{F_s}(e_j) (= h(-e_j)), s terms
    s, lam, Gam_k = k, None, None
    Gs = Phi @ blocks[-1]
    while True:
        Gam_k = basis_pinv @ Gs  # Φ^s G_W = Σ_{i<k} G_i Γ_i
        r = np.abs(Gam_k).sum(axis=1).reshape(k, p).max(axis=1)
        lam = _weights(r, s, q)
        if lam is not None:
            Lam = float(lam[-1])
            ok_abs = (Lam - 1.0) * float(np.max(h_sum)) <= eps
            ok_rel = rel_eps is None or Lam - 1.0 <= rel_eps
            if ok_abs and ok_rel:
                break
        if s >= s_max:
            raise NoInvariantSetError(
                f"mRPI (zonotope form): eps = {eps}"
                + (f", rel_eps = {rel_eps}" if rel_eps is not None else "")
                + f" not reached within s = {s_max} terms (spectral radius {rho:.4f}); ask for"
                " a larger eps or raise s_max"
            )
        blocks.append(Gs)
        h_sum = h_sum + np.abs(Gs).sum(axis=1)
        Gs = Phi @ Gs
        s += 1
    G = np.hstack([lam[i] * blocks[i] for i in range(s)])
    Gamma = _generator_map(lam, Gam_k, k, p, s)
    H = np.hstack([Phi @ G, GW])
    margin = zonotope_containment_margin(Phi @ cZ + Wz.c, H, cZ, G, Gamma)
    if margin < 0.0:
        if mu < 1e-6:  # rounding beat the strict margin: a larger one costs ~s·mu in size
            return mrpi_zonotope(Phi, W, eps, rel_eps=rel_eps, s_max=s_max, mu=100 * mu)
        raise NoInvariantSetError(
            f"mRPI (zonotope form): the generator map could not prove Φ Z ⊕ W ⊆ Z (margin"
            f" {margin:.2e}: rounding dominates; Φ is too ill-conditioned for this method);"
            " use form='polytope'"
        )
    Z = Zonotope(cZ, G)
    hb = np.abs(G).sum(axis=1)  # h_{Z - c}(±e_j): Z - c ⊆ Λ (F_∞ - c)
    Lam = float(lam[-1])
    cert = Certificate(
        "mRPI", margin, margin, s, time.perf_counter() - t0, 1, G.shape[1],
        "zonotope generator map",
        note="Φ Z ⊕ W ⊆ Z: generators of Φ Z ⊕ W = Z's generators × Γ, ||Γ||_∞ <= 1 - margin"
             " (rounding residual included); n_facets counts generators",
    )
    info = {
        "method": "rakovic2005 zonotope", "s": s, "blocks": k, "ratio_bound": Lam,
        "eps_requested": eps, "rel_eps_requested": rel_eps,
        "eps_achieved": float((1.0 - 1.0 / Lam) * np.max(hb)), "eps_relative": Lam - 1.0,
        "generators": G.shape[1],
        "eps_note": "F_∞ ⊆ Z ⊆ ratio_bound·F_∞: every direction within eps_relative",
    }
    return InvariantSet(Z, cert, info)


def _generator_map(lam: np.ndarray, Gam_k: np.ndarray, k: int, p: int, s: int) -> sp.csr_matrix:
    """``Γ`` (s p × (s p + p)): columns are the generators of ``Φ Z ⊕ W`` (``Φ·`` block
    ``0..s-1``, then W's), rows Z's generator blocks."""
    import scipy.sparse as sp

    rows, cols, vals = [], [], []
    eye = np.arange(p)
    for i in range(s - 1):  # Φ λ_i G_i = (λ_i / λ_{i+1}) · (λ_{i+1} G_{i+1})
        rows.append((i + 1) * p + eye)
        cols.append(i * p + eye)
        vals.append(np.full(p, lam[i] / lam[i + 1]))
    Lam = lam[-1]
    for i in range(k):  # Φ λ_{s-1} G_{s-1} = Σ_i (Λ/λ_i) (λ_i G_i) Γ_i
        blk = (Lam / lam[i]) * Gam_k[i * p:(i + 1) * p]
        rr, cc = np.nonzero(blk)
        rows.append(i * p + rr)
        cols.append((s - 1) * p + cc)
        vals.append(blk[rr, cc])
    rows.append(eye)  # W = (1/λ_0) (λ_0 G_0)
    cols.append(s * p + eye)
    vals.append(np.full(p, 1.0 / lam[0]))
    return sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                         shape=(s * p, (s + 1) * p))
