"""The console's words in English and Spanish (the source documents come from Mexican
clinics), chosen per browser.

    text(lang, key, **fields) ─▶ the message in that language, its {fields} filled in

Every message has both languages side by side, so a missing translation is a test failure
(tests/test_i18n.py), not a silent English word on a Spanish screen. Keys name what the
text is for, grouped by the screen that shows it ("patient.height_m", "screen.reps").
Units stay SI in both languages; numbers are formatted by the caller.
"""

from __future__ import annotations

import re
import string
from typing import Any

from fmus.devices import DEVICES
from sessions.protocols import PROTOCOLS
from sessions.review import BASELINE_RULE, KG_TOLERANCE, RANGE_TOLERANCE_DEG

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
    "patient.mass.hint": {"en": "kilograms, {low}–{high}", "es": "kilogramos, {low}–{high}"},
    "patient.height.hint": {"en": "metres, {low}–{high}", "es": "metros, {low}–{high}"},
    "sex.male": {"en": "male", "es": "masculino"},
    "sex.female": {"en": "female", "es": "femenino"},
    "side.left": {"en": "left", "es": "izquierdo"},
    "side.right": {"en": "right", "es": "derecho"},
    "side.none": {"en": "none", "es": "ninguno"},
    "patient.info": {"en": "**{code}**: {mass} kg, {height} m, {sex}, affected side {side}",
                     "es": "**{code}**: {mass} kg, {height} m, {sex}, lado afectado {side}"},
    "patient.names.none": {"en": "_No patient has a display name._",
                           "es": "_Ningún paciente tiene nombre visible._"},
    "patient.names.code": {"en": "code", "es": "código"},
    "patient.names.name": {"en": "name", "es": "nombre"},
    "patient.show_archived": {"en": "Show archived patients",
                              "es": "Mostrar pacientes archivados"},
    "patient.show_archived.hint": {"en": "Archived patients keep their sessions; tick to "
                                         "choose one and review them",
                                   "es": "Los pacientes archivados conservan sus sesiones; "
                                         "marque para elegir uno y revisarlas"},
    "patient.archived_label": {"en": "{code} (archived)", "es": "{code} (archivado)"},
    "patient.archived_since": {"en": "_Archived since {when}: sessions can be reviewed, none "
                                     "started._",
                               "es": "_Archivado desde {when}: sus sesiones se pueden "
                                     "revisar, no se inician nuevas._"},
    "patient.edit": {"en": "Edit this patient", "es": "Editar este paciente"},
    "patient.save": {"en": "Save changes", "es": "Guardar cambios"},
    "patient.archive": {"en": "Archive patient", "es": "Archivar paciente"},
    "patient.restore": {"en": "Restore patient", "es": "Restaurar paciente"},
    "patient.not_created": {"en": "Patient not created", "es": "Paciente no creado"},
    "patient.created": {"en": "Patient created", "es": "Paciente creado"},
    "patient.created.body": {"en": "{code} is now the selected patient",
                             "es": "{code} es ahora el paciente seleccionado"},
    "patient.not_saved": {"en": "Patient not changed", "es": "Paciente sin cambios"},
    "patient.saved": {"en": "Patient saved", "es": "Paciente guardado"},
    "patient.saved.body": {"en": "the file of {code} was changed (see its changes below)",
                           "es": "se modificó el expediente de {code} (vea sus cambios "
                                 "abajo)"},
    "patient.archived": {"en": "Patient archived", "es": "Paciente archivado"},
    "patient.archived.body": {"en": "{code} is archived; their sessions stay",
                              "es": "{code} quedó archivado; sus sesiones se conservan"},
    "patient.restored": {"en": "Patient restored", "es": "Paciente restaurado"},
    "patient.restored.body": {"en": "{code} can start sessions again",
                              "es": "{code} puede volver a iniciar sesiones"},
    "patient.bad.mass": {"en": "Body mass (kg): {value} kg is not possible; enter the body "
                               "mass in kilograms, between {low} and {high}",
                         "es": "Masa corporal (kg): {value} kg no es posible; escriba la masa "
                               "corporal en kilogramos, entre {low} y {high}"},
    "patient.bad.height": {"en": "Height (m): {value} m is not possible; enter the height in "
                                 "metres, between {low} and {high}",
                           "es": "Estatura (m): {value} m no es posible; escriba la estatura "
                                 "en metros, entre {low} y {high}"},
    "patient.bad.height.cm": {"en": " (for {cm} cm type {m})",
                              "es": " (para {cm} cm escriba {m})"},
    "patient.bad.code": {"en": "Code (pseudonym): enter 1 to {max_code} letters, digits, "
                               "'.', '_' or '-', without spaces",
                         "es": "Código (seudónimo): escriba de 1 a {max_code} letras, "
                               "dígitos, '.', '_' o '-', sin espacios"},
    "patient.bad.display_name": {"en": "Display name: at most {max_name} characters, on one "
                                       "line",
                                 "es": "Nombre visible: como máximo {max_name} caracteres, "
                                       "en una línea"},
    "patient.bad.notes": {"en": "Notes: at most {max_notes} characters of plain text",
                          "es": "Notas: como máximo {max_notes} caracteres de texto simple"},
    "patient.bad.code_taken": {"en": "Code (pseudonym): patient {code} already has this code; "
                                     "choose another",
                               "es": "Código (seudónimo): el paciente {code} ya tiene este "
                                     "código; elija otro"},
    "patient.bad.name_taken": {"en": "Display name: patient {code} already has this name; add "
                                     "something that tells them apart",
                               "es": "Nombre visible: el paciente {code} ya tiene este nombre; "
                                     "agregue algo que los distinga"},
    "audit.title": {"en": "Changes to this file", "es": "Cambios en este expediente"},
    "audit.none": {"en": "_No changes since the file was created._",
                   "es": "_Sin cambios desde que se creó el expediente._"},
    "audit.when": {"en": "when", "es": "cuándo"},
    "audit.who": {"en": "who", "es": "quién"},
    "audit.what": {"en": "what", "es": "qué"},
    "audit.changed": {"en": "{field}: {old} → {new}", "es": "{field}: {old} → {new}"},
    "audit.archived": {"en": "archived", "es": "archivado"},
    "audit.restored": {"en": "restored", "es": "restaurado"},
    "field.code": {"en": "Code (pseudonym)", "es": "Código (seudónimo)"},
    "field.display_name": {"en": "Display name", "es": "Nombre visible"},
    "field.body_mass_kg": {"en": "Body mass (kg)", "es": "Masa corporal (kg)"},
    "field.height_m": {"en": "Height (m)", "es": "Estatura (m)"},
    "field.sex": {"en": "Sex", "es": "Sexo"},
    "field.affected_side": {"en": "Affected side", "es": "Lado afectado"},
    "field.notes": {"en": "Notes", "es": "Notas"},
    "patient.none": {"en": "_No patient yet: create one below._",
                     "es": "_Aún no hay pacientes: cree uno abajo._"},
    "device": {"en": "Device", "es": "Dispositivo"},
    "protocol": {"en": "Protocol", "es": "Protocolo"},
    "protocol.parameters": {"en": "Parameters", "es": "Parámetros"},
    "protocol.locked": {"en": "_Locked while the session runs: these are the settings of "
                              "the next session._",
                        "es": "_Bloqueado mientras corre la sesión: son los ajustes de la "
                              "próxima sesión._"},
    "protocol.none_runs": {"en": "_No protocol runs on the {kind} device yet._",
                           "es": "_Aún no hay protocolo para el dispositivo {kind}._"},
    "form.accepts": {"en": "; this device accepts {low} to {high}{unit}",
                     "es": "; este dispositivo acepta de {low} a {high}{unit}"},
    "form.choose": {"en": "{label}: choose one of {choices}",
                    "es": "{label}: elija una de estas opciones: {choices}"},
    "form.whole": {"en": "{label}: a whole number, please (not {value})",
                   "es": "{label}: un número entero, por favor (no {value})"},
    "form.outside": {"en": "{label}: {value} is outside what this device accepts, {low} to "
                           "{high}{unit}",
                     "es": "{label}: {value} está fuera de lo que acepta este dispositivo, "
                           "de {low} a {high}{unit}"},
    "form.order": {"en": "{low} must be smaller than {high}",
                   "es": "{low} debe ser menor que {high}"},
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
    # the Preview tab (twin/preview_panel.py) and assist-as-needed
    "tab.preview": {"en": "Preview", "es": "Vista previa"},
    "preview.idle": {"en": "_Preview a change before you make it: the twin runs the next "
                           "repetitions with the patient's fitted model._",
                     "es": "_Vea un cambio antes de hacerlo: el gemelo simula las próximas "
                           "repeticiones con el modelo ajustado del paciente._"},
    "preview.kg": {"en": "k_g (%)", "es": "k_g (%)"},
    "preview.low": {"en": "Range low (°)", "es": "Rango inferior (°)"},
    "preview.high": {"en": "Range high (°)", "es": "Rango superior (°)"},
    "preview.period": {"en": "Speed: period (s)", "es": "Velocidad: periodo (s)"},
    "preview.reps": {"en": "Repetitions to preview", "es": "Repeticiones a simular"},
    "preview.run": {"en": "Preview", "es": "Vista previa"},
    "preview.apply": {"en": "Apply", "es": "Aplicar"},
    "preview.running": {"en": "_Simulating…_", "es": "_Simulando…_"},
    "preview.no_source": {"en": "_Nothing to preview: choose a patient with a session on "
                                "this device, or start one._",
                          "es": "_Nada que simular: elija un paciente con una sesión en este "
                                "dispositivo, o inicie una._"},
    "preview.failed": {"en": "Preview not possible", "es": "Vista previa no posible"},
    "preview.not_applied": {"en": "Not applied", "es": "No aplicado"},
    "preview.speed_next": {"en": "a speed or repetition count is a protocol setting: set it "
                                 "in the Protocol tab for the next session",
                           "es": "la velocidad o las repeticiones son ajustes del protocolo: "
                                 "fíjelos en la pestaña Protocolo para la próxima sesión"},
    "preview.header": {"en": "**Preview** of {changed} (fitted model v{version}):",
                       "es": "**Vista previa** de {changed} (modelo ajustado v{version}):"},
    "preview.header.protocol": {"en": "**Preview** of {protocol} at {origin}, with "
                                      "{changed} (fitted model v{version}):",
                                "es": "**Vista previa** de {protocol} con {origin}, con "
                                      "{changed} (modelo ajustado v{version}):"},
    "preview.origin.plan": {"en": "the patient's plan", "es": "el plan del paciente"},
    "preview.origin.defaults": {"en": "its defaults", "es": "sus valores por defecto"},
    "preview.protocol": {"en": "Protocol to preview", "es": "Protocolo a simular"},
    "preview.protocol.same": {"en": "the session's", "es": "el de la sesión"},
    "preview.protocol.hint": {"en": "another protocol: at the patient's plan of it, or its "
                                    "defaults; it is started as the next session",
                              "es": "otro protocolo: con el plan del paciente, o sus valores "
                                    "por defecto; se inicia como la próxima sesión"},
    "preview.protocol_next": {"en": "another protocol is the next session's: start it from "
                                    "the Protocol tab",
                              "es": "otro protocolo es el de la próxima sesión: inícielo desde "
                                    "la pestaña Protocolo"},
    "preview.nothing_changed": {"en": "the settings in force",
                                "es": "los ajustes vigentes"},
    "preview.current": {"en": "current settings", "es": "ajustes actuales"},
    "preview.predicted": {"en": "predicted", "es": "previsto"},
    "preview.actual": {"en": "actual ({n} rep.)", "es": "real ({n} rep.)"},
    "preview.events": {"en": "Safety events predicted: {events}",
                       "es": "Eventos de seguridad previstos: {events}"},
    "preview.no_events": {"en": "none", "es": "ninguno"},
    "preview.outcome": {"en": "**Predicted outcome: {outcome}**: {reason}",
                        "es": "**Resultado previsto: {outcome}**: {reason}"},
    "preview.metric.effort_share": {"en": "effort share", "es": "parte del esfuerzo"},
    "preview.metric.rom": {"en": "range reached", "es": "rango alcanzado"},
    "preview.metric.peak_human_torque": {"en": "peak patient torque",
                                         "es": "par máximo del paciente"},
    "preview.metric.peak_device_torque": {"en": "peak device torque",
                                          "es": "par máximo del dispositivo"},
    "preview.no_fit": {"en": "_No fitted model of this patient on this device yet: run "
                             "`exotwin identify`._",
                       "es": "_Aún no hay modelo ajustado de este paciente en este "
                             "dispositivo: ejecute `exotwin identify`._"},
    "preview.fit.first": {"en": "**Fitted model v{version}**, the first: nothing to compare "
                                "yet ((?): not determined by the sessions).",
                          "es": "**Modelo ajustado v{version}**, el primero: aún nada que "
                                "comparar ((?): no determinado por las sesiones)."},
    "preview.fit.since": {"en": "**What changed since the last fit** (v{old} → v{new}; "
                                "(?): not determined by the sessions):",
                          "es": "**Qué cambió desde el último ajuste** (v{old} → v{new}; "
                                "(?): no determinado por las sesiones):"},
    "preview.fit.before": {"en": "before", "es": "antes"},
    "preview.fit.now": {"en": "now", "es": "ahora"},
    "preview.fit.changed": {"en": "changed", "es": "cambió"},
    "aan": {"en": "Assist-as-needed", "es": "Asistencia según necesidad"},
    "aan.on": {"en": "Assist-as-needed on", "es": "Asistencia según necesidad activa"},
    "aan.on.hint": {"en": "after each repetition k_g moves toward the target, within the "
                          "bounds; your own change of k_g pauses it",
                    "es": "tras cada repetición k_g se acerca al objetivo, dentro de los "
                          "límites; su propio cambio de k_g la pausa"},
    "aan.target": {"en": "Target", "es": "Objetivo"},
    "aan.target.range": {"en": "range reached (%)", "es": "rango alcanzado (%)"},
    "aan.target.effort_share": {"en": "effort share (0–1)", "es": "parte del esfuerzo (0–1)"},
    "aan.target.tracking_error": {"en": "tracking error (° RMS)",
                                  "es": "error de seguimiento (° RMS)"},
    "aan.value": {"en": "Target value", "es": "Valor objetivo"},
    "aan.value.hint": {"en": "in the target's unit", "es": "en la unidad del objetivo"},
    "aan.bounds": {"en": "Bounds of k_g per joint (the device takes {low}–{high} %)",
                   "es": "Límites de k_g por articulación (el dispositivo admite "
                         "{low}–{high} %)"},
    "aan.min": {"en": "Lowest k_g, {joint} (%)", "es": "k_g mínimo, {joint} (%)"},
    "aan.max": {"en": "Highest k_g, {joint} (%)", "es": "k_g máximo, {joint} (%)"},
    "aan.step": {"en": "Largest change per repetition (%)",
                 "es": "Mayor cambio por repetición (%)"},
    "aan.window": {"en": "Repetitions averaged", "es": "Repeticiones promediadas"},
    "aan.off": {"en": "_Assist-as-needed is off._",
                "es": "_La asistencia según necesidad está inactiva._"},
    "aan.paused": {"en": "**Paused**: a therapist changed k_g. Tick it to switch it on again.",
                   "es": "**En pausa**: un terapeuta cambió k_g. Márquela para activarla de "
                         "nuevo."},
    "aan.running": {"en": "**On**: {settings}.", "es": "**Activa**: {settings}."},
    "aan.refused": {"en": "Assist-as-needed not switched",
                    "es": "Asistencia según necesidad sin cambio"},
    # states as the status line and the device table show them (server/backend.py's labels)
    "state.connecting": {"en": "connecting", "es": "conectando"},
    "state.offline": {"en": "offline", "es": "fuera de línea"},
    "state.preparing a session": {"en": "preparing a session", "es": "preparando una sesión"},
    "state.idle": {"en": "idle", "es": "en espera"},
    "state.idle (holding)": {"en": "idle (holding)", "es": "en espera (sosteniendo)"},
    "state.running": {"en": "running", "es": "en curso"},
    "state.paused": {"en": "paused", "es": "en pausa"},
    "state.stopped": {"en": "stopped", "es": "detenida"},
    "state.emergency stop": {"en": "emergency stop", "es": "paro de emergencia"},
    "state.safe stop": {"en": "safe stop", "es": "paro seguro"},
    "state.watchdog hold": {"en": "watchdog hold", "es": "retención por vigilancia"},
    "state.unknown": {"en": "unknown", "es": "desconocido"},
    "state.held: no data": {"en": "held: no data", "es": "retenida: sin datos"},
    "state.completed": {"en": "completed", "es": "completada"},
    "state.incomplete": {"en": "incomplete", "es": "incompleta"},
    "state.aborted": {"en": "aborted", "es": "abortada"},
    "status.no_device": {"en": "**No device yet.** Waiting for devices on the network…",
                         "es": "**Aún no hay dispositivo.** Esperando dispositivos en la "
                               "red…"},
    "status.session": {"en": "session **{id}** ({code}) · {title} · {state} · repetition "
                             "{rep}{of} · phase **{phase}** · {time} s",
                       "es": "sesión **{id}** ({code}) · {title} · {state} · repetición "
                             "{rep}{of} · fase **{phase}** · {time} s"},
    "status.patient": {"en": "patient **{code}**", "es": "paciente **{code}**"},
    "status.last": {"en": "last session {id}: **{state}**{reason}",
                    "es": "última sesión {id}: **{state}**{reason}"},
    "status.com": {"en": "CoM {x} cm forward of the ankle, {y} cm up",
                   "es": "CdM {x} cm por delante del tobillo, {y} cm de altura"},
    # the test reads "view N fps": the rate's words stay after the number in both
    "status.rate": {"en": "view {fps} fps (poses sent to this browser per second, measured)",
                    "es": "vista {fps} fps (posturas enviadas a este navegador por segundo, "
                          "medidas)"},
    "devices.header": {"en": "| device | kind | state | connection | session |",
                       "es": "| dispositivo | tipo | estado | conexión | sesión |"},
    "devices.none": {"en": "_No device found yet._", "es": "_Aún no se encontró ningún "
                                                         "dispositivo._"},
    "devices.failed": {"en": "**{id} failed**: {reason}.", "es": "**{id} falló**: {reason}."},
    "run.a_device": {"en": "a device", "es": "un dispositivo"},
    "run.a_patient": {"en": "a patient", "es": "un paciente"},
    "run.a_protocol": {"en": "a protocol", "es": "un protocolo"},
    "run.starting.body": {"en": "{title} for {code} on {device}",
                          "es": "{title} para {code} en {device}"},
    "run.stopped.body": {"en": "session {id} is saved with its metrics",
                         "es": "la sesión {id} quedó guardada con sus métricas"},
    "run.action.pause": {"en": "Pause", "es": "Pausa"},
    "run.action.resume": {"en": "Resume", "es": "Reanudación"},
    "run.action.stop": {"en": "Stop", "es": "Término"},
    "run.not_started": {"en": "Session not started", "es": "Sesión no iniciada"},
    "run.choose_first": {"en": "Choose {what} first.", "es": "Elija primero: {what}."},
    "run.correct": {"en": "Please correct: {problem}", "es": "Corrija por favor: {problem}"},
    "run.starting": {"en": "Starting…", "es": "Iniciando…"},
    "run.stopped": {"en": "Session stopped", "es": "Sesión terminada"},
    "run.refused": {"en": "{action} refused", "es": "{action}: rechazado"},
    "run.not_done": {"en": "{action} not done", "es": "{action}: no realizado"},
    "estop.pressed": {"en": "EMERGENCY STOP pressed", "es": "PARO DE EMERGENCIA pulsado"},
    "estop.holding": {"en": "holding", "es": "detenido"},
    "estop.not_confirmed": {"en": "NOT CONFIRMED — {why}", "es": "NO CONFIRMADO — {why}"},
    "estop.confirmed": {"en": " (confirmed in {ms} ms)", "es": " (confirmado en {ms} ms)"},
    "estop.no_device": {"en": "no device is connected", "es": "no hay ningún dispositivo "
                                                            "conectado"},
    "estop.also_held": {"en": "**also held:** {devices} — select each device to clear it",
                        "es": "**también detenidos:** {devices} — seleccione cada "
                              "dispositivo para liberarlo"},
    "clear.done": {"en": "{id} cleared", "es": "{id} liberado"},
    "clear.still_held": {"en": "still held: {devices}; select each device to clear it",
                         "es": "siguen detenidos: {devices}; seleccione cada dispositivo "
                               "para liberarlo"},
    "devices.no_stderr": {"en": "(nothing on stderr)", "es": "(nada en stderr)"},
    "launch.starting": {"en": "starting", "es": "arrancando"},
    "launch.ready": {"en": "ready", "es": "listo"},
    "launch.failed": {"en": "failed", "es": "falló"},
    "clear.refused": {"en": "Clear refused", "es": "Liberación rechazada"},
    "clear.not_done": {"en": "Clear not done", "es": "Liberación no realizada"},
    "history.open": {"en": "Open the full history", "es": "Abrir el historial completo"},
    "history.open.hint": {"en": "Sessions, trends and two sessions compared, full width (this "
                                "browser)",
                          "es": "Sesiones, tendencias y dos sesiones comparadas, a todo lo "
                                "ancho (este navegador)"},
    "history.sessions_of": {"en": "Sessions of {code}", "es": "Sesiones de {code}"},
    "history.started": {"en": "started", "es": "inicio"},
    "history.protocol": {"en": "protocol", "es": "protocolo"},
    "history.status": {"en": "status", "es": "estado"},
    "history.no_sessions": {"en": "No sessions yet", "es": "Aún no hay sesiones"},
    "history.no_metrics": {"en": "No sessions with metrics yet",
                           "es": "Aún no hay sesiones con métricas"},
    "history.nothing": {"en": "Nothing to export", "es": "Nada que exportar"},
    "history.nothing.body": {"en": "this patient has no session yet",
                             "es": "este paciente aún no tiene sesiones"},
    "history.export_failed": {"en": "Export failed", "es": "La exportación falló"},
    "history.short.repetitions": {"en": "reps", "es": "repet."},
    "history.short.rom": {"en": "range", "es": "rango"},
    "history.short.effort_share": {"en": "human share", "es": "parte humana"},
    # the full-width history view (twin/history_view.py)
    "review.title": {"en": "### Sessions of {code}\n{n} sessions; times in this browser's "
                           "local time.",
                     "es": "### Sesiones de {code}\n{n} sesiones; horas en la hora local de "
                           "este navegador."},
    "review.close": {"en": "Close history", "es": "Cerrar historial"},
    "review.show_protocol": {"en": "Show protocol", "es": "Mostrar protocolo"},
    "review.show_outcome": {"en": "Show outcome", "es": "Mostrar resultado"},
    "review.all_protocols": {"en": "all protocols", "es": "todos los protocolos"},
    "review.all_outcomes": {"en": "all outcomes", "es": "todos los resultados"},
    "review.trend_of": {"en": "Trend of", "es": "Tendencia de"},
    "review.compare": {"en": "Compare session", "es": "Comparar la sesión"},
    "review.with": {"en": "with session", "es": "con la sesión"},
    "review.pick_two": {"en": "Pick two sessions to compare",
                        "es": "Elija dos sesiones para comparar"},
    "review.no_metric": {"en": "No metric to show", "es": "No hay métrica que mostrar"},
    "review.no_match": {"en": "_No session matches the filters._",
                        "es": "_Ninguna sesión coincide con los filtros._"},
    "review.header": {"en": "| # | started | protocol | device | k_g | range | outcome | "
                            "repetitions |",
                      "es": "| # | inicio | protocolo | dispositivo | k_g | rango | resultado | "
                            "repeticiones |"},
    "review.nothing_counted": {"en": "**{label}**: no completed session to count yet.",
                               "es": "**{label}**: aún no hay una sesión completada que "
                                     "contar."},
    "review.trend": {"en": "**{label}**: baseline {baseline} (session {id}, {day}), latest "
                           "{latest} — **{change} since baseline** over {counted} counted of "
                           "{total} sessions.",
                     "es": "**{label}**: línea base {baseline} (sesión {id}, {day}), última "
                           "{latest} — **{change} desde la línea base** con {counted} contadas "
                           "de {total} sesiones."},
    "review.counted": {"en": "counted", "es": "contadas"},
    "review.not_counted": {"en": "shown, not counted", "es": "mostradas, no contadas"},
    "review.point": {"en": "session {id}, {status}", "es": "sesión {id}, {status}"},
    "review.session": {"en": "session {id}", "es": "sesión {id}"},
    "review.baseline": {"en": "baseline: session {id}", "es": "línea base: sesión {id}"},
    "review.date_axis": {"en": "date (local time)", "es": "fecha (hora local)"},
    "review.angle": {"en": "Angle (°)", "es": "Ángulo (°)"},
    "review.torque": {"en": "Torque (N·m)", "es": "Par (N·m)"},
    "review.patient": {"en": "{title}: patient", "es": "{title}: paciente"},
    "review.device": {"en": "{title}: device", "es": "{title}: dispositivo"},
    "review.progress": {"en": "repetition (%)", "es": "repetición (%)"},
    # the baseline rule is sessions/review.py's (its tolerances filled in below)
    "review.baseline_rule": {"en": BASELINE_RULE, "es": (
        "Línea base: la primera sesión completada del mismo protocolo con ajustes "
        f"comparables (cada k_g a menos de {100 * KG_TOLERANCE:.0f} puntos porcentuales y "
        f"el rango a menos de {RANGE_TOLERANCE_DEG:.0f}° de los de la última sesión "
        "completada). Las sesiones no completadas o con otros ajustes se muestran pero no "
        "cuentan.")},
    "plots.angle": {"en": "Angle and setpoint (°)", "es": "Ángulo y consigna (°)"},
    "plots.torque": {"en": "Torque: human, device - - (N·m)",
                     "es": "Par: humano, dispositivo - - (N·m)"},
    "plots.series.angle": {"en": "{joint} angle", "es": "ángulo {joint}"},
    "plots.series.setpoint": {"en": "{joint} setpoint", "es": "consigna {joint}"},
    "plots.series.human": {"en": "{joint} human", "es": "{joint} humano"},
    "plots.series.device": {"en": "{joint} device", "es": "{joint} dispositivo"},
    "plots.series.share": {"en": "{joint} human share", "es": "{joint} parte humana"},
    "joint.elbow": {"en": "elbow", "es": "codo"},
    "joint.knee": {"en": "knee", "es": "rodilla"},
    "joint.ankle": {"en": "ankle", "es": "tobillo"},
    "joint.hip": {"en": "hip", "es": "cadera"},
    "plots.share": {"en": "Human effort share (%)", "es": "Parte del esfuerzo humano (%)"},
    "notice.session": {"en": "session {id}, ", "es": "sesión {id}, "},
    "notice.aborted": {"en": "Session aborted", "es": "Sesión abortada"},
    "notice.refused": {"en": "Refused", "es": "Rechazado"},
    "notice.watchdog": {"en": "Watchdog hold", "es": "Retención por vigilancia"},
    "notice.rom_clamp": {"en": "Range clamped", "es": "Rango limitado"},
    "notice.cleared": {"en": "Cleared", "es": "Liberado"},
    "notice.started": {"en": "Session started", "es": "Sesión iniciada"},
    "notice.finished": {"en": "Session ended", "es": "Sesión terminada"},
    "notice.paused": {"en": "Paused", "es": "En pausa"},
    "notice.resumed": {"en": "Resumed", "es": "Reanudada"},
    "notice.device": {"en": "Device", "es": "Dispositivo"},
    "notice.stopped": {"en": "Exercise stopped", "es": "Ejercicio detenido"},
    "notice.held": {"en": "Session held", "es": "Sesión retenida"},
    "notice.incomplete": {"en": "Exercise incomplete", "es": "Ejercicio incompleto"},
    "notice.error": {"en": "Session failed", "es": "La sesión falló"},
    "notice.implausible": {"en": "Value not stored", "es": "Valor no guardado"},
    "notice.connection": {"en": "Connection", "es": "Conexión"},
    "notice.assist_adapted": {"en": "Assist-as-needed changed k_g",
                              "es": "La asistencia según necesidad cambió k_g"},
    "notice.assist_as_needed": {"en": "Assist-as-needed", "es": "Asistencia según necesidad"},
    "twin.legend": {"en": "_Twin:_ skin = the patient; steel bars, **blue cuffs**, navy motors "
                          "= the exoskeleton. Arcs at the joints: **orange** the patient's "
                          "torque, **blue** the device's (sweep in proportion to the torque, "
                          "turning the way it turns the limb); **green** the allowed range, "
                          "**red** its limits.",
                    "es": "_Gemelo:_ piel = el paciente; barras de acero, **abrazaderas "
                          "azules**, motores azul marino = el exoesqueleto. Arcos en las "
                          "articulaciones: **naranja** el par del paciente, **azul** el del "
                          "dispositivo (su barrido es proporcional al par y gira como este "
                          "gira el miembro); **verde** el rango permitido, **rojo** sus "
                          "límites."},
    "camera": {"en": "Camera", "es": "Cámara"},
    "camera.side": {"en": "side", "es": "lateral"},
    "camera.front": {"en": "front", "es": "frontal"},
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
    "assessment.an_assessment": {"en": "an assessment", "es": "una evaluación"},
    "assessment.not_started": {"en": "Assessment not started", "es": "Evaluación no iniciada"},
    "assessment.no_results": {"en": "_No results: the assessment did not measure any._",
                              "es": "_Sin resultados: la evaluación no midió ninguno._"},
    "assessment.results_header": {"en": "| result | value | % of norm |",
                                  "es": "| resultado | valor | % de la norma |"},
    "assessment.no_report": {"en": "No report", "es": "Sin informe"},
    "assessment.none_yet": {"en": "this patient has no assessment yet",
                            "es": "este paciente aún no tiene evaluaciones"},
    "assessment.report_failed": {"en": "Report failed", "es": "El informe falló"},
    # a patient's plan of a protocol (twin/plans.py: the Protocol and Assessments tabs)
    "plan.save": {"en": "Save as the patient's plan", "es": "Guardar como plan del paciente"},
    "plan.saved": {"en": "Plan saved", "es": "Plan guardado"},
    "plan.saved.body": {
        "en": "{title} for {code}: their next session of it starts from these settings",
        "es": "{title} para {code}: su próxima sesión de este protocolo parte de estos valores"},
    "plan.not_saved": {"en": "Plan not saved", "es": "Plan no guardado"},
    "plan.from": {"en": "_The settings of the patient's plan of {saved}_",
                  "es": "_Los valores del plan del paciente del {saved}_"},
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

