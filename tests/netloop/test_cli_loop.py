"""The network commands as processes: hil end to end, controller killed and restarted,
Ctrl-C on either side, and the CLI's error rule."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import xarray as xr
from conftest import GAINS

from lossympc.cli import main

CLI = [sys.executable, "-m", "lossympc.cli"]
SETS = [a for g in GAINS for a in ("--set", g)]


def _env(key: str = "k" * 32) -> dict[str, str]:
    env = dict(os.environ)
    env["LOSSYMPC_KEY"] = key
    src = os.path.join(os.path.dirname(__file__), "..", "..", "src")
    env["PYTHONPATH"] = os.path.abspath(src) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _as_from_a_terminal() -> None:
    """The child's SIGINT as a command typed at a terminal has it (a shell running pytest in
    the background, ``make test &``, would have it ignored for all its children)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _run(args, timeout=120):
    return subprocess.run([*CLI, *args], capture_output=True, text=True, env=_env(),
                          timeout=timeout, preexec_fn=_as_from_a_terminal)


def test_hil_end_to_end(tmp_path):
    out = tmp_path / "hil"
    r = _run(["hil", "thesis-ch2", *SETS, "--out", str(out), "--duration", "2"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "1 episode x 100 steps over UDP" in r.stdout
    assert "S-C pattern:" in r.stdout and "deadline misses:" in r.stdout
    assert "controller: stopped:" in r.stdout
    ds = xr.load_dataset(out / "episodes.nc", engine="h5netcdf")
    assert ds.sizes["k"] == 100 and ds["controller_record"].values.all()
    net = json.loads((out / "network.json").read_text())
    assert net["links"]["sc"]["model"] == "bounded" and net["checks"]["sc_pattern"]["bounds"]
    assert (out / "summary.parquet").is_file() and (out / "packets.parquet").is_file()


def test_controller_killed_and_restarted(tmp_path):
    """SIGKILL at 1 s: the plant runs the buffer, then the terminal law, and logs it; the
    restarted service re-joins cold and the loop resumes (new packets again)."""
    out = tmp_path / "fault"
    r = _run(["hil", "thesis-ch2", *SETS, "--out", str(out), "--duration", "9",
              "--kill-controller-at", "1.0", "--restart-after", "0.3"])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "fault: controller killed" in r.stdout and "fault: controller restart" in r.stdout
    ds = xr.load_dataset(out / "episodes.nc", engine="h5netcdf")
    src = ds["u_source"].values[0].astype(str)
    received = ds["u_received"].values[0]
    # the outage: the longest run without a control packet is longer than N = 10 steps
    runs, i = [], 0
    while i < src.size:
        j = i
        while j < src.size and not received[j]:
            j += 1
        if j > i:
            runs.append((i, j))
        i = j + 1
    a, b = max(runs, key=lambda r: r[1] - r[0])
    assert b - a > 10, (a, b)
    net = json.loads((out / "network.json").read_text())
    back = [f["t"] for f in net["faults"] if f["event"] == "controller listening"]
    assert back and back[0] < 8.5, f"the restarted service took until {back} s to listen"
    assert set(src[a : a + 9]) == {"buffer"} and set(src[a + 9 : b]) == {"terminal"}
    assert b < src.size and src[b] == "new"  # resumed
    assert (src[b:] == "new").mean() > 0.4
    lines = [json.loads(x) for x in (out / "controller.jsonl").read_text().splitlines()]
    assert any(x.get("event") == "join" for x in lines)
    assert [f["event"] for f in net["faults"]][:2] == ["controller killed", "controller restart"]
    summary = pd.read_parquet(out / "summary.parquet")
    assert summary["max_state_excess"].iloc[0] == 0.0  # the terminal law kept x in X


def test_ctrl_c_on_both_sides(tmp_path):
    log = tmp_path / "c.jsonl"
    svc = subprocess.Popen([*CLI, "serve", "thesis-ch2", *SETS, "--listen", "127.0.0.1:0",
                            "--log", str(log)], stdout=subprocess.PIPE, text=True, env=_env(),
                           preexec_fn=_as_from_a_terminal)
    try:
        line = svc.stdout.readline()
        assert "listening on 127.0.0.1:" in line, line
        port = line.rsplit(":", 1)[1].strip()
        out = tmp_path / "plant"
        plant = subprocess.Popen([*CLI, "plant", "thesis-ch2", *SETS, "--controller",
                                  f"127.0.0.1:{port}", "--out", str(out), "--steps", "2000",
                                  "--controller-log", str(log)],
                                 stdout=subprocess.PIPE, text=True, env=_env(),
                                 preexec_fn=_as_from_a_terminal)
        assert "plant, 2000 steps" in plant.stdout.readline()
        time.sleep(1.5)
        plant.send_signal(signal.SIGINT)
        rest, _ = plant.communicate(timeout=60)
        assert plant.returncode == 130, rest
        assert "(interrupted)" in rest
        ds = xr.load_dataset(out / "episodes.nc", engine="h5netcdf")
        assert 10 < ds.sizes["k"] < 2000
        assert np.isfinite(ds["x_final"].values).all()
        assert json.loads((out / "network.json").read_text())["interrupted"] is True
    finally:
        svc.send_signal(signal.SIGINT)
        tail, _ = svc.communicate(timeout=30)
    assert svc.returncode == 0 and "stopped:" in tail
    assert json.loads(log.read_text().splitlines()[-1])["event"] == "stop"


def test_cli_errors(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("LOSSYMPC_KEY", raising=False)
    assert main(["serve", "thesis-ch2", "--listen", "0.0.0.0:0"]) == 2
    assert "--allow-remote" in capsys.readouterr().err
    assert main(["serve", "thesis-ch2", "--listen", "127.0.0.1:0"]) == 2
    assert "LOSSYMPC_KEY" in capsys.readouterr().err
    monkeypatch.setenv("LOSSYMPC_KEY", "k" * 32)
    assert main(["plant", "thesis-ch2", "--controller", "nowhere", "--out",
                 str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "HOST:PORT" in err and err.count("\n") == 1
    assert main(["plant", "thesis-ch3-regulation", "--controller", "127.0.0.1:1", "--out",
                 str(tmp_path / "o")]) == 2
    assert "linear scenarios" in capsys.readouterr().err
    assert main(["hil", "thesis-ch2", "--out", str(tmp_path / "h"), "--restart-after", "1"]) == 2
    assert "--kill-controller-at" in capsys.readouterr().err
    h = tmp_path / "h"
    assert main(["hil", "thesis-ch2", "--out", str(h), "--sensor-link", '{model="bogus"}']) == 2
    assert "bogus" in capsys.readouterr().err
    assert main(["hil", "no-such-scenario", "--out", str(h)]) == 2
    assert "unknown scenario" in capsys.readouterr().err
    assert main(["hil", "thesis-ch2", "--out", str(h), "--deadline", "1.5"]) == 2
    assert "--deadline" in capsys.readouterr().err
    assert not (tmp_path / "o").exists() and not h.exists()  # nothing half-written
