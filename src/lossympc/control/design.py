"""Offline design: gains K, L, P, the invariant sets, tightened constraints and X_f.

One entry point per scheme, plain arrays in; :func:`design_from_scenario` maps a
scenario onto them. The dropout-output-feedback design follows section 2.4:

* ``O`` (Algorithm 1) and ``E`` (every reachable estimation error) for the S-C
  channel's ``(tau, T)``;
* ``D = -L C E ⊕ -L V`` (2.22) and ``S`` (Algorithm 2) for the C-A channel;
* ``X̄ = X ⊖ E ⊖ S``, ``Ū = U ⊖ K S`` (2.29)-(2.30), Assumption 3 checked;
* ``X_f`` the maximal positively invariant set of ``Φ_K`` in ``X̄ ∩ {Kx ∈ Ū}``,
  ``P`` solving ``Φ_K' P Φ_K - P + Q + K' R K = 0`` so (2.42) holds with equality
  (this is the DARE solution when K is the LQR gain of (Q, R)).

ERPI dwell time. The controller re-optimizes at every received step and a new
plan resets ``ẽ`` to any point of S (2.35). Relative to one plan, the C-A
pattern is therefore always "one reception, then up to T+ losses": the minimum
received run τ+ does not shorten what S must absorb. S is computed by
Algorithm 2 with dwell 1 by default (sound for the closed loop); ``erpi_tau``
reproduces Algorithm 2 with the thesis' τ+ (not sound for a re-optimizing
controller, kept for comparison).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import LossyMPCError
from ..models.lti import dlqr, dual_gain, spectral_radius
from ..sets.invariant import (
    InvariantSet,
    erpi,
    error_bound,
    grpi,
    max_positively_invariant,
    mrpi,
)
from ..sets.polytope import Polytope
from ..sets.support import LinearSum, support
from ..sets.template import default_directions
from ..sets.zonotope import Zonotope


class DesignError(LossyMPCError, ValueError):
    """The design has no solution for the given data (message says what to change)."""


SCHEMES = ("dropout-output-feedback", "tube", "output-feedback-tube", "nominal")



def tube_name(design: Any) -> str:
    """The set a run's deviation is checked against in the results of ``design`` (anything
    with ``scheme`` and ``sets``): ``"Z"`` for tube MPC, ``"S"`` where it has one, else
    ``""``."""
    return "Z" if design.scheme == "tube" else ("S" if "S" in design.sets else "")


def limit_hrep(design: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """``(H, h)``: the facet normals of ``design``'s E and tube (:func:`tube_name`) stacked,
    and the sum of their supports in them: an outer bound of ``E ⊕ tube``, the set the
    results check ``x - x̄`` against; None where the design has neither. Computed once and
    kept on the design (attribute ``_limit``, with the sets it came from): in more than two
    dimensions the supports are LPs (~1-2.5 s for a 4-state design's E and S), and a design
    from the cache brings them along (:func:`~lossympc.control.design_cache.cached_design`
    computes them before it stores one)."""
    parts = [design.sets[k].set for k in ("E", tube_name(design)) if k and k in design.sets]
    if not parts:
        return None
    hit = getattr(design, "_limit", None)
    if hit is not None and len(hit[0]) == len(parts) and all(
        a is b for a, b in zip(hit[0], parts, strict=True)
    ):
        return hit[1]
    H = np.vstack([np.asarray(P.A, float) for P in parts])
    h = np.asarray(sum(np.asarray(P.support(H), float) for P in parts))
    H.setflags(write=False)
    h.setflags(write=False)
    design._limit = (tuple(parts), (H, h))
    return H, h

@dataclass
class Design:
    """Everything the online controller needs, with certificates."""

    scheme: str
    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    P: np.ndarray
    N: int
    X_bar: Polytope
    U_bar: Polytope
    X_f: Polytope
    sets: dict[str, InvariantSet] = field(default_factory=dict)
    L: np.ndarray | None = None
    C: np.ndarray | None = None
    X: Polytope | None = None
    U: Polytope | None = None
    info: dict = field(default_factory=dict)
    #: :meth:`limit_hrep`'s result with the sets it was computed from, kept with the design
    #: (the design cache stores it too)
    _limit: Any = field(default=None, init=False, repr=False, compare=False)

    @property
    def tube_name(self) -> str:
        """The set a run's deviation is checked against in the results (:func:`tube_name`)."""
        return tube_name(self)

    def limit_hrep(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The outer bound of ``E ⊕ tube`` the results check against, computed once and
        kept with the design (:func:`limit_hrep`)."""
        return limit_hrep(self)

    @property
    def tube(self) -> Polytope | Zonotope | None:
        """The set bounding ``x̂ - x̄`` (S) or ``x - x̄`` (Z, a :class:`Zonotope` for
        ``design_tube(z_form="zonotope")``); None for nominal MPC."""
        for key in ("S", "Z"):
            if key in self.sets:
                return self.sets[key].set
        return None

    def certificates(self) -> dict[str, dict]:
        return {k: v.certificate.to_dict() for k, v in self.sets.items()}

    def to_json_dict(self) -> dict:
        """The sets-JSON contract: sets as {"A", "b"}, matrices as nested lists."""
        out: dict[str, Any] = {"scheme": self.scheme}
        for name, inv in self.sets.items():
            if isinstance(inv.set, Zonotope):  # the zonotope tube Z: centre and generators
                out[name] = {"c": inv.set.c.tolist(), "G": inv.set.G.tolist()}
            else:
                out[name] = inv.set.to_dict()
        out["X_bar"] = self.X_bar.to_dict()
        out["U_bar"] = self.U_bar.to_dict()
        out["X_f"] = self.sets["X_f"].set.to_dict() if "X_f" in self.sets else self.X_f.to_dict()
        out["K"] = self.K.tolist()
        if self.L is not None:
            out["L"] = self.L.tolist()
        out["P"] = self.P.tolist()
        out["N"] = self.N
        out["certificate"] = self.certificates()
        out["info"] = _jsonable(self.info)
        return out

    def summary(self) -> str:
        lines = [f"scheme: {self.scheme}   N = {self.N}"]
        lines.append(f"K = {np.array2string(self.K, precision=4)}")
        if self.L is not None:
            lines.append(f"L = {np.array2string(self.L.ravel(), precision=4)}")
        g = self.info.get("gain_search")
        if g:
            lines.append(
                f"gains chosen by search over {g['evaluations']} candidates in"
                f" {g['seconds']:.2f} s: {g['chosen']}"
            )
        for name, inv in self.sets.items():
            c = inv.certificate
            lo, hi = inv.set.bounding_box()
            box = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(lo, hi, strict=True))
            status = "certified" if c.passed else "NOT CERTIFIED"
            lines.append(
                f"{name:4s} box {box}; {status}, margin {c.margin:.2e},"
                f" {c.iterations} it, {c.seconds:.3f} s"
            )
        for key in ("tightening", "x0_feasible"):
            if key in self.info:
                lines.append(f"{key}: {self.info[key]}")
        return "\n".join(lines)

    def plot(self, path: str) -> None:
        from ..report.design_plot import plot_design

        plot_design(self, path)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.floating | np.integer | np.bool_):
        return x.item()
    return x


# ---------------------------------------------------------------- helpers
def lyapunov_cost(A: np.ndarray, B: np.ndarray, K: np.ndarray, Q: np.ndarray, R: np.ndarray):
    """``P`` with ``Φ' P Φ - P + Q + K'RK = 0``: (2.42) with equality for gain K."""
    import scipy.linalg as sla

    Phi = A + B @ K
    return sla.solve_discrete_lyapunov(Phi.T, Q + K.T @ R @ K)


def tighten(X: Polytope, *sets: Any) -> Polytope:
    """``X ⊖ S_1 ⊖ S_2 ...`` (exact: subtract the support on each facet)."""
    b = X.b.copy()
    for S in sets:
        b = b - support(S, X.A)
    return Polytope(X.A, b)


def _assumption3(
    X: Polytope, U: Polytope, parts: dict[str, Any], KS: Any | None, names: str
) -> dict:
    """Check ``E ⊕ S ⊂ X`` and ``K S ⊂ U`` (Assumption 3); raise naming the culprit."""
    used_x = sum(support(S, X.A) for S in parts.values())
    ratio_x = used_x / X.b
    worst = int(np.argmax(ratio_x))
    if ratio_x[worst] >= 1.0:
        detail = ", ".join(
            f"{k} uses {support(S, X.A[worst : worst + 1])[0]:.4g}" for k, S in parts.items()
        )
        raise DesignError(
            f"Assumption 3 fails: {names} does not fit in X: on the constraint row"
            f" {X.A[worst].round(4).tolist()} <= {X.b[worst]:.4g} it needs {used_x[worst]:.4g}"
            f" ({detail}); shrink W or V, shorten the dropout bounds, or change K/L"
        )
    out = {"state_fraction_used": float(ratio_x.max())}
    if KS is not None:
        used_u = support(KS, U.A)
        ratio_u = used_u / U.b
        w = int(np.argmax(ratio_u))
        if ratio_u[w] >= 1.0:
            raise DesignError(
                f"Assumption 3 fails: K S does not fit in U: on the input row"
                f" {U.A[w].round(4).tolist()} <= {U.b[w]:.4g} it needs {used_u[w]:.4g}"
                f" ({used_u[w] - U.b[w]:.4g} too much); use a smaller K or a smaller S"
            )
        out["input_fraction_used"] = float(ratio_u.max())
    return out


def ocp_feasible(
    A: np.ndarray,
    B: np.ndarray,
    N: int,
    X_bar: Polytope,
    U_bar: Polytope,
    X_f: Polytope,
    x: np.ndarray,
    tube: Polytope | None,
) -> tuple[bool, float]:
    """Is the OCP (2.33)-(2.38) feasible at ``x``? Returns (feasible, max slack).

    A single LP over ``(x̄_0, ū)`` maximizing the smallest constraint slack ``t``
    (``t >= 0`` means feasible; its value tells how robustly). A :class:`Zonotope` tube is
    handled by :func:`lossympc.control.tube_zonotope.ocp_feasible_zonotope` (membership
    lifted onto its generators).
    """
    if isinstance(tube, Zonotope):
        from .tube_zonotope import ocp_feasible_zonotope

        return ocp_feasible_zonotope(A, B, N, X_bar, U_bar, X_f, x, tube)
    n, m = B.shape
    nz = (n if tube is not None else 0) + N * m + 1
    rows, rhs = [], []

    def add(H: np.ndarray, coef: np.ndarray, h: np.ndarray) -> None:
        norms = np.linalg.norm(H, axis=1)
        rows.append(np.hstack([coef, norms[:, None]]))
        rhs.append(h)

    # state x̄_i = A^i x̄0 + sum_j A^{i-1-j} B u_j
    def state_coef(i: int) -> tuple[np.ndarray, np.ndarray]:
        Ai = np.linalg.matrix_power(A, i)
        cx = Ai if tube is not None else np.zeros((n, 0))
        cu = np.zeros((n, N * m))
        for j in range(i):
            cu[:, j * m : (j + 1) * m] = np.linalg.matrix_power(A, i - 1 - j) @ B
        const = np.zeros(n) if tube is not None else Ai @ x
        return np.hstack([cx, cu]), const

    for i in range(N + 1):
        coef, const = state_coef(i)
        H = X_bar if i < N else X_f
        add(H.A, H.A @ coef, H.b - H.A @ const)
    for j in range(N):
        coef = np.zeros((m, nz - 1))
        off = n if tube is not None else 0
        coef[:, off + j * m : off + (j + 1) * m] = np.eye(m)
        add(U_bar.A, U_bar.A @ coef, U_bar.b)
    if tube is not None:  # S.A (x - x̄0) <= S.b
        coef = np.zeros((n, nz - 1))
        coef[:, :n] = -np.eye(n)
        add(tube.A, tube.A @ coef, tube.b - tube.A @ x)
    Aub = np.vstack(rows)
    bub = np.concatenate(rhs)
    c = np.zeros(nz)
    c[-1] = -1.0
    bounds = [(None, None)] * (nz - 1) + [(None, 1.0)]
    from lossympc.sets.lp import linprog  # scipy.optimize, imported on the first LP

    res = linprog(c, A_ub=Aub, b_ub=bub, bounds=bounds, method="highs")
    if res.status != 0:
        return False, -np.inf
    t = float(res.x[-1])
    return t >= -1e-9, t


# ------------------------------------------------- dropout output feedback
def _observer_sets(A, C, L, W, V, tau, T, F, rtol, E0=None, certify=True):
    A1 = A + L @ C
    n = A.shape[0]
    W1 = LinearSum([(np.eye(n), W), (L, V)])
    O0 = None
    if E0 is not None:
        from ..sets.invariant import _lambda_set

        lam = _lambda_set(A, W, T, n, F)
        # start set: Λ together with the leading-dropout images of the initial error set
        h = support(lam, F)
        for b in range(T + 1):
            Ab = np.linalg.matrix_power(A, b)
            h = np.maximum(h, support(E0, F @ Ab) + support(lam, F))
        O0 = Polytope(F, h)
    O = grpi(A1, A, W1, W, tau, T, O0, directions=F, rtol=rtol, certify=certify)
    E = error_bound(O.set, A1, A, W1, W, tau, T, certify=certify)
    D = LinearSum([(-L @ C, E.set), (-L, V)])
    return O, E, D


def dropout_sets(
    A,
    B,
    C,
    K,
    L,
    W,
    V,
    sensor: tuple[int, int],
    actuator: tuple[int, int],
    *,
    directions=None,
    rtol=1e-9,
    erpi_tau: int = 1,
    E0=None,
    certify: bool = True,
) -> dict[str, InvariantSet]:
    """O, E, S for given gains (Algorithms 1-2).

    A (n, n), B (n, m), C (p, n): the model; K (m, n) with ``u = K x``, L (n, p) with
    observer error map ``A + L C`` (lossympc's convention); W (n-D) and V (p-D) the
    disturbance and noise sets; ``sensor`` / ``actuator`` the dwell bounds ``(tau, T)`` in
    steps. ``directions`` (k, n) template normals (default: :func:`default_directions`,
    always merged with the rows of K and ±e_i); ``rtol`` the fixed-point tolerance;
    ``erpi_tau`` the ERPI dwell; ``E0`` an initial estimation-error set O and E must
    cover; ``certify`` runs the LP certificates. Returns ``{"O", "E", "S"}`` as
    :class:`InvariantSet`; raises NoInvariantSetError when a set does not exist or the
    method does not converge.
    """
    n = A.shape[0]
    F = default_directions(n) if directions is None else directions
    extra = np.vstack([K, np.eye(n)])
    from ..sets.template import merge_directions

    F = merge_directions(F, extra)
    O, E, D = _observer_sets(A, C, L, W, V, sensor[0], sensor[1], F, rtol, E0, certify)
    S = erpi(A + B @ K, A, D, erpi_tau, actuator[1], directions=F, rtol=rtol, certify=certify)
    return {"O": O, "E": E, "S": S}


def search_gains(A, B, C, Q, R, W, V, X, U, N, sensor, actuator, **kw: Any):
    """Choose K and L; see :func:`lossympc.control.gain_search.search_gains` (same arguments
    and return value ``(K, L, info)``; lossympc's convention ``u = K x``, ``A + L C``)."""
    from .gain_search import search_gains as _search

    return _search(A, B, C, Q, R, W, V, X, U, N, sensor, actuator, **kw)


GAIN_CONVENTIONS = ("lossympc", "python-control")


def _convention(K: Any, L: Any, gain_convention: str) -> tuple[Any, Any]:
    """Given gains in lossympc's sign (u = K x, A + L C); python-control's are negated."""
    if gain_convention not in GAIN_CONVENTIONS:
        raise DesignError(
            f"gain_convention must be one of {', '.join(GAIN_CONVENTIONS)}, got"
            f" {gain_convention!r}"
        )
    if gain_convention == "python-control":
        K = None if K is None else -np.atleast_2d(np.asarray(K, float))
        L = None if L is None else -np.asarray(L, float)
    return K, L


def _bounds(channel: Any, which: str) -> tuple[int, int]:
    """``(tau, T)`` from a tuple, an object with ``.design_bounds`` or a channel table."""
    if channel is None:
        return (1, 0)
    if isinstance(channel, dict):
        return channel_bounds(channel, which)
    if hasattr(channel, "design_bounds"):
        b = channel.design_bounds
        if b is None:
            raise DesignError(
                f"{which} channel {channel!r} guarantees no dropout bounds; give design bounds"
                " (tau, T) for it"
            )
        return int(b[0]), int(b[1])
    try:
        tau, T = channel
        if int(tau) != tau or int(T) != T:
            raise ValueError
        return int(tau), int(T)
    except (TypeError, ValueError):
        raise DesignError(
            f"{which}: expected the dwell bounds (tau, T) as two integers, a channel table such"
            f' as {{"model": "bounded", "tau": 2, "T": 3}} or a channel object with'
            f" .design_bounds; got {channel!r}"
        ) from None


def design_dropout_output_feedback(
    A: np.ndarray,
    B: np.ndarray,
    C: np.ndarray,
    W: Any,
    V: Any,
    X: Polytope,
    U: Polytope,
    Q: np.ndarray,
    R: np.ndarray,
    N: int,
    sensor: Any,
    actuator: Any,
    *,
    K: np.ndarray | None = None,
    L: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    e0: np.ndarray | None = None,
    erpi_tau: int = 1,
    E0: Any | None = None,
    gain_search: str | None = None,
    gain_convention: str = "lossympc",
    workers: int | None = None,
) -> Design:
    """Section 2.4 design: gains, O, E, S, X̄, Ū, X_f and P (see the module docstring).

    Parameters
    ----------
    A : (n, n) discrete-time state matrix, ``x+ = A x + B u + w``.
    B : (n, m) input matrix.
    C : (p, n) output matrix, ``y = C x + v``.
    W : n-D disturbance set (Polytope, Zonotope or LinearSum), in state units.
    V : p-D measurement-noise set, in output units.
    X, U : state (n-D) and input (m-D) constraint polytopes ``{z : A z <= b}``.
    Q, R : (n, n) PSD and (m, m) PD stage-cost weights; ``P`` solves (2.42) for them.
    N : prediction horizon (steps).
    sensor, actuator : dwell bounds of the S-C and C-A links, ``(tau, T)`` = (shortest run of
        deliveries, longest run of losses) in steps; or a channel table (``{"model":
        "bounded", "tau": 2, "T": 3}``), or an object with ``.design_bounds`` (ChannelSpec).
    K : (m, n) state-feedback gain, ``u = K x`` (``A + B K`` Schur); None: chosen.
    L : (n, p) observer gain, ``x̂+ = A x̂ + B u + L (C x̂ - y)`` so the error map is
        ``A + L C``; None: chosen.
    x0 : (n,) initial state; the OCP starts from ``x̂_0 = x0 - e0``. None: not checked.
    e0 : (n,) initial estimation error ``x0 - x̂_0``; E0 defaults to the point {e0}.
    erpi_tau : ERPI dwell (1 is sound for the re-optimizing controller; 2 = Algorithm 2 as
        printed, see docs/decisions.md).
    E0 : initial estimation-error set (n-D) that O and E must cover, or None.
    gain_search : which gains the search chooses when not given: "L" (default: K =
        dlqr(A, B, Q, R) with the user's Q and R, L searched), "K,L" (K = dlqr(Q, r_K R)
        searched too) or "none" (K = dlqr(Q, R), L the dual LQR weighted by W and V). Given
        K / L are always kept.
    gain_convention : "lossympc" (u = K x, A + L C) or "python-control" (u = -K x,
        A - L C as returned by ``control.dlqr`` / ``control.dlqe``): given K, L are negated.
    workers : processes for the gain search (None: decided from the measured cost).

    Returns
    -------
    Design with ``sets`` O, E, S, X_f (each certified by LP), ``info["gain_search"]`` when a
    search ran, ``info["tightening"]``, ``info["x0_feasible"]``.

    Raises
    ------
    DesignError
        Bad gains (shape, not stabilizing, with a sign hint), no design for the data
        (naming the set and constraint that fail), bad channel arguments.
    """
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    sensor, actuator = _bounds(sensor, "sensor"), _bounds(actuator, "actuator")
    K, L = _convention(K, L, gain_convention)
    info: dict[str, Any] = {
        "sensor_bounds": list(sensor),
        "actuator_bounds": list(actuator),
        "erpi_tau": erpi_tau,
    }
    xhat0 = None if x0 is None else np.asarray(x0, float) - (0 if e0 is None else np.asarray(e0))
    if x0 is not None:  # info["x0"] is the OCP's start x̂0; keep the real state beside it
        info["x0_state"] = np.asarray(x0, float).reshape(-1).tolist()
    if e0 is not None and E0 is None:
        E0 = Polytope.from_point(np.asarray(e0, dtype=float))
    sets = None
    if K is not None:
        K = np.atleast_2d(np.asarray(K, dtype=float))
        _check_gains(A, B, None, K, None)
    if L is not None:
        L = np.asarray(L, dtype=float)
        _check_L(A, C, L)
    if K is None or L is None:
        K, L, g = search_gains(
            A, B, C, Q, R, W, V, X, U, N, sensor, actuator, x0=xhat0, K=K, L=L,
            erpi_tau=erpi_tau, E0=E0, mode=gain_search, workers=workers,
        )
        sets = g.pop("sets")
        info["gain_search"] = g
    K = np.atleast_2d(np.asarray(K, dtype=float))
    L = np.asarray(L, dtype=float).reshape(A.shape[0], C.shape[0])
    _check_gains(A, B, C, K, L)
    if sets is None:  # the search's sets are these very sets (same call)
        sets = dropout_sets(A, B, C, K, L, W, V, sensor, actuator, erpi_tau=erpi_tau, E0=E0)
    E, S = sets["E"].set, sets["S"].set
    KS = LinearSum([(K, S)])
    info["tightening"] = _assumption3(X, U, {"E": E, "S": S}, KS, "E ⊕ S")
    X_bar = tighten(X, E, S)
    U_bar = tighten(U, KS)
    return _finish(
        "dropout-output-feedback", A, B, K, L, C, Q, R, N, X, U, X_bar, U_bar, sets, info, xhat0, S
    )


def _finish(scheme, A, B, K, L, C, Q, R, N, X, U, X_bar, U_bar, sets, info, x_init, tube):
    Q = np.atleast_2d(np.asarray(Q, float))
    R = np.atleast_2d(np.asarray(R, float))
    Xf = max_positively_invariant(A + B @ K, X_bar & Polytope(U_bar.A @ K, U_bar.b))
    sets = {**sets, "X_f": Xf}
    P = lyapunov_cost(A, B, K, Q, R)
    info["terminal_decrease_2_42"] = float(
        np.max(np.linalg.eigvalsh((A + B @ K).T @ P @ (A + B @ K) + Q + K.T @ R @ K - P))
    )
    if x_init is not None:
        info["x0"] = np.asarray(x_init, float).tolist()  # the OCP's initial (estimated) state
        feas, slack = ocp_feasible(A, B, N, X_bar, U_bar, Xf.set, x_init, tube)
        info["x0_feasible"] = bool(feas)
        info["x0_slack"] = slack
    return Design(scheme, A, B, K, P, N, X_bar, U_bar, Xf.set, sets, L, C, X, U, info)


_SIGN_HINT = (
    "; this looks like a gain in python-control's convention (u = -K x, observer A - L C):"
    " negate it or use gain_convention='python-control'"
)


def _check_gains(A, B, C, K, L) -> None:
    """Shapes and stability of given gains (lossympc: ``A + B K``, ``A + L C`` Schur)."""
    if K.shape != (B.shape[1], A.shape[0]):
        raise DesignError(
            f"K must be {B.shape[1]}x{A.shape[0]} (m x n, u = K x), got {K.shape[0]}x{K.shape[1]}"
        )
    rk = spectral_radius(A + B @ K)
    if rk >= 1:
        hint = _SIGN_HINT.replace("a gain", "K") if spectral_radius(A - B @ K) < 1 else ""
        raise DesignError(
            f"K does not stabilize: spectral radius of A + B K is {rk:.4f} >= 1 (lossympc uses"
            f" u = K x){hint}"
        )
    if L is not None and C is not None:
        _check_L(A, C, L)


def _check_L(A: np.ndarray, C: np.ndarray, L: np.ndarray) -> None:
    n, p = A.shape[0], C.shape[0]
    if L.size != n * p or (L.ndim == 2 and L.shape != (n, p)):
        raise DesignError(f"L must be {n}x{p} (n x p, observer A + L C), got shape {L.shape}")
    L = L.reshape(n, p)
    rl = spectral_radius(A + L @ C)
    if rl >= 1:
        hint = _SIGN_HINT.replace("a gain", "L") if spectral_radius(A - L @ C) < 1 else ""
        raise DesignError(
            f"L does not stabilize the observer: spectral radius of A + L C is {rl:.4f}"
            f" >= 1 (lossympc uses A1 = A + L C, so L is minus the textbook gain){hint}"
        )


# ---------------------------------------------------------- other schemes
def design_tube(A, B, W, X, U, Q, R, N, *, K=None, x0=None, eps=1e-3,
                gain_convention: str = "lossympc", z_form: str = "polytope",
                rel_eps: float | None = None) -> Design:
    """Tube MPC (3.23)-(3.26): Z the ε-mRPI set of Φ_K, X̄ = X ⊖ Z, Ū = U ⊖ K Z.

    Parameters
    ----------
    A, B : (n, n), (n, m) arrays
        Discrete-time model ``x+ = A x + B u + w``.
    W : set
        n-D disturbance set (Polytope, Zonotope or anything with a support function).
    X, U : Polytope
        State (n-D) and input (m-D) constraint sets.
    Q, R : (n, n), (m, m) arrays
        Stage-cost weights; K defaults to ``dlqr(A, B, Q, R)``.
    N : int
        Horizon (steps).
    K : (m, n) array, optional
        Feedback gain, ``u = K x`` (lossympc) or ``u = -K x`` with
        ``gain_convention="python-control"``.
    x0 : (n,) array, optional
        Initial state, checked for OCP feasibility.
    eps : float
        Relative accuracy of the ε-mRPI outer approximation Z.
    gain_convention : str
        ``"lossympc"`` or ``"python-control"``.
    z_form : str
        ``"polytope"`` (default): Z an H-polytope (template directions plus the rows of X
        and U K, tight in those directions). ``"zonotope"``: Z the certified zonotope of
        :func:`lossympc.sets.zonotope_rpi.mrpi_zonotope` (W must be a zonotope), tight in
        every direction; X̄, Ū use its exact support function and the tube OCP lifts
        ``x - x̄_0 ∈ Z`` onto its generators
        (:class:`lossympc.control.tube_zonotope.ZonotopeTubeMPC`).
    rel_eps : float, optional
        ``z_form="zonotope"`` only: relative accuracy of Z in every direction (e.g. 0.03);
        fewer generators (a cheaper OCP) for a larger value.

    Returns
    -------
    Design
        With sets Z and X_f, each certified by LP (Z's certificate is the generator-map
        proof for the zonotope form); ``info["tube_set"]`` the form of Z.

    Raises
    ------
    DesignError
        When Assumption 3 (Z ⊂ X, K Z ⊂ U) fails or K does not stabilize.
    """
    A, B = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B))
    K, _ = _convention(K, None, gain_convention)
    K = dlqr(A, B, Q, R)[0] if K is None else np.atleast_2d(np.asarray(K, float))
    _check_gains(A, B, None, K, None)
    n = A.shape[0]
    if z_form == "zonotope":
        Z = mrpi(A + B @ K, W, eps, form="zonotope", rel_eps=rel_eps)
    elif z_form == "polytope":
        if rel_eps is not None:
            raise DesignError("design_tube: rel_eps needs z_form='zonotope'; drop it")
        extra = np.vstack([X.A, U.A @ K])
        Z = mrpi(A + B @ K, W, eps, extra_directions=extra if n > 2 else None)
    else:
        raise DesignError(f"design_tube: z_form must be 'polytope' or 'zonotope', got {z_form!r}")
    info: dict[str, Any] = {"mrpi": Z.info}
    if z_form == "zonotope":
        info["tube_set"] = "zonotope"
    KZ = LinearSum([(K, Z.set)])
    info["tightening"] = _assumption3(X, U, {"Z": Z.set}, KZ, "Z")
    X_bar = tighten(X, Z.set)
    U_bar = tighten(U, KZ)
    x_init = None if x0 is None else np.asarray(x0, float)
    return _finish(
        "tube", A, B, K, None, None, Q, R, N, X, U, X_bar, U_bar, {"Z": Z}, info, x_init, Z.set
    )


def design_output_feedback_tube(A, B, C, W, V, X, U, Q, R, N, *, K=None, L=None, x0=None,
                                e0=None, E0=None, gain_search: str | None = None,
                                gain_convention: str = "lossympc",
                                workers: int | None = None) -> Design:
    """Mayne et al. 2006 (Group B): no S-C loss, no dropout compensation.

    E is the RPI set of ``e+ = (A + L C) e + w + L v`` containing the initial error
    (e0 / E0), S the RPI set of ``ẽ+ = Φ_K ẽ + d`` with ``D = -L C E ⊕ -L V``: the
    same engine as Algorithms 1-2 with dwell bounds (1, 0) (every packet arrives).
    Parameters, shapes, units, sign convention and the gain search are those of
    :func:`design_dropout_output_feedback` (without the channel bounds).
    """
    A, B, C = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B, C))
    n, p = A.shape[0], C.shape[0]
    K, L = _convention(K, L, gain_convention)
    info: dict[str, Any] = {}
    xhat0 = None if x0 is None else np.asarray(x0, float) - (0 if e0 is None else np.asarray(e0))
    if x0 is not None:  # info["x0"] is the OCP's start x̂0; keep the real state beside it
        info["x0_state"] = np.asarray(x0, float).reshape(-1).tolist()
    if e0 is not None and E0 is None:
        E0 = Polytope.from_point(np.asarray(e0, dtype=float))
    sets = None
    if K is None or L is None:
        K, L, g = search_gains(
            A, B, C, Q, R, W, V, X, U, N, (1, 0), (1, 0), x0=xhat0, K=K, L=L, E0=E0,
            mode=gain_search, workers=workers,
        )
        sets = g.pop("sets")
        info["gain_search"] = g
    K = np.atleast_2d(np.asarray(K, float))
    L = np.asarray(L, float).reshape(n, p)
    _check_gains(A, B, C, K, L)
    if sets is None:
        sets = dropout_sets(A, B, C, K, L, W, V, (1, 0), (1, 0), E0=E0)
    sets = dict(sets)
    sets.pop("O")
    E, S = sets["E"].set, sets["S"].set
    KS = LinearSum([(K, S)])
    info["tightening"] = _assumption3(X, U, {"E": E, "S": S}, KS, "E ⊕ S")
    X_bar = tighten(X, E, S)
    U_bar = tighten(U, KS)
    return _finish("output-feedback-tube", A, B, K, L, C, Q, R, N, X, U, X_bar, U_bar,
                   sets, info, xhat0, S)


