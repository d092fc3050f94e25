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
        self._ctrees: dict[int, cKDTree] = {}  # C-space trees of the mapped nodes, for `locate`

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

    def locate(self, problem: Problem) -> tuple[int, int] | None:
        """Where the robot starts: None at home, else (subspace, node) of its nearest mapped
        configuration (C-space L2, the match's metric) among the subspaces of its base within
        the match threshold, or (-1, -1) outside every subspace."""
        q = np.asarray(problem.q_start, dtype=float)
        if np.abs(q - problem.q_home).max() <= 1e-9:
            return None
        best, where = np.inf, (-1, -1)
        for k in self.subspaces:
            if int(self.dec.base_index[k]) != int(problem.base_start):
                continue
            if k not in self._ctrees:
                self._ctrees[k] = cKDTree(self.dec.configs[k, self._nodes[k]])
            d, i = self._ctrees[k].query(q)
            if d < best:
                best, where = float(d), (k, int(self._nodes[k][i]))
        return where if best < self.s.match_threshold else (-1, -1)

    def plan(self, problem: Problem) -> Plan:
        """The plan from the problem's start. From home: every subspace's tour through home.
        Away from home (a replan mid-episode, as `expert_action` does): the tasks left in the
        robot's own subspace first, from where it is, then home, then the other subspaces; if
        none is left there (or the robot is outside every subspace), home first: subspaces
        meet only at home."""
        t0 = time.perf_counter()
        dec = self.dec
        sub, node, q_star = self.match(problem)
        unreachable = [t for t in range(problem.n_tasks) if not problem.reachable(t)]
        outside = [t for t in range(problem.n_tasks) if sub[t] < 0 and problem.reachable(t)]
        steps: list[Step] = []
        qh = problem.q_home
        groups = sorted({int(k) for k in sub[sub >= 0]}, key=lambda k: (dec.base_index[k], k))
        here = self.locate(problem)
        if here is not None:
            k0, n0 = here
            if k0 in groups:
                groups.remove(k0)
                steps += self._tour(problem, k0, sub, node, q_star, (problem.q_start, n0))
            else:
                steps.append(self._leave(problem, k0, n0))
        for k in groups:
            steps += self._tour(problem, k, sub, node, q_star)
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
            subspaces_used=len({int(k) for k in sub[sub >= 0]}),
            info={"outside": outside, "matched": {int(t): int(sub[t]) for t in range(len(sub))}},
        )

    def _tour(self, problem, k, sub, node, q_star, start=None) -> list[Step]:
        """Subspace k's tasks as one TSP: from home back home, or (`start` = (q, node)) a path
        from the robot's configuration to home. Home reaches the subspace by a straight line to
        its mapped configuration nearest home (the entry), then along the roadmap."""
        dec, qh = self.dec, problem.q_home
        b = int(dec.base_index[k])
        tasks = np.flatnonzero(sub == k)
        q = np.array([q_star[t] for t in tasks])
        entry = dec.entry_node(k, qh)
        d_entry = float(dec.config_distance(qh, dec.configs[k, entry]))
        src = np.unique([*node[tasks], entry, *([] if start is None else [start[1]])])
        dist, pred = dec.multi_source_paths(k, src)
        row_of = {int(n): i for i, n in enumerate(src)}
        m = len(tasks)
        attach = dec.config_distance(q, dec.configs[k, node[tasks]])  # q_t* to its mapped node
        to_home = d_entry + dist[row_of[entry], node[tasks]] + attach
        # node 0 is home, or (start given) the robot with home as node m + 1
        C = np.zeros((m + 1, m + 1) if start is None else (m + 2, m + 2))
        for a in range(m):
            ra = row_of[int(node[tasks[a]])]
            C[a + 1, 1 : m + 1] = attach[a] + dist[ra, node[tasks]] + attach
        if start is None:
            C[0, 1:] = C[1:, 0] = to_home
        else:
            q0, n0 = start
            a0 = float(dec.config_distance(q0, dec.configs[k, n0]))
            C[0, 1 : m + 1] = C[1 : m + 1, 0] = a0 + dist[row_of[n0], node[tasks]] + attach
            C[m + 1, 1 : m + 1] = C[1 : m + 1, m + 1] = to_home
            C[0, m + 1] = C[m + 1, 0] = a0 + dist[row_of[n0], entry] + d_entry
        np.fill_diagonal(C, 0.0)
        route, _ = solve_tsp(
            C,
            start=0,
            end=None if start is None else m + 1,
            time_limit_s=self.s.tsp_time_limit_s,
            exact_max_n=EXACT_TSP_MAX_N,
        )

        def roadmap_seed(q_from, n_from, n_to, q_to):
            if not self.s.roadmap_seeds:
                return None
            path = dec.reconstruct_path(pred[row_of[n_from]], n_from, n_to)
            return dedupe_path(np.vstack([q_from, dec.configs[k, path], q_to]))

        steps = []
        q_prev, n_prev = (qh, entry) if start is None else start
        for r in route[1:] if start is None else route[1:-1]:
            a = r - 1
            t = int(tasks[a])
            n_t = int(node[t])
            steps.append(Step(t, q[a].copy(), b, roadmap_seed(q_prev, n_prev, n_t, q[a]), k))
            q_prev, n_prev = q[a], n_t
        back = roadmap_seed(qh, entry, n_prev, q_prev)
        steps.append(Step(HOME, qh.copy(), b, None if back is None else back[::-1].copy(), k))
        return steps

    def _leave(self, problem: Problem, k: int, n: int) -> Step:
        """Home from the robot's configuration: back along subspace k's roadmap to its entry
        (a straight line from outside every subspace)."""
        qh, b = problem.q_home, int(problem.base_start)
        if k < 0 or not self.s.roadmap_seeds:
            return Step(HOME, qh.copy(), b)
        entry = self.dec.entry_node(k, qh)
        try:
            path = self.dec.path(k, entry, n)
        except ValueError:  # not connected to the entry
            return Step(HOME, qh.copy(), b, None, k)
        seed = dedupe_path(np.vstack([qh, self.dec.configs[k, path], problem.q_start]))
        return Step(HOME, qh.copy(), b, seed[::-1].copy(), k)
