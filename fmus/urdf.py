"""URDF text for planar sagittal chains.

The sagittal plane is x–z (x forward, z up) so that Pinocchio's and viser's
default gravity (−z) apply unchanged. A link's zero angle lies along +x;
axis (0, −1, 0) turns it counter-clockwise as seen from the patient's right
side (x towards z), axis (0, 1, 0) clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass

COUNTER_CLOCKWISE = "0 -1 0"
CLOCKWISE = "0 1 0"


@dataclass(frozen=True)
class Link:
    name: str
    length: float  # m, to the next joint (or the far end); used for the drawing
    mass: float  # kg
    com: float  # m along the link
    inertia: float  # kg·m², sagittal, about the CoM
    radius: float = 0.04  # m, drawn cylinder
    rgba: str = "0.8 0.6 0.5 1"


@dataclass(frozen=True)
class Joint:
    name: str
    parent: str
    child: str
    offset: float  # m along the parent link (0 for the first joint)
    axis: str
    lower: float  # rad
    upper: float  # rad
    effort: float  # N·m
    velocity: float = 10.0  # rad/s


def _num(x: float) -> str:
    return repr(float(x))


def _inertial(link: Link) -> str:
    # The planar motion never turns about x or z; the same value there keeps
    # the tensor physical (a sphere-like body) without touching the dynamics.
    i = max(link.inertia, 0.0)
    return (
        "    <inertial>\n"
        f'      <origin xyz="{_num(link.com)} 0 0" rpy="0 0 0"/>\n'
        f'      <mass value="{_num(link.mass)}"/>\n'
        f'      <inertia ixx="{_num(i)}" ixy="0" ixz="0" iyy="{_num(i)}" iyz="0" '
        f'izz="{_num(i)}"/>\n'
        "    </inertial>\n"
    )


def _visual(link: Link) -> str:
    if link.length <= 0:
        return ""
    return (
        "    <visual>\n"
        f'      <origin xyz="{_num(link.length / 2)} 0 0" rpy="0 1.5707963267948966 0"/>\n'
        f'      <geometry><cylinder radius="{_num(link.radius)}" '
        f'length="{_num(link.length)}"/></geometry>\n'
        f'      <material name="{link.name}_colour"><color rgba="{link.rgba}"/></material>\n'
        "    </visual>\n"
    )


def point_mass(name: str, mass: float, rgba: str = "0.3 0.3 0.8 1") -> Link:
    """A load carried at a joint or link end (a sphere in the drawing)."""
    return Link(name=name, length=0.0, mass=mass, com=0.0, inertia=0.0, rgba=rgba)


def chain_urdf(
    robot: str,
    links: list[Link],
    joints: list[Joint],
    fixed: list[tuple[str, str, float]] = (),  # type: ignore[assignment]
) -> str:
    """URDF of a planar chain; `fixed` attaches extra links (name, parent, offset)."""
    out = [f'<?xml version="1.0"?>\n<robot name="{robot}">\n', '  <link name="base"/>\n']
    for link in links:
        body = _inertial(link) if link.mass > 0 else ""
        if link.length > 0:
            body += _visual(link)
        elif link.mass > 0:
            body += (
                "    <visual>\n"
                '      <geometry><sphere radius="0.06"/></geometry>\n'
                f'      <material name="{link.name}_colour">'
                f'<color rgba="{link.rgba}"/></material>\n'
                "    </visual>\n"
            )
        out.append(f'  <link name="{link.name}">\n{body}  </link>\n')
    for j in joints:
        out.append(
            f'  <joint name="{j.name}" type="revolute">\n'
            f'    <parent link="{j.parent}"/>\n'
            f'    <child link="{j.child}"/>\n'
            f'    <origin xyz="{_num(j.offset)} 0 0" rpy="0 0 0"/>\n'
            f'    <axis xyz="{j.axis}"/>\n'
            f'    <limit lower="{_num(j.lower)}" upper="{_num(j.upper)}" effort="{_num(j.effort)}" '
            f'velocity="{_num(j.velocity)}"/>\n'
            "  </joint>\n"
        )
    for name, parent, offset in fixed:
        out.append(
            f'  <joint name="{name}_mount" type="fixed">\n'
            f'    <parent link="{parent}"/>\n'
            f'    <child link="{name}"/>\n'
            f'    <origin xyz="{_num(offset)} 0 0" rpy="0 0 0"/>\n'
            "  </joint>\n"
        )
    out.append("</robot>\n")
    return "".join(out)
