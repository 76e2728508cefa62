"""Chapter 3 experiments: which scenario runs the report needs, and running them.

Every flight is a built-in quadrotor scenario with ``--set``-style overrides
(``thesis-ch3-regulation`` for 3.4.1, ``thesis-ch3-tracking`` for 3.4.2-3.4.3), flown by
:func:`lossympc.sim.ch3_experiments.fly`; :func:`plan` lists them as :class:`Experiment`
rows, :func:`run_experiments` flies them and gathers every other number the claims need
(the tube-bound bisection, dlqr's gain beside the thesis', the loop parameters) into an
:class:`Evidence`.  Nothing here draws or judges.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from ...sim import ch3_experiments as lib
from .metrics import flight_metrics

__all__ = ["FULL", "QUICK", "SCHEMES", "THESIS_K", "Ch3Config", "Evidence", "Experiment",
           "Run", "plan", "run_experiments"]  # fmt: skip

SCHEMES = ("nominal", "tube", "lyapunov")
#: The tube gain quoted in section 3.4.1 (nonzero entries: x, y, z axes).
THESIS_K = (-5.0333, -5.1343, 5.0333, 5.1343, -1.4141, -1.4563)
REGULATION = "thesis-ch3-regulation"
TRACKING = "thesis-ch3-tracking"

# The readings of the thesis that change a verdict (issue 9), as scenario overrides.
#: T̄d as a thrust force in N along z_B (W = B_z T̄d / (m K_T)); the tube's Z to ε = 1e-4,
#: at which the design exists at 1.9 (at ε = 1e-3 it stops at ≈ 1.86).
THRUST = ("wind.entry=thrust", "control.tube_eps=1e-4")
#: The staircase reference for the inner loop (the outer loop's samples held).
HOLD = ("inner.reference=hold",)
#: The thesis' small-angle kinematics (3.10), q' = ω: no Euler singularity.
SMALL_ANGLE = ("plant.kinematics=small-angle",)


def lyapunov_gain(g: float) -> tuple[str, ...]:
    """Lyapunov MPC with λ_p = c_p = ``g`` (1/s)."""
    return (f"control.lambda_p={g!r}", f"control.c_p={g!r}")


@dataclass(frozen=True)
class Ch3Config:
    """What :func:`~lossympc.report.ch3.run_ch3` runs.  Durations in seconds of simulated
    time."""

    regulation_bounds: tuple[float, ...] = (0.005, 0.5, 1.9)
    regulation_duration: float = 10.0
    tracking_ratios: tuple[int, ...] = (1, 3, 5, 20)
    tracking_duration: float = 60.0
    schemes: tuple[str, ...] = SCHEMES
    bisect_range: tuple[float, float] = (0.0, 2.5)
    bisect_tol: float = 0.02
    bisect_duration: float | None = None  # None: regulation_duration
    diagnostics: bool = True  # tube at ratio 1 with perfect attitude (cause of its failure)
    diagnostic_duration: float = 20.0
    overrides: tuple[str, ...] = ()  # extra --set overrides for every run (e.g. control.N=10)
    dpi: int = 90
    steady_wind_duration: float | None = None  # s; None: no steady-wind section (issue 14)
    # the thesis' readings (issue 9): claims judged under our default and under them
    readings: bool = True
    thrust_bounds: tuple[float, ...] = (0.005, 0.5, 1.9)  # regulation under THRUST, per scheme
    lyapunov_gain: float = 2.0  # λ_p = c_p of the ratio-20 reading
    lyapunov_seeds: tuple[int, ...] = (0, 1, 2)  # wind seeds of the λ_p = c_p runs
    lyapunov_ratios: tuple[int, ...] | None = None  # of the λ_p = c_p runs; None: all
    hold_ratios: tuple[int, ...] = (3, 5)  # tracking under HOLD, every scheme
    design_limit_tol: float = 1e-3  # bracket of the design-only bisections


FULL = Ch3Config(steady_wind_duration=10.0)
QUICK = Ch3Config(regulation_duration=5.0, tracking_duration=15.0, bisect_tol=0.16,
                  diagnostic_duration=5.0, steady_wind_duration=5.0,
                  lyapunov_ratios=(5, 20))  # fmt: skip


@dataclass(frozen=True)
class Experiment:
    """One flight: ``case`` (``"regulation"``, ``"tracking"``, ``"diagnostic"`` or a
    ``"reading:..."`` tag), the scheme, wind bound ``T_d bar``, sampling ratio, duration (s),
    any further overrides (``extra``) and the built-in scenario flown."""

    case: str
    scheme: str
    bound: float
    ratio: int
    duration: float
    extra: tuple[str, ...] = ()
    scenario: str = TRACKING  # the built-in flown

    def overrides(self, common: tuple[str, ...] = ()) -> list[str]:
        """The ``--set`` overrides of this flight (``common`` after the basic ones)."""
        return [f"control.scheme={self.scheme}", f"wind.bound={self.bound!r}",
                f"simulation.ratio={self.ratio}", f"simulation.duration={self.duration!r}",
                *common, *self.extra]  # fmt: skip


@dataclass
class Run:
    """An :class:`Experiment` and its :class:`~lossympc.sim.ch3_experiments.Flight`, with
    :func:`~lossympc.report.ch3.metrics.flight_metrics` when it flew."""

    exp: Experiment
    flight: lib.Flight
    metrics: dict[str, float] = field(default_factory=dict)

    case = property(lambda self: self.exp.case)
    scheme = property(lambda self: self.exp.scheme)
    bound = property(lambda self: self.exp.bound)
    ratio = property(lambda self: self.exp.ratio)
    duration = property(lambda self: self.exp.duration)
    ds = property(lambda self: self.flight.ds)
    error = property(lambda self: self.flight.error)
    wall = property(lambda self: self.flight.wall)
    ok = property(lambda self: self.flight.ok)
    failed = property(lambda self: self.flight.failed)

    def get(self, key: str) -> float:
        """A metric, else a number of the flight's summary (NaN when neither has it)."""
        if key in self.metrics:
            return float(self.metrics[key])
        return self.flight.get(key)


