"""Rerun traces of `BookshelfEnv` episodes and the blueprint of a comparison recording.

`TraceWrapper` logs what an episode does under one entity root (`/<root>`):

- `shelf`, `bases` (static); `pedestal`, `objects/boxes`, `objects/cylinders` (per episode);
- `robot/<link>`: each link's collision primitives (static, in the link frame) and the link's
  world pose over time (`Transform3D`), sampled along every executed trajectory;
- `tasks/status` (pending amber, done green, failed red), `tasks/subspace` (one colour per HAP
  subspace, grey = none), `tasks/approach` (the tool axis at each task);
- `segments/<i>/path` and `segments/<i>/seed`: the tool-tip path of segment i and of its seed
  (the straight C-space line when the action carried none);
- `metrics/<name>`: per-step scalars (reward, exec_time_s, max_jerk, planning_time_s, ...), one row
  per step; `episode/<name>`: per-episode summaries; `events`: a text log of the steps.

Two timelines: `step` (sequence; the reset of an episode gets its own value, so the first step of
the first episode is 1) and `traj_time` (duration, seconds of cumulative execution time, on which
the robot's motion plays back). Both keep counting over the episodes of one wrapper.

`hap_gym.rollout.record_comparison` runs several agents on the same seeds into one `.rrd`, each
agent under its own root, with a blueprint of one 3D view per agent side by side and time series
that overlay the agents' metrics. Open it with `rerun FILE.rrd`.
"""

from __future__ import annotations

import re
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pinocchio as pin
import rerun as rr
import rerun.blueprint as rrb
from scipy.spatial.transform import Rotation

from hap_gym.scene.geometry import Primitive, urdf_collision_shapes
from hap_gym.scene.layout import shelf_boxes
from hap_gym.scene.world import World
from hap_gym.sequencing.problem import DONE, FAILED, PENDING

STATUS_COLORS = {
    PENDING: (255, 190, 0),
    DONE: (40, 180, 70),
    FAILED: (220, 40, 40),
}
SUBSPACE_COLORS = np.array(
    [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
        (188, 189, 34),
        (23, 190, 207),
        (100, 100, 220),
    ],
    dtype=np.uint8,
)
NO_SUBSPACE_COLOR = (150, 150, 150)
AGENT_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189)]
SHELF_COLOR = (194, 153, 107)
OBJECT_COLOR = (51, 140, 77)
LINK_COLOR = (153, 166, 191)
PATH_COLOR = (30, 144, 255)
SEED_COLOR = (255, 140, 0)

STEP_METRICS = (
    "reward",
    "exec_time_s",
    "max_jerk",
    "planning_time_s",
    "optimizer_time_s",
    "fallback_time_s",
    "fallback_used",
    "success",
    "path_length",
)
PLOTTED_METRICS = ("reward", "exec_time_s", "max_jerk", "planning_time_s", "fallback_used")


# --- robot geometry -----------------------------------------------------------------------------
@dataclass(frozen=True)
class Shape:
    """One collision primitive of a link: kind, dimensions, pose in the link's URDF frame.

    `size`: box (x, y, z) full extents; cylinder/capsule (radius, length); sphere (radius,)."""

    kind: str
    size: tuple[float, ...]
    local: np.ndarray


def link_geometry(world: World) -> dict[str, list[Shape]]:
    """Collision primitives of every robot link, in each link's URDF frame (the frames
    `LinkFrames` gives), from the same URDF reader the compiled geometry uses."""
    names = set(world.link_names.values())
    out: dict[str, list[Shape]] = {}
    for name, prims in urdf_collision_shapes(world.robot.urdf).items():
        if name in names:
            out[name] = [_shape(p) for p in prims]
    return out


def _shape(p: Primitive) -> Shape:
    """The drawing's convention (full extents and lengths) from half extents."""
    a, b, c = p.params
    if p.kind == "box":
        return Shape("box", (2 * a, 2 * b, 2 * c), p.pose)
    if p.kind == "cylinder":
        return Shape("cylinder", (a, 2 * b), p.pose)
    return Shape("sphere", (a,), p.pose)


