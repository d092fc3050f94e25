"""Behaviour cloning and DAgger for the pointer policy (our own small loops: the `imitation`
package needs gymnasium 0.29).

BC minimises the cross-entropy of the masked logits against the expert's target set (the
log of the summed probability of the slots equivalent to the expert's choice), and regresses the
value head on the episodes' discounted returns, so PPO fine-tuning starts from a critic that
fits the cloned policy. DAgger's schedule is β_i = β0 · decay^i: at iteration i the expert's action
is executed with probability β_i, the learner's otherwise, and the expert labels every state.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from hap_gym.config.training import BCSpec
from hap_gym.learning.networks import PointerNet
from hap_gym.training.dataset import Dataset


def bc_loss(
    net: PointerNet,
    obs: dict[str, torch.Tensor],
    target: torch.Tensor,
    ret: torch.Tensor,
    value_coef: float,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(total loss, policy cross-entropy, agreement rate) of one batch."""
    logits, value = net(obs)
    logp = logits - torch.logsumexp(logits, dim=-1, keepdim=True)
    tgt = logp.masked_fill(~target, float("-inf"))
    ce = -torch.logsumexp(tgt, dim=-1).mean()
    agree = target.gather(1, logits.argmax(-1, keepdim=True)).float().mean()
    vloss = torch.nn.functional.mse_loss(value, ret)
    return ce + value_coef * vloss, ce, agree


def batch_tensors(data: Dataset, idx: np.ndarray) -> dict[str, torch.Tensor]:
    return {k: torch.as_tensor(v[idx]).float() for k, v in data.obs.items()}


def bc_train(
    net: PointerNet,
    data: Dataset,
    settings: BCSpec,
    seed: int,
    optimizer: torch.optim.Optimizer | None = None,
    on_epoch: Callable[[int, float, float], None] | None = None,
    start_epoch: int = 0,
) -> tuple[torch.optim.Optimizer, list[float]]:
    """Train `net` on `data` for epochs start_epoch .. settings.epochs - 1 (settings: the
    `bc` section of `config.training.TrainConfig`); returns the optimizer
    and the mean cross-entropy per epoch. `on_epoch(epoch, ce, agreement)` after each."""
    opt = optimizer or torch.optim.Adam(
        net.parameters(), lr=settings.lr, weight_decay=settings.weight_decay
    )
    rng = np.random.default_rng(seed)
    ret_all = torch.as_tensor(data.returns(settings.gamma)).float()
    target_all = torch.as_tensor(data.target)
    losses = []
    net.train()
    for epoch in range(start_epoch, settings.epochs):
        order = rng.permutation(len(data))
        ces, agrees = [], []
        for a in range(0, len(order), settings.batch_size):
            idx = np.sort(order[a : a + settings.batch_size])
            loss, ce, agree = bc_loss(
                net, batch_tensors(data, idx), target_all[idx], ret_all[idx], settings.value_coef
            )
            opt.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0)
            opt.step()
            ces.append(float(ce.detach()) * len(idx))
            agrees.append(float(agree) * len(idx))
        losses.append(sum(ces) / len(data))
        if on_epoch is not None:
            on_epoch(epoch, losses[-1], sum(agrees) / len(data))
    net.eval()
    return opt, losses


@torch.no_grad()
def agreement(net: PointerNet, data: Dataset, batch_size: int = 64) -> float:
    """Fraction of rows where the net's greedy action is in the expert's target set."""
    net.eval()
    hits = 0
    for a in range(0, len(data), batch_size):
        idx = np.arange(a, min(a + batch_size, len(data)))
        logits, _ = net(batch_tensors(data, idx))
        choice = logits.argmax(-1).numpy()
        hits += int(data.target[idx, choice].sum())
    return hits / max(1, len(data))


def dagger_beta(i: int, beta0: float = 1.0, decay: float = 0.5) -> float:
    return float(beta0 * decay**i)
