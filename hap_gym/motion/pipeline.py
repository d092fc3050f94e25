"""One motion segment end to end: optimise from a seed, fall back to BIT*, validate, retime.

`plan_segment` never returns an unchecked trajectory: every returned path has been checked with
`model.are_valid` at configurations no more than `validation_resolution` apart (max joint gap)
along the executed samples, and a failure leaves `times`/`Q` empty.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from pydantic import ValidationError

from hap_gym.config.spec import MotionSpec
from hap_gym.motion.fallback import plan_bitstar
from hap_gym.motion.rrt import plan_rrt_connect
from hap_gym.motion.timing import max_jerk, retime_simple, retime_toppra
from hap_gym.motion.trajopt import (
    CollisionModel,
    TrajOptSettings,
    densify,
    optimize,
    path_length,
)
from hap_gym.scene.geometry import GeometryModel

MODES = ("full", "fast")


@dataclass(frozen=True)
class MotionSettings(TrajOptSettings):
    """Settings of the motion pipeline (the env spec's `motion` section, validated by
    `config.spec.MotionSpec`, which also checks these when built directly): the optimiser's own
    (`TrajOptSettings`, inherited) and those of the fallback, validation and retiming. Units:
    rad, s, and the world's distance unit (m) for the margins.

    mode: "full" (optimiser → BIT* fallback → TOPP-RA) or "fast" (dense check of the seed, simple
    trapezoidal retiming, a compiled RRT-Connect of at most `fast_fallback_samples` samples only
    if the seed collides, or BIT* for `fast_fallback_time_limit` s on models without compiled
    geometry; meant for fast gym stepping).
    velocity_limit / acceleration_limit: if set, one value for every joint that overrides the
    model's `vmax` / `amax`. fallback_box_margin: BIT* samples the joint box spanned by start and
    goal widened by this much (rad) on each side, within the limits; None = the full limits.
    validation_resolution: the dense check of every returned trajectory (and the optimiser's).
    """

    mode: str = "full"
    fallback_time_limit: float = 2.0
    fallback_stop_at_first: bool = True
    fallback_simplify: str = "shortcut"
    fallback_box_margin: float | None = float(np.pi / 2)
    fast_fallback_time_limit: float = 0.2
    fast_fallback_samples: int = 300
    straight_shortcut: bool = True
    validation_resolution: float = 0.02
    sample_rate: float = 250.0
    toppra_gridpoints: int = 100
    velocity_limit: float | None = None
    acceleration_limit: float | None = None

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(
                f"invalid motion settings: mode: must be one of {MODES}, not {self.mode!r}"
            )
        try:  # the rules live in one place: the env spec's `motion:` model
            MotionSpec.model_validate(
                {k: v for k, v in dataclasses.asdict(self).items() if k != "mode"}, strict=False
            )
        except ValidationError as e:
            raise ValueError("invalid motion settings: " + _messages(e)) from None

    @classmethod
    def from_spec(cls, spec: MotionSpec, mode: str = "full") -> MotionSettings:
        """The settings of an env spec's validated `motion:` section, in `mode`."""
        return cls(**spec.model_dump(), mode=mode)

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> MotionSettings:
        """Build from a mapping (a `motion:` section, plus optionally `mode`); unknown keys or
        wrong types: ValueError naming the setting."""
        d = dict(d or {})
        mode = d.pop("mode", "full")
        try:
            spec = MotionSpec.model_validate(d)
        except ValidationError as e:
            raise ValueError("invalid motion settings: " + _messages(e)) from None
        return cls.from_spec(spec, mode)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def trajopt(self) -> TrajOptSettings:
        """The optimiser's part of these settings (the dense check at the validation resolution
        included)."""
        return TrajOptSettings(
            **{f.name: getattr(self, f.name) for f in dataclasses.fields(TrajOptSettings)}
        )


def _messages(err: ValidationError) -> str:
    return "; ".join(
        f"{'.'.join(map(str, e['loc'])) or '<root>'}: {e['msg']}" for e in err.errors()
    )


@dataclass
class SegmentResult:
    """Outcome of one segment. Times in seconds; on failure `times`/`Q` are empty and the motion
    metrics are NaN.

    source: what produced the accepted path: "optimizer" (from the seed), "fallback+optimizer"
    (optimiser seeded with the simplified BIT* path), "fallback" (the BIT* path itself), "seed"
    (fast mode, the seed as is). planning_time_s is the whole call (validation and retiming
    included); optimizer/fallback/validation/retime times are its parts.
    """

    success: bool
    times: np.ndarray
    Q: np.ndarray
    waypoints: np.ndarray
    planning_time_s: float
    optimizer_time_s: float = 0.0
    fallback_time_s: float = 0.0
    validation_time_s: float = 0.0
    retime_time_s: float = 0.0
    validator: str = "model"
    fallback_used: bool = False
    optimizer_success: bool = False
    source: str = ""
    retimer: str = ""
    exec_time_s: float = float("nan")
    max_jerk: float = float("nan")
    path_length: float = float("nan")
    optimizer_iterations: int = 0
    validated: bool = False
    failure_reason: str | None = None
    notes: list[str] = field(default_factory=list)

    def to_dict(self, arrays: bool = False) -> dict[str, Any]:
        """JSON-friendly dict; trajectories only if `arrays`."""
        out = {k: v for k, v in dataclasses.asdict(self).items() if not isinstance(v, np.ndarray)}
        if arrays:
            out.update(
                times=self.times.tolist(), Q=self.Q.tolist(), waypoints=self.waypoints.tolist()
            )
        return out


def warm_up() -> None:
    """Import toppra and OMPL now (toppra's import pulls in matplotlib: about 2 s), so that the
    first planned segment is not charged for it."""
    import ompl.geometric  # noqa: F401
    import toppra.algorithm  # noqa: F401


def dense_checkpoints(Q: np.ndarray, resolution: float) -> np.ndarray:
    """Configurations along the polyline Q such that consecutive ones differ by at most
    `resolution` in every joint: long steps are subdivided, runs of short steps are thinned
    (by cumulative L∞ length, which bounds the gap). Both ends are included."""
    D = densify(np.atleast_2d(np.asarray(Q, float)), resolution)
    if len(D) < 3:
        return D
    s = np.r_[0.0, np.cumsum(np.abs(np.diff(D, axis=0)).max(axis=1))]
    picks = [0]
    i, last = 0, len(D) - 1
    while i < last:
        j = int(np.searchsorted(s, s[i] + resolution, side="right")) - 1
        i = min(max(j, i + 1), last)
        picks.append(i)
    return D[picks]


def check_path(model: CollisionModel, Q: np.ndarray, resolution: float) -> bool:
    """True if every dense checkpoint of the polyline Q is valid: the model's own `path_free`
    if it has one (the compiled geometry checks in one call, coarse to fine), else one batched
    `are_valid` call on `dense_checkpoints`."""
    path_free = getattr(model, "path_free", None)
    if path_free is not None:
        return bool(path_free(Q, resolution))
    return bool(np.all(model.are_valid(dense_checkpoints(Q, resolution))))


def _joint_limits(
    model: CollisionModel, s: MotionSettings, vmax: Any, amax: Any
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity/acceleration limits: explicit argument, settings override, then the model's
    `vmax`/`amax` (or `model.robot.vmax`/`amax`)."""
    dof = int(model.dof)
    out = []
    for arg, over, name in ((vmax, s.velocity_limit, "vmax"), (amax, s.acceleration_limit, "amax")):
        val = arg
        if val is None and over is not None:
            val = over
        if val is None:
            val = getattr(model, name, None)
        if val is None:
            val = getattr(getattr(model, "robot", None), name, None)
        if val is None:
            raise ValueError(
                f"no {name}: pass it, set the settings' limit, or give the model {name}"
            )
        out.append(np.broadcast_to(np.asarray(val, float), (dof,)).copy())
    return out[0], out[1]


def _seed_polyline(
    seed_path: np.ndarray | None, q_start: np.ndarray, q_goal: np.ndarray
) -> np.ndarray:
    """The seed as a polyline that starts at q_start and ends at q_goal."""
    if seed_path is None:
        return np.vstack([q_start, q_goal])
    P = np.atleast_2d(np.asarray(seed_path, float))
    if P.shape[1] != len(q_start):
        raise ValueError(f"seed_path has {P.shape[1]} joints, expected {len(q_start)}")
    if len(P) == 0 or np.abs(P[0] - q_start).max() > 1e-9:
        P = np.vstack([q_start, P])
    if np.abs(P[-1] - q_goal).max() > 1e-9:
        P = np.vstack([P, q_goal])
    P[0], P[-1] = q_start, q_goal
    return P


def _straight_if_valid(seed_path, seed, s: MotionSettings, timed_check, res) -> np.ndarray | None:
    """A collision-free straight line is already the optimum of the smoothness cost: keep it, as
    a straight-line-first planner does, instead of paying for the optimiser's distance queries."""
    if seed_path is not None or not s.straight_shortcut or not timed_check(seed):
        return None
    res.source, res.optimizer_success = "straight", True
    res.notes.append("straight line valid: optimiser skipped")
    return seed


def plan_segment(
    model: CollisionModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    seed_path: np.ndarray | None = None,
    settings: MotionSettings | None = None,
    rng_seed: int = 0,
    vmax: np.ndarray | float | None = None,
    amax: np.ndarray | float | None = None,
) -> SegmentResult:
    """Plan, validate and retime the move q_start → q_goal.

    full: optimiser from the seed (the given polyline, else the straight line); if it fails, BIT*
    (seeded with `rng_seed`) and the optimiser from its simplified path, or that path itself if
    the optimiser fails on it. The optimiser (distances, its dense checks) and BIT* work on
    `model.fast_checker` if the model has one (the world's compiled geometry); the trajectory
    returned is validated densely with `model.are_valid`.
    Then TOPP-RA; if its spline leaves the validated corridor, the simple retimer on the
    validated polyline. fast: the seed if it is valid, else a short BIT*,
    retimed with the simple retimer. An invalid start or goal fails at once.
    """
    t0 = time.perf_counter()
    s = settings or MotionSettings()
    q_start = np.asarray(q_start, float).ravel()
    q_goal = np.asarray(q_goal, float).ravel()
    dof = int(model.dof)
    if q_start.shape != (dof,) or q_goal.shape != (dof,):
        raise ValueError(f"q_start/q_goal must have {dof} joints")
    vlim, alim = _joint_limits(model, s, vmax, amax)
    res = SegmentResult(False, np.zeros(0), np.zeros((0, dof)), np.zeros((0, dof)), 0.0)
    res_m = s.validation_resolution

    def finish(reason: str | None = None) -> SegmentResult:
        res.failure_reason = reason
        res.planning_time_s = time.perf_counter() - t0
        return res

    def timed_check(Q: np.ndarray, checker: CollisionModel | None = None) -> bool:
        tc = time.perf_counter()
        ok = check_path(checker or model, Q, res_m)
        res.validation_time_s += time.perf_counter() - tc
        return ok

    tc = time.perf_counter()
    ends = np.asarray(model.are_valid(np.vstack([q_start, q_goal])), bool)
    res.validation_time_s += time.perf_counter() - tc
    if not ends[0]:
        return finish("start_invalid")
    if not ends[1]:
        return finish("goal_invalid")
    seed = _seed_polyline(seed_path, q_start, q_goal)
    # distances, the optimiser's own dense checks and BIT*'s state checks: the model's compiled
    # geometry if it has one; the trajectory returned is always checked with `model.are_valid`
    fast = getattr(model, "fast_checker", None) or model

    def fallback(time_limit: float, simplify: str) -> np.ndarray | None:
        res.fallback_used = True
        fb = plan_bitstar(
            fast, q_start, q_goal, time_limit=time_limit, resolution=res_m,
            stop_at_first=s.fallback_stop_at_first, seed=rng_seed, simplify=simplify,
            box_margin=s.fallback_box_margin,
        )  # fmt: skip
        res.fallback_time_s += fb.time_s
        if not fb.success:
            res.notes.append(f"fallback: {fb.status}")
            return None
        return fb.path

    path: np.ndarray | None = None
    if s.mode == "fast":
        # fast mode validates with the compiled geometry when the model has one (conservative
        # against PyBullet, see tests/test_geometry.py), and falls back to compiled RRT-Connect
        res.validator = "geometry" if fast is not model else "model"
        if timed_check(seed, fast):
            path, res.source = seed, "seed"
        else:
            if isinstance(fast, GeometryModel):
                res.fallback_used = True
                rr = plan_rrt_connect(
                    fast, q_start, q_goal, np.random.default_rng(rng_seed), res_m,
                    max_samples=s.fast_fallback_samples, box_margin=s.fallback_box_margin,
                )  # fmt: skip
                res.fallback_time_s += rr.time_s
                fb_path = rr.path if rr.success else None
                if fb_path is None:
                    res.notes.append(f"fallback (rrt-connect): {rr.status}")
            else:
                fb_path = fallback(s.fast_fallback_time_limit, "shortcut")
            if fb_path is not None and timed_check(fb_path, fast):
                path, res.source = fb_path, "fallback"
        if path is None:
            return finish("seed_invalid_and_fallback_failed")
        tr = time.perf_counter()
        times, Q = retime_simple(path, vlim, alim, s.sample_rate)
        res.retime_time_s += time.perf_counter() - tr
        res.retimer = "simple"
    else:
        path = _straight_if_valid(seed_path, seed, s, timed_check, res)
        path_checked = path is not None  # by `model` itself, densely
        if path is None:
            tos = s.trajopt()
            interior = seed[1:-1] if len(seed) > 2 else None
            opt = optimize(fast, q_start, q_goal, seed=interior, settings=tos)
            res.optimizer_time_s += opt.time_s
            res.optimizer_iterations += opt.iterations
            if opt.success and opt.densely_validated:
                path, res.source, res.optimizer_success = opt.waypoints, "optimizer", True
            else:
                res.notes.append(f"optimizer: {opt.status}")
                fb_path = fallback(s.fallback_time_limit, s.fallback_simplify)
                if fb_path is not None:
                    opt2 = optimize(fast, q_start, q_goal, seed=fb_path[1:-1], settings=tos)
                    res.optimizer_time_s += opt2.time_s
                    res.optimizer_iterations += opt2.iterations
                    if opt2.success and opt2.densely_validated:
                        path, res.source = opt2.waypoints, "fallback+optimizer"
                    else:
                        res.notes.append(f"optimizer on fallback path: {opt2.status}")
                        if timed_check(fb_path):
                            path, res.source = fb_path, "fallback"
                            path_checked = True
        if path is None:
            return finish("optimizer_and_fallback_failed")
        tr = time.perf_counter()
        timed = retime_toppra(path, vlim, alim, s.sample_rate, s.toppra_gridpoints)
        res.retime_time_s += time.perf_counter() - tr
        if timed is not None and timed_check(timed[1]):
            times, Q = timed
            res.retimer = "toppra"
        else:
            res.notes.append("toppra failed" if timed is None else "toppra spline left the path")
            if not path_checked and not (fast is model or timed_check(path)):
                return finish("validation_failed")
            tr = time.perf_counter()
            times, Q = retime_simple(path, vlim, alim, s.sample_rate)
            res.retime_time_s += time.perf_counter() - tr
            res.retimer = "simple"
    # The simple retimer's samples lie on `path`, which was checked densely above.
    res.success = res.validated = True
    res.times, res.Q, res.waypoints = times, Q, path
    res.exec_time_s = float(times[-1])
    res.max_jerk = max_jerk(times, Q)
    res.path_length = path_length(Q)
    return finish(None)
