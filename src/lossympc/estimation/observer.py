"""Luenberger observer with intermittent measurements, (2.6).

Sign convention (thesis and ``lossympc.models.lti``): the correction is
``+L (C xhat - y)``, so the error matrix on reception is ``A1 = A + L C`` (2.7a) and
``L`` is the negative of the textbook gain. ``A1`` must be Schur: the all-received
sequence is admissible, so otherwise no GRPI set exists (Theorem 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lossympc.errors import LossyMPCError

__all__ = ["IntermittentObserver", "ObserverError"]


class ObserverError(LossyMPCError, ValueError):
    """Inconsistent observer matrices or signal shapes."""


def _matrix(value: Any, name: str, shape: tuple[int | None, int | None], hint: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    ok = a.ndim == 2 and all(s is None or s == d for s, d in zip(shape, a.shape, strict=True))
    if not ok:
        want = ", ".join("?" if s is None else str(s) for s in shape)
        raise ObserverError(f"{name} must have shape ({want}) {hint}; got {a.shape}")
    if not np.isfinite(a).all():
        raise ObserverError(f"{name} has non-finite entries; give finite values")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class IntermittentObserver:
    """Observer (2.6): ``xhat+ = A xhat + B u + L (C xhat - y)`` if ``y`` arrived, else
    ``A xhat + B u``.

    ``A`` (n, n), ``B`` (n, m), ``C`` (ny, n), ``L`` (n, ny). With ``check_schur``
    (default) a gain for which ``A + L C`` is not Schur is rejected.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    L: np.ndarray
    check_schur: bool = True
    A1: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = _matrix(self.A, "A", (None, None), "(a square 2-D array)")
        n = A.shape[0]
        if A.shape != (n, n):
            raise ObserverError(f"A must be square (n, n); got {A.shape}")
        B = _matrix(self.B, "B", (n, None), "(n, m) with n rows like A; for m = 1 use a column")
        C = _matrix(self.C, "C", (None, n), "(ny, n) with n columns like A; e.g. [[1, 0]]")
        ny = C.shape[0]
        L = _matrix(self.L, "L", (n, ny), "(n, ny) so that A + L C is defined")
        A1 = A + L @ C
        A1.setflags(write=False)
        if self.check_schur:
            rho = float(np.max(np.abs(np.linalg.eigvals(A1))))
            if rho >= 1.0:
                flipped = float(np.max(np.abs(np.linalg.eigvals(A - L @ C))))
                hint = (
                    "; A - L C is Schur, so pass -L (the thesis uses + L (C xhat - y))"
                    if flipped < 1.0
                    else "; choose L with A + L C Schur, e.g. lti.dual_gain"
                )
                raise ObserverError(f"L gives A + L C spectral radius {rho:.4g} >= 1 (2.7a){hint}")
        for name, value in (("A", A), ("B", B), ("C", C), ("L", L), ("A1", A1)):
            object.__setattr__(self, name, value)

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def ny(self) -> int:
        """Output dimension."""
        return self.C.shape[0]

    def stacked(self) -> tuple[np.ndarray, np.ndarray]:
        """``([A1, B, -L], [A, B])``: (2.6a) and (2.6b) as one product each, on
        ``[x̂; u; y]`` and ``[x̂; u]`` (C-contiguous, read-only; for the closed-loop hot
        path)."""
        recv = np.ascontiguousarray(np.hstack([self.A1, self.B, -self.L]))
        lost = np.ascontiguousarray(np.hstack([self.A, self.B]))
        recv.setflags(write=False)
        lost.setflags(write=False)
        return recv, lost

    def step_unchecked(
        self, xhat: np.ndarray, u: np.ndarray, y: np.ndarray | None
    ) -> np.ndarray:
        """:meth:`step` without input validation, for the closed-loop hot path (the caller
        guarantees 1-D float arrays of the right lengths): ``A1 x̂ + B u - L y`` (2.6a)
        when received, ``A x̂ + B u`` (2.6b) otherwise."""
        if y is None:
            return self.A @ xhat + self.B @ u
        return self.A1 @ xhat + self.B @ u - self.L @ y

    def step(self, xhat: np.ndarray, u: np.ndarray, y: np.ndarray | None) -> np.ndarray:
        """One observer update: (2.6a) when ``y`` is given (received), else (2.6b)."""
        xhat = np.asarray(xhat, dtype=float)
        u = np.asarray(u, dtype=float)
        if xhat.shape != (self.n,):
            raise ObserverError(f"xhat must have shape ({self.n},); got {xhat.shape}")
        if u.shape != (self.m,):
            raise ObserverError(f"u must have shape ({self.m},); got {u.shape}")
        nxt = self.A @ xhat + self.B @ u
        if y is None:
            return nxt
        y = np.asarray(y, dtype=float)
        if y.shape != (self.ny,):
            if y.ndim == 0 and self.ny == 1:
                y = y.reshape(1)
            else:
                raise ObserverError(
                    f"y must have shape ({self.ny},), or None when the packet is lost; "
                    f"got {y.shape}"
                )
        nxt += self.L @ (self.C @ xhat - y)
        return nxt
