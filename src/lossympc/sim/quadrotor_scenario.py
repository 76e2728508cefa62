"""Run a quadrotor scenario (``kind = "quadrotor"``): one closed-loop episode and its summary.

``plant.model = "nonlinear"`` runs :func:`lossympc.sim.quadrotor.simulate` exactly as
:func:`~lossympc.sim.quadrotor.regulation_setup` / :func:`~lossympc.sim.quadrotor.tracking_setup`
build it (same outer controller, reference, initial state and wind draw), with the scenario's
ratio, duration, initial state and attitude mode.  ``plant.model = "rotorpy"`` runs
:func:`lossympc.sim.rotorpy_plant.simulate_rotorpy`; its wind is a gusty wind *velocity*
(m/s, world frame) whose every component stays within ``wind.bound`` of ``wind.mean``
(:class:`GustWindProfile`), acting through RotorPy's drag model.  On the nonlinear plant
``wind.mean`` is a steady world-frame force (N).  ``control.offset_free`` builds the outer loop
with its disturbance estimator (:mod:`lossympc.control.quadrotor_outer`); ``network.sensor``
drops S-C packets of the outer loop (:func:`sensor_pattern`).
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any

import numpy as np

from lossympc._xarray import xr
from lossympc.control.attitude import SlidingModeAttitude
from lossympc.control.quadrotor_design import offset_free_options as _offset_free_options
from lossympc.control.quadrotor_design import outer_of, reference_of
from lossympc.errors import LossyMPCError
from lossympc.models.wind import WindGust, linear_wind_matrix
from lossympc.network.channels import channel_from_spec
from lossympc.scenarios.quadrotor import QuadrotorScenario
from lossympc.sim.quadrotor import simulate, summarize

__all__ = [
    "GustWindProfile",
    "flight_seed",
    "inner_of",
    "flights_metrics",
    "reference_of",
    "run_quadrotor_flights",
    "run_quadrotor_scenario",
    "sensor_pattern",
    "wind_of",
]

_ROTORPY_MISSING = (
    "plant.model = 'rotorpy' needs RotorPy, which is not installed; install it with "
    "pip install 'lossympc[rotorpy]' or set plant.model = \"nonlinear\""
)


class GustWindProfile:
    """A RotorPy wind profile (``update(t, position) -> (3,)`` m/s) from a :class:`WindGust`
    with three speed components (one per world axis), each bounded by the gust's bound."""

    def __init__(self, gust: WindGust, mean: np.ndarray | None = None) -> None:
        if gust.static.shape != (3,):
            raise ValueError(f"gust has {gust.static.shape[0]} speed components; pass 3 (x, y, z)")
        self.gust = gust
        m = np.zeros(3) if mean is None else np.asarray(mean, dtype=float).reshape(3)
        if not np.all(np.isfinite(m)):
            raise ValueError(f"mean = {mean!r} must be a finite wind velocity 3-vector (m/s)")
        self.mean = m

    @classmethod
    def sample(
        cls, rng: np.random.Generator, bound: float, model: str = "gust",
        mean: np.ndarray | None = None, **dryden: float,
    ) -> GustWindProfile:  # fmt: skip
        """Random gust (3.18), or bounded Dryden turbulence (``model = "dryden"``, keywords
        of :meth:`WindGust.dryden`), per axis, ``|v_j(t) - mean_j| <= bound`` for every ``t``,
        on top of the steady wind ``mean`` (3,) m/s (default none)."""
        mats = {"M1": np.zeros((1, 3)), "M2": np.zeros((3, 3)), "M_lin": np.eye(3)}
        if model == "dryden":
            return cls(WindGust.dryden(rng, 0.0, input_bound=bound, **mats, **dryden), mean)
        return cls(WindGust.sample(rng, 0.0, input_bound=bound, **mats), mean)

    def update(self, t: float, position: np.ndarray) -> np.ndarray:
        return np.asarray(self.gust.speed(float(t)), dtype=float).reshape(3) + self.mean


def _dryden_options(scenario: QuadrotorScenario) -> dict[str, float]:
    return {"length_scale": scenario.wind_length_scale, "airspeed": scenario.wind_airspeed}


def wind_of(scenario: QuadrotorScenario) -> WindGust:
    """The nonlinear plant's wind (3.17)-(3.18): ``WindGust.sample(default_rng(seed), bound)``,
    the draw of :func:`lossympc.sim.quadrotor.regulation_setup` / ``tracking_setup``; with
    ``wind.model = "dryden"`` :meth:`WindGust.dryden` with the scenario's scale and airspeed.
    ``wind.entry`` sets ``M_lin`` (:func:`~lossympc.models.wind.linear_wind_matrix`: what the
    linear plant of ``attitude = "perfect"`` feels); the draw is the same under both
    readings (one speed component, scaled to ``|T_d| <= bound``)."""
    if scenario.wind_bound == 0:
        return WindGust.zero()
    rng = np.random.default_rng(scenario.seed)
    M_lin = linear_wind_matrix(scenario.wind_entry)
    if scenario.wind_model == "dryden":
        return WindGust.dryden(rng, scenario.wind_bound, M_lin=M_lin, **_dryden_options(scenario))
    return WindGust.sample(rng, scenario.wind_bound, M_lin=M_lin)


