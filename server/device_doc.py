"""The parts of docs/device-protocol.md that restate numbers and names held in code.

Two blocks of the document are written from the code, between marker comments, so that
they cannot drift from it: the timing constants (watchdog, lost device, ack and info
timeouts, the command interval), per device kind the `model_parameters` names of its
parameter set with the bounds our simulated device of that kind enforces, and how far and
fast `exotwin device-check` moves a device.
tests/test_device_doc.py fails when the document and the code disagree;

    python -m server.device_doc           # rewrite the blocks in place
    python -m server.device_doc --check   # exit 1 if they are out of date
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from pathlib import Path

from fmus.devices import DEVICES
from fmus.variables import parameter_variables
from server import device_check
from server.device_host import device_info, make_device
from server.directory import DEFAULT_ACK_TIMEOUT_S, DEFAULT_INFO_TIMEOUT_S, INFO_ATTEMPTS
from server.receiver import LOST_TIMEOUT_S
from sessions.runner import PROTOCOL_EVERY
from sessions.safety import WATCHDOG_TIMEOUT_S
from sessions.simulated.virtual import CONTROL_PERIOD

DOC = Path(__file__).resolve().parents[1] / "docs" / "device-protocol.md"
# A parenthesis that cites the source papers (an equation or table, "paper: …"): a device
# maker does not have them, and the name, unit and default say what the parameter is.
_CITATION = re.compile(r"\s*\([^()]*(?:\beq\.|\bpaper\b|\bTable\b|\bseed\b)[^()]*\)")


def timing_block() -> str:
    """The protocol's timeouts and intervals as the server and our devices use them."""
    interval_ms = PROTOCOL_EVERY * CONTROL_PERIOD * 1000.0
    rows = [
        ("device watchdog", f"{WATCHDOG_TIMEOUT_S * 1000:g} ms",
         "a device that accepted no command for this long sets `WATCHDOG` and holds (§5.3)"),
        ("shortest watchdog", f"{device_check.MIN_WATCHDOG_S * 1000:g} ms",
         "a device may use a shorter watchdog time than ours, not below this "
         f"({device_check.MIN_WATCHDOG_S * 1000 / interval_ms:g} command intervals; "
         "`device-check` fails a device whose watchdog fires sooner)"),
        ("lost device", f"{LOST_TIMEOUT_S * 1000:g} ms",
         "the server declares a device lost when no state batch arrived for this long "
         "while its token stays alive and the server itself was running (§1, §5.3)"),
        ("command interval", f"{interval_ms:g} ms",
         f"during a session the server sends a SETPOINT for every {PROTOCOL_EVERY} samples "
         "it receives (at 1 kHz), or one for several batches while it catches up (§5.3)"),
        ("ack timeout", f"{DEFAULT_ACK_TIMEOUT_S * 1000:g} ms",
         "a command without an ack after this long is reported to the operator (§5.2)"),
        ("info query", f"{INFO_ATTEMPTS} × {DEFAULT_INFO_TIMEOUT_S * 1000:g} ms",
         "attempts and timeout of each, after the token appears, before the server gives "
         "the device up (§6)"),
    ]
    lines = ["| what | value | meaning |", "|---|---|---|"]
    lines += [f"| {name} | {value} | {meaning} |" for name, value, meaning in rows]
    return "\n".join(lines)


def kinds_block() -> str:
    """Per kind: joints, our simulated device's bounds, and the parameter set's names."""
    parts = []
    for kind, spec in DEVICES.items():
        device = make_device(kind)
        info = device_info(device, "doc")
        device.close()
        parts.append(f"#### `{kind}`\n")
        unit = info.joints[0].motor_command_unit
        parts.append(f"Joints, in order: {', '.join(f'`{j}`' for j in spec.joints)}. "
                     f"Our simulated device: motor command in `{unit}`, "
                     f"sensors {', '.join(f'`{s}`' for s in info.sensors) or 'none'}.\n")
        parts.append("| joint | mechanical range, rad | `max_velocity_rad_s` | `max_torque_nm` |")
        parts.append("|---|---|---|---|")
        for j in info.joints:
            parts.append(f"| {j.name} | {j.min_rad:.4f} .. {j.max_rad:.4f} | "
                         f"{j.max_velocity_rad_s:g} | {j.max_torque_nm:.4g} |")
        parts.append("")
        parts.append("| `model_parameters` name | unit | default | meaning |")
        parts.append("|---|---|---|---|")
        for v in parameter_variables(spec.default_parameters()):
            meaning = _CITATION.sub("", v.description).replace("|", "/")
            parts.append(f"| `{v.name}` | {v.unit} | {v.start:.6g} | {meaning} |")
        parts.append("")
    return "\n".join(parts).rstrip()


