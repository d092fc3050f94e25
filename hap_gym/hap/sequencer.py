"""HAP's online stage (Alg. 5): match tasks to subspaces, one TSP per subspace through home,
roadmap paths as the seeds of the motion pipeline."""

from __future__ import annotations

import time

import numpy as np

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.hap.decomposition import Decomposition
from hap_gym.hap.subspaces import Subspaces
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


class HAPSequencer:
    """Alg. 5: match tasks to subspaces, one TSP per subspace through home, roadmap seeds
    (`roadmap_seeds`; HAP-no-prior: none). Matching, locating and the roadmap paths are the
    decomposition's online services (`hap.subspaces.Subspaces`) under `online`."""

    def __init__(
        self,
        dec: Decomposition,
        online: HAPOnlineSpec,
        roadmap_seeds: bool = True,
        name: str = "hap",
    ) -> None:
        self.dec, self.online, self.name = dec, online, name
        self.roadmap_seeds = bool(roadmap_seeds)
        self.subspaces = Subspaces.of(dec, online)

    def plan(self, problem: Problem) -> Plan:
        """The plan from the problem's start. From home: every subspace's tour through home.
        Away from home (a replan mid-episode, as `expert_action` does): the tasks left in the
        robot's own subspace first, from where it is, then home, then the other subspaces; if
        none is left there (or the robot is outside every subspace), home first: subspaces
        meet only at home."""
        t0 = time.perf_counter()
        dec = self.dec
        sub, node, q_star = self.subspaces.match(problem)
        unreachable = [t for t in range(problem.n_tasks) if not problem.reachable(t)]
        outside = [t for t in range(problem.n_tasks) if sub[t] < 0 and problem.reachable(t)]
        steps: list[Step] = []
        qh = problem.q_home
        groups = sorted({int(k) for k in sub[sub >= 0]}, key=lambda k: (dec.base_index[k], k))
        here = None
        if np.abs(np.asarray(problem.q_start, float) - qh).max() > 1e-9:  # not at home
            here = self.subspaces.locate(problem.q_start, problem.base_start)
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
        dec, qh, ss = self.dec, problem.q_home, self.subspaces
        b = int(dec.base_index[k])
        tasks = np.flatnonzero(sub == k)
        q = np.array([q_star[t] for t in tasks])
        entry = ss.entry[k]
        d_entry = float(dec.config_distance(qh, dec.configs[k, entry]))
        src = np.unique([*node[tasks], entry, *([] if start is None else [start[1]])])
        dist, _ = ss.tree(k, src)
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
            time_limit_s=self.online.tsp_time_limit_s,
            exact_max_n=EXACT_TSP_MAX_N,
        )
        seeds = self.roadmap_seeds
        steps = []
        q_prev, n_prev = (qh, entry) if start is None else start
        for r in route[1:] if start is None else route[1:-1]:
            a = r - 1
            t = int(tasks[a])
            n_t = int(node[t])
            seed = ss.within_path(k, q_prev, n_prev, n_t, q[a]) if seeds else None
            steps.append(Step(t, q[a].copy(), b, seed, k))
            q_prev, n_prev = q[a], n_t
        back = ss.leave_path(k, n_prev, q_prev) if seeds else None
        steps.append(Step(HOME, qh.copy(), b, back, k))
        return steps

    def _leave(self, problem: Problem, k: int, n: int) -> Step:
        """Home from the robot's configuration: back along subspace k's roadmap to its entry
        (a straight line from outside every subspace)."""
        qh, b = problem.q_home, int(problem.base_start)
        if k < 0 or not self.roadmap_seeds:
            return Step(HOME, qh.copy(), b)
        return Step(HOME, qh.copy(), b, self.subspaces.leave_path(k, n, problem.q_start), k)
