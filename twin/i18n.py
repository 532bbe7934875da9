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
    "estop.command": {"en": "Emergency stop", "es": "Paro de emergencia"},
    "clear": {"en": "Clear emergency stop", "es": "Liberar paro de emergencia"},
    "banner.title": {"en": "Devices held", "es": "Dispositivos detenidos"},
    "banner.how": {"en": "To release one: select it (Device tab) and press **Clear "
                         "emergency stop** below.",
                   "es": "Para liberar uno: selecciónelo (pestaña Dispositivo) y pulse "
                         "**Liberar paro de emergencia** abajo."},
    # the console's panels
    "tab.safety": {"en": "Safety", "es": "Seguridad"},
    "tab.patient": {"en": "Patient", "es": "Paciente"},
    "tab.device": {"en": "Device", "es": "Dispositivo"},
    "tab.protocol": {"en": "Protocol", "es": "Protocolo"},
    "tab.assist": {"en": "Assist & range", "es": "Asistencia y rango"},
    "tab.events": {"en": "Events", "es": "Eventos"},
    "tab.history": {"en": "History", "es": "Historial"},
    "tab.plots": {"en": "Live plots", "es": "Gráficas en vivo"},
    "run": {"en": "Run", "es": "Sesión"},
    "run.start": {"en": "Start session", "es": "Iniciar sesión"},
    "run.pause": {"en": "Pause", "es": "Pausar"},
    "run.resume": {"en": "Resume", "es": "Reanudar"},
    "run.stop": {"en": "Stop session", "es": "Terminar sesión"},
    "starting": {"en": "Starting…", "es": "Iniciando…"},
    "patient": {"en": "Patient", "es": "Paciente"},
    "patient.show_names": {"en": "Show names", "es": "Mostrar nombres"},
    "patient.show_names.hint": {"en": "Names are shown only while ticked, and only in this "
                                      "browser",
                                "es": "Los nombres se muestran solo mientras esté marcado, y "
                                      "solo en este navegador"},
    "patient.new": {"en": "New patient", "es": "Nuevo paciente"},
    "patient.code": {"en": "Code (pseudonym)", "es": "Código (seudónimo)"},
    "patient.name": {"en": "Display name (optional)", "es": "Nombre visible (opcional)"},
    "patient.mass": {"en": "Body mass (kg)", "es": "Masa corporal (kg)"},
    "patient.height": {"en": "Height (m)", "es": "Estatura (m)"},
    "patient.sex": {"en": "Sex", "es": "Sexo"},
    "patient.side": {"en": "Affected side", "es": "Lado afectado"},
    "patient.notes": {"en": "Notes", "es": "Notas"},
    "patient.create": {"en": "Create patient", "es": "Crear paciente"},
    "patient.none": {"en": "_No patient yet: create one below._",
                     "es": "_Aún no hay pacientes: cree uno abajo._"},
    "device": {"en": "Device", "es": "Dispositivo"},
    "protocol": {"en": "Protocol", "es": "Protocolo"},
    "protocol.parameters": {"en": "Parameters", "es": "Parámetros"},
    "protocol.locked": {"en": "_Locked while the session runs: these are the settings of "
                              "the next session._",
                        "es": "_Bloqueado mientras corre la sesión: son los ajustes de la "
                              "próxima sesión._"},
    "assist.idle": {"en": "_Start a session to adjust assist and range._",
                    "es": "_Inicie una sesión para ajustar la asistencia y el rango._"},
    "assist.kg.hint": {"en": "share of the static torque the device carries; a drag is "
                             "felt at once and logged as one change",
                       "es": "parte del par estático que carga el dispositivo; un arrastre "
                             "se siente al momento y se registra como un solo cambio"},
    "assist.kg.typed": {"en": "k_g {joint}, typed (%)", "es": "k_g {joint}, escrito (%)"},
    "assist.kg.typed.hint": {"en": "0–100 %; sent once, when you press Set typed k_g",
                             "es": "0–100 %; se envía una vez, al pulsar Aplicar k_g "
                                   "escrito"},
    "assist.kg.commit": {"en": "Set typed k_g", "es": "Aplicar k_g escrito"},
    "assist.kg.bounds": {"en": "k_g {value} % is not possible: type a share between 0 and "
                               "100 %",
                         "es": "k_g {value} % no es posible: escriba un porcentaje entre 0 "
                               "y 100 %"},
    "assist.range": {"en": "Range {joint} (°)", "es": "Rango {joint} (°)"},
    "assist.range.hint": {"en": "allowed range; the device's mechanical range is "
                                "{low}°–{high}°",
                          "es": "rango permitido; el rango mecánico del dispositivo es "
                                "{low}°–{high}°"},
    "assist.confirmed": {"en": "Confirmed by the device:", "es": "Confirmado por el "
                                                                "dispositivo:"},
    "assist.confirmed.joint": {"en": "{joint}: k_g {gain} %, range {low}°–{high}°",
                               "es": "{joint}: k_g {gain} %, rango {low}°–{high}°"},
    "assist.not_changed": {"en": "Assist not changed", "es": "Asistencia sin cambio"},
    "range.not_changed": {"en": "Range not changed", "es": "Rango sin cambio"},
    "range.changed": {"en": "Range changed", "es": "Rango cambiado"},
    "history.pick": {"en": "_Pick a patient._", "es": "_Elija un paciente._"},
    "history.metric": {"en": "Metric", "es": "Métrica"},
    "history.export_session": {"en": "Session to export", "es": "Sesión a exportar"},
    "history.telemetry_csv": {"en": "Telemetry CSV", "es": "Telemetría CSV"},
    "history.metrics_csv": {"en": "Metrics CSV", "es": "Métricas CSV"},
    "history.patient_csv": {"en": "Patient history CSV", "es": "Historial del paciente CSV"},
    "tab.assessments": {"en": "Assessments", "es": "Evaluaciones"},
    "assessment": {"en": "Assessment", "es": "Evaluación"},
    "assessment.start": {"en": "Start assessment", "es": "Iniciar evaluación"},
    "assessment.next": {"en": "_Start runs **{title}** for **{patient}**: {values}_",
                        "es": "_Al iniciar: **{title}** para **{patient}**: {values}_"},
    "assessment.no_patient": {"en": "no patient chosen", "es": "ningún paciente elegido"},
    "assessment.session": {"en": "Assessment session", "es": "Sesión de evaluación"},
    "assessment.none": {"en": "_No assessment of this patient yet._",
                        "es": "_Aún no hay evaluaciones de este paciente._"},
    "assessment.report": {"en": "Session report (PDF)", "es": "Informe de la sesión (PDF)"},
    "assessment.progress": {"en": "Progress report (PDF)", "es": "Informe de progreso (PDF)"},
    "events.none": {"en": "_No events yet._", "es": "_Aún no hay eventos._"},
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
