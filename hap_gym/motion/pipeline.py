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

from hap_gym.config.motion import MODES, MotionSpec
from hap_gym.motion.fallback import plan_bitstar
from hap_gym.motion.measure import paper_measure
from hap_gym.motion.model import (
    CollisionModel,
    CompiledModel,
    compiled,
    path_checker,
    planning_model,
)
from hap_gym.motion.rrt import plan_rrt_connect, repair, shortcut
from hap_gym.motion.rrt import warm_up as rrt_warm_up
from hap_gym.motion.timing import max_jerk, retime_simple
from hap_gym.motion.topp import retime_topp
from hap_gym.motion.trajopt import TrajOptResult, densify, optimize, path_length, resample_path


@dataclass(frozen=True)
class JointLimits:
    """The velocity and acceleration limits every part of a segment uses (rad/s, rad/s² per
    joint), resolved once (`resolve_limits`)."""

    vmax: np.ndarray
    amax: np.ndarray


def resolve_limits(
    model: CollisionModel, spec: MotionSpec, vmax: Any = None, amax: Any = None
) -> JointLimits:
    """The limits of a segment planner, each from the first source that gives it: an explicit
    argument, the spec's `velocity_limit` / `acceleration_limit` (an env file's override), then
    the model's `vmax` / `amax` (or `model.robot.vmax` / `amax`)."""
    dof = int(model.dof)
    out = []
    for arg, over, name in (
        (vmax, spec.velocity_limit, "vmax"),
        (amax, spec.acceleration_limit, "amax"),
    ):
        val = arg
        if val is None and over is not None:
            val = over
        if val is None:
            val = getattr(model, name, None)
        if val is None:
            val = getattr(getattr(model, "robot", None), name, None)
        if val is None:
            raise ValueError(f"no {name}: pass it, set the spec's limit, or give the model {name}")
        arr = np.broadcast_to(np.asarray(val, float), (dof,)).copy()
        arr.setflags(write=False)
        out.append(arr)
    return JointLimits(out[0], out[1])


@dataclass
class SegmentMeasures:
    """`SegmentPlanner.measure`: the paper's max jerk and execution time at the velocity limits
    (NaN and 0 for a failed segment), and the seed's validity and jerk (None without a seed)."""

    max_jerk: float = float("nan")
    exec_time_vmax_s: float = 0.0
    seed_valid: bool | None = None
    straight_valid: bool | None = None
    seed_max_jerk: float | None = None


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
    seed_free: bool | None = None  # fast mode: did the seed (or straight line) pass the check
    notes: list[str] = field(default_factory=list)
    measures: SegmentMeasures = field(default_factory=SegmentMeasures)
    timed_path: np.ndarray | None = None  # the waypoints timed and measured (fast: smoothed)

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
    if it is a `PathChecker` (the compiled geometry checks in one call, coarse to fine), else one
    batched `are_valid` call on `dense_checkpoints`."""
    checker = path_checker(model)
    if checker is not None:
        return bool(checker.path_free(Q, resolution))
    return bool(np.all(model.are_valid(dense_checkpoints(Q, resolution))))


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


@dataclass
class _Ledger:
    """What a segment's planning spent and noted so far (seconds); copied into the result."""

    optimizer_time_s: float = 0.0
    fallback_time_s: float = 0.0
    validation_time_s: float = 0.0
    retime_time_s: float = 0.0
    optimizer_iterations: int = 0
    fallback_used: bool = False
    optimizer_success: bool = False
    seed_free: bool | None = None
    notes: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class _Query:
    """One segment's inputs. `model` validates what is returned; `planner` (its fast checker,
    or the model itself) is what the optimiser and the fallbacks query; `seed` is the seed
    polyline from q_start to q_goal (`seeded`: it came from the caller, not the straight line)."""

    model: CollisionModel
    planner: CollisionModel
    q_start: np.ndarray
    q_goal: np.ndarray
    seed: np.ndarray
    seeded: bool
    settings: MotionSpec
    rng_seed: int


@dataclass(frozen=True)
class _Path:
    """A planner's accepted path before retiming; `checked`: densely checked with `model`."""

    waypoints: np.ndarray
    source: str
    checked: bool = False


def _checked(checker: CollisionModel, Q: np.ndarray, resolution: float, led: _Ledger) -> bool:
    """`check_path`, its time charged to validation."""
    tc = time.perf_counter()
    ok = check_path(checker, Q, resolution)
    led.validation_time_s += time.perf_counter() - tc
    return ok


