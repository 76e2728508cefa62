"""The results files describe themselves: ``episodes.nc`` read with plain xarray has a
``time`` coordinate in seconds (when the sampling period is known), named state / input /
output coordinates with units, the design's sets as H-representation arrays; every
``summary.parquet`` column carries its meaning and units; files round-trip; files of the
older layout (sets as JSON attributes) still read.

The system is 4-state, coupled, open-loop unstable, with two inputs and two outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import xarray as xr

from lossympc.control.design import design_from_scenario
from lossympc.models.lti import c2d_zoh, dlqr, dual_gain, spectral_radius
from lossympc.scenarios import load_scenario, scenario_from_arrays
from lossympc.sim import results as results_module
from lossympc.sim.linear import simulate
from lossympc.sim.results import (
    EPISODES_FILE,
    QUADROTOR_SUMMARY_COLUMNS,
    SUMMARY_COLUMNS,
    SUMMARY_FILE,
    load_results,
    set_from_attr,
    summarize,
    summary_columns,
    write_results,
)

DT = 0.1
DOCS = Path(__file__).resolve().parents[2] / "docs" / "results.md"


@pytest.fixture(scope="module")
def coupled():
    Ac = np.array([[0, 1, 0, 0], [0.5, -0.2, 0.3, 0], [0, 0, 0, 1], [0.2, 0, -1.0, -0.1]])
    Bc = np.array([[0, 0], [1, 0], [0, 0], [0.3, 1]])
    A, B = c2d_zoh(Ac, Bc, DT)
    assert spectral_radius(A) > 1  # open-loop unstable
    C = np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]])
    Q, R = np.eye(4), 0.1 * np.eye(2)
    w, v = 1e-3 * np.ones(4), 1e-3 * np.ones(2)
    link = {"model": "bounded", "tau": 1, "T": 1}
    sc = scenario_from_arrays(
        A, B, C, scheme="dropout-output-feedback", W=(-w, w), V=(-v, v),
        X=(-3 * np.ones(4), 3 * np.ones(4)), U=(-5 * np.ones(2), 5 * np.ones(2)), Q=Q, R=R,
        N=8, K=dlqr(A, B, Q, R)[0], L=dual_gain(A, C, np.eye(4), np.eye(2)),
        sensor=link, actuator=link, x0=[0.3, 0, -0.2, 0], steps=20, dt=DT,
    )  # fmt: skip
    return sc, design_from_scenario(sc)


@pytest.fixture(scope="module")
def written(coupled, tmp_path_factory):
    sc, d = coupled
    out = tmp_path_factory.mktemp("res") / "run"
    ds, summary = simulate(sc, 3, 1, out, design=d)
    return out, ds, summary


def test_plain_xarray_sees_time_in_seconds_and_named_states(written):
    out, _, _ = written
    with xr.open_dataset(out / EPISODES_FILE) as ds:  # no engine, no lossympc reader
        assert ds["time"].attrs["units"] == "s" and ds["time"].dims == ("k",)
        np.testing.assert_allclose(ds["time"].values, DT * np.arange(20))
        assert list(ds["state"].values) == ["x1", "x2", "x3", "x4"]
        assert list(ds["input"].values) == ["u1", "u2"]
        assert list(ds["output"].values) == ["y1", "y2"]
        assert list(ds["state_units"].values) == ["1"] * 4
        for name in ("x", "xhat", "xbar", "x_final", "u", "y", "solve_time"):
            assert ds[name].attrs["units"] and ds[name].attrs["long_name"], name
        assert ds["solve_time"].attrs["units"] == "s"
        assert ds.attrs["Conventions"].startswith("CF-") and ds.attrs["dt"] == DT
        assert not any(str(v).lstrip().startswith('{"A"') for v in ds.attrs.values())


def test_sets_are_arrays_equal_to_the_design(coupled, written):
    sc, d = coupled
    out, _, _ = written
    ds = xr.load_dataset(out / EPISODES_FILE)
    assert ds.attrs["sets"].split() == ["X", "U", "X_bar", "U_bar", *d.sets, "limit"]
    for name, P in [("X", sc.X), ("U", sc.U), ("X_bar", d.X_bar), ("U_bar", d.U_bar)] + [
        (k, inv.set) for k, inv in d.sets.items()
    ]:
        np.testing.assert_array_equal(ds[f"set_{name}_A"].values, P.A, err_msg=name)
        np.testing.assert_array_equal(ds[f"set_{name}_b"].values, P.b, err_msg=name)
    assert ds["set_U_A"].dims == ("set_U_facet", "input")
    assert ds["set_S_A"].dims == ("set_S_facet", "state")
    A, b = set_from_attr(ds, "tube")  # tube_name S
    np.testing.assert_array_equal(A, d.sets["S"].set.A)
    # the limit set bounds E + S: its offsets are the sum of both sets' support values
    H, h = set_from_attr(ds, "limit_set")
    np.testing.assert_allclose(h, d.sets["E"].set.support(H) + d.sets["S"].set.support(H))


def test_round_trip_and_summary_recomputed_from_the_file(written):
    out, ds, summary = written
    ds2, s2 = load_results(out)
    xr.testing.assert_identical(ds, ds2)
    pd.testing.assert_frame_equal(summary, s2)
    pd.testing.assert_frame_equal(summarize(ds2), summary)
    assert s2.attrs["columns"]["cost"]["units"] == "1"
    # written again from what was read: the same files' content
    again = out.parent / "again"
    write_results(again, ds2, s2)
    ds3, s3 = load_results(again)
    xr.testing.assert_identical(ds2, ds3)
    pd.testing.assert_frame_equal(s2, s3)


def test_summary_columns_documented_in_the_file_and_the_docs(written):
    out, _, summary = written
    cols = summary_columns(out / SUMMARY_FILE)
    assert set(cols) == set(summary.columns) == set(SUMMARY_COLUMNS)
    for c in ("cost", "converged"):
        assert cols[c]["description"] == SUMMARY_COLUMNS[c][0]
    field = pq.read_schema(out / SUMMARY_FILE).field("final_distance")
    assert field.metadata[b"units"] == b"state units"
    text = DOCS.read_text()
    for c in {*SUMMARY_COLUMNS, *QUADROTOR_SUMMARY_COLUMNS}:
        assert f"`{c}`" in text, c


def test_old_layout_with_json_sets_still_reads(written):
    """A file of the former layout: sets as JSON ``{"A", "b"}`` attributes, no arrays."""
    _, ds, summary = written
    old = ds.drop_vars([v for v in ds.data_vars if str(v).startswith("set_")])
    for attr, key in (("X", "X"), ("U", "U"), ("E", "E"), ("tube", "S"), ("limit_set", "limit")):
        A, b = ds[f"set_{key}_A"].values, ds[f"set_{key}_b"].values
        old.attrs[attr] = json.dumps({"A": A.tolist(), "b": b.tolist()})
    for name in ("X", "U", "E", "tube", "limit_set"):
        got, want = set_from_attr(old, name), set_from_attr(ds, name)
        np.testing.assert_array_equal(got[0], want[0])
        np.testing.assert_array_equal(got[1], want[1])
    pd.testing.assert_frame_equal(summarize(old), summary)


def test_toml_scenario_without_dt_keeps_steps_only(tmp_path):
    sc = load_scenario("mayne2005-tube")
    assert sc.dt is None
    ds, _ = simulate(sc, 1, 0, tmp_path / "m", design=design_from_scenario(sc))
    with xr.open_dataset(tmp_path / "m" / EPISODES_FILE) as f:
        assert "time" not in f.coords and f["k"].attrs["long_name"] == "step index"
        assert np.isnan(f.attrs["dt"]) and f.attrs["tube_name"] == "Z"
        assert list(f["state"].values) == [f"x{i + 1}" for i in range(sc.n)]
        assert "set_Z_A" in f and set_from_attr(f, "tube")[0].shape[1] == sc.n


def test_toml_scenario_with_system_dt_gets_time_in_seconds(tmp_path):
    """thesis-ch2 declares ``system.dt = 0.02`` (the period (2.49) is sampled at): plain
    xarray sees ``time = k * 0.02`` in seconds; an override of dt changes it."""
    sc = load_scenario("thesis-ch2", ["design.K=[[-5.0384, -5.1384]]",
                                      "design.L=[[-0.1134], [-0.0943]]", "system.dt=0.05"])
    assert sc.dt == 0.05
    simulate(sc, 1, 0, tmp_path / "c", design=design_from_scenario(sc))
    with xr.open_dataset(tmp_path / "c" / EPISODES_FILE) as f:
        assert f["time"].attrs["units"] == "s" and f.attrs["dt"] == 0.05
        np.testing.assert_allclose(f["time"].values, 0.05 * f["k"].values)
    assert load_scenario("thesis-ch2").dt == 0.02


class _Named:
    """A scenario with component names and units (the attributes the writer picks up)."""

    def __init__(self, sc, **extra):
        self._sc, self._extra = sc, extra

    def __getattr__(self, name):
        return self._extra[name] if name in self._extra else getattr(self._sc, name)


def test_component_names_and_mixed_units_from_the_scenario(coupled):
    from lossympc.sim.linear import simulate_episode
    from lossympc.sim.results import episodes_dataset

    sc, d = coupled
    run = simulate_episode(sc, d, seed=1, episode=0)
    named = _Named(sc, state_names=["px", "vx", "py", "vy"], state_units=["m", "m/s"] * 2,
                   input_names=["ax", "ay"], input_units=["m/s2", "m/s2"])  # fmt: skip
    ds = episodes_dataset([run], named, d, 1)
    assert list(ds["state"].values) == ["px", "vx", "py", "vy"]
    assert list(ds["state_units"].values) == ["m", "m/s", "m", "m/s"]
    assert "units" not in ds["x"].attrs  # mixed: per component only, in state_units
    assert ds["u"].attrs["units"] == "m/s2" and list(ds["output"].values) == ["y1", "y2"]
    np.testing.assert_array_equal(ds["x"].sel(state="vx").values[0], run["x"][:, 1])



def test_results_files_take_a_local_lock_under_a_distributed_default(tmp_path, monkeypatch):
    """With a distributed Client as dask's default (a user's session; in CI once a dead one
    a failed run left behind), xarray took a ``distributed.Lock`` to write episodes.nc, so
    the write needed that scheduler and failed when it was gone. The writer and reader must
    pick the in-process lock whatever dask's global scheduler is."""
    import xarray.backends.locks as xlocks
    from distributed import Client, LocalCluster

    seen: list[str | None] = []
    original = xlocks.get_dask_scheduler

    def spy(*args, **kwargs):
        seen.append(original(*args, **kwargs))
        return seen[-1]

    monkeypatch.setattr(xlocks, "get_dask_scheduler", spy)
    sc = load_scenario("mayne2005-tube")
    design = design_from_scenario(sc)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tcp",
                      host="127.0.0.1", dashboard_address=None, worker_dashboard_address=None,
                      scheduler_kwargs={"dashboard": False, "dashboard_address": "127.0.0.1:0"},
                      ) as cluster, Client(cluster):
        assert original() == "distributed"  # the situation this test is about
        simulate(sc, 1, 0, tmp_path / "r", design=design)
        load_results(tmp_path / "r")
    # the writer opens its file with a lock of this process and no longer asks dask (seen
    # may be empty); whatever asks must not get the distributed lock
    assert "distributed" not in seen, seen
    assert load_results(tmp_path / "r")[0].sizes["episode"] == 1


