"""Slot features for the pointer policy, from the env's observation.

A slot is one (task, candidate) pair. Its features are: the candidate configuration, its
L∞ and L2 distance from the current configuration and from home, the task pose, the task's status,
the candidate's base pose and the at-home flag; optionally (an ablation) the HAP subspace of the
candidate's nearest mapped roadmap node and the distance to it, and (with it) whether that is the
subspace the robot is in; optionally whether the straight line from the current configuration to
the candidate is free (`straight_free_obs`, for the M valid candidates nearest the robot: a
blocked straight line is a bent, jerkier move, which the policy cannot see otherwise). The global
features are the current configuration, the at-home flag, the current base, the fraction of
tasks pending and (with the subspace feature) the robot's subspace: HAP's subspaces meet only at
home, so "is this slot in my subspace" is what a move that leaves one without going home turns on.

Observations come flat (the `DiscreteActions` wrapper, each array 1-D) or structured (the env's
own Dict); `structure` reshapes either to (B, T, C, ...) with T and C read from the arrays, so the
same weights serve any task count.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.hap.subspaces import Subspaces

SUBSPACE_KEY = "candidate_subspace"
SUBSPACE_DIST_KEY = "candidate_subspace_dist"
CURRENT_SUBSPACE_KEY = "q_subspace"
STRAIGHT_KEY = "candidate_straight_free"
N_STATUS = 4  # padding, pending, done, failed (sequencing.problem)


@dataclass(frozen=True)
class FeatureSpec:
    """What the feature builder needs to know about the env (stored in a checkpoint)."""

    dof: int
    n_bases: int
    q_home: tuple[float, ...]
    n_subspaces: int = 0  # > 0: the subspace feature is on (one-hot over K + 1, last = none)
    q_scale: float = float(np.pi)
    current_subspace: bool = False  # with n_subspaces: the robot's subspace and "same as mine"
    straight_free: int = 0  # > 0: the straight-line feature over this many nearest candidates

    def __post_init__(self) -> None:
        if isinstance(self.straight_free, bool) or int(self.straight_free) < 0:
            raise ValueError(
                f"feature spec: straight_free must be an int >= 0, not {self.straight_free!r}"
            )

    @property
    def slot_dim(self) -> int:
        """Features that vary per slot: cand, cand - q, L∞/L2 to q and to home, base one-hot
        (+ subspace one-hot over K + 1 and the distance to that node) (+ straight line free,
        last)."""
        n = 2 * self.dof + 4 + self.n_bases
        if self.n_subspaces:
            n += self.n_subspaces + 1 + 1 + int(self.current_subspace)
        return n + int(self.straight_free > 0)

    @property
    def task_dim(self) -> int:
        """Features shared by a task's slots: the task pose and its status one-hot."""
        return 7 + N_STATUS

    @property
    def global_dim(self) -> int:
        """Features shared by every slot: q, at home, current base one-hot, fraction pending
        (+ the robot's subspace one-hot over K + 1)."""
        n = self.dof + 1 + self.n_bases + 1
        if self.n_subspaces and self.current_subspace:
            n += self.n_subspaces + 1
        return n

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["q_home"] = list(d["q_home"])
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> FeatureSpec:
        known = set(cls.__dataclass_fields__)
        extra = set(d) - known
        if extra:
            raise ValueError(f"feature spec: unknown fields {sorted(extra)}")
        return cls(**{**d, "q_home": tuple(float(x) for x in d["q_home"])})


def feature_spec_for(env: gym.Env, subspace: bool = False, straight_free: int = 0) -> FeatureSpec:
    """The feature spec of an env (its public attributes; the subspace count if asked; the
    straight-line feature over `straight_free` nearest candidates if > 0)."""
    u = env.unwrapped
    return FeatureSpec(
        dof=int(u.dof),
        n_bases=int(u.n_bases),
        q_home=tuple(float(x) for x in u.q_home),
        n_subspaces=int(u.decomposition.n_subspaces) if subspace else 0,
        current_subspace=bool(subspace),
        straight_free=int(straight_free),
    )


