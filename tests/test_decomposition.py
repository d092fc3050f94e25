"""Tests of the HAP decomposition core on a planar 2-link arm (paper Fig. 1) and its npz cache."""

from __future__ import annotations

import dataclasses
import heapq
import json
import math
import time

import numpy as np
import pytest
from hap_params import toy_params
from scipy.sparse.csgraph import connected_components, dijkstra

from hap_gym.hap.decompose import (
    IKSet,
    ProgressInfo,
    cache_key,
    decompose,
    generate_map,
    home_config,
    interpolated_segment_checker,
    params_json,
    radius_edges,
    task_distances,
)
from hap_gym.hap.decomposition import CacheCorrupt, CacheMismatch, Decomposition

L1, L2 = 1.0, 0.8
TWO_PI = 2.0 * math.pi


# ---------------------------------------------------------------------------------------------
# Toy: planar 2-link arm, position-only tasks on a grid in an annulus sector
# ---------------------------------------------------------------------------------------------


def grid_positions(h: float = 0.1, phi_max: float = 2.0, center=(0.0, 0.0)) -> np.ndarray:
    xs = np.arange(-1.7, 1.7001, h)
    x, y = np.meshgrid(xs, xs, indexing="ij")
    p = np.stack([x.ravel() + center[0], y.ravel() + center[1], np.zeros(x.size)], axis=1)
    r = np.hypot(p[:, 0] - center[0], p[:, 1] - center[1])
    phi = np.arctan2(p[:, 1] - center[1], p[:, 0] - center[0])
    return p[(r >= 0.4) & (r <= 1.6) & (np.abs(phi) <= phi_max)]


def two_link_ik(
    positions: np.ndarray,
    base=(0.0, 0.0),
    t1_limit: float = 1.5,
    twins: bool = False,
    config_ok=None,
) -> IKSet:
    """Both elbow branches (t2 > 0 first), t1 within ±t1_limit; with ``twins`` also t2 ∓ 2π."""
    sols, offs, groups = [], [0], []
    for x, y, _ in positions:
        x, y = x - base[0], y - base[1]
        c2 = (x * x + y * y - L1 * L1 - L2 * L2) / (2 * L1 * L2)
        if abs(c2) > 1.0:
            offs.append(len(sols))
            continue
        gid = 0
        for sign in (1.0, -1.0):
            t2 = sign * math.acos(c2)
            t1 = math.atan2(y, x) - math.atan2(L2 * math.sin(t2), L1 + L2 * math.cos(t2))
            if abs(t1) > t1_limit:
                continue
            cands = [(t1, t2)] + ([(t1, t2 - math.copysign(TWO_PI, t2))] if twins else [])
            for q in cands:
                if config_ok is None or config_ok(np.array([q]))[0]:
                    sols.append(q)
                    groups.append(gid)
            gid += 1
        offs.append(len(sols))
    return IKSet(
        np.array(sols, dtype=float).reshape(-1, 2),
        np.array(offs, dtype=np.int64),
        np.array(groups, dtype=np.int64) if twins else None,
    )


def fk(q: np.ndarray, base=(0.0, 0.0)) -> np.ndarray:
    t1, t2 = q[..., 0], q[..., 1]
    x = base[0] + L1 * np.cos(t1) + L2 * np.cos(t1 + t2)
    y = base[1] + L1 * np.sin(t1) + L2 * np.sin(t1 + t2)
    return np.stack([x, y], axis=-1)


WALL = (0.3, 1.0, 2.2)  # C-space wall: t1 = 0.3 for t2 in [1.0, 2.2] (and its 2π copies in t2)


def wall_free(qa: np.ndarray, qb: np.ndarray, periodic: bool = False) -> np.ndarray:
    """Exact test: the segment qa→qb does not cross the wall (a zero-thickness obstacle)."""
    t1w, lo, hi = WALL
    free = np.ones(len(qa), dtype=bool)
    da = qa[:, 0] - t1w
    db = qb[:, 0] - t1w
    cross = (da * db) < 0
    s = np.where(cross, da / np.where(cross, da - db, 1.0), 0.0)
    t2 = qa[:, 1] + s * (qb[:, 1] - qa[:, 1])
    shifts = (-TWO_PI, 0.0, TWO_PI) if periodic else (0.0,)
    for k in shifts:
        free &= ~(cross & (t2 >= lo + k) & (t2 <= hi + k))
    return free


