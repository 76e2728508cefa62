"""Outer-loop design of a quadrotor scenario on the nonlinear plant (thesis chapter 3).

* :func:`outer_of`: the outer controller a run of the scenario flies (scheme, period, horizon,
  tube bound and ``wind.entry``, angle limits, Lyapunov ``lambda_p``/``c_p``, offset-free
  options), used by :func:`lossympc.sim.quadrotor_scenario.run_quadrotor_scenario`.
* :func:`tube_design`: that controller's offline design (``lossympc sets``): ``Z`` (certified
  ε-mRPI set), ``K``, the tightened ``X̄ = X ⊖ Z``, ``Ū = U ⊖ K Z`` and Assumption 3's margins
  per row (:class:`Margin`); a failed Assumption 3 raises a
  :class:`~lossympc.control.design.DesignError` naming the row (``u_T (thrust)``, ...).
* :func:`max_wind_bound`: the largest wind bound ``T_d bar`` for which the tube design exists
  (Assumption 3 holds), by bisection, under either reading of ``wind.entry``.

Rows: the linear input ``u = [theta^r, phi^r, u_T]`` (rad, rad, thrust command with
``T = m (g + K_T u_T)``) and state ``[x, vx, y, vy, z, vz]`` (m, m/s) of (3.21).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from lossympc.control.design import DesignError, ocp_feasible
from lossympc.control.quadrotor_outer import (
    ESTIMATOR_TIME_CONSTANT,
    CircleReference,
    HoverReference,
    LinearOuter,
    OuterController,
    Reference,
    make_outer,
    tube_disturbance_set,
)
from lossympc.errors import LossyMPCError
from lossympc.models.lti import dlqr
from lossympc.models.quadrotor import QuadrotorLimits, QuadrotorParams, linear_discrete
from lossympc.models.wind import WIND_ENTRIES, steady_force_input
from lossympc.sets.invariant import mrpi
from lossympc.sets.polytope import Polytope
from lossympc.sets.support import LinearSum, support

__all__ = [
    "INPUT_ROWS",
    "STATE_ROWS",
    "Margin",
    "TubeDesign",
    "WindBoundSearch",
    "quadrotor_limits_of",
    "max_wind_bound",
    "offset_free_options",
    "outer_of",
    "reference_of",
    "tube_bound_of",
    "tube_design",
]

#: Names of the input rows ``[theta^r, phi^r, u_T]`` of (3.21).
INPUT_ROWS = ("theta^r (pitch)", "phi^r (roll)", "u_T (thrust)")
#: Names of the state rows ``[x, vx, y, vy, z, vz]`` of (3.21).
STATE_ROWS = ("x", "vx", "y", "vy", "z", "vz")
_Q, _R = 10.0, 0.001  # LinearOuter's default weights (thesis 3.4.1)


def reference_of(scenario: Any) -> Reference:
    """The scenario's reference: the origin (regulation) or (3.41) (tracking)."""
    return CircleReference() if scenario.setup == "tracking" else HoverReference()


def quadrotor_limits_of(scenario: Any) -> QuadrotorLimits:
    """Table 3.2's limits with the scenario's ``control.angle_limits`` (rad)."""
    return QuadrotorLimits(angle_ref=tuple(getattr(scenario, "angle_limits", (2.0, 2.0, 2.0))))


def tube_bound_of(scenario: Any) -> float:
    """The tube's wind bound: ``control.tube_bound``, else ``wind.bound`` plus the largest
    input-channel component of a steady ``wind.mean`` (:func:`steady_force_input`)."""
    if scenario.tube_bound is not None:
        return float(scenario.tube_bound)
    steady = float(np.abs(steady_force_input(scenario.wind_mean)).max())
    return float(scenario.wind_bound) + steady


