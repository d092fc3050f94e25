"""PPO with sb3-contrib's MaskablePPO: the pointer policy, or the flat-MLP baseline
(`MultiInputPolicy` on `DiscreteActions`), on K subprocess envs in fast mode."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch
from sb3_contrib import MaskablePPO
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnvWrapper, VecMonitor

from hap_gym.config.training import PPOSpec
from hap_gym.envs.actions import learner_masks
from hap_gym.learning.networks import PointerPolicy
from hap_gym.training.common import EnvFactory


class ObsActionMasks(VecEnvWrapper):
    """Answers `env_method("action_masks")` (sb3-contrib's `get_action_masks`) from the last
    observations instead of a round trip to every worker: the learner's masks are the
    observation's `candidate_mask`, flattened, then home, which `NoIdleHome` forbids at home
    while a task can be chosen."""

    def __init__(self, venv) -> None:
        super().__init__(venv)
        self._obs: dict[str, np.ndarray] | None = None

    def reset(self):
        self._obs = self.venv.reset()
        return self._obs

    def step_wait(self):
        obs, reward, done, info = self.venv.step_wait()
        self._obs = obs
        return obs, reward, done, info

    def env_method(self, method_name: str, *args, indices=None, **kwargs):
        if method_name != "action_masks" or self._obs is None or args or kwargs:
            return self.venv.env_method(method_name, *args, indices=indices, **kwargs)
        return list(self.masks()[self._get_indices(indices)])

    def masks(self) -> np.ndarray:
        """(n_envs, T·C + 1) bool: the masks of the last observations."""
        cand = np.asarray(self._obs["candidate_mask"]).reshape(self.num_envs, -1)
        return learner_masks(cand, np.asarray(self._obs["at_home"]).reshape(self.num_envs))


def make_vec_env(factory: EnvFactory, n_envs: int, seed: int, subprocess: bool = True):
    """K envs (SubprocVecEnv, or DummyVecEnv for K = 1 / subprocess=False), masks from the
    observations (`ObsActionMasks`), VecMonitor'd."""
    fns = [factory] * n_envs
    vec = SubprocVecEnv(fns) if subprocess and n_envs > 1 else DummyVecEnv(fns)
    vec.seed(seed)
    return VecMonitor(ObsActionMasks(vec))


def make_model(
    vec, policy: str, settings: PPOSpec, seed: int, net_config: dict | None, tb_dir=None
) -> MaskablePPO:
    """MaskablePPO on `vec` with `settings` (`TrainConfig.ppo` or `.fine_tune`)."""
    kw = dict(
        n_steps=settings.n_steps,
        batch_size=settings.batch_size,
        n_epochs=settings.n_epochs,
        learning_rate=settings.learning_rate,
        gamma=settings.gamma,
        gae_lambda=settings.gae_lambda,
        clip_range=settings.clip_range,
        ent_coef=settings.ent_coef,
        vf_coef=settings.vf_coef,
        max_grad_norm=settings.max_grad_norm,
        seed=seed,
        verbose=0,
        device="cpu",
        tensorboard_log=str(tb_dir) if tb_dir is not None else None,
    )
    if policy == "pointer":
        return MaskablePPO(PointerPolicy, vec, policy_kwargs={"net_config": net_config}, **kw)
    return MaskablePPO(
        "MultiInputPolicy", vec, policy_kwargs={"net_arch": list(settings.mlp_net_arch)}, **kw
    )


def policy_module(model: MaskablePPO, policy: str) -> torch.nn.Module:
    """The module whose state dict a checkpoint holds (pointer net, or the whole SB3 policy)."""
    return model.policy.net if policy == "pointer" else model.policy


class UpdateThreads(BaseCallback):
    """Torch threads by phase: one while the subprocess envs step (they have the cores), `n`
    during the PPO update (the envs wait then, so their cores are free). For `bench train`
    only: with n > 1 the update's float sums are not bit-reproducible on a loaded machine (two
    concurrent runs of one command gave different weights), so `hap-gym train` keeps one."""

    def __init__(self, n: int) -> None:
        super().__init__()
        self.n = max(1, int(n))

    def _on_rollout_start(self) -> None:
        torch.set_num_threads(1)

    def _on_rollout_end(self) -> None:
        torch.set_num_threads(self.n)

    def _on_step(self) -> bool:
        return True


class EveryN(BaseCallback):
    """Calls `fn(num_timesteps)` every `every` env steps and updates a progress bar."""

    def __init__(self, every: int, fn: Callable[[int], None], bar=None) -> None:
        super().__init__()
        self.every, self.fn, self.bar = int(every), fn, bar
        self._next = None

    def _on_training_start(self) -> None:
        self._next = (self.num_timesteps // self.every + 1) * self.every

    def _on_step(self) -> bool:
        if self.bar is not None:
            self.bar.update(self.training_env.num_envs)
        if self.num_timesteps >= self._next:
            self._next += self.every
            self.fn(self.num_timesteps)
        return True
