"""The compiled episode loop (lossympc.sim.compiled_loop) gives, bit for bit, what the
Python loop gives, and what the independent plain loop of test_lockstep gives; the runner
falls back to the Python loop wherever the compiled one does not apply.

The cases cover every branch of the kernel: the four schemes (tube and fixed initial
state, with and without the observer), every buffer source (new, buffer, terminal law
within and beyond the horizon, zero, none), DAQP infeasibility and theta-only
infeasibility, several outputs and inputs (the coupled 4-state plant), other channel
models and ball noise. A difference in any recorded array (the timings aside) fails."""

from __future__ import annotations

import contextlib
import ctypes as C
import dataclasses

import numpy as np
import pytest
from shared_scenarios import GAINS
from test_lockstep import CASES, assert_same, reference_episode

from lossympc.control.controllers import make_controller
from lossympc.control.qp import ControlError
from lossympc.sim import compiled_loop
from lossympc.sim.campaign import load_problem
from lossympc.sim.linear import EpisodeRunner, SimulationError

pytest.importorskip("numba")

TIMINGS = ("solve_time", "step_time")


def _problem(overrides, design_overrides=None):
    design = load_problem("thesis-ch2", [*GAINS, *(design_overrides or overrides)]).design()
    return load_problem("thesis-ch2", [*GAINS, *overrides]).scenario, design


def _wild_nominal():
    """Conventional MPC (x̄_0 = x̂: theta-only rows) on its design, simulated with worst-case
    disturbances 400 times W and Bernoulli links: x̂ outside X̄ (theta-only infeasible),
    DAQP infeasible, no packet yet at the start ("none"), the terminal law."""
    wide = "sets.W={lower=[-0.4, -0.4], upper=[0.4, 0.4]}"
    links = ["network.actuator={model='bernoulli', p=0.5}",
             "network.sensor={model='bernoulli', p=0.3}"]  # fmt: skip
    return _problem(["scheme=nominal", wide, "simulation.disturbance='worst'", *links],
                    ["scheme=nominal"])  # fmt: skip


def _one_state_two_inputs():
    """n = 1, m = 2 (the second input does nothing, K = [k, -0]), N = 2, Bernoulli links:
    the terminal law u = K x is a single-column product, whose -0.0 entries NumPy writes
    as +0.0 (an axpy into zeros); the comparison is bit for bit."""
    from lossympc.control.design import design_from_scenario
    from lossympc.models.lti import dlqr
    from lossympc.scenarios import scenario_from_arrays

    A, B = np.array([[1.1]]), np.array([[1.0, 0.0]])
    Q, R = np.eye(1), np.eye(2)
    sc = scenario_from_arrays(
        A, B, None, scheme="tube", W=([-1e-2], [1e-2]), X=([-3.0], [3.0]),
        U=([-2.0, -2.0], [2.0, 2.0]), Q=Q, R=R, N=2, K=dlqr(A, B, Q, R)[0], x0=[-0.5],
        steps=20, sensor={"model": "bernoulli", "p": 0.4},
        actuator={"model": "bernoulli", "p": 0.4},
    )  # fmt: skip
    return sc, design_from_scenario(sc)


ALL_CASES = {
    "one-state-two-inputs": _one_state_two_inputs,
    **CASES,
    "nominal-wild": _wild_nominal,
    "nominal": lambda: _problem(["scheme=nominal"]),
    "tube": lambda: _problem(["scheme=tube"]),
    "output-feedback-tube": lambda: _problem(["scheme=output-feedback-tube"]),
}


@pytest.fixture(scope="module", params=sorted(ALL_CASES))
def case(request):
    sc, design = ALL_CASES[request.param]()
    return request.param, sc, design


def _run(sc, design, engine, monkeypatch, episodes=range(24), seed=1, lanes=None):
    monkeypatch.setenv("LOSSYMPC_ENGINE", engine)
    runner = EpisodeRunner(sc, design, lanes=lanes)
    out = runner.run_many(seed, list(episodes))
    return runner, out


