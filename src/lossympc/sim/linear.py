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
episode also starts the QP solver cold. (:meth:`EpisodeRunner.run_many` computes the
streams' states for many episodes at once, :mod:`lossympc.sim.streams`; the draws are
those of the generators above.)

Arithmetic. ``A x + B u + w`` and ``C x + v`` are evaluated product by product, left to
right (:mod:`lossympc.sim.affine`), so an episode gives the same bits alone or among
others run in lock-step.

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
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lossympc.control.controllers import MPCController, make_controller
from lossympc.errors import LossyMPCError
from lossympc.network.buffer import Source
from lossympc.network.channels import Channel, channel_from_spec, sample_batch
from lossympc.sim.affine import AffineMap
from lossympc.sim.streams import EpisodeStreams, pcg64_state_words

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


def _episode_list(episodes: Sequence[int]) -> list[int]:
    """``episodes`` as a list of ints >= 0 (else :class:`SimulationError` naming the first
    bad one); a ``range`` or an integer array is checked at once, not item by item."""
    if isinstance(episodes, range):
        if len(episodes) == 0 or min(episodes[0], episodes[-1]) >= 0:
            return list(episodes)
    elif isinstance(episodes, np.ndarray) and episodes.ndim == 1 and episodes.dtype.kind in "iu":
        if episodes.size == 0 or episodes.min() >= 0:
            return episodes.tolist()
    return [_nonneg_int(e, "episode") for e in episodes]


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

    def sample_batch(
        self, rngs: Iterable[np.random.Generator], count: int, out: np.ndarray
    ) -> None:
        """``out[r] = sample(rngs[r], count)`` for each generator in turn (``out`` is
        ``(b, count, d)``; ``rngs`` consumed in order, each used before the next is
        taken). A uniform box is drawn into ``out`` and scaled for all rows at once."""
        if self.center is None and self.mode == "uniform" and self.is_box:
            r = -1
            for r, rng in enumerate(rngs):
                rng.random(out=out[r])
            if r >= 0:
                out[: r + 1] *= self.upper - self.lower
                out[: r + 1] += self.lower
            return
        for r, rng in enumerate(rngs):
            out[r] = self.sample(rng, count)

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


def _check_dimensions(runner: Any, ctrl: Any) -> None:
    """The scenario's plant (``A`` n x n, ``B`` n x m), sensor (``C`` p x n), start
    (``x0``, ``e0``: n), disturbance sets (``W``: n, ``V``: p) and the controller's
    dimensions agree; else a
    :class:`SimulationError` naming the first that does not. A design made for another
    scenario would otherwise broadcast silently in the Python loop (a 1-output sensor
    against a 2-output observer) or fail deep inside it."""
    n, m = runner.n, runner.m
    if runner.A.shape != (n, n):
        raise SimulationError(f"system.A has shape {runner.A.shape}; with B of shape "
                              f"{runner.B.shape} it must be ({n}, {n})")  # fmt: skip
    for name, v in (("x0", runner.x0), ("e0", runner.e0)):
        if v.shape != (n,):
            raise SimulationError(f"{name} has shape {v.shape}; the plant has {n} states: "
                                  f"give {n} entries")  # fmt: skip
    if runner.C.shape[1:] != (n,):
        raise SimulationError(f"system.C has shape {runner.C.shape}; the plant has {n} "
                              f"states: C must have {n} columns")  # fmt: skip
    for name, sampler, dim in (("sets.W", runner.w_sampler, n),
                               ("sets.V", runner.v_sampler, runner.C.shape[0])):  # fmt: skip
        if sampler is not None and sampler.A.shape[1] != dim:
            raise SimulationError(f"{name} is a set in {sampler.A.shape[1]} dimensions; it "
                                  f"must have {dim} (the plant's "
                                  f"{'states' if name == 'sets.W' else 'outputs'})")  # fmt: skip
    cn, cm = getattr(ctrl, "n", n), getattr(ctrl, "m", m)
    fix = "design it for this scenario (or simulate the scenario it was designed for)"
    if (cn, cm) != (n, m):
        raise SimulationError(f"the design is for a plant of {cn} states and {cm} inputs; "
                              f"the scenario's has {n} and {m}: {fix}")  # fmt: skip
    observer = getattr(ctrl, "observer", None)
    if runner.output_feedback and observer is not None:
        p = np.shape(observer.C)[0]
        if runner.C.shape[0] != p:
            raise SimulationError(f"the design's observer reads {p} outputs; the "
                                  f"scenario's sensor (system.C) gives {runner.C.shape[0]}: "
                                  f"{fix}")  # fmt: skip