def test_string_variables_are_character_arrays_read_back_as_strings(coupled, tmp_path):
    """u_source and status go to episodes.nc as NetCDF character arrays (a string<n>
    dimension, _Encoding utf-8: what xarray writes for dtype "S1"), not variable-length
    strings (~0.5 s per 10,000 episodes each way); load_results gives the unicode arrays
    back. A non-ASCII value keeps xarray's variable-length strings."""
    import h5py

    sc, design = coupled
    ds, _ = simulate(sc, 3, 0, design=design)
    ds["status"] = ds["status"].copy(data=ds["status"].values.copy())
    ds["status"].values[0, 0] = "solvé"  # one non-ASCII value: that variable stays vlen
    write_results(tmp_path, ds, summarize(ds))
    with h5py.File(tmp_path / EPISODES_FILE) as f:
        assert f["u_source"].dtype == np.dtype("S1")
        assert f["u_source"].shape == (*ds["u_source"].shape, ds["u_source"].dtype.itemsize // 4)
        assert f["status"].dtype.kind == "O"  # h5py's variable-length strings
    back, _ = load_results(tmp_path)
    for name in ("u_source", "status"):
        assert back[name].dtype.kind == "U", name
        np.testing.assert_array_equal(back[name].values, ds[name].values, err_msg=name)
    same = xr.load_dataset(tmp_path / EPISODES_FILE, engine="h5netcdf")  # any xarray reader
    np.testing.assert_array_equal(same["u_source"].values.astype(str), ds["u_source"].values)


def _raw_layout(path: Path) -> dict:
    """Every variable's dimensions, dtype, shape and attributes, and the global attributes,
    as h5netcdf reads them (it hides the HDF5 bookkeeping: ``_NCProperties``, the writer's
    name and version, dimension ids and scales)."""
    import h5netcdf

    def text(v):  # a text attribute: NC_CHAR (netCDF-C; h5netcdf gives bytes for one
        # character) or NC_STRING (h5netcdf's writer), the same text in netCDF's model
        v = v.decode() if isinstance(v, bytes) else v
        return v.tolist() if hasattr(v, "tolist") else v

    with h5netcdf.File(path, "r") as f:
        out = {"": repr({k: text(v) for k, v in f.attrs.items()}),
               "dims": {k: len(v) for k, v in f.dimensions.items()}}  # fmt: skip
        for name, var in f.variables.items():
            attrs = {k: text(v) for k, v in var.attrs.items()}
            out[name] = (var.dimensions, str(var.dtype), var.shape, repr(attrs))
    return out


@pytest.mark.skipif(not results_module._netcdf4_available(), reason="netCDF4 not installed")
def test_netcdf4_and_h5netcdf_writers_give_the_same_file(coupled, tmp_path):
    """episodes.nc is written with netCDF4 (netCDF-C) where it is installed; the file holds
    what h5netcdf's writer (the earlier one) writes: same variables, dimensions, dtypes and
    attributes, the same dataset read back; a file of either writer loads."""
    sc, design = coupled
    ds, summary = simulate(sc, 4, 3, design=design)
    new, old = tmp_path / "new", tmp_path / "old"
    write_results(new, ds, summary)
    old.mkdir()
    results_module._to_netcdf(ds, old / EPISODES_FILE, engine="h5netcdf")
    summary.to_parquet(old / SUMMARY_FILE)
    import h5py

    with h5py.File(new / EPISODES_FILE, "r") as f:  # the default writer is netCDF-C
        assert b",netcdf=" in f.attrs["_NCProperties"]
    with h5py.File(old / EPISODES_FILE, "r") as f:
        assert b"h5netcdf=" in f.attrs["_NCProperties"]
    assert _raw_layout(new / EPISODES_FILE) == _raw_layout(old / EPISODES_FILE)
    got_new, _ = load_results(new)
    got_old, _ = load_results(old)
    xr.testing.assert_identical(got_new, got_old)
    for name in ds.variables:
        np.testing.assert_array_equal(got_new[name].values, ds[name].values, err_msg=name)
    pd.testing.assert_frame_equal(summarize(got_new), summary)


def test_writes_from_several_threads(coupled, tmp_path):
    """netCDF-C is not thread-safe: concurrent writes go through one process-wide lock
    (xarray's netCDF-C/HDF5 lock) and every file comes out whole."""
    import threading

    sc, design = coupled
    ds, summary = simulate(sc, 2, 0, design=design)
    errors: list[BaseException] = []

    def write(i: int) -> None:
        try:
            for j in range(3):
                write_results(tmp_path / f"t{i}-{j}", ds, summary)
        except BaseException as exc:  # noqa: BLE001 (reported below)
            errors.append(exc)

    threads = [threading.Thread(target=write, args=(i,)) for i in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors, errors
    for i in range(3):
        for j in range(3):
            back, _ = load_results(tmp_path / f"t{i}-{j}")
            np.testing.assert_array_equal(back["x"].values, ds["x"].values)


def test_unknown_writer_engine_is_refused(coupled, tmp_path):
    sc, design = coupled
    ds, _ = simulate(sc, 1, 0, design=design)
    with pytest.raises(ValueError, match="engine 'scipy'"):
        results_module._to_netcdf(ds, tmp_path / "x.nc", engine="scipy")