def check_block() -> str:
    """How far and how fast `exotwin device-check` moves a device, and how it judges it."""
    c = device_check
    return "\n".join([
        f"1. it sets POSITION mode and starts the device, and sends setpoints every "
        f"{c.SETPOINT_PERIOD_S * 1000:g} ms: a cosine from where the joints are, towards the "
        f"middle of their range, at most {c.MOTION_AMPLITUDE_RAD:g} rad away and "
        f"{c.MOTION_SPEED_RAD_S:.2f} rad/s fast;",
        f"2. after {c.ESTOP_AFTER_S:g} s, moving at the peak speed, it sends "
        f"`EMERGENCY_STOP`: the stop must take effect within {c.ESTOP_WITHIN_S * 1000:g} ms "
        f"of being sent, and every joint must be slower than {c.MOVING_RAD_S:g} rad/s within "
        f"{c.HALT_WITHIN_S * 1000:g} ms of the ack's device time, and stay so;",
        "3. it checks the refusals while latched, then `STOP` and `CLEAR_EMERGENCY_STOP`;",
        f"4. it starts the device again and sends one setpoint whose velocity is "
        f"{c.DRIFT_SPEED_RAD_S:g} rad/s, then nothing: `WATCHDOG` must come on between "
        f"{c.MIN_WATCHDOG_S * 1000:g} ms and the watchdog time (plus "
        f"{c.WATCHDOG_SLACK_TICKS} control ticks) after "
        f"that setpoint's ack, "
        f"and the joints must halt as after the e-stop; a setpoint then clears it;",
        f"5. it starts the device again and sends a setpoint at the joints' angles, "
        f"{c.DRIFT_SPEED_RAD_S:g} rad/s fast, stamped {c.STAMP_LATE_S * 1000:g} ms before "
        f"the newest sample it received: the setpoint of each sample in the "
        f"{c.STAMP_WINDOW_S * 1000:g} ms after its ack must lie within "
        f"{c.STAMP_TOLERANCE_TICKS:g} of a tick's travel of angle + velocity · (seq − stamp) "
        f"/ control_rate_hz; the same stamp again is accepted, and stamps one sample before "
        f"it, {c.STAMP_AHEAD_S * 1000:g} ms ahead of the newest sample and "
        f"{c.STAMP_STALE_S * 1000:g} ms old are refused with `OUT_OF_RANGE`; a stamped "
        f"setpoint at rest follows;",
        "6. it sends `STOP` and leaves the device in ASSIST mode.",
    ])


BLOCKS: dict[str, Callable[[], str]] = {"timing": timing_block, "kinds": kinds_block,
                                        "check": check_block}


def _markers(name: str) -> tuple[str, str]:
    return (f"<!-- generated:{name} (python -m server.device_doc) -->",
            f"<!-- end generated:{name} -->")


def render(text: str) -> str:
    """`text` with every generated block replaced by what the code says now."""
    for name, block in BLOCKS.items():
        begin, end = _markers(name)
        pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.DOTALL)
        if len(pattern.findall(text)) != 1:
            raise ValueError(f"{DOC.name}: expected one '{begin}' … '{end}' block")
        body = block()
        text = pattern.sub(lambda _m, body=body, begin=begin, end=end:
                           f"{begin}\n{body}\n{end}", text)
    return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m server.device_doc",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true",
                        help="do not write; exit 1 if the document is out of date")
    args = parser.parse_args(argv)
    current = DOC.read_text(encoding="utf-8")
    wanted = render(current)
    if args.check:
        if wanted != current:
            print(f"{DOC}: generated blocks are out of date; run python -m server.device_doc",
                  file=sys.stderr)
            return 1
        return 0
    if wanted != current:
        DOC.write_text(wanted, encoding="utf-8")
        print(f"rewrote the generated blocks of {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
