"""Sign conventions for feedback and observer gains, and the conversion between them.

lossympc (the thesis' convention, used by every design and controller function):

- state feedback ``u = K x``, closed loop ``Phi_K = A + B K``;
- observer ``xhat+ = A xhat + B u + L (C xhat - y)``, error matrix ``A + L C``.

python-control (``control.dlqr``, ``control.lqr``, ``control.place``, ``control.dlqe``):

- state feedback ``u = -K x``, closed loop ``A - B K``;
- observer ``xhat+ = A xhat + B u + L (y - C xhat)``, error matrix ``A - L C``.

So both gains change sign between the two: ``K_lossympc = -K_python_control`` and
``L_lossympc = -L_python_control``. This module needs no python-control.
"""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from lossympc.errors import LossyMPCError

__all__ = [
    "GAIN_CONVENTIONS",
    "ConventionError",
    "check_convention",
    "from_convention",
    "to_convention",
]

#: The accepted values of a ``gain_convention`` argument.
GAIN_CONVENTIONS = ("lossympc", "python-control")


class ConventionError(LossyMPCError, ValueError):
    """An unknown ``gain_convention`` value."""


def check_convention(convention: Any, argument: str = "gain_convention") -> str:
    """Return ``convention`` if it is one of :data:`GAIN_CONVENTIONS`, else raise
    :class:`ConventionError` naming ``argument`` and the valid values."""
    if isinstance(convention, str) and convention in GAIN_CONVENTIONS:
        return convention
    valid = ", ".join(repr(c) for c in GAIN_CONVENTIONS)
    guess = difflib.get_close_matches(str(convention), GAIN_CONVENTIONS, n=1, cutoff=0.5)
    hint = f"did you mean {guess[0]!r}? " if guess else ""
    raise ConventionError(
        f"{argument}: unknown value {convention!r}; {hint}valid values: {valid} "
        "(lossympc: u = K x and A + L C; python-control: u = -K x and A - L C)"
    )


def _sign(convention: str) -> float:
    return 1.0 if check_convention(convention) == "lossympc" else -1.0


def from_convention(gain: Any, convention: str) -> np.ndarray | None:
    """A gain ``K`` (m, n) or ``L`` (n, p) written in ``convention``, returned in lossympc's.

    Parameters
    ----------
    gain : array_like or None
        The gain as the caller wrote it; ``None`` passes through.
    convention : {"lossympc", "python-control"}
        ``"python-control"`` means ``u = -K x`` / error matrix ``A - L C`` (the gain is
        negated); ``"lossympc"`` means ``u = K x`` / ``A + L C`` (returned unchanged).

    Returns
    -------
    numpy.ndarray or None
        A new float array in lossympc's convention (``u = K x``, ``A + L C``).
    """
    if gain is None:
        check_convention(convention)
        return None
    return _sign(convention) * np.array(gain, dtype=float)


def to_convention(gain: Any, convention: str) -> np.ndarray | None:
    """A lossympc gain (``u = K x``, ``A + L C``) written in ``convention``.

    The inverse of :func:`from_convention` (the conversion is its own inverse: a sign).
    ``gain`` is ``K`` (m, n) or ``L`` (n, p) or ``None``; returns a new float array.
    """
    return from_convention(gain, convention)
