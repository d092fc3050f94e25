"""Cluster-RTSP (Wong et al., TMech 2020) as an array core: X-means clusters of the
configurations, best-fit selection of one configuration per task, then the clusters' sequence
(``shared/reference/baselines.md``; departures from the public original are marked "Fix:")."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

from hap_gym.sequencing.arrays import as_ik_sets, as_vector, split_reachable
from hap_gym.sequencing.clustering import xmeans
from hap_gym.sequencing.tsp import two_opt

CLUSTER_RTSP_WEIGHTS_6DOF = np.array([0.2676, 0.3232, 0.2576, 0.0303, 0.0917, 0.0296])
"""Cluster-RTSP's joint weights for 6-dof arms (Wong et al. 2020), summing to 1."""

_TAU_STEP = 0.002
_SCORE_CLUSTER_WEIGHT = 0.9
_SCORE_HOME_WEIGHT = 0.1


# --------------------------------------------------------------------------------------------
# Cluster-RTSP
# --------------------------------------------------------------------------------------------


def default_cluster_weights(dof: int) -> np.ndarray:
    """Cluster-RTSP joint weights: the paper's six for ``dof == 6``, else a decreasing scheme.

    For other arms joint ``i`` (0-based) gets weight proportional to ``dof - i``, the number of
    joints from it to the flange -- a proxy for its swept radius, since a proximal joint moves every
    distal link -- normalised to sum to 1, as the paper's weights do.
    """
    if dof < 1:
        raise ValueError(f"dof must be >= 1, got {dof}")
    if dof == 6:
        return CLUSTER_RTSP_WEIGHTS_6DOF.copy()
    raw = np.arange(dof, 0, -1, dtype=np.float64)
    return raw / raw.sum()


def _removal_start(r: int) -> int:
    """Sorted position from which configurations are removal candidates (Cluster-RTSP step 2)."""
    return max(2, round(math.log(r))) if r > 2 else 1


