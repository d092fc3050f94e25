"""Small hand-made `Decomposition`s for tests of the online services (no offline stage)."""

from __future__ import annotations

import json

import numpy as np

from hap_gym.hap.decomposition import Decomposition


def tiny_decomposition(
    configs: np.ndarray,
    mapped: np.ndarray,
    chains: list[list[int]] | None = None,
    home: np.ndarray | None = None,
    positions: np.ndarray | None = None,
) -> Decomposition:
    """K subspaces over N nodes: `configs` (K, N, d) (NaN where `mapped` (K, N) is False), each
    subspace's roadmap a chain of its nodes in the given order (default: its mapped nodes in
    order), home at `home` (default: the origin) and node positions `positions` (N, 3)."""
    configs = np.array(configs, dtype=float)
    K, N, d = configs.shape
    mapped = np.asarray(mapped, dtype=bool)
    configs[~mapped] = np.nan
    chains = chains or [list(np.flatnonzero(mapped[k])) for k in range(K)]
    edges, costs = [], []
    for k, chain in enumerate(chains):
        for u, v in zip(chain[:-1], chain[1:], strict=True):
            edges.append([k, u, v])
            costs.append(float(np.abs(configs[k, u] - configs[k, v]).max()))
    poses = np.tile(np.eye(4), (N, 1, 1))
    poses[:, :3, 3] = positions if positions is not None else np.arange(N)[:, None] * 0.1
    params = {"epsilon": 1.0, "metric_c": "linf", "metric_t": "l2"}
    return Decomposition(
        configs=configs,
        solution_index=np.where(mapped, 0, -1).astype(np.int64),
        edges=np.array(edges, dtype=np.int64).reshape(-1, 3),
        edge_costs=np.array(costs),
        edge_task_dist=np.array(costs),
        base_index=np.zeros(K, dtype=np.int64),
        root=np.array([c[0] for c in chains], dtype=np.int64),
        objective=np.zeros(K),
        home=np.zeros(d) if home is None else np.asarray(home, dtype=float),
        q_avg0=np.zeros(d),
        poses=poses,
        valid=np.ones(N, dtype=bool),
        subspace_reachable=np.ones(K, dtype=bool),
        params_json=json.dumps(params),
        key="tiny",
    )
