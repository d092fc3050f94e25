"""The CLI's argument checks: argument values, env and agent names, pose files, output paths;
and its input helpers (`--set` overrides, the decomposition bar).

Every check raises `UsageError` (a `ValueError`) naming the argument and what it accepts, before
any env, kernel or decomposition work starts; the CLI prints it as one line and exits 2. The
checks import nothing heavy (no PyBullet, no numba), so a bad argument fails in well under a
second.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import shutil
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from hap_gym.config.spec import EnvSpec, SpecError, available_envs, load_env_spec
from hap_gym.util.paths import agents_dir, data_root, envs_dir
from hap_gym.util.status import lines_through

#: the array an `.npz` given to `--poses` must hold (a decomposition's npz has it too), unless
#: another is named as `FILE.npz:NAME`
POSES_ARRAY = "poses"


class UsageError(ValueError):
    """A command-line argument is invalid; the message names it and the allowed values."""

    def __init__(self, argument: str, message: str) -> None:
        super().__init__(f"argument {argument}: {message}")
        self.argument = argument


# --- argparse types (they run while parsing: a bad value never reaches a command) -------------
def int_at_least(low: int) -> Callable[[str], int]:
    """An argparse type: an integer >= `low`."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be an integer >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"  # argparse names the type in its own messages
    return parse


count = int_at_least(1)
seed = int_at_least(0)


def float_above(low: float, inclusive: bool = False) -> Callable[[str], float]:
    """An argparse type: a finite float > `low` (>= with `inclusive`)."""
    rel = ">=" if inclusive else ">"

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or value < low or (value == low and not inclusive):
            raise argparse.ArgumentTypeError(f"must be a number {rel} {low:g}, got {text!r}")
        return value

    parse.__name__ = f"number {rel} {low:g}"
    return parse


def counts(text: str) -> list[int]:
    """An argparse type: one count or a comma-separated list of them (`5,10,30`)."""
    items = [t.strip() for t in text.split(",")]
    try:
        values = [int(t) for t in items]
    except ValueError:
        values = []
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(
            f"must be an integer >= 1 or a comma-separated list of them (e.g. 5,10,30), "
            f"got {text!r}"
        )
    return values


# --- names ------------------------------------------------------------------------------------
def agent_names() -> list[str]:
    """Names of the agent files in `agents/`."""
    return sorted(p.stem for p in agents_dir().glob("*.yaml"))


def resolve_env(text: str, argument: str = "env") -> EnvSpec:
    """An env given by name (`envs/<name>.yaml`), YAML path, or registered gym id: its spec. A
    problem in the file itself is the file's `SpecError` (file, line, field)."""
    name: str | Path = text
    if "/" in text and not text.endswith((".yaml", ".yml")) and not Path(text).exists():
        import gymnasium as gym

        import hap_gym  # registers the ids

        known = gym.registry.get(text)
        if known is None or "env" not in (known.kwargs or {}):
            ids = sorted(
                k for k in gym.registry if k.startswith("hap_gym/") and k != hap_gym.GENERIC_ID
            )
            raise UsageError(
                argument,
                f"{text!r} is neither an env file nor a registered env id ({', '.join(ids)}); "
                f"env names: {', '.join(available_envs())}",
            )
        name = known.kwargs["env"]
    try:
        return load_env_spec(name)
    except SpecError as e:
        if str(e).startswith("unknown environment") or "no such env file" in str(e):
            raise UsageError(argument, str(e)) from None
        raise


def env_reference(spec: EnvSpec) -> str:
    """How to name this env to the API: its name if its file is the one in `envs/`, else the
    path of its file."""
    source = Path(spec.source)
    if (envs_dir() / source.name).resolve() == source.resolve():
        return source.stem
    return str(source)


def saved_policies(path: str | None, env: str) -> dict[str, Any] | None:
    """A saved `bench policies --json` result for `--load` (None without one): JSON with the
    run's fields, of `env`, every agent with one return per episode."""
    if path is None:
        return None
    d = saved_run(path, "--load")
    if d["env"] != env:
        raise UsageError("--load", f"{path} is a run of {d['env']}, not of {env}")
    return d


