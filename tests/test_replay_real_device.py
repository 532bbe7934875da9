"""Replay of a session recorded from a device that is not simulated here: the
recorded motion goes through the twin and the metrics are recomputed."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fmus import sit_to_stand
from sessions import store
from sessions.controllers.bezier import stand_up_trajectory
from sessions.protocols.base import Instruction, ParameterSpec, TherapyProtocol
from sessions.runner import SessionInfo, SessionRunner, model_parameters
from sessions.simulated.virtual import VirtualDevice
from tests.cli_support import exotwin


class _StandUp(TherapyProtocol):
    """The thesis' stand-up as plain setpoints, for a device we only record."""

    name = "stand_up_recording"
    title = "Stand-up"
    kinds = ("sit_to_stand",)
    PARAMETERS = (ParameterSpec("reps", "1", 1, "repetitions", 1, 1, integer=True),)
    trajectory = stand_up_trajectory("slow")

    def assist_gains(self):
        return {j: 1.0 for j in self.joints}

    def step(self, t, sample):
        if t > 4.0:
            self.finish()
        q, v = self.trajectory.position(t), self.trajectory.velocity(t)
        return Instruction(target=q, velocity=v, cue_target=q, cue_velocity=v)


def _record(conn, device_id: str, backlash: float) -> int:
    """A 'real' device: a simulated one we record as if it were hardware (the
    store marks it not simulated); with backlash its transmission is worn."""
    p = dataclasses.replace(sit_to_stand.default_parameters(), backlash=backlash)
    dev = VirtualDevice("sit_to_stand", p)
    protocol = _StandUp("sit_to_stand", dev.joints, {}, dev.range_of_motion)
    info = SessionInfo("sit_to_stand", dev.joints, dev.channels, device_id, simulated=False,
                       control_rate_hz=1000.0,
                       model_parameters=model_parameters(sit_to_stand.default_parameters()))
    runner = SessionRunner(conn, dev, info, protocol, "REAL-1", seed=0, simulated_patient=True)
    dev.on_event = runner.device_event
    runner.begin()
    while not protocol.done:
        runner.on_sample(dev.tick())
    runner.finish()
    dev.close()
    return runner.session_id


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    path = tmp_path_factory.mktemp("real") / "real.sqlite"
    conn = store.open_store(path)
    store.add_patient(conn, "REAL-1", body_mass_kg=70, height_m=1.75, sex="male")
    sound = _record(conn, "sts-sound", 0.0)
    worn = _record(conn, "sts-worn", 0.05)
    return path, sound, worn


def _replay(path, session: int) -> tuple[int, dict]:
    out = exotwin("replay", str(session), "--json", db=path)
    return out.returncode, json.loads(out.stdout)


def test_a_sound_real_device_replays_to_the_same_metrics_and_no_mismatch(recorded):
    path, sound, _ = recorded
    code, doc = _replay(path, sound)
    assert code == 0 and doc["identical"] and doc["simulated"] is False
    assert doc["shadow"]["samples"] > 3000
    assert max(doc["shadow"]["max_mismatch_rad"].values()) < np.radians(1.0)
    assert doc["shadow"]["flagged"] == []


def test_a_worn_transmission_is_flagged_by_the_twin(recorded):
    path, _, worn = recorded
    code, doc = _replay(path, worn)
    assert code == 0  # the record itself is consistent: its metrics recompute exactly
    assert max(doc["shadow"]["max_mismatch_rad"].values()) > np.radians(3.0)
    assert doc["shadow"]["flagged"], "the backlash must be flagged"