def design_nominal(A, B, X, U, Q, R, N, *, K=None, x0=None,
                   gain_convention: str = "lossympc") -> Design:
    """Conventional MPC (3.19): no tightening; terminal set and cost from the LQR gain.

    A (n, n), B (n, m), X, U constraint polytopes, Q (n, n), R (m, m), N steps; K (m, n)
    defaults to ``dlqr(A, B, Q, R)`` (``u = K x``; python-control's ``u = -K x`` via
    ``gain_convention="python-control"``); x0 (n,) or None.
    """
    A, B = (np.atleast_2d(np.asarray(M, dtype=float)) for M in (A, B))
    K, _ = _convention(K, None, gain_convention)
    K = dlqr(A, B, Q, R)[0] if K is None else np.atleast_2d(np.asarray(K, float))
    _check_gains(A, B, None, K, None)
    x_init = None if x0 is None else np.asarray(x0, float)
    return _finish("nominal", A, B, K, None, None, Q, R, N, X, U, X, U, {}, {}, x_init, None)


# --------------------------------------------------------------- scenario
def channel_bounds(spec: Any, which: str) -> tuple[int, int]:
    """Design dwell bounds ``(tau, T)`` of a channel (a ``ChannelSpec``, a table, a channel
    model, a pair ``(tau, T)``, or None for a lossless link); see
    :func:`lossympc.network.spec.channel_design_bounds`. ``which``: ``"sensor"`` or
    ``"actuator"``, named in the error when the channel guarantees no bounds."""
    from ..network.spec import channel_design_bounds

    return channel_design_bounds(spec, f"network.{which}")


