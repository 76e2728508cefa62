"""Disturbance model, intermittent disturbance observer and steady-state target for
offset-free MPC (Pannocchia and Rawlings 2003; Maeder, Borrelli and Morari 2009).

Model (augmented with a constant disturbance ``d``, ``n_d`` entries)::

    x+ = A x + B u + Bd d,    d+ = d,    y = C x + Cd d.

Offset-free control of a constant disturbance needs (Pannocchia and Rawlings 2003,
Prop. 1): ``(A, C)`` detectable and ``rank [A - I, Bd; C, Cd] = n + n_d`` (hence
``n_d <= n_y``); :func:`check_detectable` checks both and raises
:class:`DisturbanceModelError` naming the failed condition.

Observer (:class:`DisturbanceObserver`), filter form with intermittent measurements: with
``z = [x; d]`` and the augmented ``Aa, Ba, Ca``,

    correct:  z_{k|k} = z_{k|k-1} + M (y_k - Ca z_{k|k-1})   if y_k arrived, else z_{k|k-1};
    predict:  z_{k+1|k} = Aa z_{k|k} + Ba u_k.

In predictor form this is the intermittent observer (2.6) on the augmented model with
``L = -Aa M`` (lossympc's sign, ``A1 = Aa + L Ca``): lost steps are predict-only.  ``M`` comes
from a steady-state Kalman filter (:func:`kalman_gain`), from pole placement
(:func:`pole_gain`), or, for a fully measured state (``C = I``, ``Cd = 0``, ``Bd = B``), from
:func:`input_disturbance_gain`: ``M = [I; (1 - lam) B^+]``, the state taken from the
measurement and each disturbance channel a first-order filter with pole ``lam``.  An optional
box ``d_box`` projects the disturbance estimate after each correction (anti-windup; the
target then never asks for more than the box).

Target (:class:`SteadyStateTarget`): for the estimate ``dhat`` and the reference ``r`` of the
tracked outputs ``H x``, the steady state ``(x_s, u_s)`` solves

    [A - I  B] [x_s]   [-Bd dhat]
    [H      0] [u_s] = [    r   ],

(minimum-norm solution when it is not unique; an error when the tracked outputs cannot all be
held for every ``(dhat, r)``).  If ``u_s`` leaves the input box the target is saturating: ``u_s``
is clipped to the box, ``x_s`` kept, and ``saturated`` reported (no steady state with zero
offset exists then; the loop settles with an offset along the saturated channels).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lossympc.errors import LossyMPCError

__all__ = [
    "DisturbanceModel",
    "DisturbanceModelError",
    "DisturbanceObserver",
    "SteadyStateTarget",
    "check_detectable",
    "input_disturbance_gain",
    "kalman_gain",
    "pole_gain",
]


class DisturbanceModelError(LossyMPCError, ValueError):
    """A disturbance model, observer gain or target that cannot give offset-free control."""


def _mat(value: Any, name: str, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    a = np.array(value, dtype=float, ndmin=2)
    if a.ndim != 2 or (rows is not None and a.shape[0] != rows) or (
        cols is not None and a.shape[1] != cols
    ):
        want = f"({'?' if rows is None else rows}, {'?' if cols is None else cols})"
        raise DisturbanceModelError(f"{name} has shape {a.shape}; it must be {want}")
    if not np.all(np.isfinite(a)):
        raise DisturbanceModelError(f"{name} has non-finite entries; pass finite numbers")
    a.setflags(write=False)
    return a


def check_detectable(
    A: np.ndarray, C: np.ndarray, Bd: np.ndarray, Cd: np.ndarray, *, tol: float = 1e-9
) -> None:
    """Raise :class:`DisturbanceModelError` unless the augmented model is detectable.

    ``A`` (n, n), ``C`` (ny, n), ``Bd`` (n, nd), ``Cd`` (ny, nd).  Conditions (Pannocchia and
    Rawlings 2003): ``(A, C)`` detectable (PBH test on every eigenvalue ``|lambda| >= 1``) and
    ``rank [A - I, Bd; C, Cd] = n + nd``.  Together they make ``(Aa, Ca)`` detectable.
    """
    n, ny, nd = A.shape[0], C.shape[0], Bd.shape[1]
    if nd > ny:
        raise DisturbanceModelError(
            f"{nd} disturbance states but only {ny} measured outputs: offset-free estimation "
            f"needs n_d <= n_y; use at most {ny} disturbance channels"
        )
    for lam in np.linalg.eigvals(A):
        if abs(lam) >= 1.0 - 1e-12:
            M = np.vstack([A - lam * np.eye(n), C])
            if np.linalg.matrix_rank(M, tol=tol * max(1.0, np.abs(M).max())) < n:
                raise DisturbanceModelError(
                    f"(A, C) is not detectable: the mode at eigenvalue {complex(lam):.4g} is not "
                    "seen by C; measure that state (add a row to C)"
                )
    M = np.block([[A - np.eye(n), Bd], [C, Cd]])
    r = np.linalg.matrix_rank(M, tol=tol * max(1.0, np.abs(M).max()))
    if r < n + nd:
        raise DisturbanceModelError(
            f"rank [A - I, Bd; C, Cd] = {r} < n + n_d = {n + nd}: the disturbance cannot be told "
            "apart from the state in steady state (augmented model not detectable); choose Bd, "
            "Cd with independent steady-state effects on y, or fewer disturbance channels"
        )


@dataclass(frozen=True, eq=False)
class DisturbanceModel:
    """``x+ = A x + B u + Bd d``, ``d+ = d``, ``y = C x + Cd d``; checked on construction.

    Shapes: ``A`` (n, n), ``B`` (n, m), ``C`` (ny, n), ``Bd`` (n, nd), ``Cd`` (ny, nd) (None:
    zeros).  ``Aa`` (n+nd, n+nd), ``Ba`` (n+nd, m), ``Ca`` (ny, n+nd) are the augmented model.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    Bd: np.ndarray
    Cd: np.ndarray | None = None
    Aa: np.ndarray = field(init=False, repr=False)
    Ba: np.ndarray = field(init=False, repr=False)
    Ca: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        A = _mat(self.A, "A")
        n = A.shape[0]
        if A.shape != (n, n):
            raise DisturbanceModelError(f"A has shape {A.shape}; it must be square")
        B = _mat(self.B, "B", n)
        C = _mat(self.C, "C", None, n)
        Bd = _mat(self.Bd, "Bd", n)
        nd, ny = Bd.shape[1], C.shape[0]
        Cd = _mat(np.zeros((ny, nd)) if self.Cd is None else self.Cd, "Cd", ny, nd)
        check_detectable(A, C, Bd, Cd)
        Aa = np.block([[A, Bd], [np.zeros((nd, n)), np.eye(nd)]])
        Ba = np.vstack([B, np.zeros((nd, B.shape[1]))])
        Ca = np.hstack([C, Cd])
        for name, v in (("A", A), ("B", B), ("C", C), ("Bd", Bd), ("Cd", Cd), ("Aa", Aa),
                        ("Ba", Ba), ("Ca", Ca)):  # fmt: skip
            v = np.array(v)
            v.setflags(write=False)
            object.__setattr__(self, name, v)

    @property
    def n(self) -> int:
        """Plant state dimension."""
        return self.A.shape[0]

    @property
    def nd(self) -> int:
        """Disturbance dimension."""
        return self.Bd.shape[1]

    @property
    def ny(self) -> int:
        """Output dimension."""
        return self.C.shape[0]


