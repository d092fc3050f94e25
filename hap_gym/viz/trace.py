"""Rerun traces of `BookshelfEnv` episodes: what the env and the agent report, never re-planned.

`EpisodeLogger` logs one env's resets and steps under an entity root `/<root>`:

- `shelf`, `bases`, `legend/status`, `legend/subspace` (static); `pedestal`, `objects/*`;
- `robot/<link>`: each link's URDF collision primitives (static; the tool link in its own
  colour) and the link's world pose over time, sampled along every executed trajectory;
- `tasks/status`: a dot per task, coloured by its status class (annotation context: pending,
  done, failed, current target, which is also enlarged while the robot moves to it);
  `tasks/subspace`: a ring per task coloured by its HAP subspace (own annotation context);
  `tasks/labels`: "t<i>" just above each task; `tasks/approach`: the tool axis at each task;
- `segments/<i>/seed`, `segments/<i>/path`: the tool-tip path of the seed (the straight
  C-space line when the action carried none) and of the executed trajectory of segment i of the
  episode; a failed segment draws its seed in red and adds `segments/<i>/failure`, a red marker
  at the goal's tool pose (the cause in its hover text), and `segments/<i>/cause`, the cause
  in text under it while the timeline holds for `FAILURE_HOLD_S` (hidden afterwards);
- `metrics/<name>`: per-step scalars; `metrics/planning_time_log10_ms` and
  `metrics/fallback` (a marker on the same value where the fallback planner ran);
  `episode/<name>`: per-episode summaries; `events`: a text log naming steps and failure causes.

Timelines. Each episode k has its own timeline `episode k` (duration: execution time since the
reset, failures holding `FAILURE_HOLD_S`): selecting it in the time panel shows that episode
alone, its scene, and plots that start at 0. The timelines `step` (sequence) and `traj_time`
(duration) run over all episodes; at each new reset `segments` is cleared on them
(an `rr.Clear` on each of its entities), so the scene holds only the current episode there
too.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import rerun as rr
from scipy.spatial.transform import Rotation

from hap_gym.envs.view import SceneView
from hap_gym.viz.robot import LinkFrames, link_geometry, shape_archetypes, tool_link
from hap_gym.viz.scene import (
    log_objects,
    log_pedestal,
    log_static_scene,
    log_status,
    log_tasks,
)
from hap_gym.viz.segments import (
    densify,
    failure_cause,
    hide_cause,
    log_segment,
    step_event,
    step_values,
)
from hap_gym.viz.style import TOOL_COLOR, subspace_labels

FAILURE_HOLD_S = 1.0  # timeline seconds a failed segment takes (it executes nothing)

STEP_METRICS = (
    "reward",
    "exec_time_s",
    "max_jerk",
    "planning_time_s",
    "planning_time_log10_ms",
    "optimizer_time_s",
    "fallback_time_s",
    "fallback_used",
    "success",
    "path_length",
)


def task_poses(poses7: np.ndarray) -> np.ndarray:
    """(n, 4, 4) poses of the observation's (n, 7) task poses (position, quaternion xyzw)."""
    P = np.zeros((len(poses7), 4, 4))
    P[:, 3, 3] = 1.0
    P[:, :3, 3] = poses7[:, :3]
    if len(poses7):
        P[:, :3, :3] = Rotation.from_quat(poses7[:, 3:7]).as_matrix()
    return P


def episode_timeline(k: int) -> str:
    """The name of episode k's own timeline."""
    return f"episode {k}"


def episode_metrics(info: dict[str, Any]) -> dict[str, Any] | None:
    """The env's end-of-episode metrics in a step's info, or None before the episode ends."""
    return info.get("metrics")


