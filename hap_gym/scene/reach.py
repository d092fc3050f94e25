"""Which poses the arm reaches collision-free: all valid IK solutions of a batch of poses, or
only whether one exists. Written against any world with a robot and a batched validity check
(`hap_gym.scene.world.World`), without a simulator of its own.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

import numpy as np

from hap_gym.kinematics.robot import IKSolutions, Robot


class ValidityModel(Protocol):
    """A robot in a scene: its IK (`robot.ik_batch`) and a batched validity check."""

    robot: Robot

    def are_valid(self, Q: np.ndarray, parallel: bool = False) -> np.ndarray: ...


def valid_ik(world: ValidityModel, poses: np.ndarray) -> IKSolutions:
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
    world: ValidityModel, poses: np.ndarray, valid: Callable[[np.ndarray], np.ndarray] | None = None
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
