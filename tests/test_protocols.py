"""The exercise protocols on their simulated devices, run headless on real FMUs
into a real SQLite store, and checked against the stored telemetry.

Index convention: the sample at array index i has tick i + 1; an event at
tick k is followed by the samples from index k on, the first ones produced
under the instruction the protocol gave at that step.
"""

from __future__ import annotations

import math
import sqlite3
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from sessions import store
from sessions.controllers.bezier import sit_down_trajectory, stand_up_trajectory
from sessions.headless import run_headless
from sessions.protocols import PROTOCOLS, protocol_class
from sessions.protocols.base import (
    ProtocolError,
    SampleView,
    envelope,
    nominal_torque_capacity,
)
from sessions.protocols.isometric import PUSH_EDGE_S, PUSH_SHARE
from sessions.protocols.sit_to_stand import TIMEOUT_FACTOR, TIMEOUT_MARGIN_S
from sessions.telemetry import read_telemetry

PATIENT = "P-70"
DT = 1e-3  # s, the control period


@dataclass
class Run:
    session: store.Session
    ch: dict[str, np.ndarray]
    events: list[store.Event]
    metrics: dict[str, float]  # whole session
    per_rep: dict[int, dict[str, float]]
    parameters: dict[str, Any]

    def of(self, kind: str) -> list[store.Event]:
        return [e for e in self.events if e.kind == kind]

    def phases(self, name: str) -> list[slice]:
        """Sample windows of every occurrence of a phase (until the next phase)."""
        marks = [(e.tick, e.message.removeprefix("phase ")) for e in self.of("phase")]
        marks.append((len(self.ch["t"]), ""))
        return [slice(a, b) for (a, n), (b, _) in zip(marks, marks[1:], strict=False)
                if n == name]

    def repetitions(self) -> list[slice]:
        starts = {e.details["repetition"]: e.tick for e in self.of("repetition_start")}
        return [slice(starts[e.details["repetition"]], e.tick)
                for e in self.of("repetition_end")]


def run(conn: sqlite3.Connection, kind: str, protocol: str, settings: dict[str, Any],
        seed: int = 3, **kwargs: Any) -> Run:
    runner = run_headless(conn, kind, protocol, PATIENT, settings, seed=seed, **kwargs)
    sid = runner.session_id
    metrics = store.list_metrics(conn, sid)
    per_rep: dict[int, dict[str, float]] = {}
    for m in metrics:
        if m.repetition is not None:
            per_rep.setdefault(m.repetition, {})[m.name] = m.value
    return Run(store.get_session(conn, sid), read_telemetry(conn, sid).channels,
               store.list_events(conn, sid),
               {m.name: m.value for m in metrics if m.repetition is None}, per_rep,
               {k: p.value for k, p in store.get_protocol_parameters(conn, sid).items()})


@pytest.fixture(scope="module")
def conn(tmp_path_factory, built_fmus) -> sqlite3.Connection:
    c = store.open_store(tmp_path_factory.mktemp("protocols") / "clinic.sqlite")
    store.add_patient(c, PATIENT, body_mass_kg=70.0, height_m=1.75, sex="male")
    return c


def test_registry_has_the_exercises():
    assert {"isometric", "isotonic", "isokinetic", "sit_to_stand"} <= set(PROTOCOLS)
    for name in ("isometric", "isotonic", "isokinetic"):
        assert protocol_class(name).kinds == ("knee_ankle", "elbow")
    assert protocol_class("sit_to_stand").kinds == ("sit_to_stand",)


# ---------------------------------------------------------------- isometric

ISOMETRIC = {"reps": 2, "hold_s": 2.0, "rest_s": 1.0}


@pytest.fixture(scope="module", params=["elbow", "knee_ankle"])
def isometric(request, conn) -> tuple[str, Run, Run]:
    """The same holds with the default push and with no push (same seed)."""
    kind = request.param
    return kind, run(conn, kind, "isometric", ISOMETRIC), run(
        conn, kind, "isometric", ISOMETRIC | {"push_nm": 0.0})


