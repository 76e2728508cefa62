"""QP backend for parametric QPs whose matrices are fixed offline.

The problem family is

    min_z 0.5 z'Hz + (f0 + F theta)'z   s.t.   G z <= g0 + S theta,

where ``H, F, G, S`` are built once (e.g. by condensing an MPC problem, (2.33)-(2.38) or
(3.19)/(3.23)) and only the parameter ``theta`` (the measured or estimated state) changes
online. :class:`ParametricQP` preprocesses the constraints once and keeps one solver
workspace alive, so an online call is one matrix-vector product, a vector update and a
warm-started solve.

Offline preprocessing (exact, no approximation):

- rows of ``G`` that are zero do not involve ``z``; they are checked on ``theta`` before
  the solver runs (a violated one means infeasible, status ``"infeasible (theta-only
  constraint)"``);
- rows with ``g0 = +inf`` are dropped;
- pairs of opposite rows ``a z <= b1 + s theta`` / ``-a z <= b2 - s theta`` (boxes, slabs)
  become one two-sided row; parallel rows with the same ``theta`` term are merged;
- for DAQP, two-sided rows on a single variable become DAQP's simple bounds.

Solvers: DAQP (default; dense, active set, warm started from the previous working set)
and OSQP (sparse ADMM; set up once, ``update(q, l, u)``, warm started). A failed or
infeasible solve never raises: it returns ``feasible=False``, the solver's status string
and a NaN ``z``.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass
from typing import Any, Literal

import daqp
import numpy as np

from lossympc.control import daqp_direct
from lossympc.control.daqp_direct import DirectDAQP
from lossympc.errors import LossyMPCError

__all__ = [
    "DAQP_STATUS",
    "ControlError",
    "ParametricQP",
    "QPResult",
    "Solver",
    "SolverForm",
    "solve_daqp_raw",
    "solve_osqp_raw",
]

Solver = Literal["daqp", "osqp"]


class ControlError(LossyMPCError, ValueError):
    """Bad input to the control layer; the message names the input and the fix."""


#: DAQP's infinity (bounds at or beyond it are treated as absent).
DAQP_INF = 1e30

#: DAQP exit flags (``include/constants.h``) and the status strings used here.
DAQP_STATUS: dict[int, str] = {
    2: "soft_optimal",
    1: "optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration_limit",
    -5: "nonconvex",
    -6: "overdetermined_initial",
    -7: "time_limit",
    -8: "unsupported",
}

@functools.cache
def _daqp_setting_names() -> frozenset[str]:
    """DAQP's settings (known before any setup; read once)."""
    return frozenset(daqp.Model().settings)


def daqp_status(flag: int) -> str:
    """The status string of DAQP exit flag ``flag`` (:data:`DAQP_STATUS`, else
    ``"daqp_exitflag_<flag>"``)."""
    return DAQP_STATUS.get(flag, f"daqp_exitflag_{flag}")


#: The message of a ControlError for a parameter vector with NaN or inf.
NONFINITE_THETA = "theta contains NaN or inf; pass a finite parameter vector"
_STATUS_THETA = "infeasible (theta-only constraint)"
_STATUS_EMPTY = "infeasible (constraints inconsistent for every theta)"


@functools.cache
def _osqp() -> tuple[Any, int]:
    """OSQP and its "solved" status value, imported on first use: OSQP imports
    ``scipy.sparse`` (~0.2 s), which a run on DAQP alone never needs."""
    import osqp

    return osqp, int(osqp.SolverStatus.OSQP_SOLVED)


@dataclass(frozen=True, slots=True)
class QPResult:
    """Outcome of one QP solve.

    ``z`` is the minimizer (NaN-filled when ``feasible`` is False); ``status`` is the
    solver's status string (``"optimal"`` for DAQP, ``"solved"`` for OSQP on success);
    ``fval = 0.5 z'Hz + f'z`` (NaN when infeasible); ``solve_time`` is the wall-clock time
    in seconds of the whole call (vector update + solve), ``iterations`` the solver's count.
    """

    z: np.ndarray
    status: str
    feasible: bool
    iterations: int
    solve_time: float
    fval: float


# --------------------------------------------------------------------------- validation


