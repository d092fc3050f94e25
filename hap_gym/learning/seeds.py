"""Motion seeds for a learned agent: the roadmap path when it moves between mapped
configurations of one HAP subspace, else a straight line (None).

A configuration is "mapped" when its nearest roadmap node (C-space L2, over every subspace) lies
within HAP's match threshold. From home, the path enters the goal's subspace at its mapped node
nearest home (as HAP does); going home, it leaves the same way, reversed.
"""

from __future__ import annotations

import numpy as np

from hap_gym.learning.features import SubspaceLabeler
from hap_gym.motion.timing import dedupe_path


class RoadmapSeeder:
    """Seed paths along the env's HAP roadmap (public `decomposition`)."""

    def __init__(self, decomposition, threshold: float = 0.7) -> None:
        self.dec = decomposition
        self.labeler = SubspaceLabeler(decomposition, threshold)
        linf = decomposition.params.get("metric_c", "linf") == "linf"
        q_home = np.asarray(decomposition.home, dtype=float)
        self.entry: dict[int, int] = {}
        for k in range(decomposition.n_subspaces):
            nodes = decomposition.mapped(k)
            if len(nodes) == 0 or not np.isfinite(q_home).all():
                continue
            D = decomposition.configs[k, nodes] - q_home
            d = np.abs(D).max(axis=1) if linf else np.linalg.norm(D, axis=1)
            self.entry[k] = int(nodes[int(np.argmin(d))])

    def _node(self, q: np.ndarray) -> tuple[int, int]:
        sub, node, _ = self.labeler.nearest(np.asarray(q, dtype=float)[None])
        return int(sub[0]), int(node[0])

    def path(self, q_from: np.ndarray, at_home: bool, q_to: np.ndarray, to_home: bool):
        """The full seed path q_from → q_to along the roadmap (None: straight line)."""
        if to_home:
            k, n_from = self._node(q_from)
            if k >= self.labeler.K or k not in self.entry:
                return None
            nodes = self._route(k, self.entry[k], n_from)
            return None if nodes is None else self._join(q_from, nodes[::-1], q_to)
        k, n_to = self._node(q_to)
        if k >= self.labeler.K:
            return None
        if at_home:
            if k not in self.entry:
                return None
            n_from = self.entry[k]
        else:
            k_from, n_from = self._node(q_from)
            if k_from != k:
                return None
        nodes = self._route(k, n_from, n_to)
        return None if nodes is None else self._join(q_from, nodes, q_to)

    def _route(self, k: int, u: int, v: int) -> list[int] | None:
        _, pred = self.dec.multi_source_paths(k, np.array([u]))
        nodes = self.dec.reconstruct_path(pred[0], u, v)
        return nodes or None

    def _join(self, q_from, nodes, q_to) -> np.ndarray | None:
        k = self._node(q_to if len(nodes) else q_from)[0]
        path = dedupe_path(np.vstack([q_from, self.dec.configs[k, nodes], q_to]))
        return path if len(path) > 2 else None


def seed_waypoints(path: np.ndarray | None, W: int, dof: int, fill: np.ndarray) -> dict:
    """The env's `seed`/`seed_length` action fields for a full seed path (interior waypoints,
    subsampled to at most W)."""
    out = np.broadcast_to(np.asarray(fill, dtype=float), (W, dof)).copy()
    if path is None or len(path) <= 2:
        return {"seed": out, "seed_length": 0}
    inner = path[1:-1]
    if len(inner) > W:
        inner = inner[np.round(np.linspace(0, len(inner) - 1, W)).astype(int)]
    out[: len(inner)] = inner
    return {"seed": out, "seed_length": len(inner)}
