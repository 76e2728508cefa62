"""Fair baselines for the controller step: raw DAQP warm / cold and warm OSQP on our QP.

A benchmark of the online step compares, on the SAME sequence of QP parameters,

* ``ours``: the controller's whole online step (``ctrl.step`` + actuator buffer +
  ``ctrl.applied``: observer, QP, feedback, bookkeeping), replaying a recorded episode;
* ``daqp_warm``: one ``daqp.Model`` set up once on exactly the problem our wrapper gives
  DAQP (:meth:`~lossympc.control.qp.ParametricQP.solver_form`: the same two-sided rows and
  simple bounds), per call ``f``/bounds from theta (one matrix-vector product into
  preallocated arrays), ``Model.update`` and ``Model.solve`` warm-started from the
  previous working set — DAQP used the normal way, with no lossympc code in the loop;
* ``daqp_c_warm``: the same DAQP calls through DAQP's C API
  (:class:`~lossympc.control.daqp_direct.DirectDAQP`, as our step makes them), without
  the Python wrapper's per-call allocations: the floor of a DAQP step driven from Python;
* ``daqp_cold``: ``daqp.solve`` on the same form each call (setup, factorization and a
  cold start every time);
* ``osqp_warm``: OSQP set up once on the same rows (simple bounds as rows of the sparse
  constraint matrix), per call ``update`` of the changing vectors and a solve warm-started
  from the previous iterate; tolerance ``eps_abs = eps_rel = qp.eps``, no polishing.

Each contender runs its own loop over all states (no other solver between two of its
calls), timed call by call with :func:`time.perf_counter`; :func:`interleave` runs the
contenders in turn, A, B, C, A, B, C, ..., for a number of repetitions (garbage collector
off) and reports medians and spread. :func:`compare_first_inputs` compares the first
input ``u_0`` each contender implies.

Typical use (what ``lossympc bench`` does per case)::

    ep = closed_loop_episode(ctrl, A, B, x0, w)          # or episode_from_run(...)
    res = bench_step(ctrl, ep, reps=30)                   # JSON-able dict
    res["contenders"]["daqp_warm"]["median_us"], res["ratio"]["daqp_warm"]

or the pieces: :func:`replay` (the QP parameters ``thetas`` of the episode),
:func:`ours`, :func:`daqp_warm`, :func:`daqp_c_warm`, :func:`daqp_cold`,
:func:`osqp_warm` (each returns a
:class:`Contender`), :func:`interleave`, :func:`first_inputs`.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from lossympc.control import daqp_direct
from lossympc.control.qp import ParametricQP

__all__ = [
    "BASELINES",
    "Contender",
    "Episode",
    "bench_step",
    "closed_loop_episode",
    "compare_first_inputs",
    "daqp_cold",
    "daqp_solver_only",
    "daqp_warm",
    "episode_from_run",
    "first_inputs",
    "interleave",
    "ours",
    "osqp_warm",
    "replay",
]

_OSQP_SOLVED = int(osqp.SolverStatus.OSQP_SOLVED)


@dataclass(frozen=True)
class Contender:
    """One timed loop. ``run()`` returns ``(seconds, out)``: ``seconds`` (T,) per call,
    ``out`` (T, k) the minimizer ``z`` of each call (raw solvers) or the first input
    ``u_0`` (``ours``); NaN rows where the solve failed. Every ``run`` starts cold, so
    repetitions are identical."""

    name: str
    description: str
    run: Callable[[], tuple[np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class Episode:
    """What the controller receives in one episode, to replay it exactly.

    ``xhat0`` (n,): the estimate :meth:`reset` gets; ``y`` (T, ny): the S-C packets
    (state for state feedback); ``y_ok`` (T,) bool: S-C packet delivered; ``a_ok`` (T,)
    bool: C-A packet delivered.
    """

    xhat0: np.ndarray
    y: np.ndarray
    y_ok: np.ndarray
    a_ok: np.ndarray

    @property
    def steps(self) -> int:
        """Number of steps T."""
        return int(self.y.shape[0])


# --------------------------------------------------------------------------- episodes


def closed_loop_episode(
    ctrl: Any,
    A: np.ndarray,
    B: np.ndarray,
    x0: np.ndarray,
    w: np.ndarray,
    *,
    C: np.ndarray | None = None,
    v: np.ndarray | None = None,
    y_ok: np.ndarray | None = None,
    a_ok: np.ndarray | None = None,
    xhat0: np.ndarray | None = None,
) -> Episode:
    """Run the plant ``x+ = A x + B u + w_k``, ``y = C x + v_k`` in closed loop with ``ctrl``.

    ``w`` (T, n) disturbances; ``C`` (ny, n) and ``v`` (T, ny) for output feedback (state
    feedback sends ``y = x``); ``y_ok``/``a_ok`` (T,) delivery flags (default all True);
    ``xhat0`` the controller's initial estimate (default ``x0``). Returns the
    :class:`Episode` the controller saw.
    """
    A, B = np.asarray(A, float), np.asarray(B, float)
    w = np.asarray(w, float)
    T = w.shape[0]
    y_ok = np.ones(T, bool) if y_ok is None else np.asarray(y_ok, bool)
    a_ok = np.ones(T, bool) if a_ok is None else np.asarray(a_ok, bool)
    x = np.asarray(x0, float).copy()
    xhat0 = x.copy() if xhat0 is None else np.asarray(xhat0, float)
    Cm = np.eye(x.size) if C is None else np.asarray(C, float)
    ys = np.empty((T, Cm.shape[0]))
    buf = ctrl.make_buffer()
    ctrl.reset(xhat0)
    buf.reset()
    u = np.zeros(B.shape[1])
    for k in range(T):
        ys[k] = Cm @ x + (0.0 if v is None else v[k])
        packet = ctrl.step(ys[k] if y_ok[k] else None)
        _, src = buf.step(packet if a_ok[k] else None, out=u)
        ctrl.applied(u, src)
        x = A @ x + B @ u + w[k]
    return Episode(xhat0.copy(), ys, y_ok.copy(), a_ok.copy())


def episode_from_run(run: dict[str, Any], xhat0: np.ndarray) -> Episode:
    """The :class:`Episode` of one :meth:`lossympc.sim.linear.EpisodeRunner.run` result."""
    return Episode(
        np.asarray(xhat0, float).copy(),
        np.asarray(run["y"], float).copy(),
        np.asarray(run["y_received"], bool).copy(),
        np.asarray(run["u_received"], bool).copy(),
    )


def replay(ctrl: Any, ep: Episode | Sequence[Episode]) -> tuple[np.ndarray, np.ndarray]:
    """Replay ``ep`` (one episode or several, each from :meth:`reset`) untimed:
    ``(thetas, u0)``, the QP parameter ``x̂_k`` of every step (T, n) and the first input
    the controller sent (T, m; NaN when it sent nothing), episodes concatenated."""
    buf = ctrl.make_buffer()
    th, us = [], []
    u = np.zeros(ctrl.m)
    for e in _episodes(ep):
        thetas = np.empty((e.steps, ctrl.n))
        u0 = np.full((e.steps, ctrl.m), np.nan)
        ctrl.reset(e.xhat0)
        buf.reset()
        for k in range(e.steps):
            packet = ctrl.step(e.y[k] if e.y_ok[k] else None)
            thetas[k] = ctrl.xhat
            if packet is not None:
                u0[k] = packet.u0
            _, src = buf.step(packet if e.a_ok[k] else None, out=u)
            ctrl.applied(u, src)
        th.append(thetas)
        us.append(u0)
    return np.vstack(th), np.vstack(us)


def first_inputs(ctrl: Any, thetas: np.ndarray, Z: np.ndarray) -> np.ndarray:
    """The first input ``u_0`` each QP minimizer implies, as the controller forms it.

    ``thetas`` (T, n) QP parameters ``x̂``, ``Z`` (T, nz) minimizers (NaN rows: failed).
    Tube mode: ``z = [x̄_0, ū]`` and ``u_0 = ū_0 + K (x̂ - x̄_0)`` when the controller uses
    feedback (2.23)/(3.24); fixed mode: ``u_0 = ū_0``. Returns (T, m).
    """
    mpc, m = ctrl.mpc, ctrl.m
    nx0 = ctrl.n if mpc.initial == "tube" else 0
    u0 = Z[:, nx0 : nx0 + m].copy()
    if nx0 and ctrl.feedback:
        u0 += (thetas - Z[:, :nx0]) @ np.asarray(ctrl.K).T
    return u0


def compare_first_inputs(
    ref: np.ndarray, other: np.ndarray, tol: float = 1e-6
) -> dict[str, Any]:
    """How far ``other``'s first inputs are from ``ref``'s (both (T, m), NaN = no solution).

    Returns ``fraction_within`` (share of steps where both solved and
    ``max_i |Δu_i| <= tol``, or neither solved), ``worst`` (largest ``max_i |Δu_i|`` where
    both solved), ``feasibility_mismatch`` (steps where exactly one solved), ``steps``.
    """
    a_ok = ~np.isnan(ref).any(axis=1)
    b_ok = ~np.isnan(other).any(axis=1)
    both = a_ok & b_ok
    d = np.abs(ref[both] - other[both]).max(axis=1) if both.any() else np.zeros(0)
    within = int(np.count_nonzero(d <= tol)) + int(np.count_nonzero(~a_ok & ~b_ok))
    T = ref.shape[0]
    return {
        "tol": tol,
        "fraction_within": within / T if T else math.nan,
        "worst": float(d.max()) if d.size else 0.0,
        "feasibility_mismatch": int(np.count_nonzero(a_ok != b_ok)),
        "steps": T,
    }


# --------------------------------------------------------------------------- contenders


def _episodes(ep: Episode | Sequence[Episode]) -> list[Episode]:
    return [ep] if isinstance(ep, Episode) else list(ep)


def _starts(eps: list[Episode]) -> np.ndarray:
    """Index of the first step of every episode in the concatenated sequence."""
    return np.cumsum([0] + [e.steps for e in eps[:-1]])


def ours(ctrl: Any, ep: Episode | Sequence[Episode]) -> Contender:
    """The controller's full online step, replaying ``ep`` (one episode or several, each
    from :meth:`reset`), as the simulator drives it: ``ctrl.step``, ``buffer.step``,
    ``ctrl.applied``, one timed interval per step; ``out`` is ``u_0`` (T, m)."""
    eps = _episodes(ep)
    buf = ctrl.make_buffer()
    m = ctrl.m
    T = sum(e.steps for e in eps)
    plan = [
        (e.xhat0, [e.y[k].copy() if e.y_ok[k] else None for k in range(e.steps)],
         [bool(a) for a in e.a_ok])
        for e in eps
    ]  # fmt: skip

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        U = np.full((T, m), np.nan)
        u = np.zeros(m)
        perf, step, bstep, applied = time.perf_counter, ctrl.step, buf.step, ctrl.applied
        i = 0
        for xhat0, ys, a_ok in plan:
            ctrl.reset(xhat0)
            buf.reset()
            for k in range(len(ys)):
                ak = a_ok[k]
                t0 = perf()
                packet = step(ys[k])
                _, src = bstep(packet if ak else None, out=u)
                applied(u, src)
                t1 = perf()
                times[i] = t1 - t0
                if packet is not None:
                    U[i] = packet.u0
                i += 1
        return times, U

    return Contender("ours", "controller step: observer + QP + buffer + feedback", run)


def _vectors(form: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str], np.ndarray]:
    """``buf = [f | bupper | blower]``, the products ``c + M θ`` and which of them vary.

    Returns ``(M, c, buf, varying, out)``: per call ``out = c + M θ`` where ``out`` is the
    view of ``buf`` that depends on theta (``buf[nz:]``, the bounds, when the linear term is
    constant; all of ``buf`` otherwise), so no baseline computes rows that never change.
    ``M`` is stored column-major, the faster layout for this tall product.
    """
    nz = form.f0.size
    c_all = np.concatenate([form.f0, form.bu0, form.bl0])
    buf = c_all.copy()
    f_varies = bool(np.any(form.F != 0.0))
    blocks = ([form.F] if f_varies else []) + [form.Su, form.Sl]
    off = 0 if f_varies else nz
    M = np.asfortranarray(np.vstack(blocks))
    varying = [
        name
        for name, block in (("f", form.F), ("bupper", form.Su), ("blower", form.Sl))
        if np.any(block != 0.0)
    ]
    return M, c_all[off:].copy(), buf, varying, buf[off:]


def _cold_mask(T: int, starts: Sequence[int] | None) -> list[bool]:
    mask = [False] * T
    for s in [0] if starts is None else starts:
        if 0 <= int(s) < T:
            mask[int(s)] = True
    return mask


def _daqp_form(qp: ParametricQP) -> tuple[Any, ...]:
    """DAQP's form of ``qp`` and the per-call vectors: ``(form, M, c, out, varying, H, f,
    A, bu, bl)`` (``f`` is None where the linear term is zero for every θ; ``f``, ``bu``,
    ``bl`` are views of one buffer, ``out`` its θ-dependent part, see :func:`_vectors`)."""
    form = qp.solver_form(simple_bounds=True)
    if form.empty:
        raise ValueError("the QP's constraints are inconsistent for every theta; nothing to time")
    M, c, buf, varying, out = _vectors(form)
    nz, nu = qp.n_z, form.bu0.size
    f, bu, bl = buf[:nz], buf[nz : nz + nu], buf[nz + nu :]
    H = np.array(form.H, order="C")
    A = np.array(form.A, order="C")
    return form, M, c, out, varying, H, None if form.f_is_zero else f, A, bu, bl


def _daqp_model(qp: ParametricQP) -> tuple[Any, ...]:
    form, M, c, out, varying, H, f, A, bu, bl = _daqp_form(qp)
    nu = bu.size
    sense0 = np.zeros(nu, dtype=np.intc)
    model = daqp.Model()
    flag, _ = model.setup(H, f, A, bu, bl, sense0)
    if flag < 0:
        raise RuntimeError(f"DAQP setup failed (exit flag {flag})")
    model.settings = {"primal_tol": qp.eps}
    views = {"f": f, "bupper": bu, "blower": bl}
    upd = {k: views[k] for k in varying}
    return form, M, c, out, model, upd, {**upd, "sense": sense0}, varying


def daqp_warm(
    qp: ParametricQP, thetas: np.ndarray, starts: Sequence[int] | None = None
) -> Contender:
    """DAQP set up once on ``qp``'s solver form, updated and warm-started every call.

    ``thetas`` (T, n_theta): the parameters, solved in order; ``out`` is ``z`` (T, nz).
    Per call: ``f``/bounds ``= c + M θ`` (one product into preallocated arrays), the
    varying ones (``f`` and both bound sides where they depend on theta) passed to
    ``Model.update``, ``Model.solve``. The calls at ``starts`` (default: the first; one
    per episode), and the call after a failure, start from an empty working set
    (``sense = 0``), as our wrapper does.
    """
    form, M, c, out, model, upd, upd_cold, varying = _daqp_model(qp)
    nz = qp.n_z
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]
    cold_at = _cold_mask(T, starts)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        b = out
        perf, dot, update, solve = time.perf_counter, np.dot, model.update, model.solve
        cold = True
        for k in range(T):
            th = thetas[k]
            cold = cold or cold_at[k]
            t0 = perf()
            dot(M, th, out=b)
            b += c
            update(**(upd_cold if cold else upd))
            z, _fval, flag, _info = solve()
            t1 = perf()
            times[k] = t1 - t0
            cold = flag != 1
            if not cold:
                Z[k] = z
        return times, Z

    return Contender(
        "daqp_warm",
        f"daqp.Model set up once ({form.n_simple} simple bounds, {form.A.shape[0]} two-sided "
        f"rows), per call c + M theta, update({', '.join(varying)}), warm-started solve",
        run,
    )


def daqp_solver_only(
    qp: ParametricQP, thetas: np.ndarray, starts: Sequence[int] | None = None
) -> Contender:
    """:func:`daqp_warm` with only ``Model.update`` + ``Model.solve`` timed (the vectors
    are formed before the clock starts): the floor any DAQP-based step pays."""
    form, M, c, out, model, upd, upd_cold, varying = _daqp_model(qp)
    nz = qp.n_z
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]
    cold_at = _cold_mask(T, starts)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        b = out
        perf, dot, update, solve = time.perf_counter, np.dot, model.update, model.solve
        cold = True
        for k in range(T):
            cold = cold or cold_at[k]
            dot(M, thetas[k], out=b)
            b += c
            t0 = perf()
            update(**(upd_cold if cold else upd))
            z, _fval, flag, _info = solve()
            t1 = perf()
            times[k] = t1 - t0
            cold = flag != 1
            if not cold:
                Z[k] = z
        return times, Z

    return Contender(
        "daqp_solver_only",
        f"as daqp_warm, timing only update({', '.join(varying)}) + solve",
        run,
    )


def daqp_c_warm(
    qp: ParametricQP, thetas: np.ndarray, starts: Sequence[int] | None = None
) -> Contender:
    """DAQP's C API set up once on ``qp``'s solver form (the calls our step makes, through
    :class:`~lossympc.control.daqp_direct.DirectDAQP`), per call ``c + M θ`` into the
    bound vectors DAQP reads, update and warm-started solve, the minimizer copied out:
    the floor of a DAQP step driven from Python, below ``daqp_warm`` by the wrapper's
    per-call allocations. Cold calls as in :func:`daqp_warm`.
    """
    if not daqp_direct.available():
        raise ValueError("DAQP's C API is not usable with this daqp (daqp_direct.available)")
    form, M, c, out, varying, H, f, A, bu, bl = _daqp_form(qp)
    nz = qp.n_z
    d = daqp_direct.DirectDAQP(H, f, A, bu, bl, bu.size - A.shape[0], qp.eps)
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]
    cold_at = _cold_mask(T, starts)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        b = out
        perf, dot, update, solve, res = time.perf_counter, np.dot, d.update, d.solve, d.result
        warm, cold_args, sol = d.warm_args, d.cold_args, d.solve_args
        x = d.x
        cold = True
        for k in range(T):
            th = thetas[k]
            cold = cold or cold_at[k]
            t0 = perf()
            dot(M, th, out=b)
            b += c
            flag = update(*(cold_args if cold else warm))
            if flag >= 0:
                solve(*sol)
                flag = res.exitflag
            z = x.copy()
            t1 = perf()
            times[k] = t1 - t0
            cold = flag != 1
            if not cold:
                Z[k] = z
        return times, Z

    return Contender(
        "daqp_c_warm",
        f"DAQP's C API set up once (same form), per call c + M theta, "
        f"update({', '.join(varying)}) + warm-started solve, no Python wrapper",
        run,
    )


def daqp_cold(
    qp: ParametricQP, thetas: np.ndarray, starts: Sequence[int] | None = None
) -> Contender:
    """``daqp.solve`` (setup + factorization + cold solve) on the same form every call.

    ``starts`` is accepted for a uniform signature (every call is cold).
    """
    form = qp.solver_form(simple_bounds=True)
    M, c, buf, _, out = _vectors(form)
    nz, nu = qp.n_z, form.bu0.size
    f, bu, bl = buf[:nz], buf[nz : nz + nu], buf[nz + nu :]
    H = np.array(form.H, order="C")
    A = np.array(form.A, order="C")
    eps = qp.eps
    f_arg = None if form.f_is_zero else f
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        b = out
        perf, dot, solve = time.perf_counter, np.dot, daqp.solve
        for k in range(T):
            th = thetas[k]
            t0 = perf()
            dot(M, th, out=b)
            b += c
            z, _fval, flag, _info = solve(H, f_arg, A, bu, bl, primal_tol=eps)
            t1 = perf()
            times[k] = t1 - t0
            if flag == 1:
                Z[k] = z
        return times, Z

    return Contender(
        "daqp_cold",
        f"daqp.solve each call on the same form ({form.n_simple} simple bounds, "
        f"{A.shape[0]} two-sided rows): setup + cold solve",
        run,
    )


def osqp_warm(
    qp: ParametricQP,
    thetas: np.ndarray,
    starts: Sequence[int] | None = None,
    **settings: Any,
) -> Contender:
    """OSQP set up once (sparse CSC matrices of the same rows), ``update`` + warm start.

    Settings default to our OSQP backend's (``eps_abs = eps_rel = qp.eps``, no
    polishing, ``max_iter = 20000``); ``settings`` overrides them. The calls at
    ``starts`` (default: the first) start from the zero iterate.
    """
    form = qp.solver_form(simple_bounds=False)
    M, c, buf, varying, out = _vectors(form)
    nz, nu = qp.n_z, form.bu0.size
    q, u, lo = buf[:nz], buf[nz : nz + nu], buf[nz + nu :]
    opts = {
        "verbose": False,
        "eps_abs": qp.eps,
        "eps_rel": qp.eps,
        "eps_prim_inf": qp.eps,
        "eps_dual_inf": qp.eps,
        "polishing": False,
        "warm_starting": True,
        "max_iter": 20000,
        **settings,
    }
    solver = osqp.OSQP()
    solver.setup(
        sp.triu(sp.csc_matrix(form.H), format="csc"),
        q.copy(),
        sp.csc_matrix(form.A),
        lo.copy(),
        u.copy(),
        **opts,
    )
    names = {"f": "q", "bupper": "u", "blower": "l"}
    views = {"q": q, "u": u, "l": lo}
    upd = {names[k]: views[names[k]] for k in varying}
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]
    cold_at = _cold_mask(T, starts)
    x0, y0 = np.zeros(nz), np.zeros(nu)

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        b = out
        perf, dot, update, solve = time.perf_counter, np.dot, solver.update, solver.solve
        for k in range(T):
            th = thetas[k]
            if cold_at[k]:
                solver.warm_start(x=x0, y=y0)
            t0 = perf()
            dot(M, th, out=b)
            b += c
            update(**upd)
            res = solve(raise_error=False)
            t1 = perf()
            times[k] = t1 - t0
            if res.info.status_val == _OSQP_SOLVED:
                Z[k] = res.x
        return times, Z

    return Contender(
        "osqp_warm",
        f"OSQP set up once (sparse, {form.A.shape[0]} rows, eps {qp.eps:g}, no polishing), "
        f"update({', '.join(upd)}) + warm-started solve",
        run,
    )


def osqp_sparse_warm(
    mpc: Any,
    thetas: np.ndarray,
    starts: Sequence[int] | None = None,
    **settings: Any,
) -> Contender:
    """OSQP on the uncondensed (sparse, banded) form of the same OCP, OSQP's own best form:
    variables ``[x̄_0 … x̄_N, ū_0 … ū_{N-1}]``, the dynamics as equality rows, block-
    diagonal cost, the state/input/terminal polytopes on their own variables, and the
    initial condition (``x̄_0 = θ``, or ``Hs (θ − x̄_0) <= hs`` in tube mode) as the only
    rows that depend on θ. Set up once; per call those rows' bounds are written, ``update``
    and a solve warm-started from the previous iterate (settings as :func:`osqp_warm`).
    ``mpc`` is the controller's :class:`~lossympc.control.linear_mpc.LinearMPC`; ``out``
    is the condensed minimizer (``[x̄_0, ū]`` in tube mode, ``ū`` in fixed mode).
    """
    n, m, N = mpc.n, mpc.m, mpc.N
    nx, nv = n * (N + 1), n * (N + 1) + N * m
    inf = 1e30
    Pm = sp.block_diag([*([mpc.Q] * N), mpc.P, *([mpc.R] * N)], format="csc")

    def xs(i: int) -> slice:
        return slice(i * n, (i + 1) * n)

    def us(i: int) -> slice:
        return slice(nx + i * m, nx + (i + 1) * m)

    rows: list[Any] = []
    lo: list[np.ndarray] = []
    hi: list[np.ndarray] = []

    def add(block: Any, low: np.ndarray, up: np.ndarray) -> None:
        rows.append(sp.csr_matrix(block))
        lo.append(np.maximum(np.asarray(low, float), -inf))
        hi.append(np.minimum(np.asarray(up, float), inf))

    for i in range(N):  # x_{i+1} - A x_i - B u_i = 0
        E = sp.lil_matrix((n, nv))
        E[:, xs(i + 1)] = np.eye(n)
        E[:, xs(i)] = -mpc.A
        E[:, us(i)] = -mpc.B
        add(E, np.zeros(n), np.zeros(n))

    def on(var: slice, H: np.ndarray, h: np.ndarray) -> None:
        E = sp.lil_matrix((H.shape[0], nv))
        E[:, var] = H
        add(E, np.full(H.shape[0], -inf), h)

    if mpc.X_first is not None:
        on(xs(0), *mpc.X_first)
    if mpc.X is not None:
        for i in range(1, N):
            on(xs(i), *mpc.X)
    if mpc.Xf is not None:
        on(xs(N), *mpc.Xf)
    if mpc.U is not None:
        for i in range(N):
            on(us(i), *mpc.U)
    first = sum(r.shape[0] for r in rows)
    tube = mpc.initial == "tube"
    if tube:  # Hs x_0 >= Hs theta - hs
        Hs, hs = mpc.S
        E = sp.lil_matrix((Hs.shape[0], nv))
        E[:, xs(0)] = Hs
        add(E, np.zeros(Hs.shape[0]), np.full(Hs.shape[0], inf))
        Mth, cth = Hs, -np.asarray(hs, float)
    else:  # x_0 = theta
        E = sp.lil_matrix((n, nv))
        E[:, xs(0)] = np.eye(n)
        add(E, np.zeros(n), np.zeros(n))
        Mth, cth = np.eye(n), np.zeros(n)
    Am = sp.vstack(rows, format="csc")
    lvec, uvec = np.concatenate(lo), np.concatenate(hi)
    l_th = lvec[first:]
    u_th = uvec[first:] if not tube else None
    opts = {
        "verbose": False, "eps_abs": mpc.qp.eps, "eps_rel": mpc.qp.eps,
        "eps_prim_inf": mpc.qp.eps, "eps_dual_inf": mpc.qp.eps, "polishing": False,
        "warm_starting": True, "max_iter": 20000, **settings,
    }  # fmt: skip
    solver = osqp.OSQP()
    solver.setup(sp.triu(Pm, format="csc"), np.zeros(nv), Am, lvec.copy(), uvec.copy(), **opts)
    keep = np.r_[0:n, nx:nv] if tube else np.r_[nx:nv]
    thetas = np.ascontiguousarray(thetas, dtype=float)
    T = thetas.shape[0]
    cold_at = _cold_mask(T, starts)
    x0, y0 = np.zeros(nv), np.zeros(Am.shape[0])
    nz = keep.size

    def run() -> tuple[np.ndarray, np.ndarray]:
        times = np.empty(T)
        Z = np.full((T, nz), np.nan)
        perf, dot, update, solve = time.perf_counter, np.dot, solver.update, solver.solve
        lt = l_th
        for k in range(T):
            th = thetas[k]
            if cold_at[k]:
                solver.warm_start(x=x0, y=y0)
            t0 = perf()
            dot(Mth, th, out=lt)
            lt += cth
            if u_th is None:
                update(l=lvec)
            else:
                u_th[...] = lt
                update(l=lvec, u=uvec)
            res = solve(raise_error=False)
            t1 = perf()
            times[k] = t1 - t0
            if res.info.status_val == _OSQP_SOLVED:
                Z[k] = res.x[keep]
        return times, Z

    return Contender(
        "osqp_sparse_warm",
        f"OSQP set up once on the uncondensed OCP ({nv} variables, {Am.shape[0]} rows, "
        f"{Am.nnz} nonzeros), update of the initial-condition bounds + warm start, "
        f"eps {mpc.qp.eps:g}, no polishing",
        run,
    )


#: Baselines built from the controller's LinearMPC (its uncondensed structure) instead of
#: its condensed QP; called as ``builder(mpc, thetas, starts)``.
MPC_BASELINES: dict[str, Callable[..., Contender]] = {"osqp_sparse_warm": osqp_sparse_warm}

#: The baselines :func:`bench_step` runs by default (``daqp_c_warm`` where DAQP's C API is
#: usable here).
DEFAULT_BASELINES = ("daqp_warm", "daqp_c_warm", "daqp_solver_only", "daqp_cold", "osqp_warm",
                     "osqp_sparse_warm")

#: Builders of the raw baselines, by the name the bench JSON uses; each is called as
#: ``builder(qp, thetas, starts)``.
BASELINES: dict[str, Callable[..., Contender]] = {
    "daqp_warm": daqp_warm,
    "daqp_c_warm": daqp_c_warm,
    "daqp_solver_only": daqp_solver_only,
    "daqp_cold": daqp_cold,
    "osqp_warm": osqp_warm,
}


# --------------------------------------------------------------------------- timing


def _stats(times: np.ndarray) -> dict[str, Any]:
    """``times`` (reps, T) seconds -> medians and spread in microseconds."""
    us = times * 1e6
    q25, med, q75 = np.percentile(us, [25, 50, 75])
    rep_med = np.median(us, axis=1)
    return {
        "median_us": float(med),
        "q25_us": float(q25),
        "q75_us": float(q75),
        "rep_median_min_us": float(rep_med.min()),
        "rep_median_max_us": float(rep_med.max()),
        "reps": int(us.shape[0]),
        "calls_per_rep": int(us.shape[1]),
    }


def interleave(
    contenders: Sequence[Contender], reps: int = 20, warmup: int = 1
) -> tuple[dict[str, dict[str, Any]], dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Run every contender's loop in turn, ``reps`` times (A, B, C, A, B, C, ...).

    ``warmup`` untimed rounds come first. The garbage collector is off while timing.
    Returns ``(stats, times, out)``: per name, :func:`_stats` of the calls (``median_us``,
    ``q25_us``/``q75_us`` over all calls, ``rep_median_min_us``/``..._max_us`` over the
    repetitions' medians), the raw (reps, T) seconds, and the last run's ``out``.
    """
    if reps < 1:
        raise ValueError(f"reps must be >= 1; got {reps}")
    times: dict[str, list[np.ndarray]] = {c.name: [] for c in contenders}
    out: dict[str, np.ndarray] = {}
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        for r in range(warmup + reps):
            for c in contenders:
                t, o = c.run()
                if r >= warmup:
                    times[c.name].append(t)
                out[c.name] = o
    finally:
        if enabled:
            gc.enable()
    arr = {k: np.vstack(v) for k, v in times.items()}
    return {k: _stats(v) for k, v in arr.items()}, arr, out


