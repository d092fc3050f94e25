"""The task graph: radius edges, d_T per edge, and the directed CSR slots the kernels walk
(`kernels.Graph`)."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from hap_gym.hap.decompose.kernels import Graph

__all__ = ["build_graph", "check_positions", "map_edges", "radius_edges", "task_distances"]


def radius_edges(positions: np.ndarray, radius: float) -> np.ndarray:
    """Undirected pairs (E, 2), i < j, of positions closer than ``radius`` (L2), sorted."""
    pos = np.asarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3:
        raise ValueError(f"positions must be (N, 3), got {pos.shape}")
    if len(pos) < 2:
        return np.empty((0, 2), dtype=np.int64)
    pairs = cKDTree(pos).query_pairs(float(radius), output_type="ndarray").astype(np.int64)
    pairs.sort(axis=1)
    return pairs[np.lexsort((pairs[:, 1], pairs[:, 0]))]


def task_distances(positions: np.ndarray, edges: np.ndarray, metric: str = "l2") -> np.ndarray:
    """d_T of each edge (E,) on positions."""
    diff = positions[edges[:, 0]] - positions[edges[:, 1]]
    if metric == "linf":
        return np.abs(diff).max(axis=1) if len(diff) else np.empty(0)
    return np.sqrt((diff * diff).sum(axis=1))


def check_positions(positions: np.ndarray) -> np.ndarray:
    """``positions`` as a contiguous float64 array; a ValueError unless finite and (N, 3)."""
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or not np.all(np.isfinite(pos)):
        raise ValueError(f"positions must be a finite (N, 3) array, got {pos.shape}")
    return pos


def build_graph(
    positions: np.ndarray, edges: np.ndarray, edge_lengths: np.ndarray | None, metric_t: str
) -> Graph:
    """The `Graph` of the undirected ``edges`` (validated, duplicates dropped, stored u < v) with
    d_T from ``edge_lengths`` or else ``metric_t`` on positions; directed slots sorted by source,
    then target."""
    n = len(positions)
    e = np.asarray(edges)
    if e.size == 0:
        e = np.empty((0, 2), dtype=np.int64)
    if e.ndim != 2 or e.shape[1] != 2 or not np.issubdtype(e.dtype, np.integer):
        raise ValueError(f"edges must be an (E, 2) integer array, got {e.shape} {e.dtype}")
    e = e.astype(np.int64)
    if len(e) and (e.min() < 0 or e.max() >= n):
        raise ValueError("edges reference a node outside [0, N)")
    if np.any(e[:, 0] == e[:, 1]):
        raise ValueError("edges contain a self-loop")
    if edge_lengths is not None:
        lengths = np.asarray(edge_lengths, dtype=np.float64)
        if lengths.shape != (len(e),) or not np.all(np.isfinite(lengths)) or np.any(lengths < 0):
            raise ValueError("edge_lengths must be (E,) finite and >= 0")
    e = np.sort(e, axis=1)
    key = e[:, 0] * n + e[:, 1]
    order = np.argsort(key, kind="stable")
    first = order[np.concatenate([[True], np.diff(key[order]) != 0])] if len(e) else order
    e = e[first].reshape(-1, 2)
    dt = lengths[first] if edge_lengths is not None else task_distances(positions, e, metric_t)
    src = np.concatenate([e[:, 0], e[:, 1]])
    dst = np.concatenate([e[:, 1], e[:, 0]])
    ddt = np.concatenate([dt, dt])
    order = np.lexsort((dst, src))
    src, dst, ddt = src[order], dst[order], ddt[order]
    ptr = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(src, minlength=n), out=ptr[1:])
    return Graph(
        n=n,
        edges=e,
        dt=np.ascontiguousarray(dt),
        nbr_ptr=ptr,
        nbr_idx=dst.copy(),
        nbr_dt=ddt.copy(),
        slot_src=src.copy(),
    )


def map_edges(graph: Graph, flags: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Recorded edges (M, 2) parent→child in slot order, and their d_T (M,)."""
    s = np.flatnonzero(flags)
    return np.stack([graph.slot_src[s], graph.nbr_idx[s]], axis=1).astype(np.int64), graph.nbr_dt[s]
