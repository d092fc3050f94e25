"""`hap-gym bench policies` (agents, learned or planned, on held-out test seeds) and
`hap-gym bench train` (PPO env steps per second with K subprocess envs)."""

from __future__ import annotations

import time
from typing import Any

from hap_gym.training.common import TEST_SEED_BASE, make_env, run_agent_episode, summarize_episodes

POLICY_FIELDS = (
    "mean_return",
    "success_rate",
    "exec_time_per_task_s",
    "max_jerk_mean",
    "decision_time_ms",
)


def bench_policies(
    env_name: str,
    agents: list[str],
    episodes: int,
    tasks: int,
    seed: int = TEST_SEED_BASE,
    motion: str = "fast",
    progress: bool = True,
) -> dict[str, Any]:
    """Every agent on the same episodes (seeds seed .. seed + episodes - 1); per agent the mean
    return, success rate, execution time per task, max jerk and median decision time (the
    agent's own inference or planning per step: a planner plans at reset, so its first step
    carries the plan)."""
    import sys

    from hap_gym.agents import make as make_agent

    if not agents:
        raise ValueError("--agents: give at least one agent")
    if episodes < 1 or tasks < 1:
        raise ValueError("--episodes and --tasks must be >= 1")
    env = make_env(env_name, tasks, motion=motion)
    out: dict[str, Any] = {}
    try:
        for name in agents:
            agent = make_agent(name, env)
            eps = []
            for e in range(episodes):
                eps.append(run_agent_episode(env, _Timed(agent), seed + e))
                if progress:
                    print(f"  {name}: episode {e + 1}/{episodes}", file=sys.stderr, flush=True)
            s = summarize_episodes(eps)
            out[name] = {k: s[k] for k in POLICY_FIELDS} | {
                "std_return": s["std_return"],
                "truncated_episodes": s["truncated_episodes"],
                "failed_segments": s["failed_segments"],
            }
    finally:
        env.close()
    return {
        "env": env_name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "motion": motion,
        "agents": out,
    }


class _Timed:
    """Times an agent's decisions: reset (a planner's whole plan) counts towards its first
    step, so planners and learned policies are timed alike."""

    def __init__(self, agent) -> None:
        self.agent = agent
        self.decision_times_s: list[float] = []
        self._pending = 0.0

    @property
    def sequencing_time_s(self) -> float:
        return float(getattr(self.agent, "sequencing_time_s", 0.0))

    def reset(self, obs, info) -> None:
        t0 = time.perf_counter()
        self.agent.reset(obs, info)
        self._pending = time.perf_counter() - t0
        self.decision_times_s = []

    def act(self, obs, info):
        t0 = time.perf_counter()
        a = self.agent.act(obs, info)
        self.decision_times_s.append(time.perf_counter() - t0 + self._pending)
        self._pending = 0.0
        return a


def bench_train(
    env_name: str, policy: str, envs: int, timesteps: int, tasks: int = 10, seed: int = 0
) -> dict[str, Any]:
    """PPO env steps per second (rollouts and updates, after the envs are built)."""
    import torch

    from hap_gym.learning.features import feature_spec_for
    from hap_gym.learning.networks import PointerNet
    from hap_gym.training.common import EnvFactory
    from hap_gym.training.ppo import PPOSettings, make_model, make_vec_env

    torch.set_num_threads(1)
    st = PPOSettings()
    t0 = time.perf_counter()
    vec = make_vec_env(EnvFactory(env_name, tasks, None, "fast", False), envs, seed=seed)
    setup = time.perf_counter() - t0
    net_cfg = None
    if policy == "pointer":
        probe = make_env(env_name, tasks, motion="fast")
        net_cfg = PointerNet(feature_spec_for(probe)).config()
        probe.close()
    model = make_model(vec, policy, st, seed, net_cfg)
    t0 = time.perf_counter()
    model.learn(timesteps)
    dt = time.perf_counter() - t0
    vec.close()
    return {
        "env": env_name,
        "policy": policy,
        "envs": envs,
        "tasks": tasks,
        "timesteps": int(model.num_timesteps),
        "seconds": dt,
        "env_steps_per_s": model.num_timesteps / dt,
        "setup_s": setup,
        "ppo": st.to_dict(),
    }


def run_bench(args) -> dict[str, Any]:
    """The CLI's `bench policies|train` dispatch (report learned policies on test seeds:
    `--seed 2000000`, `common.TEST_SEED_BASE`; training and validation never use them)."""
    if args.what == "policies":
        agents = [a.strip() for a in (args.agents or "").split(",") if a.strip()]
        return bench_policies(
            args.env, agents, args.episodes, int(args.tasks), args.seed, args.motion
        )
    tasks = 10 if str(args.tasks) == "30" else int(args.tasks)
    return bench_train(args.env, args.policy, args.envs, args.timesteps, tasks, args.seed)