def test_isometric_counts_holds_and_hold_time(isometric):
    kind, r, _ = isometric
    assert r.session.status == "completed"
    assert len(r.of("repetition_start")) == len(r.of("repetition_end")) == 2
    assert r.metrics["repetitions"] == 2
    holds = r.phases("hold")
    assert len(holds) == 2
    # the hold lasts hold_s to within one protocol step (10 ms)
    assert [(w.stop - w.start) * DT for w in holds] == pytest.approx([2.0, 2.0], abs=0.011)
    assert r.metrics["hold_time"] == pytest.approx(sum(w.stop - w.start for w in holds) * DT,
                                                   abs=1e-9)
    human = [c for c in r.ch if c.endswith("_human_torque")]
    expected = np.mean([np.abs(r.ch[c][w]).mean() for w in holds for c in human])
    assert r.metrics["hold_mean_human_torque"] == pytest.approx(expected, rel=1e-9)


def test_isometric_device_holds_the_angle_and_resists_the_push(isometric):
    kind, r, calm = isometric
    joint = {"elbow": "elbow", "knee_ankle": "knee"}[kind]
    push = r.parameters["push_nm"]
    assert push == {"elbow": 1.5, "knee_ankle": 5.0}[kind]  # the kind's default
    assert r.parameters["angle_deg"] == {"elbow": 90.0, "knee_ankle": 80.0}[kind]
    hold = math.radians(r.parameters["angle_deg"])
    sign = 1.0 if r.parameters["push_direction"] == "flexion" else -1.0
    sign *= {"elbow": 1.0, "knee_ankle": -1.0}[kind]  # knee–ankle angles fall in flexion
    for w, w0 in zip(r.phases("hold"), calm.phases("hold"), strict=True):
        assert (w.start, w.stop) == (w0.start, w0.stop)  # same timetable with or without push
        angle = r.ch[f"{joint}_angle"][w]
        assert np.abs(angle - hold).max() < math.radians(3.0)  # isometric: the joint stays
        assert np.all(r.ch[f"{joint}_setpoint"][w] == hold)
        # the push is the only difference between the runs: the device takes it up
        device = f"{joint}_device_torque"
        taken = r.ch[device][w].mean() - calm.ch[device][w].mean()
        asked = sign * push * np.mean([envelope(k * DT, 2.0, PUSH_EDGE_S)
                                       for k in range(w.stop - w.start)])
        assert taken == pytest.approx(-asked, rel=0.2)
    assert r.metrics[f"peak_device_torque_{joint}"] == pytest.approx(
        np.abs(r.ch[f"{joint}_device_torque"]).max(), rel=1e-12)


# ---------------------------------------------------------------- isotonic


@pytest.fixture(scope="module")
def isotonic_elbow(conn) -> Run:
    return run(conn, "elbow", "isotonic", {"reps": 2, "period_s": 5.0, "rest_s": 0.5})


@pytest.fixture(scope="module")
def isotonic_knee(conn) -> Run:
    return run(conn, "knee_ankle", "isotonic", {"reps": 1})


def test_isotonic_counts_full_sweeps(isotonic_elbow, isotonic_knee):
    for r, reps, joint, (low, high) in ((isotonic_elbow, 2, "elbow", (20, 110)),
                                        (isotonic_knee, 1, "knee", (50, 88))):
        assert r.metrics["repetitions"] == reps
        assert len(r.of("repetition_end")) == reps and not r.of("partial")
        assert all("full sweep" in e.message for e in r.of("repetition_end"))
        tol = r.parameters["tolerance_deg"]
        for k, w in enumerate(r.repetitions(), start=1):
            angle = np.degrees(r.ch[f"{joint}_angle"][w])
            # a counted sweep reached both ends of the range within tolerance
            assert angle.min() <= low + tol and angle.max() >= high - tol
            rom = angle.max() - angle.min()
            assert rom >= high - low - 2 * tol
            assert r.per_rep[k][f"rom_{joint}"] == pytest.approx(rom, abs=1e-9)


