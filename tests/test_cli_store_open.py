"""Opening the store from the command line (issue 13): every failure is one line and exit 2
naming the file and the cause; commands that only read never create or migrate a file and
still work on read-only media; files and sockets the commands create are private.

What makes a file read-only here, where the tests run as root (root ignores permission
bits, so a 0444 file in a 0555 folder does not stop it): `chattr +i` (EPERM) and a tmpfs
remounted read-only (EROFS); permission bits are tested by running the command as `nobody`.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import sqlite3
import stat
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest
from cli_support import REPO, assert_refused, exotwin, make_clinic, store_state
from support import wait_until

from sessions import store
from sessions.migrations import LATEST_VERSION

READS = {
    "patients list": ["patients", "list"],
    "history": ["history", "P-7"],
    "export": ["export", "1", "--format", "json"],
}
WRITES = {
    "patients add": ["patients", "add", "P-9", "--mass", "70", "--height", "1.7", "--sex",
                     "male"],
    "run": ["run", "isometric", "--device", "elbow", "--patient", "P-7", "--headless"],
}


@pytest.fixture(scope="module")
def clinic(tmp_path_factory) -> Path:
    """A store with one patient and one session, closed (no -wal or -shm beside it)."""
    path = make_clinic(tmp_path_factory.mktemp("clinic") / "clinic.sqlite")
    assert sorted(p.name for p in path.parent.iterdir()) == ["clinic.sqlite"]
    return path


def _copy(clinic: Path, folder: Path, name: str = "copy.sqlite") -> Path:
    target = folder / name
    shutil.copyfile(clinic, target)
    return target


def _companions(db: Path) -> list[str]:
    return sorted(p.name for p in db.parent.iterdir() if p.name != db.name)


def _reads_work(db: Path, out_dir: Path) -> None:
    listing = exotwin("patients", "list", db=db)
    assert listing.returncode == 0 and "P-7" in listing.stdout, listing.stderr
    history = exotwin("history", "P-7", "--json", db=db)
    assert history.returncode == 0 and '"elbow_assist"' in history.stdout, history.stderr
    target = out_dir / "session-1.csv"
    exported = exotwin("export", "1", "--out", str(target), db=db)
    assert exported.returncode == 0, exported.stderr
    assert target.read_text().startswith("tick,time_s,")


# ---------------------------------------------------------------- files that cannot be opened

@pytest.mark.parametrize("command", [*READS, *WRITES])
def test_a_missing_folder_is_named(tmp_path, command):
    db = tmp_path / "no-such-folder" / "clinic.sqlite"
    out = exotwin(*{**READS, **WRITES}[command], db=db)
    assert_refused(out, str(db), "folder", "does not exist")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("command", [*READS, *WRITES])
@pytest.mark.parametrize("damage, cause", [
    ("text", "not an SQLite database"),
    ("truncated", "damaged (truncated or corrupted)"),
])
def test_a_file_that_is_not_a_whole_database_is_named_and_left_alone(clinic, tmp_path,
                                                                     command, damage, cause):
    db = tmp_path / "damaged.sqlite"
    if damage == "text":
        db.write_text("Dear colleague, the patient's notes follow.\n" * 40)
    else:
        db.write_bytes(clinic.read_bytes()[: clinic.stat().st_size // 2])
    before = db.read_bytes()
    out = exotwin(*{**READS, **WRITES}[command], db=db)
    assert_refused(out, str(db), cause)
    assert db.read_bytes() == before
    assert _companions(db) == []


@pytest.mark.parametrize("command", [*READS, *WRITES])
def test_a_newer_schema_is_refused_and_left_alone(clinic, tmp_path, command):
    db = _copy(clinic, tmp_path)
    raw = sqlite3.connect(db)
    raw.execute(f"PRAGMA user_version = {LATEST_VERSION + 1}")
    raw.close()
    before = store_state(db)
    out = exotwin(*{**READS, **WRITES}[command], db=db)
    assert_refused(out, str(db), "newer than this program's")
    assert store_state(db) == before and before.integrity == "ok"


@pytest.mark.parametrize("command", READS)
def test_reading_commands_do_not_migrate_an_older_schema(tmp_path, command):
    db = tmp_path / "v2.sqlite"
    raw = sqlite3.connect(db, isolation_level=None)
    store.migrate(raw, target=2)
    raw.close()
    before = store_state(db)
    out = exotwin(*READS[command], db=db)
    assert_refused(out, str(db), "schema version 2 is older", "migrates it")
    assert store_state(db) == before and before.user_version == 2


@pytest.mark.parametrize("command", READS)
def test_reading_commands_write_no_schema_into_an_empty_file(tmp_path, command):
    db = tmp_path / "empty.sqlite"
    db.touch()
    out = exotwin(*READS[command], db=db)
    assert_refused(out, str(db), "no exotwin schema")
    assert db.stat().st_size == 0 and _companions(db) == []


@pytest.mark.parametrize("command", READS)
def test_reading_commands_create_no_file(tmp_path, command):
    db = tmp_path / "none.sqlite"
    out = exotwin(*READS[command], db=db)
    assert_refused(out, "no database at", str(db))
    assert list(tmp_path.iterdir()) == []


def test_reading_a_current_store_changes_nothing(clinic, tmp_path):
    db = _copy(clinic, tmp_path)
    before = db.read_bytes()
    _reads_work(db, tmp_path)
    assert db.read_bytes() == before
    assert _companions(db) == ["session-1.csv"]  # the export; no -wal or -shm left


# ---------------------------------------------------------------- files nobody may write

@contextlib.contextmanager
def _immutable(path: Path) -> Iterator[None]:
    made = subprocess.run(["chattr", "+i", str(path)], capture_output=True, text=True)
    if made.returncode != 0:
        pytest.skip(f"chattr +i is not available here: {made.stderr.strip()}")
    try:
        yield
    finally:
        subprocess.run(["chattr", "-i", str(path)], check=True)


def test_an_immutable_file_is_read_but_not_written(clinic, tmp_path):
    media = tmp_path / "archive"
    media.mkdir()
    db = _copy(clinic, media)
    before = store_state(db)
    with _immutable(db):
        _reads_work(db, tmp_path)
        for args in WRITES.values():
            assert_refused(exotwin(*args, db=db), str(db), "immutable",
                           "only reading commands")
        assert _companions(db) == []  # opened immutable: no -wal, no -shm
    assert store_state(db) == before


@contextlib.contextmanager
def _read_only_media(folder: Path, clinic: Path) -> Iterator[Path]:
    """A tmpfs holding a copy of the store, remounted read-only (needs root)."""
    folder.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=16m", "tmpfs", str(folder)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root): {mounted.stderr.strip()}")
    try:
        db = _copy(clinic, folder)
        subprocess.run(["mount", "-o", "remount,ro", str(folder)], check=True)
        yield db
    finally:
        subprocess.run(["umount", str(folder)], check=True)


def test_read_only_media_still_allow_history_and_export(clinic, tmp_path):
    with _read_only_media(tmp_path / "stick", clinic) as db:
        with pytest.raises(OSError):
            (db.parent / "probe").touch()  # the medium really is read-only
        before = store_state(db)
        _reads_work(db, tmp_path)
        for args in WRITES.values():
            assert_refused(exotwin(*args, db=db), str(db), "read-only file system")
        assert store_state(db) == before and _companions(db) == []


def _python_for(as_user) -> tuple[str, dict[str, str]]:
    """An interpreter that user can run, and the environment it needs: this venv's may sit
    under root's 0700 home, then the system's of the same version with this venv's
    packages on its path (skip if neither runs)."""
    system = f"/usr/bin/python{sys.version_info.major}.{sys.version_info.minor}"
    for python, env in ((sys.executable, {}),
                        (system, {"PYTHONPATH": sysconfig.get_paths()["purelib"]})):
        path = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
        try:
            probe = subprocess.run([python, "-c", "import sessions.store"], cwd="/",
                                   preexec_fn=as_user, capture_output=True,
                                   env={**os.environ, "PYTHONPATH": path})
        except OSError:
            continue
        if probe.returncode == 0:
            return python, env
    pytest.skip("user nobody can run neither this interpreter nor the system's")


def test_a_file_read_only_for_its_user_is_read_but_not_written(clinic):
    """A 0444 file in a 0555 folder stops a user other than root: run as `nobody`."""
    if os.geteuid() != 0:
        pytest.skip("needs root to run the command as another user")

    def as_nobody() -> None:
        os.setgid(65534)
        os.setgroups([])
        os.setuid(65534)

    python, env = _python_for(as_nobody)
    top = Path(tempfile.mkdtemp(prefix="exotwin-ro-"))
    try:
        top.chmod(0o755)
        folder = top / "shared"
        folder.mkdir()
        db = _copy(clinic, folder)
        db.chmod(0o444)
        folder.chmod(0o555)
        out_dir = top / "out"
        out_dir.mkdir()
        os.chown(out_dir, 65534, 65534)
        before = store_state(db)
        listing = exotwin("patients", "list", db=db, preexec=as_nobody,
                          env={**env, "HOME": str(out_dir)}, python=python)
        assert listing.returncode == 0 and "P-7" in listing.stdout, listing.stderr
        exported = exotwin("export", "1", "--out", str(out_dir / "s.json"), "--format",
                           "json", db=db, preexec=as_nobody, env={**env, "HOME": str(out_dir)},
                           python=python)
        assert exported.returncode == 0, exported.stderr
        refused = exotwin(*WRITES["patients add"], db=db, preexec=as_nobody,
                          env={**env, "HOME": str(out_dir)}, python=python)
        assert_refused(refused, str(db), "read-only for this user")
        assert store_state(db) == before and _companions(db) == []
    finally:
        (top / "shared").chmod(0o755)
        shutil.rmtree(top)


# ---------------------------------------------------------------- private files and sockets

def _private(path: Path) -> bool:
    return stat.S_IMODE(path.stat().st_mode) & 0o077 == 0


def test_the_store_and_its_wal_and_shm_are_created_private(tmp_path):
    db = tmp_path / "new.sqlite"
    out = exotwin(*WRITES["patients add"], db=db, preexec=lambda: os.umask(0o022))
    assert out.returncode == 0, out.stderr
    assert stat.S_IMODE(db.stat().st_mode) == 0o600
    conn = store.open_store(db)  # the writer keeps its -wal and -shm while open
    try:
        store.add_patient(conn, "P-10", body_mass_kg=70, height_m=1.7, sex="female")
        for suffix in ("-wal", "-shm"):
            assert stat.S_IMODE(Path(f"{db}{suffix}").stat().st_mode) == 0o600, suffix
    finally:
        conn.close()


def test_a_device_unix_socket_is_private(tmp_path):
    """`exotwin device` listening on a unix socket: the socket file is the user's only,
    whatever umask the shell had (the CLI sets 077 before anything is created)."""
    sock = tmp_path / "device.sock"
    proc = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "device", "--sim", "elbow", "--id",
         "el-0000000000aa", "--listen", f"unixsock-stream/{sock}", "--stop-on-stdin-eof"],
        stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        cwd=REPO, preexec_fn=lambda: os.umask(0o022))
    try:
        wait_until(lambda: sock.exists() or proc.poll() is not None, 120, "the socket file")
        assert proc.poll() is None, proc.stderr.read()
        assert stat.S_ISSOCK(sock.stat().st_mode)
        assert _private(sock), oct(sock.stat().st_mode)
    finally:
        proc.stdin.close()
        proc.wait(timeout=60)
