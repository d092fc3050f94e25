"""What every command's parser shares: one-line errors, defaults in the help, the env argument,
the lists of envs and agents, and `--tasks` defaulting to the env's `tasks.default_tasks`."""

from __future__ import annotations

import argparse
from typing import Any

from hap_gym.cli.inputs import agent_names, count
from hap_gym.config.spec import available_envs

TASKS_HELP = "tasks per episode, up to the env's tasks.max_tasks (default: its tasks.default_tasks)"


class Formatter(argparse.ArgumentDefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """Shows each option's default (not for flags and options without one); keeps the
    epilog's line breaks."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        d = action.default
        if d is None or d is False or d == [] or d is argparse.SUPPRESS or action.required:
            return action.help
        return super()._get_help_string(action)


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line (no usage block) and whose subparsers show
    defaults too."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", Formatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def known() -> str:
    """The epilog naming the envs and agents."""
    return (
        f"environments: {', '.join(available_envs())}\n"
        "  (or the path of an env YAML file, or a gym id such as hap_gym/Bookshelf-UR5-v0)\n"
        f"agents: {', '.join(agent_names())}\n"
        "  (or the path of an agent YAML file)"
    )


def env_arg(p: argparse.ArgumentParser) -> None:
    p.add_argument("env", help=f"env name ({', '.join(available_envs())}) or env YAML path")


def tasks_arg(p: argparse.ArgumentParser, help: str = TASKS_HELP) -> None:
    """`--tasks N`, default: the env's `tasks.default_tasks` (resolved by the command's check,
    `inputs.task_count`, once the env is known)."""
    p.add_argument("--tasks", type=count, default=None, help=help)
