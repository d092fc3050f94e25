"""Agents that act in the bookshelf envs: HAP as the expert, the baselines, greedy and random.

`make(name, env)` builds the agent of `agents/<name>.yaml` (or a YAML path)."""

from __future__ import annotations

from hap_gym.agents.planners import (
    SequencerAgent,
    available_agents,
    load_agent_config,
    make,
    make_sequencer,
)

__all__ = ["SequencerAgent", "available_agents", "load_agent_config", "make", "make_sequencer"]
