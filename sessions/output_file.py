"""Files written at the user's request (exports, report plots): whole or not at all,
private, and never onto the store they were read from.

A file is first written under a hidden temporary name in its target folder (the same file
system, so the final rename is atomic), created 0600 whatever the umask, synced, then
renamed into place: nobody sees half a file, and a failure (an exception of the writer, a
full disk) removes the temporary file, so nothing is left behind. An existing file is kept
unless `replace=True`, and even then the files of an open store (its database, -wal, -shm
and -journal) are refused, compared by real path and by inode rather than by the name given:
a symlink or a hard link to the database is the database.

A small window remains between the existence check and the rename, in which a file created
by another program would be replaced; a hard-link based no-replace rename would close it,
but FAT media (a clinic's USB stick) have no hard links.
"""

from __future__ import annotations

import contextlib
import io
import os
import secrets
import sqlite3
import stat
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import BinaryIO, TextIO

PathLike = str | os.PathLike[str]
# The files SQLite keeps next to a database (WAL mode, and rollback journals of other tools).
STORE_SUFFIXES = ("", "-wal", "-shm", "-journal")
PRIVATE_MODE = 0o600


def make_files_private() -> None:
    """For an entry point, before it creates anything: every file and socket this process
    (and its children) creates is its user's alone (umask 077), whatever the shell's umask.
    Files written through `write_file` and a new store are 0600 regardless."""
    os.umask(0o077)


class OutputRefused(ValueError):
    """The file cannot or must not be written: one line for the user, nothing written."""


def store_files(conn: sqlite3.Connection) -> list[Path]:
    """The database file behind `conn` and the files SQLite keeps beside it (none for an
    in-memory database)."""
    files = []
    for _, name, filename in conn.execute("PRAGMA database_list").fetchall():
        if name == "main" and filename:
            files += [Path(filename + suffix) for suffix in STORE_SUFFIXES]
    return files


def _same_file(target: Path, other: Path) -> bool:
    if os.path.realpath(target) == os.path.realpath(other):
        return True
    with contextlib.suppress(OSError):  # either one missing: not the same file
        return os.path.samefile(target, other)
    return False


def check_target(path: PathLike, *, replace: bool = False,
                 protect: Iterable[PathLike] = ()) -> Path:
    """Refuse (OutputRefused) a target that must not be written; return it as a Path."""
    target = Path(path)
    for protected in protect:
        if _same_file(target, Path(protected)):
            raise OutputRefused(f"{target} is the store's own file {protected}: "
                                "choose another file to write")
    folder = target.parent
    if not folder.is_dir():
        raise OutputRefused(f"cannot write {target}: folder {folder} does not exist")
    if target.is_dir():
        raise OutputRefused(f"cannot write {target}: it is a folder; give a file name")
    try:
        info = target.lstat()
    except FileNotFoundError:
        return target
    if not replace:
        raise OutputRefused(f"{target} already exists: pass --force to replace it")
    if not (stat.S_ISREG(info.st_mode) or stat.S_ISLNK(info.st_mode)):
        raise OutputRefused(f"cannot replace {target}: it is not a regular file")
    return target


def write_file(path: PathLike, write: Callable[[BinaryIO], None], *, replace: bool = False,
               protect: Iterable[PathLike] = ()) -> Path:
    """Write `path` through `write(binary file)`, atomically and 0600; see the module doc."""
    protect = list(protect)
    target = check_target(path, replace=replace, protect=protect)
    temp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.part")
    try:
        fd = os.open(temp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, PRIVATE_MODE)
    except OSError as exc:
        raise OutputRefused(f"cannot write {target}: {exc.strerror}") from None
    try:
        try:
            with os.fdopen(fd, "wb") as handle:
                write(handle)
                handle.flush()
                os.fsync(handle.fileno())
            check_target(target, replace=replace, protect=protect)  # again, just before
            os.replace(temp, target)
        except OSError as exc:  # a full disk, media pulled out: the user's to fix, not a bug
            raise OutputRefused(f"cannot write {target}: {exc.strerror or exc}") from exc
    except BaseException:
        temp.unlink(missing_ok=True)
        raise
    _sync_folder(target.parent)
    return target


def write_text_file(path: PathLike, write: Callable[[TextIO], None], *,
                    replace: bool = False, protect: Iterable[PathLike] = ()) -> Path:
    """`write_file` for text: UTF-8, line endings exactly as `write` gives them."""

    def binary(handle: BinaryIO) -> None:
        text = io.TextIOWrapper(handle, encoding="utf-8", newline="")
        write(text)
        text.flush()
        text.detach()  # leave the binary file open for write_file to sync

    return write_file(path, binary, replace=replace, protect=protect)


def _sync_folder(folder: Path) -> None:
    """Make the rename itself durable."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)

