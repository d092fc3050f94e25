"""Gymnasium environment: a robot arm visiting a random task set on a PyBullet bookshelf.

Each episode samples tasks uniformly over the shelf cells and unknown objects on the boards, and
puts the robot at home. An action chooses the next task (or home) and one of its candidate
configurations, and may carry seed waypoints for the motion pipeline; `step` plans and executes the
move. The reward is minus the move's execution time, minus `failure_penalty` if the move failed
(the task is then marked failed and the robot stays). The episode terminates when no task is
pending and the robot is back home.

Spaces (all fixed-shape, padded to `max_tasks` tasks and `max_candidates` candidates per task):

- action: Dict(task: Discrete(max_tasks + 1) — index `max_tasks` means "go home" —,
  candidate: Discrete(max_candidates), seed: Box(max_seed_waypoints, dof) interior waypoints,
  seed_length: Discrete(max_seed_waypoints + 1) — how many of them are used; 0 = straight line).
- observation: Dict(q, base (x, y, z, yaw), at_home, task_poses (max_tasks, 7) position +
  quaternion xyzw, task_status (0 padding, 1 pending, 2 done, 3 failed), pending, candidates
  (max_tasks, max_candidates, dof), candidate_mask, candidate_base, candidate_count).

Candidates of a task are its distinct valid IK solutions at every base pose (at most
`max_candidates // n_bases` per base, the cut reported in `info`), and the list is filled up to
`max_candidates` by repeating it cyclically, so every slot of a reachable task holds a valid
configuration. A candidate at another base than the current one can be chosen only at home: the
mobile base moves only there. Masks (`action_masks()`, also `obs["candidate_mask"]`) forbid
exactly the invalid choices; the action space (which holds no env reference, so it pickles) gets
a copy of them after every reset and step and its `sample()` draws from it, so random agents and
`check_env` act validly. A home action without a seed is seeded with the validated way back (the
reverse of the moves since home).

info: `base_index` and `task_status` every step; at reset also `ik_time_s`, `candidates_cut`,
`resampled_tasks`, `unreachable_tasks`, `objects`; after a step `segment` (a dict of scalars:
task, base, success, planning/exec times, max_jerk, fallback_used, `failure` ("" when the move
succeeded, else its cause), ...); at the episode's end `metrics` (`episode_metrics()`, the paper's
measures). `info["episode"]` is left to Monitor / RecordEpisodeStatistics. The executed trajectory,
whose length varies, is not in `info` but in the property `last_trajectory`.

Public attributes an agent may read: `max_tasks`, `max_candidates`, `max_seed_waypoints`, `dof`,
`n_bases`, `q_home` (the home configuration), `num_tasks`, `n_tasks`, `at_home`, and
`problem()` (the episode as a `sequencing.Problem`, for planners) and `task_subspaces()`.

`render()` returns the camera image for "rgb_array". "human" streams every reset and step to a
live Rerun viewer as they happen (the same entities as a trace, under `/<env name>`): a viewer is
spawned at the first reset, or `viewer=` gives a recording stream of your own (connected to a
running viewer, or saving to a file); `render()` then returns None, as Gymnasium specifies.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from scipy.spatial.transform import Rotation

from hap_gym.config.spec import EnvSpec, load_env_spec
from hap_gym.hap.offline import run_decomposition
from hap_gym.hap.roadmap import Decomposition
from hap_gym.hap.sequencer import HAPOnlineSettings, HAPSequencer
from hap_gym.motion.measure import paper_measure
from hap_gym.motion.model import planning_model
from hap_gym.motion.pipeline import MotionSettings, SegmentResult, check_path, plan_segment
from hap_gym.motion.rrt import warm_up as rrt_warm_up
from hap_gym.scene.taskspace import sample_objects, sample_tasks, task_candidates
from hap_gym.scene.world import World
from hap_gym.sequencing.problem import DONE, FAILED, PENDING, Problem


class MaskedDict(spaces.Dict):
    """The action space. It holds no reference to the env, so it pickles (vector envs send it
    between processes); the env gives it a copy of its `action_masks()` after every reset and
    step, and `sample()` draws a valid action from that copy. `sample(mask=env.action_masks())`
    draws from the given masks instead (e.g. from a vector env's `call("action_masks")`, whose
    batched space does not know them). Before the first reset `sample()` draws from the whole
    space, as `spaces.Dict` does."""

    def __init__(self, subspaces: dict[str, spaces.Space], seed=None) -> None:
        super().__init__(subspaces, seed=seed)
        self._masks: dict[str, np.ndarray] | None = None

    @property
    def masks(self) -> dict[str, np.ndarray] | None:
        """The copy of the env's masks that `sample()` draws from (None before a reset)."""
        return self._masks

    def set_masks(self, masks: dict[str, np.ndarray]) -> None:
        """The env's current `action_masks()` (copied), which `sample()` draws from."""
        self._masks = {k: np.array(v, dtype=bool) for k, v in masks.items()}

    def sample(self, mask: Any = None, probability: Any = None) -> dict[str, Any]:
        if probability is not None or (mask is not None and np.ndim(mask.get("candidate")) != 2):
            return super().sample(mask=mask, probability=probability)  # Gymnasium's per-key form
        masks = mask if mask is not None else self._masks
        if masks is None:
            return super().sample()
        rng = self.np_random
        task = int(rng.choice(np.flatnonzero(masks["task"])))
        n_tasks = self["task"].n - 1
        C = self["candidate"].n
        cand_mask = masks["candidate"][task] if task < n_tasks else np.ones(C, dtype=bool)
        W = self["seed_length"].n - 1
        return {
            "task": task,
            "candidate": int(rng.choice(np.flatnonzero(cand_mask))),
            "seed": self["seed"].sample(),
            "seed_length": int(rng.integers(0, W + 1)),
        }