def kalman_gain(
    model: DisturbanceModel, Qx: Any, Qd: Any, Rv: Any
) -> np.ndarray:
    """Steady-state Kalman filter gain ``M`` (n+nd, ny) of the augmented model.

    ``Qx`` (n, n) and ``Qd`` (nd, nd): covariances of the state and disturbance random walks
    (per step; a larger ``Qd`` tracks the disturbance faster), ``Rv`` (ny, ny) positive
    definite: measurement noise.  Scalars or 1-D arrays are read as (diagonal) matrices.
    """
    import scipy.linalg as sla

    n, nd, ny = model.n, model.nd, model.ny

    def sq(v: Any, k: int, name: str) -> np.ndarray:
        a = np.asarray(v, dtype=float)
        a = a * np.eye(k) if a.ndim == 0 else (np.diag(a) if a.ndim == 1 else a)
        return _mat(a, name, k, k)

    Q = sla.block_diag(sq(Qx, n, "Qx"), sq(Qd, nd, "Qd"))
    R = sq(Rv, ny, "Rv")
    if np.linalg.eigvalsh(0.5 * (R + R.T)).min() <= 0:
        raise DisturbanceModelError("Rv must be positive definite (measurement noise covariance)")
    try:
        P = sla.solve_discrete_are(model.Aa.T, model.Ca.T, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise DisturbanceModelError(
            f"the Kalman Riccati equation has no stabilizing solution ({exc}); give Qd > 0"
        ) from None
    S = model.Ca @ P @ model.Ca.T + R
    return P @ model.Ca.T @ np.linalg.inv(S)


def pole_gain(model: DisturbanceModel, poles: Any) -> np.ndarray:
    """Filter gain ``M`` placing the eigenvalues of ``Aa (I - M Ca)`` (the predicted error's
    matrix ``A1 = Aa + L Ca``, ``L = -Aa M``) at ``poles`` (n+nd values inside the unit disc)."""
    from scipy.signal import place_poles

    p = np.asarray(poles, dtype=complex).reshape(-1)
    na = model.n + model.nd
    if p.size != na or np.any(np.abs(p) >= 1):
        raise DisturbanceModelError(
            f"poles: pass {na} values with |p| < 1 (n + n_d eigenvalues of Aa (I - M Ca)); "
            f"got {p.size}"
        )
    with warnings.catch_warnings():  # KNV's robustness tolerance, not the placement itself
        warnings.simplefilter("ignore", UserWarning)
        res = place_poles(model.Aa.T, model.Ca.T, p if np.any(p.imag) else p.real)
    Lt = res.gain_matrix.T  # Aa - Lt Ca has the poles
    return np.linalg.solve(model.Aa, Lt)


def input_disturbance_gain(model: DisturbanceModel, pole: float | Any) -> np.ndarray:
    """``M = [I; (1 - lam) Bd^+]`` for a fully measured state (``C = I``, ``Cd = 0``) with
    ``Bd`` of full column rank: the state estimate is the measurement, and each disturbance
    channel's error, while every measurement arrives, obeys ``eps+ = lam eps + (d+ - d)``.
    ``pole`` is ``lam`` in ``[0, 1)`` (scalar, or one per channel)."""
    n, nd = model.n, model.nd
    if model.ny != n or not np.allclose(model.C, np.eye(n)) or np.any(model.Cd != 0):
        raise DisturbanceModelError(
            "input_disturbance_gain needs C = I and Cd = 0 (full state measured); use "
            "kalman_gain or pole_gain otherwise"
        )
    lam = np.broadcast_to(np.asarray(pole, dtype=float), (nd,))
    if not np.all((lam >= 0) & (lam < 1)):
        raise DisturbanceModelError(f"pole = {pole!r} must lie in [0, 1) (per outer step)")
    if np.linalg.matrix_rank(model.Bd) < nd:
        raise DisturbanceModelError("Bd must have full column rank for input_disturbance_gain")
    Md = np.diag(1.0 - lam) @ np.linalg.pinv(model.Bd)
    return np.vstack([np.eye(n), Md])


@dataclass(frozen=True, eq=False)
class DisturbanceObserver:
    """Intermittent filter-form observer of :class:`DisturbanceModel` (module docstring).

    ``M`` (n+nd, ny) filter gain; ``d_box`` optional ``(lo, hi)`` (nd,) box the disturbance
    estimate is projected onto after each correction.  With ``check_schur`` (default) a gain
    whose ``A1 = Aa (I - M Ca)`` is not Schur is rejected.
    """

    model: DisturbanceModel
    M: np.ndarray
    d_box: tuple[np.ndarray, np.ndarray] | None = None
    check_schur: bool = True
    A1: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        m = self.model
        M = _mat(self.M, "M", m.n + m.nd, m.ny)
        object.__setattr__(self, "M", M)
        A1 = m.Aa @ (np.eye(m.n + m.nd) - M @ m.Ca)
        A1.setflags(write=False)
        object.__setattr__(self, "A1", A1)
        if self.check_schur:
            rho = float(np.max(np.abs(np.linalg.eigvals(A1))))
            if rho >= 1.0:
                raise DisturbanceModelError(
                    f"M gives Aa (I - M Ca) spectral radius {rho:.4g} >= 1: the estimate "
                    "diverges; pick M with kalman_gain, pole_gain or input_disturbance_gain"
                )
        if self.d_box is not None:
            lo = np.asarray(self.d_box[0], dtype=float).reshape(-1)
            hi = np.asarray(self.d_box[1], dtype=float).reshape(-1)
            if lo.shape != (m.nd,) or hi.shape != (m.nd,) or np.any(lo > hi):
                raise DisturbanceModelError(
                    f"d_box must be (lo, hi) with {m.nd} entries each and lo <= hi"
                )
            object.__setattr__(self, "d_box", (lo, hi))

    @property
    def L(self) -> np.ndarray:
        """Predictor-form gain of (2.6), lossympc's sign: ``L = -Aa M``."""
        return -self.model.Aa @ self.M

    def initial(self, x0: np.ndarray, d0: np.ndarray | None = None) -> np.ndarray:
        """Prior ``z_{0|-1} = [x0; d0]`` (``d0`` default zero)."""
        d0 = np.zeros(self.model.nd) if d0 is None else np.asarray(d0, dtype=float)
        return np.concatenate([np.asarray(x0, dtype=float).reshape(self.model.n), d0])

    def correct(self, z_pred: np.ndarray, y: np.ndarray | None) -> np.ndarray:
        """``z_{k|k}`` from the prior ``z_pred`` (n+nd,) and ``y`` (ny,) or None (lost)."""
        z = np.array(z_pred, dtype=float)
        if y is not None:
            z += self.M @ (np.asarray(y, dtype=float) - self.model.Ca @ z)
            if self.d_box is not None:
                n = self.model.n
                z[n:] = np.clip(z[n:], *self.d_box)
        return z

    def predict(self, z_filt: np.ndarray, u: np.ndarray) -> np.ndarray:
        """``z_{k+1|k} = Aa z_{k|k} + Ba u_k``."""
        return self.model.Aa @ z_filt + self.model.Ba @ np.asarray(u, dtype=float)


class SteadyStateTarget:
    """Target calculation ``(dhat, r) -> (x_s, u_s, saturated)`` (module docstring).

    ``A`` (n, n), ``B`` (n, m), ``Bd`` (n, nd), ``H`` (nr, n) tracked outputs (``H x_s = r``),
    ``u_box`` optional ``(lo, hi)`` (m,) that ``u_s`` is clipped to.  Raises
    :class:`DisturbanceModelError` when ``[A - I, B; H, 0]`` has rank below ``n + nr`` (some
    tracked output cannot be held at every reference / disturbance).
    """

    def __init__(
        self,
        A: np.ndarray,
        B: np.ndarray,
        Bd: np.ndarray,
        H: np.ndarray,
        u_box: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        A = _mat(A, "A")
        n = A.shape[0]
        B, Bd, H = _mat(B, "B", n), _mat(Bd, "Bd", n), _mat(H, "H", None, n)
        m, nr = B.shape[1], H.shape[0]
        T = np.block([[A - np.eye(n), B], [H, np.zeros((nr, m))]])
        rank = np.linalg.matrix_rank(T)
        if rank < n + nr:
            raise DisturbanceModelError(
                f"target: rank [A - I, B; H, 0] = {rank} < n + n_r = {n + nr}: the {nr} tracked "
                "outputs cannot all be held in steady state; track fewer outputs or add inputs"
            )
        self._Tp = np.linalg.pinv(T)
        self._Bd, self.n, self.m, self.nr = Bd, n, m, nr
        if u_box is not None:
            lo = np.asarray(u_box[0], dtype=float).reshape(m)
            hi = np.asarray(u_box[1], dtype=float).reshape(m)
            if np.any(lo > hi):
                raise DisturbanceModelError("u_box: lo must be <= hi")
            u_box = (lo, hi)
        self.u_box = u_box

    def __call__(self, dhat: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        """``(x_s (n,), u_s (m,), saturated)`` for ``dhat`` (nd,) and ``r`` (nr,)."""
        rhs = np.concatenate([-self._Bd @ np.asarray(dhat, dtype=float), np.asarray(r, float)])
        sol = self._Tp @ rhs
        xs, us = sol[: self.n], sol[self.n :]
        saturated = False
        if self.u_box is not None:
            clipped = np.clip(us, *self.u_box)
            saturated = bool(np.any(np.abs(clipped - us) > 1e-12 * max(1.0, math.fsum(abs(us)))))
            us = clipped
        return xs, us, saturated
