"""Signed distances with joint gradients from PyBullet's closest-point queries: the reference the
compiled geometry model (`hap_gym.scene.geometry`) is tested against, about 10x slower than it.

PyBullet's normal points from B to A, so moving A's witness point along it increases the
distance; for a pair of robot links both witness points move. One Jacobian per link and waypoint
(pinocchio); the point Jacobians are vectorised over all rows of all waypoints.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from hap_gym.kinematics.robot import Robot
from hap_gym.scene.bodies import RobotBody
from hap_gym.scene.client import p

#: the link index PyBullet's rows get for "the scene" (any obstacle body)
SCENE = -2


class BulletDistances:
    """Closest-point rows of one robot body against obstacle bodies and its checked self pairs."""

    def __init__(self, robot: Robot, body: RobotBody, self_pairs: tuple[tuple[int, int], ...]):
        self.robot, self.body, self.self_pairs = robot, body, tuple(self_pairs)
        # one AABB row per moving link with geometry
        self.aabb_links = list(body.shaped_links)
        row = {j: i for i, j in enumerate(self.aabb_links)}
        self.pair_slots = (
            np.array([row[a] for a, _ in self.self_pairs], dtype=int),
            np.array([row[b] for _, b in self.self_pairs], dtype=int),
        )
        self.frame_of_link = {j: robot.model.getFrameId(n) for j, n in body.link_names.items()}
        self.link_order = sorted(body.link_names)
        # slot of link j at index j + 2 (base -1 at 1); index 0 (SCENE) is the zero slot
        self.slot_of = np.full(max(body.link_names) + 3, len(self.link_order), dtype=int)
        for i, j in enumerate(self.link_order):
            self.slot_of[j + 2] = i

    def rows(
        self,
        q: np.ndarray,
        margin: float,
        obstacles: list[int],
        obstacle_aabbs: tuple[np.ndarray, np.ndarray],
        k: int = 0,
    ) -> list[tuple]:
        """Flat rows (k, link_a, link_b or SCENE, *point_a, *point_b, *normal, d) of pairs closer
        than `margin` at q: the robot's moving links against the `obstacles` bodies (world AABB
        corners `obstacle_aabbs`), and the checked self pairs. Self pairs are only queried when
        their links' AABBs, grown by `margin`, overlap; bodies only when within the margin of
        the whole arm's box."""
        self.body.set_q(q)
        cid, body = self.body.client.id, self.body.body
        out = []
        box = np.array([p.getAABB(body, j, physicsClientId=cid) for j in self.aabb_links])
        lo, hi = box[:, 0] - margin, box[:, 1]
        blo, bhi = obstacle_aabbs
        near_body = ~(
            np.any(lo.min(axis=0) > bhi, axis=1) | np.any(blo - margin > hi.max(axis=0), axis=1)
        )
        for i in np.flatnonzero(near_body):
            b = obstacles[i]
            for cp in p.getClosestPoints(body, b, margin, physicsClientId=cid):
                if cp[3] != -1:  # the base link never moves relative to the scene
                    out.append((k, cp[3], SCENE, *cp[5], *cp[6], *cp[7], cp[8]))
        if self.self_pairs:
            ia, ib = self.pair_slots
            near = np.all((lo[ia] <= hi[ib]) & (lo[ib] <= hi[ia]), axis=1)
            for i in np.flatnonzero(near):
                a, b = self.self_pairs[i]
                for cp in p.getClosestPoints(
                    body, body, margin, linkIndexA=a, linkIndexB=b, physicsClientId=cid
                ):
                    out.append((k, a, b, *cp[5], *cp[6], *cp[7], cp[8]))
        return out

    def terms(
        self,
        Q: np.ndarray,
        margin: float,
        obstacles: list[int],
        obstacle_aabbs: tuple[np.ndarray, np.ndarray],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Waypoint index (M,), distance (M,), d distance / d q (M, dof) of every row of `rows`
        at each configuration of Q."""
        Q = np.atleast_2d(np.asarray(Q, dtype=float))
        dof = self.robot.dof
        rows: list[tuple] = []
        for k, q in enumerate(Q):
            rows.extend(self.rows(q, margin, obstacles, obstacle_aabbs, k))
        if not rows:
            return np.zeros(0, dtype=int), np.zeros(0), np.zeros((0, dof))
        R = np.array(rows)
        wp = R[:, 0].astype(int)
        n_links = len(self.link_order)
        slot = self.slot_of  # link index + 2 -> slot; the scene (SCENE) -> n_links
        la = slot[R[:, 1].astype(int) + 2]
        lb = slot[R[:, 2].astype(int) + 2]
        model, data = self.robot.model, self.robot.data
        J = np.zeros((len(Q), n_links + 1, 6, dof))  # last slot: the scene (zero)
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
                fid = self.frame_of_link[self.link_order[sl]]
                J[k, sl] = pin.getFrameJacobian(model, data, fid, lwa)
                O[k, sl] = data.oMf[fid].translation
        R_bw = self.robot.T_world_base[:3, :3].T
        t_bw = -R_bw @ self.robot.T_world_base[:3, 3]
        pa = R[:, 3:6] @ R_bw.T + t_bw
        pb = R[:, 6:9] @ R_bw.T + t_bw
        n = R[:, 9:12] @ R_bw.T
        g = witness_gradient(n, pa - O[wp, la], J[wp, la]) - witness_gradient(
            n, pb - O[wp, lb], J[wp, lb]
        )
        return wp, R[:, 12].copy(), g


def witness_gradient(n: np.ndarray, r: np.ndarray, J: np.ndarray) -> np.ndarray:
    """n · (Jv − [r]x Jw) per row: how the witness point's motion along n changes with q."""
    c = np.empty_like(n)  # n x r, written out: np.cross is slow on small arrays
    c[:, 0] = n[:, 1] * r[:, 2] - n[:, 2] * r[:, 1]
    c[:, 1] = n[:, 2] * r[:, 0] - n[:, 0] * r[:, 2]
    c[:, 2] = n[:, 0] * r[:, 1] - n[:, 1] * r[:, 0]
    return np.einsum("mi,mij->mj", n, J[:, :3]) - np.einsum("mi,mij->mj", c, J[:, 3:])
