"""A loaded policy: checkpoint → network → action index for an env observation.

`LoadedPolicy.from_dir(path, env)` reads a policy directory (safetensors + manifest, see
`checkpoint`), refuses one built for another env or shape, and rebuilds the network: the pointer
net, or the flat-MLP baseline (sb3-contrib's MultiInput policy on `DiscreteActions` spaces, from
its state dict: no SB3 `.zip`). `index(obs)` is the greedy (argmax) masked action.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch

from hap_gym.config.agents import HAPOnlineSpec
from hap_gym.envs.actions import flat_space, learner_masks
from hap_gym.hap.subspaces import Subspaces
from hap_gym.learning.checkpoint import check_compatible, load_policy
from hap_gym.learning.features import (
    STRAIGHT_KEY,
    SUBSPACE_KEY,
    straight_free_obs,
    subspace_obs,
    to_tensors,
)
from hap_gym.learning.networks import PointerNet

MLP_OBS_KEYS = (
    "q",
    "base",
    "at_home",
    "task_poses",
    "task_status",
    "pending",
    "candidates",
    "candidate_mask",
    "candidate_base",
    "candidate_count",
)


def build_mlp_policy(env, net_arch: list[int]):
    """The flat-MLP baseline's SB3 policy for `DiscreteActions(env)`'s spaces."""
    from gymnasium import spaces
    from sb3_contrib.common.maskable.policies import MaskableMultiInputActorCriticPolicy

    u = env.unwrapped
    obs_space = _mlp_obs_space(u)

    act = spaces.Discrete(u.max_tasks * u.max_candidates + 1)
    return MaskableMultiInputActorCriticPolicy(
        obs_space, act, lambda _: 0.0, net_arch=list(net_arch)
    )


def _mlp_obs_space(u):
    from gymnasium import spaces

    return spaces.Dict({k: flat_space(u.observation_space[k]) for k in MLP_OBS_KEYS})


def manifest_online(manifest: dict[str, Any], where: str) -> HAPOnlineSpec:
    """The online settings a policy's subspace features and roadmap seeds use: its manifest's
    `online` (the expert's settings at training), or, for manifests written before it was
    recorded, the settings' defaults (which those policies were trained with)."""
    raw = manifest.get("online")
    if raw is None:
        return HAPOnlineSpec()
    try:
        return HAPOnlineSpec.model_validate(raw)
    except ValueError as e:
        raise ValueError(f"{where}: manifest field 'online': {e}") from None


class LoadedPolicy:
    """A checkpoint's network, ready to act in a compatible env. `subspaces`: the env's
    decomposition's online services under the policy's online settings (`manifest_online`)."""

    def __init__(self, module: torch.nn.Module, manifest: dict[str, Any], env, where: str) -> None:
        self.module, self.manifest, self.where = module.eval(), manifest, where
        self.kind = manifest["policy"]
        dec = env.unwrapped.decomposition
        self.subspaces = Subspaces.of(dec, manifest_online(manifest, where))
        self.features = self.kind == "pointer" and bool(module.spec.n_subspaces)
        if self.features and dec.n_subspaces != module.spec.n_subspaces:
            raise ValueError(
                f"{where}: uses the subspace feature over {module.spec.n_subspaces} HAP "
                f"subspaces, but this env's decomposition has {dec.n_subspaces}"
            )
        #: the straight-line feature's candidate count (0: off), checked on the env's planner
        self.straight = int(module.spec.straight_free) if self.kind == "pointer" else 0
        u = env.unwrapped
        self._check = u.planner.straight_free if self.straight else None
        self._poses = np.asarray(u.env_spec.base.poses, dtype=float)

    @classmethod
    def from_dir(cls, path: str | Path, env) -> LoadedPolicy:
        state, man = load_policy(path)
        where = f"policy {path}"
        check_compatible(man, env, where)
        if man["policy"] == "pointer":
            module = PointerNet.from_config(man["net"])
        else:
            module = build_mlp_policy(env, man["net"]["net_arch"])
        try:
            module.load_state_dict(state, strict=True)
        except RuntimeError as e:
            raise ValueError(f"{where}: weights do not fit the network ({e})") from None
        return cls(module, man, env, where)

    def prepare(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The observation the network reads (adds the subspace and straight-line features if it
        uses them and they are not there: the straight line is checked on the env's planner,
        which holds the episode's scene)."""
        if self.features and SUBSPACE_KEY not in obs:
            obs = {**obs, **subspace_obs(self.subspaces, obs)}
        if self.straight and STRAIGHT_KEY not in obs:
            obs = {**obs, **straight_free_obs(self._check, obs, self.straight, self._poses)}
        return obs

    @torch.no_grad()
    def logits(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Masked logits (−∞ on masked actions), flat `DiscreteActions` layout."""
        obs = self.prepare(obs)
        if self.kind == "pointer":
            return self.module(to_tensors(obs))[0][0].numpy()
        flat = {k: np.asarray(obs[k]).reshape(1, -1) for k in MLP_OBS_KEYS}
        t, _ = self.module.obs_to_tensor(flat)
        dist = self.module.get_distribution(t)
        lg = dist.distribution.logits[0].numpy().copy()
        mask = learner_masks(
            np.asarray(obs["candidate_mask"]).reshape(-1), np.asarray(obs["at_home"]).reshape(())
        )
        lg[~mask] = -np.inf
        return lg

    def index(self, obs: dict[str, np.ndarray]) -> int:
        return int(np.argmax(self.logits(obs)))
