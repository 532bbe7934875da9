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

from fmus.devices import DEVICES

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
    "preview.nothing_changed": {"en": "the settings in force",
                                "es": "los ajustes vigentes"},
    "preview.current": {"en": "current settings", "es": "ajustes actuales"},
    "preview.predicted": {"en": "predicted", "es": "previsto"},
    "preview.actual": {"en": "actual ({n} rep.)", "es": "real ({n} rep.)"},
    "preview.events": {"en": "Safety events predicted: {events}",
                       "es": "Eventos de seguridad previstos: {events}"},
    "preview.no_events": {"en": "none", "es": "ninguno"},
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
    "aan.min": {"en": "Lowest k_g (%)", "es": "k_g mínimo (%)"},
    "aan.max": {"en": "Highest k_g (%)", "es": "k_g máximo (%)"},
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


def text(lang: str, key: str, **fields: object) -> str:
    """The message `key` in `lang` (English where `lang` is not one of LANGUAGES).
    KeyError for a key that is not in the catalogue: a typo must not reach a screen."""
    messages = CATALOGUE[key]
    message = messages.get(lang, messages[DEFAULT_LANGUAGE])
    return message.format(**fields) if fields else message


def placeholders(message: str) -> set[str]:
    """The {fields} a message fills in (both languages must fill in the same ones)."""
    return {name for _, name, _, _ in string.Formatter().parse(message) if name}
