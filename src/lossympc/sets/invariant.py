"""Certified invariant sets: mRPI (Raković et al. 2005), maximal positively
invariant (Gilbert–Tan), GRPI (Algorithm 1), the error bound E and the ERPI set
(Algorithm 2).

Every function returns an :class:`InvariantSet`: a polytope plus a
:class:`~lossympc.sets.template.Certificate` whose margin is an LP check that
every map of the algorithm sends the set into itself (or, for E, that every
reachable error set lies inside). Where no invariant set exists the functions
raise :class:`~lossympc.sets.template.NoInvariantSetError` after bounded work.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .adaptive import adaptive_fixed_point, default_cap
from .directions import unit_rows
from .lp import support_lp
from .policy import proven_bounds
from .polytope import Polytope
from .support import LinearSum, support
from .template import (
    Certificate,
    NoInvariantSetError,
    default_directions,
    merge_directions,
    precheck_maps,
    proven_support,
    template_fixed_point,
    template_support,
)
from .zonotope import Zonotope


@dataclass(frozen=True)
class InvariantSet:
    """A set with the evidence of its property."""

    set: Polytope
    certificate: Certificate
    info: dict = field(default_factory=dict)


def _with_vertices(P: Polytope) -> Polytope:
    """Enumerate vertices once in low dimension so later support queries are exact and cheap
    (straight from Qhull when the origin is interior, the case of every template set here)."""
    from scipy.spatial import HalfspaceIntersection, QhullError

    if P.dim > 3:
        return P
    if P.dim >= 2 and np.min(P.b) > 1e-12 * max(1.0, float(np.max(np.abs(P.b)))):
        try:
            V = HalfspaceIntersection(np.hstack([P.A, -P.b[:, None]]), np.zeros(P.dim))
            if np.all(np.isfinite(V.intersections)):
                return Polytope(P.A, P.b, _vertices=V.intersections)
        except QhullError:
            pass
    P.vertices  # noqa: B018 - cached on the object
    return P


def _planar():
    from . import planar  # imported lazily: planar.py builds InvariantSet from this module

    return planar


def _mpow(M: np.ndarray, k: int) -> np.ndarray:
    return np.linalg.matrix_power(M, k)


def _template(n: int, directions: np.ndarray | None, extra: np.ndarray | None) -> np.ndarray:
    F = default_directions(n) if directions is None else np.asarray(directions, dtype=float)
    return merge_directions(F, extra)


def _phase_maps(
    A1: np.ndarray, A2: np.ndarray, W1: Any, W2: Any, alphas: range, betas: range
) -> list[tuple[np.ndarray, LinearSum]]:
    """``(A2^b A1^a, ⊕_{i<a} A2^b A1^i W1 ⊕ ⊕_{j<b} A2^j W2)`` for every (a, b) (2.14)."""
    n = A1.shape[0]
    out = []
    for a in alphas:
        for b in betas:
            A2b = _mpow(A2, b)
            terms = [(A2b @ _mpow(A1, i), W1) for i in range(a)]
            terms += [(_mpow(A2, j), W2) for j in range(b)]
            out.append((A2b @ _mpow(A1, a), LinearSum(terms, dim=n)))
    return out


def _offsets(F: np.ndarray, branches: list[tuple[np.ndarray, Any]]) -> np.ndarray:
    return np.vstack([support(R, F) for _, R in branches])


def _start(F: np.ndarray, branches: list[tuple[np.ndarray, Any]], O0: Any | None) -> np.ndarray:
    """Template offsets of ``co{O_0 ∪ M_m O_0 ⊕ R_m}`` (exact)."""
    offs = _offsets(F, branches)
    if O0 is None:
        return offs.max(axis=0)
    if isinstance(O0, Polytope) and O0.dim <= 3:
        O0 = _with_vertices(O0)  # one Qhull call instead of an LP per map
    h = np.vstack([support(O0, F @ M) for M, _ in branches])
    # the fixed point must contain O_0 itself (e.g. an initial estimation error)
    return np.maximum(np.max(h + offs, axis=0), support(O0, F))


def _run(
    name: str,
    branches: list[tuple[np.ndarray, Any]],
    F: np.ndarray,
    O0: Any | None,
    info: dict,
    labels: list[str] | None = None,
    **kw: Any,
) -> InvariantSet:
    """Up to three states: value iteration on the given template (exact vertices). Above:
    the given directions plus directions adapted to the maps, policy iteration on LP
    multipliers, multiplier certificate (:mod:`.adaptive`)."""
    maps = [M for M, _ in branches]
    if F.shape[1] <= 3:
        offs = _offsets(F, branches)
        c0 = _start(F, branches, O0)
        res = template_fixed_point(F, maps, offs, c0, name=name, labels=labels, **kw)
        method = "template value iteration"
    else:
        res = adaptive_fixed_point(
            name, branches, F, O0=O0, rtol=max(kw.get("rtol", 1e-9), 1e-6),
            certify=kw.get("certify", True),
            hint="add template directions (directions=...), change the gains or the dropout"
                 " bounds",
        )
        method = "adapted template, policy iteration on LP multipliers"
    P = _with_vertices(Polytope(res.F, res.c))
    return InvariantSet(P, res.certificate, {**info, "template_directions": len(res.F),
                                             "method": method})


# --------------------------------------------------------------------- GRPI
def grpi(
    A1: np.ndarray,
    A2: np.ndarray,
    W1: Any,
    W2: Any,
    tau: int,
    T: int,
    O0: Any | None = None,
    *,
    directions: np.ndarray | None = None,
    extra_directions: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_iter: int = 5000,
    certify: bool = True,
) -> InvariantSet:
    """Algorithm 1: the GRPI set of ``e+ = A_sigma e + w_sigma`` under Assumption 1.

    Phase maps ``A2^b A1^a`` with ``a in Θ1 = {tau..2tau-1}``, ``b in Θ2 = {0..T}``.
    ``O0`` defaults to ``Λ = co{⊕_{j<b} A2^j W2 : b <= T}`` (dropouts before the
    first phase; contains ``{0}``), the thesis' first choice; any other start set
    (e.g. containing an initial estimation error) may be given.
    Template (``directions``, default :func:`default_directions`, plus
    ``extra_directions``): up to three states the set is the template fixed point in exactly
    these normals; from four states they are "at least these": the engine adds ``±e_i``, a
    Lyapunov basis and the chains ``f -> M'f`` of the phase maps (:mod:`.adaptive`), so the
    returned polytope has more rows. Shapes: ``A1``, ``A2`` (n, n); sets of dimension n.
    Raises :class:`NoInvariantSetError` naming a phase map (or product of two) with spectral
    radius >= 1 when that proves no set exists, else saying the template did not converge.

    Parameters
    ----------
    A1 : (n, n) array_like
        Error matrix on a received step, ``A + L C`` (lossympc's sign).
    A2 : (n, n) array_like
        Error matrix on a lost step, ``A``.
    W1, W2 : set
        Disturbance of the error on a received step (``W ⊕ L V``) and on a lost step (``W``).
    tau, T : int
        Design bounds of the sensor link (Assumption 1, in steps): every received run has at
        least ``tau`` packets, every dropout run at most ``T``.
    O0 : set, optional
        Start set (default ``Λ``).
    directions, extra_directions : (k, n) array_like, optional
        Template normals (see above).
    rtol, max_iter : float, int
        Convergence tolerance and iteration budget of the fixed point.
    certify : bool
        Run the LP certificate (``False`` only for screening).

    Returns
    -------
    InvariantSet
        The GRPI set O with its certificate (every phase map sends O into itself).

    Raises
    ------
    NoInvariantSetError
        See above.
    """
    _check_dwell(tau, T, "sensor")
    A1, A2 = np.atleast_2d(A1), np.atleast_2d(A2)
    n = A1.shape[0]
    F = _template(n, directions, extra_directions)
    labels = [f"A^{b} (A+LC)^{a} (α={a} receptions, β={b} dropouts)"
              for a in range(tau, 2 * tau) for b in range(T + 1)]
    precheck_maps([_mpow(A2, b) @ _mpow(A1, a) for a in range(tau, 2 * tau) for b in range(T + 1)],
                  "GRPI O", labels)  # decide non-existence before any set work
    branches = _phase_maps(A1, A2, W1, W2, range(tau, 2 * tau), range(0, T + 1))
    if O0 is None:
        O0 = _lambda_set(A2, W2, T, n, F)
    return _run("GRPI O", branches, F, O0, {"tau": tau, "T": T}, labels, rtol=rtol,
                max_iter=max_iter, certify=certify)


def _lambda_set(A2: np.ndarray, W2: Any, T: int, n: int, F: np.ndarray) -> Polytope:
    """``Λ = co{ ⊕_{j<b} A2^j W2 : b = 0..T }`` as its exact template outer bound."""
    h = np.zeros(len(F))
    for b in range(T + 1):
        if b:
            h = np.maximum(h, support(LinearSum([(_mpow(A2, j), W2) for j in range(b)], n), F))
    return _with_vertices(Polytope(F, h))


def _check_dwell(tau: int, T: int, which: str) -> None:
    if int(tau) != tau or tau < 1:
        raise ValueError(f"{which} channel: tau must be an integer >= 1, got {tau}")
    if int(T) != T or T < 0:
        raise ValueError(f"{which} channel: T must be an integer >= 0, got {T}")


# ------------------------------------------------------------- error bound E
def error_bound(
    O: Polytope,
    A1: np.ndarray,
    A2: np.ndarray,
    W1: Any,
    W2: Any,
    tau: int,
    T: int,
    *,
    directions: np.ndarray | None = None,
    certify: bool = True,
) -> InvariantSet:
    """The set E holding every estimation error reachable at any time (DESIGN.md).

    Phase starts lie in ``O``; inside a phase the error is ``A1^i e ⊕ ⊕ A1^j W1``
    after ``i <= 2tau-1`` receptions, then ``A2^j A1^a e ⊕ ...`` after ``j <= T``
    dropouts. E is the convex hull of ``O`` and all of these, exact in the
    template directions; the certificate checks by LP that each lies in E.
    (Corollary 1 as printed applies ``A`` where ``A1`` is meant and sums the
    disturbance to ``i = j`` instead of ``j - 1``, so even its ``j = 0`` term is
    ``O ⊕ W1``; the dropout part and runs of >= tau receptions it leaves out are
    phase-start images, already in ``O``: redundant here, computed anyway.)
    """
    t0 = time.perf_counter()
    A1, A2 = np.atleast_2d(A1), np.atleast_2d(A2)
    F = O.A if directions is None else np.asarray(directions, dtype=float)
    branches = _intra_phase_maps(A1, A2, W1, W2, tau, T)
    same = F.shape == O.A.shape and np.allclose(F, O.A)
    high = O.dim > 3 and same
    hO = O.b.copy() if high else support(O, F)  # O.b >= h_O(rows of O.A)
    c = hO.copy()
    for M, R in branches:
        # above three states: duality-proven bounds (chain multipliers, local LPs), sound
        hM = proven_bounds(O.A, O.b, F @ M, 32) if high else support(O, F @ M)
        c = np.maximum(c, hM + support(R, F))
    c = c * (1 + 1e-9) + 1e-12 * float(np.max(np.abs(c)))  # strict, for the LP check
    E = _with_vertices(Polytope(F, c))
    m, method = float("nan"), "none"
    if certify:
        G = np.vstack([E.A] + [E.A @ M for M, _ in branches])
        if O.dim > 3:
            h, method = proven_bounds(O.A, O.b, G, 64), "lp-dual (multipliers)"
        else:
            h, method = proven_support(O.A, O.b, G)
        offs = np.concatenate([np.zeros(len(F))] + [support(R, E.A) for _, R in branches])
        m = float(np.min(np.tile(E.b, len(branches) + 1) - h - offs))
    cert = Certificate(
        "error bound E",
        m,
        m / float(np.max(np.abs(c))),
        1,
        time.perf_counter() - t0,
        len(branches) + 1,
        len(F),
        method=method if certify else "none",
        note="containment of O and of every intra-phase reachable set",
    )
    return InvariantSet(E, cert, {"tau": tau, "T": T, "intra_phase_maps": len(branches)})


def _intra_phase_maps(
    A1: np.ndarray, A2: np.ndarray, W1: Any, W2: Any, tau: int, T: int
) -> list[tuple[np.ndarray, LinearSum]]:
    n = A1.shape[0]
    out = []
    for i in range(1, 2 * tau):
        out.append((_mpow(A1, i), LinearSum([(_mpow(A1, j), W1) for j in range(i)], n)))
    for a in range(tau, 2 * tau):
        out.extend(_phase_maps(A1, A2, W1, W2, range(a, a + 1), range(1, T + 1)))
    return out


# --------------------------------------------------------------------- ERPI
def erpi(
    Phi: np.ndarray,
    A: np.ndarray,
    D: Any,
    tau: int,
    T: int,
    *,
    directions: np.ndarray | None = None,
    extra_directions: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_iter: int = 5000,
    certify: bool = True,
) -> InvariantSet:
    """Algorithm 2: the ERPI set of ``ẽ+ = Φ_K ẽ + d`` (received) / ``A ẽ + d`` (lost).

    Maps: ``Φ_K^g`` for ``g in Θ0+ = {1..tau-1}`` and ``A^b Φ_K^a`` for
    ``a in Θ1+ = {tau..2tau-1}``, ``b in Θ2+ = {0..T}``, from ``O_0 = {0}``.
    ``D`` is the artificial disturbance set (2.22) (it may be flat).
    Template (``directions``, default :func:`default_directions`, plus
    ``extra_directions``): up to three states the set is the template fixed point in exactly
    these normals; from four states they are "at least these": the engine adds ``±e_i``, a
    Lyapunov basis and the chains ``f -> M'f`` of the phase maps (:mod:`.adaptive`), so the
    returned polytope has more rows. Shapes: ``Phi`` = A + B K and ``A`` (n, n); sets in R^n.
    Raises :class:`NoInvariantSetError` naming a phase map (or product of two) with spectral
    radius >= 1 when that proves no set exists, else saying the template did not converge.
    """
    _check_dwell(tau, T, "actuator")
    Phi, A = np.atleast_2d(Phi), np.atleast_2d(A)
    n = Phi.shape[0]
    F = _template(n, directions, extra_directions)
    labels = [f"(A+BK)^{g} (within a dwell)" for g in range(1, tau)]
    labels += [f"A^{b} (A+BK)^{a} (α={a} receptions, β={b} dropouts)"
               for a in range(tau, 2 * tau) for b in range(T + 1)]
    precheck_maps([_mpow(Phi, g) for g in range(1, tau)]
                  + [_mpow(A, b) @ _mpow(Phi, a) for a in range(tau, 2 * tau)
                     for b in range(T + 1)], "ERPI S", labels)
    branches = [
        (_mpow(Phi, g), LinearSum([(_mpow(Phi, i), D) for i in range(g)], n))
        for g in range(1, tau)
    ]
    branches += _phase_maps(Phi, A, D, D, range(tau, 2 * tau), range(0, T + 1))
    return _run("ERPI S", branches, F, None, {"tau": tau, "T": T}, labels, rtol=rtol,
                max_iter=max_iter, certify=certify)


# --------------------------------------------------------------------- mRPI
def mrpi(
    Phi: np.ndarray,
    W: Any,
    eps: float = 1e-3,
    *,
    directions: np.ndarray | None = None,
    extra_directions: np.ndarray | None = None,
    s_max: int = 10000,
    form: str = "polytope",
    rel_eps: float | None = None,
) -> InvariantSet:
    """ε-outer approximation of the minimal RPI set of ``x+ = Φ x + w``, ``w in W``.

    ``form="zonotope"`` returns a :class:`Zonotope` instead (any dimension, coupled or not,
    zonotopic W): within ``eps`` and, with ``rel_eps``, within the factor ``1 + rel_eps`` of
    the minimal RPI set in every direction, certified by a generator map
    (:func:`lossympc.sets.zonotope_rpi.mrpi_zonotope`; ``directions`` are not used). The
    default ``form="polytope"`` is described below.

    Raković et al. 2005: with ``Φ^s W ⊆ α W``, ``F(α, s) = (1-α)^{-1} ⊕_{i<s} Φ^i W``
    is RPI and ``F_∞ ⊆ F(α, s) ⊆ F_∞ ⊕ ε B_∞``; ``s`` is the smallest with
    ``α(s) <= ε / (ε + M(s))``.

    * Decoupled subsystems (block-diagonal Φ, each generator of a zonotopic W in
      one block — e.g. the three axes of the quadrotor) are solved apart and the
      product returned; the product of RPI sets is RPI.
    * Flat W (``B·box``): Raković's condition needs W full-dimensional, so it is
      applied to the k-step system ``(Φ^k, F_k)`` with ``F_k = ⊕_{i<k} Φ^i W``
      full-dimensional; from its RPI set Z̃, ``Z = co ∪_{j<k} (Φ^j Z̃ ⊕ F_j)`` is
      RPI for the one-step system and within ``ε max_j ||Φ^j||_∞`` of F_∞.
    * Four states and more (any coupling, any W, flat or not): the template fixed point
      with directions adapted to Φ (``±e_i``, ``directions``/``extra_directions`` — "at
      least these" — and a Lyapunov basis, closed under ``f -> Φ'f``), solved by policy
      iteration on LP multipliers from the support of ``F_s`` and certified by LP duality
      (:mod:`.adaptive`). ``info["eps_achieved"]`` is then measured, not assumed:
      ``max_d h_Z(d) - h_{F_s}(d)`` over the base directions ``d`` (``±e_i`` and the given
      ones), with ``F_s ⊆ F_∞`` the truncated sum (tail below ``eps``); it can exceed ``eps``
      (one refinement with a larger template is tried first), and other directions are
      looser (``info["eps_note"]``).
    * Otherwise (three states, flat W) a certified template fixed point from ``F_s``.

    Exact polytopes for (blocks of) dimension <= 2, template outer bounds above.
    A box W given as a :class:`Polytope` keeps its H-form for the Raković condition.

    Parameters
    ----------
    Phi : (n, n) array_like
        Closed-loop matrix ``A + B K`` (lossympc's sign: ``u = K x``); spectral radius < 1.
    W : set
        Disturbance set in R^n (Polytope, Zonotope or LinearSum, e.g. ``B·box``), units of x.
    eps : float
        Requested accuracy of the outer approximation (absolute, in the units of x).
    directions, extra_directions : (k, n) array_like, optional
        Template normals the result must have (e.g. the facets of X and the rows of K).
    s_max : int
        Largest number of terms of the truncated sum.
    form : str
        ``"polytope"`` (default) or ``"zonotope"`` (see above).
    rel_eps : float, optional
        Relative accuracy in every direction, ``form="zonotope"`` only.

    Returns
    -------
    InvariantSet
        ``.set`` the RPI polytope Z (a :class:`Zonotope` with ``form="zonotope"``),
        ``.certificate`` the LP check ``Φ Z ⊕ W ⊆ Z``, ``.info`` the method, ``s``, and the
        achieved ``eps``.

    Raises
    ------
    NoInvariantSetError
        When Φ has spectral radius >= 1 (no bounded RPI set), or the method did not converge.
    """
    if form == "zonotope":
        from .zonotope_rpi import mrpi_zonotope

        return mrpi_zonotope(Phi, W, eps, rel_eps=rel_eps, s_max=s_max)
    if form != "polytope":
        raise ValueError(f"mRPI: form must be 'polytope' or 'zonotope', got {form!r}")
    if rel_eps is not None:
        raise ValueError("mRPI: rel_eps needs form='zonotope'")
    t0 = time.perf_counter()
    Phi = np.atleast_2d(np.asarray(Phi, dtype=float))
    n = Phi.shape[0]
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    if rho >= 1.0:
        raise NoInvariantSetError(
            f"mRPI: the closed loop has spectral radius {rho:.4f} >= 1; no bounded RPI set"
            " exists; use a stabilizing gain"
        )
    Wz = as_zonotope(W)
    Wh = W if isinstance(W, Polytope) else None  # keep a polytope's (e.g. a box's) H-form
    if Wz is not None:
        W = Wz
        blocks = _decoupled_blocks(Phi, Wz)
        if len(blocks) > 1:
            return _mrpi_product(Phi, Wz, blocks, eps, t0)
    if n >= 4:
        return _mrpi_template(Phi, W, eps, directions, extra_directions, s_max, t0)
    if n == 2 and (fast := _planar().mrpi_planar(Phi, W, eps, s_max, t0)) is not None:
        return fast  # exact polygons, same recursion and certificate (sets/planar.py)
    Wp = Wh if Wh is not None else _as_polytope(W)
    if Wp is not None and _interior_origin(Wp):
        Z, s, alpha, achieved = _rakovic(Phi, W, Wp, eps, s_max, directions, extra_directions)
        cert = _rpi_certificate(Z, Phi, W, "mRPI", s, time.perf_counter() - t0)
        info = {"s": s, "alpha": alpha, "eps_requested": eps, "eps_achieved": achieved,
                "method": "rakovic2005"}
        return InvariantSet(Z, cert, info)
    if Wz is not None and n <= 2:
        lifted = _mrpi_lifted(Phi, Wz, eps, s_max)
        if lifted is not None:
            Z, info = lifted
            cert = _rpi_certificate(Z, Phi, W, "mRPI", info["s"], time.perf_counter() - t0)
            return InvariantSet(Z, cert, info)
    # general fallback: template fixed point started from F_s
    E = np.vstack([np.eye(n), -np.eye(n)])
    Pk, mats = np.eye(n), []
    for s in range(1, s_max + 1):
        mats.append(Pk)
        Pk = Phi @ Pk
        if _tail_bound(Phi, Pk, W, E) <= eps:
            break
    Fs = LinearSum([(M, W) for M in mats], n)
    F = _template(n, directions, extra_directions)
    c0 = support(Fs, F)
    res = template_fixed_point(F, [Phi], support(W, F)[None, :], c0, name="mRPI", rtol=1e-10)
    gap = float(np.max(res.c - c0))
    info = {"s": s, "eps_requested": eps, "eps_achieved": gap, "method": "template",
            "note": "W is not full-dimensional; eps is the support gap to F_s in the template"}
    return InvariantSet(_with_vertices(Polytope(F, res.c)), res.certificate, info)


def _truncated_sum(Phi: np.ndarray, W: Any, eps: float, s_max: int) -> tuple[LinearSum, int]:
    """``F_s = ⊕_{i<s} Φ^i W`` with ``s`` the first whose tail bound is below ``eps``."""
    n = Phi.shape[0]
    E = np.vstack([np.eye(n), -np.eye(n)])
    Pk, mats = np.eye(n), []
    s = 0
    for s in range(1, s_max + 1):
        mats.append(Pk)
        Pk = Phi @ Pk
        if s % 8 == 0 and _tail_bound(Phi, Pk, W, E) <= eps:
            break
    return LinearSum([(M, W) for M in mats], n), s


def _mrpi_template(Phi, W, eps, directions, extra, s_max, t0) -> InvariantSet:
    """mRPI above three states: adapted template, policy iteration, duality certificate."""
    n = Phi.shape[0]
    Fs, s = _truncated_sum(Phi, W, eps, s_max)
    parts = [np.asarray(d, dtype=float) for d in (directions, extra) if d is not None and len(d)]
    base = np.vstack(parts) if parts else None
    Bd = np.vstack([np.eye(n), -np.eye(n)] + ([unit_rows(base)] if base is not None else []))
    hFs = support(Fs, Bd)
    hint = ("add template directions (extra_directions=...), ask for a larger eps, or use a"
            " gain with a faster closed loop")
    best = None
    for weight_tol, cap_mult in ((1e-4, 1), (1e-5, 2)):
        res = adaptive_fixed_point(
            "mRPI", [(Phi, W)], base, c0=lambda F: support(Fs, F), weight_tol=weight_tol,
            cap=cap_mult * default_cap(n, 1), rtol=1e-9, hint=hint,
        )
        Z = Polytope(res.F, res.c)
        gap = float(np.max(support_lp(Z.A, Z.b, Bd) - hFs))
        if best is None or gap < best[1]:
            best = (res, gap, Z)
        if gap <= eps or time.perf_counter() - t0 > 2.0:
            break
    res, gap, Z = best
    rel = gap / max(float(np.max(hFs)), 1e-300)
    info = {
        "s": s, "eps_requested": eps, "eps_achieved": gap, "eps_relative": rel,
        "eps_template": float(np.max(res.c - support(Fs, res.F))),
        "eps_note": "eps_achieved = max (h_Z(d) - h_{F_s}(d)) over the base directions d"
                    " (±e_i and the given directions); other directions of the template are"
                    " looser (eps_template)",
        "method": "adapted template, policy iteration on LP multipliers",
        "template_directions": len(res.F), "lp_rounds": res.iterations,
    }
    cert = res.certificate
    cert = Certificate(cert.name, cert.margin, cert.relative_margin, cert.iterations,
                       time.perf_counter() - t0, cert.n_maps, cert.n_facets, cert.method,
                       cert.note)
    return InvariantSet(Z, cert, info)


def _rakovic(Phi, W, Wp, eps, s_max, directions=None, extra=None):
    """Raković et al. 2005 for full-dimensional ``W = {x : G x <= g}``, 0 interior."""
    n = Phi.shape[0]
    E = np.vstack([np.eye(n), -np.eye(n)])
    Pk, hsum_E, mats = np.eye(n), np.zeros(2 * n), []
    for s in range(1, s_max + 1):
        mats.append(Pk)
        hsum_E += support(W, E @ Pk)
        Pk = Phi @ Pk
        Ms = float(np.max(hsum_E))
        alpha = float(np.max(support(W, Wp.A @ Pk) / Wp.b))
        if alpha <= eps / (eps + Ms):
            break
    else:
        raise NoInvariantSetError(f"mRPI: ε = {eps} not reached within s = {s_max} terms")
    scale = 1.0 / (1.0 - alpha)
    Fs = LinearSum([(M, W) for M in mats], n)
    Z = _explicit_sum(Fs, W, mats, n, scale, directions, extra)
    return Z, s, alpha, alpha * scale * Ms


def _mrpi_lifted(Phi: np.ndarray, Wz: Zonotope, eps: float, s_max: int):
    """Flat W: Raković on ``(Φ^k, F_k)``, then ``co ∪_{j<k} (Φ^j Z̃ ⊕ F_j)``."""
    n = Phi.shape[0]
    gens, centres = [], []
    k = 0
    for k in range(1, n + 1):
        Pj = _mpow(Phi, k - 1)
        gens.append(Pj @ Wz.G)
        centres.append(Pj @ Wz.c)
        if np.linalg.matrix_rank(np.hstack(gens), tol=1e-12) == n:
            break
    else:
        return None
    Wk = Zonotope(sum(centres), np.hstack(gens))
    Wkp = Wk.to_polytope()
    if not _interior_origin(Wkp):
        return None
    Phik = _mpow(Phi, k)
    Zt, s, alpha, eps_k = _rakovic(Phik, Wk, Wkp, eps / _max_inf_norm(Phi, k), s_max)
    pts = []
    Fj = np.zeros((1, n))
    for j in range(k):
        pts.append((Zt.vertices @ _mpow(Phi, j).T)[:, None, :] + Fj[None, :, :])
        Fj = Zonotope(
            sum((_mpow(Phi, i) @ Wz.c for i in range(j + 1)), np.zeros(n)),
            np.hstack([_mpow(Phi, i) @ Wz.G for i in range(j + 1)]),
        ).vertices
    Z = Polytope.from_vertices(np.vstack([p.reshape(-1, n) for p in pts]))
    achieved = eps_k * _max_inf_norm(Phi, k)
    info = {"s": s, "k": k, "alpha": alpha, "eps_requested": eps, "eps_achieved": achieved,
            "method": "rakovic2005 on the k-step system (W not full-dimensional)"}
    return Z, info


def _max_inf_norm(Phi: np.ndarray, k: int) -> float:
    return max(float(np.linalg.norm(_mpow(Phi, j), np.inf)) for j in range(k))


def _decoupled_blocks(Phi: np.ndarray, Wz: Zonotope) -> list[np.ndarray]:
    """Connected components of the coupling graph of Φ and of W's generators."""
    n = Phi.shape[0]
    tol = 1e-12 * max(1.0, float(np.abs(Phi).max()))
    adj = (np.abs(Phi) > tol) | (np.abs(Phi.T) > tol)
    gtol = 1e-12 * max(1e-300, float(np.abs(Wz.G).max(initial=0.0)))
    for g in Wz.G.T:
        idx = np.flatnonzero(np.abs(g) > gtol)
        adj[np.ix_(idx, idx)] = True
    seen = np.zeros(n, dtype=bool)
    blocks = []
    for i in range(n):
        if seen[i]:
            continue
        stack, comp = [i], []
        seen[i] = True
        while stack:
            j = stack.pop()
            comp.append(j)
            for k in np.flatnonzero(adj[j] & ~seen):
                seen[k] = True
                stack.append(k)
        blocks.append(np.array(sorted(comp)))
    return blocks


def _mrpi_product(Phi, Wz: Zonotope, blocks, eps, t0) -> InvariantSet:
    n = Phi.shape[0]
    gtol = 1e-12 * max(1e-300, float(np.abs(Wz.G).max(initial=0.0)))
    rows_A, rows_b, parts = [], [], []
    for blk in blocks:
        gsel = np.flatnonzero(np.any(np.abs(Wz.G[blk]) > gtol, axis=0))
        Pb = Phi[np.ix_(blk, blk)]
        if len(gsel) == 0 and np.allclose(Wz.c[blk], 0.0):
            # no disturbance reaches this block: its minimal RPI set is the origin
            m = len(blk)
            Ablk = np.zeros((2 * m, n))
            Ablk[:, blk] = np.vstack([np.eye(m), -np.eye(m)])
            rows_A.append(Ablk)
            rows_b.append(np.zeros(2 * m))
            parts.append({"states": blk.tolist(), "method": "no disturbance: {0}", "s": 0,
                          "eps_achieved": 0.0})
            continue
        sub = mrpi(Pb, Zonotope(Wz.c[blk], Wz.G[np.ix_(blk, gsel)]), eps)
        Ablk = np.zeros((sub.set.n_constraints, n))
        Ablk[:, blk] = sub.set.A
        rows_A.append(Ablk)
        rows_b.append(sub.set.b)
        parts.append({"states": blk.tolist(), **sub.info})
    Z = Polytope(np.vstack(rows_A), np.concatenate(rows_b))
    cert = _rpi_certificate(Z, Phi, Wz, "mRPI", max(p["s"] for p in parts),
                            time.perf_counter() - t0)
    info = {"method": "product of decoupled blocks", "blocks": parts, "eps_requested": eps,
            "eps_achieved": max(p["eps_achieved"] for p in parts),
            "s": max(p["s"] for p in parts)}
    return InvariantSet(Z, cert, info)


def _tail_bound(Phi: np.ndarray, Ps: np.ndarray, W: Any, E: np.ndarray) -> float:
    """Upper bound on ``max_j h_{Φ^s F_∞}(±e_j)`` (the part of F_∞ beyond ``F_s``).

    With ``p`` the first power such that ``θ = ||Φ^p||_2 < 1``,
    ``sum_{k>=s} ||Φ^k|| <= sum_{r<p} ||Φ^{s+r}|| / (1 - θ)``.
    """
    n = Phi.shape[0]
    Pp = Phi.copy()
    p = 1
    while np.linalg.norm(Pp, 2) >= 1.0:
        Pp = Pp @ Phi
        p += 1
        if p > 100000:
            return np.inf
    theta = float(np.linalg.norm(Pp, 2))
    head = 0.0
    Pr = Ps.copy()
    for _ in range(p):
        head += np.linalg.norm(Pr, 2)
        Pr = Pr @ Phi
    wmax = float(np.max(support(W, np.vstack([np.eye(n), -np.eye(n)]))))
    return float(head / (1.0 - theta) * wmax * np.sqrt(n))


def as_zonotope(S: Any) -> Zonotope | None:
    """``S`` as a zonotope when it is one exactly (a box, a zonotope, or a LinearSum of them)."""
    if isinstance(S, Zonotope):
        return S
    if _is_box(S):
        lo, hi = S.bounding_box()
        return Zonotope.from_box(lo, hi)
    if isinstance(S, LinearSum):
        parts = [as_zonotope(T) for _, T in S.terms]
        if any(p is None for p in parts):
            return None
        c = sum((M @ p.c for (M, _), p in zip(S.terms, parts, strict=True)), np.zeros(S.dim))
        G = np.hstack([M @ p.G for (M, _), p in zip(S.terms, parts, strict=True)])
        return Zonotope(c, G)
    return None


def _as_polytope(W: Any) -> Polytope | None:
    if isinstance(W, Polytope):
        return W
    if isinstance(W, Zonotope) and W.dim <= 3:
        return W.to_polytope()
    return None


def _interior_origin(W: Polytope) -> bool:
    return bool(np.all(W.b > 1e-12 * max(1.0, float(np.max(np.abs(W.b)))))) and (
        W.is_full_dimensional()
    )


def _explicit_sum(
    Fs: LinearSum,
    W: Any,
    mats: list[np.ndarray],
    n: int,
    scale: float,
    directions: np.ndarray | None,
    extra: np.ndarray | None,
) -> Polytope:
    if n <= 2:
        Zw = as_zonotope(W)
        if Zw is not None:
            Zs = Zonotope(sum(M @ Zw.c for M in mats), np.hstack([M @ Zw.G for M in mats]))
            return Polytope.from_vertices(scale * Zs.vertices)
        P = None
        for M in mats:
            img = M @ W
            P = img if P is None else P + img
        return P.scale(scale)
    F = _template(n, directions, extra)
    return Polytope(F, scale * support(Fs, F))


def _is_box(W: Any) -> bool:
    """An axis-aligned box: every facet normal has one non-zero entry."""
    return isinstance(W, Polytope) and all(
        np.count_nonzero(np.abs(row) > 1e-12) == 1 for row in W.A
    )


def _rpi_certificate(
    Z: Polytope, Phi: np.ndarray, W: Any, name: str, iters: int, seconds: float
) -> Certificate:
    margin = Z.b - support_lp(Z.A, Z.b, Z.A @ Phi) - support(W, Z.A)
    m = float(np.min(margin))
    return Certificate(name, m, m / float(np.max(np.abs(Z.b))), iters, seconds, 1, len(Z.b))


# -------------------------------------------------------- maximal PI (X_f)
def max_positively_invariant(
    Phi: np.ndarray, X: Polytope, *, k_max: int = 500
) -> InvariantSet:
    """Maximal positively invariant set of ``x+ = Φ x`` inside ``X`` (Gilbert & Tan 1991).

    ``O_∞ = {x : Φ^k x ∈ X, k = 0..k*}``, with ``k*`` the first horizon at which
    the next rows are redundant (LP), then redundancy removed. Certificate:
    ``Φ O ⊆ O`` by LP.
    """
    t0 = time.perf_counter()
    Phi = np.atleast_2d(np.asarray(Phi, dtype=float))
    rho = float(np.max(np.abs(np.linalg.eigvals(Phi))))
    if rho >= 1.0:
        raise NoInvariantSetError(
            f"X_f: the terminal closed loop has spectral radius {rho:.4f} >= 1; use a"
            " stabilizing gain"
        )
    if Phi.shape[0] == 2 and (fast := _planar().mpi_planar(Phi, X, k_max, t0)) is not None:
        return fast  # exact vertices instead of LPs (sets/planar.py)
    H, h = X.A, X.b
    rows_A, rows_b = [H], [h]
    Pk = np.eye(Phi.shape[0])
    k = 0
    for k in range(1, k_max + 1):
        Pk = Phi @ Pk
        newA = H @ Pk
        curA, curb = np.vstack(rows_A), np.concatenate(rows_b)
        hmax = support_lp(curA, curb, newA)
        if np.all(hmax <= h + 1e-9 * np.maximum(1.0, np.abs(h))):
            break
        rows_A.append(newA)
        rows_b.append(h)
    else:
        raise NoInvariantSetError(f"X_f: not finitely determined within {k_max} steps")
    O = Polytope(np.vstack(rows_A), np.concatenate(rows_b)).remove_redundancy()
    if O.is_empty():
        raise NoInvariantSetError("X_f: the maximal positively invariant set is empty")
    margin = O.b - support_lp(O.A, O.b, O.A @ Phi)
    m = float(np.min(margin))
    cert = Certificate(
        "terminal X_f", m, m / float(np.max(np.abs(O.b))), k, time.perf_counter() - t0, 1, len(O.b)
    )
    return InvariantSet(O, cert, {"determinedness_index": k})


__all__ = [
    "InvariantSet",
    "NoInvariantSetError",
    "error_bound",
    "erpi",
    "grpi",
    "max_positively_invariant",
    "mrpi",
    "template_support",
]
