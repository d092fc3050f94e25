"""Lazy collision checking: all Alg. 2 runs of one iteration, segments checked only when used.

The Dijkstra kernels consult the set of segment classes known to collide instead of calling the
checker; after each round the pairs the runs used that are not verified yet go to the checker in
one batched call, and only the runs that used a colliding pair rerun (why this equals eager
checking: `alg1.generate_map`). Verdicts (:class:`SegmentCache`) are shared by all runs, roots
and subspaces of a decomposition. Runs go in stages (the first run of every root, then of every
twin group, then the rest); each stage's pairs are verified before the next, and a run whose J
provably exceeds that of the best finished run stops early (see :func:`solve_runs`). The kernels
run on `numba.get_num_threads()` threads (they release the GIL).
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numba import njit

from hap_gym.config.hap import HAPSpec
from hap_gym.hap.decompose.hashset import HashTable, KeySet, hs_contains, hs_insert
from hap_gym.hap.decompose.kernels import (
    Costs,
    Graph,
    IKTables,
    RunRows,
    Runs,
    Scratch,
    SegmentClasses,
    generate_maps,
    pair_key,
    sum_lower_bounds,
)
from hap_gym.hap.decompose.params import METRICS
from hap_gym.util.threads import pool

__all__ = [
    "BestRun",
    "SegmentCache",
    "SegmentsFree",
    "interpolated_segment_checker",
    "per_base_checkers",
    "solve_runs",
]

SegmentsFree = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Batched segment checker: ``(qa (B, dof), qb (B, dof)) -> bool (B,)``, True = collision-free."""

_CHUNK_BYTES = 96 * 1024 * 1024  # per chunk of runs: flags (2E bytes) + assign/g rows
_PARALLEL_MIN_WORK = 200_000  # runs × directed slots below which runs stay in the caller


