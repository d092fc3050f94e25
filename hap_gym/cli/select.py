"""`hap-gym select RUN.json ... --candidates A,B`: which trained policy ships, by the selection
rule (`training.selection`), from saved `bench policies --json` runs of the same episodes. No
simulator import: it reads the files."""

from __future__ import annotations

import argparse
from typing import Any

from hap_gym.cli.inputs import UsageError, saved_run
from hap_gym.cli.output import emit


def _tie(text: str) -> float | None:
    if text.strip().lower() == "none":
        return None
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number >= 0 or none, got {text!r}") from None
    if not v >= 0:
        raise argparse.ArgumentTypeError(f"expected a number >= 0 or none, got {text!r}")
    return v


def _nonnegative(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v >= 0 and v < float("inf")):
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def run(args: argparse.Namespace) -> int:
    from hap_gym.training.selection import SelectionRule, merge_runs, select, selection_markdown

    runs = [(path, saved_run(path, "RUN")) for path in args.runs]
    try:
        merged = merge_runs(runs)
    except ValueError as e:
        raise UsageError("RUN", str(e)) from None
    candidates = [c.strip() for c in args.candidates.split(",")]
    if not all(candidates) or len(set(candidates)) != len(candidates):
        raise UsageError(
            "--candidates",
            f"expected distinct comma-separated agent names, got {args.candidates!r}",
        )
    missing = [n for n in [args.reference, *candidates] if n not in merged["agents"]]
    if missing:
        raise UsageError(
            "--candidates" if args.reference not in missing else "--reference",
            f"no agent {', '.join(missing)} in {', '.join(args.runs)} "
            f"(they hold {', '.join(merged['agents'])})",
        )
    rule = SelectionRule(
        min_gain_percent=args.min_gain,
        success_tolerance=args.success_tolerance / 100.0,
        tie_stderr=args.tie_stderr,
    )
    result = select(merged, candidates, args.reference, rule)
    if args.json:
        emit(result, True)
    else:
        print(selection_markdown(result), end="")
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "select",
        help="which trained policy ships: the selection rule over saved bench policies runs",
        description=(
            "Apply the selection rule to candidates in saved `hap-gym bench policies --json`\n"
            "runs of the same episodes (same env, seeds, tasks, motion mode and settings).\n"
            "Eligible: return at least MIN_GAIN % over the reference's, success at least the\n"
            "reference's minus SUCCESS_TOLERANCE points, and jerk (mean, median, p95) at most\n"
            "the reference's. Of the eligible, the highest return is B; the candidates within\n"
            "TIE_STDERR paired standard errors of B tie, and the one among them with the lowest\n"
            "jerk score (the mean ratio of its three jerk figures to the reference's) is\n"
            "chosen. --tie-stderr none chooses B."
        ),
    )
    p.add_argument("runs", nargs="+", metavar="RUN", help="bench policies --json files")
    p.add_argument("--candidates", required=True, help="comma-separated agents of the runs")
    p.add_argument("--reference", default="hap", help="the expert the rule compares with")
    p.add_argument(
        "--min-gain", type=float, default=10.0, help="least return gain over the reference, %%"
    )
    p.add_argument(
        "--success-tolerance",
        type=_nonnegative,
        default=1.0,
        help="how many points of success under the reference's still pass",
    )
    p.add_argument(
        "--tie-stderr",
        type=_tie,
        default=1.0,
        help="tie margin in paired standard errors of the return difference to B, or none",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run)
