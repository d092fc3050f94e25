"""Datasets of (observation, expert action) pairs from HAP's `expert_action`, as `.npz`.

Each row is one step: the env's structured observation (plus the subspace feature, so one dataset
serves both ablations), the expert's flat action index (`DiscreteActions` layout), the target set
(every slot holding the same configuration and base as the expert's choice: candidates repeat
cyclically, and the pointer scores repeats alike), the reward, and the episode index. Loading
never unpickles (`allow_pickle=False`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.envs.actions import seed_waypoints
from hap_gym.hap.subspaces import Subspaces
from hap_gym.learning.features import subspace_obs

OBS_DTYPES = {
    "q": np.float32,
    "base": np.float32,
    "at_home": np.int8,
    "task_poses": np.float32,
    "task_status": np.int8,
    "pending": np.int8,
    "candidates": np.float32,
    "candidate_mask": np.int8,
    "candidate_base": np.int8,
    "candidate_count": np.float32,
    "candidate_subspace": np.int8,
    "candidate_subspace_dist": np.float32,
    "q_subspace": np.int8,
}
FORMAT = "hap-gym-dataset/2"  # 2: q_subspace


@dataclass
class Dataset:
    obs: dict[str, np.ndarray]
    expert: np.ndarray  # (N,) flat expert action index
    target: np.ndarray  # (N, T*C + 1) bool: actions equivalent to the expert's
    reward: np.ndarray  # (N,)
    episode: np.ndarray  # (N,) episode index (rows of one episode are consecutive)
    meta: dict[str, Any]

    def __len__(self) -> int:
        return len(self.expert)

    def returns(self, gamma: float) -> np.ndarray:
        """Discounted return-to-go of each row within its episode."""
        out = np.zeros(len(self), dtype=np.float64)
        acc = 0.0
        for i in range(len(self) - 1, -1, -1):
            if i == len(self) - 1 or self.episode[i + 1] != self.episode[i]:
                acc = 0.0
            acc = self.reward[i] + gamma * acc
            out[i] = acc
        return out

    def concat(self, other: Dataset) -> Dataset:
        off = int(self.episode.max()) + 1 if len(self) else 0
        return Dataset(
            {k: np.concatenate([self.obs[k], other.obs[k]]) for k in self.obs},
            np.concatenate([self.expert, other.expert]),
            np.concatenate([self.target, other.target]),
            np.concatenate([self.reward, other.reward]),
            np.concatenate([self.episode, other.episode + off]),
            {**self.meta, "episodes": self.meta.get("episodes", 0) + other.meta.get("episodes", 0)},
        )

    def save_npz(self, path: str | Path) -> None:
        import json

        arrays = {f"obs.{k}": v for k, v in self.obs.items()}
        np.savez_compressed(
            path,
            **arrays,
            expert=self.expert,
            target=self.target,
            reward=self.reward,
            episode=self.episode,
            meta=np.array(json.dumps({**self.meta, "format": FORMAT})),
        )

    @classmethod
    def load_npz(cls, path: str | Path) -> Dataset:
        import json

        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            if meta.get("format") != FORMAT:
                raise ValueError(f"{path}: format must be {FORMAT!r}, got {meta.get('format')!r}")
            obs = {k[4:]: z[k] for k in z.files if k.startswith("obs.")}
            return cls(obs, z["expert"], z["target"], z["reward"], z["episode"], meta)


def action_index(action: dict[str, Any], T: int, C: int) -> int:
    """Flat `DiscreteActions` index of a Dict action."""
    t = int(action["task"])
    return T * C if t == T else t * C + int(action["candidate"])


def target_set(obs: dict[str, np.ndarray], index: int, T: int, C: int) -> np.ndarray:
    """Every action equivalent to `index`: same task, same configuration and base."""
    out = np.zeros(T * C + 1, dtype=bool)
    if index == T * C:
        out[-1] = True
        return out
    t, c = divmod(index, C)
    Q = np.asarray(obs["candidates"])[t]
    same = (np.abs(Q - Q[c]).max(axis=1) < 1e-9) & (
        np.asarray(obs["candidate_base"])[t] == np.asarray(obs["candidate_base"])[t, c]
    )
    same &= np.asarray(obs["candidate_mask"])[t] > 0
    same[c] = True
    out[t * C : (t + 1) * C] = same
    return out


class Rows:
    """A dataset being built row by row: each step's observation with its subspace feature
    (`features`), the flat index of the action taken (the expert's label) and its target set,
    the reward, the episode index."""

    def __init__(self, T: int, C: int) -> None:
        self.T, self.C = T, C
        self.obs: dict[str, list] = {k: [] for k in OBS_DTYPES}
        self.expert: list[int] = []
        self.target: list[np.ndarray] = []
        self.reward: list[float] = []
        self.episode: list[int] = []

    def add(self, obs: dict[str, Any], features: dict[str, Any], index: int, episode: int) -> None:
        """One step's row (its reward comes with `reward`, once the step is taken)."""
        full = {**obs, **features}
        for k in OBS_DTYPES:
            self.obs[k].append(np.asarray(full[k]).astype(OBS_DTYPES[k]))
        self.expert.append(int(index))
        self.target.append(target_set(obs, int(index), self.T, self.C))
        self.episode.append(int(episode))

    def dataset(self, meta: dict[str, Any]) -> Dataset:
        return Dataset(
            {k: np.stack(v) for k, v in self.obs.items()},
            np.asarray(self.expert, dtype=np.int64),
            np.stack(self.target),
            np.asarray(self.reward, dtype=np.float64),
            np.asarray(self.episode, dtype=np.int64),
            meta,
        )


def collect(
    env,
    expert,
    seeds: list[int],
    online: HAPOnlineSpec,
    learner: Callable[[dict[str, np.ndarray]], int] | None = None,
    beta: float = 1.0,
    rng: np.random.Generator | None = None,
    max_steps: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> Dataset:
    """Roll episodes on `seeds`; the expert labels every state (and `online`, its online
    settings, the subspace features of the rows). The action executed is the
    expert's with probability `beta`, else the learner's (DAgger); `learner=None` is pure BC.
    Stops after the episode in which `max_steps` rows are reached."""
    u = env.unwrapped
    T, C = u.max_tasks, u.max_candidates
    subspaces = Subspaces.of(u.decomposition, online)
    rng = rng or np.random.default_rng(0)
    rows = Rows(T, C)
    ep_returns = []
    n_ep = 0
    for e, seed in enumerate(seeds):
        obs, info = env.reset(seed=int(seed))
        expert.reset(obs, info)
        done, total = False, 0.0
        while not done:
            features = subspace_obs(subspaces, obs)
            a = expert.expert_action(obs, info)
            rows.add(obs, features, action_index(a, T, C), e)
            if learner is not None and rng.random() >= beta:
                act = _flat_action(int(learner({**obs, **features})), T, C, u)
            else:
                act = a
            obs, r, term, trunc, info = env.step(act)
            rows.reward.append(float(r))
            total += float(r)
            done = term or trunc
            if progress is not None:
                progress(1)
        ep_returns.append(total)
        n_ep += 1
        if max_steps is not None and len(rows.expert) >= max_steps:
            break
    return rows.dataset(
        {
            "env": u.env_spec.name,
            "max_tasks": T,
            "max_candidates": C,
            "episodes": n_ep,
            "seeds": [int(s) for s in seeds[:n_ep]],
            "beta": float(beta),
            "expert": str(getattr(expert, "name", "")),
            "mean_return": float(np.mean(ep_returns)) if ep_returns else None,
        },
    )


def _flat_action(j: int, T: int, C: int, u) -> dict[str, Any]:
    """A learner's flat index as a Dict action with a straight-line seed (as DiscreteActions)."""
    seed = seed_waypoints(None, u.max_seed_waypoints, u.dof, u.q_home)
    if j == T * C:
        return {"task": T, "candidate": 0, **seed}
    t, c = divmod(j, C)
    return {"task": t, "candidate": c, **seed}