def _assert_bits(got, want, context):
    """Every record but the timings: same dtype and shape, floats bit for bit (a -0.0
    against a +0.0, or another NaN, fails: ``assert_array_equal`` would not see them)."""
    assert sorted(got) == sorted(want), context
    for key, value in want.items():
        if key in TIMINGS:
            continue
        assert got[key].dtype == value.dtype and got[key].shape == value.shape, (context, key)
        if value.dtype == np.float64:
            np.testing.assert_array_equal(got[key].view(np.uint64), value.view(np.uint64),
                                          err_msg=f"{context}: {key}")  # fmt: skip
        else:
            np.testing.assert_array_equal(got[key], value, err_msg=f"{context}: {key}")


#: what each case must reach, so that the comparison covers every branch of the kernel
MUST_REACH = {
    "nominal-wild": {"none", "terminal", "infeasible", "infeasible (theta-only constraint)"},
    "output-feedback-tube": {"zero"},
    "tube-state-feedback": {"terminal", "infeasible"},
    "thesis-ch2-infeasible": {"terminal", "infeasible"},
    "coupled-4-state": {"buffer", "terminal", "infeasible"},
    "one-state-two-inputs": {"none", "terminal"},
}


def test_one_runner_called_again_gives_the_same_as_python(monkeypatch):
    """One runner's kernel buffers are reused from call to call (the DAQP workspace, the
    estimate and plan slots): calls of other sizes, other steps, an empty call and ``run``
    after ``run_many`` on one runner match the Python loop."""
    sc, design = CASES["coupled-4-state"]()
    calls = [(1, list(range(10)), None), (2, [7, 2, 2, 0], 5), (3, [3], 1), (4, [0, 1], 0),
             (5, [], None), (1, [9, 4], None)]  # fmt: skip
    results = {}
    for engine in ("python", "auto"):
        monkeypatch.setenv("LOSSYMPC_ENGINE", engine)
        runner = EpisodeRunner(sc, design)
        results[engine] = [runner.run_many(seed, eps, steps) for seed, eps, steps in calls]
        results[engine].append({k: np.asarray(v) for k, v in runner.run(6, 3).items()
                                if k not in ("seed", "episode")})  # fmt: skip
    for i, (got, want) in enumerate(zip(results["auto"], results["python"], strict=True)):
        _assert_bits(got, want, f"call {i}")


def test_a_design_for_other_outputs_is_refused(monkeypatch):
    """A design made for another sensor (2 outputs) with a scenario measuring 1: refused
    when the runner is built (the Python loop broadcast it silently; the kernel, which
    addresses the arrays by pointer, read and wrote past their ends before it was kept
    from running)."""
    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = CASES["coupled-4-state"]()
    one = dataclasses.replace(sc, C=sc.C[:1], V=_first_coordinate(sc.V))
    with pytest.raises(SimulationError, match="observer reads 2 outputs.*gives 1"):
        EpisodeRunner(one, design)


def test_the_kernel_keeps_off_a_lane_0_controller_of_another_plant(monkeypatch):
    """The kernel's own guard (``_fits``), for lane 0's controller replaced after the
    build check by one designed for another plant (2 states against the runner's 4): the
    compiled loop is not built (it would address the runner's arrays with the wrong
    sizes), the Python loop runs instead."""
    from lossympc.sim.linear import _Lane

    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = CASES["coupled-4-state"]()
    runner = EpisodeRunner(sc, design)
    assert compiled_loop.build(runner) is not None
    sc2, design2 = CASES["thesis-ch2"]()
    other = make_controller(design2, sc2)
    runner._lanes[0] = _Lane(other, other.make_buffer())
    assert compiled_loop.build(runner) is None
    with contextlib.suppress(ValueError, ControlError):
        runner.run_many(0, [0, 1])
    assert runner.engine == "python"


_FIXED = ("A", "B", "C", "x0", "e0", "xhat0")


