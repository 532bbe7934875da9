"""Which process writes a session, and whether it still can (Linux /proc).

A session's `owner` is host/boot id/pid/start time: a pid alone is reused after the
process dies, and a start time alone repeats across reboots. Opening the store marks
sessions whose owner is gone as aborted (sessions.store.recover_interrupted_sessions).
"""

from __future__ import annotations

import os
import socket


def _read_proc(path: str) -> str | None:
    try:
        with open(path, encoding="ascii", errors="replace") as handle:
            return handle.read().strip()
    except OSError:
        return None


def _boot_id() -> str:
    return _read_proc("/proc/sys/kernel/random/boot_id") or "-"


def _proc_start(pid: int) -> str | None:
    """Start time of `pid` in clock ticks since boot, or None if unknown/gone/zombie."""
    stat = _read_proc(f"/proc/{pid}/stat")
    if stat is None:
        return None
    # The command name (field 2) may contain spaces and ')': split after the last ')'.
    rest = stat[stat.rfind(")") + 2 :].split()
    if rest[0] in ("Z", "X"):  # a zombie holds its pid but will never write again
        return None
    return rest[19]


def _identity(pid: int) -> str:
    start = _proc_start(pid) if os.path.isdir("/proc") else "-"
    return f"{socket.gethostname()}/{_boot_id()}/{pid}/{start or '-'}"


def current_owner() -> str:
    """This process's identity as stored in `sessions.owner`.

    host/boot id/pid/start time: a pid alone is reused after the process
    dies, and start time alone repeats across reboots.
    """
    return _identity(os.getpid())


def owner_alive(owner: str | None) -> bool:
    """Whether the process that wrote `owner` may still be writing its session."""
    if not owner:
        return False
    parts = owner.split("/")
    if len(parts) != 4:
        return False
    host, boot, pid_text, start = parts
    # Another host cannot be checked; SQLite WAL does not work across hosts
    # anyway, so a session of another host can only be a leftover.
    if host != socket.gethostname() or boot != _boot_id() or not pid_text.isdigit():
        return False
    pid = int(pid_text)
    if os.path.isdir("/proc"):
        return start != "-" and _proc_start(pid) == start
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
