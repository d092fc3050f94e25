"""The PyBullet bookshelf world: one object owns one DIRECT client.

The world holds the robot (loaded from the project's URDF), the bookshelf built from the spec as
boxes, an optional pedestal, and unknown objects (boxes and cylinders) placed on the boards. It
answers validity queries (limits, self-collision with adjacent and always-touching links excluded,
robot–environment collision), checks straight C-space segments at a resolution, and returns signed
distances with their joint gradients for the trajectory optimiser.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from hap_gym.util.quiet import c_stdout_to_stderr

with c_stdout_to_stderr():
    import pybullet as p
    from pybullet_utils.bullet_client import BulletClient

from hap_gym.config.spec import EnvSpec, ShelfSpec
from hap_gym.kinematics.robot import IKSolutions, Robot, base_transform
from hap_gym.scene.geometry import GeometryModel, Primitive
from hap_gym.util.paths import cache_root


@dataclass(frozen=True)
class Box:
    """An axis-aligned box obstacle: centre and half extents (world frame)."""

    center: tuple[float, float, float]
    half: tuple[float, float, float]


@dataclass(frozen=True)
class UnknownObject:
    """An object on a board: kind 'box' (size = full x, y, z) or 'cylinder' (radius, -, height)."""

    kind: str
    position: tuple[float, float, float]
    size: tuple[float, float, float]
    yaw: float = 0.0


def shelf_boxes(shelf: ShelfSpec) -> list[Box]:
    """Boards, sides, dividers and back of the bookshelf, open towards -x."""
    t, w, d, h = shelf.thickness, shelf.width, shelf.depth, shelf.height
    x0, y0, z0 = shelf.front_x, shelf.center_y, shelf.bottom_z
    cx = x0 + d / 2
    boxes = []
    for i in range(shelf.rows + 1):
        z = z0 + i * (h - t) / shelf.rows + t / 2
        boxes.append(Box((cx, y0, z), (d / 2, w / 2, t / 2)))
    for j in range(shelf.columns + 1):
        y = y0 - w / 2 + t / 2 + j * (w - t) / shelf.columns
        boxes.append(Box((cx, y, z0 + h / 2), (d / 2, t / 2, h / 2)))
    boxes.append(Box((x0 + d + t / 2, y0, z0 + h / 2), (t / 2, w / 2, h / 2)))
    if z0 > 1e-6:  # a plinth under the shelf down to the floor
        boxes.append(Box((cx, y0, z0 / 2), (d / 2, w / 2, z0 / 2)))
    return boxes


def shelf_cells(shelf: ShelfSpec) -> list[tuple[np.ndarray, np.ndarray]]:
    """Inner (lo, hi) corners of every cell."""
    t, w, d, h = shelf.thickness, shelf.width, shelf.depth, shelf.height
    cells = []
    row_h = (h - t) / shelf.rows
    col_w = (w - t) / shelf.columns
    for i in range(shelf.rows):
        for j in range(shelf.columns):
            lo = np.array(
                [
                    shelf.front_x,
                    shelf.center_y - w / 2 + t + j * col_w,
                    shelf.bottom_z + t + i * row_h,
                ]
            )
            hi = np.array([shelf.front_x + d, lo[1] + col_w - t, lo[2] + row_h - t])
            cells.append((lo, hi))
    return cells


#: bumped when what counts as a collision changes (2: URDF cylinders loaded as implicit
#: cylinders, not convex hulls; 3: valid = free in PyBullet and in the compiled geometry); part
#: of the decomposition cache key
COLLISION_MODEL_VERSION = 3

#: per-process memo of the self-collision pair analysis, keyed by URDF file and sample count
_SELF_COLLISION_CACHE: dict[tuple, tuple] = {}


class World:
    """A PyBullet DIRECT world for one robot in one bookshelf scene."""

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
        with c_stdout_to_stderr():
            self._client: BulletClient | None = BulletClient(connection_mode=p.DIRECT)
        c = self._client
        # contacts are only wanted when penetrating: a small breaking threshold keeps the
        # broadphase's AABBs tight and the manifolds few
        c.setPhysicsEngineParameter(contactBreakingThreshold=0.001)
        flags = (
            p.URDF_USE_SELF_COLLISION
            | p.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT
            | p.URDF_USE_IMPLICIT_CYLINDER
        )
        self.body = c.loadURDF(str(self.robot.urdf), useFixedBase=True, flags=flags)
        self._map_joints()
        self.base_index = 0
        boxes = shelf_boxes(spec.shelf) if with_shelf else []
        if spec.shelf.floor:
            boxes.append(Box((0.0, 0.0, -0.01), (5.0, 5.0, 0.01)))
        self.shelf_body = self._add_compound(boxes)
        self.static_bodies: list[int] = [self.shelf_body]
        self._pedestal: int | None = None
        if spec.base.pedestal_height > 0 and spec.base.pedestal_radius > 0:
            ped = c.createCollisionShape(
                p.GEOM_CYLINDER, radius=spec.base.pedestal_radius, height=spec.base.pedestal_height
            )
            self._pedestal = c.createMultiBody(0, ped)
            self.static_bodies.append(self._pedestal)
        self.objects: list[UnknownObject] = []
        self.object_bodies: list[int] = []
        self._scene_version = 0  # bumped when objects change (body ids may be reused)
        for b in self.static_bodies:  # the base link never moves relative to the scene
            c.setCollisionFilterPair(self.body, b, -1, -1, 0)
        self._cid = c._client
        self.geometry: GeometryModel | None = None
        self.set_base(spec.base.home_index)
        self._configure_self_collision()
        names = self.link_names
        self.geometry = GeometryModel(
            self.robot, [(names[a], names[b]) for a, b in self._self_pairs]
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
        assert self.geometry is not None
        return self.geometry

    # --- lifecycle ------------------------------------------------------------------------------
    @property
    def client(self) -> BulletClient:
        if self._client is None:
            raise RuntimeError("this World is closed")
        return self._client

    def close(self) -> None:
        if self._client is not None:
            self._client.disconnect()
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
    def _add_compound(self, boxes: list[Box]) -> int:
        """One static body made of many boxes: one broadphase entry for the whole shelf."""
        c = self.client
        shape = c.createCollisionShapeArray(
            [p.GEOM_BOX] * len(boxes),
            halfExtents=[list(b.half) for b in boxes],
            collisionFramePositions=[list(b.center) for b in boxes],
        )
        visual = c.createVisualShapeArray(
            [p.GEOM_BOX] * len(boxes),
            halfExtents=[list(b.half) for b in boxes],
            visualFramePositions=[list(b.center) for b in boxes],
            rgbaColors=[[0.76, 0.6, 0.42, 1.0]] * len(boxes),
        )
        return c.createMultiBody(0, shape, visual)

    def set_base(self, index: int) -> None:
        """Move the arm (and its pedestal) to base pose `index` of the spec."""
        poses = self.spec.base.poses
        if not 0 <= index < len(poses):
            raise ValueError(f"base index {index} out of range 0..{len(poses) - 1}")
        x, y, z, yaw = poses[index]
        self.base_index = index
        T = base_transform(x, y, z, yaw)
        self.robot.set_base(T)
        c = self.client
        c.resetBasePositionAndOrientation(
            self.body, [x, y, z], c.getQuaternionFromEuler([0, 0, yaw])
        )
        if self._pedestal is not None:
            hgt = self.spec.base.pedestal_height
            c.resetBasePositionAndOrientation(self._pedestal, [x, y, z - hgt / 2], [0, 0, 0, 1])
        self._sync_static()

    def _sync_static(self) -> None:
        """Mirror the static scene into the compiled geometry model: the shelf and floor boxes
        (built once) and the pedestal at the current base."""
        if self.geometry is None:
            return
        static = list(self._shelf_prims)
        if self._pedestal is not None:
            x, y, z, _ = self.spec.base.poses[self.base_index]
            hgt, rad = self.spec.base.pedestal_height, self.spec.base.pedestal_radius
            pose = _translation((x, y, z - hgt / 2))
            static.append(Primitive("cylinder", (rad, hgt / 2, 0.0), pose))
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
        """Replace the unknown objects on the shelf."""
        c = self.client
        for b in self.object_bodies:
            c.removeBody(b)
        self.object_bodies = []
        for o in objects:
            rgba = [0.2, 0.55, 0.3, 1.0]
            if o.kind == "box":
                half = [s / 2 for s in o.size]
                shape = c.createCollisionShape(p.GEOM_BOX, halfExtents=half)
                visual = c.createVisualShape(p.GEOM_BOX, halfExtents=half, rgbaColor=rgba)
            elif o.kind == "cylinder":
                shape = c.createCollisionShape(p.GEOM_CYLINDER, radius=o.size[0], height=o.size[2])
                visual = c.createVisualShape(
                    p.GEOM_CYLINDER, radius=o.size[0], length=o.size[2], rgbaColor=rgba
                )
            else:
                raise ValueError(f"unknown object kind {o.kind!r}: use 'box' or 'cylinder'")
            self.object_bodies.append(
                c.createMultiBody(
                    0,
                    shape,
                    visual,
                    basePosition=list(o.position),
                    baseOrientation=c.getQuaternionFromEuler([0, 0, o.yaw]),
                )
            )
        self.objects = list(objects)
        self._scene_version += 1
        self._sync_objects()

    @property
    def obstacle_bodies(self) -> list[int]:
        return self.static_bodies + self.object_bodies

    @property
    def _obstacle_aabbs(self) -> tuple[np.ndarray, np.ndarray]:
        """World AABB corners (B, 3), (B, 3) of the obstacle bodies, kept until the scene
        changes."""
        key = (self._scene_version, self.base_index)
        if getattr(self, "_aabb_key", None) != key:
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
            if b != self.spec.base.home_index:
                self.set_base(b)
                keep &= self.are_valid(sols)
        self.set_base(self.spec.base.home_index)
        if not keep.any():
            raise SpecError(
                f"{self.spec.source}: home: pose {list(self.spec.home.position)} rpy "
                f"{list(self.spec.home.rpy)} has no collision-free IK solution"
                + (" valid at every base pose" if len(sols) else "")
            )
        return sols[keep]

    # --- robot state ----------------------------------------------------------------------------
    def _map_joints(self) -> None:
        c = self.client
        names = {}
        self.link_names: dict[int, str] = {-1: c.getBodyInfo(self.body)[0].decode()}
        self._parent: dict[int, int] = {}
        for j in range(c.getNumJoints(self.body)):
            info = c.getJointInfo(self.body, j)
            names[info[1].decode()] = j
            self.link_names[j] = info[12].decode()
            self._parent[j] = info[16]
        self.joint_indices = [names[n] for n in self.robot.joint_names]
        self._frame_of_link = {
            j: self.robot.model.getFrameId(n) for j, n in self.link_names.items()
        }
        self._link_order = sorted(self.link_names)
        # slot of link j at index j + 2 (base -1 at 1); index 0 (-2: the scene) is the zero slot
        self._slot_of = np.full(max(self.link_names) + 3, len(self._link_order), dtype=int)
        for i, j in enumerate(self._link_order):
            self._slot_of[j + 2] = i

    def set_q(self, q: np.ndarray) -> None:
        p.resetJointStatesMultiDof(
            self.body,
            self.joint_indices,
            [[float(v)] for v in q],
            physicsClientId=self.client._client,
        )

    def link_poses(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """World poses (4x4) of all robot links at q, for drawing."""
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

    def camera_image(self, width: int = 640, height: int = 480) -> np.ndarray:
        """An RGB image (height, width, 3) uint8 of the scene from a camera beside the robot."""
        c = self.client
        sh = self.spec.shelf
        target = [sh.front_x, sh.center_y, sh.bottom_z + sh.height / 2]
        eye = [target[0] - 1.6, target[1] - 1.3, target[2] + 0.9]
        view = c.computeViewMatrix(eye, target, [0, 0, 1])
        proj = c.computeProjectionMatrixFOV(50, width / height, 0.05, 10.0)
        img = c.getCameraImage(width, height, view, proj, renderer=p.ER_TINY_RENDERER)[2]
        return np.asarray(img, dtype=np.uint8).reshape(height, width, 4)[..., :3].copy()

    def tool_pose_bullet(self, q: np.ndarray) -> np.ndarray:
        """Tool-tip pose from PyBullet's own FK (to cross-check pinocchio)."""
        return self.link_poses(q)[self.robot.tool_frame]

    # --- collision ------------------------------------------------------------------------------
    def _configure_self_collision(self, samples: int = 2000) -> None:
        """Choose the link pairs to check, as MoveIt's setup assistant does: exclude adjacent
        pairs, pairs joined rigidly (fixed joints only), pairs touching in >= 95 % of random
        configurations ("always") and pairs never touching in `samples` random configurations
        ("never"; seeded, so the same pairs every run). The rest are checked and give the
        trajectory optimiser its self-distance terms."""
        c = self.client
        key = (str(self.robot.urdf), self.robot.urdf.stat().st_mtime_ns, samples)
        if key not in _SELF_COLLISION_CACHE:
            _SELF_COLLISION_CACHE[key] = self._cached_self_collision_pairs(samples)
        self.disabled_pairs, self._self_pairs_excluded, self._self_pairs = _SELF_COLLISION_CACHE[
            key
        ]
        for a, b in self.disabled_pairs:
            c.setCollisionFilterPair(self.body, self.body, a, b, 0)
        # index arrays for the distance queries: one AABB row per moving link with geometry
        self._aabb_links = [j for j in self.link_names if c.getCollisionShapeData(self.body, j)]
        row = {j: i for i, j in enumerate(self._aabb_links)}
        self._pair_slots = (
            np.array([row[a] for a, _ in self._self_pairs], dtype=int),
            np.array([row[b] for _, b in self._self_pairs], dtype=int),
        )

    def _cached_self_collision_pairs(self, samples: int):
        """`_self_collision_pairs`, kept on disk as JSON keyed by the URDF's bytes, the sample
        count and PyBullet's API version (the analysis costs about 0.2 s per process)."""
        h = hashlib.sha256(self.robot.urdf.read_bytes())
        h.update(f"samples={samples};api={p.getAPIVersion()};v=1".encode())
        path = cache_root() / "self-collision" / f"{self.robot.urdf.stem}-{h.hexdigest()[:16]}.json"
        try:
            raw = json.loads(path.read_text())
            sets = [{tuple(pr) for pr in raw[k]} for k in ("disabled", "excluded")]
            return sets[0], sets[1], [tuple(pr) for pr in raw["checked"]]
        except (OSError, ValueError, KeyError, TypeError):
            pass  # missing or unreadable: compute it
        disabled, excluded, checked = self._self_collision_pairs(samples)
        out = {"disabled": sorted(disabled), "excluded": sorted(excluded), "checked": checked}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(json.dumps(out))
            tmp.replace(path)
        except OSError:
            pass  # a read-only cache: recompute next time
        return disabled, excluded, checked

    def _self_collision_pairs(self, samples: int):
        c = self.client
        shaped = [j for j in self.link_names if c.getCollisionShapeData(self.body, j)]
        pairs = [(a, b) for i, a in enumerate(shaped) for b in shaped[i + 1 :]]
        rigid = {pr for pr in pairs if self._rigidly_joined(*pr)}
        adjacent = {(min(j, pj), max(j, pj)) for j, pj in self._parent.items()}
        Q = np.random.default_rng(0).uniform(self.lower, self.upper, size=(samples, self.dof))
        counts = dict.fromkeys(pairs, 0)
        for q in Q:
            self.set_q(q)
            c.performCollisionDetection()
            seen = set()
            for cp in c.getContactPoints(self.body, self.body):
                if cp[8] < 0:
                    seen.add((min(cp[3], cp[4]), max(cp[3], cp[4])))
            for pair in seen & counts.keys():
                counts[pair] += 1
        always = {pr for pr, n in counts.items() if n >= 0.95 * samples}
        never = {pr for pr, n in counts.items() if n == 0}
        disabled = (always | never | rigid) - adjacent
        excluded = disabled | adjacent
        return disabled, excluded, [pr for pr in pairs if pr not in excluded]

    def _rigidly_joined(self, a: int, b: int) -> bool:
        """Are links a and b connected through fixed joints only?"""
        c = self.client

        def chain(j: int) -> list[int]:
            out = [j]
            while j != -1 and c.getJointInfo(self.body, j)[2] == p.JOINT_FIXED:
                j = self._parent[j]
                out.append(j)
            return out

        return bool(set(chain(a)) & set(chain(b)))

    def _in_collision(self) -> bool:
        cid = self._cid
        p.performCollisionDetection(physicsClientId=cid)
        for cp in p.getContactPoints(bodyA=self.body, physicsClientId=cid):
            if cp[8] < 0.0:
                if cp[2] == self.body:
                    pair = (min(cp[3], cp[4]), max(cp[3], cp[4]))
                    if pair in self._self_pairs_excluded:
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
        if self.geometry is not None and ok.any():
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
        body, joints, cid = self.body, self.joint_indices, self.client._client
        idx = np.flatnonzero(ok)
        for i, row in zip(idx.tolist(), Q[idx, :, None].tolist(), strict=True):
            reset(body, joints, row, physicsClientId=cid)
            ok[i] = not self._in_collision()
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
        order = _bisection_order(len(pts))
        for i in order:
            if not self.is_valid(pts[i]):
                return False
        return True

    def closest_points(self, q: np.ndarray, margin: float) -> list[tuple]:
        """Robot link vs obstacle / other link pairs closer than `margin` at q (the moving base
        link's rows are left out: it never moves relative to the scene).

        Rows: (link_a, link_b or None for the scene, point_a, point_b, normal from b to a,
        distance), points and normal in the world frame.
        """
        return [
            (
                int(r[1]),
                None if r[2] == -2 else int(r[2]),
                np.array(r[3:6]),
                np.array(r[6:9]),
                np.array(r[9:12]),
                r[12],
            )
            for r in self._closest_raw(q, margin)
        ]

    def _closest_raw(self, q: np.ndarray, margin: float, k: int = 0) -> list[tuple]:
        """Flat rows (k, link_a, link_b or -2 for the scene, *point_a, *point_b, *normal, d).

        Self pairs are only queried when their links' AABBs, grown by `margin`, overlap."""
        self.set_q(q)
        cid, body = self._cid, self.body
        rows = []
        box = np.array([p.getAABB(body, j, physicsClientId=cid) for j in self._aabb_links])
        lo, hi = box[:, 0] - margin, box[:, 1]
        blo, bhi = self._obstacle_aabbs
        near_body = ~(
            np.any(lo.min(axis=0) > bhi, axis=1) | np.any(blo - margin > hi.max(axis=0), axis=1)
        )
        for i in np.flatnonzero(near_body):  # bodies within the margin of the whole arm's box
            b = self.obstacle_bodies[i]
            for cp in p.getClosestPoints(body, b, margin, physicsClientId=cid):
                if cp[3] != -1:  # the base link never moves relative to the scene
                    rows.append((k, cp[3], -2, *cp[5], *cp[6], *cp[7], cp[8]))
        if self._self_pairs:
            ia, ib = self._pair_slots
            near = np.all((lo[ia] <= hi[ib]) & (lo[ib] <= hi[ia]), axis=1)
            for i in np.flatnonzero(near):
                a, b = self._self_pairs[i]
                for cp in p.getClosestPoints(
                    body, body, margin, linkIndexA=a, linkIndexB=b, physicsClientId=cid
                ):
                    rows.append((k, a, b, *cp[5], *cp[6], *cp[7], cp[8]))
        return rows

    def distance_terms(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Signed distances of all shape pairs within `margin` at each configuration of Q, with
        joint gradients, from the compiled geometry model (the same primitives as the PyBullet
        scene; see `hap_gym.geometry`). Returns configuration index (M,), distance (M,),
        d distance / d q (M, dof)."""
        assert self.geometry is not None
        return self.geometry.distance_terms(Q, margin)

    def distance_terms_bullet(
        self, Q: np.ndarray, margin: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`distance_terms` from PyBullet's closest-point queries: the reference the compiled
        model is tested against (about 10x slower).

        Returns waypoint index (M,), distance (M,), d distance / d q (M, dof). PyBullet's normal
        points from B to A, so moving A's witness point along it increases the distance; for a
        pair of robot links both witness points move. One Jacobian per link and waypoint; the
        point Jacobians are vectorised over all rows of all waypoints.
        """
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        rows: list[tuple] = []
        for k, q in enumerate(Q):
            rows.extend(self._closest_raw(q, margin, k))
        if not rows:
            return np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, self.dof))
        R = np.array(rows)
        wp = R[:, 0].astype(int)
        n_links = len(self._link_order)
        slot = self._slot_of  # link index + 2 -> slot; the scene (-2) -> n_links
        la = slot[R[:, 1].astype(int) + 2]
        lb = slot[R[:, 2].astype(int) + 2]
        model, data = self.robot.model, self.robot.data
        J = np.zeros((len(Q), n_links + 1, 6, self.dof))  # last slot: the scene (zero)
        O = np.zeros((len(Q), n_links + 1, 3))
        used = np.zeros((len(Q), n_links + 1), dtype=bool)
        used[wp, la] = True
        used[wp, lb] = True
        used[:, n_links] = False
        lwa = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for k in np.flatnonzero(used.any(axis=1)):
            pin.computeJointJacobians(model, data, Q[k])
            pin.updateFramePlacements(model, data)
            for sl in np.flatnonzero(used[k]):
                fid = self._frame_of_link[self._link_order[sl]]
                J[k, sl] = pin.getFrameJacobian(model, data, fid, lwa)
                O[k, sl] = data.oMf[fid].translation
        R_bw = self.robot.T_world_base[:3, :3].T
        t_bw = -R_bw @ self.robot.T_world_base[:3, 3]
        pa = R[:, 3:6] @ R_bw.T + t_bw
        pb = R[:, 6:9] @ R_bw.T + t_bw
        n = R[:, 9:12] @ R_bw.T
        g = _witness_gradient(n, pa - O[wp, la], J[wp, la]) - _witness_gradient(
            n, pb - O[wp, lb], J[wp, lb]
        )
        return wp, R[:, 12].copy(), g


