"""Gain search for the dropout output-feedback design (section 2.4).

The thesis gives no K or L. Candidates are scored with exactly the sets the final design
uses (same template directions, same start set E0 / e0, same ERPI dwell, certified by LP)
and x0's feasibility is checked with the same OCP and terminal set, so the table in
``info["candidates"]`` describes the problem the design solves.

Parametrization (lossympc's convention: ``u = K x``, observer ``A + L C``):

* ``K = dlqr(A, B, Q, r_K R)`` with the user's Q and R (``r_K = 1`` unless K is searched);
* ``L`` either the dual LQR ("Kalman-like") gain ``dlqr(A', C', Σ_w, r_L Σ_v)'`` where
  ``Σ_w``, ``Σ_v`` are the squared half-widths of W and V (so ``r_L = 1`` weighs the
  disturbances as given, ``r_L -> 0`` is a fast observer, ``r_L -> ∞`` a slow one; the
  grid spans ``r_L = 1e-6 … 1e8``, ``r_K = 1e-4 … 1e3``, walked from 1 outwards, so only
  a few points are evaluated), or a gain placing the poles of ``A + L C`` at radius ρ
  (0.1 … 0.8, walked from 0.5 when no LQR observer gives the sets: for an unstable plant
  with dropouts the LQR observer only mirrors the unstable poles, which may not be fast
  enough for the dropout phases ``A^b (A + L C)`` to contract).

Search order (a coordinate line search in log r): L along its line with ``K = dlqr(Q, R)``
(from r_L = 1 both ways at once while the candidates do not get worse); for the full search
K along its line with that L, then L again with that K. Candidates are ranked by the
tightening (largest fraction of a constraint row used by ``E ⊕ S`` or ``K S``); the terminal
set and the OCP for x0 are computed afterwards, in increasing tightening, until one is
feasible. When none is, the rest of both lines and the pole-placement gains are tried, and
the DesignError names what fails for the best candidate.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..models.lti import dlqr, spectral_radius
from ..sets.polytope import Polytope
from ..sets.support import LinearSum, support
from ..sets.template import NoInvariantSetError

#: ``design.gain_search`` values: which gains the search chooses (given gains always win).
GAIN_SEARCH_MODES = ("none", "L", "K,L")

#: default grids
RK_GRID = tuple(float(x) for x in np.logspace(-4, 3, 8))
RL_GRID = tuple(float(x) for x in np.logspace(-6, 8, 15))
RHO_GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8)

_STAGES = ("sets", "assumption 3", "X_f", "x0", "ok")


@dataclass(frozen=True)
class _Problem:
    """Everything a candidate evaluation needs (picklable, for worker processes)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    W: Any
    V: Any
    X: Polytope
    U: Polytope
    N: int
    sensor: tuple[int, int]
    actuator: tuple[int, int]
    x0: np.ndarray | None
    E0: Any | None
    erpi_tau: int


def normalize_mode(mode: str | None) -> str:
    """Canonical gain-search mode ("none", "L" or "K,L"); None gives "L".

    Accepts case and spacing variants ("k, l", "KL", "both", "all" for "K,L"; "l" for "L";
    "none"/"off"/"" for "none"). Raises ValueError for anything else.
    """
    if mode is None:
        return "L"
    key = str(mode).replace(" ", "").replace("+", ",").lower()
    table = {"none": "none", "off": "none", "": "none", "l": "L", "k,l": "K,L", "kl": "K,L",
             "l,k": "K,L", "both": "K,L", "all": "K,L"}
    if key not in table:
        raise ValueError(
            f"gain_search must be one of {', '.join(repr(m) for m in GAIN_SEARCH_MODES)},"
            f" got {mode!r}"
        )
    return table[key]


def _half_widths(S: Any, n: int) -> np.ndarray:
    E = np.eye(n)
    return (support(S, E) + support(S, -E)) / 2.0


