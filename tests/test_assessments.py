"""Assessments recover the simulated wearer's known parameters (issue 15), each within
the tolerance stated here, from headless sessions on the virtual-device FMUs: the
results come from the record with the twin's estimate of the patient's torque, never
from the wearer's own torque channel."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from fmus import elbow
from sessions import store
from sessions.assessments.bilateral import bilateral_deficits
from sessions.headless import run_headless
from sessions.reported_parameters import parameter_set
from tests.cli_support import exotwin
from tests.support import wait_until
from tests.test_lifecycle_live import live  # noqa: F401  (the fixture)
from tests.test_setpoint_stamp import HeldBack, mid_stroke

# a patient with spastic elbow flexors: stretched by extension faster than 40°/s past
# 100°, they resist with 0.8 N·m per rad/s above that, 30 ms late
TISSUE = dict(passive_stiffness=1.5, passive_neutral_deg=90.0, passive_damping=0.2,
              passive_low_deg=10.0, passive_high_deg=170.0, noise_torque=0.1)
SPASTIC = dict(spastic_joint="elbow", spastic_stretch="extension", reflex_catch_deg=100.0,
               reflex_threshold_dps=40.0, reflex_gain=0.8, reflex_delay=0.03)


@pytest.fixture
def conn(tmp_path):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "ASSESS-1", body_mass_kg=70.0, height_m=1.75, sex="male",
                      affected_side="left")
    return conn


def results(conn, session_id: int) -> dict[str, float]:
    return {m.name: m.value for m in store.list_metrics(conn, session_id)
            if m.repetition is None}


def run(conn, protocol: str, settings: dict, wearer: dict) -> tuple[store.Session, dict]:
    runner = run_headless(conn, "elbow", protocol, "ASSESS-1", settings, seed=3, wearer=wearer)
    return store.get_session(conn, runner.session_id), results(conn, runner.session_id)


def test_passive_stretches_recover_stiffness_damping_and_the_spastic_catch(conn):
    session, r = run(conn, "passive_stiffness", {"stretches": 2, "side": "left"},
                     TISSUE | SPASTIC)
    assert session.status == "completed"
    assert r["passive_stiffness_elbow"] == pytest.approx(1.5, rel=0.10)
    assert r["passive_damping_elbow"] == pytest.approx(0.2, abs=0.05)
    assert r["passive_neutral_angle_elbow"] == pytest.approx(90.0, abs=3.0)
    assert r["reflex_detected_elbow"] == 1.0
    assert r["catches_slow_elbow"] == 0.0  # 10°/s is below the threshold
    assert r["reflex_gain_elbow"] == pytest.approx(0.8, rel=0.20)
    assert r["reflex_threshold_velocity_elbow"] == pytest.approx(40.0, abs=10.0)
    assert r["catch_angle_elbow"] == pytest.approx(100.0, abs=3.0)
    # Tardieu's R1 at the fastest stretch: later by the reflex's delay at that speed
    late = math.radians(r["stretch_speed_fast_elbow"]) * 0.03
    assert r["catch_angle_fastest_elbow"] == pytest.approx(100.0 - math.degrees(late), abs=3.0)
    assert r["reflex_latency_elbow"] == pytest.approx(0.03, abs=0.015)


def test_a_patient_without_spasticity_shows_no_catch(conn):
    session, r = run(conn, "passive_stiffness", {"stretches": 2, "side": "left"}, TISSUE)
    assert session.status == "completed"
    assert r["passive_stiffness_elbow"] == pytest.approx(1.5, rel=0.10)
    assert r["reflex_detected_elbow"] == 0.0
    assert "catch_angle_elbow" not in r and "reflex_gain_elbow" not in r


# Weak enough for the elbow device to hold (its motor stalls at about 4.2 N·m, and it
# carries the forearm's weight as well): 4 % of a healthy adult's 70 N·m, 2.8 N·m of
# flexion on the right, extension 70 % of flexion, the affected left 40 % weaker.
WEAK = dict(strength=0.04, extension_strength=0.7, affected_strength=0.6, noise_torque=0.1)
STRENGTH = {"angles": 1, "angle_1_deg": 90.0, "rest_s": 2.0}


def test_isometric_strength_recovers_the_maximal_voluntary_torques(conn):
    session, r = run(conn, "isometric_strength", STRENGTH | {"side": "right"}, WEAK)
    assert session.status == "completed"
    assert r["trials_flexion_90_elbow"] == r["trials_extension_90_elbow"] == 3.0
    assert r["trials_not_held_flexion_90_elbow"] == 0.0
    # within 10 %: the best of three trials, fatigue 1 % per trial, 0.1 N·m motor noise
    assert r["peak_torque_flexion_90_elbow"] == pytest.approx(2.8, rel=0.10)
    assert r["peak_torque_extension_90_elbow"] == pytest.approx(2.8 * 0.7, rel=0.10)
    assert r["peak_torque_per_kg_flexion_90_elbow"] == pytest.approx(
        r["peak_torque_flexion_90_elbow"] / 70.0)
    assert 0.0 < r["cv_peak_torque_flexion_90_elbow"] < 0.1
    # the effort builds up as a share of the maximum, linearly over RAMP_S (0.5 s): 90 %
    # of it at 0.45 s, within 60 ms (the 50 ms rise mean, a 10 ms protocol step, and the
    # 0.1 N·m noise on a 5.6 N·m/s rise; seeds 3-5 gave 0.44-0.50 s)
    for direction in ("flexion", "extension"):
        assert r[f"time_to_peak_{direction}_90_elbow"] == pytest.approx(0.45, abs=0.06)


@pytest.mark.parametrize("strength", [0.07, 0.2, 1.0])
def test_a_patient_stronger_than_the_device_holds_gets_a_lower_bound_only(conn, strength):
    """4.9, 14 and 70 N·m of flexion against the elbow's 4.2 N·m motor (which also carries
    the forearm): each contraction ends as the device reaches its torque limit, before
    its safety limits stop the session, and no peak torque is claimed. What the patient
    was measured giving is stored as a lower bound, below their true strength (the
    device's limit is not their strength) and above most of what the device holds."""
    session, r = run(conn, "isometric_strength", STRENGTH | {"side": "right",
                                                             "directions": "flexion"},
                     WEAK | {"strength": strength})
    assert session.status == "completed"
    assert not [name for name in r if name.startswith("peak_torque")]
    assert r["trials_at_device_limit_flexion_90_elbow"] == r["trials_flexion_90_elbow"] == 3.0
    assert r["trials_not_held_flexion_90_elbow"] == 3.0
    capacity = float(elbow.torque_capacity(parameter_set(
        "elbow", store.get_session(conn, session.id).model["parameters"]))[0])
    assert 0.75 * capacity < r["at_least_peak_torque_flexion_90_elbow"] < 70 * strength
    events = store.list_events(conn, session.id)
    assert sum("reached its torque limit" in e.message for e in events) == 3


def test_an_affected_side_40_percent_weaker_shows_a_40_percent_deficit(conn):
    for side in ("left", "right"):
        run(conn, "isometric_strength", STRENGTH | {"side": side}, WEAK)
    deficits = {d.name: d for d in bilateral_deficits(conn, "ASSESS-1",
                                                      "isometric_strength")}
    assert set(deficits) >= {"peak_torque_flexion_90_elbow", "peak_torque_extension_90_elbow"}
    for name in ("peak_torque_flexion_90_elbow", "peak_torque_extension_90_elbow"):
        assert deficits[name].deficit == pytest.approx(0.40, abs=0.05), name



def test_range_of_motion_recovers_the_passive_and_the_active_ends(conn):
    """The ends, worked out from the wearer's definition: passive where the tissue resists
    with 1 N·m; active where the patient's maximal torque, with the tissue, just holds
    the forearm's weight (the elbow's angle is its elevation: weight M g L cos θ)."""
    wearer = dict(strength=0.03, noise_torque=0.1, passive_stiffness=0.5,
                  passive_neutral_deg=90.0, passive_low_deg=30.0, passive_high_deg=110.0,
                  end_range_torque=0.8, end_range_width_deg=5.0)
    runner = run_headless(conn, "elbow", "range_of_motion", "ASSESS-1",
                          {"start_deg": 90.0, "side": "right"}, seed=3, wearer=wearer)
    session, r = store.get_session(conn, runner.session_id), results(conn, runner.session_id)
    assert session.status == "completed"
    weight = elbow.ElbowParameters(**runner.info.model_parameters).static_moment

    def tissue(th: float) -> float:
        w = math.radians(5.0)
        return (-0.5 * (th - math.pi / 2)
                - 0.8 * (math.exp((th - math.radians(110)) / w)
                         - math.exp((math.radians(30) - th) / w)))

    mvt = 70 * 0.03
    expected = {
        "passive_flexion_end": brentq(lambda th: tissue(th) + 1.0, math.pi / 2, 2.6),
        "passive_extension_end": brentq(lambda th: tissue(th) - 1.0, 0.01, math.pi / 2),
        "active_flexion_end": brentq(lambda th: mvt + tissue(th) - weight * math.cos(th),
                                     math.pi / 2, 2.6),
        "active_extension_end": brentq(lambda th: -mvt + tissue(th) - weight * math.cos(th),
                                       0.01, math.pi / 2),
    }
    for name, angle in expected.items():
        tolerance = 2.0 if name.startswith("passive") else 3.0  # deg
        assert r[f"{name}_elbow"] == pytest.approx(math.degrees(angle), abs=tolerance), name
    assert r["passive_rom_elbow"] == pytest.approx(
        r["passive_flexion_end_elbow"] - r["passive_extension_end_elbow"])
    assert r["active_rom_elbow"] > r["passive_rom_elbow"]  # gravity helps past the vertical



def _true_work_per_stroke(conn, session: store.Session) -> dict[str, list[float]]:
    """'DIRECTION_SPEED_elbow' → per stroke, the work of the wearer's true torque channel
    over the samples within 10 % of the set speed in the stroke's direction (J)."""
    from fmus.devices import device
    from sessions.assessments.record import phase_windows
    from sessions.telemetry import read_telemetry

    ch = read_telemetry(conn, session.id).channels
    dt = 1.0 / session.control_rate_hz
    out: dict[str, list[float]] = {}
    for phase, _, sl in phase_windows(store.list_events(conn, session.id), len(ch["t"])):
        direction, _, speed = phase.partition(" ")
        if direction not in ("flexion", "extension"):
            continue
        motion = device("elbow").flexion_sign * (1 if direction == "flexion" else -1)
        velocity, set_speed = ch["elbow_velocity"][sl], math.radians(float(speed))
        load = np.abs(motion * velocity - set_speed) <= 0.1 * set_speed
        out.setdefault(f"{direction}_{speed}_elbow", []).append(
            float(np.sum(ch["elbow_human_torque"][sl][load] * velocity[load]) * dt))
    return out


def test_isokinetic_test_recovers_the_torque_at_each_speed(conn):
    """The wearer's maximal torque falls with the speed of shortening (Hill, v_max 600°/s,
    k 0.3). At 60 and 90°/s (faster, the elbow's position loop lets a pushing patient
    overshoot its 229°/s speed cap), concentric, the average torque over the load range
    is within 10 % of it and the peak within 15 % (a peak rides on the motor noise and on
    the speed's dips within ±10 % of the set speed)."""
    wearer = dict(strength=0.015, extension_strength=0.7, noise_torque=0.03,
                  max_shortening_velocity_dps=600.0, hill_curvature=0.3)
    session, r = run(conn, "isokinetic_test", {"side": "right", "speed_2_dps": 90.0,
                                               "low_deg": 60.0, "high_deg": 130.0,
                                               "rest_s": 2.0}, wearer)
    assert session.status == "completed"
    true_work = _true_work_per_stroke(conn, session)
    vmax = math.radians(600.0)
    for speed in (60, 90):
        v = math.radians(speed)
        hill = (1 - v / vmax) / (1 + v / (0.3 * vmax))
        for direction, mvt in (("flexion", 70 * 0.015), ("extension", 70 * 0.015 * 0.7)):
            key = f"{direction}_{speed}_elbow"
            assert r[f"repetitions_{key}"] == 3.0
            assert r[f"average_torque_{key}"] == pytest.approx(mvt * hill, rel=0.10), key
            assert r[f"peak_torque_{key}"] == pytest.approx(mvt * hill, rel=0.15), key
            assert r[f"mean_power_{key}"] == pytest.approx(r[f"average_torque_{key}"] * v,
                                                           rel=0.05), key
            assert 60.0 <= r[f"angle_of_peak_{key}"] <= 130.0
            # per set: the repetitions' spread, and the work within 5 % of the wearer's
            # own (∫τ dθ of their true torque over the same load range, which a real
            # device cannot measure; the twin's estimate gave within 1.2 %)
            assert 0.0 < r[f"cv_peak_torque_{key}"] < 0.1, key
            assert r[f"work_{key}"] == pytest.approx(np.mean(true_work[key]), rel=0.05), key
        assert r[f"flexion_extension_ratio_{speed}_elbow"] == pytest.approx(
            r[f"peak_torque_flexion_{speed}_elbow"] / r[f"peak_torque_extension_{speed}_elbow"])
    assert r["average_torque_flexion_90_elbow"] < r["average_torque_flexion_60_elbow"]


def test_assessments_are_stored_and_shown_apart_from_training(tmp_path):
    db = tmp_path / "clinic.sqlite"
    assert exotwin("patients", "add", "P-9", "--mass", "70", "--height", "1.75", "--sex",
                   "male", db=db).returncode == 0
    out = exotwin("run", "elbow_assist", "--device", "elbow", "--patient", "P-9", "--set",
                  "reps=1", "--set", "period_s=2", "--headless", db=db)
    assert out.returncode == 0, out.stderr
    conn = store.open_store(db)
    # a patient whose tissue the device can stretch (a relaxed healthy forearm without
    # tissue to carry it is beyond the elbow's motor: no stiffness is determined then)
    run_headless(conn, "elbow", "passive_stiffness", "P-9", {"stretches": 1}, seed=3,
                 wearer=TISSUE)
    assert [s.protocol for s in store.list_sessions(conn, category="assessment")] == [
        "passive_stiffness"]
    assert [s.protocol for s in store.list_sessions(conn, category="training")] == [
        "elbow_assist"]
    history = json.loads(exotwin("history", "P-9", "--json", db=db).stdout)
    assert [s["protocol"] for s in history["sessions"]] == ["elbow_assist"]
    assert [s["protocol"] for s in history["assessments"]["sessions"]] == ["passive_stiffness"]
    assert "passive_stiffness_elbow" in history["assessments"]["trends"]
    assert "passive_stiffness_elbow" not in history["trends"]
    text = exotwin("history", "P-9", db=db).stdout
    training, assessments = text.split("\n\n")
    assert "elbow_assist" in training and "passive_stiffness" not in training
    assert "1 assessments" in assessments and "passive_stiffness_elbow" in assessments


class _CueWithoutRelax:
    """A device link whose patient cue cannot ask its patient to relax (as over the device
    protocol before its `relaxed` field)."""

    def __init__(self, device):
        self._device = device

    def __getattr__(self, name):
        return getattr(self._device, name)

    def set_patient_cue(self, target, velocity=None, push=None, completed=None):
        return self._device.set_patient_cue(target, velocity, push, completed)


def test_a_passive_test_on_a_device_that_cannot_relax_its_patient_ends_incomplete(conn):
    """Its patient would keep following the motion with their own muscles: no result is
    claimed for their tissue, and the record says why."""
    session, r = run_on_link(conn, _CueWithoutRelax, "passive_stiffness", {"stretches": 1},
                             TISSUE)
    assert session.status == "incomplete"
    assert "cannot tell its simulated patient to relax" in session.outcome_reason
    assert "passive_stiffness_elbow" not in r


def run_on_link(conn, link, protocol: str, settings: dict, wearer: dict
                ) -> tuple[store.Session, dict]:
    """A session on an in-process elbow reached through `link(device)`, for up to 20 s."""
    from sessions.headless import simulated_device_for
    from sessions.protocols import protocol_class
    from sessions.runner import SessionInfo, SessionRunner, model_parameters, profile_dict

    dev = simulated_device_for(conn, "elbow", "ASSESS-1", 3, wearer=wearer)
    chosen = protocol_class(protocol)("elbow", dev.joints, settings, dev.range_of_motion)
    info = SessionInfo(kind="elbow", joints=dev.joints, channels=dev.channels,
                       device_id="sim-elbow", simulated=True, control_rate_hz=1000.0,
                       model_parameters=model_parameters(dev.parameters),
                       patient_profile=profile_dict(dev.profile))
    runner = SessionRunner(conn, link(dev), info, chosen, "ASSESS-1", 3,
                           simulated_patient=True)
    runner.begin()
    while not chosen.done and runner.tick < 20000:
        runner.on_batch(dev.step_batch())
    session = runner.finish()
    dev.close()
    return session, results(conn, session.id)


def test_passive_stiffness_over_a_real_zenoh_device_process(tmp_path, built_fmus, spawn):
    """The device protocol's patient cue carries `relaxed` (docs/device-protocol.md §5.1):
    an `exotwin device` process with a known wearer relaxes its patient, and the passive
    test over Zenoh recovers the tissue as it does in-process (the same tolerances)."""
    from server.transport import free_tcp_port, tcp_endpoint

    db = tmp_path / "clinic.sqlite"
    body = ("--mass", "70", "--height", "1.75")
    out = exotwin("patients", "add", "ZEN-1", *body, "--sex", "male", db=db)
    assert out.returncode == 0, out.stderr
    endpoint = tcp_endpoint(free_tcp_port())
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-passive",
                   "--zenoh-listen", endpoint, "--patient-mass", "70", "--patient-height",
                   "1.75", "--duration", "300", "--stop-on-stdin-eof",
                   *(f"--wearer={k}={v}" for k, v in (TISSUE | SPASTIC).items()))
    device.expect_event("ready", 60)
    out = exotwin("run", "passive_stiffness", "--device-id", "el-passive", "--zenoh-connect",
                  endpoint, "--patient", "ZEN-1", "--set", "stretches=1", "--json", db=db)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "completed", doc
    r = {name: m["value"] for name, m in doc["metrics"].items()}
    assert r["passive_stiffness_elbow"] == pytest.approx(1.5, rel=0.10)
    assert r["passive_damping_elbow"] == pytest.approx(0.2, abs=0.05)
    assert r["passive_neutral_angle_elbow"] == pytest.approx(90.0, abs=3.0)
    assert r["reflex_detected_elbow"] == 1.0
    assert r["catch_angle_elbow"] == pytest.approx(100.0, abs=3.0)
    assert not [e for e in doc["events"] if e["type"] == "refused"]


