"""`hap-gym train ENV [--config FILE]`: BC, DAgger, PPO or BC then PPO (`training.train`).

The settings are a `config.training.TrainConfig`: a settings file's fields (`--config`, e.g.
`hyperparams/bc-ur5.yaml`), each flag given overriding its field, the model's defaults for the
rest (the flags default to "not given"; `--help` shows the model's defaults). The manifest
records the resolved settings beside the command.
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys
from pathlib import Path
from typing import Any, get_args

from hap_gym.cli.inputs import UsageError, counts, env_reference, resolve_env, task_count
from hap_gym.cli.parser import env_arg, known
from hap_gym.config.agents import PolicySeeds
from hap_gym.config.training import ALGOS, TrainConfig, load_train_config
from hap_gym.util import float_pin

#: flag (argparse dest) -> the settings fields it sets; `--lr` sets the learning rate of every
#: phase of the run's algorithm (see `_lr_fields`)
FLAG_FIELDS: dict[str, tuple[str, ...]] = {
    "algo": ("algo",),
    "policy": ("policy",),
    "timesteps": ("timesteps",),
    "bc_timesteps": ("bc_timesteps",),
    "tasks": ("tasks",),
    "envs": ("envs",),
    "seed": ("seed",),
    "subspace": ("subspace",),
    "hidden": ("hidden",),
    "epochs": ("bc", "epochs"),
    "dataset": ("dataset",),
    "dagger_iters": ("dagger", "iterations"),
    "dagger_decay": ("dagger", "decay"),
    "eval_episodes": ("eval_episodes",),
    "checkpoint_every": ("checkpoint_every",),
    "seed_paths": ("seed_paths",),
    "jerk_penalty": ("jerk_penalty",),
    "expert": ("expert",),
    "motion": ("motion",),
    "init": ("init",),
    "straight_free": ("straight_free",),
    "task_mix": ("task_mix",),
}


def _default(*path: str) -> Any:
    """The model's default of a field (what the help shows)."""
    value: Any = TrainConfig.model_fields[path[0]].default
    for part in path[1:]:
        value = getattr(value, part)
    return value


def _lr_fields(algo: str, init: bool = False) -> list[tuple[str, ...]]:
    """The learning rates `--lr` sets: BC's (bc, dagger), PPO's (ppo; `fine_tune`'s when PPO
    starts from an `init` policy), both phases' (bc+ppo)."""
    return {
        "bc": [("bc", "lr")],
        "dagger": [("bc", "lr")],
        "ppo": [("fine_tune" if init else "ppo", "learning_rate")],
        "bc+ppo": [("bc", "lr"), ("fine_tune", "learning_rate")],
    }[algo]


def _set(tree: dict[str, Any], path: tuple[str, ...], value: Any) -> None:
    for part in path[:-1]:
        tree = tree.setdefault(part, {})
    tree[path[-1]] = value


def config_from_args(args: argparse.Namespace, env: str) -> TrainConfig:
    """The settings of a parsed `train` command: its file (if any), then its flags, then `env`
    (the positional ENV), then `tasks` resolved against the env."""
    overrides: dict[str, Any] = {"env": env}
    flags: dict[tuple[str, ...], str] = {("env",): "env"}
    for dest, path in FLAG_FIELDS.items():
        value = getattr(args, dest)
        if value is not None:
            _set(overrides, path, value)
            flags[path] = "--" + dest.replace("_", "-")
    config = load_train_config(args.config, overrides, flags)
    if args.lr is not None:
        for path in _lr_fields(config.algo, config.init is not None):
            _set(overrides, path, args.lr)
            flags[path] = "--lr"
        config = load_train_config(args.config, overrides, flags)
    return config.resolved()


def check(args: argparse.Namespace) -> None:
    if args.float_path is None:
        try:
            args.float_path = float_pin.default_choice()
        except ValueError as e:
            raise UsageError("--float-path", f"its default: {e}") from None
    spec = resolve_env(args.env)
    if args.tasks is not None:
        task_count(spec, args.tasks)
    args.settings = config_from_args(args, env_reference(spec))