def offset_free_options(scenario: Any, default_bound: float | None) -> dict[str, Any]:
    """Keyword arguments of the offset-free outer loop (empty without ``offset_free``);
    ``default_bound`` is the estimate clip when ``control.disturbance_bound`` is absent."""
    from lossympc.scenarios.quadrotor import sensor_max_loss

    sc = scenario
    if not sc.offset_free:
        return {}
    bound = default_bound if sc.disturbance_bound is None else sc.disturbance_bound
    return {
        "offset_free": True,
        "estimator_time_constant": (
            sc.estimator_time_constant
            if sc.estimator_time_constant is not None
            else (None if sc.plant == "rotorpy" else ESTIMATOR_TIME_CONSTANT)
        ),
        "disturbance_bound": bound,
        "sensor_max_loss": sensor_max_loss(sc) if sc.scheme == "tube" else 0,
    }


def outer_of(scenario: Any) -> OuterController:
    """The outer controller that :func:`~lossympc.sim.quadrotor_scenario.run_quadrotor_scenario`
    flies for a ``plant.model = "nonlinear"`` scenario, built for the period
    ``ratio * 0.02`` s.  Raises :class:`~lossympc.control.design.DesignError` when its offline
    design has no solution."""
    sc = scenario
    if sc.plant != "nonlinear":
        raise LossyMPCError(
            f"{sc.name}: plant.model = {sc.plant!r} builds its outer loop for its own vehicle; "
            "outer_of needs plant.model = 'nonlinear'"
        )
    ref = reference_of(sc)
    tube_bound = tube_bound_of(sc)
    if sc.scheme == "lyapunov":
        extra: dict[str, Any] = {"lam_p": sc.lambda_p, "c_p": sc.c_p}
    else:
        extra = {"wind_entry": sc.wind_entry, "tube_eps": sc.tube_eps}
    return make_outer(
        sc.scheme, sc.outer_dt, N=sc.N, wind_bound=tube_bound,
        reference_bound=ref.bound() if sc.setup == "tracking" else None,
        limits=quadrotor_limits_of(sc), **offset_free_options(sc, tube_bound), **extra,
    )  # fmt: skip


# ----------------------------------------------------------------------------- margins
@dataclass(frozen=True)
class Margin:
    """Assumption 3 on one row: ``used`` = the support of ``Z`` (state rows) or ``K Z`` (input
    rows) along ``±e_row`` (the larger side), ``bound`` the constraint's half-width, in the
    row's units; ``margin = bound - used`` (negative: the row fails), ``fraction = used /
    bound``."""

    kind: str  # "input" or "state"
    row: str
    used: float
    bound: float

    @property
    def margin(self) -> float:
        return self.bound - self.used

    @property
    def fraction(self) -> float:
        return self.used / self.bound

    def to_dict(self) -> dict[str, Any]:
        return {"kind": self.kind, "row": self.row, "used": self.used, "bound": self.bound,
                "margin": self.margin, "fraction": self.fraction}  # fmt: skip


def _margins(K: np.ndarray, Z: Any, xhi: np.ndarray, uhi: np.ndarray) -> list[Margin]:
    """Per-row margins of ``Z ⊂ X``, ``K Z ⊂ U`` for symmetric boxes ``|x| <= xhi``,
    ``|u| <= uhi``."""
    eye6, eye3 = np.eye(6), np.eye(3)
    hz = support(Z, np.vstack([eye6, -eye6]))
    hkz = support(LinearSum([(K, Z)]), np.vstack([eye3, -eye3]))
    out = [Margin("input", INPUT_ROWS[j], float(max(hkz[j], hkz[j + 3])), float(uhi[j]))
           for j in range(3)]  # fmt: skip
    out += [Margin("state", STATE_ROWS[i], float(max(hz[i], hz[i + 6])), float(xhi[i]))
            for i in range(6)]  # fmt: skip
    return out


def _boxes(scenario: Any, params: QuadrotorParams) -> tuple[np.ndarray, np.ndarray]:
    """State and input half-widths of X and U as :class:`LinearOuter` builds them."""
    limits = quadrotor_limits_of(scenario)
    xhi = limits.linear_state_box()[1]
    if scenario.setup == "tracking":
        xhi = xhi - reference_of(scenario).bound()
    return xhi, limits.linear_input_box(params)[1]


