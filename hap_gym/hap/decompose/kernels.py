"""Alg. 2's numba kernels (Dijkstra with Alg. 3/4 on a binary heap) and the bundles they take.

The kernels take typed NamedTuples of arrays (numba passes them as structs), so no call site
depends on the order of 30 positional arrays; kernels read fields by name. The bundles live here,
in a kernel module, because numba keys a cached kernel's signature by each bundle's class and
field *types*, not its field names: a bundle in a module outside the cache key
(`hap_gym.util.numba_cache` hashes the modules that define kernels) could swap two fields of one
type and have stale code loaded.

An unmapped neighbour's candidates: with twin groups that are full products of per-joint values
(2π twins in a joint-limit box), one member per group, the one nearest θ(t) in every joint (no
other can be within ε + d_T < π); otherwise the node's solutions, kept sorted by the joint that
varies most between a node's solutions, are narrowed by bisection before d_C is computed (with
an early exit). A run whose J provably exceeds a given bound stops early (see
`_generate_map_kernel`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from hap_gym.hap.decompose.hashset import HashTable, hs_contains

__all__ = [
    "Costs",
    "Graph",
    "IKTables",
    "RunRows",
    "Runs",
    "Scratch",
    "SegmentClasses",
    "TwinTables",
    "generate_maps",
    "pair_key",
    "root_lower_bounds",
    "sum_lower_bounds",
]

_TWIN_CUTOFF = 3.0  # rad: below it (< π minus twin round-off) the twin tables replace the scan


# ---------------------------------------------------------------------------------------------
# Kernel argument bundles
# ---------------------------------------------------------------------------------------------


class Graph(NamedTuple):
    """The task graph: undirected edges, and their directed slots as CSR (slot s is
    ``slot_src[s] → nbr_idx[s]``; the slots of node t are ``nbr_ptr[t]:nbr_ptr[t + 1]``)."""

    n: int
    edges: np.ndarray  # (E, 2) u < v
    dt: np.ndarray  # (E,) d_T
    nbr_ptr: np.ndarray  # (N + 1,)
    nbr_idx: np.ndarray  # (2E,)
    nbr_dt: np.ndarray  # (2E,)
    slot_src: np.ndarray  # (2E,)


class TwinTables(NamedTuple):
    """Per twin group, the distinct values of each joint and the member holding each combination
    (see `twins.twin_tables`); ``on`` is False when the tables do not apply (the kernel scans)."""

    on: bool
    gval: np.ndarray  # (G, dof, W) values of each group in each joint
    gcnt: np.ndarray  # (dof,) W_j
    gtab: np.ndarray  # (G, P) member (internal solution) of each value combination, or -1
    gstride: np.ndarray  # (dof,) strides of the combination index
    grp_ptr: np.ndarray  # (B, N + 1) twin groups of each node, per base pose


class SegmentClasses(NamedTuple):
    """What `pair_key` needs: ``gc[s] = (twin group, shift code)`` of internal solution s."""

    gc: np.ndarray  # (S, 2)
    n_groups: int
    span: int


class IKTables(NamedTuple):
    """All IK sets concatenated in *internal* order: within each node block the solutions are
    sorted by ``sols[:, sort_joint]`` (``key0``) so the kernel can skip candidates by bisection.
    ``ext[i]`` is the caller's global index of internal solution i (used for tie-breaks/outputs).
    """

    sols: np.ndarray  # (S, dof)
    sol_ptr: np.ndarray  # (B, N + 1) global offsets
    sol_node: np.ndarray  # (S,)
    sol_base: np.ndarray  # (S,)
    ext: np.ndarray  # (S,) internal -> caller's global index
    key0: np.ndarray  # (S,) sols[:, sort_joint]
    sort_joint: int
    has_twins: bool  # the caller gave twin groups
    group: np.ndarray  # (S,) twin group of each solution (its own index without twins)
    cls: SegmentClasses
    tw: TwinTables

    @property
    def n_bases(self) -> int:
        return self.sol_ptr.shape[0]

    @property
    def inv(self) -> np.ndarray:
        """Caller's global index -> internal index."""
        inv = np.empty_like(self.ext)
        inv[self.ext] = np.arange(len(self.ext))
        return inv


