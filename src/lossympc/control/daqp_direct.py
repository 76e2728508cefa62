"""DAQP through its own C API, for the online step: same solver, no per-call allocations.

``daqp.Model`` (the Python wrapper) builds, on every ``solve``, new arrays for the primal
and dual solutions and an ``info`` dict: about 2 µs per call, which is two thirds of a
thesis-ch2 solve (measured in ``benchmarks/README.md``). The wrapper's extension module
exports DAQP's C functions (``setup_daqp_main``, ``daqp_update_ldp``, ``daqp_solve``);
:class:`DirectDAQP` calls them through :mod:`ctypes` on a workspace of its own, with the
problem arrays, the result struct and the output buffer made once, so an online step is
two foreign calls that read the caller's bound vectors in place.

This needs the exact C layout of DAQP's structs, so it is used only for the DAQP
versions listed in :data:`KNOWN_LAYOUTS` and only after :func:`available` has checked the
loaded library against itself (the default settings read back at their offsets, and a
small QP solved by both this path and ``daqp.Model`` with the same minimizer, exit flag
and iteration count). Anything else (another DAQP version, a missing symbol, a mismatch,
``LOSSYMPC_DAQP_DIRECT=0`` in the environment) makes :func:`available` return False and
the callers keep ``daqp.Model``.
"""

from __future__ import annotations

import ctypes as C
import math
import os
from functools import cache
from importlib import metadata
from typing import Any

import numpy as np

__all__ = ["KNOWN_LAYOUTS", "DirectDAQP", "available"]

_dp = C.POINTER(C.c_double)
_ip = C.POINTER(C.c_int)

#: DAQP versions whose struct layout this module knows (``include/types.h``, ``api.h``),
#: each with ``(sizeof(DAQPWorkspace), offsetof(DAQPWorkspace, settings))`` as compiled
#: from that version's headers.
KNOWN_LAYOUTS: dict[str, tuple[int, int]] = {"0.11.0": (328, 224)}

# DAQP_UPDATE_* flags (include/constants.h)
_UPDATE_V, _UPDATE_D, _UPDATE_SENSE = 4, 8, 16


class _Problem(C.Structure):
    """``DAQPProblem``: ``min 0.5 x'Hx + f'x``, ``blower <= [x[:ms]; A x] <= bupper``."""

    _fields_ = [
        ("n", C.c_int),
        ("m", C.c_int),
        ("ms", C.c_int),
        ("H", _dp),
        ("f", _dp),
        ("A", _dp),
        ("bupper", _dp),
        ("blower", _dp),
        ("sense", _ip),
        ("break_points", _ip),
        ("nh", C.c_int),
        ("problem_type", C.c_int),
    ]


class _Result(C.Structure):
    """``DAQPResult``."""

    _fields_ = [
        ("x", _dp),
        ("lam", _dp),
        ("fval", C.c_double),
        ("soft_slack", C.c_double),
        ("exitflag", C.c_int),
        ("iter", C.c_int),
        ("nodes", C.c_int),
        ("solve_time", C.c_double),
        ("setup_time", C.c_double),
    ]


@cache
def _library() -> tuple[Any, tuple[int, int]] | None:
    """The loaded DAQP extension as a C library and its layout, or None when unknown."""
    if os.environ.get("LOSSYMPC_DAQP_DIRECT", "1") == "0":
        return None
    try:
        import daqp

        layout = KNOWN_LAYOUTS.get(metadata.version("daqp"))
        if layout is None or C.sizeof(_Problem) != 80 or C.sizeof(_Result) != 64:
            return None
        lib = C.CDLL(daqp.__file__)
        fns = {
            "allocate_daqp_settings": ([C.c_void_p], None),
            "setup_daqp_main": ([C.c_void_p, C.c_void_p, C.c_void_p, C.c_int], C.c_int),
            "daqp_update_ldp": ([C.c_int, C.c_void_p, C.c_void_p], C.c_int),
            "daqp_solve": ([C.c_void_p, C.c_void_p], None),
            "free_daqp_workspace": ([C.c_void_p], None),
            "free_daqp_ldp": ([C.c_void_p], None),
        }
        for name, (args, res) in fns.items():
            fn = getattr(lib, name)
            fn.argtypes, fn.restype = args, res
    except (ImportError, OSError, AttributeError, metadata.PackageNotFoundError):
        return None
    return lib, layout


