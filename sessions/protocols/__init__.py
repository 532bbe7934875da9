"""Therapy protocols, by name."""

from __future__ import annotations

from sessions.protocols.base import Protocol, ProtocolError
from sessions.protocols.cyclic import ElbowAssist, KneeAnkleAssist

PROTOCOLS: dict[str, type[Protocol]] = {
    p.name: p for p in (ElbowAssist, KneeAnkleAssist)
}


def protocol_class(name: str) -> type[Protocol]:
    if name not in PROTOCOLS:
        raise ProtocolError(f"unknown protocol {name!r}; known: {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]