def _translation(t) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = t
    return T


def _witness_gradient(n: np.ndarray, r: np.ndarray, J: np.ndarray) -> np.ndarray:
    """n · (Jv − [r]x Jw) per row: how the witness point's motion along n changes with q."""
    c = np.empty_like(n)  # n x r, written out: np.cross is slow on small arrays
    c[:, 0] = n[:, 1] * r[:, 2] - n[:, 2] * r[:, 1]
    c[:, 1] = n[:, 2] * r[:, 0] - n[:, 0] * r[:, 2]
    c[:, 2] = n[:, 0] * r[:, 1] - n[:, 1] * r[:, 0]
    return np.einsum("mi,mij->mj", n, J[:, :3]) - np.einsum("mi,mij->mj", c, J[:, 3:])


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


def valid_ik(world: World, poses: np.ndarray) -> IKSolutions:
    """All collision-free IK solutions of poses (N,4,4): one check per physical arm pose (twins
    share their group's result)."""
    sols = world.robot.ik_batch(poses)
    if len(sols.configs) == 0:
        return sols
    g = sols.group
    if np.all(g[1:] >= g[:-1]):  # the solvers emit groups in order: no sort needed
        new = np.ones(len(g), dtype=bool)
        new[1:] = g[1:] != g[:-1]
        first, inverse = np.flatnonzero(new), np.cumsum(new) - 1
    else:
        _, first, inverse = np.unique(g, return_index=True, return_inverse=True)
    ok_group = world.are_valid(sols.configs[first], parallel=True)
    return sols.select(ok_group[inverse])