def always_free(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    return np.ones(len(qa), dtype=bool)


class Spy:
    """Segment checker that records every verdict it gave."""

    def __init__(self, inner):
        self.inner = inner
        self.free: set[tuple] = set()
        self.pairs = 0

    def __call__(self, qa, qb):
        res = self.inner(qa, qb)
        self.pairs += len(qa)
        for a, b, r in zip(qa, qb, res, strict=True):
            if r:
                self.free.add((tuple(a), tuple(b)))
                self.free.add((tuple(b), tuple(a)))
        return res


TOY_ARGS = {
    "epsilon": 0.5,
    "edge_radius": 0.15,
    "num_roots": 5,
    "c_max": 50.0,
    "zeta": None,
    "seed": 3,
}
TOY = toy_params(**TOY_ARGS)


@pytest.fixture(scope="module")
def toy():
    p = grid_positions()
    ik = two_link_ik(p)
    return p, ik, radius_edges(p, TOY.edge_radius)


# ---------------------------------------------------------------------------------------------
# Pure-Python eager reference (Alg. 1–4 read literally, segments checked when considered)
# ---------------------------------------------------------------------------------------------


def eager_map(positions, ik, edges, free, params, root, root_sol, pen, bias):
    sols, offs = ik.solutions, ik.offsets
    n = len(positions)
    dt_all = task_distances(positions, edges, params.metric_t)
    adj = [[] for _ in range(n)]
    for (a, b), dt in zip(edges.tolist(), dt_all.tolist(), strict=True):
        adj[a].append((b, dt))
        adj[b].append((a, dt))

    def dc(a, b):
        d = [abs(float(sols[a, j]) - float(sols[b, j])) for j in range(sols.shape[1])]
        if params.metric_c == "linf":
            return max(d)
        return math.sqrt(sum(x * x for x in d))

    eps = params.epsilon
    g = [float(params.c_max)] * n
    assign = [-1] * n
    done = [False] * n
    g[root], assign[root] = 0.0, root_sol
    heap = [(0.0, root)]
    rec = []
    while heap:
        _, t = heapq.heappop(heap)
        if done[t]:
            continue
        done[t] = True
        st = assign[t]
        for u, dt in adj[t]:
            if assign[u] < 0:
                cands = []
                for p in range(offs[u], offs[u + 1]):
                    d = dc(st, p)
                    if abs(d - dt) < eps and free(st, p):
                        cands.append((d + float(bias[p]), p))
                if not cands:
                    continue
                cost, p = min(cands)
                cand = g[t] + cost + float(pen[u])
                if cand < g[u]:
                    assign[u], g[u] = p, cand
                    heapq.heappush(heap, (cand, u))
                    rec.append((t, u))
            else:
                su = assign[u]
                d = dc(st, su)
                if abs(d - dt) < eps and free(st, su):
                    cand = g[t] + (d + float(bias[su])) + float(pen[u])
                    if cand < g[u]:
                        g[u] = cand
                        heapq.heappush(heap, (cand, u))
                        rec.append((t, u))
    objective = 0.0
    for i in range(n):
        if i != root:
            objective += g[i]
    return np.array(assign), np.array(g), objective, rec


def eager_decompose(positions, ik, edges, segments_free, params):
    sols, offs = ik.solutions, ik.offsets
    cache: dict[tuple[int, int], bool] = {}

    def free(a, b):
        k = (min(a, b), max(a, b))
        if k not in cache:
            cache[k] = bool(segments_free(sols[[k[0]]], sols[[k[1]]])[0])
        return cache[k]

    n = len(positions)
    rng = np.random.default_rng(params.seed)
    sol_node = np.repeat(np.arange(n), np.diff(offs))
    valid = np.diff(offs) > 0
    open_ = valid.copy()
    omega = np.zeros(n)
    covered = np.zeros(n, bool)
    q_avg0 = None
    subs = []
    while len(subs) < params.max_subspaces and open_.any():
        if covered.sum() / valid.sum() >= params.coverage_target:
            break
        if subs:
            dist = np.linalg.norm(sols - q_avg0, axis=1)
            bias = np.ascontiguousarray(params.rho_s * dist)
            root_ok = dist < params.zeta if params.zeta is not None else np.ones(len(sols), bool)
        else:
            bias, root_ok = np.zeros(len(sols)), np.ones(len(sols), bool)
        pen = np.ascontiguousarray(params.rho * omega)
        cand = np.flatnonzero(open_ & (np.bincount(sol_node[root_ok], minlength=n) > 0))
        if not cand.size:
            break
        roots = rng.choice(cand, size=min(params.num_roots, cand.size), replace=False)
        best = None
        for t0 in roots:
            for s in range(offs[t0], offs[t0 + 1]):
                if root_ok[s]:
                    res = eager_map(positions, ik, edges, free, params, t0, s, pen, bias)
                    if best is None or res[2] < best[2]:
                        best = res
        mapped = best[0] >= 0
        if mapped.sum() < params.min_subspace_size:
            break
        subs.append(best)
        omega[mapped] += 1
        open_[mapped] = False
        covered |= mapped
        if q_avg0 is None:
            q_avg0 = sols[best[0][mapped]].mean(axis=0)
    return subs


# ---------------------------------------------------------------------------------------------
# Parameters and graph helpers
# ---------------------------------------------------------------------------------------------


def test_params_json_is_canonical_and_the_key_follows_every_value():
    """A decomposition's stored JSON and its cache key depend on the values only: sorted keys,
    numbers of the model's types (an int given for a float field is the same parameter)."""
    p = toy_params(rho=1, c_max=5)
    assert params_json(p) == params_json(toy_params(rho=1.0, c_max=5.0))
    d = json.loads(params_json(p))
    assert list(d) == sorted(d) and d == p.model_dump() and isinstance(d["rho"], float)
    assert type(p)(**d) == p  # the stored JSON gives the parameters back
    base = cache_key(p, np.arange(3))
    assert cache_key(toy_params(rho=1.0, c_max=5.0), np.arange(3)) == base
    for name, value in (("epsilon", 0.9), ("seed", 1), ("zeta", None), ("metric_c", "l2")):
        assert cache_key(toy_params(**{"rho": 1, "c_max": 5, name: value}), np.arange(3)) != base
    assert cache_key(p, np.arange(3.0)) != base  # the arrays' dtype is hashed too


def test_radius_edges_matches_brute_force():
    p = np.random.default_rng(0).uniform(size=(200, 3))
    e = radius_edges(p, 0.2)
    d = np.linalg.norm(p[:, None] - p[None], axis=-1)
    i, j = np.nonzero(np.triu(d < 0.2, k=1))
    assert e.dtype == np.int64 and e.shape[1] == 2
    assert np.array_equal(e, np.stack([i, j], axis=1))


def test_input_validation(toy):
    p, ik, e = toy
    with pytest.raises(ValueError, match="offsets"):
        decompose(p, IKSet(ik.solutions, ik.offsets[:-1]), e, always_free, TOY)
    with pytest.raises(ValueError, match="edges"):
        decompose(p, ik, np.array([[0, len(p)]]), always_free, TOY)
    bad_twins = IKSet(ik.solutions, ik.offsets, np.zeros(len(ik.solutions), dtype=np.int64))
    with pytest.raises(ValueError, match="2π"):
        decompose(p, bad_twins, e, always_free, TOY)


# ---------------------------------------------------------------------------------------------
# Decomposition properties on the toy
# ---------------------------------------------------------------------------------------------


def test_two_link_splits_into_one_subspace_per_elbow_branch(toy):
    """Fig. 1: with t1 limited to ±1.5 neither elbow branch reaches every pose, no ε-bounded edge
    joins the branches (they differ by ≥ 1.9 rad in t2), so HAP finds exactly two subspaces."""
    p, ik, e = toy
    d = decompose(p, ik, e, always_free, TOY)
    assert d.n_subspaces == 2
    assert d.stats["stop_reason"] == "no_open_nodes"
    sol_node = np.repeat(np.arange(len(p)), np.diff(ik.offsets))
    signs = set()
    for k in range(2):
        m = d.mapped(k)
        sign = np.sign(d.configs[k, m, 1])
        assert len(np.unique(sign)) == 1
        signs.add(sign[0])
        branch_nodes = np.unique(sol_node[np.sign(ik.solutions[:, 1]) == sign[0]])
        assert np.array_equal(m, branch_nodes)  # the whole branch, nothing else
        assert np.allclose(fk(d.configs[k, m]), p[m, :2])
    assert signs == {1.0, -1.0}
    covered = (d.solution_index >= 0).any(axis=0)
    assert np.array_equal(covered, d.valid) and d.valid.all()


def subspace_checks(d: Decomposition, eps: float):
    assert d.gha_violations() == 0
    for k in range(d.n_subspaces):
        m = d.mapped(k)
        e = d.subspace_edges(k)
        qa, qb = d.configs[k, e[:, 0]], d.configs[k, e[:, 1]]
        dc = np.abs(qa - qb).max(axis=1)
        dt = np.linalg.norm(d.positions[e[:, 0]] - d.positions[e[:, 1]], axis=1)
        assert np.all(np.abs(dc - dt) < eps)
        assert np.allclose(d.edge_costs[d.edges[:, 0] == k], dc)
        sub = d.graph(k)[np.ix_(m, m)]
        assert connected_components(sub, directed=False)[0] == 1
        # every mapped node but the root was reached through exactly one or more recorded edges
        assert set(np.unique(e[:, 1])) == set(m) - {int(d.root[k])}


def test_edges_bounded_connected_and_verified_free(toy):
    p, _, e = toy
    ik = two_link_ik(p, config_ok=None)
    spy = Spy(wall_free)
    d = decompose(p, ik, e, spy, TOY)
    assert d.stats["blocked_pairs"] > 0  # the wall really cut edges
    subspace_checks(d, TOY.epsilon)
    for k, u, v in d.edges:
        pair = (tuple(d.configs[k, u]), tuple(d.configs[k, v]))
        assert pair in spy.free
    assert wall_free(
        d.configs[d.edges[:, 0], d.edges[:, 1]], d.configs[d.edges[:, 0], d.edges[:, 2]]
    ).all()


def test_other_side_of_gha_is_enforced():
    """With edges longer than ε, d_C < ε + d_T alone would admit edges with d_T − d_C ≥ ε."""
    p = grid_positions(h=0.1)
    ik = two_link_ik(p)
    params = toy_params(epsilon=0.12, edge_radius=0.31, num_roots=3, c_max=50.0, zeta=None)
    e = radius_edges(p, params.edge_radius)
    dt = task_distances(p, e)
    sols, offs = ik.solutions, ik.offsets
    lower_only = 0
    for (a, b), t in zip(e, dt, strict=True):
        for i in range(offs[a], offs[a + 1]):
            for j in range(offs[b], offs[b + 1]):
                c = np.abs(sols[i] - sols[j]).max()
                lower_only += c < params.epsilon + t and t - c >= params.epsilon
    assert lower_only > 0
    d = decompose(p, ik, e, always_free, params)
    assert d.gha_violations() == 0
    assert np.all(np.abs(d.edge_costs - d.edge_task_dist) < params.epsilon)


def test_same_seed_same_result(toy):
    p, ik, e = toy
    a = decompose(p, ik, e, wall_free, TOY)
    b = decompose(p, ik, e, wall_free, TOY)
    assert a.equals(b)
    c = decompose(p, ik, e, wall_free, toy_params(**{**TOY_ARGS, "seed": 4}))
    assert not np.array_equal(a.root, c.root) or a.equals(c)


def test_theorem1_bound_along_roadmap_paths(toy):
    """Along a roadmap path of n edges: |Σd_C − Σd_T| < nε (edge bounds summed) and, as Theorem 1
    states it, |d_C(θ(a), θ(b)) − d_T(a, b)| ≤ nε for the path's end points."""
    p, ik, e = toy
    d = decompose(p, ik, e, wall_free, TOY)
    rng = np.random.default_rng(1)
    eps = TOY.epsilon
    checked = 0
    for k in range(d.n_subspaces):
        m = d.mapped(k)
        src = rng.choice(m, size=10, replace=False)
        dist, pred = d.multi_source_paths(k, src)
        for row, a in enumerate(src):
            for b in rng.choice(m, size=30, replace=False):
                path = d.reconstruct_path(pred[row], a, b)
                assert path and path[0] == a and path[-1] == b
                n_edges = len(path) - 1
                q = d.configs[k, path]
                dc_sum = np.abs(np.diff(q, axis=0)).max(axis=1).sum() if n_edges else 0.0
                dt_sum = np.linalg.norm(np.diff(p[path], axis=0), axis=1).sum() if n_edges else 0.0
                assert math.isclose(dc_sum, dist[row, b], rel_tol=1e-9, abs_tol=1e-12)
                assert abs(dc_sum - dt_sum) <= n_edges * eps
                end_dc = np.abs(q[-1] - q[0]).max()
                end_dt = np.linalg.norm(p[b] - p[a])
                assert abs(end_dc - end_dt) <= n_edges * eps + 1e-12
                checked += 1
    assert checked == 600


# ---------------------------------------------------------------------------------------------
# Lazy checking equals eager checking
# ---------------------------------------------------------------------------------------------


def test_generate_map_lazy_equals_eager(toy):
    p, ik, e = toy
    sols = ik.solutions
    pen = np.random.default_rng(2).uniform(0, 0.3, len(p))
    bias = 0.05 * np.linalg.norm(sols - sols.mean(axis=0), axis=1)
    cache: dict = {}

    def free(a, b):
        key = (min(a, b), max(a, b))
        if key not in cache:
            cache[key] = bool(wall_free(sols[[key[0]]], sols[[key[1]]])[0])
        return cache[key]

    n_blocked_runs = 0
    for root in (0, 57, 200, 333, len(p) - 1):
        for s in range(ik.offsets[root], ik.offsets[root + 1]):
            for node_pen, sol_bias in ((None, None), (pen, bias)):
                lazy = generate_map(
                    p, ik, e, wall_free, TOY, root, s, node_penalty=node_pen, solution_bias=sol_bias
                )
                z_pen = np.zeros(len(p)) if node_pen is None else node_pen
                z_bias = np.zeros(len(sols)) if sol_bias is None else sol_bias
                assign, g, obj, rec = eager_map(p, ik, e, free, TOY, root, s, z_pen, z_bias)
                assert np.array_equal(lazy.assignment, assign)
                assert np.array_equal(lazy.cost, g)
                assert lazy.objective == obj
                assert sorted(map(tuple, lazy.edges.tolist())) == sorted(rec)
    n_blocked_runs = sum(not v for v in cache.values())
    assert n_blocked_runs > 0


def test_decompose_lazy_equals_eager_with_penalties(toy):
    p, ik, e = toy
    params = toy_params(
        epsilon=0.5,
        edge_radius=0.15,
        num_roots=4,
        c_max=8.0,
        rho=2.0,
        rho_s=0.02,
        zeta=3.0,
        max_subspaces=4,
        seed=11,
    )
    d = decompose(p, ik, e, wall_free, params)
    ref = eager_decompose(p, ik, e, wall_free, params)
    assert d.n_subspaces == len(ref) >= 2
    for k, (assign, _, obj, rec) in enumerate(ref):
        assert np.array_equal(d.solution_index[k], assign)
        assert d.objective[k] == obj
        assert sorted(map(tuple, d.subspace_edges(k).tolist())) == sorted(rec)
    subspace_checks(d, params.epsilon)


def test_twin_groups_dedupe_checks_without_changing_result():
    p = grid_positions()
    params = toy_params(epsilon=0.5, edge_radius=0.15, num_roots=4, c_max=50.0, zeta=None)
    e = radius_edges(p, params.edge_radius)
    ik = two_link_ik(p, twins=True)
    plain = IKSet(ik.solutions, ik.offsets)
    spy_t, spy_p = Spy(lambda a, b: wall_free(a, b, True)), Spy(lambda a, b: wall_free(a, b, True))
    with_twins = decompose(p, ik, e, spy_t, params, key="k")
    without = decompose(p, plain, e, spy_p, params, key="k")
    assert with_twins.equals(without)
    assert spy_t.pairs < spy_p.pairs
    assert with_twins.stats["blocked_pairs"] > 0


def test_segment_class_keys_identify_segments_up_to_a_common_2pi_shift():
    """Segments that are the same motion shifted by a common 2π vector (either direction) share
    a class key, and only those: the cache checks one per class."""
    from hap_gym.hap.decompose.ik import build_ik
    from hap_gym.hap.decompose.kernels import pair_key

    base = np.array([[0.1, -0.2, 0.3], [0.4, 0.5, -0.6]])  # two nodes, one solution group each
    shifts = [np.array(k) for k in np.ndindex(2, 1, 2)]  # twins in joints 0 and 2
    sols, groups = [], []
    for i, q in enumerate(base):
        for k in shifts:
            sols.append(q - TWO_PI * k)
            groups.append(i)
    ik, _ = build_ik(IKSet(np.array(sols), np.array([0, 4, 8]), np.array(groups)), 2)
    ext_of = {tuple(np.round(ik.sols[i], 9)): i for i in range(len(ik.sols))}

    def key(qa, qb):
        a, b = ext_of[tuple(np.round(qa, 9))], ext_of[tuple(np.round(qb, 9))]
        return pair_key(a, b, ik.cls)

    a, b = base
    k1 = np.array([1.0, 0.0, 0.0])
    assert key(a, b) == key(b, a) == key(a - TWO_PI * k1, b - TWO_PI * k1)
    assert key(a, b) != key(a, b - TWO_PI * k1)
    k2 = np.array([1.0, 0.0, 1.0])
    assert key(a - TWO_PI * k2, b - TWO_PI * k2) == key(a, b)
    k3 = np.array([0.0, 0.0, 1.0])
    assert key(a - TWO_PI * k1, b) == key(b - TWO_PI * k3, a - TWO_PI * k2)
    assert key(a - TWO_PI * k2, b) != key(a, b - TWO_PI * k2)
    keys = {key(sols[i], sols[j]) for i in range(4) for j in range(4, 8)}
    assert len(keys) == 9  # shift differences in {-1, 0, 1}² between the two groups


def test_early_stop_bound_is_below_every_final_cost():
    """Runs stop once J provably exceeds the best finished J; the per-node bound they use (d_C
    from the root solution to the node's nearest solution, capped at c_max) is below the node's
    final cost in every run, with twin tables (twins) and without (plain)."""
    from hap_gym.hap.decompose.ik import build_ik
    from hap_gym.hap.decompose.kernels import root_lower_bounds

    p = grid_positions()
    e = radius_edges(p, TOY.edge_radius)
    for twins in (True, False):
        ik = two_link_ik(p, twins=twins)
        iks, _ = build_ik(ik, len(p))
        assert iks.tw.on == twins
        for root in (0, 101, 250, len(p) - 1):
            for s in range(ik.offsets[root], ik.offsets[root + 1]):
                res = generate_map(p, ik, e, wall_free, TOY, root, s)
                lb = np.empty(len(p))
                root_lower_bounds(iks.inv[s], 0, iks, 0, TOY.c_max, lb)
                assert np.all(lb <= res.cost + 1e-12)
                assert lb[root] == 0.0 and np.all(lb <= TOY.c_max)


# ---------------------------------------------------------------------------------------------
# Mobile base, stopping rules, home
# ---------------------------------------------------------------------------------------------


def test_mobile_base_gives_each_subspace_to_a_distinct_base():
    bases = [(0.0, 0.0), (2.2, 0.0)]
    p = np.concatenate([grid_positions(phi_max=1.2), grid_positions(phi_max=0.4, center=bases[1])])
    p = np.unique(np.round(p, 9), axis=0)
    iks = [two_link_ik(p, base=b, t1_limit=3.0) for b in bases]
    params = toy_params(epsilon=0.5, edge_radius=0.15, num_roots=3, c_max=50.0, zeta=None, rho=1.0)
    e = radius_edges(p, params.edge_radius)
    events: list[ProgressInfo] = []
    d = decompose(p, iks, e, [always_free, always_free], params, progress=events.append)
    assert d.n_subspaces == 2 and len(events) == 2
    assert sorted(d.base_index.tolist()) == [0, 1]
    assert d.base_index[0] == 0  # base 0 reaches far more poses → lower J
    for k in range(2):
        m = d.mapped(k)
        assert np.allclose(fk(d.configs[k, m], bases[d.base_index[k]]), p[m, :2])
        b = d.base_index[k]
        local = d.solution_index[k, m]
        assert np.array_equal(iks[b].solutions[local], d.configs[k, m])
    assert d.stats["stop_reason"] in ("no_open_nodes", "no_base_left")
    subspace_checks(d, params.epsilon)


def test_stopping_rules(toy):
    p, ik, e = toy
    one = decompose(p, ik, e, always_free, toy_params(**{**TOY_ARGS, "max_subspaces": 1}))
    assert one.n_subspaces == 1 and one.stats["stop_reason"] == "max_subspaces"
    cov = decompose(p, ik, e, always_free, toy_params(**{**TOY_ARGS, "coverage_target": 0.5}))
    assert cov.n_subspaces == 1 and cov.stats["stop_reason"] == "coverage_target"
    big = decompose(p, ik, e, always_free, toy_params(**{**TOY_ARGS, "min_subspace_size": 10**6}))
    assert big.n_subspaces == 0 and big.stats["stop_reason"] == "min_subspace_size"
    zeta = decompose(p, ik, e, always_free, toy_params(**{**TOY_ARGS, "zeta": 1e-6}))
    assert zeta.n_subspaces == 1 and zeta.stats["stop_reason"] == "no_admissible_root"


def test_empty_decomposition_round_trip(toy, tmp_path):
    p, ik, e = toy
    params = toy_params(**{**TOY_ARGS, "min_subspace_size": 10**6})
    d = decompose(p, ik, e, always_free, params)
    assert d.n_subspaces == 0 and d.gha_violations() == 0
    d.save_npz(tmp_path / "empty.npz")
    assert Decomposition.load_npz(tmp_path / "empty.npz", expected_key=d.key).equals(d)


def test_home_config(toy):
    p, ik, e = toy
    home = np.array([[0.2, 1.0], [0.2, -1.0]])
    d = decompose(p, ik, e, always_free, TOY, home_ik_solutions=home)
    expect = home[np.argmin(np.linalg.norm(home - d.q_avg0, axis=1))]
    assert np.array_equal(d.home, expect)
    assert np.array_equal(home_config(home, np.array([0.0, -2.0])), home[1])
    assert np.allclose(d.q_avg0, d.configs[0, d.mapped(0)].mean(axis=0))


def test_interpolated_segment_checker():
    ok = interpolated_segment_checker(lambda q: np.linalg.norm(q - [1.0, 0.0], axis=1) > 0.2, 0.05)
    qa = np.array([[0.0, 0.0], [0.0, 0.5], [0.0, 0.0]])
    qb = np.array([[2.0, 0.0], [2.0, 0.5], [0.01, 0.0]])
    assert ok(qa, qb).tolist() == [False, True, True]


# ---------------------------------------------------------------------------------------------
# Online lookups and the npz cache
# ---------------------------------------------------------------------------------------------


def test_online_lookups(toy):
    p, ik, e = toy
    d = decompose(p, ik, e, wall_free, TOY)
    for k in range(d.n_subspaces):
        m = d.mapped(k)
        x = np.array([0.5, 0.7, 0.0])
        nn = d.knn(k, x, 10)
        brute = m[np.argsort(np.linalg.norm(p[m] - x, axis=1))[:10]]
        assert np.array_equal(nn, brute)
        assert d.knn(k, np.stack([x, x]), 3).shape == (2, 3)
        assert len(d.knn(k, x, 10**6)) == len(m)
        u, v = int(m[0]), int(m[-1])
        path = d.path(k, u, v)
        assert path[0] == u and path[-1] == v
        edge_set = {tuple(r) for r in d.subspace_edges(k).tolist()}
        steps = zip(path[:-1], path[1:], strict=True)
        assert all((a, b) in edge_set or (b, a) in edge_set for a, b in steps)
        dist = dijkstra(d.graph(k), directed=False, indices=u)
        assert math.isclose(d.path_cost(k, path), dist[v], rel_tol=1e-9)
        unmapped = np.flatnonzero(d.solution_index[k] < 0)
        with pytest.raises(ValueError):
            d.path(k, u, int(unmapped[0]))


def test_npz_round_trip_and_rejection(toy, tmp_path):
    p, ik, e = toy
    d = decompose(p, ik, e, wall_free, TOY, home_ik_solutions=np.array([[0.1, 1.0]]))
    f = tmp_path / "dec.npz"
    d.save_npz(f)
    back = Decomposition.load_npz(f, expected_key=d.key)
    assert back.equals(d) and back.stats == d.stats and back.params == d.params
    with np.load(f, allow_pickle=False) as z:
        fields = {k: z[k] for k in z.files}

    def write(name, **changes):
        out = tmp_path / name
        np.savez(out, **{**fields, **changes})
        return out

    with pytest.raises(CacheMismatch):
        Decomposition.load_npz(f, expected_key="other")
    costs = fields["edge_costs"].copy()
    costs[3] += 0.01
    with pytest.raises(CacheCorrupt, match="checksum"):
        Decomposition.load_npz(write("tampered.npz", edge_costs=costs))
    with pytest.raises(CacheMismatch, match="version"):
        Decomposition.load_npz(
            write("version.npz", format_version=np.array(1, dtype=np.int64))
        )  # v1: old
    with pytest.raises(CacheCorrupt, match="dtype"):
        Decomposition.load_npz(write("dtype.npz", root=fields["root"].astype(np.int32)))
    with pytest.raises(CacheCorrupt, match="shape"):
        Decomposition.load_npz(write("shape.npz", objective=fields["objective"][:1]))
    with pytest.raises(CacheCorrupt, match="fields"):
        Decomposition.load_npz(write("extra.npz", extra=np.zeros(1)))
    with pytest.raises(CacheCorrupt):
        Decomposition.load_npz(write("pickle.npz", key=np.array([{"a": 1}], dtype=object)))
    npy = tmp_path / "plain.npy"
    np.save(npy, np.zeros(3))
    with pytest.raises(CacheCorrupt, match="npz"):
        Decomposition.load_npz(npy)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip file")
    with pytest.raises(CacheCorrupt):
        Decomposition.load_npz(junk)
    bad = Decomposition(
        **{**{k: getattr(d, k) for k in d.__dataclass_fields__ if not k.startswith("_")}}
    )
    bad.configs = d.configs.copy()
    k, u, _ = d.edges[0]
    bad.configs[k, u] += 1.0
    assert bad.gha_violations() > 0


# ---------------------------------------------------------------------------------------------
# Benchmark (slow): synthetic 6-dof instance
# ---------------------------------------------------------------------------------------------


def synthetic_6dof(n: int = 3000, seed: int = 0):
    """Smooth 8-branch 'IK' with 2π twins on joints 0 and 5 (≈ 30 solutions per node, 6 % of
    them dropped as if invalid), positions uniform in a 1 × 1 × 0.5 m box."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform([0, 0, 0], [1.0, 1.0, 0.5], size=(n, 3))
    w = rng.normal(0, 1.5, size=(8, 6, 3))
    c = rng.uniform(-2.5, 2.5, size=(8, 6))
    base = c[None] + np.einsum("bjk,nk->nbj", w, pos) + 0.3 * np.sin(3 * pos[:, None, :1] + c[None])
    base = (base + np.pi) % TWO_PI - np.pi  # (n, 8, 6)
    q = np.repeat(base[:, :, None, :], 4, axis=2)  # (n, 8, 4 twin variants, 6)
    q[:, :, 1::2, 0] -= np.sign(base[:, :, None, 0]) * TWO_PI
    q[:, :, 2:, 5] -= np.sign(base[:, :, None, 5]) * TWO_PI
    keep = rng.random((n, 8, 4)) >= 0.06
    groups = np.broadcast_to(np.arange(8)[None, :, None], keep.shape)
    offs = np.concatenate([[0], np.cumsum(keep.reshape(n, -1).sum(axis=1))])
    return pos, IKSet(q[keep], offs, groups[keep].astype(np.int64))


BENCH = toy_params(
    epsilon=0.35,
    edge_radius=0.108,
    num_roots=10,
    max_subspaces=5,
    c_max=5.0,
    rho=2.0,
    rho_s=0.02,
    zeta=6.0,
)


def bench_segments_free(qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
    """Cheap 2π-periodic stand-in for a collision checker (rejects ≈ 3 % of short segments)."""
    return np.abs(np.sin(0.5 * (qa + qb)).sum(axis=1)) < 3.4


@pytest.mark.slow
def test_benchmark_6dof(toy):
    """~3000 nodes, ~30 solutions each, ~40k edges, 10 roots, 5 subspaces (run with -m slow -s)."""
    p, ik, e = toy
    t = time.perf_counter()
    decompose(p, ik, e, wall_free, TOY)  # numba compile or cache load
    t_warm = time.perf_counter() - t
    pos, ik6 = synthetic_6dof()
    e6 = radius_edges(pos, BENCH.edge_radius)
    times = []
    for _ in range(2):
        t = time.perf_counter()
        d = decompose(pos, ik6, e6, bench_segments_free, BENCH)
        times.append(time.perf_counter() - t)
    print(
        f"\nwarm-up {t_warm:.2f}s; N={len(pos)} S={len(ik6.solutions)} E={len(e6)} "
        f"K={d.n_subspaces} sizes={[len(d.mapped(k)) for k in range(d.n_subspaces)]} "
        f"decompose {times[0]:.2f}s / {times[1]:.2f}s stats={d.stats}"
    )
    assert d.n_subspaces == 5 and d.gha_violations() == 0
    assert min(times) < 60.0


def test_entry_node_follows_the_configured_metric(toy):
    """The node where HAP enters a subspace from home is the mapped node nearest home under the
    decomposition's d_C (offline reachability and the online sequencer both use it)."""
    p, ik, e = toy
    d = decompose(p, ik, e, wall_free, TOY, home_ik_solutions=np.array([[0.1, 1.0]]))
    assert d.entry_node(0) == d.entry_node(0, d.home)
    rng = np.random.default_rng(0)
    differ = 0
    for q in rng.uniform(-3, 3, size=(20, 2)):
        picks = {}
        for metric in ("linf", "l2"):
            m = dataclasses.replace(d, params_json=json.dumps({**d.params, "metric_c": metric}))
            for k in range(d.n_subspaces):
                nodes = d.mapped(k)
                diff = np.abs(d.configs[k, nodes] - q)
                dist = diff.max(axis=1) if metric == "linf" else np.linalg.norm(diff, axis=1)
                assert m.entry_node(k, q) == nodes[np.argmin(dist)]
                picks[metric, k] = m.entry_node(k, q)
        differ += any(picks["linf", k] != picks["l2", k] for k in range(d.n_subspaces))
    assert differ > 0  # the two metrics disagree somewhere, so the check above discriminates