def _ptr(a: np.ndarray | None, kind: Any = _dp) -> Any:
    return None if a is None else a.ctypes.data_as(kind)


def _carray(a: Any, dtype: Any = np.float64) -> np.ndarray:
    a = np.asarray(a)
    if a.dtype != dtype or not a.flags.c_contiguous or not a.flags.writeable:
        raise ValueError("DirectDAQP needs writable C-contiguous arrays of the right dtype")
    return a


class DirectDAQP:
    """A DAQP workspace set up once on ``(H, f, A, bupper, blower)``; see the module doc.

    Parameters
    ----------
    H : (n, n) float64, C-contiguous, positive definite.
    f : (n,) float64 or None (a zero linear term: DAQP's cheapest form).
    A : (m - ms, n) float64, C-contiguous: the general rows.
    bupper, blower : (m,) float64, C-contiguous: the first ``ms`` are simple bounds on
        ``x[:ms]``, the rest belong to the rows of ``A``. DAQP reads them (and ``f``) in
        place at every :meth:`update`: write new values into these same arrays.
    ms : number of simple bounds.
    primal_tol : DAQP's ``primal_tol``.

    The arrays are held by reference for the object's life. Raises ``ValueError`` when
    DAQP's setup fails (its exit flag in the message) or the arrays are not as above.
    """

    def __init__(
        self,
        H: np.ndarray,
        f: np.ndarray | None,
        A: np.ndarray,
        bupper: np.ndarray,
        blower: np.ndarray,
        ms: int,
        primal_tol: float,
    ) -> None:
        loaded = _library()
        if loaded is None:
            raise ValueError("DAQP's C API is not usable here (see daqp_direct.available)")
        lib, (size, settings_at) = loaded
        self._lib = lib
        H, A = _carray(H), _carray(A)
        bupper, blower = _carray(bupper), _carray(blower)
        n, m = H.shape[0], bupper.size
        if H.shape != (n, n) or blower.size != m or A.shape != (m - ms, n) or not 0 <= ms <= m:
            raise ValueError("DirectDAQP: inconsistent shapes of H, A, bupper, blower, ms")
        f = None if f is None else _carray(f)
        self._sense = np.zeros(m, dtype=np.intc)  # cold start: an empty working set
        self._keep = (H, f, A, bupper, blower)
        self.n, self.m = n, m
        self._prob = _Problem(
            n, m, ms, _ptr(H), _ptr(f), _ptr(A) if A.size else None, _ptr(bupper),
            _ptr(blower), _ptr(self._sense, _ip), None, 0, 0,
        )  # fmt: skip
        self._work = C.create_string_buffer(size + 256)  # zeroed, like calloc
        lib.allocate_daqp_settings(self._work)
        settings = C.c_void_p.from_buffer(self._work, settings_at).value
        if not settings:
            raise ValueError("DAQP did not allocate its settings")
        C.c_double.from_address(settings).value = float(primal_tol)
        self._settings = settings
        t = C.c_double()
        flag = lib.setup_daqp_main(C.byref(self._prob), self._work, C.byref(t), 0)
        if flag < 0:
            lib.free_daqp_workspace(self._work)
            self._work = None
            raise ValueError(f"DAQP setup failed (exit flag {flag})")
        self.x = np.zeros(n)
        self._res = _Result(_ptr(self.x), None, 0.0, 0.0, 0, 0, 0, 0.0, 0.0)
        mask = _UPDATE_D | (0 if f is None else _UPDATE_V)
        w, p = C.c_void_p(C.addressof(self._work)), C.c_void_p(C.addressof(self._prob))
        # Hot-path calls: fresh function objects without argtypes, called with ctypes
        # objects made here (no per-call argument conversion: ~0.1 us less per call).
        # ``update(*warm_args)`` / ``update(*cold_args)``, then ``solve(*solve_args)``;
        # the outcome is in ``result`` (exitflag, iter) and the minimizer in ``x``.
        self.update, self.solve = lib["daqp_update_ldp"], lib["daqp_solve"]
        self.update.restype, self.solve.restype = C.c_int, None
        self.warm_args = (C.c_int(mask), w, p)
        self.cold_args = (C.c_int(mask | _UPDATE_SENSE), w, p)
        self.solve_args = (C.c_void_p(C.addressof(self._res)), w)
        self.result = self._res
        self.reports_fval = f is not None

    def step(self, cold: bool) -> tuple[int, int]:
        """Refresh the LDP from the current ``f``/bounds and solve; ``(exitflag, iterations)``.

        ``cold`` starts from an empty working set. The minimizer is in :attr:`x` (this
        object's buffer, overwritten by the next call). A negative flag from the update
        (e.g. crossed bounds) is returned without solving.
        """
        flag = self.update(*(self.cold_args if cold else self.warm_args))
        if flag < 0:
            return flag, 0
        self.solve(*self.solve_args)
        res = self._res
        return res.exitflag, res.iter

    @property
    def fval(self) -> float:
        """Objective of the last successful solve (NaN with ``f = None``, which DAQP
        does not report)."""
        return float(self._res.fval) if self.reports_fval else math.nan

    def __del__(self) -> None:
        work = getattr(self, "_work", None)
        if work is not None:
            self._lib.free_daqp_workspace(work)
            self._lib.free_daqp_ldp(work)
            self._work = None


