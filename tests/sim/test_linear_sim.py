"""Closed-loop simulation: the thesis' guarantees checked on recorded episodes.

Every guarantee is recomputed here from ``episodes.nc`` with the design's sets (not from
the summary): x ∈ X, u ∈ U, e = x - x̂ ∈ E, x̂ - x̄ ∈ S (x - x̄ ∈ Z for tube MPC), every
OCP feasible. Membership uses the QP solver's feasibility tolerance 1e-6.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import xarray as xr
from shared_scenarios import GAINS, SECOND

from lossympc.control.design import design_from_scenario
from lossympc.network.channels import respects_bounds
from lossympc.scenarios import load_scenario
from lossympc.sets.polytope import Polytope
from lossympc.sim import load_results, simulate, simulate_episode
from lossympc.sim.linear import EpisodeRunner, SetSampler, SimulationError, episode_rngs
from lossympc.sim.results import EPISODES_FILE, SUMMARY_FILE, summarize

TOL = 1e-6


@pytest.fixture(scope="module")
def thesis():
    sc = load_scenario("thesis-ch2", GAINS)
    return sc, design_from_scenario(sc)


@pytest.fixture(scope="module")
def thesis_run(thesis, tmp_path_factory):
    sc, d = thesis
    out = tmp_path_factory.mktemp("thesis")
    simulate(sc, 200, 11, out, design=d)
    return out


def _inside(P: Polytope, pts: np.ndarray) -> np.ndarray:
    return np.all(pts @ P.A.T <= P.b + TOL, axis=-1)


def check_guarantees(ds: xr.Dataset, d, tau_T_sensor, tau_T_actuator) -> None:
    """Recompute every guarantee of Theorems 2-5 from the stored episodes."""
    x = np.concatenate([ds.x.values, ds.x_final.values[:, None]], axis=1)
    xh = np.concatenate([ds.xhat.values, ds.xhat_final.values[:, None]], axis=1)
    assert ds.feasible.values.all(), "an OCP was infeasible"
    assert _inside(d.X, x).all(), "state constraint broken"
    assert _inside(d.U, ds.u.values).all(), "input constraint broken"
    E, S = d.sets["E"].set, d.sets["S"].set
    bad = ~_inside(E, x - xh)
    assert not bad.any(), f"estimation error left E at (episode, k) {np.argwhere(bad)[:5]}"
    dev = ds.xhat.values - ds.xbar.values
    bad = ~_inside(S, dev)
    assert not bad.any(), f"x̂ - x̄ left S at (episode, k) {np.argwhere(bad)[:5]}"
    # the dropouts were random, admissible, and exercised the buffer
    for yr, ur in zip(ds.y_received.values, ds.u_received.values, strict=True):
        assert respects_bounds(yr, *tau_T_sensor)
        assert respects_bounds(ur, *tau_T_actuator)
    assert (~ds.y_received.values).mean() > 0.2 and (~ds.u_received.values).mean() > 0.2
    src = ds.u_source.values
    assert (src == "buffer").any() and set(np.unique(src)) <= {"new", "buffer", "terminal"}
    # where the C-A packet arrived, the active plan is the new one and x̄ is its x̄0
    assert np.all((src == "new") == ds.u_received.values)


def test_thesis_ch2_guarantees_over_200_episodes(thesis, thesis_run):
    sc, d = thesis
    ds = xr.load_dataset(thesis_run / EPISODES_FILE, engine="h5netcdf")
    main = {d: ds.sizes[d] for d in ("episode", "k", "state", "input", "output")}
    assert main == {"episode": 200, "k": 50, "state": 2, "input": 1, "output": 1}
    check_guarantees(ds, d, (2, 3), (2, 3))


def test_second_system_other_dropout_bounds(tmp_path):
    path = tmp_path / "second.toml"
    path.write_text(SECOND)
    sc = load_scenario(path)
    d = design_from_scenario(sc)
    assert d.info["x0_feasible"]
    assert d.info["sensor_bounds"] == [3, 2] and d.info["actuator_bounds"] == [1, 4]
    ds, summary = simulate(sc, 200, None, tmp_path / "out", design=d)
    ds = xr.load_dataset(tmp_path / "out" / EPISODES_FILE, engine="h5netcdf")
    assert ds.attrs["seed"] == 7 and ds.attrs["disturbance"] == "worst"
    check_guarantees(ds, d, (3, 2), (1, 4))
    assert (summary.dev_outside_S == 0).all() and (summary.error_outside_E == 0).all()


def test_mayne2005_tube_keeps_constraints():
    sc = load_scenario("mayne2005-tube")
    d = design_from_scenario(sc)
    Z = d.sets["Z"].set
    for rule in ("uniform", "worst"):
        sc = load_scenario("mayne2005-tube", (f'simulation.disturbance="{rule}"',))
        ds, summary = simulate(sc, 50, 3, None, design=d)
        x = np.concatenate([ds.x.values, ds.x_final.values[:, None]], axis=1)
        assert ds.feasible.values.all()
        assert _inside(d.X, x).all() and _inside(d.U, ds.u.values).all()
        assert x[..., 1].max() <= 2.0 + TOL  # the paper's constraint x2 <= 2
        assert _inside(Z, ds.x.values - ds.xbar.values).all()  # x - x̄ ∈ Z (3.23b)
        np.testing.assert_array_equal(ds.xhat.values, ds.x.values)  # state feedback
        assert (summary.dev_outside_S == 0).all() and summary.error_outside_E.isna().all()
        assert summary.converged.all()


def test_nominal_from_scenario():
    sc = load_scenario("thesis-ch2", ("scheme=nominal",))
    d = design_from_scenario(sc)
    ds, summary = simulate(sc, 20, 0, None, design=d)
    assert ds.attrs["scheme"] == "nominal" and ds.feasible.values.all()
    rec = ds.y_received.values
    np.testing.assert_array_equal(ds.xhat.values[rec], ds.x.values[rec])  # y = x received
    new = ds.u_source.values == "new"
    np.testing.assert_allclose(ds.xbar.values[new], ds.xhat.values[new])  # x̄0 = x̂ (3.19)
    assert summary.dev_outside_S.isna().all() and summary.converged.isna().all()
    assert (summary.max_state_excess <= TOL).all() and (summary.max_input_excess <= TOL).all()


def test_output_feedback_tube_group_b():
    sc = load_scenario("thesis-ch2-groupB")
    d = design_from_scenario(sc)
    ds, summary = simulate(sc, 20, 0, None, design=d)
    assert ds.attrs["scheme"] == "output-feedback-tube"
    assert ds.y_received.values.all()  # no S-C dropouts in Group B
    src = ds.u_source.values
    assert set(np.unique(src)) == {"new", "zero"}
    assert np.all(ds.u.values[src == "zero"] == 0.0)  # no compensation on C-A loss
    assert ds.feasible.values.all()
    x = np.concatenate([ds.x.values, ds.x_final.values[:, None]], axis=1)
    assert _inside(d.X, x).all() and _inside(d.U, ds.u.values).all()
    # x̂ - x̄0 ∈ S at every step: the tube OCP re-solves with x̄0 free
    assert _inside(d.sets["S"].set, ds.xhat.values - ds.xbar.values).all()


def test_episode_depends_only_on_seed_and_index(thesis):
    sc, d = thesis
    ds3, _ = simulate(sc, 3, 5, None, design=d)
    ds5, _ = simulate(sc, 5, 5, None, design=d)
    skip = {"solve_time", "step_time"}
    for name in ds3.data_vars:
        if name in skip:
            continue
        if "episode" in ds3[name].dims:
            np.testing.assert_array_equal(ds3[name].values, ds5[name].values[:3], err_msg=name)
        else:  # the design's sets: the same design, the same arrays
            np.testing.assert_array_equal(ds3[name].values, ds5[name].values, err_msg=name)
    one = simulate_episode(sc, d, seed=5, episode=4)
    np.testing.assert_array_equal(one["x"], ds5.x.values[4])
    np.testing.assert_array_equal(one["u_received"], ds5.u_received.values[4])
    other = simulate_episode(sc, d, seed=6, episode=4)
    assert not np.array_equal(other["x"], one["x"])


def test_streams_are_independent_and_reproducible():
    a, b = episode_rngs(3, 1), episode_rngs(3, 1)
    assert list(a) == ["sensor", "actuator", "w", "v"]
    draws = {k: g.random(4) for k, g in a.items()}
    for k, g in b.items():
        np.testing.assert_array_equal(draws[k], g.random(4))
    assert len({tuple(v) for v in draws.values()}) == 4
    with pytest.raises(SimulationError, match="seed"):
        episode_rngs(-1, 0)


def test_set_sampler_uniform_worst_and_polytope():
    rng = np.random.default_rng(0)
    box = Polytope.from_box([-1.0, 0.0], [1.0, 2.0])
    s = SetSampler.from_polytope(box, "uniform")
    assert s.is_box
    pts = s.sample(rng, 2000)
    assert pts.shape == (2000, 2) and _inside(box, pts).all()
    np.testing.assert_allclose(pts.mean(axis=0), [0.0, 1.0], atol=0.06)
    tri = Polytope.from_vertices([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    s = SetSampler.from_polytope(tri, "uniform")
    assert not s.is_box
    pts = s.sample(rng, 500)
    assert pts.shape == (500, 2) and _inside(tri, pts).all()
    np.testing.assert_allclose(pts.mean(axis=0), [1 / 3, 1 / 3], atol=0.04)
    s = SetSampler.from_polytope(tri, "worst")
    pts = s.sample(rng, 300)
    verts = {tuple(v) for v in np.round(tri.vertices, 12)}
    assert {tuple(p) for p in np.round(pts, 12)} == verts
    flat = Polytope.from_vertices([[0.0, 0.0], [1.0, 1.0]])
    with pytest.raises(SimulationError, match="flat"):
        SetSampler.from_polytope(flat, "uniform")


def test_results_round_trip_and_summary(thesis, thesis_run):
    sc, d = thesis
    ds, summary = load_results(thesis_run)
    assert sorted(p.name for p in Path(thesis_run).iterdir()) == [EPISODES_FILE, SUMMARY_FILE]
    assert ds.attrs["scenario"] == "thesis-ch2" and ds.attrs["seed"] == 11
    assert ds.attrs["scheme"] == "dropout-output-feedback"
    np.testing.assert_allclose(json.loads(ds.attrs["K"]), d.K)
    assert ds.u_source.dtype.kind == "U" and ds.y_received.dtype == bool
    pd.testing.assert_frame_equal(summary, summarize(ds))
    assert list(summary.columns) == [
        "episode", "seed", "sensor_drop_rate", "actuator_drop_rate", "max_state_excess",
        "max_input_excess", "infeasible_steps", "error_outside_E", "dev_outside_S",
        "buffered_steps", "dev_outside_S_buffered", "cost", "final_distance", "converged",
    ]  # fmt: skip
    assert len(summary) == 200 and (summary.seed == 11).all()
    assert (summary.max_state_excess == 0).all() and (summary.infeasible_steps == 0).all()
    assert (summary.error_outside_E == 0).all() and (summary.dev_outside_S == 0).all()
    np.testing.assert_allclose(summary.sensor_drop_rate, 1 - ds.y_received.values.mean(axis=1))
    ep0 = ds.isel(episode=0)
    cost = sum(x @ sc.Q @ x for x in ep0.x.values) + sum(u @ sc.R @ u for u in ep0.u.values)
    assert summary.cost[0] == pytest.approx(cost)


def test_summary_counts_violations(thesis, thesis_run):
    ds, _ = load_results(thesis_run)
    ds = ds.isel(episode=slice(0, 2)).copy(deep=True)
    x = ds.x.values
    x[0, 3] = [3.5, 0.0]  # outside X by 3.5 - sqrt(10), and e outside E
    ds["x"] = (ds.x.dims, x)
    xbar = ds.xbar.values
    xbar[1, 5] += 5.0
    ds["xbar"] = (ds.xbar.dims, xbar)
    s = summarize(ds)
    assert s.max_state_excess[0] == pytest.approx(3.5 - 3.1622776602)
    assert s.error_outside_E[0] == 1 and s.error_outside_E[1] == 0
    assert s.dev_outside_S[0] == 0 and s.dev_outside_S[1] == 1


def test_atomic_write_leaves_nothing_on_error(thesis, tmp_path, monkeypatch):
    sc, d = thesis
    out = tmp_path / "res"

    def boom(*a, **k):
        raise OSError("disk full")

    import pyarrow.parquet

    monkeypatch.setattr(pyarrow.parquet, "write_table", boom)  # the summary, written second
    with pytest.raises(OSError, match="disk full"):
        simulate(sc, 2, 0, out, design=d)
    assert list(out.iterdir()) == []


def test_infeasible_first_ocp_raises(thesis):
    sc, d = thesis
    bad = load_scenario("thesis-ch2", (*GAINS, "simulation.x0=[3.0, 3.0]"))
    with pytest.raises(SimulationError, match="first OCP"):
        simulate(bad, 1, 0, None, design=design_from_scenario(bad))
    # a design whose certificate says x0 is feasible, run from an infeasible start, too
    runner = EpisodeRunner(bad, d)
    from lossympc.sim.linear import check_initial_feasibility

    with pytest.raises(SimulationError, match="infeasible"):
        check_initial_feasibility(runner)


def test_leading_actuator_loss_and_trace_channels(thesis):
    """A trace channel replays its pattern; before the first packet the actuator applies 0."""
    sc, d = thesis  # the trace [0, 1, 1] repeated respects (tau, T) = (2, 3): d stays valid
    tr = load_scenario(
        "thesis-ch2",
        (*GAINS, 'network.actuator={model="trace", values=[0, 1, 1]}', "simulation.steps=12"),
    )
    ds, summary = simulate(tr, 2, 0, None, design=d)
    np.testing.assert_array_equal(ds.u_received.values[0], np.resize([False, True, True], 12))
    src = ds.u_source.values[0]
    assert src[0] == "none" and np.all(ds.u.values[0, 0] == 0.0)
    assert set(src[1:]) == {"new", "buffer"}
    # no plan applied yet: x̄ is the controller's current solution, inside the tube
    assert np.isfinite(ds.xbar.values[0, 0]).all()
    assert (summary.dev_outside_S == 0).all() and (summary.infeasible_steps == 0).all()


def test_a_design_for_another_plant_is_refused(thesis):
    """A runner whose scenario and design disagree in a dimension names it (before, the
    Python loop broadcast a wrong-sized start or sensor silently, or failed in NumPy)."""
    import dataclasses

    sc, d = thesis
    four = dataclasses.replace(sc, A=np.eye(4), B=np.ones((4, 1)), C=np.ones((1, 4)),
                               x0=np.zeros(4), e0=np.zeros(4),
                               W=Polytope.from_box(-np.ones(4), np.ones(4)))  # fmt: skip
    with pytest.raises(SimulationError, match="design is for a plant of 2 states and 1 "
                                              "inputs; the scenario's has 4 and 1"):  # fmt: skip
        EpisodeRunner(four, d)
    with pytest.raises(SimulationError, match=r"x0 has shape \(3,\); the plant has 2"):
        EpisodeRunner(dataclasses.replace(sc, x0=np.zeros(3)), d)
    with pytest.raises(SimulationError, match=r"system.C has shape \(1, 3\)"):
        EpisodeRunner(dataclasses.replace(sc, C=np.ones((1, 3))), d)
    with pytest.raises(SimulationError, match=r"system.A has shape \(2, 3\)"):
        EpisodeRunner(dataclasses.replace(sc, A=np.ones((2, 3))), d)
    with pytest.raises(SimulationError, match="sets.W is a set in 1 dimensions; it must have 2"):
        EpisodeRunner(dataclasses.replace(sc, W=Polytope.from_box([-1.0], [1.0])), d)
    EpisodeRunner(sc, d)  # the scenario it was designed for