# The device registry's kinds and joints in Spanish; their English is the registry's own
# (fmus/devices.py), put into the catalogue below, so a new kind or joint without its
# Spanish fails the catalogue's test.
DEVICE_WORDS_ES = {
    "kind.knee_ankle": "rodilla–tobillo SEA", "kind.sit_to_stand": "de sentado a de pie",
    "kind.elbow": "asistencia de codo",
    "joint.knee_ankle.ankle": "tobillo (θ1, pierna)",
    "joint.knee_ankle.knee": "rodilla (θ2, muslo)",
    "joint.sit_to_stand.ankle": "tobillo", "joint.sit_to_stand.knee": "rodilla",
    "joint.sit_to_stand.hip": "cadera", "joint.elbow.elbow": "codo",
}
for _kind, _device in DEVICES.items():
    for _key, _english in ((f"kind.{_kind}", _device.label),
                           *((f"joint.{_kind}.{j}", _device.joint_label(j))
                             for j in _device.joints)):
        CATALOGUE[_key] = {"en": _english, "es": DEVICE_WORDS_ES.get(_key, "")}


# The clinical names of the metrics (twin/metric_names.py's NAMES) in Spanish
METRIC_NAMES_ES = {
    "effort_share": "Parte del esfuerzo del paciente", "rom": "Rango de movimiento",
    "peak_human_torque": "Par máximo del paciente", "mean_human_torque": "Par medio del "
                                                                          "paciente",
    "human_work": "Trabajo del paciente",
    "angle_at_peak_human_torque": "Ángulo del par máximo del paciente",
    "tracking_error_rms": "Error de seguimiento (RMS)",
    "cov_rom": "Variabilidad del rango entre repeticiones",
    "peak_device_torque": "Par máximo del dispositivo", "repetitions": "Repeticiones hechas",
    "duration": "Duración",
}
# The assessments' results and the other session metrics in Spanish (their English is
# sessions/assessments/result_text.py's QUANTITIES; METRIC_NAMES_ES has the rest), and
# the words a result's name is made of (twin/assessments_panel.py puts them together)
RESULT_NAMES_ES = {
    "peak_torque": "Par máximo", "at_least_peak_torque": "Par máximo",
    "peak_torque_per_kg": "Par máximo por kg de masa corporal",
    "time_to_peak": "Tiempo hasta el par máximo",
    "cv_peak_torque": "Coeficiente de variación de los máximos",
    "trials": "Contracciones hechas", "trials_not_held": "Contracciones no contadas",
    "trials_at_device_limit": "Contracciones en el límite del dispositivo",
    "angle_of_peak": "Ángulo del par máximo", "average_torque": "Par medio",
    "work": "Trabajo", "mean_power": "Potencia media",
    "flexion_extension_ratio": "Razón flexión/extensión de los máximos "
                               "(agonista/antagonista)",
    "passive_stiffness": "Rigidez pasiva", "passive_damping": "Amortiguamiento pasivo",
    "passive_neutral_angle": "Ángulo neutro pasivo",
    "residual_rms": "Lo que deja el ajuste pasivo (RMS)",
    "stretch_speed": "Velocidad de estiramiento", "catches": "Estiramientos con enganche",
    "catch_angle": "Ángulo de enganche",
    "catch_angle_fastest": "Ángulo de enganche en el estiramiento más rápido (Tardieu R1)",
    "reflex_detected": "Reflejo de estiramiento detectado (1 sí, 0 no)",
    "reflex_gain": "Ganancia del reflejo",
    "reflex_threshold_velocity": "Velocidad umbral del reflejo",
    "reflex_latency": "Latencia del reflejo",
    "passive_flexion_end": "Fin pasivo de la flexión",
    "passive_extension_end": "Fin pasivo de la extensión",
    "active_flexion_end": "Fin activo de la flexión",
    "active_extension_end": "Fin activo de la extensión",
    "passive_rom": "Rango de movimiento pasivo", "active_rom": "Rango de movimiento activo",
    "eccentric_work": "Trabajo excéntrico", "eccentric_power": "Potencia excéntrica",
    "seat_off_time": "Momento de despegue del asiento (desde el inicio de la sesión)",
    "stand_up_duration": "Duración de la puesta de pie",
    "sit_down_duration": "Duración de la sentada", "success": "Se puso de pie (1 sí, 0 no)",
    "hold_time": "Tiempo sostenido",
    "hold_mean_human_torque": "Par medio del paciente en los sostenes",
    "human_power": "Potencia media del paciente",
    "time_of_peak_human_torque": "Momento del par máximo del paciente",
    "cov_peak_human_torque": "Variabilidad del par máximo del paciente entre repeticiones",
    "mean_device_torque": "Par medio del dispositivo",
    "device_work": "Trabajo del dispositivo", "device_power": "Potencia media del dispositivo",
    "human_torque_estimate_error_rms": "Error de la estimación del par del paciente del "
                                       "gemelo (RMS)",
}
RESULT_WORDS_ES = {
    "direction_at": "{direction} a {at}", "at": "a {at}", "level": "estiramiento {level}",
    "slow": "lento", "medium": "medio", "fast": "rápido",
    "band": "{sex}, {low}–{high} años", "session_measures": "Medidas de la sesión",
}
# The protocols in Spanish (their English is each protocol's own `title`).
PROTOCOL_TITLES_ES = {
    "elbow_assist": "Asistencia de codo", "knee_ankle_assist": "Asistencia de rodilla–tobillo",
    "isometric": "Sostén isométrico", "isotonic": "Ejercicio isotónico",
    "isokinetic": "Ejercicio isocinético", "sit_to_stand": "De sentado a de pie",
    "cpm": "Movilización pasiva continua",
    "passive_stiffness": "Rigidez pasiva y espasticidad",
    "isometric_strength": "Fuerza isométrica", "range_of_motion": "Rango de movimiento",
    "isokinetic_test": "Prueba isocinética", "eccentric": "Ejercicio excéntrico reactivo",
}
# The protocols' parameter descriptions (sessions/protocols/, each parameter's one
# definition) in Spanish, keyed by the English description: a field's label and hint are
# made from it the way they are from the English (twin/labels.py: the label is the text
# before the first comma, without its brackets), so each Spanish keeps that shape.
PARAMETERS_ES = {
    "repetitions": "repeticiones",
    "one flexion and extension": "una flexión y extensión",
    "rest between repetitions": "descanso entre repeticiones",
    "k_g, share of the static torque the device carries":
        "k_g, parte del par estático que carga el dispositivo",
    "range of motion, extended end": "rango de movimiento, extremo extendido",
    "range of motion, flexed end": "rango de movimiento, extremo flexionado",
    "k_g1": "k_g1", "k_g2": "k_g2",
    "flexed end, both angles (paper: 0.785 rad)":
        "extremo flexionado, ambos ángulos (artículo: 0.785 rad)",
    "upright end, both angles (paper: 1.57 rad)":
        "extremo erguido, ambos ángulos (artículo: 1.57 rad)",
    "exercised joint (knee_ankle: ankle or knee; elbow: elbow)":
        "articulación ejercitada (rodilla–tobillo: tobillo o rodilla; codo: codo)",
    "holds": "sostenes",
    "one hold, the patient pushing": "un sostén, el paciente empujando",
    "rest between holds, the device still holding":
        "descanso entre sostenes, el dispositivo sigue sosteniendo",
    "hold angle of the exercised joint (elbow: 90, where the forearm's weight needs no "
    "torque; knee–ankle: 80)":
        "ángulo de sostén de la articulación (codo: 90, donde el peso del antebrazo no "
        "requiere par; rodilla–tobillo: 80)",
    "the way the patient pushes (elbow: flexion; knee–ankle: extension, straightening the "
    "leg)":
        "sentido del empuje del paciente (codo: flexión; rodilla–tobillo: extensión, "
        "enderezando la pierna)",
    "voluntary torque the patient holds, at most 80% of the actuator's (elbow 1.5; knee 5; "
    "ankle 0.6)":
        "par voluntario que sostiene el paciente, como máximo el 80 % del actuador (codo "
        "1.5; rodilla 5; tobillo 0.6)",
    "full sweeps to do": "barridos completos a realizar",
    "pace cued to the patient: one sweep there and back":
        "ritmo, indicado al paciente: un barrido de ida y vuelta",
    "rest between sweeps, at the start end": "descanso entre barridos, en el extremo inicial",
    "range of motion, lower end (elbow: 20, extended; knee–ankle: 50, flexed)":
        "rango de movimiento, extremo inferior (codo: 20, extendido; rodilla–tobillo: 50, "
        "flexionado)",
    "range of motion, upper end (elbow: 110, flexed; knee–ankle: 88, upright)":
        "rango de movimiento, extremo superior (codo: 110, flexionado; rodilla–tobillo: 88, "
        "erguido)",
    "constant load torque, at most the actuator's (elbow 1; knee 4; ankle 0.5)":
        "par de carga constante, como máximo el del actuador (codo 1; rodilla 4; tobillo "
        "0.5)",
    "the motion the load opposes (elbow: flexion; knee–ankle: extension)":
        "movimiento que resiste la carga (codo: flexión; rodilla–tobillo: extensión)",
    "how close to an end of the range counts as reaching it":
        "tolerancia, lo cerca de un extremo del rango que cuenta como alcanzarlo",
    "joint speed of the strokes": "velocidad articular de los recorridos",
    "working strokes (elbow: both; knee–ankle: extension)":
        "recorridos de trabajo (codo: ambos; rodilla–tobillo: extensión)",
    "range of motion, lower end (elbow: 20; knee–ankle: 60)":
        "rango de movimiento, extremo inferior (codo: 20; rodilla–tobillo: 60)",
    "range of motion, upper end (elbow: 110; knee–ankle: 88)":
        "rango de movimiento, extremo superior (codo: 110; rodilla–tobillo: 88)",
    "patient's push in the direction of motion, at most 80% of the actuator's (elbow 1.5; "
    "knee 4; ankle 0.5)":
        "empuje del paciente, en el sentido del movimiento, como máximo el 80 % del "
        "actuador (codo 1.5; rodilla 4; tobillo 0.5)",
    "stand up and sit down, this many times": "levantarse y sentarse, tantas veces",
    "Table V.3: stand 2.64 s / sit 3.52 s ('normal'), 3.66 s / 5.09 s ('slow')":
        "velocidad, Tabla V.3: levantarse 2.64 s / sentarse 3.52 s ('normal'), 3.66 s / "
        "5.09 s ('slow')",
    "share of the tracking torque the device gives, all joints":
        "nivel de asistencia, parte del par de seguimiento que da el dispositivo en todas "
        "las articulaciones",
    "a state ends when every joint is this close to its target":
        "tolerancia, un estado termina cuando cada articulación está así de cerca de su "
        "objetivo",
    "standing hold before sitting down": "tiempo de pie antes de sentarse",
    "seated rest before each stand-up": "descanso sentado antes de cada levantada",
    "seat above the floor (a plant parameter, see plant_parameters)":
        "altura del asiento sobre el suelo (un parámetro de la planta, vea plant_parameters)",
    "range of motion, lower end": "rango de movimiento, extremo inferior",
    "range of motion, upper end": "rango de movimiento, extremo superior",
    "joint speed": "velocidad articular",
    "up-and-down cycles": "ciclos de subida y bajada",
    "the patient's resistance that counts as a spasm (within the device's actuator)":
        "resistencia, la del paciente que cuenta como espasmo (dentro de la capacidad del "
        "actuador)",
    "what the device does on a spasm": "ante un espasmo, lo que hace el dispositivo",
    "how long a pause on a spasm lasts": "duración de la pausa ante un espasmo",
    "spasms in one cycle that end the session":
        "espasmos que terminan la sesión, en un mismo ciclo",
    "the side tested (the device is worn on it)": "lado evaluado (el dispositivo va en él)",
    "where each stretch starts (the muscle short)":
        "inicio de cada estiramiento (el músculo corto)",
    "where each stretch ends (the muscle long)": "fin de cada estiramiento (el músculo largo)",
    "slow stretch (Tardieu V1: below any reflex)":
        "estiramiento lento (Tardieu V1: por debajo de todo reflejo)",
    "medium stretch": "estiramiento medio",
    "fast stretch (Tardieu V3; up to 80 % of the device's speed cap)":
        "estiramiento rápido (Tardieu V3; hasta el 80 % del límite de velocidad del "
        "dispositivo)",
    "stretches at each speed": "estiramientos a cada velocidad",
    "rest at the start between stretches": "descanso al inicio entre estiramientos",
    "test angles used (of angle_1..3_deg)": "ángulos de prueba usados (de angle_1..3_deg)",
    "first test angle": "primer ángulo de prueba",
    "second test angle": "segundo ángulo de prueba",
    "third test angle": "tercer ángulo de prueba",
    "directions tested": "sentidos evaluados",
    "maximal contractions per direction and angle":
        "contracciones máximas, por sentido y ángulo",
    "one maximal contraction": "una contracción máxima",
    "rest after each contraction": "descanso tras cada contracción",
    "where each sweep starts": "inicio de cada barrido",
    "the device's speed in the passive sweeps":
        "velocidad pasiva, la del dispositivo en los barridos pasivos",
    "the tissue's resistance that ends a passive sweep (within the device's actuator)":
        "resistencia, la del tejido que termina un barrido pasivo (dentro de la capacidad "
        "del actuador)",
    "the speed of the cue the patient follows in the active sweeps":
        "velocidad activa, la de la guía que sigue el paciente en los barridos activos",
    "the cue stays at the end of the range": "la guía se queda al final del rango",
    "first test speed (the literature's knee, elbow: 60; ankle: 30), up to half the "
    "device's speed cap":
        "primera velocidad de prueba (la de la literatura para rodilla, codo: 60; tobillo: "
        "30), hasta la mitad del límite de velocidad del dispositivo",
    "second test speed (the literature's knee, elbow: 180; ankle: 120), up to half the "
    "device's speed cap":
        "segunda velocidad de prueba (la de la literatura para rodilla, codo: 180; tobillo: "
        "120), hasta la mitad del límite de velocidad del dispositivo",
    "the patient pushes with the motion (concentric) or against it (eccentric)":
        "contracción, el paciente empuja con el movimiento (concéntrica) o contra él "
        "(excéntrica)",
    "flexion-and-extension cycles per speed":
        "ciclos de flexión y extensión, por velocidad",
    "the stroke's extended end": "extremo extendido del recorrido",
    "the stroke's flexed end": "extremo flexionado del recorrido",
    "rest between the speeds": "descanso entre las velocidades",
}
# The values a parameter chooses from, as a Spanish field shows them (the setting keeps
# the protocol's own value)
CHOICES_ES = {
    "ankle": "tobillo", "knee": "rodilla", "elbow": "codo", "both": "ambos",
    "flexion": "flexión", "extension": "extensión", "left": "izquierdo", "right": "derecho",
    "slow": "lenta", "normal": "normal", "reverse": "invertir", "pause": "pausar",
    "concentric": "concéntrica", "eccentric": "excéntrica",
}
for _name, _cls in PROTOCOLS.items():
    CATALOGUE[f"protocol.{_name}"] = {"en": _cls.title, "es": PROTOCOL_TITLES_ES.get(_name, "")}
    for _spec in _cls.PARAMETERS:
        CATALOGUE[f"parameter.{_spec.description}"] = {
            "en": _spec.description, "es": PARAMETERS_ES.get(_spec.description, "")}
        for _choice in _spec.choices or ():
            CATALOGUE[f"choice.{_choice}"] = {"en": _choice,
                                              "es": CHOICES_ES.get(_choice, "")}


