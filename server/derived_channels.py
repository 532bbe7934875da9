"""Channels the server derives for a device that does not send them.

The console and the records read each joint's effort share `<joint>_effort_share` (0..1,
|τ_h| / (|τ_h| + |τ_device|)) on every device. Our simulated devices send it as a sensor
channel; any other device gets it here, batch by batch, from the human torque it measures
or, where it sends NaN for it (a device cannot measure its wearer), from the twin's
estimate: the same inverse dynamics the session's metrics use (sessions/human_torque.py),
so the live share and the stored one agree. The estimate is left NaN ("not measured")
where it would book something else's torque to the wearer: while the device holds with its
brakes, and while a sit-to-stand's wearer sits (the seat carries the weight).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from sessions.device_interface import HOLDING_FLAGS, JOINT_FIELDS, RunState
from sessions.human_torque import HumanTorqueModel, effort_share

SHARE = "effort_share"
_FIELDS = len(JOINT_FIELDS)


def share_channels(joints: Sequence[str]) -> tuple[str, ...]:
    return tuple(f"{j}_{SHARE}" for j in joints)


def missing_derived(joints: Sequence[str], sensors: Sequence[str]) -> tuple[str, ...]:
    """The derived channels a device with these sensor channels does not send itself."""
    return tuple(c for c in share_channels(joints) if c not in sensors)


class DerivedChannels:
    """The derived columns of one device's stream (rows in channel_names order, 1/dt Hz).

    kind, parameters: the twin's model of the device (the parameter dataclass).
    joints, sensors: as in its info document; only the share channels it lacks are added.
    """

    def __init__(self, kind: str, parameters: Any, joints: Sequence[str],
                 sensors: Sequence[str], dt: float) -> None:
        self.joints = tuple(joints)
        self.names = missing_derived(self.joints, sensors)
        self.dt = dt
        self._columns = [self.joints.index(n.removesuffix(f"_{SHARE}")) for n in self.names]
        self._model = HumanTorqueModel(kind, parameters) if self.names else None
        base = 3 + _FIELDS * len(self.joints)
        self._seated = base + list(sensors).index("seated") if "seated" in sensors else None
        self._previous: np.ndarray | None = None  # the last row, to differentiate across
        self._next_seq: int | None = None

    def _field(self, rows: np.ndarray, name: str) -> np.ndarray:
        f = JOINT_FIELDS.index(name)
        return rows[:, 3 + f:3 + _FIELDS * len(self.joints):_FIELDS]

    def _estimate(self, rows: np.ndarray, first_seq: int) -> np.ndarray:
        """The twin's human torque (N·m) per row and joint."""
        assert self._model is not None
        contiguous = self._previous is not None and first_seq == self._next_seq
        # a gap: nothing to differentiate across, the batch starts a new stream
        span = np.vstack([self._previous, rows]) if contiguous else rows
        human = self._model.estimate(self._field(span, "angle"), self._field(span, "velocity"),
                                     self._field(span, "device_torque"), self.dt)
        human = human[1:] if contiguous else human
        holding = ((rows[:, 2] != RunState.RUNNING)
                   | ((rows[:, 1].astype(np.int64) & int(HOLDING_FLAGS)) != 0))
        if self._seated is not None:
            holding |= rows[:, self._seated] != 0
        human[holding] = np.nan
        return human

    def append(self, rows: np.ndarray, first_seq: int) -> np.ndarray:
        """`rows` (consecutive seqs from first_seq) with the derived columns appended."""
        if not self.names:
            return rows
        human = self._field(rows, "human_torque")[:, self._columns]
        if not np.all(np.isfinite(human)):
            estimate = self._estimate(rows, first_seq)[:, self._columns]
            human = np.where(np.isfinite(human), human, estimate)
        device = self._field(rows, "device_torque")[:, self._columns]
        self._previous, self._next_seq = rows[-1].copy(), first_seq + len(rows)
        return np.hstack([rows, effort_share(human, device)])
