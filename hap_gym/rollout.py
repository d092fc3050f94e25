"""Roll agents out in the environment and record comparisons of several agents into one Rerun
file (episodes by `runner.run_episode`, summarised by `runner.summarize`)."""

from __future__ import annotations

import uuid
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import rerun as rr

from hap_gym.agents import make as make_agent
from hap_gym.runner import EpisodeRecord, run_episode, run_episodes
from hap_gym.viz.blueprint import SUMMARY_ENTITY, comparison_blueprint, summary_markdown
from hap_gym.viz.style import AGENT_COLORS
from hap_gym.viz.trace import TraceWrapper, entity_name

EnvSource = gym.Env | str | Callable[[], gym.Env]


def rollout(
    env_name: str,
    agent_name: str,
    episodes: int,
    tasks: int,
    seed: int,
    motion: str = "full",
    progress: bool = True,
    env: gym.Env | None = None,
) -> list[EpisodeRecord]:
    """`episodes` episodes of one agent on seeds seed, seed+1, ..."""
    import hap_gym

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    own = env is None
    if own:
        env = hap_gym.make_env(env_name, num_tasks=tasks, motion=motion)
    agent = make_agent(agent_name, env)
    try:
        seeds = range(seed, seed + episodes)
        out = run_episodes(env, agent, seeds, agent_name if progress else None)
    finally:
        if own:
            env.close()
    return out


def _open_env(source: EnvSource, tasks: int, env_kwargs: dict[str, Any]) -> tuple[gym.Env, bool]:
    """(env, owned): an env id or spec name is built here (and closed by the caller)."""
    if isinstance(source, gym.Env):
        return source, False
    if isinstance(source, str | Path):
        import hap_gym

        return hap_gym.make_env(source, num_tasks=tasks, **env_kwargs), True
    return source(), True


def record_comparison(
    env: EnvSource,
    agents: Sequence[str],
    episodes: int,
    tasks: int,
    seed: int,
    path: str | Path,
    *,
    samples_per_segment: int = 25,
    progress: Callable[[str, int], None] | None = None,
    **env_kwargs: Any,
) -> dict[str, list[EpisodeRecord]]:
    """Run every agent on seeds seed .. seed + episodes - 1 into one `.rrd` at `path`.

    `env`: a gym id (`hap_gym/Bookshelf-UR5-v0`) or spec name (`bookshelf-ur5`), built with
    `num_tasks=tasks, **env_kwargs`; or a factory or env instance (an instance is not closed), to
    which `tasks` is given as the reset option `num_tasks` (≤ its max_tasks). All agents
    share one env, so they see identical episodes. Episodes start at the same `step` and
    `traj_time` for every agent, and on the same timeline `episode k`. The default blueprint
    puts the agents' 3D views side by side over plots, the events and a summary table
    (`/summary`, every agent and episode so far). Returns, per agent name, one record per
    episode (`runner.EpisodeRecord`). `progress(agent, episode)` is called after each episode."""
    if not agents:
        raise ValueError("record_comparison needs at least one agent")
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    roots = [entity_name(a) for a in agents]
    if len(set(roots)) != len(roots):
        raise ValueError(f"agents must have distinct names, got {list(agents)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    base, owned = _open_env(env, tasks, env_kwargs)
    options = None if isinstance(env, str) else {"num_tasks": tasks}
    rec = rr.RecordingStream(application_id="hap-gym", recording_id=f"hap-gym-{uuid.uuid4()}")
    spec = base.unwrapped.env_spec
    n_sub = base.unwrapped.decomposition.n_subspaces
    rec.save(path, default_blueprint=comparison_blueprint(roots, spec, n_sub))
    try:
        rec.send_recording_name(f"{' vs '.join(roots)}: {episodes} x {tasks} tasks, seed {seed}")
        wrappers = [
            TraceWrapper(
                base,
                rec,
                root=r,
                samples_per_segment=samples_per_segment,
                color=AGENT_COLORS[i % len(AGENT_COLORS)],
            )
            for i, r in enumerate(roots)
        ]
        policies = [make_agent(a, w) for a, w in zip(agents, wrappers, strict=True)]
        results: dict[str, list[EpisodeRecord]] = {a: [] for a in agents}
        for ep in range(episodes):
            starts = [w.next_episode_start for w in wrappers]
            step0, t0 = max(s for s, _ in starts), max(t for _, t in starts)
            for name, w, policy in zip(agents, wrappers, policies, strict=True):
                w.start_next_episode_at(step0, t0)
                results[name].append(run_episode(w, policy, seed + ep, options))
                if progress is not None:
                    progress(name, ep)
            table = summary_markdown(
                {entity_name(a): [r.metrics for r in results[a]] for a in agents}
            )
            rec.log(
                SUMMARY_ENTITY,
                rr.TextDocument(table, media_type=rr.MediaType.MARKDOWN),
                static=True,
            )
        return results
    finally:
        rec.flush()
        rec.disconnect()
        if owned:
            base.close()


# `run_episode` is the runner's, re-exported here for the README's trace snippet
__all__ = ["record_comparison", "rollout", "run_episode"]