def run(args: argparse.Namespace) -> int:
    """Train; with `--float-path portable` (the default) in a new process under the pin unless
    this one already runs under it (`util.float_pin`: the loader reads glibc's masks at start)."""
    if args.float_path == "portable" and not float_pin.is_pinned(os.environ):
        from hap_gym.util import numba_cache

        # the kernel folder this process exported is the host's: the pinned one has its own
        ours = numba_cache.active is not None and os.environ.get("NUMBA_CACHE_DIR") == str(
            numba_cache.active
        )
        argv = [sys.executable, "-m", "hap_gym", *args.argv]
        return float_pin.run_pinned(argv, drop=("NUMBA_CACHE_DIR",) if ours else ())
    from hap_gym.training.train import train

    if args.float_path == "portable":  # the pin's first run: kernels for a generic x86-64
        from hap_gym.precompile import precompile_if_fresh

        precompile_if_fresh()

    command = "hap-gym " + shlex.join(sys.argv[1:])
    train(args.settings, args.out, command=command, progress=not args.no_progress)
    return 0


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        help="train a sequencing policy (BC, DAgger, PPO, BC+PPO)",
        epilog="Every flag defaults to the settings file's field, else the default shown.\n"
        + known(),
    )
    env_arg(p)
    p.add_argument(
        "--config",
        metavar="FILE",
        help="a settings file (YAML; hyperparams/<name>.yaml or a path): every flag overrides "
        "its field",
    )
    p.add_argument("--out", type=Path, required=True, help="the policy directory to write")

    def opt(flag: str, path: tuple[str, ...], help: str, *aliases: str, **kw: Any) -> None:
        p.add_argument(
            flag, *aliases, default=None, help=f"{help} (default {_default(*path)})", **kw
        )

    opt("--algo", ("algo",), "algorithm", choices=list(ALGOS))
    opt("--dataset", ("dataset",), "bc: learn from minari:ID instead of collecting a dataset")
    opt("--expert", ("expert",), "bc, dagger, bc+ppo: the planner agent imitated")
    opt("--policy", ("policy",), "policy network", choices=["pointer", "mlp"])
    opt("--timesteps", ("timesteps",), "env steps (see the docs)", type=int)
    opt("--bc-timesteps", ("bc_timesteps",), "bc+ppo: BC dataset steps", type=int)
    p.add_argument(
        "--tasks",
        type=int,
        default=None,
        help="tasks per episode, up to the env's tasks.max_tasks (default: its "
        "tasks.default_tasks)",
    )
    opt(
        "--task-mix",
        ("task_mix",),
        "PPO: draw each training episode's task count from these (e.g. 5,10,20)",
        type=counts,
    )
    opt("--envs", ("envs",), "subprocess envs (PPO)", type=int)
    opt("--seed", ("seed",), "the run's seed", type=int)
    opt(
        "--subspace",
        ("subspace",),
        "add the HAP-subspace slot feature",
        action=argparse.BooleanOptionalAction,
    )
    opt("--hidden", ("hidden",), "pointer width", type=int)
    opt("--epochs", ("bc", "epochs"), "BC epochs (DAgger: per iteration)", type=int)
    opt("--dagger-iters", ("dagger", "iterations"), "DAgger iterations", type=int)
    opt("--dagger-decay", ("dagger", "decay"), "β_i = decay^i", type=float)
    p.add_argument(
        "--lr",
        type=float,
        default=None,
        help=f"learning rate of the algorithm's phases (default: BC {_default('bc', 'lr')}, "
        f"PPO {_default('ppo', 'learning_rate')}, bc+ppo's PPO and PPO from --init "
        f"{_default('fine_tune', 'learning_rate')})",
    )
    opt("--eval-episodes", ("eval_episodes",), "validation episodes per point", type=int)
    opt(
        "--checkpoint-every",
        ("checkpoint_every",),
        "PPO env steps / BC epochs; 0 = auto",
        type=int,
    )
    opt(
        "--seed-paths",
        ("seed_paths",),
        "the policy's motion seeds when it acts as an agent (--seeds: its name before)",
        "--seeds",
        choices=list(get_args(PolicySeeds)),
    )
    opt(
        "--jerk-penalty",
        ("jerk_penalty",),
        "PPO: training reward minus this many s per 1,000 of a move's paper-measure jerk",
        type=float,
    )
    opt(
        "--motion",
        ("motion",),
        "PPO: the motion mode it trains and validates in (full: fine-tune where it scores)",
        choices=["fast", "full"],
    )
    opt(
        "--init",
        ("init",),
        "PPO: start from this pointer policy directory, with the fine_tune settings",
    )
    opt(
        "--straight-free",
        ("straight_free",),
        "PPO: the straight-line slot feature over this many nearest candidates (0: off)",
        type=int,
    )
    p.add_argument(
        "--float-path",
        choices=list(float_pin.CHOICES),
        default=None,
        help="portable: train under the pinned floating-point path, which every x86-64 CPU "
        "runs the same way, so the command's weights repeat bit for bit on another machine; "
        "host: the CPU's widest paths (faster kernels, weights tied to the CPU) (default "
        f"portable, or ${float_pin.DEFAULT_VARIABLE})",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.set_defaults(func=run, check=check)