def test_the_plant_and_start_are_fixed_when_the_runner_is_built(monkeypatch):
    """Both loops copy A, B, C, x0, e0, x̂0 when they are built, so the runner refuses a
    new one (an AttributeError naming the fix) and an edit in place (read-only arrays);
    the scenario's own arrays are copied, not frozen; results after the refused attempts
    are those of a fresh runner. Before, replacing ``runner.A`` was silently ignored by
    both loops, and a replaced ``x0`` was broadcast by the Python loop but refused by the
    compiled one."""
    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = CASES["coupled-4-state"]()  # (a loaded scenario's arrays are read-only)
    sc = dataclasses.replace(sc, **{k: np.array(getattr(sc, k)) for k in ("A", "B", "C", "x0")})
    runner = EpisodeRunner(sc, design)
    want = EpisodeRunner(sc, design).run_many(3, range(5))
    for name in _FIXED:
        value = getattr(runner, name)
        with pytest.raises(AttributeError, match=rf"EpisodeRunner\.{name} is fixed.*another"):
            setattr(runner, name, value * 2.0)
        with pytest.raises(ValueError, match="read-only"):
            value[...] = 0.0
    for k in ("A", "B", "C", "x0"):  # the caller's arrays: still writeable, not shared
        assert getattr(sc, k).flags.writeable and not np.shares_memory(getattr(sc, k),
                                                                       getattr(runner, k)), k
    np.testing.assert_array_equal(runner.xhat0, np.asarray(sc.x0) - runner.e0)
    got = runner.run_many(3, range(5))
    assert runner.engine == "compiled"
    _assert_bits(got, want, "after the refused replacements")


def test_a_channel_replaced_after_a_run_is_used(monkeypatch):
    """The compiled parts are rebuilt when a channel they copied is replaced (before, the
    draws kept the first channel's parameters while the Python loop read the new one)."""
    from lossympc.network.channels import Bernoulli

    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = CASES["thesis-ch2"]()  # its draws are compiled
    runner = EpisodeRunner(sc, design)
    first = runner.run_many(2, range(6))
    assert runner._cdraws is not None
    runner.sensor = Bernoulli(0.3)
    got = runner.run_many(2, range(6))
    assert runner.engine == "compiled" and runner._cdraws is not None
    fresh = EpisodeRunner(sc, design)
    fresh.sensor = Bernoulli(0.3)
    want = fresh.run_many(2, range(6))
    _assert_bits(got, want, "replaced sensor")
    assert not np.array_equal(got["y_received"], first["y_received"])


def test_compiled_equals_python_bit_for_bit(case, monkeypatch):
    name, sc, design = case
    # the Python loop in lock-step on 8 lanes (array arithmetic), 24 episodes
    py_runner, py = _run(sc, design, "python", monkeypatch, lanes=8)
    runner, got = _run(sc, design, "auto", monkeypatch)
    assert (py_runner.engine, runner.engine) == ("python", "compiled"), name
    assert len(py_runner._lanes) == 8
    _assert_bits(got, py, name)
    seen = set(got["u_source"].ravel().tolist()) | set(got["status"].ravel().tolist())
    assert MUST_REACH.get(name, {"new", "optimal"}) <= seen, name
    assert np.all(got["step_time"] > 0) and np.all(got["solve_time"] > 0)
    assert np.all(got["solve_time"] <= got["step_time"])


def test_terminal_law_beyond_the_horizon_is_compared():
    """The tube case's C-A losses (T = 12) outlast its horizon: the buffer's and the
    controller's Phi_K recursions (p > N) run, and match (previous test)."""
    sc, design = CASES["tube-state-feedback"]()
    out = EpisodeRunner(sc, design).run_many(1, range(24))
    src = out["u_source"]
    run = np.zeros(src.shape[0], dtype=int)
    longest = 0
    for k in range(src.shape[1]):
        run = np.where(src[:, k] == "terminal", run + 1, 0)
        longest = max(longest, int(run.max()))
    assert longest >= 2  # terminal at p = N and at p = N + 1 (Phi_K once)


