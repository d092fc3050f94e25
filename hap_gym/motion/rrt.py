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
            # the connect: each node it adds is the other tree's nearest to qn from then on
            # (one step closer than the last nearest), so only the first needs a search
            jb = _nearest(T[b], n[b], qn)
            while n[b] + 1 < max_nodes:
                reached = _steer(T[b, jb], qn, step, qc)
                if not edge_free(T[b, jb], qc, G, resolution, W):
                    break
                T[b, n[b]], P[b, n[b]] = qc, jb
                jb = n[b]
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


def shortcut(
    model: CompiledModel,
    path: np.ndarray,
    resolution: float,
    rng: np.random.Generator | None = None,
    attempts: int = 0,
) -> np.ndarray:
    """`path` shortcut on the model's compiled geometry: greedily (`_shortcut`: vertices are
    dropped wherever a free straight edge skips them; an edge of `path` that is not free is kept
    as it is), then `attempts` random partial shortcuts (`_partial_shortcuts`, drawn from `rng`),
    which pull the path taut around what it goes around. Ends unchanged."""
    path = np.ascontiguousarray(path, dtype=float)
    if len(path) <= 2:
        return path.copy()
    G = model.kernel_args()
    out = _shortcut(path, G, float(resolution))
    if attempts > 0 and len(out) > 2 and rng is not None:
        out = _partial_shortcuts(out, G, float(resolution), rng, int(attempts))
    return out


def repair(
    model: CompiledModel,
    path: np.ndarray,
    resolution: float,
    rng: np.random.Generator,
    tries: int,
    via_points: int = 1,
) -> np.ndarray | None:
    """`path` with each edge that is not free replaced by a detour through one via point
    (`_detour`), the fast mode's stand-in for the optimiser's local push out of collision, or
    (`via_points` 2, only where one via point finds none) through two (`_offset_detour`: the
    edge's middle moved aside); None if an edge finds no detour within `tries` draws each."""
    path = np.ascontiguousarray(path, dtype=float)
    lo = np.ascontiguousarray(model.lower, dtype=float)
    hi = np.ascontiguousarray(model.upper, dtype=float)
    out, ok = _repair(
        path, model.kernel_args(), float(resolution), rng, int(tries), lo, hi, int(via_points)
    )
    return out if ok else None


@njit(cache=True)
def _detour(a, b, G, resolution, rng, tries, lo, hi, W):
    """A via point v with a→v and v→b free, drawn around the edge a→b: at a uniform position
    along it, displaced by a Gaussian whose spread grows from 5 % to 60 % of the edge's length
    over the draws (a small push first, as the optimiser's); the shortest of the first three
    found, or an empty array."""
    dof = len(a)
    L = np.sqrt(np.sum((b - a) ** 2))
    best = np.empty(0)
    best_len = np.inf
    found = 0
    v = np.empty(dof)
    for t in range(tries):
        sigma = L * (0.05 + 0.55 * t / max(tries - 1, 1))
        u = rng.random()
        for j in range(dof):
            v[j] = min(max(a[j] + u * (b[j] - a[j]) + rng.normal() * sigma, lo[j]), hi[j])
        if not (edge_free(a, v, G, resolution, W) and edge_free(v, b, G, resolution, W)):
            continue
        length = np.sqrt(np.sum((v - a) ** 2)) + np.sqrt(np.sum((b - v) ** 2))
        if length < best_len:
            best_len, best = length, v.copy()
        found += 1
        if found >= 3:
            break
    return best


@njit(cache=True)
def _offset_detour(a, b, G, resolution, rng, tries, lo, hi, W):
    """Two via points v1, v2 with a→v1, v1→v2 and v2→b free: the part of the edge a→b between
    two uniform positions along it, moved by one Gaussian displacement whose spread grows as in
    `_detour` (the optimiser's push of the middle of a blocked edge out of collision, where one
    via point's two legs cannot both clear it); the shortest of the first three found, or an
    empty array. Returns a (2, dof) array."""
    dof = len(a)
    L = np.sqrt(np.sum((b - a) ** 2))
    best = np.empty((0, dof))
    best_len = np.inf
    found = 0
    v = np.empty((2, dof))
    d = np.empty(dof)
    for t in range(tries):
        sigma = L * (0.05 + 0.55 * t / max(tries - 1, 1))
        u1, u2 = rng.random(), rng.random()
        if u1 > u2:
            u1, u2 = u2, u1
        for j in range(dof):
            d[j] = rng.normal() * sigma
        for j in range(dof):
            v[0, j] = min(max(a[j] + u1 * (b[j] - a[j]) + d[j], lo[j]), hi[j])
            v[1, j] = min(max(a[j] + u2 * (b[j] - a[j]) + d[j], lo[j]), hi[j])
        if not (
            edge_free(a, v[0], G, resolution, W)
            and edge_free(v[1], b, G, resolution, W)
            and edge_free(v[0], v[1], G, resolution, W)
        ):
            continue
        length = (
            np.sqrt(np.sum((v[0] - a) ** 2))
            + np.sqrt(np.sum((v[1] - v[0]) ** 2))
            + np.sqrt(np.sum((b - v[1]) ** 2))
        )
        if length < best_len:
            best_len, best = length, v.copy()
        found += 1
        if found >= 3:
            break
    return best


