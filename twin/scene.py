"""The 3D twin: the patient's body and the exoskeleton moving with telemetry, and what the
therapist must see on them.

    patient body + device kind ─▶ figure (fmus.devices Figure, fmus.anthropometry) ─▶ TwinScene
    telemetry row ─▶ pose_from_row ─▶ TwinPose ─▶ TwinScene.frame(pose) ─▶ TwinFrame
                                                   (numbers only: any thread)
    TwinFrame ─▶ TwinScene.apply(frame)   (scene messages: on viser's loop, twin/pose_stream.py)
    range of motion (rad) ─────────────────────▶ arcs at each joint
    shadow-mode estimate (angles) ─────────────▶ a translucent ghost of the device's URDF

Geometry: every device is a planar chain drawn in the x–z plane (fmus/urdf.py), seen from
the patient's right side (−y); the patient faces +x. A link's direction is its *world angle*
from +x towards +z. Telemetry angles are the device's joint angles, except for the
knee–ankle device whose angles are the paper's absolute θ1, θ2 (the registry's
`link_angles` gives each link's world angle).

What is drawn, in colours that tell the patient from the machine:
- the patient's segments (skin), each a cylinder of the de Leva length of this patient and
  of the radius of a cylinder of the segment's mass at the density of the body;
- the exoskeleton: a steel frame bar beside each segment, blue cuffs around it, a navy
  actuator at each joint; the floor and the chair where the exercise has them;
- torques as arcs around each joint, the patient's orange and the device's blue, turning
  the way the torque turns the link, their sweep proportional to the torque;
- the allowed range as a green arc with red limit ticks, the centre of mass over the feet.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from fmus.anthropometry import Patient, ankle_height, segment
from fmus.devices import DEVICES, device

HUMAN_RGB = (235, 120, 30)
DEVICE_RGB = (40, 110, 220)
RANGE_RGB = (30, 160, 80)
LIMIT_RGB = (200, 40, 40)
COM_OK_RGB = (30, 160, 80)
COM_OUT_RGB = (230, 120, 0)
SKIN_RGB = (226, 178, 146)
FRAME_RGB = (120, 128, 140)  # the exoskeleton's bars: brushed steel
CUFF_RGB = (20, 90, 200)
ACTUATOR_RGB = (25, 40, 85)
CHAIR_RGB = (140, 100, 60)
BODY_DENSITY_KG_M3 = 1050.0  # about that of soft tissue and bone together
# A torque of the registry's torque_reference_nm (about the limb's largest static torque)
# sweeps this far round its joint: long enough to read, short of a closed circle.
FULL_SWEEP_RAD = math.radians(150.0)
ARC_POINTS = 24
HEAD_POINTS = 2  # the arrowhead's two strokes
HEAD_LENGTH_M = 0.03
CUFF_WIDTH_M = 0.04
CUFF_AT = (0.3, 0.75)  # along each segment, of its length
ACTUATOR_RADIUS_M = 0.045
GAP_M = 0.012  # between the skin and what the exoskeleton puts beside it
# Browsers often draw without a GPU (software WebGL): no shadows and coarse cylinders keep
# a page responsive while the twin moves at the pose rate.
LIGHT_MESH: dict[str, Any] = {"radial_segments": 16, "cast_shadow": False, "receive_shadow": False}
LIGHT_BOX: dict[str, Any] = {"cast_shadow": False, "receive_shadow": False}
# Poses are sent rounded to 0.1 mm (and quaternions to 1e-4): finer than a screen shows,
# coarse enough that a twin at rest sends nothing new.
SENT_DECIMALS = 4

@dataclass(frozen=True)
class TwinPose:
    """One moment of the device, in the units of its telemetry (rad, N·m, m)."""

    angles: np.ndarray  # telemetry joint angles
    human_torque: np.ndarray  # NaN when not measured
    device_torque: np.ndarray
    com: tuple[float, float] | None = None  # sit-to-stand: centre of mass (forward, up), m


@dataclass(frozen=True)
class TwinFrame:
    """Everything one pose changes in the scene, computed and not yet sent."""

    pose: TwinPose
    link_positions: np.ndarray  # (n, 3) m, each link's joint
    link_wxyz: np.ndarray  # (n, 4)
    range_arcs: tuple[np.ndarray, ...]  # per joint (ARC_POINTS, 2, 3)
    limit_ticks: np.ndarray  # (2n, 2, 3)
    human_arcs: np.ndarray  # (n·(ARC_POINTS+HEAD_POINTS), 2, 3)
    device_arcs: np.ndarray
    com: tuple[float, float] | None


def urdf_text(kind: str, patient: Patient | None) -> str:
    """The device's URDF with its limb segments scaled to the patient."""
    return DEVICES[kind].urdf(device_parameters(kind, patient))