def test_compiled_equals_the_independent_plain_loop(case, monkeypatch):
    """Against test_lockstep's reference, which shares no code with either loop."""
    name, sc, design = case
    runner, got = _run(sc, design, "auto", monkeypatch, episodes=[0, 5, 3], seed=11)
    assert runner.engine == "compiled"
    for row, e in enumerate([0, 5, 3]):
        assert_same({k: v[row] for k, v in got.items()}, reference_episode(runner, 11, e),
                    f"{name} episode {e}")  # fmt: skip


def test_engine_python_keeps_the_interpreted_loop(monkeypatch):
    """100 episodes: the Python loop runs them on two lanes (64 a lane), the compiled loop
    on lane 0 alone."""
    sc, design = _problem([])
    runner, _ = _run(sc, design, "python", monkeypatch, episodes=range(100))
    assert runner.engine == "python" and len(runner._lanes) > 1
    runner, _ = _run(sc, design, "auto", monkeypatch, episodes=range(100))
    assert runner.engine == "compiled"
    assert len(runner._lanes) == 1  # the compiled loop builds no extra lanes


def test_the_kernel_records_the_codes_it_is_given_at_run_time(monkeypatch):
    """The status and source codes reach the kernel at run time (Numba's disk cache is
    keyed to the kernel's file and freezes the globals it read): with another theta code,
    and the sources numbered backwards, the compiled loop still gives the Python loop's
    records bit for bit, on a case with theta-only infeasible steps and every source.
    A kernel that kept its own copies would record the old codes, read as other names."""
    from lossympc.network.buffer import Source
    from lossympc.sim import linear

    cases = {"nominal-wild": _wild_nominal(), "output-feedback-tube": ALL_CASES[
        "output-feedback-tube"]()}  # the second one applies zero inputs on losses
    wants = {name: _run(sc, design, "python", monkeypatch)[1]
             for name, (sc, design) in cases.items()}  # fmt: skip
    assert (wants["nominal-wild"]["status"] == "infeasible (theta-only constraint)").any()
    reached = set().union(*(set(w["u_source"].ravel()) for w in wants.values()))
    assert reached == {s.value for s in Source}  # every source code is recorded somewhere
    members = list(Source)
    monkeypatch.setattr(compiled_loop, "THETA_CODE", compiled_loop.THETA_CODE + 7)
    monkeypatch.setattr(linear, "_SOURCE_CODE", {s: len(members) - 1 - i
                                                 for i, s in enumerate(members)})  # fmt: skip
    monkeypatch.setattr(linear, "_SOURCE_NAMES",
                        np.array([s.value for s in reversed(members)], dtype="<U8"))  # fmt: skip
    for name, (sc, design) in cases.items():
        runner, got = _run(sc, design, "auto", monkeypatch)
        assert runner.engine == "compiled", name
        _assert_bits(got, wants[name], f"{name}: codes given at run time")


def test_runners_the_kernel_does_not_cover_keep_the_python_loop(monkeypatch):
    """A custom factory, a given controller, OSQP: the Python loop, the same results."""
    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = _problem([])
    want = EpisodeRunner(sc, design).run_many(2, [0, 1])
    for runner in (
        EpisodeRunner(sc, design, lambda d, s: make_controller(d, s)),
        EpisodeRunner(sc, design, controller=make_controller(design, sc)),
    ):
        got = runner.run_many(2, [0, 1])
        assert runner.engine == "python"
        for key, value in want.items():
            if key not in TIMINGS:
                np.testing.assert_array_equal(got[key], value, err_msg=key)
    osqp = EpisodeRunner(sc, design, lambda d, s: make_controller(d, s, solver="osqp"))
    osqp.run_many(2, [0])
    assert osqp.engine == "python"


