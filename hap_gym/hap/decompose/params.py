"""What the core reads of its parameters, their canonical JSON and the cache key over them.

The core takes the env's own model, :class:`hap_gym.config.hap.HAPSpec` (an env file's `hap:`
section, `--set` overrides applied by `hap_gym.hap.offline.load_hap_params`): the values are
validated once, where they are read, and have no defaults anywhere (every env states every
field; tests build theirs with every value given). How the core reads them, beyond the field
descriptions: ``c_max`` is also the cost of an unreached node in J; ``min_subspace_size``
discards a smaller new subspace and stops the loop; ``coverage_target`` 1.0 stops only when
T_open is empty; ``cspace_resolution`` is only forwarded to the segment checker (e.g.
`lazy.interpolated_segment_checker`); ``seed`` seeds the root-sampling numpy Generator.
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

import numpy as np

from hap_gym.config.hap import HAPSpec

__all__ = ["METRICS", "cache_key", "params_json"]

METRICS = {"linf": 0, "l2": 1}
"""Metric names → the code the kernels take (`kernels.Costs.metric`)."""


def params_json(params: HAPSpec) -> str:
    """Canonical JSON (sorted keys) of the parameters: a decomposition's ``params_json`` and the
    start of its cache key."""
    return json.dumps(params.model_dump(), sort_keys=True)


def cache_key(params: HAPSpec, *parts: Any) -> str:
    """sha256 hex over the params JSON and the given arrays / strings (dtype, shape, bytes)."""
    h = hashlib.sha256(params_json(params).encode())
    for p in parts:
        if isinstance(p, str):
            h.update(b"s" + p.encode())
        else:
            a = np.ascontiguousarray(p)
            h.update(f"a{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
    return h.hexdigest()
