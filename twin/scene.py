"""The 3D twin: the device's URDF moving with telemetry, and what the therapist must see on it.

    patient body + device kind ─▶ URDF (fmus.devices) ─▶ TwinScene (ViserUrdf + overlays)
    telemetry row ─▶ pose_from_row ─▶ TwinPose ─▶ TwinScene.show(pose)    (≤ 60 Hz, own thread)
    range of motion (rad) ─────────────────────▶ arcs at each joint
    shadow-mode estimate (angles) ─────────────▶ a translucent ghost of the same URDF

Geometry: every device is a planar chain drawn in the x–z plane (fmus/urdf.py), seen from
the patient's right side (−y). A link's direction is its *world angle* from +x towards +z.
Telemetry angles are the device's joint angles, except for the knee–ankle device whose
angles are the paper's absolute θ1, θ2 (fmus.knee_ankle.to_joint gives the URDF joints).
Torques are drawn as arrows across the link they turn, pointing the way they turn it:
the patient's orange, the device's blue; their length is proportional to the torque.
"""

from __future__ import annotations

import io
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser
import yourdfpy
from viser.extras import ViserUrdf

from fmus.anthropometry import Patient, segment
from fmus.devices import DEVICES, device

HUMAN_RGB = (235, 120, 30)
DEVICE_RGB = (40, 110, 220)
RANGE_RGB = (30, 160, 80)
LIMIT_RGB = (200, 40, 40)
COM_OK_RGB = (30, 160, 80)
COM_OUT_RGB = (230, 120, 0)
# The registry's torque_reference_nm is drawn this long: about the largest static torque
# of each device's limb, so that the arrows stay on the screen and a change of assist shows.
ARROW_LENGTH_M = 0.25
ARC_RADIUS_M = 0.12
ARC_POINTS = 24
FRONT = -0.12  # m along y: overlays sit between the limb and the camera


@dataclass(frozen=True)
class TwinPose:
    """One moment of the device, in the units of its telemetry (rad, N·m, m)."""

    angles: np.ndarray  # telemetry joint angles
    human_torque: np.ndarray  # NaN when not measured
    device_torque: np.ndarray
    com: tuple[float, float] | None = None  # sit-to-stand: centre of mass (forward, up), m


def urdf_text(kind: str, patient: Patient | None) -> str:
    """The device's URDF with its limb segments scaled to the patient."""
    spec = DEVICES[kind]
    params = spec.for_patient(patient) if patient is not None else spec.default_parameters()
    return spec.urdf(params)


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


def arc_segments(centre: np.ndarray, radius: float, start: float, end: float,
                 n: int = ARC_POINTS) -> np.ndarray:
    """(n, 2, 3) line segments of a circular arc in the x–z plane."""
    t = np.linspace(start, end, n + 1)
    pts = np.column_stack([centre[0] + radius * np.cos(t), np.full_like(t, FRONT),
                           centre[2] + radius * np.sin(t)])
    return np.stack([pts[:-1], pts[1:]], axis=1)


def foot_support(patient: Patient | None) -> tuple[float, float]:
    """Heel and toe positions along x from the ankle (m). De Leva gives the foot's length
    only; the ankle is drawn at a quarter of it from the heel, a common approximation."""
    length = segment(patient or Patient(), "foot").length
    return -0.25 * length, 0.75 * length


