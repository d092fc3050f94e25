"""Compiled RRT-Connect on the geometry model: the fast mode's fallback planner.

Fast mode (RL training) needs a fallback that is cheap when it succeeds and gives up quickly when
it cannot: BIT* through OMPL's Python callbacks spends most of its time crossing into Python for
every state and edge. This planner runs entirely in numba on a `CompiledModel`'s validity kernel
(the geometry model's `kernel_args`): Kuffner & LaValle's RRT-Connect (extend one tree towards a
sample, greedily connect the other, swap), then shortcuts on the path. The budget is a number of
samples, not seconds, so the same inputs and generator give the same path on any machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from numba import njit

from hap_gym.motion.model import CompiledModel
from hap_gym.scene.geometry import edge_free, workspace


@dataclass
class RRTResult:
    """Outcome: `path` (K, dof) from start to goal (empty on failure)."""

    success: bool
    path: np.ndarray
    time_s: float
    status: str
    samples: int
    nodes: int


@njit(cache=True)
def _nearest(nodes, n, q):
    best, arg = np.inf, 0
    for i in range(n):
        d = 0.0
        for j in range(len(q)):
            d += (nodes[i, j] - q[j]) ** 2
        if d < best:
            best, arg = d, i
    return arg


@njit(cache=True)
def _steer(a, b, step, out):
    """out = a moved towards b by at most `step` (L2); True if it reached b."""
    d = np.sqrt(np.sum((b - a) ** 2))
    if d <= step:
        out[:] = b
        return True
    out[:] = a + (b - a) * (step / d)
    return False


@njit(cache=True)
def _branch(nodes, parent, i):
    """Nodes from the root of a tree to node i."""
    k, j = 0, i
    while j >= 0:
        k += 1
        j = parent[j]
    out = np.empty((k, nodes.shape[1]))
    j = i
    for m in range(k - 1, -1, -1):
        out[m] = nodes[j]
        j = parent[j]
    return out


@njit(cache=True)
def _rrt_connect(q_start, q_goal, lo, hi, G, resolution, step, max_samples, max_nodes, rng):
    """Returns (path, status, samples used, nodes); status 0 = solved, 1 = budget spent."""
    dof = len(q_start)
    T = np.empty((2, max_nodes, dof))
    P = np.empty((2, max_nodes), dtype=np.int64)
    n = np.zeros(2, dtype=np.int64)
    T[0, 0], T[1, 0] = q_start, q_goal
    P[0, 0] = P[1, 0] = -1
    n[:] = 1
    qr = np.empty(dof)
    qn = np.empty(dof)
    qc = np.empty(dof)
    W = workspace(dof, len(G[3]))
    a = 0  # the tree being extended
    if edge_free(q_start, q_goal, G, resolution, W):
        out = np.empty((2, dof))
        out[0], out[1] = q_start, q_goal
        return out, 0, 0, 2
    for it in range(max_samples):
        if n[0] + 2 > max_nodes or n[1] + 2 > max_nodes:
            break
        for j in range(dof):
            qr[j] = lo[j] + rng.random() * (hi[j] - lo[j])
        i = _nearest(T[a], n[a], qr)
        _steer(T[a, i], qr, step, qn)
        if edge_free(T[a, i], qn, G, resolution, W):
            T[a, n[a]], P[a, n[a]] = qn, i
            ia = n[a]
            n[a] += 1
            b = 1 - a
            while n[b] + 1 < max_nodes:
                jb = _nearest(T[b], n[b], qn)
                reached = _steer(T[b, jb], qn, step, qc)
                if not edge_free(T[b, jb], qc, G, resolution, W):
                    break
                T[b, n[b]], P[b, n[b]] = qc, jb
                n[b] += 1
                if reached:
                    pa = _branch(T[a], P[a], ia)
                    pb = _branch(T[b], P[b], n[b] - 1)
                    first, second = (pa, pb) if a == 0 else (pb, pa)
                    out = np.empty((len(first) + len(second) - 1, dof))
                    out[: len(first)] = first
                    for m in range(len(second) - 1):
                        out[len(first) + m] = second[len(second) - 2 - m]
                    return out, 0, it + 1, n[0] + n[1]
        a = 1 - a
    return np.empty((0, dof)), 1, max_samples, n[0] + n[1]


@njit(cache=True)
def _shortcut(path, G, resolution):
    """Greedy shortcuts: from each vertex, jump to the farthest later vertex reachable by a free
    straight edge (deterministic; O(K²) edge checks for K vertices)."""
    keep = path.copy()
    m = len(keep)
    W = workspace(path.shape[1], len(G[3]))
    i = 0
    while i < m - 2:
        for j in range(m - 1, i + 1, -1):
            if j > i + 1 and edge_free(keep[i], keep[j], G, resolution, W):
                cut = j - i - 1
                keep[i + 1 : m - cut] = keep[j:m].copy()
                m -= cut
                break
        i += 1
    return keep[:m].copy()


def plan_rrt_connect(
    model: CompiledModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    rng: np.random.Generator,
    resolution: float = 0.02,
    step: float = 0.5,
    max_samples: int = 2000,
    max_nodes: int = 20000,
    shortcut: bool = True,
    box_margin: float | None = None,
) -> RRTResult:
    """RRT-Connect from q_start to q_goal in the joint box (spanned by start and goal widened
    by `box_margin` if given, within the limits), edges checked at `resolution`; then greedy
    shortcuts."""
    t0 = time.perf_counter()
    q_start = np.ascontiguousarray(q_start, dtype=float)
    q_goal = np.ascontiguousarray(q_goal, dtype=float)
    lo, hi = np.asarray(model.lower, float), np.asarray(model.upper, float)
    if box_margin is not None:
        lo = np.maximum(lo, np.minimum(q_start, q_goal) - box_margin)
        hi = np.minimum(hi, np.maximum(q_start, q_goal) + box_margin)
    ends = model.are_valid(np.vstack([q_start, q_goal]))
    if not ends.all():
        status = "invalid_start" if not ends[0] else "invalid_goal"
        return RRTResult(False, np.zeros((0, len(q_start))), time.perf_counter() - t0, status, 0, 0)
    G = model.kernel_args()
    path, code, samples, nodes = _rrt_connect(
        q_start, q_goal, lo, hi, G, float(resolution), float(step), int(max_samples),
        int(max_nodes), rng,
    )  # fmt: skip
    if code != 0:
        return RRTResult(False, path, time.perf_counter() - t0, "budget_spent", samples, nodes)
    if shortcut and len(path) > 2:
        path = _shortcut(path, G, float(resolution))
    path[0], path[-1] = q_start, q_goal
    return RRTResult(True, path, time.perf_counter() - t0, "solved", samples, nodes)


def warm_up(model: CompiledModel) -> None:
    """Load (or compile) the planner's kernels now rather than inside the first fallback."""
    q = np.ascontiguousarray(model.lower + model.upper, dtype=float) / 2
    G = model.kernel_args()
    rng = np.random.default_rng(0)
    _rrt_connect(q, q, model.lower, model.upper, G, 0.02, 0.5, 1, 8, rng)
    _shortcut(np.vstack([q, q, q]), G, 0.02)
    model.path_free(np.vstack([q, q]), 0.02)
