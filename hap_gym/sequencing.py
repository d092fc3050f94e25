"""Online task sequencing: one interface for HAP (Alg. 5), RoboTSP, Cluster-RTSP and greedy.

A sequencer gets a `Problem` (task poses, each task's candidate configurations per base pose, home,
the robot's current configuration and base) and returns a `Plan`: ordered steps, each a task (or
home) with its goal configuration, the base pose it is executed at, and a seed path for the motion
pipeline (None = straight line). Tasks without any candidate are listed as unreachable, never
dropped silently. The plan's `sequencing_time_s` includes the online IK time of the problem's
candidates (as in the paper), so all methods are timed the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from hap_gym.baselines import (
    cluster_rtsp_sequence,
    default_cluster_weights,
    greedy_sequence,
    robotsp_sequence,
)
from hap_gym.roadmap import Decomposition
from hap_gym.tsp import solve_tsp

HOME = -1
EXACT_TSP_MAX = 12  # groups up to this size (home included) are solved exactly (Held-Karp)


@dataclass
class Problem:
    """One task set. `candidates[b][t]` (n, dof): valid configurations of task t at base b."""

    poses: np.ndarray
    candidates: list[list[np.ndarray]]
    q_home: np.ndarray
    q_start: np.ndarray
    base_start: int = 0
    home_base: int = 0
    ik_time_s: float = 0.0
    vmax: np.ndarray | None = None
    home_position: np.ndarray | None = None

    @property
    def n_tasks(self) -> int:
        return len(self.poses)

    def reachable(self, t: int) -> bool:
        return any(len(c[t]) > 0 for c in self.candidates)


@dataclass
class Step:
    task: int  # task index, or HOME
    goal: np.ndarray
    base_index: int
    seed: np.ndarray | None = None  # (W, dof) path from the previous goal to this goal
    subspace: int = -1


@dataclass
class Plan:
    method: str
    steps: list[Step]
    unreachable: list[int]
    sequencing_time_s: float
    planning_time_s: float
    ik_time_s: float
    subspaces_used: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    def tour_cost(self, q_start: np.ndarray) -> float:
        """Σ C-space (L2) length of every step's seed path (straight where there is none)."""
        total, q = 0.0, np.asarray(q_start, dtype=float)
        for s in self.steps:
            path = s.seed if s.seed is not None else np.vstack([q, s.goal])
            total += float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            q = s.goal
        return total

    def task_order(self) -> list[int]:
        return [s.task for s in self.steps if s.task != HOME]


class Sequencer(Protocol):
    name: str

    def plan(self, problem: Problem) -> Plan: ...


def _finish(method: str, problem: Problem, steps, unreachable, t0: float, **kw) -> Plan:
    planning = time.perf_counter() - t0
    return Plan(
        method=method,
        steps=steps,
        unreachable=sorted(unreachable),
        sequencing_time_s=planning + problem.ik_time_s,
        planning_time_s=planning,
        ik_time_s=problem.ik_time_s,
        **kw,
    )


def _home_step(problem: Problem, base: int) -> Step:
    return Step(HOME, problem.q_home.copy(), base)


# ---------------------------------------------------------------------------------------------
# HAP (Alg. 5)
# ---------------------------------------------------------------------------------------------


@dataclass
class HAPOnlineSettings:
    k_nearest: int = 10
    match_threshold: float = 0.7
    tsp_time_limit_s: float = 0.03
    drop_smallest_subspaces: int = 0
    roadmap_seeds: bool = True

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HAPOnlineSettings:
        names = set(cls.__dataclass_fields__)
        for k in d:
            if k not in names:
                raise ValueError(f"unknown HAP online setting {k!r}; valid: {sorted(names)}")
        return cls(**d)