class EpisodeLogger:
    """Logs the resets and steps of a `BookshelfEnv` to a Rerun recording under `/<root>`: the
    caller reports each event (`after_reset`, `after_step`). `TraceWrapper` is the gym wrapper
    around it; the env's `render_mode="human"` streams through one to a live viewer.

    `samples_per_segment` bounds how many robot poses are logged per executed trajectory.
    `task_subspace(env)` gives each task's subspace for the rings at a reset (default None:
    none, until an agent's own come through `TraceWrapper.on_agent_reset`). `color` colours
    this root's time series (useful when overlaying agents). `logging_time_s` accumulates the
    time spent logging."""

    def __init__(
        self,
        env: gym.Env,
        recording: rr.RecordingStream,
        root: str = "agent",
        samples_per_segment: int = 25,
        task_subspace: Callable[[gym.Env], np.ndarray] | None = None,
        color: Sequence[int] | None = None,
    ) -> None:
        if not isinstance(getattr(env, "view", None), SceneView):
            raise TypeError(f"EpisodeLogger needs a hap-gym BookshelfEnv, got {type(env)}")
        if samples_per_segment < 2:
            raise ValueError(f"samples_per_segment must be >= 2, got {samples_per_segment}")
        self.u = env
        self.view: SceneView = env.view
        self.rec = recording
        self.root = root.strip("/")
        self.samples_per_segment = int(samples_per_segment)
        self.task_subspace = task_subspace
        self.color = tuple(color) if color is not None else None
        self.episode = -1  # index of the episode being logged (its timeline `episode k`)
        self.step_index = 0  # value of the `step` timeline at the last logged event
        self.episode_time = 0.0  # the episode timeline at the end of the last segment
        self.segment_index = 0  # segments logged in this episode
        self.steps_logged = 0
        self.logging_time_s = 0.0
        self._episode_start = 0.0  # traj_time of this episode's reset
        self._min_start = (0, 0.0)
        self._obs: dict[str, Any] | None = None  # the observation the next action is chosen on
        self._static_done = False
        self._frames = LinkFrames(self.view.robot, self.view.link_names)
        self._base: int | None = None
        self._episode_return = 0.0
        self._n_tasks = 0
        self._segment_entities: list[str] = []  # this episode's, cleared at the next reset

    # --- time -----------------------------------------------------------------------------------
    @property
    def traj_time(self) -> float:
        """`traj_time` (s, over all episodes) at the end of the last logged segment."""
        return self._episode_start + self.episode_time

    def _path(self, *parts: str) -> str:
        return "/".join((self.root, *parts))

    def _at(self, episode_time: float, episode: bool = True) -> None:
        """Set the timelines of the current step at `episode_time` into the episode (`episode`
        False: the all-episode timelines only)."""
        self.rec.reset_time()
        self.rec.set_time("step", sequence=self.step_index)
        self.rec.set_time("traj_time", duration=self._episode_start + episode_time)
        if episode:
            self.rec.set_time(episode_timeline(self.episode), duration=episode_time)

    @property
    def next_episode_start(self) -> tuple[int, float]:
        """(step, traj_time) at which the next reset will be logged."""
        step = self.step_index + (1 if self.steps_logged else 0)  # resets get their own step
        return max(step, self._min_start[0]), max(self.traj_time, self._min_start[1])

    def start_next_episode_at(self, step: int, traj_time: float) -> None:
        """Log the next reset no earlier than (step, traj_time): aligns several loggers."""
        self._min_start = (int(step), float(traj_time))

    def log_episode_metric(self, name: str, value: float) -> None:
        """A per-episode scalar under `episode/<name>` at the current time (e.g. sequencing)."""
        self._at(self.episode_time)
        self.rec.log(self._path("episode", name), rr.Scalars(float(value)))

    # --- events -------------------------------------------------------------------------------
    def after_reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        """Log the episode the env has just reset to, from the reset's `obs` and `info`."""
        t0 = time.perf_counter()
        self._obs = obs
        self.step_index, self._episode_start = self.next_episode_start
        self.episode += 1
        self.episode_time = 0.0
        self.segment_index = 0
        self._episode_return = 0.0
        if not self._static_done:
            self._log_static()
            self._static_done = True
        else:  # the previous episode's paths leave the all-episode timelines
            self._at(0.0, episode=False)
            for path in self._segment_entities:
                self.rec.log(path, rr.Clear())
        self._segment_entities = []
        self._log_episode_start(obs, info)
        self.logging_time_s += time.perf_counter() - t0

    def after_step(
        self,
        action: dict[str, Any],
        obs: dict[str, Any],
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
    ) -> None:
        """Log the step the env has just taken, from what it returned (`obs`, `info`) and the
        observation before it (kept from the previous call)."""
        t0 = time.perf_counter()
        before, self._obs = self._obs, obs
        self._log_step(action, before, obs, float(reward), info)
        m = episode_metrics(info)
        if m is not None:
            self._log_episode_end(m, terminated, truncated)
        self.logging_time_s += time.perf_counter() - t0

    # --- logging --------------------------------------------------------------------------------
    def _log_static(self) -> None:
        view, rec = self.view, self.rec
        labels = subspace_labels(list(view.subspace_sizes), list(view.subspace_reachable))
        log_static_scene(rec, self.root, view.spec, labels)
        tool = tool_link(view.robot.urdf, view.robot.tool_frame)
        for link, shapes in link_geometry(view.robot, view.link_names).items():
            kw = {"color": TOOL_COLOR} if link == tool else {}
            for kind, arch in shape_archetypes(shapes, **kw).items():
                rec.log(self._path("robot", link, kind), arch, static=True)
        for name in STEP_METRICS:
            style = rr.SeriesPoints if name in ("fallback_used", "success") else rr.SeriesLines
            kw: dict[str, Any] = {"names": self.root}
            if self.color is not None:
                kw["colors"] = [self.color]
            rec.log(self._path("metrics", name), style(**kw), static=True)
        kw = {"names": f"{self.root} fallback", "markers": "cross", "marker_sizes": 6.0}
        if self.color is not None:
            kw["colors"] = [self.color]
        rec.log(self._path("metrics", "fallback"), rr.SeriesPoints(**kw), static=True)

    def _log_episode_start(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        rec = self.rec
        self._at(0.0)
        n = len(info["task_status"])
        self._n_tasks = n
        objects = self.view.objects()
        log_objects(rec, self.root, objects)
        self._base = None
        base = int(info["base_index"])
        self._log_pedestal(base)
        if self.task_subspace is not None:
            sub = np.asarray(self.task_subspace(self.u), dtype=np.int64).reshape(n)
        else:
            sub = np.full(n, -1, dtype=np.int64)
        log_tasks(rec, self.root, task_poses(obs["task_poses"][:n]), obs["task_status"][:n], sub)
        self._log_robot(np.asarray(obs["q"], dtype=float)[None], np.array([0.0]))
        rec.log(
            self._path("events"),
            rr.TextLog(
                f"{self.root}: episode {self.episode} start (step {self.step_index}): {n} tasks, "
                f"{len(objects)} objects, base {base}",
                level="INFO",
            ),
        )

    def _log_pedestal(self, base: int) -> None:
        if base != self._base:
            self._base = base
            log_pedestal(self.rec, self.root, self.view.spec, base)

    def _log_robot(self, Q: np.ndarray, times: np.ndarray) -> None:
        """Link poses at configurations Q, at episode times `times` and the current step."""
        names, T = self._frames.names, self._frames(Q)
        quats = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat()
        quats = quats.reshape(len(Q), len(names), 4)
        indexes = [
            rr.TimeColumn("step", sequence=np.full(len(Q), self.step_index)),
            rr.TimeColumn("traj_time", duration=self._episode_start + times),
            rr.TimeColumn(episode_timeline(self.episode), duration=times),
        ]
        for j, name in enumerate(names):
            self.rec.send_columns(
                self._path("robot", name),
                indexes=indexes,
                columns=rr.Transform3D.columns(translation=T[:, j, :3, 3], quaternion=quats[:, j]),
            )

    def _tool_path(self, Q: np.ndarray, max_points: int = 200) -> np.ndarray:
        if len(Q) > max_points:
            Q = Q[np.round(np.linspace(0, len(Q) - 1, max_points)).astype(int)]
        return self.view.robot.fk_batch(Q)[:, :3, 3]

    def _goal_of(self, action: dict[str, Any], obs: dict[str, Any]) -> np.ndarray:
        """The configuration the action asked for, read from the observation it was chosen on."""
        task = int(np.asarray(action["task"]))
        if task >= len(obs["candidates"]):
            return self.u.q_home
        return np.asarray(obs["candidates"][task, int(np.asarray(action.get("candidate", 0)))])

    def _last_trajectory(self, info: dict[str, Any]) -> dict[str, Any]:
        """The executed trajectory of the step just taken (the env's `last_trajectory`)."""
        traj = self.u.last_trajectory
        if traj is None:
            return {"times": np.zeros(0), "Q": np.zeros((0, self.u.dof)), "seed_path": None}
        return traj

    def _log_step(
        self,
        action: dict[str, Any],
        before: dict[str, Any],
        obs: dict[str, Any],
        reward: float,
        info: dict[str, Any],
    ) -> None:
        rec = self.rec
        if "segment" not in info:  # an invalid action the env penalised: nothing moved
            self.step_index += 1
            self.steps_logged += 1
            self._episode_return += reward
            self._at(self.episode_time)
            why = info.get("invalid_action")
            text = f"{self.root}: step {self.step_index}: invalid action ({why})"
            rec.log(self._path("events"), rr.TextLog(text, level="WARN"))
            return
        seg = info["segment"]
        traj = self._last_trajectory(info)
        self.step_index += 1
        self.steps_logged += 1
        self._episode_return += reward
        t_start = self.episode_time
        i = self.segment_index
        self.segment_index += 1
        task = int(seg["task"])
        what = "home" if task < 0 else f"t{task}"
        ok = bool(seg["success"])
        base = self._path("segments", str(i))
        self._at(t_start)
        self._log_pedestal(int(seg["base"]))
        log_status(rec, self.root, before["task_status"][: self._n_tasks], current=task)
        seed_path = traj.get("seed_path")
        if seed_path is None:
            seed_c = np.vstack([before["q"], self._goal_of(action, before)])
            seed_kind = "straight"
        else:
            seed_c, seed_kind = np.asarray(seed_path, dtype=float), "given"
        Q = np.asarray(traj["Q"], dtype=float)
        times = np.asarray(traj["times"], dtype=float)
        moved = ok and len(Q) > 0
        self._segment_entities += log_segment(
            rec,
            base,
            self._tool_path(densify(seed_c)),
            f"seed {i} ({seed_kind})",
            self._tool_path(Q) if moved else None,
            None if ok else f"{what} failed: {failure_cause(seg)}",
        )
        if moved:
            n = min(self.samples_per_segment, len(Q))
            idx = np.unique(np.round(np.linspace(0, len(Q) - 1, n)).astype(int))
            self._log_robot(Q[idx], t_start + times[idx] - times[0])
        self.episode_time = t_start + (float(seg["exec_time_s"]) if ok else FAILURE_HOLD_S)
        self._at(self.episode_time)
        if not ok:
            hide_cause(rec, base)
        log_status(rec, self.root, obs["task_status"][: self._n_tasks])
        values = step_values(seg, reward)
        for name in STEP_METRICS:
            rec.log(self._path("metrics", name), rr.Scalars(values[name]))
        if seg["fallback_used"]:
            log_ms = values["planning_time_log10_ms"]
            rec.log(self._path("metrics", "fallback"), rr.Scalars(log_ms))
        head = f"{self.root}: step {self.step_index} (episode {self.episode}, segment {i}): {what}"
        text, level = step_event(head, seg)
        rec.log(self._path("events"), rr.TextLog(text, level=level))

    def _log_episode_end(self, m: dict[str, Any], terminated: bool, truncated: bool) -> None:
        jerk = [j for j in m["max_jerk"] if np.isfinite(j)]
        summary = {
            "return": self._episode_return,
            "planning_success_rate": m["planning_success_rate"],
            "motion_planning_time_s": m["motion_planning_time_s"],
            "exec_time_per_task_s": m["exec_time_per_task_s"],
            "max_jerk_mean": float(np.mean(jerk)) if jerk else float("nan"),
            "fallback_segments": m["fallback_segments"],
        }
        for name, v in summary.items():
            self.rec.log(self._path("episode", name), rr.Scalars(float(v)))
        end = "terminated" if terminated else "truncated" if truncated else "ended"
        self.rec.log(
            self._path("events"),
            rr.TextLog(
                f"{self.root}: episode {self.episode} {end}: {m['tasks_done']}/{m['tasks']} "
                f"tasks done, {m['failed_segments']} failed segments, "
                f"return {self._episode_return:.3f}",
                level="INFO",
            ),
        )


class TraceWrapper(EpisodeLogger, gym.Wrapper):
    """Logs every reset and step of a `BookshelfEnv` to a Rerun recording under `/<root>`
    (see `EpisodeLogger` for the arguments). Transparent: observations, rewards and infos pass
    through unchanged. An `AgentObserver` of `runner.run_episode`: the task rings show the
    acting agent's own subspaces (`task_subspace` None: none until `on_agent_reset`)."""

    def __init__(
        self,
        env: gym.Env,
        recording: rr.RecordingStream,
        root: str = "agent",
        samples_per_segment: int = 25,
        task_subspace: Callable[[gym.Env], np.ndarray] | None = None,
        color: Sequence[int] | None = None,
    ) -> None:
        gym.Wrapper.__init__(self, env)
        if not isinstance(getattr(env.unwrapped, "view", None), SceneView):
            raise TypeError(f"TraceWrapper needs a hap-gym BookshelfEnv, got {type(env.unwrapped)}")
        EpisodeLogger.__init__(
            self, env.unwrapped, recording, root, samples_per_segment, task_subspace, color
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.after_reset(obs, info)
        return obs, info

    def step(self, action: dict[str, Any]):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.after_step(action, obs, float(reward), terminated, truncated, info)
        return obs, reward, terminated, truncated, info

    def on_agent_reset(self, agent: Any) -> None:
        """The agent has reset (and planned) on the episode just logged: its sequencing time
        under `episode/sequencing_time_s`, and the task rings in the subspaces its own plan
        gives the tasks (`agent.task_subspaces()`), at the episode's start."""
        self.log_episode_metric("sequencing_time_s", agent.sequencing_time_s)
        obs, n = self._obs, self._n_tasks
        sub = np.asarray(agent.task_subspaces(), dtype=np.int64).reshape(n)
        self._at(0.0)
        log_tasks(
            self.rec, self.root, task_poses(obs["task_poses"][:n]), obs["task_status"][:n], sub
        )


def entity_name(agent: str) -> str:
    """The entity root for an agent name (a file path's stem; unsafe characters → '_')."""
    stem = Path(agent).stem if agent.endswith((".yaml", ".yml")) else agent
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem) or "agent"