def test_passive_stiffness_over_zenoh_recovers_the_tissue_through_a_stalled_server(
        live):  # noqa: F811
    """The server's setpoints held back 150 ms again and again mid-stroke, at each speed
    and direction (as a loaded server's, found at load 10-19): the device carries its
    reference on from each one's stamp (docs/device-protocol.md §5.1), so the stretches
    stay what the test asked and the tissue comes out as in-process (the same
    tolerances)."""
    m, device = live
    device("elbow", "el-stall", "--patient-mass", "70", "--patient-height", "1.75",
           *(f"--wearer={k}={v}" for k, v in (TISSUE | SPASTIC).items()))
    remote = m.device("el-stall")  # samples are routed by its proxy: wrap its link only
    speeds = [math.radians(v) for v in (10.0, 90.0, 180.0)]  # the test's default speeds
    held = HeldBack(remote.link(), mid_stroke(*speeds, every=20),
                    lambda: m.recent("el-stall").written)
    remote.link = lambda: held
    view = m.start_session("el-stall", "P-01", "passive_stiffness", {"stretches": 1},
                           started_by="T")
    wait_until(lambda: m.session("el-stall").state.ended, 180, "the assessment to end")
    with m.reading() as conn:
        session = store.get_session(conn, view.session_id)
        r = results(conn, view.session_id)
    assert session.status == "completed", session.outcome_reason
    assert len(held.stamps) >= 20  # every stroke, the slow ones again and again
    assert r["passive_stiffness_elbow"] == pytest.approx(1.5, rel=0.10)
    assert r["passive_damping_elbow"] == pytest.approx(0.2, abs=0.05)
    assert r["passive_neutral_angle_elbow"] == pytest.approx(90.0, abs=3.0)
    assert r["catch_angle_elbow"] == pytest.approx(100.0, abs=3.0)