def _matrix(name: str, M: Any, shape: tuple[int | None, int | None]) -> np.ndarray:
    try:
        M = np.array(M, dtype=float, ndmin=2, copy=True)
    except (TypeError, ValueError) as exc:
        raise ControlError(f"{name} must be a numeric 2-D array; got {type(M).__name__}") from exc
    if M.ndim != 2:
        raise ControlError(f"{name} must be 2-D; got shape {M.shape}")
    for k, (want, got) in enumerate(zip(shape, M.shape, strict=True)):
        if want is not None and want != got:
            raise ControlError(
                f"{name} has shape {M.shape}; dimension {k} must be {want} (expected "
                f"{tuple('*' if s is None else s for s in shape)})"
            )
    if not np.all(np.isfinite(M)):
        raise ControlError(f"{name} contains NaN or inf; pass finite entries")
    return M


def _vector(name: str, v: Any, size: int, allow_pos_inf: bool = False) -> np.ndarray:
    try:
        v = np.array(v, dtype=float, copy=True).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise ControlError(f"{name} must be a numeric 1-D array; got {type(v).__name__}") from exc
    if v.size != size:
        raise ControlError(f"{name} has {v.size} entries; it must have {size}")
    if np.any(np.isnan(v)):
        raise ControlError(f"{name} contains NaN; pass numbers (use +inf for an absent bound)")
    if allow_pos_inf:
        if np.any(v == -np.inf):
            raise ControlError(f"{name} contains -inf, which makes the problem infeasible; fix it")
    elif not np.all(np.isfinite(v)):
        raise ControlError(f"{name} contains inf; pass finite entries")
    return v


def _check_hessian(H: np.ndarray) -> np.ndarray:
    scale = max(1.0, float(np.abs(H).max(initial=0.0)))
    if np.abs(H - H.T).max(initial=0.0) > 1e-9 * scale:
        raise ControlError("H must be symmetric; pass 0.5 * (H + H.T)")
    H = 0.5 * (H + H.T)
    if H.size and np.linalg.eigvalsh(H).min() < -1e-10 * scale:
        raise ControlError("H must be positive semidefinite (a convex QP); check the weights")
    return H


# ------------------------------------------------------------------ constraint structure


@dataclass(frozen=True)
class _Rows:
    """Two-sided rows ``cl + Sl theta <= A z <= cu + Su theta`` (inf marks an absent side)."""

    A: np.ndarray
    cu: np.ndarray
    Su: np.ndarray
    cl: np.ndarray
    Sl: np.ndarray
    chk_c: np.ndarray  # theta-only rows: 0 <= chk_c + chk_S theta
    chk_S: np.ndarray
    empty: bool  # some row has cl > cu for every theta


def _structure(G: np.ndarray, g0: np.ndarray, S: np.ndarray) -> _Rows:
    """Drop, check, pair and merge rows of ``G z <= g0 + S theta`` (see module docstring)."""
    nz, nt = G.shape[1], S.shape[1]
    keep = np.isfinite(g0)
    G, g0, S = G[keep], g0[keep], S[keep]
    gscale = max(1.0, float(np.abs(G).max(initial=0.0)))
    rowmax = np.abs(G).max(axis=1, initial=0.0)
    zero = rowmax <= 1e-13 * gscale
    chk_c, chk_S = g0[zero].copy(), S[zero].copy()

    idx = np.flatnonzero(~zero)
    a = G[idx] / rowmax[idx, None]
    c = g0[idx] / rowmax[idx]
    s = S[idx] / rowmax[idx, None]
    records: list[list[Any]] = []  # [a_canon, s_canon, cu, cl]
    buckets: dict[bytes, list[int]] = {}
    for k in range(idx.size):
        sign = 1.0 if a[k, int(np.argmax(np.abs(a[k])))] > 0 else -1.0
        ak, sk = sign * a[k], sign * s[k]  # ak z <= ... (sign=+1) or ak z >= ... (sign=-1)
        key = (np.round(ak, 9) + 0.0).tobytes()
        hit = None
        for r in buckets.get(key, []):
            if np.allclose(records[r][0], ak, rtol=0, atol=1e-12) and np.allclose(
                records[r][1], sk, rtol=0, atol=1e-12 * max(1.0, float(np.abs(sk).max(initial=0)))
            ):
                hit = r
                break
        if hit is None:
            records.append([ak, sk, np.inf, -np.inf])
            hit = len(records) - 1
            buckets.setdefault(key, []).append(hit)
        if sign > 0:
            records[hit][2] = min(records[hit][2], c[k])
        else:
            records[hit][3] = max(records[hit][3], -c[k])

    nr = len(records)
    A = np.array([r[0] for r in records]).reshape(nr, nz)
    Sr = np.array([r[1] for r in records]).reshape(nr, nt)
    cu = np.array([r[2] for r in records], dtype=float)
    cl = np.array([r[3] for r in records], dtype=float)
    Su = np.where(np.isfinite(cu)[:, None], Sr, 0.0)
    Sl = np.where(np.isfinite(cl)[:, None], Sr, 0.0)
    empty = bool(np.any(cl > cu + 1e-12 * np.maximum(1.0, np.abs(cu))))
    return _Rows(A, cu, Su, cl, Sl, chk_c, chk_S, empty)