def scenario_gain_search(sc: Any) -> str | None:
    """The scenario's ``design.gain_search`` ("none", "L", "K,L"), read leniently: an
    attribute of the scenario, else the raw TOML table; None when absent (default "L")."""
    mode = getattr(sc, "gain_search", None)
    if mode is None:
        raw = getattr(sc, "raw", None) or {}
        design = raw.get("design", {}) if isinstance(raw, dict) else {}
        mode = design.get("gain_search") if isinstance(design, dict) else None
    if mode is None:
        return None
    from .gain_search import normalize_mode

    try:
        return normalize_mode(mode)
    except ValueError as exc:
        raise DesignError(f"design.gain_search: {exc}") from None


def design_from_scenario(sc: Any) -> Design:
    """Run the design of ``sc.scheme`` with the scenario's data (a :class:`Scenario`).

    Gains: ``design.K`` / ``design.L`` when given (lossympc's convention), L from
    ``design.Qo`` / ``Ro`` when given, otherwise chosen as ``design.gain_search`` says
    (default "L": K = dlqr(A, B, Q, R), L searched; see :func:`design_dropout_output_feedback`).

    Parameters
    ----------
    sc : Scenario
        A parsed scenario (:func:`lossympc.scenarios.load_scenario`,
        :func:`lossympc.scenarios.scenario_from_arrays`); its ``scheme`` picks the design.

    Returns
    -------
    Design
        Gains K (``u = K x``), L (``A + L C``), P, the certified sets, the tightened
        constraints X̄, Ū and X_f.

    Raises
    ------
    DesignError
        When the design has no solution (the message names the set, the constraint and the
        excess) or a given gain does not stabilize.
    """
    mode = scenario_gain_search(sc)
    sets = sc.sets
    d = dict(
        Q=sc.Q,
        R=sc.R,
        N=sc.N,
    )
    scheme = sc.scheme
    x0 = getattr(sc, "x0", None)
    L = sc.L
    if L is None and getattr(sc, "Qo", None) is not None and sc.C is not None:
        p = sc.C.shape[0]
        L = dual_gain(sc.A, sc.C, sc.Qo, sc.Ro if sc.Ro is not None else np.eye(p))
    if scheme == "dropout-output-feedback":
        net = getattr(sc, "network", {}) or {}
        return design_dropout_output_feedback(
            sc.A,
            sc.B,
            sc.C,
            sets["W"],
            sets["V"],
            sets["X"],
            sets["U"],
            d["Q"],
            d["R"],
            d["N"],
            channel_bounds(net.get("sensor"), "sensor"),
            channel_bounds(net.get("actuator"), "actuator"),
            K=sc.K,
            L=L,
            x0=x0,
            e0=getattr(sc, "e0", None),
            erpi_tau=int(getattr(sc, "erpi_tau", None) or 1),
            E0=sets.get("E0"),
            gain_search=mode,
        )
    if scheme == "tube":
        return design_tube(
            sc.A, sc.B, sets["W"], sets["X"], sets["U"], d["Q"], d["R"], d["N"], K=sc.K, x0=x0
        )
    if scheme == "output-feedback-tube":
        return design_output_feedback_tube(
            sc.A,
            sc.B,
            sc.C,
            sets["W"],
            sets["V"],
            sets["X"],
            sets["U"],
            d["Q"],
            d["R"],
            d["N"],
            K=sc.K,
            L=L,
            x0=x0,
            e0=getattr(sc, "e0", None),
            gain_search=mode,
        )
    if scheme == "nominal":
        return design_nominal(
            sc.A, sc.B, sets["X"], sets["U"], d["Q"], d["R"], d["N"], K=sc.K, x0=x0
        )
    raise DesignError(f"unknown scheme '{scheme}'; valid: {', '.join(SCHEMES)}")
