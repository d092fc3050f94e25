"""Minari datasets of an agent's episodes (the HAP expert's, for offline RL and imitation), and
the project's own imitation `Dataset` from one.

`write_minari` rolls an agent out on seeds seed .. seed + episodes - 1 and writes the episodes
(observations, the env's Dict actions, rewards, terminations, truncations, each episode's seed)
into Minari's local store (`$MINARI_DATASETS_PATH`, default `~/.minari/datasets`) under an id of
the form `hap_gym/<env>/<agent>-<motion>-v<version>` (`dataset_id`). The dataset carries the
env's spec (so `minari.load_dataset(id).recover_environment()` builds the env, once `hap_gym` is
importable) and, as Minari defines them, the reference scores of D4RL's normalised score:
`ref_min_score` the random agent's mean return and `ref_max_score` HAP's, on the same seeds.
The episodes are written through `EpisodeBuffer`s built here, so Minari's `create` extra (jax)
is not needed.

`load_minari` turns a dataset back into the rows `imitation.bc_train` learns from: each step's
observation (with the subspace feature under the given online settings), the flat index of the
action taken and its target set, the reward and the episode index.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from hap_gym.agents.base import AgentWrapper
from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.training.dataset import Dataset, Rows, action_index

#: `hap_gym/<env>/<name>-v<version>`, Minari's (namespace/)(env_name/)dataset_name(-v[version])
ID_FORM = re.compile(r"^hap_gym/[A-Za-z0-9_.-]+/[A-Za-z0-9_.]+(-[A-Za-z0-9_.]+)*-v\d+$")
PREFIX = "minari:"


def dataset_id(env_name: str, agent: str, motion: str, version: int = 0) -> str:
    """The project's id of an agent's dataset: `hap_gym/bookshelf-ur5/hap-fast-v0`."""
    return f"hap_gym/{env_name}/{agent}-{motion}-v{int(version)}"


def check_dataset_id(name: str) -> str:
    """`name` if it has the form `hap_gym/<env>/<name>-v<version>`, else a ValueError."""
    if not ID_FORM.match(name):
        raise ValueError(
            f"Minari dataset id {name!r}: use the form hap_gym/<env>/<name>-v<version>, "
            "e.g. hap_gym/bookshelf-ur5/hap-fast-v0"
        )
    return name


class _Recorder(AgentWrapper):
    """Passes an agent's actions through and keeps them (the runner sees observations only)."""

    def __init__(self, agent) -> None:
        super().__init__(agent)
        self.actions: list[dict[str, Any]] = []
        self.first_obs: dict[str, Any] | None = None

    def reset(self, obs, info) -> None:
        self.actions, self.first_obs = [], obs
        self.agent.reset(obs, info)

    def act(self, obs, info) -> dict[str, Any]:
        a = self.agent.act(obs, info)
        self.actions.append(a)
        return a


def _stack(dicts: list[dict[str, Any]], space) -> dict[str, np.ndarray]:
    """A list of Dict-space samples as one array per key, in the space's dtypes."""
    return {
        k: np.stack([np.asarray(d[k], dtype=sp.dtype) for d in dicts])
        for k, sp in space.spaces.items()
    }


def _mean_return(env, agent_name: str, seeds: list[int]) -> float:
    from hap_gym.agents import make as make_agent
    from hap_gym.runner import run_episode

    agent = make_agent(agent_name, env)
    return float(np.mean([run_episode(env, agent, s).episode_return for s in seeds]))


