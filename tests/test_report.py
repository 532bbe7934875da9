"""Printable reports: PDFs written by `exotwin report`, their text read back with pypdf
and checked field by field against the store."""

from __future__ import annotations

import pytest
from pypdf import PdfReader

from sessions import store
from sessions.assessments.bilateral import bilateral_deficits
from sessions.assessments.result_text import result_label, result_text
from sessions.headless import run_headless
from tests.cli_support import exotwin

WEAK = dict(strength=0.04, extension_strength=0.7, affected_strength=0.6, noise_torque=0.1)
STRENGTH = {"angles": 1, "angle_1_deg": 90.0, "rest_s": 2.0, "trials": 2}


@pytest.fixture(scope="module")
def clinic(tmp_path_factory):
    db = tmp_path_factory.mktemp("report") / "clinic.sqlite"
    conn = store.open_store(db)
    store.add_patient(conn, "REP-1", body_mass_kg=70.0, height_m=1.75, sex="female",
                      affected_side="left")
    sessions = {side: run_headless(conn, "elbow", "isometric_strength", "REP-1",
                                   STRENGTH | {"side": side}, seed=5, wearer=WEAK).session_id
                for side in ("left", "right")}
    sessions["training"] = run_headless(conn, "elbow", "elbow_assist", "REP-1",
                                        {"reps": 1, "period_s": 2.0}, seed=5).session_id
    conn.close()
    return db, sessions


def text(path) -> str:
    return " ".join(" ".join(page.extract_text().split()) for page in PdfReader(path).pages)


def test_an_assessment_s_report_has_every_field(clinic, tmp_path):
    db, sessions = clinic
    out = tmp_path / "left.pdf"
    result = exotwin("report", str(sessions["left"]), "--out", str(out), db=db)
    assert result.returncode == 0, result.stderr
    assert out.stat().st_mode & 0o777 == 0o600
    pdf = text(out)
    conn = store.open_for_reading(db)
    session = store.get_session(conn, sessions["left"])
    for field in ("Isometric strength (assessment)", "Patient REP-1", "female", "70 kg",
                  "affected side left", f"Session {session.id}",
                  f"{session.started_at:%Y-%m-%d %H:%M}", "Device sim-elbow (elbow, simulated)",
                  f"Outcome: {session.status}", "side = left", "trials = 2",
                  "angle_1_deg = 90°", "contraction_s = 5 s", "no norm covers these results"):
        assert field in pdf, field
    for name in store.get_protocol_parameters(conn, session.id):
        assert f" {name} = " in pdf, name  # every setting
    assert "angle_1_deg = 90°: first test angle" in pdf  # and what it is
    assert "trials = 2: maximal contractions per direction and angle" in pdf
    metrics = store.list_metrics(conn, session.id, whole_session_only=True)
    # every result and measure by its name, with its value in its unit
    for m in metrics:
        assert (f"{result_label(m.name, 'isometric_strength')}: "
                f"{result_text(m.name, m.value, m.unit)}") in pdf, m.name
    peak = next(m for m in metrics if m.name == "peak_torque_flexion_90_elbow")
    assert f"Peak torque, flexion at 90°, elbow: {peak.value:.4g} N·m" in pdf
    cv = next(m for m in metrics if m.name == "cv_peak_torque_flexion_90_elbow")
    assert f"Coefficient of variation of the peaks, flexion at 90°, elbow: {100 * cv.value:.4g} %" \
        in pdf
    assert "_flexion_" not in pdf and "N.m" not in pdf  # no stored key, no stored unit
    (flexion,) = [d for d in bilateral_deficits(conn, "REP-1", "isometric_strength")
                  if d.name == "peak_torque_flexion_90_elbow"]
    assert (f"Peak torque, flexion at 90°, elbow: affected {flexion.affected:.4g} N·m, "
            f"unaffected {flexion.unaffected:.4g} N·m: {100 * flexion.deficit:.1f} %") in pdf
    # the trend plots, titled by their results: this protocol's sessions of both sides
    assert "Trends" in pdf
    assert "Isometric strength: Peak torque, flexion at 90°, elbow (N·m)" in pdf


def test_a_patient_s_progress_report_lists_training_and_assessments_apart(clinic, tmp_path):
    db, sessions = clinic
    out = tmp_path / "progress.pdf"
    assert exotwin("report", "--patient", "REP-1", "--out", str(out), db=db).returncode == 0
    pdf = text(out)
    training, assessments = pdf.split("Training sessions: 1")[1].split("Assessments: 2")
    assert "Elbow" in training and "Isometric strength" not in training
    assert assessments.count("Isometric strength: completed") == 2
    conn = store.open_for_reading(db)
    (flexion,) = [d for d in bilateral_deficits(conn, "REP-1", "isometric_strength")
                  if d.name == "peak_torque_flexion_90_elbow"]
    assert (f"Isometric strength, Peak torque, flexion at 90°, elbow: "
            f"{100 * flexion.deficit:.1f} %") in assessments
    assert "Trends" in pdf and "_flexion_" not in pdf
    assert "Isometric strength: Peak torque, flexion at 90°, elbow (N·m)" in pdf


def test_report_refuses_bad_requests_in_one_line(clinic, tmp_path):
    db, sessions = clinic
    out = tmp_path / "kept.pdf"
    out.write_text("the clinic's file")
    cases = [(["report", "--out", str(tmp_path / "x.pdf")], "say what to report"),
             (["report", str(sessions["left"]), "--out", str(out)], "exists"),
             (["report", "999", "--out", str(tmp_path / "y.pdf")], "999")]
    for args, expected in cases:
        result = exotwin(*args, db=db)
        assert result.returncode != 0 and expected in result.stderr, (args, result.stderr)
        assert len(result.stderr.strip().splitlines()) == 1
    assert out.read_text() == "the clinic's file"
    assert not (tmp_path / "x.pdf").exists() and not (tmp_path / "y.pdf").exists()


def test_an_isokinetic_knee_test_s_report_shows_its_percent_of_norm(tmp_path):
    """A stored concentric knee test at 60°/s: its peak torque per kg against the norm for
    men at 60°/s, whose source gives no standard deviation (the report says so instead of
    a z-score); the same result of an eccentric test is compared with no norm."""
    from sessions.report import session_report_pdf

    conn = store.open_store(tmp_path / "clinic.sqlite")
    store.add_patient(conn, "REP-K", body_mass_kg=80.0, height_m=1.80, sex="male")
    store.register_device(conn, "sim-knee", "knee_ankle", simulated=True)

    def report(contraction: str) -> str:
        session = store.start_session(
            conn, "REP-K", "sim-knee", "isokinetic_test", seed=5, control_rate_hz=1000.0,
            category="assessment", parameters={"contraction": contraction,
                                               "speed_1_dps": (60.0, "deg/s")})
        store.record_metrics(conn, session.id, {
            "peak_torque_extension_60_knee": (150.0, "N.m"),
            "peak_torque_per_kg_extension_60_knee": (1.875, "N.m/kg")})
        store.end_session(conn, session.id, reason="all repetitions done")
        out = tmp_path / f"{contraction}.pdf"
        out.write_bytes(session_report_pdf(conn, session.id))
        return text(out)

    pdf = report("concentric")
    assert ("Peak torque per kg of body mass, extension at 60 °/s, knee: 1.875 N·m/kg is "
            "75 % of the norm 2.508 N·m/kg (no SD published; male, 21–28 years)") in pdf
    assert "Kang SY" in pdf and "e-arm.org" in pdf
    assert "no norm covers these results" in report("eccentric")
