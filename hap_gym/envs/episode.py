"""An episode of the bookshelf env: its task set, candidate slots and what it has done so far
(the task half of the env, in panda-gym's split of a task and a robot).

`TaskSampler` draws an episode's unknown objects and tasks (uniform in the shelf cells, redrawn
while a task has no valid IK solution at any base pose) and lays its candidates out in fixed-shape
slots: a task's distinct valid configurations at every base pose (at most
`max_candidates // n_bases` per base), repeated cyclically up to `max_candidates`, so every slot
of a reachable task holds a valid configuration. `Episode` holds the result and the episode's
state; `problem()` is its view for planners and `metrics()` the paper's measures of it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from hap_gym.config.spec import EnvSpec
from hap_gym.scene.taskspace import sample_objects, sample_tasks, task_candidates
from hap_gym.scene.world import World
from hap_gym.sequencing.problem import DONE, FAILED, PENDING, Problem


@dataclass
class Episode:
    """Everything one episode owns (`TaskSampler.reset` builds it)."""

    poses: np.ndarray
    candidates: list[list[np.ndarray]]  # [base][task] distinct valid configurations
    slots: np.ndarray  # (max_tasks, C, dof) cyclically filled
    slot_base: np.ndarray  # (max_tasks, C) int
    slot_count: np.ndarray  # (max_tasks,) distinct candidates over all bases
    poses7: np.ndarray  # (max_tasks, 7) position + quaternion xyzw, zero padding
    status: np.ndarray
    ik_time_s: float
    candidates_cut: int
    resampled_tasks: int
    q: np.ndarray
    base: int
    segments: list[dict[str, Any]] = field(default_factory=list)
    steps: int = 0
    since_home: list[np.ndarray] = field(default_factory=list)  # executed paths since home

    @property
    def n_tasks(self) -> int:
        return len(self.poses)

    @property
    def pending(self) -> bool:
        """Is any task still pending?"""
        return bool((self.status == PENDING).any())

    def reset_info(self, objects: int) -> dict[str, Any]:
        """The reset-time fields of the env's reset info."""
        return {
            "ik_time_s": self.ik_time_s,
            "candidates_cut": self.candidates_cut,
            "resampled_tasks": self.resampled_tasks,
            "unreachable_tasks": [t for t in range(self.n_tasks) if self.slot_count[t] == 0],
            "objects": int(objects),
        }

    def problem(
        self, q_home: np.ndarray, home_base: int, vmax: np.ndarray, home_position: np.ndarray
    ) -> tuple[Problem, np.ndarray]:
        """The episode now as a sequencing problem over its pending tasks, and the env's task
        index of each of the problem's tasks: what a planner needs beyond the observation
        (every task's full candidate sets per base pose)."""
        pending = np.flatnonzero(self.status[: self.n_tasks] == PENDING)
        problem = Problem(
            poses=self.poses[pending],
            candidates=[[c[t] for t in pending] for c in self.candidates],
            q_home=np.asarray(q_home, dtype=float).copy(),
            q_start=self.q.copy(),
            base_start=self.base,
            home_base=int(home_base),
            ik_time_s=self.ik_time_s,
            vmax=vmax,
            home_position=home_position,
        )
        return problem, pending

    def metrics(self) -> dict[str, Any]:
        """The paper's metrics over the episode so far, from its segments."""
        segs = self.segments
        task_segs = [s for s in segs if s["task"] >= 0]
        ok = [s for s in segs if s["success"]]
        n = self.n_tasks
        done = int((self.status[:n] == DONE).sum())
        return {
            "tasks": n,
            "tasks_done": done,
            "tasks_failed": int((self.status[:n] == FAILED).sum()),
            "planning_success_rate": done / n if n else 0.0,
            "segments": len(segs),
            "failed_segments": sum(not s["success"] for s in segs),
            "task_segments": len(task_segs),
            "motion_planning_time_s": float(sum(s["planning_time_s"] for s in segs)),
            "exec_time_s": float(sum(s["exec_time_s"] for s in ok)),
            "exec_time_per_task_s": float(np.mean([s["exec_time_s"] for s in ok])) if ok else 0.0,
            "max_jerk": [float(s["max_jerk"]) for s in ok],
            "max_jerk_toppra": [float(s["max_jerk_toppra"]) for s in ok],
            "exec_time_vmax_per_task_s": (
                float(np.mean([s["exec_time_vmax_s"] for s in ok])) if ok else 0.0
            ),
            "fallback_segments": sum(bool(s["fallback_used"]) for s in segs),
            "base_moves": sum(
                1 for a, b in zip(segs[:-1], segs[1:], strict=False) if a["base"] != b["base"]
            ),
            "ik_time_s": self.ik_time_s,
        }