def _clip_inf(v: np.ndarray) -> np.ndarray:
    return np.clip(v, -DAQP_INF, DAQP_INF)


@dataclass(frozen=True)
class SolverForm:
    """``min 0.5 z'Hz + (f0 + F θ)'z  s.t.  bl0 + Sl θ <= [z[:n_simple]; A z] <= bu0 + Su θ``.

    The first ``n_simple`` entries of the bounds are simple bounds on ``z[:n_simple]``
    (DAQP's convention; ``±DAQP_INF`` where a variable has none), the rest belong to the
    rows of ``A`` (``(n_rows, nz)``). Infinite sides are clipped to ``±DAQP_INF``.
    ``chk_c + chk_S θ >= 0`` are the theta-only rows (checked before any solve);
    ``n_bounded`` counts the variables with a simple bound.
    """

    H: np.ndarray
    f0: np.ndarray
    F: np.ndarray
    A: np.ndarray
    bu0: np.ndarray
    Su: np.ndarray
    bl0: np.ndarray
    Sl: np.ndarray
    n_simple: int
    n_bounded: int
    chk_c: np.ndarray
    chk_S: np.ndarray
    empty: bool

    @property
    def f_is_zero(self) -> bool:
        """The linear term is zero for every theta (``f0 = 0``, ``F = 0``): DAQP is then
        set up with ``f = None``, its cheapest form (no ``M v`` term in bound updates)."""
        return not (np.any(self.f0) or np.any(self.F))


def _solver_form(
    H: np.ndarray, f0: np.ndarray, F: np.ndarray, r: _Rows, nt: int, simple_bounds: bool
) -> SolverForm:
    nz = H.shape[0]
    if simple_bounds:
        # simple bounds: rows equal to e_j, one per variable j (DAQP: first ms variables)
        unit = (np.count_nonzero(r.A, axis=1) == 1) & (np.abs(r.A.max(axis=1) - 1.0) == 0.0)
        var = np.where(unit, np.argmax(r.A, axis=1), -1)
        first: dict[int, int] = {}
        for i in np.flatnonzero(unit):
            first.setdefault(int(var[i]), int(i))
        simple = np.array(sorted(first.values(), key=lambda i: var[i]), dtype=int)
    else:
        var = np.zeros(0, dtype=int)
        simple = np.zeros(0, dtype=int)
    ms = int(var[simple].max()) + 1 if simple.size else 0
    general = np.setdiff1d(np.arange(r.A.shape[0]), simple)
    # rows whose bounds depend on theta first: the online product then fills one
    # contiguous run per side (see ParametricQP._layout)
    dep = np.any(r.Su[general] != 0.0, axis=1) | np.any(r.Sl[general] != 0.0, axis=1)
    general = np.concatenate([general[dep], general[~dep]])
    cu = np.full(ms, DAQP_INF)
    cl = np.full(ms, -DAQP_INF)
    Su = np.zeros((ms, nt))
    Sl = np.zeros((ms, nt))
    j = var[simple]
    cu[j], cl[j], Su[j], Sl[j] = r.cu[simple], r.cl[simple], r.Su[simple], r.Sl[simple]
    return SolverForm(
        H=H,
        f0=f0,
        F=F,
        A=np.ascontiguousarray(r.A[general]).reshape(-1, nz),
        bu0=_clip_inf(np.concatenate([cu, r.cu[general]])),
        Su=np.vstack([Su, r.Su[general]]),
        bl0=_clip_inf(np.concatenate([cl, r.cl[general]])),
        Sl=np.vstack([Sl, r.Sl[general]]),
        n_simple=ms,
        n_bounded=int(simple.size),
        chk_c=r.chk_c,
        chk_S=r.chk_S,
        empty=r.empty,
    )