def noise_weights(W: Any, V: Any, n: int, p: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Σ_w, Σ_v)``: diagonal weights from the squared half-widths of W (n) and V (p),
    regularized so both are positive definite (a zero width gets 1e-6 of the largest)."""
    def reg(h: np.ndarray) -> np.ndarray:
        s = h**2
        top = float(np.max(s)) if np.max(s) > 0 else 1.0
        return np.diag(np.maximum(s, 1e-6 * top))

    Sw, Sv = reg(_half_widths(W, n)), reg(_half_widths(V, p))
    scale = float(np.max(np.diag(Sw)))  # a common scale leaves the gains unchanged
    return Sw / scale, Sv / scale


def observer_lqr(A: np.ndarray, C: np.ndarray, Sw: np.ndarray, Sv: np.ndarray,
                 r_L: float) -> np.ndarray:
    """``L = dlqr(A', C', Σ_w, r_L Σ_v)'`` in lossympc's sign (``A + L C`` Schur), (n, p)."""
    Kd, _ = dlqr(A.T, C.T, Sw, r_L * Sv)
    return Kd.T


def observer_poles(A: np.ndarray, C: np.ndarray, rho: float) -> np.ndarray:
    """L placing the eigenvalues of ``A + L C`` at distinct real points of radius <= ρ
    (ρ down to 0.9ρ); lossympc's sign, shape (n, p). Raises ValueError if placement fails."""
    n = A.shape[0]
    poles = rho * np.linspace(1.0, 0.9, n) if n > 1 else np.array([rho])
    from scipy.signal import place_poles  # lazily: scipy.signal costs ~0.35 s to import

    res = place_poles(A.T, C.T, poles)
    return -res.gain_matrix.T


@dataclass(frozen=True)
class Candidate:
    """One (K, L) pair and how it was made."""

    label: dict
    K: np.ndarray
    L: np.ndarray


def _evaluate_sets(pb: _Problem, cand: Candidate) -> dict:
    """Sets and Assumption 3 for one candidate; never raises for a failed design."""
    from .design import dropout_sets

    row: dict[str, Any] = {**cand.label, "stage": "sets"}
    t0 = time.perf_counter()
    try:
        sets = dropout_sets(pb.A, pb.B, pb.C, cand.K, cand.L, pb.W, pb.V, pb.sensor, pb.actuator,
                            erpi_tau=pb.erpi_tau, E0=pb.E0)
    except NoInvariantSetError as exc:
        row["error"] = str(exc)
        row["seconds"] = time.perf_counter() - t0
        return {"row": row, "sets": None}
    bad = [k for k, v in sets.items() if not v.certificate.passed]
    if bad:
        margin = sets[bad[0]].certificate.margin
        row["error"] = f"{', '.join(bad)} not certified (margin {margin:.3g})"
        row["seconds"] = time.perf_counter() - t0
        return {"row": row, "sets": None}
    usage = constraint_usage(pb.X, pb.U, cand.K, sets["E"].set, sets["S"].set)
    row["tightening"] = usage["fraction"]
    row["worst"] = usage["text"]
    row["stage"] = "assumption 3" if usage["fraction"] >= 1.0 else "X_f"
    row["seconds"] = time.perf_counter() - t0
    return {"row": row, "sets": sets}


def constraint_usage(X: Polytope, U: Polytope, K: np.ndarray, E: Any, S: Any) -> dict:
    """Largest fraction of a constraint row used by ``E ⊕ S`` (in X) or ``K S`` (in U), with
    a sentence naming the set, the row, the amount and the excess."""
    hx = support(E, X.A) + support(S, X.A)
    hu = support(S, U.A @ K)
    fx, fu = hx / X.b, hu / U.b
    ix, iu = int(np.argmax(fx)), int(np.argmax(fu))
    if fx[ix] >= fu[iu]:
        frac, what, row, b, used = fx[ix], "E ⊕ S", X.A[ix], X.b[ix], hx[ix]
        kind = "state"
    else:
        frac, what, row, b, used = fu[iu], "K S", U.A[iu], U.b[iu], hu[iu]
        kind = "input"
    rel = (frac - 1.0) * 100
    tail = f"({rel:.0f} % too much)" if frac >= 1 else f"({frac * 100:.0f} % of it)"
    text = (f"{what} uses {used:.4g} of the {kind} constraint row {np.round(row, 4).tolist()}"
            f" <= {b:.4g} {tail}")
    return {"fraction": float(frac), "text": text}


