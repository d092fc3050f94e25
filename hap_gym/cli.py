"""The `hap-gym` command line.

Every argument is checked before any work starts (`hap_gym.inputs`): a bad one exits with status
2 and one line naming it and what it accepts. An env is a name in `envs/`, the path of an env
YAML file, or a registered gym id, in every command.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings
from pathlib import Path
from typing import Any

from hap_gym import __version__
from hap_gym.config.spec import SpecError, available_envs
from hap_gym.inputs import (
    UsageError,
    agent_names,
    count,
    counts,
    env_reference,
    float_above,
    load_user_poses,
    output_path,
    parse_overrides,
    resolve_agents,
    resolve_env,
    seed,
    task_count,
    viewer_command,
)
from hap_gym.util.paths import CacheRootError

PLOT_SUFFIXES = (".png", ".pdf", ".svg")
DESCRIPTION = (
    "Robot task sequencing on a PyBullet bookshelf: HAP and the baselines as Gymnasium agents.\n"
    "An env is given by name, by the path of an env YAML file, or by gym id, in every command."
)


# --- commands ---------------------------------------------------------------------------------
def _cmd_bench(args: argparse.Namespace) -> int:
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
    elif args.what in ("policies", "train"):
        from hap_gym.training.bench import bench_policies, bench_train

        if args.what == "policies":
            result = bench_policies(
                env, args.agent_list, args.episodes, args.tasks, args.seed, args.motion
            )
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
    _emit(result, args.json)
    return 0


def _cmd_poses(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.scene.taskspace import lattice_poses

    poses = lattice_poses(args.spec, args.spacing, args.margin)
    if len(poses) == 0:
        raise UsageError("--spacing", f"no lattice point fits the shelf with {args.spacing} m")
    np.save(args.out, poses, allow_pickle=False)
    print(f"{len(poses)} poses -> {args.out}", file=sys.stderr)
    return 0


def _cmd_decompose(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.hap.offline import run_decomposition
    from hap_gym.inputs import decomposition_bar

    spec, params, poses = args.spec, args.params, args.user_poses
    with decomposition_bar(params.max_subspaces) as bar:
        dec, info = run_decomposition(
            spec,
            params=params,
            poses=poses,
            empty_scene=args.empty_scene,
            use_cache=not args.no_cache,
            progress=bar,
        )
    valid = dec.valid
    if poses is not None:
        n, n_valid = len(valid), int(valid.sum())
        scene = "with no shelf (--empty-scene)" if args.empty_scene else "in the scene"
        if n_valid == 0:
            raise UsageError(
                "--poses",
                f"none of the {n} poses in {args.poses} has a collision-free IK solution {scene}"
                " at any base pose: nothing to decompose",
            )
        if n_valid < n:
            warnings.warn(
                f"--poses: {n - n_valid} of the {n} poses have no collision-free IK solution "
                f"{scene}; the decomposition covers the other {n_valid}",
                stacklevel=1,
            )
    if args.out:
        dec.save_npz(args.out)
    if args.plot:
        from hap_gym.viz.plot import plot_decomposition

        plot_decomposition(spec, dec, args.plot)
    covered = np.zeros(len(valid), dtype=bool)
    for k in range(dec.n_subspaces):
        covered[dec.mapped(k)] = True
    reach = dec.subspace_reachable.tolist()
    result = {
        "env": spec.name,
        "n_poses": int(len(valid)),
        "n_valid": int(valid.sum()),
        "n_edges": info.get("n_edges"),
        "subspaces": [
            {
                "size": int(len(dec.mapped(k))),
                "base_index": int(dec.base_index[k]),
                "reachable_from_home": reach[k] if reach is not None else None,
            }
            for k in range(dec.n_subspaces)
        ],
        "coverage": float(covered[valid].mean()) if valid.any() else 0.0,
        "gha_violations": int(dec.gha_violations()),
        "seconds": float(info["seconds"]),
        "cache": info["cache"],
        "stop_reason": dec.stats.get("stop_reason"),
        "params": params.model_dump(),
    }
    _emit(result, args.json)
    return 0


def _compare(
    spec: Any,
    agents: list[str],
    episodes: int,
    tasks: int,
    seed: int,
    motion: str,
    rrd: Path | None,
) -> dict:
    from hap_gym.agents import load_agent_config
    from hap_gym.rollout import rollout, summarize

    for name in agents:  # every agent file read before the first episode
        if not name.startswith("policy:"):
            load_agent_config(name)
    per_agent: dict[str, list[dict]] = {}
    if rrd is not None:
        from hap_gym.rollout import record_comparison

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
        for name in agents:
            per_agent[name] = rollout(
                env_reference(spec), name, episodes, tasks, seed, motion=motion
            )
    return {
        "env": spec.name,
        "episodes": episodes,
        "tasks": tasks,
        "seed": seed,
        "motion": motion,
        "agents": {name: summarize(eps) for name, eps in per_agent.items()},
        "rrd": str(rrd) if rrd else None,
    }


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


def _print_comparison(result: dict) -> None:
    rows = [{"agent": a, **m} for a, m in result["agents"].items()]
    print(
        f"{result['env']}: {result['episodes']} episode(s) x {result['tasks']} tasks, "
        f"seed {result['seed']}, motion {result['motion']}"
    )
    _table(rows, COMPARE_COLUMNS)


def _cmd_compare(args: argparse.Namespace) -> int:
    result = _compare(
        args.spec, args.agent_list, args.episodes, args.tasks, args.seed, args.motion, args.rrd
    )
    if args.json:
        _emit(result, True)
    else:
        _print_comparison(result)
        if args.rrd:
            print(f"trace: {args.rrd}  (open it with: {viewer_command(args.rrd)})")
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    return _cmd_compare(args)


DEMO_AGENTS = ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy", "bc-ur5", "ppo-ur5"]


def _cmd_demo(args: argparse.Namespace) -> int:
    rrd = output_path(Path("runs/demo.rrd"), "demo")
    print(
        "hap-gym demo: HAP vs the baselines on bookshelf-ur5, 3 episodes of 10 tasks",
        file=sys.stderr,
    )
    result = _compare(resolve_env("bookshelf-ur5"), DEMO_AGENTS, 3, 10, 0, "full", rrd)
    _print_comparison(result)
    print(f"\ntrace of every episode: {rrd}\nopen it with: {viewer_command(rrd)}")
    return 0


# --- output -----------------------------------------------------------------------------------
def _finite(value: Any) -> Any:
    """JSON-safe: NaN and infinities become null (JSON has neither), numpy scalars Python."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if hasattr(value, "item") and getattr(value, "ndim", None) == 0:
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _table(rows: list[dict], cols: list[str]) -> None:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else ("-" if v is None else str(v))

    cells = [[fmt(_finite(r.get(c))) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))


