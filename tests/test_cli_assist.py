"""`exotwin run --headless --assist-as-needed`: a headless session with assist-as-needed on
from its start, within the bounds given per joint, its changes with their reasons in the
record and in the output; what does not fit is one line and writes nothing."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from server.cli import main
from sessions import assist_as_needed as aan
from sessions import store
from tests.cli_support import exotwin

RUN = ["run", "elbow_assist", "--device", "elbow", "--headless", "--patient", "P-1"]
BOUNDS = (0.3, 0.8)
STEP = 0.05
SWITCH = ["--assist-as-needed", "range=0.9", "--aan-min", "0.3", "--aan-max", "0.8"]


@pytest.fixture(scope="module")
def db(tmp_path_factory: pytest.TempPathFactory, built_fmus: dict[str, Path]) -> Path:
    path = tmp_path_factory.mktemp("cli-aan") / "clinic.sqlite"
    conn = store.open_store(path)
    store.add_patient(conn, "P-1", body_mass_kg=70, height_m=1.75, sex="male",
                      affected_side="right")
    conn.close()
    return path


def test_a_headless_session_adapts_k_g_within_its_bounds(db: Path) -> None:
    """The simulated patient reaches about 90 % of the range at k_g 60 %, above the 75 %
    target: k_g comes down after each repetition but the last, by at most the largest
    step, never below its lowest; the record says so, and replays bit for bit."""
    out = exotwin(*RUN, "--set", "reps=5", "--set", "period_s=2.5", "--set", "rest_s=0.5",
                  "--set", "assist_gain=0.6", "--assist-as-needed", "range=0.75",
                  "--aan-min", str(BOUNDS[0]), "--aan-max", str(BOUNDS[1]),
                  "--aan-step", str(STEP), "--aan-window", "1", "--json", db=db)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "completed"
    settings = doc["assist_as_needed"]["settings"]
    assert settings["min_gain"] == {"elbow": BOUNDS[0]} and settings["window"] == 1
    changes = doc["assist_as_needed"]["changes"]
    gains = [0.6, *(c["after"] for c in changes)]
    assert len(changes) == 4, changes  # after repetitions 1-4
    assert all(0 < a - b <= STEP + 1e-9 for a, b in zip(gains, gains[1:], strict=False))
    assert all(BOUNDS[0] <= g <= BOUNDS[1] for g in gains)
    assert changes[0]["reason"].startswith("elbow k_g 60 -> 55 %: the last repetition "
                                           "reached ")
    assert changes[0]["reason"].endswith("above the 75 % of the range target")
    conn = store.open_store(db)
    logged = [c for c in store.list_parameter_changes(conn, doc["session"])
              if c.changed_by == aan.BY]
    assert [float(c.new_value) for c in logged] == gains[1:]
    switched = store.list_events(conn, doc["session"], kind=aan.SWITCH_EVENT)
    assert len(switched) == 1 and switched[0].details["on"]
    conn.close()
    replay = exotwin("replay", str(doc["session"]), db=db)
    assert replay.returncode == 0, replay.stdout + replay.stderr


@pytest.mark.parametrize(("extra", "words"), [
    (["--assist-as-needed", "speed=1"], "--assist-as-needed takes TARGET=VALUE with a target "
                                        "of range, effort_share, tracking_error"),
    (["--assist-as-needed", "range=0.9", "--aan-min", "0.3"], "needs the bounds of k_g"),
    (["--aan-min", "0.3", "--aan-max", "0.8"], "give its target too"),
    (["--assist-as-needed", "range=0.9", "--aan-min", "hip=0.3", "--aan-max", "0.8"],
     "elbow has no joint 'hip'; it has elbow"),
    (["--assist-as-needed", "range=0.9", "--aan-min", "low", "--aan-max", "0.8"],
     "--aan-min: 'low' is not a number"),
    (["--assist-as-needed", "range=0.9", "--aan-min", "0.3", "--aan-max", "1.2"],
     "the bounds of k_g of elbow must satisfy 0 <= minimum <= maximum <= 100 % (the elbow "
     "device's), not 30-120 %"),
    (["--assist-as-needed", "range=0.9", "--aan-min", "0.3", "--aan-max", "0.8", "--set",
      "assist_gain=0.9"], "k_g of elbow is 90 %, outside the bounds 30-80 %"),
    (["--assist-as-needed", "range=1.5", "--aan-min", "0.3", "--aan-max", "0.8"],
     "the range target 1.5 is outside [0.05, 1]"),
])
def test_what_does_not_fit_is_one_line_and_writes_nothing(
        db: Path, capsys: pytest.CaptureFixture[str], extra: list[str], words: str) -> None:
    conn = store.open_store(db)
    before = len(store.list_sessions(conn))
    assert main([*RUN, *extra, "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err, err
    assert len(store.list_sessions(conn)) == before
    conn.close()


@pytest.mark.parametrize(("argv", "words"), [
    # a protocol without k_g, an assessment
    (["run", "cpm", "--device", "elbow", "--headless", *SWITCH],
     "Continuous passive motion has no k_g to adapt"),
    (["run", "range_of_motion", "--device", "elbow", "--headless", *SWITCH],
     "has no k_g to adapt"),
    # the bounds per joint, the later for one joint: the knee's lowest is above its k_g
    # in force (50 %), the ankle's is not
    (["run", "knee_ankle_assist", "--device", "knee_ankle", "--headless", *SWITCH,
      "--aan-min", "knee=0.6"], "k_g of knee is 50 %, outside the bounds 60-80 %"),
    (["run", "elbow_assist", "--device-id", "el-1", *SWITCH],
     "--assist-as-needed runs with --headless"),
])
def test_a_session_it_cannot_adapt_is_refused(
        db: Path, capsys: pytest.CaptureFixture[str], argv: list[str], words: str) -> None:
    conn = store.open_store(db)
    before = len(store.list_sessions(conn))
    assert main([*argv, "--patient", "P-1", "--db", str(db)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and words in err, err
    assert len(store.list_sessions(conn)) == before
    conn.close()