def best_fit_selection(
    ik_sets: Sequence[np.ndarray],
    q_home: np.ndarray,
    weights: np.ndarray,
    *,
    kmin: int = 8,
    kmax: int = 100,
    tau0: float = 0.5,
    seed: int = 0,
) -> list[int]:
    """Cluster-RTSP step 2: pick one configuration per task; returns a row index per task.

    While some task keeps two or more candidates: fit X-means to all remaining candidates, score
    each candidate of a multi-candidate task by
    ``S(q) = 0.9 sum_c n_c ||w (mu_c - q)||^2 / sum_c n_c + 0.1 ||w (q - q_home)||^2``, sort
    ascending, and for each candidate past position ``m`` remove it if ``S - S_best > tau``, else
    lower the global ``tau`` by 0.002 (never reset, may go negative). Tasks are processed in index
    order. Every task must have at least one configuration.

    As in the original, every X-means fit uses the same fixed random state (here
    ``default_rng(seed)``), so a pass that removed nothing would refit the identical pool to the
    identical clusters; the fit and scores are therefore reused until something is removed.
    """
    q_home = np.asarray(q_home, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    # Fix: the original appends home as a task row here and clusters it with the tasks; home
    # enters only through the 0.1 * ||w (q - q_home)||^2 term.
    alive = [np.ones(s.shape[0], dtype=bool) for s in ik_sets]
    if any(a.size == 0 for a in alive):
        raise ValueError("best_fit_selection needs at least one configuration per task")
    to_home = [_SCORE_HOME_WEIGHT * np.sum(((s - q_home) * w) ** 2, axis=-1) for s in ik_sets]
    tau = float(tau0)
    scores: list[np.ndarray] = []
    refit = True
    while any(a.sum() >= 2 for a in alive):
        if refit:
            pool = np.vstack([s[a] for s, a in zip(ik_sets, alive, strict=True)])
            fit = xmeans(pool, kmin, kmax, w, np.random.default_rng(seed))
            frac = fit.sizes / fit.sizes.sum()
            scores = [
                _SCORE_CLUSTER_WEIGHT
                * (np.sum(((fit.centers[None, :, :] - s[:, None, :]) * w) ** 2, axis=-1) @ frac)
                + h
                for s, h in zip(ik_sets, to_home, strict=True)
            ]
            refit = False
        for t in range(len(ik_sets)):
            idx = np.flatnonzero(alive[t])
            r = idx.size
            if r < 2:
                continue
            score = scores[t][idx]
            ranked = np.argsort(score, kind="stable")
            s_best = score[ranked[0]]
            # Fix: the original slices the kept rows with ``[:-n_removed]``, which empties the
            # array when nothing was removed; a boolean mask has no such edge case.
            for pos in ranked[_removal_start(r) :]:
                if score[pos] - s_best > tau:
                    alive[t][idx[pos]] = False
                    refit = True
                else:
                    tau -= _TAU_STEP
    return [int(np.flatnonzero(a)[0]) for a in alive]


@dataclass
class ClusterRTSPResult:
    """Output of :func:`cluster_rtsp_sequence`.

    ``order`` lists task indices in visiting order (home excluded); ``configs[j]`` is the selected
    configuration of task ``order[j]``, row ``config_indices[j]`` of its IK set, and
    ``cluster_of[j]`` its cluster. ``cspace_cost`` is the unweighted joint-space Euclidean length of
    home -> configs -> home, the quantity Cluster-RTSP's TSPs minimise.
    """

    order: list[int]
    configs: np.ndarray
    config_indices: list[int]
    cluster_of: list[int]
    n_clusters: int
    unreachable: list[int]
    cspace_cost: float
    selection_time_s: float
    clustering_time_s: float
    sequencing_time_s: float
    total_time_s: float
    cluster_order: list[int] = field(default_factory=list)


def cluster_rtsp_sequence(
    ik_sets: Sequence[np.ndarray],
    q_home: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    kmax_select: int = 100,
    kmin_select: int = 8,
    kmax_cluster: int | None = None,
    kmin_cluster: int = 3,
    tau0: float = 0.5,
    seed: int = 0,
) -> ClusterRTSPResult:
    """Cluster-RTSP steps 2-7: best-fit selection, clustering, inter- and intra-cluster 2-opt.

    ``weights`` defaults to :func:`default_cluster_weights`. ``kmax_cluster`` defaults to the
    number of reachable tasks (the paper's setting). All randomness is k-means++ seeding
    inside X-means, and every X-means fit draws from a fresh ``numpy.random.default_rng(seed)``
    (the original's fixed random state), so equal inputs and seed give equal output.
    """
    t_start = time.perf_counter()
    q_home = as_vector(q_home, "q_home")
    dof = q_home.shape[0]
    w = default_cluster_weights(dof) if weights is None else as_vector(weights, "weights", dof)
    if (w <= 0).any():
        raise ValueError("weights must be positive")
    for name, value in (
        ("kmax_select", kmax_select),
        ("kmin_select", kmin_select),
        ("kmin_cluster", kmin_cluster),
    ):
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")
    if kmax_cluster is not None and kmax_cluster < 1:
        raise ValueError(f"kmax_cluster must be >= 1, got {kmax_cluster}")
    ik = as_ik_sets(ik_sets, dof)
    # Fix: the original skips targets without IK silently; they are reported here.
    reachable, unreachable = split_reachable(ik)
    if not reachable:
        return ClusterRTSPResult(
            order=[],
            configs=np.zeros((0, dof)),
            config_indices=[],
            cluster_of=[],
            n_clusters=0,
            unreachable=unreachable,
            cspace_cost=0.0,
            selection_time_s=0.0,
            clustering_time_s=0.0,
            sequencing_time_s=0.0,
            total_time_s=time.perf_counter() - t_start,
        )

    t0 = time.perf_counter()
    sets = [ik[t] for t in reachable]
    chosen = best_fit_selection(
        sets, q_home, w, kmin=kmin_select, kmax=kmax_select, tau0=tau0, seed=seed
    )
    selected = np.vstack([s[j] for s, j in zip(sets, chosen, strict=True)])
    selection_time = time.perf_counter() - t0

    t0 = time.perf_counter()
    n_tasks = selected.shape[0]
    kmax_c = n_tasks if kmax_cluster is None else kmax_cluster
    fit = xmeans(selected, kmin_cluster, kmax_c, 6.0 * w, np.random.default_rng(seed))
    clustering_time = time.perf_counter() - t0

    t0 = time.perf_counter()
    members = [np.flatnonzero(fit.labels == c) for c in range(fit.k)]
    path_nodes, cluster_path = _sequence_clusters(selected, q_home, members)
    sequencing_time = time.perf_counter() - t0

    points = np.vstack([q_home[None, :], selected[path_nodes], q_home[None, :]])
    cost = float(np.sum(np.linalg.norm(np.diff(points, axis=0), axis=1)))
    return ClusterRTSPResult(
        order=[reachable[i] for i in path_nodes],
        configs=selected[path_nodes],
        config_indices=[chosen[i] for i in path_nodes],
        cluster_of=[int(fit.labels[i]) for i in path_nodes],
        n_clusters=fit.k,
        unreachable=unreachable,
        cspace_cost=cost,
        selection_time_s=selection_time,
        clustering_time_s=clustering_time,
        sequencing_time_s=sequencing_time,
        total_time_s=time.perf_counter() - t_start,
        cluster_order=cluster_path,
    )


def _sequence_clusters(
    selected: np.ndarray, q_home: np.ndarray, members: list[np.ndarray]
) -> tuple[list[int], list[int]]:
    """Cluster-RTSP steps 5-7 on one configuration per task; returns task rows and cluster order.

    Nodes are the selected configurations plus home (last row). Cluster 0 and K+1 of the
    inter-cluster graph are the home-start and home-end pseudo-clusters.
    """
    n = selected.shape[0]
    nodes = np.vstack([selected, q_home[None, :]])
    dist = cdist(nodes, nodes)
    groups = [np.array([n]), *members, np.array([n])]
    g = len(groups)
    inter = np.zeros((g, g))
    # end_of[a][b]: node of group a in the closest pair between groups a and b.
    end_of = np.zeros((g, g), dtype=np.intp)
    for a in range(g):
        for b in range(a + 1, g):
            sub = dist[np.ix_(groups[a], groups[b])]
            ia, ib = np.unravel_index(int(np.argmin(sub)), sub.shape)
            inter[a, b] = inter[b, a] = sub[ia, ib]
            end_of[a, b] = groups[a][ia]
            end_of[b, a] = groups[b][ib]
    path = two_opt(inter, list(range(g)), closed=False)

    order: list[int] = []
    for p in range(1, g - 1):
        cur, prev, nxt = path[p], path[p - 1], path[p + 1]
        group = groups[cur]
        entry = int(end_of[cur, prev])
        exit_ = int(end_of[cur, nxt])
        # Fix: the original crashes on a one-configuration cluster; there entry = exit.
        if exit_ == entry and group.size > 1:
            others = group[group != entry]
            exit_ = int(others[np.argmin(dist[others, end_of[nxt, cur]])])
        if group.size == 1:
            order.append(entry)
            continue
        middle = [int(v) for v in group if v != entry and v != exit_]
        local = [entry, *middle, exit_]
        sub = dist[np.ix_(local, local)]
        local_path = two_opt(sub, list(range(len(local))), closed=False)
        order.extend(local[i] for i in local_path)
    return order, [c - 1 for c in path[1:-1]]
