"""Decomposition parameters for tests that build them by hand (the core has no defaults).

Every value is stated here (those of the core's former defaults, which the toy cases were tuned
with); a test changes the few it is about and the env files' model validates the result.
"""

from __future__ import annotations

from typing import Any

from hap_gym.config.hap import HAPSpec

TOY_BASE: dict[str, Any] = {
    "epsilon": 1.0,
    "edge_radius": 0.16,
    "num_roots": 5,
    "max_subspaces": 5,
    "min_subspace_size": 1,
    "coverage_target": 1.0,
    "c_max": 5.0,
    "rho": 0.0,
    "rho_s": 0.0,
    "zeta": 6.0,
    "cspace_resolution": 0.1,
    "metric_c": "linf",
    "metric_t": "l2",
    "seed": 0,
}


def toy_params(**changes: Any) -> HAPSpec:
    """`TOY_BASE` with `changes` (field names of `HAPSpec`), validated."""
    return HAPSpec(**{**TOY_BASE, **changes})
