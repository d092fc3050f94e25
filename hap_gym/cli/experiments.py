"""`hap-gym benchmark ENV` (the paper's sweep, `experiments.sweep`) and `hap-gym report DIR`
(its figures and tables, `experiments.report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hap_gym.cli.inputs import count, int_at_least, seed


def run_benchmark(args: argparse.Namespace) -> int:
    from hap_gym import bench
    from hap_gym.experiments.sweep import parse_list, run_benchmark

    agents = parse_list(args.agents, "--agents")
    tasks = parse_list(args.tasks, "--tasks", int)
    try:
        run_benchmark(
            args.env, agents, tasks, args.trials, args.seed, args.motion, args.out,
            workers=args.workers, ray=args.ray, machine_reference=bench.machine_reference,
        )  # fmt: skip
    except KeyboardInterrupt:
        return 130
    if not args.no_report:
        from hap_gym.experiments.report import write_report

        md = write_report(args.out)
        print(f"report: {md}", file=sys.stderr)
    return 0


def run_report(args: argparse.Namespace) -> int:
    from hap_gym.experiments.report import write_report

    md = write_report(args.dir)
    print(f"report: {md}", file=sys.stderr)
    return 0


def add_parsers(sub: Any) -> None:
    from hap_gym.experiments.sweep import PAPER_TASKS

    b = sub.add_parser(
        "benchmark", help="the paper's sweep: agents x task counts x trials, resumable, to Parquet"
    )
    b.add_argument("env")
    b.add_argument("--agents", default="hap,hap-noprior,robotsp,cluster-rtsp")
    b.add_argument("--tasks", default=",".join(map(str, PAPER_TASKS)), help="task counts")
    b.add_argument("--trials", type=count, default=50, help="trials per agent and task count")
    b.add_argument("--seed", type=seed, default=0, help="the sweep's seed")
    b.add_argument("--motion", default="full", choices=["full", "fast"])
    b.add_argument("--out", type=Path, required=True)
    b.add_argument(
        "--workers", type=int_at_least(0), help="local worker processes (default 2; 0: inline)"
    )
    b.add_argument("--ray", metavar="auto|ADDRESS", help="run the trials on a Ray cluster")
    b.add_argument("--no-report", action="store_true", help="skip `report` at the end")
    b.set_defaults(func=run_benchmark)

    r = sub.add_parser("report", help="figures and tables of a benchmark sweep's rows")
    r.add_argument("dir", type=Path, help="the --out directory of `hap-gym benchmark`")
    r.set_defaults(func=run_report)