class Runs(NamedTuple):
    """Alg. 2 runs: root node, root solution (internal index) and base pose of each."""

    root: np.ndarray
    sol: np.ndarray
    base: np.ndarray

    def slice(self, start: int, stop: int) -> Runs:
        return Runs(self.root[start:stop], self.sol[start:stop], self.base[start:stop])


class Costs(NamedTuple):
    """What one iteration's runs search under: penalties, ε, c_max, the pruning bound, d_C and
    the pairs known to collide."""

    node_pen: np.ndarray  # (N,) ρ·ω(u), added to every edge entering u
    sol_bias: np.ndarray  # (S,) ρ_s·‖θ − q_avg⁰‖₂, added to every edge entering via θ
    eps: float
    c_max: float
    bound: float  # J of the best finished run (inf: none yet)
    metric: int  # d_C: 0 = L∞, 1 = L2 (`params.METRICS`)
    blocked: HashTable  # segment class keys verified colliding


class RunRows(NamedTuple):
    """Outputs of a chunk of runs, one row per run."""

    assign: np.ndarray  # (m, N) internal solution of each node, -1 = unmapped
    g: np.ndarray  # (m, N) path cost
    flags: np.ndarray  # (m, 2E) uint8, 1 = improving relaxation (an edge of E)
    objective: np.ndarray  # (m,) J, inf if the run stopped at the bound


class Scratch(NamedTuple):
    """One thread's kernel scratch (see `_generate_map_kernel`)."""

    done: np.ndarray  # (N,) bool
    hc: np.ndarray  # (2E + 1,) heap costs
    hn: np.ndarray  # (2E + 1,) heap nodes
    lb: np.ndarray  # (N,) lower bounds
    suf: np.ndarray  # (N + 1,) their suffix sums


# ---------------------------------------------------------------------------------------------
# Kernels
# ---------------------------------------------------------------------------------------------


@njit(cache=True, nogil=True)
def _dist(sols, a, b, metric, cutoff):
    """d_C(sols[a], sols[b]); returns inf as soon as a partial value reaches ``cutoff``."""
    dof = sols.shape[1]
    if metric == 0:
        m = 0.0
        for j in range(dof):
            d = abs(sols[a, j] - sols[b, j])
            if d > m:
                m = d
                if m >= cutoff:
                    return np.inf
        return m
    s = 0.0
    c2 = cutoff * cutoff
    for j in range(dof):
        d = sols[a, j] - sols[b, j]
        s += d * d
        if s >= c2:
            return np.inf
    return math.sqrt(s)


@njit(cache=True, nogil=True)
def pair_key(a, b, cls):
    """Key of the class of the undirected segment between internal solutions a and b: its twin
    groups and the difference of their 2π shifts, (g_lo · n_groups + g_hi) · span + shift code,
    from ``cls.gc[s] = (group, shift code)`` (`segment_classes`). Segments that are the same
    motion shifted by a common 2π vector (or reversed) share it. Without twin groups every
    solution is its own group and the key is the plain pair."""
    gc = cls.gc
    ga = gc[a, 0]
    gb = gc[b, 0]
    if ga < gb:
        d = gc[b, 1] - gc[a, 1]
    elif ga > gb:
        ga, gb = gb, ga
        d = gc[a, 1] - gc[b, 1]
    else:
        d = abs(gc[b, 1] - gc[a, 1])
    return (ga * cls.n_groups + gb) * cls.span + d + (cls.span - 1) // 2


