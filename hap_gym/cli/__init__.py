"""The `hap-gym` command line: one module per command (`bench`, `poses`, `decompose`, `rollout`
with `compare` and `demo`, `train`, `dataset`, `select`, `experiments` with `benchmark` and
`report`), their shared parser pieces (`parser`), output (`output`) and argument checks (`inputs`).

Every argument is checked before any work starts (`inputs`): a bad one exits with status 2 and
one line naming it and what it accepts. An env is a name in `envs/`, the path of an env YAML
file, or a registered gym id, in every command.
"""

from __future__ import annotations

import argparse
import sys
import warnings

from hap_gym import __version__
from hap_gym.cli import bench, dataset, decompose, experiments, poses, rollout, select, train
from hap_gym.cli.inputs import UsageError
from hap_gym.cli.parser import Parser, known
from hap_gym.config.spec import SpecError
from hap_gym.util.paths import CacheRootError

DESCRIPTION = (
    "Robot task sequencing on a PyBullet bookshelf: HAP and the baselines as Gymnasium agents.\n"
    "An env is given by name, by the path of an env YAML file, or by gym id, in every command."
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="hap-gym", description=DESCRIPTION, epilog=known())
    p.add_argument("--version", action="version", version=f"hap-gym {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench.add_parser(sub)
    poses.add_parser(sub)
    decompose.add_parser(sub)
    rollout.add_parser(sub)
    train.add_parser(sub)
    dataset.add_parser(sub)
    select.add_parser(sub)
    experiments.add_parsers(sub)
    return p


def _one_line_warning(message, category, filename, lineno, line=None) -> str:  # noqa: ANN001
    return f"hap-gym: warning: {message}\n"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)  # for a command that re-runs itself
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