def _attrs(sc: QuadrotorScenario) -> dict[str, Any]:
    return {
        "scenario": sc.name,
        "setup": sc.setup,
        "plant": sc.plant,
        "vehicle": sc.vehicle or "",
        "wind_bound": float(sc.wind_bound),
        "wind_model": sc.wind_model,
        "seed": int(sc.seed),
        "N": int(sc.N),
        "offset_free": int(sc.offset_free),
        "wind_mean": [float(v) for v in sc.wind_mean],
        "wind_entry": sc.wind_entry,
        "tube_eps": float(sc.tube_eps),
        "lambda_p": float(sc.lambda_p),
        "c_p": float(sc.c_p),
        "angle_limits": [float(v) for v in sc.angle_limits],
        "lambda_q": float(sc.lambda_q),
        "c_q": float(sc.c_q),
        "k_q": float(sc.k_q),
        "smc_boundary": float(sc.smc_boundary),
    }


def sensor_pattern(sc: QuadrotorScenario) -> np.ndarray | None:
    """The S-C reception pattern (one bool per outer update) of ``network.sensor``, drawn from
    ``default_rng([seed, 1])`` (None: no S-C link modelled)."""
    if sc.sensor is None:
        return None
    n_outer = -(-sc.steps // sc.ratio)
    return channel_from_spec(sc.sensor).sample(n_outer, np.random.default_rng([int(sc.seed), 1]))


def inner_of(sc: QuadrotorScenario) -> SlidingModeAttitude:
    """The scenario's sliding-mode attitude loop (``[inner]`` gains; frame ``"euler"`` on the
    exact plant, ``"body"`` under ``plant.kinematics = "small-angle"``, as
    :func:`~lossympc.sim.quadrotor.simulate`'s default)."""
    frame = "euler" if sc.kinematics == "exact" else "body"
    return SlidingModeAttitude(lam=sc.lambda_q, c=sc.c_q, k=sc.k_q, boundary=sc.smc_boundary,
                               frame=frame)  # fmt: skip


def _run_nonlinear(sc: QuadrotorScenario) -> xr.Dataset:
    return simulate(
        outer_of(sc), reference_of(sc), duration=sc.duration, ratio=sc.ratio, p0=sc.p0,
        v0=sc.v0, wind=wind_of(sc), attitude=sc.attitude,  # type: ignore[arg-type]
        attrs=_attrs(sc), wind_force=sc.wind_mean, sensor=sensor_pattern(sc),
        inner=inner_of(sc), reference_mode=sc.reference_mode,  # type: ignore[arg-type]
        kinematics=sc.kinematics,  # type: ignore[arg-type]
    )  # fmt: skip


def _run_rotorpy(sc: QuadrotorScenario) -> xr.Dataset:
    if importlib.util.find_spec("rotorpy") is None:
        raise LossyMPCError(_ROTORPY_MISSING)
    try:
        from lossympc.sim.rotorpy_plant import simulate_rotorpy
    except ImportError as exc:
        raise LossyMPCError(f"{_ROTORPY_MISSING} ({exc})") from None
    wind: Any = None
    if sc.wind_bound > 0:
        wind = GustWindProfile.sample(
            np.random.default_rng(sc.seed), sc.wind_bound, sc.wind_model, mean=sc.wind_mean,
            **_dryden_options(sc),
        )  # fmt: skip
    elif np.any(sc.wind_mean != 0):
        wind = np.array(sc.wind_mean)  # RotorPy's ConstantWind
    extra: dict[str, Any] = _offset_free_options(sc, None)  # None: the vehicle's default
    if sc.tube_bound is not None:
        extra["wind_bound"] = sc.tube_bound
    return simulate_rotorpy(
        sc.scheme, reference_of(sc), duration=sc.duration, ratio=sc.ratio, p0=sc.p0, v0=sc.v0,
        vehicle=sc.vehicle or "hummingbird", wind=wind, N=sc.N, attrs=_attrs(sc),
        sensor=sensor_pattern(sc), **extra,
    )  # fmt: skip


def run_quadrotor_scenario(scenario: QuadrotorScenario) -> tuple[xr.Dataset, dict[str, Any]]:
    """Run ``scenario`` once; return the episode Dataset (see
    :func:`lossympc.sim.quadrotor.simulate`) and a flat summary dict:
    :func:`lossympc.sim.quadrotor.summarize` over the whole run plus the scenario's
    ``scenario``, ``scheme``, ``setup``, ``plant``, ``vehicle``, ``ratio``, ``wind_bound``,
    ``wind_model``,
    ``seed``, ``N``, ``duration`` and ``wall_time`` (s).

    Raises :class:`~lossympc.control.design.DesignError` when the scheme's offline design has
    no solution (e.g. tube MPC whose ``K Z`` does not fit in ``U``), and
    :class:`~lossympc.errors.LossyMPCError` when the RotorPy plant is requested but RotorPy
    is not installed.
    """
    if not isinstance(scenario, QuadrotorScenario):
        raise TypeError(
            f"run_quadrotor_scenario needs a QuadrotorScenario, got {type(scenario).__name__}; "
            'load a scenario with kind = "quadrotor"'
        )
    if scenario.plant == "rotorpy":
        ds = _run_rotorpy(scenario)
    else:
        ds = _run_nonlinear(scenario)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "scheme": scenario.scheme,
        "setup": scenario.setup,
        "plant": scenario.plant,
        "vehicle": scenario.vehicle or "",
        "ratio": int(scenario.ratio),
        "wind_bound": float(scenario.wind_bound),
        "wind_model": scenario.wind_model,
        "seed": int(scenario.seed),
        "N": int(scenario.N),
        "duration": float(scenario.duration),
        "offset_free": bool(scenario.offset_free),
        **summarize(ds),
        "wall_time": float(ds.attrs.get("wall_time", math.nan)),
    }
    return ds, summary


