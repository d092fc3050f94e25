"""Alg. 1: the ε-GHA decomposition loop (:func:`decompose`), one Alg. 2 run on its own
(:func:`generate_map`), and the assembly of the kept subspaces into a `Decomposition`."""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from hap_gym.config.hap import HAPSpec
from hap_gym.hap.decompose.graph import build_graph, check_positions, map_edges
from hap_gym.hap.decompose.ik import IKSet, as_ikset, build_ik
from hap_gym.hap.decompose.kernels import Graph, IKTables, Runs
from hap_gym.hap.decompose.lazy import SegmentCache, SegmentsFree, per_base_checkers, solve_runs
from hap_gym.hap.decompose.params import cache_key, params_json
from hap_gym.hap.decomposition import Decomposition

__all__ = ["MapResult", "ProgressInfo", "decompose", "generate_map", "home_config"]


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


def home_config(home_ik_solutions: np.ndarray, q_avg0: np.ndarray) -> np.ndarray:
    """The home IK solution closest (L2) to the mean configuration of the first subspace."""
    sols = np.atleast_2d(np.asarray(home_ik_solutions, dtype=np.float64))
    if sols.shape[0] == 0:
        raise ValueError("home pose has no IK solution")
    return sols[int(np.argmin(np.linalg.norm(sols - np.asarray(q_avg0), axis=1)))].copy()


def generate_map(
    positions: np.ndarray,
    ik: IKSet | tuple,
    edges: np.ndarray,
    segments_free: SegmentsFree,
    params: HAPSpec,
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
    pos = check_positions(positions)
    graph = build_graph(pos, edges, edge_lengths, params.metric_t)
    iks, _ = build_ik(as_ikset(ik, "ik"), len(pos))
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
    cache = SegmentCache(iks, per_base_checkers(segments_free, 1))
    runs = Runs(
        np.array([root], dtype=np.int64),
        np.array([inv[root_solution]], dtype=np.int64),
        np.zeros(1, dtype=np.int64),
    )
    best = solve_runs(graph, iks, cache, runs, pen, bias, params)
    assign = np.where(best.assign >= 0, iks.ext[best.assign], -1)
    return MapResult(assign, best.g, best.objective, map_edges(graph, best.flags)[0])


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

    def stop_reason(self, params: HAPSpec) -> str | None:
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

    def keep(self, sub: _Subspace, ik: IKTables, mobile: bool) -> None:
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
    ik: IKTables, state: _Alg1State, params: HAPSpec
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
    ik: IKTables,
    state: _Alg1State,
    root_ok: np.ndarray,
    rng: np.random.Generator,
    params: HAPSpec,
) -> Runs | None:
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
    return Runs(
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


def _input_key(params: HAPSpec, pos: np.ndarray, graph: Graph, ik: IKTables) -> str:
    """:func:`cache_key` over the parameters and the inputs, in the caller's solution order."""
    inv = ik.inv
    parts: list[Any] = [pos, graph.edges, graph.dt, ik.sols[inv], ik.sol_ptr]
    if ik.has_twins:
        parts.append(ik.group[inv])
    return cache_key(params, *parts)


def _assemble(
    state: _Alg1State,
    ik: IKTables,
    params: HAPSpec,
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
        params_json=params_json(params),
        key=key,
        stats_json=json.dumps(stats, sort_keys=True),
    )


def decompose(
    positions: np.ndarray,
    ik_sets: IKSet | tuple | list,
    edges: np.ndarray,
    segments_free: SegmentsFree | Sequence[SegmentsFree],
    params: HAPSpec,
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
    pos = check_positions(positions)
    graph = build_graph(pos, edges, edge_lengths, params.metric_t)
    ik, mobile = build_ik(ik_sets, len(pos))
    cache = SegmentCache(ik, per_base_checkers(segments_free, ik.n_bases))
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
        best = solve_runs(graph, ik, cache, runs, node_pen, sol_bias, params)
        i = len(state.subspaces)
        state.runs += len(runs.root)
        state.dijkstra_runs += best.dijkstra_runs
        state.rounds += best.rounds
        sub = _Subspace(
            best.assign,
            *map_edges(graph, best.flags),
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
