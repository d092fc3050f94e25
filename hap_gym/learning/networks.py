"""The pointer actor-critic, and its sb3-contrib MaskablePPO policy.

One shared network scores every (task, candidate) slot from that slot's own features and a pooled
context of the episode (mean and max of the valid slots' embeddings, plus global features), as in
attention/pointer routing models (Kool et al. 2019): the weights do not depend on the number of
tasks or candidates. The home action gets its own score from the context; so does the value.
Masked slots get −∞ (probability zero), and so does home when the robot is at home and a
task can be chosen (a zero-cost no-op the env allows). The action index layout is
`DiscreteActions`'s: `task * C + candidate`, and `T * C` for home.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from gymnasium import spaces
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy
from stable_baselines3.common.torch_layers import CombinedExtractor
from torch import nn

from hap_gym.learning.features import FeatureSpec, slot_features, structure, unique_slots


def _mlp(sizes: list[int], last_act: bool = True) -> nn.Sequential:
    layers: list[nn.Module] = []
    for i in range(len(sizes) - 1):
        layers.append(nn.Linear(sizes[i], sizes[i + 1]))
        if i < len(sizes) - 2 or last_act:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class PointerNet(nn.Module):
    """Scores slots and home, and estimates the value, from a (flat or structured) observation."""

    def __init__(self, spec: FeatureSpec, hidden: int = 32) -> None:
        super().__init__()
        self.spec, self.hidden = spec, int(hidden)
        h = self.hidden
        self.register_buffer("q_home", torch.tensor(spec.q_home, dtype=torch.float32))
        # slot encoder: Linear over [slot, task, global] features (by parts), ReLU, Linear, ReLU
        self.enc_slot = nn.Linear(spec.slot_dim, h)
        self.enc_task = nn.Linear(spec.task_dim, h, bias=False)
        self.enc_global = nn.Linear(spec.global_dim, h, bias=False)
        self.enc2 = nn.Linear(h, h)
        self.context = _mlp([2 * h + spec.global_dim, h, h])
        # scorer: Linear over [slot embedding, context] (by parts), ReLU, Linear -> 1
        self.score_slot = nn.Linear(h, h)
        self.score_ctx = nn.Linear(h, h, bias=False)
        self.score_out = nn.Linear(h, 1)
        self.home = _mlp([h, h, 1], last_act=False)
        self.value = _mlp([h, h, 1], last_act=False)

    def scores(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, ...]:
        """(raw logits (B, T*C + 1), action mask (B, T*C + 1) bool, value (B,)). Only the
        distinct valid slots are computed; masked slots' raw logits are 0 (the mask says)."""
        s = structure(obs, self.spec.dof)
        mask = s["candidate_mask"] > 0.5
        B, T, C = mask.shape
        uniq, source, mult = unique_slots(s)
        lin = uniq.reshape(-1).nonzero().squeeze(1)  # flat (b, t, c) index of each scored slot
        bt = lin // C
        b = bt // T
        F, Ft, G = slot_features(s, self.spec, self.q_home, (lin, b))
        g = self.enc_global(G)  # (B, h)
        per_task = (self.enc_task(Ft) + g[:, None, :]).reshape(B * T, -1)
        E = torch.relu(self.enc2(torch.relu(self.enc_slot(F) + per_task[bt])))  # (N, h)
        h = self.hidden
        # pooled context over every valid slot (a repeated candidate counts as often as it is
        # repeated): mean and max of the slot embeddings
        w = mult.reshape(-1)[lin].to(E.dtype).unsqueeze(-1)
        total = E.new_zeros(B, h).index_add_(0, b, E * w)
        n = E.new_zeros(B, 1).index_add_(0, b, w).clamp(min=1.0)
        mx = E.new_full((B, h), float("-inf")).scatter_reduce_(
            0, b[:, None].expand(-1, h), E, reduce="amax", include_self=True
        )
        mx = torch.where(torch.isfinite(mx), mx, torch.zeros_like(mx))
        ctx = self.context(torch.cat([total / n, mx, G], dim=-1))  # (B, h)
        hid = torch.relu(self.score_slot(E) + self.score_ctx(ctx)[b])
        grid = E.new_zeros(B * T * C)
        grid[lin] = self.score_out(hid).squeeze(-1)
        slot_logits = grid.view(B, T, C).gather(2, source).reshape(B, T * C)
        logits = torch.cat([slot_logits, self.home(ctx)], dim=-1)
        # home from home is a zero-cost no-op the env allows: the learner may take it only when
        # nothing else is valid (else it could idle to truncation with a return of 0)
        idle = (s["at_home"].view(B) > 0.5) & mask.reshape(B, -1).any(-1)
        full_mask = torch.cat([mask.reshape(B, T * C), ~idle.view(B, 1)], dim=-1)
        return logits, full_mask, self.value(ctx).squeeze(-1)

    def forward(self, obs: dict[str, torch.Tensor]) -> tuple[torch.Tensor, torch.Tensor]:
        """(logits with −∞ on masked actions (B, T*C + 1), value (B,))."""
        logits, mask, value = self.scores(obs)
        return logits.masked_fill(~mask, float("-inf")), value

    def config(self) -> dict[str, Any]:
        return {"hidden": self.hidden, "features": self.spec.to_dict()}

    @classmethod
    def from_config(cls, cfg: dict[str, Any]) -> PointerNet:
        return cls(FeatureSpec.from_dict(cfg["features"]), hidden=int(cfg["hidden"]))


