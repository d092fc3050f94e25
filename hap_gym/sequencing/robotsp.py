"""RoboTSP (Suarez-Ruiz et al., ICRA 2018) as an array core: a task-space tour (2-opt), then the
optimal configuration per task over the layered graph with the weighted max metric
(``shared/reference/baselines.md``; departures from the public original are marked "Fix:")."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from hap_gym.sequencing.arrays import as_ik_sets, as_vector, split_reachable
from hap_gym.sequencing.tsp import route_cost, two_opt


def weighted_max_distance(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Pairwise ``max_i w_i |x_i - y_i|`` between rows of ``x`` (n, d) and ``y`` (m, d).

    With ``w = 1 / qdot_max`` this is the minimum time a velocity-limited arm needs to move between
    the two configurations (RoboTSP's default C-space metric).
    """
    return np.max(np.abs(x[:, None, :] - y[None, :, :]) * w, axis=-1)


# --------------------------------------------------------------------------------------------
# RoboTSP
# --------------------------------------------------------------------------------------------


@dataclass
class RoboTSPResult:
    """Output of :func:`robotsp_sequence`.

    ``order`` lists task indices in visiting order (home excluded; the robot starts and ends at
    home). ``configs[j]`` is the configuration chosen for task ``order[j]``, which is row
    ``config_indices[j]`` of that task's IK set.
    """

    order: list[int]
    configs: np.ndarray
    config_indices: list[int]
    unreachable: list[int]
    task_space_cost: float
    cspace_cost: float
    tsp_time_s: float
    metric_time_s: float
    assignment_time_s: float
    total_time_s: float


def robotsp_sequence(
    task_positions: np.ndarray,
    ik_sets: Sequence[np.ndarray],
    q_home: np.ndarray,
    vmax: np.ndarray,
    home_position: np.ndarray,
) -> RoboTSPResult:
    """RoboTSP steps 2-5: task-space 2-opt tour, then optimal configuration assignment.

    ``task_positions`` (M, 3) are the task-space points of the tasks (the original uses the
    end-effector position of each set's first IK solution, which is the target position up to IK
    tolerance); ``home_position`` (3,) is the end-effector position at ``q_home``. The tour is a
    closed first-improvement 2-opt over ``[home, tasks...]`` started from the identity order,
    rotated so home is first; its direction of travel is kept. The configuration assignment is an
    exact layer-by-layer shortest path over ``[q_home], IK sets in tour order, [q_home]`` with the
    weighted max metric ``w = 1 / vmax`` (equivalent to the original's Dijkstra).
    """
    t_start = time.perf_counter()
    q_home = as_vector(q_home, "q_home")
    dof = q_home.shape[0]
    vmax = as_vector(vmax, "vmax", dof)
    if (vmax <= 0).any():
        raise ValueError("vmax must be positive")
    home_position = as_vector(home_position, "home_position", 3)
    pos = np.asarray(task_positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or not np.isfinite(pos).all():
        raise ValueError(f"task_positions must be a finite (M, 3) array, got shape {pos.shape}")
    ik = as_ik_sets(ik_sets, dof)
    if len(ik) != pos.shape[0]:
        raise ValueError(f"ik_sets has {len(ik)} sets but task_positions has {pos.shape[0]} rows")
    # Fix: the original raises on a task without IK solutions; here it is reported instead.
    reachable, unreachable = split_reachable(ik)

    t0 = time.perf_counter()
    points = np.vstack([home_position[None, :], pos[reachable]])
    dist = cdist(points, points)
    tour = two_opt(dist, list(range(points.shape[0])), closed=True)
    home_at = tour.index(0)
    tour = tour[home_at:] + tour[:home_at]
    task_space_cost = route_cost(dist, tour, closed=True)
    order = [reachable[node - 1] for node in tour[1:]]
    tsp_time = time.perf_counter() - t0

    t0 = time.perf_counter()
    w = 1.0 / vmax
    layers = [q_home[None, :], *(ik[t] for t in order), q_home[None, :]]
    edges = [weighted_max_distance(a, b, w) for a, b in zip(layers[:-1], layers[1:], strict=True)]
    metric_time = time.perf_counter() - t0

    t0 = time.perf_counter()
    choice, cspace_cost = _layered_shortest_path(edges)
    assignment_time = time.perf_counter() - t0

    config_indices = choice[1:-1]
    configs = np.array([ik[t][j] for t, j in zip(order, config_indices, strict=True)])
    return RoboTSPResult(
        order=order,
        configs=configs.reshape(len(order), dof),
        config_indices=config_indices,
        unreachable=unreachable,
        task_space_cost=task_space_cost,
        cspace_cost=cspace_cost,
        tsp_time_s=tsp_time,
        metric_time_s=metric_time,
        assignment_time_s=assignment_time,
        total_time_s=time.perf_counter() - t_start,
    )


def _layered_shortest_path(edges: list[np.ndarray]) -> tuple[list[int], float]:
    """Shortest path through a layered graph; ``edges[l][i, j]`` joins layer l node i to l+1 node j.

    The first and last layers must have one node. Ties go to the lowest predecessor index.
    Returns the chosen node index in every layer and the path cost.
    """
    best = np.zeros(edges[0].shape[0])
    back: list[np.ndarray] = []
    for e in edges:
        total = best[:, None] + e
        arg = np.argmin(total, axis=0)
        back.append(arg)
        best = total[arg, np.arange(e.shape[1])]
    node = int(np.argmin(best))
    cost = float(best[node])
    path = [node]
    for arg in reversed(back):
        node = int(arg[node])
        path.append(node)
    return path[::-1], cost


# --------------------------------------------------------------------------------------------
# k-means and X-means
# --------------------------------------------------------------------------------------------