def _emit(result: dict, as_json: bool) -> None:
    result = _finite(result)
    if as_json:
        print(json.dumps(result, indent=2, allow_nan=False))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")


# --- argument checks (run after parsing, before the command) -----------------------------------
def _check_env(args: argparse.Namespace) -> None:
    args.spec = resolve_env(args.env)


def _check_bench(args: argparse.Namespace) -> None:
    _check_env(args)
    if args.what == "sequence":
        for n in args.tasks:
            task_count(args.spec, n)
    elif args.what == "step":
        task_count(args.spec, args.tasks)
        resolve_agents(args.agent, "--agent")
    elif args.what == "policies":
        task_count(args.spec, args.tasks)
        args.agent_list = resolve_agents(args.agents)
    elif args.what == "train":
        task_count(args.spec, args.tasks)
        if args.init is not None:
            if args.policy != "pointer":
                raise UsageError("--init", "only a pointer policy can be fine-tuned")
            resolve_agents(f"policy:{args.init}", "--init")


def _check_poses(args: argparse.Namespace) -> None:
    _check_env(args)
    output_path(args.out, "--out", (".npy",))


def _check_decompose(args: argparse.Namespace) -> None:
    _check_env(args)
    overrides = parse_overrides(args.set)
    try:
        args.user_poses = load_user_poses(args.poses) if args.poses else None
    except ValueError as e:
        raise UsageError("--poses", str(e)) from None
    if args.out:
        output_path(args.out, "--out", (".npz",))
    if args.plot:
        output_path(args.plot, "--plot", PLOT_SUFFIXES)
    from hap_gym.hap.offline import load_hap_params  # imports PyBullet: after the cheap checks

    try:
        args.params = load_hap_params(args.spec, overrides)
    except ValueError as e:
        raise UsageError("--set", str(e)) from None