def _bitstar(
    q: _Query, time_limit: float, simplify: str, led: _Ledger, max_checks: int | None = None
) -> np.ndarray | None:
    """BIT* on the planning model, seeded with the segment's rng seed, within `time_limit` s
    or, if given, `max_checks` collision-checked states; its path or None."""
    s = q.settings
    led.fallback_used = True
    fb = plan_bitstar(
        q.planner, q.q_start, q.q_goal, time_limit=time_limit,
        resolution=s.validation_resolution, stop_at_first=s.fallback_stop_at_first,
        seed=q.rng_seed, simplify=simplify, box_margin=s.fallback_box_margin,
        max_checks=max_checks,
    )  # fmt: skip
    led.fallback_time_s += fb.time_s
    if not fb.success:
        led.notes.append(f"fallback: {fb.status}")
        return None
    return fb.path


def _rrt_connect(q: _Query, model: CompiledModel, led: _Ledger) -> np.ndarray | None:
    """The compiled RRT-Connect of at most `fast_fallback_samples` samples; its path or None."""
    s = q.settings
    led.fallback_used = True
    rr = plan_rrt_connect(
        model, q.q_start, q.q_goal, np.random.default_rng(q.rng_seed), s.validation_resolution,
        max_samples=s.fast_fallback_samples, box_margin=s.fallback_box_margin,
    )  # fmt: skip
    led.fallback_time_s += rr.time_s
    if not rr.success:
        led.notes.append(f"fallback (rrt-connect): {rr.status}")
        return None
    return rr.path


def _optimised(q: _Query, interior: np.ndarray | None, led: _Ledger) -> TrajOptResult:
    """The optimiser on the planning model from the seed's interior waypoints."""
    opt = optimize(q.planner, q.q_start, q.q_goal, seed=interior, settings=q.settings)
    led.optimizer_time_s += opt.time_s
    led.optimizer_iterations += opt.iterations
    return opt


def _shortcut_seed(q: _Query, led: _Ledger) -> np.ndarray:
    """The seed shortcut on the planning model, as MoveIt and OMPL shortcut a path before they
    use it: greedily, then `shortcut_attempts` random partial shortcuts (`rrt.shortcut`), so a
    seed that goes around an obstacle keeps its side and is pulled taut around it; edges that
    are not free are kept as they are. Unseeded moves (the straight line) and
    `seed_shortcut: false` pass the seed through."""
    seed, s = q.seed, q.settings
    if not q.seeded or len(seed) <= 2 or not s.seed_shortcut:
        return seed
    tc = time.perf_counter()
    out = _shortened(q, seed)
    led.validation_time_s += time.perf_counter() - tc
    return out


def _shortened(q: _Query, path: np.ndarray) -> np.ndarray:
    """`path` shortcut on the planning model (compiled, or through its validity checks); the
    random draws come from the segment's rng seed."""
    s = q.settings
    rng = np.random.default_rng((q.rng_seed, 1))
    kernel = compiled(q.planner)
    if kernel is not None:
        out = shortcut(kernel, path, s.validation_resolution, rng, s.shortcut_attempts)
    else:
        out = _python_shortcut(q.planner, path, s.validation_resolution, rng, s.shortcut_attempts)
    out[0], out[-1] = q.q_start, q.q_goal
    return out


def _python_shortcut(
    model: CollisionModel, path: np.ndarray, res: float, rng: np.random.Generator, attempts: int
) -> np.ndarray:
    """`rrt.shortcut` for models without compiled geometry, through `check_path`: the greedy
    pass, then the random partial shortcuts, drawn as the compiled kernels draw them."""
    keep, i, n = [0], 0, len(path)
    while i < n - 1:
        j = n - 1
        while j > i + 1 and not check_path(model, path[[i, j]], res):
            j -= 1
        keep.append(j)
        i = j
    P = path[keep].copy()
    if len(P) <= 2:
        return P
    free = [check_path(model, P[[i, i + 1]], res) for i in range(len(P) - 1)]
    for _ in range(attempts):
        cum = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))]
        if cum[-1] <= 0.0:
            break
        a, b = sorted((rng.random() * cum[-1], rng.random() * cum[-1]))
        ka = max(min(int(np.searchsorted(cum, a, side="left")) - 1, len(P) - 2), 0)
        kb = max(min(int(np.searchsorted(cum, b, side="left")) - 1, len(P) - 2), 0)
        if kb <= ka or not (free[ka] and free[kb]):
            continue
        pa = P[ka] + (a - cum[ka]) / (cum[ka + 1] - cum[ka]) * (P[ka + 1] - P[ka])
        pb = P[kb] + (b - cum[kb]) / (cum[kb + 1] - cum[kb]) * (P[kb + 1] - P[kb])
        parts = (np.vstack([pa, pb]), np.vstack([P[ka], pa]), np.vstack([pb, P[kb + 1]]))
        if all(check_path(model, e, res) for e in parts):
            P = np.vstack([P[: ka + 1], pa, pb, P[kb + 1 :]])
            free = [*free[: ka + 1], True, *free[kb:]]
    return P


