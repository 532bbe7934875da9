"""The per-batch and per-session fast paths compute exactly what the per-sample ones did:
golden sessions replay bit for bit only if they do."""

from __future__ import annotations

import numpy as np
import pytest

from fmus.devices import DEVICES
from sessions import store
from sessions.controllers.bezier import sit_down_trajectory, stand_up_trajectory


@pytest.mark.parametrize("kind", list(DEVICES))
def test_batch_inverse_dynamics_is_the_per_sample_rnea_bit_for_bit(kind):
    spec = DEVICES[kind]
    rigid = spec.rigid_body(spec.default_parameters())
    n = rigid.model.nv
    rng = np.random.default_rng(5)
    q, v, a = (rng.uniform(-2.0, 2.0, (n, 300)) * s for s in (1.0, 3.0, 40.0))
    batch = rigid.inverse_dynamics_columns(q, v, a)
    one_by_one = np.column_stack([rigid.inverse_dynamics(q[:, k], v[:, k], a[:, k])
                                  for k in range(q.shape[1])])
    assert batch.shape == (n, 300)
    assert batch.tobytes() == np.asfortranarray(one_by_one).tobytes()


@pytest.mark.parametrize("make", [stand_up_trajectory, sit_down_trajectory])
def test_a_trajectory_at_one_time_is_the_array_evaluation_bit_for_bit(make):
    trajectory = make("slow")
    rng = np.random.default_rng(9)
    times = np.concatenate([rng.uniform(trajectory.start_time - 0.5,
                                        trajectory.end_time + 0.5, 400),
                            [trajectory.start_time, trajectory.end_time]])
    for order in (0, 1, 2):
        whole = trajectory.evaluate(times, order)
        for k, t in enumerate(times.tolist()):
            one = trajectory.evaluate(t, order)
            assert isinstance(one, np.ndarray) and one.shape == (trajectory.n_joints,)
            assert one.tobytes() == whole[k].tobytes(), (order, t)


def test_commits_inside_the_block_skip_the_sync_and_full_sync_returns(tmp_path):
    conn = store.open_store(tmp_path / "s.sqlite")
    full = conn.execute("PRAGMA synchronous").fetchone()[0]
    with store.commits_synced_at_exit(conn):
        assert conn.execute("PRAGMA synchronous").fetchone()[0] < full
        store.add_patient(conn, "P-1", body_mass_kg=70.0, height_m=1.75, sex="male")
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == full
    with pytest.raises(RuntimeError), store.commits_synced_at_exit(conn):
        raise RuntimeError("a failed run")
    assert conn.execute("PRAGMA synchronous").fetchone()[0] == full
    conn.close()
    again = store.open_store(tmp_path / "s.sqlite")
    assert store.get_patient(again, "P-1").body_mass_kg == 70.0


def _rows(n_joints: int, n_sensors: int, n: int = 10) -> np.ndarray:
    rng = np.random.default_rng(11)
    rows = rng.normal(size=(n, 3 + 6 * n_joints + n_sensors))
    rows[:, 0] = np.arange(1, n + 1) * 1e-3
    rows[:, 1] = 4.0  # safety flags
    rows[:, 2] = 1.0  # running
    return rows


@pytest.mark.parametrize("kind", list(DEVICES))
def test_a_device_encoder_sends_the_general_encoders_bytes_and_refuses_the_same(kind):
    from server.protocol import (
        ProtocolError,
        StateBatch,
        StateEncoder,
        encode_state_batch,
        rows_to_samples,
    )

    n_joints, n_sensors = len(DEVICES[kind].joints), 3

    def general(rows: np.ndarray) -> bytes:
        return encode_state_batch(StateBatch(kind, rows_to_samples(rows, 41, n_joints,
                                                                   n_sensors), 1))

    encoder = StateEncoder(kind, n_joints, n_sensors)
    finite = _rows(n_joints, n_sensors)  # every value finite: the encoder's quick check
    assert encoder.encode(finite, 41, 1) == general(finite)
    rows = finite.copy()
    rows[3, 3 + 4] = np.nan  # a human torque not measured: allowed
    rows[5, -1] = np.nan  # a sensor not read: allowed
    assert encoder.encode(rows, 41, 1) == general(rows)
    for base in (finite, rows):
        for column, value in ((0, np.nan), (3, np.inf), (3 + 4, np.inf), (2, 7.0), (2, -1.0),
                              (len(rows[0]) - 1, -np.inf)):
            bad = base.copy()
            bad[6, column] = value
            with pytest.raises(ProtocolError) as fast:
                encoder.encode(bad, 41, 1)
            with pytest.raises(ProtocolError) as slow:
                general(bad)
            assert str(fast.value) == str(slow.value)


def test_sleep_until_never_returns_before_its_deadline_even_when_a_signal_interrupts():
    import signal
    import time

    from server.precise_sleep import sleep_until, tighten_timer_slack

    tighten_timer_slack()
    start = time.monotonic()
    for k in range(1, 21):
        deadline = start + k * 0.002
        sleep_until(deadline)
        assert time.monotonic() >= deadline
    handled = []
    previous = signal.signal(signal.SIGALRM, lambda *_: handled.append(True))
    try:
        deadline = time.monotonic() + 0.2
        signal.setitimer(signal.ITIMER_REAL, 0.05)  # lands in the middle of the sleep
        sleep_until(deadline)
        assert time.monotonic() >= deadline and handled == [True]
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    sleep_until(time.monotonic() - 1.0)  # a deadline already past: returns


@pytest.mark.parametrize("kind", list(DEVICES))
def test_a_virtual_devices_rows_are_its_samples_with_the_effort_share_bit_for_bit(kind):
    """The FMU hands out each batch as the session records it (telemetry): its state
    batch samples without seq, then |τ_h| / (|τ_h| + |τ_d|) per joint, 0 when both are 0."""
    from sessions.simulated.virtual import simulated_device
    from sessions.simulated_patient import PatientProfile

    spec = DEVICES[kind]
    dev = simulated_device(kind, spec.default_parameters(), PatientProfile(seed=3))
    n = len(dev.joints)
    try:
        dev.set_assist_gain(0, 0.5)
        checked = []
        for batch in range(60):
            if batch == 10:
                dev.start()  # idle and braked first, then running
            rows = dev.step_batch(1 + batch % 10)
            samples = np.array(dev.get("samples")).reshape(10, -1)[:len(rows)]
            human = np.abs(samples[:, 8:4 + 6 * n:6])
            total = human + np.abs(samples[:, 7:4 + 6 * n:6])
            share = human / np.where(total > 0, total, np.inf)
            assert rows.shape == (len(samples), len(dev.channels))
            assert rows[:, :samples.shape[1] - 1].tobytes() == samples[:, 1:].tobytes()
            assert rows[:, samples.shape[1] - 1:].tobytes() == share.tobytes()
            checked.append(share)
        shares = np.concatenate(checked)
        assert np.all((shares >= 0) & (shares <= 1)) and shares.max() > 0
    finally:
        dev.close()