def _record_shapes(
    E: int, steps: int, n: int, m: int, p: int
) -> dict[str, tuple[tuple[int, ...], type]]:
    """``run_many``'s numeric and boolean records (and ``episode``): shape and dtype."""
    f, b = np.float64, np.bool_
    return {
        "x": ((E, steps, n), f), "x_final": ((E, n), f), "xhat": ((E, steps, n), f),
        "xhat_final": ((E, n), f), "xbar": ((E, steps, n), f), "u": ((E, steps, m), f),
        "y": ((E, steps, p), f), "y_received": ((E, steps), b),
        "u_received": ((E, steps), b), "feasible": ((E, steps), b),
        "solve_time": ((E, steps), f), "step_time": ((E, steps), f),
        "episode": ((E,), np.int64),
    }  # fmt: skip


def _given_records(
    given: Mapping[str, np.ndarray], shapes: Mapping[str, tuple[tuple[int, ...], type]],
    E: int, steps: int,
) -> dict[str, np.ndarray]:  # fmt: skip
    """``run_many``'s ``out``, each array checked against the one it replaces (the
    compiled loop writes by pointer)."""
    got = {}
    for k, a in given.items():
        if k not in shapes:
            raise SimulationError(f"out: {k!r} is not a numeric record of run_many; give "
                                  f"some of {', '.join(shapes)}")  # fmt: skip
        shape, dtype = shapes[k]
        if (not isinstance(a, np.ndarray) or a.shape != shape or a.dtype != dtype
                or not a.flags.c_contiguous or not a.flags.writeable):  # fmt: skip
            raise SimulationError(f"out[{k!r}] must be a writeable C-contiguous "
                                  f"{np.dtype(dtype)} array of shape {shape} ({E} episodes, "
                                  f"{steps} steps)")  # fmt: skip
        got[k] = a
    return got