def test_an_eccentric_isokinetic_test_recovers_the_lengthening_torque(conn):
    """Eccentric: the patient resists the motion and the device overpowers them, so only
    a patient the device can drive against at speed. The elbow's motor gives less torque
    the faster it turns, and it also carries the forearm: against the concentric test's
    patient (1.05 N·m of flexion) it fell 35° behind (rms) and most strokes never reached
    the set speed. This patient has 0.56 N·m of flexion and 0.39 N·m of extension, over
    70–120° (the forearm within 30° of the vertical). A lengthening muscle keeps its whole
    maximal torque in the wearer (no Hill reduction, no eccentric enhancement), so at
    each speed the average torque over the load range is within 10 % of the maximal
    voluntary torque and the peak within 15 % (the concentric test's tolerances). Results
    are named by the muscles working: the flexors' in the extension strokes."""
    wearer = dict(strength=0.008, extension_strength=0.7, noise_torque=0.015,
                  max_shortening_velocity_dps=600.0, hill_curvature=0.3)
    session, r = run(conn, "isokinetic_test", {"side": "right", "contraction": "eccentric",
                                               "speed_2_dps": 90.0, "low_deg": 70.0,
                                               "high_deg": 120.0, "rest_s": 2.0}, wearer)
    assert session.status == "completed"
    for speed in (60, 90):
        v = math.radians(speed)
        for direction, mvt in (("flexion", 70 * 0.008), ("extension", 70 * 0.008 * 0.7)):
            key = f"{direction}_{speed}_elbow"
            assert r[f"repetitions_{key}"] == 3.0  # every stroke reached the set speed
            assert r[f"average_torque_{key}"] == pytest.approx(mvt, rel=0.10), key
            assert r[f"peak_torque_{key}"] == pytest.approx(mvt, rel=0.15), key
            # the work the muscles absorb (the torque in the pushed direction, against
            # the motion), as the eccentric training's eccentric_work counts it
            assert r[f"work_{key}"] > 0, key
            assert r[f"mean_power_{key}"] == pytest.approx(r[f"average_torque_{key}"] * v,
                                                           rel=0.05), key


