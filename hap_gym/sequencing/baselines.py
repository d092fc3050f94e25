"""Algorithmic cores of the two baseline sequencers (RoboTSP, Cluster-RTSP) and a greedy one.

These take numpy arrays only -- task positions, per-task IK solution sets, the home configuration
-- and return a task order with one goal configuration per task. IK, collision checking and motion
planning stay with the caller. The behaviour follows ``shared/reference/baselines.md``; where this
file deliberately departs from the public originals it says so in a comment marked "Fix:".

Joint angles are treated as linear coordinates (no wrapping) and IK solutions are not
deduplicated, as in both originals. A task whose IK set is empty is never silently dropped: it is
left out of the order and listed in the result's ``unreachable``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import cdist

from hap_gym.sequencing.tsp import route_cost, two_opt

__all__ = [
    "CLUSTER_RTSP_WEIGHTS_6DOF",
    "ClusterRTSPResult",
    "GreedyResult",
    "RoboTSPResult",
    "XMeansResult",
    "best_fit_selection",
    "cluster_rtsp_sequence",
    "default_cluster_weights",
    "greedy_sequence",
    "kmeans",
    "robotsp_sequence",
    "weighted_max_distance",
    "xmeans",
]

CLUSTER_RTSP_WEIGHTS_6DOF = np.array([0.2676, 0.3232, 0.2576, 0.0303, 0.0917, 0.0296])
"""Cluster-RTSP's joint weights for 6-dof arms (Wong et al. 2020), summing to 1."""

_TAU_STEP = 0.002
_SCORE_CLUSTER_WEIGHT = 0.9
_SCORE_HOME_WEIGHT = 0.1
_KMEANS_N_INIT = 10
_KMEANS_MAX_ITER = 300


# --------------------------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------------------------


def _as_vector(x: np.ndarray, name: str, dof: int | None = None) -> np.ndarray:
    """Return ``x`` as a finite float 1-D array (of length ``dof`` if given)."""
    v = np.asarray(x, dtype=np.float64)
    if v.ndim != 1 or (dof is not None and v.shape[0] != dof):
        want = f"({dof},)" if dof is not None else "1-D"
        raise ValueError(f"{name} must have shape {want}, got {v.shape}")
    if not np.isfinite(v).all():
        raise ValueError(f"{name} must be finite")
    return v