@njit(cache=True, nogil=True, inline="always")
def _offer(p, dc, dt, best, bp, st, ik, costs):
    """(best, bp) after offering solution p, at C-space distance dc from θ(t) = sols[st], to the
    node: admissible iff |d_C − d_T| < ε, cheaper (ties: lower ext), and the pair is not
    blocked."""
    if not abs(dc - dt) < costs.eps:
        return best, bp
    cost = dc + costs.sol_bias[p]
    if cost < best or (cost == best and ik.ext[p] < ik.ext[bp]):
        blocked = costs.blocked
        if not hs_contains(blocked.table, blocked.bits, pair_key(st, p, ik.cls)):
            return cost, p
    return best, bp


@njit(cache=True, nogil=True)
def _heap_push(hc, hn, size, c, n):
    i = size
    hc[i] = c
    hn[i] = n
    while i > 0:
        p = (i - 1) >> 1
        if hc[i] < hc[p] or (hc[i] == hc[p] and hn[i] < hn[p]):
            tc = hc[i]
            tn = hn[i]
            hc[i] = hc[p]
            hn[i] = hn[p]
            hc[p] = tc
            hn[p] = tn
            i = p
        else:
            break
    return size + 1


@njit(cache=True, nogil=True)
def _heap_pop(hc, hn, size):
    c = hc[0]
    n = hn[0]
    size -= 1
    hc[0] = hc[size]
    hn[0] = hn[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        m = left
        right = left + 1
        if right < size and (
            hc[right] < hc[left] or (hc[right] == hc[left] and hn[right] < hn[left])
        ):
            m = right
        if hc[m] < hc[i] or (hc[m] == hc[i] and hn[m] < hn[i]):
            tc = hc[i]
            tn = hn[i]
            hc[i] = hc[m]
            hn[i] = hn[m]
            hc[m] = tc
            hn[m] = tn
            i = m
        else:
            break
    return c, n, size


@njit(cache=True, nogil=True)
def root_lower_bounds(root_sol, base, ik, metric, c_max, lb):
    """lb[v] = min(c_max, min over v's solutions at base pose ``base`` of d_C(sols[root_sol], ·)):
    per twin group the member nearest in every joint when twin tables exist, else every
    solution."""
    sol_ptr = ik.sol_ptr[base]
    sols = ik.sols
    tw_on = ik.tw.on
    gval = ik.tw.gval
    gcnt = ik.tw.gcnt
    grp_ptr = ik.tw.grp_ptr[base]
    n = sol_ptr.shape[0] - 1
    dof = sols.shape[1]
    x = sols[root_sol]
    two = tw_on and gval.shape[2] == 2  # every joint has at most two values: unrolled
    for v in range(n):
        best = c_max
        if tw_on:
            for gi in range(grp_ptr[v], grp_ptr[v + 1]):
                m = 0.0
                for j in range(dof):
                    if two:
                        dj = min(abs(x[j] - gval[gi, j, 0]), abs(x[j] - gval[gi, j, 1]))
                    else:
                        dj = abs(x[j] - gval[gi, j, 0])
                        for c in range(1, gcnt[j]):
                            dj = min(dj, abs(x[j] - gval[gi, j, c]))
                    if metric == 0:
                        if dj > m:
                            m = dj
                            if m >= best:
                                break
                    else:
                        m += dj * dj
                if metric != 0:
                    m = math.sqrt(m)
                if m < best:
                    best = m
        else:
            for p in range(sol_ptr[v], sol_ptr[v + 1]):
                best = min(best, _dist(sols, root_sol, p, metric, best))
        lb[v] = best


@njit(cache=True, nogil=True)
def _generate_map_kernel(root, root_sol, base, graph, ik, costs, assign, g, flags, sc):
    """Alg. 2 for one (root, root solution at base pose ``base``) on the `Graph` ``graph`` and
    the `IKTables` ``ik`` under the `Costs` ``costs``; writes one run's assign/g/flags rows, returns
    J.

    ``sc`` (`Scratch`) is caller-provided scratch (one set per thread: allocating it per run
    costs page faults and TLB shootdowns in threads).

    ``flags[s] = 1`` marks directed slot s (t → nbr_idx[s]) as an improving relaxation, i.e. an
    edge of E; its configuration pair is (assign[t], assign[u]) since assignments never change.

    Returns inf as soon as J must exceed ``bound`` (the J of a finished run). Bound on J: every
    node's final cost is ≥ lb[v] = min(c_max, d_C from the root solution to v's nearest
    solution) (edge costs are d_C plus non-negative penalties, and d_C is a metric), and when
    node t settles every unsettled node's is also ≥ g[t] (Dijkstra order); settled nodes have
    g ≤ g[t]. So J ≥ Σ settled g + Σ unsettled max(g[t], lb) = Σ settled g +
    Σ all max(g[t], lb) − settled · g[t], kept with lb sorted. A run can stop before its first
    step (then its rows hold no pair); otherwise the rows hold the run so far.
    """
    nbr_ptr, nbr_idx, nbr_dt = graph.nbr_ptr, graph.nbr_idx, graph.nbr_dt
    sols, sol_ptr, key0, sort_joint = ik.sols, ik.sol_ptr[base], ik.key0, ik.sort_joint
    tw_on, gval, gcnt, gtab, gstride = ik.tw.on, ik.tw.gval, ik.tw.gcnt, ik.tw.gtab, ik.tw.gstride
    grp_ptr = ik.tw.grp_ptr[base]
    node_pen, sol_bias, eps, c_max = costs.node_pen, costs.sol_bias, costs.eps, costs.c_max
    bound, metric, blocked = costs.bound, costs.metric, costs.blocked
    done, hc, hn, lb, suf = sc.done, sc.hc, sc.hn, sc.lb, sc.suf
    n = nbr_ptr.shape[0] - 1
    for i in range(n):
        g[i] = c_max
        assign[i] = -1
    flags[:] = 0
    done[:] = False
    g[root] = 0.0
    assign[root] = root_sol
    size = _heap_push(hc, hn, 0, 0.0, root)
    limit = bound * (1.0 + 1e-9) + 1e-9  # margin: the bound's rounding must not prune a tie
    bounded = limit < np.inf
    if bounded:
        root_lower_bounds(root_sol, base, ik, metric, c_max, lb)
        total = 0.0
        for i in range(n):
            total += lb[i]
        if total > limit:  # the bound before the first step (g[root] = 0): no need to sort
            return np.inf
        lb.sort()
        suf[n] = 0.0
        for i in range(n - 1, -1, -1):
            suf[i] = suf[i + 1] + lb[i]
    k = 0  # lb[:k] <= g[t]
    settled = 0
    settled_sum = 0.0
    while size > 0:
        _, t, size = _heap_pop(hc, hn, size)
        if done[t]:
            continue
        gt = g[t]
        if bounded:
            while k < n and lb[k] <= gt:
                k += 1
            if settled_sum + (gt * k + suf[k]) - settled * gt > limit:
                return np.inf
        done[t] = True
        settled += 1
        settled_sum += gt
        st = assign[t]
        for s in range(nbr_ptr[t], nbr_ptr[t + 1]):
            u = nbr_idx[s]
            if done[u]:
                continue
            dt = nbr_dt[s]
            # Admissible iff |d_C − d_T| < ε: Alg. 3's d_C < ε + d_T plus the side d_T − d_C < ε,
            # which it does not imply once d_T can exceed ε (edge_radius > ε). ``cutoff`` is a
            # conservative early exit: a partial d_C above it fails the exact test for sure.
            cutoff = (eps + dt) * (1.0 + 1e-12) + 1e-12
            su = assign[u]
            if su < 0:
                best = np.inf
                bp = -1
                if tw_on and cutoff < _TWIN_CUTOFF:
                    # Twin tables: a candidate within cutoff < π of θ(t) must be, in every joint,
                    # the value of its group nearest θ(t) (a group's values differ by 2π); so one
                    # member per group is evaluated, with the exact d_C the scan would compute.
                    for gi in range(grp_ptr[u], grp_ptr[u + 1]):
                        m = 0.0
                        ti = 0
                        for j in range(sols.shape[1]):
                            x = sols[st, j]
                            dj = abs(x - gval[gi, j, 0])
                            cj = 0
                            for c in range(1, gcnt[j]):
                                dd = abs(x - gval[gi, j, c])
                                if dd < dj:
                                    dj = dd
                                    cj = c
                            if dj > m:
                                m = dj
                                if m >= cutoff:
                                    break
                            ti += cj * gstride[j]
                        if m >= cutoff:
                            continue
                        p = gtab[gi, ti]
                        if p < 0:
                            continue
                        dc = m if metric == 0 else _dist(sols, st, p, metric, cutoff)
                        best, bp = _offer(p, dc, dt, best, bp, st, ik, costs)
                else:
                    # Candidates are sorted by key0; those with |key0 − θ(t)_j| ≥ cutoff cannot
                    # pass.
                    lo_val = sols[st, sort_joint] - cutoff
                    hi_val = sols[st, sort_joint] + cutoff
                    a = sol_ptr[u]
                    b = sol_ptr[u + 1]
                    while a < b:
                        mid = (a + b) >> 1
                        if key0[mid] <= lo_val:
                            a = mid + 1
                        else:
                            b = mid
                    for p in range(a, sol_ptr[u + 1]):
                        if key0[p] >= hi_val:
                            break
                        dc = _dist(sols, st, p, metric, cutoff)
                        best, bp = _offer(p, dc, dt, best, bp, st, ik, costs)
                if bp < 0:
                    continue
                cand = gt + best + node_pen[u]
                if cand < g[u]:
                    assign[u] = bp
                    g[u] = cand
                    size = _heap_push(hc, hn, size, cand, u)
                    flags[s] = 1
            else:
                dc = _dist(sols, st, su, metric, cutoff)
                if not abs(dc - dt) < eps:
                    continue
                cand = gt + (dc + sol_bias[su]) + node_pen[u]
                if cand < g[u]:
                    if hs_contains(blocked.table, blocked.bits, pair_key(st, su, ik.cls)):
                        continue
                    g[u] = cand
                    size = _heap_push(hc, hn, size, cand, u)
                    flags[s] = 1
    total = 0.0
    for i in range(n):
        if i != root:
            total += g[i]
    return total


@njit(cache=True, nogil=True)
def generate_maps(idx, runs, graph, ik, costs, rows, sc):
    """Run the kernel for the `Runs` ``runs`` at indices ``idx`` (into ``runs`` and the
    `RunRows` ``rows``) with one set of scratch buffers; releases the GIL so the lazy checks
    (`hap_gym.hap.decompose.lazy`) can run several of these in threads."""
    for i in range(idx.shape[0]):
        r = idx[i]
        rows.objective[r] = _generate_map_kernel(
            runs.root[r],
            runs.sol[r],
            runs.base[r],
            graph,
            ik,
            costs,
            rows.assign[r],
            rows.g[r],
            rows.flags[r],
            sc,
        )


@njit(cache=True, nogil=True)
def sum_lower_bounds(idx, runs, ik, metric, c_max, out):
    """out[i] = Σ_v lb[v] of run idx[i] of the `Runs` ``runs`` (see `root_lower_bounds`): a
    bound on its J."""
    lb = np.empty(ik.sol_ptr.shape[1] - 1)
    for i in range(idx.shape[0]):
        r = idx[i]
        root_lower_bounds(runs.sol[r], runs.base[r], ik, metric, c_max, lb)
        out[i] = lb.sum()