def write_minari(
    name: str,
    env_name: str,
    agent_name: str,
    episodes: int,
    tasks: int,
    seed: int,
    motion: str = "fast",
    progress: bool = True,
):
    """Roll `agent_name` out and write its episodes as the Minari dataset `name` (module
    docstring); returns the `MinariDataset`."""
    import sys

    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    import hap_gym
    from hap_gym.agents import make as make_agent
    from hap_gym.runner import run_episode

    check_dataset_id(name)
    env = hap_gym.make_env(env_name, num_tasks=tasks, motion=motion)
    try:
        recorder = _Recorder(make_agent(agent_name, env))
        seeds = [seed + e for e in range(episodes)]
        buffers, returns = [], []
        for e, s in enumerate(seeds):
            observations: list[dict[str, Any]] = []
            flags: list[tuple[float, bool, bool]] = []

            def on_step(obs, reward, terminated, truncated, info, _o=observations, _f=flags):
                _o.append(obs)
                _f.append((float(reward), bool(terminated), bool(truncated)))

            record = run_episode(env, recorder, s, on_step=on_step)
            returns.append(record.episode_return)
            buffers.append(
                EpisodeBuffer(
                    id=e,
                    seed=s,
                    observations=_stack([recorder.first_obs, *observations], env.observation_space),
                    actions=_stack(recorder.actions, env.action_space),
                    rewards=[r for r, _, _ in flags],
                    terminations=[t for _, t, _ in flags],
                    truncations=[t for _, _, t in flags],
                )
            )
            if progress:
                print(f"  {agent_name}: episode {e + 1}/{episodes}", file=sys.stderr, flush=True)
        random = _mean_return(env, "random", seeds)
        expert = float(np.mean(returns)) if agent_name == "hap" else _mean_return(env, "hap", seeds)
        return minari.create_dataset_from_buffers(
            dataset_id=name,
            buffer=buffers,
            env=env,
            algorithm_name=f"hap-gym agent {agent_name} ({motion} motion)",
            author="hap-gym",
            author_email="hap-gym@users.noreply.github.com",
            code_permalink="https://github.com/hap-gym/hap-gym",
            ref_min_score=random,
            ref_max_score=expert,
            description=(
                f"{episodes} episodes of {agent_name} on {env_name}, {tasks} tasks, {motion} "
                f"motion, env seeds {seeds[0]}..{seeds[-1]}; reference scores: the random agent's "
                "and HAP's mean returns on the same seeds"
            ),
            data_format="arrow",
        )
    finally:
        env.close()


def load_minari(name: str, env, online: HAPOnlineSpec) -> Dataset:
    """The imitation rows of the Minari dataset `name` for `env` (its shape must match the
    dataset's): each step's observation with the subspace feature under `online`, the flat
    index of the action taken, its target set, the reward and the episode index."""
    import minari

    from hap_gym.hap.subspaces import Subspaces
    from hap_gym.learning.features import subspace_obs

    ds = minari.load_dataset(check_dataset_id(name))
    u = env.unwrapped
    T, C = int(u.max_tasks), int(u.max_candidates)
    subspaces = Subspaces.of(u.decomposition, online)
    rows = Rows(T, C)
    for e, ep in enumerate(ds.iterate_episodes()):
        obs, act = ep.observations, ep.actions
        if np.shape(obs["candidates"])[1:3] != (T, C):
            raise ValueError(
                f"Minari dataset {name}: candidates of shape {np.shape(obs['candidates'])[1:]}, "
                f"but this env has {T} tasks x {C} candidates (make it with the dataset's "
                "num_tasks, or recover_environment())"
            )
        for i in range(len(ep.rewards)):
            row = {k: np.asarray(v[i]) for k, v in obs.items()}
            idx = action_index({"task": act["task"][i], "candidate": act["candidate"][i]}, T, C)
            rows.add(row, subspace_obs(subspaces, row), idx, e)
            rows.reward.append(float(ep.rewards[i]))
    meta = {
        "env": u.env_spec.name,
        "max_tasks": T,
        "max_candidates": C,
        "episodes": int(ds.total_episodes),
        "source": f"{PREFIX}{name}",
        "ref_min_score": ds.storage.metadata.get("ref_min_score"),
        "ref_max_score": ds.storage.metadata.get("ref_max_score"),
    }
    return rows.dataset(meta)
