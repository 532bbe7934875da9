"""The external device emulator with one rule of docs/device-protocol.md broken on purpose,
for tests that `exotwin device-check` names the rule. Never a model for a device.

usage: broken_device_emulator.py BREAK [the emulator's options]
BREAK: wrong-reason (BAD_JOINT answered as MALFORMED), skip-ack (PAUSE never answered),
token-first (token declared 1 s before the queryable and the command subscriber),
seq-jump (seq skips 3 after 2 s), no-watchdog (never holds for want of commands),
restart-flag (STREAM_START on every 100th batch, not only the first).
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


DEVICES = {"wrong-reason": WrongReason, "skip-ack": SkipAck, "seq-jump": SeqJump,
           "no-watchdog": NoWatchdog, "restart-flag": RestartFlag}


if __name__ == "__main__":
    rule, argv = sys.argv[1], sys.argv[2:]
    if rule == "token-first":
        sys.exit(emulator.main(argv, token_first_s=1.0))
    if rule not in DEVICES:
        raise SystemExit(__doc__)
    sys.exit(emulator.main(argv, device_class=DEVICES[rule]))