def _straight_free(q: _Query, checker: CollisionModel, led: _Ledger) -> bool:
    """Is the straight line between the segment's ends free on `checker` (if straight lines
    are tried first at all)?"""
    if not q.settings.straight_shortcut:
        return False
    return _checked(checker, q.seed[[0, -1]], q.settings.validation_resolution, led)


def _plan_fast(q: _Query, led: _Ledger) -> _Path | None:
    """Fast mode, the full mode's steps with cheap stand-ins for its optimiser and its BIT*: the
    straight line if the planning model finds it free (the compiled geometry, which is
    conservative against PyBullet: see tests/test_geometry.py); else the seed, shortcut as full
    mode shortcuts it, if it is free; else that path (or the straight line) repaired, each
    blocked edge bent through one via point (`rrt.repair`: the optimiser's local push out of
    collision); else the compiled RRT-Connect; a repaired or fallback path is pulled taut
    (`rrt.shortcut`, as the optimiser pulls full mode's) and checked. Models without compiled
    geometry skip the repair and fall back to a short BIT*."""
    s, res_m = q.settings, q.settings.validation_resolution
    if _straight_free(q, q.planner, led):
        led.seed_free = True if not q.seeded else None
        return _Path(q.seed[[0, -1]], "straight")
    seed = q.seed[[0, -1]]
    if q.seeded:
        seed = _shortcut_seed(q, led)
        if _checked(q.planner, seed, res_m, led):
            return _Path(seed, "seed")
    else:
        led.seed_free = False
    kernel = compiled(q.planner)
    if kernel is not None and s.fast_repair_tries > 0:
        tc = time.perf_counter()
        rng = np.random.default_rng((q.rng_seed, 2))
        fixed = repair(kernel, seed, res_m, rng, s.fast_repair_tries, s.fast_repair_via_points)
        if fixed is not None:
            fixed = _shortened(q, fixed)
        led.validation_time_s += time.perf_counter() - tc
        if fixed is not None and _checked(q.planner, fixed, res_m, led):
            return _Path(fixed, "repair")
        led.notes.append("repair: no detour")
    if kernel is not None:
        path = _rrt_connect(q, kernel, led)
    else:
        path = _bitstar(q, s.fast_fallback_time_limit, "shortcut", led)
    if path is not None and len(path) > 2:
        tc = time.perf_counter()
        path = _shortened(q, path)  # pulled taut, as the optimiser pulls full mode's paths
        led.fallback_time_s += time.perf_counter() - tc
    if path is not None and _checked(q.planner, path, res_m, led):
        return _Path(path, "fallback")
    return None


def _plan_full(q: _Query, led: _Ledger) -> _Path | None:
    """Full mode: a valid straight line as it is (if allowed: it is the optimum of the
    optimiser's smoothness cost in free space, so it is checked once instead of optimised to);
    else the optimiser from the seed, shortcut first; if it fails, BIT* and the optimiser from
    BIT*'s simplified path, or that path itself."""
    s, res_m = q.settings, q.settings.validation_resolution
    if _straight_free(q, q.model, led):
        led.optimizer_success = True
        led.notes.append("straight line valid: optimiser skipped")
        return _Path(q.seed[[0, -1]], "straight", checked=True)
    seed = _shortcut_seed(q, led)
    opt = _optimised(q, seed[1:-1] if len(seed) > 2 else None, led)
    if opt.success and opt.densely_validated:
        led.optimizer_success = True
        return _Path(opt.waypoints, "optimizer")
    led.notes.append(f"optimizer: {opt.status}")
    fb_path = _bitstar(q, s.fallback_time_limit, s.fallback_simplify, led, s.fallback_max_checks)
    if fb_path is None:
        return None
    opt = _optimised(q, fb_path[1:-1], led)
    if opt.success and opt.densely_validated:
        return _Path(opt.waypoints, "fallback+optimizer")
    led.notes.append(f"optimizer on fallback path: {opt.status}")
    if _checked(q.model, fb_path, res_m, led):
        return _Path(fb_path, "fallback", checked=True)
    return None


