"""hap-gym: robot task sequencing on a PyBullet bookshelf, with HAP as the expert policy.

`import hap_gym` registers one Gymnasium environment per spec file in `envs/` under the spec's
`gym_id` (e.g. `hap_gym/Bookshelf-UR5-v0`).
"""

from __future__ import annotations

from hap_gym.util.numba_cache import configure as _configure_numba_cache

__version__ = "0.1.0"

_configure_numba_cache()  # before any module with compiled kernels is imported


def _register_envs() -> None:
    import gymnasium as gym
    import yaml

    from hap_gym.util.paths import envs_dir

    for path in sorted(envs_dir().glob("*.yaml")):
        raw = yaml.safe_load(path.read_text()) or {}
        gym_id = raw.get("gym_id")
        if not gym_id or gym_id in gym.registry:
            continue
        # step outcomes depend on wall-clock budgets (planning times in info, BIT*'s time limit)
        gym.register(
            id=gym_id,
            entry_point="hap_gym.envs.bookshelf:BookshelfEnv",
            kwargs={"env": path.stem},
            nondeterministic=True,
        )


_register_envs()