# The phases of the protocols (the status line's "phase …", the outcomes' "(phase …)").
PHASES_ES = {
    "ready": "preparada", "prepare": "preparación", "rest": "descanso", "up": "subida",
    "down": "bajada", "hold": "sostén", "move": "movimiento", "paused": "en pausa",
    "relaxed": "relajado", "return": "regreso", "sweep": "barrido", "finished": "terminada",
    "stopped": "detenida", "seated": "sentado", "erect": "de pie", "sit": "sentándose",
    "stand": "levantándose", "flexion": "flexión", "extension": "extensión",
    "stretch": "estiramiento", "contract": "contracción", "push": "empuje",
}
for _phase, _spanish in PHASES_ES.items():
    CATALOGUE[f"phase.{_phase}"] = {"en": _phase, "es": _spanish}

# The server's messages (its records, refusals and news stay in English, the language of
# the stored session) as Spanish pages show them: phrases, each an English pattern and its
# Spanish, applied in order (the specific before the general); a message the patterns do
# not cover keeps the words they do not know. A value in a pattern is a named group.
_SERVER_PHRASES_ES: list[tuple[str, str]] = [
    # the Device tab's connection column (server/live_devices.py)
    (r"\b(?P<pct>[\d.]+) % of samples delivered, (?P<gaps>\d+) gaps",
     r"\g<pct> % de las muestras recibidas, \g<gaps> huecos"),
    (r", last state (?P<ms>\d+) ms ago", r", último estado hace \g<ms> ms"),
    (r"^connecting\b", "conectando"), (r"^live\b", "en vivo"), (r"^lost\b", "perdida"),
    (r"^gone$", "desaparecido"), (r"^in-process\b", "en el proceso"),
    (r"(?P<n>\d+) clock re-anchors", r"\g<n> reanclajes del reloj"),
    # devices coming and going (server/directory.py, server/directory_bridge.py)
    (r"^(?P<sim>simulated )?(?P<kind>\S+) device (?P<id>\S+) appeared \((?P<n>\d+) joints?, "
     r"(?P<hz>[\d.]+) Hz\)",
     lambda m: f"apareció el dispositivo {'simulado ' if m['sim'] else ''}"
               f"{DEVICE_WORDS_ES.get('kind.' + m['kind'], m['kind'])} {m['id']} "
               f"({m['n']} articulaciones, {m['hz']} Hz)"),
    (r"^device (?P<id>\S+) left the network", r"el dispositivo \g<id> salió de la red"),
    # who did it (twin/page.py's who)
    (r"\bthe console \(console browser (?P<n>\d+)\)", r"la consola (navegador \g<n>)"),
    (r"\bconsole browser (?P<n>\d+)", r"navegador \g<n>"),
    # the emergency stop and its clearing (server/session_manager.py, the firmware)
    (r"^emergency stop of (?P<id>\S+) cleared by ", r"paro de emergencia de \g<id> liberado "
                                                    r"por "),
    (r"^emergency stop of (?P<id>\S+) NOT confirmed: ",
     r"paro de emergencia de \g<id> NO confirmado: "),
    (r"^emergency stop by ", "paro de emergencia por "),
    (r"^emergency stop and faults cleared: the device may move again$",
     "paro de emergencia y fallas liberados: el dispositivo puede moverse de nuevo"),
    (r"^emergency stop: the device holds$", "paro de emergencia: el dispositivo se detiene"),
    (r"\bemergency stop\b", "paro de emergencia"), (r"\bsafe stop\b", "paro seguro"),
    (r"^no answer within (?P<s>[\d.]+) s$", r"sin respuesta en \g<s> s"),
    # holds (sessions/runner.py)
    (r"^session held \((?P<cause>[\w ]+)\): ", r"sesión retenida (\g<cause>): "),
    (r"^(?P<cause>[\w]+) hold released by (?P<by>.+) after (?P<s>[\d.]+) s$",
     r"retención (\g<cause>) liberada por \g<by> tras \g<s> s"),
    (r"\(therapist\)", "(terapeuta)"), (r"\(estop\)", "(paro de emergencia)"),
    (r"\(watchdog\)", "(vigilancia)"), (r"\(safe_stop\)", "(paro seguro)"),
    (r"\(lost_device\)", "(dispositivo perdido)"),
    (r"^paused by ", "pausada por "),
    (r"^resume refused: the device is in (?P<state>.+?); ",
     r"reanudación rechazada: el dispositivo está en \g<state>; "),
    (r"^resume refused: the device holds after ", "reanudación rechazada: el dispositivo "
                                                  "sigue detenido tras "),
    (r"; clear it first$", "; libérelo primero"),
    # outcomes (sessions/lifecycle.py, sessions/runner.py)
    (r"^session (?P<status>completed|stopped|incomplete|aborted): ",
     lambda m: f"sesión {text('es', 'state.' + m['status'])}: "),
    (r"\bstopped by request\b", "detenida a petición"),
    (r"\bstopped by ", "detenida por "),
    (r"\bphase (?P<phase>[a-z_]+)",
     lambda m: "fase " + PHASES_ES.get(m["phase"], m["phase"])),
    (r"\brepetition (?P<n>-?\d+)", r"repetición \g<n>"),
    (r"\b(?P<n>\d+) of (?P<m>\d+) repetitions\b", r"\g<n> de \g<m> repeticiones"),
    (r"\b(?P<n>\d+) repetitions\b", r"\g<n> repeticiones"),
    (r" done\)", " hechas)"), (r" done$", " hechas"),
    (r"^no data for (?P<s>[\d.]+) s \(", r"sin datos durante \g<s> s ("),
    (r"\); the session ended at that limit \(", "); la sesión terminó en ese límite ("),
    (r"^the device refused to start: ", "el dispositivo se negó a iniciar: "),
    (r" started$", ": iniciada"),
    # an assessment's result that is a lower bound (sessions/assessments/result_text.py)
    (r"^at least (?P<value>.+) \(device limit\)$",
     r"al menos \g<value> (límite del dispositivo)"),
    # refusals of a start (server/session_manager.py)
    (r"^(?P<id>\S+) refused to start: ", r"\g<id> se negó a iniciar: "),
    (r"^(?P<id>\S+) is in (?P<state>.+): clear it first$",
     r"\g<id> está en \g<state>: libérelo primero"),
    (r"^(?P<id>\S+) is offline$", r"\g<id> está fuera de línea"),
    (r"^(?P<id>\S+) already runs session (?P<n>\d+)", r"\g<id> ya ejecuta la sesión \g<n>"),
    (r"^(?P<id>\S+) is being prepared for another session$",
     r"\g<id> se está preparando para otra sesión"),
    (r"^no session is running on (?P<id>\S+)$", r"no hay sesión en curso en \g<id>"),
    (r"^patient (?P<code>\S+) is archived: restore them to start a session \(their past "
     r"sessions stay readable\)",
     r"el paciente \g<code> está archivado: restáurelo para iniciar una sesión (sus "
     r"sesiones pasadas siguen disponibles)"),
    # a device's silence and its end (server/receiver.py)
    (r"\bno state for (?P<ms>\d+) ms \(timeout (?P<limit>\d+) ms(?P<own>; this server itself "
     r"stalled (?P<stalled>\d+) ms more)?\)",
     lambda m: f"sin estado durante {m['ms']} ms (límite {m['limit']} ms"
               + (f"; este servidor mismo se detuvo {m['stalled']} ms más" if m["own"] else "")
               + ")"),
    (r"\bstate received again after silence\b", "estado recibido de nuevo tras el silencio"),
    (r"^the device did not answer in time$", "el dispositivo no respondió a tiempo"),
    (r"^the session thread did not answer in time$",
     "el hilo de la sesión no respondió a tiempo"),
    # assist-as-needed's refusals (sessions/assist_as_needed.py)
    (r"^the bounds of k_g of (?P<j>\w+) must satisfy (?P<lo>[\d.]+) <= minimum <= maximum "
     r"<= (?P<hi>[\d.]+) % \(the (?P<kind>\w+) device's\), not ",
     r"los límites de k_g de \g<j> deben cumplir \g<lo> <= mínimo <= máximo <= \g<hi> % "
     r"(los del dispositivo \g<kind>), no "),
    (r"^k_g of (?P<j>\w+) is (?P<g>[\d.]+) %, outside the bounds (?P<b>[\d.-]+) %: set it "
     r"within them first$",
     r"k_g de \g<j> es \g<g> %, fuera de los límites \g<b> %: fíjelo dentro de ellos "
     r"primero"),
    # a setpoint's stamp refused by the device (docs/device-protocol.md §5.1;
    # sessions/simulated/virtual.py)
    (r"^setpoint refused: stamped for sample (?P<s>\d+), (?P<ms>\d+) ms before this device's "
     r"next sample (?P<n>\d+): older than its (?P<w>\d+) ms watchdog time$",
     r"consigna rechazada: marcada para la muestra \g<s>, \g<ms> ms antes de la siguiente "
     r"muestra del dispositivo, \g<n>: más antigua que su tiempo de vigilancia de \g<w> ms"),
    (r"^setpoint refused: stamped for sample (?P<s>\d+), after this device's next sample "
     r"(?P<n>\d+)$",
     r"consigna rechazada: marcada para la muestra \g<s>, posterior a la siguiente muestra "
     r"del dispositivo, \g<n>"),
    (r"^setpoint refused: stamped for sample (?P<s>\d+), before the reference in force "
     r"\(from sample (?P<f>\d+)\)$",
     r"consigna rechazada: marcada para la muestra \g<s>, anterior a la referencia vigente "
     r"(desde la muestra \g<f>)"),
    # how late a live session's setpoints came (sessions/runner.py)
    (r"^setpoints reached the device up to (?P<ms>\d+) ms late \((?P<n>\d+) later than "
     r"(?P<lim>\d+) ms\); it extrapolated its reference from their stamps meanwhile",
     r"las consignas llegaron al dispositivo con hasta \g<ms> ms de retraso (\g<n> con más "
     r"de \g<lim> ms); mientras tanto extrapoló su referencia desde sus marcas"),
    (r"; this assessment's motion was the device's extrapolation that long, so its results "
     r"are uncertain: repeat it over a link that keeps up$",
     "; el movimiento de esta evaluación fue la extrapolación del dispositivo durante ese "
     "tiempo, así que sus resultados son inciertos: repítala con un enlace que dé abasto"),
    (r"^the largest change of k_g per repetition must be 1-100 %, not ",
     "el mayor cambio de k_g por repetición debe ser 1-100 %, no "),
    (r"^(?P<title>.+) has no k_g to adapt$", r"\g<title> no tiene k_g que adaptar"),
]


