"""ε-Gromov-Hausdorff task-space decomposition, HAP's offline stage (paper Alg. 1–4, Sec. IV-D).

This module is PyBullet-free. It works on arrays and one callback:

* the task graph: node positions (N, 3) and undirected edges (E, 2) that the caller already knows
  to be feasible (IK along the interpolated edge), see :func:`radius_edges`;
* the IK solutions of every node as CSR (:class:`IKSet`: ``solutions`` (S, dof), ``offsets``
  (N + 1,), optional ``twin_group`` (S,)), or a list of them, one per base pose (mobile variant);
* ``segments_free(qa (B, dof), qb (B, dof)) -> bool (B,)``: whether the straight configuration-space
  segments qa→qb are collision-free (checked at ``params.cspace_resolution``; see
  :func:`interpolated_segment_checker` to build one from a per-configuration checker).

:func:`decompose` returns a :class:`hap_gym.hap.roadmap.Decomposition`.

Readings chosen where the paper / hap.md are loose (all documented again where they are used):

* An edge t→u is admissible iff ``|d_C(θ(t), p) − d_T(t, u)| < ε`` and its segment is free. Alg. 3
  only states ``d_C < ε + d_T``; the other side ``d_T − d_C < ε`` is *not* implied when an edge can
  be longer than ε in task space (``edge_radius > ε``), e.g. two distant poses reached by nearly the
  same configuration. hap.md requires both sides on every edge, so both are tested.
* Edge cost ``l(t→u) = d_C(θ(t), θ(u)) + ρ·ω(u) + [i ≥ 1]·ρ_s·‖θ(u) − q_avg⁰‖₂``: the penalties
  are charged on the node being entered. Alg. 3 picks the admissible solution of an unmapped node
  minimising this full cost (the bias term is what "biases the chosen IK solutions" towards q_avg⁰);
  ω(u) is the same for all solutions of u, so without ρ_s it is exactly the paper's min-d_C rule.
  Ties go to the lowest solution index.
* ``‖·‖₂`` is used for the subspace bias, the root threshold ζ and the home configuration (the
  public reference implementation does the same).
* E^i holds every edge whose relaxation improved its child (Alg. 4), not only the final
  shortest-path tree; each is stored parent→child. Stored edge costs are pure d_C.
* J sums the final path cost of every node except the root, unreached nodes counting c_max.
* Roots are sampled without replacement from the open nodes that have at least one root-admissible
  solution (within ζ of q_avg⁰ for i ≥ 1); "no admissible root" therefore means no such node.
* Coverage is the share of valid nodes (≥ 1 IK solution under some base pose) mapped by at least
  one kept subspace.

Lazy collision checking (why it is exact) is explained in :func:`generate_map`.

Speed: all Alg. 2 runs of an iteration (every admissible solution of every sampled root, of every
candidate base pose) run in parallel in one numba kernel over CSR adjacency and CSR IK solutions
with a binary heap. An unmapped neighbour's candidates: with twin groups that are full products
of per-joint values (2π twins in a joint-limit box), one member per group, the one nearest θ(t)
in every joint (no other can be within ε + d_T < π); otherwise the node's solutions, kept sorted
by the joint that varies most between a node's solutions, are narrowed by bisection before d_C
is computed (with an early exit). Segment verdicts live in numba hash sets keyed by segment class
(twins shifted by a common 2π vector share one), shared by all runs, roots and subspaces. Runs
go in stages (the first run of every root, then of every twin group, then the rest); each
stage's pairs are verified before the next, and a run whose J provably exceeds that of the
best finished run stops early (see :func:`_solve_runs`). Use ``numba.set_num_threads`` to limit
the threads.
For a mobile base with one callable ``segments_free`` the same checker is used for every base
pose; pass one callable per base pose when collisions depend on the base.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numba
import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from hap_gym.hap.roadmap import Decomposition
from hap_gym.util.threads import pool as _pool

__all__ = [
    "HAPParams",
    "IKSet",
    "MapResult",
    "ProgressInfo",
    "SegmentsFree",
    "cache_key",
    "decompose",
    "generate_map",
    "home_config",
    "interpolated_segment_checker",
    "radius_edges",
    "task_distances",
]

SegmentsFree = Callable[[np.ndarray, np.ndarray], np.ndarray]
"""Batched segment checker: ``(qa (B, dof), qb (B, dof)) -> bool (B,)``, True = collision-free."""

_METRICS = {"linf": 0, "l2": 1}
_INT_FIELDS = ("num_roots", "max_subspaces", "min_subspace_size", "seed")
_TWO_PI = 2.0 * math.pi
_CHUNK_BYTES = 96 * 1024 * 1024  # per chunk of runs: flags (2E bytes) + assign/g rows
_PARALLEL_MIN_WORK = 200_000  # runs × directed slots below which runs stay in the caller
_TWIN_CUTOFF = 3.0  # rad: below it (< π minus twin round-off) the twin tables replace the scan
_TWIN_TABLE_MAX = 4096  # members per twin group the tables allow (product of per-joint values)


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class HAPParams:
    """Parameters of the decomposition; defaults follow the public reference implementation.

    An env's values are its spec's `hap:` section (:class:`hap_gym.config.hap.HAPSpec`, turned
    into this by :func:`hap_gym.hap.offline.load_hap_params`); the core takes only this.

    epsilon: ε of the ε-GHA (edge bound |d_C − d_T| < ε).
    edge_radius: task-graph connection radius in metres (used by :func:`radius_edges`).
    num_roots: roots sampled from T_open per iteration (Alg. 1 line 5).
    max_subspaces: stop after this many subspaces.
    min_subspace_size: a new subspace with fewer mapped nodes is discarded and the loop stops.
    coverage_target: stop once this share of valid nodes is mapped (1.0 = only when T_open = ∅).
    c_max: initial path cost of every node (also the cost of an unreached node in J).
    rho: exploration penalty ρ per earlier mapping ω(u) of the entered node.
    rho_s: subspace bias ρ_s·‖θ(u) − q_avg⁰‖₂ for subspaces i ≥ 1.
    zeta: root threshold ‖q_root − q_avg⁰‖₂ < ζ for i ≥ 1; None disables it.
    cspace_resolution: segment collision-check resolution in rad; read by the segment checker
        (the core only forwards it, e.g. to :func:`interpolated_segment_checker`).
    metric_c: configuration metric d_C, "linf" (paper) or "l2".
    metric_t: task metric d_T on positions, "l2" (paper) or "linf".
    seed: seed of the root-sampling numpy Generator.
    """

    epsilon: float = 1.0
    edge_radius: float = 0.16
    num_roots: int = 5
    max_subspaces: int = 5
    min_subspace_size: int = 1
    coverage_target: float = 1.0
    c_max: float = 5.0
    rho: float = 0.0
    rho_s: float = 0.0
    zeta: float | None = 6.0
    cspace_resolution: float = 0.1
    metric_c: str = "linf"
    metric_t: str = "l2"
    seed: int = 0

    def __post_init__(self) -> None:
        def num(name: str, positive: bool) -> None:
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float, np.integer, np.floating))
                or not math.isfinite(v)
            ):
                raise ValueError(f"HAPParams.{name} must be a finite number, got {v!r}")
            if positive and v <= 0:
                raise ValueError(f"HAPParams.{name} must be > 0, got {v!r}")
            if not positive and v < 0:
                raise ValueError(f"HAPParams.{name} must be >= 0, got {v!r}")

        def integer(name: str, minimum: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
                raise ValueError(f"HAPParams.{name} must be an integer >= {minimum}, got {v!r}")

        for name in ("epsilon", "edge_radius", "c_max", "cspace_resolution"):
            num(name, positive=True)
        for name in ("rho", "rho_s"):
            num(name, positive=False)
        for name, minimum in (("num_roots", 1), ("max_subspaces", 1), ("min_subspace_size", 1)):
            integer(name, minimum)
        integer("seed", 0)
        num("coverage_target", positive=True)
        if self.coverage_target > 1.0:
            raise ValueError(
                f"HAPParams.coverage_target must be in (0, 1], got {self.coverage_target}"
            )
        if self.zeta is not None:
            num("zeta", positive=True)
        if self.metric_c not in _METRICS:
            raise ValueError(
                f"HAPParams.metric_c must be one of {sorted(_METRICS)}, got {self.metric_c!r}"
            )
        if self.metric_t not in _METRICS:
            raise ValueError(
                f"HAPParams.metric_t must be one of {sorted(_METRICS)}, got {self.metric_t!r}"
            )
        for f in dataclasses.fields(self):  # plain Python types, so to_json() always works
            v = getattr(self, f.name)
            if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                cast = int if f.name in _INT_FIELDS else float
                object.__setattr__(self, f.name, cast(v))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HAPParams:
        """Build from a mapping; an unknown key or an invalid value raises ValueError naming it."""
        if not isinstance(d, dict):
            raise ValueError(f"HAPParams.from_dict expects a dict, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        for k in d:
            if k not in names:
                raise ValueError(f"unknown HAPParams key {k!r}; valid keys: {', '.join(names)}")
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """Canonical JSON (sorted keys) used in the cache file and the cache key."""
        return json.dumps(self.to_dict(), sort_keys=True)


class IKSet(NamedTuple):
    """IK solutions of all N nodes as CSR: node n owns ``solutions[offsets[n]:offsets[n + 1]]``.

    ``twin_group`` (optional, (S,) int): solutions of the same node with equal id differ only by
    multiples of 2π per joint (checked to 1e-6 turns). The core then checks one segment per class
    of segments that are the same motion shifted by a common 2π vector and gives the verdict to
    every member. Pass it only if ``segments_free`` is invariant to such shifts: true for a
    collision checker of revolute joints (forward kinematics is 2π-periodic; both segments stay
    inside the joint-limit box because their endpoints are valid solutions and the box is convex).
    Maps from twin root solutions are *not* merged: joint limits make the candidate sets of a
    shifted run differ in general, so such runs may legitimately produce different maps.
    """

    solutions: np.ndarray
    offsets: np.ndarray
    twin_group: np.ndarray | None = None


@dataclass(frozen=True)
class ProgressInfo:
    """Reported to the ``progress`` callback after each Alg. 1 iteration."""

    subspace: int
    size: int
    kept: bool
    objective: float
    base_index: int
    root: int
    coverage: float
    runs: int
    segment_checks: int
    elapsed: float


@dataclass
class MapResult:
    """One Alg. 2 run: assignment (N,) global solution index or −1, path cost (N,), J, edges."""

    assignment: np.ndarray
    cost: np.ndarray
    objective: float
    edges: np.ndarray  # (M, 2) parent, child


# ---------------------------------------------------------------------------------------------
# Graph helpers
# ---------------------------------------------------------------------------------------------


def radius_edges(positions: np.ndarray, radius: float) -> np.ndarray:
    """Undirected pairs (E, 2), i < j, of positions closer than ``radius`` (L2), sorted."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be (N, 3), got {pos.shape}")
    if len(pos) < 2:
        return np.empty((0, 2), dtype=np.int64)
    pairs = cKDTree(pos).query_pairs(float(radius), output_type="ndarray").astype(np.int64)
    pairs.sort(axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def task_distances(positions: np.ndarray, edges: np.ndarray, metric: str = "l2") -> np.ndarray:
    """d_T of each edge (E,) on positions."""
    diff = positions[edges[:, 0]] - positions[edges[:, 1]]
    if metric == "linf":
        return np.abs(diff).max(axis=1) if len(diff) else np.empty(0)
    return np.sqrt((diff * diff).sum(axis=1))


def home_config(home_ik_solutions: np.ndarray, q_avg0: np.ndarray) -> np.ndarray:
    """The home IK solution closest (L2) to the mean configuration of the first subspace."""
    sols = np.atleast_2d(np.asarray(home_ik_solutions, dtype=np.float64))
    if sols.shape[0] == 0:
        raise ValueError("home pose has no IK solution")
    return sols[int(np.argmin(np.linalg.norm(sols - np.asarray(q_avg0), axis=1)))].copy()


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


def cache_key(params: HAPParams, *parts: Any) -> str:
    """sha256 hex over the params JSON and the given arrays / strings (dtype, shape, bytes)."""
    h = hashlib.sha256(params.to_json().encode())
    for p in parts:
        if isinstance(p, str):
            h.update(b"s" + p.encode())
        else:
            a = np.ascontiguousarray(p)
            h.update(f"a{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------
# Kernel argument bundles
# ---------------------------------------------------------------------------------------------
# The numba kernels take these typed NamedTuples of arrays (numba passes them as structs), so no
# call site depends on the order of 30 positional arrays. Kernels read fields by name.


class _HashTable(NamedTuple):
    """A `_KeySet`'s storage as kernels read it: open-addressing table, log2 of its size."""

    table: np.ndarray  # (2**bits,) int64, -1 = empty slot
    bits: int


class _Graph(NamedTuple):
    """The task graph: undirected edges, and their directed slots as CSR (slot s is
    ``slot_src[s] → nbr_idx[s]``; the slots of node t are ``nbr_ptr[t]:nbr_ptr[t + 1]``)."""

    n: int
    edges: np.ndarray  # (E, 2) u < v
    dt: np.ndarray  # (E,) d_T
    nbr_ptr: np.ndarray  # (N + 1,)
    nbr_idx: np.ndarray  # (2E,)
    nbr_dt: np.ndarray  # (2E,)
    slot_src: np.ndarray  # (2E,)


class _TwinTables(NamedTuple):
    """Per twin group, the distinct values of each joint and the member holding each combination
    (see `_twin_tables`); ``on`` is False when the tables do not apply (then the kernel scans)."""

    on: bool
    gval: np.ndarray  # (G, dof, W) values of each group in each joint
    gcnt: np.ndarray  # (dof,) W_j
    gtab: np.ndarray  # (G, P) member (internal solution) of each value combination, or -1
    gstride: np.ndarray  # (dof,) strides of the combination index
    grp_ptr: np.ndarray  # (B, N + 1) twin groups of each node, per base pose


class _SegmentClasses(NamedTuple):
    """What `_pair_key` needs: ``gc[s] = (twin group, shift code)`` of internal solution s."""

    gc: np.ndarray  # (S, 2)
    n_groups: int
    span: int


class _IK(NamedTuple):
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
    cls: _SegmentClasses
    tw: _TwinTables

    @property
    def n_bases(self) -> int:
        return self.sol_ptr.shape[0]

    @property
    def inv(self) -> np.ndarray:
        """Caller's global index -> internal index."""
        inv = np.empty_like(self.ext)
        inv[self.ext] = np.arange(len(self.ext))
        return inv


class _Runs(NamedTuple):
    """Alg. 2 runs: root node, root solution (internal index) and base pose of each."""

    root: np.ndarray
    sol: np.ndarray
    base: np.ndarray

    def slice(self, start: int, stop: int) -> _Runs:
        return _Runs(self.root[start:stop], self.sol[start:stop], self.base[start:stop])


class _Costs(NamedTuple):
    """What one iteration's runs search under: penalties, ε, c_max, the pruning bound, d_C and
    the pairs known to collide."""

    node_pen: np.ndarray  # (N,) ρ·ω(u), added to every edge entering u
    sol_bias: np.ndarray  # (S,) ρ_s·‖θ − q_avg⁰‖₂, added to every edge entering via θ
    eps: float
    c_max: float
    bound: float  # J of the best finished run (inf: none yet)
    metric: int  # d_C: 0 = L∞, 1 = L2 (`_METRICS`)
    blocked: _HashTable  # segment class keys verified colliding


class _RunRows(NamedTuple):
    """Outputs of a chunk of runs, one row per run."""

    assign: np.ndarray  # (m, N) internal solution of each node, -1 = unmapped
    g: np.ndarray  # (m, N) path cost
    flags: np.ndarray  # (m, 2E) uint8, 1 = improving relaxation (an edge of E)
    objective: np.ndarray  # (m,) J, inf if the run stopped at the bound


class _Scratch(NamedTuple):
    """One thread's kernel scratch (see `_generate_map_kernel`)."""

    done: np.ndarray  # (N,) bool
    hc: np.ndarray  # (2E + 1,) heap costs
    hn: np.ndarray  # (2E + 1,) heap nodes
    lb: np.ndarray  # (N,) lower bounds
    suf: np.ndarray  # (N + 1,) their suffix sums


# ---------------------------------------------------------------------------------------------
# Numba kernels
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
def _pair_key(a, b, cls):
    """Key of the class of the undirected segment between internal solutions a and b: its twin
    groups and the difference of their 2π shifts, (g_lo · n_groups + g_hi) · span + shift code,
    from ``cls.gc[s] = (group, shift code)`` (`_segment_classes`). Segments that are the same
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


# Open-addressing hash set of non-negative int64 keys: a power-of-two table, -1 = empty slot.


@njit(cache=True, nogil=True)
def _hs_slot(key, bits):
    h = np.uint64(key) * np.uint64(11400714819323198485)
    return np.int64(h >> np.uint64(64 - bits))


@njit(cache=True, nogil=True)
def _hs_contains(table, bits, key):
    mask = table.shape[0] - 1
    i = _hs_slot(key, bits)
    while True:
        v = table[i]
        if v == key:
            return True
        if v == -1:
            return False
        i = (i + 1) & mask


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
        if not _hs_contains(blocked.table, blocked.bits, _pair_key(st, p, ik.cls)):
            return cost, p
    return best, bp


@njit(cache=True, nogil=True)
def _hs_insert(table, bits, key):
    mask = table.shape[0] - 1
    i = _hs_slot(key, bits)
    while True:
        v = table[i]
        if v == key:
            return False
        if v == -1:
            table[i] = key
            return True
        i = (i + 1) & mask


@njit(cache=True)
def _hs_insert_many(table, bits, keys):
    added = 0
    for k in keys:
        added += _hs_insert(table, bits, k)
    return added


class _KeySet:
    """Growable hash set of int64 keys usable from numba kernels (``table``, ``bits``)."""

    def __init__(self) -> None:
        self.bits = 4
        self.table = np.full(1 << self.bits, -1, dtype=np.int64)
        self.count = 0

    def add(self, keys: np.ndarray) -> None:
        if keys.size == 0:
            return
        need = 2 * (self.count + keys.size)
        if need > self.table.shape[0]:
            old = self.table[self.table >= 0]
            self.bits = max(4, int(need).bit_length())
            self.table = np.full(1 << self.bits, -1, dtype=np.int64)
            self.count = _hs_insert_many(self.table, self.bits, old)
        self.count += _hs_insert_many(self.table, self.bits, keys)

    @property
    def view(self) -> _HashTable:
        """The current storage for kernels (re-read after `add`: it may reallocate)."""
        return _HashTable(self.table, self.bits)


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
def _root_lower_bounds(root_sol, base, ik, metric, c_max, lb):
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
    """Alg. 2 for one (root, root solution at base pose ``base``) on the `_Graph` ``graph`` and
    the `_IK` ``ik`` under the `_Costs` ``costs``; writes one run's assign/g/flags rows, returns
    J.

    ``sc`` (`_Scratch`) is caller-provided scratch (one set per thread: allocating it per run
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
        _root_lower_bounds(root_sol, base, ik, metric, c_max, lb)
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
                    if _hs_contains(blocked.table, blocked.bits, _pair_key(st, su, ik.cls)):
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
def _generate_maps(idx, runs, graph, ik, costs, rows, sc):
    """Run the kernel for the `_Runs` ``runs`` at indices ``idx`` (into ``runs`` and the
    `_RunRows` ``rows``) with one set of scratch buffers; releases the GIL so :func:`_run_maps`
    can run several of these in threads."""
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
def _unverified_keys(idx, rows, graph, cls, known):
    """Class keys of the improving relaxations of runs ``idx`` (rows of the `_RunRows` ``rows``)
    that are not in the `_HashTable` ``known``, each once (in order of first use), with the pair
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
                key = _pair_key(u, v, cls)
                if not _hs_contains(known.table, known.bits, key) and _hs_insert(seen, bits, key):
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
        keep[i] = _hs_insert(seen, bits, keys[i])
    return keys[keep], sa[keep], sb[keep]


def _new_pairs(
    pending: np.ndarray, rows: _RunRows, graph: _Graph, cls: _SegmentClasses, known: _HashTable
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """`_unverified_keys` of runs ``pending``, split over threads for large batches (each part in
    run order, parts merged in order: the same result as one call)."""
    n_threads = numba.get_num_threads()
    if n_threads <= 1 or len(pending) < 64:
        return _unverified_keys(pending, rows, graph, cls, known)
    parts = np.array_split(pending, n_threads)
    res = list(
        _pool(n_threads).map(lambda part: _unverified_keys(part, rows, graph, cls, known), parts)
    )
    return _merge_new(*(np.concatenate(x) for x in zip(*res, strict=True)))


@njit(cache=True)
def _runs_hit(idx, rows, graph, cls, keys):
    """Which runs in ``idx`` (rows of ``rows``) used a pair whose class key is in the
    `_HashTable` ``keys``."""
    flags, assign, slot_src, nbr_idx = rows.flags, rows.assign, graph.slot_src, graph.nbr_idx
    hit = np.zeros(idx.shape[0], dtype=np.bool_)
    for i in range(idx.shape[0]):
        r = idx[i]
        row = flags[r]
        a = assign[r]
        for s in range(row.shape[0]):
            if row[s] and _hs_contains(
                keys.table, keys.bits, _pair_key(a[slot_src[s]], a[nbr_idx[s]], cls)
            ):
                hit[i] = True
                break
    return hit


# ---------------------------------------------------------------------------------------------
# Problem setup
# ---------------------------------------------------------------------------------------------


def _build_graph(
    positions: np.ndarray, edges: np.ndarray, edge_lengths: np.ndarray | None, metric_t: str
) -> _Graph:
    n = len(positions)
    e = np.asarray(edges)
    if e.size == 0:
        e = np.empty((0, 2), dtype=np.int64)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        raise ValueError(f"edges must be an (E, 2) integer array, got {e.shape} {e.dtype}")
    e = e.astype(np.int64)
    if len(e) and (e.min() < 0 or e.max() >= n):
        raise ValueError("edges reference a node outside [0, N)")
    if np.any(e[:, 0] == e[:, 1]):
        raise ValueError("edges contain a self-loop")
    if edge_lengths is not None:
        lengths = np.asarray(edge_lengths, dtype=np.float64)
        if lengths.shape != (len(e),) or not np.all(np.isfinite(lengths)) or np.any(lengths < 0):
            raise ValueError("edge_lengths must be (E,) finite and >= 0")
    e = np.sort(e, axis=1)
    key = e[:, 0] * n + e[:, 1]
    order = np.argsort(key, kind="stable")
    first = order[np.concatenate([[True], np.diff(key[order]) != 0])] if len(e) else order
    e = e[first].reshape(-1, 2)
    dt = lengths[first] if edge_lengths is not None else task_distances(positions, e, metric_t)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    ddt = np.concatenate([dt, dt])
    order = np.lexsort((dst, src))
    src, dst, ddt = src[order], dst[order], ddt[order]
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=ptr[1:])
    return _Graph(
        n=n,
        edges=e,
        dt=np.ascontiguousarray(dt),
        nbr_ptr=ptr,
        nbr_idx=dst.copy(),
        nbr_dt=ddt.copy(),
        slot_src=src.copy(),
    )


def _as_ikset(x: Any, where: str) -> IKSet:
    if isinstance(x, IKSet):
        return x
    if isinstance(x, tuple) and len(x) in (2, 3):
        return IKSet(*x)
    raise ValueError(f"{where}: expected IKSet or (solutions, offsets[, twin_group])")


def _build_ik(ik_sets: Any, n: int) -> tuple[_IK, bool]:
    mobile = isinstance(ik_sets, list)
    sets = (
        [_as_ikset(s, f"ik_sets[{i}]") for i, s in enumerate(ik_sets)]
        if mobile
        else [_as_ikset(ik_sets, "ik_sets")]
    )
    if not sets:
        raise ValueError("ik_sets: the mobile variant needs at least one base pose")
    dof = None
    sols_l, ptr_l, node_l, base_l, grp_l = [], [], [], [], []
    any_twins = any(s.twin_group is not None for s in sets)
    offset = 0
    gid_offset = 0
    for b, s in enumerate(sets):
        sols = np.asarray(s.solutions, dtype=np.float64)
        offs = np.asarray(s.offsets)
        if sols.ndim != 2 or sols.shape[1] == 0:
            raise ValueError(f"ik set {b}: solutions must be (S, dof), got {sols.shape}")
        if dof is None:
            dof = sols.shape[1]
        elif sols.shape[1] != dof:
            raise ValueError(f"ik set {b}: dof {sols.shape[1]} differs from {dof}")
        if not np.all(np.isfinite(sols)):
            raise ValueError(f"ik set {b}: solutions must be finite")
        if offs.shape != (n + 1,) or not np.issubdtype(offs.dtype, np.integer):
            raise ValueError(f"ik set {b}: offsets must be ({n + 1},) integer, got {offs.shape}")
        offs = offs.astype(np.int64)
        if offs[0] != 0 or offs[-1] != len(sols) or np.any(np.diff(offs) < 0):
            raise ValueError(f"ik set {b}: offsets must rise from 0 to S={len(sols)}")
        node = np.repeat(np.arange(n, dtype=np.int64), np.diff(offs))
        sols_l.append(sols)
        ptr_l.append(offs + offset)
        node_l.append(node)
        base_l.append(np.full(len(sols), b, dtype=np.int64))
        if any_twins:
            tg = np.arange(len(sols)) if s.twin_group is None else np.asarray(s.twin_group)
            if tg.shape != (len(sols),) or not np.issubdtype(tg.dtype, np.integer):
                raise ValueError(f"ik set {b}: twin_group must be (S,) integer")
            tg = tg.astype(np.int64)
            order = np.lexsort((tg, node))
            change = np.ones(len(order), dtype=bool)
            change[1:] = (np.diff(node[order]) != 0) | (np.diff(tg[order]) != 0)
            local = np.empty(len(order), dtype=np.int64)
            local[order] = np.cumsum(change) - 1
            grp_l.append(local + gid_offset)
            gid_offset += int(local.max()) + 1 if len(local) else 0
        offset += len(sols)
    ext_sols = np.concatenate(sols_l)
    sol_node = np.concatenate(node_l)
    sol_base = np.concatenate(base_l)
    block = sol_base * n + sol_node
    spread = np.zeros(dof)
    if len(ext_sols):
        c = np.maximum(np.bincount(block, minlength=n * len(sets)), 1)
        for j in range(dof):
            m = np.bincount(block, ext_sols[:, j], minlength=n * len(sets))
            spread[j] = np.abs(ext_sols[:, j] - (m / c)[block]).mean()
    sort_joint = int(np.argmax(spread))
    ext = np.lexsort((np.arange(len(ext_sols)), ext_sols[:, sort_joint], block)).astype(np.int64)
    all_sols = np.ascontiguousarray(ext_sols[ext])
    twins = None
    if any_twins:
        group = np.concatenate(grp_l).astype(np.int64)[ext]
        order = np.argsort(group, kind="stable")
        gptr = np.zeros(gid_offset + 1, dtype=np.int64)
        np.cumsum(np.bincount(group, minlength=gid_offset), out=gptr[1:])
        rep = order[gptr[:-1]]
        shift = np.empty(all_sols.shape, dtype=np.int64)
        if not _twin_shifts(all_sols, group, rep, shift):
            raise ValueError("twin_group: solutions sharing a group must differ by multiples of 2π")
        twins = (group, gptr, order.astype(np.int64), shift)
    ik = _IK(
        sols=all_sols,
        sol_ptr=np.stack(ptr_l),
        sol_node=sol_node,
        sol_base=sol_base,
        ext=ext,
        key0=np.ascontiguousarray(all_sols[:, sort_joint]),
        sort_joint=sort_joint,
        has_twins=twins is not None,
        group=twins[0] if twins is not None else np.arange(len(all_sols), dtype=np.int64),
        cls=_segment_classes(len(all_sols), dof, twins),
        tw=_twin_tables(all_sols, twins, sol_node, sol_base, n, len(sets)),
    )
    return ik, mobile


@njit(cache=True)
def _twin_shifts(sols, group, rep, shift):
    """shift = rint((sols − sols[rep of group]) / 2π) per joint; False if some difference is off a
    multiple of 2π by more than 1e-6 turns (the numpy expression it replaces, element-wise)."""
    for i in range(sols.shape[0]):
        r = rep[group[i]]
        for j in range(sols.shape[1]):
            k = (sols[i, j] - sols[r, j]) / _TWO_PI
            shift[i, j] = np.int64(np.rint(k))
            if abs(k - np.rint(k)) > 1e-6:
                return False
    return True


@njit(cache=True)
def _shift_ranks(shift, group, n_groups, rank, counts):
    """rank = shift − the group's lowest shift, counts = highest − lowest + 1, per joint."""
    dof = shift.shape[1]
    lo = np.full((n_groups, dof), np.iinfo(np.int64).max)
    hi = np.full((n_groups, dof), np.iinfo(np.int64).min)
    for i in range(shift.shape[0]):
        g = group[i]
        for j in range(dof):
            lo[g, j] = min(lo[g, j], shift[i, j])
            hi[g, j] = max(hi[g, j], shift[i, j])
    for i in range(shift.shape[0]):
        for j in range(dof):
            rank[i, j] = shift[i, j] - lo[group[i], j]
    for g in range(n_groups):
        for j in range(dof):
            counts[g, j] = hi[g, j] - lo[g, j] + 1


@njit(cache=True)
def _fill_twin_tables(sols, group, rep, rank, gstride, gval, gtab):
    """Fill `_twin_tables`' gval (padding: the group representative's value) and gtab; False if
    two members of a group share a shift but not a value, or share a cell."""
    dof = sols.shape[1]
    for g in range(gval.shape[0]):
        for j in range(dof):
            for c in range(gval.shape[2]):
                gval[g, j, c] = sols[rep[g], j]
    for i in range(sols.shape[0]):
        g = group[i]
        cell = 0
        for j in range(dof):
            gval[g, j, rank[i, j]] = sols[i, j]
            cell += rank[i, j] * gstride[j]
        if gtab[g, cell] >= 0:
            return False
        gtab[g, cell] = i
    for i in range(sols.shape[0]):
        for j in range(dof):
            if gval[group[i], j, rank[i, j]] != sols[i, j]:
                return False
    return True


def _twin_tables(
    sols: np.ndarray,
    twins: tuple | None,
    sol_node: np.ndarray,
    sol_base: np.ndarray,
    n: int,
    n_bases: int,
) -> _TwinTables:
    """Tables that let the kernel find an unmapped node's candidates per twin group instead of
    scanning them: ``gval`` (G, dof, W) the distinct values (exact) of each group in each joint,
    ``gcnt`` (dof,) their count W_j (fewer are padded by repeating the first), ``gtab`` (G, P) the
    member holding each combination of values (index Σ c_j · gstride_j), ``grp_ptr`` (B, N + 1)
    the groups of each node. Built only when every group is the full product of its per-joint
    values (true for 2π twins within a joint-limit box), else ``on`` is False."""
    dof = sols.shape[1]
    none = _TwinTables(
        on=False,
        gval=np.zeros((1, dof, 1)),
        gcnt=np.ones(dof, np.int64),
        gtab=np.zeros((1, 1), np.int64),
        gstride=np.zeros(dof, np.int64),
        grp_ptr=np.zeros((n_bases, n + 1), dtype=np.int64),
    )
    if twins is None or len(sols) == 0:
        return none
    group, gptr, gmem, shift = twins
    G = len(gptr) - 1
    # a member's value in joint j is told apart by its 2π shift: rank it among its group's shifts
    rank = np.empty_like(shift)
    counts = np.empty((G, dof), dtype=np.int64)
    _shift_ranks(shift, group, G, rank, counts)
    gcnt = counts.max(axis=0)
    P = int(np.prod(gcnt))
    if P > _TWIN_TABLE_MAX or not np.array_equal(np.prod(counts, axis=1), np.diff(gptr)):
        return none
    gval = np.empty((G, dof, int(gcnt.max())))
    gstride = np.concatenate([[1], np.cumprod(gcnt[:-1])]).astype(np.int64)
    gtab = np.full((G, P), -1, dtype=np.int64)
    if not _fill_twin_tables(sols, group, gmem[gptr[:-1]], rank, gstride, gval, gtab):
        return none  # members of equal shift differ in value, or a repeated member
    rep = gmem[gptr[:-1]]
    gkey = sol_base[rep] * n + sol_node[rep]  # ascending: groups are numbered per base, node
    grp_ptr = np.stack([np.searchsorted(gkey, b * n + np.arange(n + 1)) for b in range(n_bases)])
    return _TwinTables(
        on=True,
        gval=gval,
        gcnt=gcnt,
        gtab=gtab,
        gstride=gstride,
        grp_ptr=grp_ptr.astype(np.int64),
    )


def _segment_classes(n_sols: int, dof: int, twins: tuple | None) -> _SegmentClasses:
    """(gc, n_groups, span) for :func:`_pair_key`: gc[s] = (twin group, shift code) of solution
    s. A solution's 2π shift vector relative to its group's representative (digits in
    [lo, hi]) is coded in base 2(hi − lo) + 1, so the code difference of two solutions spells
    their shift difference uniquely (balanced digits); without twins every solution is its own
    group and the code is 0."""
    if twins is None:
        gc = np.zeros((n_sols, 2), dtype=np.int64)
        gc[:, 0] = np.arange(n_sols)
        return _SegmentClasses(gc, max(n_sols, 1), 1)
    group, _, _, shift = twins
    n_groups = int(group.max()) + 1 if len(group) else 1
    width = int(shift.max() - shift.min()) if shift.size else 0
    base = 2 * width + 1
    span = base**dof
    if n_groups * n_groups * span >= 2**62:
        raise ValueError("too many solutions and twin groups for 64-bit segment keys")
    gc = np.stack([group, shift @ (base ** np.arange(dof, dtype=np.int64))], axis=1)
    return _SegmentClasses(np.ascontiguousarray(gc, dtype=np.int64), n_groups, span)


# ---------------------------------------------------------------------------------------------
# Lazy collision checking
# ---------------------------------------------------------------------------------------------


class _SegmentCache:
    """Segment verdicts shared by all runs, roots and subspaces of one decomposition.

    ``free`` / ``blocked`` hold segment class keys (:func:`_pair_key`) verified free / colliding;
    the numba Dijkstra reads ``blocked``. With twin groups a class is every segment that is the
    same motion shifted by a common 2π vector: it is checked once (on the first pair that used
    it) and the verdict holds for every member.
    """

    def __init__(self, ik: _IK, callbacks: Sequence[SegmentsFree]):
        self.ik = ik
        self.callbacks = callbacks
        self.free = _KeySet()
        self.blocked = _KeySet()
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


@dataclass
class _Best:
    index: int = -1
    objective: float = math.inf
    assign: np.ndarray | None = None
    g: np.ndarray | None = None
    flags: np.ndarray | None = None
    dijkstra_runs: int = 0
    rounds: int = 0


_LOCAL = threading.local()


def _scratch(n: int, slots: int) -> _Scratch:
    """This thread's kernel scratch (reused: fresh buffers per run cost page faults)."""
    sc = getattr(_LOCAL, "scratch", None)
    if sc is None or sc.done.shape[0] != n or sc.hc.shape[0] != slots + 1:
        sc = _Scratch(
            done=np.empty(n, dtype=np.bool_),
            hc=np.empty(slots + 1, dtype=np.float64),
            hn=np.empty(slots + 1, dtype=np.int64),
            lb=np.empty(n, dtype=np.float64),
            suf=np.empty(n + 1, dtype=np.float64),
        )
        _LOCAL.scratch = sc
    return sc


@njit(cache=True, nogil=True)
def _sum_lower_bounds(idx, runs, ik, metric, c_max, out):
    """out[i] = Σ_v lb[v] of run idx[i] of the `_Runs` ``runs`` (see `_root_lower_bounds`): a
    bound on its J."""
    lb = np.empty(ik.sol_ptr.shape[1] - 1)
    for i in range(idx.shape[0]):
        r = idx[i]
        _root_lower_bounds(runs.sol[r], runs.base[r], ik, metric, c_max, lb)
        out[i] = lb.sum()


def _start_bounds(pending: np.ndarray, runs: _Runs, ik: _IK, costs: _Costs) -> np.ndarray:
    """Σ_v lb[v] of each pending run, on the threads."""
    out = np.empty(len(pending))
    n_threads = numba.get_num_threads()
    parts = np.array_split(np.arange(len(pending)), max(1, min(len(pending) // 16, n_threads)))

    def run(part: np.ndarray) -> None:
        res = np.empty(len(part))
        _sum_lower_bounds(pending[part], runs, ik, costs.metric, costs.c_max, res)
        out[part] = res

    list(_pool(n_threads).map(run, parts))
    return out


def _run_maps(
    pending: np.ndarray, runs: _Runs, graph: _Graph, ik: _IK, costs: _Costs, rows: _RunRows
) -> None:
    """Run the kernels of runs ``pending`` on ``numba.get_num_threads()`` threads (the kernels
    release the GIL; tasks are small so the threads stay balanced), or inline when small."""
    n, slots = graph.n, len(graph.nbr_idx)
    n_threads = numba.get_num_threads()
    if n_threads <= 1 or len(pending) < 2 or len(pending) * slots < _PARALLEL_MIN_WORK:
        _generate_maps(pending, runs, graph, ik, costs, rows, _scratch(n, slots))
        return
    tasks = np.array_split(pending, min(len(pending), 8 * n_threads))

    def run(task: np.ndarray) -> None:
        _generate_maps(task, runs, graph, ik, costs, rows, _scratch(n, slots))

    list(_pool(n_threads).map(run, tasks))


def _solve_runs(
    graph: _Graph,
    ik: _IK,
    cache: _SegmentCache,
    runs: _Runs,
    node_pen: np.ndarray,
    sol_bias: np.ndarray,
    params: HAPParams,
) -> _Best:
    """All Alg. 2 runs of one iteration with lazy collision checking; keeps the first lowest J.

    Runs are processed in chunks bounded in memory, each in stages: the first run of every
    root, then the first of every other twin group of root solutions, then the rest. Per stage
    and round, all pairs not verified yet go to the checker in one batched call, and only runs
    that used a colliding pair rerun; a run none of whose pairs collided is final. The lowest J
    of the final runs so far bounds the later stages: a run whose J provably exceeds it stops
    early (see `_generate_map_kernel`) and cannot be the first lowest. A stopped run's pairs so
    far are verified like any run's: if one collides it reruns, since only a prefix of
    verified-free pairs is the prefix of the eager run (the lazy-equals-eager argument of
    :func:`generate_map`, step by step).
    """
    n, slots = graph.n, len(graph.nbr_idx)
    r_total = len(runs.root)
    chunk = max(1, min(r_total, _CHUNK_BYTES // max(slots + 16 * n, 1)))
    best = _Best()
    costs = _Costs(
        node_pen=node_pen,
        sol_bias=sol_bias,
        eps=float(params.epsilon),
        c_max=float(params.c_max),
        bound=math.inf,
        metric=_METRICS[params.metric_c],
        blocked=cache.blocked.view,
    )
    for start in range(0, r_total, chunk):
        stop = min(start + chunk, r_total)
        m = stop - start
        part = runs.slice(start, stop)
        rows = _RunRows(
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
                    hit_set = _KeySet()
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


def _map_edges(graph: _Graph, flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Recorded edges (M, 2) parent→child in slot order, and their d_T (M,)."""
    s = np.flatnonzero(flags)
    return np.stack([graph.slot_src[s], graph.nbr_idx[s]], axis=1).astype(np.int64), graph.nbr_dt[s]


def _callbacks(
    segments_free: SegmentsFree | Sequence[SegmentsFree], n_bases: int
) -> list[SegmentsFree]:
    if callable(segments_free):
        return [segments_free] * n_bases
    cbs = list(segments_free)
    if len(cbs) != n_bases or not all(callable(c) for c in cbs):
        raise ValueError(
            f"segments_free: expected a callable or {n_bases} callables (one per base pose)"
        )
    return cbs


def _check_positions(positions: np.ndarray) -> np.ndarray:
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
        raise ValueError(f"positions must be a finite (N, 3) array, got {pos.shape}")
    return pos


# ---------------------------------------------------------------------------------------------
# Public algorithms
# ---------------------------------------------------------------------------------------------


def generate_map(
    positions: np.ndarray,
    ik: IKSet | tuple,
    edges: np.ndarray,
    segments_free: SegmentsFree,
    params: HAPParams,
    root: int,
    root_solution: int,
    *,
    node_penalty: np.ndarray | None = None,
    solution_bias: np.ndarray | None = None,
    edge_lengths: np.ndarray | None = None,
) -> MapResult:
    """Alg. 2 (with Alg. 3/4) from ``root`` with its solution ``root_solution`` (index into
    ``ik.solutions``), lazily collision-checked. ``node_penalty`` (N,) is added to every edge
    entering a node (ρ·ω), ``solution_bias`` (S,) to every edge entering a node mapped to that
    solution (ρ_s·‖p − q_avg⁰‖). :func:`decompose` runs exactly this, many runs in parallel.

    Lazy checking equals eager checking. The numba Dijkstra consults a set B of pairs known to
    collide instead of calling the checker. A blocked lookup only ever *removes* a candidate
    that would otherwise have been chosen (the would-be best solution of an unmapped neighbour, or
    an improving edge to a mapped one). After each run every pair used by an improving relaxation
    is verified in one batched ``segments_free`` call; colliding ones are added to B and the run is
    repeated, until a run uses only verified-free pairs. Let C be the true colliding set (B ⊆ C
    always) and consider that final run step by step against the eager run (B = C): at every
    decision both see the same state (induction); the chosen solution/edge is not in C (it was
    used, hence verified free), and every candidate ranked before it was rejected by the bound or
    is in B ⊆ C, so eager rejects it too; a non-improving relaxation is a no-op in both, whatever
    its pair. Hence both make identical choices, costs, edges and J. Verdicts are cached across
    runs, roots and subspaces, so reruns cost only Dijkstras.
    """
    pos = _check_positions(positions)
    graph = _build_graph(pos, edges, edge_lengths, params.metric_t)
    iks, _ = _build_ik(_as_ikset(ik, "ik"), len(pos))
    n_s = len(iks.sols)
    if not (0 <= root < graph.n) or not (
        iks.sol_ptr[0, root] <= root_solution < iks.sol_ptr[0, root + 1]
    ):
        raise ValueError("root_solution must be one of the root's solutions")
    inv = iks.inv
    pen = (
        np.zeros(graph.n)
        if node_penalty is None
        else np.ascontiguousarray(node_penalty, dtype=np.float64)
    )
    bias = np.zeros(n_s) if solution_bias is None else np.asarray(solution_bias, dtype=np.float64)
    if pen.shape != (graph.n,) or bias.shape != (n_s,):
        raise ValueError("node_penalty must be (N,) and solution_bias (S,)")
    bias = np.ascontiguousarray(bias[iks.ext])
    cache = _SegmentCache(iks, _callbacks(segments_free, 1))
    runs = _Runs(
        np.array([root], dtype=np.int64),
        np.array([inv[root_solution]], dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )
    best = _solve_runs(graph, iks, cache, runs, pen, bias, params)
    assign = np.where(best.assign >= 0, iks.ext[best.assign], -1)
    return MapResult(assign, best.g, best.objective, _map_edges(graph, best.flags)[0])


@dataclass
class _Subspace:
    """A kept subspace: its run's assignment (internal solutions), edges, base, root and J."""

    assign: np.ndarray  # (N,) internal solution index, -1 = unmapped
    edges: np.ndarray  # (M, 2) parent, child
    edge_dt: np.ndarray  # (M,) d_T of each edge
    base: int
    root: int
    objective: float


@dataclass
class _Alg1State:
    """What Alg. 1 carries from one iteration to the next."""

    valid: np.ndarray  # (N,) node has an IK solution at some base pose
    open_: np.ndarray  # (N,) T_open: valid and not mapped yet
    omega: np.ndarray  # (N,) ω: how many kept subspaces map the node
    covered: np.ndarray  # (N,) mapped by some kept subspace
    bases_left: list[int]  # base poses that may still receive a subspace
    subspaces: list[_Subspace] = dataclasses.field(default_factory=list)
    q_avg0: np.ndarray | None = None  # mean configuration of subspace 0
    runs: int = 0
    dijkstra_runs: int = 0
    rounds: int = 0

    @classmethod
    def start(cls, valid: np.ndarray, n_bases: int) -> _Alg1State:
        n = len(valid)
        return cls(
            valid=valid,
            open_=valid.copy(),
            omega=np.zeros(n, dtype=np.float64),
            covered=np.zeros(n, dtype=bool),
            bases_left=list(range(n_bases)),
        )

    @property
    def coverage(self) -> float:
        """Share of valid nodes mapped by a kept subspace."""
        return float(self.covered.sum() / max(int(self.valid.sum()), 1))

    def stop_reason(self, params: HAPParams) -> str | None:
        """Why Alg. 1 stops before its next iteration, or None to go on."""
        if len(self.subspaces) >= params.max_subspaces:
            return "max_subspaces"
        if not self.open_.any():
            return "no_open_nodes"
        if self.coverage >= params.coverage_target:
            return "coverage_target"
        if not self.bases_left:
            return "no_base_left"
        return None

    def keep(self, sub: _Subspace, ik: _IK, mobile: bool) -> None:
        """Record a kept subspace: ω, T_open, coverage, q_avg⁰ (first one) and, for a mobile
        base, its base pose leaves the candidates."""
        mapped = sub.assign >= 0
        if not self.subspaces:
            self.q_avg0 = ik.sols[sub.assign[mapped]].mean(axis=0)
        self.subspaces.append(sub)
        self.omega[mapped] += 1.0
        self.open_[mapped] = False
        self.covered |= mapped
        if mobile:
            self.bases_left.remove(sub.base)


def _entry_costs(
    ik: _IK, state: _Alg1State, params: HAPParams
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """This iteration's node penalty ρ·ω (N,), solution bias ρ_s·‖θ − q_avg⁰‖₂ (S,) and which
    solutions may be a root (‖θ − q_avg⁰‖₂ < ζ) (S,): no bias and every root for subspace 0."""
    if state.subspaces:
        dist_avg = np.linalg.norm(ik.sols - state.q_avg0, axis=1)
        sol_bias = np.ascontiguousarray(params.rho_s * dist_avg)
        root_ok = dist_avg < params.zeta if params.zeta is not None else np.ones(len(ik.sols), bool)
    else:
        sol_bias = np.zeros(len(ik.sols))
        root_ok = np.ones(len(ik.sols), dtype=bool)
    node_pen = np.ascontiguousarray(params.rho * state.omega)
    return node_pen, sol_bias, root_ok


def _sample_runs(
    ik: _IK, state: _Alg1State, root_ok: np.ndarray, rng: np.random.Generator, params: HAPParams
) -> _Runs | None:
    """Alg. 1 line 5: per remaining base pose (ascending), ``num_roots`` roots drawn without
    replacement from the open nodes with a root-admissible solution; one run per admissible
    solution of each root, in the caller's solution order. None if no base pose has a root."""
    n = len(state.open_)
    r_root, r_sol, r_base = [], [], []
    for b in state.bases_left:
        lo, hi = ik.sol_ptr[b, 0], ik.sol_ptr[b, -1]
        ok_count = np.bincount(ik.sol_node[lo:hi][root_ok[lo:hi]], minlength=n)
        cand = np.flatnonzero(state.open_ & (ok_count > 0))
        if cand.size == 0:
            continue
        roots = rng.choice(cand, size=min(params.num_roots, cand.size), replace=False)
        for t0 in roots:
            s = np.arange(ik.sol_ptr[b, t0], ik.sol_ptr[b, t0 + 1])
            s = s[root_ok[s]]
            s = s[np.argsort(ik.ext[s])]
            r_root.append(np.full(len(s), t0))
            r_sol.append(s)
            r_base.append(np.full(len(s), b))
    if not r_root:
        return None
    return _Runs(
        np.concatenate(r_root).astype(np.int64),
        np.concatenate(r_sol).astype(np.int64),
        np.concatenate(r_base).astype(np.int64),
    )


def _node_poses(poses: np.ndarray | None, pos: np.ndarray) -> np.ndarray:
    """The (N, 4, 4) poses stored in the result: the given ones, or identity rotations at pos."""
    n = len(pos)
    if poses is None:
        out = np.tile(np.eye(4), (n, 1, 1))
        out[:, :3, 3] = pos
        return out
    out = np.asarray(poses, dtype=np.float64)
    if out.shape != (n, 4, 4):
        raise ValueError(f"poses must be ({n}, 4, 4), got {out.shape}")
    return out


def _input_key(params: HAPParams, pos: np.ndarray, graph: _Graph, ik: _IK) -> str:
    """:func:`cache_key` over the parameters and the inputs, in the caller's solution order."""
    inv = ik.inv
    parts: list[Any] = [pos, graph.edges, graph.dt, ik.sols[inv], ik.sol_ptr]
    if ik.has_twins:
        parts.append(ik.group[inv])
    return cache_key(params, *parts)


def _assemble(
    state: _Alg1State,
    ik: _IK,
    params: HAPParams,
    poses: np.ndarray,
    home_ik_solutions: np.ndarray | None,
    key: str,
    stats: dict[str, Any],
) -> Decomposition:
    """The kept subspaces as a :class:`Decomposition`: configurations and solution indices per
    node, the edge list with pure d_C costs, and home (the home IK solution nearest q_avg⁰)."""
    n, dof, k = len(state.valid), ik.sols.shape[1], len(state.subspaces)
    configs = np.full((k, n, dof), np.nan)
    sol_index = np.full((k, n), -1, dtype=np.int64)
    edge_rows, costs, tdist = [], [], []
    for j, sub in enumerate(state.subspaces):
        a = sub.assign
        m = a >= 0
        configs[j, m] = ik.sols[a[m]]
        sol_index[j, m] = ik.ext[a[m]] - ik.sol_ptr[sub.base, 0]
        e = sub.edges
        edge_rows.append(np.column_stack([np.full(len(e), j), e]))
        diff = np.abs(ik.sols[a[e[:, 0]]] - ik.sols[a[e[:, 1]]])
        costs.append(
            diff.max(axis=1) if params.metric_c == "linf" else np.sqrt((diff * diff).sum(axis=1))
        )
        tdist.append(sub.edge_dt)
    q_avg0 = state.q_avg0 if state.q_avg0 is not None else np.full(dof, np.nan)
    home = (
        home_config(home_ik_solutions, q_avg0)
        if home_ik_solutions is not None and k > 0
        else np.full(dof, np.nan)
    )
    return Decomposition(
        configs=configs,
        solution_index=sol_index,
        edges=np.concatenate(edge_rows).astype(np.int64)
        if edge_rows
        else np.empty((0, 3), np.int64),
        edge_costs=np.concatenate(costs) if costs else np.empty(0),
        edge_task_dist=np.concatenate(tdist) if tdist else np.empty(0),
        base_index=np.asarray([s.base for s in state.subspaces], dtype=np.int64),
        root=np.asarray([s.root for s in state.subspaces], dtype=np.int64),
        objective=np.asarray([s.objective for s in state.subspaces], dtype=np.float64),
        home=home,
        q_avg0=np.asarray(q_avg0, dtype=np.float64),
        poses=poses,
        valid=state.valid,
        subspace_reachable=np.ones(k, dtype=bool),
        params_json=params.to_json(),
        key=key,
        stats_json=json.dumps(stats, sort_keys=True),
    )


def decompose(
    positions: np.ndarray,
    ik_sets: IKSet | tuple | list,
    edges: np.ndarray,
    segments_free: SegmentsFree | Sequence[SegmentsFree],
    params: HAPParams,
    progress: Callable[[ProgressInfo], None] | None = None,
    *,
    edge_lengths: np.ndarray | None = None,
    poses: np.ndarray | None = None,
    home_ik_solutions: np.ndarray | None = None,
    key: str | None = None,
) -> Decomposition:
    """Alg. 1: decompose the task graph into ε-GHA subspaces.

    positions: (N, 3) node positions (d_T unless ``edge_lengths`` (E,) gives d_T per edge).
    ik_sets: an :class:`IKSet` (fixed base) or a list of them, one per base pose (mobile base:
        every iteration runs Alg. 2 for every remaining base pose, the subspace goes to the base
        pose with the lowest J, which then leaves the candidates).
    edges: (E, 2) feasible undirected task-graph edges (e.g. :func:`radius_edges`).
    segments_free: batched segment checker, or one per base pose.
    poses: (N, 4, 4) stored in the result (default: identity rotation at ``positions``).
    home_ik_solutions: IK solutions of the home pose; the result's ``home`` is the one closest to
        q_avg⁰ (NaN when not given).
    key: cache key stored in the result (default: :func:`cache_key` over params and the inputs).

    Each iteration samples ``num_roots`` roots without replacement (``rng.choice`` on the sorted
    array of open nodes having a root-admissible solution, one draw per candidate base pose in
    ascending order), runs Alg. 2 for every admissible solution of every root (in parallel), and
    keeps the first run with the lowest J. Stops at ``max_subspaces``, ``coverage_target``, an
    empty T_open, no admissible root, no base pose left, or a subspace smaller than
    ``min_subspace_size`` (discarded).

    The result's ``subspace_reachable`` is all True: the core has no motion planner to test it
    (:func:`hap_gym.hap.offline.subspace_reachability` does).
    """
    t_start = time.perf_counter()
    pos = _check_positions(positions)
    graph = _build_graph(pos, edges, edge_lengths, params.metric_t)
    ik, mobile = _build_ik(ik_sets, len(pos))
    cache = _SegmentCache(ik, _callbacks(segments_free, ik.n_bases))
    poses_arr = _node_poses(poses, pos)
    key = _input_key(params, pos, graph, ik) if key is None else key
    rng = np.random.default_rng(params.seed)
    state = _Alg1State.start(np.diff(ik.sol_ptr, axis=1).sum(axis=0) > 0, ik.n_bases)

    while (stop_reason := state.stop_reason(params)) is None:
        node_pen, sol_bias, root_ok = _entry_costs(ik, state, params)
        runs = _sample_runs(ik, state, root_ok, rng, params)
        if runs is None:
            stop_reason = "no_admissible_root"
            break
        best = _solve_runs(graph, ik, cache, runs, node_pen, sol_bias, params)
        i = len(state.subspaces)
        state.runs += len(runs.root)
        state.dijkstra_runs += best.dijkstra_runs
        state.rounds += best.rounds
        sub = _Subspace(
            best.assign,
            *_map_edges(graph, best.flags),
            base=int(runs.base[best.index]),
            root=int(runs.root[best.index]),
            objective=best.objective,
        )
        size = int((sub.assign >= 0).sum())
        kept = size >= params.min_subspace_size
        if kept:
            state.keep(sub, ik, mobile)
        if progress is not None:
            progress(
                ProgressInfo(
                    subspace=i,
                    size=size,
                    kept=kept,
                    objective=best.objective,
                    base_index=sub.base,
                    root=sub.root,
                    coverage=state.coverage,
                    runs=len(runs.root),
                    segment_checks=cache.pairs_checked,
                    elapsed=time.perf_counter() - t_start,
                )
            )
        if not kept:
            stop_reason = "min_subspace_size"
            break

    stats = {
        "stop_reason": stop_reason,
        "runs": state.runs,
        "dijkstra_runs": state.dijkstra_runs,
        "lazy_rounds": state.rounds,
        "segment_pairs_checked": cache.pairs_checked,
        "segment_calls": cache.calls,
        "blocked_pairs": cache.blocked.count,
        "seconds": time.perf_counter() - t_start,
        "mobile": mobile,
    }
    return _assemble(state, ik, params, poses_arr, home_ik_solutions, key, stats)
