"""Motion pipeline: seeded trajectory optimisation, BIT* fallback, dense validation, retiming.

Written against the `CollisionModel` protocol (joint limits, batched validity, signed distances
with joint gradients), which `hap_gym.scene.world.World` satisfies; `hap_gym.motion.model` also
names the optional capabilities a model may offer (a compiled fast checker, whole-path checks,
kernel arrays for the compiled RRT-Connect).
"""

from __future__ import annotations

import importlib
from typing import Any

# name -> submodule; imported on first use, so that e.g. `hap_gym.motion.rrt` alone does not
# pull in the optimiser, OSQP and toppra (about 0.1 s at every offline start)
_WHERE = {
    "FallbackResult": "fallback",
    "plan_bitstar": "fallback",
    "JointLimits": "pipeline",
    "SegmentMeasures": "pipeline",
    "SegmentPlanner": "pipeline",
    "SegmentResult": "pipeline",
    "check_path": "pipeline",
    "dense_checkpoints": "pipeline",
    "plan_segment": "pipeline",
    "warm_up": "pipeline",
    "DEFAULT_RATE_HZ": "timing",
    "dedupe_path": "timing",
    "max_jerk": "timing",
    "retime_simple": "timing",
    "retime_toppra": "timing",
    "CollisionModel": "model",
    "CompiledModel": "model",
    "FastChecker": "model",
    "PathChecker": "model",
    "compiled": "model",
    "offers": "model",
    "path_checker": "model",
    "planning_model": "model",
    "TrajOptResult": "trajopt",
    "densify": "trajopt",
    "optimize": "trajopt",
    "path_length": "trajopt",
    "resample_path": "trajopt",
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'hap_gym.motion' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"hap_gym.motion.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


__all__ = sorted(_WHERE)