@dataclass
class Evidence:
    """Everything the claims and pages read: the runs, the flight bisection of the tube's
    wind bound, the gains and the loop parameters."""

    cfg: Ch3Config
    runs: list[Run]
    bisection: dict[str, Any]
    gains: dict[str, Any]
    params: dict[str, Any]
    timings: dict[str, float] = field(default_factory=dict)
    #: the flight bisection under :data:`THRUST` (empty without readings)
    bisection_thrust: dict[str, Any] = field(default_factory=dict)
    #: design-only limits of T̄d per (reading, ε)
    #: (:func:`~lossympc.sim.ch3_experiments.design_wind_limits`)
    design_limits: list[dict[str, Any]] = field(default_factory=list)

    def find(
        self, case: str, scheme: str, *, bound: float | None = None,
        ratio: int | None = None, extra: tuple[str, ...] | None = None,
    ) -> Run | None:  # fmt: skip
        """The first run of ``case`` and ``scheme`` (and ``bound``, ``ratio``, ``extra`` when
        given), or None."""
        for r in self.runs:
            if r.case == case and r.scheme == scheme and (bound is None or r.bound == bound) \
                    and (ratio is None or r.ratio == ratio) \
                    and (extra is None or r.exp.extra == extra):  # fmt: skip
                return r
        return None

    def of(self, case: str) -> list[Run]:
        return [r for r in self.runs if r.case == case]


def plan(cfg: Ch3Config) -> list[Experiment]:
    """The flights of the report: regulation per bound and scheme, tracking per ratio and
    scheme, and the tube's perfect-attitude diagnostic at ratio 1."""
    exps = [Experiment("regulation", s, b, 1, cfg.regulation_duration, (), REGULATION)
            for b in cfg.regulation_bounds for s in cfg.schemes]  # fmt: skip
    exps += [Experiment("tracking", s, 0.5, r, cfg.tracking_duration)
             for r in cfg.tracking_ratios for s in cfg.schemes]  # fmt: skip
    if cfg.diagnostics and "tube" in cfg.schemes and 1 in cfg.tracking_ratios:
        exps.append(Experiment("diagnostic", "tube", 0.5, 1, cfg.diagnostic_duration,
                               ("simulation.attitude=perfect",)))  # fmt: skip
    return exps + (reading_plan(cfg) if cfg.readings else [])


