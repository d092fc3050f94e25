"""`hap-gym dataset ENV --agent hap --minari [ID]`: an agent's episodes as a dataset (Minari's,
for offline RL and imitation tools, or the project's own `.npz`)."""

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
)
from hap_gym.cli.output import emit
from hap_gym.cli.parser import env_arg, known, tasks_arg


def run(args: argparse.Namespace) -> int:
    env = env_reference(args.spec)
    if args.minari is not None:
        from hap_gym.training.minari_io import write_minari

        ds = write_minari(
            args.minari, env, args.agent, args.episodes, args.tasks, args.seed, args.motion
        )
        meta = ds.storage.metadata
        result = {
            "dataset_id": args.minari,
            "episodes": int(ds.total_episodes),
            "steps": int(ds.total_steps),
            "ref_min_score": meta.get("ref_min_score"),
            "ref_max_score": meta.get("ref_max_score"),
            "path": str(Path(ds.storage.data_path).parent),
        }
    else:
        import hap_gym
        from hap_gym.agents import make as make_agent
        from hap_gym.config.agents import load_agent_config
        from hap_gym.training.dataset import collect

        e = hap_gym.make_env(env, num_tasks=args.tasks, motion=args.motion)
        try:
            seeds = [args.seed + i for i in range(args.episodes)]
            data = collect(e, make_agent(args.agent, e), seeds, load_agent_config("hap").online)
        finally:
            e.close()
        data.save_npz(args.out)
        result = {"out": str(args.out), "rows": len(data), "episodes": data.meta["episodes"]}
    print(f"dataset: {result}", file=sys.stderr)
    emit(result, args.json)
    return 0


def check(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)
    args.tasks = task_count(args.spec, args.tasks)
    resolve_agents(args.agent, "--agent")
    if (args.minari is None) == (args.out is None):
        raise UsageError("--minari", "give either --minari [ID] or --out FILE.npz")
    if args.minari is not None:
        from hap_gym.training.minari_io import check_dataset_id, dataset_id

        if args.minari == "auto":
            args.minari = dataset_id(args.spec.name, Path(args.agent).stem, args.motion)
        try:
            check_dataset_id(args.minari)
        except ValueError as e:
            raise UsageError("--minari", str(e)) from None
    else:
        output_path(args.out, "--out", (".npz",))


def add_parser(sub: Any) -> None:
    d = sub.add_parser(
        "dataset",
        help="an agent's episodes as a dataset (Minari, or the project's .npz)",
        epilog=known(),
    )
    env_arg(d)
    d.add_argument("--agent", default="hap", help="the agent whose episodes are recorded")
    d.add_argument("--episodes", type=count, default=20, help="episodes")
    tasks_arg(d)
    d.add_argument("--seed", type=seed, default=0, help="env seed of the first episode")
    d.add_argument("--motion", default="fast", choices=["fast", "full"], help="pipeline")
    d.add_argument(
        "--minari",
        nargs="?",
        const="auto",
        default=None,
        metavar="ID",
        help="write a Minari dataset into Minari's local store ($MINARI_DATASETS_PATH); ID: "
        "hap_gym/<env>/<name>-v<n> (default hap_gym/<env>/<agent>-<motion>-v0)",
    )
    d.add_argument("--out", type=Path, default=None, help="or write the project's .npz here")
    d.add_argument("--json", action="store_true", help="print the result as JSON")
    d.set_defaults(func=run, check=check)
