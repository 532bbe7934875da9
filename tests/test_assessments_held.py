"""A passive-stiffness record whose stretches a hold cut short just after the catch
(a loaded machine's stall beyond the device's watchdog time) still yields its results:
the catch counts, and the reflex fit uses only the samples that exist."""

from __future__ import annotations

import numpy as np

from sessions import store
from sessions.assessments.passive_stiffness import passive_stiffness_results
from sessions.assessments.record import phase_windows
from sessions.headless import run_headless
from sessions.telemetry import read_telemetry
from tests.test_assessments import SPASTIC, TISSUE


def test_stretches_held_right_after_their_catch_still_give_results(tmp_path):
    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "HELD-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    runner = run_headless(conn, "elbow", "passive_stiffness", "HELD-1",
                          {"stretches": 2, "side": "left"}, seed=3, wearer=TISSUE | SPASTIC)
    channels = read_telemetry(conn, runner.session_id).channels
    events = store.list_events(conn, runner.session_id)
    found = {m.name: m.value for m in store.list_metrics(conn, runner.session_id)
             if m.repetition is None}
    n = len(channels["t"])
    angle = np.degrees(channels["elbow_angle"])
    holds = []
    for name, _, sl in phase_windows(events, n):
        level = name.removeprefix("stretch ")
        if f"catch_angle_{level}_elbow" not in found:
            continue
        # the stretch extends the elbow: held 15 samples (of the 20 smoothed) after
        # it passes the angle where this speed caught
        past = np.flatnonzero(angle[sl] <= found[f"catch_angle_{level}_elbow"])
        tick = sl.start + int(past[0]) + 15
        holds += [store.Event(0, runner.session_id, tick, tick * runner.dt, "held",
                              "held: no data", {}),
                  store.Event(0, runner.session_id, sl.stop, sl.stop * runner.dt,
                              "released", "released", {})]
    assert len(holds) == 8  # two stretches at each of the two speeds that catch
    held = sorted([*events, *holds], key=lambda e: -1 if e.tick is None else e.tick)
    out = passive_stiffness_results("elbow", runner.info.joints, "elbow", channels, held,
                                    runner.dt, runner.info.model_parameters, -1.0)
    assert out["reflex_detected_elbow"][0] == 1.0
    assert out["catches_fast_elbow"][0] == 2.0 and out["catches_medium_elbow"][0] == 2.0
    assert abs(out["passive_stiffness_elbow"][0] - found["passive_stiffness_elbow"]) < 1e-9
    assert "reflex_gain_elbow" not in out  # no sample after any catch is left to fit
