"""Motion pipeline: seeded trajectory optimisation, BIT* fallback, dense validation, retiming.

Written against the `CollisionModel` protocol (joint limits, batched validity, signed distances
with joint gradients), which `hap_gym.world.World` satisfies.
"""

from hap_gym.motion.fallback import FallbackResult, plan_bitstar
from hap_gym.motion.pipeline import (
    MotionSettings,
    SegmentResult,
    check_path,
    dense_checkpoints,
    plan_segment,
    warm_up,
)
from hap_gym.motion.timing import DEFAULT_RATE_HZ, max_jerk, retime_simple, retime_toppra
from hap_gym.motion.trajopt import (
    CollisionModel,
    TrajOptResult,
    TrajOptSettings,
    densify,
    optimize,
    path_length,
    resample_path,
)

__all__ = [
    "DEFAULT_RATE_HZ",
    "CollisionModel",
    "FallbackResult",
    "MotionSettings",
    "SegmentResult",
    "TrajOptResult",
    "TrajOptSettings",
    "check_path",
    "dense_checkpoints",
    "densify",
    "max_jerk",
    "optimize",
    "path_length",
    "plan_bitstar",
    "plan_segment",
    "resample_path",
    "retime_simple",
    "retime_toppra",
    "warm_up",
]
