"""Result of the HAP task-space decomposition, its online lookups and its npz cache format.

A :class:`Decomposition` holds K subspaces over the same N task-graph nodes. Subspace k maps node
n to ``configs[k, n]`` (NaN where unmapped) and its roadmap is the edge list ``edges[edges[:, 0]
== k]``. Online, tasks are matched with :meth:`Decomposition.knn`, a subspace is entered from
home at :meth:`Decomposition.entry_node`, and seed trajectories come from
:meth:`Decomposition.path` / :meth:`Decomposition.multi_source_paths`.

npz cache format (``FORMAT_VERSION`` = 2; 1 kept ``subspace_reachable`` inside ``stats_json``),
written by :meth:`Decomposition.save_npz` and read with
``np.load(..., allow_pickle=False)``; every field is required and no other field is allowed:

=================  ==============  =========================================================
field              dtype, shape    meaning
=================  ==============  =========================================================
format_version     int64 ()        format version, must equal ``FORMAT_VERSION``
key                str ()          cache key (spec / input hash); checked by ``expected_key``
params_json        str ()          :class:`hap_gym.config.hap.HAPSpec` as canonical JSON
stats_json         str ()          run statistics (stop reason, counts, seconds) as JSON
configs            float64 (K,N,d) θ^k(n), NaN where node n is unmapped in subspace k
solution_index     int64 (K,N)     index of θ^k(n) in the IK set of base ``base_index[k]``, -1
edges              int64 (E,3)     roadmap edges [k, parent, child] (Alg. 4 order)
edge_costs         float64 (E,)    d_C(θ^k(parent), θ^k(child)), no penalties
edge_task_dist     float64 (E,)    d_T(parent, child)
base_index         int64 (K,)      base pose of subspace k (0 for a fixed base)
root               int64 (K,)      root node t0 of subspace k
objective          float64 (K,)    J of subspace k
home               float64 (d,)    home configuration (NaN if no home pose was given)
q_avg0             float64 (d,)    mean configuration of subspace 0
poses              float64 (N,4,4) task-graph node poses
valid              bool (N,)       node has at least one IK solution
subspace_reachable bool (K,)       a motion from home reaches subspace k's entry node (checked
                                   by the offline stage; True where unchecked)
checksum           str ()          sha256 over all other fields (name, dtype, shape, bytes)
=================  ==============  =========================================================

A file that cannot be read, lacks or adds a field, has a wrong dtype / shape, inconsistent
content or a checksum mismatch raises :class:`CacheCorrupt`; a wrong version or key raises
:class:`CacheMismatch`. Both are :class:`CacheError`, a ``ValueError``.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra
from scipy.spatial import cKDTree

__all__ = ["FORMAT_VERSION", "CacheCorrupt", "CacheError", "CacheMismatch", "Decomposition"]

FORMAT_VERSION = 2


class CacheError(ValueError):
    """A decomposition cache file cannot be used."""


class CacheMismatch(CacheError):
    """The file is intact but of another format version or for another key."""


class CacheCorrupt(CacheError):
    """The file is unreadable, malformed, inconsistent or was modified."""


# name -> (dtype kind, ndim); str fields are 0-d unicode arrays.
_SCHEMA: dict[str, tuple[str, int]] = {
    "format_version": ("int64", 0),
    "key": ("str", 0),
    "params_json": ("str", 0),
    "stats_json": ("str", 0),
    "configs": ("float64", 3),
    "solution_index": ("int64", 2),
    "edges": ("int64", 2),
    "edge_costs": ("float64", 1),
    "edge_task_dist": ("float64", 1),
    "base_index": ("int64", 1),
    "root": ("int64", 1),
    "objective": ("float64", 1),
    "home": ("float64", 1),
    "q_avg0": ("float64", 1),
    "poses": ("float64", 3),
    "valid": ("bool", 1),
    "subspace_reachable": ("bool", 1),
}
_STR_FIELDS = ("key", "params_json", "stats_json")
_ARRAY_FIELDS = tuple(k for k in _SCHEMA if k not in _STR_FIELDS and k != "format_version")


def _checksum(arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in _SCHEMA:
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(eq=False)
class Decomposition:
    """K ε-GHA subspaces over N task-graph nodes (see the module docstring for the fields)."""

    configs: np.ndarray
    solution_index: np.ndarray
    edges: np.ndarray
    edge_costs: np.ndarray
    edge_task_dist: np.ndarray
    base_index: np.ndarray
    root: np.ndarray
    objective: np.ndarray
    home: np.ndarray
    q_avg0: np.ndarray
    poses: np.ndarray
    valid: np.ndarray
    subspace_reachable: np.ndarray
    params_json: str
    key: str
    stats_json: str = "{}"
    _trees: dict[int, tuple[cKDTree, np.ndarray]] = field(default_factory=dict, repr=False)
    _graphs: dict[int, sp.csr_matrix] = field(default_factory=dict, repr=False)

    # -- shape helpers ------------------------------------------------------------------------

    @property
    def n_subspaces(self) -> int:
        return self.configs.shape[0]

    @property
    def n_nodes(self) -> int:
        return self.poses.shape[0]

    @property
    def dof(self) -> int:
        return self.configs.shape[2]

    @property
    def params(self) -> dict[str, Any]:
        return json.loads(self.params_json)

    @property
    def stats(self) -> dict[str, Any]:
        return json.loads(self.stats_json)

    @property
    def positions(self) -> np.ndarray:
        return self.poses[:, :3, 3]

    def _check_k(self, k: int) -> int:
        if not 0 <= k < self.n_subspaces:
            raise IndexError(f"subspace {k} out of range [0, {self.n_subspaces})")
        return int(k)

    def subspace_edges(self, k: int) -> np.ndarray:
        """(M, 2) parent, child node rows of subspace k."""
        k = self._check_k(k)
        return self.edges[self.edges[:, 0] == k, 1:]

    # -- online lookups -----------------------------------------------------------------------

    def mapped(self, k: int) -> np.ndarray:
        """Sorted node indices mapped in subspace k."""
        return np.flatnonzero(self.solution_index[self._check_k(k)] >= 0)

    def knn(self, k: int, position: np.ndarray, k_nn: int) -> np.ndarray:
        """The ``k_nn`` mapped nodes of subspace k nearest to ``position`` (3,) → (k,), or to each
        row of (M, 3) → (M, k), nearest first (fewer if the subspace is smaller)."""
        k = self._check_k(k)
        if k not in self._trees:
            nodes = self.mapped(k)
            self._trees[k] = (cKDTree(self.positions[nodes]), nodes)
        tree, nodes = self._trees[k]
        x = np.asarray(position, dtype=np.float64)
        kk = min(int(k_nn), len(nodes))
        if kk <= 0:
            return np.empty(x.shape[:-1] + (0,), dtype=np.int64)
        _, idx = tree.query(x, k=list(range(1, kk + 1)))
        return nodes[idx]

    def graph(self, k: int) -> sp.csr_matrix:
        """Roadmap of subspace k as an (N, N) sparse matrix of d_C edge costs (one direction)."""
        k = self._check_k(k)
        if k not in self._graphs:
            sel = self.edges[:, 0] == k
            e = self.edges[sel]
            self._graphs[k] = sp.csr_matrix(
                (self.edge_costs[sel], (e[:, 1], e[:, 2])), shape=(self.n_nodes, self.n_nodes)
            )
        return self._graphs[k]

    def multi_source_paths(self, k: int, sources: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One Dijkstra over subspace k from every source: (dist (m, N), predecessors (m, N)).

        Unreachable entries are inf / -9999; use :meth:`reconstruct_path` on a predecessor row.
        """
        src = np.atleast_1d(np.asarray(sources, dtype=np.int64))
        dist, pred = dijkstra(self.graph(k), directed=False, indices=src, return_predecessors=True)
        return np.atleast_2d(dist), np.atleast_2d(pred)

    @staticmethod
    def reconstruct_path(predecessors: np.ndarray, source: int, target: int) -> list[int]:
        """Node list source → target from one predecessor row; [] if target is unreachable."""
        path = [int(target)]
        while path[-1] != source:
            p = int(predecessors[path[-1]])
            if p < 0:
                return []
            path.append(p)
        return path[::-1]

    def path(self, k: int, u: int, v: int) -> list[int]:
        """Shortest roadmap path (by d_C edge cost) from node u to node v within subspace k."""
        k = self._check_k(k)
        for node in (u, v):
            if not 0 <= node < self.n_nodes or self.solution_index[k, node] < 0:
                raise ValueError(f"node {node} is not mapped in subspace {k}")
        _, pred = self.multi_source_paths(k, np.array([u]))
        path = self.reconstruct_path(pred[0], u, v)
        if not path:
            raise ValueError(f"nodes {u} and {v} are not connected in subspace {k}")
        return path

    def path_cost(self, k: int, path: list[int]) -> float:
        """Σ d_C along a node path of subspace k."""
        q = self.configs[self._check_k(k), path]
        return float(self.config_distance(q[:-1], q[1:]).sum()) if len(path) > 1 else 0.0

    def config_distance(self, qa: np.ndarray, qb: np.ndarray) -> np.ndarray:
        """d_C along the last axis (broadcast): the decomposition's ``metric_c``, L∞ or L2."""
        diff = np.abs(qa - qb)
        if self.params.get("metric_c", "linf") == "l2":
            return np.sqrt((diff * diff).sum(axis=-1))
        return diff.max(axis=-1) if diff.shape[-1] else np.zeros(diff.shape[:-1])

    def entry_node(self, k: int, q: np.ndarray | None = None) -> int:
        """The mapped node of subspace k whose configuration is nearest ``q`` (default: home)
        under d_C, the first on a tie: where HAP enters the subspace from home, by a straight
        C-space line, to follow its roadmap."""
        nodes = self.mapped(k)
        d = self.config_distance(self.home if q is None else q, self.configs[k, nodes])
        return int(nodes[int(np.argmin(d))])

    def gha_violations(self) -> int:
        """Number of edges with |d_C(θ(u), θ(v)) − d_T(u, v)| ≥ ε (recomputed from configs)."""
        if len(self.edges) == 0:
            return 0
        k, u, v = self.edges.T
        dc = self.config_distance(self.configs[k, u], self.configs[k, v])
        bad = ~(np.abs(dc - self.edge_task_dist) < float(self.params["epsilon"]))
        return int(bad.sum())

    def equals(self, other: Decomposition) -> bool:
        """Field-wise equality (NaN == NaN) of everything but ``stats_json`` (timings)."""
        if not isinstance(other, Decomposition):
            return False
        a, b = self._arrays(), other._arrays()
        for name in _SCHEMA:
            if name == "stats_json":
                continue
            x, y = a[name], b[name]
            if x.dtype != y.dtype or x.shape != y.shape:
                return False
            if x.dtype.kind == "f":
                if not np.array_equal(x, y, equal_nan=True):
                    return False
            elif not np.array_equal(x, y):
                return False
        return True

    # -- npz I/O ------------------------------------------------------------------------------

    def _arrays(self) -> dict[str, np.ndarray]:
        out: dict[str, np.ndarray] = {"format_version": np.array(FORMAT_VERSION, dtype=np.int64)}
        for name in _STR_FIELDS:
            out[name] = np.array(str(getattr(self, name)))
        for name in _ARRAY_FIELDS:
            kind = _SCHEMA[name][0]
            out[name] = np.ascontiguousarray(
                getattr(self, name), dtype=np.bool_ if kind == "bool" else kind
            )
        return out

    def save_npz(self, path: str | os.PathLike) -> None:
        """Write the cache file atomically (temporary file + rename)."""
        path = Path(path)
        arrays = self._arrays()
        _validate(arrays)
        arrays["checksum"] = np.array(_checksum(arrays))
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=path.name + ".", suffix=".tmp", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as fh:
                np.savez(fh, **arrays)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    @classmethod
    def load_npz(cls, path: str | os.PathLike, expected_key: str | None = None) -> Decomposition:
        """Read and strictly validate a cache file (see the module docstring)."""
        try:
            loaded = np.load(path, allow_pickle=False)
            if not isinstance(loaded, np.lib.npyio.NpzFile):
                raise CacheCorrupt(f"{path}: not an npz archive")
            with loaded as z:
                names = set(z.files)
                if "format_version" in names:  # first: another version has other fields
                    version = z["format_version"]
                    if version.dtype != np.int64 or version.shape != ():
                        raise CacheCorrupt(f"{path}: format_version must be an int64 scalar")
                    if int(version) != FORMAT_VERSION:
                        raise CacheMismatch(
                            f"{path}: format version {int(version)}, expected {FORMAT_VERSION}"
                        )
                expected = set(_SCHEMA) | {"checksum"}
                if names != expected:
                    missing, extra = sorted(expected - names), sorted(names - expected)
                    raise CacheCorrupt(f"{path}: fields differ (missing {missing}, extra {extra})")
                arrays = {name: z[name] for name in expected}
        except CacheError:
            raise
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise CacheCorrupt(f"{path}: unreadable decomposition cache ({exc})") from exc
        checksum = arrays.pop("checksum")
        if checksum.dtype.kind != "U" or checksum.shape != ():
            raise CacheCorrupt(f"{path}: checksum must be a string scalar")
        _validate(arrays, str(path))
        if str(checksum) != _checksum(arrays):
            raise CacheCorrupt(f"{path}: checksum mismatch (file modified)")
        if expected_key is not None and str(arrays["key"]) != expected_key:
            raise CacheMismatch(f"{path}: cache key {str(arrays['key'])[:16]}… does not match")
        kw = {name: str(arrays[name]) for name in _STR_FIELDS}
        kw.update({name: arrays[name] for name in _ARRAY_FIELDS})
        return cls(**kw)


