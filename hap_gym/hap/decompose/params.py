"""The decomposition's parameters as the core reads them, and the cache key over them."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["METRICS", "HAPParams", "cache_key"]

METRICS = {"linf": 0, "l2": 1}
"""Metric names → the code the kernels take (`kernels.Costs.metric`)."""
_INT_FIELDS = ("num_roots", "max_subspaces", "min_subspace_size", "seed")


@dataclass(frozen=True)
class HAPParams:
    """Parameters of the decomposition; defaults follow the public reference implementation.

    An env's values are its spec's `hap:` section (:class:`hap_gym.config.hap.HAPSpec`, turned
    into this by :func:`hap_gym.hap.offline.load_hap_params`); the core takes only this.

    epsilon: ε of the ε-GHA (edge bound |d_C − d_T| < ε).
    edge_radius: task-graph connection radius in metres (used by :func:`radius_edges`).
    num_roots: roots sampled from T_open per iteration (Alg. 1 line 5).
    max_subspaces: stop after this many subspaces.
    min_subspace_size: a new subspace with fewer mapped nodes is discarded and the loop stops.
    coverage_target: stop once this share of valid nodes is mapped (1.0 = only when T_open = ∅).
    c_max: initial path cost of every node (also the cost of an unreached node in J).
    rho: exploration penalty ρ per earlier mapping ω(u) of the entered node.
    rho_s: subspace bias ρ_s·‖θ(u) − q_avg⁰‖₂ for subspaces i ≥ 1.
    zeta: root threshold ‖q_root − q_avg⁰‖₂ < ζ for i ≥ 1; None disables it.
    cspace_resolution: segment collision-check resolution in rad; read by the segment checker
        (the core only forwards it, e.g. to :func:`interpolated_segment_checker`).
    metric_c: configuration metric d_C, "linf" (paper) or "l2".
    metric_t: task metric d_T on positions, "l2" (paper) or "linf".
    seed: seed of the root-sampling numpy Generator.
    """

    epsilon: float = 1.0
    edge_radius: float = 0.16
    num_roots: int = 5
    max_subspaces: int = 5
    min_subspace_size: int = 1
    coverage_target: float = 1.0
    c_max: float = 5.0
    rho: float = 0.0
    rho_s: float = 0.0
    zeta: float | None = 6.0
    cspace_resolution: float = 0.1
    metric_c: str = "linf"
    metric_t: str = "l2"
    seed: int = 0

    def __post_init__(self) -> None:
        def num(name: str, positive: bool) -> None:
            v = getattr(self, name)
            if (
                isinstance(v, bool)
                or not isinstance(v, (int, float, np.integer, np.floating))
                or not math.isfinite(v)
            ):
                raise ValueError(f"HAPParams.{name} must be a finite number, got {v!r}")
            if positive and v <= 0:
                raise ValueError(f"HAPParams.{name} must be > 0, got {v!r}")
            if not positive and v < 0:
                raise ValueError(f"HAPParams.{name} must be >= 0, got {v!r}")

        def integer(name: str, minimum: int) -> None:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < minimum:
                raise ValueError(f"HAPParams.{name} must be an integer >= {minimum}, got {v!r}")

        for name in ("epsilon", "edge_radius", "c_max", "cspace_resolution"):
            num(name, positive=True)
        for name in ("rho", "rho_s"):
            num(name, positive=False)
        for name, minimum in (("num_roots", 1), ("max_subspaces", 1), ("min_subspace_size", 1)):
            integer(name, minimum)
        integer("seed", 0)
        num("coverage_target", positive=True)
        if self.coverage_target > 1.0:
            raise ValueError(
                f"HAPParams.coverage_target must be in (0, 1], got {self.coverage_target}"
            )
        if self.zeta is not None:
            num("zeta", positive=True)
        if self.metric_c not in METRICS:
            raise ValueError(
                f"HAPParams.metric_c must be one of {sorted(METRICS)}, got {self.metric_c!r}"
            )
        if self.metric_t not in METRICS:
            raise ValueError(
                f"HAPParams.metric_t must be one of {sorted(METRICS)}, got {self.metric_t!r}"
            )
        for f in dataclasses.fields(self):  # plain Python types, so to_json() always works
            v = getattr(self, f.name)
            if isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, bool):
                cast = int if f.name in _INT_FIELDS else float
                object.__setattr__(self, f.name, cast(v))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> HAPParams:
        """Build from a mapping; an unknown key or an invalid value raises ValueError naming it."""
        if not isinstance(d, dict):
            raise ValueError(f"HAPParams.from_dict expects a dict, got {type(d).__name__}")
        names = [f.name for f in dataclasses.fields(cls)]
        for k in d:
            if k not in names:
                raise ValueError(f"unknown HAPParams key {k!r}; valid keys: {', '.join(names)}")
        return cls(**d)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        """Canonical JSON (sorted keys) used in the cache file and the cache key."""
        return json.dumps(self.to_dict(), sort_keys=True)


def cache_key(params: HAPParams, *parts: Any) -> str:
    """sha256 hex over the params JSON and the given arrays / strings (dtype, shape, bytes)."""
    h = hashlib.sha256(params.to_json().encode())
    for p in parts:
        if isinstance(p, str):
            h.update(b"s" + p.encode())
        else:
            a = np.ascontiguousarray(p)
            h.update(f"a{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()