class _Fixed:
    """A runner attribute fixed when it is built: a read-only array (a copy: the scenario's
    own array is left writeable), which cannot be replaced either. Both loops copy these
    (the Python loop's maps, the compiled loop), so a replaced or edited one would be used
    by neither, or by one of them only."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name, self.slot = name, "_fixed_" + name

    def __get__(self, obj: Any, owner: type | None = None) -> Any:
        return self if obj is None else getattr(obj, self.slot)

    def __set__(self, obj: Any, value: Any) -> None:
        if hasattr(obj, self.slot):
            raise AttributeError(
                f"EpisodeRunner.{self.name} is fixed when the runner is built (both loops "
                f"copied it); build another EpisodeRunner from a scenario with the new "
                f"{self.name}"
            )
        a = np.array(value, dtype=float)  # a copy, whatever was given
        a.flags.writeable = False
        setattr(obj, self.slot, a)


class EpisodeRunner:
    """Everything one closed loop needs, built once; :meth:`run` simulates one episode.

    ``controller_factory(design, scenario)`` builds the controller (default
    :func:`~lossympc.control.controllers.make_controller`); or pass ``controller``.

    :meth:`run_many` runs up to ``lanes`` episodes in lock-step (default
    :data:`DEFAULT_LANES`), each lane with its own controller and actuator buffer, built
    with the factory when a call first needs it (by default one lane per 64 episodes of
    the call; with ``lanes`` given, up to one per episode), kept for later calls and reset
    at the start of every episode; lane 0 is :attr:`controller` and :attr:`buffer`.
    With ``controller`` given there is one lane (episodes one after another). Results do
    not depend on ``lanes``: an episode's draws are its own, the controllers start cold,
    and the plant's arithmetic is row by row (:mod:`lossympc.sim.affine`).

    Raises :class:`SimulationError` when the scenario and the design disagree in a
    dimension (states, inputs, the observer's outputs, ``x0``, ``e0``, ``W``, ``V``).
    ``sensor``, ``actuator`` and the samplers may be replaced between calls (both loops
    use the new ones), not changed in place; the plant and sensor matrices ``A``, ``B``,
    ``C`` and the start ``x0``, ``e0``, ``xhat0`` are fixed when the runner is built
    (read-only arrays that cannot be replaced either: build another runner to change them).
    """

    A = _Fixed()
    B = _Fixed()
    C = _Fixed()
    x0 = _Fixed()
    e0 = _Fixed()
    xhat0 = _Fixed()

    def __init__(
        self,
        scenario: Any,
        design: Any,
        controller_factory: ControllerFactory | None = None,
        *,
        controller: MPCController | None = None,
        lanes: int | None = None,
    ) -> None:
        self.scenario, self.design = scenario, design
        if lanes is not None and (_nonneg_int(lanes, "lanes") < 1):
            raise SimulationError(f"lanes must be an integer >= 1; got {lanes!r}")
        if controller is None:
            self._factory: ControllerFactory | None = controller_factory or make_controller
            controller = self._factory(design, scenario)
            self._max_lanes = DEFAULT_LANES if lanes is None else int(lanes)
            self._auto_lanes = lanes is None
        else:
            self._factory = None
            self._max_lanes = 1
            self._auto_lanes = False
        self.controller = controller
        self.buffer = controller.make_buffer()
        self._lanes = [_Lane(controller, self.buffer)]
        self._streams = EpisodeStreams(len(STREAMS))
        self.sensor: Channel = channel_from_spec(scenario.sensor)
        self.actuator: Channel = channel_from_spec(scenario.actuator)
        self.A = scenario.A
        self.B = scenario.B
        self.n, self.m = self.B.shape
        self.output_feedback = controller.output_feedback
        noise = getattr(scenario, "noise", "box")
        if self.output_feedback:
            if scenario.C is None or scenario.V is None:
                raise SimulationError(
                    f"scheme '{controller.scheme}' is output feedback: the scenario needs "
                    "system.C and sets.V"
                )
            self.C = scenario.C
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
        self.x0 = scenario.x0
        e0 = getattr(scenario, "e0", None)
        self.e0 = np.zeros(self.n) if e0 is None else e0
        _check_dimensions(self, controller)
        self.xhat0 = self.x0 - self.e0
        self.steps = int(scenario.steps)
        #: ``x+ = A x + B u + w`` and ``y = C x + v`` as every loop evaluates them
        self.plant_map = AffineMap(self.A, self.B)
        self.sensor_map = AffineMap(self.C)
        self._scratches: dict[tuple[int, int], _Scratch] = {}
        self._draw_scratch: dict[tuple[int, int], _Draws] = {}
        # engine choice -> ((loop, draws), the inputs they were built from)
        self._compiled: dict[str, tuple[tuple[Any, Any], tuple[Any, ...]]] = {}
        self._cdraws: Any = None  # the compiled draws of the current call, or None
        self._words = np.zeros((0, len(STREAMS), 4), dtype=np.uint64)
        self._engine = ""

    def run(self, seed: int, episode: int, steps: int | None = None) -> dict[str, Any]:
        """Simulate one episode; returns the recorded arrays (see the module docstring)."""
        stacked = self.run_many(seed, (episode,), steps)
        out: dict[str, Any] = {"seed": int(seed), "episode": int(episode)}
        out.update((k, v[0]) for k, v in stacked.items() if k != "episode")
        return out

    def run_many(
        self,
        seed: int,
        episodes: Sequence[int],
        steps: int | None = None,
        *,
        out: Mapping[str, np.ndarray] | None = None,
    ) -> dict[str, np.ndarray]:
        """Simulate ``episodes`` (indices) of base seed ``seed``; their arrays stacked.

        Returns the arrays of :meth:`run` with a leading ``episode`` axis (``x`` is
        ``(E, steps, n)``, ``x_final`` ``(E, n)``, ``u_source`` ``(E, steps)``, ...) and
        ``"episode"``, the indices as int64. Episode ``i`` gives the same values as
        ``run(seed, i)`` whatever else is in ``episodes``.

        ``out``: arrays to write numeric and boolean records (and ``episode``) into
        instead of new ones (a campaign's rows of its whole result: no copy at the merge),
        each C-contiguous, of the shape and dtype this call would allocate (else a
        :class:`SimulationError`); they are the returned arrays of those names.

        The episodes run in lock-step, up to :attr:`lanes` at a time (see the class
        docstring): per step, each lane's controller and actuator buffer in turn, then the
        plant and the sensors of all lanes at once (:class:`~lossympc.sim.affine.AffineMap`).
        """
        steps = self.steps if steps is None else _nonneg_int(steps, "steps")
        seed = _nonneg_int(seed, "seed")
        eps = _episode_list(episodes)
        E, n, m, p = len(eps), self.n, self.m, self.p
        shapes = _record_shapes(E, steps, n, m, p)
        given = {} if out is None else _given_records(out, shapes, E, steps)
        records = {k: given[k] if k in given else np.empty(shape, dtype)
                   for k, (shape, dtype) in shapes.items() if k != "episode"}  # fmt: skip
        # the compiled loop runs the episodes one after another on one lane; the Python
        # loop in lock-step on several
        loop, cdraws = self._compiled_parts()
        if E:
            self._engine = "python" if loop is None else "compiled"
        else:
            loop = None
        if loop is None:
            lanes = self._grow_lanes(E, steps)
            L = len(lanes)
            sc = self._scratch(steps, L)
        else:
            L = 1
        self._cdraws = cdraws
        if cdraws is not None:  # the streams' states as words, for the compiled draws
            self._words = pcg64_state_words(seed, eps, len(STREAMS))
        else:
            self._streams.prepare(seed, eps)
        sources: list[np.ndarray] = []
        statuses: list[np.ndarray] = []
        # episodes drawn together: a multiple of the lanes, at most _MAX_DRAW_VALUES values
        group = _draw_group(steps, n, p, compiled=loop is not None)
        G = L * max(-(-group // L), 1)
        for g0 in range(0, E, G):
            g = min(G, E - g0)
            draws = self._draws(g0, g, steps)
            records["y_received"][g0 : g0 + g] = draws.s_ok[:g]
            records["u_received"][g0 : g0 + g] = draws.a_ok[:g]
            if loop is not None:
                src, st = loop.block(records, g0, g, draws, steps)
                sources.append(src)
                statuses.append(st)
                continue
            for b0 in range(0, g, L):
                b = min(L, g - b0)
                src, st = self._block(records, g0 + b0, lanes[:b], sc, draws, b0)
                sources.append(src)
                statuses.append(st)
        if E == 0:
            records["u_source"] = np.empty((0, steps), dtype="<U8")
            records["status"] = np.array([], dtype=str).reshape(0, steps)
        elif loop is not None:  # the kernel's codes, named once for the whole call
            records["u_source"], records["status"] = loop.names(np.concatenate(sources),
                                                        np.concatenate(statuses))  # fmt: skip
        else:
            records["u_source"] = np.concatenate(sources).astype("<U8", copy=False)
            records["status"] = np.concatenate(statuses)
        if "episode" in given:
            given["episode"][...] = eps
            records["episode"] = given["episode"]
        else:
            records["episode"] = np.array(eps, dtype=np.int64)
        return records

    def record_layout(
        self, steps: int | None = None
    ) -> dict[str, tuple[np.dtype, tuple[int, ...]]]:
        """The numeric and boolean records of :meth:`run_many` (and ``episode``), those its
        ``out`` may hold, for episodes of ``steps`` steps (default :attr:`steps`):
        ``{name: (dtype, shape after the episode axis)}`` (``x``: ``(steps, n)``); the
        strings (``u_source``, ``status``) are not among them."""
        steps = self.steps if steps is None else _nonneg_int(steps, "steps")
        shapes = _record_shapes(1, steps, self.n, self.m, self.p)
        return {k: (np.dtype(dtype), shape[1:]) for k, (shape, dtype) in shapes.items()}

    @property
    def lanes(self) -> int:
        """Most episodes run in lock-step (1 when the runner was given one ``controller``)."""
        return self._max_lanes

    def _grow_lanes(self, episodes: int, steps: int) -> list[_Lane]:
        """The lanes for a call of ``episodes`` episodes (built once, kept for later calls).

        A lane costs one controller (about 5 ms for thesis-ch2, mostly the QP's set-up) and
        saves about 0.2 ms per episode it runs, so with the default ``lanes`` a call builds
        one lane per :data:`_EPISODES_PER_LANE` episodes (a single episode: none), with
        ``lanes`` given up to one per episode; lanes built by earlier calls are used. Long
        episodes use fewer lanes (the scratch holds a row view per lane and step: at most
        :data:`_MAX_LANE_STEPS` of them).
        """
        cap = max(_MAX_LANE_STEPS // max(steps, 1), 1)
        per_call = -(-episodes // _EPISODES_PER_LANE) if self._auto_lanes else episodes
        want = min(self._max_lanes, per_call, cap)
        while len(self._lanes) < want:
            ctrl = self._factory(self.design, self.scenario)  # type: ignore[misc]
            if ctrl.output_feedback != self.output_feedback:
                raise SimulationError(
                    "the controller factory built controllers of different kinds "
                    "(output feedback and state feedback); it must build the same one"
                )
            self._lanes.append(_Lane(ctrl, ctrl.make_buffer()))
        return self._lanes[: max(min(len(self._lanes), episodes, cap), 1)]

    @property
    def engine(self) -> str:
        """The loop the last :meth:`run_many` call ran: ``"compiled"``
        (:mod:`lossympc.sim.compiled_loop`, the same bits) or ``"python"`` (:meth:`_block`);
        ``""`` before the first call."""
        return self._engine

    def _compiled_parts(self) -> tuple[Any, Any]:
        """The compiled loop (:mod:`lossympc.sim.compiled_loop`, on lane 0's controller) and
        the compiled draws (:mod:`lossympc.sim.compiled_draws`) of this runner, each None
        where it does not apply; built once per ``LOSSYMPC_ENGINE`` value."""
        from lossympc.sim import compiled_loop

        engine = compiled_loop.engine_choice()
        inputs = self._compiled_inputs()
        got = self._compiled.get(engine)
        if got is None or len(got[1]) != len(inputs) or any(
            a is not b for a, b in zip(got[1], inputs, strict=True)
        ):
            parts: tuple[Any, Any] = (None, None)
            if engine != "python":
                from lossympc.sim import compiled_draws

                parts = (compiled_loop.build(self), compiled_draws.build(self))
            got = self._compiled[engine] = (parts, inputs)
        return got[0]

    def _compiled_inputs(self) -> tuple[Any, ...]:
        """What the compiled parts copied when built and the Python loop reads at each call:
        one replaced since (a channel, a sampler, lane 0's controller or buffer) rebuilds
        them. (The plant and sensor matrices and the start are fixed when the runner is
        built: :class:`_Fixed`.)"""
        lane = self._lanes[0]
        return (self.sensor, self.actuator, self.w_sampler, self.v_sampler, lane.ctrl,
                lane.buffer)  # fmt: skip

    def _scratch(self, steps: int, lanes: int) -> _Scratch:
        sc = self._scratches.get((steps, lanes))
        if sc is None:
            sc = self._scratches[(steps, lanes)] = _Scratch(steps, lanes, self.n, self.m, self.p)
        return sc

    def _draws(self, start: int, count: int, steps: int) -> _Draws:
        """Episodes ``start:start+count`` of the call (streams prepared): their link
        patterns and ``w``, ``v``, every draw as :func:`episode_rngs` gives it
        (:class:`~lossympc.sim.streams.EpisodeStreams`, stream by stream)."""
        key = (steps, count)
        dr = self._draw_scratch.get(key)
        if dr is None:
            dr = self._draw_scratch[key] = _Draws(key[1], steps, self.n, self.p)
        if self._cdraws is not None:  # the same values, compiled (lossympc.sim.compiled_draws)
            self._cdraws.fill(self._words, start, count, steps, dr)
            return dr
        each = self._streams.each
        stop = start + count
        dr.s_ok[:count] = sample_batch(self.sensor, steps, each(0, start, stop))
        dr.a_ok[:count] = sample_batch(self.actuator, steps, each(1, start, stop))
        self.w_sampler.sample_batch(each(2, start, stop), steps, dr.w[:count])
        if self.v_sampler is not None:
            self.v_sampler.sample_batch(each(3, start, stop), steps, dr.v[:count])
        return dr

    def _block(
        self,
        out: dict[str, np.ndarray],
        start: int,
        lanes: list[_Lane],
        sc: _Scratch,
        draws: _Draws,
        d0: int,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``b = len(lanes)`` episodes in lock-step into rows ``start:start+b`` of ``out``,
        their draws rows ``d0:d0+b`` of ``draws``; returns their ``u_source`` and
        ``status`` arrays ((b, steps)).

        The hot loop allocates and validates nothing per lane: it writes into row views of
        the scratch slabs built once per runner (:class:`_Scratch`).
        """
        b, steps = len(lanes), sc.steps
        rows = slice(start, start + b)
        s_steps = draws.s_ok[d0 : d0 + b].T.tolist()
        a_steps = draws.a_ok[d0 : d0 + b].T.tolist()

        X, XH, XB, U, Y = sc.x, sc.xhat, sc.xbar, sc.u, sc.y
        W, V = draws.w[d0 : d0 + b], draws.v[d0 : d0 + b]
        of = self.output_feedback
        y_rows = sc.y_rows if of else sc.x_rows
        feasible: list[bool] = []
        solve_time: list[float] = []
        step_time: list[float] = []
        source: list[str] = []
        status: list[str] = []
        add_feasible, add_solve, add_step = feasible.append, solve_time.append, step_time.append
        add_source, add_status = source.append, status.append
        calls = [(ln.step, ln.applied, ln.buf_step, ln.ctrl) for ln in lanes]
        for ln in lanes:
            ln.ctrl.reset(self.xhat0)
            ln.buffer.reset()
        X[0, :b] = self.x0
        plant, sensor_map, perf = self.plant_map, self.sensor_map, time.perf_counter
        vector = b >= _VECTOR_LANES
        tmp_n, tmp_p = sc.tmp_n[:b], sc.tmp_p[:b]
        for k in range(steps):
            if of:  # y = C x + v for every lane
                if vector:
                    sensor_map.rows(X[k, :b], None, V[:b, k], Y[k, :b], tmp_p)
                else:
                    for xr, vr, yr in zip(sc.x_rows[k][:b], V[:b, k], sc.y_rows[k], strict=False):
                        sensor_map.one(xr, None, vr, yr)
            for (c_step, c_applied, b_step, ctrl), yk, s_in, a_in, xhk, uk, xbk in zip(
                calls, y_rows[k], s_steps[k], a_steps[k], sc.xhat_rows[k], sc.u_rows[k],
                sc.xbar_rows[k], strict=False,
            ):  # fmt: skip
                t0 = perf()
                packet = c_step(yk if s_in else None)
                t1 = perf()
                xhk[...] = ctrl.xhat
                src = b_step(packet if a_in else None, out=uk)[1]
                t2 = perf()
                c_applied(uk, src)
                add_step((t1 - t0) + (perf() - t2))
                xbk[...] = ctrl.xbar
                add_feasible(ctrl.feasible)
                add_solve(ctrl.solve_time)
                add_status(ctrl.status)
                add_source(src)
            if vector:
                plant.rows(X[k, :b], U[k, :b], W[:b, k], X[k + 1, :b], tmp_n)
            else:
                for xr, ur, wr, xn in zip(sc.x_rows[k], sc.u_rows[k], W[:b, k],
                                          sc.x_rows[k + 1][:b], strict=False):  # fmt: skip
                    plant.one(xr, ur, wr, xn)
        for r, ln in enumerate(lanes):
            XH[steps, r] = ln.ctrl.xhat
        swap = np.swapaxes
        out["x"][rows] = swap(X[:steps, :b], 0, 1)
        out["x_final"][rows] = X[steps, :b]
        out["xhat"][rows] = swap(XH[:steps, :b], 0, 1)
        out["xhat_final"][rows] = XH[steps, :b]
        out["xbar"][rows] = swap(XB[:, :b], 0, 1)
        out["u"][rows] = swap(U[:, :b], 0, 1)
        out["y"][rows] = swap((Y if of else X[:steps])[:, :b], 0, 1)
        out["feasible"][rows] = np.array(feasible, dtype=bool).reshape(steps, b).T
        out["solve_time"][rows] = np.array(solve_time).reshape(steps, b).T
        out["step_time"][rows] = np.array(step_time).reshape(steps, b).T
        try:  # the buffer's Source members (or their strings) by code: 4x cheaper
            codes = np.fromiter(map(_SOURCE_CODE.__getitem__, source), np.int8, len(source))
            src_arr = _SOURCE_NAMES[codes].reshape(steps, b).T
        except KeyError:  # a buffer of another kind
            src_arr = np.array(source, dtype="<U8").reshape(steps, b).T
        st_arr = np.array(status, dtype=str).reshape(steps, b).T
        return src_arr, st_arr


#: Fewest lanes for which the plant and the sensors are evaluated with array operations
#: (fewer: row by row with Python floats; the same bits either way).
_VECTOR_LANES = 8
#: With the default lanes, a call builds one lane per this many episodes.
_EPISODES_PER_LANE = 64
#: Most lanes x steps in one call (the scratch's row views; 16 lanes up to 12,500 steps).
_MAX_LANE_STEPS = 200_000
#: Most values (w, v and the link patterns of all its episodes) in one group of draws.
_MAX_DRAW_VALUES = 4_000_000
#: Episodes whose draws are made together (at least; a multiple of the lanes): the draws'
#: array operations are shared by them.
_DRAW_GROUP = 64
#: Episodes drawn and run per call of the compiled loop (its Python work per call, ~40 us,
#: is shared by them; the results do not depend on it).
_COMPILED_GROUP = 256


def _draw_group(steps: int, n: int, p: int, compiled: bool) -> int:
    """Episodes whose draws :meth:`EpisodeRunner.run_many` makes at once (before rounding
    up to a multiple of the lanes): :data:`_COMPILED_GROUP` for the compiled loop, else
    :data:`_DRAW_GROUP`, capped so that a group holds at most :data:`_MAX_DRAW_VALUES`
    values (``steps`` x (``n`` + ``p`` + 2) per episode)."""
    group = _COMPILED_GROUP if compiled else _DRAW_GROUP
    return min(group, _MAX_DRAW_VALUES // max(steps * (n + p + 2), 1))


#: Default most episodes in lock-step: the per-step array operations (about 10 us) are
#: shared by the lanes, but each lane is one more controller in the caches (thesis-ch2,
#: 2 MB L2: median step 8.2 us with 16 lanes, 9.5 us with 32, 11.6 us with 64).
DEFAULT_LANES = 16


_SOURCE_CODE = {s: i for i, s in enumerate(Source)}
_SOURCE_NAMES = np.array([s.value for s in Source], dtype="<U8")


class _Draws:
    """The draws of up to ``count`` episodes: link patterns ``(count, steps)``, ``w``
    ``(count, steps, n)`` and ``v`` ``(count, steps, p)``."""

    def __init__(self, count: int, steps: int, n: int, p: int) -> None:
        self.s_ok = np.ones((count, steps), dtype=bool)
        self.a_ok = np.ones((count, steps), dtype=bool)
        self.w = np.zeros((count, steps, n))
        self.v = np.zeros((count, steps, p))


class _Lane:
    """One lane: a controller, its actuator buffer and their bound methods."""

    def __init__(self, ctrl: MPCController, buffer: Any) -> None:
        self.ctrl, self.buffer = ctrl, buffer
        self.step, self.applied, self.buf_step = ctrl.step, ctrl.applied, buffer.step


class _Scratch:
    """The state slabs of one block, ``(steps[+1], lanes, .)``, and a view of each
    lane's row at each step, made once (the hot loop indexes Python lists of views
    instead of slicing arrays)."""

    def __init__(self, steps: int, lanes: int, n: int, m: int, p: int) -> None:
        self.steps = steps
        self.x = np.zeros((steps + 1, lanes, n))
        self.xhat = np.zeros((steps + 1, lanes, n))
        self.xbar = np.zeros((steps, lanes, n))
        self.u = np.zeros((steps, lanes, m))
        self.y = np.zeros((steps, lanes, p))
        self.tmp_n = np.zeros((lanes, n))
        self.tmp_p = np.zeros((lanes, p))
        self.x_rows = [list(s) for s in self.x]
        self.xhat_rows = [list(s) for s in self.xhat]
        self.xbar_rows = [list(s) for s in self.xbar]
        self.u_rows = [list(s) for s in self.u]
        self.y_rows = [list(s) for s in self.y]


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
