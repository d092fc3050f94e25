"""hap-gym: robot task sequencing on a PyBullet bookshelf, with HAP as the expert policy.

`import hap_gym` registers one Gymnasium environment per spec file in `envs/` under the spec's
`gym_id` (e.g. `hap_gym/Bookshelf-UR5-v0`), and the generic `hap_gym/Bookshelf-v0`, which takes
any env by name or YAML path: `gym.make("hap_gym/Bookshelf-v0", env="my-shelf.yaml")`
(`make_env` takes an id, a name or a path alike). A broken env file is skipped with a warning
naming its file and line; the others still register.
"""

from __future__ import annotations

from pathlib import Path

from hap_gym.util.numba_cache import configure as _configure_numba_cache
from hap_gym.util.status import configure as _configure_status

__version__ = "0.1.0"

#: the Gymnasium id that takes the env as a keyword: `env=` a name in `envs/` or a YAML path
GENERIC_ID = "hap_gym/Bookshelf-v0"
_ENTRY_POINT = "hap_gym:make_bookshelf"

_configure_status()
_configure_numba_cache()  # before any module with compiled kernels is imported


def make_bookshelf(render_mode: str | None = None, viewer=None, **kwargs):
    """The registered envs' entry point: `BookshelfEnv(**kwargs)`, with `render_mode="human"`
    wrapped in `hap_gym.viz.live.LiveViewer`, which streams it to a Rerun viewer (`viewer=` a
    recording stream of your own; default: one spawned at the first reset)."""
    from hap_gym.envs.bookshelf import BookshelfEnv

    if viewer is not None and render_mode != "human":
        raise ValueError("viewer= is the live stream of render_mode='human'; set that mode")
    env = BookshelfEnv(render_mode=render_mode, **kwargs)
    if render_mode != "human":
        return env
    from hap_gym.viz.live import LiveViewer

    return LiveViewer(env, viewer)


make_bookshelf.metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 4}


class EnvFileWarning(UserWarning):
    """An env file could not be registered (the message names the file and why)."""


def register_envs(folder: str | Path | None = None) -> list[str]:
    """Register every `*.yaml` in `folder` (default: the package's `envs/`) under its `gym_id`;
    returns the ids registered now. A file that is not valid YAML, has no usable `gym_id`, or
    repeats another file's id is skipped with an `EnvFileWarning`; it never stops the others.
    Field errors surface when the env is made (`gym.make` raises the file's `SpecError`)."""
    import warnings

    import gymnasium as gym

    from hap_gym.config.spec import SpecError, read_env_file
    from hap_gym.util.paths import envs_dir

    def skip(message: str) -> None:
        warnings.warn(message, EnvFileWarning, stacklevel=3)

    if GENERIC_ID not in gym.registry:
        # step outcomes depend on wall-clock budgets (planning times in info, BIT*'s time limit)
        gym.register(id=GENERIC_ID, entry_point=_ENTRY_POINT, nondeterministic=True)
    done = []
    for path in sorted(Path(folder or envs_dir()).glob("*.yaml")):
        env = path.stem if folder is None else str(path)
        try:
            raw, _ = read_env_file(path)
        except SpecError as e:
            skip(f"{e} (env {path.stem!r} is not registered)")
            continue
        gym_id = raw.get("gym_id")
        if not isinstance(gym_id, str) or not gym_id:
            skip(
                f"{path}: gym_id: missing or not a string (env {path.stem!r} is not registered; "
                f"gym.make({GENERIC_ID!r}, env={env!r}) still makes it)"
            )
            continue
        known = gym.registry.get(gym_id)
        if known is not None:
            if known.kwargs.get("env") != env:
                skip(
                    f"{path}: gym_id {gym_id!r} is already registered for env "
                    f"{known.kwargs.get('env')!r} (give this file its own gym_id)"
                )
            continue
        try:
            gym.register(
                id=gym_id, entry_point=_ENTRY_POINT, kwargs={"env": env}, nondeterministic=True
            )
        except gym.error.Error as e:
            skip(f"{path}: gym_id {gym_id!r}: {e} (env {path.stem!r} is not registered)")
            continue
        done.append(gym_id)
    return done


def make_env(env: str | Path, **kwargs):
    """`gym.make` of an env given the way every hap-gym command takes it: a registered id
    (`hap_gym/Bookshelf-UR5-v0`), a name in `envs/` (`bookshelf-ur5`), or an env YAML path
    (through `hap_gym/Bookshelf-v0`). `kwargs` go to `BookshelfEnv` (num_tasks, motion, ...)."""
    import gymnasium as gym

    from hap_gym.config.spec import load_env_spec
    from hap_gym.util.paths import envs_dir

    if isinstance(env, str) and env in gym.registry:
        return gym.make(env, **kwargs)
    spec = load_env_spec(env)
    source = Path(spec.source).resolve()
    known = gym.registry.get(spec.gym_id)
    if known is not None and source == (envs_dir() / f"{known.kwargs.get('env')}.yaml").resolve():
        return gym.make(spec.gym_id, **kwargs)
    return gym.make(GENERIC_ID, env=str(source), **kwargs)


register_envs()