def test_isometric_strength_over_a_real_zenoh_device_process(tmp_path, built_fmus, spawn):
    """The patient cue's maximal effort (docs/device-protocol.md §5.1) asks the patient of
    an `exotwin device` process for a share of their own maximum, not for N·m the device
    could not hold against: over Zenoh the test recovers the known maximal voluntary
    torques within the in-process tolerance (10 %)."""
    from server.transport import free_tcp_port, tcp_endpoint

    db = tmp_path / "clinic.sqlite"
    out = exotwin("patients", "add", "ZEN-2", "--mass", "70", "--height", "1.75", "--sex",
                  "male", db=db)
    assert out.returncode == 0, out.stderr
    endpoint = tcp_endpoint(free_tcp_port())
    device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", "el-strength",
                   "--zenoh-listen", endpoint, "--duration", "300", "--stop-on-stdin-eof",
                   *(f"--wearer={k}={v}" for k, v in WEAK.items()))
    device.expect_event("ready", 60)
    out = exotwin("run", "isometric_strength", "--device-id", "el-strength", "--zenoh-connect",
                  endpoint, "--patient", "ZEN-2", "--set", "trials=1", "--set",
                  "contraction_s=2", "--set", "rest_s=0.5", "--json", db=db)
    assert out.returncode == 0, out.stderr
    doc = json.loads(out.stdout)
    assert doc["status"] == "completed", doc
    r = {name: m["value"] for name, m in doc["metrics"].items()}
    assert r["peak_torque_flexion_90_elbow"] == pytest.approx(2.8, rel=0.10)
    assert r["peak_torque_extension_90_elbow"] == pytest.approx(2.8 * 0.7, rel=0.10)
    assert r["trials_at_device_limit_flexion_90_elbow"] == 0.0
    assert not [e for e in doc["events"] if e["type"] == "refused"]


