"""The motion pipeline's settings: the env spec's `motion:` section, validated.

These pydantic models are the only place the settings and their defaults are written: the
optimiser (`hap_gym.motion.trajopt.optimize`) reads a `TrajOptSpec`, the pipeline
(`hap_gym.motion.pipeline`) a `MotionSpec`, which is a `TrajOptSpec` with the fallback,
validation and retiming settings added. Units: rad, s, and m for margins. The mode (full or fast)
is the env's `motion=` argument, not a setting here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

MODES = ("full", "fast")


class TrajOptSpec(BaseModel):
    """The optimiser's settings (TrajOpt-style SQP). The defaults are TrajOpt's own where it has
    one (`trajopt::OptimizeProblem`: max_iter 40, min_approx_improve_frac 1e-3, improve ratio
    0.2, merit coefficient 20; sco's defaults: trust box 0.1, shrink 0.1, expand 1.5, minimum
    box 1e-4, min_approx_improve 1e-4, constraint tolerance 1e-4, 5 merit increases of 10).

    `min_gradient_norm` (m per rad): distance rows with a smaller gradient are ignored.
    `slack_scale`, `slack_quadratic`: QP conditioning. `qp_solver`: "daqp" (dense dual active
    set) or "osqp" (sparse ADMM); both solve the same convex subproblem.
    `validation_resolution`: if set, a converged trajectory is checked densely (no joint gap above
    it); invalid points between waypoints become extra collision points and the optimisation
    continues (at most `max_refinements` times) instead of returning a tunnelling path."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    n_waypoints: int = Field(20, ge=3, description="waypoints of the optimised path")
    safety_margin: float = Field(0.02, ge=0, description="required clearance (m)")
    distance_margin: float = Field(0.05, ge=0, description="clearance at which hinges act (m)")
    w_velocity: float = Field(1.0, gt=0, description="weight of the squared joint steps")
    w_acceleration: float = Field(0.0, ge=0)
    penalty_initial: float = Field(20.0, gt=0, description="TrajOpt's merit_error_coeff")
    penalty_increase: float = Field(10.0, gt=1)
    penalty_max: float = Field(2e6, gt=0, description="5 increases of 10 from 20: TrajOpt's")
    trust_region_initial: float = Field(0.1, gt=0, description="rad")
    trust_region_max: float = Field(1.0, gt=0, description="rad")
    trust_expand: float = Field(1.5, ge=1, description="factor after an accepted step")
    trust_shrink: float = Field(0.1, gt=0, lt=1, description="factor after a rejected step")
    trust_min: float = Field(1e-4, gt=0, description="rad")
    improve_ratio: float = Field(0.2, description="accept a step above this true/model ratio")
    min_approx_improve: float = 1e-4
    min_approx_improve_frac: float = Field(
        1e-3, description="converged below this model improvement relative to the merit"
    )
    constraint_tol: float = Field(1e-4, ge=0, description="m")
    max_iterations: int = Field(40, gt=0)
    max_contacts_per_point: int = Field(4, gt=0)
    min_gradient_norm: float = Field(1e-2, ge=0, description="m per rad")
    slack_scale: float = Field(10.0, gt=0)
    slack_quadratic: float = Field(10.0, ge=0)
    collision_substep: float = Field(0.1, gt=0, description="rad between swept collision points")
    min_substeps: int = Field(1, gt=0)
    max_substeps: int = Field(8, gt=0)
    endpoint_ramp: float = 1.0
    validation_resolution: float | None = Field(
        None, gt=0, description="max joint gap of the dense check (rad); None: no check"
    )
    max_refinements: int = Field(2, ge=0)
    time_limit: float | None = Field(None, gt=0, description="s; None: none")
    qp_solver: Literal["daqp", "osqp"] = "daqp"

    @model_validator(mode="after")
    def _consistent(self) -> TrajOptSpec:
        if self.distance_margin < self.safety_margin:
            raise ValueError("distance_margin must be >= safety_margin")
        if self.max_substeps < self.min_substeps:
            raise ValueError("max_substeps must be >= min_substeps")
        return self


