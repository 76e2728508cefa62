"""Actuator-side buffer for the C-A link, the compensation law (2.25).

The controller sends, at each step ``k`` it solves the OCP (2.33), a
:class:`ControlPacket` with the input to apply now and the nominal plan. The
actuator applies

- on reception: the packet's ``u0 = ubar_{k|k} + K (xhat_k - xbar_{k|k})`` (2.23);
- ``p`` steps after the last reception, ``1 <= p < N``: ``ubar_{k+p|k}`` (2.25);
- ``p >= N``: ``K Phi_K^(p-N) xbar_{k+N|k}``, the tail of the candidate input of
  Theorem 4's proof, with ``Phi_K = A + B K``.

The thesis assumes ``N >= T+`` so the terminal tail is only reached when Assumption 2
is violated. ``on_loss="zero"`` is the Group B baseline of Sec. 2.5 (Mayne et al.
2006): zero input whenever the C-A packet is lost. Before the first packet the
buffer applies zeros (source ``"none"``). The C-A link is acknowledged (DESIGN.md):
the controller learns ``(u, source)`` of every step, e.g. from :meth:`ActuatorBuffer.step`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

from lossympc.errors import LossyMPCError

__all__ = ["ActuatorBuffer", "ActuatorBufferError", "ControlPacket", "Source"]


class ActuatorBufferError(LossyMPCError, ValueError):
    """Inconsistent buffer parameters or packet shapes."""


class Source(StrEnum):
    """Where the applied input came from (compares equal to its string value)."""

    NEW = "new"  # the received packet's u0
    BUFFER = "buffer"  # ubar[p] of the last received packet, 1 <= p < N
    TERMINAL = "terminal"  # K Phi_K^(p-N) xbar_N, p >= N
    ZERO = "zero"  # on_loss="zero": zero input on a lost packet
    NONE = "none"  # no packet received yet: zero input


def _matrix(value: Any, name: str) -> np.ndarray:
    a = np.array(value, dtype=float)
    if a.ndim != 2:
        raise ActuatorBufferError(f"{name} must be a 2-D array; got shape {a.shape}")
    if not np.isfinite(a).all():
        raise ActuatorBufferError(f"{name} has non-finite entries; give finite values")
    a.setflags(write=False)
    return a


def _check_views(data: Any, ubar: np.ndarray, u0: np.ndarray, xbar_N: np.ndarray) -> None:
    ok = isinstance(data, np.ndarray) and data.dtype == np.float64 and data.ndim == 1
    ok = ok and data.flags.c_contiguous and data.size == ubar.size + u0.size + xbar_N.size
    if ok:
        base, step = data.ctypes.data, data.itemsize
        for arr, off in ((ubar, 0), (u0, ubar.size), (xbar_N, ubar.size + u0.size)):
            ok = ok and arr.flags.c_contiguous and arr.ctypes.data == base + off * step
    if not ok:
        raise ActuatorBufferError(
            "data must be a 1-D float64 C-contiguous array of which ubar, u0 and xbar_N are "
            "consecutive views ([ubar.ravel() | u0 | xbar_N]); build the packet with "
            "data=None otherwise"
        )


@dataclass(frozen=True, eq=False)
class ControlPacket:
    """What the controller sends at step ``k`` (2.25).

    ``u0`` (m,): input to apply at ``k``; ``ubar`` (N, m): ``ubar[i] = ubar_{k+i|k}``;
    ``xbar_N`` (n,): terminal nominal state ``xbar_{k+N|k}``.

    ``data`` (optional, ``(N m + m + n,)``): one C-contiguous array of which ``ubar``,
    ``u0`` and ``xbar_N`` are consecutive views, in that order (``[ubar.ravel() | u0 |
    xbar_N]``); the actuator buffer then stores a packet with one copy. A packet with
    ``data`` is checked for that layout once, when it is made.
    """

    u0: np.ndarray
    ubar: np.ndarray
    xbar_N: np.ndarray
    data: np.ndarray | None = None

    def __post_init__(self) -> None:
        u0 = np.asarray(self.u0, dtype=float)
        ubar = np.asarray(self.ubar, dtype=float)
        xbar_N = np.asarray(self.xbar_N, dtype=float)
        if self.data is not None:
            _check_views(self.data, ubar, u0, xbar_N)
        if u0.ndim != 1:
            raise ActuatorBufferError(f"u0 must be 1-D (m,); got shape {u0.shape}")
        if ubar.ndim != 2 or ubar.shape[1] != u0.shape[0] or ubar.shape[0] < 1:
            raise ActuatorBufferError(
                f"ubar must have shape (N, m) = (N, {u0.shape[0]}) with N >= 1 to match u0; "
                f"got {ubar.shape} (for m = 1 use ubar.reshape(-1, 1))"
            )
        if xbar_N.ndim != 1:
            raise ActuatorBufferError(f"xbar_N must be 1-D (n,); got shape {xbar_N.shape}")
        object.__setattr__(self, "u0", u0)
        object.__setattr__(self, "ubar", ubar)
        object.__setattr__(self, "xbar_N", xbar_N)


class ActuatorBuffer:
    """Stateful actuator: stores the last received :class:`ControlPacket` and applies (2.25).

    ``K`` (m, n) is the terminal/feedback gain, ``Phi_K`` (n, n) = ``A + B K``,
    ``horizon`` the plan length ``N``. ``on_loss`` is ``"plan"`` (2.25 with the
    terminal tail) or ``"zero"``. :meth:`step` copies packet data into preallocated
    storage, so the caller may reuse its arrays; the loss path allocates nothing
    when ``out`` is given.
    """

    def __init__(
        self, K: np.ndarray, Phi_K: np.ndarray, horizon: int, on_loss: str = "plan"
    ) -> None:
        self.K = _matrix(K, "K")
        self.Phi_K = _matrix(Phi_K, "Phi_K")
        m, n = self.K.shape
        if self.Phi_K.shape != (n, n):
            raise ActuatorBufferError(
                f"Phi_K must have shape (n, n) = ({n}, {n}) to match K {self.K.shape}; "
                f"got {self.Phi_K.shape}"
            )
        if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
            raise ActuatorBufferError(f"horizon must be an integer N >= 1; got {horizon!r}")
        if on_loss not in ("plan", "zero"):
            raise ActuatorBufferError(f"on_loss must be 'plan' or 'zero'; got {on_loss!r}")
        self.horizon = int(horizon)
        self.on_loss = on_loss
        self.m, self.n = m, n
        N = self.horizon
        # the last received packet, one array laid out as ControlPacket.data
        self._store = np.zeros(N * m + m + n)
        self._plan = self._store[: N * m].reshape(N, m)
        self._u0 = self._store[N * m : N * m + m]
        self._xbar_N = self._store[N * m + m :]
        self._rows = [self._plan[i] for i in range(N)]  # views, to index without a new one
        self._x = np.zeros(n)  # Phi_K^(p-N) xbar_N while p >= N
        self._x_next = np.zeros(n)
        self._u = np.zeros(m)  # terminal-law input
        self._zeros = np.zeros(m)
        self._zeros.setflags(write=False)
        self._plan_shape, self._n_shape, self._m_shape = (N, m), (n,), (m,)
        self._zero_on_loss = on_loss == "zero"
        self._known: ControlPacket | None = None  # packets whose layout step() checked
        self._known2: ControlPacket | None = None
        self.reset()

    @classmethod
    def from_system(
        cls, A: np.ndarray, B: np.ndarray, K: np.ndarray, horizon: int, on_loss: str = "plan"
    ) -> ActuatorBuffer:
        """Buffer with ``Phi_K = A + B K``."""
        A, B, K = (np.asarray(M, dtype=float) for M in (A, B, K))
        if A.ndim != 2 or B.ndim != 2 or K.ndim != 2 or B.shape != (A.shape[0], K.shape[0]):
            raise ActuatorBufferError(
                f"A (n, n), B (n, m), K (m, n) do not fit: got {A.shape}, {B.shape}, {K.shape}"
            )
        return cls(K, A + B @ K, horizon, on_loss)

    def reset(self) -> None:
        """Forget every packet: back to the state before the first step."""
        self._p: int | None = None
        self._source = Source.NONE
        self._cur = self._zeros  # the latest applied input (a view into this buffer)

    @property
    def steps_since_packet(self) -> int | None:
        """``p``: steps since the last received packet (0 on reception), None before any."""
        return self._p

    @property
    def plan_index(self) -> int | None:
        """Index ``i`` of the stored plan that gave the latest input (``u0`` is 0).

        None when it came from the terminal law, zeros or no packet.
        """
        if self._source in (Source.NEW, Source.BUFFER):
            return self._p
        return None

    @property
    def last_source(self) -> Source:
        """Source of the latest applied input."""
        return self._source

    @property
    def last_input(self) -> np.ndarray:
        """Copy of the latest applied input (zeros before the first step)."""
        return self._cur.copy()

    def step(
        self, packet: ControlPacket | None, out: np.ndarray | None = None
    ) -> tuple[np.ndarray, Source]:
        """Advance one step: ``packet`` received, or None when lost; return ``(u, source)``.

        ``u`` is a new array, or ``out`` (shape (m,), float) filled in place.
        """
        if packet is not None:
            data = packet.data
            if packet is self._known or packet is self._known2:  # checked on an earlier step
                self._store[...] = data
            elif (
                data is not None
                and data.size == self._store.size
                and packet.ubar.shape == self._plan_shape
            ):
                self._store[...] = data  # layout checked when the packet was made
                # packets are frozen: the same object has the same layout next time (a
                # controller sends its two alternating packet objects)
                self._known2, self._known = self._known, packet
            else:
                if packet.ubar.shape != self._plan_shape or packet.xbar_N.shape != self._n_shape:
                    raise ActuatorBufferError(
                        f"packet must carry ubar {self._plan.shape} and xbar_N ({self.n},) for "
                        f"horizon {self.horizon} and K {self.K.shape}; got ubar "
                        f"{packet.ubar.shape}, xbar_N {packet.xbar_N.shape}"
                    )
                self._plan[...] = packet.ubar
                self._xbar_N[...] = packet.xbar_N
                self._u0[...] = packet.u0
            self._p = 0
            self._source = src = Source.NEW
            cur = self._u0
        elif self._p is None:
            self._source = src = Source.NONE
            cur = self._zeros
        else:
            p = self._p = self._p + 1
            if self._zero_on_loss:
                self._source = src = Source.ZERO
                cur = self._zeros
            elif p < self.horizon:
                self._source = src = Source.BUFFER
                cur = self._rows[p]
            else:
                if p == self.horizon:
                    self._x[...] = self._xbar_N
                else:
                    self.Phi_K.dot(self._x, out=self._x_next)
                    self._x, self._x_next = self._x_next, self._x
                cur = self._u
                self.K.dot(self._x, out=cur)
                self._source = src = Source.TERMINAL
        self._cur = cur
        if out is None:
            return cur.copy(), src
        if out.shape != self._m_shape:
            raise ActuatorBufferError(f"out must have shape ({self.m},); got {out.shape}")
        out[...] = cur
        return out, src