def interpolated_segment_checker(
    config_free: Callable[[np.ndarray], np.ndarray], resolution: float
) -> SegmentsFree:
    """Batched segment checker from a batched configuration checker ``(M, dof) -> bool (M,)``.

    Each segment is sampled at ``ceil(L∞ length / resolution)`` steps; its interior points (the
    endpoints are valid IK solutions already) are checked in one call for the whole batch.
    """

    def segments_free(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        qa = np.asarray(qa, dtype=np.float64)
        qb = np.asarray(qb, dtype=np.float64)
        steps = np.maximum(np.ceil(np.abs(qb - qa).max(axis=1) / resolution).astype(np.int64), 1)
        n_inner = steps - 1
        out = np.ones(len(qa), dtype=bool)
        if n_inner.sum() == 0:
            return out
        seg = np.repeat(np.arange(len(qa)), n_inner)
        start = np.cumsum(n_inner) - n_inner
        j = np.arange(len(seg)) - np.repeat(start, n_inner) + 1
        s = (j / steps[seg])[:, None]
        pts = qa[seg] + s * (qb[seg] - qa[seg])
        ok = np.asarray(config_free(pts), dtype=bool)
        bad = np.bincount(seg[~ok], minlength=len(qa)) > 0
        out[bad] = False
        return out

    return segments_free


def per_base_checkers(
    segments_free: SegmentsFree | Sequence[SegmentsFree], n_bases: int
) -> list[SegmentsFree]:
    """One segment checker per base pose: the one callable for all, or the list checked."""
    if callable(segments_free):
        return [segments_free] * n_bases
    cbs = list(segments_free)
    if len(cbs) != n_bases or not all(callable(c) for c in cbs):
        raise ValueError(
            f"segments_free: expected a callable or {n_bases} callables (one per base pose)"
        )
    return cbs


class SegmentCache:
    """Segment verdicts shared by all runs, roots and subspaces of one decomposition.

    ``free`` / ``blocked`` hold segment class keys (`kernels.pair_key`) verified free / colliding;
    the numba Dijkstra reads ``blocked``. With twin groups a class is every segment that is the
    same motion shifted by a common 2π vector: it is checked once (on the first pair that used
    it) and the verdict holds for every member.
    """

    def __init__(self, ik: IKTables, callbacks: Sequence[SegmentsFree]):
        self.ik = ik
        self.callbacks = callbacks
        self.free = KeySet()
        self.blocked = KeySet()
        self.pairs_checked = 0
        self.calls = 0

    def _check(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        free = np.empty(len(a), dtype=bool)
        bases = self.ik.sol_base[a]
        for base in np.unique(bases):
            sel = np.flatnonzero(bases == base)
            res = np.asarray(self.callbacks[base](self.ik.sols[a[sel]], self.ik.sols[b[sel]]))
            if res.shape != (len(sel),):
                raise ValueError(
                    f"segments_free returned shape {res.shape}, expected ({len(sel)},)"
                )
            free[sel] = res.astype(bool)
            self.calls += 1
        self.pairs_checked += len(a)
        return free

    def verify(self, keys: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Check the segments a[i]→b[i] of the unique, not yet verified class keys (one batched
        call per base pose), record the verdicts and return the colliding keys."""
        if keys.size == 0:
            return keys
        ok = self._check(a, b)
        self.free.add(keys[ok])
        self.blocked.add(keys[~ok])
        return keys[~ok]


@njit(cache=True, nogil=True)
def _unverified_keys(idx, rows, graph, cls, known):
    """Class keys of the improving relaxations of runs ``idx`` (rows of the `RunRows` ``rows``)
    that are not in the `HashTable` ``known``, each once (in order of first use), with the pair
    (a, b) of internal solutions that first used it: the segment checked for the class. Releases
    the GIL (see `_new_pairs`)."""
    flags, assign, slot_src, nbr_idx = rows.flags, rows.assign, graph.slot_src, graph.nbr_idx
    total = 0
    for i in range(idx.shape[0]):
        row = flags[idx[i]]
        for s in range(row.shape[0]):
            total += row[s]
    bits = 4
    while (1 << bits) < 2 * total:
        bits += 1
    seen = np.full(1 << bits, -1, dtype=np.int64)
    keys = np.empty(total, dtype=np.int64)
    sa = np.empty(total, dtype=np.int64)
    sb = np.empty(total, dtype=np.int64)
    k = 0
    for i in range(idx.shape[0]):
        r = idx[i]
        row = flags[r]
        a = assign[r]
        for s in range(row.shape[0]):
            if row[s]:
                u, v = a[slot_src[s]], a[nbr_idx[s]]
                key = pair_key(u, v, cls)
                if not hs_contains(known.table, known.bits, key) and hs_insert(seen, bits, key):
                    keys[k] = key
                    sa[k] = u
                    sb[k] = v
                    k += 1
    return keys[:k], sa[:k], sb[:k]


@njit(cache=True)
def _merge_new(keys, sa, sb):
    """First occurrence of every key of the concatenated per-thread results."""
    bits = 4
    while (1 << bits) < 2 * keys.shape[0]:
        bits += 1
    seen = np.full(1 << bits, -1, dtype=np.int64)
    keep = np.zeros(keys.shape[0], dtype=np.bool_)
    for i in range(keys.shape[0]):
        keep[i] = hs_insert(seen, bits, keys[i])
    return keys[keep], sa[keep], sb[keep]


def _new_pairs(
    pending: np.ndarray, rows: RunRows, graph: Graph, cls: SegmentClasses, known: HashTable
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_unverified_keys` of runs ``pending``, split over threads for large batches (each part in
    run order, parts merged in order: the same result as one call)."""
    n_threads = numba.get_num_threads()
    if n_threads <= 1 or len(pending) < 64:
        return _unverified_keys(pending, rows, graph, cls, known)
    parts = np.array_split(pending, n_threads)
    res = list(
        pool(n_threads).map(lambda part: _unverified_keys(part, rows, graph, cls, known), parts)
    )
    return _merge_new(*(np.concatenate(x) for x in zip(*res, strict=True)))


@njit(cache=True)
def _runs_hit(idx, rows, graph, cls, keys):
    """Which runs in ``idx`` (rows of ``rows``) used a pair whose class key is in the
    `HashTable` ``keys``."""
    flags, assign, slot_src, nbr_idx = rows.flags, rows.assign, graph.slot_src, graph.nbr_idx
    hit = np.zeros(idx.shape[0], dtype=np.bool_)
    for i in range(idx.shape[0]):
        r = idx[i]
        row = flags[r]
        a = assign[r]
        for s in range(row.shape[0]):
            if row[s] and hs_contains(
                keys.table, keys.bits, pair_key(a[slot_src[s]], a[nbr_idx[s]], cls)
            ):
                hit[i] = True
                break
    return hit


@dataclass
class BestRun:
    """The first lowest-J run of an iteration (index into its runs, rows) and the work it took."""

    index: int = -1
    objective: float = math.inf
    assign: np.ndarray | None = None
    g: np.ndarray | None = None
    flags: np.ndarray | None = None
    dijkstra_runs: int = 0
    rounds: int = 0


_LOCAL = threading.local()


def _scratch(n: int, slots: int) -> Scratch:
    """This thread's kernel scratch (reused: fresh buffers per run cost page faults)."""
    sc = getattr(_LOCAL, "scratch", None)
    if sc is None or sc.done.shape[0] != n or sc.hc.shape[0] != slots + 1:
        sc = Scratch(
            done=np.empty(n, dtype=np.bool_),
            hc=np.empty(slots + 1, dtype=np.float64),
            hn=np.empty(slots + 1, dtype=np.int64),
            lb=np.empty(n, dtype=np.float64),
            suf=np.empty(n + 1, dtype=np.float64),
        )
        _LOCAL.scratch = sc
    return sc


def _start_bounds(pending: np.ndarray, runs: Runs, ik: IKTables, costs: Costs) -> np.ndarray:
    """Σ_v lb[v] of each pending run, on the threads."""
    out = np.empty(len(pending))
    n_threads = numba.get_num_threads()
    parts = np.array_split(np.arange(len(pending)), max(1, min(len(pending) // 16, n_threads)))

    def run(part: np.ndarray) -> None:
        res = np.empty(len(part))
        sum_lower_bounds(pending[part], runs, ik, costs.metric, costs.c_max, res)
        out[part] = res

    list(pool(n_threads).map(run, parts))
    return out


def _run_maps(
    pending: np.ndarray, runs: Runs, graph: Graph, ik: IKTables, costs: Costs, rows: RunRows
) -> None:
    """Run the kernels of runs ``pending`` on ``numba.get_num_threads()`` threads (the kernels
    release the GIL; tasks are small so the threads stay balanced), or inline when small."""
    n, slots = graph.n, len(graph.nbr_idx)
    n_threads = numba.get_num_threads()
    if n_threads <= 1 or len(pending) < 2 or len(pending) * slots < _PARALLEL_MIN_WORK:
        generate_maps(pending, runs, graph, ik, costs, rows, _scratch(n, slots))
        return
    tasks = np.array_split(pending, min(len(pending), 8 * n_threads))

    def run(task: np.ndarray) -> None:
        generate_maps(task, runs, graph, ik, costs, rows, _scratch(n, slots))

    list(pool(n_threads).map(run, tasks))


def solve_runs(
    graph: Graph,
    ik: IKTables,
    cache: SegmentCache,
    runs: Runs,
    node_pen: np.ndarray,
    sol_bias: np.ndarray,
    params: HAPSpec,
) -> BestRun:
    """All Alg. 2 runs of one iteration with lazy collision checking; keeps the first lowest J.

    Runs are processed in chunks bounded in memory, each in stages: the first run of every
    root, then the first of every other twin group of root solutions, then the rest. Per stage
    and round, all pairs not verified yet go to the checker in one batched call, and only runs
    that used a colliding pair rerun; a run none of whose pairs collided is final. The lowest J
    of the final runs so far bounds the later stages: a run whose J provably exceeds it stops
    early (see the kernel in `kernels`) and cannot be the first lowest. A stopped run's pairs so
    far are verified like any run's: if one collides it reruns, since only a prefix of
    verified-free pairs is the prefix of the eager run (the lazy-equals-eager argument of
    `alg1.generate_map`, step by step).
    """
    n, slots = graph.n, len(graph.nbr_idx)
    r_total = len(runs.root)
    chunk = max(1, min(r_total, _CHUNK_BYTES // max(slots + 16 * n, 1)))
    best = BestRun()
    costs = Costs(
        node_pen=node_pen,
        sol_bias=sol_bias,
        eps=float(params.epsilon),
        c_max=float(params.c_max),
        bound=math.inf,
        metric=METRICS[params.metric_c],
        blocked=cache.blocked.view,
    )
    for start in range(0, r_total, chunk):
        stop = min(start + chunk, r_total)
        m = stop - start
        part = runs.slice(start, stop)
        rows = RunRows(
            assign=np.empty((m, n), dtype=np.int64),
            g=np.empty((m, n), dtype=np.float64),
            flags=np.empty((m, slots), dtype=np.uint8),
            objective=np.empty(m, dtype=np.float64),
        )
        obj = rows.objective
        stage = np.full(m, 2, dtype=np.int64)
        roots = part.root * ik.n_bases + part.base
        stage[np.unique(ik.group[part.sol], return_index=True)[1]] = 1
        stage[np.unique(roots, return_index=True)[1]] = 0
        bound = best.objective
        for k in range(3):
            pending = np.flatnonzero(stage == k)
            if pending.size and bound < math.inf:
                # runs whose J is above the bound before their first step are not run at all
                # (no pairs, nothing to verify): the same test the kernel makes at its start
                limit = bound * (1.0 + 1e-9) + 1e-9  # as in the kernel
                stopped = pending[_start_bounds(pending, part, ik, costs) > limit]
                obj[stopped] = math.inf
                pending = np.setdiff1d(pending, stopped)
            while pending.size:
                costs = costs._replace(bound=float(bound), blocked=cache.blocked.view)
                _run_maps(pending, part, graph, ik, costs, rows)
                best.dijkstra_runs += len(pending)
                best.rounds += 1
                new = _new_pairs(pending, rows, graph, ik.cls, cache.free.view)
                colliding = cache.verify(*new)
                hit = np.zeros(len(pending), dtype=bool)
                if colliding.size:
                    hit_set = KeySet()
                    hit_set.add(colliding)
                    hit = _runs_hit(pending, rows, graph, ik.cls, hit_set.view)
                final = pending[~hit]
                if final.size:
                    bound = min(bound, float(obj[final].min()))
                pending = pending[hit]
        i = int(np.argmin(obj))
        if obj[i] < best.objective:
            best.index = start + i
            best.objective = float(obj[i])
            best.assign = rows.assign[i].copy()
            best.g = rows.g[i].copy()
            best.flags = rows.flags[i].copy()
    return best