def device_parameters(kind: str, patient: Patient | None) -> object:
    spec = DEVICES[kind]
    return spec.for_patient(patient) if patient is not None else spec.default_parameters()


def urdf_configuration(kind: str, angles: np.ndarray) -> np.ndarray:
    """URDF joint values for telemetry angles."""
    a = np.asarray(angles, dtype=float)
    return device(kind).to_rigid(a, np.zeros_like(a), np.zeros_like(a))[0]


def link_world_angles(kind: str, angles: np.ndarray) -> np.ndarray:
    """World angle (from +x towards +z) of the link each joint turns."""
    return device(kind).link_angles(np.asarray(angles, dtype=float))


def torque_direction(kind: str, angles: np.ndarray) -> np.ndarray:
    """+1 where a positive joint torque turns its link counter-clockwise in the drawing."""
    base = link_world_angles(kind, angles)
    signs = np.empty(len(base))
    for j in range(len(base)):
        moved = np.array(angles, dtype=float)
        moved[j] += 1e-3
        signs[j] = 1.0 if link_world_angles(kind, moved)[j] > base[j] else -1.0
    return signs


def range_world_angles(kind: str, angles: np.ndarray, joint: int, low: float, high: float
                       ) -> tuple[float, float]:
    """World angles of joint `joint`'s link at the two ends of its allowed range, the other
    joints where they are now."""
    ends = []
    for value in (low, high):
        moved = np.array(angles, dtype=float)
        moved[joint] = value
        ends.append(float(link_world_angles(kind, moved)[joint]))
    return ends[0], ends[1]


def arc_points(centre: np.ndarray, radius: float, start: float, end: float, y: float,
               n: int = ARC_POINTS) -> np.ndarray:
    """(n + 1, 3) points of a circular arc in the plane at `y`."""
    t = np.linspace(start, end, n + 1)
    return np.column_stack([centre[0] + radius * np.cos(t), np.full_like(t, y),
                            centre[2] + radius * np.sin(t)])


def arc_segments(centre: np.ndarray, radius: float, start: float, end: float, y: float,
                 n: int = ARC_POINTS) -> np.ndarray:
    """(n, 2, 3) line segments of a circular arc in the plane at `y`."""
    pts = arc_points(centre, radius, start, end, y, n)
    return np.stack([pts[:-1], pts[1:]], axis=1)


def torque_arc(centre: np.ndarray, radius: float, start: float, torque: float,
               reference: float, sign: float, y: float) -> np.ndarray:
    """(ARC_POINTS + HEAD_POINTS, 2, 3) segments: an arc from the link's direction `start`
    that sweeps FULL_SWEEP_RAD·|torque|/reference (at most a full sweep) the way the torque
    turns the link, with an arrowhead at its end. Not measured (NaN) or zero: nothing (all
    segments collapsed onto the joint)."""
    out = np.zeros((ARC_POINTS + HEAD_POINTS, 2, 3))
    out[:, :, 0], out[:, :, 1], out[:, :, 2] = centre[0], y, centre[2]
    if not math.isfinite(torque) or torque == 0.0:
        return out
    turn = math.copysign(1.0, torque) * sign
    sweep = turn * min(abs(torque) / reference, 1.0) * FULL_SWEEP_RAD
    out[:ARC_POINTS] = arc_segments(centre, radius, start, start + sweep, y)
    end = start + sweep
    tip = np.array([centre[0] + radius * math.cos(end), y, centre[2] + radius * math.sin(end)])
    tangent = turn * np.array([-math.sin(end), 0.0, math.cos(end)])  # the way it turns
    radial = np.array([math.cos(end), 0.0, math.sin(end)])
    for k, side in enumerate((-1.0, 1.0)):
        back = tip - HEAD_LENGTH_M * (tangent * math.cos(0.45) + side * radial * math.sin(0.45))
        out[ARC_POINTS + k] = (tip, back)
    return out


