"""Agents that act in `BookshelfEnv`: HAP as the expert, the baselines, greedy and random.

An agent has `reset(obs, info)` and `act(obs, info) -> action`. The planning agents build a
`sequencing.Problem` from the env's episode at reset (its candidates are the env's, so the online
IK is timed once, by the env, and added to every method's sequencing time), plan once, and then
emit the plan step by step. `expert_action` replans from the current state: "what would this agent
do from here", for imitation learning.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hap_gym.envs.bookshelf import BookshelfEnv
from hap_gym.hap.sequencer import HAPOnlineSettings, HAPSequencer
from hap_gym.sequencing.problem import HOME, PENDING, Plan, Problem, Sequencer, Step
from hap_gym.sequencing.sequencers import (
    ClusterRTSPSequencer,
    GreedySequencer,
    RandomSequencer,
    RoboTSPSequencer,
)
from hap_gym.util.paths import agents_dir

KINDS = ("hap", "robotsp", "cluster-rtsp", "greedy", "random", "policy")


def available_agents() -> list[str]:
    return sorted(p.stem for p in agents_dir().glob("*.yaml"))


def load_agent_config(name: str) -> dict[str, Any]:
    path = Path(name) if name.endswith((".yaml", ".yml")) else agents_dir() / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"unknown agent {name!r}: known are {available_agents()}")
    cfg = yaml.safe_load(path.read_text()) or {}
    kind = cfg.get("kind")
    if kind not in KINDS:
        raise ValueError(f"{path}: kind: must be one of {KINDS}, got {kind!r}")
    if cfg.get("seeds", "straight") not in ("roadmap", "straight"):
        raise ValueError(f"{path}: seeds: must be 'roadmap' or 'straight'")
    cfg["_path"] = str(path)
    return cfg


def make_sequencer(name: str, decomposition=None) -> Sequencer:
    """The sequencer named by `agents/<name>.yaml`."""
    cfg = load_agent_config(name)
    kind = cfg["kind"]
    if kind == "hap":
        if decomposition is None:
            raise ValueError(f"agent {name!r} needs the env's HAP decomposition")
        try:
            online = HAPOnlineSettings.from_dict(
                {**cfg.get("online", {}), "roadmap_seeds": cfg.get("seeds") == "roadmap"}
            )
        except (TypeError, ValueError) as e:
            raise ValueError(f"{cfg['_path']}: online: {e}") from None
        return HAPSequencer(decomposition, online, name=name)
    if kind == "robotsp":
        return RoboTSPSequencer()
    if kind == "cluster-rtsp":
        return ClusterRTSPSequencer(
            seed=int(cfg.get("seed", 0)), kmax_cluster=cfg.get("kmax_cluster")
        )
    if kind == "greedy":
        return GreedySequencer()
    return RandomSequencer(seed=int(cfg.get("seed", 0)))


class SequencerAgent:
    """Plans the whole episode with a sequencer at reset, then acts the plan out."""

    def __init__(self, env, sequencer: Sequencer, name: str) -> None:
        self.env: BookshelfEnv = env.unwrapped
        self.sequencer, self.name = sequencer, name
        self.plan: Plan | None = None
        self.queue: list[Step] = []
        self.sequencing_time_s = 0.0

    def problem(self) -> Problem:
        """The env's current state as a sequencing problem over its pending tasks."""
        problem, self._task_ids = self.env.problem()
        return problem

    def reset(self, obs=None, info=None) -> None:
        self.plan = self.sequencer.plan(self.problem())
        self.sequencing_time_s = self.plan.sequencing_time_s
        self.queue = [self._remap(s) for s in self.plan.steps]
        self._expected_q = self.env.ep.q.copy()

    def _remap(self, s: Step) -> Step:
        task = s.task if s.task == HOME else int(self._task_ids[s.task])
        return Step(task, s.goal, s.base_index, s.seed, s.subspace)

    def act(self, obs=None, info=None) -> dict[str, Any]:
        env = self.env
        masks = env.action_masks()
        while self.queue:
            s = self.queue[0]
            if s.task != HOME and env.ep.status[s.task] != PENDING:
                self.queue.pop(0)
                continue
            action = self._action(s)
            if action is None:  # needs a base change away from home: go home first
                return self._home_action()
            if s.task == HOME or masks["candidate"][s.task, action["candidate"]]:
                self.queue.pop(0)
                return action
            return self._home_action()
        return self._sweep_action()

    def _sweep_action(self) -> dict[str, Any]:
        """After the plan: a task the plan left out (e.g. a baseline's task that is reachable only
        from another base pose) is still attempted, from home with its candidate closest to home,
        so every task ends done or failed. Then home."""
        env = self.env
        ep = env.ep
        left = np.flatnonzero(ep.status[: env.n_tasks] == PENDING)
        if len(left) == 0 or not env.at_home:
            return self._home_action()
        t = int(left[0])
        n = int(ep.slot_count[t]) if ep.slot_count[t] > 0 else 1
        c = int(np.argmin(np.linalg.norm(ep.slots[t, :n] - env.q_home, axis=1)))
        return {"task": t, "candidate": c, "seed_length": 0, "seed": self._empty_seed()}

    def _home_action(self) -> dict[str, Any]:
        return {
            "task": self.env.max_tasks,
            "candidate": 0,
            "seed_length": 0,
            "seed": self._empty_seed(),
        }

    def _empty_seed(self) -> np.ndarray:
        env = self.env
        return np.broadcast_to(env.q_home, (env.max_seed_waypoints, env.dof)).copy()

    def _action(self, s: Step) -> dict[str, Any] | None:
        env = self.env
        ep = env.ep
        seed = self._seed_waypoints(s, ep.q)
        if s.task == HOME:
            return {"task": env.max_tasks, "candidate": 0, **seed}
        match = np.flatnonzero(
            (np.abs(ep.slots[s.task] - s.goal).max(axis=1) < 1e-12)
            & (ep.slot_base[s.task] == s.base_index)
        )
        if len(match) == 0:
            raise RuntimeError(f"{self.name}: planned goal of task {s.task} is not a candidate")
        if s.base_index != ep.base and not env.at_home:
            return None
        return {"task": int(s.task), "candidate": int(match[0]), **seed}

    def _seed_waypoints(self, s: Step, q_now: np.ndarray) -> dict[str, Any]:
        """Interior waypoints of the planned seed, if it starts where the robot is."""
        env = self.env
        W = env.max_seed_waypoints
        out = self._empty_seed()
        if s.seed is None or len(s.seed) <= 2 or np.abs(s.seed[0] - q_now).max() > 1e-9:
            return {"seed": out, "seed_length": 0}
        inner = s.seed[1:-1]
        if len(inner) > W:
            inner = inner[np.round(np.linspace(0, len(inner) - 1, W)).astype(int)]
        out[: len(inner)] = inner
        return {"seed": out, "seed_length": len(inner)}

    def expert_action(self, obs=None, info=None) -> dict[str, Any]:
        """What this agent would do from the env's current state (replans, keeps its own plan)."""
        pending = (self.env.ep.status == PENDING).any()
        if not pending:
            return self._home_action()
        plan = self.sequencer.plan(self.problem())
        step = self._remap(plan.steps[0])
        action = self._action(step)
        return action if action is not None else self._home_action()


def make(name: str, env):
    """Build the agent named by `agents/<name>.yaml` for `env`."""
    if name.startswith("policy:") or load_agent_config(name)["kind"] == "policy":
        from hap_gym.agents.policy import make_policy_agent

        if name.startswith("policy:"):
            return make_policy_agent(name.split(":", 1)[1], env, name=name)
        cfg = load_agent_config(name)
        return make_policy_agent(cfg["path"], env, seeds=cfg.get("seeds"), name=name)
    unwrapped = env.unwrapped
    seq = make_sequencer(name, getattr(unwrapped, "decomposition", None))
    return SequencerAgent(env, seq, name)
