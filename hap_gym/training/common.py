"""What the training loops share: seed splits and env factories (episodes run through
`runner.run_episode`, summarised by `runner.summarize`).

Seed splits (disjoint, so no reported figure is on a training or validation episode):
- training episodes: `TRAIN_SEED_BASE + 100_000 * S + i` for run seed S (BC/DAgger datasets),
  and PPO's vector envs seeded `TRAIN_SEED_BASE + 100_000 * S + 50_000 + env index`;
- validation (learning curves, checkpoint selection): `VALIDATION_SEEDS`;
- test (`bench policies`, the README figures): seeds from `TEST_SEED_BASE` on.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.envs.actions import learner_masks
from hap_gym.envs.wrappers import DiscreteActions
from hap_gym.learning.features import StraightFree, SubspaceFeature

TRAIN_SEED_BASE = 10_000
VALIDATION_SEED_BASE = 1_000_000
VALIDATION_SEEDS = tuple(range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + 8))
TEST_SEED_BASE = 2_000_000


def train_seed(run_seed: int, i: int) -> int:
    return TRAIN_SEED_BASE + 100_000 * int(run_seed) + int(i)


def learner_env(
    env: str,
    tasks: int,
    max_tasks: int | None = None,
    motion: str = "fast",
    subspace: HAPOnlineSpec | None = None,
    discrete: bool = False,
    straight_free: int = 0,
    motion_settings: dict[str, Any] | None = None,
) -> gym.Env:
    """A bookshelf env as `hap_gym.make_env` makes it (by its registered gym id, so `env.spec`
    says it is nondeterministic: step infos carry wall-clock timings), optionally with the
    straight-line feature over `straight_free` nearest candidates, the subspace feature under
    the online settings `subspace` (the expert's) and `DiscreteActions`; `motion_settings`
    replace fields of the env file's `motion:` section (the env's `motion_settings`)."""
    import hap_gym

    extra = {"motion_settings": dict(motion_settings)} if motion_settings else {}
    out = hap_gym.make_env(env, num_tasks=tasks, max_tasks=max_tasks, motion=motion, **extra)
    if straight_free:
        out = StraightFree(out, straight_free)
    if subspace is not None:
        out = SubspaceFeature(out, subspace)
    if discrete:
        out = DiscreteActions(out)
    return out


class NoIdleHome(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """`DiscreteActions` masks without the zero-cost no-op "home from home" while a task can be
    chosen (the learner's masks: the env allows it, and PPO would learn to idle to truncation)."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    def action_masks(self) -> np.ndarray:
        return learner_masks(self.env.action_masks()[:-1], np.array(self.env.unwrapped.at_home))


class JerkPenalty(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Training-only reward shaping: the env's reward minus `weight` seconds per 1,000 of the
    move's paper-measure max jerk (`info["segment"]["max_jerk"]`; a failed move has none). The
    env's return is execution time and failures only, so nothing else pays for smoothness; the
    validation curve and every evaluation use the env's own reward."""

    def __init__(self, env: gym.Env, weight: float) -> None:
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"jerk penalty weight must be finite and >= 0, not {weight!r}")
        gym.utils.RecordConstructorArgs.__init__(self, weight=weight)
        gym.Wrapper.__init__(self, env)
        self.weight = float(weight)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        jerk = float(info.get("segment", {}).get("max_jerk", math.nan))
        if math.isfinite(jerk):
            reward = float(reward) - self.weight * jerk / 1000.0
        return obs, reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        return self.env.action_masks()


class TaskCountMix(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Training-only: each reset draws the episode's task count uniformly from `counts` (the
    env's `num_tasks` reset option; the env must be made with `max_tasks` >= every count), from
    a generator reseeded by each seeded reset, so a vector env's episodes repeat bit for bit."""

    def __init__(self, env: gym.Env, counts: tuple[int, ...]) -> None:
        counts = tuple(int(c) for c in counts)
        top = int(env.unwrapped.max_tasks)
        if not counts or min(counts) < 1 or max(counts) > top:
            raise ValueError(f"task counts must be in 1..{top} (the env's max_tasks), got {counts}")
        gym.utils.RecordConstructorArgs.__init__(self, counts=counts)
        gym.Wrapper.__init__(self, env)
        self.counts = np.asarray(counts, dtype=np.int64)
        self._rng = np.random.default_rng(0)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([int(seed), 0x7A5C])  # its own stream of the seed
        n = int(self.counts[self._rng.integers(len(self.counts))])
        return self.env.reset(seed=seed, options={"num_tasks": n, **(options or {})})

    def action_masks(self) -> np.ndarray:
        return self.env.action_masks()


@dataclass
class EnvFactory:
    """A picklable env constructor for SubprocVecEnv workers (`jerk_penalty` > 0: the
    training reward is shaped by `JerkPenalty`)."""

    env_name: str
    tasks: int
    max_tasks: int | None
    motion: str
    subspace: HAPOnlineSpec | None  # the subspace feature's online settings (None: no feature)
    jerk_penalty: float = 0.0
    straight_free: int = 0  # the straight-line feature's candidate count (0: off)
    motion_settings: dict[str, Any] | None = None  # over the env file's motion: section
    task_mix: tuple[int, ...] | None = None  # each episode's count drawn from these (None: tasks)

    def __call__(self) -> gym.Env:
        torch.set_num_threads(1)
        top = self.max_tasks
        if self.task_mix:
            top = max(top or self.tasks, *self.task_mix)
        raw = learner_env(
            self.env_name, self.tasks, top, self.motion, self.subspace, True,
            self.straight_free, self.motion_settings,
        )  # fmt: skip
        if self.task_mix:
            raw = TaskCountMix(raw, self.task_mix)
        env = NoIdleHome(raw)
        return JerkPenalty(env, self.jerk_penalty) if self.jerk_penalty > 0 else env
