"""One episode loop and one summary of episodes, for every caller: rollouts and comparisons,
training's evaluation, the benchmarks and the sweeps' rows.

`run_episode(env, agent, seed)` resets the env, resets the agent and acts until the episode ends;
it returns an `EpisodeRecord`: the env's end-of-episode metrics, every reset-time field of the
reset info, each step's segment (with the subspace the agent's own plan gave its task), and the
agent's own times. `summarize(records)` is the paper's summary of episodes (plus the learners'
figures). An env (the object passed in) that is an `AgentObserver` hears of the agent right after
the agent's reset: `viz.trace.TraceWrapper` logs the agent's sequencing time and its subspaces
so.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

if TYPE_CHECKING:  # types only: the runner (and the reports that summarise) stays light
    import gymnasium as gym

    from hap_gym.agents.base import Agent

#: the fields of the env's reset info that an episode record keeps (and the sweeps' rows)
RESET_FIELDS = ("resampled_tasks", "unreachable_tasks", "ik_time_s", "candidates_cut", "objects")

StepCallback = Callable[[dict[str, Any], float, bool, bool, dict[str, Any]], None]


@runtime_checkable
class AgentObserver(Protocol):
    """An env (wrapper) that wants the acting agent once it has reset (and planned)."""

    def on_agent_reset(self, agent: Agent) -> None: ...


@dataclass(eq=False)  # holds an array: compare records by their rows
class EpisodeRecord:
    """One episode of one agent, as `run_episode` saw it.

    `metrics`: the env's end-of-episode metrics (`info["metrics"]` at the last step). The reset
    fields are the reset info's. `segments`: each step's `info["segment"]`, with `subspace` =
    the agent's subspace of its task (-1 for home). `decision_times_s`: the agent's own time per
    step (its reset, e.g. a planner's whole plan, counts towards the first step).
    `reset_time_s` and `step_times_s`: the env's own reset and step wall times."""

    agent: str
    seed: int
    episode_return: float
    steps: int
    terminated: bool
    truncated: bool
    metrics: dict[str, Any]
    resampled_tasks: int
    unreachable_tasks: list[int]
    ik_time_s: float
    candidates_cut: int
    objects: int
    segments: list[dict[str, Any]]
    decision_times_s: list[float]
    sequencing_time_s: float
    subspaces_used: int
    task_subspaces: np.ndarray
    reset_time_s: float
    step_times_s: list[float]
    invalid_actions: int = 0  # steps the env penalised as invalid (`invalid_action`): no segment

    def row(self) -> dict[str, Any]:
        """The record as one flat row: the metrics' fields, then the record's (`return` for
        `episode_return`; segments and task subspaces left out: the sweep stores segments as
        JSON text, see `experiments.trial`)."""
        return {
            **self.metrics,
            "seed": self.seed,
            "return": self.episode_return,
            "steps": self.steps,
            "terminated": self.terminated,
            "truncated": self.truncated,
            "resampled_tasks": self.resampled_tasks,
            "unreachable_tasks": list(self.unreachable_tasks),
            "ik_time_s": self.ik_time_s,
            "candidates_cut": self.candidates_cut,
            "objects": self.objects,
            "decision_times_s": list(self.decision_times_s),
            "sequencing_time_s": self.sequencing_time_s,
            "subspaces_used": self.subspaces_used,
        }


def run_episode(
    env: gym.Env,
    agent: Agent,
    seed: int,
    options: dict[str, Any] | None = None,
    on_step: StepCallback | None = None,
) -> EpisodeRecord:
    """One episode of `agent` on `env` from `env.reset(seed=seed, options=options)` to its end.
    `on_step(obs, reward, terminated, truncated, info)` is called after each step."""
    t0 = time.perf_counter()
    obs, info = env.reset(seed=int(seed), options=options)
    reset_time = time.perf_counter() - t0
    reset_info = {k: info[k] for k in RESET_FIELDS}
    t0 = time.perf_counter()
    agent.reset(obs, info)
    pending = time.perf_counter() - t0  # the agent's reset counts towards its first decision
    if isinstance(env, AgentObserver):
        env.on_agent_reset(agent)
    subspace = np.asarray(agent.task_subspaces(), dtype=np.int64)
    total, decisions, step_times, segments, invalid = 0.0, [], [], [], 0
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action = agent.act(obs, info)
        decisions.append(time.perf_counter() - t0 + pending)
        pending = 0.0
        t0 = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action)
        step_times.append(time.perf_counter() - t0)
        total += float(reward)
        if "segment" in info:
            seg = dict(info["segment"])
            seg["subspace"] = int(subspace[seg["task"]]) if seg["task"] >= 0 else -1
            segments.append(seg)
        else:  # an invalid action the env penalised (`invalid_action`): no move was planned
            invalid += 1
        if on_step is not None:
            on_step(obs, reward, terminated, truncated, info)
    return EpisodeRecord(
        agent=agent.name,
        seed=int(seed),
        episode_return=total,
        steps=len(step_times),
        terminated=bool(terminated),
        truncated=bool(truncated),
        metrics=dict(info["metrics"]),
        resampled_tasks=int(reset_info["resampled_tasks"]),
        unreachable_tasks=[int(t) for t in reset_info["unreachable_tasks"]],
        ik_time_s=float(reset_info["ik_time_s"]),
        candidates_cut=int(reset_info["candidates_cut"]),
        objects=int(reset_info["objects"]),
        segments=segments,
        decision_times_s=decisions,
        sequencing_time_s=float(agent.sequencing_time_s),
        subspaces_used=int(agent.subspaces_used),
        task_subspaces=subspace,
        reset_time_s=reset_time,
        step_times_s=step_times,
        invalid_actions=invalid,
    )


