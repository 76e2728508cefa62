"""Condensed linear MPC: nominal (3.19) and tube (2.33)-(2.38) / (3.23) problems.

The prediction ``xbar_{i+1} = A xbar_i + B ubar_i`` (2.21)/(2.34)/(3.23c) is condensed once:

    xbar = Phi xbar_0 + Gamma ubar,    Phi = [I; A; ...; A^N],

so the optimal control problem becomes a :class:`~lossympc.control.qp.ParametricQP` in the
measured or estimated state ``theta = x``:

- ``initial="fixed"`` (nominal MPC (3.19)): ``xbar_0 = x``, ``z = ubar``;
- ``initial="tube"`` (tube MPC (2.33)-(2.38), (3.23)): ``xbar_0`` is a decision variable
  with ``x - xbar_0 in S`` (2.35), ``z = [xbar_0, ubar]``.

Cost (2.33), (2.39), (2.40): ``V_N = sum_{i<N} 0.5 (xbar_i'Q xbar_i + ubar_i'R ubar_i)
+ 0.5 xbar_N'P xbar_N``. (3.19a)/(3.23a) omit the factor 0.5, which does not change the
minimizer; (3.19a) has no terminal cost, which ``P=None`` gives.

Constraints are polytopes ``{v : H v <= h}`` given as ``(H, h)`` (or any object with
attributes ``A`` and ``b``, the sets JSON convention); ``None`` means no constraint.
``xbar_i in X`` for ``i = 1..N-1`` (2.36)/(3.19c)/(3.23d), ``ubar_i in U`` for
``i = 0..N-1`` (2.37), ``xbar_N in Xf`` (2.38). Pass the tightened ``Xbar``/``Ubar`` of
(2.29)-(2.30) or (3.26) yourself; this module does no set arithmetic.

The first predicted state ``xbar_0`` is governed by ``X_first``: ``"X"`` (default) applies
``X`` as the equations state (``i = 0`` in (2.36)/(3.19c)); ``None`` drops it; a polytope
uses that set instead. In ``"fixed"`` mode ``xbar_0 = x`` does not depend on the decision,
so the constraint is checked on ``x`` before the solver runs and a violation returns
``feasible=False`` with status ``"infeasible (theta-only constraint)"``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lossympc.control.qp import ControlError, ParametricQP, Solver

__all__ = ["HRep", "LinearMPC", "MPCSolution", "as_hrep", "condense", "stacked_state_weight"]

#: ``(H, h)`` meaning ``{v : H v <= h}``.
HRep = tuple[np.ndarray, np.ndarray]
Initial = Literal["fixed", "tube"]


@dataclass(frozen=True, slots=True)
class MPCSolution:
    """Result of one online MPC step.

    ``ubar`` is ``(N, m)`` (``ubar[i] = ubar_{k+i|k}``), ``xbar`` is ``(N+1, n)``
    (``xbar[0]`` is the nominal initial state, equal to ``x`` in ``"fixed"`` mode); both
    are NaN when ``feasible`` is False. ``status`` is the solver's status string,
    ``solve_time`` the wall-clock seconds of the whole ``solve`` call.
    """

    feasible: bool
    status: str
    ubar: np.ndarray
    xbar: np.ndarray
    solve_time: float
    iterations: int

    def control(self, x: np.ndarray, K: np.ndarray | None = None) -> np.ndarray:
        """Applied input ``u = ubar_0 + K (x - xbar_0)``, (2.23)/(3.24); ``ubar_0`` if K is None.

        When the C-A packet is lost, (2.25) applies the stored ``ubar[p]`` without feedback.
        """
        u = self.ubar[0].copy()
        if K is not None:
            u += np.asarray(K, dtype=float) @ (np.asarray(x, dtype=float) - self.xbar[0])
        return u


_new = object.__new__
_set = tuple(getattr(MPCSolution, f).__set__ for f in MPCSolution.__slots__)


def _solution(
    feasible: bool, status: str, ubar: np.ndarray, xbar: np.ndarray, t: float, iters: int
) -> MPCSolution:
    """``MPCSolution(...)`` at half the cost of the frozen ``__init__`` (online hot path)."""
    sol = _new(MPCSolution)
    _set[0](sol, feasible)
    _set[1](sol, status)
    _set[2](sol, ubar)
    _set[3](sol, xbar)
    _set[4](sol, t)
    _set[5](sol, iters)
    return sol


# ------------------------------------------------------------------------------ inputs


def _square(name: str, M: Any, n: int) -> np.ndarray:
    M = np.atleast_2d(np.asarray(M, dtype=float))
    if M.shape != (n, n):
        raise ControlError(f"{name} has shape {M.shape}; it must be ({n}, {n})")
    if not np.all(np.isfinite(M)):
        raise ControlError(f"{name} contains NaN or inf; pass finite entries")
    scale = max(1.0, float(np.abs(M).max()))
    if np.abs(M - M.T).max() > 1e-9 * scale:
        raise ControlError(f"{name} must be symmetric; pass 0.5 * ({name} + {name}.T)")
    M = 0.5 * (M + M.T)
    if np.linalg.eigvalsh(M).min() < -1e-10 * scale:
        raise ControlError(f"{name} must be positive semidefinite; check the weight")
    return M


def as_hrep(name: str, P: Any, dim: int) -> HRep | None:
    """Normalize ``(H, h)`` or an object with ``A``/``b`` to float arrays; None passes."""
    if P is None:
        return None
    if hasattr(P, "A") and hasattr(P, "b"):
        H, h = P.A, P.b
    else:
        try:
            H, h = P
        except (TypeError, ValueError) as exc:
            raise ControlError(
                f"{name} must be a pair (H, h) meaning {{v : H v <= h}}, an object with "
                f"attributes A and b, or None; got {type(P).__name__}"
            ) from exc
    H = np.atleast_2d(np.asarray(H, dtype=float))
    h = np.asarray(h, dtype=float).reshape(-1)
    if H.shape[1] != dim:
        raise ControlError(f"{name}: H has {H.shape[1]} columns; it must have {dim}")
    if h.size != H.shape[0]:
        raise ControlError(f"{name}: h has {h.size} entries but H has {H.shape[0]} rows")
    if not np.all(np.isfinite(H)):
        raise ControlError(f"{name}: H contains NaN or inf; pass finite entries")
    if np.any(np.isnan(h)) or np.any(h == -np.inf):
        raise ControlError(f"{name}: h contains NaN or -inf; use +inf for an absent bound")
    return H, h


def condense(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """``(Phi, Gamma)`` of the stacked prediction ``xbar = Phi xbar_0 + Gamma ubar``
    (2.21), ``i = 0..N``: ``Phi`` ``((N+1) n, n)`` = ``[I; A; ...; A^N]``, ``Gamma``
    ``((N+1) n, N m)`` with block ``(i, j)`` = ``A^(i-1-j) B`` for ``j < i``."""
    n, m = B.shape
    Apow = [np.eye(n)]
    for _ in range(N):
        Apow.append(A @ Apow[-1])
    Gamma = np.zeros(((N + 1) * n, N * m))
    for i in range(1, N + 1):
        for j in range(i):
            Gamma[i * n : (i + 1) * n, j * m : (j + 1) * m] = Apow[i - 1 - j] @ B
    return np.vstack(Apow), Gamma


def stacked_state_weight(Q: np.ndarray, P: np.ndarray, N: int) -> np.ndarray:
    """``blockdiag(Q, ..., Q, P)`` (``N`` copies of ``Q``): the state cost of (2.39)-(2.40)
    on the stacked prediction ``x̄_0..x̄_N``."""
    n = Q.shape[0]
    Qbar = np.zeros(((N + 1) * n, (N + 1) * n))
    for i in range(N):
        Qbar[i * n : (i + 1) * n, i * n : (i + 1) * n] = Q
    Qbar[N * n :, N * n :] = P
    return Qbar


# --------------------------------------------------------------------------- LinearMPC


class LinearMPC:
    """Condensed linear MPC problem, built once; ``solve(x)`` is the online step.

    Parameters
    ----------
    A, B : dynamics ``(n, n)``, ``(n, m)`` of the nominal model (2.21)/(3.21).
    Q, R : stage weights (2.39); P : terminal weight (2.40) or None for none (3.19a).
    N : horizon (>= 1).
    X, U, Xf : state, input and terminal polytopes (tightened ones for tube MPC) or None.
    initial : ``"fixed"`` (3.19) or ``"tube"`` ((2.33)-(2.38), (3.23)).
    S : tube cross-section ``{e : Hs e <= hs}`` with ``x - xbar_0 in S`` (2.35); required
        for ``"tube"``. (3.23b) writes ``xbar_0 in x + Z``; the two agree for symmetric sets.
    X_first : constraint on ``xbar_0``: ``"X"`` (default), None, or a polytope.
    solver, eps, warm_start, options : passed to :class:`ParametricQP`.
    aux : optional ``(na, n)`` matrix evaluated on ``x`` in the QP's own product at every
        solve; :attr:`aux_value` then holds ``aux @ x`` (a view, overwritten by the next
        solve). Controllers use it for the state terms of their first input.

    Attributes ``Ez`` ``((N+1) n, nz)`` and ``Et`` ``((N+1) n, n)`` give the stacked
    prediction ``xbar = Ez z + Et x`` of a minimizer ``z``.
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        P: np.ndarray | None,
        N: int,
        X: Any = None,
        U: Any = None,
        Xf: Any = None,
        *,
        initial: Initial = "fixed",
        S: Any = None,
        X_first: Any = "X",
        solver: Solver = "daqp",
        eps: float = 1e-6,
        warm_start: bool = True,
        options: dict[str, Any] | None = None,
        aux: np.ndarray | None = None,
    ) -> None:
        A = np.atleast_2d(np.asarray(A, dtype=float))
        n = A.shape[0]
        if A.shape != (n, n) or not np.all(np.isfinite(A)):
            raise ControlError(f"A must be a finite square matrix; got shape {A.shape}")
        B = np.asarray(B, dtype=float)
        if B.ndim == 1 and B.size == n:
            B = B.reshape(n, 1)
        if B.ndim != 2 or B.shape[0] != n or B.shape[1] == 0 or not np.all(np.isfinite(B)):
            raise ControlError(f"B must be a finite ({n}, m) matrix; got shape {np.shape(B)}")
        m = B.shape[1]
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ControlError(f"N must be a positive integer horizon; got {N!r}")
        N = int(N)
        Q = _square("Q", Q, n)
        R = _square("R", R, m)
        P = np.zeros((n, n)) if P is None else _square("P", P, n)
        if initial not in ("fixed", "tube"):
            raise ControlError(f"initial must be 'fixed' or 'tube'; got {initial!r}")
        X = as_hrep("X", X, n)
        U = as_hrep("U", U, m)
        Xf = as_hrep("Xf", Xf, n)
        if isinstance(X_first, str):
            if X_first != "X":
                raise ControlError(f"X_first must be 'X', None or a polytope; got {X_first!r}")
            X0 = X
        else:
            X0 = as_hrep("X_first", X_first, n)
        if initial == "tube":
            if S is None:
                raise ControlError("initial='tube' needs S, the set with x - xbar_0 in S (2.35)")
            S = as_hrep("S", S, n)
        elif S is not None:
            raise ControlError("S is only used with initial='tube'; drop it or set initial='tube'")

        self.A, self.B, self.Q, self.R, self.P, self.N = A, B, Q, R, P, N
        self.n, self.m, self.initial = n, m, initial
        self.X, self.U, self.Xf, self.X_first, self.S = X, U, Xf, X0, S

        # condensing: xbar = Phi xbar_0 + Gamma ubar (stacked i = 0..N)
        Phi, Gamma = condense(A, B, N)
        self.Phi, self.Gamma = Phi, Gamma
        Qbar = stacked_state_weight(Q, P, N)
        Rbar = np.kron(np.eye(N), R)
        tube = initial == "tube"
        nx0 = n if tube else 0
        nz = nx0 + N * m
        # xbar = Ez z + Et theta
        Ez = np.hstack([Phi, Gamma]) if tube else Gamma
        Et = np.zeros_like(Phi) if tube else Phi
        Hqp = Ez.T @ Qbar @ Ez
        Hqp[nx0:, nx0:] += Rbar
        F = Ez.T @ Qbar @ Et

        G, g, Sm = [], [], []

        def add(Hc: np.ndarray, hc: np.ndarray, Gz: np.ndarray, Gt: np.ndarray) -> None:
            # Hc (Gz z + Gt theta) <= hc
            G.append(Hc @ Gz)
            g.append(hc)
            Sm.append(-(Hc @ Gt))

        def rows(i: int) -> slice:
            return slice(i * n, (i + 1) * n)

        if X0 is not None:
            add(*X0, Ez[rows(0)], Et[rows(0)])
        if X is not None:
            for i in range(1, N):
                add(*X, Ez[rows(i)], Et[rows(i)])
        if Xf is not None:
            add(*Xf, Ez[rows(N)], Et[rows(N)])
        if U is not None:
            Hu, hu = U
            for i in range(N):
                Eu = np.zeros((m, nz))
                Eu[:, nx0 + i * m : nx0 + (i + 1) * m] = np.eye(m)
                add(Hu, hu, Eu, np.zeros((m, n)))
        if tube:
            Hs, hs = S
            Ex0 = np.zeros((n, nz))
            Ex0[:, :n] = -np.eye(n)
            add(Hs, hs, Ex0, np.eye(n))  # Hs (theta - xbar_0) <= hs
        Gm = np.vstack(G) if G else np.zeros((0, nz))
        gm = np.concatenate(g) if g else np.zeros(0)
        Sq = np.vstack(Sm) if Sm else np.zeros((0, n))

        # xbar = Ez z + Et x; the free response Et x = Phi x comes out of the QP's own
        # product (aux) in "fixed" mode, and is zero in "tube" mode
        if aux is not None:
            aux = np.atleast_2d(np.asarray(aux, dtype=float))
            if aux.ndim != 2 or aux.shape[1] != n:
                raise ControlError(f"aux has shape {aux.shape}; it must have {n} columns")
        own = np.zeros((0, n)) if tube else Phi
        extra = np.zeros((0, n)) if aux is None else aux
        self.qp = ParametricQP(
            Hqp, np.zeros(nz), F, Gm, gm, Sq,
            solver=solver, eps=eps, warm_start=warm_start, options=options,
            aux=np.vstack([own, extra]) if own.size or extra.size else None,
        )  # fmt: skip
        self._nx0 = nx0
        self._xshape = (n,)
        self._Ez = np.ascontiguousarray(Ez)
        self.Ez, self.Et = self._Ez, np.ascontiguousarray(Et)
        for M in (self.Ez, self.Et):
            M.setflags(write=False)
        no = own.shape[0]
        self._free = None if tube else self.qp.aux_value[:no]
        self.aux_value = self.qp.aux_value[no:] if aux is not None else np.zeros(0)
        self._ushape = (N, m)
        self._xbshape = (N + 1, n)
        self._nan_u = np.full((N, m), np.nan)
        self._nan_x = np.full((N + 1, n), np.nan)
        self._nan_u.setflags(write=False)
        self._nan_x.setflags(write=False)

    # --------------------------------------------------------------------------- online

    def solve(self, x: np.ndarray) -> MPCSolution:
        """One MPC step for the measured/estimated state ``x``; never raises on infeasibility."""
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        if x.shape != self._xshape:
            raise ControlError(f"x has shape {x.shape}; pass a 1-D state of length {self.n}")
        z, status, iters, _ = self.qp.solve_fast(x)
        if z is None:
            return _solution(
                False, status, self._nan_u, self._nan_x, time.perf_counter() - t0, iters
            )
        xbar = self._Ez.dot(z)
        if self._free is not None:
            xbar += self._free
        xbar = xbar.reshape(self._xbshape)
        ubar = (z[self._nx0 :] if self._nx0 else z).reshape(self._ushape)
        return _solution(True, status, ubar, xbar, time.perf_counter() - t0, iters)

    # -------------------------------------------------------------------------- offline

    def _plan(self, ubar: Any, xbar0: Any) -> tuple[np.ndarray, np.ndarray]:
        u = np.asarray(ubar, dtype=float)
        if u.size != self.N * self.m:
            raise ControlError(f"ubar has shape {u.shape}; pass ({self.N}, {self.m})")
        x0 = np.asarray(xbar0, dtype=float).reshape(-1)
        if x0.size != self.n:
            raise ControlError(f"xbar0 has {x0.size} entries; pass a state of length {self.n}")
        return u.reshape(self.N, self.m), x0

    def predict(self, xbar0: np.ndarray, ubar: np.ndarray) -> np.ndarray:
        """Nominal prediction (2.21): ``(N+1, n)`` states from ``xbar0`` under ``ubar``."""
        u, x0 = self._plan(ubar, xbar0)
        return (self.Phi @ x0 + self.Gamma @ u.reshape(-1)).reshape(self.N + 1, self.n)

    def cost(self, ubar: np.ndarray, xbar0: np.ndarray) -> float:
        """``V_N(xbar0, ubar)`` of (2.33) with (2.39)-(2.40), 0.5 factors included."""
        u, x0 = self._plan(ubar, xbar0)
        xs = self.predict(x0, u)
        stage = np.einsum("ij,jk,ik->", xs[:-1], self.Q, xs[:-1])
        stage += np.einsum("ij,jk,ik->", u, self.R, u)
        return float(0.5 * (stage + xs[-1] @ self.P @ xs[-1]))

    def constraint_violation(self, x: np.ndarray, ubar: np.ndarray, xbar0: Any = None) -> float:
        """Largest violation ``max(G z - g0 - S x)`` of the QP's constraints (<= 0: all hold).

        ``xbar0`` is required in ``"tube"`` mode (it is ``x`` in ``"fixed"`` mode).
        """
        x = np.asarray(x, dtype=float).reshape(-1)
        if self.initial == "tube":
            if xbar0 is None:
                raise ControlError("constraint_violation needs xbar0 in 'tube' mode")
            u, x0 = self._plan(ubar, xbar0)
            z = np.concatenate([x0, u.reshape(-1)])
        else:
            u, _ = self._plan(ubar, x)
            z = u.reshape(-1)
        qp = self.qp
        r = qp.G @ z - qp.g0 - qp.S @ x
        r = r[np.isfinite(qp.g0)]
        return float(r.max()) if r.size else -np.inf
