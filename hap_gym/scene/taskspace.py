"""Task spaces over the bookshelf: the offline grid T̂ and online sampling of tasks and objects.

Every task is a tool-tip pose whose approach axis (z) points into the shelf (+x in the world).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING

import numpy as np

from hap_gym.config.spec import EnvSpec
from hap_gym.kinematics.robot import pose_from_xyz_rpy
from hap_gym.scene.layout import UnknownObject, shelf_cells
from hap_gym.scene.reach import valid_ik

if TYPE_CHECKING:  # the PyBullet world; this module itself needs no simulator
    from hap_gym.scene.world import World

#: Tool orientation pointing into the shelf: z along +x, y along +y.
INTO_SHELF = pose_from_xyz_rpy((0, 0, 0), (0.0, np.pi / 2, 0.0))[:3, :3]


def poses_from_positions(P: np.ndarray, R: np.ndarray = INTO_SHELF) -> np.ndarray:
    T = np.zeros((len(P), 4, 4))
    T[:, :3, :3] = R
    T[:, :3, 3] = P
    T[:, 3, 3] = 1.0
    return T


def _axis_range(lo: float, hi: float, step: float) -> np.ndarray:
    """Evenly spaced points from lo to hi with spacing at most `step` (at least the midpoint)."""
    if hi <= lo:
        return np.array([(lo + hi) / 2])
    n = int(np.floor((hi - lo) / step + 1e-9)) + 1
    return lo + (hi - lo - (n - 1) * step) / 2 + step * np.arange(n)


def grid_positions(spec: EnvSpec) -> np.ndarray:
    """Grid positions inside every cell at the given depths, plus the front plane."""
    g, shelf = spec.grid, spec.shelf
    pts = []
    for lo, hi in shelf_cells(shelf):
        ys = _axis_range(lo[1] + g.margin, hi[1] - g.margin, g.spacing)
        zs = _axis_range(lo[2] + g.margin, hi[2] - g.margin, g.spacing)
        xs = shelf.front_x + np.asarray(g.depths)
        X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
        pts.append(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
    if g.front_plane_offset is not None:
        step = g.front_plane_spacing or g.spacing
        t = shelf.thickness
        ys = _axis_range(
            shelf.center_y - shelf.width / 2 + t + g.margin,
            shelf.center_y + shelf.width / 2 - t - g.margin,
            step,
        )
        zs = _axis_range(
            shelf.bottom_z + t + g.margin, shelf.bottom_z + shelf.height - t - g.margin, step
        )
        Y, Z = np.meshgrid(ys, zs, indexing="ij")
        X = np.full_like(Y, shelf.front_x - g.front_plane_offset)
        pts.append(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))
    return np.concatenate(pts)


def grid_poses(spec: EnvSpec) -> np.ndarray:
    """The offline task space T̂ (before reachability filtering): (N, 4, 4)."""
    return poses_from_positions(grid_positions(spec))


def lattice_poses(spec: EnvSpec, spacing: float = 0.05, margin: float = 0.05) -> np.ndarray:
    """A user-style pose set: a regular lattice over the shelf's whole volume (boards included,
    from its front to its back; `margin` in from the side and top/bottom outer faces), pointing
    into the shelf. (N, 4, 4). With the defaults on bookshelf-ur5: 7 x 15 x 17 = 1,785 poses."""
    if not spacing > 0:
        raise ValueError(f"spacing must be > 0, got {spacing}")
    if margin < 0:
        raise ValueError(f"margin must be >= 0, got {margin}")
    s = spec.shelf
    xs = _axis_range(s.front_x, s.front_x + s.depth, spacing)
    ys = _axis_range(s.center_y - s.width / 2 + margin, s.center_y + s.width / 2 - margin, spacing)
    zs = _axis_range(s.bottom_z + margin, s.bottom_z + s.height - margin, spacing)
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    return poses_from_positions(np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1))


def sample_tasks(spec: EnvSpec, n: int, rng: np.random.Generator) -> np.ndarray:
    """`n` task poses uniform over the cells' volume (cell chosen by volume), pointing inwards."""
    ts, g = spec.tasks, spec.grid
    cells = shelf_cells(spec.shelf)
    lo = np.array([c[0] for c in cells], dtype=float)
    hi = np.array([c[1] for c in cells], dtype=float)
    lo[:, 1:] += g.margin
    hi[:, 1:] -= g.margin
    lo[:, 0] = spec.shelf.front_x + ts.depth_range[0]
    hi[:, 0] = spec.shelf.front_x + ts.depth_range[1]
    vol = np.prod(np.maximum(hi - lo, 1e-9), axis=1)
    which = rng.choice(len(cells), size=n, p=vol / vol.sum())
    P = rng.uniform(lo[which], hi[which])
    T = poses_from_positions(P)
    if ts.tilt_max > 0:
        for i in range(n):
            ax = rng.normal(size=3)
            ax[0] = 0.0
            ax /= max(np.linalg.norm(ax), 1e-12)
            ang = rng.uniform(0, ts.tilt_max)
            T[i, :3, :3] = _axis_angle(ax, ang) @ T[i, :3, :3]
    return T


def sample_objects(spec: EnvSpec, rng: np.random.Generator) -> list[UnknownObject]:
    """Unknown boxes and cylinders standing on the boards near the back of random cells."""
    o, shelf = spec.objects, spec.shelf
    cells = shelf_cells(shelf)
    n = int(rng.integers(o.count[0], o.count[1] + 1))
    out = []
    for _ in range(n):
        lo, hi = cells[int(rng.integers(len(cells)))]
        size = float(rng.uniform(*o.size_range))
        height = float(min(rng.uniform(*o.height_range), hi[2] - lo[2] - 0.02))
        x = float(rng.uniform(max(lo[0], hi[0] - o.back_band - size / 2), hi[0] - size / 2))
        y = float(rng.uniform(lo[1] + size / 2, hi[1] - size / 2))
        z = float(lo[2] + height / 2)
        if rng.random() < 0.5:
            out.append(
                UnknownObject("box", (x, y, z), (size, size, height), float(rng.uniform(0, np.pi)))
            )
        else:
            out.append(UnknownObject("cylinder", (x, y, z), (size / 2, size / 2, height)))
    return out


def _axis_angle(axis: np.ndarray, angle: float) -> np.ndarray:
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def task_candidates(
    world: World, poses: np.ndarray, cap: int | None = None
) -> tuple[list[list[np.ndarray]], float, int]:
    """Valid IK solutions of every task at every base pose of the world (the online IK).

    Returns `candidates[b][t]` (n, dof) — at most `cap` per task, in the solver's order —, the
    seconds it took, and how many solutions the cap cut off (reported, not hidden).
    """
    t0 = time.perf_counter()
    out: list[list[np.ndarray]] = []
    cut = 0
    for b in range(len(world.spec.base.poses)):
        with world.at_base(b):
            sols = valid_ik(world, poses)
        per = [sols.of(t) for t in range(len(poses))]
        if cap is not None:
            cut += sum(max(0, len(c) - cap) for c in per)
            per = [c[:cap] for c in per]
        out.append(per)
    return out, time.perf_counter() - t0, cut
