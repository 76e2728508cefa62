"""The validated scenario: problem data as NumPy arrays and polytopes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from lossympc.network.spec import ChannelSpec
    from lossympc.sets.polytope import Polytope


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario; build it with :func:`lossympc.scenarios.load_scenario`.

    System ``x+ = A x + B u + w``, ``y = C x + v`` with ``w in W``, ``v in V``, constraints
    ``x in X``, ``u in U``. Matrices are read-only 2-D arrays, vectors read-only 1-D arrays.
    ``C``, ``V``, ``E0``, ``K``, ``L``, ``Qo``, ``Ro``, ``e0``, ``seed`` and ``p`` are ``None``
    when the scenario does not give them. ``sensor`` (S-C) and ``actuator`` (C-A) are the
    validated channels, :class:`~lossympc.network.spec.ChannelSpec` objects that also read as
    their tables (``sc.sensor == {"model": "bounded", "tau": 2, "T": 3}``,
    ``sc.sensor.design_bounds``, ``sc.sensor.channel()``); a missing channel is
    ``ChannelSpec.none()`` (perfect). ``raw`` is the validated TOML dict (after
    overrides, without defaults filled in); ``source`` is the built-in name or the file path.
    ``noise`` (``simulation.noise``) is the set the simulation draws ``w`` and ``v`` from:
    ``"box"`` (``W``, ``V`` as written) or ``"ball"`` (the largest 2-norm ball in each).
    ``dt`` is the sampling period in seconds when known (set by the Python builders in
    :mod:`lossympc.scenarios.build`; a TOML scenario has no key for it, so it is ``None``).
    """

    name: str
    description: str
    scheme: str
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray | None
    W: Polytope
    V: Polytope | None
    X: Polytope
    U: Polytope
    E0: Polytope | None
    sensor: ChannelSpec
    actuator: ChannelSpec
    Q: np.ndarray
    R: np.ndarray
    N: int
    K: np.ndarray | None
    L: np.ndarray | None
    Qo: np.ndarray | None
    Ro: np.ndarray | None
    x0: np.ndarray
    steps: int
    e0: np.ndarray | None
    seed: int | None
    disturbance: str
    n: int
    m: int
    p: int | None
    raw: dict[str, Any]
    source: str
    erpi_tau: int | None = None
    gain_search: str | None = None
    dt: float | None = None
    noise: str = "box"

    @property
    def sets(self) -> dict[str, Polytope | None]:
        """The sets by name: ``W``, ``V``, ``X``, ``U``, ``E0`` (absent ones are ``None``)."""
        return {"W": self.W, "V": self.V, "X": self.X, "U": self.U, "E0": self.E0}

    @property
    def network(self) -> dict[str, ChannelSpec]:
        """The channels by name: ``sensor`` (S-C) and ``actuator`` (C-A)."""
        return {"sensor": self.sensor, "actuator": self.actuator}

    @property
    def output_feedback(self) -> bool:
        """Whether the scheme estimates the state from ``y = C x + v``."""
        from lossympc.scenarios.schema import SCHEMES

        return SCHEMES[self.scheme]