def reading_plan(cfg: Ch3Config) -> list[Experiment]:
    """The flights of the thesis' readings: regulation under :data:`THRUST` per bound and
    scheme; Lyapunov MPC per ratio and seed with λ_p = c_p = ``cfg.lyapunov_gain`` and, at
    ratio 20, with the default gains per seed; every scheme under :data:`HOLD` at
    ``cfg.hold_ratios``; the tube at ratio 1 under :data:`SMALL_ANGLE`; the tube at ratio 3
    under :data:`THRUST`."""
    T = cfg.tracking_duration
    exps = [Experiment("regulation:thrust", s, b, 1, cfg.regulation_duration, THRUST,
                       REGULATION) for b in cfg.thrust_bounds for s in cfg.schemes]  # fmt: skip
    if "lyapunov" in cfg.schemes:
        for seed in cfg.lyapunov_seeds:
            w = (f"wind.seed={seed}",)
            exps += [Experiment("tracking:lyapunov-gain", "lyapunov", 0.5, r, T,
                                lyapunov_gain(cfg.lyapunov_gain) + w)
                     for r in cfg.tracking_ratios
                     if cfg.lyapunov_ratios is None or r in cfg.lyapunov_ratios]  # fmt: skip
            if 20 in cfg.tracking_ratios:
                exps.append(Experiment("tracking:seeds", "lyapunov", 0.5, 20, T, w))
    exps += [Experiment("tracking:hold", s, 0.5, r, T, HOLD)
             for r in cfg.hold_ratios for s in cfg.schemes]  # fmt: skip
    if "tube" in cfg.schemes:
        if 1 in cfg.tracking_ratios:
            exps.append(Experiment("tracking:small-angle", "tube", 0.5, 1, T, SMALL_ANGLE))
        if 3 in cfg.tracking_ratios:
            exps.append(Experiment("tracking:thrust", "tube", 0.5, 3, T, THRUST))
    return exps


def fly(exp: Experiment, cfg: Ch3Config) -> Run:
    """Fly one experiment (with ``cfg.overrides``) and compute its metrics."""
    flight = lib.fly(exp.scenario, exp.overrides(cfg.overrides))
    return Run(exp, flight, flight_metrics(flight.ds) if flight.ok else {})


def run_experiments(cfg: Ch3Config, log: Callable[[str], None]) -> Evidence:
    """Fly :func:`plan`, bisect the tube's wind bound, and gather gains and parameters."""
    timings: dict[str, float] = {}
    exps = plan(cfg)
    t0 = time.perf_counter()
    runs = [fly(e, cfg) for e in exps if e.case == "regulation"]
    timings["regulation"] = time.perf_counter() - t0
    log(f"regulation: {len(runs)} flights done")
    t0 = time.perf_counter()
    if "tube" in cfg.schemes:
        bis = lib.bisect_tube_wind_bound(*cfg.bisect_range, tol=cfg.bisect_tol,
                                         duration=cfg.bisect_duration or cfg.regulation_duration,
                                         overrides=cfg.overrides)  # fmt: skip
    else:
        bis = {"largest_feasible": math.nan, "smallest_infeasible": math.nan,
               "evaluations": [], "duration": 0.0, "tol": cfg.bisect_tol}  # fmt: skip
    timings["bisection"] = time.perf_counter() - t0
    log("bisection of the largest feasible wind bound done")
    t0 = time.perf_counter()
    runs += [fly(e, cfg) for e in exps if e.case in ("tracking", "diagnostic")]
    timings["tracking"] = time.perf_counter() - t0
    log("tracking flights done")
    ev = Evidence(cfg, runs, bis, lib.tube_gain_analysis(THESIS_K),
                  lib.loop_parameters(TRACKING, cfg.overrides), timings)  # fmt: skip
    if cfg.readings:
        t0 = time.perf_counter()
        ev.runs += [fly(e, cfg) for e in exps if ":" in e.case]
        if "tube" in cfg.schemes:
            ev.bisection_thrust = lib.bisect_tube_wind_bound(
                *cfg.bisect_range, tol=cfg.bisect_tol,
                duration=cfg.bisect_duration or cfg.regulation_duration,
                overrides=(*cfg.overrides, *THRUST))  # fmt: skip
            ev.design_limits = lib.design_wind_limits(
                (("inputs", None), ("thrust", None), ("thrust", 1e-4)),
                tol=cfg.design_limit_tol, overrides=cfg.overrides)  # fmt: skip
        timings["readings"] = time.perf_counter() - t0
        log(f"the thesis' readings: {sum(':' in e.case for e in exps)} flights and the "
            "wind-bound limits done")  # fmt: skip
    return ev