# ------------------------------------------------------------------------- ParametricQP


class ParametricQP:
    """``min 0.5 z'Hz + (f0 + F theta)'z  s.t.  G z <= g0 + S theta``, set up once.

    Parameters
    ----------
    H : (nz, nz) symmetric positive semidefinite (positive definite for DAQP's fast path).
    f0 : (nz,); F : (nz, nt) or None (zero).
    G : (nc, nz); g0 : (nc,), ``+inf`` marks an absent bound; S : (nc, nt) or None (zero).
    solver : ``"daqp"`` (default, dense active set) or ``"osqp"`` (sparse ADMM).
    eps : primal feasibility tolerance (DAQP ``primal_tol``; OSQP ``eps_abs = eps_rel``).
        Also the tolerance for constraints that involve only ``theta``.
    warm_start : reuse the previous working set (DAQP) / iterate (OSQP). After a failed
        solve the next one starts cold.
    options : extra solver settings (DAQP ``settings`` keys or OSQP setup keywords). OSQP
        runs without polishing by default, so its solution is accurate to about ``eps``
        (DAQP's is exact up to rounding); ``{"polishing": True}`` refines it, but OSQP then
        prints "Polishing not needed" to stdout whenever no constraint is active.
    aux : optional ``(na, nt)`` matrix evaluated in the same product as the QP vectors;
        after each solve ``aux_value`` holds ``aux @ theta`` (a view, overwritten by the
        next solve). LinearMPC uses it for the free response ``Phi x``.
    """

    def __init__(
        self,
        H: np.ndarray,
        f0: np.ndarray,
        F: np.ndarray | None,
        G: np.ndarray,
        g0: np.ndarray,
        S: np.ndarray | None,
        *,
        solver: Solver = "daqp",
        eps: float = 1e-6,
        warm_start: bool = True,
        options: dict[str, Any] | None = None,
        aux: np.ndarray | None = None,
    ) -> None:
        H = _matrix("H", H, (None, None))
        nz = H.shape[0]
        if H.shape != (nz, nz) or nz == 0:
            raise ControlError(f"H must be square with at least one row; got shape {H.shape}")
        H = _check_hessian(H)
        f0 = _vector("f0", f0, nz)
        if F is None and S is None:
            raise ControlError("F and S are both None; pass at least one to fix the size of theta")
        nt = (np.atleast_2d(F) if F is not None else np.atleast_2d(S)).shape[1]
        F = np.zeros((nz, nt)) if F is None else _matrix("F", F, (nz, nt))
        G = _matrix("G", np.zeros((0, nz)) if G is None else G, (None, nz))
        nc = G.shape[0]
        g0 = _vector("g0", g0, nc, allow_pos_inf=True)
        S = np.zeros((nc, nt)) if S is None else _matrix("S", S, (nc, nt))
        if solver not in ("daqp", "osqp"):
            raise ControlError(f"solver must be 'daqp' or 'osqp'; got {solver!r}")
        if not (isinstance(eps, (int, float)) and 0 < eps < 1):
            raise ControlError(f"eps must be a tolerance in (0, 1); got {eps!r}")

        self._aux = np.zeros((0, nt)) if aux is None else _matrix("aux", aux, (None, nt))
        for arr in (H, f0, F, G, g0, S):
            arr.setflags(write=False)
        self.H, self.f0, self.F, self.G, self.g0, self.S = H, f0, F, G, g0, S
        self.solver: Solver = solver
        self.eps = float(eps)
        self.warm_start = bool(warm_start)
        self.n_z, self.n_theta, self.n_constraints = nz, nt, nc
        self._theta_shape = (nt,)
        self._rows = _structure(G, g0, S)
        self._options = dict(options or {})
        self._cold = True
        self._empty = self._rows.empty
        self._is_daqp = solver == "daqp"
        self._no_warm = not self.warm_start
        if solver == "daqp":
            self._setup_daqp()
        else:
            self._setup_osqp()

    # ---------------------------------------------------------------------------- setup

    def _layout(self, Mu: np.ndarray, cu: np.ndarray, Ml: np.ndarray, cl: np.ndarray) -> None:
        """The solver's vectors ``[f | upper | lower] = c + M theta`` and the online product.

        The views ``_f, _u, _l`` of ``_vec`` are handed to the solver once. Online only the
        entries that depend on theta are computed: one product ``_t = _ct + _Mt theta``
        over those rows, the theta-only checks, ``aux`` and a finiteness probe for theta
        (the sum of its entries: NaN/inf propagates), then one copy per contiguous run of
        varying entries into ``_vec``.
        """
        r = self._rows
        nz, nt = self.n_z, self.n_theta
        mu, mk, na = cu.size, r.chk_c.size, self._aux.shape[0]
        Ms = np.vstack([self.F, Mu, Ml]).reshape(-1, nt)
        cs = np.concatenate([self.f0, cu, cl])
        self._vec = cs.copy()
        self._f, self._u, self._l = self._vec[:nz], self._vec[nz : nz + mu], self._vec[nz + mu :]
        dep = np.flatnonzero(np.any(Ms != 0.0, axis=1))
        Mt = np.vstack([Ms[dep], r.chk_S, self._aux, np.ones((1, nt))]).reshape(-1, nt)
        self._Mt = np.ascontiguousarray(Mt)
        self._ct = np.concatenate([cs[dep], r.chk_c, np.zeros(na + 1)])
        self._t = self._ct.copy()
        self._Mt1 = np.ascontiguousarray(np.hstack([self._Mt, self._ct[:, None]]))
        nd = dep.size
        self._dep = dep.astype(np.int64)  # the entries of _vec that _t[:nd] gives, in order
        self._chk = self._t[nd : nd + mk]
        self.aux_value = self._t[nd + mk : nd + mk + na]
        runs: list[tuple[np.ndarray, np.ndarray]] = []
        start = 0
        for i in range(1, nd + 1):  # contiguous runs of dep -> (destination, source)
            if i == nd or dep[i] != dep[i - 1] + 1:
                runs.append((self._vec[dep[start] : dep[i - 1] + 1], self._t[start:i]))
                start = i
        self._runs = tuple(runs)
        self._has_chk = mk > 0
        chk = self._chk  # a Python min is cheaper than a NumPy reduction for a few entries
        self._chk_min = (lambda: min(chk.tolist())) if mk <= 32 else chk.min
        self._upd: dict[str, np.ndarray] = {}

    def _varying(self, block: np.ndarray) -> bool:
        return bool(np.any(block != 0.0))

    def solver_form(self, simple_bounds: bool | None = None) -> SolverForm:
        """The two-sided problem this object hands its solver, after the preprocessing.

        ``simple_bounds`` (default: True for DAQP, False for OSQP) folds rows on a single
        variable into simple bounds on the first ``n_simple`` variables, as DAQP takes them.
        Theta-only rows are not part of the form (:attr:`SolverForm.chk_c`/``chk_S``
        hold them); an empty problem (:attr:`SolverForm.empty`) is never solved.
        Benchmarks use it to drive the raw solvers on exactly the problem we solve.
        """
        if simple_bounds is None:
            simple_bounds = self.solver == "daqp"
        return _solver_form(self.H, self.f0, self.F, self._rows, self.n_theta, simple_bounds)

    def _setup_daqp(self) -> None:
        r = self._rows
        form = _solver_form(self.H, self.f0, self.F, r, self.n_theta, True)
        self._A_daqp = form.A
        self._ms = form.n_bounded
        Su, cu, Sl, cl = form.Su, form.bu0, form.Sl, form.bl0
        self._layout(Su, cu, Sl, cl)
        self._sense0 = np.zeros(cu.size, dtype=np.intc)
        self._f_is_zero = form.f_is_zero
        self._direct: DirectDAQP | None = None
        self._model = None
        if r.empty:  # never reaches the solver (see solve_fast)
            return
        if not hasattr(daqp, "Model"):
            raise ControlError(
                "solver='daqp' needs daqp >= 0.8.7 (daqp.Model); upgrade daqp or pass solver='osqp'"
            )
        self._H_daqp = np.array(self.H, order="C")  # DAQP needs writable buffers
        # A linear term that is zero for every theta goes to DAQP as f = None: DAQP then
        # keeps no v = R^-T f, and each bound update costs O(m) instead of O(m nz)
        # (it recomputes d = b + M v in full otherwise; 6.7 -> 0.9 us for the 6-state
        # tube of benchmarks/README.md). Same minimizer, same iterations.
        f_arg = None if self._f_is_zero else self._f
        valid = _daqp_setting_names()
        unknown = set(self._options) - valid
        if unknown:
            raise ControlError(
                f"options has unknown DAQP settings {sorted(unknown)}; valid keys are "
                f"{sorted(valid)}"
            )
        settings = {"primal_tol": self.eps, **self._options}
        if set(settings) <= {"primal_tol"} and daqp_direct.available():
            # the same DAQP through its C API (no per-call allocations; daqp_direct.py)
            try:
                self._direct = DirectDAQP(
                    self._H_daqp, f_arg, self._A_daqp, self._u, self._l,
                    self._u.size - self._A_daqp.shape[0], settings["primal_tol"],
                )  # fmt: skip
            except ValueError as exc:
                raise ControlError(
                    f"DAQP setup failed ({exc}); H may be singular: make the weights "
                    "positive definite or use solver='osqp'"
                ) from exc
            self.solve_affine = self._solve_affine_direct  # type: ignore[method-assign]
            self.solve_affine_into = self._solve_affine_direct_into  # type: ignore[method-assign]
        else:
            self._model = daqp.Model()
            flag, _ = self._model.setup(
                self._H_daqp, f_arg, self._A_daqp, self._u, self._l, self._sense0
            )
            if flag < 0:
                raise ControlError(
                    f"DAQP setup failed (exit flag {flag}); H may be singular: make the "
                    "weights positive definite or use solver='osqp'"
                )
            self._model.settings = settings
        if self._varying(self.F):
            self._upd["f"] = self._f
        # DAQP reads bounds through the pointers given at setup (our buffer views) and one
        # update flag (DAQP_UPDATE_d) refreshes both sides, so passing one side suffices.
        if self._varying(Su):
            self._upd["bupper"] = self._u
        elif self._varying(Sl):
            self._upd["blower"] = self._l
        self._upd_cold = {**self._upd, "sense": self._sense0} if cu.size else self._upd

    def _setup_osqp(self) -> None:
        import scipy.sparse as sp

        r = self._rows
        self._layout(r.Su, _clip_inf(r.cu), r.Sl, _clip_inf(r.cl))
        if r.empty:  # never reaches the solver (see solve_fast)
            return
        settings = {
            "verbose": False,
            "eps_abs": self.eps,
            "eps_rel": self.eps,
            "eps_prim_inf": self.eps,
            "eps_dual_inf": self.eps,
            "polishing": False,  # OSQP prints "Polishing not needed" even when quiet
            "warm_starting": self.warm_start,
            "max_iter": 20000,
            **self._options,
        }
        self._osqp = _osqp()[0].OSQP()
        self._osqp.setup(
            sp.triu(sp.csc_matrix(self.H), format="csc"),
            self._f.copy(),
            sp.csc_matrix(r.A),
            self._l.copy(),
            self._u.copy(),
            **settings,
        )
        for name, view, M in (("q", self._f, self.F), ("u", self._u, r.Su), ("l", self._l, r.Sl)):
            if self._varying(M):
                self._upd[name] = view

    # --------------------------------------------------------------------------- online

    def _theta(self, theta: Any) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        if theta.shape != self._theta_shape:
            raise ControlError(
                f"theta has shape {theta.shape}; pass a 1-D array of length {self.n_theta}"
            )
        return theta

    def solve_fast(self, theta: np.ndarray) -> tuple[np.ndarray | None, str, int, float]:
        """Solve without building a result: ``(z or None, status, iterations, fval)``.

        For callers on a hot path that already pass ``theta`` as a float array of shape
        ``(n_theta,)``; raises ValueError only for a non-finite theta.
        """
        t = self._t
        self._Mt.dot(theta, out=t)
        t += self._ct
        return self._solve_vectors()

    def solve_affine(self, theta1: np.ndarray) -> tuple[np.ndarray | None, str, int, float]:
        """:meth:`solve_fast` for ``theta1 = [theta, 1.0]`` (shape ``(n_theta + 1,)``, the
        caller keeps the trailing 1): the constant terms come out of the same product."""
        self._Mt1.dot(theta1, out=self._t)
        return self._solve_vectors()

    def solve_affine_into(self, theta1: np.ndarray, out: np.ndarray) -> tuple[bool, str, int]:
        """:meth:`solve_affine` writing the minimizer into ``out`` (``(n_z,)`` floats,
        written only on success); returns ``(feasible, status, iterations)``."""
        z, status, iters, _ = self.solve_affine(theta1)
        if z is None:
            return False, status, iters
        out[...] = z
        return True, status, iters

    def _solve_affine_direct_into(
        self, theta1: np.ndarray, out: np.ndarray
    ) -> tuple[bool, str, int]:
        """:meth:`solve_affine_into` on :class:`DirectDAQP`, inlined (the online hot path)."""
        t = self._t
        self._Mt1.dot(theta1, out=t)
        if not math.isfinite(t[-1]):
            raise ControlError(NONFINITE_THETA)
        for dst, src in self._runs:
            dst[...] = src
        if self._has_chk and self._chk_min() < -self.eps:
            return False, _STATUS_THETA, 0
        d = self._direct
        flag = d.update(*(d.cold_args if self._cold else d.warm_args))
        if flag >= 0:
            d.solve(*d.solve_args)
            res = d.result
            if res.exitflag == 1:
                self._cold = self._no_warm
                out[...] = d.x
                return True, "optimal", res.iter
            flag, iters = res.exitflag, res.iter
        else:
            iters = 0
        self._cold = True
        return False, daqp_status(flag), iters

    def _solve_affine_direct(
        self, theta1: np.ndarray
    ) -> tuple[np.ndarray | None, str, int, float]:
        """:meth:`solve_affine` on :class:`DirectDAQP`."""
        d = self._direct
        ok, status, iters = self._solve_affine_direct_into(theta1, d.x)
        if not ok:
            return None, status, iters, math.nan
        return d.x.copy(), status, iters, d.fval

    def _solve_vectors(self) -> tuple[np.ndarray | None, str, int, float]:
        t = self._t
        if not math.isfinite(t[-1]):
            raise ControlError(NONFINITE_THETA)
        for dst, src in self._runs:
            dst[...] = src
        if self._empty:
            return None, _STATUS_EMPTY, 0, math.nan
        if self._has_chk and self._chk_min() < -self.eps:
            return None, _STATUS_THETA, 0, math.nan
        if self._is_daqp:
            direct = self._direct
            if direct is not None:
                flag, iters = direct.step(self._cold)
                if flag == 1:
                    self._cold = self._no_warm
                    return direct.x.copy(), "optimal", iters, direct.fval
                self._cold = True
                return None, daqp_status(flag), iters, math.nan
            model = self._model
            model.update(**(self._upd_cold if self._cold else self._upd))
            z, fval, flag, info = model.solve()
            if flag == 1:
                self._cold = self._no_warm
                return z, "optimal", info["iterations"], math.nan if self._f_is_zero else fval
            self._cold = True
            status = daqp_status(flag)
            return None, status, info["iterations"], math.nan
        solver = self._osqp
        if self._upd:
            solver.update(**self._upd)
        if self._cold:
            solver.warm_start(x=np.zeros(self.n_z), y=np.zeros(self._u.size))
        res = solver.solve(raise_error=False)
        info = res.info
        ok = info.status_val == _osqp()[1]
        self._cold = not ok or not self.warm_start
        if ok:
            return np.array(res.x, dtype=float), info.status, int(info.iter), float(info.obj_val)
        return None, info.status, int(info.iter), math.nan

    def solve(self, theta: np.ndarray) -> QPResult:
        """Solve for one parameter; never raises on infeasibility or solver failure."""
        t0 = time.perf_counter()
        theta = self._theta(theta)
        z, status, iters, fval = self.solve_fast(theta)
        ok = z is not None
        if not ok:
            z = np.full(self.n_z, np.nan)
        elif self._is_daqp and self._f_is_zero:  # DAQP reports none for f = None
            fval = 0.5 * float(z @ self.H.dot(z))
        return QPResult(z, status, ok, iters, time.perf_counter() - t0, fval)

    @property
    def layout(self) -> dict[str, Any]:
        """How the constraints reached the solver (after dropping, pairing, merging)."""
        r = self._rows
        ms = self._ms if self.solver == "daqp" else 0
        return {
            "input_rows": self.n_constraints,
            "simple_bounds": ms,
            "solver_rows": int(r.A.shape[0]) - ms,
            "two_sided": int(np.sum(np.isfinite(r.cu) & np.isfinite(r.cl))),
            "theta_only": int(r.chk_c.size),
            "updated": tuple(self._upd),
        }

    def reset(self) -> None:
        """Forget the warm start: the next solve starts from an empty working set."""
        self._cold = True

    def data(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The explicit QP ``(H, f, G, b)`` for one theta: ``min 0.5z'Hz + f'z, G z <= b``.

        ``b`` has ``+inf`` replaced by DAQP's infinity; feed it to :func:`solve_daqp_raw`
        or :func:`solve_osqp_raw` to solve the same QP without any reuse.
        """
        theta = self._theta(theta)
        f = self.f0 + self.F @ theta
        b = _clip_inf(self.g0 + self.S @ theta)
        return np.array(self.H), f, np.array(self.G), b

    def objective(self, z: np.ndarray, theta: np.ndarray) -> float:
        """``0.5 z'Hz + (f0 + F theta)'z``."""
        z = _vector("z", z, self.n_z)
        theta = self._theta(theta)
        return float(0.5 * z @ self.H @ z + (self.f0 + self.F @ theta) @ z)


# ------------------------------------------------------------------- raw reference calls


def solve_daqp_raw(
    H: np.ndarray, f: np.ndarray, G: np.ndarray, b: np.ndarray, eps: float = 1e-6
) -> QPResult:
    """One plain ``daqp.solve(H, f, G, b)`` (setup + solve, nothing reused); for benchmarks."""
    t0 = time.perf_counter()
    z, fval, flag, info = daqp.solve(H, f, G, b, primal_tol=eps)
    dt = time.perf_counter() - t0
    ok = flag == 1
    return QPResult(
        z if ok else np.full(H.shape[0], np.nan),
        daqp_status(flag),
        ok,
        int(info["iterations"]),
        dt,
        float(fval) if ok else math.nan,
    )


def solve_osqp_raw(
    H: np.ndarray, f: np.ndarray, G: np.ndarray, b: np.ndarray, eps: float = 1e-6
) -> QPResult:
    """OSQP set up from scratch and solved once (no warm start); for benchmarks."""
    import scipy.sparse as sp

    t0 = time.perf_counter()
    solver = _osqp()[0].OSQP()
    solver.setup(
        sp.triu(sp.csc_matrix(H), format="csc"),
        np.asarray(f, dtype=float),
        sp.csc_matrix(G),
        np.full(G.shape[0], -np.inf),
        np.minimum(b, DAQP_INF),
        verbose=False,
        eps_abs=eps,
        eps_rel=eps,
        polishing=False,
        max_iter=20000,
    )
    res = solver.solve(raise_error=False)
    dt = time.perf_counter() - t0
    ok = res.info.status_val == _osqp()[1]
    return QPResult(
        np.array(res.x, dtype=float) if ok else np.full(H.shape[0], np.nan),
        res.info.status,
        ok,
        int(res.info.iter),
        dt,
        float(res.info.obj_val) if ok else math.nan,
    )