@cache
def available() -> bool:
    """Whether :class:`DirectDAQP` can be used with the installed DAQP (checked once).

    Checks: a known version (:data:`KNOWN_LAYOUTS`), the C symbols, DAQP's default
    settings read back at their offsets (``primal_tol = 1e-6``, ``iter_limit = 10000``),
    and one small QP with simple bounds and general rows solved warm twice here and by
    ``daqp.Model``: the same exit flags, iterations and minimizer.
    """
    loaded = _library()
    if loaded is None:
        return False
    lib, (size, settings_at) = loaded
    try:
        work = C.create_string_buffer(size + 256)
        lib.allocate_daqp_settings(work)
        s = C.c_void_p.from_buffer(work, settings_at).value
        ok = bool(s) and C.c_double.from_address(s).value == 1e-6
        ok = ok and C.c_int.from_address(s + 44).value == 10000
        lib.free_daqp_workspace(work)
        if not ok:
            return False
        return _agrees_with_model()
    except (ValueError, OSError):
        return False


def _agrees_with_model() -> bool:
    import daqp

    H = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 0.5], [0.0, 0.5, 2.0]])
    A = np.array([[1.0, 1.0, 1.0], [1.0, -1.0, 0.0]])
    bu0 = np.array([0.3, 1.0, 1.0, -0.2, 0.4])
    bl0 = np.array([-1.0, -1.0, -1.0, -1e30, -0.4])
    for f in (np.array([1.0, -2.0, 0.5]), None):
        bu, bl = bu0.copy(), bl0.copy()
        fd = None if f is None else f.copy()
        d = DirectDAQP(H.copy(), fd, A.copy(), bu, bl, 3, 1e-6)
        model = daqp.Model()
        fm = None if f is None else f.copy()
        model.setup(H.copy(), fm, A.copy(), bu0.copy(), bl0.copy(), np.zeros(5, np.intc))
        model.settings = {"primal_tol": 1e-6}
        for shift, cold in ((0.0, True), (0.5, False), (-0.3, False)):
            bu[3] = -0.2 + shift  # DirectDAQP reads bu (and f) in place
            kw: dict[str, Any] = {"sense": np.zeros(5, np.intc)} if cold else {}
            if fd is not None:  # a linear term that changes too (the f update)
                fd[...] = f * (1.0 + shift)
                kw["f"] = fd.copy()
            flag, iters = d.step(cold)
            model.update(bupper=bu.copy(), **kw)
            z, _fval, mflag, info = model.solve()
            if flag != mflag or iters != info["iterations"]:
                return False
            if not np.allclose(d.x, z, rtol=0.0, atol=1e-12):
                return False
    return True