def _retimed_simple(
    path: np.ndarray, vlim: np.ndarray, alim: np.ndarray, rate: float, led: _Ledger
) -> tuple[np.ndarray, np.ndarray]:
    """The trapezoidal retimer; its samples lie on `path`."""
    tr = time.perf_counter()
    out = retime_simple(path, vlim, alim, rate)
    led.retime_time_s += time.perf_counter() - tr
    return out


def _retime_fast(
    q: _Query, path: _Path, vlim: np.ndarray, alim: np.ndarray, led: _Ledger
) -> tuple[np.ndarray, np.ndarray, str, np.ndarray | None, bool]:
    """TOPP-RA, the full mode's law. A straight line is timed as it is (its samples lie on it); a
    bent path as the optimiser would have left it (`_as_optimised`), and its samples are checked
    on the planning model: where they are not free (a taut path grazes what it goes around, where
    the optimiser keeps its clearance), the timing stands in for full mode's all the same, with
    the samples unchecked (`validated` False: the move's success rests on its checked path, the
    result's `waypoints`). The simple retimer only if TOPP-RA finds no parameterisation.
    Returns (times, Q, retimer, waypoints timed, samples checked)."""
    s = q.settings
    P = path.waypoints
    C = P if len(P) <= 2 else _as_optimised(P, s)
    tr = time.perf_counter()
    timed = retime_topp(C, vlim, alim, s.sample_rate, s.toppra_gridpoints)
    led.retime_time_s += time.perf_counter() - tr
    if timed is None:
        led.notes.append("toppra failed")
        return (*_retimed_simple(P, vlim, alim, s.sample_rate, led), "simple", None, True)
    checked = len(P) <= 2 or _checked(q.planner, timed[1], s.validation_resolution, led)
    if not checked:
        led.notes.append("timed curve not free: its samples are unchecked")
    return timed[0], timed[1], "toppra", C, checked


def _as_optimised(path: np.ndarray, s: MotionSpec) -> np.ndarray:
    """A bent fast-mode path as the optimiser would have left it, to be timed: evenly spaced
    waypoints (the optimiser's `n_waypoints`) smoothed by `fast_smoothing_passes` binomial
    passes, each a Jacobi step on the optimiser's smoothness cost (its obstacle term left out:
    `_retime_fast` checks the timed samples instead)."""
    P = resample_path(path, s.n_waypoints)
    for _ in range(s.fast_smoothing_passes):
        P[1:-1] = 0.25 * P[:-2] + 0.5 * P[1:-1] + 0.25 * P[2:]
    return P


def _retime_full(
    q: _Query, path: _Path, vlim: np.ndarray, alim: np.ndarray, led: _Ledger
) -> tuple[np.ndarray, np.ndarray, str] | None:
    """TOPP-RA if its samples pass the model's dense check; else the simple retimer on the path,
    once the path itself has passed it (None if it does not)."""
    s = q.settings
    tr = time.perf_counter()
    timed = retime_topp(path.waypoints, vlim, alim, s.sample_rate, s.toppra_gridpoints)
    led.retime_time_s += time.perf_counter() - tr
    if timed is not None and _checked(q.model, timed[1], s.validation_resolution, led):
        return timed[0], timed[1], "toppra"
    led.notes.append("toppra failed" if timed is None else "toppra spline left the path")
    if not path.checked and not (
        q.planner is q.model or _checked(q.model, path.waypoints, s.validation_resolution, led)
    ):
        return None
    times, Q = _retimed_simple(path.waypoints, vlim, alim, s.sample_rate, led)
    return times, Q, "simple"


