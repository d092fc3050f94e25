"""The env as a viewer reads it: a typed, read-only view (`BookshelfEnv.view`).

A trace or a live viewer (`hap_gym.viz`, a layer above the envs) draws the scene, the robot and
the episode from this view, the env's observations and infos and its public `last_trajectory`:
never from the env's own world, episode or decomposition objects. `tests/test_layout.py` checks
that viz reads nothing else of an env.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from hap_gym.config.spec import EnvSpec
from hap_gym.kinematics.robot import Robot
from hap_gym.scene.layout import UnknownObject


@dataclass(frozen=True)
class SceneView:
    """What a viewer needs of a bookshelf env.

    spec: the env file (shelf, base poses, pedestal). robot: the arm's kinematics, at the base
    pose the env is at now (`fk_batch`, `urdf`, `tool_frame`, pinocchio `model`,
    `T_world_base`). link_names: the links that carry collision geometry, in the simulator's
    joint order. subspace_sizes / subspace_reachable: the HAP decomposition's subspaces (mapped
    poses, and whether a motion from home reaches each). objects: the current episode's unknown
    objects."""

    spec: EnvSpec
    robot: Robot
    link_names: tuple[str, ...]
    subspace_sizes: tuple[int, ...]
    subspace_reachable: tuple[bool, ...]
    q_home: np.ndarray
    objects: Callable[[], list[UnknownObject]]