def pad_straight_free(net: PointerNet, nearest: int) -> PointerNet:
    """A copy of `net` (without the straight-line feature) that reads it over `nearest`
    candidates and acts exactly as `net` did: the new feature is the slot encoder's last input
    (`slot_features`), and its weight column is zero. Fine-tuning starts from it."""
    import dataclasses

    if net.spec.straight_free:
        raise ValueError("pad_straight_free: the network has the straight-line feature already")
    spec = dataclasses.replace(net.spec, straight_free=int(nearest))
    out = PointerNet(spec, hidden=net.hidden)
    state = dict(net.state_dict())
    w = state["enc_slot.weight"]
    state["enc_slot.weight"] = torch.cat([w, w.new_zeros(w.shape[0], 1)], dim=1)
    out.load_state_dict(state, strict=True)
    return out.train(net.training)


class PointerPolicy(MaskableActorCriticPolicy):
    """MaskablePPO policy around `PointerNet` (`policy_kwargs=dict(net_config=net.config())`).

    It overrides the methods that score actions (forward, evaluate_actions, get_distribution,
    predict_values, _predict); SB3's features extractor and MLP extractor are not used."""

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule,
        net_config: dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if net_config is None:
            raise ValueError("PointerPolicy needs policy_kwargs=dict(net_config=...)")
        self.net_config = net_config
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        kwargs["ortho_init"] = False
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    def _build(self, lr_schedule) -> None:
        self.net = PointerNet.from_config(self.net_config)
        self.optimizer = self.optimizer_class(
            self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data["net_config"] = self.net_config
        return data

    def _dist(self, obs, action_masks):
        logits, mask, value = self.net.scores(obs)
        dist = self.action_dist.proba_distribution(action_logits=logits)
        if action_masks is not None:
            mask = mask & torch.as_tensor(action_masks, dtype=torch.bool).reshape(mask.shape)
        dist.apply_masking(mask)
        return dist, value

    def forward(self, obs, deterministic: bool = False, action_masks: np.ndarray | None = None):
        dist, value = self._dist(obs, action_masks)
        actions = dist.get_actions(deterministic=deterministic)
        return actions, value.unsqueeze(-1), dist.log_prob(actions)

    def evaluate_actions(self, obs, actions, action_masks=None):
        dist, value = self._dist(obs, action_masks)
        return value.unsqueeze(-1), dist.log_prob(actions), dist.entropy()

    def get_distribution(self, obs, action_masks=None):
        return self._dist(obs, action_masks)[0]

    def predict_values(self, obs):
        return self.net.scores(obs)[2].unsqueeze(-1)

    def _predict(self, observation, deterministic: bool = False, action_masks=None):
        return self.get_distribution(observation, action_masks).get_actions(
            deterministic=deterministic
        )
