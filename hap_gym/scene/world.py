"""The PyBullet bookshelf world: one object owns one DIRECT client.

The world holds the robot (loaded from the project's URDF), the bookshelf built from the spec as
boxes, an optional pedestal, and unknown objects (boxes and cylinders) placed on the boards, and
mirrors all of it into the compiled geometry model. It answers validity queries (limits,
self-collision with the pairs of `hap_gym.scene.self_collision` excluded, robot–environment
collision), checks straight C-space segments at a resolution, and returns signed distances with
their joint gradients for the trajectory optimiser.

Its parts live beside it: the layout without a simulator (`layout`), the connection
(`client`), the PyBullet bodies (`bodies`), the self-collision pair analysis (`self_collision`),
PyBullet's distance reference (`bullet_distance`) and the camera (`camera`).
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

from hap_gym.config.spec import EnvSpec
from hap_gym.kinematics.robot import Robot, base_transform
from hap_gym.scene import self_collision
from hap_gym.scene.bodies import RobotBody, add_boxes, add_object, add_pedestal
from hap_gym.scene.bullet_distance import BulletDistances
from hap_gym.scene.camera import camera_image
from hap_gym.scene.client import PhysicsClient, p
from hap_gym.scene.geometry import GeometryModel, Primitive
from hap_gym.scene.layout import UnknownObject, has_pedestal, pedestal_center, scene_boxes
from hap_gym.scene.reach import valid_ik

#: bumped when what counts as a collision changes (2: URDF cylinders loaded as implicit
#: cylinders, not convex hulls; 3: valid = free in PyBullet and in the compiled geometry); part
#: of the decomposition cache key
COLLISION_MODEL_VERSION = 3

#: unknown objects added since the PyBullet scene was built before `set_objects` rebuilds it:
#: PyBullet frees a removed body but never its collision and visual shapes (`removeCollisionShape`
#: refuses a shape any body ever used, visual shapes have no remove call), about 5 KB per object,
#: and `resetSimulation` is the one call that frees them. A rebuild takes 12-15 ms (mostly the
#: URDF load); 64 objects are about 18 resets of 2-5 objects: under 1 ms per reset, 0.3 MB held
OBJECT_SHAPE_BUDGET = 64


class World:
    """A PyBullet DIRECT world for one robot in one bookshelf scene (a `CollisionModel` for the
    motion pipeline; `fast_checker` is its compiled twin)."""

    def __init__(
        self,
        spec: EnvSpec,
        robot: Robot | None = None,
        with_shelf: bool = True,
        warm_planner_kernels: bool = True,
    ) -> None:
        """`with_shelf=False` builds an empty scene (robot, pedestal and floor only).
        `warm_planner_kernels=False` skips loading the optimiser's distance kernel now (the
        offline stage never uses it)."""
        self.spec = spec
        self.robot = robot if robot is not None else Robot.from_spec(spec)
        self.dof = self.robot.dof
        self.lower, self.upper = self.robot.lower, self.robot.upper
        self._client: PhysicsClient | None = PhysicsClient()
        boxes = scene_boxes(spec.shelf, with_shelf)
        self._boxes = boxes
        self._build_static_bodies()
        self.objects: list[UnknownObject] = []
        self.object_bodies: list[int] = []
        self._objects_since_build = 0  # object bodies (and their shapes) since the last build
        self.rebuilds = 0  # times `set_objects` rebuilt the PyBullet scene to free shapes
        self._scene_version = 0  # bumped when objects change (body ids may be reused)
        self._aabb_key: tuple[int, int] | None = None
        self._aabb_cache: tuple[np.ndarray, np.ndarray] = (np.zeros((0, 3)), np.zeros((0, 3)))
        self._place_base(spec.base.home_index)
        self.self_collision = self_collision.self_collision_pairs(
            self.arm, self.robot.urdf, self.lower, self.upper
        )
        self._filter_self_pairs()
        self._bullet_distances = BulletDistances(self.robot, self.arm, self.self_collision.checked)
        names = self.arm.link_names
        self.geometry = GeometryModel(
            self.robot, [(names[a], names[b]) for a, b in self.self_collision.checked]
        )
        self._shelf_prims = [Primitive("box", tuple(b.half), _translation(b.center)) for b in boxes]
        self._sync_static()
        self._sync_objects()
        self.home_solutions = self._solve_home()
        # load (or compile) the geometry kernels now, not inside the first planned segment
        if warm_planner_kernels:
            self.geometry.distance_terms(self.home_solutions[:1], 0.01)
        self.geometry.are_valid(self.home_solutions[:1])

    @property
    def fast_checker(self) -> GeometryModel:
        """The compiled geometry model as a validity checker for sampling-based planning: the
        same primitives as PyBullet, several times cheaper per configuration, batched."""
        return self.geometry

    # --- lifecycle ------------------------------------------------------------------------------
    @property
    def client(self) -> PhysicsClient:
        """The world's PyBullet connection (`client.id` for pybullet's own functions)."""
        if self._client is None:
            raise RuntimeError("this World is closed")
        return self._client

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # --- scene ----------------------------------------------------------------------------------
    def _build_static_bodies(self) -> None:
        """The robot, the shelf and the pedestal in the (empty) PyBullet world, with the base
        link's collisions against the static bodies filtered out."""
        c = self.client
        # contacts are only wanted when penetrating: a small breaking threshold keeps the
        # broadphase's AABBs tight and the manifolds few
        c.setPhysicsEngineParameter(contactBreakingThreshold=0.001)
        self.arm = RobotBody(c, self.robot)
        self.body = self.arm.body
        self.shelf_body = add_boxes(c, self._boxes)
        self.static_bodies: list[int] = [self.shelf_body]
        self._pedestal: int | None = None
        base = self.spec.base
        if has_pedestal(base):
            self._pedestal = add_pedestal(c, base.pedestal_radius, base.pedestal_height)
            self.static_bodies.append(self._pedestal)
        for b in self.static_bodies:  # the base link never moves relative to the scene
            c.setCollisionFilterPair(self.body, b, -1, -1, 0)

    def _filter_self_pairs(self) -> None:
        """Switch off PyBullet's contacts between the link pairs the analysis disabled."""
        for a, b in self.self_collision.disabled:
            self.client.setCollisionFilterPair(self.body, self.body, a, b, 0)

    def _rebuild_bullet(self) -> None:
        """Empty the PyBullet world (`resetSimulation`, the one call that frees the shapes of
        removed bodies) and build the static scene again: the same bodies with the same ids,
        filters, base pose and joint state. The unknown objects are the caller's to add."""
        c = self.client
        joints = self.arm.joint_indices
        q = [s[0] for s in c.getJointStates(self.body, joints)]
        ids = (self.body, *self.static_bodies)
        c.resetSimulation()
        self._build_static_bodies()
        if (self.body, *self.static_bodies) != ids:
            raise RuntimeError(f"PyBullet gave the rebuilt scene other body ids than {ids}")
        self._place_base(self.base_index)
        self._filter_self_pairs()
        self._bullet_distances = BulletDistances(self.robot, self.arm, self.self_collision.checked)
        self.arm.set_q(np.asarray(q))
        self.object_bodies = []
        self._objects_since_build = 0
        self.rebuilds += 1

    def set_base(self, index: int) -> None:
        """Move the arm (and its pedestal) to base pose `index` of the spec."""
        self._place_base(index)
        self._sync_static()

    @contextmanager
    def at_base(self, index: int) -> Iterator[None]:
        """Base pose `index` for the duration of the block, then back to the base pose the world
        was at (also when the block raises). The way to query every base pose in turn."""
        found = self.base_index
        if index != found:
            self.set_base(index)
        try:
            yield
        finally:
            if self.base_index != found:
                self.set_base(found)

    def _place_base(self, index: int) -> None:
        """Move the robot model and the PyBullet bodies (the compiled model: `_sync_static`)."""
        poses = self.spec.base.poses
        if not 0 <= index < len(poses):
            raise ValueError(f"base index {index} out of range 0..{len(poses) - 1}")
        x, y, z, yaw = poses[index]
        self.base_index = index
        self.robot.set_base(base_transform(x, y, z, yaw))
        self.arm.set_base(x, y, z, yaw)
        if self._pedestal is not None:
            centre = pedestal_center(self.spec.base, index)
            self.client.resetBasePositionAndOrientation(self._pedestal, centre, [0, 0, 0, 1])

    def _sync_static(self) -> None:
        """Mirror the static scene into the compiled geometry model: the shelf and floor boxes
        (built once) and the pedestal at the current base."""
        static = list(self._shelf_prims)
        if self._pedestal is not None:
            base = self.spec.base
            pose = _translation(pedestal_center(base, self.base_index))
            prim = (base.pedestal_radius, base.pedestal_height / 2, 0.0)
            static.append(Primitive("cylinder", prim, pose))
        self.geometry.set_static(static)

    def _sync_objects(self) -> None:
        """Mirror the unknown objects into the compiled geometry model."""
        prims = []
        for o in self.objects:
            T = base_transform(*o.position, o.yaw)
            if o.kind == "box":
                prims.append(Primitive("box", tuple(s / 2 for s in o.size), T))
            else:
                prims.append(Primitive("cylinder", (o.size[0], o.size[2] / 2, 0.0), T))
        self.geometry.set_objects(prims)

    def set_objects(self, objects: list[UnknownObject]) -> None:
        """Replace the unknown objects on the shelf. PyBullet keeps the collision and visual
        shapes of a removed body until `resetSimulation` (about 5 KB per object), so once
        `OBJECT_SHAPE_BUDGET` objects have been added since the scene was built, the scene is
        rebuilt first: memory stays bounded over any number of resets."""
        c = self.client
        if self._objects_since_build + len(objects) > OBJECT_SHAPE_BUDGET:
            self._rebuild_bullet()
        for b in self.object_bodies:
            c.removeBody(b)
        self.object_bodies = [add_object(c, o) for o in objects]
        self._objects_since_build += len(objects)
        self.objects = list(objects)
        self._scene_version += 1
        self._sync_objects()

    @property
    def obstacle_bodies(self) -> list[int]:
        return self.static_bodies + self.object_bodies

    def _obstacle_aabbs(self) -> tuple[np.ndarray, np.ndarray]:
        """World AABB corners (B, 3), (B, 3) of the obstacle bodies, kept until the scene
        changes."""
        key = (self._scene_version, self.base_index)
        if self._aabb_key != key:
            c = self.client
            boxes = np.array([c.getAABB(o) for o in self.obstacle_bodies])
            self._aabb_cache = (boxes[:, 0], boxes[:, 1])
            self._aabb_key = key
        return self._aabb_cache

    def _solve_home(self) -> np.ndarray:
        """Valid IK solutions of the spec's home pose (valid at every base pose)."""
        from hap_gym.config.spec import SpecError
        from hap_gym.kinematics.robot import pose_from_xyz_rpy

        H = pose_from_xyz_rpy(self.spec.home.position, self.spec.home.rpy)
        sols = valid_ik(self, H[None]).configs
        keep = np.ones(len(sols), dtype=bool)
        for b in range(len(self.spec.base.poses)):
            if b != self.base_index:
                with self.at_base(b):
                    keep &= self.are_valid(sols)
        if not keep.any():
            raise SpecError(
                f"{self.spec.source}: home: pose {list(self.spec.home.position)} rpy "
                f"{list(self.spec.home.rpy)} has no collision-free IK solution"
                + (" valid at every base pose" if len(sols) else "")
            )
        return sols[keep]

    def camera_image(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the scene (`hap_gym.scene.camera`)."""
        return camera_image(self.client, self.spec.shelf, width, height)

    # --- robot state ----------------------------------------------------------------------------
    @property
    def link_names(self) -> dict[int, str]:
        """PyBullet link index -> link name (-1: the base link)."""
        return self.arm.link_names

    def set_q(self, q: np.ndarray) -> None:
        self.arm.set_q(q)

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World poses (4x4) of all robot links at q, for drawing."""
        return self.arm.link_poses(q)

    def tool_pose_bullet(self, q: np.ndarray) -> np.ndarray:
        """Tool-tip pose from PyBullet's own FK (to cross-check pinocchio)."""
        return self.link_poses(q)[self.robot.tool_frame]

    # --- validity -------------------------------------------------------------------------------
    def _in_collision(self, cid: int) -> bool:
        """Does PyBullet find a penetrating contact of the robot at its current joints?"""
        p.performCollisionDetection(physicsClientId=cid)
        excluded = self.self_collision.excluded
        for cp in p.getContactPoints(bodyA=self.body, physicsClientId=cid):
            if cp[8] < 0.0:
                if cp[2] == self.body:
                    pair = (min(cp[3], cp[4]), max(cp[3], cp[4]))
                    if pair in excluded:
                        continue
                return True
        return False

    def is_valid(self, q: np.ndarray) -> bool:
        """Within limits and collision-free (self and environment, unknown objects included):
        see `are_valid`."""
        return bool(self.are_valid(np.asarray(q, dtype=float)[None])[0])

    def are_valid(self, Q: np.ndarray, parallel: bool = False) -> np.ndarray:
        """(B,) bool: within limits and collision-free in PyBullet *and* in the compiled geometry
        model (the same shapes; it is the conservative one within half a millimetre of contact).
        Requiring both keeps every configuration the world accepts (task candidates, home,
        validated trajectories) one the planners, which work on the compiled model, can start
        from. `parallel`: the compiled check of a large batch on numba's threads (PyBullet's
        stays serial)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        ok = self.robot.within_limits(Q)
        if ok.any():
            ok[ok] = self.geometry.collision_free(Q[ok], parallel=parallel)
        return self._bullet_free(Q, ok)

    def are_valid_bullet(self, Q: np.ndarray) -> np.ndarray:
        """Within limits and collision-free in PyBullet alone (the reference the compiled model
        is tested against)."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        return self._bullet_free(Q, self.robot.within_limits(Q))

    def _bullet_free(self, Q: np.ndarray, ok: np.ndarray) -> np.ndarray:
        """ok[i] &= PyBullet finds no contact at Q[i] (only rows still ok are queried)."""
        reset = p.resetJointStatesMultiDof
        body, joints, cid = self.body, self.arm.joint_indices, self.client.id
        idx = np.flatnonzero(ok)
        for i, row in zip(idx.tolist(), Q[idx, :, None].tolist(), strict=True):
            reset(body, joints, row, physicsClientId=cid)
            ok[i] = not self._in_collision(cid)
        return ok

    def segment_points(self, qa: np.ndarray, qb: np.ndarray, resolution: float) -> np.ndarray:
        """Points on the straight segment qa→qb with no joint gap larger than `resolution`."""
        n = max(1, int(np.ceil(np.max(np.abs(qb - qa)) / resolution)))
        s = np.linspace(0.0, 1.0, n + 1)[:, None]
        return qa + s * (qb - qa)

    def segment_valid(self, qa: np.ndarray, qb: np.ndarray, resolution: float = 0.05) -> bool:
        """Is every point of the straight C-space segment valid (checked at `resolution` rad)?"""
        pts = self.segment_points(np.asarray(qa, float), np.asarray(qb, float), resolution)
        # check endpoints first, then bisection order: collisions are found early
        for i in _bisection_order(len(pts)):
            if not self.is_valid(pts[i]):
                return False
        return True

    # --- distances ------------------------------------------------------------------------------
    def distance_terms(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances of all shape pairs within `margin` at each configuration of Q, with
        joint gradients, from the compiled geometry model (the same primitives as the PyBullet
        scene; see `hap_gym.scene.geometry`). Returns configuration index (M,), distance (M,),
        d distance / d q (M, dof)."""
        return self.geometry.distance_terms(Q, margin)

    def distance_terms_bullet(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`distance_terms` from PyBullet's closest-point queries (`hap_gym.scene.bullet_distance`):
        the reference the compiled model is tested against. The moving base link's rows are left
        out (it never moves relative to the scene)."""
        return self._bullet_distances.terms(Q, margin, self.obstacle_bodies, self._obstacle_aabbs())


def _translation(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _bisection_order(n: int) -> list[int]:
    """Indices 0..n-1: ends first, then midpoints of ever finer halves."""
    if n <= 2:
        return list(range(n))
    order = [0, n - 1]
    seen = {0, n - 1}
    queue = [(0, n - 1)]
    while queue:
        nxt = []
        for a, b in queue:
            if b - a < 2:
                continue
            m = (a + b) // 2
            if m not in seen:
                order.append(m)
                seen.add(m)
            nxt += [(a, m), (m, b)]
        queue = nxt
    return order
