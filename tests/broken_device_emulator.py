"""The external device emulator with one rule of docs/device-protocol.md broken on purpose,
for tests that `exotwin device-check` names the rule. Never a model for a device.

usage: broken_device_emulator.py BREAK [the emulator's options]
BREAK: wrong-reason (BAD_JOINT answered as MALFORMED), skip-ack (PAUSE never answered),
token-first (token declared 1 s before the queryable and the command subscriber),
seq-jump (seq skips 3 after 2 s), no-watchdog (never holds for want of commands),
restart-flag (STREAM_START on every 100th batch, not only the first), no-stamp (a
setpoint's stamp dropped: its reference extrapolated from its arrival, as before §5.1's
stamp).
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import external_device_emulator as emulator  # noqa: E402


class WrongReason(emulator.Device):
    def apply(self, payload, ctype, joint, n):
        status, reason, text = super().apply(payload, ctype, joint, n)
        return (status, emulator.R_MALFORMED, text) if reason == emulator.R_BAD_JOINT else (
            status, reason, text)


class SkipAck(emulator.Device):
    def handle(self, payload):
        ack = super().handle(payload)
        pause = len(payload) > 16 and payload[16] == emulator.PAUSE
        return None if pause else ack


class SeqJump(emulator.Device):
    def __init__(self, *args):
        super().__init__(*args)
        self.jump_at = self.seq + 2000

    def tick(self):
        if self.seq == self.jump_at:
            self.seq += 3
        return super().tick()


class NoWatchdog(emulator.Device):
    def tick(self):
        self.silent_ticks = 0
        return super().tick()


class RestartFlag(emulator.Device):
    def __init__(self, *args):
        super().__init__(*args)
        self.batches = 0

    def batch(self):
        self.batches += 1
        self.first = self.first or self.batches % 100 == 0
        return super().batch()


class NoStamp(emulator.Device):
    def apply(self, payload, ctype, joint, n):
        if ctype == emulator.SETPOINT and n % 2 and len(payload) == 24 + 8 * n:
            payload, n = payload[:18] + bytes([n - 1]) + payload[19:-8], n - 1
        return super().apply(payload, ctype, joint, n)


DEVICES = {"wrong-reason": WrongReason, "skip-ack": SkipAck, "seq-jump": SeqJump,
           "no-watchdog": NoWatchdog, "restart-flag": RestartFlag, "no-stamp": NoStamp}


if __name__ == "__main__":
    rule, argv = sys.argv[1], sys.argv[2:]
    if rule == "token-first":
        sys.exit(emulator.main(argv, token_first_s=1.0))
    if rule not in DEVICES:
        raise SystemExit(__doc__)
    sys.exit(emulator.main(argv, device_class=DEVICES[rule]))
