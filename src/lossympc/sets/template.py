"""Template-polyhedra fixed points: the engine behind every invariant set.

An invariant-set recursion of the form

    O_{v+1} = co{ M_m O_v ⊕ R_m : m = 1..M }                      (Algorithms 1, 2)

is run on template polyhedra ``P(c) = {x : F x <= c}`` with fixed normals ``F``:
``c_{v+1,i} = max_m h_{P(c_v)}(M_m' f_i) + h_{R_m}(f_i)``. The map is monotone,
so from a start inside the fixed point it increases to the least template
fixed point; the support values of ``R_m`` are exact (support functions), and
those of ``P(c)`` come from exact vertex enumeration in low dimension or from a
batched LP. Convergence is at a tolerance, so the result is inflated slightly
and certified: ``M_m P ⊕ R_m ⊆ P`` for every ``m`` is checked by LP and the
worst margin reported. Nothing loops for ever: a precheck of the maps'
spectral radii rejects recursions without an invariant set, and the iteration
count and growth are bounded.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from ..errors import LossyMPCError
from .lp import support_lp


class NoInvariantSetError(LossyMPCError, ValueError):
    """The recursion has no bounded fixed point (or did not reach one within its budget)."""


@dataclass(frozen=True)
class Certificate:
    """Evidence that a set is invariant (or contains what it must).

    ``margin`` is the worst ``c_i - h(f_i)`` over every map and facet, computed
    by LP independently of how the set was built: ``margin >= 0`` proves it.
    """

    name: str
    margin: float
    relative_margin: float
    iterations: int
    seconds: float
    n_maps: int
    n_facets: int
    method: str = "lp"
    note: str = ""

    @property
    def passed(self) -> bool:
        """Margin non-negative up to round-off (1e-9 of the set's size): invariant sets such as
        X_f are exactly tight on some facets."""
        return bool(self.relative_margin >= -1e-9)

    def to_dict(self) -> dict:
        return {
            "passed": self.passed,
            "worst_margin": self.margin,
            "relative_margin": self.relative_margin,
            "iterations": self.iterations,
            "seconds": self.seconds,
            "maps": self.n_maps,
            "facets": self.n_facets,
            "method": self.method,
            "note": self.note,
        }


def default_directions(n: int, k: int | None = None) -> np.ndarray:
    """Unit template normals: a fine polygon in 2-D, a spherical design in 3-D, and
    coordinate/diagonal directions in higher dimension."""
    if n == 1:
        return np.array([[1.0], [-1.0]])
    if n == 2:
        k = k or 64
        t = 2 * np.pi * np.arange(k) / k
        return np.column_stack([np.cos(t), np.sin(t)])
    if n == 3:
        k = k or 120
        i = np.arange(k) + 0.5
        phi = np.arccos(1 - 2 * i / k)
        th = np.pi * (1 + 5**0.5) * i
        pts = np.column_stack([np.cos(th) * np.sin(phi), np.sin(th) * np.sin(phi), np.cos(phi)])
        return np.vstack([np.eye(3), -np.eye(3), pts])
    dirs = [np.eye(n), -np.eye(n)]
    for i in range(n):
        for j in range(i + 1, n):
            for si in (1.0, -1.0):
                for sj in (1.0, -1.0):
                    d = np.zeros(n)
                    d[i], d[j] = si, sj
                    dirs.append(d[None, :] / np.sqrt(2))
    return np.vstack(dirs)


def merge_directions(F: np.ndarray, extra: np.ndarray | None) -> np.ndarray:
    """Add unit normals (and their negatives) to a template, dropping duplicates."""
    if extra is None or len(extra) == 0:
        return F
    E = np.atleast_2d(np.asarray(extra, dtype=float))
    E = E[np.linalg.norm(E, axis=1) > 0]
    E = E / np.linalg.norm(E, axis=1, keepdims=True)
    allF = np.vstack([F, E, -E])
    keep = []
    for i, f in enumerate(allF):
        if all(np.linalg.norm(f - allF[j]) > 1e-9 for j in keep):
            keep.append(i)
    return allF[keep]


def template_support(F: np.ndarray, c: np.ndarray, G: np.ndarray) -> np.ndarray:
    """Support of ``{x : F x <= c}`` in the rows of ``G``: exact vertices for n <= 3
    when the origin is interior, one batched LP otherwise."""
    from scipy.spatial import HalfspaceIntersection, QhullError

    n = F.shape[1]
    if n <= 3 and np.min(c) > 1e-12 * max(1.0, float(np.max(np.abs(c)))):
        try:
            if n == 1:
                V = np.array([[np.min(c[F[:, 0] > 0] / F[F[:, 0] > 0, 0])],
                              [-np.min(c[F[:, 0] < 0] / -F[F[:, 0] < 0, 0])]])
            else:
                V = HalfspaceIntersection(np.hstack([F, -c[:, None]]), np.zeros(n)).intersections
            if np.all(np.isfinite(V)):
                return (G @ V.T).max(axis=1)
        except QhullError:
            pass
    return support_lp(F, c, G)


def precheck_maps(maps: list[np.ndarray], name: str, labels: list[str] | None = None) -> None:
    """Reject recursions that provably have no bounded invariant set.

    A map, or a product of two maps, with spectral radius ``>= 1`` is a lower bound ``>= 1``
    on the joint spectral radius of the admissible products, so the recursion grows without
    bound (for a disturbance with a component along the growing mode) and no bounded invariant
    set exists. ``labels[i]`` names map ``i`` in the message (e.g. ``"A^1 A1^1 (α=1, β=1)"``);
    a recursion with a single map is described as a closed loop, never as switching.
    """
    labels = labels or [f"map {i}" for i in range(len(maps))]
    if len(maps) == 1:
        rho = float(np.max(np.abs(np.linalg.eigvals(maps[0]))))
        if rho >= 1.0 - 1e-12:
            raise NoInvariantSetError(
                f"{name}: the closed loop {labels[0]} has spectral radius {rho:.4f} >= 1, so no"
                " bounded invariant set exists; use a stabilizing gain"
            )
        return
    for i, M in enumerate(maps):
        rho = float(np.max(np.abs(np.linalg.eigvals(M))))
        if rho >= 1.0 - 1e-12:
            raise NoInvariantSetError(
                f"{name}: the phase map {labels[i]} has spectral radius {rho:.4f} >= 1 (a lower"
                " bound on the joint spectral radius of the admissible phase products), so no"
                " bounded invariant set exists; choose gains that make every phase map"
                " contractive (e.g. a faster observer/controller) or shorter dropout bounds"
            )
    if len(maps) <= 16:
        for i, M in enumerate(maps):
            for j, Nm in enumerate(maps[i + 1 :], start=i + 1):
                rho = float(np.max(np.abs(np.linalg.eigvals(M @ Nm))))
                if rho >= 1.0 - 1e-12:
                    raise NoInvariantSetError(
                        f"{name}: the product of the phase maps {labels[i]} and {labels[j]}"
                        f" has spectral radius {rho:.4f} >= 1 (so the joint spectral radius is"
                        f" at least {rho ** 0.5:.4f} >= 1): alternating those phases makes the"
                        " error grow, so no bounded invariant set exists; change the gains or"
                        " the dropout bounds"
                    )


@dataclass(frozen=True)
class TemplateResult:
    F: np.ndarray
    c: np.ndarray
    iterations: int
    seconds: float
    certificate: Certificate


def proven_support(F: np.ndarray, c: np.ndarray, G: np.ndarray) -> tuple[np.ndarray, str]:
    """Upper bounds on ``h_P(g)``, ``P = {x : F x <= c}``, each proven by LP duality.

    For each query ``g`` a multiplier ``λ >= 0`` is fitted on the facets active at
    the maximizing vertex (non-negative least squares); weak duality gives
    ``h_P(g) <= λ'c + ||F'λ - g||_2 R`` with ``R`` an LP bound on ``max ||x||_2``
    over P — valid whatever the vertex search found. Entries where that bound is
    not tight (degenerate vertices) are solved by the batched LP instead.
    Dimension <= 3 with the origin interior; otherwise everything goes to the LP.
    """
    from scipy.optimize import nnls
    from scipy.spatial import HalfspaceIntersection, QhullError

    n = F.shape[1]
    if n > 3 or np.min(c) <= 0:
        return support_lp(F, c, G), "lp"
    try:
        V = HalfspaceIntersection(np.hstack([F, -c[:, None]]), np.zeros(n)).intersections
    except QhullError:
        return support_lp(F, c, G), "lp"
    R = _radius_bound(F, c)
    vals = G @ V.T
    best = np.argmax(vals, axis=1)
    hv = vals[np.arange(len(G)), best]
    scale = max(1.0, float(np.max(np.abs(c))))
    slack = c[None, :] - V @ F.T
    out = np.empty(len(G))
    for q, g in enumerate(G):
        J = np.flatnonzero(slack[best[q]] <= 1e-9 * scale)
        lam, _ = nnls(F[J].T, g)
        out[q] = lam @ c[J] + float(np.linalg.norm(F[J].T @ lam - g)) * R
    loose = out > hv + 1e-10 * scale
    if np.any(loose):
        out[loose] = support_lp(F, c, G[loose])
    return out, "lp-dual"


def _radius_bound(F: np.ndarray, c: np.ndarray) -> float:
    """A proven bound on ``max ||x||_2`` over ``{F x <= c}``: from the template's own
    ``±e_i`` facets when it has them (then ``|x_i| <= c_i`` needs no LP), else by LP."""
    n = F.shape[1]
    E = np.vstack([np.eye(n), -np.eye(n)])
    idx = [np.flatnonzero(np.all(np.abs(F - e) <= 1e-15, axis=1)) for e in E]
    if all(len(i) for i in idx):
        box = np.array([c[i].min() for i in idx])
    else:
        box = support_lp(F, c, E)
    return float(np.linalg.norm(np.maximum(box[:n], box[n:])))


def invariance_margins(
    F: np.ndarray, c: np.ndarray, maps: list[np.ndarray], offsets: np.ndarray
) -> tuple[np.ndarray, str]:
    """``c_i - max_m (h_P(M_m' f_i) + r_{m,i})`` for ``P = {F x <= c}``, proven by LP
    (duality multipliers in low dimension, the batched LP otherwise)."""
    Mq = np.vstack([F @ M for M in maps])
    h, used = proven_support(F, c, Mq)
    return c - np.max(h.reshape(len(maps), -1) + offsets, axis=0), used


def template_fixed_point(
    F: np.ndarray,
    maps: list[np.ndarray],
    offsets: np.ndarray,
    c0: np.ndarray,
    *,
    name: str,
    labels: list[str] | None = None,
    rtol: float = 1e-9,
    max_iter: int = 5000,
    growth_limit: float = 1e7,
    certify: bool = True,
) -> TemplateResult:
    """Least template fixed point above ``c0`` of ``c -> max_m h(M_m' F) + offsets_m``,
    inflated and certified (see the module docstring)."""
    t0 = time.perf_counter()
    maps = [np.atleast_2d(np.asarray(M, dtype=float)) for M in maps]
    precheck_maps(maps, name, labels)
    offsets = np.atleast_2d(offsets)
    k = F.shape[0]
    Mq = np.vstack([F @ M for M in maps])
    c = np.maximum(np.asarray(c0, dtype=float), np.max(offsets, axis=0))
    scale0 = max(float(np.max(np.abs(c))), 1e-300)
    it = 0
    prev_step = np.inf
    attempts, next_try = 0, 0
    for it in range(1, max_iter + 1):
        h = template_support(F, c, Mq).reshape(len(maps), k)
        c_new = np.maximum(np.max(h + offsets, axis=0), c)
        d = c_new - c
        step = float(np.max(d))
        c = c_new
        top = float(np.max(np.abs(c)))
        if not np.isfinite(top) or top > growth_limit * scale0:
            raise NoInvariantSetError(
                f"{name}: the template iteration did not converge with these {k} template"
                f" directions (the set grew by a factor {top / scale0:.3g}); add template"
                " directions, or change the gains"
                + ("" if len(maps) == 1 else " or the dropout bounds")
            )
        if step <= rtol * top:
            break
        # Geometric tail: once the steps shrink steadily and the estimated remaining growth
        # d q/(1-q) is below 1e-5 of the set, jump past it (twice the estimate) and try to
        # certify: an overshoot is still invariant, a failed certificate just continues.
        q = step / prev_step
        if (certify and 0 < q < 0.999 and attempts < 3 and it >= next_try
                and step * q / (1 - q) <= 1e-5 * top):
            attempts += 1
            next_try = it + 10
            ok = _try_certify(F, c + 2 * d * q / (1 - q), maps, offsets)
            if ok is not None:
                return _result(name, F, ok, it, t0, maps, k)
        prev_step = step
    else:
        raise NoInvariantSetError(
            f"{name}: no fixed point within {max_iter} iterations (last relative step"
            f" {step / max(top, 1e-300):.2e}); the recursion converges too slowly or not at all"
        )
    if not certify:
        return TemplateResult(F, c, it, time.perf_counter() - t0, _uncertified(name, it, k, maps))
    return _result(name, F, _inflate_and_certify(F, c, maps, offsets, name), it, t0, maps, k)


def _result(name, F, certified, it, t0, maps, k) -> TemplateResult:
    cert_c, margin, used = certified
    seconds = time.perf_counter() - t0
    cert = Certificate(
        name=name,
        margin=float(np.min(margin)),
        relative_margin=float(np.min(margin) / np.max(np.abs(cert_c))),
        iterations=it,
        seconds=seconds,
        n_maps=len(maps),
        n_facets=k,
        method=used,
    )
    return TemplateResult(F, cert_c, it, seconds, cert)


def _try_certify(F, c, maps, offsets):
    """Certify ``c`` inflated by a relative 1e-6; None when the LP margin is not positive."""
    c_try = c * (1 + 1e-6)
    margin, used = invariance_margins(F, c_try, maps, offsets)
    if np.min(margin) > 1e-9 * float(np.max(np.abs(c_try))):
        return c_try, margin, used
    return None


def _uncertified(name: str, it: int, k: int, maps: list) -> Certificate:
    return Certificate(name, float("nan"), float("nan"), it, 0.0, len(maps), k, "none")


def _inflate_and_certify(
    F: np.ndarray, c: np.ndarray, maps: list[np.ndarray], offsets: np.ndarray, name: str
) -> tuple[np.ndarray, np.ndarray, str]:
    """Inflate the converged offsets until the LP invariance check passes strictly."""
    top = float(np.max(np.abs(c)))
    margin = None
    for delta in (1e-6, 1e-5, 1e-4, 1e-3, 1e-2):
        c_try = c * (1 + delta)  # homogeneous: keeps the contraction of the maps
        margin, used = invariance_margins(F, c_try, maps, offsets)
        if np.min(margin) > 1e-9 * top:
            return c_try, margin, used
    raise NoInvariantSetError(
        f"{name}: the converged template set could not be certified invariant (worst LP margin"
        f" {np.min(margin):.3e} after inflating by 1%); try more template directions"
    )
