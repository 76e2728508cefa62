"""python-control out: designed gains in its convention, closed loops as ``StateSpace``.

python-control is an optional dependency (``pip install lossympc[control]``); it is
imported only when a function here is called, never by ``import lossympc``.

Conventions: lossympc's ``Design`` holds ``K`` with ``u = K x`` and ``L`` with the observer
error matrix ``A + L C`` (estimate update ``xhat+ = A xhat + B u + L (C xhat - y)``);
python-control's functions use ``u = -K x`` and ``A - L C``. See
:mod:`lossympc.control.conventions`.
"""

from __future__ import annotations

import importlib
from types import ModuleType
from typing import Any

import numpy as np

from lossympc.control.conventions import check_convention, to_convention
from lossympc.errors import LossyMPCError

__all__ = ["STATESPACE_KINDS", "InteropError", "design_gains", "require_control", "to_statespace"]

#: The systems :func:`to_statespace` builds.
STATESPACE_KINDS = ("plant", "closed_loop", "observer")


class InteropError(LossyMPCError, ValueError):
    """A request :func:`to_statespace` or :func:`design_gains` cannot satisfy."""


def require_control() -> ModuleType:
    """Import and return python-control (``control``), or raise an ``ImportError`` that
    says how to install it: ``pip install lossympc[control]`` (or ``pip install control``)."""
    try:
        return importlib.import_module("control")
    except ImportError as exc:
        raise ImportError(
            "this function needs python-control, which is not installed; "
            "pip install 'lossympc[control]' (or pip install 'control>=0.10')"
        ) from exc


def design_gains(
    design: Any, convention: str = "python-control"
) -> tuple[np.ndarray, np.ndarray | None]:
    """The designed gains ``(K, L)`` written in ``convention``.

    Parameters
    ----------
    design : lossympc.control.design.Design
        Holds ``K`` (m, n) with ``u = K x`` and ``L`` (n, p) with ``A + L C`` (or ``None``
        for a state-feedback scheme).
    convention : {"python-control", "lossympc"}
        ``"python-control"`` (default): returns ``-K`` and ``-L``, i.e. ``u = -K x`` and
        observer error matrix ``A - L C``, as ``control.dlqr`` / ``control.place`` write
        them. ``"lossympc"``: returned as stored.

    Returns
    -------
    (K, L) : (numpy.ndarray (m, n), numpy.ndarray (n, p) or None)
        New arrays.
    """
    check_convention(convention, "convention")
    return to_convention(design.K, convention), to_convention(design.L, convention)


def to_statespace(design: Any, which: str = "closed_loop", dt: float | bool | None = None) -> Any:
    """A discrete-time ``control.StateSpace`` of the designed plant, loop or observer.

    Parameters
    ----------
    design : lossympc.control.design.Design
        The result of a design function (gains in lossympc's convention).
    which : {"closed_loop", "observer", "plant"}
        ``"closed_loop"``: the nominal closed loop under the linear feedback ``u = K x``
        (lossympc's ``K``), ``x+ = (A + B K) x + w``; input ``w`` (n), outputs
        ``(x, u)`` (n + m) with ``u = K x``. It is also the dynamics of the tube error
        ``x - xbar`` and the unconstrained MPC law near the origin (inside ``X_f``).
        ``"observer"``: the estimation error ``e = x - xhat`` when every measurement
        arrives, ``e+ = (A + L C) e + w + L v``; inputs ``(w, v)`` (n + p), output ``e``
        (n). Needs an output-feedback design (``design.L``).
        ``"plant"``: ``x+ = A x + B u``, ``y = C x`` (``C = I`` for state feedback);
        input ``u`` (m), output ``y``.
    dt : float or True, optional
        Sampling period in seconds (e.g. ``scenario.dt``); ``None`` or ``True``: discrete
        time with an unspecified period (python-control's ``dt=True``).

    Returns
    -------
    control.StateSpace
        With ``D = 0`` and named signals (``x[i]``, ``u[i]``, ``w[i]``, ``v[i]``, ``e[i]``,
        ``y[i]``).

    Raises
    ------
    InteropError
        Unknown ``which``, or ``"observer"`` for a design without an observer.
    ImportError
        python-control is not installed.
    """
    control = require_control()
    if which not in STATESPACE_KINDS:
        valid = ", ".join(repr(k) for k in STATESPACE_KINDS)
        raise InteropError(f"which: unknown value {which!r}; valid values: {valid}")
    if dt is None:
        dt = True
    elif not isinstance(dt, bool) and not (float(dt) > 0):
        raise InteropError(f"dt: must be a sampling period > 0 s or True, got {dt!r}")
    A, B, K = (np.asarray(M, dtype=float) for M in (design.A, design.B, design.K))
    n, m = B.shape

    def names(prefix: str, k: int) -> list[str]:
        return [f"{prefix}[{i}]" for i in range(k)]

    if which == "plant":
        C = np.eye(n) if design.C is None else np.asarray(design.C, dtype=float)
        p = C.shape[0]
        return control.ss(A, B, C, np.zeros((p, m)), dt, inputs=names("u", m),
                          outputs=names("y", p), states=names("x", n), name="plant")  # fmt: skip
    if which == "closed_loop":
        return control.ss(
            A + B @ K,
            np.eye(n),
            np.vstack([np.eye(n), K]),
            np.zeros((n + m, n)),
            dt,
            inputs=names("w", n),
            outputs=names("x", n) + names("u", m),
            states=names("x", n),
            name="closed_loop",
        )
    if design.L is None or design.C is None:
        raise InteropError(
            f"which: 'observer' needs an output-feedback design; scheme '{design.scheme}' "
            "has no observer gain L (use 'closed_loop' or 'plant')"
        )
    L, C = np.asarray(design.L, dtype=float), np.asarray(design.C, dtype=float)
    p = C.shape[0]
    return control.ss(
        A + L @ C,
        np.hstack([np.eye(n), L]),
        np.eye(n),
        np.zeros((n, n + p)),
        dt,
        inputs=names("w", n) + names("v", p),
        outputs=names("e", n),
        states=names("e", n),
        name="observer_error",
    )