def run_episodes(
    env: gym.Env,
    agent: Agent,
    seeds: Sequence[int],
    label: str | None = None,
    on_step: StepCallback | None = None,
) -> list[EpisodeRecord]:
    """`run_episode` on each seed in turn with one agent (its state carries over, as an agent's
    would); `label`: a progress line per episode on stderr; `on_step` as `run_episode`'s."""
    import sys

    out = []
    for i, seed in enumerate(seeds):
        out.append(run_episode(env, agent, int(seed), on_step=on_step))
        if label is not None:
            print(f"  {label}: episode {i + 1}/{len(seeds)}", file=sys.stderr, flush=True)
    return out


def _finite(values: list[float]) -> list[float]:
    return [v for v in values if math.isfinite(v)]


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def _mean_std(values: list[float]) -> tuple[float | None, float | None]:
    return (float(np.mean(values)), float(np.std(values))) if values else (None, None)


def summarize(records: Sequence[EpisodeRecord | dict[str, Any]]) -> dict[str, Any]:
    """The summary of episodes that every report shares: records, or their rows
    (`EpisodeRecord.row()`, e.g. a sweep's rows read back; at least one episode).

    success over all tasks; per-episode means of the time metrics; max jerk mean and std over
    every successful trajectory, with their median and 95th percentile, in the paper's measure
    (`max_jerk_*`, `motion.measure`) and of the TOPP-RA samples (`max_jerk_toppra_*`); return
    mean and std; segment counts; the median decision time (the agent's own time per step, in
    ms; None if the rows have none)."""
    if not records:
        raise ValueError("summarize needs at least one episode")
    rows = [r.row() if isinstance(r, EpisodeRecord) else r for r in records]
    tasks = sum(r["tasks"] for r in rows)
    segments = int(sum(r["segments"] for r in rows))
    failed = int(sum(r["failed_segments"] for r in rows))
    jerk = _finite([j for r in rows for j in r["max_jerk"]])
    toppra = _finite([j for r in rows for j in r["max_jerk_toppra"]])
    jerk_mean, jerk_std = _mean_std(jerk)
    toppra_mean, toppra_std = _mean_std(toppra)
    decisions = [d for r in rows for d in r.get("decision_times_s") or ()]
    returns = [r["return"] for r in rows]
    return {
        "episodes": len(rows),
        "success_rate": sum(r["tasks_done"] for r in rows) / tasks if tasks else 0.0,
        "motion_planning_time_s": float(np.mean([r["motion_planning_time_s"] for r in rows])),
        "exec_time_per_task_s": float(np.mean([r["exec_time_per_task_s"] for r in rows])),
        "exec_time_vmax_per_task_s": float(np.mean([r["exec_time_vmax_per_task_s"] for r in rows])),
        "max_jerk_mean": jerk_mean,
        "max_jerk_std": jerk_std,
        "max_jerk_median": _quantile(jerk, 0.5),
        "max_jerk_p95": _quantile(jerk, 0.95),
        "max_jerk_toppra_mean": toppra_mean,
        "max_jerk_toppra_std": toppra_std,
        "max_jerk_toppra_median": _quantile(toppra, 0.5),
        "max_jerk_toppra_p95": _quantile(toppra, 0.95),
        "sequencing_time_s": float(np.mean([r["sequencing_time_s"] for r in rows])),
        "subspaces_used": float(np.mean([r["subspaces_used"] for r in rows])),
        "decision_time_ms": float(1000 * np.median(decisions)) if decisions else None,
        "segments": segments,
        "failed_segments": failed,
        "fallback_segments": int(sum(r["fallback_segments"] for r in rows)),
        "segment_success_rate": (segments - failed) / segments if segments else 0.0,
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "truncated_episodes": int(sum(r["truncated"] for r in rows)),
    }
