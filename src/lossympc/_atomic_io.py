"""Atomic file writes: a temporary file beside the target, flushed, then renamed.

Readers never see a half-written file, and a failed write leaves the target as it was.
``tempfile.mkstemp`` creates files readable by their owner only (0600); a result renamed
from one would keep that mode, unlike a file written directly, so :func:`mkstemp` here
gives the temporary file the mode a plain ``open(path, "w")`` would (0666 less the umask).

Outputs are regular files only: :func:`check_output_file` refuses a target that exists as a
device node, FIFO, socket or folder, and a symbolic link unless ``replace_symlink`` (the
link itself is then replaced; a write never follows a link). :func:`check_output_dir` and
:func:`ensure_dir` do the same for output folders and the folders inside them, so no write
follows a symbolic link out of an output folder. Absent parents of an output are created
like ``mkdir -p`` (:func:`make_dirs`), but only inside a real folder and only when the
caller's checks have passed. Every writer goes through this module (:func:`atomic_path`
checks its target).
"""

from __future__ import annotations

import contextlib
import json
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from lossympc.errors import LossyMPCError


def _umask() -> int:
    old = os.umask(0)
    os.umask(old)
    return old


_MODE = 0o666 & ~_umask()


def mkstemp(**kwargs: str | os.PathLike) -> tuple[int, str]:
    """:func:`tempfile.mkstemp` with the permissions of a newly created ordinary file."""
    fd, path = tempfile.mkstemp(**kwargs)  # type: ignore[call-overload]
    os.fchmod(fd, _MODE)
    return fd, path


class OutputPathError(LossyMPCError, ValueError):
    """An output path that exists as something other than a regular file (or folder)."""


def file_kind(mode: int) -> str:
    """What ``stat`` mode ``mode`` is, in words ("a regular file", "a FIFO", ...)."""
    for test, name in (
        (stat.S_ISREG, "a regular file"),
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISLNK, "a symbolic link"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
    ):
        if test(mode):
            return name
    return "a special file"


def check_output_file(
    path: str | os.PathLike, option: str = "output", *, replace_symlink: bool = False
) -> None:
    """Raise :class:`OutputPathError` unless ``path`` is absent or a regular file (or, with
    ``replace_symlink``, a symbolic link, which a write then replaces without following).

    ``option`` names the path in the message (e.g. ``"--out"``)."""
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):  # absent (a parent may be a file)
        return
    if stat.S_ISREG(st.st_mode) or (stat.S_ISLNK(st.st_mode) and replace_symlink):
        return
    kind = file_kind(st.st_mode)
    hint = (
        "; lossympc does not write through links: add --force to replace the link itself, "
        "or pick another path"
        if stat.S_ISLNK(st.st_mode)
        else "; lossympc writes only regular files: pick another path"
    )
    if stat.S_ISDIR(st.st_mode):
        hint = "; give a file name inside it"
    raise OutputPathError(f"{option} {os.fspath(path)}: is {kind}{hint}")


