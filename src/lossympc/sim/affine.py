"""The plant's and the sensor's arithmetic, ``out = M1 a + M2 b + c``, in one fixed order.

``x_{k+1} = A x_k + B u_k + w_k`` and ``y_k = C x_k + v_k`` are evaluated coefficient by
coefficient, left to right, each product rounded then added (no fused multiply-add):

    out_i = ((((M1[i, 0] a_0 + M1[i, 1] a_1) + ...) + M2[i, 0] b_0) + ...) + c_i

so a row's result does not depend on how many rows are evaluated together. BLAS
``gemv``/``gemm`` (``np.dot``) give no such promise (their kernels block, reorder and fuse
differently for different sizes), so a batch of episodes evaluated in lock-step would
otherwise differ in the last bits from the same episode evaluated alone. :meth:`rows`
evaluates a batch (array operations over the rows), :meth:`one` a single row with Python
floats (cheaper than array operations for one row); both give the same bits
(tests/sim/test_lockstep.py). The simulator (:mod:`lossympc.sim.linear`) and the real-time
plant (:mod:`lossympc.netloop.plant`) both use it, so their runs stay identical.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AffineMap"]


class AffineMap:
    """``out = M1 a + M2 b + c`` (``M2`` optional), in the fixed order of the module docstring.

    Parameters
    ----------
    M1 : (r, n1) array
    M2 : (r, n2) array, optional
    """

    def __init__(self, M1: np.ndarray, M2: np.ndarray | None = None) -> None:
        M1 = np.atleast_2d(np.asarray(M1, dtype=float))
        M2 = np.zeros((M1.shape[0], 0)) if M2 is None else np.atleast_2d(np.asarray(M2, float))
        if M2.shape[0] != M1.shape[0]:
            raise ValueError(f"M1 {M1.shape} and M2 {M2.shape} need the same number of rows")
        self.r, self.n1, self.n2 = M1.shape[0], M1.shape[1], M2.shape[1]
        # columns, for the batch: out[:, i] += a[:, j] * M1[i, j]
        self._c1 = [np.ascontiguousarray(M1[:, j]) for j in range(self.n1)]
        self._c2 = [np.ascontiguousarray(M2[:, j]) for j in range(self.n2)]
        # rows as Python floats, for one row
        self._rows = [(r1, r2) for r1, r2 in zip(M1.tolist(), M2.tolist(), strict=True)]

    def rows(self, a: np.ndarray, b: np.ndarray | None, c: np.ndarray, out: np.ndarray,
             tmp: np.ndarray) -> None:  # fmt: skip
        """Batch: ``out[l] = M1 a[l] + M2 b[l] + c[l]`` for every row ``l``.

        ``a`` (L, n1), ``b`` (L, n2) or None when ``n2 = 0``, ``c`` and ``out`` and the
        scratch ``tmp`` (L, r); ``out`` must not overlap ``a``, ``b`` or ``c``.
        """
        mul = np.multiply
        if self.n1 == 0:
            out.fill(0.0)
        else:
            mul(a[:, 0:1], self._c1[0], out=out)
        for j in range(1, self.n1):
            mul(a[:, j : j + 1], self._c1[j], out=tmp)
            out += tmp
        for j in range(self.n2):
            mul(b[:, j : j + 1], self._c2[j], out=tmp)  # type: ignore[index]
            out += tmp
        out += c

    def one(self, a: np.ndarray, b: np.ndarray | None, c: np.ndarray, out: np.ndarray) -> None:
        """One row: ``out = M1 a + M2 b + c`` (1-D arrays), the same bits as :meth:`rows`."""
        xs = a.tolist()
        us = [] if b is None else b.tolist()
        res = []
        for (r1, r2), ci in zip(self._rows, c.tolist(), strict=True):
            acc = r1[0] * xs[0] if r1 else 0.0
            for j in range(1, len(r1)):
                acc += r1[j] * xs[j]
            for j in range(len(r2)):
                acc += r2[j] * us[j]
            res.append(acc + ci)
        out[...] = res
