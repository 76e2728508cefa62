"""Numba kernel of :mod:`lossympc.sim.compiled_loop` (imported only by it, with Numba).

Each block mirrors the Python object it replaces; the comments name them. Every vector is
addressed by a pointer (an int64 address) into the arrays the caller passes: slicing a
Numba array in the hot loop creates a view whose reference count is updated atomically,
which cost about as much as the rest of the loop. C functions are called through their
addresses too (see :mod:`~lossympc.sim.compiled_loop`).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

NONFINITE = 1  # run_block's return code: theta held NaN or inf
_D = 8  # bytes per float64


def _pointer(kind: types.Type):  # noqa: ANN202 - a Numba intrinsic
    @intrinsic
    def at(typingctx, addr):  # noqa: ANN001, ANN202, ARG001
        sig = types.CPointer(kind)(types.int64)

        def codegen(context, builder, signature, args):  # noqa: ANN001, ANN202, ARG001
            return builder.inttoptr(args[0], context.get_value_type(types.CPointer(kind)))

        return sig, codegen

    return at


_f64_at = _pointer(types.float64)
_i32_at = _pointer(types.int32)


def _caller(ret: types.Type):  # noqa: ANN202 - a Numba intrinsic
    """``call(address, (args...))``: the C function at ``address`` with the argument types
    of the tuple (int64 for pointers) returning ``ret``."""

    @intrinsic
    def call(typingctx, addr, args):  # noqa: ANN001, ANN202, ARG001
        if not isinstance(args, types.BaseTuple):
            return None
        sig = ret(types.int64, args)

        def codegen(context, builder, signature, llargs):  # noqa: ANN001, ANN202
            fn_addr, tup = llargs
            argtys = list(signature.args[1])
            vals = [builder.extract_value(tup, i) for i in range(len(argtys))]
            llret = ir.VoidType() if ret is types.none else context.get_value_type(ret)
            fnty = ir.FunctionType(llret, [context.get_value_type(t) for t in argtys])
            res = builder.call(builder.inttoptr(fn_addr, fnty.as_pointer()), vals)
            return context.get_dummy_value() if ret is types.none else res

        return sig, codegen

    return call


_call_void = _caller(types.none)
_call_i32 = _caller(types.int32)
_call_f64 = _caller(types.float64)

# fns: [daqp_update_ldp, daqp_solve, cblas_dgemv, cblas_ddot, clock_gettime]


@nb.njit(cache=True)
def _mv(fns, r, c, a, x, out):  # noqa: ANN001, ANN202
    """``out = A x`` for the row-major ``r x c`` matrix at ``a``, as ``ndarray.dot``
    computes it, signed zeros included: ``gemv`` (row-major, no transpose) for a matrix,
    ``ddot`` for a single row, for a single column ``0 + A[:, 0] x[0]`` (NumPy's scalar
    case: an axpy into zeros; a plain product when ``A`` is 1 x 1)."""
    po = _f64_at(out)
    if c == 0:
        for i in range(r):
            po[i] = 0.0
    elif r > 1 and c > 1:
        _call_void(fns[2], (np.int32(101), np.int32(111), r, c, 1.0, a, c, x, np.int64(1),
                            0.0, out, np.int64(1)))  # fmt: skip
    elif c > 1:
        po[0] = _call_f64(fns[3], (c, a, np.int64(1), x, np.int64(1)))
    elif r == 1:  # NumPy: one number times one number
        po[0] = _f64_at(a)[0] * _f64_at(x)[0]
    else:  # NumPy: axpy into a zeroed buffer (so a -0.0 product comes out as +0.0)
        pa, px = _f64_at(a), _f64_at(x)
        for i in range(r):
            po[i] = 0.0 + pa[i] * px[0]


@nb.njit(cache=True)
def matvec_checked(fns, M, x, out):  # noqa: ANN001, ANN201
    """``out = M x`` by :func:`_mv` (for the check against NumPy in ``build``)."""
    _mv(fns, np.int64(M.shape[0]), np.int64(M.shape[1]), np.int64(M.ctypes.data),
        np.int64(x.ctypes.data), np.int64(out.ctypes.data))  # fmt: skip


@nb.njit(cache=True)
def _now(fns, ts):  # noqa: ANN001, ANN202
    """CLOCK_MONOTONIC in ns (``time.perf_counter``'s clock); ``ts`` a 2-int64 timespec."""
    _call_i32(fns[4], (np.int32(1), ts))
    p = _i64_at(ts)
    return p[0] * 1_000_000_000 + p[1]


_i64_at = _pointer(types.int64)


@nb.njit(cache=True)
def _copy(dst, src, count):  # noqa: ANN001, ANN202
    pd, ps = _f64_at(dst), _f64_at(src)
    for i in range(count):
        pd[i] = ps[i]


@nb.njit(cache=True)
def _fill(dst, value, count):  # noqa: ANN001, ANN202
    pd = _f64_at(dst)
    for i in range(count):
        pd[i] = value


@nb.njit(cache=True)
def _affine(r, n1, m1, a, n2, m2, b, c, out):  # noqa: ANN001, ANN202
    """``out = M1 a + M2 b + c`` in :mod:`lossympc.sim.affine`'s order (no fused
    multiply-add): products rounded, added left to right."""
    p1, p2, pa, pb = _f64_at(m1), _f64_at(m2), _f64_at(a), _f64_at(b)
    pc, po = _f64_at(c), _f64_at(out)
    for i in range(r):
        acc = p1[i * n1] * pa[0] if n1 > 0 else 0.0
        for j in range(1, n1):
            acc = acc + p1[i * n1 + j] * pa[j]
        for j in range(n2):
            acc = acc + p2[i * n2 + j] * pb[j]
        po[i] = acc + pc[i]


@nb.njit(cache=True)
def _a(arr):  # noqa: ANN001, ANN202
    """An array's address as int64 (uintp mixed with int64 would make floats)."""
    return np.int64(arr.ctypes.data)


#: The entries of ``run_block``'s ``ints``, in order (``CompiledLoop`` builds the vector by
#: these names; the unpacking below is the only other place that knows the order).
#: The codes it records (``theta_code``: the status of a theta-only infeasible step; the
#: ``u_source`` codes of ``Source``'s members) come in at run time, with the sizes: Numba's
#: disk cache is keyed to this file and freezes the globals a kernel read, so codes kept in
#: another module would go stale in a cached kernel.
INTS = ("n", "m", "N", "nz", "ny", "nx0", "output_feedback", "plan_theta", "nd", "mk", "na",
        "aux_lo", "no_warm", "zero_on_loss", "P", "chk_off", "aux_off", "result_off",
        "theta_code", "src_new", "src_buffer", "src_terminal", "src_zero", "src_none")  # fmt: skip


@nb.njit(cache=True, nogil=True)
def run_block(ints, masks, eps, fns, addr, Mt1, dep, W, Ez, Et, Mrecv, Mlost, PhiK, bufK,  # noqa: ANN001, ANN201, PLR0912, PLR0913, PLR0915, C901
              bufPhi, A, B, Cm, x0, xhat0, est, post, theta, xbar, bstore, bx, t, tmp,
              s_ok, a_ok, Wd, Vd, ox, ox_final, oxh, oxh_final, oxb, ou, oy, ofeas, osolve,
              ostep, osrc, ostatus):  # fmt: skip
    """Episodes ``0..b-1`` of a block (their draws and records), one after another, on the
    runner's lane 0 (its DAQP workspace: ``addr``); see EpisodeRunner._block."""
    n, m, N, nz, ny, nx0 = ints[0], ints[1], ints[2], ints[3], ints[4], ints[5]
    of, fixed = ints[6] != 0, ints[7] != 0
    nd, mk, na, lo = ints[8], ints[9], ints[10], ints[11]
    no_warm, zero_on_loss, P = ints[12] != 0, ints[13] != 0, ints[14]
    coff, aoff = ints[15], ints[16]  # the theta-only checks and aux in t
    THETA = ints[18]  # the codes recorded (INTS)
    NEW, BUFFER, TERMINAL, ZERO, NONE = ints[19], ints[20], ints[21], ints[22], ints[23]
    b, steps = s_ok.shape
    F = n + 1 + m + ny  # _Estimate.full = [x̂ | 1 | u | y]
    x0off = 0 if nx0 > 0 else nz + m + n  # _Slot.x0
    dlo, dhi = nx0, nz + m + n  # the packet's data = ActuatorBuffer's store
    Nm = N * m
    rt, ct = Mt1.shape[0], Mt1.shape[1]
    nr = W.shape[0]
    # base addresses
    a_t, a_Mt1, a_W, a_Ez, a_Et = _a(t), _a(Mt1), _a(W), _a(Ez), _a(Et)
    a_Mrecv, a_Mlost, a_PhiK = _a(Mrecv), _a(Mlost), _a(PhiK)
    a_bufK, a_bufPhi, a_A, a_B, a_C = _a(bufK), _a(bufPhi), _a(A), _a(B), _a(Cm)
    a_est, a_post, a_theta, a_xbar = _a(est), _a(post), _a(theta), _a(xbar)
    a_bstore, a_bx, a_tmp = _a(bstore), _a(bx), _a(tmp)
    a_Wd, a_Vd, a_ox, a_oxf = _a(Wd), _a(Vd), _a(ox), _a(ox_final)
    a_oxh, a_oxb, a_ou, a_oy = _a(oxh), _a(oxb), _a(ou), _a(oy)
    a_x0, a_xhat0 = _a(x0), _a(xhat0)
    tw = tmp.shape[1]
    ts_arr = np.zeros(2, dtype=np.int64)
    ts = _a(ts_arr)
    zeros_m = np.zeros(max(m, 1))
    a_zm = _a(zeros_m)
    pt = _f64_at(a_t)
    vec = _f64_at(addr[0])
    dx = addr[1]
    res = _i32_at(addr[2] + ints[17])  # DAQPResult.exitflag, .iter
    a_res, work, prob = addr[2], addr[3], addr[4]
    e_base = a_est  # + vi * F * _D
    p_base = a_post  # + ci * P * _D
    th_base, xb, bs, bxl = a_theta, a_xbar, a_bstore, a_bx
    tmp0, tmp1, tmp2, tmp3 = a_tmp, a_tmp + tw * _D, a_tmp + 2 * tw * _D, a_tmp + 3 * tw * _D
    for j in range(b):
        # MPCController.reset, ActuatorBuffer.reset, ParametricQP.reset. Which of the two
        # estimate buffers is current (vi) and which plan slot is the candidate (ci) need
        # not follow the Python objects' between episodes: every slot is written before it
        # is read within the episode (a plan is read only after this episode's first NEW)
        vi, ci = 0, 0
        _copy(e_base, a_xhat0, n)
        cold, pending, y_ok, cand_ok = True, False, False, False
        bp = -1  # steps since the packet in the buffer (also MPCController's plan step)
        _fill(xb, np.nan, n)
        if steps == 0:
            _copy(a_oxf + j * n * _D, a_x0, n)
        else:
            _copy(a_ox + j * steps * n * _D, a_x0, n)
        for k in range(steps):
            jk = j * steps + k
            xk = a_ox + jk * n * _D
            yk = a_oy + jk * ny * _D if of else a_oy + jk * n * _D
            uk = a_ou + jk * m * _D
            if of:  # y = C x + v
                _affine(ny, n, a_C, xk, 0, a_zm, a_zm, a_Vd + jk * ny * _D, yk)
            else:
                _copy(yk, xk, n)
            s_in = s_ok[j, k]
            T0 = _now(fns, ts)
            # ---- MPCController.step
            e = e_base + vi * F * _D
            if of:
                if s_in:
                    _copy(e + (n + 1 + m) * _D, yk, ny)
                    y_ok = True
                else:
                    y_ok = False
            elif s_in:
                _copy(e, xk, n)
                pending = False
            elif pending:  # _predict
                _mv(fns, n, n + 1 + m, a_Mlost, e, e_base + (1 - vi) * F * _D)
                vi = 1 - vi
                pending = False
                e = e_base + vi * F * _D
            S0 = _now(fns, ts)
            # ---- ParametricQP._solve_affine_direct_into
            _mv(fns, rt, ct, a_Mt1, e, a_t)
            if not math.isfinite(pt[rt - 1]):
                return NONFINITE
            for i in range(nd):
                vec[dep[i]] = pt[i]
            ok = False
            code = 0
            below = False
            for i in range(mk):
                if pt[coff + i] < -eps:
                    below = True
            if below:
                code = THETA
            else:
                flag = _call_i32(fns[0], (masks[1] if cold else masks[0], work, prob))
                if flag >= 0:
                    _call_void(fns[1], (a_res, work))
                    if res[0] == 1:
                        ok = True
                        cold = no_warm
                        _copy(p_base + ci * P * _D, dx, nz)
                        code = 1
                    else:
                        code = res[0]
                else:
                    code = flag
                if not ok:
                    cold = True
            S1 = _now(fns, ts)
            cand_ok = ok
            pc = p_base + ci * P * _D
            if ok:  # W z (+ aux), the packet
                _mv(fns, nr, nz, a_W, pc, pc + nz * _D)
                ppc = _f64_at(pc)
                for i in range(na):
                    ppc[nz + lo + i] += pt[aoff + i]
            T1 = _now(fns, ts)
            _copy(a_oxh + jk * n * _D, e, n)
            # ---- ActuatorBuffer.step
            if ok and a_ok[j, k]:
                _copy(bs, pc + dlo * _D, dhi - dlo)
                bp = 0
                src = NEW
                _copy(uk, bs + Nm * _D, m)
            elif bp < 0:
                src = NONE
                _fill(uk, 0.0, m)
            else:
                bp += 1
                if zero_on_loss:
                    src = ZERO
                    _fill(uk, 0.0, m)
                elif bp < N:
                    src = BUFFER
                    _copy(uk, bs + bp * m * _D, m)
                else:
                    if bp == N:
                        _copy(bxl, bs + (Nm + m) * _D, n)
                    else:
                        _mv(fns, n, n, a_bufPhi, bxl, tmp0)
                        _copy(bxl, tmp0, n)
                    _mv(fns, m, n, a_bufK, bxl, tmp1)
                    _copy(uk, tmp1, m)
                    src = TERMINAL
            T2 = _now(fns, ts)
            # ---- MPCController.applied (its plan step p equals the buffer's bp: both
            # restart at NEW and advance on every later packet lost)
            if src == NEW:  # the candidate becomes the active plan
                if fixed:
                    _copy(th_base + ci * n * _D, e, n)
                _copy(xb, pc + x0off * _D, n)
                ci = 1 - ci
            elif src == BUFFER or src == TERMINAL:  # (a NEW came first: there is a plan)
                if src == TERMINAL and bp > N:
                    _mv(fns, n, n, a_PhiK, xb, tmp2)
                    _copy(xb, tmp2, n)
                else:  # _plan_row(bp) of the plan slot (the one that is not the candidate)
                    pl = 1 - ci
                    _mv(fns, n, nz, a_Ez + bp * n * nz * _D, p_base + pl * P * _D, tmp2)
                    if fixed:
                        _mv(fns, n, n, a_Et + bp * n * n * _D, th_base + pl * n * _D, tmp3)
                        p2, p3 = _f64_at(tmp2), _f64_at(tmp3)
                        for i in range(n):
                            p2[i] += p3[i]
                    _copy(xb, tmp2, n)
            else:
                if cand_ok:
                    _copy(xb, pc + x0off * _D, n)
                else:
                    _fill(xb, np.nan, n)
            _copy(e + (n + 1) * _D, uk, m)
            if not of:
                pending = True
            else:
                nxt = e_base + (1 - vi) * F * _D
                if y_ok:
                    _mv(fns, n, F, a_Mrecv, e, nxt)
                else:
                    _mv(fns, n, n + 1 + m, a_Mlost, e, nxt)
                vi = 1 - vi
            T3 = _now(fns, ts)
            _copy(a_oxb + jk * n * _D, xb, n)
            ofeas[j, k] = ok
            osolve[j, k] = (S1 - S0) * 1e-9
            ostep[j, k] = ((T1 - T0) + (T3 - T2)) * 1e-9
            osrc[j, k] = src
            ostatus[j, k] = code
            # ---- the plant, x+ = A x + B u + w
            xn = xk + n * _D if k + 1 < steps else a_oxf + j * n * _D
            _affine(n, n, a_A, xk, m, a_B, uk, a_Wd + jk * n * _D, xn)
        if pending:  # the xhat property after the last step (state feedback)
            _mv(fns, n, n + 1 + m, a_Mlost, e_base + vi * F * _D, e_base + (1 - vi) * F * _D)
            vi = 1 - vi
        _copy(_a(oxh_final) + j * n * _D, e_base + vi * F * _D, n)
    return 0
