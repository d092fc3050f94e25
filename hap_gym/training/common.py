"""What the training loops share: seed splits, env factories, evaluation on validation seeds.

Seed splits (disjoint, so no reported figure is on a training or validation episode):
- training episodes: `TRAIN_SEED_BASE + 100_000 * S + i` for run seed S (BC/DAgger datasets),
  and PPO's vector envs seeded `TRAIN_SEED_BASE + 100_000 * S + 50_000 + env index`;
- validation (learning curves, checkpoint selection): `VALIDATION_SEEDS`;
- test (`bench policies`, the README figures): seeds from `TEST_SEED_BASE` on.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.config.spec import load_env_spec
from hap_gym.envs.actions import learner_masks
from hap_gym.envs.bookshelf import BookshelfEnv
from hap_gym.envs.wrappers import DiscreteActions
from hap_gym.learning.features import SubspaceFeature

TRAIN_SEED_BASE = 10_000
VALIDATION_SEED_BASE = 1_000_000
VALIDATION_SEEDS = tuple(range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 8))
TEST_SEED_BASE = 2_000_000


def train_seed(run_seed: int, i: int) -> int:
    return TRAIN_SEED_BASE + 100_000 * int(run_seed) + int(i)


def episode_metrics(info: dict[str, Any]) -> dict[str, Any]:
    """The env's end-of-episode metrics (`info["metrics"]` at the last step)."""
    if "metrics" in info:
        return info["metrics"]
    raise KeyError("info has no episode metrics: 'metrics' is set at an episode's last step")


def make_env(
    env_name: str,
    tasks: int,
    max_tasks: int | None = None,
    motion: str = "fast",
    subspace: HAPOnlineSpec | None = None,
    discrete: bool = False,
) -> gym.Env:
    """A bookshelf env by its registered gym id (so `env.spec` says it is nondeterministic: step
    infos carry wall-clock timings), optionally with the subspace feature under the online
    settings `subspace` (the expert's) and `DiscreteActions`."""
    gym_id = load_env_spec(env_name).gym_id
    if gym_id in gym.registry:
        env: gym.Env = gym.make(gym_id, num_tasks=tasks, max_tasks=max_tasks, motion=motion)
    else:
        env = BookshelfEnv(env_name, num_tasks=tasks, max_tasks=max_tasks, motion=motion)
    if subspace is not None:
        env = SubspaceFeature(env, subspace)
    if discrete:
        env = DiscreteActions(env)
    return env


class NoIdleHome(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """`DiscreteActions` masks without the zero-cost no-op "home from home" while a task can be
    chosen (the learner's masks: the env allows it, and PPO would learn to idle to truncation)."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def action_masks(self) -> np.ndarray:
        return learner_masks(self.env.action_masks()[:-1], np.array(self.env.unwrapped.at_home))


@dataclass
class EnvFactory:
    """A picklable env constructor for SubprocVecEnv workers."""

    env_name: str
    tasks: int
    max_tasks: int | None
    motion: str
    subspace: HAPOnlineSpec | None  # the subspace feature's online settings (None: no feature)

    def __call__(self) -> gym.Env:
        torch.set_num_threads(1)
        return NoIdleHome(
            make_env(self.env_name, self.tasks, self.max_tasks, self.motion, self.subspace, True)
        )


def run_agent_episode(env: gym.Env, agent: Any, seed: int, num_tasks: int | None = None):
    """One episode of an agent (reset/act); metrics + return + decision times."""
    options = None if num_tasks is None else {"num_tasks": int(num_tasks)}
    obs, info = env.reset(seed=int(seed), options=options)
    agent.reset(obs, info)
    total, steps, done = 0.0, 0, False
    decisions = []
    truncated = False
    while not done:
        t0 = time.perf_counter()
        a = agent.act(obs, info)
        decisions.append(time.perf_counter() - t0)
        obs, r, term, truncated, info = env.step(a)
        total += float(r)
        steps += 1
        done = term or truncated
    m = episode_metrics(info)
    own = getattr(agent, "decision_times_s", None)
    return {
        **m,
        "seed": int(seed),
        "return": total,
        "steps": steps,
        "truncated": bool(truncated),
        "decision_times_s": list(own) if own else decisions,
        "sequencing_time_s": float(getattr(agent, "sequencing_time_s", 0.0)),
    }


def summarize_episodes(eps: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean return, success rate, execution time per task, max jerk, decision time (median)."""
    tasks = sum(e["tasks"] for e in eps)
    jerk = [j for e in eps for j in e["max_jerk"] if math.isfinite(j)]
    dec = [d for e in eps for d in e["decision_times_s"]]
    return {
        "episodes": len(eps),
        "mean_return": float(np.mean([e["return"] for e in eps])),
        "std_return": float(np.std([e["return"] for e in eps])),
        "success_rate": sum(e["tasks_done"] for e in eps) / tasks if tasks else 0.0,
        "exec_time_per_task_s": float(np.mean([e["exec_time_per_task_s"] for e in eps])),
        "max_jerk_mean": float(np.mean(jerk)) if jerk else None,
        "decision_time_ms": float(1000 * np.median(dec)) if dec else None,
        "truncated_episodes": int(sum(e["truncated"] for e in eps)),
        "failed_segments": int(sum(e["failed_segments"] for e in eps)),
    }
