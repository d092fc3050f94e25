"""A learned policy as an agent: `make_policy_agent(path, env)` for `policy:DIR` names and
`kind: policy` agent files.

The agent acts from `obs` alone (plus the env's public `decomposition` for roadmap seeds and the
optional subspace feature): the network's greedy masked choice, a (task, candidate) slot or home.
Its motion seed follows the HAP roadmap (`seed_paths: roadmap`, the default; through home between
subspaces), or does so except within one subspace (`seed_paths: hybrid`), or is a straight line
(`seed_paths: straight`): `hap_gym.hap.subspaces.Subspaces.seed_path`, under the policy's online
settings (its manifest's: the match threshold its features were trained with). It is an
`agents.base.Agent` without subspaces of its own: a policy has no plan that assigns tasks to
subspaces (its optional subspace feature labels candidates, which is not HAP's match), so
`task_subspaces()` is all -1 and `subspaces_used` 0.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from hap_gym.agents.base import episode_task_count
from hap_gym.config.agents import SEED_KINDS
from hap_gym.envs.actions import seed_waypoints
from hap_gym.learning.inference import LoadedPolicy
from hap_gym.util.paths import data_root


class PolicyAgent:
    """Acts with a loaded policy; `sequencing_time_s` sums its inference time in the episode."""

    subspaces_used = 0

    def __init__(self, policy: LoadedPolicy, env, name: str, seed_paths: str = "roadmap") -> None:
        if seed_paths not in SEED_KINDS:
            raise ValueError(f"{name}: seed_paths must be one of {SEED_KINDS}, got {seed_paths!r}")
        u = env.unwrapped
        self.policy, self.name, self.seed_paths = policy, name, seed_paths
        self.T, self.C = int(u.max_tasks), int(u.max_candidates)
        self.W, self.dof = int(u.max_seed_waypoints), int(u.dof)
        self.q_home = np.asarray(u.q_home, dtype=float).copy()
        self.subspaces = policy.subspaces
        self.within_subspace = seed_paths == "roadmap"
        self.sequencing_time_s = 0.0
        self._n_tasks = 0

    def reset(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> None:
        self.sequencing_time_s = 0.0
        self._n_tasks = episode_task_count(obs["task_status"])

    def task_subspaces(self) -> np.ndarray:
        """All -1: a policy assigns no task to a subspace."""
        return np.full(self._n_tasks, -1, dtype=np.int64)

    def act(self, obs: dict[str, np.ndarray], info: dict[str, Any] | None = None) -> dict:
        t0 = time.perf_counter()
        i = self.policy.index(obs)
        action = self.to_action(i, obs)
        self.sequencing_time_s += time.perf_counter() - t0
        return action

    def to_action(self, i: int, obs: dict[str, np.ndarray]) -> dict[str, Any]:
        """The env's Dict action for a flat index, with its motion seed."""
        T, C = self.T, self.C
        if not 0 <= i <= T * C:
            raise ValueError(f"{self.name}: action index {i} out of range 0..{T * C}")
        q = np.asarray(obs["q"], dtype=float)
        at_home = bool(np.asarray(obs["at_home"]).reshape(-1)[0])
        if i == T * C:
            task, cand, goal = T, 0, self.q_home
        else:
            task, cand = divmod(i, C)
            goal = np.asarray(obs["candidates"], dtype=float).reshape(T, C, -1)[task, cand]
        path = None
        if self.seed_paths != "straight":
            path = self.subspaces.seed_path(q, at_home, goal, task == T, self.within_subspace)
        return {
            "task": int(task),
            "candidate": int(cand),
            **seed_waypoints(path, self.W, self.dof, self.q_home),
        }


def resolve_policy_path(path: str | Path) -> Path:
    """A policy directory: as given, else relative to the project's data root (agent files
    say `path: assets/policies/NAME`)."""
    p = Path(path)
    if p.is_dir() or p.is_absolute():
        return p
    alt = data_root() / p
    return alt if alt.is_dir() else p


def make_policy_agent(
    path: str | Path, env, seed_paths: str | None = None, name: str | None = None
) -> PolicyAgent:
    """The agent of a policy directory (refused with a clear error if built for another env).
    `seed_paths` defaults to the manifest's setting (roadmap if none; manifests written before
    the setting was renamed call it `seeds`)."""
    import torch

    torch.set_num_threads(1)  # a small net: one thread is fastest, above all on a shared CPU
    p = resolve_policy_path(path)
    policy = LoadedPolicy.from_dir(p, env)
    man = policy.manifest
    seed_paths = seed_paths or man.get("seed_paths", man.get("seeds", "roadmap"))
    return PolicyAgent(policy, env, name or f"policy:{path}", seed_paths=seed_paths)
