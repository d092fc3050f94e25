"""The sequencing problem and its answer, shared by every sequencer (HAP, baselines, greedy).

A sequencer gets a `Problem` (task poses, each task's candidate configurations per base pose, home,
the robot's current configuration and base) and returns a `Plan`: ordered steps, each a task (or
home) with its goal configuration, the base pose it is executed at, and a seed path for the motion
pipeline (None = straight line). Tasks without any candidate are listed as unreachable, never
dropped silently. The plan's `sequencing_time_s` includes the online IK time of the problem's
candidates (as in the paper), so all methods are timed the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

HOME = -1
# task status codes, as the env reports them in `obs["status"]`
PADDING, PENDING, DONE, FAILED = 0, 1, 2, 3


@dataclass
class Problem:
    """One task set. `candidates[b][t]` (n, dof): valid configurations of task t at base b."""

    poses: np.ndarray
    candidates: list[list[np.ndarray]]
    q_home: np.ndarray
    q_start: np.ndarray
    base_start: int = 0
    home_base: int = 0
    ik_time_s: float = 0.0
    vmax: np.ndarray | None = None
    home_position: np.ndarray | None = None

    @property
    def n_tasks(self) -> int:
        return len(self.poses)

    def reachable(self, t: int) -> bool:
        return any(len(c[t]) > 0 for c in self.candidates)


@dataclass
class Step:
    task: int  # task index, or HOME
    goal: np.ndarray
    base_index: int
    seed: np.ndarray | None = None  # (W, dof) path from the previous goal to this goal
    subspace: int = -1


@dataclass
class Plan:
    method: str
    steps: list[Step]
    unreachable: list[int]
    sequencing_time_s: float
    planning_time_s: float
    ik_time_s: float
    subspaces_used: int = 0
    info: dict[str, Any] = field(default_factory=dict)

    def tour_cost(self, q_start: np.ndarray) -> float:
        """Σ C-space (L2) length of every step's seed path (straight where there is none)."""
        total, q = 0.0, np.asarray(q_start, dtype=float)
        for s in self.steps:
            path = s.seed if s.seed is not None else np.vstack([q, s.goal])
            total += float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
            q = s.goal
        return total

    def task_order(self) -> list[int]:
        return [s.task for s in self.steps if s.task != HOME]


class Sequencer(Protocol):
    name: str

    def plan(self, problem: Problem) -> Plan: ...


def finish_plan(method: str, problem: Problem, steps, unreachable, t0: float, **kw) -> Plan:
    planning = time.perf_counter() - t0
    return Plan(
        method=method,
        steps=steps,
        unreachable=sorted(unreachable),
        sequencing_time_s=planning + problem.ik_time_s,
        planning_time_s=planning,
        ik_time_s=problem.ik_time_s,
        **kw,
    )


def home_step(problem: Problem, base: int) -> Step:
    return Step(HOME, problem.q_home.copy(), base)


def closest_candidate(problem: Problem, t: int, q_ref: np.ndarray) -> tuple[int, np.ndarray]:
    """Base and candidate of task t closest (L2) to q_ref, preferring the home base."""
    order = [problem.home_base] + [
        b for b in range(len(problem.candidates)) if b != problem.home_base
    ]
    for b in order:
        c = problem.candidates[b][t]
        if len(c):
            return b, c[int(np.argmin(np.linalg.norm(c - q_ref, axis=1)))].copy()
    raise ValueError(f"task {t} has no candidate")
