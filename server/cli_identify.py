"""`exotwin identify`: fit a patient's model on a kind of device from their stored sessions
(sessions/identification/) and store it as the next version."""

from __future__ import annotations

import argparse
import json
from typing import Any

from fmus.devices import KINDS
from server.config import add_db_argument, db_path
from server.errors import UsageError, user_input
from sessions import store


def identify_command(args: argparse.Namespace) -> int:
    from sessions.identification.identify import identify

    conn = store.open_store(db_path(args.db), create=False)
    with user_input():
        fitted = identify(conn, args.patient, args.device)
    if args.json:
        print(json.dumps({"patient": args.patient, "kind": fitted.kind,
                          "version": fitted.version, "sessions": list(fitted.sessions),
                          "fitted_at": fitted.fitted_at.isoformat()} | fitted.model, indent=2))
        return 0
    print(f"patient {store.printable(args.patient)} on {fitted.kind}: model version "
          f"{fitted.version} from sessions {', '.join(map(str, fitted.sessions))}")
    for e in fitted.model["wearer"] + fitted.model["device"]:
        name = e["name"] + (f" ({e['joint']})" if e["joint"] else "")
        if e["identifiable"] and e["standard_error"] is not None:
            print(f"  {name:34s} {e['value']:10.4g} ± {e['standard_error']:.2g} {e['unit']}")
        else:
            print(f"  {name:34s} not identifiable: {e['note']}")
    print(f"  residual {fitted.model['residual_std_nm']:.3f} N·m; explains "
          f"{fitted.model['explained']:.0%} of the recorded torque's variance")
    return 0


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