def _evaluate_x0(pb: _Problem, cand: Candidate, sets: dict, row: dict) -> None:
    """Terminal set and OCP feasibility of x0 (updates ``row``)."""
    from ..sets.invariant import max_positively_invariant
    from .design import ocp_feasible, tighten

    E, S = sets["E"].set, sets["S"].set
    Xb = tighten(pb.X, E, S)
    Ub = tighten(pb.U, LinearSum([(cand.K, S)]))
    try:
        Xf = max_positively_invariant(pb.A + pb.B @ cand.K, Xb & Polytope(Ub.A @ cand.K, Ub.b))
    except NoInvariantSetError as exc:
        row["stage"] = "X_f"
        row["error"] = str(exc)
        return
    if pb.x0 is None:
        row["stage"], row["x0_feasible"] = "ok", None
        return
    feas, slack = ocp_feasible(pb.A, pb.B, pb.N, Xb, Ub, Xf.set, pb.x0, S)
    row["x0_feasible"] = bool(feas)
    row["x0_slack"] = float(slack)
    row["stage"] = "ok" if feas else "x0"


def _rank(row: dict) -> tuple:
    """Best first: furthest stage reached, then smallest tightening, then largest x0 slack."""
    stage = _STAGES.index(row["stage"])
    return (-stage, row.get("tightening", np.inf), -row.get("x0_slack", -np.inf))


def _pool_workers(workers: int | None, n_cand: int, est_cost: float) -> int:
    """Processes for a batch: ``workers`` if given, else 2 when the batch is big enough that
    forking pays (measured: ~0.15 s start-up, so only when candidates cost > 0.3 s each)."""
    if workers is not None:
        return max(1, int(workers))
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if (cores or 1) < 2 or n_cand < 3 or est_cost < 0.3:
        return 1
    return 2


def _map_sets(pb: _Problem, cands: Sequence[Candidate], workers: int) -> list[dict]:
    if workers <= 1 or len(cands) < 2:
        return [_evaluate_sets(pb, c) for c in cands]
    import multiprocessing as mp

    ctx = mp.get_context("fork") if "fork" in mp.get_all_start_methods() else None
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as ex:
        return list(ex.map(_evaluate_sets, [pb] * len(cands), cands))  # input order


def _walk_key(row: dict) -> tuple:
    """Order used by the line searches: sets found and Assumption 3 holding first, then the
    tightening (x0 is checked afterwards, lazily)."""
    st = row["stage"]
    group = 0 if st in ("X_f", "x0", "ok") else (1 if st == "assumption 3" else 2)
    return (group, row.get("tightening", np.inf))


def _keep_walking(new: dict, prev: dict, min_gain: float = 1e-3) -> bool:
    """Walk on while the next candidate is better by at least ``min_gain`` (relative
    tightening) or reaches a later stage; candidates without sets (cheap: their maps are
    rejected before any set work) do not stop the walk."""
    kn, kp = _walk_key(new), _walk_key(prev)
    if kn[0] != kp[0]:
        return kn[0] < kp[0]
    if not np.isfinite(kn[1]) or not np.isfinite(kp[1]):
        return True
    return kn[1] <= kp[1] * (1.0 - min_gain)


