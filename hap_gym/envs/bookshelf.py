"""Gymnasium environment: a robot arm visiting a random task set on a PyBullet bookshelf.

Each episode samples tasks uniformly over the shelf cells and unknown objects on the boards, and
puts the robot at home (`envs.episode`). An action chooses the next task (or home) and one of its
candidate configurations, and may carry seed waypoints for the motion pipeline (`envs.actions`);
`step` plans and executes the move (`motion.pipeline.SegmentPlanner`). The reward is minus the
move's execution time, minus `failure_penalty` if the move failed (the task is then marked failed
and the robot stays). The episode terminates when no task is pending and the robot is back home.

Spaces (all fixed-shape, padded to `max_tasks` tasks and `max_candidates` candidates per task):

- action: Dict(task: Discrete(max_tasks + 1) — index `max_tasks` means "go home" —,
  candidate: Discrete(max_candidates), seed: Box(max_seed_waypoints, dof) interior waypoints,
  seed_length: Discrete(max_seed_waypoints + 1) — how many of them are used; 0 = straight line).
- observation: Dict(q, base (x, y, z, yaw), at_home, task_poses (max_tasks, 7) position +
  quaternion xyzw, task_status (0 padding, 1 pending, 2 done, 3 failed), pending, candidates
  (max_tasks, max_candidates, dof), candidate_mask, candidate_base, candidate_count).

Invalid actions (`invalid_action`, a constructor argument, also a `gym.make` / `gym.make_vec`
keyword): a malformed action (`envs.actions`: wrong keys, shapes or types) is a `ValueError` in
every mode. A well-formed one whose `task`, `candidate` or `seed_length` is out of range or
masked (`envs.actions.InvalidChoice`) is handled by the policy:

- "raise": a `ValueError` naming the field; nothing changes.
- "penalise": nothing changes (the same observation), the reward is `-failure_penalty`,
  `info["invalid_action"]` holds the error's text and no `segment` is reported (no move was
  planned); the step counts towards truncation, so any loop ends.
- "resample": the action is replaced by a valid one drawn with the env's own generator (task
  uniform among the valid ones, home included, then a valid candidate; a straight line, no seed)
  and the step happens; `info["invalid_action"]` holds the error's text and
  `info["resampled_action"]` the `{task, candidate}` taken.
- "auto" (the default): "raise" for an action given to the env, "penalise" for one that comes
  from a Gymnasium vector env's batch (`gym.make_vec(..., vectorization_mode="sync" | "async")`
  or any `SyncVectorEnv` / `AsyncVectorEnv`). Gymnasium makes each sub-env with `gym.make(id,
  **kwargs)`, the same call as a single env, and a spec's `vector_entry_point` is used only
  when no mode is given, so neither the kwargs nor the entry point can tell; but the parent
  splits every batched action with `gymnasium.vector.utils.iterate` on its batched action
  space, and `envs.actions` registers both for this env's space, so each sub-env receives a
  `VectorAction` (a dict). The parent's batched space cannot know the workers' masks, so its
  `sample()` draws masked choices; "penalise" keeps every transition the consequence of the
  action chosen (what a learner needs; Gymnasium's Taxi treats illegal actions the same way)
  and never kills the run. SB3's vector envs pass plain actions: "raise" (MaskablePPO takes
  only valid ones, so an error there is a bug).

A candidate at another base than the current one can be chosen only at home: the mobile base
moves only there. Masks (`action_masks()`, also `obs["candidate_mask"]`) forbid exactly the
invalid choices; the action space (which holds no env reference, so it pickles) gets a copy of
them after every reset and step and its `sample()` draws from it, so random agents and
`check_env` act validly. `motion_settings` (a constructor argument) replaces fields of the env
file's `motion:` section for this env's planner, validated as the file is (`motion_spec`; e.g.
`{"fallback_max_checks": N}`, full mode's BIT* on a work budget so a run repeats bit for bit).
A home action without a seed is seeded with the validated way back (the
reverse of the moves since home).

info: `base_index` and `task_status` every step; at reset also `ik_time_s`, `candidates_cut`,
`resampled_tasks`, `unreachable_tasks`, `objects`; after a step `segment` (a dict of scalars:
task, base, success, planning/exec times, max_jerk, fallback_used, `failure` ("" when the move
succeeded, else its cause), ...); at the episode's end `metrics` (`episode_metrics()`, the paper's
measures). `info["episode"]` is left to Monitor / RecordEpisodeStatistics. The executed trajectory,
whose length varies, is not in `info` but in the property `last_trajectory`.

Public attributes (`PUBLIC_API`): what an agent, a wrapper or a viewer may read. `view` is the
typed view a viewer draws from (`envs.view.SceneView`). `render()` returns the camera image for
"rgb_array"; "human" is `hap_gym.viz.live.LiveViewer`, a wrapper that streams every reset and step
to a Rerun viewer (`gym.make(..., render_mode="human")` applies it; this env never imports viz).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hap_gym.config.motion import with_motion_settings
from hap_gym.config.spec import EnvSpec, load_env_spec
from hap_gym.envs.actions import (
    InvalidChoice,
    VectorAction,
    action_masks,
    action_space,
    parse_action,
    valid_choice,
)
from hap_gym.envs.episode import Episode, TaskSampler
from hap_gym.envs.view import SceneView
from hap_gym.hap.decomposition import Decomposition
from hap_gym.hap.offline import run_decomposition
from hap_gym.motion.pipeline import SegmentPlanner, SegmentResult
from hap_gym.scene.world import World
from hap_gym.sequencing.problem import DONE, FAILED, PENDING, Problem

#: the `invalid_action` policies (see the module docstring)
INVALID_ACTION_POLICIES = ("auto", "raise", "penalise", "resample")

#: what an agent, a wrapper or a viewer may read of the env (`tests/test_layout.py` holds viz to
#: it); everything else is the env's own
PUBLIC_API = (
    "action_space", "observation_space", "render_mode", "metadata", "spec", "np_random",
    "env_spec", "motion_mode", "motion_spec", "max_tasks", "max_candidates",
    "max_seed_waypoints", "dof", "n_bases", "q_home", "num_tasks", "n_tasks", "at_home",
    "decomposition", "planner", "view",
    "failure_penalty", "invalid_action", "max_steps", "action_masks", "problem",
    "episode_metrics", "last_trajectory", "reset", "step", "render", "close", "unwrapped",
)  # fmt: skip


class BookshelfEnv(gym.Env):
    """A bookshelf task-sequencing episode for one robot (see the module docstring)."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(
        self,
        env: str | EnvSpec = "bookshelf-ur5",
        num_tasks: int | None = None,
        max_tasks: int | None = None,
        motion: str = "full",
        render_mode: str | None = None,
        max_candidates: int | None = None,
        max_seed_waypoints: int = 32,
        failure_penalty: float = 5.0,
        decomposition: Decomposition | None = None,
        objects: bool = True,
        invalid_action: str = "auto",
        motion_settings: Mapping[str, Any] | None = None,
    ) -> None:
        if invalid_action not in INVALID_ACTION_POLICIES:
            raise ValueError(
                f"invalid_action must be one of {', '.join(map(repr, INVALID_ACTION_POLICIES))}"
                f", got {invalid_action!r}"
            )
        #: how a masked or out-of-range choice is handled (`INVALID_ACTION_POLICIES`)
        self.invalid_action = invalid_action
        self.env_spec = env if isinstance(env, EnvSpec) else load_env_spec(env)
        spec = self.env_spec
        bound, src = spec.tasks.max_tasks, spec.source or spec.name  # the spec caps the count
        if max_tasks is not None and not 1 <= max_tasks <= bound:
            raise ValueError(
                f"max_tasks must be in 1..{bound} (tasks.max_tasks of {src}), got {max_tasks}"
            )
        limit = bound if max_tasks is None else max_tasks
        self.num_tasks = int(num_tasks if num_tasks is not None else spec.tasks.default_tasks)
        if not 1 <= self.num_tasks <= limit:
            where = "max_tasks" if max_tasks is not None else f"tasks.max_tasks of {src}"
            raise ValueError(f"num_tasks must be in 1..{limit} ({where}), got {self.num_tasks}")
        self.max_tasks = int(max_tasks if max_tasks is not None else self.num_tasks)
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        self.failure_penalty = float(failure_penalty)
        #: the planner's motion settings: the env file's `motion:` with `motion_settings` over it
        self.motion_spec = with_motion_settings(spec.motion, motion_settings)
        self._world = World(spec)
        robot = self._world.robot
        self.planner = SegmentPlanner(self._world, self.motion_spec, motion)  # checks `motion`
        self.motion_mode = motion
        self.planner.warm_up()
        self.dof = robot.dof
        self.n_bases = len(spec.base.poses)
        self.max_candidates = int(max_candidates or spec.tasks.max_candidates)
        if self.max_candidates < self.n_bases:
            raise ValueError(f"max_candidates must be >= the number of base poses ({self.n_bases})")
        self.max_seed_waypoints = int(max_seed_waypoints)
        if decomposition is None:
            decomposition, _ = run_decomposition(spec)
        self.decomposition = decomposition
        self.q_home = np.asarray(decomposition.home, dtype=float).copy()
        if not np.isfinite(self.q_home).all():
            self.q_home = self._world.home_solutions[0].copy()
        # the world stands at the home base pose here (World sets it on construction)
        self._home_position = robot.fk(self.q_home)[:3, 3].copy()
        self._tasks = TaskSampler(
            self._world, spec, self.max_tasks, self.max_candidates, self.q_home, objects
        )
        self.view = SceneView(
            spec=spec,
            robot=robot,
            link_names=tuple(self._world.link_names[j] for j in sorted(self._world.link_names)),
            subspace_sizes=tuple(
                len(decomposition.mapped(k)) for k in range(decomposition.n_subspaces)
            ),
            subspace_reachable=tuple(bool(r) for r in decomposition.subspace_reachable),
            q_home=self.q_home.copy(),
            objects=lambda: list(self._world.objects),
        )
        lo, hi = robot.lower, robot.upper
        T, C, d = self.max_tasks, self.max_candidates, self.dof
        self.action_space = action_space(T, C, self.max_seed_waypoints, lo, hi)
        big = 100.0  # metres: poses and base positions are bounded by the scene
        self.observation_space = spaces.Dict(
            {
                "q": spaces.Box(lo, hi, dtype=np.float64),
                "base": spaces.Box(-big, big, (4,), dtype=np.float64),
                "at_home": spaces.MultiBinary(1),
                "task_poses": spaces.Box(-big, big, (T, 7), dtype=np.float64),
                "task_status": spaces.MultiDiscrete(np.full(T, 4)),
                "pending": spaces.MultiBinary(T),
                "candidates": spaces.Box(
                    np.broadcast_to(lo, (T, C, d)).copy(),
                    np.broadcast_to(hi, (T, C, d)).copy(),
                    dtype=np.float64,
                ),
                "candidate_mask": spaces.MultiBinary((T, C)),
                "candidate_base": spaces.MultiDiscrete(np.full((T, C), self.n_bases)),
                "candidate_count": spaces.Box(0, C * self.n_bases, (T,), dtype=np.float64),
            }
        )
        self.ep: Episode | None = None
        self._last_trajectory: dict[str, Any] | None = None

    @property
    def world(self) -> World:
        """The PyBullet world this env owns (for tests and benchmarks; viewers read `view`)."""
        return self._world

    # --- episode --------------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        """New task set and objects from the env's seeded generator; robot at home.

        options: `poses` (num_tasks, 4, 4) to give the tasks, `objects` (list of UnknownObject)
        to give the scene, `num_tasks` to change the task count (≤ max_tasks)."""
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"poses", "objects", "num_tasks"}
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown)}")
        n = int(options.get("num_tasks", self.num_tasks))
        if not 1 <= n <= self.max_tasks:
            raise ValueError(f"options['num_tasks'] must be in 1..{self.max_tasks}, got {n}")
        self.ep = self._tasks.reset(
            n, self.np_random, poses=options.get("poses"), objects=options.get("objects")
        )
        self._last_trajectory = None
        info = self._info()
        info.update(self.ep.reset_info(len(self._world.objects)))
        return self._obs(), info

    @property
    def n_tasks(self) -> int:
        return 0 if self.ep is None else self.ep.n_tasks

    @property
    def at_home(self) -> bool:
        return self.ep is not None and bool(np.max(np.abs(self.ep.q - self.q_home)) < 1e-9)

    def action_masks(self) -> dict[str, np.ndarray]:
        """Valid choices now: `task` (max_tasks + 1,), last = home (always valid), and
        `candidate` (max_tasks, max_candidates)."""
        ep = self._require_episode()
        return action_masks(ep.status, ep.slot_count, ep.slot_base, ep.base, self.at_home)

    def problem(self) -> tuple[Problem, np.ndarray]:
        """The current episode as a sequencing problem over its pending tasks, and the env's
        task index of each of the problem's tasks. This is the public view a planner (HAP, the
        baselines) needs beyond `obs`: every task's full candidate sets per base pose."""
        ep = self._require_episode()
        home_base = self.env_spec.base.home_index
        return ep.problem(self.q_home, home_base, self.planner.limits.vmax, self._home_position)

    def _require_episode(self) -> Episode:
        if self.ep is None:
            raise RuntimeError("call reset() before step() or action_masks()")
        return self.ep

    def _parse(self, action: Any):
        ep = self._require_episode()
        return parse_action(
            action,
            self.action_masks(),
            ep.status,
            ep.slots,
            ep.slot_base,
            ep.base,
            self.q_home,
            self.max_seed_waypoints,
        )  # fmt: skip  (raises before anything changes)

    def _policy_for(self, action: Any) -> str:
        """The policy that handles `action` if its choice is invalid: the env's `invalid_action`,
        with "auto" resolved ("penalise" for a vector env's `VectorAction`, else "raise")."""
        if self.invalid_action != "auto":
            return self.invalid_action
        return "penalise" if isinstance(action, VectorAction) else "raise"

    def step(self, action: dict[str, Any]):
        ep = self._require_episode()
        extra: dict[str, Any] = {}
        try:
            move = self._parse(action)
        except InvalidChoice as e:
            policy = self._policy_for(action)
            if policy == "raise":
                raise
            if policy == "penalise":
                return self._penalised(str(e))
            task, cand = valid_choice(self.action_masks(), self.np_random)
            move = self._parse({"task": task, "candidate": cand, "seed_length": 0})
            taken = {"task": task, "candidate": cand}
            extra = {"invalid_action": str(e), "resampled_action": taken}
        task, goal, base, seed = move.task, move.goal, move.base, move.seed
        if base != ep.base:
            self._world.set_base(base)  # only reachable at home (masked otherwise)
            ep.base = base
        seed_kind = "agent" if seed is not None else "none"
        if seed is not None:
            seed_path = np.vstack([ep.q, seed, goal])
        elif task < 0 and ep.since_home:
            # home without a seed: back along the validated way the robot came
            seed_path = np.vstack(ep.since_home)[::-1]
            seed_kind = "return"
        else:
            seed_path = None
        res = self.planner.plan(ep.q, goal, seed_path, int(self.np_random.integers(2**31)))
        reward = 0.0
        if res.success:
            ep.q = goal.copy()
            ep.since_home = [] if task < 0 else [*ep.since_home, res.waypoints]
            reward -= float(res.exec_time_s)
            if task >= 0:
                ep.status[task] = DONE
        else:
            reward -= self.failure_penalty
            if task >= 0:
                ep.status[task] = FAILED
        ep.steps += 1
        seg = _segment_info(res, task, base, seed_path, seed_kind)
        seg.update(vars(res.measures))
        ep.segments.append(seg)
        terminated = not ep.pending and self.at_home
        truncated = not terminated and ep.steps >= self.max_steps
        self._last_trajectory = {"times": res.times, "Q": res.Q, "seed_path": seed_path}
        info = self._info()
        info["segment"] = seg
        info.update(extra)
        if terminated or truncated:
            info["metrics"] = self.episode_metrics()
        return self._obs(), reward, terminated, truncated, info

    def _penalised(self, why: str):
        """The "penalise" step: nothing moves, `-failure_penalty`, the step is counted."""
        ep = self._require_episode()
        ep.steps += 1
        terminated = not ep.pending and self.at_home
        truncated = not terminated and ep.steps >= self.max_steps
        self._last_trajectory = {
            "times": np.zeros(0),
            "Q": np.zeros((0, self.dof)),
            "seed_path": None,
        }
        info = self._info()
        info["invalid_action"] = why
        if terminated or truncated:
            info["metrics"] = self.episode_metrics()
        return self._obs(), -self.failure_penalty, terminated, truncated, info

    @property
    def max_steps(self) -> int:
        """Steps after which an episode is truncated (3 per task slot + 5)."""
        return 3 * self.max_tasks + 5

    def episode_metrics(self) -> dict[str, Any]:
        """The paper's metrics over the episode so far."""
        return self._require_episode().metrics()

    @property
    def last_trajectory(self) -> dict[str, np.ndarray | None] | None:
        """The last step's executed trajectory: `times` (N,) s, `Q` (N, dof) (both empty if the
        move failed) and `seed_path` (the seed given to the motion pipeline, start and goal
        included; None: a straight line). None before the first step of an episode. Kept out of
        `info` because its length varies from step to step (vector envs stack infos)."""
        return self._last_trajectory

    # --- observation and info -------------------------------------------------------------------
    def _obs(self) -> dict[str, np.ndarray]:
        """The observation (and the action space's copy of the masks, which it computes)."""
        ep = self._require_episode()
        masks = self.action_masks()
        self.action_space.set_masks(masks)
        x, y, z, yaw = self.env_spec.base.poses[ep.base]
        return {
            "q": ep.q.copy(),
            "base": np.array([x, y, z, yaw], dtype=np.float64),
            "at_home": np.array([int(self.at_home)], dtype=np.int8),
            "task_poses": ep.poses7.copy(),
            "task_status": ep.status.copy(),
            "pending": (ep.status == PENDING).astype(np.int8),
            "candidates": ep.slots.copy(),
            "candidate_mask": masks["candidate"].astype(np.int8),
            "candidate_base": ep.slot_base.copy(),
            "candidate_count": ep.slot_count.copy(),
        }

    def _info(self) -> dict[str, Any]:
        ep = self._require_episode()
        return {"base_index": ep.base, "task_status": ep.status[: self.n_tasks].copy()}

    def render(self):
        """The camera image ("rgb_array"); None otherwise ("human" streams through
        `hap_gym.viz.live.LiveViewer` during reset and step)."""
        if self.render_mode != "rgb_array":
            return None
        return self._world.camera_image()

    def close(self) -> None:
        self._world.close()


def _segment_info(
    res: SegmentResult, task: int, base: int, seed_path, seed_kind: str
) -> dict[str, Any]:
    """The step info's `segment`: the planned segment's scalars (the measures are added)."""
    return {
        "task": int(task),
        "base": int(base),
        "success": bool(res.success),
        "planning_time_s": float(res.planning_time_s),
        "optimizer_time_s": float(res.optimizer_time_s),
        "fallback_time_s": float(res.fallback_time_s),
        "fallback_used": bool(res.fallback_used),
        "optimizer_success": bool(res.optimizer_success),
        "exec_time_s": float(res.exec_time_s) if res.success else 0.0,
        "max_jerk_toppra": float(res.max_jerk) if res.success else float("nan"),
        "source": res.source,
        "path_length": float(res.path_length) if res.success else float("nan"),
        "seeded": seed_path is not None,
        "validated": bool(res.validated),
        "failure": "" if res.success else (res.failure_reason or "failed"),
        "seed_kind": seed_kind,
    }