@dataclass
class Episode:
    """Everything one episode owns (reset builds it)."""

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
        viewer: Any = None,
    ) -> None:
        self.spec_data = env if isinstance(env, EnvSpec) else load_env_spec(env)
        spec = self.spec_data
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
        if motion not in ("full", "fast"):
            raise ValueError(f"motion must be 'full' or 'fast', got {motion!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None")
        self.render_mode = render_mode
        if viewer is not None:
            import rerun as rr

            if render_mode != "human":
                raise ValueError("viewer= is the live stream of render_mode='human'; set that mode")
            if not isinstance(viewer, rr.RecordingStream):
                raise TypeError(
                    f"viewer must be a rerun.RecordingStream, got {type(viewer).__name__}"
                )
        self._viewer = viewer
        self._live: Any = None  # the human mode's EpisodeLogger, made at the first reset
        self.motion_mode = motion
        self.motion = MotionSettings.from_spec(spec.motion, motion)
        self.failure_penalty = float(failure_penalty)
        self.with_objects = objects
        self.world = World(spec)
        if motion == "fast":
            rrt_warm_up(self.world.fast_checker)
        self.robot = self.world.robot
        self.dof = self.robot.dof
        self.n_bases = len(spec.base.poses)
        self.max_candidates = int(max_candidates or spec.tasks.max_candidates)
        if self.max_candidates < self.n_bases:
            raise ValueError(f"max_candidates must be >= the number of base poses ({self.n_bases})")
        self.max_seed_waypoints = int(max_seed_waypoints)
        if decomposition is None:
            decomposition, _ = run_decomposition(spec)
        self.decomposition = decomposition
        self._matcher: HAPSequencer | None = None
        self.q_home = np.asarray(decomposition.home, dtype=float).copy()
        if not np.isfinite(self.q_home).all():
            self.q_home = self.world.home_solutions[0].copy()
        # the world stands at the home base pose here (World sets it on construction)
        self.home_position = self.robot.fk(self.q_home)[:3, 3].copy()
        lo, hi = self.robot.lower, self.robot.upper
        T, C, W, d = self.max_tasks, self.max_candidates, self.max_seed_waypoints, self.dof
        self.action_space = MaskedDict(
            {
                "task": spaces.Discrete(T + 1),
                "candidate": spaces.Discrete(C),
                "seed": spaces.Box(np.tile(lo, (W, 1)), np.tile(hi, (W, 1)), dtype=np.float64),
                "seed_length": spaces.Discrete(W + 1),
            },
        )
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
        rng = self.np_random
        spec = self.spec_data
        objects = options.get("objects")
        if objects is None:
            objects = sample_objects(spec, rng) if self.with_objects else []
        self.world.set_base(spec.base.home_index)
        self.world.set_objects(objects)
        if "poses" in options:
            poses = np.asarray(options["poses"], dtype=float)
            if poses.shape != (n, 4, 4):
                raise ValueError(f"options['poses'] must have shape ({n}, 4, 4), got {poses.shape}")
            cands, ik_time, cut = self._candidates(poses)
            resampled = 0
        else:
            poses, cands, ik_time, cut, resampled = self._sample_reachable(n, rng)
        self.ep = self._build_episode(poses, cands, ik_time, cut, resampled)
        self._last_trajectory = None
        obs, info = self._obs(), self._info(reset=True)
        if self.render_mode == "human":
            self._live_logger().after_reset(obs, info)
        return obs, info

    def _candidates(self, poses: np.ndarray):
        per_base = max(1, self.max_candidates // self.n_bases)
        return task_candidates(self.world, poses, cap=per_base)

    def _sample_reachable(self, n: int, rng: np.random.Generator, max_rounds: int = 50):
        """Sample n tasks; tasks with no valid candidate at any base are redrawn (and counted)."""
        poses = sample_tasks(self.spec_data, n, rng)
        cands, ik_time, cut = self._candidates(poses)
        resampled = 0
        for _ in range(max_rounds):
            bad = [t for t in range(n) if not any(len(c[t]) for c in cands)]
            if not bad:
                return poses, cands, ik_time, cut, resampled
            resampled += len(bad)
            new = sample_tasks(self.spec_data, len(bad), rng)
            nc, dt, ncut = self._candidates(new)
            ik_time += dt
            cut += ncut
            for i, t in enumerate(bad):
                poses[t] = new[i]
                for b in range(self.n_bases):
                    cands[b][t] = nc[b][i]
        raise RuntimeError(f"{self.spec_data.source}: could not sample {n} reachable tasks")

    def _build_episode(self, poses, cands, ik_time, cut, resampled) -> Episode:
        T, C, d = self.max_tasks, self.max_candidates, self.dof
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
                status[t] = FAILED  # only with options['poses']: unreachable, reported in info
                continue
            idx = np.arange(C) % len(Q)
            slots[t], slot_base[t] = Q[idx], B[idx]
        poses7 = np.zeros((T, 7))
        poses7[:n, :3] = poses[:, :3, 3]
        poses7[:n, 3:] = Rotation.from_matrix(poses[:, :3, :3]).as_quat()
        return Episode(
            poses,
            cands,
            slots,
            slot_base,
            count,
            poses7,
            status,
            ik_time,
            cut,
            resampled,
            self.q_home.copy(),
            self.spec_data.base.home_index,
        )

    @property
    def n_tasks(self) -> int:
        return 0 if self.ep is None else len(self.ep.poses)

    @property
    def at_home(self) -> bool:
        return self.ep is not None and bool(np.max(np.abs(self.ep.q - self.q_home)) < 1e-9)

    # --- masks and actions ----------------------------------------------------------------------
    def action_masks(self) -> dict[str, np.ndarray]:
        """Valid choices now: `task` (max_tasks + 1,), last = home (always valid), and
        `candidate` (max_tasks, max_candidates)."""
        ep = self._require_episode()
        task = np.zeros(self.max_tasks + 1, dtype=bool)
        cand = np.zeros((self.max_tasks, self.max_candidates), dtype=bool)
        pending = ep.status == PENDING
        reachable = ep.slot_count > 0
        if self.at_home:
            cand[pending & reachable] = True
        else:
            cand[pending & reachable] = ep.slot_base[pending & reachable] == ep.base
        task[: self.max_tasks] = cand.any(axis=1)
        task[self.max_tasks] = True
        return {"task": task, "candidate": cand}

    def problem(self) -> tuple[Problem, np.ndarray]:
        """The current episode as a sequencing problem over its pending tasks, and the env's
        task index of each of the problem's tasks. This is the public view a planner (HAP, the
        baselines) needs beyond `obs`: every task's full candidate sets per base pose."""
        ep = self._require_episode()
        pending = np.flatnonzero(ep.status[: self.n_tasks] == PENDING)
        problem = Problem(
            poses=ep.poses[pending],
            candidates=[[c[t] for t in pending] for c in ep.candidates],
            q_home=self.q_home.copy(),
            q_start=ep.q.copy(),
            base_start=ep.base,
            home_base=self.spec_data.base.home_index,
            ik_time_s=ep.ik_time_s,
            vmax=self.robot.vmax,
            home_position=self.home_position,
        )
        return problem, pending

    def task_subspaces(self) -> np.ndarray:
        """HAP's subspace of each task of the episode (-1: none, or not pending), by the
        default online matching on the env's decomposition."""
        ep = self._require_episode()
        out = np.full(self.n_tasks, -1, dtype=np.int64)
        if self.decomposition.n_subspaces == 0 or not (ep.status == PENDING).any():
            return out
        if self._matcher is None:
            self._matcher = HAPSequencer(self.decomposition, HAPOnlineSettings())
        problem, pending = self.problem()
        sub, _, _ = self._matcher.match(problem)
        out[pending] = sub
        return out

    def _require_episode(self) -> Episode:
        if self.ep is None:
            raise RuntimeError("call reset() before step() or action_masks()")
        return self.ep

    def _parse(self, action: Any) -> tuple[int, np.ndarray, int, np.ndarray | None]:
        """Validate an action; returns (task or -1 for home, goal, base, seed path or None)."""
        ep = self._require_episode()
        if not isinstance(action, dict):
            raise ValueError(f"action must be a dict with keys {sorted(self.action_space.keys())}")
        missing = {"task"} - set(action)
        extra = set(action) - set(self.action_space.keys())
        if missing or extra:
            raise ValueError(
                f"action: missing keys {sorted(missing)}, unknown keys {sorted(extra)}"
            )
        task = _as_int(action["task"], "action['task']")
        if not 0 <= task <= self.max_tasks:
            raise ValueError(f"action['task'] = {task} out of range 0..{self.max_tasks}")
        masks = self.action_masks()
        if not masks["task"][task]:
            state = ("padding", "pending", "done", "failed")[ep.status[task]]
            raise ValueError(f"action['task'] = {task} is masked: task is {state}")
        L = _as_int(action.get("seed_length", 0), "action['seed_length']")
        W = self.max_seed_waypoints
        if not 0 <= L <= W:
            raise ValueError(f"action['seed_length'] = {L} out of range 0..{W}")
        seed = None
        if L > 0:
            if "seed" not in action:
                raise ValueError("action['seed_length'] > 0 but no action['seed']")
            S = np.asarray(action["seed"], dtype=float)
            if S.shape != (W, self.dof):
                raise ValueError(f"action['seed'] must have shape ({W}, {self.dof}), got {S.shape}")
            if not np.isfinite(S[:L]).all():
                raise ValueError("action['seed'] has non-finite waypoints")
            seed = S[:L]
        if task == self.max_tasks:
            return -1, self.q_home.copy(), ep.base, seed
        c = _as_int(action.get("candidate", 0), "action['candidate']")
        if not 0 <= c < self.max_candidates:
            raise ValueError(f"action['candidate'] = {c} out of range 0..{self.max_candidates - 1}")
        if not masks["candidate"][task, c]:
            raise ValueError(
                f"action['candidate'] = {c} of task {task} is masked: its base pose "
                f"{int(ep.slot_base[task, c])} differs from the current one ({ep.base}) and the "
                "robot is not at home"
            )
        return task, ep.slots[task, c].copy(), int(ep.slot_base[task, c]), seed

    def step(self, action: dict[str, Any]):
        task, goal, base, seed = self._parse(action)  # raises before anything changes
        ep = self.ep
        assert ep is not None
        if base != ep.base:
            self.world.set_base(base)  # only reachable at home (masked otherwise)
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
        res = plan_segment(
            self.world,
            ep.q,
            goal,
            seed_path,
            self.motion,
            rng_seed=int(self.np_random.integers(2**31)),
            vmax=self.robot.vmax,
            amax=self.robot.amax,
        )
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
        seg = _segment_info(res, task, base, seed_path)
        seg.update(self._measure_columns(res, seed_path, seed_kind))
        ep.segments.append(seg)
        terminated = not (ep.status == PENDING).any() and self.at_home
        truncated = not terminated and ep.steps >= 3 * self.max_tasks + 5
        self._last_trajectory = {"times": res.times, "Q": res.Q, "seed_path": seed_path}
        info = self._info()
        info["segment"] = seg
        if terminated or truncated:
            info["metrics"] = self.episode_metrics()
        obs = self._obs()
        if self.render_mode == "human":
            self._live_logger().after_step(action, obs, reward, terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    # --- metrics and observation ----------------------------------------------------------------
    def episode_metrics(self) -> dict[str, Any]:
        """The paper's metrics over the episode so far."""
        ep = self._require_episode()
        segs = ep.segments
        task_segs = [s for s in segs if s["task"] >= 0]
        ok = [s for s in segs if s["success"]]
        n = self.n_tasks
        done = int((ep.status[:n] == DONE).sum())
        return {
            "tasks": n,
            "tasks_done": done,
            "tasks_failed": int((ep.status[:n] == FAILED).sum()),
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
            "ik_time_s": ep.ik_time_s,
        }

    @property
    def last_trajectory(self) -> dict[str, np.ndarray | None] | None:
        """The last step's executed trajectory: `times` (N,) s, `Q` (N, dof) (both empty if the
        move failed) and `seed_path` (the seed given to the motion pipeline, start and goal
        included; None: a straight line). None before the first step of an episode. Kept out of
        `info` because its length varies from step to step (vector envs stack infos)."""
        return self._last_trajectory

    def _measure_columns(self, res: SegmentResult, seed_path, seed_kind: str) -> dict[str, Any]:
        """The paper's measures of the executed waypoints (`motion.measure`, on the optimiser's
        grid of `n_waypoints`), and how the seed fared: who gave it (agent / return / none),
        whether it and the straight line were collision-free (compiled geometry), its own jerk."""
        vmax = self.motion.velocity_limit or self.robot.vmax
        n = self.motion.n_waypoints
        out: dict[str, Any] = {"seed_kind": seed_kind, "seed_valid": None, "seed_max_jerk": None}
        out["max_jerk"], out["exec_time_vmax_s"] = float("nan"), 0.0
        if res.success:
            m = paper_measure(res.waypoints, vmax, n)
            out["max_jerk"], out["exec_time_vmax_s"] = m.max_jerk, m.exec_time_s
        checker = planning_model(self.world)  # what the pipeline's planner checks with
        res_m = self.motion.validation_resolution
        if seed_path is not None:
            straight = seed_path[[0, -1]]
            out["straight_valid"] = bool(check_path(checker, straight, res_m))
            # fast mode checked this seed already, on the same model at the same resolution
            out["seed_valid"] = (
                res.seed_free
                if res.seed_free is not None
                else bool(check_path(checker, seed_path, res_m))
            )
            out["seed_max_jerk"] = paper_measure(seed_path, vmax, n).max_jerk
        return out

    def _obs(self) -> dict[str, np.ndarray]:
        """The observation (and the action space's copy of the masks, which it computes)."""
        ep = self._require_episode()
        masks = self.action_masks()
        self.action_space.set_masks(masks)
        x, y, z, yaw = self.spec_data.base.poses[ep.base]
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

    def _info(self, reset: bool = False) -> dict[str, Any]:
        ep = self._require_episode()
        info: dict[str, Any] = {
            "base_index": ep.base,
            "task_status": ep.status[: self.n_tasks].copy(),
        }
        if reset:
            info.update(
                ik_time_s=ep.ik_time_s,
                candidates_cut=ep.candidates_cut,
                resampled_tasks=ep.resampled_tasks,
                unreachable_tasks=[t for t in range(self.n_tasks) if ep.slot_count[t] == 0],
                objects=len(self.world.objects),
            )
        return info

    # --- rendering ------------------------------------------------------------------------------
    def render(self):
        """The camera image ("rgb_array"); None otherwise ("human" streams during reset/step)."""
        if self.render_mode != "rgb_array":
            return None
        return self.world.camera_image()

    def _live_logger(self):
        """The human mode's logger on the live stream (a spawned Rerun viewer by default)."""
        if self._live is None:
            import sys
            import uuid
            from pathlib import Path

            import rerun as rr

            from hap_gym.viz.trace import EpisodeLogger

            rec = self._viewer
            if rec is None:
                rec = rr.RecordingStream(
                    application_id="hap-gym", recording_id=f"hap-gym-live-{uuid.uuid4()}"
                )
                exe = Path(sys.executable).with_name("rerun")
                try:
                    rr.spawn(executable_path=str(exe) if exe.exists() else None, recording=rec)
                except RuntimeError as e:
                    raise RuntimeError(
                        "render_mode='human' streams to a Rerun viewer and could not start one "
                        f"({e.__class__.__name__}: {str(e).splitlines()[0]}); install the viewer "
                        "(pip install rerun-sdk), pass viewer=<a rerun RecordingStream>, or use "
                        "render_mode='rgb_array'"
                    ) from None
            self._live = EpisodeLogger(self, rec, root=self.spec_data.name)
        return self._live

    def close(self) -> None:
        self.world.close()


def _as_int(v: Any, name: str) -> int:
    a = np.asarray(v)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(f"{name} must be an integer, got {v!r}")
    return int(a)


def _segment_info(res: SegmentResult, task: int, base: int, seed_path) -> dict[str, Any]:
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
        "failure": "" if res.success else (res.failure_reason or "failed"),
    }
