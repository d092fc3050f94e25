"""Roll agents out in the environment and summarise their episodes the way the paper reports."""

from __future__ import annotations

import sys
from typing import Any

import gymnasium as gym
import numpy as np

from hap_gym.agents import make as make_agent
from hap_gym.spec import load_env_spec
from hap_gym.tracing import run_episode


def gym_id(env: str) -> str:
    """Gymnasium id of an env spec name (or the id itself)."""
    if "/" in env:
        return env
    return load_env_spec(env).gym_id


def rollout(
    env_name: str,
    agent_name: str,
    episodes: int,
    tasks: int,
    seed: int,
    motion: str = "full",
    progress: bool = True,
    env: gym.Env | None = None,
) -> list[dict]:
    """`episodes` episodes of one agent on seeds seed, seed+1, ..."""
    import hap_gym  # noqa: F401

    own = env is None
    if own:
        env = gym.make(gym_id(env_name), num_tasks=tasks, motion=motion)
    agent = make_agent(agent_name, env)
    out = []
    try:
        for e in range(episodes):
            if progress:
                print(f"  {agent_name}: episode {e + 1}/{episodes}", file=sys.stderr, flush=True)
            out.append(run_episode(env, agent, seed + e))
    finally:
        if own:
            env.close()
    return out


def summarize(episodes: list[dict]) -> dict[str, Any]:
    """The paper's metrics over episodes (jerk over all successful trajectories)."""
    jerk = [j for e in episodes for j in e["max_jerk"]]
    tasks = sum(e["tasks"] for e in episodes)
    return {
        "episodes": len(episodes),
        "success_rate": sum(e["tasks_done"] for e in episodes) / tasks if tasks else 0.0,
        "motion_planning_time_s": float(np.mean([e["motion_planning_time_s"] for e in episodes])),
        "exec_time_per_task_s": float(np.mean([e["exec_time_per_task_s"] for e in episodes])),
        "max_jerk_mean": float(np.mean(jerk)) if jerk else None,
        "max_jerk_std": float(np.std(jerk)) if jerk else None,
        "sequencing_time_s": float(np.mean([e["sequencing_time_s"] for e in episodes])),
        "subspaces_used": float(np.mean([e.get("subspaces_used", 0) for e in episodes])),
        "failed_segments": int(sum(e["failed_segments"] for e in episodes)),
        "fallback_segments": int(sum(e["fallback_segments"] for e in episodes)),
        "segments": int(sum(e["segments"] for e in episodes)),
        "return_mean": float(np.mean([e["return"] for e in episodes])),
        "truncated_episodes": int(sum(e["truncated"] for e in episodes)),
    }
