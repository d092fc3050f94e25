"""Motion seeds for a learned agent, along the env's HAP roadmap.

A configuration is "mapped" when its nearest roadmap node (C-space L2, over every subspace) lies
within HAP's match threshold. Subspaces meet only at home: from home a path enters the goal's
subspace at its entry node (`Decomposition.entry_node`, as HAP does), going home it leaves the
same way reversed, and a move from one subspace to another goes through home (the two routes
joined), as HAP's tour does in two steps. A move from or to an unmapped configuration is a
straight line (None).

Seed kinds (`PolicyAgent`'s `seeds`):
- `roadmap`: every move between mapped configurations follows the roadmap;
- `hybrid`: moves within one subspace are straight lines (short, mostly free; the roadmap path
  is a detour the fast mode executes as it is), every other move follows the roadmap;
- `straight`: every move is a straight line (no seeder).
"""

from __future__ import annotations

import numpy as np

from hap_gym.learning.features import SubspaceLabeler
from hap_gym.motion.timing import dedupe_path

SEED_KINDS = ("roadmap", "hybrid", "straight")


class RoadmapSeeder:
    """Seed paths along the env's HAP roadmap (public `decomposition`); `within_subspace`
    False makes moves inside one subspace straight lines (the `hybrid` kind)."""

    def __init__(self, decomposition, threshold: float = 0.7, within_subspace: bool = True) -> None:
        self.dec = decomposition
        self.labeler = SubspaceLabeler(decomposition, threshold)
        self.within_subspace = bool(within_subspace)
        homed = np.isfinite(np.asarray(decomposition.home, dtype=float)).all()
        self.entry: dict[int, int] = {
            k: decomposition.entry_node(k)
            for k in range(decomposition.n_subspaces)
            if homed and len(decomposition.mapped(k))
        }
        self.q_home = np.asarray(decomposition.home, dtype=float)

    def _node(self, q: np.ndarray) -> tuple[int, int]:
        sub, node, _ = self.labeler.nearest(np.asarray(q, dtype=float)[None])
        return int(sub[0]), int(node[0])

    def path(self, q_from: np.ndarray, at_home: bool, q_to: np.ndarray, to_home: bool):
        """The full seed path q_from → q_to along the roadmap (None: straight line)."""
        if to_home:
            k, n_from = self._node(q_from)
            out = self._leave(k, n_from)
            return None if out is None else self._join(q_from, [out], q_to)
        k, n_to = self._node(q_to)
        into = self._enter(k, n_to)
        if into is None:
            return None
        if at_home:
            return self._join(q_from, [into], q_to)
        k_from, n_from = self._node(q_from)
        if k_from == k:
            if not self.within_subspace:
                return None
            nodes = self._route(k, n_from, n_to)
            return None if nodes is None else self._join(q_from, [self.dec.configs[k, nodes]], q_to)
        out = self._leave(k_from, n_from)
        if out is None:
            return None
        return self._join(q_from, [out, self.q_home[None], into], q_to)

    def _enter(self, k: int, node: int) -> np.ndarray | None:
        """Configurations from subspace k's entry node to `node` (None: no route)."""
        if k >= self.labeler.K or k not in self.entry:
            return None
        nodes = self._route(k, self.entry[k], node)
        return None if nodes is None else self.dec.configs[k, nodes]

    def _leave(self, k: int, node: int) -> np.ndarray | None:
        """Configurations from `node` back to subspace k's entry node (None: no route)."""
        into = self._enter(k, node)
        return None if into is None else into[::-1]

    def _route(self, k: int, u: int, v: int) -> list[int] | None:
        """The roadmap's shortest node path u → v in subspace k (None: not connected)."""
        try:
            return self.dec.path(k, u, v)
        except ValueError:
            return None

    @staticmethod
    def _join(q_from, parts: list[np.ndarray], q_to) -> np.ndarray | None:
        path = dedupe_path(np.vstack([q_from, *parts, q_to]))
        return path if len(path) > 2 else None
