"""The `exotwin` commands about patients and sessions: run, patients,
history, export, replay. Everything is validated before the store is
touched, so a refused command writes nothing. The commands that only read
(patients list, history, export, replay) open the store with
`store.open_for_reading`: they never create or migrate a file, and work on
read-only media. A problem with the store file itself (damaged, locked, a full
disk) is one line naming the file (`store.file_errors`), not a traceback."""

from __future__ import annotations

import argparse
import functools
import json
import re
import sqlite3
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fmus.devices import KINDS
from server.backend import SessionState
from server.cli_assist import adaptation_from_args, add_assist_arguments
from server.cli_live import exit_code
from server.config import add_db_argument, add_zenoh_arguments, db_path
from server.errors import UsageError, user_input
from sessions import export, store
from sessions.assessments.norms import NormComparison, compare_to_norms
from sessions.assessments.result_text import result_label
from sessions.assist_as_needed import CHANGE_EVENT
from sessions.demo_patient import ensure_demo_patient
from sessions.history import PatientHistory, SessionSummary, patient_history
from sessions.output_file import check_target, store_files
from sessions.protocols import protocol_class


def _on_store(handler: Callable[[argparse.Namespace], int]
              ) -> Callable[[argparse.Namespace], int]:
    """A command whose errors about the store file name the file (`store.file_errors`)."""

    @functools.wraps(handler)
    def command(args: argparse.Namespace) -> int:
        with store.file_errors(db_path(args.db)):
            return handler(args)

    return command


_ID = re.compile(r"#([0-9]+)")


def chosen_patient(args: argparse.Namespace) -> int | str | None:
    """The patient a command names: `--patient CODE` is always a code (the code "3" too);
    an id is `--patient #3` or `--patient-id 3`. None if neither was given."""
    if args.patient_id is not None:
        return args.patient_id
    if args.patient is None:
        return None
    if args.patient.startswith("#"):
        number = _ID.fullmatch(args.patient)
        if number is None:
            raise UsageError(f"#ID takes a patient id, e.g. #3, not {ascii(args.patient)}")
        return int(number.group(1))
    return args.patient


def add_patient_arguments(group: Any, *, positional: bool = False) -> None:
    """A patient by code or `#ID` (an option, or `history`'s argument), or by --patient-id."""
    what = "pseudonymous code, or #ID for a patient id"
    if positional:
        group.add_argument("patient", nargs="?", help=what)
    else:
        group.add_argument("--patient", help=what)
    group.add_argument("--patient-id", type=int, metavar="ID", help="patient id (a number)")


def parse_settings(pairs: list[str], option: str = "--set") -> dict[str, str]:
    settings = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name:
            raise UsageError(f"{option} takes NAME=VALUE, not {pair!r}")
        settings[name.strip()] = value.strip()
    return settings