class _Search:
    def __init__(self, pb: _Problem, workers: int | None) -> None:
        self.pb, self.workers = pb, workers
        self.table: list[dict] = []
        self.results: list[tuple[Candidate, dict, dict | None]] = []
        self.cost = 0.0  # seconds per candidate, measured, to decide on a pool

    def evaluate(self, cands: list[Candidate]) -> list[dict]:
        """Rows of the candidates (cached ones reused), evaluated in parallel where it pays;
        results are in input order whatever the pool does."""
        new = [c for c in cands if self._find(c) is None]
        new = [c for i, c in enumerate(new) if not any(_same(c, d) for d in new[:i])]
        if new:
            t0 = time.perf_counter()
            if self.cost == 0.0:  # measure one before deciding on a pool
                outs = [_evaluate_sets(self.pb, new[0])]
                self.cost = time.perf_counter() - t0
                rest = new[1:]
                outs += _map_sets(self.pb, rest, _pool_workers(self.workers, len(rest),
                                                               self.cost))
            else:
                outs = _map_sets(self.pb, new, _pool_workers(self.workers, len(new), self.cost))
                self.cost = (time.perf_counter() - t0) / len(new)
            for c, o in zip(new, outs, strict=True):
                self.results.append((c, o["row"], o["sets"]))
                self.table.append(o["row"])
        return [self._find(c)[1] for c in cands]

    def _find(self, c: Candidate) -> tuple[Candidate, dict, dict | None] | None:
        for r in self.results:
            if _same(r[0], c):
                return r
        return None

    def line(self, make: Any, size: int, center: int) -> int:
        """Line search over a 1-D grid of candidates ``make(i)``, i = 0..size-1: evaluate
        the centre and its neighbours, then walk each way while the candidates improve by 0.1 %
        or more (both ways at once, one candidate each: a batch of two for the pool).
        Returns the index of the best candidate on the line."""
        idx = [i for i in (center - 1, center, center + 1) if 0 <= i < size]
        rows = dict(zip(idx, self.evaluate([make(i) for i in idx]), strict=True))
        ends = {-1: min(idx), +1: max(idx)}
        active = {d for d in (-1, 1) if 0 <= ends[d] + d < size and ends[d] != center
                  and _keep_walking(rows[ends[d]], rows[center])}
        while active:
            nxt = {d: ends[d] + d for d in sorted(active)}
            for d, r in zip(nxt, self.evaluate([make(i) for i in nxt.values()]), strict=True):
                rows[nxt[d]] = r
            for d, i in nxt.items():
                ends[d] = i
                if not (0 <= i + d < size and _keep_walking(rows[i], rows[i - d])):
                    active.discard(d)
        return min(rows, key=lambda i: _walk_key(rows[i]))

    def resolve(self) -> tuple[Candidate, dict, dict] | None:
        """X_f and the OCP for x0, lazily in increasing tightening over every candidate seen,
        until one is feasible; returns the valid candidate of smallest tightening or None."""
        pending = sorted((r for r in self.results if r[1]["stage"] == "X_f"
                          and "x0_feasible" not in r[1] and "error" not in r[1]),
                         key=lambda r: r[1]["tightening"])
        for c, row, sets in pending:
            best = self.best_valid()
            if best is not None and row["tightening"] >= best[1]["tightening"]:
                break
            _evaluate_x0(self.pb, c, sets, row)
        return self.best_valid()

    def best_valid(self) -> tuple[Candidate, dict, dict] | None:
        ok = [r for r in self.results if r[1]["stage"] == "ok"]
        return min(ok, key=lambda r: r[1]["tightening"]) if ok else None

    def best_any(self) -> tuple[Candidate, dict, dict | None]:
        return min(self.results, key=lambda r: _rank(r[1]))


def _same(a: Candidate, b: Candidate) -> bool:
    return bool(np.array_equal(a.K, b.K) and np.array_equal(a.L, b.L))


def _fmt_label(label: dict) -> str:
    return ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}"
                     for k, v in label.items())


def failure_message(best: dict, n: int) -> str:
    """The DesignError text when no candidate gives a design: what fails for the best one."""
    head = f"gain search: none of {n} candidate gain pairs gives a design; best candidate" \
           f" {_fmt_label({k: best[k] for k in best if k in ('r_K', 'r_L', 'rho', 'K', 'L')})}:"
    st = best["stage"]
    if st == "sets":
        why = best.get("error", "the invariant sets were not found")
        fix = "shorten the dropout bounds, shrink W or V, or give K and L"
    elif st == "assumption 3":
        why = f"Assumption 3 fails: {best['worst']}"
        fix = "shrink W or V, shorten the dropout bounds, widen X/U, or give K and L"
    elif st == "X_f":
        why = best.get("error", "no terminal set")
        fix = "give K and L"
    else:  # x0
        why = (f"{best['worst']}, but x0 is outside the OCP's feasible region (largest"
               f" constraint slack {best.get('x0_slack', float('nan')):.3g} < 0)")
        fix = "lengthen the horizon N, start closer to the origin, or give K and L"
    extra = "" if best.get("r_K") is not None else "; a full search (gain_search='K,L') may help"
    return f"{head} {why}; {fix}{extra}"


