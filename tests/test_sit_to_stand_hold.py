"""The sit-to-stand device's default law in a session: it rises along the Bézier reference
and holds the standing posture of Table VI.2 still, without flipping its torque between
the actuators' caps (a real headless session on the compiled virtual-device FMU, with
the simulated wearer, into a real SQLite file).

Measured on this session (per joint ankle, knee, hip; torque per tick = the largest
|Δ motor command| between consecutive 1 ms ticks, both sides of a joint together); the
first two columns on the firmware before its reference was carried on with its
acceleration between setpoints and its coupling cut with a saturated joint
(sit_to_stand.c `reference`, `feasible_torques`):

| | old default: GPI, J_e = diag M(seated) | GPI, J_e = M(q) | default: PID, J_e = M(q) |
|---|---|---|---|
| standing hold, N·m/tick | 240 / 480 / 280 (cap to cap) | 240 / 480 / 280 | 0.42 / 0.23 / 0.11 |
| rise (Table VI.2's last segment), N·m/tick | 240 / 480 / 280 | 240 / 480 / 280 | 4.1 / 2.1 / 2.1 |
| stand-up from the seat (legs, hip), N·m/tick | 240 / 370 / 14 | 199 / 242 / 153 | 32 / 16 / 11 |
| hold's end − (84°, 4°, 4°), deg | −0.08 / 0.27 / 0.02 | −4.0 / −3.3 / 4.6 | −0.01 / 0.02 / −0.01 |
| largest |q − q_d| in the rise, deg | 0.5 / 0.5 / 0.4 | 6.3 / 6.0 / 16.9 | 1.1 / 4.8 / 4.6 |
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest

from fmus.sit_to_stand import JOINTS, REFERENCE_POSTURES
from sessions import store
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry

SESSION = {"reps": 1, "erect_s": 2.0, "rest_s": 0.5}  # 'slow', the protocol's default pace
# Bounds, per joint. A hold that swings its torque by more than 1 N·m in a millisecond is
# not still; the old default swung 480 N·m, the knee's whole range.
HOLD_SWING_NM = 1.0
RISE_SWING_NM = 10.0
STAND_UP_SWING_NM = 40.0  # the seated start: the seat's friction and 10 ms setpoints
POSTURE_TOLERANCE_DEG = 0.5  # after the 2 s hold (the reproductions' is 2°)
RISE_ERROR_DEG = 6.0


@dataclass(frozen=True)
class Phases:
    command: np.ndarray  # N·m, rows ticks, columns ankle, knee, hip
    angle: np.ndarray  # deg
    setpoint: np.ndarray  # deg
    windows: dict[str, slice]  # the first of each phase


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory, built_fmus: object) -> Phases:
    conn = store.open_store(tmp_path_factory.mktemp("sit_to_stand_hold") / "clinic.sqlite")
    store.add_patient(conn, "HOLD-1", body_mass_kg=68.0, height_m=1.72, sex="female",
                      affected_side="right")
    runner = run_headless(conn, "sit_to_stand", "sit_to_stand", "HOLD-1", SESSION, seed=7)
    assert store.get_session(conn, runner.session_id).status == "completed"
    channels = read_telemetry(conn, runner.session_id).channels
    marks = [(e.tick, e.message.removeprefix("phase "))
             for e in store.list_events(conn, runner.session_id) if e.kind == "phase"]
    windows: dict[str, slice] = {}
    for (start, name), (stop, _) in zip(marks, marks[1:], strict=False):
        windows.setdefault(name, slice(start, stop))

    def columns(field: str) -> np.ndarray:
        return np.column_stack([channels[f"{j}_{field}"] for j in JOINTS])

    return Phases(columns("motor_command"), np.degrees(columns("angle")),
                  np.degrees(columns("setpoint")), windows)


def swing(s: Phases, *phases: str) -> np.ndarray:
    """The largest tick-to-tick change of each joint's command over the phases (N·m)."""
    return np.max([np.abs(np.diff(s.command[s.windows[p]], axis=0)).max(axis=0)
                   for p in phases], axis=0)


def test_the_standing_hold_keeps_its_torque_still(session: Phases) -> None:
    assert session.windows["erect"].stop - session.windows["erect"].start >= 2000
    assert np.all(swing(session, "erect") < HOLD_SWING_NM)


def test_the_hold_ends_at_table_vi2s_standing_posture(session: Phases) -> None:
    standing = np.degrees(REFERENCE_POSTURES["standing_table_vi2"])
    end = session.angle[session.windows["erect"].stop - 1]
    np.testing.assert_allclose(end, standing, atol=POSTURE_TOLERANCE_DEG)


def test_the_rise_tracks_the_reference_without_torque_kicks(session: Phases) -> None:
    rise = session.windows["up"]
    assert np.all(swing(session, "up") < RISE_SWING_NM)
    error = np.abs(session.angle[rise] - session.setpoint[rise]).max(axis=0)
    assert np.all(error < RISE_ERROR_DEG)
    # it does rise: the knee goes from the trunk-forward posture's 75° to standing
    assert session.angle[rise.start, 1] > 60.0 > 10.0 > session.angle[rise.stop - 1, 1]


def test_standing_up_from_the_seat_has_no_cap_to_cap_swing(session: Phases) -> None:
    assert np.all(swing(session, "legs", "hip") < STAND_UP_SWING_NM)