def _check_compare(args: argparse.Namespace) -> None:
    _check_env(args)
    if args.command == "rollout":
        args.agent_list = resolve_agents(args.agent, "--agent")
        if len(args.agent_list) != 1:
            raise UsageError("--agent", "rollout runs one agent; use compare for several")
    else:
        args.agent_list = resolve_agents(args.agents)
    task_count(args.spec, args.tasks)
    if args.rrd:
        output_path(args.rrd, "--rrd", (".rrd",))


# --- the parser -------------------------------------------------------------------------------
class _Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (not for flags and options without one); keeps the
    epilog's line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        d = action.default
        if d is None or d is False or d == [] or d is argparse.SUPPRESS or action.required:
            return action.help
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block) and whose subparsers show
    defaults too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _known() -> str:
    return (
        f"environments: {', '.join(available_envs())}\n"
        "  (or the path of an env YAML file, or a gym id such as hap_gym/Bookshelf-UR5-v0)\n"
        f"agents: {', '.join(agent_names())}\n"
        "  (or the path of an agent YAML file)"
    )


def _env_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("env", help=f"env name ({', '.join(available_envs())}) or env YAML path")


def _bench_parsers(sub: Any) -> None:
    b = sub.add_parser("bench", help="benchmarks, printed as JSON with --json", epilog=_known())
    which = b.add_subparsers(dest="what", required=True, metavar="BENCHMARK")
    kin = which.add_parser(
        "kinematics", epilog=_known(), help="IK rate and accuracy, collision-check rate"
    )
    mot = which.add_parser("motion", epilog=_known(), help="plan segments between random tasks")
    seq = which.add_parser(
        "sequence", epilog=_known(), help="sequencing time of HAP and the baselines"
    )
    stp = which.add_parser("step", epilog=_known(), help="env reset and step times with an agent")
    pol = which.add_parser(
        "policies", epilog=_known(), help="learned policies beside HAP and the baselines"
    )
    trn = which.add_parser("train", epilog=_known(), help="PPO training throughput")
    for p in (kin, mot, seq, stp, pol, trn):
        _env_arg(p)
        p.add_argument("--json", action="store_true", help="print the result as JSON")
        p.add_argument("--seed", type=seed, default=0, help="seed of every random draw")
        p.set_defaults(func=_cmd_bench, check=_check_bench)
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
    stp.add_argument(
        "--tasks", type=count, default=10, help="tasks per episode, up to the env's max_tasks"
    )
    stp.add_argument("--agent", default="hap", help="the agent that acts")
    pol.add_argument(
        "--agents",
        default="hap,bc-ur5,greedy,random",
        help="comma-separated agents (agent files or policy:DIR)",
    )
    pol.add_argument("--episodes", type=count, default=50, help="episodes per agent")
    pol.add_argument("--tasks", type=count, default=10, help="tasks per episode")
    pol.add_argument("--motion", default="fast", choices=["full", "fast"], help="pipeline")
    trn.add_argument("--policy", default="pointer", choices=["pointer", "mlp"], help="policy")
    trn.add_argument("--envs", type=count, default=2, help="subprocess envs")
    trn.add_argument("--timesteps", type=count, default=8192, help="PPO env steps")
    trn.add_argument("--tasks", type=count, default=10, help="tasks per episode")
    trn.add_argument(
        "--init", default=None, help="a pointer policy directory to fine-tune (default: fresh)"
    )
    trn.add_argument(
        "--update-threads",
        type=count,
        default=1,
        help="torch threads in the PPO update (training uses 1: more is not bit-reproducible)",
    )


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hap-gym", description=DESCRIPTION, epilog=_known())
    p.add_argument("--version", action="version", version=f"hap-gym {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _bench_parsers(sub)

    ps = sub.add_parser(
        "poses", help="write a lattice of tool poses over the shelf (an .npy for --poses)"
    )
    _env_arg(ps)
    ps.add_argument("--spacing", type=float_above(0), default=0.05, help="lattice step, m")
    ps.add_argument(
        "--margin", type=float_above(0, True), default=0.05, help="inset from the outer faces, m"
    )
    ps.add_argument("--out", type=Path, required=True, help="the .npy to write")
    ps.set_defaults(func=_cmd_poses, check=_check_poses)

    dc = sub.add_parser("decompose", help="HAP offline stage: ε-GHA task-space decomposition")
    _env_arg(dc)
    dc.add_argument(
        "--poses",
        help="user poses instead of the env's grid: an .npy of (N, 4, 4) tool-tip poses in the "
        "world frame, or an .npz holding them as 'poses' (or FILE.npz:NAME)",
    )
    dc.add_argument(
        "--empty-scene", action="store_true", help="no shelf: robot self-collision only"
    )
    dc.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter of the env's hap: section (repeatable)",
    )
    dc.add_argument("--out", type=Path, help="also write the result to this .npz")
    dc.add_argument(
        "--plot", type=Path, help="draw the poses coloured by subspace (.png/.pdf/.svg)"
    )
    dc.add_argument("--no-cache", action="store_true", help="recompute (and do not store)")
    dc.add_argument("--json", action="store_true", help="print the result as JSON")
    dc.set_defaults(func=_cmd_decompose, check=_check_decompose)

    for name, helptext in (("rollout", "roll one agent out"), ("compare", "compare agents")):
        r = sub.add_parser(name, help=helptext, epilog=_known())
        _env_arg(r)
        if name == "rollout":
            r.add_argument("--agent", required=True, help="agent name or agent YAML path")
        else:
            r.add_argument(
                "--agents", required=True, help="comma-separated agent names (or YAML paths)"
            )
        r.add_argument("--episodes", type=count, default=3, help="episodes per agent")
        r.add_argument(
            "--tasks", type=count, default=10, help="tasks per episode, up to the env's max_tasks"
        )
        r.add_argument("--seed", type=seed, default=0, help="seed of the first episode")
        r.add_argument("--motion", default="full", choices=["full", "fast"], help="pipeline")
        r.add_argument("--rrd", type=Path, help="write a Rerun trace of every episode here")
        r.add_argument("--json", action="store_true", help="print the result as JSON")
        r.set_defaults(func=_cmd_rollout if name == "rollout" else _cmd_compare)
        r.set_defaults(check=_check_compare)
    d = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    d.set_defaults(func=_cmd_demo)
    from hap_gym import experiments
    from hap_gym.training.train import add_parser as add_train_parser

    add_train_parser(sub)
    experiments.add_parsers(sub, machine_reference=_machine_reference)
    return p


def _machine_reference() -> float:
    """`bench.machine_reference`, imported when a command runs (bench loads PyBullet)."""
    from hap_gym import bench

    return bench.machine_reference()


def _one_line_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ANN001
    return f"hap-gym: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    prog = f"{parser.prog} {args.command}"
    formatwarning, warnings.formatwarning = warnings.formatwarning, _one_line_warning
    try:
        check = getattr(args, "check", None)
        if check is not None:
            check(args)
        return args.func(args)
    except UsageError as e:
        print(f"{prog}: error: {e} (see {prog} --help)", file=sys.stderr)
        return 2
    except (SpecError, CacheRootError, ValueError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = formatwarning


if __name__ == "__main__":
    sys.exit(main())
