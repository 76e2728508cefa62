"""Sweeps: grid parsing, recorded rows where no design exists, plots with the marker."""

from __future__ import annotations

import math
import os

import pandas as pd
import pytest

from lossympc.cli import main
from lossympc.sim.campaign import Problem
from lossympc.sim.sweep import SWEEP_FILE, SweepError, parse_grid, sweep_figure

GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")
# W = ±0.006: the design exists for sensor T = 1 and fails Assumption 3 for T = 3.
BASE = (*GAINS, "sets.W={lower=[-0.006, -0.006], upper=[0.006, 0.006]}",
        "simulation.x0=[0.5, 0.0]", "simulation.e0=[0.0, 0.0]", "simulation.steps=25")  # fmt: skip


def _sets(*pairs: str) -> list[str]:
    return [a for p in pairs for a in ("--set", p)]


def test_parse_grid_values_like_set():
    tables = 'network.sensor={model="none"},{model="bernoulli", p=0.1}'
    grid = parse_grid(["network.sensor.T=1,2", "simulation.x0=[1.0, 2.0],[0.5,0.5]",
                       "scheme=tube,nominal", tables])  # fmt: skip
    assert [v for _, v in grid[0][1]] == [1, 2]
    assert [v for _, v in grid[1][1]] == [[1.0, 2.0], [0.5, 0.5]]
    assert [v for _, v in grid[2][1]] == ["tube", "nominal"]
    assert grid[3][1][1] == ('{model="bernoulli", p=0.1}', {"model": "bernoulli", "p": 0.1})
    for bad, msg in [("a.b", "expected KEY=V1"), ("a=1,,2", "empty value"), ("=1", "expected")]:
        with pytest.raises(SweepError, match=msg):
            parse_grid([bad])
    with pytest.raises(SweepError, match="swept twice"):
        parse_grid(["a=1", "a=2"])


def test_sweep_records_points_without_design(tmp_path, capsys, monkeypatch):
    calls = []
    original = Problem.design

    def counting(self):
        calls.append(self.bounds["sensor"])
        return original(self)

    monkeypatch.setattr(Problem, "design", counting)
    out = tmp_path / "sw"
    code = main(["sweep", "thesis-ch2", *_sets(*BASE), "--grid", "network.sensor.T=1,3",
                 "--grid", "network.sensor.p=0.3,0.7", "--episodes", "3",
                 "--out", str(out)])  # fmt: skip
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "4 point(s): 2 ran" in text and "no design: " in text
    assert sorted(calls) == [(2, 1), (2, 3)]  # one design per T: the drop probability is shared
    table = pd.read_parquet(out / SWEEP_FILE)
    assert table["network.sensor.T"].tolist() == [1, 1, 3, 3]
    assert table["network.sensor.p"].tolist() == [0.3, 0.7, 0.3, 0.7]
    assert table["design_exists"].tolist() == [True, True, False, False]
    assert table["status"].tolist() == ["ok", "ok", "no design", "no design"]
    assert table["reason"].isna().tolist() == [True, True, False, False]
    assert "Assumption 3 fails" in table["reason"][2] and "\n" not in table["reason"][2]
    ok, failed = table.iloc[:2], table.iloc[2:]
    assert ok["episodes"].tolist() == [3, 3] and failed["episodes"].isna().all()
    assert failed["mean_cost"].isna().all() and ok["mean_cost"].notna().all()
    assert (ok["violation_fraction"] == 0).all() and (ok["bound_broken_fraction"] == 0).all()
    assert ok["sensor_drop_rate"].iloc[1] > ok["sensor_drop_rate"].iloc[0]
    for col in ("infeasible_fraction", "mean_final_distance", "actuator_drop_rate",
                "violation_within_bounds"):  # fmt: skip
        assert col in table.columns
    assert (out / "points" / "point-0000" / "episodes.nc").is_file()
    assert not (out / "points" / "point-0002").exists()
    for metric in ("violation_fraction", "mean_cost", "bound_broken_fraction"):
        assert (out / f"sweep_{metric}.png").stat().st_size > 1000

    fig = sweep_figure(table, "mean_cost", ["network.sensor.T", "network.sensor.p"])
    ax_T, ax_p = fig.axes
    marks_T = [ln.get_xdata()[0] for ln in ax_T.get_lines() if ln.get_gid() == "no-design"]
    marks_p = [ln.get_xdata()[0] for ln in ax_p.get_lines() if ln.get_gid() == "no-design"]
    assert marks_T == [3.0] and sorted(marks_p) == [0.3, 0.7]
    assert any(t.get_text() == "no design" for t in ax_T.texts)
    assert all(ln.get_color() == "red" for ln in ax_T.get_lines() if ln.get_gid() == "no-design")

    # every point without a design: still a table and plots with only the markers
    table_none = table.copy()
    table_none["status"] = "no design"
    fig = sweep_figure(table_none, "mean_cost", ["network.sensor.T", "network.sensor.p"])
    assert len([ln for ln in fig.axes[0].get_lines() if ln.get_gid() == "no-design"]) == 2


