"""Greedy reference sequencer: the next task is the one whose closest configuration is nearest
(L2) in C-space."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hap_gym.sequencing.arrays import as_ik_sets, as_vector, split_reachable

# --------------------------------------------------------------------------------------------
# Greedy
# --------------------------------------------------------------------------------------------


@dataclass
class GreedyResult:
    """Output of :func:`greedy_sequence`; ``cspace_cost`` is the L2 length start -> ... -> home."""

    order: list[int]
    configs: np.ndarray
    config_indices: list[int]
    unreachable: list[int]
    cspace_cost: float


def greedy_sequence(
    ik_sets: Sequence[np.ndarray], q_current: np.ndarray, q_home: np.ndarray
) -> GreedyResult:
    """Nearest-neighbour sequencing in C-space, starting from ``q_current``.

    The next task is the one whose closest IK solution is nearest (L2) to the current
    configuration, and that solution becomes its goal. Ties go to the lowest task index, then the
    lowest solution index. ``q_home`` only closes the reported cost (the robot returns home).
    """
    q_current = as_vector(q_current, "q_current")
    dof = q_current.shape[0]
    q_home = as_vector(q_home, "q_home", dof)
    ik = as_ik_sets(ik_sets, dof)
    reachable, unreachable = split_reachable(ik)
    if not reachable:
        return GreedyResult([], np.zeros((0, dof)), [], unreachable, 0.0)
    pool = np.vstack([ik[t] for t in reachable])
    owner = np.repeat(np.arange(len(reachable)), [ik[t].shape[0] for t in reachable])
    row = np.concatenate([np.arange(ik[t].shape[0]) for t in reachable])
    open_ = np.ones(pool.shape[0], dtype=bool)
    q = q_current
    order: list[int] = []
    config_indices: list[int] = []
    for _ in reachable:
        d = np.where(open_, np.linalg.norm(pool - q, axis=1), np.inf)
        pick = int(np.argmin(d))
        task = int(owner[pick])
        order.append(reachable[task])
        config_indices.append(int(row[pick]))
        open_ &= owner != task
        q = pool[pick]
    configs = np.vstack([ik[t][j] for t, j in zip(order, config_indices, strict=True)])
    points = np.vstack([q_current[None, :], configs, q_home[None, :]])
    cost = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
    return GreedyResult(order, configs, config_indices, unreachable, cost)
