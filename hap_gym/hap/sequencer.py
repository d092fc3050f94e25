"""HAP's online stage (Alg. 5): match tasks to subspaces, one TSP per subspace through home,
roadmap paths as the seeds of the motion pipeline."""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from hap_gym.hap.roadmap import Decomposition
from hap_gym.motion.timing import dedupe_path
from hap_gym.sequencing.problem import (
    HOME,
    Plan,
    Problem,
    Step,
    closest_candidate,
    finish_plan,
    home_step,
)
from hap_gym.sequencing.tsp import solve_tsp

#: a subspace's TSP with up to this many nodes (home included) is solved exactly (Held-Karp,
#: ~10 ms at 12), a larger one by OR-Tools within ``tsp_time_limit_s``
EXACT_TSP_MAX_N = 12


@dataclass
class HAPOnlineSettings:
    """Alg. 5's settings (agent files give them validated: `config.agents.HAPOnlineSpec`)."""

    k_nearest: int = 10
    match_threshold: float = 0.7
    tsp_time_limit_s: float = 0.03
    drop_smallest_subspaces: int = 0
    roadmap_seeds: bool = True


class HAPSequencer:
    """Alg. 5: match tasks to subspaces, one TSP per subspace through home, roadmap seeds."""

    def __init__(self, dec: Decomposition, settings: HAPOnlineSettings, name: str = "hap") -> None:
        self.dec, self.s, self.name = dec, settings, name
        sizes = [len(dec.mapped(k)) for k in range(dec.n_subspaces)]
        keep = sorted(range(dec.n_subspaces), key=lambda k: sizes[k], reverse=True)
        keep = keep[: max(1, dec.n_subspaces - settings.drop_smallest_subspaces)]
        # subspaces the offline stage could not reach from home are never entered
        self.unreachable = [k for k in keep if not dec.subspace_reachable[k]]
        keep = [k for k in keep if k not in self.unreachable] or keep[:1]
        self.subspaces = sorted(keep)  # in the order they were found
        self._nodes = {k: dec.mapped(k) for k in self.subspaces}
        self._trees = {k: cKDTree(dec.positions[self._nodes[k]]) for k in self.subspaces}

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
            entry = dec.entry_node(k, qh)
            d_entry = float(dec.config_distance(qh, dec.configs[k, entry]))
            src = np.unique(np.r_[node[tasks], entry])
            dist, pred = dec.multi_source_paths(k, src)
            row_of = {int(n): i for i, n in enumerate(src)}
            m = len(tasks)
            attach = dec.config_distance(q, dec.configs[k, node[tasks]])  # q_t* to its mapped node
            C = np.zeros((m + 1, m + 1))
            C[0, 1:] = C[1:, 0] = d_entry + dist[row_of[entry], node[tasks]] + attach
            for a in range(m):
                ra = row_of[int(node[tasks[a]])]
                C[a + 1, 1:] = attach[a] + dist[ra, node[tasks]] + attach
            np.fill_diagonal(C, 0.0)
            route, _ = solve_tsp(
                C, start=0, time_limit_s=self.s.tsp_time_limit_s, exact_max_n=EXACT_TSP_MAX_N
            )

            def roadmap_seed(q_from, n_from, n_to, q_to, pred=pred, row_of=row_of, k=k):
                if not self.s.roadmap_seeds:
                    return None
                path = dec.reconstruct_path(pred[row_of[n_from]], n_from, n_to)
                return dedupe_path(np.vstack([q_from, dec.configs[k, path], q_to]))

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
            b, q = closest_candidate(problem, t, qh)
            steps += [Step(t, q, b), Step(HOME, qh.copy(), b)]
        if not steps or steps[-1].task != HOME:
            steps.append(home_step(problem, problem.base_start))
        return finish_plan(
            self.name,
            problem,
            steps,
            unreachable,
            t0,
            subspaces_used=len(groups),
            info={"outside": outside, "matched": {int(t): int(sub[t]) for t in range(len(sub))}},
        )
