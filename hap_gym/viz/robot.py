"""The robot in a trace: each link's URDF collision primitives as Rerun shapes (the tool in its
own colour) and the links' world poses from pinocchio."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
import rerun as rr
from scipy.spatial.transform import Rotation

from hap_gym.kinematics.robot import Robot
from hap_gym.scene.geometry import Primitive, urdf_collision_shapes
from hap_gym.viz.style import LINK_COLOR


@dataclass(frozen=True)
class Shape:
    """One collision primitive of a link: kind, dimensions, pose in the link's URDF frame.

    `size`: box (x, y, z) full extents; cylinder (radius, length); sphere (radius,)."""

    kind: str
    size: tuple[float, ...]
    local: np.ndarray


def link_geometry(robot: Robot, link_names: Sequence[str]) -> dict[str, list[Shape]]:
    """Collision primitives of the robot's links `link_names`, in each link's URDF frame (the
    frames `LinkFrames` gives), from the same URDF reader the compiled geometry uses."""
    names = set(link_names)
    out: dict[str, list[Shape]] = {}
    for name, prims in urdf_collision_shapes(robot.urdf).items():
        if name in names:
            out[name] = [shape_of(p) for p in prims]
    return out


def shape_of(p: Primitive) -> Shape:
    """The drawing's convention (full extents and lengths) from a primitive's half extents."""
    a, b, c = p.params
    if p.kind == "box":
        return Shape("box", (2 * a, 2 * b, 2 * c), p.pose)
    if p.kind == "cylinder":
        return Shape("cylinder", (a, 2 * b), p.pose)
    if p.kind == "sphere":
        return Shape("sphere", (a,), p.pose)
    raise ValueError(f"no drawing for collision primitive kind {p.kind!r}")


def tool_link(urdf: Path, tool_frame: str) -> str | None:
    """The link carrying the tool: the parent of the joint that ends in the tool frame (UR5:
    `tool0`, Sawyer: `tool`), or None when the tool frame is itself a link with no parent."""
    root = ET.parse(urdf).getroot()
    for joint in root.iter("joint"):
        child, parent = joint.find("child"), joint.find("parent")
        if child is not None and parent is not None and child.get("link") == tool_frame:
            return parent.get("link")
    return None


class LinkFrames:
    """World poses of a robot's links in their URDF frames, from pinocchio.

    Pinocchio's frames are the URDF link frames the collision origins refer to, and agree with
    `World.link_poses` (PyBullet) to ~1e-7 m; unlike it, this neither moves the PyBullet robot
    nor costs a round of client calls per link, and uses its own pinocchio data. The robot's
    base pose is read at each call (`robot.T_world_base`)."""

    def __init__(self, robot: Robot, link_names: Sequence[str]) -> None:
        self.robot = robot
        self.names = list(link_names)
        model = self.robot.model
        missing = [n for n in self.names if not model.existFrame(n)]
        if missing:
            raise ValueError(f"{self.robot.urdf}: no pinocchio frame for links {missing}")
        self._ids = [model.getFrameId(n) for n in self.names]
        self._data = model.createData()

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        """(len(Q), n_links, 4, 4) world poses at the robot's current base, in `names` order."""
        model, data = self.robot.model, self._data
        T = np.empty((len(Q), len(self._ids), 4, 4))
        for i, q in enumerate(np.asarray(Q, dtype=float)):
            pin.framesForwardKinematics(model, data, q)
            for j, f in enumerate(self._ids):
                T[i, j] = data.oMf[f].homogeneous
        return self.robot.T_world_base @ T


def shape_archetypes(shapes: list[Shape], color=LINK_COLOR) -> dict[str, Any]:
    """Rerun archetypes drawing a link's shapes, one per kind (instances batched)."""
    out: dict[str, Any] = {}
    by_kind: dict[str, list[Shape]] = {}
    for s in shapes:
        by_kind.setdefault(s.kind, []).append(s)
    for kind, ss in by_kind.items():
        R = np.array([s.local[:3, :3] for s in ss])
        t = np.array([s.local[:3, 3] for s in ss])
        pose = dict(
            centers=t,
            quaternions=Rotation.from_matrix(R).as_quat(),
            colors=[color] * len(ss),
            fill_mode="solid",
        )
        if kind == "box":
            out[kind] = rr.Boxes3D(sizes=[s.size for s in ss], **pose)
        elif kind == "cylinder":
            radii, lengths = [s.size[0] for s in ss], [s.size[1] for s in ss]
            out[kind] = rr.Cylinders3D(radii=radii, lengths=lengths, **pose)
        elif kind == "sphere":
            out[kind] = rr.Ellipsoids3D(radii=[s.size[0] for s in ss], **pose)
        else:
            raise ValueError(f"no drawing for shape kind {kind!r}")
    return out
