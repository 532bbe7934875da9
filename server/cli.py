"""The `exotwin` command line: one entry point, a sub-command per job.

Handlers import what they need lazily so that `exotwin --help` and quick
commands start fast. A bad argument or parameter prints a one-line error and
exits with code 2, writing nothing. Any other exception is a bug: its traceback,
an "internal error" line, exit code 1.
"""

from __future__ import annotations

import argparse
import json
import sys
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

from fmus.devices import KINDS
from server.cli_identify import add_identify_parser, add_preview_parser
from server.cli_sessions import add_parsers
from server.config import add_db_argument, add_zenoh_arguments
from server.errors import UsageError, user_input
from server.zenoh_credentials import add_credentials_arguments
from sessions.output_file import make_files_private

EXIT_USAGE = 2
EXIT_BUG = 1


def _fmus_build(args: argparse.Namespace) -> int:
    from fmus.build import build_all

    for path in build_all(Path(args.out) if args.out else None):
        print(path)
    return 0


def _fmus_list(args: argparse.Namespace) -> int:
    from fmpy import read_model_description

    from fmus.build import fmu_path
    from fmus.devices import DEVICES

    listing = []
    for d in DEVICES.values():
        path = fmu_path(d.model_name)
        md = read_model_description(str(path))
        listing.append({
            "name": md.modelName,
            "device": d.kind,
            "path": str(path),
            "fmi_version": md.fmiVersion,
            "variables": [
                {"name": v.name, "value_reference": v.valueReference, "causality": v.causality,
                 "variability": v.variability, "unit": v.unit, "start": v.start,
                 "min": v.min, "max": v.max, "description": v.description}
                for v in md.modelVariables
            ],
        })
    if args.json:
        print(json.dumps(listing, indent=2))
    else:
        for item in listing:
            print(f"{item['name']:14s} FMI {item['fmi_version']}  {len(item['variables']):3d} "
                  f"variables  {item['path']}")
    return 0


def _model(args: argparse.Namespace) -> int:
    from fmus.devices import device
    from fmus.model_report import body, model_report

    with user_input():  # an unknown kind, or a body outside the anthropometric tables
        device(args.device)
        body(args.patient_mass, args.patient_height, args.sex)
    report = model_report(args.device, args.patient_mass, args.patient_height, args.sex)
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print(f"{report['device']}: URDF {report['urdf']}")
        for name, value in report["parameters"].items():
            print(f"  {name:28s} {value:.6g}")
        for posture, torques in report["gravity_torques"].items():
            print(f"  G({posture}) = {', '.join(f'{t:.3f}' for t in torques)} N·m")
    return 0


def _reproduce(args: argparse.Namespace) -> int:
    from sessions.reproduce import format_table, reproduce

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = reproduce(args.device, out)
    print(format_table(rows))
    print(f"\nplots written to {out.resolve()}")
    return 0


def _device(args: argparse.Namespace) -> int:
    from server.device_host import device_command

    return device_command(args)


def _zenoh_credentials(args: argparse.Namespace) -> int:
    from server.zenoh_credentials import credentials_command

    return credentials_command(args)


def _bench(args: argparse.Namespace) -> int:
    from server.bench_startup import format_startup, run_startup_bench
    from sessions.bench import format_rows, run_bench

    print(format_rows(run_bench(quick=args.quick)))
    print(format_startup(run_startup_bench(repeats=1 if args.quick else 3)))
    if not args.no_telemetry:
        from server.bench_telemetry import run_quick_telemetry_bench

        run_quick_telemetry_bench(seconds=args.telemetry_seconds,
                                  fleet_s=60.0 * args.fleet_minutes,
                                  fleet_devices=args.fleet_devices)
    return 0


def _serve(args: argparse.Namespace) -> int:
    import logging

    from server.backend import SessionError
    from server.serve import serve_command

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return serve_command(args)
    except SessionError as exc:
        raise UsageError(str(exc)) from exc