def folders_to_create(
    folder: str | os.PathLike,
    option: str = "--out",
    *,
    follow_symlink: bool = False,
    shown: str | os.PathLike | None = None,
) -> list[Path]:
    """The absent folders (``folder`` included) that :func:`make_dirs` would create for
    ``folder``, outermost first; ``[]`` when ``folder`` exists (whatever it is).

    Checked like ``mkdir -p`` would need, but stricter: the nearest existing ancestor, in
    which the first folder would be created, must be a real folder (a symbolic link to one
    only with ``follow_symlink``, i.e. ``--force``); a regular file, a special file or a
    link to anything else there raises :class:`OutputPathError` naming it. Nothing is
    created. ``option`` and ``shown`` (default ``folder``: e.g. the file to be written in
    it) name the path in the message (e.g. ``"--out runs/a/sets.json"``)."""
    folder = Path(folder)
    name = os.fspath(folder if shown is None else shown)
    missing: list[Path] = []
    p = folder
    while not os.path.lexists(p):
        missing.insert(0, p)
        if p.parent == p:
            break
        p = p.parent
    if not missing or p in missing:  # exists, or nothing of the path exists (cwd gone)
        return missing
    st = os.lstat(p)
    if stat.S_ISDIR(st.st_mode):
        return missing
    first = missing[0]
    if stat.S_ISLNK(st.st_mode):
        if os.path.isdir(p):
            if follow_symlink:
                return missing
            raise OutputPathError(
                f"{option} {name}: '{p}' is a symbolic link; lossympc creates folders only "
                f"inside real folders: add --force to create '{first}' in the folder it points "
                "to, or pick another path"
            )
        raise OutputPathError(
            f"{option} {name}: '{p}' is a symbolic link to no folder, so '{first}' cannot "
            "be created; pick another path"
        )
    raise OutputPathError(
        f"{option} {name}: '{p}' is {file_kind(st.st_mode)}, not a folder, so '{first}' "
        "cannot be created in it; pick another path"
    )


def make_dirs(
    folder: str | os.PathLike, option: str = "--out", *, follow_symlink: bool = False
) -> list[Path]:
    """Create ``folder`` and its absent parents, like ``mkdir -p`` but checked as in
    :func:`folders_to_create` (never inside a file, a link only with ``follow_symlink``) and
    one level at a time, each new level verified to be a real folder (a link that appears
    meanwhile is refused, not followed). Return the folders created, outermost first (the
    caller may remove them, innermost first, when the work that needed them fails)."""
    created: list[Path] = []
    for p in folders_to_create(folder, option, follow_symlink=follow_symlink):
        try:
            p.mkdir()
            created.append(p)
        except FileExistsError:
            pass
        st = os.lstat(p)
        if not stat.S_ISDIR(st.st_mode):
            raise OutputPathError(
                f"{option} {folder}: '{p}' is {file_kind(st.st_mode)}, not a folder; lossympc "
                "writes only into real folders: move it away or pick another path"
            )
    return created


def remove_created(created: list[Path]) -> None:
    """Remove the folders :func:`make_dirs` created, innermost first, where still empty."""
    for p in reversed(created):
        with contextlib.suppress(OSError):
            p.rmdir()


def check_output_dir(
    path: str | os.PathLike, option: str = "--out", *, follow_symlink: bool = False
) -> None:
    """Raise :class:`OutputPathError` unless ``path`` is a folder, or absent and creatable
    (its absent parents included, see :func:`folders_to_create`). A symbolic link to a
    folder is accepted only with ``follow_symlink`` (``--force``). Nothing is created."""
    path = Path(path)
    try:
        st = os.lstat(path)
    except (FileNotFoundError, NotADirectoryError):
        folders_to_create(path, option, follow_symlink=follow_symlink)
        return
    if stat.S_ISDIR(st.st_mode):
        return
    if stat.S_ISLNK(st.st_mode):
        if follow_symlink and path.is_dir():
            return
        raise OutputPathError(
            f"{option} {path}: is a symbolic link; lossympc does not write through links: "
            "add --force to write into the folder it points to, or pick another path"
        )
    kind = "a file" if stat.S_ISREG(st.st_mode) else file_kind(st.st_mode)
    raise OutputPathError(f"{option} {path}: is {kind}; give a folder for the results")


