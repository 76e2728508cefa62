"""Outputs are written only as regular files: device nodes, FIFOs, sockets and symbolic
links at --out (or under it) are refused before any work, and nothing is changed. Absent
parent folders of --out are created (``mkdir -p``) after the checks, never inside a file or
(without --force) a symbolic link, and removed again when the run is refused."""

from __future__ import annotations

import os
import socket
import stat
from pathlib import Path

import pytest

from lossympc._atomic_io import (
    OutputPathError,
    check_output_file,
    folders_to_create,
    make_dirs,
    read_regular_file,
    remove_created,
    write_json_atomic,
)
from lossympc.cli import main

GAINS = ("--set", "design.K=[[-5.0384, -5.1384]]", "--set", "design.L=[[-0.1134], [-0.0943]]")
SMALL = (*GAINS, "--set", "simulation.steps=10")


def _special(tmp_path: Path) -> dict[str, Path]:
    """A character device (as root a private /dev/null twin, else /dev/null itself, which
    an unprivileged process cannot replace), a FIFO and a socket."""
    out = {}
    dev = tmp_path / "dev"
    if os.geteuid() == 0:
        os.mknod(dev, stat.S_IFCHR | 0o666, os.makedev(1, 3))
        out["a character device"] = dev
    else:
        out["a character device"] = Path("/dev/null")
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    out["a FIFO"] = fifo
    sock = tmp_path / "sock"
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(sock))
    s.close()
    out["a socket"] = sock
    return out


def _same(path: Path, before: os.stat_result) -> bool:
    after = os.lstat(path)
    return (after.st_ino, after.st_mode, after.st_rdev) == (
        before.st_ino, before.st_mode, before.st_rdev)  # fmt: skip


@pytest.mark.parametrize("command", ["sets", "bench", "simulate", "sweep"])
def test_special_files_at_out_are_refused(tmp_path, capsys, command):
    for kind, path in _special(tmp_path).items():
        before = os.lstat(path)
        args = {
            "sets": ["sets", "thesis-ch2", "--out", str(path)],
            "bench": ["bench", "--quick", "--out", str(path)],
            "simulate": ["simulate", "thesis-ch2", "--out", str(path), *SMALL],
            "sweep": ["sweep", "thesis-ch2", "--grid", "simulation.steps=5", "--out", str(path)],
        }[command]
        code = main(args)
        err = capsys.readouterr().err
        assert code == 2 and len(err.splitlines()) == 1, err
        assert f"is {kind}" in err, err
        assert _same(path, before), f"{command} changed {path}"


def test_special_files_under_out_are_refused(tmp_path, capsys):
    out = tmp_path / "res"
    out.mkdir()
    for name in ("summary.parquet", "episodes.nc", "campaign.json"):
        os.mkfifo(out / name)
        before = os.lstat(out / name)
        code = main(["simulate", "thesis-ch2", "--out", str(out), *SMALL])
        err = capsys.readouterr().err
        assert code == 2 and f"{out / name}: is a FIFO" in err, err
        assert _same(out / name, before)
        (out / name).unlink()
    assert sorted(os.listdir(out)) == []


def test_sets_refuses_a_symlink_unless_force(tmp_path, capsys):
    target = tmp_path / "elsewhere.json"
    target.write_text("precious")
    link = tmp_path / "sets.json"
    link.symlink_to(target)
    code = main(["sets", "thesis-ch2", *GAINS, "--out", str(link)])
    err = capsys.readouterr().err
    assert code == 2 and "is a symbolic link" in err and "--force" in err, err
    assert link.is_symlink() and target.read_text() == "precious"
    code = main(["sets", "thesis-ch2", *GAINS, "--out", str(link), "--force"])
    assert code == 0, capsys.readouterr().err
    assert not link.is_symlink() and link.is_file()  # the link itself was replaced
    assert target.read_text() == "precious"


def test_plot_format_checked_before_the_json_is_written(tmp_path, capsys):
    code = main(["sets", "thesis-ch2", *GAINS, "--out", str(tmp_path / "s.json"),
                 "--plot", str(tmp_path / "s.xyz")])  # fmt: skip
    err = capsys.readouterr().err
    assert code == 2 and "unknown image format '.xyz'" in err, err
    assert list(tmp_path.iterdir()) == []


