"""The local cluster is private (TLS with a per-run certificate, loopback only, no HTTP
server); --scheduler takes tcp:// and tls:// only and gives up on a silent peer."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time

import psutil
import pytest

from lossympc.cli import main
from lossympc.sim import campaign
from lossympc.sim.campaign import CampaignError, load_problem, local_cluster, run_campaign

GAINS = ("design.K=[[-5.0384, -5.1384]]", "design.L=[[-0.1134], [-0.0943]]")


def _listening(pids) -> set[tuple[str, int]]:
    out = set()
    for pid in pids:
        try:
            conns = psutil.Process(pid).net_connections(kind="inet")
        except psutil.Error:
            continue
        out |= {(c.laddr.ip, c.laddr.port) for c in conns if c.status == psutil.CONN_LISTEN}
    return out


def _speaks_http(port: int) -> bool:
    with socket.create_connection(("127.0.0.1", port), timeout=2) as s:
        s.settimeout(2)
        s.sendall(b"GET /metrics HTTP/1.0\r\nHost: x\r\n\r\n")
        try:
            head = s.recv(16)
        except (TimeoutError, ConnectionError, OSError):
            return False
    return head.startswith(b"HTTP/")


INTRUDER = r"""
import sys
addr, how = sys.argv[1:]
if how == "nocert":  # a TLS client that presents no certificate (and trusts anything)
    import socket, ssl
    host, port = addr.split("://")[1].rsplit(":", 1)
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
    ctx.check_hostname, ctx.verify_mode = False, ssl.CERT_NONE
    try:
        with socket.create_connection((host, int(port)), timeout=5) as raw:
            with ctx.wrap_socket(raw) as s:
                s.sendall(bytes(16))
                data = s.recv(16)
    except (ssl.SSLError, OSError) as exc:
        print("refused", how, type(exc).__name__, flush=True)
    else:
        print("refused" if not data else "CONNECTED", how, flush=True)
    sys.exit()
from distributed import Client
kw = {}
if how == "own-cert":
    from distributed.security import Security
    kw["security"] = Security.temporary()
target = addr.replace("tls://", "tcp://") if how == "tcp" else addr
try:
    c = Client(target, timeout="5s", **kw)
except BaseException as exc:
    print("refused", how, type(exc).__name__, flush=True)
else:
    print("CONNECTED", how, c.run(lambda: 1), flush=True)
    c.close()
"""


def _intrude(addresses, hows=("nocert", "own-cert", "tcp")) -> list[str]:
    """Run one intruder process per (address, way), in parallel; their stdout lines."""
    procs = [subprocess.Popen([sys.executable, "-c", INTRUDER, a, h], stdout=subprocess.PIPE,
                              stderr=subprocess.DEVNULL, text=True)
             for a in addresses for h in hows]  # fmt: skip
    return [p.communicate(timeout=120)[0].strip() for p in procs]


def test_intruder_connects_to_an_open_cluster():
    """The intruder is able to connect where nothing stops it (so its refusals below mean
    something)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=1, processes=False, protocol="tcp://", host="127.0.0.1",
                      dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        (line,) = _intrude([cluster.scheduler_address], hows=("plain",))
    assert line.startswith("CONNECTED plain"), line


def test_local_cluster_is_private_and_serves_no_http():
    me = psutil.Process()
    before = _listening([me.pid])
    with local_cluster(2) as client:
        info = client.scheduler_info()
        sched = info["address"]
        workers = list(info["workers"])
        assert sched.startswith("tls://127.0.0.1:") and len(workers) == 2
        assert all(w.startswith("tls://127.0.0.1:") for w in workers)
        kids = [p.pid for p in me.children(recursive=True)]
        ports = (_listening([me.pid]) - before) | _listening(kids)
        assert ports, "the cluster listens somewhere"
        assert {ip for ip, _ in ports} == {"127.0.0.1"}, ports
        http = [port for _, port in ports if _speaks_http(port)]
        assert http == [], f"HTTP servers on {http}"
        # another local process, without this run's certificate, tries the scheduler and a
        # worker: TLS without a certificate, with a certificate of its own, and over tcp://
        lines = _intrude([sched, workers[0]])
        assert len(lines) == 6 and all(x.startswith("refused") for x in lines), lines
        assert client.submit(lambda x: x + 1, 1).result() == 2  # this run's client works


