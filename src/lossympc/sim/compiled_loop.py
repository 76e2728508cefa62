"""The episode loop compiled with Numba: same arithmetic, same bits (issue 11).

:meth:`lossympc.sim.linear.EpisodeRunner._block` runs each lane's controller, actuator
buffer and records with a few dozen interpreted operations per lane and step (about 4 µs
per step outside the controller on thesis-ch2, ``benchmarks/profile_loop.py``, and 3-4 µs
inside it). This module runs the same loop as one compiled function per group of episodes,
one episode after another on one controller's workspace: the observer (2.6), the QP's
parameter map, DAQP's C solver (the same ``daqp_update_ldp`` / ``daqp_solve`` calls on the
same workspace as :class:`~lossympc.control.daqp_direct.DirectDAQP`), the plan bookkeeping
of :class:`~lossympc.control.controllers.MPCController`, the actuator buffer (2.25) of
:class:`~lossympc.network.buffer.ActuatorBuffer`, the plant and the sensors
(:mod:`lossympc.sim.affine`'s fixed order) and every record.

Same bits. Every matrix-vector product the Python objects compute with ``ndarray.dot`` is
computed here by the same routine of NumPy's own BLAS, chosen by NumPy's rule (``gemv``
for a matrix, ``ddot`` for a single row, a product for a single column); the plant and
sensor sums are written out in :mod:`lossympc.sim.affine`'s order, with no fused
multiply-add; DAQP is the same library on the same workspace. :func:`build` checks each
product on the runner's own matrices against NumPy before it returns a kernel, and the
tests compare both loops bit for bit, and with an independent plain loop, on cases that
reach every branch (``tests/sim/test_compiled_loop.py``). Only the timings
(``solve_time``, ``step_time``, read with ``clock_gettime`` as ``time.perf_counter``
does) differ.

Scope. :func:`build` returns None, and the runner keeps the Python loop, unless Numba
imports, the runner built its controllers with the default factory, they are the four
schemes of :mod:`lossympc.control.controllers` with DAQP through its C API, the buffers
are plain :class:`~lossympc.network.buffer.ActuatorBuffer`, NumPy's BLAS routines are
found and agree with NumPy, and ``LOSSYMPC_ENGINE`` is not ``python``. The zonotope tube
controller, OSQP, custom factories and a runner given one ``controller`` keep the Python
loop (:attr:`~lossympc.sim.linear.EpisodeRunner.engine` says which ran).

C calls. The solver, BLAS and clock are called through their addresses, passed to the
compiled function as integers (a pointer argument is an integer register on the x86-64
and AArch64 C ABIs): no address is baked into the machine code, so Numba caches it on disk
(``cache=True``, next to this file or in Numba's user cache) and a later process loads it
(about 0.2 s, plus 0.25 s to import Numba) instead of compiling it (7-12 s, once).
"""

from __future__ import annotations

import ctypes as C
import glob
import math
import os
from functools import cache
from typing import Any

import numpy as np

from lossympc.sim.linear import _record_shapes

__all__ = ["CompiledLoop", "build", "engine_choice", "warm_up"]

#: Status code of a theta-only constraint broken (DAQP's exit flags are small integers);
#: the kernel records it and the ``u_source`` codes of ``lossympc.sim.linear``, all passed
#: in at run time (``_compiled_kernel.INTS``).
THETA_CODE = 1 << 20


def engine_choice() -> str:
    """``LOSSYMPC_ENGINE``: ``auto`` (default: compiled where :func:`build` can) or
    ``python`` (always the interpreted loop)."""
    value = os.environ.get("LOSSYMPC_ENGINE", "auto").strip().lower() or "auto"
    return value if value in ("auto", "python") else "auto"


@cache
def _numba() -> Any:
    """The compiled pieces, built on first use (None where Numba or BLAS is missing)."""
    try:
        import numba  # noqa: F401
    except ImportError:
        return None
    blas = _numpy_blas()
    if blas is None:
        return None
    from lossympc.control import daqp_direct
    from lossympc.sim import _compiled_kernel as kernel

    loaded = daqp_direct._library()
    if loaded is None:
        return None
    lib = loaded[0]
    daqp = tuple(C.cast(lib[name], C.c_void_p).value for name in ("daqp_update_ldp", "daqp_solve"))
    libc = C.CDLL(None)
    clock = C.cast(libc.clock_gettime, C.c_void_p).value
    return kernel, daqp + blas + (clock,)