@njit(cache=True)
def _repair(path, G, resolution, rng, tries, lo, hi, via_points):
    """`repair`'s kernel: (the path with a detour in every blocked edge, ok). Each blocked edge
    gets one via point (`_detour`); with `via_points` 2, an edge that finds none then tries
    `_offset_detour` with the same number of draws (the budget grows only where needed)."""
    W = workspace(path.shape[1], len(G[3]))
    out = np.empty((3 * len(path), path.shape[1]))
    out[0] = path[0]
    m = 1
    for i in range(len(path) - 1):
        if not edge_free(path[i], path[i + 1], G, resolution, W):
            v = _detour(path[i], path[i + 1], G, resolution, rng, tries, lo, hi, W)
            if len(v) > 0:
                out[m] = v
                m += 1
            elif via_points >= 2:
                V = _offset_detour(path[i], path[i + 1], G, resolution, rng, tries, lo, hi, W)
                if len(V) == 0:
                    return out[:m].copy(), False
                out[m : m + 2] = V
                m += 2
            else:
                return out[:m].copy(), False
        out[m] = path[i + 1]
        m += 1
    return out[:m].copy(), True


@njit(cache=True)
def _point_at(path, cum, s):
    """(segment index, point) at arc length s along the polyline (cumulative lengths cum)."""
    k = 0
    while k < len(path) - 2 and cum[k + 1] < s:
        k += 1
    seg = cum[k + 1] - cum[k]
    f = (s - cum[k]) / seg if seg > 0 else 0.0
    return k, path[k] + min(max(f, 0.0), 1.0) * (path[k + 1] - path[k])


@njit(cache=True)
def _partial_shortcuts(path, G, resolution, rng, attempts):
    """OMPL's `shortcutPath`: `attempts` times, two points at random arc lengths along the path,
    on different edges that are both free, are joined by a straight edge if it is free (and so
    are the kept parts of those two edges), which replaces what lies between them. Every edge
    the result marks free was checked itself; edges of `path` that are not free stay as they
    are unless a shortcut skips them; the path only gets shorter."""
    P = path.copy()
    W = workspace(path.shape[1], len(G[3]))
    free = np.empty(len(P) - 1, dtype=np.bool_)
    for i in range(len(P) - 1):
        free[i] = edge_free(P[i], P[i + 1], G, resolution, W)
    for _ in range(attempts):
        m = len(P)
        cum = np.zeros(m)
        for i in range(1, m):
            cum[i] = cum[i - 1] + np.sqrt(np.sum((P[i] - P[i - 1]) ** 2))
        if cum[-1] <= 0.0:
            break
        a, b = rng.random() * cum[-1], rng.random() * cum[-1]
        if a > b:
            a, b = b, a
        ka, pa = _point_at(P, cum, a)
        kb, pb = _point_at(P, cum, b)
        if kb <= ka or not (free[ka] and free[kb]):  # one edge, or a point on a blocked one
            continue
        if not edge_free(pa, pb, G, resolution, W):
            continue
        # the kept parts of the two edges, checked themselves: their points between the edges'
        # own checked points were never checked
        if not (
            edge_free(P[ka], pa, G, resolution, W) and edge_free(pb, P[kb + 1], G, resolution, W)
        ):
            continue
        out = np.empty((ka + 3 + (m - kb - 1), P.shape[1]))
        out[: ka + 1] = P[: ka + 1]
        out[ka + 1] = pa
        out[ka + 2] = pb
        out[ka + 3 :] = P[kb + 1 :]
        nf = np.empty(len(out) - 1, dtype=np.bool_)
        nf[: ka + 1] = free[: ka + 1]  # ..., P[ka] → pa (part of a free edge)
        nf[ka + 1] = True  # pa → pb
        nf[ka + 2 :] = free[kb:]  # pb → P[kb + 1] (part of a free edge), ...
        P, free = out, nf
    return P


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


def warm_up(model: CompiledModel, shortcuts: bool = True) -> None:
    """Load (or compile) the planner's kernels now rather than inside the first fallback
    (`shortcuts=False`: all but the shortcut kernels, which `warm_up_shortcuts` loads)."""
    q = np.ascontiguousarray(model.lower + model.upper, dtype=float) / 2
    rng = np.random.default_rng(0)
    _rrt_connect(q, q, model.lower, model.upper, model.kernel_args(), 0.02, 0.5, 1, 8, rng)
    if shortcuts:
        warm_up_shortcuts(model)
    repair(model, np.vstack([q, q + 0.01]), 0.02, rng, 1, 2)
    model.path_free(np.vstack([q, q]), 0.02)


def warm_up_shortcuts(model: CompiledModel) -> None:
    """Load (or compile) the shortcut kernels (`shortcut`, partial shortcuts)."""
    q = np.ascontiguousarray(model.lower + model.upper, dtype=float) / 2
    G = model.kernel_args()
    _shortcut(np.vstack([q, q, q]), G, 0.02)
    _partial_shortcuts(np.vstack([q, q + 0.01, q]), G, 0.02, np.random.default_rng(0), 1)