def _tube_margins(scenario: Any, params: QuadrotorParams) -> list[Margin]:
    """Assumption 3's margins of the plain (not offset-free) tube design, computed as
    :func:`~lossympc.control.design.design_tube` does (same ``W``, ``K``, ``X``, ``U``, ε-mRPI
    ``Z``) without building the controller: for a failed design, and for the bisection."""
    A, B = linear_discrete(scenario.outer_dt, params)
    W = tube_disturbance_set(B, tube_bound_of(scenario), scenario.wind_entry, params)
    K = dlqr(A, B, _Q * np.eye(6), _R * np.eye(3))[0]
    xhi, uhi = _boxes(scenario, params)
    X, U = Polytope.from_box(-xhi, xhi), Polytope.from_box(-uhi, uhi)
    Z = mrpi(A + B @ K, W, scenario.tube_eps, extra_directions=np.vstack([X.A, U.A @ K])).set
    return _margins(K, Z, xhi, uhi)


def _wind_text(scenario: Any, bound: float, params: QuadrotorParams) -> str:
    if scenario.wind_entry == "thrust":
        w = bound / (params.mass * params.K_T)
        return (f'wind.entry = "thrust": W = B_z [-{w:.4g}, {w:.4g}] (T̄d = {bound:g} N along '
                f"z_B, / (m K_T))")  # fmt: skip
    return f'wind.entry = "inputs": W = B [-{bound:g}, {bound:g}]^3 (T̄d in every input channel)'


@dataclass(frozen=True, eq=False)
class TubeDesign:
    """The outer loop's offline design for a quadrotor scenario (:func:`tube_design`).

    ``outer`` is the built :class:`~lossympc.control.quadrotor_outer.LinearOuter` (its
    ``design`` holds ``Z``, ``X_f``, ``X̄``, ``Ū``, ``K``, ``P`` with LP certificates);
    ``margins`` Assumption 3 per row (tube only, else empty); ``x0_feasible`` whether the
    tube OCP is feasible at the scenario's initial error; ``wind_bound`` the tube's bound.
    """

    scenario: str
    scheme: str
    period: float
    wind_entry: str
    wind_bound: float
    outer: LinearOuter
    margins: list[Margin] = field(default_factory=list)
    x0_feasible: bool | None = None
    wind_text: str = ""

    @property
    def design(self) -> Any:
        return self.outer.design

    def summary(self) -> str:
        """Human-readable lines: the wind reading, the design's summary, the margins."""
        lines = [f"{self.scenario}: {self.scheme} MPC, outer period {self.period:g} s"]
        if self.scheme == "tube":
            lines.append(self.wind_text)
        lines.append(self.design.summary())
        if self.margins:
            lines.append("Assumption 3 (Z ⊂ X, K Z ⊂ U), support per row vs its bound:")
            for m in self.margins:
                if m.kind == "input" or m.fraction >= 0.01:
                    what, left = ("K Z", "Ū") if m.kind == "input" else ("Z", "X̄")
                    lines.append(f"  {m.row:16s} {what} uses {m.used:.4g} of {m.bound:.4g} "
                                 f"({100 * m.fraction:.2f} %); margin (half-width of {left}) "
                                 f"{m.margin:.4g}")  # fmt: skip
            worst = max((m for m in self.margins if m.kind == "state"), key=lambda m: m.fraction)
            lines.append(f"  state rows: largest use {100 * worst.fraction:.2f} % ({worst.row})")
        if self.x0_feasible is not None:
            lines.append(f"initial error feasible for the OCP: {self.x0_feasible}")
        return "\n".join(lines)

    def to_json_dict(self) -> dict[str, Any]:
        """The sets-JSON contract (:meth:`~lossympc.control.design.Design.to_json_dict`) plus
        ``scenario``, ``period``, ``wind_entry``, ``wind_bound``, ``W`` (zonotope centre and
        generators), ``margins`` and ``x0_feasible``."""
        out = self.design.to_json_dict()
        out.update({"scenario": self.scenario, "period": self.period,
                    "wind_entry": self.wind_entry, "wind_bound": self.wind_bound,
                    "margins": [m.to_dict() for m in self.margins],
                    "x0_feasible": self.x0_feasible})  # fmt: skip
        if self.outer.W is not None:
            out["W"] = {"center": self.outer.W.c.tolist(),
                        "generators": self.outer.W.G.tolist()}  # fmt: skip
        return out

    def plot(self, path: str) -> None:
        """Plot the design's sets (:func:`lossympc.report.design_plot.plot_design`) in the
        plane ``(z, vz)`` under the thrust reading (where ``Z`` lives), else ``(x, vx)``."""
        from lossympc.report.design_plot import plot_design

        plot_design(self.design, path, coords=(4, 5) if self.wind_entry == "thrust" else (0, 1))


