"""The shadow twin with the patient's fitted model (server/shadow.py, sessions/
identification/fitted_device.py): the elbow patient of tests/identified_patient.py, whose
device has motor friction its record does not state; fitted from their sessions, the
shadow's estimate of the wearer's torque comes out as it should, the simulated wearer's."""

from __future__ import annotations

import numpy as np

from fmus.devices import device as device_spec
from server.backend import Notice
from server.shadow import ShadowService, recorded_session_twin, shadow_recorded_session
from server.transport import InMemoryTransport
from sessions.identification.models import latest_model
from sessions.identification.recording import load_recording
from tests.identified_patient import fitted, recorded
from tests.support import wait_until

__all__ = ["fitted", "recorded"]  # the fixtures


def _human_torque_error(conn: object, session_id: int, use_fit: bool) -> tuple[float, float]:
    """RMS error of the shadow's human torque (N·m) against the simulated wearer's, and the
    twin's joint friction (N·m·s/rad)."""
    twin, samples, _ = recorded_session_twin(conn, session_id, fitted=use_fit,
                                             filter_time_constant_s=0.0)
    try:
        estimate = twin.update(samples).human_torque[1:, 0]
    finally:
        twin.close()
    truth = load_recording(conn, session_id).human_torque[1:, 0]  # type: ignore[arg-type]
    friction = float(device_spec("elbow").viscous_torque(twin.parameters, np.ones(1))[0])
    return float(np.sqrt(np.mean((estimate - truth) ** 2))), friction


def test_the_fitted_friction_corrects_the_shadows_human_torque(
        fitted: tuple[object, list[int]]) -> None:
    conn, ids = fitted
    model = latest_model(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    assert model is not None
    (found,) = [e for e in model.model["device"] if e["name"] == "friction"]
    recorded_error, none = _human_torque_error(conn, ids[1], use_fit=False)
    fitted_error, friction = _human_torque_error(conn, ids[1], use_fit=True)
    assert none == 0.0 and abs(friction / found["value"] - 1) < 1e-9
    # the unstated friction (0.5 N·m·s/rad; 0.05 N·m RMS at the session's speeds) is
    # booked to the wearer without the fit; with it what is left is an order of magnitude
    # smaller (measured: 0.049 and 0.0035 N·m)
    assert recorded_error > 0.03
    assert fitted_error < 0.2 * recorded_error
    replay = shadow_recorded_session(conn, ids[1])  # type: ignore[arg-type]
    assert replay.model_version == model.version
    assert f"fitted model version {model.version}" in replay.summary()


def test_a_session_starting_gives_the_live_shadow_the_patients_model(
        fitted: tuple[object, list[int]]) -> None:
    """The server's bridge: a session's 'started' on a shadowed device swaps its twin for
    one with the patient's latest fitted model."""
    from server.device_host import device_info, make_device
    from server.directory_bridge import DirectoryBridge
    from server.session_manager import SessionManager

    conn, ids = fitted
    db = conn.execute("PRAGMA database_list").fetchone()[2]  # type: ignore[attr-defined]
    model = latest_model(conn, "ID-1", "elbow")  # type: ignore[arg-type]
    assert model is not None
    real = make_device("elbow")
    try:
        info = device_info(real, "el-shadowed")
    finally:
        real.close()
    manager = SessionManager(db)
    bridge = DirectoryBridge(manager)
    shadow = ShadowService(InMemoryTransport(), info)
    try:
        bridge._shadows[info.device_id] = shadow
        bridge._shadow_patient(Notice("started", "Elbow assist started", info.device_id,
                                      ids[0], 0.0))
        wait_until(lambda: shadow.twin.fitted is not None, 10, "the shadow's new twin")
        assert shadow.twin.fitted == model.model
        bridge._shadow_patient(Notice("finished", "done", info.device_id, ids[0], 1.0))
        assert shadow.twin.fitted == model.model  # only a start changes it
    finally:
        shadow.close()
        manager.close()