def add_serve_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `exotwin serve` (also `python -m server.cli serve`)."""
    parser.add_argument("--host", default="127.0.0.1",
                        help="address to serve the console on (default 127.0.0.1; anything "
                             "else needs --allow-remote)")
    parser.add_argument("--port", type=int, default=8080,
                        help="TCP port (default 8080); taken is an error, 0 picks a free one")
    add_db_argument(parser)
    token = parser.add_mutually_exclusive_group()
    token.add_argument("--token", help="the console's access token (default: a new random "
                                       "one each start, printed in the URL)")
    token.add_argument("--token-file", metavar="PATH",
                       help="read the access token from the first line of PATH (unlike "
                            "--token, not visible to other users in the process list)")
    parser.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                        help="another name the console may be reached under (the Host "
                             "header), e.g. a reverse proxy's; repeatable")
    parser.add_argument("--no-demo", dest="demo", action="store_false",
                        help="no demo devices and no demo patient")
    parser.add_argument("--demo-kinds", default=None,
                        help="comma-separated device kinds to simulate (default: every kind)")
    parser.add_argument("--devices", choices=("process", "thread"), default="process",
                        help="demo devices as device_host processes over Zenoh, or threads")
    add_zenoh_arguments(parser)  # --allow-remote too


def add_device_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `exotwin device` (also `python -m server.cli device`)."""
    parser.add_argument("--sim", required=True, choices=KINDS,
                        help="simulate this device kind")
    parser.add_argument("--id", required=True, help="opaque device id, e.g. ka-3f9c2a1b7d04")
    add_zenoh_arguments(parser)
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="stop after S seconds of device time (default: run until killed)")
    parser.add_argument("--batch-size", type=int, default=None,
                        help="samples per state batch (default: the device host's)")
    parser.add_argument("--patient-mass", type=float, help="body mass, kg")
    parser.add_argument("--patient-height", type=float, help="height, m")
    parser.add_argument("--sex", choices=("male", "female"), default="male")
    parser.add_argument("--seed", type=int, default=0, help="simulated patient's noise seed")
    parser.add_argument("--affected-side", choices=("left", "right", "none"), default="none",
                        help="the simulated patient's affected side")
    parser.add_argument("--side", choices=("left", "right"), default="right",
                        help="the patient's side the device is worn on (a one-sided device; "
                             "an assessment of one side records it)")
    parser.add_argument("--strength", type=float, default=1.0,
                        help="the simulated patient's strength (fraction of a healthy "
                             "person's peak torque)")
    parser.add_argument("--wearer", action="append", default=[], metavar="NAME=VALUE",
                        help="a field of the simulated patient's profile, e.g. "
                             "passive_stiffness=1.5 (a known patient for an assessment); "
                             "repeatable")
    parser.add_argument("--stop-on-stdin-eof", action="store_true",
                        help="stop when stdin closes (a parent process going away)")


def _device_check(args: argparse.Namespace) -> int:
    from server.device_check import device_check_command

    return device_check_command(args)