def segment_radius(mass_kg: float, length_m: float) -> float:
    """The radius of a cylinder of this mass and length at the body's density (m)."""
    return math.sqrt(mass_kg / (BODY_DENSITY_KG_M3 * math.pi * length_m))


def foot_support(patient: Patient | None) -> tuple[float, float]:
    """Heel and toe positions along x from the ankle (m). De Leva gives the foot's length
    only; the ankle is drawn at a quarter of it from the heel, a common approximation."""
    length = segment(patient or Patient(), "foot").length
    return -0.25 * length, 0.75 * length


def wxyz_about_y(world_angle: float) -> tuple[float, float, float, float]:
    """The rotation that turns +x to the world angle (from +x towards +z): about −y."""
    return (math.cos(world_angle / 2), 0.0, -math.sin(world_angle / 2), 0.0)


# a viser cylinder stands along its z: these turn it along x, and along y
ALONG_X = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)
ALONG_Y = (math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.0)


@dataclass(frozen=True)
class BodySegment:
    """One of the patient's segments as drawn: where it starts along its carrier (m), its
    length and radius (m)."""

    name: str
    start: float
    length: float
    radius: float


def body_segments(names: Sequence[str], patient: Patient, start: float = 0.0
                  ) -> list[BodySegment]:
    """Segments laid end to end from `start`, each of this patient's de Leva length."""
    out = []
    for name in names:
        s = segment(patient, name)
        out.append(BodySegment(name, start, s.length, segment_radius(s.mass, s.length)))
        start += s.length
    return out