class SubspaceFeature(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds `candidate_subspace` (T, C), `candidate_subspace_dist` (T, C) and `q_subspace` (1,)
    to the env's Dict observation: the HAP subspace of each candidate's nearest mapped node and
    the robot's own (`subspace_obs`), from the env's public `decomposition` under `online` (the
    expert's online settings: its match threshold). Wrap the raw env (before
    `DiscreteActions`)."""

    def __init__(self, env: gym.Env, online: HAPOnlineSpec) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, online=online)
        gym.ObservationWrapper.__init__(self, env)
        u = env.unwrapped
        self.subspaces = Subspaces.of(u.decomposition, online)
        K = self.subspaces.K
        T, C = u.max_tasks, u.max_candidates
        self.observation_space = spaces.Dict(
            {
                **env.observation_space.spaces,
                SUBSPACE_KEY: spaces.MultiDiscrete(np.full((T, C), K + 1)),
                SUBSPACE_DIST_KEY: spaces.Box(0.0, 100.0, (T, C), dtype=np.float64),
                CURRENT_SUBSPACE_KEY: spaces.MultiDiscrete(np.array([K + 1])),
            }
        )

    def observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**obs, **subspace_obs(self.subspaces, obs)}


def subspace_obs(subspaces: Subspaces, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The subspace observation arrays of an env observation: each candidate's subspace and
    distance to its nearest mapped node, (T, C) (`Subspaces.label_candidates`: looked up once
    per episode), and the robot's own subspace, (1,) (K, none, at home: subspaces meet
    there)."""
    sub, dist = subspaces.label_candidates(obs["candidates"], obs.get("candidate_count"))
    at_home = bool(np.asarray(obs["at_home"]).reshape(-1)[0])
    own = subspaces.K if at_home else int(subspaces.label(np.asarray(obs["q"])[None])[0][0])
    return {
        SUBSPACE_KEY: sub,
        SUBSPACE_DIST_KEY: dist,
        CURRENT_SUBSPACE_KEY: np.array([own], dtype=np.int64),
    }


def straight_free_obs(
    check: Callable[[np.ndarray, np.ndarray], np.ndarray],
    obs: dict[str, np.ndarray],
    nearest: int,
    base_poses: np.ndarray,
) -> dict[str, np.ndarray]:
    """The straight-line observation of an env observation (structured, the env's own Dict):
    `candidate_straight_free` (T, C), +1 if the straight line from `q` to the slot's candidate
    is free, -1 if blocked, 0 if not checked. Checked are the `nearest` distinct valid
    candidates (`candidate_mask`, at the robot's current base: a candidate at another base is
    reached after the base moves, from another scene frame) nearest `q` in L2, with
    `check(q, goals) -> (B,) bool` (an env's `planner.straight_free`); a task's repeated slots
    (the env repeats its `candidate_count` candidates cyclically) take their source's value."""
    mask = np.asarray(obs["candidate_mask"]) > 0
    T, C = mask.shape
    count = np.clip(np.rint(np.asarray(obs["candidate_count"])).astype(int), 1, C)
    cand = np.asarray(obs["candidates"], dtype=float).reshape(T, C, -1)
    q = np.asarray(obs["q"], dtype=float).ravel()
    poses = np.asarray(base_poses, dtype=float).reshape(-1, 4)
    here = int(np.argmin(np.abs(poses - np.asarray(obs["base"], float).ravel()).sum(1)))
    c = np.arange(C)[None, :]
    src = mask & (c < count[:, None]) & (np.asarray(obs["candidate_base"]) == here)
    ts, cs = np.nonzero(src)
    val = np.zeros((T, C))
    if ts.size and nearest > 0:
        d = np.linalg.norm(cand[ts, cs] - q, axis=1)
        pick = np.argsort(d, kind="stable")[:nearest]
        free = np.asarray(check(q, cand[ts[pick], cs[pick]]), dtype=bool)
        val[ts[pick], cs[pick]] = np.where(free, 1.0, -1.0)
    out = np.take_along_axis(val, c % count[:, None], axis=1)  # repeats take their source's
    return {STRAIGHT_KEY: np.where(mask, out, 0.0)}


class StraightFree(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Adds `candidate_straight_free` (T, C) to the env's Dict observation
    (`straight_free_obs` over the `nearest` valid candidates nearest the robot), checked with
    the env's public `planner.straight_free`, on the episode's scene as the planner sees it.
    Wrap the raw env (before `DiscreteActions`)."""

    def __init__(self, env: gym.Env, nearest: int) -> None:
        if isinstance(nearest, bool) or int(nearest) < 1:
            raise ValueError(f"StraightFree: nearest must be an int >= 1, not {nearest!r}")
        gym.utils.RecordConstructorArgs.__init__(self, nearest=nearest)
        gym.ObservationWrapper.__init__(self, env)
        u = env.unwrapped
        self.nearest = int(nearest)
        self._check = u.planner.straight_free
        self._poses = np.asarray(u.env_spec.base.poses, dtype=float)
        T, C = u.max_tasks, u.max_candidates
        self.observation_space = spaces.Dict(
            {
                **env.observation_space.spaces,
                STRAIGHT_KEY: spaces.Box(-1.0, 1.0, (T, C), dtype=np.float64),
            }
        )

    def observation(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return {**obs, **straight_free_obs(self._check, obs, self.nearest, self._poses)}


def to_tensors(obs: dict[str, Any], device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """numpy (or tensor) observation, batched or not, to float32 tensors with a batch dim."""
    out = {}
    batched = np.ndim(obs["q"]) == 2
    for k, v in obs.items():
        t = torch.as_tensor(np.asarray(v) if not torch.is_tensor(v) else v, device=device)
        t = t.to(torch.float32)
        out[k] = t if batched else t.unsqueeze(0)
    return out


def structure(obs: dict[str, torch.Tensor], dof: int) -> dict[str, torch.Tensor]:
    """Reshape a batched observation (flat or structured) to (B, T, C, ...) arrays."""
    obs = {k: v.float() for k, v in obs.items()}
    B = obs["q"].shape[0]
    T = obs["task_poses"].reshape(B, -1).shape[1] // 7
    C = obs["candidate_mask"].reshape(B, -1).shape[1] // T
    out = {
        "q": obs["q"].reshape(B, dof),
        "at_home": obs["at_home"].reshape(B, 1),
        "task_poses": obs["task_poses"].reshape(B, T, 7),
        "task_status": obs["task_status"].reshape(B, T),
        "pending": obs["pending"].reshape(B, T),
        "candidates": obs["candidates"].reshape(B, T, C, dof),
        "candidate_mask": obs["candidate_mask"].reshape(B, T, C),
        "candidate_base": obs["candidate_base"].reshape(B, T, C),
        "candidate_count": (
            obs["candidate_count"].reshape(B, T)
            if "candidate_count" in obs
            else obs["q"].new_full((B, T), float(C))
        ),
    }
    for k in (SUBSPACE_KEY, SUBSPACE_DIST_KEY, STRAIGHT_KEY):
        if k in obs:
            out[k] = obs[k].reshape(B, T, C)
    if CURRENT_SUBSPACE_KEY in obs:
        out[CURRENT_SUBSPACE_KEY] = obs[CURRENT_SUBSPACE_KEY].reshape(B)
    return out


def unique_slots(s: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(unique valid slot mask (B, T, C), each slot's source slot (B, T, C), multiplicity of each
    slot (B, T, C)). The env fills a task's C slots by repeating its `candidate_count` distinct
    candidates cyclically, so slot c holds the candidate of slot c mod count: only those are
    scored, and repeats take their source's score (they have identical features)."""
    mask = s["candidate_mask"] > 0.5
    B, T, C = mask.shape
    count = s["candidate_count"].round().long().clamp(1, C)[:, :, None]
    c = torch.arange(C, device=mask.device).view(1, 1, C)
    source = c % count
    mult = C // count + (c < C % count).long()
    return mask & (c < count), source, mult


def slot_features(
    s: dict[str, torch.Tensor],
    spec: FeatureSpec,
    q_home: torch.Tensor,
    idx: tuple[torch.Tensor, torch.Tensor],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(per-slot features (N, Fs) of the slots idx = (flat slot index into (B·T·C), batch
    index), per-task features (B, T, Ft), global features (B, G)) of a structured observation
    (`structure`). A slot's full feature vector is the concatenation of its own, its task's and
    the global ones; the network's first layer applies to that concatenation, computed by parts
    so nothing is broadcast to every slot before it."""
    lin, b = idx
    B, T, C = s["candidate_mask"].shape
    cand = s["candidates"].reshape(B * T * C, -1)[lin]  # (N, d)
    d = cand.shape[-1]
    scale = spec.q_scale
    diff = cand - s["q"][b]
    dh = cand - q_home.view(1, d)
    dist = torch.stack(
        [diff.abs().amax(-1), diff.norm(dim=-1), dh.abs().amax(-1), dh.norm(dim=-1)], dim=-1
    )
    slot_base = s["candidate_base"].reshape(-1)[lin].long().clamp(0, spec.n_bases - 1)
    base = torch.nn.functional.one_hot(slot_base, spec.n_bases).float()
    parts = [cand / scale, diff / scale, dist / scale, base]
    if spec.n_subspaces:
        if SUBSPACE_KEY not in s:
            raise ValueError(
                f"this policy uses the subspace feature: the observation needs {SUBSPACE_KEY!r} "
                "(wrap the env in hap_gym.learning.features.SubspaceFeature)"
            )
        K = spec.n_subspaces
        sub = s[SUBSPACE_KEY].reshape(-1)[lin].long().clamp(0, K)
        dist_node = (s[SUBSPACE_DIST_KEY].reshape(-1)[lin] / scale).clamp(max=2.0).unsqueeze(-1)
        parts += [torch.nn.functional.one_hot(sub, K + 1).float(), dist_node]
        if spec.current_subspace:
            own = _current_subspace(s, spec)
            mine = own[b]
            parts.append(((sub == mine) & (mine < K)).float().unsqueeze(-1))
    if spec.straight_free:
        if STRAIGHT_KEY not in s:
            raise ValueError(
                f"this policy uses the straight-line feature: the observation needs "
                f"{STRAIGHT_KEY!r} (wrap the env in hap_gym.learning.features.StraightFree)"
            )
        parts.append(s[STRAIGHT_KEY].reshape(-1)[lin].unsqueeze(-1))
    F = torch.cat(parts, dim=-1)
    status = torch.nn.functional.one_hot(s["task_status"].long().clamp(0, N_STATUS - 1), N_STATUS)
    Ft = torch.cat([s["task_poses"], status.float()], dim=-1)
    n_tasks = (s["task_status"] > 0).float().sum(1, keepdim=True).clamp(min=1.0)
    G = torch.cat(
        [
            s["q"] / scale,
            s["at_home"],
            _base_onehot(s, spec, b, slot_base),
            s["pending"].sum(1, keepdim=True) / n_tasks,
        ],
        dim=-1,
    )
    if spec.n_subspaces and spec.current_subspace:
        G = torch.cat([G, torch.nn.functional.one_hot(own, spec.n_subspaces + 1).float()], dim=-1)
    return F, Ft, G


def _current_subspace(s: dict[str, torch.Tensor], spec: FeatureSpec) -> torch.Tensor:
    """The robot's subspace (B,) long, K = none or at home."""
    if CURRENT_SUBSPACE_KEY not in s:
        raise ValueError(
            f"this policy uses the robot's subspace: the observation needs "
            f"{CURRENT_SUBSPACE_KEY!r} (wrap the env in hap_gym.learning.features.SubspaceFeature)"
        )
    return s[CURRENT_SUBSPACE_KEY].long().clamp(0, spec.n_subspaces)


def _base_onehot(
    s: dict[str, torch.Tensor], spec: FeatureSpec, b: torch.Tensor, slot_base: torch.Tensor
) -> torch.Tensor:
    """One-hot of the current base, read from the bases of the scored slots (b: their batch
    index; they are valid, and every valid slot repeats one of them): at home the home base
    slots are not distinguishable, so zeros; away from home every valid slot has the current
    base."""
    B = s["q"].shape[0]
    per = s["q"].new_zeros(B, spec.n_bases)
    per[b, slot_base] = 1.0  # bases present among valid slots
    away = 1.0 - s["at_home"].view(B, 1)
    return per * away