class _RefusingCue(_CueWithoutRelax):
    """A device link that refuses every patient cue (as a device does one beyond its
    bounds, docs/device-protocol.md §5.1)."""

    def set_patient_cue(self, target, velocity=None, push=None, completed=None,
                        relaxed=False, maximal=False):
        from sessions.device_interface import Ack

        return Ack(False, -1, "cue refused: beyond its bounds")


class _CueWithoutMaximal(_CueWithoutRelax):
    """A device link whose patient cue can relax its patient but not ask for a maximal
    effort (as over the device protocol before its `effort` 2)."""

    def set_patient_cue(self, target, velocity=None, push=None, completed=None,
                        relaxed=False):
        return self._device.set_patient_cue(target, velocity, push, completed, relaxed)


@pytest.mark.parametrize(("link", "reason"), [
    (_RefusingCue, "refused the patient's cue"),
    (_CueWithoutMaximal, "cannot ask its simulated patient for a maximal effort")])
def test_a_strength_test_whose_patient_never_gives_their_maximum_claims_no_result(
        conn, link, reason):
    """Its patient never pushed as asked: the assessment ends incomplete at once, saying
    why, with no peak torque stored (it had completed with a negative 'peak' of the
    patient's idle torque)."""
    session, r = run_on_link(conn, link, "isometric_strength", {"trials": 1, "rest_s": 0.5,
                                                               "contraction_s": 2.0}, WEAK)
    assert session.status == "incomplete"
    assert reason in session.outcome_reason
    assert not [name for name in r if "peak_torque" in name]