def _validate(a: dict[str, np.ndarray], where: str = "decomposition") -> None:
    """Dtypes, shapes and cross-field consistency; raises CacheCorrupt."""

    def fail(msg: str) -> None:
        raise CacheCorrupt(f"{where}: {msg}")

    for name, (kind, ndim) in _SCHEMA.items():
        x = a[name]
        ok = x.dtype.kind == "U" if kind == "str" else x.dtype == np.dtype(kind)
        if not ok or x.ndim != ndim:
            fail(f"field {name} has dtype {x.dtype} / ndim {x.ndim}, expected {kind} / {ndim}")
    k, n, d = a["configs"].shape
    e = a["edges"].shape[0]
    shapes = {
        "solution_index": (k, n),
        "edges": (e, 3),
        "edge_costs": (e,),
        "edge_task_dist": (e,),
        "base_index": (k,),
        "root": (k,),
        "objective": (k,),
        "home": (d,),
        "q_avg0": (d,),
        "poses": (n, 4, 4),
        "valid": (n,),
        "subspace_reachable": (k,),
    }
    for name, shape in shapes.items():
        if a[name].shape != shape:
            fail(f"field {name} has shape {a[name].shape}, expected {shape}")
    for name in _STR_FIELDS[1:]:
        try:
            json.loads(str(a[name]))
        except json.JSONDecodeError:
            fail(f"field {name} is not valid JSON")
    params = json.loads(str(a["params_json"]))
    if not isinstance(params, dict) or "epsilon" not in params:
        fail("params_json lacks epsilon")
    si = a["solution_index"]
    if np.any(si < -1):
        fail("solution_index below -1")
    unmapped = si < 0
    nan = np.isnan(a["configs"])
    if np.any(nan.any(axis=-1) != unmapped) or np.any(nan.all(axis=-1) != unmapped):
        fail("configs NaN pattern disagrees with solution_index")
    if np.any(~a["valid"][None, :] & ~unmapped):
        fail("a node without IK solutions is mapped")
    edges = a["edges"]
    if e:
        if edges.min() < 0 or edges[:, 0].max() >= k or edges[:, 1:].max() >= n:
            fail("edge index out of range")
        if np.any(unmapped[edges[:, 0], edges[:, 1]] | unmapped[edges[:, 0], edges[:, 2]]):
            fail("edge endpoint unmapped in its subspace")
    for name in ("edge_costs", "edge_task_dist", "objective"):
        if not np.all(np.isfinite(a[name])) or np.any(a[name] < 0):
            fail(f"field {name} must be finite and >= 0")
    if k and (np.any(a["base_index"] < 0) or np.any(a["root"] < 0) or np.any(a["root"] >= n)):
        fail("base_index / root out of range")
    if k and np.any(unmapped[np.arange(k), a["root"]]):
        fail("root unmapped in its subspace")
    if not np.all(np.isfinite(a["poses"])):
        fail("poses must be finite")