def flight_seed(seed: int, episode: int) -> int:
    """The wind seed of flight ``episode`` of base seed ``seed`` (depends on both only)."""
    return int(np.random.SeedSequence([int(seed), int(episode)]).generate_state(1)[0])


def _one_flight(scenario: QuadrotorScenario, seed: int, episode: int) -> tuple[Any, Any]:
    import dataclasses

    ds, row = run_quadrotor_scenario(dataclasses.replace(scenario, seed=flight_seed(seed, episode)))
    return ds, {"episode": episode, "base_seed": int(seed), **row}


def run_quadrotor_flights(
    scenario: QuadrotorScenario, episodes: int, seed: int, client: Any = None
) -> tuple[xr.Dataset, Any]:
    """``episodes`` flights of ``scenario``, flight i with the wind of :func:`flight_seed`
    ``(seed, i)`` (so flight i is the same whatever ``episodes`` is); on a Dask ``client``
    when given, else here. Returns the flights stacked along ``episode`` and one summary
    row per flight (:func:`run_quadrotor_scenario`'s dict plus ``episode``, ``base_seed``)."""
    import pandas as pd

    if client is None:
        results = [_one_flight(scenario, seed, i) for i in range(episodes)]
    else:
        futures = [client.submit(_one_flight, scenario, seed, i, pure=False)
                   for i in range(episodes)]  # fmt: skip
        results = client.gather(futures)
    ds = xr.concat([r[0] for r in results], dim="episode", combine_attrs="drop_conflicts")
    ds = ds.assign_coords(episode=np.arange(episodes))
    return ds, pd.DataFrame([r[1] for r in results])


def flights_metrics(summary: Any) -> dict[str, Any]:
    """Aggregates of :func:`run_quadrotor_flights`' summary for sweeps: ``episodes``,
    ``infeasible_fraction`` (flights with an infeasible outer solve), ``infeasible_steps``
    (mean fraction of outer updates infeasible, as a share), ``diverged_fraction``,
    ``mean_first_infeasible_time`` (over flights that had one), ``mean_tracking_error``
    (RMS position error, m), ``ref_angle_max_jump`` (largest, rad), solve-time median and
    95th percentile (s, medians over flights)."""
    s = summary
    first = s["first_infeasible_time"].to_numpy(float)
    div = s["diverged_time"].to_numpy(float)
    return {
        "episodes": len(s),
        "infeasible_fraction": float(np.isfinite(first).mean()),
        "infeasible_share_of_updates": float(s["infeasible_fraction"].mean()),
        "diverged_fraction": float(np.isfinite(div).mean()),
        "mean_first_infeasible_time": float(np.nanmean(first)) if np.isfinite(first).any()
        else math.nan,
        "mean_tracking_error": float(s["rms_position_error"].mean()),
        "ref_angle_max_jump": float(s["ref_angle_max_jump"].max()),
        "solve_time_median": float(s["solve_time_median"].median()),
        "solve_time_p95": float(s["solve_time_p95"].median()),
    }  # fmt: skip
