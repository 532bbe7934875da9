"""Body-segment parameters of a patient from body mass, height and sex.

Segment mass fractions, centre-of-mass positions, sagittal radii of gyration
and lengths are de Leva's (1996) adjustments of Zatsiorsky-Seluyanov's data,
the table the sit-to-stand thesis uses (its Table VI.1 lists the mass
fractions for a 70 kg man). Lengths are scaled from de Leva's reference
statures (1.741 m men, 1.735 m women) in proportion to height.

One deliberate difference from de Leva: the male thigh is 14.17 % of body
mass, as printed in the thesis' Table VI.1 (de Leva prints 14.16 %), so that
a 70 kg patient reproduces the thesis' 9.919 kg thigh exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

Sex = Literal["male", "female"]


@dataclass(frozen=True)
class SegmentRatios:
    mass_fraction: float  # of body mass
    com_fraction: float  # of segment length, from the proximal end
    gyration_fraction: float  # sagittal radius of gyration about the CoM, of segment length
    reference_length: float  # m, at the reference stature


# Proximal end: head from the vertex; trunk from the 7th cervical vertebra;
# limbs from the proximal joint; foot from the heel.
_TABLES: dict[str, dict[str, SegmentRatios]] = {
    "male": {
        "head": SegmentRatios(0.0694, 0.5976, 0.362, 0.2033),
        "trunk": SegmentRatios(0.4346, 0.4486, 0.372, 0.5319),
        "upper_arm": SegmentRatios(0.0271, 0.5772, 0.285, 0.2817),
        "forearm": SegmentRatios(0.0162, 0.4574, 0.276, 0.2689),
        "hand": SegmentRatios(0.0061, 0.7900, 0.628, 0.0862),
        "thigh": SegmentRatios(0.1417, 0.4095, 0.329, 0.4222),
        "shank": SegmentRatios(0.0433, 0.4459, 0.255, 0.4340),
        "foot": SegmentRatios(0.0137, 0.4415, 0.257, 0.2581),
    },
    "female": {
        "head": SegmentRatios(0.0668, 0.5894, 0.330, 0.2002),
        "trunk": SegmentRatios(0.4257, 0.4151, 0.357, 0.5293),
        "upper_arm": SegmentRatios(0.0255, 0.5754, 0.278, 0.2751),
        "forearm": SegmentRatios(0.0138, 0.4559, 0.261, 0.2643),
        "hand": SegmentRatios(0.0056, 0.7474, 0.531, 0.0780),
        "thigh": SegmentRatios(0.1478, 0.3612, 0.369, 0.3685),
        "shank": SegmentRatios(0.0481, 0.4416, 0.271, 0.4323),
        "foot": SegmentRatios(0.0129, 0.4014, 0.299, 0.2283),
    },
}
_REFERENCE_STATURE = {"male": 1.741, "female": 1.735}
# Ankle joint centre above the floor, as a fraction of stature (Winter's
# anthropometric proportions); de Leva gives no such figure.
ANKLE_HEIGHT_FRACTION = 0.039


@dataclass(frozen=True)
class Segment:
    """One body segment in SI units."""

    mass: float  # kg
    length: float  # m
    com: float  # m, from the proximal end
    inertia: float  # kg·m², sagittal, about the CoM


@dataclass(frozen=True)
class Patient:
    """The body measures the models scale with."""

    body_mass: float = 70.0  # kg
    height: float = 1.75  # m
    sex: Sex = "male"

    def __post_init__(self) -> None:
        if not 20.0 <= self.body_mass <= 300.0:
            raise ValueError(f"body_mass {self.body_mass} kg is outside 20–300 kg")
        if not 0.5 <= self.height <= 2.5:
            raise ValueError(f"height {self.height} m is outside 0.5–2.5 m")
        if self.sex not in _TABLES:
            raise ValueError(f"sex must be 'male' or 'female', not {self.sex!r}")


def segment(patient: Patient, name: str) -> Segment:
    """Mass, length, CoM and inertia of one segment of this patient."""
    table = _TABLES[patient.sex]
    if name not in table:
        raise ValueError(f"unknown segment {name!r}; known: {', '.join(table)}")
    r = table[name]
    length = r.reference_length * patient.height / _REFERENCE_STATURE[patient.sex]
    mass = r.mass_fraction * patient.body_mass
    return Segment(
        mass=mass,
        length=length,
        com=r.com_fraction * length,
        inertia=mass * (r.gyration_fraction * length) ** 2,
    )


def ankle_height(patient: Patient) -> float:
    """Height of the ankle joint centre above the floor (m)."""
    return ANKLE_HEIGHT_FRACTION * patient.height


@dataclass(frozen=True)
class LumpedLink:
    """A rigid link built from several segments along one line."""

    mass: float  # kg
    length: float  # m, joint to joint (or to the far end)
    com: float  # m, from the proximal joint along the link
    inertia: float  # kg·m² about the CoM


def lump(parts: list[tuple[Segment, float]], length: float) -> LumpedLink:
    """Combine segments whose CoMs lie on one line at the given distances (m)
    from the link's proximal joint; inertias add by the parallel-axis rule."""
    mass = sum(s.mass for s, _ in parts)
    com = sum(s.mass * d for s, d in parts) / mass
    inertia = sum(s.inertia + s.mass * (d - com) ** 2 for s, d in parts)
    return LumpedLink(mass=mass, length=length, com=com, inertia=inertia)


def head_arms_trunk(patient: Patient) -> LumpedLink:
    """The HAT link of a sagittal sit-to-stand model, from the hip upwards:
    trunk, head and both arms hanging beside the trunk, the shoulder taken
    at the top of the trunk segment."""
    trunk, head = segment(patient, "trunk"), segment(patient, "head")
    upper, fore, hand = (segment(patient, n) for n in ("upper_arm", "forearm", "hand"))
    top = trunk.length
    parts = [
        (trunk, trunk.length - trunk.com),  # trunk CoM is given from its top
        (head, top + head.length - head.com),  # head CoM is given from the vertex
        (both(upper), top - upper.com),
        (both(fore), top - upper.length - fore.com),
        (both(hand), top - upper.length - fore.length - hand.com),
    ]
    return lump(parts, length=top + head.length)


def both(s: Segment) -> Segment:
    """Both legs (or arms) moving in parallel, lumped into one link."""
    return Segment(mass=2 * s.mass, length=s.length, com=s.com, inertia=2 * s.inertia)