def test_isotonic_load_is_constant_and_opposes_the_resisted_motion(isotonic_elbow,
                                                                   isotonic_knee):
    # elbow: load opposes flexion (angle up); knee–ankle: opposes extension (angle up)
    for r, joint, load in ((isotonic_elbow, "elbow", -1.0), (isotonic_knee, "knee", -4.0)):
        assert r.parameters["load_nm"] == abs(load)
        first = r.of("repetition_start")[0].tick
        end = r.of("finished")[0].tick
        tau = r.ch[f"{joint}_device_torque"][first:end]
        # the actuator's torque is the load (the elbow adds walls at the range ends)
        assert np.median(tau) == pytest.approx(load, abs=0.02 * abs(load))
        assert np.mean(np.abs(tau - load) < 0.05 * abs(load)) > 0.9
        # no load while the patient moves to the start (the elbow's walls aside)
        move = r.phases("move")[0]
        angle = np.degrees(r.ch[f"{joint}_angle"][move])
        inside = (angle > r.parameters["low_deg"] + 1) & (angle < r.parameters["high_deg"] - 1)
        assert inside.sum() > 100
        assert np.abs(r.ch[f"{joint}_device_torque"][move][inside]).max() < 0.05 * abs(load)
    peak = np.abs(isotonic_elbow.ch["elbow_device_torque"]).max()
    assert isotonic_elbow.metrics["peak_device_torque_elbow"] == pytest.approx(peak, rel=1e-12)
    share = isotonic_elbow.per_rep[1]["effort_share_elbow"]
    w = isotonic_elbow.repetitions()[0]
    h = np.abs(isotonic_elbow.ch["elbow_human_torque"][w]).sum()
    d = np.abs(isotonic_elbow.ch["elbow_device_torque"][w]).sum()
    # the metric uses the twin's estimate of the human torque: close to the true one
    assert share == pytest.approx(h / (h + d), abs=0.01)


def test_isotonic_gives_up_on_a_patient_who_cannot_lift(conn):
    # 7.7 N·m of elbow flexion: the forearm's 4.7 N·m at 20° plus the 4 N·m load is more
    r = run(conn, "elbow", "isotonic", {"reps": 1, "period_s": 2.0, "rest_s": 0.0,
                                        "load_nm": 4.0}, strength=0.11)
    (timeout,) = r.of("timeout")
    assert "0 of 1 full sweeps after 2 cued sweeps" in timeout.message
    assert r.metrics["repetitions"] == 0 and not r.of("repetition_end")
    assert timeout.time_s == pytest.approx(r.of("phase")[1].time_s + 2 * 2.0, abs=0.011)
    # the protocol gave up short of its goal: incomplete, saying why, not a safe stop
    assert r.session.status == "incomplete"
    assert r.session.outcome_reason.startswith("0 of 1 full sweeps after 2 cued sweeps: the "
                                               "elbow did not cover the range of motion")
    assert "0 of 1 repetitions done" in r.session.outcome_reason


def test_isotonic_counts_only_sweeps_that_reach_the_far_end():
    """The counting alone, on a scripted elbow angle: out to 80° and back is
    not a repetition, out to 110° and back is."""
    protocol = protocol_class("isotonic")("elbow", ("elbow",), {"reps": 1},
                                          np.radians([[0.0, 150.0]]))
    channels = ("t", "elbow_angle", "elbow_velocity", "elbow_human_torque",
                "elbow_device_torque")
    path = [30.0] * 100 + [20.0] * 50  # the move to the start, a pause there
    for far in (80.0, 110.0):
        path += list(20 + (far - 20) * (1 - np.cos(np.linspace(0, 2 * np.pi, 300))) / 2)
    t = 0.0
    for angle in path:
        t += 0.01
        protocol.step(t, SampleView(channels, ("elbow",), np.array(
            [t, math.radians(angle), 0.0, 0.0, 0.0])))
        if protocol.done:
            break
    kinds = [(e.kind, e.repetition) for e in protocol.drain_events()
             if e.kind not in ("phase",)]
    assert kinds == [("repetition_start", 1), ("partial", 1), ("repetition_start", 1),
                     ("repetition_end", 1), ("finished", 1)]
    assert protocol.completed == 1 and protocol.done