class SegmentPlanner:
    """Plans, validates and retimes moves on one model with one spec, in one mode; the joint
    limits are resolved once, at construction (`resolve_limits`: an explicit `vmax`/`amax`,
    then the spec's `velocity_limit`/`acceleration_limit`, then the model's own), and every
    part of a segment (planning, retiming, the paper's measure) uses them.

    full (`_plan_full`): optimiser from the seed (the given polyline, else the straight line); if
    it fails, BIT* (seeded with the segment's `rng_seed`) and the optimiser from its simplified
    path, or that path itself if the optimiser fails on it. The optimiser (distances, its dense
    checks) and BIT* work on the model's `fast_checker` if it has one (the world's compiled
    geometry); the trajectory returned is validated densely with `model.are_valid`. Then TOPP-RA;
    if its spline leaves the validated corridor, the simple retimer on the validated polyline.
    fast (`_plan_fast`): the straight line, the shortcut seed, its repair, then a compiled
    RRT-Connect (or a short BIT* on models that are not compiled); bent paths are timed by TOPP-RA
    as the optimiser would have left them (`_retime_fast`).
    An invalid start or goal fails at once."""

    def __init__(
        self,
        model: CollisionModel,
        spec: MotionSpec | None = None,
        mode: str = "full",
        vmax: Any = None,
        amax: Any = None,
    ) -> None:
        if mode not in MODES:
            raise ValueError(f"motion mode must be one of {MODES}, not {mode!r}")
        self.model = model
        self.spec = spec if spec is not None else MotionSpec()
        self.mode = mode
        self.limits = resolve_limits(model, self.spec, vmax, amax)

    def warm_up(self) -> None:
        """Load (or compile) the compiled kernels a segment uses (TOPP-RA, the paper's measure,
        and on compiled models the checker, RRT-Connect, repair and shortcuts) now, so that no
        segment's planning time is charged for it."""
        vlim, alim = self.limits.vmax, self.limits.amax
        path = np.linspace(np.zeros(len(vlim)), np.full(len(vlim), 0.1), 3)
        retime_topp(path, vlim, alim, self.spec.sample_rate, self.spec.toppra_gridpoints)
        paper_measure(path, vlim, 4)
        kernel = compiled(planning_model(self.model))
        if kernel is not None:
            rrt_warm_up(kernel)

    def straight_free(self, q: np.ndarray, goals: np.ndarray) -> np.ndarray:
        """(B,) bool: is the straight line from `q` to each of `goals` (B, dof) free on the
        planning model at the validation resolution: the check a segment makes first
        (`straight_shortcut`), so True means that move, if planned now, is the straight line
        (full mode: zero jerk in the paper's measure). The ends are not checked: callers pass
        valid configurations (an env's candidates). One batched compiled call where the model
        has one (`segments_free`), else one `check_path` per goal."""
        goals = np.atleast_2d(np.asarray(goals, dtype=float))
        q = np.asarray(q, dtype=float).ravel()
        if goals.ndim != 2 or goals.shape[1] != q.size or q.size != int(self.model.dof):
            raise ValueError(
                f"straight_free: q must have {self.model.dof} joints and goals shape "
                f"(B, {self.model.dof}), got {q.shape} and {goals.shape}"
            )
        if len(goals) == 0:
            return np.zeros(0, dtype=bool)
        checker = planning_model(self.model)
        res = self.spec.validation_resolution
        batched = getattr(checker, "segments_free", None)
        if batched is not None:
            starts = np.broadcast_to(q, goals.shape)
            return np.asarray(batched(starts, goals, res), dtype=bool)
        return np.array([check_path(checker, np.vstack([q, g]), res) for g in goals], bool)

    def plan(
        self,
        q_start: np.ndarray,
        q_goal: np.ndarray,
        seed_path: np.ndarray | None = None,
        rng_seed: int = 0,
    ) -> SegmentResult:
        """Plan, validate and retime the move q_start → q_goal (see the class docstring); the
        result carries its `measures` (`measure`), computed after the planning time."""
        res = self._plan(q_start, q_goal, seed_path, rng_seed)
        res.measures = self.measure(res, seed_path, q_start, q_goal)
        return res

    def _plan(self, q_start, q_goal, seed_path, rng_seed) -> SegmentResult:
        t0 = time.perf_counter()
        model, s = self.model, self.spec
        q_start = np.asarray(q_start, float).ravel()
        q_goal = np.asarray(q_goal, float).ravel()
        dof = int(model.dof)
        if q_start.shape != (dof,) or q_goal.shape != (dof,):
            raise ValueError(f"q_start/q_goal must have {dof} joints")
        vlim, alim = self.limits.vmax, self.limits.amax
        led = _Ledger()
        tc = time.perf_counter()
        ends = np.asarray(model.are_valid(np.vstack([q_start, q_goal])), bool)
        led.validation_time_s += time.perf_counter() - tc
        if not ends.all():
            return _failed(t0, dof, led, "start_invalid" if not ends[0] else "goal_invalid")
        q = _Query(
            model, planning_model(model), q_start, q_goal,
            _seed_polyline(seed_path, q_start, q_goal), seed_path is not None, s, rng_seed,
        )  # fmt: skip
        if self.mode == "fast":
            validator = "geometry" if q.planner is not model else "model"
            path = _plan_fast(q, led)
            if path is None:
                return _failed(
                    t0, dof, led, "seed_invalid_and_fallback_failed", validator=validator
                )
            times, Q, retimer, timed_path, checked = _retime_fast(q, path, vlim, alim, led)
            return _succeeded(
                t0, led, path, validator, times, Q, retimer, timed_path, validated=checked
            )
        path = _plan_full(q, led)
        if path is None:
            return _failed(t0, dof, led, "optimizer_and_fallback_failed")
        timed = _retime_full(q, path, vlim, alim, led)
        if timed is None:
            return _failed(t0, dof, led, "validation_failed", path)
        return _succeeded(t0, led, path, "model", *timed)

    def measure(
        self, res: SegmentResult, seed_path: np.ndarray | None, q_start, q_goal
    ) -> SegmentMeasures:
        """The paper's measures of a planned segment's timed waypoints (`motion.measure`, on the
        optimiser's grid of `n_waypoints`, at this planner's velocity limits: full mode's are the
        optimiser's output, fast mode's the path as it was timed, evenly spaced and smoothed) and
        how its seed fared: whether the
        seed and the straight line between its ends are collision-free on the planning model at
        the validation resolution (fast mode checked the seed already: reused), and the seed's
        own paper-measure jerk."""
        vmax, n = self.limits.vmax, self.spec.n_waypoints
        out = SegmentMeasures()
        if res.success:
            m = paper_measure(res.timed_path, vmax, n)
            out.max_jerk, out.exec_time_vmax_s = m.max_jerk, m.exec_time_s
        if seed_path is not None:
            seed_path = _seed_polyline(
                seed_path, np.asarray(q_start, float).ravel(), np.asarray(q_goal, float).ravel()
            )
            checker = planning_model(self.model)
            res_m = self.spec.validation_resolution
            out.straight_valid = bool(check_path(checker, seed_path[[0, -1]], res_m))
            out.seed_valid = (
                res.seed_free
                if res.seed_free is not None
                else bool(check_path(checker, seed_path, res_m))
            )
            out.seed_max_jerk = paper_measure(seed_path, vmax, n).max_jerk
        return out