#: poses whose every IK solution `any_valid_ik` checks first, to rank the solver's branches
ANY_VALID_PROBE = 256


def any_valid_ik(
    world: World, poses: np.ndarray, valid: Callable[[np.ndarray], np.ndarray] | None = None
) -> np.ndarray:
    """Does each pose have at least one IK solution that `valid` accepts (default
    `world.are_valid`; a batched `(M, dof) -> bool (M,)` checker)? One configuration per physical
    arm pose. All solutions of the first `ANY_VALID_PROBE` poses are checked to rank the solution
    positions (the solver's branches) by how often they are valid; then, best rank first, the
    solution at that position of every pose still without a valid one, one batched call per
    position. The answer does not depend on the order; the number of checks does."""
    valid = world.are_valid if valid is None else valid
    sols = world.robot.ik_batch(poses, twins=False)
    out = np.zeros(len(poses), dtype=bool)
    if len(sols.configs) == 0:
        return out
    owner = sols.pose_index()
    rank = np.arange(len(owner)) - sols.offsets[owner]
    n_rank = int(rank.max()) + 1
    probe = np.flatnonzero(owner < ANY_VALID_PROBE)
    ok = np.asarray(valid(sols.configs[probe]), dtype=bool)
    out[owner[probe[ok]]] = True
    hits = np.bincount(rank[probe], weights=ok, minlength=n_rank)
    tries = np.maximum(np.bincount(rank[probe], minlength=n_rank), 1)
    rest = owner >= ANY_VALID_PROBE
    for r in np.argsort(-hits / tries, kind="stable"):
        rows = np.flatnonzero(rest & (rank == r))
        rows = rows[~out[owner[rows]]]
        if rows.size:
            out[owner[rows[np.asarray(valid(sols.configs[rows]), dtype=bool)]]] = True
    return out