# ---------------------------------------------------------------- isokinetic


@pytest.fixture(scope="module")
def isokinetic(conn) -> tuple[Run, Run]:
    settings = {"reps": 1, "direction": "both", "speed_dps": 30.0, "rest_s": 0.0}
    return (run(conn, "elbow", "isokinetic", settings),
            run(conn, "elbow", "isokinetic", settings | {"push_nm": 0.0}))


def test_isokinetic_constant_speed_whatever_the_push(isokinetic):
    r, calm = isokinetic
    assert r.metrics["repetitions"] == 1
    assert [e.message for e in r.of("phase")][:3] == ["phase move", "phase flexion",
                                                      "phase extension"]
    for phase, sign in (("flexion", 1.0), ("extension", -1.0)):
        (w,), (w0,) = r.phases(phase), calm.phases(phase)
        assert (w.start, w.stop) == (w0.start, w0.stop)
        # 90° at 30°/s with 0.2 s ramps: 3.2 s per stroke
        assert (w.stop - w.start) * DT == pytest.approx(3.2, abs=0.011)
        middle = slice(w.start + 500, w.stop - 500)
        rate = r.ch["elbow_setpoint"][middle]
        assert np.ptp(np.diff(rate)) < 1e-9  # the setpoint is a ramp
        speed = np.degrees(r.ch["elbow_velocity"][middle]).mean()
        assert speed == pytest.approx(sign * 30.0, rel=0.15)
        # the push changes the speed by less than 1°/s but the device torque by much
        speed0 = np.degrees(calm.ch["elbow_velocity"][middle]).mean()
        assert abs(speed - speed0) < 1.0
        taken = (r.ch["elbow_device_torque"][middle].mean()
                 - calm.ch["elbow_device_torque"][middle].mean())
        assert -sign * taken > 0.4 * 1.5  # opposes the push (1.5 N·m along the motion)
    angle = np.degrees(r.ch["elbow_angle"][r.repetitions()[0]])
    assert r.per_rep[1]["rom_elbow"] == pytest.approx(np.ptp(angle), abs=1e-9)
    assert np.ptp(angle) == pytest.approx(90.0, abs=6.0)


def test_isokinetic_knee_extension_strokes(conn):
    r = run(conn, "knee_ankle", "isokinetic", {"reps": 1, "rest_s": 0.0})
    assert r.parameters["direction"] == "extension" and r.metrics["repetitions"] == 1
    (w,) = r.phases("extension")
    (back,) = r.phases("return")
    middle = slice(w.start + 300, w.stop - 300)
    # from 60° up to 88° at 30°/s, then back down without a push
    assert np.degrees(r.ch["knee_velocity"][middle]).mean() == pytest.approx(30.0, rel=0.2)
    assert np.degrees(r.ch["knee_angle"][w.stop - 1]) == pytest.approx(88.0, abs=3.0)
    # the knee actuator (12.7 N·m) cannot hold the loaded leg: going down, the
    # patient does, a few degrees past the end
    assert np.degrees(r.ch["knee_setpoint"][back.stop - 1]) == pytest.approx(60.0, abs=1e-9)
    assert np.degrees(r.ch["knee_angle"][back.stop - 1]) == pytest.approx(60.0, abs=5.0)
    assert r.per_rep[1]["rom_knee"] == pytest.approx(28.0, abs=5.0)


# ---------------------------------------------------------------- sit to stand


@pytest.fixture(scope="module")
def sts(conn) -> Run:
    return run(conn, "sit_to_stand", "sit_to_stand", {"reps": 2, "erect_s": 1.0,
                                                      "rest_s": 0.5})