def tube_design(scenario: Any) -> TubeDesign:
    """Offline design of a quadrotor scenario's linear outer loop (``nominal`` or ``tube``).

    Parameters
    ----------
    scenario : QuadrotorScenario
        A ``plant.model = "nonlinear"`` scenario (``wind.entry``, ``control.tube_eps``,
        ``control.angle_limits`` and the setup's reference shift are honoured).

    Returns
    -------
    TubeDesign
        The built controller, its design and Assumption 3's margins.

    Raises
    ------
    DesignError
        When Assumption 3 fails: one line naming the scenario, the reading, the bound and the
        failing row (e.g. ``u_T (thrust)``) with what it needs.
    LossyMPCError
        For Lyapunov MPC (no offline sets) or the RotorPy plant.
    """
    sc = scenario
    if sc.scheme not in ("nominal", "tube"):
        raise LossyMPCError(
            f"sets: {sc.name} uses scheme {sc.scheme!r}, which has no offline sets (Lyapunov "
            "MPC solves (3.34) online); use --set control.scheme=tube or nominal"
        )
    params = QuadrotorParams()
    bound = tube_bound_of(sc)
    text = _wind_text(sc, bound, params)
    try:
        outer = outer_of(sc)
    except DesignError as exc:
        if sc.scheme != "tube" or sc.offset_free:
            raise DesignError(f"{sc.name} ({text}): {exc}") from None
        bad = max(_tube_margins(sc, params), key=lambda m: m.fraction)
        what = "K Z does not fit in U" if bad.kind == "input" else "Z does not fit in X"
        raise DesignError(
            f"Assumption 3 fails for {sc.name} ({text}, mRPI ε = {sc.tube_eps:g}): {what} on "
            f"the {bad.row} row: it needs {bad.used:.4g} > {bad.bound:.4g} "
            f"({100 * bad.fraction:.1f} %); lower wind.bound (max_wind_bound gives the limit) "
            "or change wind.entry / control.tube_eps"
        ) from None
    assert isinstance(outer, LinearOuter)
    margins: list[Margin] = []
    x0_ok = None
    d = outer.design
    if sc.scheme == "tube" and not sc.offset_free:
        xhi, uhi = _boxes(sc, params)
        margins = _margins(outer.K, d.sets["Z"].set, xhi, uhi)
    if not sc.offset_free:
        ref = reference_of(sc)(0.0)
        x0 = np.concatenate([np.asarray(sc.p0) - ref.p, np.asarray(sc.v0) - ref.v])[
            [0, 3, 1, 4, 2, 5]]  # fmt: skip
        x0_ok = bool(ocp_feasible(d.A, d.B, d.N, d.X_bar, d.U_bar, d.X_f, x0, d.tube)[0])
    return TubeDesign(sc.name, sc.scheme, float(sc.outer_dt), sc.wind_entry, bound, outer,
                      margins, x0_ok, text)  # fmt: skip