def _spanish_words() -> list[tuple[re.Pattern[str], Any]]:
    """The phrases, with the protocols' titles, the device states and the kinds' labels
    (whole words, after the phrases that name them)."""
    def word(english: str) -> str:
        return rf"(?<![\w-]){re.escape(english)}(?![\w-])"

    phrases: list[tuple[str, Any]] = list(_SERVER_PHRASES_ES)
    for name, cls in PROTOCOLS.items():
        phrases.append((word(cls.title), PROTOCOL_TITLES_ES[name]))
    for kind, device in DEVICES.items():
        phrases.append((word(device.label), DEVICE_WORDS_ES[f"kind.{kind}"]))
    for key, messages in CATALOGUE.items():
        if key.startswith("state.") and len(messages["en"]) > 3:
            phrases.append((word(messages["en"]), messages["es"]))
    return [(re.compile(pattern), spanish) for pattern, spanish in phrases]


_SERVER_ES = _spanish_words()


def server_text(lang: str, message: str) -> str:
    """A message of the server's in `lang` (English: as it is)."""
    if lang != "es":
        return message
    for pattern, spanish in _SERVER_ES:
        message = pattern.sub(spanish, message)
    return message


def text(lang: str, key: str, **fields: object) -> str:
    """The message `key` in `lang` (English where `lang` is not one of LANGUAGES).
    KeyError for a key that is not in the catalogue: a typo must not reach a screen."""
    messages = CATALOGUE[key]
    message = messages.get(lang, messages[DEFAULT_LANGUAGE])
    return message.format(**fields) if fields else message


def placeholders(message: str) -> set[str]:
    """The {fields} a message fills in (both languages must fill in the same ones)."""
    return {name for _, name, _, _ in string.Formatter().parse(message) if name}
