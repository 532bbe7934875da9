"""The message catalogue: every message in every language, with the same fields."""

from __future__ import annotations

import pytest

from twin import i18n


@pytest.mark.parametrize("key", sorted(i18n.CATALOGUE))
def test_every_message_is_in_every_language_with_the_same_fields(key):
    messages = i18n.CATALOGUE[key]
    assert set(messages) == set(i18n.LANGUAGES), key
    english = i18n.placeholders(messages["en"])
    for lang, message in messages.items():
        assert message.strip(), (key, lang)
        assert i18n.placeholders(message) == english, (key, lang)


def test_text_fills_in_the_fields_and_refuses_unknown_keys():
    assert i18n.text("es", "screen.reps", done=3, total=10) == "Repetición 3 de 10"
    assert i18n.text("en", "screen.reps", done=3, total=10) == "Repetition 3 of 10"
    assert i18n.text("fr", "estop") == "EMERGENCY STOP"  # unknown language: English
    with pytest.raises(KeyError):
        i18n.text("en", "no.such.key")


def test_every_state_and_notice_kind_the_console_shows_has_both_languages():
    from server.backend import DeviceState, SessionState
    from sessions.store import SEXES, SIDES
    from twin.notifications import NOTIFY

    keys = {f"state.{s.label}" for s in (*DeviceState, *SessionState)}
    keys |= {f"notice.{kind}" for kind in (*NOTIFY, "connection")}
    keys |= {f"sex.{s}" for s in SEXES} | {f"side.{s}" for s in SIDES}
    missing = sorted(k for k in keys if k not in i18n.CATALOGUE)
    assert not missing, missing
    spanish = {k: i18n.text("es", k) for k in keys}
    assert all(spanish[k] != i18n.text("en", k) for k in keys), \
        [k for k in keys if spanish[k] == i18n.text("en", k)]


def test_every_joint_of_the_registry_has_its_plain_name_in_both_languages():
    from fmus.devices import DEVICES

    joints = {j for d in DEVICES.values() for j in d.joints}
    assert all(f"joint.{j}" in i18n.CATALOGUE for j in joints), joints


def test_every_protocol_its_parameters_and_their_choices_have_their_spanish():
    from sessions.protocols import PROTOCOLS
    from twin.labels import choice_label, description, parameter_label, protocol_title

    for name, cls in PROTOCOLS.items():
        assert protocol_title(name, "es") != cls.title, name
        labels = [parameter_label(spec, lang="es") for spec in cls.PARAMETERS]
        for spec, label in zip(cls.PARAMETERS, labels, strict=True):
            assert description(spec, "es"), (name, spec.name)
            # a label, not a sentence (as long as the English ones may be, before the unit)
            assert len(label.split(" (")[0]) <= 40, label
            for choice in spec.choices or ():
                assert choice_label(choice, "es"), choice
    # none kept for a description no protocol has any more (it changed: its Spanish too)
    described = {spec.description for cls in PROTOCOLS.values() for spec in cls.PARAMETERS}
    assert set(i18n.PARAMETERS_ES) <= described, set(i18n.PARAMETERS_ES) - described
    # the Spanish keeps the shape the labels are made from: unit after the label
    from sessions.protocols.base import ParameterSpec

    spec = ParameterSpec("low_deg", "deg", 20.0, "range of motion, extended end")
    assert parameter_label(spec, lang="es") == "rango de movimiento (°)"
    assert parameter_label(spec, detailed=True, lang="es") == \
        "rango de movimiento, extremo extendido (°)"


def test_every_metric_offered_by_name_has_its_spanish_name():
    from twin.metric_names import NAMES, metric_label

    assert set(i18n.METRIC_NAMES_ES) == set(NAMES)
    assert metric_label("rom_elbow", "elbow", "es")[0] == "Rango de movimiento, codo (°)"
    assert metric_label("rom_elbow", "elbow")[0] == "Range of motion, elbow (°)"


@pytest.mark.parametrize(("english", "spanish"), [
    ("live, 99.8 % of samples delivered, 2 gaps, last state 14 ms ago",
     "en vivo, 99.8 % de las muestras recibidas, 2 huecos, último estado hace 14 ms"),
    ("in-process", "en el proceso"),
    ("at least 3.9 N.m (device limit)", "al menos 3.9 N.m (límite del dispositivo)"),
    ("stopped by the console (console browser 3) (phase rest, repetition 2; 1 of 5 "
     "repetitions done)",
     "detenida por la consola (navegador 3) (fase descanso, repetición 2; 1 de 5 "
     "repeticiones hechas)"),
    ("session completed: Elbow assist: 5 repetitions done",
     "sesión completada: Asistencia de codo: 5 repeticiones hechas"),
    ("Elbow assist started", "Asistencia de codo: iniciada"),
    ("el-1a2b is in emergency stop: clear it first",
     "el-1a2b está en paro de emergencia: libérelo primero"),
    # a stalled machine's silence (server/receiver.py), met by the Spanish walk test
    ("no state for 506 ms (timeout 500 ms; this server itself stalled 17 ms more)",
     "sin estado durante 506 ms (límite 500 ms; este servidor mismo se detuvo 17 ms más)"),
    ("no state for 612 ms (timeout 500 ms)", "sin estado durante 612 ms (límite 500 ms)"),
    ("state received again after silence", "estado recibido de nuevo tras el silencio"),
    # assist-as-needed's refusals (sessions/assist_as_needed.py), shown by the Preview tab
    ("the bounds of k_g of elbow must satisfy 0 <= minimum <= maximum <= 100 % (the elbow "
     "device's), not 90-80 %",
     "los límites de k_g de elbow deben cumplir 0 <= mínimo <= máximo <= 100 % (los del "
     "dispositivo elbow), no 90-80 %"),
    ("k_g of knee is 50 %, outside the bounds 60-80 %: set it within them first",
     "k_g de knee es 50 %, fuera de los límites 60-80 %: fíjelo dentro de ellos primero"),
    ("Continuous passive motion has no k_g to adapt",
     "Movilización pasiva continua no tiene k_g que adaptar"),
])
def test_the_servers_messages_are_shown_in_spanish(english, spanish):
    assert i18n.server_text("es", english) == spanish
    assert i18n.server_text("en", english) == english  # the record's own words