def test_scheduler_schemes_are_checked_in_one_line(tmp_path, capsys):
    out = str(tmp_path / "x")
    cases = [
        (["--scheduler", "ucx://127.0.0.1:1"], "scheme ucx:// is not supported"),
        (["--scheduler", "tls://127.0.0.1:1"], "needs --tls-ca and --tls-cert"),
        (["--scheduler", "tls://127.0.0.1:1", "--tls-ca", str(tmp_path / "no.pem"),
          "--tls-cert", str(tmp_path / "no.pem")], "not found"),
        (["--scheduler", "tcp://127.0.0.1:1", "--tls-ca", "a"], "need a tls:// address"),
        (["--tls-ca", "a"], "need a tls:// --scheduler"),
    ]
    for extra, msg in cases:
        code = main(["simulate", "thesis-ch2", "--out", out, *extra])
        err = capsys.readouterr().err
        assert code == 2 and len(err.splitlines()) == 1 and msg in err, (extra, err)
    assert not (tmp_path / "x").exists()


def test_silent_scheduler_gives_up(monkeypatch):
    monkeypatch.setattr(campaign, "CONNECT_TIMEOUT", 1.0)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held = []

    def accept():
        while True:
            try:
                held.append(srv.accept()[0])  # accept and never answer
            except OSError:
                return

    threading.Thread(target=accept, daemon=True).start()
    port = srv.getsockname()[1]
    problem = load_problem("thesis-ch2", [*GAINS, "simulation.steps=5"])
    try:
        for scheme in ("tcp", "tls"):
            t0 = time.monotonic()
            with pytest.raises(CampaignError, match="cannot connect"):
                with campaign._connect(f"{scheme}://127.0.0.1:{port}", None if scheme == "tcp"
                                       else _tls_files(problem, None)):  # fmt: skip
                    pass
            assert time.monotonic() - t0 < 10
    finally:
        srv.close()
        for c in held:
            c.close()


def _tls_files(_problem, folder):
    """PEM files of a temporary certificate (CA = the certificate itself)."""
    import tempfile
    from pathlib import Path

    from distributed.security import Security

    sec = Security.temporary()
    d = Path(folder or tempfile.mkdtemp())
    (d / "cert.pem").write_text(sec.tls_ca_file)
    (d / "key.pem").write_text(sec.tls_client_key)
    return {"ca": str(d / "cert.pem"), "cert": str(d / "cert.pem"), "key": str(d / "key.pem")}


def test_tls_scheduler_with_certificate_files(tmp_path, capsys):
    """A real tls:// cluster (threads, in this process) reached with --tls-* files."""
    from distributed import LocalCluster
    from distributed.security import Security

    files = _tls_files(None, tmp_path)
    sec = Security(tls_ca_file=files["ca"], tls_client_cert=files["cert"],
                   tls_client_key=files["key"], tls_scheduler_cert=files["cert"],
                   tls_scheduler_key=files["key"], tls_worker_cert=files["cert"],
                   tls_worker_key=files["key"], require_encryption=True)  # fmt: skip
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, protocol="tls://",
                      host="127.0.0.1", security=sec, dashboard_address=None,
                      scheduler_kwargs={"dashboard_address": "127.0.0.1:0"}) as cluster:
        addr = cluster.scheduler_address
        args = ["simulate", "thesis-ch2", "--out", str(tmp_path / "r"), "--episodes", "4",
                "--chunk", "2", "--set", GAINS[0], "--set", GAINS[1], "--set",
                "simulation.steps=10", "--scheduler", addr]  # fmt: skip
        code = main([*args, "--tls-ca", files["ca"], "--tls-cert", files["cert"],
                     "--tls-key", files["key"]])  # fmt: skip
        text, err = capsys.readouterr()
        assert code == 0, err
        assert f"on the Dask scheduler {addr}" in text
    res = run_campaign(load_problem("thesis-ch2", [*GAINS, "simulation.steps=10"]), None,
                       tmp_path / "r", resume=True, workers=1)  # fmt: skip
    assert res.chunks_run == 0 and res.episodes == 4


def test_hostile_scheduler_sending_a_huge_frame_is_one_error(monkeypatch):
    """A peer that answers with a frame header announcing 2**62 bytes: refused as a
    CampaignError (no MemoryError, no hang)."""
    import struct

    monkeypatch.setattr(campaign, "CONNECT_TIMEOUT", 2.0)
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    held = []

    def serve():
        while True:
            try:
                c = srv.accept()[0]
            except OSError:
                return
            held.append(c)
            try:
                c.sendall(struct.pack("<Q", 2**62) + b"\0" * 64)
            except OSError:
                pass

    threading.Thread(target=serve, daemon=True).start()
    t0 = time.monotonic()
    try:
        with pytest.raises(CampaignError, match="cannot connect"):
            with campaign._connect(f"tcp://127.0.0.1:{srv.getsockname()[1]}"):
                pass
    finally:
        srv.close()
        for c in held:
            c.close()
    assert time.monotonic() - t0 < 12