class TwinScene:
    """The 3D view of one device and its patient, in one browser (a client) or in every
    one (the server). `frame` only computes; `apply` and the constructor send scene
    messages, so they run where viser's messages are queued safely (twin/pose_stream.py)."""

    def __init__(self, server: viser.ViserServer | viser.ClientHandle, kind: str,
                 joints: Sequence[str],
                 patient: Patient | None = None, root: str = "/twin") -> None:
        self.server, self.kind, self.joints, self.root = server, kind, tuple(joints), root
        self.patient = patient or Patient()
        self.model = yourdfpy.URDF.load(io.StringIO(urdf_text(kind, patient)),
                                        build_scene_graph=True, load_meshes=True)
        movable = [j for j in self.model.joint_map.values() if j.type == "revolute"]
        self.links = tuple(j.child for j in movable)
        # joint positions along their parent link (m): the chain's geometry
        self._offsets = np.array([float(j.origin[0, 3]) for j in movable])
        self._lengths = np.append(self._offsets[1:], _last_length(self.model, movable[-1]))
        spec = DEVICES[kind]
        figure = spec.figure
        self.segments = {link: body_segments(figure.links.get(link, ()), self.patient)
                         for link in self.links}
        self.base_segments = [(body_segments([name], self.patient,
                                             foot_support(self.patient)[0] if name == "foot"
                                             else 0.0)[0], angle)
                              for name, angle in figure.base]
        radii = [s.radius for segs in self.segments.values() for s in segs] + \
                [s.radius for s, _ in self.base_segments] + [0.04]
        # overlays sit between the body (and the exoskeleton beside it) and the camera
        self.front = -(max(radii) + 2 * GAP_M + 0.05)
        # arcs in proportion to the limb, legible on the arm and on the whole body
        self.range_radius = max(0.12, 0.3 * float(np.mean(self._lengths)))
        self._frame = server.scene.add_frame(root, show_axes=False)
        self._floor = None
        self._support: tuple[float, float] | None = None
        if any(name == "foot" for name, _ in figure.base):
            self._floor = -ankle_height(self.patient)
            self._support = foot_support(self.patient)
        self._add_environment(figure.chair)
        self._add_base_parts()
        self._link_frames = [server.scene.add_frame(f"{root}/link/{link}", show_axes=False)
                             for link in self.links]
        for frame, link, length in zip(self._link_frames, self.links, self._lengths,
                                       strict=True):
            self._add_link_parts(frame.name, link, float(length))
        n = len(self.joints)
        self._range = np.zeros((n, 2))
        self._arcs = [self._lines(f"range/{name}", ARC_POINTS, RANGE_RGB, 4.0)
                      for name in self.joints]
        self._limit_ticks = self._lines("range/limits", 2 * n, LIMIT_RGB, 5.0)
        per_arc = ARC_POINTS + HEAD_POINTS
        self._human = self._lines("torque/human", n * per_arc, HUMAN_RGB, 6.0)
        self._device = self._lines("torque/device", n * per_arc, DEVICE_RGB, 6.0)
        self._com = self._com_line = None
        if spec.shows_balance and self._floor is not None:
            self._com = server.scene.add_icosphere(f"{root}/com", radius=0.035,
                                                   color=COM_OK_RGB)
            self._com_line = self._lines("com_line", 1, COM_OK_RGB, 2.0)
        self._ghost: ViserUrdf | None = None
        self.last_pose: TwinPose | None = None
        self._sent: dict[tuple[int, str], Any] = {}  # (handle, property) → value last sent

    # ------------------------------------------------------------------ building

    def _lines(self, name: str, n: int, rgb: tuple[int, int, int], pixels: float
               ) -> viser.LineSegmentsHandle:
        return self.server.scene.add_line_segments(
            f"{self.root}/{name}", np.zeros((n, 2, 3)), rgb, thickness=pixels,
            thickness_units="screen")

    def _box(self, name: str, **props: Any) -> None:
        self.server.scene.add_box(name, **props, **LIGHT_BOX)

    def _cylinder_x(self, name: str, start: float, length: float, radius: float,
                    rgb: tuple[int, int, int], y: float = 0.0) -> None:
        """A cylinder along its carrier's +x from `start`."""
        self.server.scene.add_cylinder(name, radius=radius, height=length, color=rgb,
                                       wxyz=ALONG_X, position=(start + length / 2, y, 0.0),
                                       **LIGHT_MESH)

    def _add_segment(self, carrier: str, seg: BodySegment, exo_length: float) -> None:
        """A body segment, the exoskeleton's bar beside it over `exo_length` and its cuffs
        (no bar and no cuffs where exo_length is 0)."""
        self._cylinder_x(f"{carrier}/body_{seg.name}", seg.start, seg.length, seg.radius,
                         SKIN_RGB)
        if exo_length <= 0:
            return
        bar_y = -(seg.radius + GAP_M + 0.012)
        self._box(f"{carrier}/exo_frame_{seg.name}", color=FRAME_RGB,
                                  dimensions=(exo_length, 0.018, 0.03),
                                  position=(max(seg.start, 0.0) + exo_length / 2, bar_y, 0.0))
        for k, at in enumerate(CUFF_AT):
            x = max(seg.start, 0.0) + at * exo_length
            self._cylinder_x(f"{carrier}/exo_cuff_{seg.name}_{k}", x - CUFF_WIDTH_M / 2,
                             CUFF_WIDTH_M, seg.radius + GAP_M, CUFF_RGB)

    def _add_link_parts(self, carrier: str, link: str, length: float) -> None:
        segs = self.segments[link]
        for k, seg in enumerate(segs):
            # the exoskeleton spans the link (joint to joint), on its first segment
            self._add_segment(carrier, seg, min(length, 0.9 * seg.length) if k == 0 else 0.0)
        radius = segs[0].radius if segs else 0.04
        if not segs:  # a link without a body segment: the device's own bar
            self._box(f"{carrier}/exo_frame", color=FRAME_RGB,
                                      dimensions=(length, 0.03, 0.03),
                                      position=(length / 2, 0.0, 0.0))
        self.server.scene.add_cylinder(
            f"{carrier}/exo_actuator", radius=ACTUATOR_RADIUS_M, height=0.06,
            color=ACTUATOR_RGB, wxyz=ALONG_Y, position=(0.0, -(radius + GAP_M + 0.05), 0.0),
            **LIGHT_MESH)

    def _add_base_parts(self) -> None:
        for seg, angle in self.base_segments:
            carrier = f"{self.root}/base_{seg.name}"
            self.server.scene.add_frame(carrier, show_axes=False, wxyz=wxyz_about_y(angle))
            # the fixed part of the device holds the base segment (upper-arm frame, foot plate)
            self._add_segment(carrier, seg, 0.8 * seg.length)

    def _add_environment(self, chair: bool) -> None:
        if self._floor is None:
            return
        self.server.scene.add_grid(f"{self.root}/floor", width=2.0, height=2.0, plane="xy",
                                   cell_size=0.1, section_size=0.5,
                                   position=(0.0, 0.0, self._floor))
        seat = getattr(device_parameters(self.kind, self.patient), "chair_height", 0.0)
        if not chair or seat <= 0:
            return  # the device's parameters say whether there is a chair (0: none)
        hip = self.joint_positions(np.array(DEVICES[self.kind].reference_postures["seated"]))[-1]
        depth, width, top = 0.42, 0.44, self._floor + seat
        centre_x = hip[0] + 0.12  # the seat reaches from behind the hip towards the knee
        self._box(f"{self.root}/chair/seat", color=CHAIR_RGB,
                                  dimensions=(depth, width, 0.04),
                                  position=(centre_x, 0.0, top - 0.02))
        self._box(f"{self.root}/chair/back", color=CHAIR_RGB,
                                  dimensions=(0.04, width, 0.45),
                                  position=(centre_x - depth / 2 - 0.02, 0.0, top + 0.22))
        for i, (dx, dy) in enumerate(((-1, -1), (-1, 1), (1, -1), (1, 1))):
            self._box(
                f"{self.root}/chair/leg{i}", color=CHAIR_RGB, dimensions=(0.03, 0.03, seat),
                position=(centre_x + dx * (depth / 2 - 0.02), dy * (width / 2 - 0.02),
                          self._floor + seat / 2))

    # ------------------------------------------------------------------ inputs

    def set_range(self, range_of_motion: np.ndarray) -> None:
        """The allowed range per joint (rad, in telemetry angles), drawn from the next frame."""
        self._range = np.array(range_of_motion, dtype=float).reshape(len(self.joints), 2)

    def set_ghost(self, angles: np.ndarray | None) -> None:
        """Shadow mode: the twin's estimate drawn translucent over the measured device."""
        if angles is None:
            if self._ghost is not None:
                self._ghost.show_visual = False
            return
        if self._ghost is None:
            self._ghost = ViserUrdf(self.server, self.model, root_node_name=f"{self.root}/ghost",
                                    mesh_color_override=(0.6, 0.8, 1.0, 0.35))
        self._ghost.show_visual = True
        self._ghost.update_cfg(urdf_configuration(self.kind, angles))

    # ------------------------------------------------------------------ drawing

    def joint_positions(self, angles: np.ndarray) -> np.ndarray:
        """(n, 3) world positions of the joints for telemetry angles."""
        world = link_world_angles(self.kind, angles)
        points = np.zeros((len(self.joints), 3))
        for j in range(1, len(self.joints)):
            a = world[j - 1]
            points[j] = points[j - 1] + self._offsets[j] * np.array([math.cos(a), 0, math.sin(a)])
        return points

    def frame(self, pose: TwinPose) -> TwinFrame:
        """What `pose` changes in the scene (numbers only; sends nothing)."""
        angles = np.asarray(pose.angles, dtype=float)
        world = link_world_angles(self.kind, angles)
        joints = self.joint_positions(angles)
        arcs, ticks = self._range_lines(angles, joints)
        human, dev = self._torque_arcs(pose, angles, world, joints)
        return TwinFrame(pose, joints, np.array([wxyz_about_y(a) for a in world]), arcs,
                         ticks, human, dev, pose.com)

    def apply(self, frame: TwinFrame) -> None:
        """Move the twin to `frame` (one batch of scene messages): only what changed is
        sent (a fixed joint's range arcs, a link that did not move, stay as they are)."""
        with self.server.atomic():
            for handle, position, wxyz in zip(self._link_frames, frame.link_positions,
                                              frame.link_wxyz, strict=True):
                self._send(handle, "position", tuple(np.round(position, SENT_DECIMALS)))
                self._send(handle, "wxyz", tuple(np.round(wxyz, SENT_DECIMALS)))
            for handle, arc in zip(self._arcs, frame.range_arcs, strict=True):
                self._send_points(handle, arc)
            self._send_points(self._limit_ticks, frame.limit_ticks)
            self._send_points(self._human, frame.human_arcs)
            self._send_points(self._device, frame.device_arcs)
            if self._com is not None and frame.com is not None:
                self._draw_com(*frame.com)
        self.last_pose = frame.pose

    def _send(self, handle: Any, prop: str, value: Any, sent: Any = None) -> None:
        """`handle.prop = value` (or `sent`, value's form for viser), unless `value` is
        what was sent last."""
        key = (id(handle), prop)
        if self._sent.get(key) != value:
            self._sent[key] = value
            setattr(handle, prop, value if sent is None else sent)

    def _send_points(self, handle: viser.LineSegmentsHandle, points: np.ndarray) -> None:
        """Line segments' points (float32, as sent), unless unchanged since the last."""
        shown = np.round(points, SENT_DECIMALS).astype(np.float32)
        self._send(handle, "points", shown.tobytes(), shown)

    def show(self, pose: TwinPose) -> None:
        """Compute and apply in one go (for callers already where messages are sent)."""
        self.apply(self.frame(pose))

    def _range_lines(self, angles: np.ndarray, joints: np.ndarray
                     ) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        ticks = np.zeros((2 * len(self.joints), 2, 3))
        arcs = []
        r = self.range_radius
        for j in range(len(self.joints)):
            lo, hi = range_world_angles(self.kind, angles, j, *self._range[j])
            arcs.append(arc_segments(joints[j], r, lo, hi, self.front))
            for k, a in enumerate((lo, hi)):
                d = np.array([math.cos(a), 0.0, math.sin(a)])
                inner, outer = joints[j] + 0.6 * r * d, joints[j] + 1.4 * r * d
                inner[1] = outer[1] = self.front
                ticks[2 * j + k] = (inner, outer)
        return tuple(arcs), ticks

    def _torque_arcs(self, pose: TwinPose, angles: np.ndarray, world: np.ndarray,
                     joints: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        signs = torque_direction(self.kind, angles)
        reference = device(self.kind).torque_reference_nm
        out = []
        for torque, radius in ((pose.human_torque, 0.7 * self.range_radius),
                               (pose.device_torque, 1.3 * self.range_radius)):
            out.append(np.concatenate([
                torque_arc(joints[j], radius, float(world[j]), float(torque[j]), reference,
                           float(signs[j]), self.front) for j in range(len(self.joints))]))
        return out[0], out[1]

    def _draw_com(self, forward: float, up: float) -> None:
        assert self._com is not None and self._com_line is not None
        assert self._support is not None and self._floor is not None
        heel, toe = self._support
        colour = COM_OK_RGB if heel <= forward <= toe else COM_OUT_RGB
        self._send(self._com, "position",
                   tuple(np.round((forward, self.front, up), SENT_DECIMALS)))
        self._send(self._com, "color", colour)
        self._send_points(self._com_line, np.array([[[forward, self.front, up],
                                                     [forward, self.front, self._floor]]]))
        self._send(self._com_line, "colors", colour, np.array(colour, dtype=np.uint8))

    def remove(self) -> None:
        self._frame.remove()


def _last_length(model: yourdfpy.URDF, joint: yourdfpy.Joint) -> float:
    """Length of the last link: its drawn cylinder (fixed loads sit at its end)."""
    link = model.link_map[joint.child]
    for visual in link.visuals:
        if visual.geometry.cylinder is not None:
            return float(visual.geometry.cylinder.length)
    return 0.3


def pose_from_row(kind: str, joints: Sequence[str], index: dict[str, int], row: np.ndarray
                  ) -> TwinPose:
    """The twin's pose from one telemetry row (channel → column `index`)."""
    angle = np.array([row[index[f"{j}_angle"]] for j in joints])
    human = np.array([row[index[f"{j}_human_torque"]] for j in joints])
    device = np.array([row[index[f"{j}_device_torque"]] for j in joints])
    com = None
    if "com_x" in index and "com_y" in index:
        com = (float(row[index["com_x"]]), float(row[index["com_y"]]))
    return TwinPose(angle, human, device, com)


Camera = tuple[tuple[float, float, float], tuple[float, float, float]]


def camera_view(kind: str) -> Camera:
    """Camera position and target showing the device from the patient's right side."""
    return device(kind).camera


def camera_presets(kind: str) -> dict[str, Camera]:
    """The views a therapist picks from: the side (the registry's camera, which frames the
    device) and the front (the same distance, turned round the target to face the patient,
    who faces +x)."""
    position, target = device(kind).camera
    side = np.subtract(position, target)
    distance = math.hypot(side[0], side[1])
    front = (target[0] + distance, target[1], target[2] + side[2])
    return {"side": (position, target), "front": (front, target)}
