"""Wrappers that adapt `BookshelfEnv` to learning libraries.

`DiscreteActions` flattens the action to one `Discrete(max_tasks * max_candidates + 1)` index
(`task * max_candidates + candidate`; the last index goes home), always with a straight-line seed,
and exposes `action_masks()` as a flat boolean vector, as sb3-contrib's MaskablePPO (and its
`get_action_masks(vec_env)`) expects. Its observation is the env's Dict with every array flattened
to 1-D, for SB3's MultiInputPolicy. Its spaces pickle, so it runs in subprocess vector envs.

Beside it, what every agent shares about the env's actions: `seed_waypoints` (a seed path as the
action's `seed`/`seed_length` fields) and `learner_masks` (the flat masks a learner uses).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from hap_gym.envs.bookshelf import MaskedDict


class MaskedDiscrete(spaces.Discrete):
    """The flat action space. `sample()` without a mask draws among the valid actions of the
    env's `MaskedDict` action space's copy of the masks (a space, not the env: it pickles);
    `sample(mask=wrapper.action_masks().astype(np.int8))` draws from the given mask."""

    def __init__(self, n: int, source: MaskedDict | None = None) -> None:
        super().__init__(n)
        self.source = source

    def sample(self, mask: Any = None, probability: Any = None) -> np.int64:
        if mask is None and probability is None and self.source is not None:
            m = self.source.masks
            if m is not None:
                mask = np.concatenate([m["candidate"].reshape(-1), [True]]).astype(np.int8)
        return super().sample(mask=mask, probability=probability)


def learner_masks(candidate_mask: np.ndarray, at_home: np.ndarray) -> np.ndarray:
    """Flat masks `(..., T·C + 1)` from candidate masks `(..., T·C)` and at-home flags `(...)`:
    the candidates, then home, except home from home while a task can be chosen (a zero-cost
    no-op the env allows; a learner would idle on it to truncation)."""
    cand = np.asarray(candidate_mask) > 0
    home = ~((np.asarray(at_home) > 0) & cand.any(axis=-1))
    return np.concatenate([cand, home[..., None]], axis=-1)


def seed_waypoints(path: np.ndarray | None, W: int, dof: int, fill: np.ndarray) -> dict:
    """The env's `seed`/`seed_length` action fields for a full seed path (interior waypoints,
    subsampled to at most W)."""
    out = np.broadcast_to(np.asarray(fill, dtype=float), (W, dof)).copy()
    if path is None or len(path) <= 2:
        return {"seed": out, "seed_length": 0}
    inner = path[1:-1]
    if len(inner) > W:
        inner = inner[np.round(np.linspace(0, len(inner) - 1, W)).astype(int)]
    out[: len(inner)] = inner
    return {"seed": out, "seed_length": len(inner)}


def flat_space(sp: spaces.Space) -> spaces.Space:
    """The same space with every array flattened to 1-D (what SB3's MultiInputPolicy expects)."""
    if isinstance(sp, spaces.Box):
        return spaces.Box(sp.low.reshape(-1), sp.high.reshape(-1), dtype=sp.dtype)
    if isinstance(sp, spaces.MultiDiscrete):
        return spaces.MultiDiscrete(sp.nvec.reshape(-1))
    if isinstance(sp, spaces.MultiBinary):
        return spaces.MultiBinary(int(np.prod(sp.shape)))
    return sp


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
        obs, reward, term, trunc, info = self.env.step(self.to_dict_action(action))
        return self._obs(obs), reward, term, trunc, info