class LinkFrames:
    """World poses of a robot's links in their URDF frames, from pinocchio.

    Pinocchio's frames are the URDF link frames the collision origins refer to, and agree with
    `World.link_poses` (PyBullet) to ~1e-7 m; unlike it, this neither moves the PyBullet robot
    nor costs a round of client calls per link, and uses its own pinocchio data."""

    def __init__(self, world: World) -> None:
        self.robot = world.robot
        self.names = [world.link_names[j] for j in sorted(world.link_names)]
        model = self.robot.model
        missing = [n for n in self.names if not model.existFrame(n)]
        if missing:
            raise ValueError(f"{self.robot.urdf}: no pinocchio frame for links {missing}")
        self._ids = [model.getFrameId(n) for n in self.names]
        self._data = model.createData()

    def __call__(self, Q: np.ndarray) -> np.ndarray:
        """(len(Q), n_links, 4, 4) world poses at the robot's current base, in `names` order."""
        model, data = self.robot.model, self._data
        T = np.empty((len(Q), len(self._ids), 4, 4))
        for i, q in enumerate(np.asarray(Q, dtype=float)):
            pin.framesForwardKinematics(model, data, q)
            for j, f in enumerate(self._ids):
                T[i, j] = data.oMf[f].homogeneous
        return self.robot.T_world_base @ T


def shape_archetypes(shapes: list[Shape]) -> dict[str, Any]:
    """Rerun archetypes drawing a link's shapes, one per kind (instances batched)."""
    out: dict[str, Any] = {}
    by_kind: dict[str, list[Shape]] = {}
    for s in shapes:
        by_kind.setdefault(s.kind, []).append(s)
    for kind, ss in by_kind.items():
        R = np.array([s.local[:3, :3] for s in ss])
        t = np.array([s.local[:3, 3] for s in ss])
        quats = Rotation.from_matrix(R).as_quat()
        n = len(ss)
        if kind == "box":
            out[kind] = rr.Boxes3D(
                sizes=[s.size for s in ss],
                centers=t,
                quaternions=quats,
                colors=[LINK_COLOR] * n,
                fill_mode="solid",
            )
        elif kind == "cylinder":
            out[kind] = rr.Cylinders3D(
                radii=[s.size[0] for s in ss],
                lengths=[s.size[1] for s in ss],
                centers=t,
                quaternions=quats,
                colors=[LINK_COLOR] * n,
                fill_mode="solid",
            )
        elif kind == "capsule":  # Rerun's capsule starts at its origin, URDF's is centred
            lengths = np.array([s.size[1] for s in ss])
            start = t - R[:, :, 2] * lengths[:, None] / 2
            out[kind] = rr.Capsules3D(
                radii=[s.size[0] for s in ss],
                lengths=lengths,
                translations=start,
                quaternions=quats,
                colors=[LINK_COLOR] * n,
                fill_mode="solid",
            )
        elif kind == "sphere":
            out[kind] = rr.Ellipsoids3D(
                radii=[s.size[0] for s in ss],
                centers=t,
                quaternions=quats,
                colors=[LINK_COLOR] * n,
                fill_mode="solid",
            )
    return out


# --- task subspaces -----------------------------------------------------------------------------
def env_task_subspaces(env: gym.Env) -> np.ndarray:
    """Each task's HAP subspace as the env reports it (-1: none, or not pending)."""
    return np.asarray(env.unwrapped.task_subspaces(), dtype=np.int64)


def _yaw(yaw: float) -> rr.RotationAxisAngle:
    return rr.RotationAxisAngle((0, 0, 1), radians=yaw)


def _subspace_colors(sub: np.ndarray) -> np.ndarray:
    c = np.tile(np.array(NO_SUBSPACE_COLOR, dtype=np.uint8), (len(sub), 1))
    ok = sub >= 0
    c[ok] = SUBSPACE_COLORS[sub[ok] % len(SUBSPACE_COLORS)]
    return c


