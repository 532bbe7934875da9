"""`exotwin run --assist-as-needed TARGET=VALUE`: a headless session with assist-as-needed
(sessions/assist_as_needed.py) switched on from its start, within the bounds of k_g given
with --aan-min and --aan-max (every joint, or JOINT=VALUE for one), moving at most
--aan-step per repetition over the last --aan-window repetitions. Values are fractions,
as the protocol's assist_gain is set (0.3 is 30 %); a range target is the fraction of the
range reached (0.9), an effort share a fraction, a tracking error in deg RMS."""

from __future__ import annotations

import argparse

from fmus.devices import device
from server.errors import UsageError
from sessions.assist_as_needed import TARGETS, AdaptationSettings


def add_assist_arguments(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("assist-as-needed (with --headless)")
    group.add_argument("--assist-as-needed", metavar="TARGET=VALUE",
                       help=f"adapt k_g after each repetition toward a target: "
                            f"{', '.join(TARGETS)} (e.g. range=0.9)")
    group.add_argument("--aan-min", action="append", metavar="[JOINT=]K_G",
                       help="the lowest k_g, every joint's or one's (repeatable)")
    group.add_argument("--aan-max", action="append", metavar="[JOINT=]K_G",
                       help="the highest k_g, every joint's or one's (repeatable)")
    group.add_argument("--aan-step", type=float, default=0.05, metavar="K_G",
                       help="the largest change of k_g per repetition (default 0.05)")
    group.add_argument("--aan-window", type=int, default=3, metavar="N",
                       help="repetitions averaged (default 3)")


def adaptation_from_args(args: argparse.Namespace, kind: str) -> AdaptationSettings | None:
    """The assist-as-needed the command asks for on a device of `kind`, or None; a
    UsageError for a malformed value (what the device would refuse is checked with the
    session's k_g, AdaptationSettings.check)."""
    if args.assist_as_needed is None:
        if args.aan_min or args.aan_max:
            raise UsageError("--aan-min and --aan-max bound --assist-as-needed: give its "
                             "target too")
        return None
    target, sep, value = args.assist_as_needed.partition("=")
    if not sep or target not in TARGETS:
        raise UsageError(f"--assist-as-needed takes TARGET=VALUE with a target of "
                         f"{', '.join(TARGETS)}, not {ascii(args.assist_as_needed)}")
    if not args.aan_min or not args.aan_max:
        raise UsageError("--assist-as-needed needs the bounds of k_g: --aan-min and "
                         "--aan-max")
    joints = device(kind).joints
    return AdaptationSettings(target, _number("--assist-as-needed", value),
                              _per_joint("--aan-min", args.aan_min, joints, kind),
                              _per_joint("--aan-max", args.aan_max, joints, kind),
                              args.aan_step, args.aan_window)


def _per_joint(option: str, values: list[str], joints: tuple[str, ...], kind: str
               ) -> dict[str, float]:
    """Each joint's value from `option`'s values in order: VALUE sets every joint's,
    JOINT=VALUE one's; every joint must end with one."""
    out: dict[str, float] = {}
    for text in values:
        joint, sep, value = text.rpartition("=")
        if not sep:
            out |= dict.fromkeys(joints, _number(option, value))
        elif joint in joints:
            out[joint] = _number(option, value)
        else:
            raise UsageError(f"{option}: {kind} has no joint {ascii(joint)}; it has "
                             f"{', '.join(joints)}")
    missing = [j for j in joints if j not in out]
    if missing:
        raise UsageError(f"{option}: no value for {', '.join(missing)}")
    return out


def _number(option: str, text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise UsageError(f"{option}: {ascii(text)} is not a number") from None

