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
