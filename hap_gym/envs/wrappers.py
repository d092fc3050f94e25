"""Wrappers that adapt `BookshelfEnv` to learning libraries.

`DiscreteActions` flattens the action to one `Discrete(max_tasks * max_candidates + 1)` index
(`task * max_candidates + candidate`; the last index goes home), always with a straight-line seed,
and exposes `action_masks()` as a flat boolean vector, as sb3-contrib's MaskablePPO (and its
`get_action_masks(vec_env)`) expects. Its observation is the env's Dict with every array flattened
to 1-D, for SB3's MultiInputPolicy. Its spaces pickle, so it runs in subprocess vector envs.
An index out of range is an error of the wrapper; a masked one goes to the env, whose
`invalid_action` policy handles it (an index from a Gymnasium vector env's batch reaches it
marked as such, so the env's "auto" default applies as for Dict actions).

What every agent shares about the env's actions (seed waypoints, the learner's flat masks, flat
spaces) is the action codec, `hap_gym.envs.actions`.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hap_gym.envs.actions import (
    MaskedDict,
    MaskedDiscrete,
    VectorAction,
    VectorIndex,
    flat_space,
)


class DiscreteActions(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Flat masked `Discrete` actions and SB3-friendly observations (see the module docstring).
    It records its (empty) constructor arguments, so `env.spec` can rebuild the wrapped env."""

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        base = env.unwrapped
        self.T, self.C = base.max_tasks, base.max_candidates
        source = base.action_space if isinstance(base.action_space, MaskedDict) else None
        self.action_space = MaskedDiscrete(self.T * self.C + 1, source)
        self.observation_space = spaces.Dict(
            {k: flat_space(sp) for k, sp in env.observation_space.spaces.items()}
        )

    def _obs(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {k: np.asarray(v).reshape(-1) for k, v in obs.items()}

    def action_masks(self) -> np.ndarray:
        m = self.env.unwrapped.action_masks()
        return np.concatenate([m["candidate"].reshape(-1), [True]])

    def to_dict_action(self, index: int) -> dict[str, Any]:
        a = np.asarray(index)
        if a.shape != () or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"action must be an integer index, got {index!r}")
        i = int(a)
        if not 0 <= i <= self.T * self.C:
            raise ValueError(f"action {i} out of range 0..{self.T * self.C}")
        if i == self.T * self.C:
            return {"task": self.T, "candidate": 0, "seed_length": 0}
        return {"task": i // self.C, "candidate": i % self.C, "seed_length": 0}

    def to_index(self, action: dict[str, Any]) -> int:
        """The flat index of a Dict action of the env (its seed is dropped: flat actions always
        move in a straight line)."""
        task = int(np.asarray(action["task"]))
        if task == self.T:
            return self.T * self.C
        return task * self.C + int(np.asarray(action.get("candidate", 0)))

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._obs(obs), info

    def step(self, action):
        act = self.to_dict_action(action)
        if isinstance(action, VectorIndex):  # from a Gymnasium vector env's batch: say so
            act = VectorAction(act)
        obs, reward, term, trunc, info = self.env.step(act)
        return self._obs(obs), reward, term, trunc, info