def test_both_sides_over_zenoh_show_the_affected_side_s_40_percent_deficit(tmp_path,
                                                                          built_fmus, spawn):
    """Two `exotwin device` processes worn on either side (`--side`) of one simulated
    patient whose affected left is 40 % weaker: the isometric test of each side over Zenoh
    records its side, and the bilateral deficit is 40 ± 5 %."""
    from server.transport import free_tcp_port, tcp_endpoint

    db = tmp_path / "clinic.sqlite"
    out = exotwin("patients", "add", "ZEN-3", "--mass", "70", "--height", "1.75", "--sex",
                  "male", "--side", "left", db=db)
    assert out.returncode == 0, out.stderr
    endpoints = {}
    for side in ("left", "right"):
        endpoints[side] = tcp_endpoint(free_tcp_port())
        device = spawn("-m", "server.cli", "device", "--sim", "elbow", "--id", f"el-{side}",
                       "--side", side, "--affected-side", "left", "--zenoh-listen",
                       endpoints[side], "--duration", "300", "--stop-on-stdin-eof",
                       *(f"--wearer={k}={v}" for k, v in WEAK.items()))
        device.expect_event("ready", 60)
    for side, endpoint in endpoints.items():
        out = exotwin("run", "isometric_strength", "--device-id", f"el-{side}",
                      "--zenoh-connect", endpoint, "--patient", "ZEN-3", "--set", f"side={side}",
                      "--set", "directions=flexion", "--set", "trials=1", "--set",
                      "contraction_s=2", "--set", "rest_s=0.5", "--json", db=db)
        assert out.returncode == 0, out.stderr
        assert json.loads(out.stdout)["status"] == "completed"
    conn = store.open_for_reading(db)
    deficits = {d.name: d for d in bilateral_deficits(conn, "ZEN-3", "isometric_strength")}
    conn.close()
    flexion = deficits["peak_torque_flexion_90_elbow"]
    assert flexion.unaffected == pytest.approx(2.8, rel=0.10)
    assert flexion.deficit == pytest.approx(0.40, abs=0.05)