class _Progress:
    """A progress bar on a terminal; silent otherwise."""

    def __init__(self, label: str) -> None:
        self.label = label
        self.enabled = sys.stderr.isatty()

    def __call__(self, done: float, total: float) -> None:
        if self.enabled:
            width = 30
            frac = min(done / total, 1.0) if total else 0.0
            bar = "#" * int(frac * width)
            sys.stderr.write(f"\r{self.label} [{bar:<{width}}] {done:6.1f} s")
            sys.stderr.flush()

    def close(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")


@_on_store
def run_command(args: argparse.Namespace) -> int:
    from fmus.devices import device
    from sessions.headless import run_headless

    if args.device_id is not None:
        return _live_run(args)
    if args.device is None:
        raise UsageError("say where to run: --device KIND --headless (simulated here) or "
                         "--device-id ID (a live device on Zenoh)")
    if not args.headless:
        raise UsageError("a simulated device runs --headless; a live session runs on a "
                         "Zenoh device: --device-id ID")
    with user_input():  # an unknown kind, before anything is written
        device(args.device)
    cls = protocol_class(args.protocol)
    if args.device not in cls.kinds:
        raise UsageError(f"protocol {args.protocol} does not run on {args.device}; "
                         f"it runs on {', '.join(cls.kinds)}")
    from sessions.protocols.base import parse_parameters

    settings = parse_settings(args.set or [])
    parse_parameters(cls.PARAMETERS, settings)  # a bad value: error, nothing written
    adaptation = adaptation_from_args(args, args.device)
    patient = chosen_patient(args)
    if patient is None and not args.demo_patient:
        raise UsageError("say which patient: --patient CODE, --patient-id ID or --demo-patient")
    path = db_path(args.db)
    if patient is not None:
        conn = store.open_store(path, create=False)
        store.get_patient(conn, patient)
    else:
        conn = store.open_store(path)
        patient = ensure_demo_patient(conn)
    settings = with_plan(conn, patient, args.device, args.protocol, settings)
    progress = _Progress(f"{args.protocol} on {args.device}")
    try:
        runner = run_headless(conn, args.device, args.protocol, patient, settings,
                              seed=args.seed, progress=progress, adaptation=adaptation)
    finally:
        progress.close()
    session = store.get_session(conn, runner.session_id)
    metrics = {m.name: {"value": m.value, "unit": m.unit}
               for m in store.list_metrics(conn, runner.session_id, whole_session_only=True)}
    # assist-as-needed's changes of k_g, each with its reason
    adapted = [e for e in store.list_events(conn, session.id) if e.kind == CHANGE_EVENT]
    if args.json:
        print(json.dumps({"session": session.id, "status": session.status,
                          "reason": session.outcome_reason,
                          "protocol": session.protocol, "device": args.device,
                          "metrics": metrics, "assist_as_needed": None if adaptation is None
                          else {"settings": adaptation.as_dict(), "changes": [
                              {"time_s": e.time_s, "reason": e.message} | e.details
                              for e in adapted]}}, indent=2))
    else:
        print(f"session {session.id} ({session.status}): {args.protocol} on {args.device}")
        print(f"  {session.outcome_reason}")
        for name, m in metrics.items():
            print(f"  {name:40s} {m['value']:12.4g} {m['unit']}")
        if adaptation is not None:
            print(f"  assist-as-needed: {adaptation.describe()}")
            for e in adapted:
                print(f"    t = {e.time_s:.1f} s: {e.message}")
    return exit_code(SessionState(session.status))  # as a live run's


def with_plan(conn: sqlite3.Connection, patient: int | str, kind: str, protocol: str,
              settings: dict[str, Any]) -> dict[str, Any]:
    """The patient's plan of `protocol` on `kind` (if they have one) with this run's
    `settings` (--set) on top, checked against the protocol; the run says it used it."""
    from sessions.protocols.base import parse_parameters

    plan = store.get_plan(conn, patient, kind, protocol)
    if plan is None:
        return settings
    merged = plan.settings | settings
    parse_parameters(protocol_class(protocol).PARAMETERS, merged)
    print(f"settings from the patient's plan of {plan.saved_at:%Y-%m-%d %H:%M}",
          file=sys.stderr)
    return merged


def _live_run(args: argparse.Namespace) -> int:
    """`run --device-id`: checked like a headless run before anything is opened."""
    from server.cli_live import live_run_command
    from sessions.protocols.base import parse_parameters

    if args.device is not None or args.headless:
        raise UsageError("--device-id runs live on that device: no --device or --headless")
    if args.assist_as_needed is not None or args.aan_min or args.aan_max:
        raise UsageError("--assist-as-needed runs with --headless; a live session's is "
                         "switched on in the console's Preview tab")
    cls = protocol_class(args.protocol)
    settings = parse_settings(args.set or [])
    parse_parameters(cls.PARAMETERS, settings)  # a bad value: error, nothing written
    patient = chosen_patient(args)
    if patient is None and not args.demo_patient:
        raise UsageError("say which patient: --patient CODE, --patient-id ID or --demo-patient")
    conn = store.open_store(db_path(args.db), create=patient is None)
    try:
        patient = ensure_demo_patient(conn) if patient is None else store.get_patient(
            conn, patient).id
    finally:
        conn.close()
    return live_run_command(args, patient, settings)


@_on_store
def patients_command(args: argparse.Namespace) -> int:
    path = db_path(args.db)
    if args.patients_command == "add":
        conn = store.open_store(path)
        p = store.add_patient(conn, args.code, body_mass_kg=args.mass, height_m=args.height,
                              sex=args.sex, affected_side=args.side,
                              display_name=args.name, notes=args.notes or "")
        print(p.id if not args.json else json.dumps(_patient_json(p)))
        return 0
    conn = store.open_for_reading(path)
    patients = store.list_patients(conn)
    if args.json:
        print(json.dumps([_patient_json(p) for p in patients], indent=2))
    else:
        for p in patients:
            # "#3": the way to address an id, never to be read as the code "3"
            print(f"{'#' + str(p.id):>5s}  {store.printable(p.code):12s} "
                  f"{p.body_mass_kg:6.1f} kg {p.height_m:5.2f} m {p.sex:6s} "
                  f"affected: {p.affected_side}")
    return 0


def _patient_json(p: store.Patient) -> dict[str, Any]:
    return {"id": p.id, "code": p.code, "display_name": p.display_name,
            "body_mass_kg": p.body_mass_kg, "height_m": p.height_m, "sex": p.sex,
            "affected_side": p.affected_side, "notes": p.notes,
            "created_at": p.created_at.isoformat()}


@_on_store
def history_command(args: argparse.Namespace) -> int:
    patient = chosen_patient(args)
    if patient is None:
        raise UsageError("say which patient: a code, #ID or --patient-id ID")
    conn = store.open_for_reading(db_path(args.db))
    # training and assessments apart: each its own sessions and trends
    parts = {category: patient_history(conn, patient, category=category)
             for category in store.CATEGORIES}
    norms = {s.session.id: _norms(conn, parts["assessment"].patient, s)
             for s in parts["assessment"].sessions}
    if args.json:
        training, assessments = parts["training"], parts["assessment"]
        shown = _history_json(assessments)
        for session in shown["sessions"]:
            session["norms"] = [{"result": c.name, "value": c.value, "unit": c.unit,
                                 "percent_of_norm": c.percent_of_norm, "mean": c.mean,
                                 "sd": c.sd, "z_score": c.z_score, "band": c.band,
                                 "citation": c.citation} for c in norms[session["id"]]]
        print(json.dumps({"patient": _patient_json(training.patient)}
                         | _history_json(training) | {"assessments": shown}, indent=2))
        return 0
    for category, history in parts.items():
        if category != "training":
            print()
        print(f"patient {store.printable(history.patient.code)}: {len(history.sessions)} "
              f"{_PLURAL[category]}")
        for s in history.sessions:
            print(f"  {s.session.id:4d} {s.session.started_at:%Y-%m-%d %H:%M} "
                  f"{s.session.protocol:18s} {s.session.status}"
                  + (f": {s.session.outcome_reason}" if s.session.outcome_reason else ""))
            for c in norms.get(s.session.id, ()):
                print(f"       {result_label(c.name, s.session.protocol)}: "
                      f"{c.percent_of_norm:.0f} % of the norm ({c.band})")
        for name, t in sorted(history.trends.items()):
            pct = f"{t.change_pct:+.1f} %" if t.change_pct is not None else "—"
            print(f"  {name:40s} baseline {t.baseline:10.4g}  latest {t.latest:10.4g} "
                  f"{t.unit:5s} change {pct}")
    return 0


_PLURAL = {"training": "sessions", "assessment": "assessments"}


def _norms(conn: sqlite3.Connection, patient: store.Patient, summary: SessionSummary
           ) -> list[NormComparison]:
    """An assessment's results against the norms for the patient's sex, at its settings."""
    settings = {p.name: p.value
                for p in store.get_protocol_parameters(conn, summary.session.id).values()}
    return compare_to_norms(summary.session.protocol,
                            {k: m.value for k, m in summary.metrics.items()}, patient.sex,
                            settings)


def _history_json(history: PatientHistory) -> dict[str, Any]:
    return {
        "sessions": [{"id": s.session.id, "protocol": s.session.protocol,
                      "status": s.session.status,
                      "reason": s.session.outcome_reason,
                      "started_at": s.session.started_at.isoformat(),
                      "metrics": {k: m.value for k, m in s.metrics.items()}}
                     for s in history.sessions],
        "trends": {k: {"unit": t.unit, "baseline": t.baseline, "latest": t.latest,
                       "change": t.change, "change_pct": t.change_pct,
                       "slope_per_day": t.slope_per_day,
                       "slope_per_session": t.slope_per_session}
                   for k, t in history.trends.items()},
    }


@_on_store
def export_command(args: argparse.Namespace) -> int:
    conn = store.open_for_reading(db_path(args.db))
    session_id = args.session
    store.get_session(conn, session_id)
    out = Path(args.out) if args.out else None
    if out is None and args.format == "mcap":
        out = Path(f"session-{session_id}.mcap")
    if out is not None:  # refused before the telemetry is read
        check_target(out, replace=args.force, protect=store_files(conn))
    if args.format == "csv":
        text = export.telemetry_csv(conn, session_id, out, replace=args.force)
    elif args.format == "json":
        text = export.session_json(conn, session_id, out, replace=args.force)
    else:
        from sessions.mcap_export import session_mcap

        session_mcap(conn, session_id, out, replace=args.force)
        text = None
    if text is not None:
        sys.stdout.write(text)
    elif out is not None:
        print(out)
    return 0


@_on_store
def plan_command(args: argparse.Namespace) -> int:
    from sessions.protocols.base import parse_parameters

    patient = chosen_patient(args)
    if patient is None:
        raise UsageError("say which patient: a code, #ID or --patient-id ID")
    if args.action == "save":
        if args.protocol is None or args.device is None:
            raise UsageError("plan save needs the protocol and --device KIND")
        cls = protocol_class(args.protocol)
        if args.device not in cls.kinds:
            raise UsageError(f"protocol {args.protocol} does not run on {args.device}; "
                             f"it runs on {', '.join(cls.kinds)}")
        settings = parse_settings(args.set or [])
        parsed = parse_parameters(cls.PARAMETERS, settings)  # checked, nothing saved if bad
        conn = store.open_store(db_path(args.db), create=False)
        plan = store.save_plan(conn, patient, args.device, args.protocol,
                               {k: parsed[k] for k in settings})
        print(f"plan saved: {plan.protocol} on {plan.kind}, "
              + (", ".join(f"{k}={v}" for k, v in plan.settings.items()) or "its defaults"))
        return 0
    conn = store.open_for_reading(db_path(args.db))
    plans = store.list_plans(conn, patient)
    if args.json:
        print(json.dumps([{"kind": p.kind, "protocol": p.protocol, "settings": p.settings,
                           "saved_at": p.saved_at.isoformat()} for p in plans], indent=2))
        return 0
    for p in plans:
        print(f"{p.protocol} on {p.kind} (saved {p.saved_at:%Y-%m-%d %H:%M}): "
              + (", ".join(f"{k}={v}" for k, v in p.settings.items()) or "its defaults"))
    return 0


@_on_store
def report_command(args: argparse.Namespace) -> int:
    from sessions.report import write_patient_report, write_session_report

    patient = chosen_patient(args)
    if (args.session is None) == (patient is None):
        raise UsageError("say what to report: a session id, or --patient CODE for a "
                         "patient's progress")
    conn = store.open_for_reading(db_path(args.db))
    protect = store_files(conn)
    if args.session is not None:
        out = write_session_report(conn, args.session, args.out, replace=args.force,
                                   protect=protect)
    else:
        out = write_patient_report(conn, patient, args.out, replace=args.force,
                                   protect=protect)
    print(out)
    return 0


@_on_store
def replay_command(args: argparse.Namespace) -> int:
    from sessions.replay import replay_session

    conn = store.open_for_reading(db_path(args.db))
    progress = _Progress(f"replay of session {args.session}")
    try:
        report = replay_session(conn, args.session, progress=progress)
    finally:
        progress.close()
    shadow = None
    if not report.simulated:
        # a real device's session: its recorded motion goes through the twin
        from server.shadow import shadow_recorded_session

        shadow = shadow_recorded_session(conn, args.session)
    if args.json:
        doc = report.as_dict()
        if shadow is not None:
            doc["shadow"] = shadow.as_dict()
        print(json.dumps(doc, indent=2))
    else:
        print(report.summary())
        if shadow is not None:
            print(shadow.summary())
    return 0 if report.identical else 1


def add_parsers(sub: Any) -> None:
    from server.cli_live import DISCOVERY_TIMEOUT_S
    from server.cli_live import __doc__ as live_doc

    run = sub.add_parser("run", help="run a protocol: headless on a simulated device, or "
                                     "live on a Zenoh device",
                         epilog=live_doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    run.add_argument("protocol")
    where = run.add_mutually_exclusive_group()
    where.add_argument("--device", help=f"a simulated device here ({', '.join(KINDS)})")
    where.add_argument("--device-id", metavar="ID",
                       help="a live device on Zenoh (real time; Ctrl-C stops)")
    who = run.add_mutually_exclusive_group()
    add_patient_arguments(who)
    who.add_argument("--demo-patient", action="store_true")
    run.add_argument("--set", action="append", metavar="NAME=VALUE",
                     help="a protocol parameter (repeatable)")
    run.add_argument("--seed", type=int, default=0)
    add_db_argument(run)
    run.add_argument("--headless", action="store_true", help="as fast as the CPU allows")
    add_assist_arguments(run)
    run.add_argument("--json", action="store_true")
    run.add_argument("--wait", type=float, default=DISCOVERY_TIMEOUT_S, metavar="S",
                     help="with --device-id: how long to wait for the device to answer")
    add_zenoh_arguments(run)
    run.set_defaults(handler=run_command)

    patients = sub.add_parser("patients", help="add or list patients")
    psub = patients.add_subparsers(dest="patients_command", required=True)
    add = psub.add_parser("add")
    add.add_argument("code", help=f"pseudonymous code: 1 to {store.CODE_MAX_LENGTH} of "
                                  f"{store.CODE_CHARACTERS}, unique without regard to case")
    add.add_argument("--mass", type=float, required=True, help="kg")
    add.add_argument("--height", type=float, required=True, help="m")
    add.add_argument("--sex", choices=("male", "female"), required=True)
    add.add_argument("--side", choices=("left", "right", "none"), default="none",
                     help="affected side")
    add.add_argument("--name", help="display name (kept out of telemetry)")
    add.add_argument("--notes")
    add.add_argument("--json", action="store_true")
    add_db_argument(add)
    listing = psub.add_parser("list")
    listing.add_argument("--json", action="store_true")
    add_db_argument(listing)
    patients.set_defaults(handler=patients_command)

    history = sub.add_parser("history", help="a patient's sessions and trends")
    add_patient_arguments(history.add_mutually_exclusive_group(), positional=True)
    add_db_argument(history)
    history.add_argument("--json", action="store_true")
    history.set_defaults(handler=history_command)

    exp = sub.add_parser("export", help="a session's telemetry and metrics")
    exp.add_argument("session", type=int, help="session id")
    exp.add_argument("--format", choices=("csv", "json", "mcap"), default="csv")
    exp.add_argument("--out", help="file to write (default: standard output; mcap: "
                                   "session-ID.mcap); an existing file is kept")
    exp.add_argument("--force", action="store_true",
                     help="replace an existing --out file (never the store's own files)")
    add_db_argument(exp)
    exp.set_defaults(handler=export_command)

    plan = sub.add_parser("plan", help="a patient's protocol plans: the settings their next "
                          "session of a protocol starts from (exotwin run uses them)")
    plan.add_argument("action", choices=("save", "show"))
    add_patient_arguments(plan.add_mutually_exclusive_group(), positional=True)
    plan.add_argument("protocol", nargs="?", help="save: the protocol")
    plan.add_argument("--device", help="save: the device kind")
    plan.add_argument("--set", action="append", metavar="NAME=VALUE",
                      help="save: a setting (repeat)")
    plan.add_argument("--json", action="store_true")
    add_db_argument(plan)
    plan.set_defaults(handler=plan_command)

    report = sub.add_parser("report", help="a printable PDF report of a session or "
                            "assessment, or of a patient's progress")
    report.add_argument("session", type=int, nargs="?", help="session id")
    add_patient_arguments(report.add_mutually_exclusive_group())
    report.add_argument("--out", required=True, help="the PDF to write; an existing file is "
                        "kept")
    report.add_argument("--force", action="store_true",
                        help="replace an existing --out file (never the store's own files)")
    add_db_argument(report)
    report.set_defaults(handler=report_command)

    replay = sub.add_parser("replay", help="re-run a stored session and compare")
    replay.add_argument("session", type=int, help="session id")
    add_db_argument(replay)
    replay.add_argument("--json", action="store_true")
    replay.set_defaults(handler=replay_command)