def test_each_check_of_build_alone_keeps_the_python_loop(monkeypatch):
    """Each of build()'s checks on its own, on a runner of the default factory that would
    compile otherwise: an OSQP controller on lane 0, a DAQP QP without its direct
    workspace, a QP whose solve is not the direct DAQP one, an actuator buffer of another
    horizon or type. Each case fails with its check removed (the OSQP one is caught by
    the solve check too)."""
    from lossympc.network.buffer import ActuatorBuffer
    from lossympc.sim.linear import _Lane

    monkeypatch.setenv("LOSSYMPC_ENGINE", "auto")
    sc, design = _problem([])

    def fresh() -> EpisodeRunner:
        runner = EpisodeRunner(sc, design)
        assert compiled_loop.build(runner) is not None
        return runner

    runner = fresh()
    osqp = make_controller(design, sc, solver="osqp")
    runner._lanes[0] = _Lane(osqp, osqp.make_buffer())
    assert compiled_loop.build(runner) is None
    runner = fresh()  # the kernel would read a missing workspace's addresses
    monkeypatch.setattr(runner._lanes[0].ctrl.mpc.qp, "_direct", None)
    assert compiled_loop.build(runner) is None
    runner = fresh()
    qp = runner._lanes[0].ctrl.mpc.qp
    monkeypatch.setattr(qp, "solve_affine_into",
                        lambda *a, **k: qp._solve_affine_direct_into(*a, **k))
    assert compiled_loop.build(runner) is None
    runner = fresh()
    runner._lanes[0].buffer.horizon += 1
    assert compiled_loop.build(runner) is None

    class OtherBuffer(ActuatorBuffer):
        pass

    runner = fresh()
    lane = runner._lanes[0]
    other = OtherBuffer.__new__(OtherBuffer)
    other.__dict__.update(lane.buffer.__dict__)
    runner._lanes[0] = _Lane(lane.ctrl, other)
    assert compiled_loop.build(runner) is None


def test_a_product_that_differs_from_numpy_keeps_the_python_loop(monkeypatch):
    """build() checks each matrix product against NumPy: a gemv that sums in another
    order (a C callback here) differs in the last bits, and the runner keeps Python."""
    kernel, fns = compiled_loop._numba()

    @C.CFUNCTYPE(None, C.c_int, C.c_int, C.c_int64, C.c_int64, C.c_double, C.c_void_p,
                 C.c_int64, C.c_void_p, C.c_int64, C.c_double, C.c_void_p, C.c_int64)
    def reversed_gemv(order, trans, r, c, alpha, a, lda, x, incx, beta, y, incy):  # noqa: ARG001
        A = np.ctypeslib.as_array(C.cast(a, C.POINTER(C.c_double)), (r, c))
        xv = np.ctypeslib.as_array(C.cast(x, C.POINTER(C.c_double)), (c,))
        yv = np.ctypeslib.as_array(C.cast(y, C.POINTER(C.c_double)), (r,))
        for i in range(r):
            acc = 0.0
            for j in reversed(range(c)):
                acc += A[i, j] * xv[j]
            yv[i] = acc

    fake = list(fns)
    fake[2] = C.cast(reversed_gemv, C.c_void_p).value
    monkeypatch.setattr(compiled_loop, "_numba", lambda: (kernel, tuple(fake)))
    sc, design = _problem([])
    runner, _ = _run(sc, design, "auto", monkeypatch, episodes=[0])
    assert runner.engine == "python"


def test_a_non_finite_estimate_raises_as_in_python(monkeypatch):
    """A NaN disturbance makes x̂ NaN: both loops raise the same ControlError."""
    sc, design = _problem([])
    messages = []
    for engine in ("python", "auto"):
        monkeypatch.setenv("LOSSYMPC_ENGINE", engine)
        runner = EpisodeRunner(sc, design)
        draws = runner._draws

        def poisoned(start, count, steps, draws=draws):
            dr = draws(start, count, steps)
            dr.w[:count, 3] = np.nan
            return dr

        monkeypatch.setattr(runner, "_draws", poisoned)
        with pytest.raises(ControlError) as info:
            runner.run_many(0, [0, 1])
        messages.append(str(info.value))
    assert messages[0] == messages[1]


def _first_coordinate(V):
    """The first coordinate of a box polytope (its projection)."""
    from lossympc.sets.polytope import Polytope

    lo, hi = (np.asarray(v)[:1] for v in V.bounding_box())
    return Polytope.from_box(lo, hi)