def test_an_in_process_live_device_is_worn_on_the_side_the_assessment_tests(conn, built_fmus):
    """The console's in-process device is rebuilt for each session with the protocol's
    options: worn on the tested side, its patient is that side's (the affected left has
    the profile's 40 % of the right's strength), and the session records the side."""
    from server.live_devices import LocalDevice

    record = store.get_patient(conn, "ASSESS-1")
    device = LocalDevice("elbow", "el-side")
    flexion = {}
    for side in ("left", "right"):
        device.prepare(conn, record, 3, {}, {"side": side})
        flexion[side] = float(np.atleast_1d(device.device.get("wearer_capacity_positive"))[0])
        assert device.device_options() == {"side": side}
        device.release()
    device.close()
    assert flexion["left"] == pytest.approx(0.4 * flexion["right"])


def _every_assessment_on_every_joint():
    from fmus.devices import device
    from sessions.protocols import PROTOCOLS

    return [(name, kind, joint) for name, cls in PROTOCOLS.items()
            if cls.category == "assessment" for kind in cls.kinds
            for joint in device(kind).joints]


@pytest.mark.parametrize(("name", "kind", "joint"), _every_assessment_on_every_joint())
def test_every_assessment_s_defaults_are_valid_on_every_device_it_runs_on(name, kind, joint,
                                                                          built_fmus):
    """The defaults a form offers on each device kind and joint: inside the joint's range
    and the bounds the device's definition sets (the speeds its drive can test at), so a
    session started with them is not refused."""
    from fmus.devices import device
    from sessions.protocols import PROTOCOLS
    from sessions.simulated.virtual import simulated_device

    cls = PROTOCOLS[name]
    dev = simulated_device(kind, device(kind).default_parameters())
    joints, rom = dev.joints, dev.range_of_motion
    dev.close()
    defaults = cls.defaults_for(kind, {"joint": joint})
    cls(kind, joints, defaults, rom)  # a ProtocolError names the default it refuses
    for parameter, (low, high) in cls.bounds_for(kind, defaults).items():
        assert low <= float(defaults[parameter]) <= high, parameter