class MotionSpec(TrajOptSpec):
    """The env spec's `motion:` section: the optimiser's settings and those of the fallback,
    validation and retiming.

    Fast mode: dense check of the seed, simple retiming, a compiled RRT-Connect of at most
    `fast_fallback_samples` samples only if the seed collides (BIT* for
    `fast_fallback_time_limit` s on models without compiled geometry).
    `velocity_limit` / `acceleration_limit`: one value for every joint that overrides the robot's
    own limits (in planning, retiming and the measures alike). `fallback_box_margin`: BIT*
    samples the joint box spanned by start and goal widened by this much (rad) on each side,
    within the limits; None = the full limits. `validation_resolution`: the dense check of every
    returned trajectory (and the optimiser's). `fallback_max_checks`: a work budget for full
    mode's BIT* in place of its wall clock, for runs that must repeat bit for bit (training in
    full mode); the shipped env files keep the wall clock, the paper's budget."""

    fallback_time_limit: float = Field(2.0, gt=0, description="BIT* budget, full mode (s)")
    fallback_max_checks: int | None = Field(
        None,
        ge=1,
        description="full mode: BIT*'s budget in collision-checked states instead of "
        "fallback_time_limit (the same search on any machine and load); None: the wall clock",
    )
    fallback_stop_at_first: bool = True
    fallback_simplify: Literal["shortcut", "max", "none"] = "shortcut"
    fallback_box_margin: float | None = Field(
        math.pi / 2, gt=0, description="BIT* joint box around start and goal (rad); None: all"
    )
    fast_fallback_time_limit: float = Field(0.2, gt=0, description="s, fast mode without geometry")
    fast_fallback_samples: int = Field(600, gt=0, description="fast mode's RRT-Connect budget")
    fast_smoothing_passes: int = Field(
        2, ge=0, description="fast mode: smoothing passes of a bent path before it is timed"
    )
    fast_repair_tries: int = Field(
        60, ge=0, description="fast mode: via-point draws per blocked edge before RRT-Connect"
    )
    fast_repair_via_points: int = Field(
        1, ge=1, le=2, description="fast mode: via points per blocked edge (2: where 1 fails)"
    )
    straight_shortcut: bool = Field(
        True, description="try the straight line first (free: it is the optimum; no optimiser)"
    )
    seed_shortcut: bool = Field(
        True, description="shortcut a seed on the compiled geometry before using it"
    )
    shortcut_attempts: int = Field(
        60, ge=0, description="random partial shortcuts after the greedy pass (OMPL-style)"
    )
    validation_resolution: float = Field(0.02, gt=0, description="max joint gap, dense check (rad)")
    sample_rate: float = Field(250.0, gt=0, description="Hz of the executed trajectory")
    toppra_gridpoints: int = Field(100, ge=2)
    velocity_limit: float | None = Field(None, gt=0, description="rad/s for every joint")
    acceleration_limit: float | None = Field(None, gt=0, description="rad/s² for every joint")


def with_motion_settings(
    spec: MotionSpec, settings: Mapping[str, Any] | None, where: str = "motion_settings"
) -> MotionSpec:
    """`spec` with the fields in `settings` replaced, validated as the env file's `motion:`
    section is; a bad field raises ValueError naming `where.<field>` and the problem."""
    if not settings:
        return spec
    if not isinstance(settings, Mapping):
        raise ValueError(f"{where}: expected a mapping of motion settings, got {settings!r}")
    try:
        return MotionSpec.model_validate({**spec.model_dump(), **dict(settings)})
    except ValidationError as e:
        err = e.errors()[0]
        if not err["loc"]:  # a check across fields
            raise ValueError(f"{where}: {err['msg']}") from None
        field = ".".join(str(p) for p in err["loc"])
        raise ValueError(f"{where}.{field}: {err['msg']} (got {err.get('input')!r})") from None