def _as_ik_sets(ik_sets: Sequence[np.ndarray], dof: int) -> list[np.ndarray]:
    """Return each IK set as a finite ``(n_i, dof)`` float array; empty sets become ``(0, dof)``."""
    out: list[np.ndarray] = []
    for i, s in enumerate(ik_sets):
        a = np.asarray(s, dtype=np.float64)
        if a.size == 0:
            out.append(np.zeros((0, dof)))
            continue
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != dof:
            raise ValueError(f"ik_sets[{i}] must have shape (n_i, {dof}), got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"ik_sets[{i}] must be finite")
        out.append(a)
    return out


def _split_reachable(ik: list[np.ndarray]) -> tuple[list[int], list[int]]:
    """Indices of tasks with at least one IK solution, and of those with none."""
    reachable = [i for i, s in enumerate(ik) if s.shape[0] > 0]
    unreachable = [i for i, s in enumerate(ik) if s.shape[0] == 0]
    return reachable, unreachable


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
    q_home = _as_vector(q_home, "q_home")
    dof = q_home.shape[0]
    vmax = _as_vector(vmax, "vmax", dof)
    if (vmax <= 0).any():
        raise ValueError("vmax must be positive")
    home_position = _as_vector(home_position, "home_position", 3)
    pos = np.asarray(task_positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or not np.isfinite(pos).all():
        raise ValueError(f"task_positions must be a finite (M, 3) array, got shape {pos.shape}")
    ik = _as_ik_sets(ik_sets, dof)
    if len(ik) != pos.shape[0]:
        raise ValueError(f"ik_sets has {len(ik)} sets but task_positions has {pos.shape[0]} rows")
    # Fix: the original raises on a task without IK solutions; here it is reported instead.
    reachable, unreachable = _split_reachable(ik)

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


def _sq_dists(x: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Squared Euclidean distances between rows of ``x`` and ``centers``."""
    return np.sum((x[:, None, :] - centers[None, :, :]) ** 2, axis=-1)


def _lloyd(
    x: np.ndarray, centers: np.ndarray, max_iter: int = _KMEANS_MAX_ITER
) -> tuple[np.ndarray, np.ndarray, float]:
    """Lloyd iterations from ``centers``; an emptied cluster is reseeded at the worst-fit point."""
    centers = centers.copy()
    k = centers.shape[0]
    labels = np.full(x.shape[0], -1)
    for _ in range(max_iter):
        d2 = _sq_dists(x, centers)
        new_labels = np.argmin(d2, axis=1)
        counts = np.bincount(new_labels, minlength=k)
        for empty in np.flatnonzero(counts == 0):
            fit = d2[np.arange(x.shape[0]), new_labels]
            fit[counts[new_labels] < 2] = -1.0  # never empty another cluster
            worst = int(np.argmax(fit))
            counts[new_labels[worst]] -= 1
            new_labels[worst] = empty
            counts[empty] = 1
        if np.array_equal(new_labels, labels):
            break
        labels = new_labels
        one_hot = labels[:, None] == np.arange(k)[None, :]
        centers = (one_hot.T @ x) / counts[:, None]
    sse = float(np.sum((x - centers[labels]) ** 2))
    return centers, labels, sse


def _kmeans_pp(x: np.ndarray, k: int, rng: np.random.Generator) -> np.ndarray:
    """k-means++ seeding; ``x`` must hold at least ``k`` distinct rows."""
    n = x.shape[0]
    idx = [int(rng.integers(n))]
    d2 = np.sum((x - x[idx[0]]) ** 2, axis=1)
    for _ in range(1, k):
        cum = np.cumsum(d2)
        nxt = min(int(np.searchsorted(cum, rng.random() * cum[-1], side="right")), n - 1)
        while d2[nxt] <= 0:  # guard against landing on a chosen point through rounding
            nxt = (nxt + 1) % n
        idx.append(nxt)
        np.minimum(d2, np.sum((x - x[nxt]) ** 2, axis=1), out=d2)
    return x[idx].copy()


def kmeans(
    x: np.ndarray, k: int, rng: np.random.Generator, n_init: int = _KMEANS_N_INIT
) -> tuple[np.ndarray, np.ndarray, float]:
    """Best of ``n_init`` k-means++ / Lloyd runs on distinct rows ``x``: centers, labels, SSE."""
    best: tuple[np.ndarray, np.ndarray, float] | None = None
    for _ in range(n_init):
        run = _lloyd(x, _kmeans_pp(x, k, rng))
        if best is None or run[2] < best[2]:
            best = run
    assert best is not None
    return best


def _spherical_bic(x: np.ndarray, labels: np.ndarray, centers: np.ndarray) -> float:
    """Standard BIC of a hard-assigned mixture of spherical Gaussians with one shared variance.

    Pelleg & Moore (2000) with the per-dimension variance ``sigma^2 = SSE / (d (R - K))``:
    ``log L = sum_k R_k log(R_k / R) - (R d / 2) log(2 pi sigma^2) - d (R - K) / 2`` and
    ``p = (K - 1) + K d + 1`` free parameters; ``BIC = log L - (p / 2) log R`` (higher is better).
    Returns -inf when there are too few points to estimate the variance.
    """
    r, d = x.shape
    k = centers.shape[0]
    if r <= k:
        return -math.inf
    sse = float(np.sum((x - centers[labels]) ** 2))
    var = max(sse / (d * (r - k)), np.finfo(np.float64).tiny)
    sizes = np.bincount(labels, minlength=k).astype(np.float64)
    sizes = sizes[sizes > 0]
    log_l = float(np.sum(sizes * np.log(sizes / r))) - 0.5 * r * d * math.log(2 * math.pi * var)
    log_l -= 0.5 * d * (r - k)
    n_params = (k - 1) + k * d + 1
    return log_l - 0.5 * n_params * math.log(r)


def _try_split(points: np.ndarray, center: np.ndarray) -> np.ndarray | None:
    """Cluster-RTSP's split: children at ``center +- (dist/3) u`` towards the farthest point.

    Points go to the nearer child and the child means are recomputed once. Returns the two child
    centres if the split beats the parent on BIC, else None.
    """
    offsets = points - center
    dist = np.sqrt(np.sum(offsets**2, axis=1))
    far = int(np.argmax(dist))
    if dist[far] <= 0:
        return None
    step = offsets[far] / dist[far] * (dist[far] / 3.0)
    children = np.vstack([center + step, center - step])
    labels = np.argmin(_sq_dists(points, children), axis=1)
    counts = np.bincount(labels, minlength=2)
    if (counts == 0).any():
        return None
    children = np.vstack([points[labels == c].mean(axis=0) for c in range(2)])
    parent_bic = _spherical_bic(points, np.zeros(points.shape[0], dtype=np.intp), center[None, :])
    if _spherical_bic(points, labels, children) > parent_bic:
        return children
    return None


@dataclass
class XMeansResult:
    """X-means output: raw-space centroids, label per input row, and cluster sizes (all rows)."""

    centers: np.ndarray
    labels: np.ndarray
    sizes: np.ndarray

    @property
    def k(self) -> int:
        """Number of clusters found."""
        return int(self.centers.shape[0])


def xmeans(
    x: np.ndarray,
    kmin: int,
    kmax: int,
    weights: np.ndarray,
    rng: np.random.Generator,
) -> XMeansResult:
    """X-means as in Cluster-RTSP, with a standard spherical-Gaussian BIC (:func:`_spherical_bic`).

    Rows are deduplicated first (duplicates make a split divide by zero). Starting from k-means with
    ``min(kmin, kmax, #distinct)`` clusters (10 k-means++ inits), each pass tries to split every
    cluster of more than one point (:func:`_try_split`), accepting while fewer than ``kmax``
    clusters exist; after a pass with splits the centres are refined by Lloyd iterations over all
    points (Pelleg & Moore's Improve-Params; the spec is silent here). Passes stop when none splits
    or ``kmax`` is reached. Finally k-means with the found k is re-run on ``weights * x``.

    The returned centroids are in the raw (unweighted) space -- the mean of each final cluster --
    so that Cluster-RTSP's score ``||w * (mu_c - q)||`` compares like with like. Sizes count every
    input row, duplicates included.
    """
    x = np.asarray(x, dtype=np.float64)
    w = np.asarray(weights, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] == 0:
        raise ValueError(f"x must be a non-empty (n, d) array, got shape {x.shape}")
    if w.shape != (x.shape[1],) or not (np.isfinite(w).all() and (w > 0).all()):
        raise ValueError(f"weights must be a positive finite ({x.shape[1]},) array")
    if kmin < 1 or kmax < 1:
        raise ValueError(f"kmin and kmax must be >= 1, got kmin={kmin}, kmax={kmax}")
    # Fix: the original hands k-means fewer points than kmin, and splits clusters of duplicates.
    uniq, inverse = np.unique(x, axis=0, return_inverse=True)
    inverse = inverse.reshape(-1)
    k0 = max(1, min(kmin, kmax, uniq.shape[0]))
    centers, labels, _ = kmeans(uniq, k0, rng)
    while centers.shape[0] < kmax:
        new_centers: list[np.ndarray] = []
        n_clusters = centers.shape[0]
        split_any = False
        for c in range(centers.shape[0]):
            members = uniq[labels == c]
            children = None
            if members.shape[0] > 1 and n_clusters < kmax:
                children = _try_split(members, centers[c])
            if children is None:
                new_centers.append(centers[c][None, :])
            else:
                new_centers.append(children)
                n_clusters += 1
                split_any = True
        if not split_any:
            break
        centers, labels, _ = _lloyd(uniq, np.vstack(new_centers))
    k = centers.shape[0]
    _, labels, _ = kmeans(uniq * w, k, rng)
    raw_centers = np.vstack([uniq[labels == c].mean(axis=0) for c in range(k)])
    all_labels = labels[inverse]
    return XMeansResult(
        centers=raw_centers, labels=all_labels, sizes=np.bincount(all_labels, minlength=k)
    )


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
    q_home = _as_vector(q_home, "q_home")
    dof = q_home.shape[0]
    w = default_cluster_weights(dof) if weights is None else _as_vector(weights, "weights", dof)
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
    ik = _as_ik_sets(ik_sets, dof)
    # Fix: the original skips targets without IK silently; they are reported here.
    reachable, unreachable = _split_reachable(ik)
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
    q_current = _as_vector(q_current, "q_current")
    dof = q_current.shape[0]
    q_home = _as_vector(q_home, "q_home", dof)
    ik = _as_ik_sets(ik_sets, dof)
    reachable, unreachable = _split_reachable(ik)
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
