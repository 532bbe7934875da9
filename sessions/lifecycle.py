"""One session's lifecycle, the same for headless runs, live runs, the console and the CLI.

    preparing ─▶ running ⇄ held (therapist, watchdog, safe stop, e-stop, lost device)
                    └──────────┴─▶ completed | incomplete | stopped | aborted

While the session is held the protocol's clock and its repetition counting stand
still (the runner does not step it), and the held samples are left out of the
patient's torque estimates: a holding device's brake torque is not the patient's.

The outcome is decided here, from what the protocol reports, and always carries a
reason a clinician can read:
- completed: the protocol's goal was met (every repetition, every posture reached);
- incomplete: the protocol ran but gave up short of its goal (a posture not reached,
  a patient who could not lift the load), or the device fell silent for longer than
  SIGNAL_LOSS_LIMIT_S;
- stopped: the therapist, a safe stop or an emergency stop ended it;
- aborted: the session failed (the device left, refused to start, finishing failed).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import Any

import numpy as np

# A watchdog or lost-device hold ends the session as incomplete after this long (s)
# without data; before that, it resumes only when the data flow again and the
# therapist resumes it.
SIGNAL_LOSS_LIMIT_S = 60.0


class Stage(StrEnum):
    PREPARING = "preparing"
    RUNNING = "running"
    HELD = "held"
    COMPLETED = "completed"
    INCOMPLETE = "incomplete"
    STOPPED = "stopped"
    ABORTED = "aborted"


class HoldCause(StrEnum):
    THERAPIST = "therapist"
    WATCHDOG = "watchdog"
    SAFE_STOP = "safe_stop"
    ESTOP = "estop"
    LOST_DEVICE = "lost_device"

    @property
    def signal_loss(self) -> bool:
        """The device heard nothing (watchdog) or we heard nothing (lost device)."""
        return self in (HoldCause.WATCHDOG, HoldCause.LOST_DEVICE)

    @property
    def latching(self) -> bool:
        """Released only by clearing the device, never by a resume."""
        return self in (HoldCause.SAFE_STOP, HoldCause.ESTOP)


# a later hold of a stronger cause takes over the present one
_STRENGTH = {HoldCause.THERAPIST: 0, HoldCause.WATCHDOG: 1, HoldCause.LOST_DEVICE: 2,
             HoldCause.SAFE_STOP: 3, HoldCause.ESTOP: 4}


@dataclass(frozen=True)
class Outcome:
    status: str  # completed, incomplete, stopped or aborted (sessions.store.END_STATUSES)
    reason: str


@dataclass
class Hold:
    cause: HoldCause
    start_tick: int
    message: str
    end_tick: int | None = None


class Lifecycle:
    """Stage and hold intervals of one session, in its ticks (control periods)."""

    def __init__(self) -> None:
        self.stage = Stage.PREPARING
        self.holds: list[Hold] = []

    @property
    def hold(self) -> Hold | None:
        """The hold in force, if any."""
        return self.holds[-1] if self.holds and self.holds[-1].end_tick is None else None

    @property
    def held(self) -> bool:
        return self.hold is not None

    @property
    def ended(self) -> bool:
        return self.stage not in (Stage.PREPARING, Stage.RUNNING, Stage.HELD)

    def start(self) -> None:
        if self.stage is Stage.PREPARING:
            self.stage = Stage.RUNNING

    def begin_hold(self, cause: HoldCause, tick: int, message: str) -> bool:
        """Hold from `tick`; False when a hold as strong is already in force."""
        present = self.hold
        if present is not None:
            if _STRENGTH[cause] <= _STRENGTH[present.cause]:
                return False
            present.end_tick = tick
        self.holds.append(Hold(cause, tick, message))
        if not self.ended:
            self.stage = Stage.HELD
        return True

    def release(self, tick: int) -> Hold | None:
        """End the hold in force at `tick`; the hold released, or None."""
        present = self.hold
        if present is None:
            return None
        present.end_tick = max(tick, present.start_tick)
        if not self.ended:
            self.stage = Stage.RUNNING
        return present

    def held_ticks(self, tick: int) -> int:
        """Ticks held up to `tick`."""
        return sum(min(tick, h.end_tick if h.end_tick is not None else tick) - h.start_tick
                   for h in self.holds if h.start_tick < tick)

    def active_ticks(self, tick: int) -> int:
        """The protocol's clock at session tick `tick`, in ticks: held time left out."""
        return tick - self.held_ticks(tick)

    def signal_lost_for(self, tick: int, dt: float) -> float:
        """Seconds the present watchdog or lost-device hold has lasted (0 without one)."""
        present = self.hold
        if present is None or not present.cause.signal_loss:
            return 0.0
        return (tick - present.start_tick) * dt

    def end(self, outcome: Outcome) -> Outcome:
        self.stage = Stage(outcome.status)
        return outcome


def held_mask(events: list[Any], n: int) -> np.ndarray:
    """Samples (of n) recorded while the session was held, from its held/released
    events: the store's record of the holds, so metrics recomputed later agree."""
    mask = np.zeros(n, dtype=bool)
    start: int | None = None
    for e in events:
        if e.kind == "held" and start is None:
            start = e.tick
        elif e.kind == "released" and start is not None:
            mask[start:e.tick] = True
            start = None
    if start is not None:
        mask[start:] = True
    return mask


def repetitions_done(protocol: Any) -> str:
    """'2 of 4 repetitions', or '2 repetitions' for a protocol without a planned count."""
    planned = protocol.params.get("reps")
    if planned is None:
        return f"{protocol.completed} repetitions"
    return f"{protocol.completed} of {int(planned)} repetitions"


def protocol_outcome(protocol: Any, stopped_by: str = "") -> Outcome:
    """What a protocol's end means for the record. `stopped_by`: who or what ended a
    session whose protocol had not finished (the therapist, a shutdown, a time limit)."""
    count = repetitions_done(protocol)
    where = f"phase {protocol.ended_in or protocol.phase}, repetition {protocol.repetition}"
    if protocol.goal_met:
        return Outcome("completed", f"{protocol.title}: {count} done")
    if protocol.aborted:
        return Outcome("stopped", f"{protocol.end_reason} ({where}; {count} done)")
    if protocol.done:
        return Outcome("incomplete", f"{protocol.end_reason} ({where}; {count} done)")
    return Outcome("stopped", f"stopped by {stopped_by or 'request'} ({where}; {count} done)")


def signal_loss_outcome(hold: Hold, limit_s: float, protocol: Any) -> Outcome:
    """A watchdog or lost-device hold that outlasted its limit (SIGNAL_LOSS_LIMIT_S unless
    the server was told otherwise)."""
    count = repetitions_done(protocol)
    return Outcome("incomplete", f"no data for {limit_s:g} s ({hold.message}); the session "
                                 f"ended at that limit (phase {protocol.phase}; {count} done)")


def failure_outcome(what: str, exc: BaseException) -> Outcome:
    return Outcome("aborted", f"{what} failed: {type(exc).__name__}: {exc}")
