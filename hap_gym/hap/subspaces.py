"""The decomposition's online services, in one place: which subspace a task or a configuration
is in, where the robot is, and the roadmap paths that seed the motion pipeline.

One `Subspaces` object per (decomposition, online settings) (`Subspaces.of`) answers:
- `match(problem)`: Alg. 5's matching of tasks to subspaces (k nearest mapped poses in task
  space, then the closest pair of a task candidate and a mapped configuration, C-space L2, below
  the match threshold; the first subspace in the order they were found wins);
- `label(Q)`: the subspace of each configuration's nearest mapped configuration over every
  subspace (C-space L2, the same threshold), what learned agents see as a feature;
- `locate(q, base)`: the robot's subspace among HAP's active subspaces at its base;
- the roadmap paths: `enter_path` (home to a node: a straight line to the subspace's entry node,
  the mapped configuration nearest home, then along the roadmap), `leave_path` (the reverse),
  `within_path` (between two nodes of one subspace), and `seed_path`, the one rule learned agents
  seed with: subspaces meet only at home, so a move between two subspaces goes through it.

HAP's active subspaces leave out the `drop_smallest_subspaces` smallest and those the offline
stage could not reach from home.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.hap.decomposition import Decomposition
from hap_gym.motion.timing import dedupe_path
from hap_gym.sequencing.problem import Problem

_CACHE: weakref.WeakKeyDictionary[Decomposition, dict[str, Subspaces]] = weakref.WeakKeyDictionary()


class Subspaces:
    """The online services of one decomposition under one set of online settings."""

    @classmethod
    def of(cls, dec: Decomposition, online: HAPOnlineSpec) -> Subspaces:
        """The shared object for this decomposition and settings (built once)."""
        per = _CACHE.setdefault(dec, {})
        key = online.model_dump_json()
        if key not in per:
            per[key] = cls(dec, online)
        return per[key]

    def __init__(self, dec: Decomposition, online: HAPOnlineSpec) -> None:
        self.dec, self.online = dec, online
        self.threshold = float(online.match_threshold)
        self.K = int(dec.n_subspaces)
        sizes = [len(dec.mapped(k)) for k in range(dec.n_subspaces)]
        keep = sorted(range(dec.n_subspaces), key=lambda k: sizes[k], reverse=True)
        keep = keep[: max(1, dec.n_subspaces - online.drop_smallest_subspaces)]
        # subspaces the offline stage could not reach from home are never entered
        self.unreachable = [k for k in keep if not dec.subspace_reachable[k]]
        keep = [k for k in keep if k not in self.unreachable] or keep[:1]
        self.active = sorted(keep)  # in the order they were found
        self.nodes = {k: dec.mapped(k) for k in range(dec.n_subspaces)}
        self._task_trees = {k: cKDTree(dec.positions[self.nodes[k]]) for k in self.active}
        self._config_trees: dict[int, cKDTree] = {}  # per active subspace, for `locate`
        homed = dec.n_subspaces > 0 and bool(np.isfinite(np.asarray(dec.home, float)).all())
        self.q_home = np.asarray(dec.home, dtype=float)
        self.entry: dict[int, int] = {
            k: dec.entry_node(k) for k in range(dec.n_subspaces) if homed and len(self.nodes[k])
        }
        self._pred: dict[tuple[int, int], np.ndarray] = {}  # (k, source) -> predecessor row
        # every subspace's mapped configurations in one tree, for `label`
        self._tree: cKDTree | None = None
        if self.K:
            self._tree = cKDTree(
                np.concatenate([dec.configs[k, self.nodes[k]] for k in range(self.K)])
            )
            self._sub = np.concatenate([np.full(len(self.nodes[k]), k) for k in range(self.K)])
            self._node = np.concatenate([self.nodes[k] for k in range(self.K)])
        # the last candidate array labelled (`label_candidates`) and its labels: the candidates
        # stay fixed for an episode, so they are looked up once per episode, not once per step
        self._memo: tuple[np.ndarray, np.ndarray | None, tuple[np.ndarray, np.ndarray]] | None = (
            None
        )

    # --- which subspace ---------------------------------------------------------------------
    def match(self, problem: Problem) -> tuple[np.ndarray, np.ndarray, list[Any]]:
        """Per task of the problem: subspace (-1 = none), matched node, and the chosen
        configuration q_t* (Alg. 5, line 2)."""
        M = problem.n_tasks
        sub = np.full(M, -1)
        node = np.full(M, -1)
        q_star: list[np.ndarray | None] = [None] * M
        pos = problem.poses[:, :3, 3]
        for k in self.active:
            todo = np.flatnonzero(sub < 0)
            if len(todo) == 0:
                break
            b = int(self.dec.base_index[k])
            nodes = self.nodes[k]
            kk = min(self.online.k_nearest, len(nodes))
            _, idx = self._task_trees[k].query(pos[todo], k=kk)
            idx = np.asarray(idx).reshape(len(todo), kk)
            for row, t in enumerate(todo):
                cands = problem.candidates[b][t]
                if len(cands) == 0:
                    continue
                nn = nodes[idx[row]]
                D = cdist(cands, self.dec.configs[k, nn])
                i, j = np.unravel_index(int(np.argmin(D)), D.shape)
                if D[i, j] < self.threshold:
                    sub[t], node[t], q_star[t] = k, nn[j], cands[i]
        return sub, node, q_star

    def label(self, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(subspace or K = none, node or -1, distance) of each row of Q (..., dof): its nearest
        mapped configuration over every subspace, if within the match threshold."""
        Q = np.asarray(Q, dtype=np.float64)
        shape = Q.shape[:-1]
        if self._tree is None:
            return np.full(shape, self.K), np.full(shape, -1), np.full(shape, np.inf)
        dist, idx = self._tree.query(Q.reshape(-1, Q.shape[-1]))
        sub = np.where(dist < self.threshold, self._sub[idx], self.K)
        node = np.where(dist < self.threshold, self._node[idx], -1)
        return sub.reshape(shape), node.reshape(shape), dist.reshape(shape)

    def label_candidates(
        self, candidates: np.ndarray, count: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        """`label` of an observation's candidates (T, C, dof): subspace (int64) and distance
        (capped at 100), (T, C) each. With the env's `count` of
        distinct candidates per task (the slots repeat them cyclically) only those are looked
        up, and only when the candidates differ from the last ones (once per episode). The
        arrays returned are the caller's."""
        candidates = np.asarray(candidates)
        memo = self._memo
        if memo is None or not (
            np.array_equal(memo[0], candidates)
            and (count is None) == (memo[1] is None)
            and (count is None or np.array_equal(memo[1], count))
        ):
            labels = self._candidate_labels(candidates, count)
            self._memo = (candidates.copy(), None if count is None else np.array(count), labels)
        sub, dist = self._memo[2]
        return sub.copy(), dist.copy()

    def _candidate_labels(
        self, candidates: np.ndarray, count: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray]:
        if count is None:
            sub, _, dist = self.label(candidates)
        else:
            T, C, _ = candidates.shape
            n = np.clip(np.rint(np.asarray(count)).astype(np.int64), 1, C)
            rows = np.concatenate([np.arange(k) + t * C for t, k in enumerate(n)])
            s1, _, d1 = self.label(candidates.reshape(T * C, -1)[rows])
            src = (np.arange(C)[None, :] % n[:, None]) + np.r_[0, np.cumsum(n)[:-1]][:, None]
            sub, dist = s1[src], d1[src]
        return sub.astype(np.int64), np.minimum(dist, 100.0)

    def locate(self, q: np.ndarray, base: int) -> tuple[int, int]:
        """(subspace, node) of the robot's nearest mapped configuration (C-space L2, the
        match's metric) among the active subspaces of its base pose, within the match
        threshold; (-1, -1) outside every subspace."""
        q = np.asarray(q, dtype=float)
        best, where = np.inf, (-1, -1)
        for k in self.active:
            if int(self.dec.base_index[k]) != int(base):
                continue
            if k not in self._config_trees:
                self._config_trees[k] = cKDTree(self.dec.configs[k, self.nodes[k]])
            d, i = self._config_trees[k].query(q)
            if d < best:
                best, where = float(d), (k, int(self.nodes[k][i]))
        return where if best < self.threshold else (-1, -1)

    # --- roadmap paths ----------------------------------------------------------------------
    def tree(self, k: int, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Dijkstra over subspace k's roadmap from each source: (dist (m, N), pred (m, N));
        the predecessor rows are kept for `route`."""
        src = np.asarray(sources, dtype=np.int64)
        dist, pred = self.dec.multi_source_paths(k, src)
        for s, row in zip(src.tolist(), pred, strict=True):
            self._pred[(k, s)] = row
        return dist, pred

    def route(self, k: int, u: int, v: int) -> list[int] | None:
        """The roadmap's shortest node path u → v in subspace k (None: not connected, or a node
        not mapped in k)."""
        mapped = self.dec.solution_index[k]
        n = self.dec.n_nodes
        if not (0 <= u < n and 0 <= v < n) or mapped[u] < 0 or mapped[v] < 0:
            return None
        if (k, u) not in self._pred:
            self.tree(k, np.array([u]))
        path = self.dec.reconstruct_path(self._pred[(k, u)], u, v)
        return path or None

    def _along(self, q_from, k: int, nodes: list[int], q_to) -> np.ndarray:
        return dedupe_path(np.vstack([q_from, self.dec.configs[k, nodes], q_to]))

    def enter_path(self, k: int, node: int, q_to: np.ndarray) -> np.ndarray | None:
        """Home → q_to at `node` of subspace k: a straight line to the entry node, then along
        the roadmap (None: no route, or k has no entry)."""
        nodes = self.route(k, self.entry[k], node) if k in self.entry else None
        return None if nodes is None else self._along(self.q_home, k, nodes, q_to)

    def leave_path(self, k: int, node: int, q_from: np.ndarray) -> np.ndarray | None:
        """q_from at `node` of subspace k → home: `enter_path` reversed."""
        into = self.enter_path(k, node, q_from)
        return None if into is None else into[::-1].copy()

    def within_path(
        self, k: int, q_from: np.ndarray, u: int, v: int, q_to: np.ndarray
    ) -> np.ndarray | None:
        """q_from at node u → q_to at node v, along subspace k's roadmap (None: no route)."""
        nodes = self.route(k, u, v)
        return None if nodes is None else self._along(q_from, k, nodes, q_to)

    def seed_path(
        self,
        q_from: np.ndarray,
        at_home: bool,
        q_to: np.ndarray,
        to_home: bool,
        within_subspace: bool = True,
    ) -> np.ndarray | None:
        """The roadmap seed of a move q_from → q_to between labelled configurations (`label`):
        from home, enter the goal's subspace; to home, leave the start's; inside one subspace
        along its roadmap (a straight line if not `within_subspace`); from one subspace to
        another through home. None (a straight line) from or to an unmapped configuration or
        where the roadmap has no route."""
        if to_home:
            k, n = self._nearest(q_from)
            out = self.leave_path(k, n, q_from) if k < self.K else None
            return _interior(out)
        k, n_to = self._nearest(q_to)
        if k >= self.K or self.enter_path(k, n_to, q_to) is None:
            return None
        if at_home:
            return _interior(self.enter_path(k, n_to, q_to))
        k_from, n_from = self._nearest(q_from)
        if k_from == k:
            if not within_subspace:
                return None
            return _interior(self.within_path(k, q_from, n_from, n_to, q_to))
        out = self.leave_path(k_from, n_from, q_from) if k_from < self.K else None
        if out is None:
            return None
        return _interior(dedupe_path(np.vstack([out, self.enter_path(k, n_to, q_to)])))

    def _nearest(self, q: np.ndarray) -> tuple[int, int]:
        sub, node, _ = self.label(np.asarray(q, dtype=float)[None])
        return int(sub[0]), int(node[0])


def _interior(path: np.ndarray | None) -> np.ndarray | None:
    """A path with at least one interior waypoint, else None (a straight line)."""
    return path if path is not None and len(path) > 2 else None
