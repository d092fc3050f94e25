"""Planning agents for `BookshelfEnv`: HAP as the expert, the baselines, greedy and random.

A `SequencerAgent` is an `Expert` (`agents.base`): `reset(obs, info)`, `act(obs, info) ->
action`, `expert_action`, its sequencing time and the subspaces its plan gives the tasks. It acts
from `obs` and `info` (candidates, their bases and masks, task status, configuration, at home)
and the env's spaces (max tasks, candidates, seed waypoints); at planning time it asks the public
`env.unwrapped.problem()` for the episode as a `sequencing.Problem` (every pending task's full
candidate sets per base, the home configuration). The env's candidates are used, so the online IK
is timed once, by the env, and added to every method's sequencing time. A planner plans once at
reset and then emits the plan step by step; `expert_action` replans from the current state ("what
would this agent do from here"), for imitation learning.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hap_gym.agents.base import episode_task_count
from hap_gym.config.agents import (
    AgentConfig,
    ClusterRTSPAgentConfig,
    GreedyAgentConfig,
    HAPAgentConfig,
    RandomAgentConfig,
    RoboTSPAgentConfig,
    load_agent_config,
)
from hap_gym.envs.actions import seed_waypoints
from hap_gym.hap.sequencer import HAPSequencer
from hap_gym.sequencing.problem import HOME, PENDING, Plan, Problem, Sequencer, Step
from hap_gym.sequencing.sequencers import (
    ClusterRTSPSequencer,
    GreedySequencer,
    RandomSequencer,
    RoboTSPSequencer,
)

PLANNER_CONFIGS = (
    HAPAgentConfig,
    RoboTSPAgentConfig,
    ClusterRTSPAgentConfig,
    GreedyAgentConfig,
    RandomAgentConfig,
)


def make_sequencer(agent: str | AgentConfig, decomposition=None, name: str | None = None):
    """The sequencer of an agent file (`agents/<name>.yaml`, a YAML path, or a loaded config)."""
    cfg = load_agent_config(agent) if isinstance(agent, str) else agent
    name = name or (agent if isinstance(agent, str) else cfg.kind)
    if isinstance(cfg, HAPAgentConfig):
        if decomposition is None:
            raise ValueError(f"agent {name!r} needs the env's HAP decomposition")
        return HAPSequencer(decomposition, cfg.online, cfg.seed_paths == "roadmap", name=name)
    if isinstance(cfg, RoboTSPAgentConfig):
        return RoboTSPSequencer()
    if isinstance(cfg, ClusterRTSPAgentConfig):
        return ClusterRTSPSequencer(seed=cfg.seed, kmax_cluster=cfg.kmax_cluster)
    if isinstance(cfg, GreedyAgentConfig):
        return GreedySequencer()
    if isinstance(cfg, RandomAgentConfig):
        return RandomSequencer(seed=cfg.seed)
    raise ValueError(f"{cfg.source}: kind {cfg.kind!r} is not a planner")


class SequencerAgent:
    """Plans the whole episode with a sequencer at reset, then acts the plan out.

    It keeps the env only to call `env.unwrapped.problem()` when it plans and to read the shapes
    of its spaces; everything else comes from `obs` (also when flattened by `DiscreteActions`,
    whose arrays it views in the env's Dict shapes)."""

    def __init__(self, env, sequencer: Sequencer, name: str) -> None:
        self.env = env
        self.sequencer, self.name = sequencer, name
        base = env.unwrapped
        act = base.action_space
        self.max_tasks = int(act["task"].n) - 1
        self.max_candidates = int(act["candidate"].n)
        self.max_seed_waypoints, self.dof = (int(n) for n in act["seed"].shape)
        self._shapes = {k: sp.shape for k, sp in base.observation_space.spaces.items()}
        self.plan: Plan | None = None
        self.queue: list[Step] = []
        self.sequencing_time_s = 0.0
        self.q_home: np.ndarray | None = None
        self._task_ids = np.zeros(0, dtype=np.int64)
        self._subspaces = np.zeros(0, dtype=np.int64)  # per env task: the reset plan's subspace

    @property
    def subspaces_used(self) -> int:
        """HAP subspaces the episode's plan enters (0 for the baselines, or before a plan)."""
        return 0 if self.plan is None else int(self.plan.subspaces_used)

    def task_subspaces(self) -> np.ndarray:
        """Per env task of the episode: the subspace the reset plan assigns it (HAP's match,
        `plan.info["matched"]`), -1 for none; all -1 for a sequencer without subspaces."""
        return self._subspaces.copy()

    def problem(self) -> Problem:
        """The env's current state as a sequencing problem over its pending tasks (the env's
        public `problem()`); remembers which env task each problem task is."""
        problem, self._task_ids = self.env.unwrapped.problem()
        self.q_home = np.asarray(problem.q_home, dtype=float)
        return problem

    def _view(self, obs: dict[str, Any]) -> dict[str, np.ndarray]:
        return {k: np.asarray(obs[k]).reshape(self._shapes[k]) for k in self._shapes}

    def reset(self, obs, info=None) -> None:
        self.plan = self.sequencer.plan(self.problem())
        self.sequencing_time_s = self.plan.sequencing_time_s
        self.queue = [self._remap(s) for s in self.plan.steps]
        n = episode_task_count(self._view(obs)["task_status"])
        self._subspaces = np.full(n, -1, dtype=np.int64)
        for t, k in self.plan.info.get("matched", {}).items():
            self._subspaces[int(self._task_ids[int(t)])] = int(k)

    def _remap(self, s: Step) -> Step:
        task = s.task if s.task == HOME else int(self._task_ids[s.task])
        return Step(task, s.goal, s.base_index, s.seed, s.subspace)

    def act(self, obs, info=None) -> dict[str, Any]:
        """The plan's next step that is still possible, from the observation."""
        o = self._view(obs)
        if self.q_home is None:
            raise RuntimeError(f"{self.name}: call reset(obs, info) at the start of an episode")
        status, mask = o["task_status"], o["candidate_mask"].astype(bool)
        while self.queue:
            s = self.queue[0]
            if s.task != HOME and status[s.task] != PENDING:
                self.queue.pop(0)
                continue
            action = self._action(s, o)
            if s.task == HOME or mask[s.task, action["candidate"]]:
                self.queue.pop(0)
                return action
            return self._home_action()  # its base differs and the robot is not home: go first
        return self._sweep_action(o)

    def _sweep_action(self, o: dict[str, np.ndarray]) -> dict[str, Any]:
        """After the plan: a task the plan left out (e.g. a baseline's task that is reachable only
        from another base pose) is still attempted, from home with its candidate closest to home,
        so every task ends done or failed. Then home."""
        left = np.flatnonzero(o["task_status"] == PENDING)
        if len(left) == 0 or not o["at_home"][0]:
            return self._home_action()
        t = int(left[0])
        n = int(o["candidate_count"][t]) if o["candidate_count"][t] > 0 else 1
        c = int(np.argmin(np.linalg.norm(o["candidates"][t, :n] - self.q_home, axis=1)))
        return {"task": t, "candidate": c, "seed_length": 0, "seed": self._empty_seed()}

    def _home_action(self) -> dict[str, Any]:
        return {
            "task": self.max_tasks,
            "candidate": 0,
            "seed_length": 0,
            "seed": self._empty_seed(),
        }

    def _empty_seed(self) -> np.ndarray:
        return np.broadcast_to(self.q_home, (self.max_seed_waypoints, self.dof)).copy()

    def _action(self, s: Step, o: dict[str, np.ndarray]) -> dict[str, Any]:
        """The action of a planned step: its goal's candidate slot and its seed's waypoints."""
        seed = self._seed_waypoints(s, o["q"])
        if s.task == HOME:
            return {"task": self.max_tasks, "candidate": 0, **seed}
        match = np.flatnonzero(
            (np.abs(o["candidates"][s.task] - s.goal).max(axis=1) < 1e-12)
            & (o["candidate_base"][s.task] == s.base_index)
        )
        if len(match) == 0:
            raise RuntimeError(f"{self.name}: planned goal of task {s.task} is not a candidate")
        return {"task": int(s.task), "candidate": int(match[0]), **seed}

    def _seed_waypoints(self, s: Step, q_now: np.ndarray) -> dict[str, Any]:
        """Interior waypoints of the planned seed, if it starts where the robot is."""
        starts_here = s.seed is not None and np.abs(s.seed[0] - q_now).max() <= 1e-9
        return seed_waypoints(
            s.seed if starts_here else None, self.max_seed_waypoints, self.dof, self.q_home
        )

    def expert_action(self, obs, info=None) -> dict[str, Any]:
        """What this agent would do from the current state: replans from `problem()` (which
        starts where the robot is) and returns the new plan's first step; its own plan is kept."""
        o = self._view(obs)
        plan_problem = self.problem()
        if not (o["task_status"] == PENDING).any():
            return self._home_action()
        step = self._remap(self.sequencer.plan(plan_problem).steps[0])
        action = self._action(step, o)
        if step.task != HOME and not o["candidate_mask"][step.task, action["candidate"]]:
            return self._home_action()
        return action
