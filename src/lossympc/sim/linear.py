"""Closed-loop simulation of the linear plant (2.1) with lossy S-C and C-A links.

Plant ``x_{k+1} = A x_k + B u_k + w_k``, ``y_k = C x_k + v_k`` with ``w_k ∈ W``,
``v_k ∈ V`` drawn by the scenario's ``disturbance`` rule:

- ``"uniform"``: uniform in the set; a box coordinate by coordinate, any other polytope by
  rejection sampling in its bounding box;
- ``"worst"``: a vertex of the set, chosen uniformly at random.

The scenario's ``noise`` (``simulation.noise``) says which set: ``"box"`` (default) the
sets ``W``, ``V`` as written; ``"ball"`` the largest 2-norm ball inside each (its
Chebyshev ball; for a box the centre and the smallest half-width), sampled uniformly
(``"uniform"``: direction from a normal draw, radius ``r u^(1/d)``) or on its sphere
(``"worst"``). The thesis' bounds are balls, ``||w|| <= 0.001``, ``||v|| <= 0.01``; the
built-in scenarios write them as boxes, whose corners reach ``||w||_2 = 1.41e-3`` in 2-D.

State-feedback schemes (``nominal``, ``tube``) receive the state itself (``y = x``, no
noise). Step ``k`` (see :mod:`lossympc.control.controllers`): measure, send over S-C,
solve, send over C-A, apply (:class:`~lossympc.network.buffer.ActuatorBuffer`),
acknowledge, advance the plant.

Randomness. Episode ``i`` of base seed ``s`` uses ``np.random.SeedSequence([s, i])``
spawned into four independent streams (sensor channel, actuator channel, ``w``, ``v``),
so it is the same run whatever other episodes are run, and in whatever order. Each
episode also starts the QP solver cold.

Recorded arrays (one row per step ``k = 0..steps-1``; the state and estimate after the
last step are ``x_final``, ``xhat_final``): ``x``, ``xhat`` (the estimate the controller
used at ``k``), ``xbar`` (nominal state of the active plan at ``k``), ``u`` (applied),
``y`` (the measurement the sensor sent), ``y_received``, ``u_received`` (the C-A link
delivered step ``k``'s packet; if the OCP was infeasible nothing was sent and
``u_source`` is not ``"new"``), ``u_source``, ``feasible``, ``status``, ``solve_time``
(the QP solve) and ``step_time`` (the controller's whole online work at ``k``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lossympc.control.controllers import MPCController, make_controller
from lossympc.errors import LossyMPCError
from lossympc.network.channels import Channel, channel_from_spec

__all__ = [
    "STREAMS",
    "EpisodeRunner",
    "SetSampler",
    "SimulationError",
    "check_initial_feasibility",
    "episode_rngs",
    "simulate",
    "simulate_episode",
]

#: Independent random streams of one episode, in spawn order.
STREAMS = ("sensor", "actuator", "w", "v")

ControllerFactory = Callable[[Any, Any], MPCController]
_Generator, _PCG64, _SeedSequence = np.random.Generator, np.random.PCG64, np.random.SeedSequence


class SimulationError(LossyMPCError, ValueError):
    """Bad simulation input (message names it and what would fix it)."""


def _nonneg_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise SimulationError(f"{name} must be an integer >= 0; got {value!r}")
    return int(value)


def episode_rngs(seed: int, episode: int) -> dict[str, np.random.Generator]:
    """The generators of episode ``episode`` of base seed ``seed``, by :data:`STREAMS` name.

    Stream ``j`` is ``np.random.default_rng(np.random.SeedSequence([seed, episode]).spawn(4)[j])``;
    the children are built directly (``SeedSequence([seed, episode], spawn_key=(j,))`` is
    what ``spawn`` builds), which is the same generator at half the cost.
    """
    entropy = [_nonneg_int(seed, "seed"), _nonneg_int(episode, "episode")]
    return {
        name: _Generator(_PCG64(_SeedSequence(entropy, spawn_key=(j,))))
        for j, name in enumerate(STREAMS)
    }


@dataclass(frozen=True, eq=False)
class SetSampler:
    """Draws points of a polytope ``{z : A z <= b}`` (``"uniform"`` or ``"worst"``), or of
    the largest 2-norm ball inside it (``center``, ``radius``; ``noise="ball"``)."""

    A: np.ndarray
    b: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    is_box: bool
    vertices: np.ndarray | None
    mode: str
    center: np.ndarray | None = None
    radius: float = 0.0

    @classmethod
    def from_polytope(
        cls, P: Any, mode: str, name: str = "the set", noise: str = "box"
    ) -> SetSampler:
        """Prepare sampling of ``P`` (all set work done here, once).

        ``mode``: ``"uniform"`` or ``"worst"`` (``simulation.disturbance``); ``noise``:
        ``"box"`` samples ``P`` itself, ``"ball"`` the largest 2-norm ball inside ``P``
        (``simulation.noise``; see the module docstring). ``name`` is used in errors.
        """
        if mode not in ("uniform", "worst"):
            raise SimulationError(
                f"disturbance must be 'uniform' or 'worst'; got {mode!r} (simulation.disturbance)"
            )
        if noise not in ("box", "ball"):
            raise SimulationError(
                f"noise must be 'box' or 'ball'; got {noise!r} (simulation.noise)"
            )
        A, b = np.asarray(P.A, float), np.asarray(P.b, float)
        lower, upper = (np.asarray(v, float) for v in P.bounding_box())
        is_box = bool(np.all(np.count_nonzero(np.abs(A) > 1e-12, axis=1) == 1))
        if noise == "ball":
            if is_box:
                center, radius = 0.5 * (lower + upper), float(np.min(upper - lower)) / 2
            else:
                center, radius = P.chebyshev_center()
            if not radius > 0:
                raise SimulationError(
                    f"{name} is flat (lower-dimensional): it holds no ball, so noise = 'ball' "
                    "cannot sample it; give the set some width or use noise = 'box'"
                )
            return cls(A, b, lower, upper, is_box, None, mode, np.asarray(center, float),
                       float(radius))  # fmt: skip
        vertices = None
        if mode == "worst":
            vertices = np.asarray(P.vertices, float)
        elif not is_box and not P.is_full_dimensional():
            raise SimulationError(
                f"{name} is flat (lower-dimensional) and not a box, so uniform rejection "
                "sampling never accepts; write it as a box or use disturbance = 'worst'"
            )
        return cls(A, b, lower, upper, is_box, vertices, mode)

    def sample(self, rng: np.random.Generator, count: int) -> np.ndarray:
        """``(count, d)`` points; the draws depend only on ``rng`` and ``count``."""
        d = self.lower.size
        if self.center is not None:  # the ball: a uniform direction, radius r u^(1/d)
            z = rng.standard_normal((count, d))
            z /= np.linalg.norm(z, axis=1, keepdims=True)
            if self.mode == "uniform":
                z *= rng.random((count, 1)) ** (1.0 / d)
            return self.center + self.radius * z
        if self.mode == "worst":
            assert self.vertices is not None
            return self.vertices[rng.integers(self.vertices.shape[0], size=count)]
        width = self.upper - self.lower
        if self.is_box:
            return self.lower + width * rng.random((count, d))
        out = np.empty((count, d))
        filled = 0
        for _ in range(10_000):
            if filled == count:
                break
            z = self.lower + width * rng.random((max(count, 16), d))
            ok = z[np.all(z @ self.A.T <= self.b, axis=1)][: count - filled]
            out[filled : filled + ok.shape[0]] = ok
            filled += ok.shape[0]
        else:
            raise SimulationError("rejection sampling of a disturbance set found no points")
        return out


class EpisodeRunner:
    """Everything one closed loop needs, built once; :meth:`run` simulates one episode.

    ``controller_factory(design, scenario)`` builds the controller (default
    :func:`~lossympc.control.controllers.make_controller`); or pass ``controller``.
    """

    def __init__(
        self,
        scenario: Any,
        design: Any,
        controller_factory: ControllerFactory | None = None,
        *,
        controller: MPCController | None = None,
    ) -> None:
        self.scenario, self.design = scenario, design
        if controller is None:
            controller = (controller_factory or make_controller)(design, scenario)
        self.controller = controller
        self.buffer = controller.make_buffer()
        self.sensor: Channel = channel_from_spec(scenario.sensor)
        self.actuator: Channel = channel_from_spec(scenario.actuator)
        self.A = np.asarray(scenario.A, float)
        self.B = np.asarray(scenario.B, float)
        self.n, self.m = self.B.shape
        self.output_feedback = controller.output_feedback
        noise = getattr(scenario, "noise", "box")
        if self.output_feedback:
            if scenario.C is None or scenario.V is None:
                raise SimulationError(
                    f"scheme '{controller.scheme}' is output feedback: the scenario needs "
                    "system.C and sets.V"
                )
            self.C = np.asarray(scenario.C, float)
            self.v_sampler: SetSampler | None = SetSampler.from_polytope(
                scenario.V, scenario.disturbance, "sets.V", noise
            )
        else:
            self.C = np.eye(self.n)
            self.v_sampler = None
        self.p = self.C.shape[0]
        self.w_sampler = SetSampler.from_polytope(
            scenario.W, scenario.disturbance, "sets.W", noise
        )
        self.x0 = np.asarray(scenario.x0, float)
        e0 = getattr(scenario, "e0", None)
        self.e0 = np.zeros(self.n) if e0 is None else np.asarray(e0, float)
        self.xhat0 = self.x0 - self.e0
        self.steps = int(scenario.steps)
        self._scratches: dict[int, _Scratch] = {}

    def run(self, seed: int, episode: int, steps: int | None = None) -> dict[str, Any]:
        """Simulate one episode; returns the recorded arrays (see the module docstring)."""
        stacked = self.run_many(seed, (episode,), steps)
        out: dict[str, Any] = {"seed": int(seed), "episode": int(episode)}
        out.update((k, v[0]) for k, v in stacked.items() if k != "episode")
        return out

    def run_many(
        self, seed: int, episodes: Sequence[int], steps: int | None = None
    ) -> dict[str, np.ndarray]:
        """Simulate ``episodes`` (indices) of base seed ``seed``; their arrays stacked.

        Returns the arrays of :meth:`run` with a leading ``episode`` axis (``x`` is
        ``(E, steps, n)``, ``x_final`` ``(E, n)``, ``u_source`` ``(E, steps)``, ...) and
        ``"episode"``, the indices as int64. Episode ``i`` gives the same values as
        ``run(seed, i)`` whatever else is in ``episodes``.
        """
        steps = self.steps if steps is None else _nonneg_int(steps, "steps")
        seed = _nonneg_int(seed, "seed")
        eps = [_nonneg_int(e, "episode") for e in episodes]
        E, n, m, p = len(eps), self.n, self.m, self.p
        out = {
            "x": np.empty((E, steps, n)),
            "x_final": np.empty((E, n)),
            "xhat": np.empty((E, steps, n)),
            "xhat_final": np.empty((E, n)),
            "xbar": np.empty((E, steps, n)),
            "u": np.empty((E, steps, m)),
            "y": np.empty((E, steps, p)),
            "y_received": np.empty((E, steps), dtype=bool),
            "u_received": np.empty((E, steps), dtype=bool),
            "feasible": np.empty((E, steps), dtype=bool),
            "solve_time": np.empty((E, steps)),
            "step_time": np.empty((E, steps)),
        }
        source: list[list[str]] = []
        status: list[list[str]] = []
        for e, ep in enumerate(eps):
            src, st = self._episode(out, e, seed, ep, steps)
            source.append(src)
            status.append(st)
        out["u_source"] = np.array(source, dtype="<U8").reshape(E, steps)
        out["status"] = np.array(status, dtype=str).reshape(E, steps)
        out["episode"] = np.array(eps, dtype=np.int64)
        return out

    def _scratch(self, steps: int) -> _Scratch:
        sc = self._scratches.get(steps)
        if sc is None:
            sc = self._scratches[steps] = _Scratch(steps, self.n, self.m, self.p)
        return sc

    def _episode(
        self, out: dict[str, np.ndarray], e: int, seed: int, episode: int, steps: int
    ) -> tuple[list[str], list[str]]:
        """Episode ``episode`` into row ``e`` of ``out``; returns its sources and statuses.

        The hot loop: no allocation or validation per step; the rows it writes are views
        built once per runner (:class:`_Scratch`), copied into ``out`` after the episode.
        The plant update keeps the order ``(A x + B u) + w`` (results identical for a seed).
        """
        rngs = episode_rngs(seed, episode)
        s_ok = self.sensor.sample(steps, rngs["sensor"])
        a_ok = self.actuator.sample(steps, rngs["actuator"])
        w = list(self.w_sampler.sample(rngs["w"], steps))
        of = self.output_feedback
        v = list(self.v_sampler.sample(rngs["v"], steps)) if of else None  # type: ignore[union-attr]
        out["y_received"][e] = s_ok
        out["u_received"][e] = a_ok
        s_list, a_list = s_ok.tolist(), a_ok.tolist()

        sc = self._scratch(steps)
        xr, xhr, xbr, ur, yr = sc.x_rows, sc.xhat_rows, sc.xbar_rows, sc.u_rows, sc.y_rows
        tmp = sc.tmp
        feasible: list[bool] = []
        solve_time: list[float] = []
        step_time: list[float] = []
        source: list[str] = []
        status: list[str] = []
        add_feasible, add_solve, add_step = feasible.append, solve_time.append, step_time.append
        add_source, add_status = source.append, status.append

        ctrl, buf = self.controller, self.buffer
        ctrl_step, applied, buf_step = ctrl.step, ctrl.applied, buf.step
        A, B, C = self.A, self.B, self.C
        dot, perf = np.dot, time.perf_counter
        ctrl.reset(self.xhat0)
        buf.reset()
        xr[0][...] = self.x0
        for k in range(steps):
            xk, uk = xr[k], ur[k]
            if of:
                yk = yr[k]
                dot(C, xk, out=yk)
                yk += v[k]  # type: ignore[index]
            else:
                yk = xk  # state feedback: y = x (copied into y after the episode)
            t0 = perf()
            packet = ctrl_step(yk if s_list[k] else None)
            t1 = perf()
            xhr[k][...] = ctrl.xhat
            _, src = buf_step(packet if a_list[k] else None, out=uk)
            t2 = perf()
            applied(uk, src)
            add_step((t1 - t0) + (perf() - t2))
            xbr[k][...] = ctrl.xbar
            add_feasible(ctrl.feasible)
            add_solve(ctrl.solve_time)
            add_status(ctrl.status)
            add_source(src)
            xn = xr[k + 1]
            dot(A, xk, out=xn)
            dot(B, uk, out=tmp)
            xn += tmp
            xn += w[k]
        xhr[steps][...] = ctrl.xhat
        out["x"][e] = sc.x[:steps]
        out["x_final"][e] = sc.x[steps]
        out["xhat"][e] = sc.xhat[:steps]
        out["xhat_final"][e] = sc.xhat[steps]
        out["xbar"][e] = sc.xbar
        out["u"][e] = sc.u
        out["y"][e] = sc.y if of else sc.x[:steps]
        out["feasible"][e] = feasible
        out["solve_time"][e] = solve_time
        out["step_time"][e] = step_time
        return source, status


class _Scratch:
    """One episode's state rows, and a view of each row made once (the hot loop indexes
    Python lists of views instead of slicing arrays)."""

    def __init__(self, steps: int, n: int, m: int, p: int) -> None:
        self.x = np.zeros((steps + 1, n))
        self.xhat = np.zeros((steps + 1, n))
        self.xbar = np.zeros((steps, n))
        self.u = np.zeros((steps, m))
        self.y = np.zeros((steps, p))
        self.tmp = np.zeros(n)
        self.x_rows, self.xhat_rows = list(self.x), list(self.xhat)
        self.xbar_rows, self.u_rows, self.y_rows = list(self.xbar), list(self.u), list(self.y)


def check_initial_feasibility(runner: EpisodeRunner) -> None:
    """Raise :class:`SimulationError` when the first OCP is infeasible at the initial state.

    Uses ``design.info["x0_feasible"]`` when present, and always tries the first solve on
    the state the controller starts from (``x0`` for state feedback, ``x̂0 = x0 - e0``
    otherwise).
    """
    ctrl, sc = runner.controller, runner.scenario
    first = runner.xhat0 if ctrl.output_feedback else runner.x0
    info_ok = runner.design.info.get("x0_feasible", True)
    ctrl.reset(runner.xhat0)
    sol = ctrl.mpc.solve(first)
    ctrl.reset(runner.xhat0)
    if info_ok and sol.feasible:
        return
    what = "xhat0 = x0 - e0" if ctrl.output_feedback else "x0"
    raise SimulationError(
        f"{sc.name}: the first OCP of scheme '{ctrl.scheme}' is infeasible at "
        f"{what} = {np.round(first, 6).tolist()} (x0 = {np.round(runner.x0, 6).tolist()}); "
        "move simulation.x0 toward the origin (inside the feasible region), or lengthen "
        "design.N, or shrink sets.W / sets.V"
    )


def simulate_episode(
    scenario: Any,
    design: Any,
    controller_factory: ControllerFactory | None = None,
    seed: int | None = None,
    episode: int = 0,
) -> dict[str, Any]:
    """One episode of ``scenario`` under ``design`` (see the module docstring).

    ``seed`` defaults to the scenario's ``simulation.seed`` (or 0).
    """
    runner = EpisodeRunner(scenario, design, controller_factory)
    return runner.run(_default_seed(scenario, seed), episode)


def _default_seed(scenario: Any, seed: int | None) -> int:
    if seed is None:
        seed = getattr(scenario, "seed", None)
    return _nonneg_int(0 if seed is None else seed, "seed")


def simulate(
    scenario: Any,
    episodes: int = 1,
    seed: int | None = None,
    out_dir: str | Path | None = None,
    *,
    design: Any = None,
    controller_factory: ControllerFactory | None = None,
    check_x0: bool = True,
) -> tuple[Any, Any]:
    """Run ``episodes`` episodes (0, 1, ...) sequentially; return ``(dataset, summary)``.

    ``design`` defaults to :func:`~lossympc.control.design.design_from_scenario`. With
    ``out_dir`` the results are written there (``episodes.nc``, ``summary.parquet``, see
    :mod:`lossympc.sim.results`). With ``check_x0`` an infeasible first OCP raises
    :class:`SimulationError` before anything runs. ``dataset.attrs["run_seconds"]`` is the
    wall-clock time of the episodes.

    Parameters
    ----------
    scenario : Scenario
        A linear scenario (its channels, disturbance mode, ``x0``, ``steps``).
    episodes : int
        Number of episodes (>= 1).
    seed : int, optional
        Base seed (default ``simulation.seed``, else 0); episode ``i`` uses its own stream.
    out_dir : path, optional
        Folder for ``episodes.nc`` and ``summary.parquet`` (created with absent parents).
    design : Design, optional
        A design to reuse (default: designed here).
    controller_factory : callable, optional
        ``(scenario, design) -> controller`` to simulate another controller.
    check_x0 : bool
        Refuse an infeasible first OCP before anything runs.

    Returns
    -------
    (xarray.Dataset, pandas.DataFrame)
        The trajectories (dims ``episode``, ``k``, ``state``/``input``/``output``) and one
        summary row per episode (columns documented in ``docs/results.md``).

    Raises
    ------
    SimulationError
        When ``check_x0`` finds the first OCP infeasible, or the arguments are invalid.
    """
    from lossympc.sim.results import dataset_from_arrays, summarize, write_results

    episodes = _nonneg_int(episodes, "episodes")
    if episodes < 1:
        raise SimulationError("episodes must be >= 1")
    seed = _default_seed(scenario, seed)
    if design is None:
        from lossympc.control.design import design_from_scenario

        design = design_from_scenario(scenario)
    from lossympc.sim.results import check_storable

    check_storable(design)  # before any episode runs
    runner = EpisodeRunner(scenario, design, controller_factory)
    if check_x0:
        check_initial_feasibility(runner)
    t0 = time.perf_counter()
    ds = dataset_from_arrays(runner.run_many(seed, range(episodes)), scenario, design, seed)
    ds.attrs["run_seconds"] = time.perf_counter() - t0  # the episodes only (wall clock)
    summary = summarize(ds)
    if out_dir is not None:
        write_results(out_dir, ds, summary)
    return ds, summary
