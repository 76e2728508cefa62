"""Tube MPC with a zonotope cross-section Z: the initial constraint lifted onto generators.

The tube OCP (3.23)/(2.33)-(2.38) needs ``x - x̄_0 ∈ Z``. For a zonotope
``Z = c + {G ξ : ||ξ||_∞ <= 1}`` (``G`` is n × p, p often hundreds: the certified mRPI of
:func:`lossympc.sets.zonotope_rpi.mrpi_zonotope`) the H-representation is out of reach, so
the constraint is written exactly with lifted variables:

    x̄_0 = x - c - G ξ,   -1 <= ξ <= 1.

``x̄_0`` is eliminated: the decision is ``z = [ξ, ū]`` (p + N m), the prediction
``x̄ = Φ (x - c) - Φ G ξ + Γ ū`` (condensed as in :mod:`lossympc.control.linear_mpc`), and
the bounds on ξ are the QP solver's simple bounds. The cost depends on ξ only through
``x̄_0``, so its Hessian is singular in ξ (rank <= n); a regularization ``δ/2 ||ξ||²`` with
``δ = reg · max diag`` (default ``reg = 1e-9``) makes it positive definite for DAQP. It only
picks among the ξ giving the same ``x̄_0``; its effect on the optimal ``x̄_0, ū`` is of order
``δ p`` in the cost, and the constraints (membership included) are unchanged, so every
returned plan satisfies ``x - x̄_0 ∈ Z`` exactly (up to the solver's tolerance on ξ).

No generator reduction is done: a reduced (outer) zonotope of an RPI set is not RPI in
general. The sound way to fewer generators is a coarser certified Z (``rel_eps`` of
:func:`lossympc.control.design.design_tube`), which keeps its own certificate.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from lossympc.control.linear_mpc import (
    MPCSolution,
    _square,
    as_hrep,
    condense,
    stacked_state_weight,
)
from lossympc.control.qp import ControlError, ParametricQP, Solver
from lossympc.sets.zonotope import Zonotope

__all__ = ["ZonotopeTubeController", "ZonotopeTubeMPC", "ocp_feasible_zonotope"]


class ZonotopeTubeMPC:
    """Condensed tube MPC with ``x - x̄_0 ∈ Z`` for a zonotope Z; ``solve(x)`` per step.

    Parameters
    ----------
    A, B : (n, n), (n, m) arrays
        Nominal model ``x̄+ = A x̄ + B ū``.
    Q, R : (n, n) PSD, (m, m) PD arrays
        Stage weights; ``P`` (n, n) the terminal weight or None. Cost
        ``Σ_{i<N} 0.5 (x̄_i'Q x̄_i + ū_i'R ū_i) + 0.5 x̄_N'P x̄_N`` as in LinearMPC.
    N : int
        Horizon (steps).
    X, U, Xf : polytopes ``(H, h)`` / objects with ``A``, ``b`` (the tightened X̄, Ū and
        X_f), or None. X̄ applies to ``x̄_0 .. x̄_{N-1}`` (``X_first="X"``, LinearMPC's
        default), Ū to ``ū_0 .. ū_{N-1}``, X_f to ``x̄_N``.
    Z : Zonotope
        The tube cross-section, ``x - x̄_0 ∈ Z`` (units of x).
    X_first : "X" (default), None, or a polytope for ``x̄_0``.
    solver, eps, warm_start, options : passed to :class:`ParametricQP`.
    reg : float
        Relative regularization of the ξ block (see the module docstring); > 0 for DAQP.

    Attributes
    ----------
    qp : ParametricQP
        The QP in ``theta = x``, ``z = [ξ, ū]``.
    n_xi : int
        Number of lifted variables (generators of Z).
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        Q: np.ndarray,
        R: np.ndarray,
        P: np.ndarray | None,
        N: int,
        X: Any,
        U: Any,
        Xf: Any,
        Z: Zonotope,
        *,
        X_first: Any = "X",
        solver: Solver = "daqp",
        eps: float = 1e-6,
        warm_start: bool = True,
        options: dict[str, Any] | None = None,
        reg: float = 1e-9,
    ) -> None:
        A = np.atleast_2d(np.asarray(A, dtype=float))
        n = A.shape[0]
        if A.shape != (n, n) or not np.all(np.isfinite(A)):
            raise ControlError(f"A must be a finite square matrix; got shape {A.shape}")
        B = np.asarray(B, dtype=float).reshape(n, -1)
        m = B.shape[1]
        if isinstance(N, bool) or not isinstance(N, (int, np.integer)) or N < 1:
            raise ControlError(f"N must be a positive integer horizon; got {N!r}")
        N = int(N)
        if not isinstance(Z, Zonotope) or Z.dim != n:
            raise ControlError(
                f"Z must be a {n}-D Zonotope (the tube cross-section x - xbar_0 in Z); got"
                f" {Z!r}"
            )
        if not reg > 0:
            raise ControlError(f"reg must be positive (DAQP needs a definite Hessian); got {reg}")
        Q, R = _square("Q", Q, n), _square("R", R, m)
        P = np.zeros((n, n)) if P is None else _square("P", P, n)
        X, U, Xf = as_hrep("X", X, n), as_hrep("U", U, m), as_hrep("Xf", Xf, n)
        if isinstance(X_first, str):
            if X_first != "X":
                raise ControlError(f"X_first must be 'X', None or a polytope; got {X_first!r}")
            X0 = X
        else:
            X0 = as_hrep("X_first", X_first, n)
        c, Gz = np.asarray(Z.c, float), np.asarray(Z.G, float)
        p = Gz.shape[1]
        self.A, self.B, self.Q, self.R, self.P, self.N = A, B, Q, R, P, N
        self.n, self.m, self.n_xi, self.Z = n, m, p, Z

        Phi, Gamma = condense(A, B, N)
        self.Phi, self.Gamma = Phi, Gamma
        # x̄ = Ez z + Phi x + off, z = [ξ, ū]
        Ez = np.hstack([-Phi @ Gz, Gamma])
        off = -Phi @ c
        nz = p + N * m
        Qbar = stacked_state_weight(Q, P, N)
        Hqp = Ez.T @ Qbar @ Ez
        Hqp[p:, p:] += np.kron(np.eye(N), R)
        Hqp = 0.5 * (Hqp + Hqp.T)
        self.reg = float(reg) * max(float(np.max(np.diag(Hqp))), 1e-300)
        Hqp[:p, :p] += self.reg * np.eye(p)
        F = Ez.T @ Qbar @ Phi
        f0 = Ez.T @ Qbar @ off

        G, g, Sm = [], [], []

        def add(Hc: np.ndarray, hc: np.ndarray, rows: slice) -> None:
            # Hc (Ez z + Phi x + off) <= hc
            G.append(Hc @ Ez[rows])
            g.append(hc - Hc @ off[rows])
            Sm.append(-(Hc @ Phi[rows]))

        def rows(i: int) -> slice:
            return slice(i * n, (i + 1) * n)

        if X0 is not None:
            add(*X0, rows(0))
        if X is not None:
            for i in range(1, N):
                add(*X, rows(i))
        if Xf is not None:
            add(*Xf, rows(N))
        if U is not None:
            Hu, hu = U
            for i in range(N):
                Eu = np.zeros((m, nz))
                Eu[:, p + i * m : p + (i + 1) * m] = np.eye(m)
                G.append(Hu @ Eu)
                g.append(hu)
                Sm.append(np.zeros((Hu.shape[0], n)))
        Exi = np.zeros((2 * p, nz))  # -1 <= ξ <= 1
        Exi[:p, :p] = np.eye(p)
        Exi[p:, :p] = -np.eye(p)
        G.append(Exi)
        g.append(np.ones(2 * p))
        Sm.append(np.zeros((2 * p, n)))
        self.qp = ParametricQP(
            Hqp, f0, F, np.vstack(G), np.concatenate(g), np.vstack(Sm),
            solver=solver, eps=eps, warm_start=warm_start, options=options, aux=Phi,
        )  # fmt: skip
        self._Ez = np.ascontiguousarray(Ez)
        self._off = off
        self._nan_u = np.full((N, m), np.nan)
        self._nan_x = np.full((N + 1, n), np.nan)
        self._nan_u.setflags(write=False)
        self._nan_x.setflags(write=False)
        self.xi = np.full(p, np.nan)

    def solve(self, x: np.ndarray) -> MPCSolution:
        """One tube-MPC step at the state ``x`` (n,); never raises on infeasibility.

        Returns an :class:`MPCSolution` (``xbar[0]`` the optimal nominal initial state,
        ``x - xbar[0] = c + G ξ`` with ``ξ`` kept in :attr:`xi`).
        """
        t0 = time.perf_counter()
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise ControlError(f"x has shape {x.shape}; pass a 1-D state of length {self.n}")
        z, status, iters, _ = self.qp.solve_fast(x)
        if z is None:
            self.xi.fill(np.nan)
            return MPCSolution(False, status, self._nan_u, self._nan_x,
                               time.perf_counter() - t0, iters)
        xbar = (self._Ez @ z + self.qp.aux_value + self._off).reshape(self.N + 1, self.n)
        np.copyto(self.xi, z[: self.n_xi])
        ubar = z[self.n_xi :].reshape(self.N, self.m)
        return MPCSolution(True, status, ubar, xbar, time.perf_counter() - t0, iters)