def add_device_check_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of `exotwin device-check`."""
    parser.add_argument("--device-id", required=True, help="the device's opaque id")
    add_zenoh_arguments(parser)  # listen for the device to connect: start the check first
    parser.add_argument("--wait", type=float, default=30.0, metavar="S",
                        help="how long to wait for the device to appear (default 30 s)")
    parser.add_argument("--json", action="store_true")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="exotwin", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    fmus = sub.add_parser("fmus", help="build and list the plant FMUs")
    fmus_sub = fmus.add_subparsers(dest="fmus_command", required=True)
    build = fmus_sub.add_parser("build", help="compile every FMU from its C sources")
    build.add_argument("--out", help="output folder (default build/fmus)")
    build.set_defaults(handler=_fmus_build)
    listing = fmus_sub.add_parser("list", help="the built FMUs and their variables")
    listing.add_argument("--json", action="store_true")
    listing.set_defaults(handler=_fmus_list)

    model = sub.add_parser("model", help="a device's parameter set, URDF and gravity torques")
    model.add_argument("device", help=", ".join(KINDS))
    model.add_argument("--patient-mass", type=float, help="body mass, kg")
    model.add_argument("--patient-height", type=float, help="height, m")
    model.add_argument("--sex", choices=("male", "female"), default="male")
    model.add_argument("--json", action="store_true")
    model.set_defaults(handler=_model)

    serve = sub.add_parser("serve", help="the clinician console on the embedded defaults")
    add_serve_arguments(serve)
    serve.set_defaults(handler=_serve)

    reproduce = sub.add_parser("reproduce", help="the papers' results next to ours")
    reproduce.add_argument("device", nargs="?", choices=KINDS)
    reproduce.add_argument("--out", default="reproductions", help="folder for the PNG plots")
    reproduce.set_defaults(handler=_reproduce)

    dev = sub.add_parser("device", help="run one simulated device speaking the protocol")
    add_device_arguments(dev)
    dev.set_defaults(handler=_device)

    check = sub.add_parser(
        "device-check", help="check a device against the device protocol; MOVES THE DEVICE",
        description="Check a device against docs/device-protocol.md, one row per rule; exit 1 "
                    "on any failure. It MOVES THE DEVICE: slow setpoints, an emergency stop "
                    "while moving, a watchdog hold while the reference drifts, then STOP "
                    "(limits in §11 of the document). Run it with nobody wearing the device.")
    add_device_check_arguments(check)
    check.set_defaults(handler=_device_check)

    creds = sub.add_parser(
        "zenoh-credentials", help="Zenoh logins and access rules for the server and devices",
        description="Write (or extend) users.txt, server.json5, router.json5 and "
                    "devices/<id>.json5, each 0600: the server listens with --zenoh-config "
                    "server.json5 and lets in only peers that log in, each device only to its "
                    "own keys; device ID connects with --zenoh-config devices/ID.json5.")
    add_credentials_arguments(creds)
    creds.set_defaults(handler=_zenoh_credentials)

    bench = sub.add_parser("bench", help="performance numbers (a table; no pass/fail)")
    bench.add_argument("--quick", action="store_true", help="shorter runs")
    bench.add_argument("--no-telemetry", action="store_true", help="skip the Zenoh numbers")
    bench.add_argument("--telemetry-seconds", type=float, default=60.0,
                       help="duration of the latency and loss runs (s)")
    bench.add_argument("--fleet-minutes", type=float, default=0.5,
                       help="duration of the fleet run (min; the target is stated for 10)")
    bench.add_argument("--fleet-devices", type=int, default=20,
                       help="device processes in the fleet run")
    bench.set_defaults(handler=_bench)

    add_parsers(sub)
    add_identify_parser(sub)
    add_preview_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    # The store and its -wal/-shm, exports, plots, a device's unix socket; the demo devices
    # inherit it.
    make_files_private()
    parser = build_parser()
    args = parser.parse_args(argv)
    handler: Callable[[argparse.Namespace], int] = args.handler
    try:
        return handler(args)
    except Exception as exc:
        if not _refused(exc):
            traceback.print_exc()
            print(f"exotwin: internal error (a bug, not your input): {type(exc).__name__}: "
                  f"{exc}", file=sys.stderr)
            return EXIT_BUG
        print(f"exotwin: error: {exc}", file=sys.stderr)
        return EXIT_USAGE


def _refused(exc: Exception) -> bool:
    """Our own refusals of what the user asked for; imported here, on the error path only,
    so that quick commands do not load the store or the protocols."""
    from fmus.build import FmuNotBuilt
    from server.protocol import ProtocolError as WireError
    from sessions.assist_as_needed import AdaptationRefused
    from sessions.output_file import OutputRefused
    from sessions.protocols.base import ProtocolError
    from sessions.store import StoreError

    return isinstance(exc, UsageError | StoreError | ProtocolError | WireError | FmuNotBuilt
                      | OutputRefused | AdaptationRefused)


if __name__ == "__main__":
    sys.exit(main())
