"""`hap-gym bench BENCHMARK ENV`: kinematics, motion, sequence, step, policies, train,
fidelity and soak."""

from __future__ import annotations

import argparse
from typing import Any

from hap_gym.cli.inputs import (
    UsageError,
    count,
    counts,
    env_reference,
    motion_overrides,
    resolve_agents,
    resolve_env,
    saved_policies,
    seed,
    task_count,
)
from hap_gym.cli.output import emit
from hap_gym.cli.parser import env_arg, known, tasks_arg


def _saved(args: argparse.Namespace) -> int:
    """`bench policies --load FILE`: the saved run's table (`--markdown`) and/or its JSON,
    without importing the simulator."""
    from hap_gym.training.leaderboard import policies_markdown

    if args.markdown:
        print(policies_markdown(args.saved, args.paired_list))
        if not args.json:
            return 0
    emit(args.saved, args.json)
    return 0


def run(args: argparse.Namespace) -> int:
    if args.what == "policies" and args.saved is not None:
        return _saved(args)
    from hap_gym import bench

    env = env_reference(args.spec)
    if args.what == "kinematics":
        result = bench.bench_kinematics(env, checks=args.checks, seed=args.seed)
    elif args.what == "motion":
        result = bench.bench_motion(
            env,
            args.pairs,
            seed=args.seed,
            seed_kind=args.seed_kind,
            mode=args.mode,
            goals=args.goals,
        )
    elif args.what == "step":
        result = bench.bench_step(
            env, episodes=args.episodes, tasks=args.tasks, seed=args.seed, agent_name=args.agent
        )
    elif args.what == "soak":
        result = bench.bench_soak(env, episodes=args.episodes, tasks=args.tasks, seed=args.seed)
    elif args.what == "fidelity":
        from hap_gym.experiments.fidelity import bench_fidelity

        result = bench_fidelity(env, args.agent_list, args.episodes, args.tasks, args.seed)
    elif args.what in ("policies", "train"):
        from hap_gym.training.bench import bench_policies, bench_train

        if args.what == "policies":
            agents = list(args.agent_list)
            if args.markdown:  # the normalised score needs its references on the same seeds
                agents += [a for a in ("random", "hap") if a not in agents]
            result = bench_policies(
                env, agents, args.episodes, args.tasks, args.seed, args.motion,
                moves=args.moves, motion_settings=args.motion_settings,
                paired=args.paired_list,
            )  # fmt: skip
            if args.markdown:
                from hap_gym.training.leaderboard import policies_markdown

                print(policies_markdown(result, args.paired_list))
                if not args.json:
                    return 0
        else:
            result = bench_train(
                env,
                args.policy,
                args.envs,
                args.timesteps,
                args.tasks,
                args.seed,
                update_threads=args.update_threads,
                init=args.init,
            )
    else:
        result = bench.bench_sequence(env, args.tasks, args.trials, seed=args.seed)
    result["machine_reference_s"] = bench.machine_reference()
    emit(result, args.json)
    return 0


def check(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)
    if args.what == "sequence":
        for n in args.tasks:
            task_count(args.spec, n)
    elif args.what == "soak":
        args.tasks = task_count(args.spec, args.tasks)
    elif args.what == "step":
        args.tasks = task_count(args.spec, args.tasks)
        resolve_agents(args.agent, "--agent")
    elif args.what in ("policies", "fidelity"):
        args.tasks = task_count(args.spec, args.tasks)
        args.agent_list = resolve_agents(args.agents)
        if args.what == "policies":
            args.motion_settings = motion_overrides(args.spec, args.motion_set)
            args.saved = saved_policies(args.load, env_reference(args.spec))
            runs = (
                list(args.saved["agents"])
                if args.saved is not None
                else args.agent_list + (["random", "hap"] if args.markdown else [])
            )
            if args.paired is None:  # HAP, the expert (bench.PAIRED_REFERENCES), when it runs
                args.paired_list = [r for r in ("hap",) if r in runs]
            else:
                args.paired_list = resolve_agents(args.paired, "--paired")
            for r in args.paired_list:
                if r not in runs:
                    raise UsageError(
                        "--paired", f"{r!r} is not among the agents run: {', '.join(runs)}"
                    )
    elif args.what == "train":
        args.tasks = task_count(args.spec, args.tasks)
        if args.init is not None:
            if args.policy != "pointer":
                raise UsageError("--init", "only a pointer policy can be fine-tuned")
            resolve_agents(f"policy:{args.init}", "--init")


