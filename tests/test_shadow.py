"""Shadow mode: a twin beside a device it does not simulate.

The 'real' devices here are virtual-device FMUs (with a defect where the test needs one),
recorded into protocol samples; the shadow sees only those samples, as it would see
hardware.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fmus.devices import device as device_spec
from server.device_host import device_info, make_device, sensor_names
from server.protocol import DeviceInfo, ProtocolError, rows_to_samples
from server.shadow import (
    DEFAULT_HORIZON_S,
    DEFAULT_THRESHOLD_RAD,
    ShadowService,
    ShadowTwin,
    decode_shadow,
    encode_shadow,
    shadow_channels,
    shadow_key,
)
from server.transport import InMemoryTransport
from sessions.controllers.bezier import stand_up_trajectory
from sessions.simulated.virtual import VirtualDevice
from tests.support import wait_until

DEG = math.pi / 180


def record(device: VirtualDevice, motion: str, seconds: float, gain: float = 1.0
           ) -> np.ndarray:
    """Protocol samples of `device` running `motion` with setpoints at 100 Hz.

    'sine': the knee and hip (elbow: the elbow; knee–ankle: the knee) swing ±10° at 0.8 Hz
    about the start posture; 'stand': the thesis' stand-up at the 'slow' speed.
    """
    n = len(device.joints)
    for j in range(n):
        device.set_assist_gain(j, gain)
    device.start()
    q0 = device.reference()[0].copy()  # the start posture
    amplitude = {"sit_to_stand": [0, 10, 10], "elbow": [10], "knee_ankle": [0, 10]}[device.kind]
    a = np.radians(amplitude)
    w = 2 * np.pi * 0.8
    stand = stand_up_trajectory("slow")
    rows = []
    for k in range(round(seconds / device.dt)):
        t = k * device.dt
        if k % 10 == 0:
            if motion == "stand":
                device.set_setpoint(stand.position(t), stand.velocity(t))
            elif device.kind == "knee_ankle":  # flex the knee 5–25°, clear of its stop
                device.set_setpoint(q0 - 1.5 * a + a * np.cos(w * t), -a * w * np.sin(w * t))
            else:
                device.set_setpoint(q0 + a * np.sin(w * t), a * w * np.cos(w * t))
        rows.append(device.tick().copy())
    return rows_to_samples(np.array(rows), 1, n, len(sensor_names(device)))


# A dead band the shadow must flag, beyond its 3° threshold. With a law that flipped its
# torque every tick 0.05 rad (2.9°) was flagged, each flip crossing the band; the smooth
# default law lags its link by at most about the band (2.85° measured in the stand-up).
BAD_TRANSMISSION_RAD = 0.08


def sts_with_backlash(backlash: float) -> VirtualDevice:
    params = dataclasses.replace(device_spec("sit_to_stand").default_parameters(),
                                 backlash=backlash)
    return VirtualDevice("sit_to_stand", params)


@pytest.mark.parametrize("motion", ["sine", "stand"])
def test_sit_to_stand_backlash_is_flagged_by_a_backlash_free_shadow(motion):
    real = sts_with_backlash(BAD_TRANSMISSION_RAD)
    samples = record(real, motion, 2.0)
    nominal = device_spec("sit_to_stand").default_parameters()  # backlash = 0
    shadow = ShadowTwin("sit_to_stand", nominal, DEFAULT_THRESHOLD_RAD,
                        sensors=sensor_names(real))
    result = shadow.update(samples)
    assert shadow.flagged_windows >= 2, np.degrees(shadow.max_abs_mismatch)
    assert np.degrees(np.nanmax(np.abs(result.mismatch))) > 3.0
    assert result.flag.any() and result.events
    first = result.events[0]
    assert first.joint in ("ankle", "knee", "hip") and abs(first.mismatch_rad) > 3 * DEG
    assert "backlash or transmission fault?" in first.message
    assert f"{abs(math.degrees(first.mismatch_rad)):.1f}°" in first.message
    # the flag is raised from the end of the offending horizon on
    i = int(np.flatnonzero(result.seq == first.seq)[0])
    assert result.flag[i] and not result.flag[:i].any()


@pytest.mark.parametrize("kind", ["sit_to_stand", "elbow", "knee_ankle"])
def test_shadow_of_a_faithful_device_does_not_flag(kind):
    real = make_device(kind) if kind != "sit_to_stand" else sts_with_backlash(0.0)
    samples = record(real, "sine", 2.0, gain=0.6)
    shadow = ShadowTwin(kind, real.parameters, sensors=sensor_names(real))
    result = shadow.update(samples)
    assert shadow.windows >= 5  # the test judged something
    assert shadow.flagged_windows == 0 and not result.flag.any() and not result.events
    assert np.degrees(shadow.max_abs_mismatch).max() < 0.2
    judged = np.isfinite(result.mismatch).all(axis=1)
    assert judged[-1000:].any()


@pytest.mark.parametrize("kind", ["sit_to_stand", "elbow", "knee_ankle"])
def test_human_torque_estimate_matches_the_simulated_patient(kind):
    real = make_device(kind)
    samples = record(real, "sine", 1.5, gain=0.6)
    truth = samples["joints"]["human_torque"]
    # Unfiltered, on noise-free measurements, the estimate is the patient's torque.
    exact = ShadowTwin(kind, real.parameters, sensors=sensor_names(real),
                       filter_time_constant_s=0.0).update(samples)
    err = np.sqrt(np.nanmean((exact.human_torque - truth) ** 2, axis=0))
    scale = np.sqrt(np.mean(truth**2, axis=0))
    assert (err < 0.05 * scale + 0.05).all(), (err, scale)
    # The default (filtered) estimate stays close once past the start's transient (the
    # filter's 2 ms lag on the device's first kicks), and the effort share follows.
    shadow = ShadowTwin(kind, real.parameters, sensors=sensor_names(real))
    filtered = shadow.update(samples)
    late = slice(100, None)
    err = np.sqrt(np.mean((filtered.human_torque[late] - truth[late]) ** 2, axis=0))
    assert (err < 0.05 * scale + 1.0).all(), (err, scale)
    device_share = samples["sensors"][late, -len(real.joints):]
    share_err = np.mean(np.abs(filtered.effort_share[late] - device_share), axis=0)
    assert (share_err < 0.05).all(), share_err


def test_a_gap_restarts_the_estimates_instead_of_differentiating_across_it():
    real = make_device("elbow")
    samples = record(real, "sine", 0.6)
    shadow = ShadowTwin("elbow", real.parameters, horizon_s=0.05)
    first = shadow.update(samples[:300])
    assert np.isfinite(first.mismatch[-1]).all()
    after = shadow.update(samples[400:])  # 100 samples never arrived
    assert np.isnan(after.human_torque[0]).all() and np.isnan(after.mismatch[0]).all()
    assert np.isfinite(after.mismatch[-1]).all() and not after.flag.any()


def test_shadow_parameters_come_from_the_device_info_document():
    real = sts_with_backlash(0.05)
    info = device_info(real, "sts-9")
    shadow = ShadowTwin.from_device_info(info)
    assert shadow.kind == "sit_to_stand" and shadow.parameters.backlash == 0.05
    assert shadow.parameters.hat_mass == real.parameters.hat_mass
    assert shadow.horizon_s == pytest.approx(DEFAULT_HORIZON_S)


def test_shadow_telemetry_channels_and_payload_round_trip():
    assert shadow_key("el-1") == "exotwin/device/el-1/shadow"
    with pytest.raises(ProtocolError):
        shadow_key("el/1")
    joints = ("ankle", "knee")
    names = shadow_channels(joints)
    assert names == ("ankle_human_torque_estimate", "knee_human_torque_estimate",
                     "ankle_effort_share_estimate", "knee_effort_share_estimate",
                     "ankle_mismatch", "knee_mismatch", "mismatch_flag")
    real = make_device("knee_ankle")
    samples = record(real, "sine", 0.3)
    shadow = ShadowTwin("knee_ankle", real.parameters, sensors=sensor_names(real),
                        horizon_s=0.1)
    result = shadow.update(samples)
    assert result.rows().shape == (300, len(names))
    doc = decode_shadow(encode_shadow("ka-1", joints, result))
    assert doc["device_id"] == "ka-1" and doc["seq"] == list(range(1, 301))
    assert list(doc["channels"]) == list(names)
    for i, name in enumerate(names):
        np.testing.assert_array_equal(doc["channels"][name], result.rows()[:, i])
    assert np.isnan(doc["channels"]["ankle_mismatch"][0])  # null before the first horizon
    with pytest.raises(ProtocolError):
        decode_shadow(b'{"format": "something else"}')


def test_shadow_service_publishes_per_batch_and_reports_mismatch():
    transport = InMemoryTransport()
    received: list[dict] = []
    transport.subscribe(shadow_key("sts-2"), lambda _k, p: received.append(decode_shadow(p)))
    real = sts_with_backlash(BAD_TRANSMISSION_RAD)
    samples = record(real, "sine", 1.5)
    info = device_info(real, "sts-2")
    info = DeviceInfo(**{**info.__dict__,
                         "model_parameters": {**info.model_parameters, "backlash": 0.0}})
    events = []
    service = ShadowService(transport, info, on_event=events.append)
    for k in range(0, len(samples), 10):
        service.feed(samples[k:k + 10])
    wait_until(lambda: service.published >= len(samples) // 10, 10, "every estimate published",
               poll_s=0.01)
    service.close()
    assert len(received) == len(samples) // 10
    seqs = np.concatenate([d["seq"] for d in received])
    np.testing.assert_array_equal(seqs, samples["seq"])
    flags = np.concatenate([d["channels"]["mismatch_flag"] for d in received])
    assert flags.any() and events
    assert any(e["message"] == events[0].message for d in received for e in d["events"])


def test_a_holding_device_is_not_judged():
    real = sts_with_backlash(0.05)  # its transmission is bad, but it holds with its brakes
    rows = np.array([real.tick().copy() for _ in range(600)])  # idle: never started
    samples = rows_to_samples(rows, 1, 3, len(sensor_names(real)))
    nominal = device_spec("sit_to_stand").default_parameters()
    shadow = ShadowTwin("sit_to_stand", nominal, sensors=sensor_names(real))
    result = shadow.update(samples)
    assert shadow.windows == 0 and shadow.skipped_windows == 2
    assert np.isnan(result.mismatch).all() and not result.flag.any()
    assert np.isfinite(result.human_torque[1:]).all()  # the wearer's estimate still runs


def test_the_server_shadows_a_device_that_is_not_simulated_here(tmp_path):
    """exotwin serve's bridge runs a twin for a real device and publishes its
    estimates on the device's shadow key; a backlash shows up as a notice."""
    import subprocess
    import sys

    from server.directory_bridge import DirectoryBridge
    from server.protocol import new_opaque_id
    from server.session_manager import SessionManager
    from server.shadow import decode_shadow, shadow_key
    from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config

    port = free_tcp_port()
    transport = ZenohTransport.open(zenoh_config(listen=[tcp_endpoint(port)]))
    manager = SessionManager(str(tmp_path / "s.sqlite"))
    manager.start()
    notices = []
    manager.on_notice(notices.append)
    bridge = DirectoryBridge(manager)
    bridge.open(transport)
    got = []
    transport.subscribe("exotwin/device/*/shadow", lambda key, p: got.append((key, p)))
    device_id = new_opaque_id("real")
    emulator = subprocess.Popen([sys.executable, "tests/external_device_emulator.py",
                                 "--connect", tcp_endpoint(port), "--id", device_id,
                                 "--kind", "elbow", "--simulated", "no", "--duration", "3"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        wait_until(lambda: got, 8, "a shadow estimate", poll_s=0.05)
    finally:
        emulator.kill()
        emulator.wait()
        bridge.close()
        manager.close()
        transport.close()
    key, payload = got[-1]
    assert key == shadow_key(device_id)
    assert decode_shadow(payload)
