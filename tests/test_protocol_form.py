"""The protocol form's fields per device kind, from the protocols' parameter definitions
and the devices the session manager lists (real in-process devices on their FMUs)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from server.backend import DeviceView
from server.live_devices import LocalDevice
from server.session_manager import SessionManager
from sessions.protocols import PROTOCOLS
from twin.protocol_form import FormError, checked_settings, form_fields


@pytest.fixture(scope="module")
def devices(tmp_path_factory, built_fmus) -> Iterator[dict[str, DeviceView]]:
    manager = SessionManager(str(tmp_path_factory.mktemp("form") / "exotwin.sqlite")).start()
    try:
        for kind in ("elbow", "knee_ankle", "sit_to_stand"):
            manager.add_device(LocalDevice(kind, f"{kind}-form"))
        yield {d.kind: d for d in manager.devices()}
    finally:
        manager.close()


def shown_defaults(fields) -> dict[str, object]:
    return {f.spec.name: f.shown(f.default) for f in fields}


def test_knee_protocols_show_the_knee_defaults_inside_the_knee_range(devices):
    knee = devices["knee_ankle"]
    fields = {f.spec.name: f for f in form_fields(PROTOCOLS["isokinetic"], knee)}
    assert fields["low_deg"].default == 60.0 and fields["high_deg"].default == 88.0
    assert fields["direction"].default == "extension" and fields["push_nm"].default == 4.0
    assert set(fields["joint"].choices) == {"knee", "ankle"}  # not the elbow
    # the bounds are the knee's own range, which holds the defaults
    assert fields["low_deg"].minimum > 0 and fields["high_deg"].maximum < 180
    for name in ("low_deg", "high_deg"):
        f = fields[name]
        assert f.minimum <= f.default <= f.maximum
    # every default starts a session as it is shown
    for name in ("isokinetic", "isotonic", "isometric", "knee_ankle_assist"):
        fs = form_fields(PROTOCOLS[name], knee)
        settings = checked_settings(fs, shown_defaults(fs))
        assert settings == PROTOCOLS[name].defaults_for("knee_ankle") | settings
    elbow = {f.spec.name: f for f in form_fields(PROTOCOLS["isokinetic"], devices["elbow"])}
    assert (elbow["low_deg"].default, elbow["high_deg"].default) == (20.0, 110.0)


@pytest.mark.parametrize("lang", ["en", "es"])
@pytest.mark.parametrize("name", sorted(PROTOCOLS))
def test_labels_are_distinct_and_carry_their_unit(devices, name, lang):
    cls = PROTOCOLS[name]
    for kind in cls.kinds:
        fields = form_fields(cls, devices[kind], lang)
        labels = [f.label for f in fields]
        assert len(set(labels)) == len(labels), labels
        for f in fields:
            if f.choices is None and f.spec.unit not in ("", "1") or f.share:
                assert f.label.endswith(")"), f.label


def test_values_the_device_would_refuse_are_refused_in_words(devices):
    fields = form_fields(PROTOCOLS["knee_ankle_assist"], devices["knee_ankle"])
    shown = shown_defaults(fields)
    by_name = {f.spec.name: f for f in fields}
    with pytest.raises(FormError) as refused:
        checked_settings(fields, {**shown, "low_deg": 90.0, "high_deg": 80.0})
    message = str(refused.value)
    assert "must be smaller than" in message and "low_deg" not in message
    assert by_name["low_deg"].label in message
    with pytest.raises(FormError) as refused:
        checked_settings(fields, {**shown, "high_deg": 150.0})
    assert "outside what this device accepts" in str(refused.value)
    assert f"{by_name['high_deg'].maximum:g} °" not in str(refused.value)  # "100°", not "100 °"
    with pytest.raises(FormError):
        checked_settings(fields, {**shown, "reps": 2.5})


def test_a_spanish_form_shows_spanish_choices_and_starts_with_the_protocols_values(devices):
    fields = form_fields(PROTOCOLS["isokinetic"], devices["knee_ankle"], "es")
    by_name = {f.spec.name: f for f in fields}
    assert by_name["direction"].shown("extension") == "extensión"
    assert set(by_name["joint"].choice_labels) == {"rodilla", "tobillo"}
    settings = checked_settings(fields, shown_defaults(fields))
    assert settings["direction"] == "extension" and settings["joint"] == "knee"
    with pytest.raises(FormError) as refused:
        checked_settings(fields, {**shown_defaults(fields), "low_deg": 90.0, "high_deg": 80.0})
    assert "debe ser menor que" in str(refused.value)
