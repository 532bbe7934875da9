"""The console's words in English and Spanish (the source documents come from Mexican
clinics), chosen per browser.

    text(lang, key, **fields) ─▶ the message in that language, its {fields} filled in

Every message has both languages side by side, so a missing translation is a test failure
(tests/test_i18n.py), not a silent English word on a Spanish screen. Keys name what the
text is for, grouped by the screen that shows it ("patient.height_m", "screen.reps").
Units stay SI in both languages; numbers are formatted by the caller.
"""

from __future__ import annotations

import string

LANGUAGES = {"en": "English", "es": "Español"}
DEFAULT_LANGUAGE = "en"

# key → {language → message}
CATALOGUE: dict[str, dict[str, str]] = {
    # the language chooser itself says both, so either reader finds it
    "language": {"en": "Language / Idioma", "es": "Idioma / Language"},
    "estop": {"en": "EMERGENCY STOP", "es": "PARO DE EMERGENCIA"},
    "estop.hint": {"en": "Holds every device at once (key: Escape)",
                   "es": "Detiene todos los dispositivos a la vez (tecla: Escape)"},
    # the patient screen (twin/patient_screen, console-views)
    "screen.target": {"en": "Target", "es": "Objetivo"},
    "screen.angle": {"en": "Your angle", "es": "Tu ángulo"},
    "screen.reps": {"en": "Repetition {done} of {total}", "es": "Repetición {done} de {total}"},
    "screen.effort": {"en": "Effort asked: {share} %", "es": "Esfuerzo pedido: {share} %"},
    "screen.encourage.good": {"en": "Well done, keep going!", "es": "¡Muy bien, sigue así!"},
    "screen.encourage.push": {"en": "A little further", "es": "Un poco más"},
    "screen.rest": {"en": "Rest", "es": "Descansa"},
    "screen.waiting": {"en": "Waiting for the session to start",
                       "es": "Esperando que empiece la sesión"},
    "screen.done": {"en": "Well done! The session is over", "es": "¡Muy bien! Terminó la sesión"},
}


def text(lang: str, key: str, **fields: object) -> str:
    """The message `key` in `lang` (English where `lang` is not one of LANGUAGES).
    KeyError for a key that is not in the catalogue: a typo must not reach a screen."""
    messages = CATALOGUE[key]
    message = messages.get(lang, messages[DEFAULT_LANGUAGE])
    return message.format(**fields) if fields else message


def placeholders(message: str) -> set[str]:
    """The {fields} a message fills in (both languages must fill in the same ones)."""
    return {name for _, name, _, _ in string.Formatter().parse(message) if name}