def _numpy_blas() -> tuple[int, int] | None:
    """Addresses of ``cblas_dgemv`` and ``cblas_ddot`` (64-bit integer interface) in
    the BLAS that NumPy itself loaded, or None where they are not found."""
    here = os.path.dirname(np.__file__)
    names = [("scipy_cblas_dgemv64_", "scipy_cblas_ddot64_"), ("cblas_dgemv64_", "cblas_ddot64_")]
    for path in sorted(glob.glob(os.path.join(here, os.pardir, "numpy.libs", "*openblas*.so*"))):
        try:
            lib = C.CDLL(path)
        except OSError:
            continue
        for gemv, ddot in names:
            if hasattr(lib, gemv) and hasattr(lib, ddot):
                return (C.cast(getattr(lib, gemv), C.c_void_p).value,
                        C.cast(getattr(lib, ddot), C.c_void_p).value)  # fmt: skip
    return None


class CompiledLoop:
    """The compiled form of an :class:`~lossympc.sim.linear.EpisodeRunner`, on its lane 0:
    the controller's matrices, the addresses of its DAQP workspace, and the controller and
    buffer state the Python objects would hold (those objects are not used, nor changed, by
    a compiled block).
    """

    def __init__(self, runner: Any, parts: Any) -> None:
        from lossympc.sim.linear import _SOURCE_CODE  # (read at each build, as names() is)

        self._kernel, fns = parts
        lane = runner._lanes[0]
        ctrl = lane.ctrl
        qp = ctrl.mpc.qp
        n, m, N = ctrl.n, ctrl.m, ctrl.N
        nz = qp.n_z
        of = ctrl.output_feedback
        ny = ctrl.observer.C.shape[0] if of else 0
        self.n, self.m, self.ny = n, m, ny
        # the QP's parameter map: t = Mt1 [x̂ | 1]; t[:nd] -> vec[dep]; then the checks, aux
        self.Mt1 = qp._Mt1
        self.dep = qp._dep
        mk = qp._chk.size if qp._has_chk else 0
        na = ctrl._aux.size if ctrl._has_aux else 0
        fields = {
            "n": n, "m": m, "N": N, "nz": nz, "ny": ny, "nx0": ctrl._nx0,
            "output_feedback": int(of), "plan_theta": int(ctrl._Et_rows is not None),
            "nd": self.dep.size, "mk": mk, "na": na, "aux_lo": ctrl._aux_lo,
            "no_warm": int(qp._no_warm), "zero_on_loss": int(lane.buffer._zero_on_loss),
            "P": ctrl._cand.post.size,
            "chk_off": (qp._chk.ctypes.data - qp._t.ctypes.data) // 8,  # in t
            "aux_off": (ctrl._aux.ctypes.data - qp._t.ctypes.data) // 8 if na else 0,
            "result_off": _result_offset(),
            "theta_code": THETA_CODE,
            **{f"src_{s.name.lower()}": code for s, code in _SOURCE_CODE.items()},
        }  # fmt: skip
        self.ints = np.array([fields[k] for k in self._kernel.INTS], dtype=np.int64)
        d = qp._direct
        self.masks = np.array([d.warm_args[0].value, d.cold_args[0].value], dtype=np.int32)
        self.eps = float(qp.eps)
        self.W = ctrl._W
        self.Ez = np.ascontiguousarray(ctrl.mpc.Ez.reshape(N + 1, n, -1))  # rows p: Ez_p
        self.Et = (np.ascontiguousarray(ctrl.mpc.Et.reshape(N + 1, n, n))
                   if ctrl._Et_rows is not None else np.zeros((0, n, n)))  # fmt: skip
        self.Mrecv = ctrl._M_recv if of else np.zeros((0, 0))
        self.Mlost = ctrl._M_lost
        self.PhiK = np.ascontiguousarray(ctrl.Phi_K)
        buf = lane.buffer
        self.bufK = np.ascontiguousarray(buf.K)
        self.bufPhi = np.ascontiguousarray(buf.Phi_K)
        # the runner's fixed plant and start (read-only arrays there): writeable copies, the
        # array type the kernel is compiled for
        self.A, self.B = np.array(runner.A, order="C"), np.array(runner.B, order="C")
        self.C = np.array(runner.C, order="C") if of else np.zeros((0, n))
        self.x0, self.xhat0 = np.array(runner.x0), np.array(runner.xhat0)
        self.fns = np.array(fns, dtype=np.int64)  # update, solve, gemv, ddot, clock
        self.addr = np.array(
            [qp._vec.ctypes.data, d.x.ctypes.data, C.addressof(d._res),
             C.addressof(d._work), C.addressof(d._prob)],
            dtype=np.int64,
        )  # fmt: skip
        P = fields["P"]
        self.est = np.zeros((2, n + 1 + m + ny))  # two estimate buffers [x̂ | 1 | u | y]
        self.est[:, n] = 1.0
        self.post = np.zeros((2, P))  # two solution slots: the candidate and the plan
        self.theta = np.zeros((2, n))
        self.xbar = np.zeros(n)
        self.bstore = np.zeros(N * m + m + n)
        self.bx = np.zeros(n)
        self.t = np.zeros(self.Mt1.shape[0])
        self.tmp = np.zeros((4, max(n, m)))

    def block(self, out: dict[str, np.ndarray], start: int, b: int, draws: Any,
              steps: int) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        """Episodes ``start..start+b-1`` of ``out`` (rows), with the draws rows
        ``0..b-1``, one after another; returns the codes of
        ``(u_source, status)`` (``(b, steps)``; :meth:`names` makes the strings)."""
        rows = slice(start, start + b)
        dr = slice(0, b)
        n, m, p = self.n, self.m, self.ny if self.ny else self.n
        x0, xhat0 = self.x0, self.xhat0  # (copies made at the build, of the checked sizes)
        # the kernel addresses these by pointer: their layout is checked here, every call,
        # against the records run_many allocates (one list of shapes for both loops)
        shapes = _record_shapes(b, steps, n, m, p)
        f8, b1 = np.dtype(np.float64), np.dtype(np.bool_)
        arrays = [(out[k][rows], *shapes[k]) for k in _KERNEL_RECORDS]
        arrays += [(draws.w[dr], (b, steps, n), f8), (draws.s_ok[dr], (b, steps), b1),
                   (draws.a_ok[dr], (b, steps), b1)]  # fmt: skip
        if self.ny:
            arrays.append((draws.v[dr], (b, steps, p), f8))
        if not all(a.shape == shape and a.flags.c_contiguous and a.dtype == dtype
                   for a, shape, dtype in arrays):  # fmt: skip
            raise ValueError("the compiled loop needs C-contiguous float64 and bool records "
                             "and draws of the runner's dimensions")
        src = np.empty((b, steps), dtype=np.int8)
        status = np.empty((b, steps), dtype=np.int64)
        code = self._kernel.run_block(
            self.ints, self.masks, self.eps, self.fns, self.addr, self.Mt1, self.dep,
            self.W, self.Ez, self.Et, self.Mrecv, self.Mlost, self.PhiK, self.bufK,
            self.bufPhi, self.A, self.B, self.C, x0, xhat0,
            self.est, self.post, self.theta, self.xbar, self.bstore, self.bx,
            self.t, self.tmp,
            draws.s_ok[dr], draws.a_ok[dr], draws.w[dr], draws.v[dr],
            out["x"][rows], out["x_final"][rows], out["xhat"][rows], out["xhat_final"][rows],
            out["xbar"][rows], out["u"][rows], out["y"][rows], out["feasible"][rows],
            out["solve_time"][rows], out["step_time"][rows], src, status,
        )  # fmt: skip
        if code == self._kernel.NONFINITE:
            from lossympc.control.qp import NONFINITE_THETA, ControlError

            raise ControlError(NONFINITE_THETA)
        return src, status

    @staticmethod
    def names(src: np.ndarray, status: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``u_source`` and ``status`` as the Python loop records them, from the codes
        :meth:`block` returns."""
        from lossympc.sim.linear import _SOURCE_NAMES

        return _SOURCE_NAMES[src], _status_names(status)


def _status_names(codes: np.ndarray) -> np.ndarray:
    """The status strings of the Python loop for the kernel's codes; the string width is
    that of the longest status present, as ``np.array(statuses)`` gives it.

    DAQP's exit flags span a few small integers (plus :data:`THETA_CODE`), so the codes
    index a table of names directly (``bincount`` says which are present); a wider spread
    falls back to ``np.unique`` (a sort: ~2 ms per 100,000 codes, the table ~0.3 ms)."""
    from lossympc.control.qp import _STATUS_THETA, daqp_status

    def name(c: int) -> str:
        return _STATUS_THETA if c == THETA_CODE else daqp_status(c)

    if codes.size == 0:
        return np.array([], dtype=str).reshape(codes.shape)
    theta = codes == THETA_CODE
    rest = codes[~theta] if theta.any() else codes
    lo, hi = (int(rest.min()), int(rest.max())) if rest.size else (0, -1)
    if hi - lo > 64:
        uniq, inv = np.unique(codes, return_inverse=True)
        names = [name(int(c)) for c in uniq]
        return np.array(names, dtype=str)[inv.reshape(codes.shape)]
    index = codes - lo
    index[theta] = hi - lo + 1
    present = np.bincount(index.ravel(), minlength=hi - lo + 2) > 0
    table = [name(lo + i) if present[i] else "" for i in range(hi - lo + 1)]
    table.append(_STATUS_THETA if present[-1] else "")
    return np.array(table, dtype=str)[index]


def build(runner: Any) -> CompiledLoop | None:
    """A :class:`CompiledLoop` of ``runner`` (an ``EpisodeRunner``), or None where the
    Python loop must run (see the module docstring)."""
    if engine_choice() == "python":
        return None
    from lossympc.control.controllers import CONTROLLERS, make_controller
    from lossympc.network.buffer import ActuatorBuffer

    if runner._factory is not make_controller:
        return None
    lane = runner._lanes[0]
    ctrl, qp = lane.ctrl, lane.ctrl.mpc.qp
    if type(ctrl) not in CONTROLLERS.values() or type(lane.buffer) is not ActuatorBuffer:
        return None
    if getattr(qp, "_direct", None) is None or lane.buffer.horizon != ctrl.N:
        return None
    if qp.solve_affine_into != qp._solve_affine_direct_into or not _fits(runner, ctrl):
        return None
    parts = _numba()
    if parts is None:
        return None
    loop = CompiledLoop(runner, parts)
    return loop if _products_agree(loop) else None


#: the records the kernel writes by pointer (``run_many``'s names; shapes from
#: :func:`lossympc.sim.linear._record_shapes`)
_KERNEL_RECORDS = ("x", "x_final", "xhat", "xhat_final", "xbar", "u", "y", "feasible",
                   "solve_time", "step_time")  # fmt: skip


def _result_offset() -> int:
    """Byte offset of ``DAQPResult.exitflag`` (``iter`` follows it)."""
    from lossympc.control.daqp_direct import _Result

    return int(_Result.exitflag.offset)


def _fits(runner: Any, ctrl: Any) -> bool:
    """The runner's plant, sensor and start have the controller's dimensions. The runner
    checks them when it is built (``EpisodeRunner``; they are fixed there); checked again
    here against lane 0's controller, which may have been replaced since, because the
    kernel addresses arrays by pointer."""
    n, m = ctrl.n, ctrl.m
    A, B, Cm = runner.A, runner.B, runner.C
    ok = A.shape == (n, n) and B.shape == (n, m)
    ok = ok and np.shape(runner.x0) == (n,) and np.shape(runner.xhat0) == (n,)
    if ctrl.output_feedback:
        ok = ok and Cm.shape == (ctrl.observer.C.shape[0], n)
    return ok and runner.output_feedback == ctrl.output_feedback


def _products_agree(loop: CompiledLoop) -> bool:
    """Each matrix of the loop times random vectors, here and in NumPy: the same bits."""
    rng = np.random.default_rng(0)
    mats = [loop.Mt1, loop.W, loop.Mlost, loop.PhiK, loop.bufK, loop.bufPhi]
    mats += list(loop.Ez) + list(loop.Et)
    if loop.Mrecv.size:
        mats.append(loop.Mrecv)
    for M in mats:
        c = M.shape[1]
        # random vectors, and -1s: with the matrices' zero entries they make -0.0 products,
        # whose sign NumPy's routines may or may not keep (compared bit for bit)
        xs = [rng.standard_normal(c) * 10.0 ** rng.integers(-3, 3) for _ in range(3)]
        xs.append(-np.ones(c))
        for x in xs:
            want = np.empty(M.shape[0])
            M.dot(x, out=want)
            got = np.empty(M.shape[0])
            loop._kernel.matvec_checked(loop.fns, np.ascontiguousarray(M), x, got)
            if not np.array_equal(want.view(np.uint64), got.view(np.uint64)):
                return False
    return math.isfinite(loop.eps)


def warm_up() -> bool:
    """Compile (or load from Numba's cache) the kernel by running one step of a small
    built-in problem; whether the compiled loop is usable here. Cheap after the first time
    on a machine (the tests call it once per session)."""
    if engine_choice() == "python" or _numba() is None:
        return False
    from lossympc.control.design import design_from_scenario
    from lossympc.models.lti import dlqr
    from lossympc.scenarios import scenario_from_arrays
    from lossympc.sim.linear import EpisodeRunner

    A = np.array([[1.0, 0.1], [0.0, 1.0]])
    B = np.array([[0.005], [0.1]])
    Q, R = np.eye(2), np.eye(1)
    box = (-np.ones(2), np.ones(2))
    sc = scenario_from_arrays(
        A, B, None, scheme="tube", W=(-1e-3 * np.ones(2), 1e-3 * np.ones(2)), X=box,
        U=(-np.ones(1), np.ones(1)), Q=Q, R=R, N=3, K=dlqr(A, B, Q, R)[0], x0=[0.1, 0.0],
        steps=1,
    )  # fmt: skip
    runner = EpisodeRunner(sc, design_from_scenario(sc))
    runner.run_many(0, [0])
    return runner.engine == "compiled"