def test_sweep_probabilistic_channel_risk_columns(tmp_path, capsys):
    out = tmp_path / "risk"
    sensor = 'network.sensor={model="bernoulli", p=0.1, tau=1, T=2}'
    code = main(["sweep", "thesis-ch2", *_sets(*GAINS, sensor, "simulation.steps=30"),
                 "--grid", "network.sensor.p=0.05,0.6", "--episodes", "6", "--out", str(out),
                 "--seed", "3", "--no-plots"])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 0, err
    table = pd.read_parquet(out / SWEEP_FILE)
    low, high = table["sensor_bound_broken_fraction"].tolist()
    assert low < high and high > 0
    assert table["actuator_bound_broken_fraction"].tolist() == [0.0, 0.0]
    assert table["bound_broken_fraction"].tolist() == [low, high]
    assert not list(out.glob("*.png"))
    assert (out / "points" / "point-0001" / "risk.json").is_file()


def test_sweep_bad_value_is_one_line_error_before_running(tmp_path, capsys):
    out = tmp_path / "bad"
    code = main(["sweep", "thesis-ch2", "--grid", "network.sensor.T=1,-2", "--episodes", "2",
                 "--out", str(out)])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2 and len(err.splitlines()) == 1 and "network.sensor.T" in err
    assert not out.exists()
    code = main(["sweep", "thesis-ch2", "--grid", "network.sensor.T", "--out", str(out)])
    _, err = capsys.readouterr()
    assert code == 2 and "expected KEY=V1,V2" in err


def test_point_metrics_nan_without_bounds():
    from lossympc.sim.sweep import point_metrics

    summary = pd.DataFrame({
        "episode": [0, 1], "max_state_excess": [0.0, 0.5], "max_input_excess": [0.0, 0.0],
        "infeasible_steps": [0, 2], "error_outside_E": pd.array([0, 1], "Int64"),
        "dev_outside_S": pd.array([pd.NA, pd.NA], "Int64"), "cost": [1.0, 3.0],
        "final_distance": [0.1, 0.3], "converged": pd.array([True, pd.NA], "boolean"),
        "sensor_drop_rate": [0.1, 0.2], "actuator_drop_rate": [0.0, 0.0],
    })  # fmt: skip
    channel = {"fraction_breaking_bounds": None, "breaking_bounds_and_constraint": None}
    risk = {"channels": {"sensor": channel, "actuator": channel},
            "fraction_breaking_any_bound": None, "episodes_breaking_constraint": 1,
            "constraint_broken_within_bounds": None}  # fmt: skip
    m = point_metrics(summary, risk)
    assert m["violation_fraction"] == 0.5 and m["infeasible_steps"] == 2
    assert m["infeasible_fraction"] == 0.5 and m["mean_cost"] == 2.0
    assert m["error_outside_E_fraction"] == 0.5 and math.isnan(m["dev_outside_S_fraction"])
    assert m["converged_fraction"] == 1.0
    assert math.isnan(m["bound_broken_fraction"]) and math.isnan(m["violation_within_bounds"])


def test_quadrotor_sweep_over_wind_marks_missing_tube_design(tmp_path, capsys):
    out = tmp_path / "q"
    code = main(["sweep", "thesis-ch3-regulation", "--set", "simulation.duration=0.5",
                 "--grid", "wind.bound=0.5,1.5", "--grid", "control.scheme=tube,nominal",
                 "--episodes", "2", "--out", str(out)])  # fmt: skip
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "4 point(s): 3 ran" in text
    table = pd.read_parquet(out / SWEEP_FILE)
    assert table["status"].tolist() == ["ok", "ok", "no design", "ok"]
    assert "K S does not fit in U" in table["reason"].iloc[2]
    ran = table[table["status"] == "ok"]
    assert (ran["episodes"] == 2).all() and (ran["mean_tracking_error"] > 0).all()
    assert (out / "sweep_mean_tracking_error.png").is_file()
    point = pd.read_parquet(out / "points" / "point-0000" / "summary.parquet")
    assert point["episode"].tolist() == [0, 1] and point["seed"].nunique() == 2