# --- the episode logger and the wrapper ---------------------------------------------------------
class EpisodeLogger:
    """Logs the resets and steps of a `BookshelfEnv` to a Rerun recording under `/<root>`: the
    caller reports each event (`after_reset`, `after_step`). `TraceWrapper` is the gym wrapper
    around it; the env's `render_mode="human"` streams through one to a live viewer.

    `samples_per_segment` bounds how many robot poses are logged per executed trajectory.
    `task_subspace(env)` gives each task's subspace for `tasks/subspace` (default: HAP's
    matching on the env's decomposition). `color` colours this root's time series (useful when
    overlaying agents). `logging_time_s` accumulates the time spent logging."""

    def __init__(
        self,
        env: gym.Env,
        recording: rr.RecordingStream,
        root: str = "agent",
        samples_per_segment: int = 25,
        task_subspace: Callable[[gym.Env], np.ndarray] | None = env_task_subspaces,
        color: Sequence[int] | None = None,
    ) -> None:
        if not hasattr(env, "task_subspaces"):
            raise TypeError(f"EpisodeLogger needs a hap-gym BookshelfEnv, got {type(env)}")
        if samples_per_segment < 2:
            raise ValueError(f"samples_per_segment must be >= 2, got {samples_per_segment}")
        self.u = env
        self.rec = recording
        self.root = root.strip("/")
        self.samples_per_segment = int(samples_per_segment)
        self.task_subspace = task_subspace
        self.color = tuple(color) if color is not None else None
        self.step_index = 0  # value of the `step` timeline at the last logged event
        self.traj_time = 0.0  # cumulative execution time (s) at the end of the last segment
        self.segment_index = 0
        self.steps_logged = 0
        self.logging_time_s = 0.0
        self._min_start = (0, 0.0)
        self._static_done = False
        self._frames = LinkFrames(env.world)
        self._base: int | None = None
        self._episode_return = 0.0
        self._n_tasks = 0

    # --- helpers --------------------------------------------------------------------------------
    def _path(self, *parts: str) -> str:
        return "/".join((self.root, *parts))

    def _at(self, step: int, t: float) -> None:
        self.rec.set_time("step", sequence=step)
        self.rec.set_time("traj_time", duration=t)

    @property
    def next_episode_start(self) -> tuple[int, float]:
        """(step, traj_time) at which the next reset will be logged."""
        step = self.step_index + (1 if self.steps_logged else 0)  # resets get their own step
        return max(step, self._min_start[0]), max(self.traj_time, self._min_start[1])

    def start_next_episode_at(self, step: int, traj_time: float) -> None:
        """Log the next reset no earlier than (step, traj_time): aligns several wrappers."""
        self._min_start = (int(step), float(traj_time))

    def log_episode_metric(self, name: str, value: float) -> None:
        """A per-episode scalar under `episode/<name>` at the current time (e.g. sequencing)."""
        self._at(self.step_index, self.traj_time)
        self.rec.log(self._path("episode", name), rr.Scalars(float(value)))

    # --- events -------------------------------------------------------------------------------
    def after_reset(self) -> None:
        """Log the episode the env has just reset to."""
        t0 = time.perf_counter()
        self.step_index, self.traj_time = self.next_episode_start
        self._episode_return = 0.0
        if not self._static_done:
            self._log_static()
            self._static_done = True
        self._log_episode_start()
        self.logging_time_s += time.perf_counter() - t0

    def after_step(
        self,
        action: dict[str, Any],
        q_before: np.ndarray | None,
        reward: float,
        terminated: bool,
        truncated: bool,
        info: dict[str, Any],
    ) -> None:
        """Log the step the env has just taken from configuration `q_before`."""
        t0 = time.perf_counter()
        self._log_step(action, q_before, float(reward), info)
        if "metrics" in info:
            self._log_episode_end(info["metrics"], terminated, truncated)
        self.logging_time_s += time.perf_counter() - t0

    # --- logging --------------------------------------------------------------------------------
    def _log_static(self) -> None:
        u = self.u
        rec = self.rec
        boxes = shelf_boxes(u.spec_data.shelf)
        rec.log(
            self._path("shelf"),
            rr.Boxes3D(
                centers=[b.center for b in boxes],
                half_sizes=[b.half for b in boxes],
                colors=[SHELF_COLOR] * len(boxes),
                fill_mode="solid",
            ),
            static=True,
        )
        bases = np.array([p[:3] for p in u.spec_data.base.poses])
        rec.log(
            self._path("bases"),
            rr.Points3D(bases, radii=0.02, colors=(120, 120, 120)),
            static=True,
        )
        for link, shapes in link_geometry(u.world).items():
            for kind, arch in shape_archetypes(shapes).items():
                rec.log(self._path("robot", link, kind), arch, static=True)
        for name in STEP_METRICS:
            style = rr.SeriesPoints if name in ("fallback_used", "success") else rr.SeriesLines
            kw: dict[str, Any] = {"names": self.root}
            if self.color is not None:
                kw["colors"] = [self.color]
            rec.log(self._path("metrics", name), style(**kw), static=True)

    def _log_episode_start(self) -> None:
        u = self.u
        ep = u.ep
        rec = self.rec
        self._at(self.step_index, self.traj_time)
        n = u.n_tasks
        self._n_tasks = n
        self._log_objects(u)
        self._log_pedestal(u, ep.base)
        pos = ep.poses[:, :3, 3]
        labels = [f"t{i}" for i in range(n)]
        rec.log(
            self._path("tasks", "status"),
            rr.Points3D(pos, radii=0.015, colors=self._status_colors(ep.status[:n]), labels=labels),
        )
        if self.task_subspace is not None:
            sub = np.asarray(self.task_subspace(self.u), dtype=np.int64).reshape(n)
        else:
            sub = np.full(n, -1, dtype=np.int64)
        rec.log(
            self._path("tasks", "subspace"),
            rr.Points3D(
                pos,
                radii=0.015,
                colors=_subspace_colors(sub),
                labels=[f"t{i}: S{k}" if k >= 0 else f"t{i}: -" for i, k in enumerate(sub)],
                class_ids=sub,
            ),
        )
        z = ep.poses[:, :3, 2]
        rec.log(
            self._path("tasks", "approach"),
            rr.Arrows3D(origins=pos - 0.08 * z, vectors=0.08 * z, radii=0.003, colors=(90, 90, 90)),
        )
        self._log_robot(u, ep.q[None], np.array([self.traj_time]))
        rec.log(
            self._path("events"),
            rr.TextLog(f"episode start: {n} tasks, {len(u.world.objects)} objects", level="INFO"),
        )

    def _log_objects(self, u: gym.Env) -> None:
        objs = u.world.objects
        boxes = [o for o in objs if o.kind == "box"]
        cyls = [o for o in objs if o.kind == "cylinder"]
        rec = self.rec
        rec.log(
            self._path("objects", "boxes"),
            rr.Boxes3D(
                centers=[o.position for o in boxes],
                sizes=[o.size for o in boxes],
                rotation_axis_angles=[_yaw(o.yaw) for o in boxes],
                colors=[OBJECT_COLOR] * len(boxes),
                fill_mode="solid",
            ),
        )
        rec.log(
            self._path("objects", "cylinders"),
            rr.Cylinders3D(
                centers=[o.position for o in cyls],
                radii=[o.size[0] for o in cyls],
                lengths=[o.size[2] for o in cyls],
                rotation_axis_angles=[_yaw(o.yaw) for o in cyls],
                colors=[OBJECT_COLOR] * len(cyls),
                fill_mode="solid",
            ),
        )

    def _log_pedestal(self, u: gym.Env, base: int) -> None:
        if base == self._base:
            return
        self._base = base
        b = u.spec_data.base
        if b.pedestal_height <= 0 or b.pedestal_radius <= 0:
            return
        x, y, z, _ = b.poses[base]
        self.rec.log(
            self._path("pedestal"),
            rr.Cylinders3D(
                centers=[(x, y, z - b.pedestal_height / 2)],
                radii=[b.pedestal_radius],
                lengths=[b.pedestal_height],
                colors=[(110, 110, 120)],
                fill_mode="solid",
            ),
        )

    def _status_colors(self, status: np.ndarray) -> np.ndarray:
        return np.array([STATUS_COLORS.get(int(s), NO_SUBSPACE_COLOR) for s in status], np.uint8)

    def _log_robot(self, u: gym.Env, Q: np.ndarray, times: np.ndarray) -> None:
        """Link poses at configurations Q, at `traj_time` times and the current step."""
        names, T = self._frames.names, self._frames(Q)
        quats = Rotation.from_matrix(T[..., :3, :3].reshape(-1, 3, 3)).as_quat()
        quats = quats.reshape(len(Q), len(names), 4)
        indexes = [
            rr.TimeColumn("step", sequence=np.full(len(Q), self.step_index)),
            rr.TimeColumn("traj_time", duration=times),
        ]
        for j, name in enumerate(names):
            self.rec.send_columns(
                self._path("robot", name),
                indexes=indexes,
                columns=rr.Transform3D.columns(translation=T[:, j, :3, 3], quaternion=quats[:, j]),
            )

    def _tool_path(self, u: gym.Env, Q: np.ndarray, max_points: int = 200) -> np.ndarray:
        if len(Q) > max_points:
            Q = Q[np.round(np.linspace(0, len(Q) - 1, max_points)).astype(int)]
        return u.robot.fk_batch(Q)[:, :3, 3]

    def _goal_of(self, u: gym.Env, action: dict[str, Any]) -> np.ndarray:
        task = int(np.asarray(action["task"]))
        if task >= u.max_tasks:
            return u.q_home
        return u.ep.slots[task, int(np.asarray(action.get("candidate", 0)))]

    def _log_step(
        self, action: dict[str, Any], q_before: np.ndarray, reward: float, info: dict[str, Any]
    ) -> None:
        u = self.u
        rec = self.rec
        seg = info["segment"]
        traj = u.last_trajectory
        self.step_index += 1
        self.steps_logged += 1
        self._episode_return += reward
        t_start = self.traj_time
        i = self.segment_index
        self.segment_index += 1
        self._at(self.step_index, t_start)
        self._log_pedestal(u, int(seg["base"]))
        seg_path = ("segments", str(i))
        seed_path = traj["seed_path"]
        if seed_path is None:
            seed_c = np.vstack([q_before, self._goal_of(u, action)])
            seed_kind = "straight"
        else:
            seed_c = np.asarray(seed_path, dtype=float)
            seed_kind = "given"
        k = np.linspace(0.0, 1.0, 12, endpoint=False)
        dense = seed_c[:-1, None] + (seed_c[1:] - seed_c[:-1])[:, None] * k[None, :, None]
        dense = np.vstack([dense.reshape(-1, seed_c.shape[1]), seed_c[-1:]])
        rec.log(
            self._path(*seg_path, "seed"),
            rr.LineStrips3D(
                [self._tool_path(u, dense)],
                radii=0.002,
                colors=[SEED_COLOR],
                labels=[f"seed {i} ({seed_kind})"],
            ),
        )
        Q = np.asarray(traj["Q"], dtype=float)
        times = np.asarray(traj["times"], dtype=float)
        task = int(seg["task"])
        what = "home" if task < 0 else f"task {task}"
        if seg["success"] and len(Q):
            rec.log(
                self._path(*seg_path, "path"),
                rr.LineStrips3D(
                    [self._tool_path(u, Q)], radii=0.004, colors=[PATH_COLOR], labels=[what]
                ),
            )
            n = min(self.samples_per_segment, len(Q))
            idx = np.unique(np.round(np.linspace(0, len(Q) - 1, n)).astype(int))
            self._log_robot(u, Q[idx], t_start + times[idx] - times[0])
            self.traj_time = t_start + float(seg["exec_time_s"])
        self._at(self.step_index, self.traj_time)
        n = self._n_tasks
        rec.log(
            self._path("tasks", "status"),
            rr.Points3D.from_fields(colors=self._status_colors(u.ep.status[:n])),
        )
        values = {
            "reward": reward,
            "exec_time_s": seg["exec_time_s"],
            "max_jerk": seg["max_jerk"],
            "planning_time_s": seg["planning_time_s"],
            "optimizer_time_s": seg["optimizer_time_s"],
            "fallback_time_s": seg["fallback_time_s"],
            "fallback_used": float(seg["fallback_used"]),
            "success": float(seg["success"]),
            "path_length": seg["path_length"],
        }
        for name in STEP_METRICS:
            rec.log(self._path("metrics", name), rr.Scalars(float(values[name])))
        if seg["success"]:
            text = (
                f"step {self.steps_logged}: {what} ok, exec {seg['exec_time_s']:.3f} s, "
                f"planning {seg['planning_time_s'] * 1e3:.1f} ms"
                + (", fallback" if seg["fallback_used"] else "")
            )
            level = "INFO"
        else:
            text = f"step {self.steps_logged}: {what} FAILED ({seg['failure']})"
            level = "WARN"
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
                f"episode {end}: {m['tasks_done']}/{m['tasks']} tasks done, "
                f"return {self._episode_return:.3f}",
                level="INFO",
            ),
        )