def bench_step(
    ctrl: Any,
    ep: Episode | Sequence[Episode],
    *,
    reps: int = 20,
    baselines: Sequence[str] | None = None,
    slow_reps: int | None = None,
    tol: float = 1e-6,
) -> dict[str, Any]:
    """Our step against the raw baselines on the QP parameters of ``ep``; JSON-able.

    ``ep``: one :class:`Episode` or several (each starts from ``reset`` and a cold
    solver). Returns ``{"steps", "qp": sizes and layout, "contenders": {name: stats +
    description}, "ratio": {baseline: ours median / baseline median}, "overhead_us":
    ours median − daqp_warm median, "overhead_paired_us": median over steps of the
    per-step difference of the repetitions' medians, "first_input": {baseline:
    compare_first_inputs(ours, baseline)}}``. ``daqp_cold`` and ``osqp_warm`` (slow) run
    interleaved with ours in a second round of ``slow_reps`` repetitions (default
    ``max(2, reps // 5)``); the fast contenders run ``reps``.
    """
    if baselines is None:
        baselines = [b for b in DEFAULT_BASELINES if b != "daqp_c_warm" or daqp_direct.available()]
    eps = _episodes(ep)
    thetas, u_ref = replay(ctrl, eps)
    starts = _starts(eps)
    qp = ctrl.mpc.qp
    mine = ours(ctrl, eps)
    slow_names = {"daqp_cold", "osqp_warm", "osqp_sparse_warm"}
    valid = {**BASELINES, **MPC_BASELINES}
    unknown = set(baselines) - set(valid)
    if unknown:
        raise ValueError(f"unknown baselines {sorted(unknown)}; valid: {sorted(valid)}")
    built = {
        b: BASELINES[b](qp, thetas, starts) if b in BASELINES
        else MPC_BASELINES[b](ctrl.mpc, thetas, starts)
        for b in baselines
    }  # fmt: skip
    fast = [mine] + [built[b] for b in baselines if b not in slow_names]
    stats, times, out = interleave(fast, reps=reps)
    slow = [built[b] for b in baselines if b in slow_names]
    if slow:
        s2, t2, o2 = interleave([mine, *slow], reps=slow_reps or max(2, reps // 5))
        for c in slow:
            stats[c.name], times[c.name], out[c.name] = s2[c.name], t2[c.name], o2[c.name]
        stats["ours_slow_round"] = s2["ours"]
    u_ours = out["ours"]
    if not np.array_equal(u_ours, u_ref, equal_nan=True):
        raise RuntimeError("the timed replay of our step differs from the recorded one")
    descr = {c.name: c.description for c in [mine, *built.values()]}
    descr["ours_slow_round"] = "ours, timed in the round with the slow baselines"
    res: dict[str, Any] = {"steps": int(thetas.shape[0]), "episodes": len(eps),
                           "qp": dict(qp.layout, n_z=qp.n_z)}  # fmt: skip
    res["contenders"] = {k: {**v, "description": descr[k]} for k, v in stats.items()}
    p = stats["ours"]["median_us"]
    res["ratio"] = {b: p / stats[b]["median_us"] for b in baselines}
    res["first_input"] = {
        b: compare_first_inputs(u_ours, first_inputs(ctrl, thetas, out[b]), tol) for b in baselines
    }
    if "daqp_warm" in stats:
        res["overhead_us"] = p - stats["daqp_warm"]["median_us"]
        diff = np.median(times["ours"], axis=0) - np.median(times["daqp_warm"], axis=0)
        res["overhead_paired_us"] = float(np.median(diff) * 1e6)
    return res
