"""`hap-gym rollout`, `compare` and `demo`: agents on the same episodes, summarised
(`runner.summarize`), optionally traced into one Rerun file."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hap_gym.cli.inputs import (
    UsageError,
    count,
    env_reference,
    output_path,
    resolve_agents,
    resolve_env,
    seed,
    task_count,
    viewer_command,
)
from hap_gym.cli.output import emit, table
from hap_gym.cli.parser import env_arg, known, tasks_arg

COMPARE_COLUMNS = [
    "agent",
    "success_rate",
    "motion_planning_time_s",
    "exec_time_per_task_s",
    "max_jerk_mean",
    "max_jerk_std",
    "max_jerk_toppra_mean",
    "sequencing_time_s",
    "subspaces_used",
    "fallback_segments",
    "failed_segments",
]
DEMO_AGENTS = ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy", "bc-ur5", "ppo-ur5"]


def compare(
    spec: Any,
    agents: list[str],
    episodes: int,
    tasks: int,
    seed: int,
    motion: str,
    rrd: Path | None,
) -> dict:
    """Every agent on seeds seed .. seed + episodes - 1, summarised per agent."""
    from hap_gym.agents import load_agent_config
    from hap_gym.rollout import record_comparison, rollout
    from hap_gym.runner import summarize

    for name in agents:  # every agent file read before the first episode
        if not name.startswith("policy:"):
            load_agent_config(name)
    if rrd is not None:

        def progress(agent: str, ep: int) -> None:
            print(f"  {agent}: episode {ep + 1}/{episodes} done", file=sys.stderr, flush=True)

        per_agent = record_comparison(
            env_reference(spec),
            agents,
            episodes,
            tasks,
            seed,
            rrd,
            progress=progress,
            motion=motion,
        )
    else:
        per_agent = {
            name: rollout(env_reference(spec), name, episodes, tasks, seed, motion=motion)
            for name in agents
        }
    return {
        "env": spec.name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "motion": motion,
        "agents": {name: summarize(eps) for name, eps in per_agent.items()},
        "rrd": str(rrd) if rrd else None,
    }


def print_comparison(result: dict) -> None:
    rows = [{"agent": a, **m} for a, m in result["agents"].items()]
    print(
        f"{result['env']}: {result['episodes']} episode(s) x {result['tasks']} tasks, "
        f"seed {result['seed']}, motion {result['motion']}"
    )
    table(rows, COMPARE_COLUMNS)


def run(args: argparse.Namespace) -> int:
    result = compare(
        args.spec, args.agent_list, args.episodes, args.tasks, args.seed, args.motion, args.rrd
    )
    if args.json:
        emit(result, True)
    else:
        print_comparison(result)
        if args.rrd:
            print(f"trace: {args.rrd}  (open it with: {viewer_command(args.rrd)})")
    return 0


def run_demo(args: argparse.Namespace) -> int:
    rrd = output_path(Path("runs/demo.rrd"), "demo")
    print(
        "hap-gym demo: HAP vs the baselines on bookshelf-ur5, 3 episodes of 10 tasks",
        file=sys.stderr,
    )
    from hap_gym.precompile import precompile_if_fresh

    precompile_if_fresh()
    result = compare(resolve_env("bookshelf-ur5"), DEMO_AGENTS, 3, 10, 0, "full", rrd)
    print_comparison(result)
    print(f"\ntrace of every episode: {rrd}\nopen it with: {viewer_command(rrd)}")
    return 0


def check(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)
    if args.command == "rollout":
        args.agent_list = resolve_agents(args.agent, "--agent")
        if len(args.agent_list) != 1:
            raise UsageError("--agent", "rollout runs one agent; use compare for several")
    else:
        args.agent_list = resolve_agents(args.agents)
    args.tasks = task_count(args.spec, args.tasks)
    if args.rrd:
        output_path(args.rrd, "--rrd", (".rrd",))


def add_parser(sub: Any) -> None:
    for name, helptext in (("rollout", "roll one agent out"), ("compare", "compare agents")):
        r = sub.add_parser(name, help=helptext, epilog=known())
        env_arg(r)
        if name == "rollout":
            r.add_argument("--agent", required=True, help="agent name or agent YAML path")
        else:
            r.add_argument(
                "--agents", required=True, help="comma-separated agent names (or YAML paths)"
            )
        r.add_argument("--episodes", type=count, default=3, help="episodes per agent")
        tasks_arg(r)
        r.add_argument("--seed", type=seed, default=0, help="seed of the first episode")
        r.add_argument("--motion", default="full", choices=["full", "fast"], help="pipeline")
        r.add_argument("--rrd", type=Path, help="write a Rerun trace of every episode here")
        r.add_argument("--json", action="store_true", help="print the result as JSON")
        r.set_defaults(func=run, check=check)
    d = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    d.set_defaults(func=run_demo)