class TaskSampler:
    """Draws episodes in `world` for an env spec: objects, reachable tasks, candidate slots."""

    def __init__(
        self,
        world: World,
        spec: EnvSpec,
        max_tasks: int,
        max_candidates: int,
        q_home: np.ndarray,
        objects: bool = True,
    ) -> None:
        self.world, self.spec = world, spec
        self.max_tasks, self.max_candidates = int(max_tasks), int(max_candidates)
        self.n_bases = len(spec.base.poses)
        self.q_home = np.asarray(q_home, dtype=float)
        self.with_objects = bool(objects)

    def reset(
        self,
        n: int,
        rng: np.random.Generator,
        poses: np.ndarray | None = None,
        objects: list | None = None,
    ) -> Episode:
        """A new episode of n tasks: the world at its home base with the episode's objects
        (sampled unless given), the tasks (sampled, or `poses` (n, 4, 4) as given: an
        unreachable one is then failed from the start and reported in the reset info)."""
        spec = self.spec
        if objects is None:
            objects = sample_objects(spec, rng) if self.with_objects else []
        self.world.set_base(spec.base.home_index)
        self.world.set_objects(objects)
        if poses is not None:
            poses = np.asarray(poses, dtype=float)
            if poses.shape != (n, 4, 4):
                raise ValueError(f"options['poses'] must have shape ({n}, 4, 4), got {poses.shape}")
            cands, ik_time, cut = self.candidates(poses)
            resampled = 0
        else:
            poses, cands, ik_time, cut, resampled = self._sample_reachable(n, rng)
        return self._episode(poses, cands, ik_time, cut, resampled)

    def candidates(self, poses: np.ndarray):
        """Every pose's valid IK solutions per base pose (capped per base), the IK time and how
        many solutions the cap cut."""
        per_base = max(1, self.max_candidates // self.n_bases)
        return task_candidates(self.world, poses, cap=per_base)

    def _sample_reachable(self, n: int, rng: np.random.Generator, max_rounds: int = 50):
        """Sample n tasks; tasks with no valid candidate at any base are redrawn (and counted)."""
        poses = sample_tasks(self.spec, n, rng)
        cands, ik_time, cut = self.candidates(poses)
        resampled = 0
        for _ in range(max_rounds):
            bad = [t for t in range(n) if not any(len(c[t]) for c in cands)]
            if not bad:
                return poses, cands, ik_time, cut, resampled
            resampled += len(bad)
            new = sample_tasks(self.spec, len(bad), rng)
            nc, dt, ncut = self.candidates(new)
            ik_time += dt
            cut += ncut
            for i, t in enumerate(bad):
                poses[t] = new[i]
                for b in range(self.n_bases):
                    cands[b][t] = nc[b][i]
        raise RuntimeError(f"{self.spec.source}: could not sample {n} reachable tasks")

    def _episode(self, poses, cands, ik_time, cut, resampled) -> Episode:
        """The episode's slots: each task's candidates over all bases, repeated cyclically."""
        T, C = self.max_tasks, self.max_candidates
        d = len(self.q_home)
        n = len(poses)
        slots = np.zeros((T, C, d))
        slot_base = np.zeros((T, C), dtype=np.int64)
        count = np.zeros(T)
        status = np.zeros(T, dtype=np.int64)
        status[:n] = PENDING
        for t in range(n):
            allc = [c[t] for c in cands]
            Q = np.concatenate(allc)
            B = np.concatenate([np.full(len(c), b) for b, c in enumerate(allc)])
            count[t] = len(Q)
            if len(Q) == 0:
                status[t] = FAILED  # only with given poses: unreachable, reported in info
                continue
            idx = np.arange(C) % len(Q)
            slots[t], slot_base[t] = Q[idx], B[idx]
        poses7 = np.zeros((T, 7))
        poses7[:n, :3] = poses[:, :3, 3]
        poses7[:n, 3:] = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
        return Episode(
            poses, cands, slots, slot_base, count, poses7, status, ik_time, cut, resampled,
            self.q_home.copy(), self.spec.base.home_index,
        )  # fmt: skip
