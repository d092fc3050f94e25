"""What the PyBullet world holds: the robot's body (loaded from the project's URDF) and the
obstacle bodies built from the layout (`hap_gym.scene.layout`).

Everything here works on a `PhysicsClient` it is given; the world owns that client.
"""

from __future__ import annotations

import numpy as np

from hap_gym.kinematics.robot import Robot
from hap_gym.scene.client import PhysicsClient, p
from hap_gym.scene.layout import OBJECT_KINDS, Box, UnknownObject

#: the URDF is loaded with self-collision on (parent/child pairs excluded) and cylinders as
#: implicit cylinders, not convex hulls (what the compiled geometry model holds too)
URDF_FLAGS = (
    p.URDF_USE_SELF_COLLISION
    | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
    | p.URDF_USE_IMPLICIT_CYLINDER
)

SHELF_RGBA = [0.76, 0.6, 0.42, 1.0]
OBJECT_RGBA = [0.2, 0.55, 0.3, 1.0]


class RobotBody:
    """The arm as a PyBullet body: its link and joint indices, and its state.

    `link_names[j]` is link j's name (-1: the base link); `parent[j]` its parent link's index;
    `joint_indices` the PyBullet joint of each of the robot's (pinocchio's) joints, in order;
    `shaped_links` the links with collision geometry."""

    def __init__(self, client: PhysicsClient, robot: Robot) -> None:
        self.client = client
        self.body = client.loadURDF(str(robot.urdf), useFixedBase=True, flags=URDF_FLAGS)
        joints = {}
        self.link_names: dict[int, str] = {-1: client.getBodyInfo(self.body)[0].decode()}
        self.parent: dict[int, int] = {}
        self.fixed: dict[int, bool] = {}
        for j in range(client.getNumJoints(self.body)):
            info = client.getJointInfo(self.body, j)
            joints[info[1].decode()] = j
            self.link_names[j] = info[12].decode()
            self.parent[j] = info[16]
            self.fixed[j] = info[2] == p.JOINT_FIXED
        self.joint_indices = [joints[n] for n in robot.joint_names]
        self.shaped_links = [
            j for j in self.link_names if client.getCollisionShapeData(self.body, j)
        ]

    def set_q(self, q: np.ndarray) -> None:
        """Put the joints at q (no dynamics)."""
        p.resetJointStatesMultiDof(
            self.body, self.joint_indices, [[float(v)] for v in q], physicsClientId=self.client.id
        )

    def set_base(self, x: float, y: float, z: float, yaw: float) -> None:
        c = self.client
        c.resetBasePositionAndOrientation(
            self.body, [x, y, z], c.getQuaternionFromEuler([0, 0, yaw])
        )

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World poses (4x4) of all links at q, for drawing."""
        self.set_q(q)
        c = self.client
        out = {}
        for j, name in self.link_names.items():
            if j == -1:
                pos, orn = c.getBasePositionAndOrientation(self.body)
            else:
                st = c.getLinkState(self.body, j, computeForwardKinematics=True)
                pos, orn = st[4], st[5]
            T = np.eye(4)
            T[:3, :3] = np.array(c.getMatrixFromQuaternion(orn)).reshape(3, 3)
            T[:3, 3] = pos
            out[name] = T
        return out

    def rigidly_joined(self, a: int, b: int) -> bool:
        """Are links a and b connected through fixed joints only?"""

        def chain(j: int) -> list[int]:
            out = [j]
            while j != -1 and self.fixed[j]:
                j = self.parent[j]
                out.append(j)
            return out

        return bool(set(chain(a)) & set(chain(b)))


def add_boxes(client: PhysicsClient, boxes: list[Box]) -> int:
    """One static body made of many boxes: one broadphase entry for the whole shelf."""
    shape = client.createCollisionShapeArray(
        [p.GEOM_BOX] * len(boxes),
        halfExtents=[list(b.half) for b in boxes],
        collisionFramePositions=[list(b.center) for b in boxes],
    )
    visual = client.createVisualShapeArray(
        [p.GEOM_BOX] * len(boxes),
        halfExtents=[list(b.half) for b in boxes],
        visualFramePositions=[list(b.center) for b in boxes],
        rgbaColors=[SHELF_RGBA] * len(boxes),
    )
    return client.createMultiBody(0, shape, visual)


def add_pedestal(client: PhysicsClient, radius: float, height: float) -> int:
    """A static cylinder (placed later, under the base pose)."""
    shape = client.createCollisionShape(p.GEOM_CYLINDER, radius=radius, height=height)
    return client.createMultiBody(0, shape)


def add_object(client: PhysicsClient, o: UnknownObject) -> int:
    """A static box or cylinder body for an unknown object."""
    if o.kind == "box":
        half = [s / 2 for s in o.size]
        shape = client.createCollisionShape(p.GEOM_BOX, halfExtents=half)
        visual = client.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=OBJECT_RGBA)
    elif o.kind == "cylinder":
        shape = client.createCollisionShape(p.GEOM_CYLINDER, radius=o.size[0], height=o.size[2])
        visual = client.createVisualShape(
            p.GEOM_CYLINDER, radius=o.size[0], length=o.size[2], rgbaColor=OBJECT_RGBA
        )
    else:
        raise ValueError(
            f"unknown object kind {o.kind!r}: use " + " or ".join(f"'{k}'" for k in OBJECT_KINDS)
        )
    return client.createMultiBody(
        0,
        shape,
        visual,
        basePosition=list(o.position),
        baseOrientation=client.getQuaternionFromEuler([0, 0, o.yaw]),
    )
