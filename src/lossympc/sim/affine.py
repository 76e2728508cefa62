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

from typing import Any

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
        # one row: a function written for these matrices, the coefficients bound as Python
        # floats, each output one expression evaluated left to right (the order above)
        self.one = _row_function(M1, M2)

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
        """One row: ``out = M1 a + M2 b + c`` (1-D arrays), the same bits as :meth:`rows`.

        (Replaced per instance by a function written for the matrices, see
        :func:`_row_function`.)
        """
        raise NotImplementedError  # pragma: no cover


def _row_function(M1: np.ndarray, M2: np.ndarray) -> Any:
    """``one(a, b, c, out)`` for ``M1``, ``M2``: ``out[i] = k_i0*a0 + k_i1*a1 + ... +
    l_i0*b0 + ... + c_i``, Python evaluating each sum left to right with the coefficients
    as bound floats (exact), as :meth:`AffineMap.rows` does with arrays."""
    r, n1 = M1.shape
    n2 = M2.shape[1]
    names: dict[str, float] = {}
    exprs = []
    for i in range(r):
        terms = []
        for j in range(n1):
            names[f"k{i}_{j}"] = float(M1[i, j])
            terms.append(f"k{i}_{j} * a{j}")
        for j in range(n2):
            names[f"l{i}_{j}"] = float(M2[i, j])
            terms.append(f"l{i}_{j} * b{j}")
        terms.append(f"c{i}")
        if n1 == 0:
            terms.insert(0, "0.0")
        exprs.append(" + ".join(terms))
    unpack = []
    if n1:
        unpack.append(f"    {', '.join(f'a{j}' for j in range(n1))}, = a.tolist()")
    if n2:
        unpack.append(f"    {', '.join(f'b{j}' for j in range(n2))}, = b.tolist()")
    unpack.append(f"    {', '.join(f'c{i}' for i in range(r))}, = c.tolist()")
    src = "def one(a, b, c, out):\n" + "\n".join(unpack) + "\n"
    src += f"    out[...] = ({', '.join(exprs)},)\n"
    namespace: dict[str, Any] = dict(names)
    exec(compile(src, "<lossympc.sim.affine row>", "exec"), namespace)  # noqa: S102
    return namespace["one"]
