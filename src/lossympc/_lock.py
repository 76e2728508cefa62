"""An exclusive lock on an output folder, held for a whole run (campaigns, sweeps).

:func:`folder_lock` takes ``fcntl.flock(LOCK_EX | LOCK_NB)`` on a lock file in the folder and
writes its PID into it. The kernel drops the lock when the holder dies (SIGKILL included),
so a lock file left behind by a dead process is stale by construction: the next run takes
it over, and the PID it found there is reported (``stale_pid``). A live holder makes a second
run fail at once with :class:`FolderLockedError` naming the holder's PID. The lock file is
removed while the lock is still held, and a run that locked a file which was meanwhile
removed and recreated by another run tries again, so two runs never both think they hold it.
The descriptor is close-on-exec: worker processes started by the run do not inherit it.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from lossympc._atomic_io import file_kind
from lossympc.errors import LossyMPCError

__all__ = ["FolderLock", "FolderLockedError", "folder_lock", "pid_alive"]


class FolderLockedError(LossyMPCError, ValueError):
    """The folder is locked by another run (the message names its PID)."""


@dataclass(frozen=True)
class FolderLock:
    """A held lock: its file, and the PID a stale lock file named (None if none)."""

    path: Path
    stale_pid: int | None


def pid_alive(pid: int) -> bool:
    """Whether a process with this PID exists (``kill(pid, 0)``)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
    except OSError:
        return None
    return int(text) if text.isdigit() else None


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, name: str, what: str = "run") -> Iterator[FolderLock]:
    """Hold an exclusive lock on ``folder`` (lock file ``folder/name``) for the ``with`` body.

    ``what`` ("campaign", "sweep") is used in the refusal message. Raises
    :class:`FolderLockedError` (holder's PID in the message) when another process holds it.
    """
    path = Path(folder) / name
    flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK
    while True:
        try:
            fd = os.open(path, flags, 0o644)
        except OSError as exc:
            raise FolderLockedError(
                f"{path}: cannot open the lock file ({exc.strerror}); "
                "remove it if it is not a regular file, or pick another --out"
            ) from None
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            os.close(fd)
            raise FolderLockedError(
                f"{path}: the lock file is {file_kind(st.st_mode)}; remove it or pick another --out"
            )
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            pid = _read_pid(fd)
            os.close(fd)
            if pid is None:
                holder = "another process (PID not yet written)"
            elif pid_alive(pid):
                holder = f"PID {pid}"
            else:
                holder = f"PID {pid} (which has exited; a process it started still holds it)"
            raise FolderLockedError(
                f"{folder}: another lossympc {what} is using this folder (lock {path} held by "
                f"{holder}); wait for it to finish or pick another --out"
            ) from None
        try:
            now = os.lstat(path)
        except FileNotFoundError:
            now = None
        if now is not None and (now.st_ino, now.st_dev) == (st.st_ino, st.st_dev):
            break
        os.close(fd)  # removed (and maybe recreated) by the previous holder: try again
    try:
        old = _read_pid(fd)
        stale = old if old is not None and old != os.getpid() else None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield FolderLock(path, stale)
    finally:
        with contextlib.suppress(OSError):
            path.unlink()
        os.close(fd)
