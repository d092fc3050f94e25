"""`hap-gym bench policies` (agents, learned or planned, on held-out test seeds) and
`hap-gym bench train` (PPO env steps per second with K subprocess envs)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from hap_gym.runner import run_episodes, summarize
from hap_gym.training.common import TEST_SEED_BASE, learner_env
from hap_gym.training.leaderboard import (
    JERK_BOOTSTRAP,
    PAIRED_REFERENCES,
    SCORE_REFERENCES,
    paired_differences,
    paired_jerk,
)

POLICY_FIELDS = (
    "mean_return",
    "success_rate",
    "exec_time_per_task_s",
    "max_jerk_mean",
    "max_jerk_median",
    "max_jerk_p95",
    "decision_time_ms",
    "std_return",
    "truncated_episodes",
    "failed_segments",
)
#: move kinds of `move_kinds`: a move's ends, home or a task labelled with HAP's subspaces
MOVE_KINDS = (
    "home->task",
    "task->task same subspace",
    "task->task other",
    "task->home",
    "home->home",
)


def move_kinds(
    segments: list[list[dict[str, Any]]],
    ends: list[list[int]],
    none: int,
    distances: list[list[float]] | None = None,
) -> dict[str, dict[str, Any]]:
    """Each successful move by kind, from its episode's segments and the label of where each
    move ended (`ends`, one list per episode, aligned with its segments: -1 = home, a HAP
    subspace, or `none` for a configuration no subspace maps): per kind, the moves, the
    paper-measure max jerk (mean, median, share of all the successful moves' jerk), the path
    length and execution time (means), the share of free straight lines (`source` "straight",
    zero jerk) and the max jerk of the other, bent moves (mean, median). With `distances`
    (aligned with `ends`: each end configuration's C-space distance to its nearest mapped
    roadmap node, 0 at home), their mean, `node_distance_mean`: how far the goals lie from
    HAP's own choice of configuration. A failed move leaves the robot where it was and its
    goal's subspace is not known: failed moves are counted apart (`failed`). "task->task
    other" joins two subspaces directly or touches an unmapped configuration; HAP's subspaces
    meet only at home, so HAP's own tour has none."""
    rows: list[tuple[str, float, float, float, float, bool]] = []
    failed = 0
    dists = distances if distances is not None else [[np.nan] * len(e) for e in ends]
    for segs, labels, dist in zip(segments, ends, dists, strict=True):
        if not len(segs) == len(labels) == len(dist):
            raise ValueError(f"{len(segs)} segments but {len(labels)} end labels")
        prev = -1
        for seg, here, d in zip(segs, labels, dist, strict=True):
            if not seg["success"]:
                failed += 1
                continue
            if prev == -1:
                kind = "home->home" if here == -1 else "home->task"
            elif here == -1:
                kind = "task->home"
            else:
                kind = "task->task same subspace" if here == prev != none else "task->task other"
            jerk = float(seg.get("max_jerk", float("nan")))
            straight = seg.get("source") == "straight"
            rows.append(
                (kind, jerk, float(seg["path_length"]), float(seg["exec_time_s"]), d, straight)
            )
            prev = here
    total = sum(r[1] for r in rows if np.isfinite(r[1]))
    out: dict[str, dict[str, Any]] = {"failed": {"moves": failed}}
    for kind in MOVE_KINDS:
        mine = [r for r in rows if r[0] == kind]
        good = [r for r in mine if np.isfinite(r[1])]
        jerk = np.array([r[1] for r in good])
        bent = np.array([r[1] for r in good if not r[5]])
        out[kind] = {
            "moves": len(mine),
            "max_jerk_mean": float(jerk.mean()) if len(jerk) else None,
            "max_jerk_median": float(np.median(jerk)) if len(jerk) else None,
            "jerk_share": float(jerk.sum() / total) if len(jerk) and total > 0 else 0.0,
            "path_length_mean": float(np.mean([r[2] for r in good])) if good else None,
            "exec_time_mean_s": float(np.mean([r[3] for r in good])) if good else None,
            "straight_share": float(np.mean([r[5] for r in good])) if good else None,
            "bent_max_jerk_mean": float(bent.mean()) if len(bent) else None,
            "bent_max_jerk_median": float(np.median(bent)) if len(bent) else None,
        }
        if distances is not None:
            d = [r[4] for r in mine]
            out[kind]["node_distance_mean"] = float(np.mean(d)) if d else None
    return out


def straight_split(segments: list[list[dict[str, Any]]]) -> dict[str, float | None]:
    """Over every successful move with a jerk (`segments`: one list per episode): the share that
    are free straight lines (`source` "straight", zero jerk in the paper's measure) and the max
    jerk of the others, the bent moves (mean, median, p95). About half of every agent's moves
    are straight lines, so the median over all moves is a low percentile of the bent ones;
    these say how smooth the moves are that the optimiser or the fallback shaped."""
    moves = [
        (seg.get("source") == "straight", float(seg["max_jerk"]))
        for segs in segments
        for seg in segs
        if seg["success"] and np.isfinite(float(seg.get("max_jerk", float("nan"))))
    ]
    bent = np.array([j for straight, j in moves if not straight])
    have = len(bent) > 0
    return {
        "straight_share": float(np.mean([m[0] for m in moves])) if moves else None,
        "bent_max_jerk_mean": float(bent.mean()) if have else None,
        "bent_max_jerk_median": float(np.median(bent)) if have else None,
        "bent_max_jerk_p95": float(np.percentile(bent, 95)) if have else None,
    }


def _end_labeller(env) -> tuple[Any, list[int], list[float], int]:
    """(an `on_step` callback that records, for each planned move, where the robot ended: -1 at
    home, else the HAP subspace of its configuration (`Subspaces.label` under HAP's online
    settings), and its distance to the nearest mapped node; the two lists it appends to; the
    label of "no subspace" (K))."""
    from hap_gym.config.agents import load_agent_config
    from hap_gym.hap.subspaces import Subspaces

    subspaces = Subspaces.of(env.unwrapped.decomposition, load_agent_config("hap").online)
    ends: list[int] = []
    dists: list[float] = []

    def on_step(obs, reward, terminated, truncated, info) -> None:
        if "segment" not in info:
            return
        if bool(np.asarray(obs["at_home"]).reshape(-1)[0]):
            ends.append(-1)
            dists.append(0.0)
        else:
            sub, _, dist = subspaces.label(np.asarray(obs["q"], dtype=float)[None])
            ends.append(int(sub[0]))
            dists.append(float(dist[0]))

    return on_step, ends, dists, subspaces.K


def bench_policies(
    env_name: str,
    agents: list[str],
    episodes: int,
    tasks: int,
    seed: int = TEST_SEED_BASE,
    motion: str = "fast",
    progress: bool = True,
    moves: bool = False,
    motion_settings: dict[str, Any] | None = None,
    paired: tuple[str, ...] | list[str] = PAIRED_REFERENCES,
) -> dict[str, Any]:
    """Every agent on the same episodes (seeds seed .. seed + episodes - 1); per agent the mean
    return, success rate, execution time per task, max jerk (also split into the share of
    straight-line moves and the bent moves' jerk, `straight_split`) and median decision time (the
    agent's own inference or planning per step: a planner plans at reset, so its first step
    carries the plan). With `random` and `hap` among the agents, each agent's normalised score
    (D4RL's: 100 × (R − R_random) / (R_HAP − R_random), per episode against the two mean returns
    on the same seeds) and its standard error; every mean return with its standard error.
    `moves`: per agent also `moves`, its moves by kind (`move_kinds`). `motion_settings` replace
    fields of the env file's `motion:` section (the env's `motion_settings`; e.g. BIT* on a work
    budget, so that full-mode figures do not move with the machine's load); the result records
    them. `paired`: per agent also `paired`, its return against each of these agents' episode by
    episode (`paired_differences`; those not run are skipped), and `paired_jerk`, its jerk
    figures against theirs with a paired bootstrap interval (`leaderboard.paired_jerk`, from
    `max_jerks`: each episode's successful moves' max jerk)."""

    from hap_gym.agents import make as make_agent

    if not agents:
        raise ValueError("--agents: give at least one agent")
    if episodes < 1 or tasks < 1:
        raise ValueError("--episodes and --tasks must be >= 1")
    env = learner_env(env_name, tasks, motion=motion, motion_settings=motion_settings)
    out: dict[str, Any] = {}
    try:
        for name in agents:
            seeds = range(seed, seed + episodes)
            on_step, ends, dists, none = _end_labeller(env) if moves else (None, [], [], 0)
            agent = make_agent(name, env)
            eps = run_episodes(env, agent, seeds, name if progress else None, on_step=on_step)
            s = summarize(eps)
            out[name] = {k: s[k] for k in POLICY_FIELDS}
            out[name].update(straight_split([e.segments for e in eps]))
            if moves:
                cut = np.cumsum([len(e.segments) for e in eps])[:-1]
                per_episode = [list(map(int, c)) for c in np.split(np.asarray(ends), cut)]
                per_dist = [list(map(float, c)) for c in np.split(np.asarray(dists), cut)]
                out[name]["moves"] = move_kinds(
                    [e.segments for e in eps], per_episode, none, per_dist
                )
            out[name]["stderr_return"] = s["std_return"] / np.sqrt(len(eps))
            out[name]["returns"] = [r.episode_return for r in eps]
            out[name]["max_jerks"] = [
                [j for j in r.row()["max_jerk"] if np.isfinite(j)] for r in eps
            ]
    finally:
        env.close()
    if all(a in out for a in SCORE_REFERENCES):
        lo, hi = (out[a]["mean_return"] for a in SCORE_REFERENCES)
        for m in out.values():
            score = 100.0 * (np.asarray(m["returns"]) - lo) / (hi - lo)
            m["normalised_score"] = float(score.mean())
            m["stderr_normalised_score"] = float(score.std() / np.sqrt(len(score)))
    for name, row in paired_differences(out, tuple(paired)).items():
        out[name]["paired"] = row
    for name, row in paired_jerk(out, tuple(paired)).items():
        out[name]["paired_jerk"] = row
    return {
        "env": env_name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "motion": motion,
        "motion_settings": dict(motion_settings or {}),
        "paired_references": [r for r in paired if r in out],
        "jerk_bootstrap": dict(JERK_BOOTSTRAP),
        "agents": out,
    }


def bench_train(
    env_name: str,
    policy: str,
    envs: int,
    timesteps: int,
    tasks: int | None = None,
    seed: int = 0,
    update_threads: int = 1,
    init: str | None = None,
) -> dict[str, Any]:
    """PPO env steps per second (rollouts and updates, after the envs are built); the update
    runs on `update_threads` torch threads, the rollouts on one (training uses one: with two the
    update is not bit-reproducible on a loaded machine). `init`: a pointer policy
    directory to start from (fine-tuning, with `bc+ppo`'s settings), else fresh weights.
    `env_only_steps_per_s`: the same vector env stepped with uniformly random valid actions and
    no learner, the ceiling the envs alone set on this machine. `tasks` None: the env's
    `tasks.default_tasks`; the PPO settings are `config.training.TrainConfig`'s (`fine_tune`
    with `init`)."""
    import torch

    from hap_gym.agents.policy import resolve_policy_path
    from hap_gym.config.training import TrainConfig
    from hap_gym.learning.features import feature_spec_for
    from hap_gym.learning.inference import LoadedPolicy
    from hap_gym.learning.networks import PointerNet
    from hap_gym.training.common import EnvFactory
    from hap_gym.training.ppo import UpdateThreads, make_model, make_vec_env

    torch.set_num_threads(1)
    config = TrainConfig(env=env_name, tasks=tasks).resolved()
    tasks = config.tasks
    st = config.ppo_settings(from_weights=init is not None)
    net_cfg, start = None, None
    if policy == "pointer":
        probe = learner_env(env_name, tasks, motion="fast")
        if init:
            start = LoadedPolicy.from_dir(resolve_policy_path(init), probe)
            if start.kind != "pointer":
                raise ValueError(f"--init {init}: a pointer policy is needed, not {start.kind!r}")
            net_cfg = start.module.config()
        else:
            net_cfg = PointerNet(feature_spec_for(probe)).config()
        probe.close()
    elif init:
        raise ValueError("--init: only a pointer policy can be fine-tuned here")
    subspace = start.subspaces.online if start is not None and start.features else None
    t0 = time.perf_counter()
    vec = make_vec_env(EnvFactory(env_name, tasks, None, "fast", subspace), envs, seed=seed)
    setup = time.perf_counter() - t0
    model = make_model(vec, policy, st, seed, net_cfg)
    if start is not None:
        model.policy.net.load_state_dict(start.module.state_dict())
    t0 = time.perf_counter()
    model.learn(timesteps, callback=UpdateThreads(update_threads))
    dt = time.perf_counter() - t0
    env_only = _env_only_steps_per_s(vec, min(timesteps, 2048), seed)
    vec.close()
    return {
        "env": env_name,
        "policy": policy,
        "init": init,
        "envs": envs,
        "tasks": tasks,
        "timesteps": int(model.num_timesteps),
        "seconds": dt,
        "env_steps_per_s": model.num_timesteps / dt,
        "env_only_steps_per_s": env_only,
        "setup_s": setup,
        "update_threads": update_threads,
        "ppo": st.model_dump(mode="json"),
    }


def _env_only_steps_per_s(vec, steps: int, seed: int) -> float:
    """Env steps per second of `vec` under uniformly random valid actions, no learner."""
    import numpy as np
    from sb3_contrib.common.maskable.utils import get_action_masks

    rng = np.random.default_rng(seed)
    vec.reset()
    n, t0 = 0, time.perf_counter()
    while n < steps:
        acts = [rng.choice(np.flatnonzero(m)) for m in get_action_masks(vec)]
        vec.step(np.array(acts))
        n += vec.num_envs
    return n / (time.perf_counter() - t0)
