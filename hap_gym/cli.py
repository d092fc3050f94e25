"""The `hap-gym` command line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from hap_gym.config.spec import SpecError, load_env_spec


def _cmd_bench(args: argparse.Namespace) -> int:
    from hap_gym import bench

    if args.what == "kinematics":
        result = bench.bench_kinematics(args.env, checks=args.checks, seed=args.seed)
    elif args.what == "motion":
        result = bench.bench_motion(
            args.env,
            args.pairs,
            seed=args.seed,
            seed_kind=args.seed_kind,
            mode=args.mode,
            goals=args.goals,
        )
    elif args.what == "step":
        result = bench.bench_step(
            args.env, episodes=args.episodes, seed=args.seed, agent_name=args.agent
        )
    elif args.what == "sequence":
        tasks = [int(x) for x in str(args.tasks).split(",")]
        result = bench.bench_sequence(args.env, tasks, args.trials, seed=args.seed)
    else:
        raise SystemExit(f"unknown benchmark {args.what!r}")
    result["machine_reference_s"] = bench.machine_reference()
    _emit(result, args.json)
    return 0


def _cmd_poses(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.scene.taskspace import lattice_poses

    spec = load_env_spec(args.env)
    try:
        poses = lattice_poses(spec, args.spacing, args.margin)
    except ValueError as e:
        print(f"error: --spacing/--margin: {e}", file=sys.stderr)
        return 2
    np.save(args.out, poses, allow_pickle=False)
    print(f"{len(poses)} poses -> {args.out}", file=sys.stderr)
    return 0


def _cmd_decompose(args: argparse.Namespace) -> int:
    import numpy as np

    from hap_gym.hap.offline import (
        load_hap_params,
        load_user_poses,
        parse_overrides,
        run_decomposition,
        tqdm_progress,
    )

    spec = load_env_spec(args.env)
    try:
        params = load_hap_params(spec, parse_overrides(args.set))
        poses = load_user_poses(args.poses) if args.poses else None
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    dec, info = run_decomposition(
        spec,
        params=params,
        poses=poses,
        empty_scene=args.empty_scene,
        use_cache=not args.no_cache,
        progress=tqdm_progress(params),
    )
    if args.out:
        dec.save_npz(args.out)
    if args.plot:
        from hap_gym.viz.plot import plot_decomposition

        plot_decomposition(spec, dec, args.plot)
    valid = dec.valid
    covered = np.zeros(len(valid), dtype=bool)
    for k in range(dec.n_subspaces):
        covered[dec.mapped(k)] = True
    reach = dec.stats.get("subspace_reachable")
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
        "params": params.to_dict(),
    }
    _emit(result, args.json)
    return 0


def _compare(
    env: str, agents: list[str], episodes: int, tasks: int, seed: int, motion: str, rrd: Path | None
) -> dict:
    from hap_gym.rollout import rollout, summarize

    spec = load_env_spec(env)
    per_agent: dict[str, list[dict]] = {}
    if rrd is not None:
        from hap_gym.rollout import record_comparison

        def progress(agent: str, ep: int) -> None:
            print(f"  {agent}: episode {ep + 1}/{episodes} done", file=sys.stderr, flush=True)

        per_agent = record_comparison(
            spec.gym_id, agents, episodes, tasks, seed, rrd, progress=progress, motion=motion
        )
    else:
        for name in agents:
            per_agent[name] = rollout(env, name, episodes, tasks, seed, motion=motion)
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
    agents = [a.strip() for a in args.agents.split(",") if a.strip()]
    result = _compare(args.env, agents, args.episodes, args.tasks, args.seed, args.motion, args.rrd)
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        _print_comparison(result)
        if args.rrd:
            print(f"trace: {args.rrd}  (open it with: rerun {args.rrd})")
    return 0


def _cmd_rollout(args: argparse.Namespace) -> int:
    args.agents = args.agent
    return _cmd_compare(args)


DEMO_AGENTS = ["hap", "hap-noprior", "robotsp", "cluster-rtsp", "greedy"]


def _cmd_demo(args: argparse.Namespace) -> int:
    rrd = Path("runs/demo.rrd")
    rrd.parent.mkdir(parents=True, exist_ok=True)
    print(
        "hap-gym demo: HAP vs the baselines on bookshelf-ur5, 3 episodes of 10 tasks",
        file=sys.stderr,
    )
    result = _compare("bookshelf-ur5", DEMO_AGENTS, 3, 10, 0, "full", rrd)
    _print_comparison(result)
    print(f"\ntrace of every episode: {rrd}\nopen it with: .venv/bin/rerun {rrd}")
    return 0


def _table(rows: list[dict], cols: list[str]) -> None:
    def fmt(v):
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    cells = [[fmt(r[c]) for c in cols] for r in rows]
    widths = [max(len(c), *(len(row[i]) for row in cells)) for i, c in enumerate(cols)]
    print("  ".join(c.ljust(w) for c, w in zip(cols, widths, strict=True)))
    for row in cells:
        print("  ".join(v.ljust(w) for v, w in zip(row, widths, strict=True)))


def _emit(result: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(result, indent=2))
    else:
        for k, v in result.items():
            print(f"{k}: {v}")


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="hap-gym", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)
    b = sub.add_parser("bench", help="benchmarks, printed as JSON with --json")
    b.add_argument("what", choices=["kinematics", "motion", "sequence", "step"])
    b.add_argument("env")
    b.add_argument("--json", action="store_true")
    b.add_argument("--seed", type=int, default=0)
    b.add_argument("--checks", type=int, default=20000, help="collision checks to time")
    b.add_argument("--tasks", default="30", help="sequence: task count, or a list like 5,10,30")
    b.add_argument("--trials", type=int, default=10, help="sequence: task sets per count")
    b.add_argument("--pairs", type=int, default=50, help="motion: segments to plan")
    b.add_argument("--episodes", type=int, default=3, help="step: episodes per mode")
    b.add_argument("--agent", default="hap", help="step: the agent that acts")
    b.add_argument("--seed-kind", default="straight", choices=["straight", "roadmap"])
    b.add_argument("--mode", default="full", choices=["full", "fast"], help="motion: pipeline")
    b.add_argument(
        "--goals",
        default="reachable",
        choices=["reachable", "any"],
        help="motion: only goals an RRT-Connect reaches from home (solvable pairs), or any",
    )
    b.set_defaults(func=_cmd_bench)
    ps = sub.add_parser(
        "poses", help="write a lattice of tool poses over the shelf (an .npy for --poses)"
    )
    ps.add_argument("env")
    ps.add_argument("--spacing", type=float, default=0.05, help="lattice step, m")
    ps.add_argument("--margin", type=float, default=0.05, help="inset from the outer faces, m")
    ps.add_argument("--out", type=Path, required=True)
    ps.set_defaults(func=_cmd_poses)

    dc = sub.add_parser("decompose", help="HAP offline stage: ε-GHA task-space decomposition")
    dc.add_argument("env")
    dc.add_argument("--poses", type=Path, help="an .npy of N x 4 x 4 tool-tip poses (world)")
    dc.add_argument(
        "--empty-scene", action="store_true", help="no shelf: robot self-collision only"
    )
    dc.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a parameter of agents/hap.yaml",
    )
    dc.add_argument("--out", type=Path, help="also write the result to this .npz")
    dc.add_argument("--plot", type=Path, help="draw the poses coloured by subspace to this PNG")
    dc.add_argument("--no-cache", action="store_true")
    dc.add_argument("--json", action="store_true")
    dc.set_defaults(func=_cmd_decompose)
    for name, helptext in (("rollout", "roll one agent out"), ("compare", "compare agents")):
        r = sub.add_parser(name, help=helptext)
        r.add_argument("env")
        if name == "rollout":
            r.add_argument("--agent", required=True)
        else:
            r.add_argument("--agents", required=True, help="comma-separated agent names")
        r.add_argument("--episodes", type=int, default=3)
        r.add_argument("--tasks", type=int, default=10)
        r.add_argument("--seed", type=int, default=0)
        r.add_argument("--motion", default="full", choices=["full", "fast"])
        r.add_argument("--rrd", type=Path, help="write a Rerun trace of every episode here")
        r.add_argument("--json", action="store_true")
        r.set_defaults(func=_cmd_rollout if name == "rollout" else _cmd_compare)
    d = sub.add_parser("demo", help="the main job (what `make demo` runs)")
    d.set_defaults(func=_cmd_demo)
    from hap_gym import bench, experiments

    experiments.add_parsers(sub, machine_reference=bench.machine_reference)
    return ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (SpecError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