def test_sit_to_stand_stands_up_and_sits_down(sts):
    assert sts.metrics["repetitions"] == 2 and sts.metrics["success"] == 1
    assert sts.parameters["speed"] == "slow" and sts.parameters["chair_height_m"] == 0.42
    names = [e.message.removeprefix("phase ") for e in sts.of("phase")]
    assert names == ["relaxed"] + ["legs", "hip", "up", "erect", "sit", "seated"] * 2 + [
        "finished"]
    seated, knee = sts.ch["seated"], np.degrees(sts.ch["knee_angle"])
    for erect in sts.phases("erect"):
        assert np.all(seated[erect] == 0)  # standing: off the chair
        assert np.abs(knee[erect] - 4.0).max() < 5.0  # Table VI.2's standing knee
        assert np.abs(np.degrees(sts.ch["hip_angle"][erect]) - 4.0).max() < 5.0
    for rest in sts.phases("seated"):
        assert np.all(seated[rest] == 1) and np.abs(knee[rest] - 90.0).max() < 5.0
    # seat-off: the first sample with the seat unloaded, during the first legs phase
    off = int(np.flatnonzero((seated[1:] == 0) & (seated[:-1] == 1))[0]) + 1
    legs = sts.phases("legs")[0]
    assert sts.metrics["seat_off_time"] == pytest.approx(sts.ch["t"][off], abs=1e-12)
    assert legs.start < off < legs.stop


def test_sit_to_stand_phase_times_follow_the_trajectory(sts):
    up, down = stand_up_trajectory("slow"), sit_down_trajectory("slow")
    segments = [s.duration for s in up.joints[0].segments]
    for phase, nominal in (("legs", segments[0]), ("hip", segments[1]), ("up", segments[2]),
                           ("sit", down.duration), ("erect", 1.0)):
        for w in sts.phases(phase):
            # closed loop: never before the motion's time, a little after while the
            # posture settles into tolerance
            assert nominal - 0.011 <= (w.stop - w.start) * DT <= nominal + 0.3
    assert sts.metrics["stand_up_duration"] == pytest.approx(up.duration, abs=0.2)
    assert sts.metrics["sit_down_duration"] == pytest.approx(down.duration, abs=0.3)
    first = sts.phases("legs")[0].start
    assert sts.metrics["stand_up_duration"] == pytest.approx(
        (sts.phases("erect")[-1].start - sts.phases("legs")[-1].start) * DT, abs=1e-9)
    assert first == sts.of("repetition_start")[0].tick


def test_sit_to_stand_times_out_and_holds(conn):
    r = run(conn, "sit_to_stand", "sit_to_stand", {"reps": 1, "rest_s": 0.5},
            strength=0.0)  # the device alone cannot lift the patient
    (timeout,) = r.of("timeout")
    legs = r.phases("legs")[0]
    nominal = stand_up_trajectory("slow").joints[0].segments[0].duration
    assert timeout.tick - legs.start == pytest.approx(
        (TIMEOUT_FACTOR * nominal + TIMEOUT_MARGIN_S) / DT, abs=11)
    assert "legs did not reach its posture" in timeout.message
    assert "holding the present posture" in timeout.message
    assert r.metrics["success"] == 0 and "stand_up_duration" not in r.metrics
    assert r.session.status == "incomplete" and r.metrics["repetitions"] == 0
    assert r.session.outcome_reason.startswith("legs did not reach its posture")
    assert "phase legs, repetition 1; 0 of 1 repetitions done" in r.session.outcome_reason
    # after the timeout the setpoint stays where the body was
    after = r.ch["ankle_setpoint"][timeout.tick + 1:]
    assert np.ptp(after) == 0.0
    assert after[0] == pytest.approx(r.ch["ankle_angle"][timeout.tick - 1], abs=1e-12)


def test_sit_to_stand_at_normal_speed(conn):
    r = run(conn, "sit_to_stand", "sit_to_stand", {"reps": 1, "speed": "normal",
                                                   "erect_s": 0.5, "rest_s": 0.5})
    assert r.metrics["success"] == 1 and r.metrics["repetitions"] == 1
    # Table V.3: 2.64 s up, 3.52 s down; the closed loop waits at most a little
    assert 2.64 - 0.011 <= r.metrics["stand_up_duration"] <= 2.64 + 0.2
    assert 3.52 - 0.011 <= r.metrics["sit_down_duration"] <= 3.52 + 0.3
    assert np.all(r.ch["seated"][r.phases("erect")[0]] == 0)


