"""Agents that act in the bookshelf envs: HAP as the expert, the baselines, greedy, random and
learned policies.

`make(name, env)` builds the agent of `agents/<name>.yaml`, of a YAML path, or of `policy:DIR`
(a trained policy's directory). Agent files are validated by `hap_gym.config.agents`. Every
agent is an `Agent` (`agents.base`); the planners are also `Expert`s."""

from __future__ import annotations

from hap_gym.agents.base import Agent, AgentWrapper, Expert
from hap_gym.agents.planners import PLANNER_CONFIGS, SequencerAgent, make_sequencer
from hap_gym.config.agents import (
    AgentConfig,
    AgentConfigError,
    PolicyAgentConfig,
    available_agents,
    load_agent_config,
)
from hap_gym.config.spec import resolve_data_path

POLICY_PREFIX = "policy:"


def make(name: str, env) -> Agent:
    """The agent named `name` for `env`: `agents/<name>.yaml`, a YAML path, or `policy:DIR`."""
    if name.startswith(POLICY_PREFIX):
        path = name[len(POLICY_PREFIX) :]
        if not path:
            raise AgentConfigError(f"agent {name!r}: give the policy directory, policy:DIR")
        return _make_policy(path, env, name=name)
    return make_from_config(load_agent_config(name), env, name)


def make_from_config(cfg: AgentConfig, env, name: str | None = None) -> Agent:
    """The agent of a validated agent file for `env`."""
    name = name or cfg.kind
    if isinstance(cfg, PolicyAgentConfig):
        return _make_policy(str(resolve_data_path(cfg.path)), env, cfg.seed_paths, name)
    if isinstance(cfg, PLANNER_CONFIGS):
        decomposition = getattr(env.unwrapped, "decomposition", None)
        return SequencerAgent(env, make_sequencer(cfg, decomposition, name=name), name)
    raise AgentConfigError(f"{cfg.source}: kind {cfg.kind!r} has no agent")


def _make_policy(path: str, env, seed_paths: str | None = None, name: str | None = None) -> Agent:
    try:  # learned policies need torch: imported only when one is asked for
        from hap_gym.agents.policy import make_policy_agent
    except ModuleNotFoundError as e:
        if e.name != "hap_gym.agents.policy":
            raise
        raise AgentConfigError(
            f"policy agent {path!r}: this hap-gym has no learned-policy support"
        ) from None
    return make_policy_agent(path, env, seed_paths=seed_paths, name=name)


__all__ = [
    "Agent",
    "AgentConfigError",
    "AgentWrapper",
    "Expert",
    "SequencerAgent",
    "available_agents",
    "load_agent_config",
    "make",
    "make_from_config",
    "make_sequencer",
]