def search_gains(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    W: Any,
    V: Any,
    X: Polytope,
    U: Polytope,
    N: int,
    sensor: tuple[int, int],
    actuator: tuple[int, int],
    *,
    x0: np.ndarray | None = None,
    K: np.ndarray | None = None,
    L: np.ndarray | None = None,
    erpi_tau: int = 1,
    E0: Any | None = None,
    mode: str | None = None,
    rK_grid: Sequence[float] | None = None,
    rL_grid: Sequence[float] | None = None,
    rho_grid: Sequence[float] | None = None,
    workers: int | None = None,
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Choose K and L for :func:`~lossympc.control.design.design_dropout_output_feedback`.

    Parameters
    ----------
    A, B, C : (n, n), (n, m), (p, n) discrete-time model ``x+ = A x + B u + w``, ``y = C x + v``.
    Q, R : (n, n), (m, m) the stage-cost weights, used as given for ``K = dlqr(A, B, Q, R)``
        (scaled by ``r_K`` only when ``mode == "K,L"``).
    W, V : disturbance (n-D) and measurement-noise (p-D) sets (Polytope / Zonotope / sums).
    X, U : state and input constraint polytopes.
    N : OCP horizon (steps) for x0's feasibility.
    sensor, actuator : ``(tau, T)`` dwell bounds (steps) of the S-C and C-A links.
    x0 : (n,) the OCP's initial (estimated) state ``x̂_0 = x_0 - e_0``, or None.
    K, L : given gains (lossympc's convention ``u = K x``, ``A + L C``) are kept fixed.
    erpi_tau : ERPI dwell (see the design module), E0 : initial estimation-error set or None,
        both as in the final design.
    mode : "L" (default: K = dlqr(Q, R), L searched), "K,L" (both) or "none" (K = dlqr(Q, R),
        L the dual LQR with r_L = 1).
    rK_grid, rL_grid, rho_grid : override the grids of r_K, r_L and the observer pole radius.
    workers : processes for candidate batches; None decides from the measured candidate cost.

    Returns
    -------
    ``(K, L, info)``: K (m, n), L (n, p) and ``info`` with ``evaluations``, ``seconds``,
    ``chosen`` (label, tightening, x0_feasible), ``candidates`` (one row per candidate, with
    the stage it reached: "sets", "assumption 3", "X_f", "x0" or "ok"), ``parametrization``,
    ``mode``, and ``sets`` (the certified O, E, S of the chosen pair, reused by the design).

    Raises
    ------
    DesignError
        When no candidate gives a design; the message names, for the best candidate, the set
        and constraint that fail and by how much.
    """
    from .design import DesignError

    t0 = time.perf_counter()
    try:
        mode = normalize_mode(mode)
    except ValueError as exc:
        raise DesignError(str(exc)) from None
    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    C = np.atleast_2d(np.asarray(C, float))
    Q, R = np.atleast_2d(np.asarray(Q, float)), np.atleast_2d(np.asarray(R, float))
    n, p = A.shape[0], C.shape[0]
    pb = _Problem(A, B, C, Q, R, W, V, X, U, int(N), tuple(sensor), tuple(actuator),
                  None if x0 is None else np.asarray(x0, float), E0, int(erpi_tau))
    Sw, Sv = noise_weights(W, V, n, p)
    search_K = K is None and mode == "K,L"
    search_L = L is None and mode != "none"

    def k_cand(rK: float | None) -> tuple[dict, np.ndarray]:
        if K is not None:
            return {"K": "given"}, np.atleast_2d(np.asarray(K, float))
        return {"r_K": float(rK)}, dlqr(A, B, Q, rK * R)[0]

    l_cands: list[tuple[dict, np.ndarray]] = []  # the LQR line (by r_L), then pole radii
    if L is not None:
        l_cands.append(({"L": "given"}, np.asarray(L, float).reshape(n, p)))
    else:
        for rL in (rL_grid or RL_GRID) if search_L else (1.0,):
            try:
                Lr = observer_lqr(A, C, Sw, Sv, rL)
            except (ValueError, np.linalg.LinAlgError):  # ill-conditioned Riccati: skip
                continue
            if np.all(np.isfinite(Lr)) and spectral_radius(A + Lr @ C) < 1:
                l_cands.append(({"r_L": float(rL)}, Lr))
        for rho in (rho_grid if rho_grid is not None else RHO_GRID) if search_L else ():
            try:
                Lr = observer_poles(A, C, rho)
            except (ValueError, np.linalg.LinAlgError):
                continue
            if spectral_radius(A + Lr @ C) < 1:
                l_cands.append(({"rho": float(rho)}, Lr))

    def mk(kc: tuple[dict, np.ndarray], lc: tuple[dict, np.ndarray]) -> Candidate:
        return Candidate({**kc[0], **lc[0]}, kc[1], lc[1])

    if not l_cands:
        raise DesignError("gain search: no observer gain could be computed (is (A, C)"
                          " detectable?); give L")
    s = _Search(pb, workers)
    lqr_L = [lc for lc in l_cands if "rho" not in lc[0]]
    rho_L = [lc for lc in l_cands if "rho" in lc[0]]
    rks = list(rK_grid or RK_GRID) if search_K else [1.0]
    kcs = [k_cand(r) for r in rks]
    ki = int(np.argmin(np.abs(np.log(np.asarray(rks, float)))))  # r_K = 1: the user's R
    li = int(np.argmin([abs(np.log(lc[0]["r_L"])) if "r_L" in lc[0] else 0.0 for lc in lqr_L]))
    # 1) L along its line with K = dlqr(Q, R); 2) K along its line; 3) L again with that K
    li = s.line(lambda i: mk(kcs[ki], lqr_L[i]), len(lqr_L), li)
    if rho_L and _walk_key(s.evaluate([mk(kcs[ki], lqr_L[li])])[0])[0] > 0:
        # no LQR observer gives the sets and Assumption 3 (an unstable plant with dropouts:
        # LQR only mirrors unstable poles): walk the pole radius from 0.5 as well
        ri = s.line(lambda i: mk(kcs[ki], rho_L[i]), len(rho_L), len(rho_L) // 2)
        if _walk_key(s.evaluate([mk(kcs[ki], rho_L[ri])])[0]) < _walk_key(
                s.evaluate([mk(kcs[ki], lqr_L[li])])[0]):
            lqr_L, li = rho_L, ri  # K and the refinement then use the pole-radius line
    if len(kcs) > 1:
        ki = s.line(lambda i: mk(kcs[i], lqr_L[li]), len(kcs), ki)
        li = s.line(lambda i: mk(kcs[ki], lqr_L[i]), len(lqr_L), li)
    best = s.resolve()
    if best is None:  # 4) the rest of both lines, pole placement included
        rest = [lc for lc in l_cands if not any(lc is m for m in lqr_L)]
        s.evaluate([mk(kcs[ki], lc) for lc in lqr_L + rest] + [mk(kc, lqr_L[li]) for kc in kcs])
        best = s.resolve()
    for row in s.table:
        if row["stage"] == "X_f" and "x0_feasible" not in row and "error" not in row:
            row["x0_feasible"] = None
            row["note"] = "x0 not checked: a candidate with a smaller tightening is feasible"
    if best is None:
        raise DesignError(failure_message(s.best_any()[1], len(s.table)))
    cand, row, sets = best
    label = dict(cand.label)
    label.setdefault("r_K", 1.0 if K is None else None)
    info = {
        "mode": mode,
        "evaluations": len(s.table),
        "seconds": time.perf_counter() - t0,
        "chosen": {**label, "tightening": row["tightening"],
                   "x0_feasible": row.get("x0_feasible")},
        "candidates": s.table,
        "parametrization": (
            "K = dlqr(A, B, Q, r_K R) (user's Q, R; r_K = 1 unless gain_search = 'K,L');"
            " L = dual dlqr(A', C', Σ_w, r_L Σ_v)' with Σ_w, Σ_v the squared half-widths of"
            " W, V, or poles of A + L C placed at radius rho"
        ),
        "sets": sets,
    }
    return cand.K, cand.L, info


def _best_index(s: _Search, l_cands: list[tuple[dict, np.ndarray]]) -> int:
    """Index of the L of the best candidate seen so far (valid first, else best-ranked)."""
    b = s.best_valid() or s.best_any()
    for i, (_, Lc) in enumerate(l_cands):
        if np.array_equal(Lc, b[0].L):
            return i
    return 0


def _best_k(s: _Search, kcs: list[tuple[dict, np.ndarray]]) -> int:
    b = s.best_valid() or s.best_any()
    for i, (_, Kc) in enumerate(kcs):
        if np.array_equal(Kc, b[0].K):
            return i
    return 0