def test_chair_height_is_handed_to_the_plant():
    cls = protocol_class("sit_to_stand")
    assert cls.plant_parameters({"chair_height_m": 0.45}) == {"chair_height": 0.45}
    assert cls.plant_parameters({}) == {"chair_height": 0.42}
    assert protocol_class("isometric").plant_parameters({}) == {}


# ---------------------------------------------------------------- validation


@pytest.mark.parametrize(("kind", "protocol", "settings", "names"), [
    ("elbow", "isometric", {"push_nm": 4.0}, ["push_nm", "elbow", f"{PUSH_SHARE:.0%}"]),
    ("knee_ankle", "isometric", {"joint": "ankle", "push_nm": 2.0}, ["push_nm", "ankle"]),
    ("elbow", "isometric", {"angle_deg": 170.0}, ["angle_deg", "150"]),
    ("elbow", "isometric", {"joint": "knee"}, ["'knee'", "elbow"]),
    ("elbow", "isometric", {"hold_s": 0.0}, ["hold_s", "minimum"]),
    ("elbow", "isotonic", {"load_nm": 5.0}, ["load_nm", "4.19"]),
    ("knee_ankle", "isotonic", {"load_nm": 20.0}, ["load_nm", "knee"]),
    ("elbow", "isotonic", {"low_deg": 100.0, "high_deg": 40.0}, ["low_deg", "high_deg"]),
    ("elbow", "isotonic", {"resisted": "sideways"}, ["resisted", "flexion"]),
    ("elbow", "isokinetic", {"speed_dps": 200.0}, ["speed_dps", "maximum"]),
    ("elbow", "isokinetic", {"direction": "up"}, ["direction"]),
    ("elbow", "isokinetic", {"reps": 2.5}, ["reps", "whole"]),
    ("sit_to_stand", "sit_to_stand", {"speed": "fast"}, ["speed", "slow"]),
    ("sit_to_stand", "sit_to_stand", {"chair_height_m": 0.1}, ["chair_height_m"]),
    ("sit_to_stand", "sit_to_stand", {"assist_level": 1.5}, ["assist_level"]),
    ("sit_to_stand", "sit_to_stand", {"tolerance": 3}, ["tolerance", "tolerance_deg"]),
])
def test_bad_parameters_are_refused_by_name_and_nothing_is_written(conn, kind, protocol,
                                                                   settings, names):
    before = len(store.list_sessions(conn))
    with pytest.raises(ProtocolError) as info:
        run_headless(conn, kind, protocol, PATIENT, settings)
    for name in names:
        assert name in str(info.value)
    assert len(store.list_sessions(conn)) == before


def test_limits_follow_the_actuators():
    capacity = nominal_torque_capacity("elbow")
    assert capacity[0] == pytest.approx(4.19, abs=0.01)  # 45 V at stall
    ankle, knee = nominal_torque_capacity("knee_ankle")
    assert ankle == pytest.approx(45 * 0.0384)  # 45 N on the 38.4 mm lever
    cls = protocol_class("isotonic")
    rom = np.radians([[0.0, 150.0]])
    assert cls("elbow", ("elbow",), {"load_nm": capacity[0]}, rom).load == -capacity[0]


@pytest.mark.parametrize(("kind", "protocol"), [
    ("sit_to_stand", "isometric"), ("sit_to_stand", "isotonic"),
    ("sit_to_stand", "isokinetic"), ("elbow", "sit_to_stand"),
    ("knee_ankle", "sit_to_stand")])
def test_a_protocol_refuses_a_device_it_does_not_support(conn, kind, protocol):
    with pytest.raises(ValueError, match=f"does not run on {kind}"):
        run_headless(conn, kind, protocol, PATIENT, {})
    joints = {"sit_to_stand": ("ankle", "knee", "hip"), "elbow": ("elbow",),
              "knee_ankle": ("ankle", "knee")}[kind]
    with pytest.raises(ProtocolError, match=f"does not run on {kind}"):
        protocol_class(protocol)(kind, joints, {}, np.zeros((len(joints), 2)))