def test_the_knee_ankle_s_isokinetic_test_recovers_the_knee_s_torque_at_its_speeds(conn):
    """The knee–ankle device stands its wearer up and its knee SEA gives 12 N·m: it can
    test a knee only near the straight leg, on a light patient (40 kg) with a strong
    ankle (for their balance) and a weak knee: 6 % of a healthy knee, its flexion 20 % and
    its extension 80 % of that, 2.4 and 9.6 N·m. At the kind's default speeds (20 and
    30 °/s over 80–87°, within half its 115 °/s speed cap) the peak torques are within
    10 % of those."""
    store.add_patient(conn, "KNEE-1", body_mass_kg=40.0, height_m=1.5, sex="female")
    wearer = dict(joint_strength="knee=0.06", flexion_strength=0.2, extension_strength=0.8,
                  noise_torque=0.03)
    runner = run_headless(conn, "knee_ankle", "isokinetic_test", "KNEE-1",
                          {"side": "right", "cycles": 2, "rest_s": 1.0}, seed=3,
                          wearer=wearer)
    session, r = store.get_session(conn, runner.session_id), results(conn, runner.session_id)
    assert session.status == "completed"
    for speed in (20, 30):
        for direction, mvt in (("flexion", 200 * 0.06 * 0.2), ("extension", 200 * 0.06 * 0.8)):
            key = f"{direction}_{speed}_knee"
            assert r[f"repetitions_{key}"] >= 1.0, key
            assert r[f"peak_torque_{key}"] == pytest.approx(mvt, rel=0.10), key