def ocp_feasible_zonotope(
    A: np.ndarray,
    B: np.ndarray,
    N: int,
    X_bar: Any,
    U_bar: Any,
    X_f: Any,
    x: np.ndarray,
    Z: Zonotope,
) -> tuple[bool, float]:
    """Is the tube OCP with ``x - x̄_0 ∈ Z`` (Z a zonotope) feasible at ``x``?

    The zonotope counterpart of :func:`lossympc.control.design.ocp_feasible`: one LP over
    ``(x̄_0, ū, ξ, t)`` with ``x̄_0 = x - c - G ξ``, ``-1 <= ξ <= 1`` held exactly, maximizing
    the smallest normalized slack ``t`` (units of x and u) of the polytope constraints
    ``x̄_i ∈ X̄`` (i < N), ``x̄_N ∈ X_f``, ``ū_i ∈ Ū``. Returns ``(t >= 0, t)``;
    ``(False, -inf)`` when even the membership cannot hold.
    """
    from scipy.optimize import linprog

    A = np.atleast_2d(np.asarray(A, float))
    B = np.asarray(B, float).reshape(A.shape[0], -1)
    n, m = B.shape
    c, Gz = np.asarray(Z.c, float), np.asarray(Z.G, float)
    p = Gz.shape[1]
    nv = n + N * m + p + 1  # x̄_0, ū, ξ, t
    rows, rhs = [], []

    def add(H: np.ndarray, h: np.ndarray, coef: np.ndarray) -> None:
        norms = np.linalg.norm(H, axis=1)
        rows.append(np.hstack([H @ coef, np.zeros((H.shape[0], p)), norms[:, None]]))
        rhs.append(h)

    Ai = np.eye(n)
    for i in range(N + 1):
        cu = np.zeros((n, N * m))
        for j in range(i):
            cu[:, j * m : (j + 1) * m] = np.linalg.matrix_power(A, i - 1 - j) @ B
        Hs = X_bar if i < N else X_f
        add(Hs.A, Hs.b, np.hstack([Ai, cu]))
        Ai = A @ Ai
    for j in range(N):
        coef = np.zeros((m, n + N * m))
        coef[:, n + j * m : n + (j + 1) * m] = np.eye(m)
        add(U_bar.A, U_bar.b, coef)
    A_eq = np.hstack([np.eye(n), np.zeros((n, N * m)), Gz, np.zeros((n, 1))])
    b_eq = np.asarray(x, float) - c
    cost = np.zeros(nv)
    cost[-1] = -1.0
    bounds = [(None, None)] * (n + N * m) + [(-1.0, 1.0)] * p + [(None, 1.0)]
    res = linprog(cost, A_ub=np.vstack(rows), b_ub=np.concatenate(rhs), A_eq=A_eq, b_eq=b_eq,
                  bounds=bounds, method="highs")
    if res.status != 0:
        return False, -np.inf
    t = float(res.x[-1])
    return t >= -1e-9, t


