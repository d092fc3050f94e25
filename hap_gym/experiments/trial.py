"""One benchmark trial: an agent on one task set (`runner.run_episode`), as one flat row of the
paper's metrics (the episode record's row, `runner.EpisodeRecord.row`, and its seed statistics).

`TrialRunner` is what every executor runs (in-process, a local worker process, a Ray actor): it
owns one env per worker and one agent per name, built on first use and reused across trials, so
the decomposition is loaded once per worker. A trial's seed depends only on (sweep seed, task
count, trial), so every agent sees the same task set and objects.
"""

from __future__ import annotations

import json
import os
import socket
import time
import traceback
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from hap_gym.runner import EpisodeRecord

# Columns that are wall-clock measurements (or where a row ran): they differ between runs of the
# same trial, every other column is a function of the trial's key and the code.
TIMING_COLUMNS = (
    "motion_planning_time_s",
    "sequencing_time_s",
    "ik_time_s",
    "wall_time_s",
    "reset_time_s",
    "decision_times_s",
    "worker",
    "host",
    "started_at",
    "worker_trial_index",
)
SEGMENT_TIMING_KEYS = ("planning_time_s", "optimizer_time_s", "fallback_time_s")
LIST_COLUMNS = (
    "max_jerk",
    "max_jerk_toppra",
    "unreachable_tasks",
    "decision_times_s",
    "segments_json",
)


@dataclass(frozen=True)
class SweepConfig:
    """What every worker needs to build its env: the env spec name, the motion mode and the
    largest task count of the sweep (the env's `max_tasks`)."""

    env: str
    motion: str
    max_tasks: int


@dataclass(frozen=True, order=True)
class TrialKey:
    agent: str
    tasks: int
    trial: int

    @property
    def row_id(self) -> str:
        return f"{self.agent}__{self.tasks:03d}__{self.trial:04d}"


def trial_seed(sweep_seed: int, tasks: int, trial: int) -> int:
    """The env seed of a trial: shared by all agents (same task set and objects)."""
    return int(
        np.random.SeedSequence([int(sweep_seed), int(tasks), int(trial)]).generate_state(1)[0]
    )


def _json_default(v: Any) -> Any:
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    raise TypeError(f"not JSON-serialisable: {type(v).__name__}")


class TrialRunner:
    """Runs trials for one worker; keeps its env and agents across trials."""

    def __init__(self, config: SweepConfig) -> None:
        self.config = config
        self._env: Any = None
        self._agents: dict[str, Any] = {}
        self._trials = 0

    def _get_env(self) -> Any:
        if self._env is None:
            import hap_gym

            c = self.config
            self._env = hap_gym.make_env(
                c.env, num_tasks=c.max_tasks, max_tasks=c.max_tasks, motion=c.motion
            )
            from hap_gym.motion.pipeline import warm_up

            warm_up()  # toppra's and OMPL's imports (~2 s), not charged to the first segment
        return self._env

    def _get_agent(self, name: str) -> Any:
        if name not in self._agents:
            from hap_gym.agents import make

            self._agents[name] = make(name, self._get_env())
        return self._agents[name]

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None

    def run(self, key: TrialKey, sweep_seed: int) -> dict[str, Any]:
        """The row of one trial; an exception becomes a failed row with its error."""
        seed = trial_seed(sweep_seed, key.tasks, key.trial)
        row: dict[str, Any] = {
            **asdict(key),
            "row_id": key.row_id,
            "env": self.config.env,
            "motion": self.config.motion,
            "sweep_seed": int(sweep_seed),
            "seed": seed,
            "status": "ok",
            "error": "",
            "worker": os.getpid(),
            "host": socket.gethostname(),
            "started_at": time.time(),
            "worker_trial_index": self._trials,
        }
        self._trials += 1
        t0 = time.perf_counter()
        try:
            row.update(self._episode(key, seed))
        except Exception as e:  # a failing trial is recorded, the sweep goes on
            row["status"] = "failed"
            tb = traceback.format_exc().strip().splitlines()
            row["error"] = f"{type(e).__name__}: {e} | " + " / ".join(tb[-4:])
        row["wall_time_s"] = time.perf_counter() - t0
        return row

    def _episode(self, key: TrialKey, seed: int) -> dict[str, Any]:
        from hap_gym.runner import run_episode

        record = run_episode(
            self._get_env(), self._get_agent(key.agent), seed, {"num_tasks": key.tasks}
        )
        return trial_columns(record)


def trial_columns(record: EpisodeRecord) -> dict[str, Any]:
    """A trial's columns from its episode record: the record's row (metrics, reset fields,
    return, the agent's figures) and the seed statistics of its segments, which are kept whole
    as JSON text (each with the subspace the agent's own plan gave its task)."""
    segments = record.segments
    task_segs = [s for s in segments if s["task"] >= 0]
    agent_seeded = [s for s in segments if s.get("seed_kind") == "agent"]
    return {
        **record.row(),
        "reset_time_s": record.reset_time_s,
        "task_segments_seeded": len([s for s in task_segs if s.get("seed_kind") == "agent"]),
        "segments_agent_seeded": len(agent_seeded),
        "seeds_valid": sum(bool(s.get("seed_valid")) for s in agent_seeded),
        "seeded_optimizer_success": sum(bool(s["optimizer_success"]) for s in agent_seeded),
        "tasks_outside_subspaces": int((record.task_subspaces < 0).sum()),
        "segments_json": json.dumps(segments, default=_json_default),
    }


def deterministic_view(row: dict[str, Any]) -> dict[str, Any]:
    """The row without its wall-clock columns (segments without their timings): what two runs
    of the same trial must agree on."""
    out = {k: v for k, v in row.items() if k not in TIMING_COLUMNS}
    if isinstance(out.get("segments_json"), str):
        segs = json.loads(out["segments_json"])
        out["segments_json"] = [
            {k: v for k, v in s.items() if k not in SEGMENT_TIMING_KEYS} for s in segs
        ]
    return out