def _status_names_by_sort(codes):
    """The plain way: every distinct code named once, by a sort."""
    from lossympc.control.qp import _STATUS_THETA, daqp_status

    uniq, inv = np.unique(codes, return_inverse=True)
    names = [_STATUS_THETA if c == compiled_loop.THETA_CODE else daqp_status(int(c))
             for c in uniq]  # fmt: skip
    return np.array(names, dtype=str)[inv.reshape(codes.shape)]


@pytest.mark.parametrize("pool", [[1], [1, 2, -1], [1, -6, 2, -3], [1, -2, "theta"],
                                  ["theta"], [1, 700, -1], [5, 9]])  # fmt: skip
def test_status_names_from_the_table_equal_the_sorted_ones_width_included(pool):
    """The table lookup against the sort, strings and dtype (the width is the longest status
    present, so it must not grow with codes that did not occur); a spread over 64 codes
    takes the sort itself."""
    rng = np.random.default_rng(len(pool))
    values = np.array([compiled_loop.THETA_CODE if c == "theta" else c for c in pool],
                      dtype=np.int64)  # fmt: skip
    codes = values[rng.integers(0, len(values), size=(7, 11))]
    got = compiled_loop._status_names(codes.copy())
    want = _status_names_by_sort(codes)
    assert got.dtype == want.dtype and got.shape == codes.shape
    np.testing.assert_array_equal(got, want)
    empty = compiled_loop._status_names(np.empty((0, 11), dtype=np.int64))
    assert empty.shape == (0, 11)


def test_episode_indices_are_checked_at_once_or_one_by_one():
    from lossympc.sim.linear import SimulationError, _episode_list

    assert _episode_list(range(3, 7)) == [3, 4, 5, 6] and _episode_list(range(0)) == []
    assert _episode_list(np.array([4, 0, 2])) == [4, 0, 2]
    assert _episode_list([np.int32(2), 5]) == [2, 5]
    for bad, shown in ((range(-2, 3), "-2"), (np.array([3, -1]), "-1"), ([1, True], "True"),
                       ([1.0], "1.0"), (np.array([0.5]), "0.5")):  # fmt: skip
        with pytest.raises(SimulationError, match=f"episode must be an integer >= 0; .*{shown}"):
            _episode_list(bad)


@pytest.mark.parametrize("engine", ["auto", "python"])
def test_run_many_writes_into_given_arrays(engine, monkeypatch):
    """``run_many(out=...)``: the given arrays are written (rows of a larger array here)
    and returned, with the values of a call into new arrays; arrays of another shape,
    dtype or layout, or names that are no numeric record, are refused before any step."""
    from lossympc.sim.linear import _record_shapes

    monkeypatch.setenv("LOSSYMPC_ENGINE", engine)
    sc, design = CASES["coupled-4-state"]()
    runner = EpisodeRunner(sc, design)
    want = runner.run_many(3, range(2, 6))
    shapes = _record_shapes(8, runner.steps, runner.n, runner.m, runner.p)
    whole = {k: np.zeros(shape, dtype) for k, (shape, dtype) in shapes.items()}
    got = runner.run_many(3, range(2, 6), out={k: v[2:6] for k, v in whole.items()})
    assert runner.engine == ("compiled" if engine == "auto" else "python")
    for k, v in whole.items():
        assert np.shares_memory(got[k], v), k
        assert not v[:2].any() and not v[6:].any(), k
    _assert_bits(got, want, engine)
    bad = [({"x": whole["x"][2:5]}, "shape"),
           ({"x": whole["x"][2:6].astype(np.float32)}, "float64"),
           ({"u": whole["u"][2:6, ::-1]}, "C-contiguous"),
           ({"status": whole["x"][2:6]}, "not a numeric")]  # fmt: skip
    for out, match in bad:
        with pytest.raises(SimulationError, match=match):
            runner.run_many(3, range(2, 6), out=out)