class ZonotopeTubeController:
    """Tube MPC (3.23)-(3.26) on a zonotope Z, state feedback: the closed-loop protocol of
    :class:`lossympc.control.controllers.MPCController` (``reset``, ``step``, ``applied``,
    ``make_buffer``, ``xhat``, ``xbar``, ``feasible``, ``status``, ``solve_time``,
    ``iterations``, ``mpc``) around :class:`ZonotopeTubeMPC`.

    ``u = ū_0 + K (x - x̄_0)`` (3.24); on an S-C loss the state is predicted,
    ``x̂ = A x̂ + B u``; on a C-A loss the actuator applies the stored plan (2.25).
    :func:`lossympc.control.controllers.make_controller` picks this class for a tube design
    whose Z is a :class:`Zonotope` (``design_tube(z_form="zonotope")``).

    Parameters
    ----------
    design : Design
        A ``"tube"`` design with ``design.sets["Z"].set`` a Zonotope.
    Q, R : (n, n), (m, m) arrays
        Stage weights of the OCP (the design's P is the terminal weight).
    solver : "daqp" or "osqp"; further keywords go to :class:`ZonotopeTubeMPC`.
    """

    scheme = "tube"

    def __init__(self, design: Any, Q: np.ndarray, R: np.ndarray, *,
                 solver: Solver = "daqp", **kw: Any) -> None:
        Z = design.sets["Z"].set if "Z" in getattr(design, "sets", {}) else None
        if design.scheme != "tube" or not isinstance(Z, Zonotope):
            raise ControlError(
                "ZonotopeTubeController needs a 'tube' design whose Z is a Zonotope (design_tube"
                f"(..., z_form='zonotope')); got scheme {design.scheme!r} with Z {Z!r}"
            )
        A = np.asarray(design.A, dtype=float)
        B = np.asarray(design.B, dtype=float)
        K = np.atleast_2d(np.asarray(design.K, dtype=float))
        n, m = B.shape
        N = int(design.N)
        self.design = design
        self.n, self.m, self.N = n, m, N
        self.A, self.B, self.K = A, B, K
        self.Phi_K = A + B @ K
        self.on_loss = "plan"
        self.output_feedback = False
        self.observer = None
        self.feedback = True
        self.mpc = ZonotopeTubeMPC(A, B, Q, R, design.P, N, design.X_bar, design.U_bar,
                                   design.X_f, Z, solver=solver, **kw)
        self._xhat = np.zeros(n)
        self._plan_x = np.full((N + 1, n), np.nan)
        self._cand_x = np.full((N + 1, n), np.nan)
        self._xbar = np.full(n, np.nan)
        self._cand_ok = False
        self._p = -1
        self.feasible = False
        self.status = ""
        self.solve_time = 0.0
        self.iterations = 0

    def make_buffer(self) -> Any:
        """The actuator buffer for this controller (horizon N, gain K, plan on a loss)."""
        from lossympc.network.buffer import ActuatorBuffer

        return ActuatorBuffer.from_system(self.A, self.B, self.K, self.N, self.on_loss)

    def reset(self, xhat0: np.ndarray) -> None:
        """Start an episode from the state ``x̂_0`` (n,) (cold solver start, no plan)."""
        xhat0 = np.asarray(xhat0, dtype=float)
        if xhat0.shape != (self.n,):
            raise ControlError(f"x̂0 must have shape ({self.n},); got {xhat0.shape}")
        np.copyto(self._xhat, xhat0)
        self.mpc.qp.reset()
        self._cand_ok = False
        self._p = -1
        self._xbar.fill(np.nan)
        self._plan_x.fill(np.nan)
        self.feasible = False
        self.status = ""
        self.solve_time = 0.0
        self.iterations = 0

    @property
    def xhat(self) -> np.ndarray:
        """The state (or its prediction after an S-C loss) the current step uses (a view)."""
        return self._xhat

    @property
    def xbar(self) -> np.ndarray:
        """Nominal state of the active plan at the step last acknowledged (a view)."""
        return self._xbar

    def step(self, y: np.ndarray | None) -> Any:
        """Solve the OCP at the received state ``y`` (n,) (None: lost, the prediction is
        used); returns the C-A :class:`~lossympc.network.buffer.ControlPacket`, or None when
        the OCP is infeasible or the solver failed (never raises on that)."""
        from lossympc.network.buffer import ControlPacket

        if y is not None:
            np.copyto(self._xhat, y)
        sol = self.mpc.solve(self._xhat)
        self.feasible = sol.feasible
        self.status = sol.status
        self.solve_time = sol.solve_time
        self.iterations = sol.iterations
        if not sol.feasible:
            self._cand_ok = False
            return None
        self._cand_ok = True
        np.copyto(self._cand_x, sol.xbar)
        u0 = sol.ubar[0] + self.K @ (self._xhat - sol.xbar[0])
        return ControlPacket(u0, sol.ubar.copy(), sol.xbar[self.N].copy())

    def applied(self, u: np.ndarray, source: Any) -> None:
        """The actuator applied ``u`` (m,) from ``source`` (a ``Source``): update
        :attr:`xbar` along the active plan and predict ``x̂_{k+1} = A x̂_k + B u``."""
        from lossympc.network.buffer import Source

        src = Source(source)
        if src == Source.NEW:
            self._cand_x, self._plan_x = self._plan_x, self._cand_x
            self._p = 0
            np.copyto(self._xbar, self._plan_x[0])
        elif src in (Source.BUFFER, Source.TERMINAL):
            self._p += 1
            if self._p <= self.N:
                np.copyto(self._xbar, self._plan_x[self._p])
            else:
                np.copyto(self._xbar, self.Phi_K @ self._xbar)
        else:  # no plan applied (before the first packet)
            if src == Source.ZERO:
                self._p += 1
            if self._cand_ok:
                np.copyto(self._xbar, self._cand_x[0])
            else:
                self._xbar.fill(np.nan)
        np.copyto(self._xhat, self.A @ self._xhat + self.B @ np.asarray(u, dtype=float))
