"""Linear time-invariant helpers: discretization, LQR, and PBH tests.

Sign convention used everywhere in lossympc: the feedback is ``u = K x`` so the
closed loop is ``Phi_K = A + B K`` (the thesis' convention, (2.24)); likewise the
observer gain enters as ``A1 = A + L C`` (2.7a).
"""

from __future__ import annotations

import numpy as np


def c2d_zoh(Ac: np.ndarray, Bc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of ``dx/dt = Ac x + Bc u`` with period ``dt``."""
    import scipy.linalg as sla

    Ac = np.atleast_2d(np.asarray(Ac, dtype=float))
    Bc = np.asarray(Bc, dtype=float).reshape(Ac.shape[0], -1)
    n, m = Bc.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n] = Ac
    M[:n, n:] = Bc
    E = sla.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def dare(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Stabilizing solution P of the discrete algebraic Riccati equation."""
    import scipy.linalg as sla

    return sla.solve_discrete_are(A, B, Q, R)


def dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete LQR: returns ``(K, P)`` with ``u = K x`` (so ``A + B K`` is Schur).

    P satisfies the DARE, hence ``V_f(x) = x'Px/2`` meets (2.42) with equality
    for ``l(x, u) = (x'Qx + u'Ru)/2``.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    Q = np.atleast_2d(np.asarray(Q, dtype=float))
    R = np.atleast_2d(np.asarray(R, dtype=float))
    P = dare(A, B, Q, R)
    K = -np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    return K, P


def dual_gain(A: np.ndarray, C: np.ndarray, Qo: np.ndarray, Ro: np.ndarray) -> np.ndarray:
    """Observer gain L from the dual Riccati equation, convention ``A1 = A + L C``."""
    K, _ = dlqr(A.T, C.T, Qo, Ro)
    return K.T


def spectral_radius(M: np.ndarray) -> float:
    """Largest eigenvalue modulus of a square matrix."""
    return float(np.max(np.abs(np.linalg.eigvals(np.atleast_2d(M)))))


def _pbh_rank_deficient(A: np.ndarray, B: np.ndarray, unstable_only: bool) -> list[complex]:
    n = A.shape[0]
    bad = []
    for lam in np.linalg.eigvals(A):
        if unstable_only and abs(lam) < 1.0 - 1e-12:
            continue
        M = np.hstack([lam * np.eye(n) - A, B])
        if np.linalg.matrix_rank(M, tol=1e-9 * max(1.0, np.abs(M).max())) < n:
            bad.append(complex(lam))
    return bad


def unstabilizable_modes(A: np.ndarray, B: np.ndarray) -> list[complex]:
    """Eigenvalues of A with |lambda| >= 1 that B cannot reach (PBH test)."""
    return _pbh_rank_deficient(np.atleast_2d(A), np.atleast_2d(B), unstable_only=True)


def undetectable_modes(A: np.ndarray, C: np.ndarray) -> list[complex]:
    """Eigenvalues of A with |lambda| >= 1 that C cannot see (dual PBH test)."""
    A = np.atleast_2d(A)
    return _pbh_rank_deficient(A.T, np.atleast_2d(C).T, unstable_only=True)


def is_stabilizable(A: np.ndarray, B: np.ndarray) -> bool:
    return not unstabilizable_modes(A, B)


def is_detectable(A: np.ndarray, C: np.ndarray) -> bool:
    return not undetectable_modes(A, C)
