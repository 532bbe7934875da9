"""Channels the server derives for a device that does not send them.

The console and the records read each joint's effort share `<joint>_effort_share` (0..1,
|τ_h| / (|τ_h| + |τ_device|)) on every device. Our simulated devices send it as a sensor
channel; any other device gets it here, from the human torque it measures, and NaN
("not measured") where it measures none: a hardware device's human torque is the
shadow twin's estimate (server/shadow.py), published on its own key, never invented here.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sessions.device_interface import JOINT_FIELDS

SHARE = "effort_share"


def share_channels(joints: Sequence[str]) -> tuple[str, ...]:
    return tuple(f"{j}_{SHARE}" for j in joints)


def missing_derived(joints: Sequence[str], sensors: Sequence[str]) -> tuple[str, ...]:
    """The derived channels a device with these sensor channels does not send itself."""
    return tuple(c for c in share_channels(joints) if c not in sensors)


def with_derived(rows: np.ndarray, joints: Sequence[str], derived: Sequence[str]
                 ) -> np.ndarray:
    """`rows` (channel_names order) with the `derived` columns appended."""
    if not derived:
        return rows
    n_fields = len(JOINT_FIELDS)
    out = np.empty((len(rows), rows.shape[1] + len(derived)))
    out[:, :rows.shape[1]] = rows
    h_col, d_col = JOINT_FIELDS.index("human_torque"), JOINT_FIELDS.index("device_torque")
    for k, name in enumerate(derived):
        j = list(joints).index(name.removesuffix(f"_{SHARE}"))
        human = np.abs(rows[:, 3 + n_fields * j + h_col])
        device = np.abs(rows[:, 3 + n_fields * j + d_col])
        total = human + device
        share = np.divide(human, total, out=np.zeros(len(rows)), where=total > 0)
        share[~np.isfinite(total)] = np.nan
        out[:, rows.shape[1] + k] = share
    return out