class TwinScene:
    """The shared 3D view of one device (all browsers see the same scene)."""

    def __init__(self, server: viser.ViserServer, kind: str, joints: Sequence[str],
                 patient: Patient | None = None, root: str = "/twin") -> None:
        self.server, self.kind, self.joints, self.root = server, kind, tuple(joints), root
        text = urdf_text(kind, patient)
        self.model = yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True,
                                        load_meshes=True)
        self._frame = server.scene.add_frame(root, show_axes=False)
        server.scene.add_frame(f"{root}/device", show_axes=False)
        self.urdf = ViserUrdf(server, self.model, root_node_name=f"{root}/device")
        # joint positions along their parent link (m): the chain's geometry
        movable = [j for j in self.model.joint_map.values() if j.type == "revolute"]
        self._offsets = np.array([float(j.origin[0, 3]) for j in movable])
        self._lengths = np.append(self._offsets[1:], _last_length(self.model, movable[-1]))
        n = len(self.joints)
        self._range = np.zeros((n, 2))
        self._range_shown: np.ndarray | None = None
        self._arcs = [self._lines(f"range/{name}", ARC_POINTS, RANGE_RGB, 4.0)
                      for name in self.joints]
        self._limit_ticks = self._lines("range/limits", 2 * n, LIMIT_RGB, 5.0)
        self._human = server.scene.add_arrows(
            f"{root}/torque/human", np.zeros((n, 2, 3)), HUMAN_RGB, shaft_radius=0.008,
            head_radius=0.02, head_length=0.04)
        self._device = server.scene.add_arrows(
            f"{root}/torque/device", np.zeros((n, 2, 3)), DEVICE_RGB, shaft_radius=0.008,
            head_radius=0.02, head_length=0.04)
        self._com = self._com_line = self._feet = None
        if DEVICES[kind].shows_balance:
            heel, toe = foot_support(patient)
            params = DEVICES[kind].for_patient(patient) if patient else \
                DEVICES[kind].default_parameters()
            self._floor = -float(params.ankle_height)
            self._support = (heel, toe)
            self._feet = self._lines("feet", 1, (90, 90, 90), 8.0)
            self._feet.points = np.array([[[heel, FRONT, self._floor],
                                           [toe, FRONT, self._floor]]], dtype=np.float32)
            self._com = server.scene.add_icosphere(f"{root}/com", radius=0.035,
                                                   color=COM_OK_RGB)
            self._com_line = self._lines("com_line", 1, COM_OK_RGB, 2.0)
        self._ghost: ViserUrdf | None = None
        self.last_pose: TwinPose | None = None

    def _lines(self, name: str, n: int, rgb: tuple[int, int, int], pixels: float
               ) -> viser.LineSegmentsHandle:
        return self.server.scene.add_line_segments(
            f"{self.root}/{name}", np.zeros((n, 2, 3)), rgb, thickness=pixels,
            thickness_units="screen")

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

    def show(self, pose: TwinPose) -> None:
        """Move the twin to `pose` (one batch of scene messages)."""
        angles = np.asarray(pose.angles, dtype=float)
        with self.server.atomic():
            self.urdf.update_cfg(urdf_configuration(self.kind, angles))
            joints = self.joint_positions(angles)
            self._draw_range(angles, joints)
            self._draw_torques(pose, angles, joints)
            if self._com is not None and pose.com is not None:
                self._draw_com(*pose.com)
        self.last_pose = pose

    def _draw_range(self, angles: np.ndarray, joints: np.ndarray) -> None:
        ticks = np.zeros((2 * len(self.joints), 2, 3))
        for j in range(len(self.joints)):
            lo, hi = range_world_angles(self.kind, angles, j, *self._range[j])
            self._arcs[j].points = arc_segments(joints[j], ARC_RADIUS_M, lo, hi).astype(
                np.float32)
            for k, a in enumerate((lo, hi)):
                d = np.array([math.cos(a), 0.0, math.sin(a)])
                inner = joints[j] + 0.6 * ARC_RADIUS_M * d
                outer = joints[j] + 1.4 * ARC_RADIUS_M * d
                inner[1] = outer[1] = FRONT
                ticks[2 * j + k] = (inner, outer)
        self._limit_ticks.points = ticks.astype(np.float32)

    def _draw_torques(self, pose: TwinPose, angles: np.ndarray, joints: np.ndarray) -> None:
        world = link_world_angles(self.kind, angles)
        signs = torque_direction(self.kind, angles)
        scale = ARROW_LENGTH_M / device(self.kind).torque_reference_nm
        for handle, torque, at in ((self._human, pose.human_torque, 0.55),
                                   (self._device, pose.device_torque, 0.8)):
            arrows = np.zeros((len(self.joints), 2, 3))
            for j in range(len(self.joints)):
                tau = float(torque[j])
                if not math.isfinite(tau):
                    continue  # not measured: no arrow rather than a made-up one
                a = world[j]
                along = np.array([math.cos(a), 0.0, math.sin(a)])
                across = np.array([-math.sin(a), 0.0, math.cos(a)])  # counter-clockwise
                start = joints[j] + at * self._lengths[j] * along
                start[1] = FRONT
                arrows[j] = (start, start + signs[j] * tau * scale * across)
            handle.points = arrows.astype(np.float32)

    def _draw_com(self, forward: float, up: float) -> None:
        heel, toe = self._support
        inside = heel <= forward <= toe
        colour = COM_OK_RGB if inside else COM_OUT_RGB
        assert self._com is not None and self._com_line is not None
        self._com.position = (forward, FRONT, up)
        self._com.color = colour
        self._com_line.points = np.array([[[forward, FRONT, up],
                                           [forward, FRONT, self._floor]]], dtype=np.float32)
        self._com_line.colors = np.array(colour, dtype=np.uint8)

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


def camera_view(kind: str) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Camera position and target showing the device from the patient's right side."""
    return device(kind).camera
