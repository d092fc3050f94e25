"""What every agent is: the `Agent` protocol that `agents.make` returns and every episode loop
reads, so no caller probes an agent with `getattr`.

An agent acts from the env's `obs` and `info` (the env's Dict action), reports its own planning or
inference time in the episode and, if it plans with HAP's subspaces, the subspace its own plan
gives each task (traces and sweep rows show the acting agent's subspaces, not a second
matcher's). An `Expert` can also say what it would do from the current state (the label of
imitation learning).
"""

from __future__ import annotations

from typing import Any, Protocol, runtime_checkable

import numpy as np

from hap_gym.sequencing.problem import PADDING


@runtime_checkable
class Agent(Protocol):
    """An agent of the bookshelf envs.

    - `reset(obs, info)` at the start of an episode (a planner plans here);
    - `act(obs, info)`: the env's Dict action (task, candidate, seed_length, seed);
    - `sequencing_time_s`: the agent's own planning or inference time in this episode;
    - `subspaces_used`: HAP subspaces its plan enters (0 when the agent has none);
    - `task_subspaces()`: per env task index of the episode, the subspace the agent's own plan
      assigns it, -1 for none (all -1 for an agent without subspaces)."""

    name: str
    sequencing_time_s: float
    subspaces_used: int

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None: ...

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]: ...

    def task_subspaces(self) -> np.ndarray: ...


@runtime_checkable
class Expert(Agent, Protocol):
    """An agent that can label any state: `expert_action(obs, info)` is what it would do from
    here (replanning from the current state), without changing its own plan."""

    def expert_action(self, obs: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]: ...


class AgentWrapper:
    """An agent around another one (as Gymnasium's `Wrapper` is an env around an env): it reports
    the inner agent's times and subspaces and passes `reset` and `act` through; a subclass
    overrides what it changes (recording the actions, delaying the reset, ...)."""

    def __init__(self, agent: Agent) -> None:
        self.agent = agent
        self.name = agent.name

    @property
    def sequencing_time_s(self) -> float:
        return self.agent.sequencing_time_s

    @property
    def subspaces_used(self) -> int:
        return self.agent.subspaces_used

    def task_subspaces(self) -> np.ndarray:
        return self.agent.task_subspaces()

    def reset(self, obs: dict[str, Any], info: dict[str, Any]) -> None:
        self.agent.reset(obs, info)

    def act(self, obs: dict[str, Any], info: dict[str, Any]) -> dict[str, Any]:
        return self.agent.act(obs, info)


def episode_task_count(task_status: np.ndarray) -> int:
    """The episode's task count from an observation's `task_status` (its padding slots follow
    the episode's tasks)."""
    live = np.flatnonzero(np.asarray(task_status).reshape(-1) != PADDING)
    return int(live[-1]) + 1 if len(live) else 0