def test_simulate_never_follows_a_link_out_of_the_folder(tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    out = tmp_path / "res"
    out.mkdir()
    (out / "chunks").symlink_to(outside)
    code = main(["simulate", "thesis-ch2", "--out", str(out), "--workers", "1", *SMALL])
    err = capsys.readouterr().err
    assert code == 2 and "chunks: is a symbolic link" in err, err
    (out / "chunks").unlink()
    (out / "summary.parquet").symlink_to(outside / "s.parquet")
    code = main(["simulate", "thesis-ch2", "--out", str(out), *SMALL])
    err = capsys.readouterr().err
    assert code == 2 and "summary.parquet: is a symbolic link" in err, err
    assert list(outside.iterdir()) == []
    (out / "summary.parquet").unlink()
    # --out itself a link to a folder: refused, or written into with --force
    link = tmp_path / "link"
    link.symlink_to(outside)
    code = main(["simulate", "thesis-ch2", "--out", str(link), *SMALL])
    assert code == 2 and "is a symbolic link" in capsys.readouterr().err
    code = main(["simulate", "thesis-ch2", "--out", str(link), "--force", *SMALL])
    assert code == 0, capsys.readouterr().err
    assert sorted(p.name for p in outside.iterdir()) == ["episodes.nc", "summary.parquet"]


def test_atomic_writer_and_reader_refuse_special_files(tmp_path):
    for kind, path in _special(tmp_path).items():
        with pytest.raises(OutputPathError, match=f"is {kind}"):
            write_json_atomic(path, {"a": 1})
        with pytest.raises(ValueError, match=f"is {kind}.*not a regular file"):
            read_regular_file(path, 100, "trace file")
    big = tmp_path / "big"
    big.write_bytes(b"0" * 101)
    with pytest.raises(ValueError, match="101 bytes, more than the limit of 100"):
        read_regular_file(big, 100, "trace file")
    link = tmp_path / "l"
    link.symlink_to(big)
    with pytest.raises(OutputPathError, match="symbolic link"):
        check_output_file(link)
    check_output_file(link, replace_symlink=True)
    check_output_file(tmp_path / "absent")


def test_simulate_and_sweep_create_absent_parents(tmp_path, capsys):
    out = tmp_path / "runs" / "b"
    code = main(["simulate", "thesis-ch2", "--out", str(out), *SMALL])
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["episodes.nc", "summary.parquet"]
    assert f"created folder {tmp_path / 'runs'}/" in stdout.splitlines(), stdout
    sweep = tmp_path / "sweeps" / "T"
    code = main(["sweep", "thesis-ch2", *SMALL, "--grid", "network.sensor.T=2,3", "--no-plots",
                 "--out", str(sweep)])  # fmt: skip
    stdout, err = capsys.readouterr()
    assert code == 0, err
    assert (sweep / "sweep.parquet").is_file()
    assert f"created folder {tmp_path / 'sweeps'}/" in stdout.splitlines(), stdout


def test_refused_runs_leave_no_parent_folders(tmp_path, capsys):
    """Bad input found before the run (a bad key) or inside it (x0 outside the feasible
    region, found by the design in the campaign) leaves none of the folders it would make."""
    far = ("--set", "simulation.x0=[100.0, 100.0]")
    for extra in (("--set", "design.N=0"), (*far, "--workers", "1"), far):
        code = main(["simulate", "thesis-ch2", "--out", str(tmp_path / "a/b/c"), *SMALL, *extra])
        err = capsys.readouterr().err
        assert code == 2 and len(err.splitlines()) == 1, err
        assert list(tmp_path.iterdir()) == [], extra
    code = main(["sweep", "thesis-ch2", *SMALL, "--grid", "design.N=0,1", "--out",
                 str(tmp_path / "s/T")])  # fmt: skip
    assert code == 2 and list(tmp_path.iterdir()) == [], capsys.readouterr().err


def test_parents_never_made_in_a_file_or_through_a_link(tmp_path, capsys):
    outside = tmp_path / "outside"
    outside.mkdir()
    (tmp_path / "link").symlink_to(outside)
    (tmp_path / "dangling").symlink_to(tmp_path / "nothing")
    (tmp_path / "file").write_text("")
    cases = [
        ("link", "is a symbolic link; lossympc creates folders only inside real folders"),
        ("dangling", "is a symbolic link to no folder"),
        ("file", "is a regular file, not a folder"),
    ]
    for name, fragment in cases:
        for args in (["sets", "thesis-ch2", *GAINS, "--out", f"{tmp_path / name}/new/s.json"],
                     ["simulate", "thesis-ch2", *SMALL, "--out", f"{tmp_path / name}/new/b"]):
            code = main(args)
            err = capsys.readouterr().err
            assert code == 2 and len(err.splitlines()) == 1, err
            assert f"'{tmp_path / name}' {fragment}" in err, err
    assert list(outside.iterdir()) == [] and not (tmp_path / "nothing").exists()
    assert (tmp_path / "file").read_text() == ""
    # --force accepts the link to a folder: the folders are made in the folder it points to
    code = main(["sets", "thesis-ch2", *GAINS, "--out", f"{tmp_path}/link/new/s.json", "--force"])
    assert code == 0, capsys.readouterr().err
    assert (outside / "new" / "s.json").is_file()


def test_folders_to_create_creates_nothing(tmp_path):
    target = tmp_path / "a" / "b" / "c"
    assert folders_to_create(target) == [tmp_path / "a", tmp_path / "a/b", target]
    assert list(tmp_path.iterdir()) == []
    assert make_dirs(target) == [tmp_path / "a", tmp_path / "a/b", target] and target.is_dir()
    assert folders_to_create(target) == [] and make_dirs(target) == []
    remove_created([tmp_path / "a", tmp_path / "a/b", target])
    assert list(tmp_path.iterdir()) == []
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputPathError, match="is a regular file, not a folder"):
        make_dirs(tmp_path / "f" / "x")