def add_parser(sub: Any) -> None:
    b = sub.add_parser("bench", help="benchmarks, printed as JSON with --json", epilog=known())
    which = b.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    kin = which.add_parser(
        "kinematics", epilog=known(), help="IK rate and accuracy, collision-check rate"
    )
    mot = which.add_parser("motion", epilog=known(), help="plan segments between random tasks")
    seq = which.add_parser(
        "sequence", epilog=known(), help="sequencing time of HAP and the baselines"
    )
    stp = which.add_parser("step", epilog=known(), help="env reset and step times with an agent")
    pol = which.add_parser(
        "policies", epilog=known(), help="learned policies beside HAP and the baselines"
    )
    trn = which.add_parser("train", epilog=known(), help="PPO training throughput")
    fid = which.add_parser(
        "fidelity", epilog=known(), help="agents in both motion modes: does fast rank as full?"
    )
    soak = which.add_parser(
        "soak", epilog=known(), help="random valid actions over many episodes: memory, crashes"
    )
    for p in (kin, mot, seq, stp, pol, trn, fid, soak):
        env_arg(p)
        p.add_argument("--json", action="store_true", help="print the result as JSON")
        p.add_argument("--seed", type=seed, default=0, help="seed of every random draw")
        p.set_defaults(func=run, check=check)
    kin.add_argument("--checks", type=count, default=20000, help="collision checks to time")
    mot.add_argument("--pairs", type=count, default=50, help="segments to plan")
    mot.add_argument(
        "--seed-kind", default="straight", choices=["straight", "roadmap"], help="seed paths"
    )
    mot.add_argument("--mode", default="full", choices=["full", "fast"], help="motion pipeline")
    mot.add_argument(
        "--goals",
        default="reachable",
        choices=["reachable", "any"],
        help="only goals an RRT-Connect reaches from home (solvable pairs), or any",
    )
    seq.add_argument(
        "--tasks", type=counts, default="30", help="task count, or a list like 5,10,30"
    )
    seq.add_argument("--trials", type=count, default=10, help="task sets per count")
    stp.add_argument("--episodes", type=count, default=3, help="episodes per motion mode")
    tasks_arg(stp)
    stp.add_argument("--agent", default="hap", help="the agent that acts")
    pol.add_argument(
        "--agents",
        default="hap,bc-ur5,greedy,random",
        help="comma-separated agents (agent files or policy:DIR)",
    )
    pol.add_argument("--episodes", type=count, default=50, help="episodes per agent")
    tasks_arg(pol)
    pol.add_argument("--motion", default="fast", choices=["full", "fast"], help="pipeline")
    pol.add_argument(
        "--markdown",
        action="store_true",
        help="print the leaderboard table (adds random and hap, the normalised score's "
        "references 0 and 100, if missing)",
    )
    pol.add_argument(
        "--motion-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="replace a field of the env file's motion: section for this run, e.g. "
        "fallback_max_checks=200000 (BIT* on a work budget: the figures do not move with the "
        "machine's load); repeatable",
    )
    pol.add_argument(
        "--paired",
        default=None,
        help="comma-separated agents that every agent's return is compared with, episode by "
        "episode (mean difference ± standard error, %% and standard errors; each must be "
        "among the agents run; default: hap if it runs)",
    )
    pol.add_argument(
        "--load",
        default=None,
        metavar="FILE.json",
        help="print a saved run (this command's --json output) instead of running: with "
        "--markdown, its leaderboard table; the agents, episodes and seeds are the file's",
    )
    pol.add_argument(
        "--moves",
        action="store_true",
        help="per agent, its moves by kind (from or to home, inside one HAP subspace, across) "
        "with their jerk, path length and execution time",
    )
    fid.add_argument(
        "--agents",
        default="hap,hap-noprior,robotsp,cluster-rtsp,greedy,bc-ur5,ppo-ur5,random",
        help="comma-separated agents (agent files or policy:DIR)",
    )
    fid.add_argument("--episodes", type=count, default=20, help="episodes per agent and mode")
    tasks_arg(fid)
    soak.add_argument("--episodes", type=count, default=1000, help="episodes to run")
    tasks_arg(soak)
    trn.add_argument("--policy", default="pointer", choices=["pointer", "mlp"], help="policy")
    trn.add_argument("--envs", type=count, default=2, help="subprocess envs")
    trn.add_argument("--timesteps", type=count, default=8192, help="PPO env steps")
    tasks_arg(trn)
    trn.add_argument(
        "--init", default=None, help="a pointer policy directory to fine-tune (default: fresh)"
    )
    trn.add_argument(
        "--update-threads",
        type=count,
        default=1,
        help="torch threads in the PPO update (training uses 1: more is not bit-reproducible)",
    )
