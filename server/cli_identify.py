"""`exotwin identify`: fit a patient's model on a kind of device from their stored sessions
(sessions/identification/) and store it as the next version; `exotwin preview`: what a
change of settings would do, predicted with that model (sessions/preview.py)."""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

from fmus.devices import KINDS
from server.config import add_db_argument, db_path
from server.errors import UsageError, user_input
from sessions import store

if TYPE_CHECKING:
    from sessions.identification.changes import ParameterChange


def identify_command(args: argparse.Namespace) -> int:
    from sessions.identification.changes import changes_since_last_fit
    from sessions.identification.identify import identify

    conn = store.open_store(db_path(args.db), create=False)
    with user_input():
        fitted = identify(conn, args.patient, args.device)
    changes = changes_since_last_fit(conn, fitted.patient_id, fitted.kind)
    assert changes is not None  # the fit just stored
    if args.json:
        print(json.dumps({"patient": args.patient, "kind": fitted.kind,
                          "version": fitted.version, "sessions": list(fitted.sessions),
                          "fitted_at": fitted.fitted_at.isoformat()} | fitted.model
                         | {"changes_since_last_fit": changes.as_dict()}, indent=2))
        return 0
    print(f"patient {store.printable(args.patient)} on {fitted.kind}: model version "
          f"{fitted.version} from sessions {', '.join(map(str, fitted.sessions))}")
    was = {(c.name, c.joint): c for c in changes.changes}
    for e in fitted.model["wearer"] + fitted.model["device"]:
        name = e["name"] + (f" ({e['joint']})" if e["joint"] else "")
        if e["identifiable"] and e["standard_error"] is not None:
            print(f"  {name:34s} {e['value']:10.4g} ± {e['standard_error']:.2g} {e['unit']}"
                  f"{_before(was[(e['name'], e['joint'])])}")
        else:
            print(f"  {name:34s} not identifiable: {e['note']}")
    print(f"  residual {fitted.model['residual_std_nm']:.3f} N·m; explains "
          f"{fitted.model['explained']:.0%} of the recorded torque's variance")
    if changes.old_version is None:
        print("  (the patient's first model on this device: nothing to compare)")
    return 0


def _before(change: ParameterChange) -> str:
    """What the previous fit said of a parameter, and whether the change is beyond the
    two fits' errors."""
    old = change.old
    if old is None:
        return ""
    if not old.identifiable or old.standard_error is None:
        return "   (version before: not identifiable)"
    mark = "  changed" if change.significant else ""
    return f"   (version before: {old.value:.4g} ± {old.standard_error:.2g}){mark}"


def add_identify_parser(sub: Any) -> None:
    identify = sub.add_parser("identify", help="fit a patient's model from their sessions")
    identify.add_argument("patient", help="pseudonymous code")
    identify.add_argument("--device", choices=KINDS, default=None,
                          help="the device kind (default: the kind of their latest session)")
    add_db_argument(identify)
    identify.add_argument("--json", action="store_true")
    identify.set_defaults(handler=_with_default_kind)


def _with_default_kind(args: argparse.Namespace) -> int:
    if args.device is None:
        conn = store.open_for_reading(db_path(args.db))
        sessions = store.list_sessions(conn, patient=args.patient)
        if not sessions:
            raise UsageError(f"patient {store.printable(args.patient)} has no sessions")
        args.device = store.get_device(conn, sessions[-1].device_id).kind
        conn.close()
    return identify_command(args)


def preview_command(args: argparse.Namespace) -> int:
    from server.cli_sessions import parse_settings
    from sessions.preview import metric_names, plan_source, preview, session_source

    conn = store.open_for_reading(db_path(args.db))
    with user_input():
        what = args.source
        if what.isdigit():
            source = session_source(conn, int(what))
        else:
            patient, sep, protocol = what.partition("/")
            if not sep:
                raise UsageError(f"preview a session id or PATIENT/PROTOCOL (a plan), not "
                                 f"{ascii(what)}")
            source = plan_source(conn, patient, protocol)
        result = preview(conn, source, _values(parse_settings(args.set or [])), args.reps,
                         args.protocol)
    if args.json:
        print(json.dumps(result.as_dict(), indent=2))
        return 0
    changes = ", ".join(f"{k}={v}" for k, v in result.changed.items()) or "its settings"
    switched = "" if result.predicted.protocol == source.protocol else \
        f" as {result.predicted.protocol}"
    print(f"preview of {what}{switched} with {changes} (model version "
          f"{result.model_version})")
    current = result.current
    print(f"  {'':44s} {'current':>10s} {'predicted':>10s}")
    for name in metric_names(source.kind):
        was = current.repetition_means.get(name) if current else None
        now = result.predicted.repetition_means.get(name)
        print(f"  {name + ' (mean repetition)':44s} {_shown(was):>10s} {_shown(now):>10s}")
    events = result.predicted.safety_events
    print(f"  safety events predicted: {'; '.join(events) if events else 'none'}")
    if result.assumed:
        print(f"  not from the fit (the simulated patient's defaults): "
              f"{', '.join(result.assumed)}")
    return 0


def _shown(value: float | None) -> str:
    return "—" if value is None else f"{value:.3g}"


def _values(settings: dict[str, str]) -> dict[str, Any]:
    """Numbers where they parse as one, else the text (a choice, such as a direction):
    the protocol checks each against its parameter."""
    out: dict[str, Any] = {}
    for name, text in settings.items():
        try:
            out[name] = float(text)
        except ValueError:
            out[name] = text
    return out


def add_preview_parser(sub: Any) -> None:
    prev = sub.add_parser("preview", help="predict a change's effect with the patient's fitted "
                          "model before applying it")
    prev.add_argument("source", help="a session id, or PATIENT/PROTOCOL for a saved plan")
    prev.add_argument("--set", action="append", metavar="NAME=VALUE",
                      help="a setting to change (repeat); k_g sets every assist gain")
    prev.add_argument("--reps", type=int, help="repetitions to simulate (default: the "
                      "source's)")
    prev.add_argument("--protocol", metavar="NAME", help="preview another protocol on the "
                      "same device: the patient's plan of it, or its defaults, with --set "
                      "on top")
    add_db_argument(prev)
    prev.add_argument("--json", action="store_true")
    prev.set_defaults(handler=preview_command)
