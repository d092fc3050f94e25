"""Fallback planner: OMPL's BIT* in the joint box, then OMPL's path simplifier.

State validity calls `model.are_valid` on one state; edges are checked by a motion validator that
densifies the edge (no joint gap above `resolution`) and checks all its points in one batched
`are_valid` call, so OMPL's own fraction-of-extent resolution is not used.

Determinism: OMPL draws every seed from one process-wide generator; `plan_bitstar` re-seeds it
(`ompl.util.RNG.setSeed`) before building the planner and simplifier, so with
`stop_at_first=True` the same inputs and seed give the same path, provided a solution is found
before the time limit and the model is deterministic. With `stop_at_first=False` BIT* keeps
improving until the wall-clock limit, so the number of batches (hence the path) depends on
machine speed and load, and so does any run that hits the time limit. `max_checks` replaces the
wall clock by a work budget (collision-checked states, counted in the validity checker and the
motion validator): a run that spends it stops at the same point of the search on any machine.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from hap_gym.motion.model import CollisionModel
from hap_gym.motion.trajopt import densify


@dataclass
class FallbackResult:
    """BIT* outcome: `path` (K, dof) from start to goal after simplification (empty on failure)."""

    success: bool
    path: np.ndarray
    time_s: float
    plan_time_s: float
    simplify_time_s: float
    status: str
    raw_vertices: int
    checks: int = 0  # states collision-checked by BIT* and the simplifier


def _ompl():
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    return ob, og, ou


def _seed_ompl(ou, seed: int) -> None:
    """Re-seed OMPL's global seed generator (OMPL logs an error when it was used before; muted)."""
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_NONE)
    try:
        ou.RNG.setSeed(int(seed) % 2_147_483_646 + 1)
    finally:
        ou.setLogLevel(level)


def plan_bitstar(
    model: CollisionModel,
    q_start: np.ndarray,
    q_goal: np.ndarray,
    time_limit: float = 2.0,
    resolution: float = 0.02,
    stop_at_first: bool = True,
    seed: int = 0,
    simplify: str = "shortcut",
    simplify_time: float = 0.25,
    box_margin: float | None = None,
    max_checks: int | None = None,
) -> FallbackResult:
    """Plan from q_start to q_goal with BIT* (path-length objective) within `time_limit` seconds.

    `simplify`: "shortcut" (default) reduces vertices and shortcuts with OMPL's PathSimplifier: a
    few milliseconds, few vertices, no time limit involved (deterministic). "max" runs the full
    `PathSimplifier.simplify` (adds B-spline smoothing) until it stops improving or `simplify_time`
    runs out (not deterministic if the time runs out). "none" keeps the raw BIT* path. Every
    simplifier step is collision-checked by the same motion validator.

    `box_margin` (rad): if set, plan in the joint box spanned by start and goal, widened by this
    margin on each side (and cut to the limits) instead of the full limits. With ±2π limits the
    full box is mostly volume no useful path visits, where BIT*'s uniform batches are wasted.

    `max_checks`: if set, BIT* stops once it has collision-checked this many states (edge points
    included) instead of at `time_limit`, which is then not used: deterministic under any load.
    """
    if max_checks is not None and int(max_checks) < 1:
        raise ValueError(f"max_checks must be >= 1 or None, got {max_checks!r}")
    t0 = time.perf_counter()
    ob, og, ou = _ompl()
    q_start = np.asarray(q_start, float).ravel()
    q_goal = np.asarray(q_goal, float).ravel()
    dof = int(model.dof)
    lower = np.asarray(model.lower, float)
    upper = np.asarray(model.upper, float)
    if box_margin is not None:
        lower = np.maximum(lower, np.minimum(q_start, q_goal) - box_margin)
        upper = np.minimum(upper, np.maximum(q_start, q_goal) + box_margin)

    checks = [0]  # states collision-checked by BIT* (the work budget's counter)

    def empty(status: str, plan_t: float = 0.0, n_raw: int = 0) -> FallbackResult:
        return FallbackResult(
            False, np.zeros((0, dof)), time.perf_counter() - t0, plan_t, 0.0, status, n_raw,
            checks[0],
        )  # fmt: skip

    ends_ok = np.asarray(model.are_valid(np.vstack([q_start, q_goal])), bool)
    if not ends_ok[0]:
        return empty("invalid_start")
    if not ends_ok[1]:
        return empty("invalid_goal")

    _seed_ompl(ou, seed)
    level = ou.getLogLevel()
    ou.setLogLevel(ou.LOG_ERROR)
    space = ob.RealVectorStateSpace(dof)
    bounds = ob.RealVectorBounds(dof)
    for i in range(dof):
        bounds.setLow(i, float(lower[i]))
        bounds.setHigh(i, float(upper[i]))
    space.setBounds(bounds)
    si = ob.SpaceInformation(space)

    def to_np(state) -> np.ndarray:
        return np.array(state[0:dof], dtype=float)

    def is_valid(state) -> bool:
        checks[0] += 1
        return bool(model.are_valid(to_np(state)[None])[0])

    class BatchMotionValidator(ob.MotionValidator):
        """Edge check: all densified points in one `are_valid` call (the end state included)."""

        def checkMotion(self, s1, s2) -> bool:  # noqa: N802 (OMPL's name)
            pts = densify(np.vstack([to_np(s1), to_np(s2)]), resolution)[1:]
            checks[0] += len(pts)
            return bool(np.all(model.are_valid(pts)))

    si.setStateValidityChecker(is_valid)
    validator = BatchMotionValidator(si)
    si.setMotionValidator(validator)
    si.setup()

    def state(q: np.ndarray):
        st = space.allocState()
        for i in range(dof):
            st[i] = float(q[i])
        return st

    pdef = ob.ProblemDefinition(si)
    pdef.setStartAndGoalStates(state(q_start), state(q_goal))
    pdef.setOptimizationObjective(ob.PathLengthOptimizationObjective(si))
    planner = og.BITstar(si)
    planner.setStopOnSolnImprovement(bool(stop_at_first))
    planner.setProblemDefinition(pdef)
    planner.setup()
    if max_checks is None:
        remaining = max(0.0, time_limit - (time.perf_counter() - t0))
        ptc = ob.timedPlannerTerminationCondition(remaining)
    else:
        budget = int(max_checks)
        ptc = ob.PlannerTerminationCondition(lambda: checks[0] >= budget)
    try:
        status = planner.solve(ptc)
        plan_t = time.perf_counter() - t0
        exact = status.getStatus() == ob.PlannerStatus.EXACT_SOLUTION
        if not exact or not pdef.hasExactSolution():
            return empty(status.asString().lower().replace(" ", "_"), plan_t)
        path = og.PathGeometric(pdef.getSolutionPath())
        n_raw = path.getStateCount()
        t1 = time.perf_counter()
        if simplify != "none":
            ps = og.PathSimplifier(si)
            if simplify == "max":
                ps.simplify(path, float(simplify_time))
            elif simplify == "shortcut":
                ps.reduceVertices(path)
                ps.partialShortcutPath(path)
                ps.reduceVertices(path)
            else:
                raise ValueError(f"unknown simplify mode {simplify!r}")
        simp_t = time.perf_counter() - t1
        Q = np.array([to_np(path.getState(i)) for i in range(path.getStateCount())])
    finally:
        ou.setLogLevel(level)
    Q[0], Q[-1] = q_start, q_goal
    return FallbackResult(
        True, Q, time.perf_counter() - t0, plan_t, simp_t, "exact_solution", n_raw, checks[0]
    )