# ----------------------------------------------------------------------------- bisection
@dataclass(frozen=True)
class WindBoundSearch:
    """Result of :func:`max_wind_bound`: the design exists at ``largest_feasible`` and fails
    at ``smallest_infeasible`` (N, or the input-channel units under ``"inputs"``);
    ``evaluations`` lists ``(bound, feasible, largest row fraction)`` in the order tried."""

    entry: str
    eps: float
    largest_feasible: float
    smallest_infeasible: float
    evaluations: list[tuple[float, bool, float]]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _try(scenario: Any, bound: float) -> tuple[bool, float]:
    """Whether Assumption 3 holds at ``bound`` (the check of ``design_tube``: every row's
    fraction < 1), and the largest fraction."""
    sc = dataclasses.replace(scenario, wind_bound=float(bound), tube_bound=None)
    frac = max(m.fraction for m in _tube_margins(sc, QuadrotorParams()))
    return frac < 1.0, frac


def max_wind_bound(
    scenario: Any,
    entry: str | None = None,
    *,
    eps: float | None = None,
    tol: float = 1e-3,
    hi: float = 10.0,
) -> WindBoundSearch:
    """Largest ``T_d bar`` (``wind.bound``) for which the scenario's tube design exists.

    Parameters
    ----------
    scenario : QuadrotorScenario
        Nonlinear-plant scenario; its scheme is taken as ``"tube"`` and ``control.tube_bound``
        is ignored (the tube covers ``wind.bound`` plus a steady ``wind.mean``).
    entry : {"inputs", "thrust"}, optional
        The reading of ``wind.entry`` (default: the scenario's).
    eps : float, optional
        Relative accuracy of the ε-mRPI set (default: ``control.tube_eps``).
    tol : float
        Width of the final bracket (same units as the bound).  Each evaluation computes ``Z``
        and the margins only (no terminal set, no QP): about 0.3 s at the outer period
        0.02 s.
    hi : float
        Largest bound searched; ``smallest_infeasible`` is ``inf`` if the design exists there.

    Returns
    -------
    WindBoundSearch
        The bracket and the evaluations.  Feasible means Assumption 3 holds (``Z ⊂ X``,
        ``K Z ⊂ U``) for the scenario's outer period.  ``Z`` grows about linearly with the
        bound, so each evaluation at ``b`` with largest row fraction ``f`` proposes ``b / f``
        (stepped ``0.4 tol`` past it, to pin the other end); a proposal outside the bracket
        or too close to an end is replaced by the midpoint (bisection).  The bracket always
        has a feasible lower end (or 0) and an infeasible upper end.
    """
    if entry is not None and entry not in WIND_ENTRIES:
        raise ValueError(f"entry = {entry!r}; pass one of {', '.join(map(repr, WIND_ENTRIES))}")
    if not (math.isfinite(tol) and tol > 0) or not (math.isfinite(hi) and hi > 0):
        raise ValueError(f"tol = {tol!r} and hi = {hi!r} must be positive finite bounds")
    changes: dict[str, Any] = {"scheme": "tube", "offset_free": False}
    if entry is not None:
        changes["wind_entry"] = entry
    if eps is not None:
        changes["tube_eps"] = float(eps)
    sc = dataclasses.replace(scenario, **changes)
    evals: list[tuple[float, bool, float]] = []

    def feasible(b: float) -> tuple[bool, float]:
        ok, frac = _try(sc, b)
        evals.append((float(b), ok, float(frac)))
        return ok, frac

    top = float(hi)
    lo_b, hi_b, hi_known = 0.0, top, False
    b = min(1.0, top)
    for _ in range(100):
        ok, frac = feasible(b)
        if ok:
            lo_b = b
        else:
            hi_b, hi_known = b, True
        if ok and b >= top:
            return WindBoundSearch(sc.wind_entry, float(sc.tube_eps), top, math.inf, evals)
        if hi_known and hi_b - lo_b <= tol:
            break
        nxt = b / frac if frac > 0 else top  # Z grows about linearly with the bound
        # step just past the guess, so that the other end of the bracket gets pinned too
        nxt = nxt + 0.4 * tol if ok else nxt - 0.4 * tol
        if not lo_b < nxt < hi_b or (hi_known and min(nxt - lo_b, hi_b - nxt) < 0.1 * tol):
            nxt = 0.5 * (lo_b + hi_b)
        b = min(nxt, top)
    return WindBoundSearch(sc.wind_entry, float(sc.tube_eps), lo_b, hi_b, evals)
