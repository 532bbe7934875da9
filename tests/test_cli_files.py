"""Files the `exotwin` commands write (issue 13): an export never destroys the store, keeps
an existing file unless told, is written whole or not at all, and is private (0600).

Every refusal is checked the same way: exit 2, one line naming the file and the cause, and
the store unchanged (integrity check and the row count of every table, before and after)."""

from __future__ import annotations

import os
import resource
import stat
from pathlib import Path

import pytest
from cli_support import assert_refused, exotwin, make_clinic, store_state

from sessions import export, store
from sessions.output_file import OutputRefused


@pytest.fixture(scope="module")
def db(tmp_path_factory) -> Path:
    return make_clinic(tmp_path_factory.mktemp("files") / "victim.sqlite")


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def _leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".part"))


@pytest.mark.parametrize("fmt", ["csv", "json", "mcap"])
@pytest.mark.parametrize("force", [False, True])
def test_export_onto_the_database_is_refused_even_with_force(db, fmt, force):
    before, size = store_state(db), db.stat().st_size
    out = exotwin("export", "1", "--format", fmt, "--out", str(db),
                  *(["--force"] if force else []), db=db)
    assert_refused(out, str(db), "store's own file")
    assert store_state(db) == before and before.integrity == "ok"
    assert db.stat().st_size == size
    assert _leftovers(db.parent) == []


@pytest.mark.parametrize("alias", ["symlink", "hardlink", "wal", "shm", "dotted", "relative"])
def test_export_onto_another_name_of_the_store_is_refused(db, alias, tmp_path):
    """The same file under another name is still the store (compared by inode and real path),
    and so are the WAL and SHM files whether or not they exist right now."""
    before = store_state(db)
    if alias == "symlink":
        target = tmp_path / "innocent.csv"
        target.symlink_to(db)
    elif alias == "hardlink":
        target = db.parent / "innocent-hard.csv"
        os.link(db, target)
    elif alias == "dotted":  # a string: Path would normalise the detour away
        target = f"{db.parent}/./../{db.parent.name}/{db.name}"
    elif alias == "relative":  # from another working folder
        target = os.path.relpath(db, tmp_path)
    else:
        target = Path(f"{db}-{alias}")
    try:
        out = exotwin("export", "1", "--out", str(target), "--force", db=db, cwd=tmp_path)
        assert_refused(out, "store's own file")
        assert store_state(db) == before
    finally:
        if alias == "hardlink":
            target.unlink()


def test_an_existing_file_is_kept_without_force_and_replaced_whole_with_it(db, tmp_path):
    target = tmp_path / "report.csv"
    target.write_text("a clinician's own notes\n")
    before = store_state(db)
    out = exotwin("export", "1", "--out", str(target), db=db)
    assert_refused(out, str(target), "already exists", "--force")
    assert target.read_text() == "a clinician's own notes\n"
    assert store_state(db) == before

    out = exotwin("export", "1", "--out", str(target), "--force", db=db)
    assert out.returncode == 0, out.stderr
    assert target.read_text().startswith("tick,time_s,")
    assert _mode(target) == 0o600
    assert _leftovers(tmp_path) == []


@pytest.mark.parametrize("fmt", ["csv", "json", "mcap"])
def test_exports_are_private_whatever_the_umask(db, tmp_path, fmt):
    target = tmp_path / f"out.{fmt}"
    out = exotwin("export", "1", "--format", fmt, "--out", str(target), db=db,
                  preexec=lambda: os.umask(0o022))
    assert out.returncode == 0, out.stderr
    assert _mode(target) == 0o600
    assert target.stat().st_size > 0


def test_mcap_default_name_is_kept_too(db, tmp_path):
    first = exotwin("export", "1", "--format", "mcap", db=db, cwd=tmp_path)
    assert first.returncode == 0, first.stderr
    written = tmp_path / "session-1.mcap"
    content = written.read_bytes()
    again = exotwin("export", "1", "--format", "mcap", db=db, cwd=tmp_path)
    assert_refused(again, "session-1.mcap", "already exists")
    assert written.read_bytes() == content


@pytest.mark.parametrize("where, message", [
    ("folder", "it is a folder"),
    ("missing/out.csv", "does not exist"),
])
def test_export_to_a_folder_or_a_missing_folder_is_refused(db, tmp_path, where, message):
    (tmp_path / "folder").mkdir()
    before = store_state(db)
    out = exotwin("export", "1", "--out", str(tmp_path / where), db=db)
    assert_refused(out, str(tmp_path / where), message)
    assert store_state(db) == before
    assert not (tmp_path / "missing").exists()


@pytest.mark.parametrize("fmt", ["csv", "mcap"])
def test_a_failed_export_leaves_nothing_behind(db, tmp_path, fmt):
    """A file-size limit (RLIMIT_FSIZE, as a quota or a full stick would) makes the write
    fail part-way: one line, exit 2, and neither the file nor a temporary one is left."""
    whole = tmp_path / f"whole.{fmt}"
    assert exotwin("export", "1", "--format", fmt, "--out", str(whole), db=db).returncode == 0
    limit = whole.stat().st_size // 2
    folder = tmp_path / "stick"
    folder.mkdir()
    before = store_state(db)

    def small_quota() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    target = folder / f"cut.{fmt}"
    out = exotwin("export", "1", "--format", fmt, "--out", str(target), db=db,
                  preexec=small_quota)
    assert_refused(out, str(target), "too large")
    assert list(folder.iterdir()) == []
    assert store_state(db) == before


def test_library_exports_refuse_the_store_too(db):
    conn = store.open_store(db)
    try:
        for write in (export.telemetry_csv, export.metrics_csv, export.session_json):
            with pytest.raises(OutputRefused, match="store's own file"):
                write(conn, 1, db, replace=True)
        with pytest.raises(OutputRefused, match="store's own file"):
            export.patient_history_csv(conn, "P-7", Path(f"{db}-wal"), replace=True)
    finally:
        conn.close()
    assert store_state(db).integrity == "ok"
