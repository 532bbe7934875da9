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
