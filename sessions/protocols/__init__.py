"""Therapy protocols, by name."""

from __future__ import annotations

from sessions.assessments.isokinetic_test import IsokineticTest
from sessions.assessments.isometric_strength import IsometricStrength
from sessions.assessments.passive_stiffness import PassiveStiffness
from sessions.assessments.range_of_motion import RangeOfMotion
from sessions.protocols.base import ProtocolError, TherapyProtocol
from sessions.protocols.cpm import ContinuousPassiveMotion
from sessions.protocols.cyclic import ElbowAssist, KneeAnkleAssist
from sessions.protocols.eccentric import ReactiveEccentric
from sessions.protocols.isokinetic import Isokinetic
from sessions.protocols.isometric import Isometric
from sessions.protocols.isotonic import Isotonic
from sessions.protocols.sit_to_stand import SitToStand

PROTOCOLS: dict[str, type[TherapyProtocol]] = {
    p.name: p for p in (ElbowAssist, KneeAnkleAssist, Isometric, Isotonic, Isokinetic,
                           SitToStand, ContinuousPassiveMotion, PassiveStiffness, IsometricStrength,
                           RangeOfMotion, IsokineticTest, ReactiveEccentric)
}


def protocol_class(name: str) -> type[TherapyProtocol]:
    if name not in PROTOCOLS:
        raise ProtocolError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


def protocols_for(kind: str) -> list[str]:
    """Names of the protocols that run on a device kind."""
    return [name for name, cls in PROTOCOLS.items() if kind in cls.kinds]
