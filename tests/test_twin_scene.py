"""The 3D twin's scene on a real viser server, read back by a real websocket client
(tests/viser_wire.py): the patient's segments at this patient's de Leva lengths, the
exoskeleton's parts beside them, torque arcs that turn the way the torque does."""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import pytest
import viser

from fmus.anthropometry import Patient, segment
from fmus.devices import DEVICES
from tests.viser_wire import WireClient, open_socket
from twin.scene import (
    ARC_POINTS,
    FULL_SWEEP_RAD,
    SENT_DECIMALS,
    TwinPose,
    TwinScene,
    camera_presets,
    segment_radius,
    torque_arc,
)

TALL, SHORT = Patient(90.0, 1.95, "male"), Patient(50.0, 1.55, "female")


@pytest.fixture
def server() -> Iterator[viser.ViserServer]:
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    s.stop()


def built(server: viser.ViserServer, kind: str, patient: Patient) -> dict[str, dict]:
    """The meshes a client receives for this device's twin, by name."""
    client = WireClient(open_socket(server.get_port()))
    try:
        client.report_camera()
        TwinScene(server, kind, DEVICES[kind].joints, patient, root=f"/{kind}")
        last = f"/{kind}/link/{list(DEVICES[kind].figure.links)[-1]}/exo_actuator"
        client.receive_until(lambda: any(m.get("name") == last for m in client.messages), 20,
                             "the twin")
        return {m["name"]: m for m in client.messages if m.get("name", "").startswith(
            f"/{kind}/") and m.get("type") in ("CylinderMessage", "BoxMessage", "GridMessage")}
    finally:
        client.close()


@pytest.mark.parametrize("kind", list(DEVICES))
def test_every_device_has_the_patient_and_the_exoskeleton(server, kind):
    parts = built(server, kind, TALL)
    body = {n.rsplit("body_", 1)[1]: m for n, m in parts.items() if "/body_" in n}
    figure = DEVICES[kind].figure
    expected = {s for segs in figure.links.values() for s in segs} | {s for s, _ in figure.base}
    assert set(body) == expected
    for name, m in body.items():  # each segment this patient's length and girth
        s = segment(TALL, name)
        assert m["props"]["height"] == pytest.approx(s.length)
        assert m["props"]["radius"] == pytest.approx(segment_radius(s.mass, s.length))
    exo = [n for n in parts if "/exo_" in n]
    assert any("exo_cuff" in n for n in exo) and any("exo_actuator" in n for n in exo)
    colours = {tuple(m["props"]["color"]) for n, m in parts.items() if "/exo_" in n}
    skin = {tuple(m["props"]["color"]) for m in body.values()}
    assert not colours & skin  # the machine never in the patient's colour
    assert (any(n.endswith("/floor") for n in parts)
            == any(s == "foot" for s, _ in figure.base))
    assert any("/chair/" in n for n in parts) == figure.chair


def test_segments_scale_with_the_patient(server):
    tall = built(server, "elbow", TALL)
    short = built(server, "sit_to_stand", SHORT)
    forearm = tall["/elbow/link/forearm/body_forearm"]["props"]["height"]
    assert forearm == pytest.approx(segment(TALL, "forearm").length)
    assert forearm > segment(SHORT, "forearm").length + 0.03
    trunk = short["/sit_to_stand/link/hat/body_trunk"]["props"]["height"]
    assert trunk == pytest.approx(segment(SHORT, "trunk").length)


def test_a_torque_arc_turns_the_way_the_torque_does_and_sweeps_with_it():
    centre = np.zeros(3)
    ccw = torque_arc(centre, 0.1, 0.0, 3.0, 6.0, 1.0, -0.2)
    cw = torque_arc(centre, 0.1, 0.0, -3.0, 6.0, 1.0, -0.2)
    end_ccw, end_cw = ccw[ARC_POINTS - 1, 1], cw[ARC_POINTS - 1, 1]
    assert math.atan2(end_ccw[2], end_ccw[0]) == pytest.approx(FULL_SWEEP_RAD / 2)
    assert math.atan2(end_cw[2], end_cw[0]) == pytest.approx(-FULL_SWEEP_RAD / 2)
    flipped = torque_arc(centre, 0.1, 0.0, 3.0, 6.0, -1.0, -0.2)  # joint turns the other way
    assert np.allclose(flipped[:, :, 2], cw[:, :, 2])
    capped = torque_arc(centre, 0.1, 0.0, 60.0, 6.0, 1.0, -0.2)
    end = capped[ARC_POINTS - 1, 1]
    assert math.atan2(end[2], end[0]) == pytest.approx(FULL_SWEEP_RAD)
    nothing = torque_arc(centre, 0.1, 0.0, math.nan, 6.0, 1.0, -0.2)
    assert np.ptp(nothing[:, :, [0, 2]]) == 0.0  # not measured: nothing drawn


def test_a_pose_moves_the_links_and_is_sent_once(server):
    scene = TwinScene(server, "elbow", ("elbow",), TALL)
    client = WireClient(open_socket(server.get_port()))
    try:
        client.report_camera()
        client.receive_until(client.replay_done, 20, "the backlog")
        angle = 0.8
        scene.show(TwinPose(np.array([angle]), np.array([2.0]), np.array([3.0])))
        turned = client.receive_until(lambda: [m for m in client.messages if m.get("type") ==
                                               "SetOrientationMessage" and m.get("name") ==
                                               "/twin/link/forearm"], 20, "the forearm turned")
        w, _, y, _ = turned[-1]["wxyz"]
        # about −y: up from +x (sent rounded to SENT_DECIMALS)
        assert 2 * math.atan2(-y, w) == pytest.approx(angle, abs=4 * 10.0 ** -SENT_DECIMALS)
        # the same pose again, then the torques changed: only the torque arcs are sent
        sent = len(client.messages)
        scene.show(TwinPose(np.array([angle]), np.array([2.0]), np.array([3.0])))
        scene.show(TwinPose(np.array([angle]), np.array([2.0]), np.array([-3.0])))
        client.receive_until(lambda: any(m.get("name") == "/twin/torque/device"
                                         for m in client.messages[sent:]), 20,
                             "the device's torque arc")
        names = {m.get("name") for m in client.messages[sent:]}
        assert "/twin/torque/device" in names and "/twin/link/forearm" not in names, names
        assert "/twin/torque/human" not in names and "/twin/range/elbow" not in names, names
    finally:
        client.close()


def test_camera_presets_frame_the_device_from_the_side_and_the_front():
    for kind in DEVICES:
        presets = camera_presets(kind)
        (side, target), (front, front_target) = presets["side"], presets["front"]
        assert target == front_target == DEVICES[kind].camera[1]
        assert side[1] < target[1]  # from the patient's right (−y)
        assert front[0] > target[0] and front[1] == target[1]  # facing the patient (+x)
        assert math.dist(front, target) == pytest.approx(math.dist(side, target), rel=1e-9)