def ensure_dir(
    path: str | os.PathLike, option: str = "output folder", *, follow_symlink: bool = False
) -> Path:
    """Create folder ``path`` if absent, with its absent parents (:func:`make_dirs`; a link
    among the parents only with ``follow_symlink``); raise :class:`OutputPathError` if it
    exists as anything but a real folder (a symbolic link included: writes never follow a
    link out of an output folder)."""
    path = Path(path)
    make_dirs(path, option, follow_symlink=follow_symlink)
    st = os.lstat(path)
    if not stat.S_ISDIR(st.st_mode):
        raise OutputPathError(
            f"{option} {path}: is {file_kind(st.st_mode)}, not a folder; lossympc writes only "
            "into real folders: move it away or pick another --out"
        )
    return path


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(
    path: str | os.PathLike,
    suffix: str = ".tmp",
    *,
    replace_symlink: bool = False,
    sync: bool = True,
) -> Iterator[Path]:
    """Yield a temporary path beside ``path`` (ending in ``suffix``: some writers pick the
    format from it); on success flush it (``sync``: ``fsync``, so it is on disk before the
    rename) and rename it to ``path``, else remove it.

    ``path`` must be absent or a regular file (:func:`check_output_file`), checked before
    anything is written. ``sync=False`` only where a later check catches a file that did not
    reach the disk before a crash (a campaign chunk: its checksum record)."""
    path = Path(path)
    check_output_file(path, replace_symlink=replace_symlink)
    fd, tmp = mkstemp(prefix=f".{path.name}.", suffix=suffix, dir=path.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        if sync:
            _fsync(Path(tmp))
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


def write_text_atomic(
    path: str | os.PathLike, text: str, *, replace_symlink: bool = False, sync: bool = True
) -> None:
    """Write ``text`` (UTF-8) to ``path`` atomically (a regular file; see :func:`atomic_path`)."""
    with atomic_path(path, replace_symlink=replace_symlink, sync=sync) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes_atomic(path: str | os.PathLike, data: bytes, *, sync: bool = True) -> None:
    """Write ``data`` to ``path`` atomically (a regular file; see :func:`atomic_path`)."""
    with atomic_path(path, sync=sync) as tmp, tmp.open("wb") as fh:
        fh.write(data)


class InputFileError(LossyMPCError, ValueError):
    """An input file that is missing, not a regular file, or too large."""


def read_regular_file(path: str | os.PathLike, max_bytes: int, what: str = "file") -> bytes:
    """The bytes of ``path``, which must be a regular file (a symbolic link to one is read)
    of at most ``max_bytes`` bytes. Never blocks on a FIFO nor reads a device.

    Raises :class:`InputFileError` naming ``what`` and the path when it is missing, not a
    regular file, or larger than ``max_bytes``."""
    name = os.fspath(path)

    def check(st: os.stat_result) -> None:
        if not stat.S_ISREG(st.st_mode):
            raise InputFileError(
                f"{what} {name!r} is {file_kind(st.st_mode)}, not a regular file; give a file"
            )
        if st.st_size > max_bytes:
            raise InputFileError(
                f"{what} {name!r} is {st.st_size} bytes, more than the limit of {max_bytes}"
            )

    try:
        check(os.stat(name))
        fd = os.open(name, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except FileNotFoundError:
        raise InputFileError(
            f"{what} {name!r} cannot be read (not found); check the path"
        ) from None
    except OSError as exc:
        raise InputFileError(f"{what} {name!r} cannot be opened ({exc.strerror})") from None
    try:
        st = os.fstat(fd)
        check(st)  # the file opened is the file checked
        with os.fdopen(os.dup(fd), "rb") as fh:
            data = fh.read(min(max_bytes, st.st_size) + 1)
    finally:
        os.close(fd)
    if len(data) > st.st_size:
        raise InputFileError(f"{what} {name!r} grew while it was read; try again")
    return data


def _json_default(obj: Any) -> Any:
    tolist = getattr(obj, "tolist", None)  # NumPy arrays and scalars
    if callable(tolist):
        return tolist()
    raise TypeError(f"cannot write {type(obj).__name__} to JSON")


def write_json_atomic(
    path: str | os.PathLike, obj: Any, *, replace_symlink: bool = False, sync: bool = True
) -> None:
    """``obj`` as strict JSON (no NaN/inf; ValueError otherwise), written atomically."""
    text = json.dumps(obj, indent=2, allow_nan=False, default=_json_default) + "\n"
    write_text_atomic(path, text, replace_symlink=replace_symlink, sync=sync)
