"""`exotwin reproduce`: the papers' results on our models, each within its stated tolerance.

One full run of every reproduction is shared by the module (≈ 20 s); determinism reruns
each device's main trajectory twice.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from sessions.reproduce import (
    REPRODUCTIONS,
    Row,
    elbow,
    format_markdown,
    format_table,
    knee_ankle,
    reproduce,
    sit_to_stand,
)
from sessions.reproduce.report import make_row

FIGURES = {
    "knee_ankle_fig8_tracking.png", "knee_ankle_fig9_saturation.png",
    "knee_ankle_effort_vs_kg.png", "sit_to_stand_tracking.png",
    "sit_to_stand_regulation_limits_sampling.png", "elbow_identification.png",
    "elbow_deadbeat.png",
}


@pytest.fixture(scope="module")
def result(built_fmus, tmp_path_factory) -> tuple[list[Row], Path]:
    out = tmp_path_factory.mktemp("reproductions")
    return reproduce(None, out), out


@pytest.fixture(scope="module")
def rows(result) -> list[Row]:
    return result[0]


def find(rows: list[Row], device: str, quantity: str) -> Row:
    matches = [r for r in rows if r.device == device and r.quantity == quantity]
    assert len(matches) == 1, f"{device}: {quantity!r} found {len(matches)} times"
    return matches[0]


def expect(row: Row, tolerance: float, check: str = "rel") -> None:
    """The row states this tolerance, and meets it."""
    assert (row.tolerance, row.check) == (tolerance, check), row
    if check == "rel":
        assert abs(row.rel_diff) <= tolerance, row
    elif check == "abs":
        assert abs(row.ours - row.paper) <= tolerance, row
    elif check == "max":
        assert row.ours <= tolerance, row
    else:
        assert row.ours >= tolerance, row


# ---------------------------------------------------------------- the whole table


def test_every_device_has_checked_rows_and_all_pass(rows):
    for device in REPRODUCTIONS:
        checked = [r for r in rows if r.device == device and r.passed is not None]
        assert len(checked) >= 10, device
    failed = [r for r in rows if r.passed is False]
    assert not failed, "\n".join(f"{r.quantity}: {r.ours} vs {r.paper}" for r in failed)


def test_large_differences_are_explained(rows):
    for r in rows:
        if r.rel_diff is not None and abs(r.rel_diff) > 0.05:
            assert len(r.note) > 20, r.quantity


def test_table_text_and_markdown_carry_every_row(rows):
    text, markdown = format_table(rows), format_markdown(rows)
    for r in rows:
        assert r.quantity in text
        assert r.quantity.replace("|", "\\|") in markdown
    assert "FAIL" not in text
    assert f"{sum(r.passed is True for r in rows)}/" in text.splitlines()[-1]


def test_a_failing_row_shows_and_an_unexplained_gap_is_refused():
    bad = make_row("x", "q", 1.0, 1.5, "m", tolerance=0.1, note="deliberately off")
    assert bad.passed is False and "FAIL" in format_table([bad])
    with pytest.raises(ValueError, match="no note"):
        make_row("x", "q", 1.0, 1.5, "m")


def test_figures_are_written_as_non_empty_pngs(result):
    _, out = result
    assert {p.name for p in out.glob("*.png")} == FIGURES
    for name in FIGURES:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name


def test_one_device_and_unknown_device(built_fmus, tmp_path):
    only = reproduce("elbow", tmp_path)
    assert only and {r.device for r in only} == {"elbow"}
    with pytest.raises(ValueError, match="unknown device"):
        reproduce("wrist", tmp_path)


# ---------------------------------------------------------------- seed 000


KA = knee_ankle.DEVICE


def test_knee_ankle_motion_and_tracking(rows):
    expect(find(rows, KA, "peak q̇1 (ankle)"), 0.05)
    expect(find(rows, KA, "peak q̇2 (knee flexion)"), 0.05)
    for name in ("θ1 (ankle)", "θ2 (thigh)"):
        fig8 = find(rows, KA, f"Fig. 8 RMS tracking error {name}, unsaturated")
        expect(fig8, knee_ankle.TRACKING_TOLERANCE)
        assert 0.005 < fig8.ours < 0.03  # rad: a PD lag, not a perfect or a failed tracking
        expect(find(rows, KA, f"RMS tracking error {name}: full SEA vs quasi-steady (eq. 30)"),
               0.01)


def test_knee_ankle_rest_torque_is_the_human_share_within_2_percent(rows):
    unsaturated = 0
    for k in knee_ankle.SWEEP_GAINS:
        for joint in knee_ankle.JOINTS:
            row = find(rows, KA, f"{joint}: human torque at rest, k_g = {k:.1f}")
            expect(row, 0.02)
            unsaturated += "saturated" not in row.note
    assert unsaturated >= 14  # eq. 23–24 proper, not only the saturated plateau


def test_knee_ankle_effort_falls_with_kg_until_saturation(rows):
    for joint in knee_ankle.JOINTS:
        sweep = [find(rows, KA, f"{joint}: human torque at rest, k_g = {k:.1f}")
                 for k in knee_ankle.SWEEP_GAINS]
        effort = np.array([r.ours for r in sweep])
        saturated = np.array(["saturated" in r.note for r in sweep])
        assert saturated[-1] and not saturated[0]
        first = int(np.argmax(saturated))
        assert saturated[first:].all()  # once saturated, saturated for every higher k_g
        # falling by about 0.1 g per 0.1 of k_g while the actuator can take more, flat after
        assert np.all(np.diff(effort[:first]) < -0.05 * effort[0])
        assert np.all(np.diff(effort) <= 1e-3 * effort[0])
        plateau = sweep[-1].paper
        np.testing.assert_allclose(effort[first:], plateau, rtol=0.02)


def test_knee_ankle_actuators_saturate_at_45_and_60_newton(rows, built_fmus):
    expect(find(rows, KA, "Fig. 9 ankle actuator force at saturation (spring f_a, full SEA)"),
           0.01)
    expect(find(rows, KA, "Fig. 9 knee actuator force at saturation (spring f_a, full SEA)"),
           0.01)
    run = knee_ankle.flexion_extension(saturated=True, quasi_steady=True, wearer=True)
    np.testing.assert_array_equal(np.abs(run.motor_force).max(axis=0), [45.0, 60.0])
    # what the firmware asks of an actuator that can deliver it
    asked = knee_ankle.flexion_extension(saturated=False, wearer=True)
    assert np.all(np.abs(asked.motor_force).max(axis=0) > [100.0, 150.0])
    # the saturated device leaves most of the deep squat's load to the person
    gravity_peak = np.abs(run.gravity).max(axis=0)
    assert np.all(np.abs(run.human_torque).max(axis=0) > 0.75 * gravity_peak)


# ---------------------------------------------------------------- seed 001


STS = sit_to_stand.DEVICE


def test_stand_up_reaches_table_vi2_within_2_degrees(rows):
    for label in ("GPI tracking", "PID tracking", "GPI with J_e = M(q) at 1 ms"):
        for joint in ("ankle", "knee", "hip"):
            expect(find(rows, STS, f"{label}: final {joint} angle at t = 3.0 s"), 2.0, "abs")
    expect(find(rows, STS, "PD step (no trajectory): largest final joint error"), 2.0, "abs")


def test_seat_off_happens_and_lasts(rows):
    seat_off = find(rows, STS, "GPI tracking: seat-off time (FMU 'seated' → 0)")
    expect(seat_off, 2.3, "max")
    assert 0.0 < seat_off.ours and math.isfinite(seat_off.ours)
    expect(find(rows, STS, "GPI tracking: 'seated' at the end"), 0.0, "max")


def test_peak_torques_are_per_actuator_and_match_the_inverse_dynamics(rows):
    for joint, spec in zip(("ankle", "knee", "hip"), sit_to_stand.THESIS_SPEC, strict=True):
        gpi = find(rows, STS, f"GPI tracking: peak {joint} torque per actuator")
        need = find(rows, STS, f"Table VI.2 inverse dynamics, no chair: peak {joint} torque "
                               "per actuator")
        assert gpi.paper == need.paper == spec
        assert gpi.tolerance is None and "per actuator" in gpi.note
        assert abs(gpi.ours / need.ours - 1) < 0.15, joint


def test_pd_step_demands_far_more_than_tracking(rows):
    pd = find(rows, STS, "PD step (no trajectory): peak knee torque per actuator")
    gpi = find(rows, STS, "GPI tracking: peak knee torque per actuator")
    assert pd.paper == 1200.0 and pd.ours > 10 * gpi.ours


def test_thesis_limits_and_1ms_sampling_findings(rows):
    for quantity in ("GPI, real 60/120/70 N·m limits: final knee angle",
                     "PD step, real 60/120/70 N·m limits: final knee angle"):
        assert abs(find(rows, STS, quantity).ours - find(rows, STS, quantity).paper) > 10.0
    assert find(rows, STS, "largest eig(M(q)⁻¹ J_e) along Table VI.2 (input-gain factor)"
                ).ours > 20.0
    # the independent-joint loop diverges at 1 ms until the firmware's supervisor stops it
    assert find(rows, STS, "independent-joint GPI at 1 ms: largest |q − q_d|").ours > 5.0
    stop = find(rows, STS, "independent-joint GPI at 1 ms: the supervisor's safe stop at")
    assert stop.ours < sit_to_stand.DURATION and "above its cap" in stop.note
    expect(find(rows, STS, "GPI with J_e = M(q) at 1 ms: largest |q − q_d|"), 1.0, "max")


# ---------------------------------------------------------------- seed 002


EL = elbow.DEVICE


def test_identification_recovers_a_and_b_within_1e_3(rows):
    expect(find(rows, EL, "identified a (FMU, PRBS, noise)"), 1e-3)
    expect(find(rows, EL, "identified b"), 1e-3)
    expect(find(rows, EL, "validation fit on held-out data (simulated, not one-step)"), 95.0,
           "min")
    expect(find(rows, EL, "R = J (N1/N2) b̂ / h"), 1e-3)


def test_gains_to_four_decimals(rows):
    for name in ("L1", "L2"):
        expect(find(rows, EL, f"{name} from the paper's a, b (R = b/(750 h))"), 5e-5, "abs")
        expect(find(rows, EL, f"{name} from the identified a, b"), 1e-3)
    for name in ("K1", "K2"):
        expect(find(rows, EL, f"{name} from the paper's a"), 5e-5, "abs")
        expect(find(rows, EL, f"{name} from the identified a"), 1e-3, "abs")
    rounded = find(rows, EL, "L1 from the paper's printed R = 0.0563")
    assert round(rounded.ours, 4) == -26.3281  # the rounding the note explains


def test_dead_beat_in_two_samples_and_disturbance_estimate(rows):
    expect(find(rows, EL, "dead-beat state feedback: τ(2) from τ(0) = 1 N·m"), 1e-9, "abs")
    expect(find(rows, EL, "dead-beat state feedback: samples until τ = 0"), 0.0, "abs")
    expect(find(rows, EL, "with the paper's dead-beat observer (τ measured): samples until "
                          "τ = 0"), 4.0, "max")
    expect(find(rows, EL, "FMU, no gravity, speed-measured observer: samples until τ = 0"),
           5.0, "max")
    expect(find(rows, EL, "discrete model: samples until v̂ = v (speed measured)"), 3.0, "max")
    held = find(rows, EL, "FMU with gravity: v̂ at 3 s vs the gravity voltage there")
    expect(held, 1e-3)
    assert held.paper < -5.0  # a real gravity load, in volts
    assert find(rows, EL, "observability rank of [τ, x₂, v] from τ (paper's observer)"
                ).ours == 2


# ---------------------------------------------------------------- determinism


def assert_identical(a: object, b: object) -> None:
    for field in dataclasses.fields(a):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert x.tobytes() == y.tobytes(), field.name
        else:
            assert x == y, field.name


def test_knee_ankle_exercise_is_bit_identical_twice(built_fmus):
    assert_identical(knee_ankle.flexion_extension(saturated=True, wearer=True),
                     knee_ankle.flexion_extension(saturated=True, wearer=True))


def test_stand_up_is_bit_identical_twice(built_fmus):
    assert_identical(sit_to_stand.stand_up("gpi"), sit_to_stand.stand_up("gpi"))


def test_elbow_runs_are_bit_identical_twice_and_the_seed_matters(built_fmus):
    first, second = elbow.identification_record(), elbow.identification_record()
    assert_identical(first, second)
    other = elbow.identification_record(seed=elbow.NOISE_SEED + 1)
    assert other.speed.tobytes() == first.speed.tobytes()
    assert other.measured.tobytes() != first.measured.tobytes()
    assert_identical(elbow.regulation_run(gravity=True), elbow.regulation_run(gravity=True))
