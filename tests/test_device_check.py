"""`exotwin device-check` against real device processes on 127.0.0.1.

Our three simulated devices (`exotwin device --sim KIND`) and the external emulator (a
device written from the document alone) pass; the emulator with one rule broken on purpose
(tests/broken_device_emulator.py) fails, on the row of that rule. Every device process is
started after the checker subscribed, so the checker sees its declarations in order, and is
killed when the test ends (it would stop by itself after --duration).

Rows judged against the wall clock (`Row.timing`: e-stop latency over the network, the
real-time pace) are measurements on a loaded machine: printed here, not asserted.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest

from server.device_check import DeviceCheck, Row, failed, format_table
from server.transport import ZenohTransport, free_tcp_port, tcp_endpoint, zenoh_config

REPO = Path(__file__).resolve().parents[1]
EMULATOR = REPO / "tests" / "external_device_emulator.py"
BROKEN = REPO / "tests" / "broken_device_emulator.py"
LIFETIME_S = "300"  # a loaded machine can take a minute to start a device process
APPEAR_S = 120.0  # how long a check waits for its device (or the CLI for its checker)
ENV = dict(os.environ, PYTHONPATH=str(REPO), PYTHONUNBUFFERED="1")


def simulated(kind: str, device_id: str) -> list[str]:
    return [sys.executable, "-m", "server.cli", "device", "--sim", kind, "--id", device_id,
            "--duration", LIFETIME_S]


def emulated(device_id: str, *extra: str, script: Path = EMULATOR) -> list[str]:
    return [sys.executable, str(script), *extra, "--id", device_id, "--kind", "elbow",
            "--simulated", "no", "--duration", LIFETIME_S]


def check(device_argv: list[str], device_id: str) -> list[Row]:
    """Subscribe, then start the device connecting to us, then check it."""
    endpoint = tcp_endpoint(free_tcp_port())
    transport = ZenohTransport.open(zenoh_config(listen=[endpoint]))
    checker = DeviceCheck(transport, device_id)
    proc = subprocess.Popen([*device_argv, "--connect", endpoint], stdin=subprocess.DEVNULL,
                            stdout=subprocess.DEVNULL, env=ENV, cwd=REPO)
    try:
        rows = checker.run(wait_s=APPEAR_S)
    finally:
        checker.close()
        transport.close()
        proc.kill()
        proc.wait(timeout=10)
    print("\n" + format_table(rows))
    return rows


def verdicts(rows: list[Row]) -> dict[str, str]:
    return {r.rule: r.status for r in rows if not r.timing}


def failing(rows: list[Row]) -> set[str]:
    return {r.rule for r in rows if r.status == "FAIL" and not r.timing}


# Rules every device must be checked on, whatever it is (a subset, by the start of the rule).
CORE_RULES = (
    "token declared last: info answers at once", "token declared last: commands answered",
    "info is a UTF-8 JSON object", "1. length", "2. unknown type", "3. joint ≥ J",
    "4. wrong n", "5. values beyond the physical bounds", "5. PAUSE when not running",
    "EMERGENCY_STOP: ack time", "e-stop: the joints halt", "WATCHDOG set after",
    "watchdog hold: the joints halt", "a late stamped SETPOINT is extrapolated",
    "SETPOINT stamp in the future", "seq +1 per tick", "STREAM_START on the first batch",
    "exactly one ack per command",
)


def assert_checked(rows: list[Row]) -> None:
    rules = [r.rule for r in rows]
    for start in CORE_RULES:
        assert any(rule.startswith(start) for rule in rules), f"no row for {start!r}"


@pytest.mark.parametrize("kind", ["knee_ankle", "sit_to_stand", "elbow"])
def test_our_simulated_devices_conform(kind):
    rows = check(simulated(kind, f"chk-{kind}"), f"chk-{kind}")
    assert_checked(rows)
    assert failing(rows) == set()
    # The only rule not exercised is the one the check must not provoke, a safe stop, and
    # the first batch's flag when that batch went out before the check's subscription
    # reached the device (§1: no fault of the device's; a later flag would still fail).
    assert {r.rule for r in rows if r.status != "PASS" and not r.timing} - {
        "STREAM_START on the first batch only"} == {"5. motion command while FAULT → FAULT"}


def test_the_external_emulator_conforms_with_foreign_parameters_as_a_warning():
    rows = check(emulated("chk-emu"), "chk-emu")
    assert_checked(rows)
    assert failing(rows) == set()
    v = verdicts(rows)
    assert v["model_parameters are the elbow parameter set"] == "WARN"
    assert v["a real device refuses PATIENT_CUE → UNKNOWN_COMMAND"] == "PASS"
    warn = next(r for r in rows if r.rule.startswith("model_parameters"))
    assert "unknown (ignored): tracking_time_constant_s" in warn.detail


@pytest.mark.parametrize(("broken", "expected"), [
    ("wrong-reason", {"3. joint ≥ J → BAD_JOINT, before the value checks"}),
    ("skip-ack", {"4. wrong n, joint ≠ 255, non-finite, min > max → MALFORMED",  # PAUSE j0
                  "5. PAUSE when not running → INVALID_STATE",
                  "exactly one ack per command, naming its type"}),
    ("token-first", {"token declared last: info answers at once",
                     "token declared last: commands answered at once"}),
    ("seq-jump", {"seq +1 per tick, within and across batches",
                  "t advances 1 / control_rate_hz per sample"}),
    ("no-watchdog", {"WATCHDOG set after the watchdog time without commands"}),
    ("restart-flag", {"STREAM_START on the first batch only"}),
    ("no-stamp", {"a late stamped SETPOINT is extrapolated from its stamp",
                  "4. wrong n, joint ≠ 255, non-finite, min > max → MALFORMED",  # stamp 0.5
                  "SETPOINT stamp in the future, older than the watchdog time or before the "
                  "reference in force's → OUT_OF_RANGE"}),
])
def test_a_device_breaking_one_rule_fails_on_that_rule(broken, expected):
    device_id = f"chk-{broken}"
    rows = check(emulated(device_id, broken, script=BROKEN), device_id)
    assert failed(rows)
    assert failing(rows) == expected


def cli_check(device_argv: list[str], device_id: str) -> tuple[int, dict]:
    """`exotwin device-check --json`; the device starts once the check says it waits."""
    endpoint = tcp_endpoint(free_tcp_port())
    # stdout goes to a file: the thread below owns the stderr pipe, and communicate()
    # would read (and close) that pipe under it.
    report = tempfile.TemporaryFile(mode="w+")
    checker = subprocess.Popen(
        [sys.executable, "-m", "server.cli", "device-check", "--device-id", device_id,
         "--zenoh-listen", endpoint, "--json", "--wait", str(APPEAR_S)],
        stdout=report, stderr=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
    progress: queue.Queue[str] = queue.Queue()
    assert checker.stderr is not None
    stderr = checker.stderr
    threading.Thread(target=lambda: [progress.put(line) for line in stderr],
                     daemon=True).start()
    deadline = time.monotonic() + APPEAR_S
    while "waiting up to" not in progress.get(timeout=max(0.1, deadline - time.monotonic())):
        pass
    device = subprocess.Popen([*device_argv, "--connect", endpoint],
                              stdout=subprocess.DEVNULL, env=ENV, cwd=REPO)
    try:
        checker.wait(timeout=APPEAR_S + 120)
    finally:
        for proc in (device, checker):
            proc.kill()
            proc.wait(timeout=10)
    with report:
        report.seek(0)
        return checker.returncode, json.loads(report.read())


def test_the_command_line_reports_json_and_exits_by_the_verdict():
    results = {"emulator": cli_check(emulated("cli-ok"), "cli-ok"),
               "broken": cli_check(emulated("cli-bad", "wrong-reason", script=BROKEN),
                                   "cli-bad")}
    code, doc = results["emulator"]
    assert code == 0 and doc["conforms"] is True and doc["device_id"] == "cli-ok"
    code, doc = results["broken"]
    assert code == 1 and doc["conforms"] is False
    bad = [r for r in doc["rows"] if r["status"] == "FAIL"]
    assert [(r["section"], r["rule"]) for r in bad] == [
        ("5.1", "3. joint ≥ J → BAD_JOINT, before the value checks")]
    assert "MALFORMED, expected BAD_JOINT" in bad[0]["detail"]


def test_usage_errors_are_one_line():
    proc = subprocess.run([sys.executable, "-m", "server.cli", "device-check", "--device-id",
                           "x/y", "--zenoh-listen", "tcp/127.0.0.1:1"],
                          capture_output=True, text=True, env=ENV, cwd=REPO, timeout=30)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "invalid device id" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "server.cli", "device-check", "--device-id",
                           "x"], capture_output=True, text=True, env=ENV, cwd=REPO, timeout=30)
    assert proc.returncode == 2 and "--zenoh-connect EP or --zenoh-listen EP" in proc.stderr


def test_a_device_already_up_is_checked_without_the_rules_only_its_start_shows():
    endpoint = tcp_endpoint(free_tcp_port())
    device = subprocess.Popen([*emulated("chk-up"), "--listen", endpoint],
                              stdout=subprocess.PIPE, text=True, env=ENV, cwd=REPO)
    try:
        assert device.stdout is not None and device.stdout.readline().startswith("READY")
        transport = ZenohTransport.open(zenoh_config(connect=[endpoint]))
        checker = DeviceCheck(transport, "chk-up")
        try:
            rows = checker.run(wait_s=APPEAR_S)
        finally:
            checker.close()
            transport.close()
    finally:
        device.kill()
        device.wait(timeout=10)
    print("\n" + format_table(rows))
    assert failing(rows) == set()
    v = verdicts(rows)
    assert v["token declared last: info answers at once"] == "SKIP"
    assert v["token declared last: commands answered at once"] == "SKIP"
    stream_start = next(r for r in rows if r.rule.startswith("STREAM_START"))
    assert stream_start.status == "PASS" and "not observed" in stream_start.detail