def test_sweep_base_need_not_be_valid_and_nothing_is_left_on_a_failed_connect(tmp_path, capsys):
    lone_tau = 'network.sensor={model="bernoulli", p=0.2, tau=2}'  # T comes from the grid
    out = tmp_path / "b"
    code = main(["sweep", "thesis-ch2", *_sets(*BASE, lone_tau), "--grid",
                 "network.sensor.T=1,3", "--episodes", "2", "--out", str(out)])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 0, err
    assert pd.read_parquet(out / SWEEP_FILE)["network.sensor.T"].tolist() == [1, 3]
    gone = tmp_path / "g"
    code = main(["sweep", "thesis-ch2", "--grid", "network.sensor.T=1", "--out", str(gone),
                 "--scheduler", "tcp://127.0.0.1:1"])  # fmt: skip
    _, err = capsys.readouterr()
    assert code == 2 and "cannot connect" in err and not gone.exists()


def test_sweep_without_any_design_still_plots_and_resume_reuses_the_episode_count(
    tmp_path, capsys
):
    out = tmp_path / "n"
    args = ["sweep", "thesis-ch2", *_sets(*BASE), "--grid", "network.sensor.T=3,4", "--out",
            str(out)]  # fmt: skip
    code = main([*args, "--episodes", "2"])
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "0 ran" in text and "and 1 plot(s)" in text
    assert [p.name for p in out.glob("*.png")] == ["sweep_violation_fraction.png"]
    code = main([*args, "--resume"])  # --episodes from the sweep's manifest
    _, err = capsys.readouterr()
    assert code == 0, err
    code = main([*args, "--episodes", "2", "--no-plots"])  # a new sweep replaces the old
    text, err = capsys.readouterr()
    assert code == 0, err
    assert "plot(s)" not in text and not list(out.glob("*.png"))


def test_sweep_folder_integrity(tmp_path, capsys):
    """sweep.json unreadable -> refused (never "absent"); --resume without it refused and
    nothing deleted; a trace edited between runs -> --resume refused naming the file; a
    running sweep's folder is locked."""
    from lossympc._lock import folder_lock

    trace = tmp_path / "tr.txt"
    trace.write_text("1 1 0 1\n")
    out = tmp_path / "sw"
    args = ["sweep", "thesis-ch2", *_sets(*BASE), "--set",
            f'network.sensor={{model="trace", file="{trace}"}}', "--grid",
            "simulation.steps=5,6", "--episodes", "2", "--out", str(out), "--no-plots"]
    code = main(args)
    assert code == 0, capsys.readouterr().err
    capsys.readouterr()
    manifest = out / "sweep.json"
    good = manifest.read_bytes()
    point = out / "points" / "point-0001" / "summary.parquet"
    kept = point.read_bytes()

    manifest.write_text('{"format": "lossympc-sweep", "episo')
    for extra in ([], ["--resume"]):
        assert main([*args, *extra]) == 2
        err = capsys.readouterr().err
        assert "unreadable sweep manifest" in err and len(err.splitlines()) == 1, err
        assert point.read_bytes() == kept
    manifest.unlink()
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "no sweep manifest" in err and "nothing was deleted" in err
    assert point.read_bytes() == kept

    manifest.write_bytes(good)
    trace.write_text("1 0 1 1\n")
    assert main([*args, "--resume"]) == 2
    err = capsys.readouterr().err
    assert f"input file {trace}" in err and "changed since the sweep started" in err, err

    with folder_lock(out, "sweep.lock"):
        assert main(args) == 2
        err = capsys.readouterr().err
    assert f"held by PID {os.getpid()}" in err and "another lossympc sweep" in err


def test_sweep_with_workers_forks_a_pool_per_point_and_matches_one_worker(tmp_path, capsys,
                                                                          monkeypatch):  # fmt: skip
    """``--workers 2``: each point's campaign runs on this process and a forked one (no LocalCluster
    is started: it would fail here), with the same metrics as in this process."""
    from lossympc.sim import campaign

    def no_cluster(*a, **k):
        raise AssertionError("a LocalCluster was started")

    monkeypatch.setattr(campaign, "local_cluster", no_cluster)
    where = []
    run = campaign.run_campaign

    def recording(*a, **k):
        res = run(*a, **k)
        where.append(res.where)
        return res

    monkeypatch.setattr("lossympc.sim.sweep.run_campaign", recording)
    tables = {}
    for w in ("1", "2"):
        out = tmp_path / f"w{w}"
        code = main(["sweep", "thesis-ch2", *_sets(*GAINS, "simulation.steps=20"), "--grid",
                     "network.sensor.p=0.2,0.6", "--episodes", "12", "--chunk", "4",
                     "--workers", w, "--no-plots", "--out", str(out)])  # fmt: skip
        assert code == 0, capsys.readouterr().err
        tables[w] = pd.read_parquet(out / SWEEP_FILE).drop(columns=["seconds"])
    assert where == (["in this process"] * 2
                     + ["on 2 workers: this process and 1 forked worker process"] * 2)
    pd.testing.assert_frame_equal(tables["1"], tables["2"])
    assert tables["2"]["sensor_drop_rate"].iloc[1] > tables["2"]["sensor_drop_rate"].iloc[0]