class HAPSequencer:
    """Alg. 5: match tasks to subspaces, one TSP per subspace through home, roadmap seeds."""

    def __init__(self, dec: Decomposition, settings: HAPOnlineSettings, name: str = "hap") -> None:
        self.dec, self.s, self.name = dec, settings, name
        sizes = [len(dec.mapped(k)) for k in range(dec.n_subspaces)]
        keep = sorted(range(dec.n_subspaces), key=lambda k: sizes[k], reverse=True)
        keep = keep[: max(1, dec.n_subspaces - settings.drop_smallest_subspaces)]
        # subspaces the offline stage could not reach from home are never entered
        reach = dec.stats.get("subspace_reachable")
        self.unreachable = [] if reach is None else [k for k in keep if not reach[k]]
        keep = [k for k in keep if k not in self.unreachable] or keep[:1]
        self.subspaces = sorted(keep)  # in the order they were found
        self._nodes = {k: dec.mapped(k) for k in self.subspaces}
        self._trees = {k: cKDTree(dec.positions[self._nodes[k]]) for k in self.subspaces}
        linf = dec.params.get("metric_c", "linf") == "linf"
        self._dc = (
            (lambda a, b: np.abs(a - b).max(axis=-1))
            if linf
            else (lambda a, b: np.linalg.norm(a - b, axis=-1))
        )

    def match(self, problem: Problem) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Per task: subspace (-1 = none), matched node, and chosen configuration (q_t*)."""
        M = problem.n_tasks
        sub = np.full(M, -1)
        node = np.full(M, -1)
        q_star: list[np.ndarray | None] = [None] * M
        pos = problem.poses[:, :3, 3]
        for k in self.subspaces:
            todo = np.flatnonzero(sub < 0)
            if len(todo) == 0:
                break
            b = int(self.dec.base_index[k])
            nodes = self._nodes[k]
            kk = min(self.s.k_nearest, len(nodes))
            _, idx = self._trees[k].query(pos[todo], k=kk)
            idx = np.asarray(idx).reshape(len(todo), kk)
            for row, t in enumerate(todo):
                cands = problem.candidates[b][t]
                if len(cands) == 0:
                    continue
                nn = nodes[idx[row]]
                D = cdist(cands, self.dec.configs[k, nn])
                i, j = np.unravel_index(int(np.argmin(D)), D.shape)
                if D[i, j] < self.s.match_threshold:
                    sub[t], node[t], q_star[t] = k, nn[j], cands[i]
        return sub, node, q_star

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        dec = self.dec
        sub, node, q_star = self.match(problem)
        unreachable = [t for t in range(problem.n_tasks) if not problem.reachable(t)]
        outside = [t for t in range(problem.n_tasks) if sub[t] < 0 and problem.reachable(t)]
        steps: list[Step] = []
        qh = problem.q_home
        groups = sorted({int(k) for k in sub[sub >= 0]}, key=lambda k: (dec.base_index[k], k))
        for k in groups:
            b = int(dec.base_index[k])
            tasks = np.flatnonzero(sub == k)
            q = np.array([q_star[t] for t in tasks])
            # home reaches the subspace by a straight line to its mapped configuration nearest
            # home (the entry), then along the roadmap
            nodes_k = self._nodes[k]
            d_home = self._dc(qh, dec.configs[k, nodes_k])
            entry = int(nodes_k[int(np.argmin(d_home))])
            src = np.unique(np.r_[node[tasks], entry])
            dist, pred = dec.multi_source_paths(k, src)
            row_of = {int(n): i for i, n in enumerate(src)}
            m = len(tasks)
            attach = self._dc(q, dec.configs[k, node[tasks]])  # q_t* to its mapped node
            C = np.zeros((m + 1, m + 1))
            C[0, 1:] = C[1:, 0] = float(d_home.min()) + dist[row_of[entry], node[tasks]] + attach
            for a in range(m):
                ra = row_of[int(node[tasks[a]])]
                C[a + 1, 1:] = attach[a] + dist[ra, node[tasks]] + attach
            np.fill_diagonal(C, 0.0)
            method = "exact" if m + 1 <= EXACT_TSP_MAX else "ortools"
            route, _ = solve_tsp(C, start=0, time_limit_s=self.s.tsp_time_limit_s, method=method)

            def roadmap_seed(q_from, n_from, n_to, q_to, pred=pred, row_of=row_of, k=k):
                if not self.s.roadmap_seeds:
                    return None
                path = dec.reconstruct_path(pred[row_of[n_from]], n_from, n_to)
                return _dedupe_path(np.vstack([q_from, dec.configs[k, path], q_to]))

            q_prev, n_prev = qh, entry
            for r in route[1:]:
                a = r - 1
                t = int(tasks[a])
                n_t = int(node[t])
                steps.append(Step(t, q[a].copy(), b, roadmap_seed(q_prev, n_prev, n_t, q[a]), k))
                q_prev, n_prev = q[a], n_t
            back = roadmap_seed(qh, entry, n_prev, q_prev)
            steps.append(Step(HOME, qh.copy(), b, None if back is None else back[::-1].copy(), k))
        for t in outside:
            b, q = _closest_candidate(problem, t, qh)
            steps += [Step(t, q, b), Step(HOME, qh.copy(), b)]
        if not steps or steps[-1].task != HOME:
            steps.append(_home_step(problem, problem.base_start))
        return _finish(
            self.name,
            problem,
            steps,
            unreachable,
            t0,
            subspaces_used=len(groups),
            info={"outside": outside, "matched": {int(t): int(sub[t]) for t in range(len(sub))}},
        )


def _dedupe_path(P: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    keep = np.r_[True, np.abs(np.diff(P, axis=0)).max(axis=1) > tol]
    return P[keep]


def _closest_candidate(problem: Problem, t: int, q_ref: np.ndarray) -> tuple[int, np.ndarray]:
    """Base and candidate of task t closest (L2) to q_ref, preferring the home base."""
    order = [problem.home_base] + [
        b for b in range(len(problem.candidates)) if b != problem.home_base
    ]
    for b in order:
        c = problem.candidates[b][t]
        if len(c):
            return b, c[int(np.argmin(np.linalg.norm(c - q_ref, axis=1)))].copy()
    raise ValueError(f"task {t} has no candidate")


# ---------------------------------------------------------------------------------------------
# Baselines and greedy (at the home base only: they have no notion of a mobile base)
# ---------------------------------------------------------------------------------------------


def _ordered_steps(problem: Problem, order, configs) -> list[Step]:
    b = problem.home_base
    steps = [
        Step(int(t), np.asarray(q, float).copy(), b) for t, q in zip(order, configs, strict=True)
    ]
    steps.append(_home_step(problem, b))
    return steps


def _home_base_plan(method: str, problem: Problem, res, t0: float, info=None) -> Plan:
    """The plan of a baseline result (`order`, `configs`, `unreachable`): tasks in order at the
    home base, straight seeds, then home."""
    steps = _ordered_steps(problem, res.order, res.configs)
    return _finish(method, problem, steps, res.unreachable, t0, info=info or {})


def _home_base_unreachable(problem: Problem) -> list[int]:
    return [t for t in range(problem.n_tasks) if len(problem.candidates[problem.home_base][t]) == 0]


class RoboTSPSequencer:
    name = "robotsp"

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        res = robotsp_sequence(
            problem.poses[:, :3, 3], ik, problem.q_home, problem.vmax, problem.home_position
        )
        info = {"task_space_cost": res.task_space_cost, "cspace_cost": res.cspace_cost}
        return _home_base_plan(self.name, problem, res, t0, info)


class ClusterRTSPSequencer:
    name = "cluster-rtsp"

    def __init__(self, seed: int = 0, kmax_cluster: int | None = None) -> None:
        self.seed, self.kmax_cluster = seed, kmax_cluster

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        dof = len(problem.q_home)
        # the paper sets the cluster maximum to the number of tasks
        kmax = self.kmax_cluster or max(3, problem.n_tasks)
        res = cluster_rtsp_sequence(
            ik, problem.q_home, default_cluster_weights(dof), kmax_cluster=kmax, seed=self.seed
        )
        info = {"n_clusters": res.n_clusters, "cspace_cost": res.cspace_cost}
        return _home_base_plan(self.name, problem, res, t0, info)


class GreedySequencer:
    name = "greedy"

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        res = greedy_sequence(ik, problem.q_start, problem.q_home)
        return _home_base_plan(self.name, problem, res, t0)


class RandomSequencer:
    """Uniformly random order and candidate: a floor for the comparison."""

    name = "random"

    def __init__(self, seed: int = 0) -> None:
        self.rng = np.random.default_rng(seed)

    def plan(self, problem: Problem) -> Plan:
        t0 = time.perf_counter()
        ik = problem.candidates[problem.home_base]
        reach = [t for t in range(problem.n_tasks) if len(ik[t])]
        order = [reach[i] for i in self.rng.permutation(len(reach))]
        configs = [ik[t][int(self.rng.integers(len(ik[t])))] for t in order]
        steps = _ordered_steps(problem, order, configs)
        return _finish(self.name, problem, steps, _home_base_unreachable(problem), t0)