def plan_segment(
    model: CollisionModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    seed_path: np.ndarray | None = None,
    spec: MotionSpec | None = None,
    mode: str = "full",
    rng_seed: int = 0,
    vmax: np.ndarray | float | None = None,
    amax: np.ndarray | float | None = None,
) -> SegmentResult:
    """One segment with a `SegmentPlanner(model, spec, mode, vmax, amax)` (see it)."""
    return SegmentPlanner(model, spec, mode, vmax, amax).plan(q_start, q_goal, seed_path, rng_seed)


def _failed(
    t0: float, dof: int, led: _Ledger, reason: str, path: _Path | None = None,
    validator: str = "model",
) -> SegmentResult:  # fmt: skip
    """A failed segment: no trajectory; the source of a path that then failed validation."""
    empty = np.zeros((0, dof))
    return SegmentResult(
        False, np.zeros(0), empty, empty, time.perf_counter() - t0, validator=validator,
        source=path.source if path is not None else "", failure_reason=reason,
        **dataclasses.asdict(led),
    )  # fmt: skip


def _succeeded(
    t0: float, led: _Ledger, path: _Path, validator: str, times: np.ndarray, Q: np.ndarray,
    retimer: str, timed_path: np.ndarray | None = None, validated: bool = True,
) -> SegmentResult:  # fmt: skip
    """The accepted path retimed. In full mode every returned sample was checked densely:
    TOPP-RA's directly, the simple retimer's lie on the checked path. `timed_path`: the
    waypoints the retimer timed where they are not the path's own (fast mode)."""
    jerk, length = max_jerk(times, Q), path_length(Q)  # part of the planning time
    return SegmentResult(
        True, times, Q, path.waypoints, time.perf_counter() - t0, validator=validator,
        source=path.source, retimer=retimer, exec_time_s=float(times[-1]), max_jerk=jerk,
        path_length=length, validated=validated,
        timed_path=path.waypoints if timed_path is None else timed_path,
        **dataclasses.asdict(led),
    )  # fmt: skip