def saved_run(path: str, argument: str) -> dict[str, Any]:
    """A saved `bench policies --json` result: JSON with the run's fields and every agent with
    one return per episode; errors name `argument`, the file and the field."""
    import json

    f = Path(path)
    if not f.is_file():
        raise UsageError(argument, f"no such file: {path}")
    try:
        d = json.loads(f.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UsageError(argument, f"{path}: not JSON ({e})") from None
    need = ("env", "episodes", "tasks", "seed", "motion", "agents")
    if not isinstance(d, dict) or any(k not in d for k in need):
        raise UsageError(argument, f"{path}: not a bench policies result (needs {', '.join(need)})")
    if not isinstance(d["agents"], dict) or not d["agents"]:
        raise UsageError(argument, f"{path}: field agents holds no agent")
    for name, m in d["agents"].items():
        r = m.get("returns") if isinstance(m, dict) else None
        if not isinstance(r, list) or len(r) != d["episodes"]:
            raise UsageError(
                argument, f"{path}: agents.{name}.returns must hold {d['episodes']} episode returns"
            )
    return d


def resolve_agents(text: str, argument: str = "--agents") -> list[str]:
    """Comma-separated agent names (or agent YAML paths, or `policy:DIR`), each existing, none
    twice."""
    names = [a.strip() for a in text.split(",")]
    if not all(names):
        raise UsageError(argument, f"expected comma-separated agent names, got {text!r}")
    if len(set(names)) != len(names):
        raise UsageError(argument, f"an agent is named twice in {text!r}")
    known = agent_names()
    for name in names:
        if name.startswith("policy:"):
            d = Path(name[len("policy:") :])
            if not (d / "manifest.json").is_file() and not d.is_absolute():
                d = data_root() / d
            if not (d / "manifest.json").is_file():
                raise UsageError(argument, f"{name}: no policy directory (manifest.json) at {d}")
        elif name.endswith((".yaml", ".yml")):
            if not Path(name).is_file():
                raise UsageError(argument, f"no such agent file: {name}")
        elif name not in known:
            raise UsageError(
                argument,
                f"unknown agent {name!r}: known are {', '.join(known)}, or an agent YAML path",
            )
    return names


def task_count(spec: EnvSpec, n: int | None, argument: str = "--tasks") -> int:
    """`n` tasks within the spec's bound `tasks.max_tasks`; None (the flag not given): the
    env's `tasks.default_tasks`."""
    if n is None:
        return spec.tasks.default_tasks
    bound = spec.tasks.max_tasks
    if not 1 <= n <= bound:
        raise UsageError(
            argument, f"must be in 1..{bound} (tasks.max_tasks of {spec.source}), got {n}"
        )
    return n


# --- files ------------------------------------------------------------------------------------
def output_path(path: Path, argument: str, suffixes: tuple[str, ...] = ()) -> Path:
    """An output file: its suffix checked, its parent folders created now (so a bad path fails
    before the work, not after it)."""
    if suffixes and path.suffix.lower() not in suffixes:
        raise UsageError(argument, f"must end in {' or '.join(suffixes)}, got {str(path)!r}")
    if path.is_dir():
        raise UsageError(argument, f"{path} is a folder; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        reason = (
            "a part of it is a file"
            if isinstance(e, FileExistsError | NotADirectoryError)
            else e.strerror
        )
        raise UsageError(argument, f"cannot create the folder {path.parent} ({reason})") from None
    return path


def load_user_poses(path: str | Path) -> np.ndarray:
    """Tool-tip poses in the world frame, (N, 4, 4), N >= 1, rigid transforms, loaded without
    pickle: an `.npy` of that array, or an `.npz` holding it as `poses` (a decomposition's npz
    does), or as another array named `FILE.npz:NAME`. Anything else is a `ValueError` saying
    what was expected."""
    text = str(path)
    array = None
    if ".npz:" in text:
        text, array = text.rsplit(":", 1)
    p = Path(text)
    expected = (
        f"expected an .npy of (N, 4, 4) poses, or an .npz with an array named {POSES_ARRAY!r} "
        "(or FILE.npz:NAME)"
    )
    if p.suffix.lower() not in (".npy", ".npz"):
        raise ValueError(f"{p}: {expected}")
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    with open(p, "rb") as fh:
        head = fh.read(6)
    zipped = head.startswith(b"PK\x03\x04")
    kind = ".npy" if head.startswith(b"\x93NUMPY") else ".npz" if zipped else None
    if kind != p.suffix.lower():
        found = f"an {kind} file" if kind else "not an .npy or .npz file (text, or another format)"
        raise ValueError(f"{p}: {found}; {expected}")
    try:
        loaded = np.load(p, allow_pickle=False)
    except ValueError as e:
        pickled = "pickle" in str(e)
        why = "it holds Python objects (pickled data), which are not loaded" if pickled else str(e)
        raise ValueError(f"{p}: {why}; {expected}") from None
    except (OSError, EOFError) as e:
        raise ValueError(f"{p}: cannot read it as {p.suffix} ({e}); {expected}") from None
    if isinstance(loaded, np.lib.npyio.NpzFile):
        with loaded as z:
            name = array or POSES_ARRAY
            if name not in z.files:
                raise ValueError(
                    f"{p}: no array named {name!r} (it has {', '.join(z.files) or 'none'}); "
                    f"{expected}"
                )
            try:
                P = z[name]
            except ValueError:
                why = "holds Python objects (pickled data), which are not loaded"
                raise ValueError(f"{p}: array {name!r} {why}") from None
        where = f"{p}:{name}"
    else:
        if array is not None or p.suffix.lower() != ".npy":
            raise ValueError(f"{p}: {expected}")
        P, where = loaded, str(p)
    if P.dtype.kind not in "fiu":
        raise ValueError(f"{where}: poses must be numbers, got dtype {P.dtype}")
    if P.ndim != 3 or P.shape[1:] != (4, 4):
        raise ValueError(f"{where}: poses must have shape (N, 4, 4), got {P.shape}")
    if len(P) == 0:
        raise ValueError(f"{where}: no poses (shape {P.shape}); at least one is needed")
    P = P.astype(float)
    if not np.isfinite(P).all():
        raise ValueError(f"{where}: poses contain NaN or inf")
    R = P[:, :3, :3]
    err = np.abs(R @ R.transpose(0, 2, 1) - np.eye(3)).max(axis=(1, 2))
    row = np.abs(P[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
    wrong = (err > 1e-6) | (row > 1e-9)
    if wrong.any():
        bad = int(np.argmax(wrong))
        raise ValueError(
            f"{where}: pose {bad} is not a rigid transform (rotation error {err[bad]:.2g}, "
            f"last row {P[bad, 3].tolist()})"
        )
    return P


def parse_overrides(items: list[str], argument: str = "--set") -> dict[str, Any]:
    """`key=value` strings (values parsed as YAML scalars) into a dict."""
    out = {}
    for item in items:
        k, eq, v = item.partition("=")
        if not eq or not k.strip():
            raise UsageError(argument, f"expected KEY=VALUE, got {item!r}")
        try:
            out[k.strip()] = yaml.safe_load(v)
        except yaml.YAMLError:
            raise UsageError(argument, f"{item!r}: the value is not a YAML scalar") from None
    return out


def motion_overrides(spec: EnvSpec, items: list[str], argument: str = "--motion-set") -> dict:
    """`KEY=VALUE` replacements of the env's `motion:` fields (`parse_overrides`), checked
    against its section as the env file is (`config.motion.with_motion_settings`)."""
    from hap_gym.config.motion import with_motion_settings

    settings = parse_overrides(items, argument)
    try:
        with_motion_settings(spec.motion, settings, "motion")
    except ValueError as e:
        raise UsageError(argument, str(e)) from None
    return settings


# --- output -----------------------------------------------------------------------------------
@contextlib.contextmanager
def decomposition_bar(total: int, desc: str = "subspaces") -> Iterator[Callable[[Any], None]]:
    """A decomposition progress callback drawing a bar on stderr. The bar appears at the first
    subspace (a cache hit draws none) and is closed when the block ends, however it ends."""
    from tqdm import tqdm

    bar = None

    def cb(p: Any) -> None:
        nonlocal bar
        if bar is None:
            bar = tqdm(total=total, desc=desc, file=sys.stderr, leave=False)
        bar.update(1)
        bar.set_postfix(size=p.size, coverage=f"{p.coverage:.2f}", base=p.base_index)

    def write(line: str) -> None:
        (tqdm.write if bar is not None else _stderr_line)(line, file=sys.stderr)

    try:
        with lines_through(write):
            yield cb
    finally:
        if bar is not None:
            bar.close()


def _stderr_line(line: str, file: Any) -> None:
    print(line, file=file, flush=True)


def viewer_command(rrd: Path) -> str:
    """A shell command that opens a Rerun file: the `rerun` next to this Python (the venv's),
    or on PATH, or `python -m rerun`."""
    here = Path(sys.executable).parent / "rerun"
    if here.is_file():
        return f"{here} {rrd}"
    found = shutil.which("rerun")
    return f"{found} {rrd}" if found else f"{sys.executable} -m rerun {rrd}"