# --- recordings ---------------------------------------------------------------------------------


class TraceWrapper(EpisodeLogger, gym.Wrapper):
    """Logs every reset and step of a `BookshelfEnv` to a Rerun recording under `/<root>`
    (see `EpisodeLogger` for the arguments). Transparent: observations, rewards and infos pass
    through unchanged."""

    def __init__(
        self,
        env: gym.Env,
        recording: rr.RecordingStream,
        root: str = "agent",
        samples_per_segment: int = 25,
        task_subspace: Callable[[gym.Env], np.ndarray] | None = env_task_subspaces,
        color: Sequence[int] | None = None,
    ) -> None:
        gym.Wrapper.__init__(self, env)
        if not hasattr(env.unwrapped, "task_subspaces"):
            raise TypeError(f"TraceWrapper needs a hap-gym BookshelfEnv, got {type(env.unwrapped)}")
        EpisodeLogger.__init__(
            self, env.unwrapped, recording, root, samples_per_segment, task_subspace, color
        )

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        self.after_reset()
        return obs, info

    def step(self, action: dict[str, Any]):
        u = self.env.unwrapped
        q_before = u.ep.q.copy() if u.ep is not None else None
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.after_step(action, q_before, float(reward), terminated, truncated, info)
        return obs, reward, terminated, truncated, info


def entity_name(agent: str) -> str:
    """The entity root for an agent name (a file path's stem; unsafe characters → '_')."""
    stem = Path(agent).stem if agent.endswith((".yaml", ".yml")) else agent
    return re.sub(r"[^A-Za-z0-9_.-]", "_", stem) or "agent"


def comparison_blueprint(roots: Sequence[str]) -> rrb.Blueprint:
    """One 3D view per root side by side, and time series overlaying the roots' metrics."""
    views = [
        rrb.Spatial3DView(
            origin=f"/{r}",
            name=r,
            contents=["+ $origin/**", "- $origin/metrics/**", "- $origin/episode/**"],
        )
        for r in roots
    ]
    plots = [
        rrb.TimeSeriesView(name=m, contents=[f"+ /{r}/metrics/{m}" for r in roots])
        for m in PLOTTED_METRICS
    ]
    return rrb.Blueprint(
        rrb.Vertical(rrb.Horizontal(*views), rrb.Horizontal(*plots), row_shares=[3, 2]),
        rrb.TimePanel(timeline="traj_time"),
        collapse_panels=False,
    )
